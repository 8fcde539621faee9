"""Pose estimate core: actuator rest lengths -> forward-statics poses, warm-started."""

import numpy as np
import pytest

from hedra_ik.pose_estimate import DampedPose, PoseEstimator
from hedra_ik.underactuated import UnderactuatedIK


@pytest.fixture(scope='module')
def estimator(proto):
    """Return an estimator on the session's prototype solver."""
    return PoseEstimator(UnderactuatedIK(proto, position_tol=1e-6, orientation_tol=1e-6,
                                         min_actuator_tension=0.0))


def test_estimate_matches_forward_statics_and_ik(estimator):
    uik = estimator.uik
    goal = uik.equilibrium(uik.reference_l0 + np.array([-0.006, 0.002, -0.004]),
                           uik.ik.reference.config).ee_position
    result = uik.solve_position(goal)
    assert result.code == 'OK', result.message
    lengths = [result.actuator_rest_lengths[a] for a in uik.model.actuator_names]
    estimator.reset()
    est = estimator.estimate(lengths)
    assert est.ok, est.message
    assert np.linalg.norm(est.ee_position - np.asarray(goal)) <= 1e-6
    poses = result.body_poses()
    for pose, position in zip(poses, est.equilibrium.positions):
        assert np.allclose(pose['position'], position, atol=1e-6)
    assert est.result.to_document()['solution']['ee_pose'] is not None


def test_estimate_follows_a_trajectory_warm(estimator):
    ref = estimator.uik.reference_l0
    estimator.reset()
    previous = None
    for i in range(30):
        lengths = ref + 0.004 * np.array([np.sin(i / 5.0), np.cos(i / 5.0) - 1.0, 0.0])
        est = estimator.estimate(lengths)
        assert est.ok, est.message
        cold = estimator.uik.fs.solve_vectors(estimator.uik.passive_l0, lengths,
                                              estimator.uik.ik.reference.config)
        assert np.linalg.norm(est.ee_position - cold.ee_position) <= 1e-9
        if previous is not None:
            assert np.linalg.norm(est.ee_position - previous) < 0.01  # no jumps
        previous = est.ee_position.copy()


def test_joint_state_mapping_and_bad_values(estimator):
    names = ['a2', 'a0', 'a1', 'extra']
    out = estimator.rest_lengths_from_joint_state(names, [0.3, 0.1, 0.2, 9.0])
    assert out.tolist() == [0.1, 0.2, 0.3]
    with pytest.raises(ValueError, match='a2'):
        estimator.rest_lengths_from_joint_state(['a0', 'a1'], [0.1, 0.2])
    with pytest.raises(ValueError, match='non-finite'):
        estimator.rest_lengths_from_joint_state(['a0', 'a1', 'a2'], [0.1, float('nan'), 0.2])
    bad = estimator.estimate([0.28, -1.0, 0.28])
    assert not bad.ok and bad.code == 'INVALID_INPUT'
    # every cable far too long: no equilibrium, reported (not an answer)
    uik = estimator.uik
    saved = uik.passive_l0
    try:
        uik.passive_l0 = np.where(uik.fs.passive, 10.0, 0.0)
        est = estimator.estimate([10.0, 10.0, 10.0])
        assert not est.ok and est.code == 'DIVERGED' and est.result is None
    finally:
        uik.passive_l0 = saved
        estimator.reset()


def _ramp(uik, target, step=0.001):
    """Return the quasi-static equilibrium: rest lengths ramped from the reference in 1 mm."""
    eq, last = uik.reference_eq, uik.reference_l0
    count = int(np.ceil(np.abs(target - last).max() / step))
    for k in range(1, count + 1):
        l0 = uik.reference_l0 + (target - uik.reference_l0) * k / count
        eq = uik.fs.solve_vectors(uik.passive_l0, l0, uik.fs.predict(eq, last, l0))
        last = l0
    return eq


@pytest.mark.parametrize('cold', [True, False])
def test_estimate_follows_the_branch_from_upright(estimator, cold):
    """
    Rest lengths 30 mm away along pull direction 200 deg: more than one equilibrium.

    A Newton solve straight from the upright pose lands on another branch (tens of mm
    away); the estimate follows the rest lengths from the upright reference (cold) or from
    the last estimate (a sudden jump of the joint state) in checked steps, and agrees with
    the quasi-static ramp a robot moved slowly along.
    """
    uik = estimator.uik
    angles = np.radians([0.0, 120.0, -120.0])
    target = uik.reference_l0 - 0.03 * np.cos(np.radians(200.0) - angles)
    ramp = _ramp(uik, target)
    direct = uik.fs.solve_vectors(uik.passive_l0, target, uik.ik.reference.config)
    assert np.linalg.norm(direct.ee_position - ramp.ee_position) > 0.01  # a real trap
    estimator.reset()
    if not cold:
        assert estimator.estimate(uik.reference_l0 + 1e-4).ok
    est = estimator.estimate(target)
    assert est.ok, est.message
    assert np.linalg.norm(est.ee_position - ramp.ee_position) <= 1e-6
    estimator.reset()


def test_seed_from_the_ik_prediction(estimator):
    """Seeded with the IK's equilibrium for its command, the estimate continues from it."""
    uik = estimator.uik
    angles = np.radians([0.0, 120.0, -120.0])
    target = uik.reference_l0 - 0.03 * np.cos(np.radians(200.0) - angles)
    ramp = _ramp(uik, target)
    result = uik.solve_position(ramp.ee_position)
    assert result.code == 'OK', result.message
    lengths = np.array([result.actuator_rest_lengths[a] for a in uik.model.actuator_names])
    estimator.seed(result.extra['equilibrium'], lengths)
    est = estimator.estimate(lengths + 1e-5)
    assert est.ok and np.linalg.norm(est.ee_position - ramp.ee_position) < 1e-4
    estimator.reset()


def test_measured_tensions_find_the_branch_the_robot_rests_on(proto):
    """
    Rest lengths of a 58 deg bend also hold the equilibrium a step from upright lands on.

    The estimate follows the bend; tensions measured on the other equilibrium relocate it
    there; tensions of its own equilibrium keep it.
    """
    estimator = PoseEstimator(proto)
    uik = estimator.uik
    angles = np.radians([0.0, 120.0, -120.0])
    target = uik.reference_l0 - 0.04 * np.cos(angles) - 0.004
    for k in range(1, 41):  # the robot's slow path from upright
        bent = estimator.estimate(uik.reference_l0 + (target - uik.reference_l0) * k / 40)
    assert bent.ok
    other = uik.fs.solve_vectors(uik.passive_l0, target, uik.ik.reference.config)
    assert np.linalg.norm(other.ee_position - bent.ee_position) > 0.05
    own = bent.equilibrium.actuator_tensions
    assert np.abs(PoseEstimator.residual(bent, own)).max() < 1e-9
    assert estimator.relocate(target, own + 0.05) is None
    off = PoseEstimator.residual(bent, other.actuator_tensions)
    assert np.abs(off).max() > 1.0  # the tensions tell the two apart
    found = estimator.relocate(target, other.actuator_tensions)
    assert found is not None and found.ok
    assert np.linalg.norm(found.ee_position - other.ee_position) < 1e-4
    nxt = estimator.estimate(target)  # and the estimate follows it from there
    assert np.linalg.norm(nxt.ee_position - other.ee_position) < 1e-4


def test_the_damping_model_lags_the_estimate_and_comes_to_rest_on_it(proto):
    """
    A step of the rest lengths: the estimate is at once where the robot will rest.

    The damped bodies leave the old rest pose towards it and end on it, the more damped
    the slower; no damping is no model.
    """
    estimator = PoseEstimator(proto)
    uik = estimator.uik
    target = uik.reference_l0 + np.array([-0.004, 0.002, 0.002])  # a 7 mm move
    rest = estimator.estimate(target).equilibrium
    start = uik.reference_eq.ee_position
    assert not DampedPose(uik, 0.0, 0.0).damped
    gaps = {}
    for scale in (1.0, 4.0):
        model = DampedPose(uik, [0.4 * scale] * 4 + [16.0 * scale], 5e-4 * scale, 0.5)
        assert model.damped
        model.reset(uik.reference_eq)
        trail = [float(np.linalg.norm(model.step(target, 0.02)[0] - rest.ee_position))
                 for _ in range(500)]
        gaps[scale] = trail
        assert trail[0] > 0.5 * np.linalg.norm(rest.ee_position - start)  # lags
        assert trail[-1] < 1e-6  # and comes to rest on the equilibrium
        position, quat = model.ee_pose()
        assert abs(abs(np.dot(quat, rest.ee_quat)) - 1.0) < 1e-9
    assert gaps[4.0][10] > 2.0 * gaps[1.0][10] > 0.0  # more damping: slower


@pytest.mark.parametrize('args, words', [
    (([-1.0], 0.0), 'body_damping'),
    (([1.0, 2.0], 0.0), 'body_damping must be 5 numbers'),
    ((1.0, float('nan')), 'body_angular_damping'),
    ((1.0, 1.0, -0.5), 'cable_damping_ratio'),
])
def test_a_bad_damping_is_named(proto, args, words):
    uik = PoseEstimator(proto).uik
    with pytest.raises(ValueError, match=words):
        DampedPose(uik, *args)
