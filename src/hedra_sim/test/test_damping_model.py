"""estimate_node's damping model against the simulated prototype's creep to rest."""

import math

import numpy as np
import pytest

pytest.importorskip('rclpy')  # hedra_sim.closed_loop's imports
from hedra_ik.pose_estimate import DampedPose, PoseEstimator  # noqa: E402
from hedra_sim.closed_loop import twin_damping  # noqa: E402
from hedra_sim.mjcf import HedraSim  # noqa: E402
from hedra_sim.settle import settle  # noqa: E402

SPEED = 0.009  # m/s per actuator: MoveTo's default 0.3 of the calibration's 0.03 m/s
# A 12 deg bend where the bodies creep: the lowest natural frequency is 1.7 rad/s (14.7
# upright), and the simulation's damping, tuned upright, overdamps it.
SOFT = np.array([-0.00225, -0.00225, -0.0255])


def test_the_damping_model_follows_the_simulated_bodies_where_no_estimate_does():
    estimator = PoseEstimator('prototype')
    uik = estimator.uik
    model = uik.model
    sim = HedraSim(model)
    names = list(model.actuator_names)
    sim.set_rest_lengths(model.as_built_rest_lengths, dict(zip(names, uik.reference_l0)))
    sim.set_reference_pose()
    sim.tune_body_damping(1.0)  # as hedra-sim-board does
    sim.set_reference_pose()
    settle(sim, max_time=5.0)
    damping = twin_damping('prototype')
    moving = DampedPose(uik, damping['body_damping'], damping['body_angular_damping'],
                        damping['cable_damping_ratio'])
    moving.reset(uik.reference_eq)
    dt, period = 1e-3, 0.02  # physics step; joint states at 50 Hz
    steps = max(1, int(math.ceil(dt / sim.timestep - 1e-9)))
    sim.model.opt.timestep = dt / steps
    tendons = [sim.tendon_id[n] for n in names]
    ramp = float(np.max(np.abs(SOFT))) / SPEED
    along, held, behind = [], [], []
    t = 0.0
    while t < ramp + 4.0:
        l0 = uik.reference_l0 + SOFT * min(1.0, t / ramp)
        for _ in range(int(round(period / dt))):
            for i, value in zip(tendons, l0):
                sim.model.tendon_lengthspring[i, 1] = value
            sim.step(steps)
        t += period
        truth = sim.ee_pose()[0]
        rest = estimator.estimate(l0).ee_position  # where the robot will rest
        now = moving.step(l0, period)[0]
        gap = float(np.linalg.norm(now - truth))
        (along if t <= ramp else held).append(gap)
        if t >= ramp + 2.0:
            behind.append(float(np.linalg.norm(rest - truth)))
    print(f'damping model to the simulation: along the ramp <= {max(along) * 1e3:.2f} mm, '
          f'from 2 s after it {max(held[100:]) * 1e3:.3f} mm; the estimate there '
          f'{min(behind) * 1e3:.1f}-{max(behind) * 1e3:.1f} mm')
    assert min(behind) > 2e-3  # still creeping 2-4 s after the motors stopped
    assert max(held[100:]) <= 0.3e-3  # the model is with the bodies
    assert max(along) <= 3e-3
