"""
Pose estimate from the encoders: actuator rest lengths -> where the robot has settled.

The driver publishes every actuator's clustered rest length (m) as the ``position`` of
``/hedra/joint_states``. With the passive cables at their as-built rest lengths, the
forward-statics equilibrium for those rest lengths gives every body's pose and the
end-effector pose. No rclpy here; :mod:`hedra_ik.estimate_node` is the ROS wrapper.

The same rest lengths can hold the prototype in more than one stable equilibrium (the
branch depends on the path), so the estimate follows the robot's path: from the last
estimate (or, cold, from the upright reference equilibrium, as the robot is assembled) it
moves the rest lengths in steps of at most ``max_step`` (first-order predicted warm
starts), and a step whose end-effector lands farther from its linear prediction than
``branch_tol`` plus half the predicted motion is a *branch jump*: it is split in halves
down to ``min_step``, and only a jump that survives that (the branch really ends there:
the robot snaps too) is accepted. At 100 Hz joint states the change is far below
``max_step``: one warm solve and the check.

The encoders alone cannot tell the branches apart; the cable tensions can. The driver
reports each actuator's tension from its motor current, and :meth:`PoseEstimator.residual`
is measured minus estimated. It is large while the bodies still move after their motors
(they lag the quasi-static estimate) and stays large when the robot rests on another
equilibrium than the estimate's; :meth:`PoseEstimator.relocate` then solves the same rest
lengths from other starts (upright, the reach atlas's nearest entries, the estimate's) and
takes the equilibrium whose tensions match the measured ones.
"""

from dataclasses import dataclass
import math
import time

import numpy as np

from hedra_ik.forward_statics import ForwardStaticsError
from hedra_ik.kinematics import matrix_to_quat
from hedra_ik.solver import IKResult
from hedra_ik.underactuated import UnderactuatedIK


@dataclass
class Estimate:
    """One pose estimate (``ok`` False: no stable equilibrium, see ``code``/``message``)."""

    ok: bool
    code: str
    message: str
    actuator_rest_lengths: np.ndarray
    solve_time: float
    result: IKResult = None  # body poses, tensions (for markers and documents)
    equilibrium: object = None  # the ForwardStaticsResult

    @property
    def ee_position(self):
        """Return the estimated end-effector position (3,) in ``hedra_base``."""
        return self.equilibrium.ee_position

    @property
    def ee_quat(self):
        """Return the estimated end-effector orientation ``[x, y, z, w]``."""
        return self.equilibrium.ee_quat


class PoseEstimator:
    """Forward statics of one robot fed actuator rest lengths, following the robot's branch."""

    def __init__(self, profile='prototype', overrides=None, max_step=0.002, min_step=0.00025,
                 branch_tol=1e-3, **fs_options):
        """
        Build the model (as-built passive lengths from its reference solution).

        :param profile: an :class:`UnderactuatedIK`, an :class:`hedra_ik.solver.IKSolver`,
            or a profile name/dict
        :param max_step: largest rest-length change per continuation step, m
        :param min_step: a branch jump is accepted once the step is this small, m
        :param branch_tol: end-effector distance from the linear prediction that counts as a
            branch jump (plus half the predicted motion), m
        :param fs_options: options of :class:`hedra_ik.forward_statics.ForwardStatics`
        """
        if isinstance(profile, UnderactuatedIK):
            self.uik = profile
        else:
            self.uik = UnderactuatedIK(profile, overrides, **fs_options)
        self.model = self.uik.model
        self.max_step = max_step
        self.min_step = min_step
        self.branch_tol = branch_tol
        self.last = None
        self._last_l0 = None
        self.jumps = 0  # accepted branch jumps (snaps) so far
        self.rejected = 0  # jumps avoided by smaller steps so far

    def rest_lengths_from_joint_state(self, names, positions):
        """
        Return the actuator rest lengths (model order) from JointState names and positions.

        :raises ValueError: when an actuator is missing or a value is not finite
        """
        values = dict(zip(names, positions))
        missing = [a for a in self.model.actuator_names if a not in values]
        if missing:
            raise ValueError(f'joint state lacks actuator(s) {", ".join(missing)}')
        out = np.array([float(values[a]) for a in self.model.actuator_names])
        if not np.all(np.isfinite(out)):
            raise ValueError(f'joint state has a non-finite rest length: {out.tolist()}')
        return out

    def reset(self):
        """Forget the last estimate (the next one follows a path from the upright pose)."""
        self.last = None
        self._last_l0 = None

    def seed(self, equilibrium, actuator_rest_lengths):
        """
        Continue from a known equilibrium, e.g. the IK's predicted one for its command.

        :param equilibrium: a :class:`ForwardStaticsResult` at ``actuator_rest_lengths``
        """
        self.last = equilibrium
        self._last_l0 = np.asarray(actuator_rest_lengths, dtype=float).copy()

    def _step(self, eq, l0_from, l0_to):
        """
        Return (equilibrium at l0_to warm from eq, jumped) for one continuation step.

        Warm-started to first order; where the robot is soft that prediction can overshoot
        into another equilibrium's basin, so a step that misses it is solved again from
        ``eq`` itself, and a result that lands within ``branch_tol`` of ``eq``'s
        end-effector (plus the predicted motion) is no jump.
        """
        fs = self.uik.fs
        dxi = fs.rest_length_jacobian(eq)
        change = l0_to - l0_from
        step = dxi @ change
        predicted = (eq.ee_jacobian(self.model.h) @ step)[:3]
        limit = 0.5 * float(np.linalg.norm(predicted)) + self.branch_tol
        try:
            new = fs.solve_vectors(self.uik.passive_l0, l0_to, fs.displace(eq, step))
        except ForwardStaticsError:
            new = None
        if new is not None and \
                float(np.linalg.norm(new.ee_position - eq.ee_position - predicted)) <= limit:
            return new, False
        try:
            plain = fs.solve_vectors(self.uik.passive_l0, l0_to, eq)
        except ForwardStaticsError:
            plain = None
        if plain is not None and float(np.linalg.norm(plain.ee_position - eq.ee_position)) \
                <= float(np.linalg.norm(predicted)) + self.branch_tol:
            return plain, False
        if new is None:
            if plain is None:
                raise ForwardStaticsError('DIVERGED', 'no equilibrium from the last estimate')
            return plain, True
        return new, True

    def _follow(self, eq, l0_from, l0_to):
        """Move an equilibrium from l0_from to l0_to in checked steps (see the module)."""
        todo = [l0_to]
        span = float(np.max(np.abs(l0_to - l0_from)))
        count = max(1, int(np.ceil(span / self.max_step - 1e-9)))
        todo = [l0_from + (l0_to - l0_from) * (k / count) for k in range(count, 0, -1)]
        while todo:
            target = todo.pop()
            new, jumped = self._step(eq, l0_from, target)
            if jumped and float(np.max(np.abs(target - l0_from))) > self.min_step:
                todo.extend([target, 0.5 * (l0_from + target)])
                self.rejected += 1
                continue
            if jumped:
                self.jumps += 1
            eq, l0_from = new, target
        return eq

    @staticmethod
    def residual(estimate, measured_tensions):
        """Return measured minus estimated actuator tensions (N, model order)."""
        return np.asarray(measured_tensions, dtype=float) - \
            estimate.equilibrium.actuator_tensions

    def relocate(self, actuator_rest_lengths, measured_tensions, starts=6):
        """
        Return the estimate whose tensions best match the measured ones, or None.

        Forward statics at the rest lengths from the upright pose, the ``starts`` reach-atlas
        entries nearest in rest lengths and the last estimate; None unless one of them
        matches better than the last estimate (by at least half its largest residual). A
        found one becomes the estimate the next :meth:`estimate` follows.
        """
        start_time = time.perf_counter()
        l0 = np.asarray(actuator_rest_lengths, dtype=float).reshape(-1)
        measured = np.asarray(measured_tensions, dtype=float).reshape(-1)
        uik, fs = self.uik, self.uik.fs
        atlas = uik.atlas()
        nearest = np.argsort(np.max(np.abs(atlas.l0 - l0), axis=1))[:starts]
        candidates = [uik.ik.reference.config] + [atlas.equilibria[i] for i in nearest]
        current = None
        if self.last is not None:
            candidates.append(self.last)
            current = float(np.max(np.abs(measured - self.last.actuator_tensions)))
        best, best_off = None, math.inf
        for start in candidates:
            try:
                eq = fs.solve_vectors(uik.passive_l0, l0, start)
            except ForwardStaticsError:
                continue
            off = float(np.max(np.abs(measured - eq.actuator_tensions)))
            if off < best_off:
                best, best_off = eq, off
        if best is None or (current is not None and best_off > 0.5 * current):
            return None
        self.last, self._last_l0 = best, l0.copy()
        return self._estimate_of(best, l0, start_time)

    def estimate(self, actuator_rest_lengths):
        """
        Estimate body and end-effector poses for actuator rest lengths (m, model order).

        Followed from the last estimate (cold: from the reference equilibrium) in checked
        steps; when that fails (no equilibrium on the way) a direct solve from the last
        estimate, then from the reference pose. A failure keeps the last good estimate.
        """
        start_time = time.perf_counter()
        l0 = np.asarray(actuator_rest_lengths, dtype=float).reshape(-1)
        uik = self.uik
        if self.last is not None:
            eq0, l0_0 = self.last, self._last_l0
        else:
            eq0, l0_0 = uik.reference_eq, uik.reference_l0
        error = None
        eq = None
        if l0.shape == l0_0.shape and np.all(np.isfinite(l0)) and np.all(l0 > 0.0):
            try:
                eq = self._follow(eq0, l0_0, l0)
            except ForwardStaticsError as exc:
                error = exc
        for start in ([self.last] if self.last is not None else []) + \
                [uik.ik.reference.config]:
            if eq is not None:
                break
            try:
                eq = uik.fs.solve_vectors(uik.passive_l0, l0, start)
            except ForwardStaticsError as exc:
                error = exc
        if eq is None:
            return Estimate(False, error.code, str(error), l0,
                            time.perf_counter() - start_time)
        self.last, self._last_l0 = eq, l0.copy()
        return self._estimate_of(eq, l0, start_time)

    def _estimate_of(self, eq, l0, start_time):
        uik = self.uik
        config = uik.equilibrium_configuration(eq)
        statics = uik.equilibrium_statics(eq, l0, config)
        result = IKResult('OK', '', eq.ee_position.tolist(), eq.ee_quat.tolist(),
                          self.model, config=config, statics=statics)
        result.residual = statics.residual
        result.solve_time = time.perf_counter() - start_time
        return Estimate(True, 'OK', '', l0, result.solve_time, result, eq)


class _Poses:
    """Body poses in the shape :meth:`ForwardStatics.displace` takes."""

    def __init__(self, rotations, positions):
        self.rotations, self.positions = rotations, positions


class DampedPose:
    """
    Where the bodies are now, not where they will rest: a damped model of the robot.

    The pose estimate is quasi-static; the bodies lag it. This model moves them as
    ``C dxi/dt = -grad V(xi; L0)`` (inertia left out: where the lag matters, at soft poses,
    the motion is overdamped) with the damping ``C`` of absolute body velocities
    (``body_damping`` N s/m and ``body_angular_damping`` N m s/rad per free body) and of
    the cables' stretch rates (``c = 2 cable_damping_ratio sqrt(K m)``, ``m`` the lightest
    free body's mass, on every passive cable and clustered actuator), one implicit Euler
    step ``(C / dt + H) dxi = -g`` per encoder reading, ``H`` and ``g`` the forward statics'
    exact Hessian and gradient at the current poses. With no damping it is the equilibrium
    (a Newton step). On the simulated prototype, with the simulation's damping, it follows
    the simulated end-effector's slow creep to within 0.1-1 mm (hedra_sim's tests).
    """

    def __init__(self, uik, body_damping, body_angular_damping, cable_damping_ratio=0.0):
        """
        Set the damping; the poses come with :meth:`reset`.

        :param uik: the :class:`UnderactuatedIK` whose model and passive lengths to use
        :param body_damping: N s/m, one per free body (or one for all)
        :param body_angular_damping: N m s/rad, one per free body (or one for all)
        :param cable_damping_ratio: of every cable's stretch rate (0: none)
        :raises ValueError: on a negative, non-finite or wrongly sized damping
        """
        model = uik.model
        free = model.n_bodies - 1
        self.uik, self.fs = uik, uik.fs
        diag = []
        for name, value in (('body_damping', body_damping),
                            ('body_angular_damping', body_angular_damping)):
            value = np.atleast_1d(np.asarray(value, dtype=float)).reshape(-1)
            if value.size == 1:
                value = np.full(free, value[0])
            if value.size != free or not np.all(np.isfinite(value)) or np.any(value < 0.0):
                raise ValueError(f'{name} must be {free} numbers >= 0 (one per free body), '
                                 f'got {value.tolist()}')
            diag.append(value)
        ratio = float(cable_damping_ratio)
        if not math.isfinite(ratio) or ratio < 0.0:
            raise ValueError(f'cable_damping_ratio must be a number >= 0, got {ratio!r}')
        self._body = np.repeat(np.stack(diag, axis=1), 3, axis=1).reshape(-1)
        masses = [model.body_mass + (model.payload_mass if k == free else 0.0)
                  for k in range(1, model.n_bodies)]
        m_min = min(masses)
        fs = self.fs
        self._cable_c = np.where(fs.passive, 2.0 * ratio * np.sqrt(fs.stiffness * m_min), 0.0)
        self._act_c = 2.0 * ratio * np.sqrt(fs.act_k * m_min)
        self._body_of_a = fs.ia // 4
        self._body_of_b = fs.ib // 4
        self.poses = None

    @property
    def damped(self):
        """Tell whether any damping is set (else the model is the equilibrium)."""
        return bool(np.any(self._body > 0.0) or np.any(self._cable_c > 0.0))

    def reset(self, equilibrium):
        """Start from the bodies at rest in ``equilibrium`` (rotations, positions)."""
        self.poses = _Poses(np.array(equilibrium.rotations), np.array(equilibrium.positions))

    def _damping(self, ev, positions):
        """Return ``C`` (6(N-1) square) at the poses of the evaluation ``ev``."""
        fs = self.fs
        dof = fs.dof
        nodes = ev.nodes
        u = ev.units
        jl = np.zeros((fs.m, dof))  # dl_s / dxi: [u, r x u] on the b end, minus on the a end
        for ends, sign in ((fs.ib, 1.0), (fs.ia, -1.0)):
            body = ends // 4
            rel = nodes[ends] - positions[body]
            rows = np.flatnonzero(body > 0)
            cols = 6 * (body[rows] - 1)
            for j in range(3):
                jl[rows, cols + j] += sign * u[rows, j]
            moment = np.cross(rel[rows], u[rows])
            for j in range(3):
                jl[rows, cols + 3 + j] += sign * moment[:, j]
        ja = fs.route @ jl
        out = (jl.T * self._cable_c) @ jl + (ja.T * self._act_c) @ ja
        out[np.diag_indices(dof)] += self._body
        return out

    def step(self, actuator_rest_lengths, dt):
        """
        Move the bodies ``dt`` s on at the rest lengths; return (ee position, ee quat, tensions).

        ``tensions`` are the actuators' at the poses before the step (N). Call
        :meth:`reset` first.
        """
        fs, uik = self.fs, self.uik
        act = np.asarray(actuator_rest_lengths, dtype=float).reshape(-1)
        p = self.poses
        ev = fs.evaluate(p.rotations, p.positions, uik.passive_l0, act)
        matrix = ev.hessian + self._damping(ev, p.positions) / max(float(dt), 1e-6)
        try:
            move = np.linalg.solve(matrix, -ev.gradient)
        except np.linalg.LinAlgError:
            move = np.zeros_like(ev.gradient)
        if not np.all(np.isfinite(move)):
            move = np.zeros_like(ev.gradient)
        self.poses = _Poses(*fs.displace(p, move))
        return self.ee_pose() + (np.array(ev.actuator_tensions),)

    def ee_pose(self):
        """Return (ee position (3,), ee quaternion xyzw) of the current poses."""
        model = self.uik.model
        rot, pos = self.poses.rotations, self.poses.positions
        ee_rot = rot[-1] @ model.ee_orientation_local()
        return pos[-1] + rot[-1][:, 2] * model.h, np.asarray(matrix_to_quat(ee_rot))
