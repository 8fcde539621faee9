"""Goals to solutions: pose, position-only and shape goals, bad inputs, property tests."""

import json
import math

from conftest import assert_solution_ok, check_document_equilibrium
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

from hedra_ik.kinematics import matrix_to_quat, shape_configuration

SOLVED = dict(max_examples=25, deadline=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture])


def _goal(model, bend, phi, twist, c):
    cfg = shape_configuration(model, bend, phi, twist, c)
    return cfg.ee_position, matrix_to_quat(cfg.ee_rotation)


def test_reference_pose_goal(paper):
    res = paper.solve_pose([0, 0, 0.75], [0, 0, 0, 1])
    assert_solution_ok(res, [0, 0, 0.75])
    assert res.config.contraction == pytest.approx(0.0, abs=1e-12)


def test_pose_goal_recovers_shape(paper):
    pos, quat = _goal(paper.model, math.radians(50), math.radians(30), math.radians(-10), 0.2)
    res = paper.solve_pose(pos, quat)
    assert_solution_ok(res, pos)
    assert res.config.bend == pytest.approx(math.radians(50), abs=1e-9)
    assert res.config.direction == pytest.approx(math.radians(30), abs=1e-9)
    assert res.config.twist == pytest.approx(math.radians(-10), abs=1e-9)
    assert res.config.contraction == pytest.approx(0.2, abs=1e-9)
    ee = res.ee_pose()
    assert np.allclose(ee['position'], pos, atol=1e-9)
    assert abs(abs(np.dot(ee['orientation_xyzw'], quat)) - 1) < 1e-12


def test_quaternion_near_unit_is_normalised(paper):
    pos, quat = _goal(paper.model, 0.3, 0.2, 0.0, 0.05)
    res = paper.solve_pose(pos, np.asarray(quat) * 1.0005)
    assert_solution_ok(res, pos)


@pytest.mark.parametrize('position, quat, frame, fragment', [
    ([float('nan'), 0, 0.7], [0, 0, 0, 1], 'hedra_base', 'non-finite'),
    ([0, 0, float('inf')], [0, 0, 0, 1], 'hedra_base', 'non-finite'),
    ([0, 0, 0.7], [0, 0, 0, float('nan')], 'hedra_base', 'non-finite'),
    ([0, 0, 0.7], [0, 0, 0, 0], 'hedra_base', 'norm'),
    ([0, 0, 0.7], [0, 0, 0, 1.01], 'hedra_base', 'norm'),
    ([0, 0, 0.7], [0, 0, 0, 1], 'world', 'frame_id'),
    ([0, 0], [0, 0, 0, 1], 'hedra_base', 'position'),
])
def test_invalid_goals(paper, position, quat, frame, fragment):
    res = paper.solve_pose(position, quat, frame_id=frame)
    assert res.code == 'INVALID_GOAL' and not res.success
    assert fragment in res.message
    doc = res.to_document()
    assert doc['solution'] is None and doc['status']['code'] == 'INVALID_GOAL'
    json.dumps(doc, allow_nan=False)


def test_point_one_metre_away_unreachable(paper):
    res = paper.solve_pose([1.0, 0.0, 0.75], [0, 0, 0, 1])
    assert res.code == 'UNREACHABLE' and 'position error' in res.message
    assert res.position_error > 0.5
    doc = res.to_document()
    assert doc['solution'] is not None  # best effort
    assert doc['solution']['ee_pose']['position'][2] == pytest.approx(0.75)
    res = paper.solve_position([1.0, 0.0, 0.75])
    assert res.code == 'UNREACHABLE' and res.position_error > 0.3


def test_out_of_range_bend_and_twist(paper):
    res = paper.solve_shape(math.radians(120), 0.0)
    assert res.code == 'UNREACHABLE' and 'bend 120.00 deg exceeds' in res.message
    assert res.config.bend == pytest.approx(math.radians(90))
    pos, quat = _goal(paper.model, math.radians(10), 0.0, math.radians(45), 0.0)
    res = paper.solve_pose(pos, quat)
    assert res.code == 'UNREACHABLE' and 'twist' in res.message
    assert res.orientation_error == pytest.approx(math.radians(15), abs=1e-2)
    res = paper.solve_shape(0.1, 0.0, 0.0, 0.5)
    assert res.code == 'UNREACHABLE' and 'contraction' in res.message
    res = paper.solve_shape(float('nan'), 0.0)
    assert res.code == 'INVALID_GOAL'


def test_document_fields(proto):
    pos, quat = _goal(proto.model, 0.4, 1.0, 0.1, 0.1)
    doc = proto.solve_pose(pos, quat).to_document()
    text = json.dumps(doc, allow_nan=False)
    doc = json.loads(text)
    assert set(doc) == {'schema', 'profile', 'goal', 'status', 'model', 'solution'}
    assert doc['schema'] == 'hedra.solution/1' and doc['profile'] == 'prototype'
    assert set(doc['status']) == {'success', 'code', 'message', 'solve_time_s',
                                  'equilibrium_residual'}
    assert set(doc['solution']) == {'rest_lengths', 'tensions', 'actuator_rest_lengths',
                                    'body_poses', 'ee_pose'}
    assert list(doc['solution']['actuator_rest_lengths']) == ['a0', 'a1', 'a2']
    assert len(doc['solution']['rest_lengths']) == 45
    assert [b['name'] for b in doc['solution']['body_poses']] == [f'b{k}' for k in range(6)]
    assert doc['model']['actuators'][0]['route'][0] == 'j0_v0'
    force, moment = check_document_equilibrium(doc)
    assert force < 1e-6 and moment < 1e-6


# Known limitation: bends in (0, ~1e-4] rad make the QP nearly degenerate (every rim cable
# at q_min, more active bounds than degrees of freedom); the solver then reports
# SOLVER_ERROR or INFEASIBLE instead of OK (see test_near_straight_never_a_wrong_ok).
# The property tests draw exactly straight shapes or bends of at least 1e-3 rad.
BENDS = st.one_of(st.just(0.0), st.floats(1e-3, math.radians(85)))
reachable = st.tuples(BENDS, st.floats(-math.pi, math.pi),
                      st.floats(-math.radians(28), math.radians(28)), st.floats(0.0, 0.28))


@settings(**SOLVED)
@given(shape=reachable)
def test_property_random_pose_goals(paper, proto, shape):
    for solver in (paper, proto):
        pos, quat = _goal(solver.model, *shape)
        res = solver.solve_pose(pos, quat)
        assert_solution_ok(res, pos)
        assert res.orientation_error <= 1e-6


@settings(**SOLVED)
@given(shape=st.tuples(BENDS, st.floats(-math.pi, math.pi), st.floats(0.0, 0.28)))
def test_property_random_position_goals(paper, shape):
    bend, phi, c = shape
    pos, _ = _goal(paper.model, bend, phi, 0.0, c)
    res = paper.solve_position(pos)
    assert_solution_ok(res, pos)
    assert res.config.twist == pytest.approx(0.0, abs=1e-12)


@settings(**SOLVED)
@given(pos=st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2)),
       quat=st.tuples(*[st.floats(-1, 1)] * 4))
def test_property_any_goal_gives_a_status(paper, pos, quat):
    res = paper.solve_pose(pos, quat)
    assert res.code in ('OK', 'UNREACHABLE', 'INFEASIBLE', 'INVALID_GOAL')
    if res.code == 'OK':
        assert_solution_ok(res, pos)
    if abs(np.linalg.norm(quat) - 1) > 1e-3:
        assert res.code == 'INVALID_GOAL'
    json.dumps(res.to_document(), allow_nan=False)


@pytest.mark.parametrize('bend', [1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4])
def test_near_straight_never_a_wrong_ok(paper, proto, bend):
    """Near-degenerate shapes: either a checked OK solution or an honest failure code."""
    for solver in (paper, proto):
        for phi in (-2.5, 0.3, 1.9):
            pos, quat = _goal(solver.model, bend, phi, 0.2, 0.1)
            res = solver.solve_pose(pos, quat)
            if res.success:
                assert_solution_ok(res, pos)
            else:
                assert res.code in ('SOLVER_ERROR', 'INFEASIBLE') and res.message
                assert res.to_document()['solution'] is None
