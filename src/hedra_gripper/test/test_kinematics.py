"""Linkage kinematics, spring and statics of the gripper: round trips and limits."""

import math

from hedra_gripper.kinematics import GripperLimitError, GripperModel, LinkageModel
from hedra_gripper.kinematics import load_geometry, TableModel
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

MODEL = GripperModel.from_yaml()
PULLS = st.floats(min_value=0.0, max_value=MODEL.max_pull, allow_nan=False)
APERTURES = st.floats(min_value=MODEL.closed_aperture, max_value=MODEL.open_aperture,
                      allow_nan=False)


def test_paper_numbers_and_travel():
    lk = MODEL.aperture_model
    assert lk.finger_length == pytest.approx(0.07245)
    assert lk.coupler_length == pytest.approx(0.023)
    assert lk.pivot_radius == pytest.approx(0.054 / math.sqrt(3))
    assert MODEL.max_pull == pytest.approx(0.020)
    assert MODEL.spring_length(0.0) == pytest.approx(0.035)
    assert MODEL.spring_length(MODEL.max_pull) == pytest.approx(0.015)
    assert MODEL.open_aperture == pytest.approx(0.045, abs=1e-4)
    assert 0.0 <= MODEL.closed_aperture < 0.5e-3  # tips meet on the axis
    assert MODEL.mass == pytest.approx(0.280)


@settings(max_examples=200, deadline=None)
@given(PULLS)
def test_pull_aperture_round_trip(pull):
    assert MODEL.pull(MODEL.aperture(pull)) == pytest.approx(pull, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(APERTURES)
def test_aperture_pull_round_trip(aperture):
    assert MODEL.aperture(MODEL.pull(aperture)) == pytest.approx(aperture, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(PULLS, PULLS)
def test_aperture_falls_with_pull(p1, p2):
    if p2 > p1 + 1e-9:
        assert MODEL.aperture(p2) < MODEL.aperture(p1)


@pytest.mark.parametrize('pull', [-1e-3, 0.0201, math.nan, math.inf])
def test_pull_outside_travel_raises(pull):
    with pytest.raises(GripperLimitError, match='outside'):
        MODEL.aperture(pull)


@pytest.mark.parametrize('aperture', [-1e-3, 0.046, math.nan])
def test_aperture_outside_travel_raises(aperture):
    with pytest.raises(GripperLimitError, match='outside'):
        MODEL.pull(aperture)
    assert MODEL.closed_aperture <= MODEL.clamp_aperture(0.0) <= MODEL.open_aperture


@settings(max_examples=50, deadline=None)
@given(st.floats(min_value=1e-4, max_value=0.0199))
def test_jacobian_matches_finite_difference(pull):
    h = 1e-5
    fd = -(MODEL.aperture(pull + h * 0.5) - MODEL.aperture(pull - h * 0.5)) / h
    assert MODEL.jacobian(pull) == pytest.approx(fd, rel=1e-4)
    assert MODEL.jacobian(pull) > 0.0


def test_spring_force_is_hooke():
    assert MODEL.spring_force(0.0) == 0.0
    assert MODEL.spring_force(MODEL.max_pull) == pytest.approx(400.0 * 0.020)


@settings(max_examples=50, deadline=None)
@given(st.floats(min_value=0.002, max_value=0.040), st.floats(min_value=0.0, max_value=20.0))
def test_virtual_work(aperture, contact):
    """T dp = F_spring dp + n F_c (-da) for a small motion about the aperture."""
    tension = MODEL.holding_tension(aperture, contact)
    p = MODEL.pull(aperture)
    dp = 1e-6
    da = MODEL.aperture(p + dp) - MODEL.aperture(p)
    work_spring = MODEL.spring_force(p + dp / 2) * dp
    assert tension * dp == pytest.approx(work_spring + 3 * contact * (-da), rel=1e-3, abs=1e-12)
    assert MODEL.contact_force(aperture, tension) == pytest.approx(contact, rel=1e-6, abs=1e-9)


def test_negative_contact_force_rejected():
    with pytest.raises(ValueError):
        MODEL.holding_tension(0.02, -1.0)


def test_table_model_replaces_linkage():
    geometry = load_geometry()
    pulls = [i * 0.002 for i in range(11)]
    geometry['calibration_table'] = {'pull': pulls,
                                     'aperture': [MODEL.aperture(p) for p in pulls]}
    table = GripperModel(geometry)
    assert isinstance(table.aperture_model, TableModel)
    for a in (0.001, 0.01, 0.03, 0.044):
        assert table.aperture(table.pull(a)) == pytest.approx(a, abs=1e-12)
        assert table.pull(a) == pytest.approx(MODEL.pull(a), abs=2e-4)


@pytest.mark.parametrize('pulls, apertures', [
    ([0.0, 0.01, 0.02], [0.04, 0.041, 0.0]),   # not monotonic
    ([0.0, 0.02, 0.01], [0.04, 0.02, 0.0]),    # pulls not increasing
    ([0.001, 0.01, 0.02], [0.04, 0.02, 0.0]),  # does not start fully open
    ([0.0], [0.04]),
])
def test_bad_table_rejected(pulls, apertures):
    with pytest.raises(ValueError):
        TableModel(pulls, apertures)


@pytest.mark.parametrize('coupler, lever, match', [
    (0.001, 0.032, 'coupler cannot reach'),   # coupler shorter than the pin offset
    (0.023, 0.010, 'full pull'),              # lever too short for 20 mm of travel
])
def test_impossible_linkage_rejected(coupler, lever, match):
    with pytest.raises(ValueError, match=match):
        LinkageModel(0.07245, coupler, 0.054, lever, -1.4444, 0.003, 0.19197, 0.020)
