"""MoveTo's decisions without ROS: goal checks, errors, a plan run's outcome, driver health."""

import math

from hedra_ik import moveto
from hedra_ik.kinematics import axis_angle_matrix, matrix_to_quat
import numpy as np
import pytest

IDENTITY = (0.0, 0.0, 0.0, 1.0)


class StraightPlan:
    """A plan's data: actuator a0 from 0.30 to 0.28 m, the end-effector 20 mm along x."""

    actuator_names = ['a0']

    def __init__(self, duration=1.0, count=11):
        self.times = np.linspace(0.0, duration, count)
        self.actuator_rest_lengths = np.linspace(0.30, 0.28, count)[:, None]
        self.ee_positions = np.stack([np.linspace(0.0, 0.02, count), np.zeros(count),
                                      np.full(count, 0.25)], axis=1)
        self.ee_quats = np.tile(IDENTITY, (count, 1))
        self.actuator_tensions = np.linspace(5.0, 7.0, count)[:, None]

    @property
    def duration(self):
        return float(self.times[-1])

    def sample(self, t):
        return {'a0': float(np.interp(t, self.times, self.actuator_rest_lengths[:, 0]))}

    def progress(self, t):
        return min(1.0, max(0.0, t / self.duration))


def request(**fields):
    values = dict(frame_id='hedra_base', position=(0.02, 0.0, 0.25),
                  orientation_xyzw=IDENTITY, mode=0)
    values.update(fields)
    return moveto.parse_request(**values)


def test_zeros_take_the_defaults_and_the_mode_constant_names_the_mode():
    req = request(mode=2)
    assert req.mode == moveto.POSITION_TILT
    assert req.position_tolerance == pytest.approx(1e-3)
    assert req.angle_tolerance == pytest.approx(math.radians(0.5))
    assert req.speed_scale == 1.0 and req.timeout == 60.0
    assert request(defaults=moveto.Defaults(speed_scale=0.3)).speed_scale == 0.3
    given = request(position_tolerance=2e-3, angle_tolerance=0.01, speed_scale=0.5,
                    timeout=9.0)
    assert (given.position_tolerance, given.angle_tolerance, given.speed_scale,
            given.timeout) == (2e-3, 0.01, 0.5, 9.0)


@pytest.mark.parametrize('fields, words', [
    (dict(position=(math.nan, 0.0, 0.25)), 'non-finite'),
    (dict(orientation_xyzw=(0.0, 0.0, 0.0, 2.0)), 'quaternion norm'),
    (dict(frame_id='world'), "'world'"),
    (dict(mode=3), 'mode must be'),
    (dict(position_tolerance=-1e-3), 'position_tolerance'),
    (dict(angle_tolerance=math.inf), 'angle_tolerance'),
    (dict(speed_scale=1.5), 'speed_scale'),
    (dict(timeout=math.nan), 'timeout'),
])
def test_a_bad_field_is_named(fields, words):
    with pytest.raises(moveto.GoalError, match=words):
        request(**fields)


def test_position_mode_ignores_the_orientation():
    req = request(mode=1, orientation_xyzw=(0.0, 0.0, 0.0, 0.0))
    assert req.orientation_xyzw is None


def test_pose_error_by_mode():
    twist = matrix_to_quat(axis_angle_matrix([0.0, 0.0, 1.0], 0.3))
    tilt = matrix_to_quat(axis_angle_matrix([1.0, 0.0, 0.0], 0.2))
    goal = (0.0, 0.0, 0.25)
    at = (0.003, 0.004, 0.25)
    assert moveto.pose_error(moveto.POSE, goal, IDENTITY, at, twist) == pytest.approx(
        (0.005, 0.3))
    assert moveto.pose_error(moveto.POSITION_TILT, goal, IDENTITY, at, twist) == \
        pytest.approx((0.005, 0.0), abs=1e-7)
    assert moveto.pose_error(moveto.POSITION_TILT, goal, IDENTITY, at, tilt)[1] == \
        pytest.approx(0.2)
    assert moveto.pose_error(moveto.POSITION, goal, None, at, tilt) == (pytest.approx(0.005),
                                                                        0.0)


def test_path_deviation_is_the_distance_to_the_polyline():
    path = [(0.0, 0.0, 0.0), (0.01, 0.0, 0.0), (0.01, 0.01, 0.0)]
    assert moveto.path_deviation(path, (0.005, 0.002, 0.0)) == pytest.approx(0.002)
    assert moveto.path_deviation(path, (0.012, 0.005, 0.0)) == pytest.approx(0.002)
    assert moveto.path_deviation(path, (-0.003, 0.0, 0.004)) == pytest.approx(0.005)
    assert moveto.path_deviation(path[:1], (0.0, 0.0, 0.001)) == pytest.approx(0.001)


def run(settings=moveto.RunSettings(settle_time=0.3, settle_timeout=2.0,
                                    estimate_timeout=0.5, max_path_deviation=0.01), **req):
    return moveto.PlanRun(StraightPlan(), request(**req), start_time=100.0, settings=settings)


def test_commands_follow_the_plan_then_hold_its_end():
    r = run()
    assert r.phase(100.5) == moveto.MOVING and r.command(100.5)['a0'] == pytest.approx(0.29)
    assert r.progress(100.5) == pytest.approx(0.5)
    assert r.phase(101.5) == moveto.SETTLING and r.command(101.5)['a0'] == pytest.approx(0.28)


def test_reached_only_after_the_path_and_settle_time_within_tolerance():
    r = run()
    t = 100.0
    while t < 101.0:  # on the goal early (in tolerance) does not count while moving
        r.observe(t, (0.0195, 0.0, 0.25), IDENTITY)
        assert r.outcome(t) == (None, '')
        t += 0.02
    r.observe(101.0, (0.0199, 0.0, 0.25), IDENTITY)
    r.observe(101.2, (0.0199, 0.0, 0.25), IDENTITY)
    assert r.outcome(101.2)[0] is None
    r.observe(101.31, (0.0201, 0.0, 0.25), IDENTITY)
    assert r.outcome(101.31)[0] == moveto.REACHED


def test_leaving_the_tolerance_restarts_the_settle_time():
    r = run()
    r.observe(101.0, (0.02, 0.0, 0.25), IDENTITY)
    r.observe(101.2, (0.0225, 0.0, 0.25), IDENTITY)  # 2.5 mm off
    r.observe(101.35, (0.02, 0.0, 0.25), IDENTITY)
    assert r.outcome(101.4)[0] is None
    assert r.outcome(101.66)[0] == moveto.REACHED


def test_not_settling_times_out_after_the_path():
    r = run()
    for k in range(160):
        r.observe(101.0 + 0.02 * k, (0.018, 0.0, 0.25), IDENTITY)  # 2 mm short
    outcome, message = r.outcome(103.1)
    assert outcome == moveto.TIMEOUT and '2.00 mm' in message


def test_the_goal_timeout_counts_from_acceptance():
    r = moveto.PlanRun(StraightPlan(), request(timeout=1.5), start_time=100.0,
                       accepted_time=99.0)
    r.observe(100.4, (0.008, 0.0, 0.25), IDENTITY)
    assert r.outcome(100.45)[0] is None
    assert r.outcome(100.5)[0] == moveto.TIMEOUT


def test_an_estimate_off_the_path_aborts():
    r = run()
    r.observe(100.3, (0.006, 0.004, 0.25), IDENTITY)
    assert r.outcome(100.3)[0] is None
    r.observe(100.32, (0.006, 0.012, 0.25), IDENTITY)
    outcome, message = r.outcome(100.32)
    assert outcome == moveto.ABORTED and 'left the planned path by 12.0 mm' in message


def test_silent_estimates_abort():
    r = run()
    r.observe(100.2, (0.004, 0.0, 0.25), IDENTITY)
    assert r.outcome(100.6)[0] is None
    outcome, message = r.outcome(100.75)
    assert outcome == moveto.ABORTED and 'no pose estimate' in message


def test_tilt_mode_reaches_with_any_twist():
    r = run(mode=2)
    twist = tuple(matrix_to_quat(axis_angle_matrix([0.0, 0.0, 1.0], 0.4)))
    r.observe(101.0, (0.02, 0.0, 0.25), twist)
    r.observe(101.31, (0.02, 0.0, 0.25), twist)
    assert r.outcome(101.31)[0] == moveto.REACHED
    pose = run(mode=0)
    pose.observe(101.0, (0.02, 0.0, 0.25), twist)
    pose.observe(101.31, (0.02, 0.0, 0.25), twist)
    assert pose.outcome(101.31)[0] is None


def test_driver_watch_names_the_first_problem():
    watch = moveto.DriverWatch(state_timeout=0.5)
    assert 'no joint states' in watch.problem(0.0)
    watch.joint_state(0.0)
    assert 'no board status' in watch.problem(0.0)
    watch.board_status(0.0, True, 'IDLE')
    assert watch.problem(0.1) == 'driver is IDLE (motors disabled)'
    watch.board_status(0.1, True, 'ENABLED')
    assert watch.problem(0.2) == ''
    watch.estop_pressed(True)
    assert watch.problem(0.2) == 'e-stop pressed'
    watch.estop_pressed(False)
    watch.board_status(0.2, True, 'FAULT', 'a1 overcurrent')
    assert watch.problem(0.2) == 'driver is FAULT: a1 overcurrent'
    watch.board_status(0.3, False, 'DISCONNECTED')
    assert 'link lost' in watch.problem(0.3)
    watch.board_status(0.4, True, 'ENABLED')
    assert 'no joint states for 0.60 s' in watch.problem(0.6)


def test_plan_prediction_interpolates():
    tension, position, quat = moveto.plan_prediction(StraightPlan(), 0.25)
    assert tension == [pytest.approx(5.5)]
    assert position == pytest.approx([0.005, 0.0, 0.25])
    assert quat == list(IDENTITY)
    assert moveto.plan_prediction(StraightPlan(), 5.0)[1] == pytest.approx([0.02, 0.0, 0.25])


def test_reached_waits_until_the_measured_tensions_match_the_estimate():
    """The estimate is where the robot will rest; tensions off it: the bodies still move."""
    settings = moveto.RunSettings(settle_time=0.3, settle_timeout=2.0, estimate_timeout=0.5,
                                  max_path_deviation=0.01, tension_tolerance=0.5)
    r = run(settings)
    t = 101.0
    while t < 102.0:  # the pose estimate on the goal, the tensions 2 N off it
        r.observe(t, (0.02, 0.0, 0.25), IDENTITY)
        r.observe_residual(t, [0.1, -2.0])
        assert r.outcome(t) == (None, '')
        t += 0.02
    r.observe_residual(t, [0.3, -0.4])  # at rest
    r.observe(t, (0.02, 0.0, 0.25), IDENTITY)
    assert r.outcome(t + 0.29)[0] is None
    r.observe(t + 0.31, (0.02, 0.0, 0.25), IDENTITY)
    assert r.outcome(t + 0.31)[0] == moveto.REACHED


def test_tensions_that_never_match_time_out_and_say_so():
    settings = moveto.RunSettings(settle_time=0.3, settle_timeout=2.0, estimate_timeout=0.5,
                                  max_path_deviation=0.01, tension_tolerance=0.5)
    r = run(settings)
    for k in range(160):
        r.observe(101.0 + 0.02 * k, (0.02, 0.0, 0.25), IDENTITY)
        r.observe_residual(101.0 + 0.02 * k, [1.25, 0.0])
    outcome, message = r.outcome(103.1)
    assert outcome == moveto.TIMEOUT and 'not at rest' in message and '1.25 N' in message


def test_tensions_are_not_judged_with_a_zero_tolerance():
    r = run()
    r.observe_residual(101.0, [5.0])
    r.observe(101.0, (0.02, 0.0, 0.25), IDENTITY)
    r.observe(101.31, (0.02, 0.0, 0.25), IDENTITY)
    assert r.outcome(101.31)[0] == moveto.REACHED


def test_settling_corrects_the_commands_until_the_encoders_reach_the_end():
    """A loaded cable held 0.4 mm short: the command moves past the end until it is not."""
    settings = moveto.RunSettings(settle_time=0.3, settle_timeout=2.0, estimate_timeout=0.5,
                                  max_path_deviation=0.01, settle_gain=2.0,
                                  max_settle_correction=0.002)
    r = run(settings)
    r.observe_lengths(100.5, {'a0': 0.2904})  # moving: no correction
    assert r.command(100.6)['a0'] == pytest.approx(0.288)
    measured, t = 0.2804, 101.0
    for _ in range(100):  # the motor stays 0.4 mm behind its command
        r.observe_lengths(t, {'a0': measured})
        measured = r.command(t)['a0'] + 0.0004
        t += 0.02
    assert measured == pytest.approx(0.28, abs=2e-5)
    assert r.correction['a0'] == pytest.approx(-0.0004, abs=2e-5)
    for _ in range(500):  # an encoder that never follows: the correction stays bounded
        r.observe_lengths(t, {'a0': 0.29})
        t += 0.02
    assert r.command(t)['a0'] == pytest.approx(0.28 - 0.002)


def test_reached_waits_for_the_damping_model_once_it_is_fed():
    """The estimate is on the goal; the modelled bodies 3 mm short creep in: not yet."""
    r = run()
    t = 101.0
    for k in range(50):
        r.observe(t, (0.02, 0.0, 0.25), IDENTITY)
        r.observe_moving(t, (0.017 + 2e-5 * k, 0.0, 0.25), IDENTITY)
        assert r.outcome(t) == (None, '')
        t += 0.02
    r.observe_moving(t, (0.0195, 0.0, 0.25), IDENTITY)  # within 1 mm
    r.observe(t, (0.02, 0.0, 0.25), IDENTITY)
    assert r.outcome(t + 0.29)[0] is None
    r.observe(t + 0.31, (0.02, 0.0, 0.25), IDENTITY)
    assert r.outcome(t + 0.31)[0] == moveto.REACHED


def test_bodies_that_never_arrive_time_out_and_say_so():
    r = run()
    for k in range(160):
        r.observe(101.0 + 0.02 * k, (0.02, 0.0, 0.25), IDENTITY)
        r.observe_moving(101.0 + 0.02 * k, (0.015, 0.0, 0.25), IDENTITY)
    outcome, message = r.outcome(103.1)
    assert outcome == moveto.TIMEOUT and 'damping model' in message and '5.00 mm' in message


def test_settling_does_not_integrate_while_the_motors_catch_up():
    """A motor 1 mm behind, still moving: its lag, not a droop; nothing is wound up."""
    settings = moveto.RunSettings(settle_time=0.3, settle_timeout=2.0, estimate_timeout=0.5,
                                  max_path_deviation=0.01, settle_gain=2.0,
                                  max_settle_correction=0.002)
    r = run(settings)
    t = 101.0
    for k in range(20):  # catching up at 5 mm/s
        r.observe_lengths(t, {'a0': 0.281 - 5e-3 * 0.02 * k}, {'a0': -5e-3})
        t += 0.02
    assert r.correction['a0'] == 0.0
    for k in range(50):  # then held 0.4 mm short, still (reading +-one step): corrected
        r.observe_lengths(t, {'a0': 0.2804}, {'a0': 1.57e-4 * (-1) ** k})
        t += 0.02
    assert r.correction['a0'] < -1e-4
