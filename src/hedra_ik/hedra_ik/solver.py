"""
IK solver: goal -> configuration -> inverse statics -> rest lengths, and its results.

The entry point other packages use::

    solver = IKSolver('paper_sim')
    result = solver.solve_pose([0.0, 0.0, 0.7], [0.0, 0.0, 0.0, 1.0])
    if result.success:
        result.rest_lengths          # {cable name: m}
    doc = result.to_document()       # hedra.solution/1
"""

from dataclasses import dataclass, field
import math
import numbers
import time

from hedra_common.fields import as_list
import numpy as np

from hedra_ik import kinematics
from hedra_ik.model import RobotModel
from hedra_ik.statics import StaticsSolver

CODES = ('OK', 'UNREACHABLE', 'INFEASIBLE', 'INVALID_GOAL', 'SOLVER_ERROR')
SCHEMA = 'hedra.solution/1'
BASE_FRAME = 'hedra_base'
# Goal modes: what of the end-effector pose a goal asks for.
POSE = 'pose'  # position and orientation
POSITION = 'position'  # position only
POSITION_TILT = 'position_tilt'  # position and the end-effector z axis (twist free)
MODES = (POSE, POSITION, POSITION_TILT)


@dataclass
class IKResult:
    """Outcome of one IK goal (see the spec's ``hedra.solution/1``)."""

    code: str
    message: str
    goal_position: list
    goal_orientation: list
    model: RobotModel
    solve_time: float = 0.0
    residual: float = None
    config: kinematics.Configuration = None
    statics: object = None
    position_error: float = None
    orientation_error: float = None
    extra: dict = field(default_factory=dict)

    @classmethod
    def invalid(cls, message, position, orientation, model, start_time, **extra):
        """Return the INVALID_GOAL result of a goal refused before solving (no solution)."""
        result = cls('INVALID_GOAL', message, as_list(position), as_list(orientation), model,
                     time.perf_counter() - start_time)
        result.extra = dict(extra)
        return result

    @property
    def success(self):
        """Return True when the code is OK (motors may move)."""
        return self.code == 'OK'

    @property
    def has_solution(self):
        """Return True when the result carries a (best-effort) solution."""
        return self.code in ('OK', 'UNREACHABLE') and self.config is not None

    def _by_name(self, values, names):
        if values is None:
            return {}
        return {n: float(v) for n, v in zip(names, values)}

    @property
    def rest_lengths(self):
        """Return the rest length per cable, m (empty without statics)."""
        st = self.statics
        return self._by_name(st.rest_lengths if st and st.ok else None, self.model.cable_names)

    @property
    def tensions(self):
        """Return the tension per cable, N."""
        st = self.statics
        return self._by_name(st.tensions if st and st.ok else None, self.model.cable_names)

    @property
    def actuator_rest_lengths(self):
        """Return the clustered rest length per actuator, m."""
        st = self.statics
        return self._by_name(st.actuator_rest_lengths if st and st.ok else None,
                             self.model.actuator_names)

    @property
    def actuator_tensions(self):
        """Return the common tension per actuator, N."""
        st = self.statics
        return self._by_name(st.actuator_tensions if st and st.ok else None,
                             self.model.actuator_names)

    def body_poses(self):
        """Return ``[{'name', 'position', 'orientation_xyzw'}]`` for every body."""
        if self.config is None:
            return []
        return [{'name': f'b{k}', 'position': [float(v) for v in pos],
                 'orientation_xyzw': [float(v) for v in kinematics.matrix_to_quat(rot)]}
                for k, (pos, rot) in enumerate(zip(self.config.positions,
                                                   self.config.rotations))]

    def ee_pose(self):
        """Return the predicted end-effector pose as a dict (None without a configuration)."""
        if self.config is None:
            return None
        return {'position': [float(v) for v in self.config.ee_position],
                'orientation_xyzw': [float(v) for v in
                                     kinematics.matrix_to_quat(self.config.ee_rotation)]}

    def to_document(self):
        """Return the ``hedra.solution/1`` dict of this result."""
        solution = None
        if self.has_solution:
            solution = {
                'rest_lengths': self.rest_lengths,
                'tensions': self.tensions,
                'actuator_rest_lengths': self.actuator_rest_lengths,
                'body_poses': self.body_poses(),
                'ee_pose': self.ee_pose(),
            }
        residual = None if self.residual is None or not math.isfinite(self.residual) \
            else float(self.residual)
        return {
            'schema': SCHEMA,
            'profile': self.model.name,
            'goal': {'position': _json_list(self.goal_position),
                     'orientation_xyzw': _json_list(self.goal_orientation)},
            'status': {'success': self.success, 'code': self.code, 'message': self.message,
                       'solve_time_s': float(self.solve_time),
                       'equilibrium_residual': residual},
            'model': self.model.to_dict(),
            'solution': solution,
        }


def _json_list(values):
    """Floats for JSON; non-finite values become None (JSON has no NaN)."""
    if values is None:
        return None
    out = []
    for v in values:
        if not _is_number(v):
            out.append(None)
            continue
        try:
            f = float(v)
        except (TypeError, ValueError, OverflowError):
            out.append(None)
            continue
        out.append(f if math.isfinite(f) else None)
    return out


def _is_number(value):
    """Return True for an int or float (numpy's too), not a bool or a numeric string."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _finite_floats(values, size):
    """Return ``values`` as ``size`` finite Python floats, or None (then numpy says why)."""
    if isinstance(values, np.ndarray) and values.shape == (size,):
        values = values.tolist()
    if not isinstance(values, (list, tuple)) or len(values) != size or \
            not all(map(_is_number, values)):
        return None
    try:  # the common case, without numpy's per-call overhead
        floats = [float(v) for v in values]
    except OverflowError:  # an int beyond 1e308
        return None
    # NaN and inf survive a sum (a finite sum that overflows only takes the slow path)
    return floats if math.isfinite(sum(floats)) else None


def _vector(values, size, what):
    """Return (array, error message)."""
    floats = _finite_floats(values, size)
    if floats is not None:
        return np.array(floats), ''
    try:
        items = np.asarray(values, dtype=object)
    except (TypeError, ValueError, RecursionError):
        return None, f'{what} must be {size} numbers'
    if items.ndim != 1 or items.size != size:
        got = items.size if items.ndim == 1 else f'an array of shape {items.shape}'
        return None, f'{what} must be {size} numbers, got {got}'
    if not all(map(_is_number, items)):  # strings, booleans, None, nested lists
        return None, f'{what} must be {size} numbers, got ' + \
            ', '.join(type(v).__name__ for v in items)
    try:
        arr = np.array([float(v) for v in items])
    except OverflowError:
        return None, f'{what} has a number too large for a float (beyond 1e308)'
    if not np.all(np.isfinite(arr)):
        return None, f'{what} has a non-finite value (NaN or inf): {arr.tolist()}'
    return arr, ''


def _unit_quaternion(floats):
    """
    Return (unit quaternion as 4 floats, its norm).

    The quaternion is None when its norm is more than 1e-3 away from 1.
    """
    x, y, z, w = floats
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if abs(norm - 1.0) > 1e-3:
        return None, norm
    return [x / norm, y / norm, z / norm, w / norm], norm


def normalise_quaternion(quat):
    """Return (unit quaternion, error message); within 1e-3 of unit norm is normalised."""
    floats = _finite_floats(quat, 4)
    if floats is None:
        arr, err = _vector(quat, 4, 'orientation_xyzw')
        if err:
            return None, err
        floats = arr.tolist()
    unit, norm = _unit_quaternion(floats)
    if unit is None:
        return None, f'quaternion norm {norm:.6g} is not within 1e-3 of 1'
    return np.array(unit), ''


def _goal_floats(frame_id, position, orientation_xyzw):
    """Return (position, unit quaternion) as float lists if check_goal passes, else None."""
    if frame_id != BASE_FRAME:
        return None
    pos, quat = _finite_floats(position, 3), _finite_floats(orientation_xyzw, 4)
    if pos is None or quat is None:
        return None
    unit, _ = _unit_quaternion(quat)
    return None if unit is None else (pos, unit)


def check_goal(frame_id, position, orientation_xyzw=None):
    """
    Validate a goal: its frame, a finite position and (if given) a near-unit quaternion.

    :return: (position array, unit quaternion array or None, error message or '')
    """
    if frame_id != BASE_FRAME:
        return None, None, f'goal frame_id {frame_id!r} is not {BASE_FRAME!r}'
    pos, err = _vector(position, 3, 'position')
    if err or orientation_xyzw is None:
        return pos, None, err
    quat, err = normalise_quaternion(orientation_xyzw)
    return pos, quat, err


def check_shape(bend, direction, twist, contraction):
    """Validate named shape parameters: return (4 floats array, error message or '')."""
    return _vector([bend, direction, twist, contraction], 4, 'shape')


def goal_tolerances(model, mode, position_tolerance=None, angle_tolerance=None):
    """
    Return (position tolerance m, angle tolerance rad, error message or '') of a goal.

    ``None`` takes the profile's ``tolerances.goal_position`` / ``tolerances.goal_angle``;
    a given tolerance must be a finite number > 0.
    """
    if mode not in MODES:
        return None, None, f'goal mode {mode!r} is not one of {", ".join(MODES)}'
    tol = model.tolerances
    values = []
    for what, value, default in (('position_tolerance', position_tolerance,
                                  tol['goal_position']),
                                 ('angle_tolerance', angle_tolerance, tol['goal_angle'])):
        if value is None:
            values.append(float(default))
            continue
        try:
            value = float(value)
        except (TypeError, ValueError, OverflowError):
            return None, None, f'goal {what} must be a number, got {value!r}'
        if not (math.isfinite(value) and value > 0.0):
            return None, None, f'goal {what} must be finite and > 0, got {value!r}'
        values.append(value)
    return values[0], values[1], ''


def swing_quaternion(quat):
    """Return the tilt-only part of a unit quaternion [x, y, z, w] (its twist about z removed)."""
    rot = kinematics.quat_to_matrix(quat)
    z = rot[:, 2]
    axis = np.cross([0.0, 0.0, 1.0], z)
    s = float(np.linalg.norm(axis))
    angle = math.atan2(s, float(z[2]))
    if s < 1e-15:
        return np.array([0.0, 0.0, 0.0, 1.0]) if z[2] > 0 else np.array([1.0, 0.0, 0.0, 0.0])
    half = 0.5 * angle
    return np.concatenate([axis / s * math.sin(half), [math.cos(half)]])


class IKSolver:
    """Pose goals to cable rest lengths for one robot model (keeps a warm QP)."""

    def __init__(self, profile='paper_sim', overrides=None, **statics_options):
        """
        Build the model and the statics solver.

        :param profile: a :class:`RobotModel`, or a profile name, YAML path or dict
        :param overrides: profile field overrides (ignored for a model)
        :param statics_options: options of :class:`hedra_ik.statics.StaticsSolver`
        :raises ValueError: on an invalid profile, naming the field
        :raises RuntimeError: when the reference configuration has no taut equilibrium
        """
        if isinstance(profile, RobotModel):
            self.model = profile
        else:
            self.model = RobotModel.from_profile(profile, overrides)
        self.statics = StaticsSolver(self.model, **statics_options)
        self.reference = self.solve_shape(0.0, 0.0)
        if not self.reference.success:
            raise RuntimeError('reference configuration has no taut equilibrium: '
                               + self.reference.message)
        rest = self.reference.statics.rest_lengths
        offsets = self.model.profile.get('as_built_offsets') or {}
        self.model.as_built_rest_lengths = {
            name: float(rest[i]) + float(offsets.get(self.model.cables[i].kind, 0.0))
            for i, name in enumerate(self.model.cable_names) if self.model.passive[i]}

    def warm_up(self):
        """Return this solver (the QP needs no preparation beyond the constructor's)."""
        return self

    def _finish(self, fit, position, orientation, start, mode=POSE):
        code, message = 'OK', ''
        if not fit.reachable:
            code, message = 'UNREACHABLE', 'goal unreachable: ' + fit.reason
        statics = self.statics.solve(fit.config)
        if not statics.ok:
            if code == 'OK':
                code, message = statics.code, statics.message
            else:
                message += f' (nearest configuration: {statics.message})'
        elif code == 'OK':
            slack = [f'{name} {f:.3g} N' for name, f in
                     zip(self.model.actuator_names, statics.actuator_tensions)
                     if f < self.model.min_actuator_tension]
            if slack:
                code = 'UNREACHABLE'
                message = (f'goal unreachable: actuator tension below '
                           f'{self.model.min_actuator_tension:g} N: ' + ', '.join(slack))
        result = IKResult(code, message, list(position), list(orientation), self.model,
                          config=fit.config, statics=statics,
                          position_error=fit.position_error,
                          orientation_error=fit.orientation_error)
        result.extra = {'ik': 'force_density', 'mode': mode}
        if statics.ok:
            result.residual = statics.residual
        if code not in ('OK', 'UNREACHABLE'):
            result.config = None
        result.solve_time = time.perf_counter() - start
        return result

    def solve_pose(self, position, orientation_xyzw, frame_id=BASE_FRAME, mode=POSE,
                   position_tolerance=None, angle_tolerance=None):
        """
        Solve for an end-effector pose goal in ``hedra_base``.

        :param position: [x, y, z], m
        :param orientation_xyzw: quaternion [x, y, z, w] (ignored, may be None, in
            ``position`` mode)
        :param frame_id: the goal's frame; anything but ``hedra_base`` is INVALID_GOAL
        :param mode: ``pose``, ``position`` or ``position_tilt`` (the goal's z axis: its
            twist is dropped, the constant-curvature shape has none)
        :param position_tolerance: OK within this position error, m (default: the
            profile's ``tolerances.goal_position``)
        :param angle_tolerance: OK within this orientation error, rad (default:
            ``tolerances.goal_angle``)
        :return: :class:`IKResult`
        """
        start = time.perf_counter()
        ptol, atol, err = goal_tolerances(self.model, mode, position_tolerance,
                                          angle_tolerance)
        if err:
            return IKResult.invalid(err, position, orientation_xyzw, self.model, start)
        if mode == POSITION:
            return self._solve_position(position, frame_id, ptol, start)
        floats = _goal_floats(frame_id, position, orientation_xyzw)
        if floats is None:  # check_goal says what is wrong (or converts odd sequences)
            pos, quat, err = check_goal(frame_id, position, orientation_xyzw)
            if err:
                return IKResult.invalid(err, position, orientation_xyzw, self.model, start)
            if quat is None:
                return IKResult.invalid(f'goal mode {mode} needs an orientation', position,
                                        None, self.model, start)
            floats = pos.tolist(), quat.tolist()
        pos, quat = floats
        if mode == POSITION_TILT:
            quat = swing_quaternion(quat).tolist()
        fit = kinematics.fit_pose(self.model, pos, quat, ptol, atol)
        return self._finish(fit, pos, quat, start, mode)

    def solve_position(self, position, frame_id=BASE_FRAME, position_tolerance=None):
        """
        Solve for an end-effector position goal (orientation free, twist 0).

        :return: :class:`IKResult` whose goal orientation is the one found
        """
        return self.solve_pose(position, None, frame_id, POSITION, position_tolerance)

    def _solve_position(self, position, frame_id, position_tol, start):
        pos, _, err = check_goal(frame_id, position)
        if err:
            return IKResult.invalid(err, position, None, self.model, start)
        fit = kinematics.fit_position(self.model, pos, position_tol)
        quat = kinematics.matrix_to_quat(fit.config.ee_rotation)
        return self._finish(fit, pos.tolist(), quat.tolist(), start, POSITION)

    def solve_shape(self, bend, direction, twist=0.0, contraction=0.0):
        """
        Solve for named shape parameters (total bend, its direction, twist; rad).

        Values beyond the limits give UNREACHABLE with the clamped shape.
        """
        start = time.perf_counter()
        values, err = check_shape(bend, direction, twist, contraction)
        if err:
            return IKResult.invalid(err, None, None, self.model, start)
        bend, direction, twist, contraction = (float(v) for v in values)
        lim = self.model.limits
        reasons = []
        if bend < 0:
            bend, direction = -bend, direction + math.pi
        if bend > lim['max_bend'] + 1e-12:
            reasons.append(f'bend {math.degrees(bend):.2f} deg exceeds the limit '
                           f'{math.degrees(lim["max_bend"]):.2f} deg')
        if abs(twist) > lim['max_twist'] + 1e-12:
            reasons.append(f'twist {math.degrees(twist):.2f} deg exceeds the limit '
                           f'{math.degrees(lim["max_twist"]):.2f} deg')
        if not lim['min_contraction'] - 1e-12 <= contraction <= lim['max_contraction'] + 1e-12:
            reasons.append(f'contraction {contraction:g} outside '
                           f'[{lim["min_contraction"]:g}, {lim["max_contraction"]:g}]')
        wanted = kinematics.shape_configuration(self.model, bend, direction, twist, contraction)
        n_j = self.model.n_bodies - 1
        joint = kinematics.snap_straight(self.model, kinematics.joint_quat(
            min(bend, lim['max_bend']), direction,
            max(-lim['max_twist'], min(twist, lim['max_twist'])), n_j))
        config = kinematics.configuration(
            self.model, joint,
            min(max(contraction, lim['min_contraction']), lim['max_contraction']))
        pos_err = float(np.linalg.norm(config.ee_position - wanted.ee_position))
        ori_err = kinematics.rotation_angle(config.ee_rotation.T @ wanted.ee_rotation)
        fit = kinematics.PoseFit(config, not reasons, pos_err, ori_err, '; '.join(reasons))
        quat = kinematics.matrix_to_quat(wanted.ee_rotation)
        return self._finish(fit, wanted.ee_position.tolist(), quat.tolist(), start)
