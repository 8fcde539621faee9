"""
MoveTo without ROS: the goal's fields checked, errors to a goal, and one plan run to its end.

:mod:`hedra_ik.motion_node` is the ROS wrapper; this module holds what it decides.

- :func:`parse_request` turns the fields of a MoveTo goal into a :class:`MoveRequest` (zeros
  replaced by the server's defaults) or raises :class:`GoalError` naming the bad field.
- :func:`pose_error` measures an end-effector pose against a goal as the mode asks:
  ``pose`` the rotation angle between the orientations, ``position_tilt`` the angle between
  the z axes (the twist is free), ``position`` no angle at all.
- :class:`PlanRun` follows one plan (a :class:`hedra_ik.motion.MotionPlan` with code OK)
  from its start: the actuator rest lengths to command at a time, the phase (moving while
  the plan's time runs, then settling on its last waypoint), and the outcome judged on the
  pose estimates it is fed: REACHED once every estimate for ``settle_time`` lies within the
  goal's tolerances, TIMEOUT at the goal's timeout or when the settling takes longer than
  ``settle_timeout``, ABORTED when the estimates stop or leave the planned path (a branch
  jump: the robot is not where the plan goes).

The pose estimate is the forward statics of the encoders: it says where the robot will be
once it is at rest, not whether it is. The bodies lag the motors (on the simulated
prototype a 42 deg bend ends ~2 s after its motors, 65 mm short of the estimate), and the
cables show it: their measured tensions differ from the estimate's until the robot has
settled. With ``tension_tolerance`` > 0 a run is fed those differences
(:meth:`PlanRun.observe_residual`, estimate_node's ``/hedra/estimate_residual``) and is
REACHED only while every one of them is within it, too. And where the bodies creep to rest
so slowly that no tension shows it (a soft pose: on the simulated prototype ~1 mm per
0.01 N, below the motor currents' resolution), a damping model of the bodies tells where
they are now (estimate_node's ``/hedra/ee_pose_moving``): once a run has been fed such poses
(:meth:`PlanRun.observe_moving`), REACHED also needs the newest one within the tolerances.
"""

from dataclasses import dataclass
import math

from hedra_ik.kinematics import quat_to_matrix, rotation_angle
from hedra_ik.solver import BASE_FRAME, check_goal
import numpy as np

POSE, POSITION, POSITION_TILT = 'pose', 'position', 'position_tilt'  # hedra_ik.motion's modes
MODES = (POSE, POSITION, POSITION_TILT)  # index = the MoveTo goal's MODE_* constant
REACHED, UNREACHABLE, INVALID_GOAL, ABORTED, CANCELED, TIMEOUT = (
    'REACHED', 'UNREACHABLE', 'INVALID_GOAL', 'ABORTED', 'CANCELED', 'TIMEOUT')
OUTCOMES = (REACHED, UNREACHABLE, INVALID_GOAL, ABORTED, CANCELED, TIMEOUT)  # = result codes
PLANNING, MOVING, SETTLING = 'planning', 'moving', 'settling'
PHASES = (PLANNING, MOVING, SETTLING)  # index = the feedback's PHASE_* constant


class GoalError(ValueError):
    """A MoveTo goal that cannot be planned; the message names the field and its value."""


@dataclass(frozen=True)
class Defaults:
    """What a zero in a goal's field stands for (the server's parameters)."""

    position_tolerance: float = 1e-3           # m
    angle_tolerance: float = math.radians(0.5)  # rad
    timeout: float = 60.0                       # s
    speed_scale: float = 1.0                    # fraction of the cable speeds


@dataclass(frozen=True)
class MoveRequest:
    """A checked MoveTo goal, defaults filled in."""

    position: tuple                 # m, hedra_base
    orientation_xyzw: tuple         # unit quaternion; None for mode position
    mode: str                       # one of MODES
    position_tolerance: float       # m
    angle_tolerance: float          # rad
    speed_scale: float              # 0 < s <= 1
    timeout: float                  # s


def _number(name, value, low=0.0, high=math.inf):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise GoalError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(value) or not low <= value <= high:
        raise GoalError(f'{name} must be within [{low:g}, {high:g}], got {value!r}')
    return value


def parse_request(frame_id, position, orientation_xyzw, mode, position_tolerance=0.0,
                  angle_tolerance=0.0, speed_scale=0.0, timeout=0.0, defaults=Defaults()):
    """
    Check a MoveTo goal's fields and fill in the defaults.

    :param mode: the goal's ``MODE_*`` value (index into :data:`MODES`) or a mode name
    :raises GoalError: on a wrong frame, a non-finite position, a bad quaternion (not for
        mode position), an unknown mode, a negative or non-finite tolerance or timeout, or a
        speed scale outside [0, 1]
    """
    if isinstance(mode, str):
        if mode not in MODES:
            raise GoalError(f'mode must be one of {", ".join(MODES)}, got {mode!r}')
    elif isinstance(mode, int) and 0 <= mode < len(MODES):
        mode = MODES[mode]
    else:
        raise GoalError(f'mode must be 0 (pose), 1 (position) or 2 (position_tilt), '
                        f'got {mode!r}')
    if frame_id != BASE_FRAME:
        raise GoalError(f'target frame_id {frame_id!r} is not {BASE_FRAME!r}')
    orientation = None if mode == POSITION else orientation_xyzw
    pos, quat, err = check_goal(frame_id, position, orientation)
    if err:
        raise GoalError(f'target: {err}')
    pos_tol = _number('position_tolerance', position_tolerance)
    ang_tol = _number('angle_tolerance', angle_tolerance, high=math.pi)
    scale = _number('speed_scale', speed_scale, high=1.0)
    limit = _number('timeout', timeout)
    return MoveRequest(
        position=tuple(float(v) for v in pos),
        orientation_xyzw=None if quat is None else tuple(float(v) for v in quat),
        mode=mode,
        position_tolerance=pos_tol or defaults.position_tolerance,
        angle_tolerance=ang_tol or defaults.angle_tolerance,
        speed_scale=scale or defaults.speed_scale,
        timeout=limit or defaults.timeout)


def pose_error(mode, goal_position, goal_quat, position, quat):
    """
    Return (distance m, angle rad) of a pose to a goal, the angle as ``mode`` defines it.

    :param goal_quat: ``[x, y, z, w]``; ignored (may be None) for mode position
    """
    offset = np.asarray(position, float) - np.asarray(goal_position, float)
    distance = float(np.linalg.norm(offset))
    if mode == POSITION:
        return distance, 0.0
    rot, goal_rot = quat_to_matrix(quat), quat_to_matrix(goal_quat)
    if mode == POSE:
        return distance, rotation_angle(rot.T @ goal_rot)
    cos = float(np.dot(rot[:, 2], goal_rot[:, 2]))
    return distance, math.acos(max(-1.0, min(1.0, cos)))


def path_deviation(path_positions, position):
    """Return the distance (m) from ``position`` to the polyline through ``path_positions``."""
    points = np.asarray(path_positions, dtype=float).reshape(-1, 3)
    p = np.asarray(position, dtype=float)
    if len(points) == 1:
        return float(np.linalg.norm(p - points[0]))
    a, b = points[:-1], points[1:]
    ab = b - a
    length2 = np.einsum('ij,ij->i', ab, ab)
    t = np.einsum('ij,ij->i', p - a, ab) / np.where(length2 > 0.0, length2, 1.0)
    nearest = a + np.clip(t, 0.0, 1.0)[:, None] * ab
    return float(np.min(np.linalg.norm(nearest - p, axis=1)))


@dataclass(frozen=True)
class RunSettings:
    """How a plan run judges arrival (the server's parameters)."""

    settle_time: float = 0.3          # s every estimate must stay within the tolerances
    settle_timeout: float = 5.0       # s after the path's end before it counts as TIMEOUT
    estimate_timeout: float = 1.0     # s without a pose estimate before ABORTED
    max_path_deviation: float = 0.01  # m from the planned end-effector path before ABORTED
    tension_tolerance: float = 0.0    # N, largest |measured - estimated| actuator tension
    #                                   while settling (0: tensions are not judged)
    settle_gain: float = 0.0          # 1/s, integral correction of the end's commands by
    #                                   the encoders' error while settling (0: none)
    max_settle_correction: float = 0.002  # m, bound of that correction per actuator
    still_speed: float = 5e-4         # m/s: it integrates only while every actuator is
    #                                   slower (caught up with the end, not lagging behind;
    #                                   above the speed's resolution, 0.16 mm/s simulated)


class PlanRun:
    """
    One plan followed from ``start_time`` to its outcome (see the module docstring).

    Times are seconds of one monotonic clock, the caller's. The plan needs ``duration``,
    ``sample(t)``, ``progress(t)``, ``ee_positions`` and ``actuator_names``.
    """

    def __init__(self, plan, request, start_time, settings=RunSettings(),
                 accepted_time=None):
        """
        Start following ``plan`` for ``request`` at ``start_time``.

        :param accepted_time: when the goal was accepted (its timeout counts from there;
            default ``start_time``)
        """
        self.plan = plan
        self.request = request
        self.start_time = float(start_time)
        self.accepted_time = self.start_time if accepted_time is None else float(accepted_time)
        self.settings = settings
        self.end_time = self.start_time + float(plan.duration)
        self.last_estimate_time = self.start_time  # the plan started from a fresh state
        self.last_error = None     # (m, rad) of the newest estimate
        self.last_pose = None      # (position, quat) of the newest estimate
        self.worst_deviation = 0.0  # m, largest distance of an estimate from the path
        self.last_residual = None  # N, largest |measured - estimated tension| of the newest
        self.last_moving_error = None  # (m, rad) of the newest damping-model pose
        self._moving_inside = True  # no damping-model pose yet: not judged
        self._within_since = None
        self._pose_inside = False
        self.correction = {name: 0.0 for name in plan.actuator_names}  # m, added while settling
        self._lengths_time = None

    def elapsed(self, now):
        """Return the plan's time at ``now`` (0 at its start, may exceed its duration)."""
        return max(0.0, now - self.start_time)

    def phase(self, now):
        """Return MOVING while the plan's time runs, then SETTLING."""
        return MOVING if now < self.end_time else SETTLING

    def command(self, now):
        """
        Return ``{actuator: rest length m}`` to command at ``now`` (the end once done).

        While settling, the end plus :attr:`correction` (see :meth:`observe_lengths`).
        """
        lengths = self.plan.sample(self.elapsed(now))
        if now < self.end_time:
            return lengths
        return {name: value + self.correction.get(name, 0.0) for name, value in lengths.items()}

    def observe_lengths(self, now, lengths, speeds=None):
        """
        Take the encoders' rest lengths ``{actuator: m}`` (and speeds, m/s) received at ``now``.

        While settling, with ``settle_gain`` > 0, the correction of each actuator's command
        integrates the end's rest length minus the measured one (bounded by
        ``max_settle_correction``): a position loop that holds a loaded cable short of its
        target (a proportional one does) still brings the encoders, and so the estimate, to
        the plan's end. Only while every actuator is slower than ``still_speed``: a motor
        still catching up with the end is its loop's lag, not its droop, and integrating it
        winds the correction up into an overshoot (0.5 mm seen, enough to snap a pose near a
        fold).
        """
        cfg = self.settings
        last, self._lengths_time = self._lengths_time, now
        if cfg.settle_gain <= 0.0 or now < self.end_time or last is None:
            return
        if speeds is not None and any(abs(float(v)) >= cfg.still_speed
                                      for v in speeds.values()):
            return
        dt = min(max(0.0, now - last), 0.1)
        end = self.plan.sample(self.plan.duration)
        bound = cfg.max_settle_correction
        for name, target in end.items():
            if name in lengths:
                value = self.correction[name] + cfg.settle_gain * (target - lengths[name]) * dt
                self.correction[name] = min(bound, max(-bound, value))

    def progress(self, now):
        """Return the fraction of the path done, 0..1."""
        return float(self.plan.progress(self.elapsed(now)))

    def observe(self, now, position, quat):
        """Take one pose estimate received at ``now``; return its (distance, angle) error."""
        req = self.request
        self.last_estimate_time = now
        self.last_pose = (np.asarray(position, float), np.asarray(quat, float))
        self.last_error = pose_error(req.mode, req.position, req.orientation_xyzw, position,
                                     quat)
        self.worst_deviation = max(self.worst_deviation,
                                   path_deviation(self.plan.ee_positions, position))
        self._pose_inside = (self.last_error[0] <= req.position_tolerance and
                             self.last_error[1] <= req.angle_tolerance)
        self._judge(now)
        return self.last_error

    def observe_moving(self, now, position, quat):
        """
        Take one pose of the damping model (where the bodies are now) received at ``now``.

        From the first one on, REACHED also needs the newest within the goal's tolerances.
        """
        req = self.request
        self.last_moving_error = pose_error(req.mode, req.position, req.orientation_xyzw,
                                            position, quat)
        self._moving_inside = (self.last_moving_error[0] <= req.position_tolerance and
                               self.last_moving_error[1] <= req.angle_tolerance)
        self._judge(now)
        return self.last_moving_error

    def observe_residual(self, now, residuals):
        """
        Take the measured minus estimated actuator tensions (N) of one joint state.

        Ignored unless the settings' ``tension_tolerance`` is > 0.
        """
        if self.settings.tension_tolerance <= 0.0:
            return
        values = np.abs(np.asarray(residuals, dtype=float))
        self.last_residual = float(values.max()) if values.size and \
            np.all(np.isfinite(values)) else math.inf
        self._judge(now)

    def _at_rest(self):
        tol = self.settings.tension_tolerance
        return tol <= 0.0 or (self.last_residual is not None and self.last_residual <= tol)

    def _judge(self, now):
        if not self._pose_inside or not self._moving_inside or not self._at_rest() or \
                now < self.end_time:
            self._within_since = None
        elif self._within_since is None:
            self._within_since = now

    def outcome(self, now):
        """Return (outcome, message) once the run has ended at ``now``, else (None, '')."""
        req, cfg = self.request, self.settings
        if self.worst_deviation > cfg.max_path_deviation:
            return ABORTED, (f'the pose estimate left the planned path by '
                             f'{self.worst_deviation * 1e3:.1f} mm (limit '
                             f'{cfg.max_path_deviation * 1e3:.1f} mm): another equilibrium '
                             'branch or an external load')
        silent = now - self.last_estimate_time
        if silent > cfg.estimate_timeout:
            return ABORTED, f'no pose estimate for {silent:.2f} s'
        if self._within_since is not None and now - self._within_since >= cfg.settle_time:
            return REACHED, ''
        error = self._error_text()
        if now - self.accepted_time >= req.timeout:
            return TIMEOUT, f'not settled within the timeout of {req.timeout:g} s{error}'
        if now - self.end_time >= cfg.settle_timeout:
            return TIMEOUT, (f'not settled within tolerance {cfg.settle_timeout:g} s after '
                             f'the path ended{error}')
        return None, ''

    def _error_text(self):
        if self.last_error is None:
            return ''
        rest = ''
        if self.settings.tension_tolerance > 0.0 and not self._at_rest():
            rest = ('; not at rest: no tension residual yet' if self.last_residual is None
                    else f'; not at rest: a measured tension {self.last_residual:.2f} N off '
                    f'the estimate\'s (limit {self.settings.tension_tolerance:g} N)')
        if self.last_moving_error is not None and not self._moving_inside:
            rest += (f'; the bodies (damping model) {self.last_moving_error[0] * 1e3:.2f} mm, '
                     f'{math.degrees(self.last_moving_error[1]):.2f} deg from it')
        return (f' (estimate {self.last_error[0] * 1e3:.2f} mm, '
                f'{math.degrees(self.last_error[1]):.2f} deg from the target{rest})')


class DriverWatch:
    """
    What the driver last said about the robot, and whether a goal may move it now.

    Fed from the driver's topics (times: the caller's monotonic clock). :meth:`problem`
    names the first reason not to move: e-stop pressed, no or stale joint states or board
    status (the driver or its link is gone), no link to the board, the driver not ENABLED
    (FAULT, ESTOP, IDLE: motors disabled) with its fault reason.
    """

    def __init__(self, state_timeout=0.5):
        """:param state_timeout: s without joint states or board status: the driver is gone."""
        self.state_timeout = state_timeout
        self.estop = False
        self.joint_time = None
        self.status_time = None
        self.link_connected = False
        self.driver_state = ''
        self.fault_reason = ''

    def joint_state(self, now):
        """Note a joint state received at ``now``."""
        self.joint_time = now

    def board_status(self, now, link_connected, driver_state, fault_reason=''):
        """Note a board status received at ``now``."""
        self.status_time = now
        self.link_connected = bool(link_connected)
        self.driver_state = str(driver_state)
        self.fault_reason = str(fault_reason)

    def estop_pressed(self, pressed):
        """Note the e-stop button (``/hedra/estop``): True stops every goal at once."""
        self.estop = bool(pressed)

    def problem(self, now):
        """Return why no goal may move the robot at ``now`` ('' when it may)."""
        if self.estop:
            return 'e-stop pressed'
        for what, t in (('joint states', self.joint_time), ('board status', self.status_time)):
            if t is None:
                return f'no {what} from the driver yet'
            if now - t > self.state_timeout:
                return f'driver or link lost: no {what} for {now - t:.2f} s'
        if not self.link_connected:
            return 'link lost: the driver has no link to the board'
        if self.driver_state != 'ENABLED':
            reason = f': {self.fault_reason}' if self.fault_reason else ''
            disabled = ' (motors disabled)' if self.driver_state == 'IDLE' else ''
            return f'driver is {self.driver_state or "not enabled"}{disabled}{reason}'
        return ''


def plan_prediction(plan, t):
    """
    Return (actuator tensions N, end-effector position m, quaternion) the plan predicts at t.

    Tensions and position are interpolated between waypoints; the quaternion is the
    nearest waypoint's.
    """
    times = np.asarray(plan.times, dtype=float)
    t = min(max(float(t), float(times[0])), float(times[-1]))
    tensions = np.asarray(plan.actuator_tensions, dtype=float)
    positions = np.asarray(plan.ee_positions, dtype=float)
    tension = [float(np.interp(t, times, tensions[:, j])) for j in range(tensions.shape[1])]
    position = [float(np.interp(t, times, positions[:, j])) for j in range(3)]
    index = int(np.argmin(np.abs(times - t)))
    return tension, position, [float(v) for v in np.asarray(plan.ee_quats)[index]]
