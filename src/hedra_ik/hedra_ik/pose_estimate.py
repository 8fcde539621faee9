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
