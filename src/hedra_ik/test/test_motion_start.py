"""Motion planner: where a plan starts (the robot's branch) and what counts as a snap."""

import math

import numpy as np
import pytest

from hedra_ik.ik_interface import solver_for
from hedra_ik.motion import MotionGoal, MotionPlanner, MotionSettings, POSE

SPEED = 0.01  # m/s of rest length per actuator
ANGLES = np.radians([0.0, 120.0, -120.0])


@pytest.fixture(scope='module')
def uik():
    """Return the prototype's IK (underactuated) with its reach atlas built."""
    return solver_for('prototype').warm_up()


def _planner(uik):
    speeds = {a: SPEED for a in uik.model.actuator_names}
    return MotionPlanner(uik, MotionSettings.for_model(uik.model, speeds))


def _named(uik, values):
    return {a: float(v) for a, v in zip(uik.model.actuator_names, values)}


def _ramp(uik, target, step=0.0002):
    """Return the equilibrium a slow straight ramp of rest lengths from upright reaches."""
    eq, l0 = uik.reference_eq, uik.reference_l0
    count = int(math.ceil(np.max(np.abs(target - l0)) / step))
    for k in range(1, count + 1):
        new = uik.reference_l0 + (target - uik.reference_l0) * (k / count)
        last, eq = eq, uik.fs.solve_vectors(uik.passive_l0, new, uik.fs.predict(eq, l0, new))
        assert np.linalg.norm(eq.ee_position - last.ee_position) < 2e-3  # it never snaps
        l0 = new
    return eq


def _goal(eq):
    return MotionGoal(tuple(eq.ee_position), tuple(eq.ee_quat), POSE)


def test_a_fast_but_continuous_bend_is_not_a_snap_through(uik):
    """
    Two actuators paid out 22.5 mm, one wound in 45 mm: the straight line from upright.

    Along it the end-effector moves up to 8 mm per mm of rest length, faster than the
    linear prediction of the planner's smallest step foresees; it is still one branch (a
    ramp in 0.2 mm steps never jumps), so the plan from upright (the measured home) is OK.
    """
    target = uik.reference_l0 + np.array([0.0225, 0.0225, -0.045])
    goal_eq = _ramp(uik, target)
    for home in (uik.reference_l0, np.full(3, 0.2856)):  # the model's and the encoders'
        plan = _planner(uik).plan(_named(uik, home), _goal(goal_eq))
        assert plan.code == 'OK', plan.message
        assert np.linalg.norm(plan.ee_positions[-1] - goal_eq.ee_position) <= 1e-3
        steps = np.linalg.norm(np.diff(plan.ee_positions, axis=0), axis=1)
        assert steps.max() <= 0.006  # max_ee_step 5 mm, and no jump


def test_the_start_pose_chooses_the_branch_the_robot_is_on(uik):
    """
    A start pose on the other of two equilibria at the same rest lengths starts the plan there.

    The rest lengths of a 58 deg bend (reached on a slow ramp) also hold the equilibrium a
    step from upright settles on, far away. The planner's last path ends on the first.
    """
    target = uik.reference_l0 - 0.04 * np.cos(ANGLES) - 0.004
    bent = _ramp(uik, target)
    other = uik.fs.solve_vectors(uik.passive_l0, target, uik.ik.reference.config)
    assert np.linalg.norm(other.ee_position - bent.ee_position) > 0.05
    planner = _planner(uik)
    first = planner.plan(_named(uik, uik.reference_l0), _goal(bent))
    assert first.code == 'OK', first.message
    start = _named(uik, target)
    # no pose: the last path's branch
    plan = planner.plan(start, _goal(bent))
    assert plan.code == 'OK', plan.message
    assert np.linalg.norm(plan.ee_positions[0] - bent.ee_position) <= 1e-4
    # the pose estimate of the other equilibrium: the plan starts there
    plan = planner.plan(start, _goal(other), start_pose=(other.ee_position, other.ee_quat))
    assert plan.code == 'OK', plan.message
    assert np.linalg.norm(plan.ee_positions[0] - other.ee_position) <= 1e-4
    assert np.linalg.norm(plan.ee_positions[-1] - other.ee_position) <= 1e-3
