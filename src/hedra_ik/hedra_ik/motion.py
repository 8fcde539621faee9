"""
Motion planner core: from where the robot is to a goal along its branch of equilibria.

The prototype's equilibria depend on the path (the same actuator rest lengths can hold it
in more than one pose), so a far goal is never sent as one step: the planner moves the
rest lengths in small steps from the current ones, solving forward statics warm-started
(predicted from the tangent, to second order along a line) from the last equilibrium at
every waypoint, exactly as a slowly moving robot would settle. Every waypoint is

- a forward-statics equilibrium whose reduced Hessian is positive definite and that comes
  back after a nudge of ``perturbation`` m along its softest mode (both signs);
- close to the last: a step that moves the end-effector more than ``max_ee_step`` is
  halved (down to ``min_step``);
- on the branch: its end-effector lands within ``jump_tolerance`` (plus half the
  predicted motion) of the linear prediction from the last waypoint; a step that misses
  is halved down to ``min_step``, and a miss that survives that is a snap-through, which
  refuses the path;
- taut: every actuator carries at least ``min_actuator_tension``.

The path (prototype, :class:`hedra_ik.underactuated.UnderactuatedIK`): the IK solves the
goal warm-started from the start equilibrium, then the rest lengths go straight from the
start to the IK's answer; if that line is refused or ends on another equilibrium, they go
through the midpoint shortened by ``squeeze`` (every tension rises), then through the
upright reference rest lengths (the IK's starts are ramps from upright, so its answers
lie on such lines); failing that, the
goal is approached by homotopy: intermediate goals interpolated from the start pose to
the goal, each solved by the IK from the last waypoint only, joined by straight checked
segments. For a fully actuated robot (:class:`hedra_ik.solver.IKSolver`,
``paper_sim``) the force-density IK gives the waypoints of an interpolated pose path, and
forward statics checks each (equilibrium, stability, no jump, tension).

The waypoints are then timed so that no actuator exceeds its cable speed
(``max_speeds`` times ``speed_scale``). No rclpy here; a plan whose code is not ``OK``
holds no motion.
"""

from dataclasses import asdict, dataclass, field
import math
import time

import numpy as np

from hedra_ik import kinematics
from hedra_ik.forward_statics import ForwardStatics, ForwardStaticsError, solution_rest_lengths
from hedra_ik.solver import BASE_FRAME, IKResult, MODES, POSE, POSITION, POSITION_TILT
from hedra_ik.underactuated import UnderactuatedIK

__all__ = ['MotionGoal', 'MotionPlan', 'MotionPlanner', 'MotionSettings', 'POSE', 'POSITION',
           'POSITION_TILT']

CODES = ('OK', 'UNREACHABLE', 'INVALID_GOAL', 'INFEASIBLE')


@dataclass(frozen=True)
class MotionGoal:
    """An end-effector goal in ``hedra_base`` (m, quaternion xyzw), its mode and tolerances."""

    position: tuple
    orientation_xyzw: tuple = None  # None allowed for POSITION
    mode: str = POSE
    position_tolerance: float = None  # m; None: the profile's tolerances.goal_position
    angle_tolerance: float = None  # rad; None: the profile's tolerances.goal_angle
    frame_id: str = BASE_FRAME


@dataclass(frozen=True)
class MotionSettings:
    """
    The planner's knobs.

    :ivar min_actuator_tension: every waypoint keeps every actuator at least this taut, N
    :ivar max_speeds: cable speed per actuator name, m/s of rest length
    :ivar speed_scale: 0 < s <= 1, applied on top of ``max_speeds``
    :ivar perturbation: stability check nudge of every waypoint, m
    :ivar max_step: largest rest-length change of any actuator between waypoints, m
    :ivar min_step: a suspected branch jump is refined down to this step before the path is
        refused, m
    :ivar jump_tolerance: end-effector distance from the linear prediction (plus half the
        predicted motion) that counts as leaving the branch, m
    :ivar pose_step: largest end-effector move between waypoints of a pose path
        (homotopy, force-density waypoints), m
    :ivar angle_step: largest end-effector rotation between waypoints of a pose path, rad
    :ivar same_equilibrium: two equilibria whose end-effectors are this close are the
        same, m
    :ivar max_ee_step: a step that moves the end-effector farther is halved (down to
        ``min_step``): waypoints dense where the robot moves fast, m
    :ivar squeeze: common shortening of the detour through a contracted midpoint, m
    :ivar travel: ``{name: (shortest, longest)}`` rest lengths the drive train can wind to
        (the driver calibration's travel limits), m, for actuators and (force-density IK)
        cables; a name not in it is unbounded. The driver clamps a command outside them,
        which would leave the planned branch, so no plan goes there.
    """

    min_actuator_tension: float
    max_speeds: dict
    speed_scale: float = 1.0
    perturbation: float = 1e-4
    max_step: float = 0.002
    min_step: float = 0.00025
    jump_tolerance: float = 1e-3
    pose_step: float = 0.01
    angle_step: float = math.radians(4.0)
    same_equilibrium: float = 1e-4
    max_ee_step: float = 0.005
    squeeze: float = 0.006
    travel: dict = None

    @classmethod
    def for_model(cls, model, max_speeds, **knobs):
        """Return settings with the profile's ``min_actuator_tension`` (unless given)."""
        knobs.setdefault('min_actuator_tension', model.min_actuator_tension)
        return cls(max_speeds=dict(max_speeds), **knobs)


@dataclass
class MotionPlan:
    """A timed path of actuator rest lengths (empty unless ``code == 'OK'``)."""

    code: str
    message: str
    actuator_names: list
    times: np.ndarray  # (K,) s, times[0] == 0, increasing
    actuator_rest_lengths: np.ndarray  # (K, n) m
    cable_rest_lengths: np.ndarray  # (K, m) every cable (force-density IK), None otherwise
    ee_positions: np.ndarray  # (K, 3) predicted end-effector positions
    ee_quats: np.ndarray  # (K, 4) xyzw
    actuator_tensions: np.ndarray  # (K, n) N, predicted
    goal_result: IKResult = None  # the IK's answer at the goal (OK) or its best effort
    nearest_pose: tuple = None  # (position, quat) of the best effort for UNREACHABLE
    plan_time_s: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def ok(self):
        """Return True when the plan may be sent to the motors."""
        return self.code == 'OK'

    @property
    def duration(self):
        """Return the time the path takes, s (0 for a plan without motion)."""
        return float(self.times[-1]) if len(self.times) else 0.0

    def _require_motion(self):
        if self.code != 'OK' or not len(self.times):
            raise ValueError(f'a {self.code} plan holds no motion')

    def _interpolate(self, values, t):
        times = self.times
        t = min(max(float(t), 0.0), float(times[-1]))
        j = int(np.searchsorted(times, t, side='right')) - 1
        if j >= len(times) - 1:
            return values[-1]
        span = times[j + 1] - times[j]
        w = (t - times[j]) / span if span > 0.0 else 1.0
        return values[j] + w * (values[j + 1] - values[j])

    def sample(self, t):
        """
        Return the actuator rest lengths at time ``t`` (clamped to the path), m by name.

        :raises ValueError: for a plan that is not OK (it holds no motion)
        """
        self._require_motion()
        row = self._interpolate(self.actuator_rest_lengths, t)
        return {name: float(v) for name, v in zip(self.actuator_names, row)}

    def sample_cables(self, t):
        """Return every cable's rest length at ``t`` (force-density IK), else None."""
        self._require_motion()
        if self.cable_rest_lengths is None:
            return None
        row = self._interpolate(self.cable_rest_lengths, t)
        names = self.extra['cable_names']
        return {name: float(v) for name, v in zip(names, row)}

    def progress(self, t):
        """Return the fraction of the path (rest-length arc length) done at ``t``, 0..1."""
        self._require_motion()
        arc = self.extra['arc']
        if arc[-1] <= 0.0:
            return 1.0
        return float(self._interpolate(arc, t) / arc[-1])


@dataclass
class _Waypoint:
    """One checked equilibrium of a path."""

    l0: np.ndarray  # actuator rest lengths (n,)
    passive: np.ndarray  # passive cable rest lengths (m,) as forward statics takes them
    eq: object  # ForwardStaticsResult


class _PathError(Exception):
    """A path that cannot be followed (snap-through, slack actuator, no equilibrium)."""


class MotionPlanner:
    """Plans motions for one robot; remembers its last path to start the next on its branch."""

    # a step whose tangent-predicted end-effector motion exceeds this times max_ee_step is
    # halved unsolved (the prediction is first order: a margin keeps the solved test in charge)
    _PREDICTED_LONG = 1.25

    def __init__(self, solver, settings):
        """
        Take the IK (what :func:`hedra_ik.ik_interface.solver_for` returns) and settings.

        :raises ValueError: when a setting is out of range or an actuator has no speed
        """
        self.solver = solver
        self.model = solver.model
        self.settings = settings
        self._check_settings(settings)
        self.names = list(self.model.actuator_names)
        self.underactuated = isinstance(solver, UnderactuatedIK)
        if self.underactuated:
            self.fs = solver.fs
            self._reference = _Waypoint(solver.reference_l0.copy(), solver.passive_l0,
                                        solver.reference_eq)
        else:
            self.fs = ForwardStatics(self.model)
            ref = solver.reference
            passive, act = self.fs.rest_vectors(ref.statics.rest_lengths,
                                                ref.statics.actuator_rest_lengths)
            eq = self.fs.solve_vectors(passive, act, ref.config)
            self._reference = _Waypoint(act, passive, eq)
        self.speeds = np.array([float(settings.max_speeds[a]) for a in self.names])
        self._travel = _travel_arrays(settings.travel, self.names)
        self._cable_travel = _travel_arrays(settings.travel, self.model.cable_names)
        self._trail = [self._reference]  # the last plan's waypoints (where the robot went)

    def _check_settings(self, s):
        names = self.model.actuator_names
        missing = [a for a in names if a not in s.max_speeds]
        if missing:
            raise ValueError(f'motion settings: max_speeds has no speed for {", ".join(missing)}')
        for a in names:
            v = s.max_speeds[a]
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f'motion settings: max_speeds[{a!r}] must be > 0, got {v!r}')
        checks = (('speed_scale', 0.0, 1.0), ('min_actuator_tension', -1e-300, math.inf),
                  ('perturbation', -1e-300, 0.01), ('max_step', 0.0, 0.1),
                  ('min_step', 0.0, 0.1), ('jump_tolerance', 0.0, 1.0),
                  ('pose_step', 0.0, 1.0), ('angle_step', 0.0, math.pi),
                  ('same_equilibrium', 0.0, 1.0), ('max_ee_step', 0.0, 1.0),
                  ('squeeze', -1e-300, 0.05))
        values = asdict(s)
        for name, low, high in checks:
            v = values[name]
            if not (isinstance(v, (int, float)) and math.isfinite(v) and low < v <= high):
                raise ValueError(f'motion settings: {name} must be in ({low:g}, {high:g}], '
                                 f'got {v!r}')
        if s.min_step > s.max_step:
            raise ValueError('motion settings: min_step must be <= max_step')
        for name, span in (s.travel or {}).items():
            try:
                low, high = (float(v) for v in span)
            except (TypeError, ValueError):
                low = high = math.nan
            if not (math.isfinite(low) and math.isfinite(high) and 0.0 < low < high):
                raise ValueError(f'motion settings: travel[{name!r}] must be (shortest, '
                                 f'longest) with 0 < shortest < longest, got {span!r}')

    def reset(self):
        """Forget the last path: the next plan starts on the branch reached from upright."""
        self._trail = [self._reference]

    # ------------------------------------------------------------------ plans
    def plan(self, start_actuator_rest_lengths, goal, speed_scale=None, start_pose=None):
        """
        Plan from the current actuator rest lengths (the estimate) to a goal.

        :param start_actuator_rest_lengths: {actuator name: m}
        :param goal: :class:`MotionGoal`
        :param speed_scale: overrides the settings' ``speed_scale`` (0 < s <= 1)
        :param start_pose: (position, quaternion xyzw) of the robot's pose estimate, or
            None; the path starts from the equilibrium at the start rest lengths whose
            end-effector is nearest it (the branch the robot is on, which need not be the
            last plan's)
        :return: :class:`MotionPlan`: OK, UNREACHABLE (``nearest_pose``, no motion),
            INVALID_GOAL (bad goal, start or speed scale) or INFEASIBLE (no checked path
            along the branch)
        """
        t0 = time.perf_counter()
        start, scale, err = self._check_start(start_actuator_rest_lengths, speed_scale)
        if err:
            return self._empty('INVALID_GOAL', err, t0)
        if not isinstance(goal, MotionGoal):
            return self._empty('INVALID_GOAL', f'goal must be a MotionGoal, got {goal!r}', t0)
        if goal.mode not in MODES:
            return self._empty('INVALID_GOAL', f'goal mode {goal.mode!r} is not one of '
                               f'{", ".join(MODES)}', t0)
        try:
            first = self._locate(start, start_pose)
        except _PathError as exc:
            return self._empty('INFEASIBLE', f'no equilibrium at the start: {exc}', t0)
        result = self._solve_goal(goal, first)
        if result.code == 'INVALID_GOAL':
            return self._empty('INVALID_GOAL', result.message, t0, result)
        if result.code != 'OK':
            code = 'UNREACHABLE' if result.code == 'UNREACHABLE' else 'INFEASIBLE'
            plan = self._empty(code, result.message, t0, result)
            pose = result.ee_pose()
            if pose is not None:
                plan.nearest_pose = (tuple(pose['position']), tuple(pose['orientation_xyzw']))
            return plan
        target = np.asarray(result.statics.actuator_rest_lengths, dtype=float)
        outside = _outside_travel(target[None, :], self._travel, self.names)
        if outside:  # the goal's equilibrium needs more cable than the drive train winds
            return self._empty('UNREACHABLE', f'goal unreachable: {outside}', t0, result)
        try:
            path = self._path_to_goal(first, goal, result)
        except _PathError as exc:
            return self._empty('INFEASIBLE', f'no path along the branch: {exc}', t0, result)
        return self._timed(path, scale, result, t0)

    def plan_to_actuators(self, start, target, speed_scale=None):
        """
        Plan a path in actuator space (home, calibration): straight, with the same checks.

        :param start: {actuator name: m}, the current rest lengths
        :param target: {actuator name: m}
        :return: :class:`MotionPlan` (OK, INVALID_GOAL or INFEASIBLE)
        """
        t0 = time.perf_counter()
        start, scale, err = self._check_start(start, speed_scale)
        if err:
            return self._empty('INVALID_GOAL', err, t0)
        goal, _, err = self._check_start(target, None, 'target')
        if err:
            return self._empty('INVALID_GOAL', err, t0)
        try:
            first = self._locate(start)
            passive = first.passive
            path = [first] + self._follow(first, goal, passive)
            self._check_holds(path[1:])
        except _PathError as exc:
            return self._empty('INFEASIBLE', f'no path along the branch: {exc}', t0)
        return self._timed(path, scale, None, t0)

    # ------------------------------------------------------------------ inputs
    def _check_start(self, lengths, speed_scale, what='start'):
        """Return (rest lengths (n,), speed scale, error message or '')."""
        scale = self.settings.speed_scale if speed_scale is None else speed_scale
        if not (isinstance(scale, (int, float)) and math.isfinite(scale) and 0.0 < scale <= 1.0):
            return None, None, f'speed_scale must be in (0, 1], got {scale!r}'
        if not isinstance(lengths, dict):
            return None, None, f'{what} rest lengths must be a mapping actuator -> m'
        missing = [a for a in self.names if a not in lengths]
        if missing:
            return None, None, f'{what} rest lengths lack {", ".join(missing)}'
        try:
            values = np.array([float(lengths[a]) for a in self.names])
        except (TypeError, ValueError, OverflowError):
            return None, None, f'{what} rest lengths must be numbers'
        if not np.all(np.isfinite(values)) or np.any(values <= 0.0):
            return None, None, f'{what} rest lengths must be finite and > 0: {values.tolist()}'
        return values, float(scale), ''

    def _empty(self, code, message, t0, result=None):
        n = len(self.names)
        return MotionPlan(code, message, list(self.names), np.zeros(0), np.zeros((0, n)),
                          None, np.zeros((0, 3)), np.zeros((0, 4)), np.zeros((0, n)),
                          result, None, time.perf_counter() - t0)

    # ------------------------------------------------------------------ branch following
    def _locate(self, l0, pose=None):
        """
        Return the waypoint of the robot at rest lengths ``l0``.

        Followed, in checked steps, from the nearest waypoint of the last path (cold: from
        upright). Snaps on the way are accepted here (the robot is wherever it went), never
        in a plan. With a ``pose`` (position, quaternion) farther than ``jump_tolerance``
        from that, the equilibria followed from upright and solved directly from the last
        path's and the upright pose are candidates too; the nearest to ``pose`` wins.
        """
        if pose is None:
            return self._locate_on_trail(l0)
        try:
            found = self._locate_on_trail(l0)
        except _PathError:
            found = None
        position = np.asarray(pose[0], dtype=float)

        def off(w):
            return float(np.linalg.norm(w.eq.ee_position - position))
        if found is not None and off(found) <= self.settings.jump_tolerance:
            return found
        candidates = [] if found is None else [found]
        ref = self._reference
        try:
            candidates += self._follow(ref, l0, ref.passive, strict=False)[-1:]
        except _PathError:
            pass
        for start in [w.eq for w in self._trail[::max(1, len(self._trail) // 4)]] + [ref.eq]:
            try:
                eq = self.fs.solve_vectors(ref.passive, l0, start)
            except ForwardStaticsError:
                continue
            candidates.append(_Waypoint(l0.copy(), ref.passive, eq))
        if not candidates:
            raise _PathError(f'no equilibrium at rest lengths {_mm(l0)}')
        return min(candidates, key=off)

    def _locate_on_trail(self, l0):
        """Return the waypoint at ``l0`` followed from the last path (see :meth:`_locate`)."""
        near = min(self._trail, key=lambda w: float(np.max(np.abs(w.l0 - l0))))
        if float(np.max(np.abs(near.l0 - l0))) <= 1e-12:
            return near
        try:
            path = self._follow(near, l0, near.passive, strict=False)
        except _PathError:
            path = []
        if path:
            return path[-1]
        try:  # the direct solve from the nearest known pose
            eq = self.fs.solve_vectors(near.passive, l0, near.eq)
        except ForwardStaticsError as exc:
            raise _PathError(str(exc)) from None
        return _Waypoint(l0.copy(), near.passive, eq)

    def _tangent(self, eq):
        """Return (d body poses / d rest lengths, d ee position / d rest lengths) at eq."""
        dxi = self.fs.rest_length_jacobian(eq)
        return dxi, (eq.ee_jacobian(self.model.h) @ dxi)[:3]

    def _step(self, eq, tangent, passive, l0_from, l0_to, bend=None):
        """
        Return (equilibrium at l0_to warm-started from eq, first-order predicted ee motion).

        :param bend: (d body poses / d rest lengths at the last waypoint, the rest-length
            step from there to ``l0_from``): when the new step goes the same way, the
            change of the tangent over the last step adds the second-order term of the
            warm start (fewer Newton iterations; the first-order prediction still judges
            the jump)
        """
        change = l0_to - l0_from
        dxi = tangent[0] @ change
        if bend is not None:
            last_tangent, last_change = bend
            along = float(change @ last_change)
            if along > 0.999 * float(np.linalg.norm(change) * np.linalg.norm(last_change)):
                ratio = along / float(last_change @ last_change)
                dxi = dxi + 0.5 * ratio * ((tangent[0] - last_tangent) @ change)
        new = self.fs.solve_vectors(passive, l0_to, self.fs.displace(eq, dxi))
        return new, tangent[1] @ change

    def _jumped(self, old, new, predicted):
        miss = float(np.linalg.norm(new.ee_position - old.ee_position - predicted))
        return miss > 0.5 * float(np.linalg.norm(predicted)) + self.settings.jump_tolerance

    def _follow(self, first, l0_to, passive, strict=True):
        """
        Return the checked waypoints from ``first`` (excluded) to ``l0_to`` along a line.

        :param strict: refuse snaps, slack actuators and waypoints that do not hold under
            the nudge (a plan); False accepts them (locating the robot)
        :raises _PathError: on a refused or failed step
        """
        s = self.settings
        eq, l0 = first.eq, first.l0
        span = float(np.max(np.abs(l0_to - l0)))
        count = max(1, int(math.ceil(span / s.max_step - 1e-9)))
        todo = [l0 + (l0_to - l0) * (k / count) for k in range(count, 0, -1)]
        out = []
        tangent = self._tangent(eq)
        bend = None
        while todo:
            target = todo.pop()
            outside = strict and _outside_travel(target[None, :], self._travel, self.names)
            if outside:
                raise _PathError(outside)
            # a step the tangent already predicts too long is halved before it is solved
            # (it would be after); the solved motion still decides
            if float(np.max(np.abs(target - l0))) > s.min_step and \
                    float(np.linalg.norm(tangent[1] @ (target - l0))) > \
                    self._PREDICTED_LONG * s.max_ee_step:
                todo.extend([target, 0.5 * (l0 + target)])
                continue
            try:
                new, predicted = self._step(eq, tangent, passive, l0, target, bend)
            except ForwardStaticsError as exc:
                if float(np.max(np.abs(target - l0))) > s.min_step:
                    todo.extend([target, 0.5 * (l0 + target)])
                    continue
                raise _PathError(f'no stable equilibrium at rest lengths '
                                 f'{_mm(target)} ({exc.code})') from None
            moved = float(np.linalg.norm(new.ee_position - eq.ee_position))
            if moved > s.max_ee_step and float(np.max(np.abs(target - l0))) > s.min_step:
                todo.extend([target, 0.5 * (l0 + target)])
                continue
            if self._jumped(eq, new, predicted):
                if float(np.max(np.abs(target - l0))) > s.min_step:
                    todo.extend([target, 0.5 * (l0 + target)])
                    continue
                if strict and not self._returns(eq, new, passive, l0):
                    raise _PathError(f'snap-through at rest lengths {_mm(target)}: the '
                                     f'end-effector jumps {moved * 1000:.1f} mm')
            if strict:
                self._check_taut(new, target)
            last_tangent, last_l0 = tangent[0], l0
            eq, l0 = new, target
            out.append(_Waypoint(target, passive, new))
            tangent = self._tangent(eq)
            bend = (last_tangent, l0 - last_l0)
        return out

    def _returns(self, old, new, passive, l0_back):
        """
        Tell whether a step that missed its prediction can be undone (no snap-through).

        Forward statics back at ``l0_back`` warm-started from ``new`` finds ``old`` again
        where the branch only bends fast; after a snap the other branch holds there too.
        """
        try:
            back = self.fs.solve_vectors(passive, l0_back, new)
        except ForwardStaticsError:
            return False
        return self._same(back, old)

    def _check_taut(self, eq, l0):
        """Raise :class:`_PathError` unless every actuator carries the minimum tension."""
        s = self.settings
        low = np.flatnonzero(eq.actuator_tensions < s.min_actuator_tension)
        if len(low):
            a = low[0]
            raise _PathError(f'actuator {self.names[a]} would carry '
                             f'{eq.actuator_tensions[a]:.3g} N < {s.min_actuator_tension:g} N '
                             f'at rest lengths {_mm(l0)}')

    def _check_holds(self, waypoints):
        """
        Raise :class:`_PathError` unless every waypoint holds under the nudge.

        The dearest check, so it runs once a route has passed every other (taut, no snap,
        the goal's equilibrium): a refused route pays none of it; the route's waypoints
        are checked in one batch.
        """
        s = self.settings
        held = self.fs.holds_under_perturbation_many(
            [(w.passive, w.l0, w.eq) for w in waypoints], s.perturbation)
        for w, ok in zip(waypoints, held):
            if not ok:
                raise _PathError(f'the equilibrium at rest lengths {_mm(w.l0)} does not hold '
                                 f'under a {s.perturbation * 1000:g} mm nudge')

    def _check_waypoint(self, eq, passive, l0):
        """Raise :class:`_PathError` unless within travel, taut and holding under the nudge."""
        outside = _outside_travel(l0[None, :], self._travel, self.names)
        if outside:
            raise _PathError(outside)
        self._check_taut(eq, l0)
        self._check_holds([_Waypoint(l0, passive, eq)])

    # ------------------------------------------------------------------ goals
    def _solve_goal(self, goal, first):
        """Return the IK's answer to the goal, started from the robot's equilibrium."""
        if self.underactuated:
            self.solver.seed(first.eq, first.l0)
        return self.solver.solve_pose(goal.position, goal.orientation_xyzw, goal.frame_id,
                                      goal.mode, goal.position_tolerance, goal.angle_tolerance)

    def _path_to_goal(self, first, goal, result):
        """Return the checked waypoints from ``first`` (included) to the IK's answer."""
        if not self.underactuated:
            return self._pose_path(first, goal, result)
        target = np.asarray(result.statics.actuator_rest_lengths, dtype=float)
        want = result.extra['equilibrium']
        reasons = []
        # contracting every actuator raises every tension: a detour that keeps them taut
        squeezed = 0.5 * (first.l0 + target) - self.settings.squeeze
        for name, vias in (('straight', []), ('through a contracted midpoint', [squeezed]),
                           ('through upright', [self._reference.l0])):
            try:
                path = [first]
                for l0 in vias + [target]:
                    path += self._follow(path[-1], l0, first.passive)
                if self._same(path[-1].eq, want):
                    self._check_holds(path[1:])
                    return path
                reasons.append(f'{name}: it ends on another equilibrium '
                               f'({_dist_mm(path[-1].eq, want)} mm from the goal\'s)')
            except _PathError as exc:
                reasons.append(f'{name}: {exc}')
        try:
            return self._homotopy(first, goal, result)
        except _PathError as exc:
            reasons.append(f'through intermediate goals: {exc}')
        raise _PathError('; '.join(reasons))

    def _same(self, eq_a, eq_b):
        return float(np.linalg.norm(eq_a.ee_position - eq_b.ee_position)) <= \
            self.settings.same_equilibrium

    def _intermediate_goals(self, first, goal, result):
        """Return end-effector poses from the start's to the goal's, ``pose_step`` apart."""
        s = self.settings
        p0, q0 = first.eq.ee_position, first.eq.ee_quat
        pose = result.ee_pose()
        p1 = np.asarray(pose['position'], dtype=float)
        q1 = np.asarray(pose['orientation_xyzw'], dtype=float)
        dist = float(np.linalg.norm(p1 - p0))
        angle = kinematics.quat_angle_between(q0, q1)
        count = max(1, int(math.ceil(max(dist / s.pose_step, angle / s.angle_step) - 1e-9)))
        return [(p0 + (p1 - p0) * (k / count), _slerp(q0, q1, k / count))
                for k in range(1, count + 1)]

    def _homotopy(self, first, goal, result):
        """Path through intermediate goals, each solved from the last waypoint (prototype)."""
        path = [first]
        want = result.extra['equilibrium']
        mode = POSITION_TILT if goal.mode == POSE else goal.mode
        for k, (pos, quat) in enumerate(self._intermediate_goals(first, goal, result)):
            last = path[-1]
            mid = self.solver.solve_from(last.eq, last.l0, pos.tolist(), quat.tolist(), mode)
            if not mid.has_solution:
                raise _PathError(f'intermediate goal {k + 1}: {mid.message}')
            target = np.asarray(mid.statics.actuator_rest_lengths, dtype=float)
            path += self._follow(last, target, last.passive)
        final = np.asarray(result.statics.actuator_rest_lengths, dtype=float)
        path += self._follow(path[-1], final, path[-1].passive)
        if not self._same(path[-1].eq, want):
            raise _PathError(f'it ends {_dist_mm(path[-1].eq, want)} mm from the goal\'s '
                             'equilibrium (another branch)')
        self._check_holds(path[1:])
        return path

    def _pose_path(self, first, goal, result):
        """Force-density waypoints along an interpolated pose path, checked by forward statics."""
        fs = self.fs
        path = [first]
        poses = self._intermediate_goals(first, goal, result)
        for k, (pos, quat) in enumerate(poses):
            if k == len(poses) - 1:
                mid = result
            else:
                mid = self.solver.solve_pose(pos.tolist(), quat.tolist(), mode=POSE)
            if not mid.has_solution or not mid.statics.ok:
                raise _PathError(f'intermediate goal {k + 1}: {mid.message}')
            passive, act = fs.rest_vectors(mid.statics.rest_lengths,
                                           mid.statics.actuator_rest_lengths)
            last = path[-1]
            try:
                eq = fs.solve_vectors(passive, act, last.eq)
            except ForwardStaticsError as exc:
                raise _PathError(f'intermediate goal {k + 1}: no stable equilibrium '
                                 f'({exc.code})') from None
            if float(np.linalg.norm(eq.ee_position - mid.config.ee_position)) > \
                    self.settings.jump_tolerance:
                raise _PathError(f'intermediate goal {k + 1}: forward statics settles '
                                 f'{_dist_mm(eq, mid.config)} mm away from the IK pose')
            self._check_waypoint(eq, passive, act)
            path.append(_Waypoint(act, passive, eq))
        return path

    # ------------------------------------------------------------------ timing
    def _timed(self, path, scale, result, t0):
        l0 = np.array([w.l0 for w in path])
        speeds = self.speeds * scale
        dt = np.max(np.abs(np.diff(l0, axis=0)) / speeds, axis=1) if len(l0) > 1 \
            else np.zeros(0)
        times = np.concatenate([[0.0], np.cumsum(dt)])
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(l0, axis=0), axis=1))])
        eqs = [w.eq for w in path]
        cables = None
        if not self.underactuated:  # the force-density IK commands every cable
            cables = np.array([solution_rest_lengths(self.model, w.passive, w.l0, w.eq)
                               for w in path])
        # every waypoint after the start had its actuators checked where it was made
        # (_follow, _check_waypoint); the start's, and the force-density IK's cables, here
        outside = _outside_travel(l0[:1], self._travel, self.names)
        if not outside and cables is not None:
            outside = _outside_travel(cables, self._cable_travel, self.model.cable_names)
        if outside:
            return self._empty('INFEASIBLE', f'no path within the travel limits: {outside}',
                               t0, result)
        ee = np.array([eq.ee_position for eq in eqs])
        jumps = np.linalg.norm(np.diff(ee, axis=0), axis=1) if len(ee) > 1 else np.zeros(1)
        plan = MotionPlan('OK', '', list(self.names), times, l0, cables, ee,
                          np.array([eq.ee_quat for eq in eqs]),
                          np.array([eq.actuator_tensions for eq in eqs]), result, None,
                          time.perf_counter() - t0,
                          {'arc': arc, 'cable_names': list(self.model.cable_names),
                           'largest_ee_step': float(np.max(jumps)), 'waypoints': len(path)})
        self._trail = path
        return plan


def _travel_arrays(travel, names):
    """Return (shortest, longest) rest lengths over ``names``, unbounded where not given."""
    travel = travel or {}
    low = np.array([float(travel[n][0]) if n in travel else -np.inf for n in names])
    high = np.array([float(travel[n][1]) if n in travel else np.inf for n in names])
    return low, high


def _outside_travel(rows, bounds, names):
    """Return '' or which rest length of ``rows`` (K, n) leaves its travel, and by how much."""
    low, high = bounds
    bad = (rows < low - 1e-9) | (rows > high + 1e-9)
    if not bad.any():
        return ''
    k, j = np.argwhere(bad)[0]
    return (f'{names[j]} would need a rest length of {rows[k, j] * 1000:.1f} mm, outside '
            f'its travel {low[j] * 1000:.1f} ... {high[j] * 1000:.1f} mm')


def _slerp(q0, q1, w):
    """Return the quaternion a fraction ``w`` of the way from q0 to q1 (xyzw)."""
    q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    dot = float(q0 @ q1)
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + w * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(min(1.0, dot))
    return (math.sin((1.0 - w) * theta) * q0 + math.sin(w * theta) * q1) / math.sin(theta)


def _mm(l0):
    return '(' + ', '.join(f'{v * 1000:.2f}' for v in l0) + ') mm'


def _dist_mm(a, b):
    return f'{float(np.linalg.norm(a.ee_position - b.ee_position)) * 1000:.2f}'
