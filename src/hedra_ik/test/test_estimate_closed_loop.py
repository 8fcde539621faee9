"""Closed loop in-process: the pose estimate follows the simulated prototype (hedra_sim)."""

import math

import numpy as np
import pytest

from hedra_ik.kinematics import rotation_angle
from hedra_ik.pose_estimate import PoseEstimator
from hedra_ik.underactuated import UnderactuatedIK

settle_api = pytest.importorskip('hedra_sim.settle', reason='hedra_sim is not importable')
mjcf = pytest.importorskip('hedra_sim.mjcf', reason='hedra_sim is not importable')


def test_estimate_follows_simulated_robot(proto):
    """
    Move the simulated robot's actuators step by step; each estimate matches the physics.

    The simulated robot is never reset: it moves dynamically from the last settled state
    (passive cables as built), and the estimator only sees the actuator rest lengths.
    """
    uik = UnderactuatedIK(proto)
    estimator = PoseEstimator(uik)
    sim = mjcf.HedraSim(proto.model)
    built = proto.model.as_built_rest_lengths
    ref = uik.reference_l0
    names = proto.model.actuator_names
    sim.set_rest_lengths(built, dict(zip(names, ref)))
    sim.set_reference_pose()
    sim.tune_body_damping(1.0)
    phase = np.array([0.0, 2.0 * math.pi / 3.0, -2.0 * math.pi / 3.0])
    for step in range(6):
        lengths = ref + 0.008 * np.sin(step * 0.9 + phase) - 0.002 * step
        sim.set_rest_lengths(None, dict(zip(names, lengths)))
        settled, _, _, _ = settle_api.settle(sim, max_time=5.0)
        assert settled
        est = estimator.estimate(lengths)
        assert est.ok, est.message
        ee_pos, ee_rot = sim.ee_pose()
        assert np.linalg.norm(ee_pos - est.ee_position) <= 2e-3
        assert rotation_angle(ee_rot.T @ est.equilibrium.ee_rotation) <= math.radians(1.0)
        positions, _ = sim.body_poses()
        assert np.abs(np.asarray(positions) - est.equilibrium.positions).max() <= 2e-3


def test_cold_estimate_follows_simulated_robot(proto):
    """
    A fresh estimator matches the simulated robot bent 30 mm along pull direction 200 deg.

    The robot moved there in 5 mm steps; the estimator (no history: e.g. estimate_node
    started late) sees only the final rest lengths. A Newton solve from the upright pose
    lands 55 mm away on another branch; the estimate follows the rest lengths from upright
    and matches the physics.
    """
    uik = UnderactuatedIK(proto)
    sim = mjcf.HedraSim(proto.model)
    names = proto.model.actuator_names
    ref = uik.reference_l0
    sim.set_rest_lengths(proto.model.as_built_rest_lengths, dict(zip(names, ref)))
    sim.set_reference_pose()
    sim.tune_body_damping(1.0)
    settle_api.settle(sim, max_time=5.0)
    pattern = -np.cos(math.radians(200.0) - np.radians([0.0, 120.0, -120.0]))
    for s_len in np.arange(0.005, 0.03 + 1e-9, 0.005):
        lengths = ref + s_len * pattern
        sim.set_rest_lengths(None, dict(zip(names, lengths)))
        settled, _, _, _ = settle_api.settle(sim, max_time=5.0)
    if not settled:
        settled, _, _, _ = settle_api.settle(sim, max_time=10.0)
    assert settled
    est = PoseEstimator(uik).estimate(lengths)
    assert est.ok, est.message
    ee_pos, ee_rot = sim.ee_pose()
    assert np.linalg.norm(ee_pos - est.ee_position) <= 2e-3
    assert rotation_angle(ee_rot.T @ est.equilibrium.ee_rotation) <= math.radians(1.0)
