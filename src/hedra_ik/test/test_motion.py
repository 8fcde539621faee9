"""Motion planner core: paths along the branch of equilibria, checked and timed."""

import math

import numpy as np
import pytest

from hedra_ik import kinematics
from hedra_ik.ik_interface import solver_for
from hedra_ik.motion import (MotionGoal, MotionPlanner, MotionSettings, POSE, POSITION,
                             POSITION_TILT)

SPEED = 0.01  # m/s of rest length per actuator
ANGLES = np.radians([0.0, 120.0, -120.0])


@pytest.fixture(scope='module')
def uik():
    """Return the prototype's IK (underactuated) with its reach atlas built."""
    return solver_for('prototype').warm_up()


@pytest.fixture()
def planner(uik):
    """Return a new motion planner; its path memory starts upright."""
    speeds = {a: SPEED for a in uik.model.actuator_names}
    return MotionPlanner(uik, MotionSettings.for_model(uik.model, speeds))


def _ramp(uik, target, step=0.0005, max_jump=None):
    """Return the equilibrium a slow straight ramp of rest lengths from upright reaches."""
    eq, l0 = uik.reference_eq, uik.reference_l0
    count = int(math.ceil(np.max(np.abs(target - l0)) / step))
    for k in range(1, count + 1):
        new = uik.reference_l0 + (target - uik.reference_l0) * (k / count)
        last, eq = eq, uik.fs.solve_vectors(uik.passive_l0, new, uik.fs.predict(eq, l0, new))
        if max_jump is not None:  # the ramp itself never snaps
            assert np.linalg.norm(eq.ee_position - last.ee_position) < max_jump
        l0 = new
    return eq


def _named(uik, values):
    return {a: float(v) for a, v in zip(uik.model.actuator_names, values)}


def _check_plan(planner, plan):
    """Assert what every OK plan promises: timing, speeds, stable and taut waypoints."""
    uik, s = planner.solver, planner.settings
    assert plan.code == 'OK', plan.message
    k = len(plan.times)
    assert k >= 2 and plan.times[0] == 0.0 and np.all(np.diff(plan.times) > 0.0)
    assert plan.actuator_rest_lengths.shape == (k, 3) and plan.ee_positions.shape == (k, 3)
    rates = np.abs(np.diff(plan.actuator_rest_lengths, axis=0)) / np.diff(plan.times)[:, None]
    assert rates.max() <= SPEED * s.speed_scale * (1.0 + 1e-9)
    assert plan.actuator_tensions[1:].min() >= s.min_actuator_tension
    steps = np.linalg.norm(np.diff(plan.ee_positions, axis=0), axis=1)
    assert steps.max() < 0.02  # no snap between consecutive waypoints
    # every waypoint, solved again from its predecessor, is the same stable equilibrium
    eq = uik.reference_eq
    for j in range(k):
        l0 = plan.actuator_rest_lengths[j]
        eq = uik.fs.solve_vectors(uik.passive_l0, l0, eq)
        assert np.linalg.norm(eq.ee_position - plan.ee_positions[j]) <= 1e-6
        if j:
            assert uik.fs.holds_under_perturbation(uik.passive_l0, l0, eq, s.perturbation)
    assert plan.sample(0.0) == _named(uik, plan.actuator_rest_lengths[0])
    assert plan.sample(plan.duration + 1.0) == _named(uik, plan.actuator_rest_lengths[-1])
    assert plan.progress(0.0) == 0.0 and plan.progress(plan.duration) == 1.0
    mid = [plan.progress(t) for t in np.linspace(0.0, plan.duration, 7)]
    assert all(b >= a for a, b in zip(mid, mid[1:]))


def test_large_tilt_path_keeps_the_branch_a_step_leaves(uik, planner):
    """
    A 58 deg tilt goal: the plan ends on the goal's equilibrium.

    The same rest lengths sent as one step from upright settle on another branch, far away.
    """
    target = uik.reference_l0 - 0.04 * np.cos(ANGLES) - 0.004
    goal_eq = _ramp(uik, target, max_jump=0.004)
    assert kinematics.rotation_angle(goal_eq.ee_rotation) > math.radians(40.0)
    goal = MotionGoal(tuple(goal_eq.ee_position), tuple(goal_eq.ee_quat), POSE)
    plan = planner.plan(_named(uik, uik.reference_l0), goal)
    _check_plan(planner, plan)
    assert np.linalg.norm(plan.ee_positions[-1] - goal_eq.ee_position) <= 1e-3
    step = uik.fs.solve_vectors(uik.passive_l0, plan.actuator_rest_lengths[-1],
                                uik.ik.reference.config)
    assert np.linalg.norm(step.ee_position - goal_eq.ee_position) > 0.05
    # time: the slowest actuator at its speed over its whole change
    change = np.abs(plan.actuator_rest_lengths[-1] - plan.actuator_rest_lengths[0]).max()
    assert plan.duration == pytest.approx(change / SPEED, rel=0.05)


def test_speed_scale_slows_the_same_path(uik, planner):
    target = uik.reference_l0 - 0.01 * np.cos(math.radians(100.0) - ANGLES) - 0.004
    eq = _ramp(uik, target)
    goal = MotionGoal(tuple(eq.ee_position), None, POSITION)
    start = _named(uik, uik.reference_l0)
    full = planner.plan(start, goal)
    planner.reset()
    half = planner.plan(start, goal, speed_scale=0.5)
    _check_plan(planner, full)
    assert half.duration == pytest.approx(2.0 * full.duration, rel=1e-9)


def test_upright_contraction_goal_in_each_mode(uik, planner):
    """(0, 0, 0.25) with identity: position and position_tilt are OK, pose is not (twist)."""
    start = _named(uik, uik.reference_l0)
    for mode in (POSITION, POSITION_TILT):
        planner.reset()
        plan = planner.plan(start, MotionGoal((0.0, 0.0, 0.25), (0.0, 0.0, 0.0, 1.0), mode))
        _check_plan(planner, plan)
        assert np.linalg.norm(plan.ee_positions[-1] - [0.0, 0.0, 0.25]) <= 1e-3
    planner.reset()
    plan = planner.plan(start, MotionGoal((0.0, 0.0, 0.25), (0.0, 0.0, 0.0, 1.0), POSE))
    assert plan.code == 'UNREACHABLE' and 'twist' in plan.message
    assert plan.nearest_pose is not None
    _assert_no_motion(plan)


def _assert_no_motion(plan):
    assert len(plan.times) == 0 and plan.actuator_rest_lengths.shape[0] == 0
    assert plan.duration == 0.0
    with pytest.raises(ValueError):
        plan.sample(0.0)


def test_unreachable_and_invalid_goals_hold_no_motion(uik, planner):
    start = _named(uik, uik.reference_l0)
    far = planner.plan(start, MotionGoal((0.0, 0.0, 0.6), None, POSITION))
    assert far.code == 'UNREACHABLE' and far.nearest_pose is not None
    _assert_no_motion(far)
    for goal in (MotionGoal((0.0, float('nan'), 0.2), None, POSITION),
                 MotionGoal((0.0, 0.0, 0.25), (0.0, 0.0, 0.0, 0.5), POSE),
                 MotionGoal((0.0, 0.0, 0.25), (0.0, 0.0, 0.0, 1.0), POSE, frame_id='map'),
                 MotionGoal((0.0, 0.0, 0.25), None, POSE),
                 MotionGoal((0.0, 0.0, 0.25), None, 'sideways'),
                 MotionGoal((0.0, 0.0, 0.25), None, POSITION, position_tolerance=-1.0)):
        plan = planner.plan(start, goal)
        assert plan.code == 'INVALID_GOAL', (goal, plan.message)
        _assert_no_motion(plan)
    bad_start = dict(start, a1=float('inf'))
    assert planner.plan(bad_start, MotionGoal((0.0, 0.0, 0.25))).code == 'INVALID_GOAL'
    assert planner.plan(start, MotionGoal((0.0, 0.0, 0.25)), speed_scale=0.0).code == \
        'INVALID_GOAL'


def test_plan_to_actuators_refuses_a_slack_path(uik, planner):
    start = _named(uik, uik.reference_l0)
    home = planner.plan_to_actuators(start, _named(uik, uik.reference_l0 - 0.004))
    _check_plan(planner, home)
    planner.reset()
    slack = planner.plan_to_actuators(start, _named(uik, uik.reference_l0 + [0.02, 0, 0]))
    assert slack.code == 'INFEASIBLE' and 'a0' in slack.message
    _assert_no_motion(slack)


def test_a_path_to_equilibria_that_do_not_hold_is_refused(uik):
    """
    Waypoints that a 0.1 mm nudge topples are refused even when every actuator is taut.

    Lengthening all three actuators from upright slackens them together; with the minimum
    tension out of the way (1 uN) only the nudge check stands between the planner and the
    last equilibria before the fold (tensions below 3 mN), which do not hold.
    """
    speeds = {a: SPEED for a in uik.model.actuator_names}
    planner = MotionPlanner(uik, MotionSettings.for_model(uik.model, speeds,
                                                          min_actuator_tension=1e-6))
    start = _named(uik, uik.reference_l0)
    near = planner.plan_to_actuators(start, _named(uik, np.full(3, 0.3123)))
    _check_plan(planner, near)
    planner.reset()
    over = planner.plan_to_actuators(start, _named(uik, np.full(3, 0.31236)))
    assert over.code == 'INFEASIBLE' and 'does not hold' in over.message, over.message
    _assert_no_motion(over)


def test_no_plan_leaves_the_travel_limits(uik):
    """
    A goal whose equilibrium needs more cable than the drive train winds is UNREACHABLE.

    The driver would clamp such a command, leaving the planned branch on the way.
    """
    speeds = {a: SPEED for a in uik.model.actuator_names}
    target = uik.reference_l0 - 0.03 * np.cos(ANGLES) - 0.004  # a1, a2 pay out 11 mm
    eq = _ramp(uik, target)
    goal = MotionGoal(tuple(eq.ee_position), None, POSITION)
    start = _named(uik, uik.reference_l0)
    free = MotionPlanner(uik, MotionSettings.for_model(uik.model, speeds)).plan(start, goal)
    longest = free.actuator_rest_lengths.max(axis=0)
    assert free.code == 'OK' and longest.max() > uik.reference_l0.max() + 0.005
    # travel ending 2 mm short of what the goal needs on the actuator that pays out most
    j = int(np.argmax(longest - uik.reference_l0))
    name = uik.model.actuator_names[j]
    travel = {a: (0.2, 0.4) for a in uik.model.actuator_names}
    travel[name] = (0.2, float(longest[j]) - 0.002)
    bounded = MotionPlanner(uik, MotionSettings.for_model(uik.model, speeds, travel=travel))
    plan = bounded.plan(start, goal)
    assert plan.code == 'UNREACHABLE' and name in plan.message and 'travel' in plan.message
    _assert_no_motion(plan)
    # with room for the whole path, the same goal is planned and stays inside
    travel[name] = (0.2, float(longest[j]) + 0.002)
    roomy = MotionPlanner(uik, MotionSettings.for_model(uik.model, speeds, travel=travel))
    plan = roomy.plan(start, goal)
    _check_plan(roomy, plan)
    assert plan.actuator_rest_lengths[:, j].max() <= travel[name][1]
    with pytest.raises(ValueError, match='travel'):
        MotionPlanner(uik, MotionSettings.for_model(uik.model, speeds, travel={'a0': (0.3, 0.2)}))


def test_settings_are_checked(uik):
    speeds = {a: SPEED for a in uik.model.actuator_names}
    with pytest.raises(ValueError, match='a2'):
        MotionPlanner(uik, MotionSettings(2.0, {'a0': 0.01, 'a1': 0.01}))
    with pytest.raises(ValueError, match='speed_scale'):
        MotionPlanner(uik, MotionSettings(2.0, speeds, speed_scale=1.5))


def test_paper_sim_waypoints_from_the_force_density_ik():
    ik = solver_for('paper_sim')
    names = ik.model.actuator_names
    planner = MotionPlanner(ik, MotionSettings.for_model(ik.model, {a: SPEED for a in names}))
    start = dict(zip(names, ik.reference.statics.actuator_rest_lengths.tolist()))
    bent = ik.solve_shape(math.radians(40.0), 0.5)
    goal = MotionGoal(tuple(bent.config.ee_position),
                      tuple(kinematics.matrix_to_quat(bent.config.ee_rotation)), POSE)
    plan = planner.plan(start, goal)
    assert plan.code == 'OK', plan.message
    assert plan.cable_rest_lengths.shape == (len(plan.times), ik.model.n_cables)
    assert np.linalg.norm(plan.ee_positions[-1] - bent.config.ee_position) <= 1e-3
    assert np.linalg.norm(np.diff(plan.ee_positions, axis=0), axis=1).max() <= 0.011
    cables = plan.sample_cables(plan.duration)
    assert cables == pytest.approx(dict(zip(ik.model.cable_names,
                                            plan.cable_rest_lengths[-1].tolist())))


def test_paper_sim_path_within_the_travel_limits():
    """A force-density path whose waypoints need more cable than the travel is refused."""
    ik = solver_for('paper_sim')
    names = ik.model.actuator_names
    speeds = {a: SPEED for a in names}
    start = dict(zip(names, ik.reference.statics.actuator_rest_lengths.tolist()))
    bent = ik.solve_shape(math.radians(40.0), 0.5)
    goal = MotionGoal(tuple(bent.config.ee_position),
                      tuple(kinematics.matrix_to_quat(bent.config.ee_rotation)), POSE)
    free = MotionPlanner(ik, MotionSettings.for_model(ik.model, speeds)).plan(start, goal)
    assert free.code == 'OK', free.message
    rows = free.actuator_rest_lengths
    # the actuator that pays out most on the way, beyond both its start and its goal
    over = rows.max(axis=0) - np.maximum(rows[0], rows[-1])
    j = int(np.argmax(over))
    assert over[j] > 5e-4
    travel = {names[j]: (0.01, float(max(rows[0, j], rows[-1, j])) + 0.5 * over[j])}
    bounded = MotionPlanner(ik, MotionSettings.for_model(ik.model, speeds, travel=travel))
    plan = bounded.plan(start, goal)
    assert plan.code == 'INFEASIBLE' and names[j] in plan.message and 'travel' in plan.message
    _assert_no_motion(plan)
