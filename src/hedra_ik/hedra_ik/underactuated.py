"""
Underactuated IK: the actuator rest lengths whose equilibrium puts the end-effector nearest a goal.

For a robot whose passive cables are fixed at their as-built rest lengths (profile
``prototype``: three clustered actuators), the reachable end-effector poses form a
3-parameter family: three rest lengths set bend direction, bend angle and contraction; the
twist about the end-effector axis (and, for a given position, the whole orientation)
follows from them. For a goal this module finds the actuator rest lengths ``L0`` minimising

- ``position`` mode: ``|p_ee(L0) - p_goal|^2`` (orientation free), or
- ``pose`` mode: ``|p_ee - p_goal|^2 + w^2 |log(R_ee R_goal^T)|^2`` (``w`` in m/rad,
  default the reach ``(N-1) rho h + h``),

where ``p_ee(L0), R_ee(L0)`` is the forward-statics equilibrium
(:class:`hedra_ik.forward_statics.ForwardStatics`). Gauss-Newton / Levenberg-Marquardt on
the unknowns ``L0`` with the analytic Jacobian of the equilibrium (implicit
differentiation, ``dxi/dL0 = -H^-1 dg/dL0``), in a trust region on ``max |dL0|`` so that
every equilibrium is warm-started (first-order predicted) from the last one and stays on
its branch. Starts: the last goal's solution and the reference (upright) equilibrium,
then the reach atlas (:class:`Atlas`, equilibria along quasi-static ramps, built once per
robot model and process), every start ranked by the predicted cost of one linearised step.

What "reachable" means (the result's code):

- ``position`` mode: OK when the equilibrium's end-effector is within ``position_tol``
  (default the profile's ``tolerances.position``, 1e-6 m) of the goal.
- ``pose`` mode: OK when the position is within ``position_tol`` and the orientation
  error, split into *tilt* (the angle between the goal's and the equilibrium's
  end-effector z axes: bend direction and angle) and *twist* (the rest, a rotation about
  the end-effector z axis), has tilt <= ``orientation_tol`` and |twist| <= ``twist_tol``
  (both default to the profile's ``tolerances.orientation``, 1e-6 rad). A pose that three
  cables reach (e.g. a forward-statics equilibrium of some rest lengths) comes back OK with
  errors ~1e-9 m / 1e-8 rad; one with an independent twist (or a position and tilt no
  equilibrium has) is UNREACHABLE, with tilt and twist errors stated separately, and the
  nearest reachable pose (the least weighted cost above) as its best-effort solution.
- either mode: the equilibrium's bend must be within ``limits.max_bend``, every actuator at
  least ``min_actuator_tension`` taut, every rest length above ``l0_min``.

The result is an :class:`hedra_ik.solver.IKResult` whose document is the usual
``hedra.solution/1`` (passive cables at as-built lengths, body poses and tensions of the
equilibrium).
"""

from dataclasses import dataclass
import json
import math
import time

import numpy as np

from hedra_ik import kinematics
from hedra_ik.forward_statics import (ForwardStatics, ForwardStaticsError, log_so3, skew,
                                      solution_rest_lengths)
from hedra_ik.solver import (BASE_FRAME, check_goal, check_shape, goal_tolerances, IKResult,
                             IKSolver, POSE, POSITION, POSITION_TILT)
from hedra_ik.statics import StaticsResult


@dataclass(frozen=True)
class Target:
    """A checked goal: position (3,), rotation (3, 3) or None, mode and tolerances."""

    position: np.ndarray
    rotation: np.ndarray
    mode: str
    position_tol: float
    tilt_tol: float
    twist_tol: float


_ATLAS_CACHE = {}  # model fingerprint -> Atlas (shared by every IK of the same robot)


def _fingerprint(model):
    """Return a key of everything the equilibria depend on (profile and as-built lengths)."""
    built = sorted(model.as_built_rest_lengths.items())
    return json.dumps([model.profile, built], sort_keys=True, default=str)


def rotation_error(rot, goal_rot):
    """
    Return (angle, tilt, twist) of the rotation from ``rot`` to ``goal_rot`` (rad).

    ``angle`` is the whole rotation angle, ``tilt`` the angle between the two z axes (the
    swing) and ``twist`` the signed remainder about z (swing-twist split of
    ``rot^T goal_rot``), all computed without the cancellation of ``acos`` near 0.
    """
    rel = rot.T @ goal_rot
    angle = float(np.linalg.norm(log_so3(rel)))
    z_a, z_b = rot[:, 2], goal_rot[:, 2]
    cross = np.cross(z_a, z_b)
    tilt = math.atan2(float(np.linalg.norm(cross)), float(z_a @ z_b))
    quat = kinematics.matrix_to_quat(rel)
    twist = 2.0 * math.atan2(float(quat[2]), float(quat[3]))
    if twist > math.pi:
        twist -= 2.0 * math.pi
    return angle, tilt, twist


def left_jacobian_inverse(phi):
    """Return J_l(phi)^-1 of SO(3): log(exp(w) exp(phi)) = phi + J_l^-1 w + O(w^2)."""
    theta = float(np.linalg.norm(phi))
    k = skew(phi)
    if theta < 1e-6:
        return np.eye(3) - 0.5 * k + (k @ k) / 12.0
    coef = 1.0 / theta ** 2 - (1.0 + math.cos(theta)) / (2.0 * theta * math.sin(theta))
    return np.eye(3) - 0.5 * k + coef * (k @ k)


def _log_batch(rel):
    """Return rotation vectors of rotation matrices (k, 3, 3) (for ranking starts)."""
    v = 0.5 * np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0],
                        rel[:, 1, 0] - rel[:, 0, 1]], axis=1)
    s = np.linalg.norm(v, axis=1)
    c = 0.5 * (rel[:, 0, 0] + rel[:, 1, 1] + rel[:, 2, 2] - 1.0)
    angle = np.arctan2(s, c)
    return v * np.where(s > 1e-12, angle / np.maximum(s, 1e-300), 1.0)[:, None]


class Atlas:
    """
    Equilibria along quasi-static ramps of the actuator rest lengths, with linear models.

    Pull direction phi (every ``step_deg``) shortens actuator a by
    ``s cos(phi - 120 a deg)`` for s up to ``reach`` in ``ramp_step`` steps, with a common
    shortening c of every actuator (each of ``contractions``, applied over the first
    steps), each equilibrium warm-started, first-order predicted, from the last: a slowly
    moving robot (:func:`hedra_ik.reach.ramp`); plus a pure common shortening. A ramp ends
    at a forward-statics failure or a snap (the end-effector jumps more than 10 mm: another
    branch). Every ``keep``-th equilibrium is kept with ``d(ee position, ee rotation
    vector)/dL0``; the reference equilibrium is the first entry. The prototype's equilibria
    depend on the path, so these are starts on the branch a robot moved along from upright.
    """

    def __init__(self, uik, step_deg=30.0, reach=0.06, ramp_step=0.001, keep=4,
                 contractions=(0.0, 0.006, 0.012)):
        """Build the atlas of an :class:`UnderactuatedIK` (about two thousand equilibria)."""
        from hedra_ik.reach import ramp
        fs = uik.fs
        start = time.perf_counter()
        entries = [(uik.reference_l0.copy(), uik.reference_eq)]
        for c in contractions:
            for phi in np.radians(np.arange(0.0, 360.0 - 1e-9, step_deg)):
                points = ramp(uik, phi, c, reach, ramp_step, keep_equilibria=True)
                entries += [(p.actuator_rest_lengths, p.equilibrium)
                            for i, p in enumerate(points) if i % keep == keep - 1]
        eq, last_l0 = uik.reference_eq, uik.reference_l0
        for i, s_len in enumerate(np.arange(ramp_step, reach + 1e-12, ramp_step)):
            l0 = uik.reference_l0 - s_len
            try:
                new = fs.solve_vectors(uik.passive_l0, l0, fs.predict(eq, last_l0, l0))
            except ForwardStaticsError:
                break
            if np.linalg.norm(new.ee_position - eq.ee_position) > 0.01:
                break  # snapped: the branch ends here
            eq, last_l0 = new, l0
            if i % keep == keep - 1:
                entries.append((l0, eq))
        self.l0 = np.array([l0 for l0, _ in entries])
        self.equilibria = [eq for _, eq in entries]
        self.positions = np.array([eq.ee_position for eq in self.equilibria])
        self.rotations = np.array([eq.ee_rotation for eq in self.equilibria])
        self.jacobians = np.array([uik.pose_jacobian(eq) for eq in self.equilibria])
        self.build_time = time.perf_counter() - start

    def __len__(self):
        """Return the number of entries."""
        return len(self.equilibria)


class UnderactuatedIK:
    """Goal -> actuator rest lengths through forward statics (passive cables as built)."""

    def __init__(self, profile='prototype', overrides=None, position_tol=None,
                 orientation_tol=None, twist_tol=None, rotation_weight=None, max_iter=40,
                 min_actuator_tension=None, perturbation=1e-4, **fs_options):
        """
        Build the force-density solver (reference, as-built lengths) and forward statics.

        :param profile: an :class:`IKSolver`, a :class:`RobotModel`, or a profile name/dict
        :param overrides: profile field overrides
        :param position_tol: reachable when the position error is within this, m
            (default: the profile's ``tolerances.goal_position``); a goal may set its own
        :param orientation_tol: pose and position_tilt modes: reachable when the tilt error
            (angle between the end-effector z axes) is within this, rad (default:
            ``tolerances.goal_angle``)
        :param twist_tol: pose mode: reachable when the twist error (about the end-effector
            z axis) is within this, rad (default: ``orientation_tol``)
        :param rotation_weight: pose mode: metres per radian of orientation error in the
            cost (default: the reach ``(N-1) rho h + h``)
        :param max_iter: Levenberg-Marquardt iteration cap per start
        :param min_actuator_tension: every actuator is kept at least this taut, N (a goal
            that needs less is UNREACHABLE; default: the profile's ``min_actuator_tension``)
        :param perturbation: an answer must hold under a nudge of this size, m
        :param fs_options: options of :class:`ForwardStatics`
        """
        self.ik = profile if isinstance(profile, IKSolver) else IKSolver(profile, overrides)
        self.model = self.ik.model
        model = self.model
        self.fs = ForwardStatics(model, **fs_options)
        tol = model.tolerances
        self.position_tol = tol['goal_position'] if position_tol is None else position_tol
        self.orientation_tol = tol['goal_angle'] if orientation_tol is None \
            else orientation_tol
        self.twist_tol = self.orientation_tol if twist_tol is None else twist_tol
        reach = (model.n_bodies - 1) * model.spacing + model.h
        self.rotation_weight = reach if rotation_weight is None else rotation_weight
        self.max_iter = max_iter
        self.min_actuator_tension = model.min_actuator_tension if min_actuator_tension is None \
            else min_actuator_tension
        self.perturbation = perturbation
        self.initial_radius = 0.004  # m of actuator rest length per step
        self.max_radius = 0.008
        self.branch_tol = 1e-3  # m of end-effector motion off the linear prediction
        self.use_atlas = True
        self.quick_iter = 8  # iterations for the quick starts before the atlas is tried
        self.atlas_starts = 3
        self.start_spacing = 0.005  # m of rest length between the atlas starts tried
        self.passive_l0, _ = self.fs.rest_vectors(None, self.ik.reference.statics
                                                  .actuator_rest_lengths)
        ref = self.ik.reference
        self.reference_l0 = np.array(ref.statics.actuator_rest_lengths, dtype=float)
        self.reference_eq = self.fs.solve_vectors(self.passive_l0, self.reference_l0,
                                                  ref.config)
        self._last = None  # last goal's equilibrium (warm start)
        self._last_l0 = None

    def warm_up(self):
        """Build the reach atlas now (about 1 s once per robot model) rather than in a goal."""
        self.atlas()
        return self

    def seed(self, equilibrium, actuator_rest_lengths):
        """
        Start the next goal from a known equilibrium (e.g. where the robot is now).

        :param equilibrium: a :class:`ForwardStaticsResult` at ``actuator_rest_lengths``
        """
        self._last = equilibrium
        self._last_l0 = np.array(actuator_rest_lengths, dtype=float).reshape(-1)

    def forget(self):
        """Forget the last goal's solution (the next goal is solved cold)."""
        self._last = None
        self._last_l0 = None

    # ------------------------------------------------------------------ equilibrium
    def equilibrium(self, actuator_rest_lengths, start=None):
        """
        Return the forward-statics equilibrium for actuator rest lengths (as-built passive).

        :raises ForwardStaticsError: see :meth:`ForwardStatics.solve`
        """
        act = np.asarray(actuator_rest_lengths, dtype=float)
        if start is None:
            start = self._last if self._last is not None else self.ik.reference.config
        return self.fs.solve_vectors(self.passive_l0, act, start)

    def pose_jacobian(self, eq, dxi=None):
        """Return d(ee position, ee rotation vector)/dL0 (6, n_act) at an equilibrium."""
        if dxi is None:
            dxi = self.fs.rest_length_jacobian(eq)
        return eq.ee_jacobian(self.model.h) @ dxi

    def _residual(self, eq, target):
        """
        Return (residual, d residual / d xi, d residual / d L0 direct part).

        Rows: position error (m); in pose mode the weighted orientation error; then, per
        actuator, the tension shortfall ``(f_min - f_a)_+ / K_a`` (m), which keeps every
        actuator taut (a slack actuator does not move the end-effector and would stall the
        least squares on a flat, kinked cost).
        """
        pos_err = eq.ee_position - target.position
        jac = eq.ee_jacobian(self.model.h)
        if target.mode == POSITION:
            res, jac = pos_err, jac[:3]
        elif target.mode == POSITION_TILT:
            # the z axis turns as dz = w x z: d z / d xi = -[z]x d w / d xi
            z_ee = eq.ee_rotation[:, 2]
            res = np.concatenate([pos_err, self.rotation_weight *
                                  (z_ee - target.rotation[:, 2])])
            jac = np.vstack([jac[:3], -self.rotation_weight * (skew(z_ee) @ jac[3:])])
        else:
            rot_err = log_so3(eq.ee_rotation @ target.rotation.T)
            res = np.concatenate([pos_err, self.rotation_weight * rot_err])
            # d log(exp(w) E) / dw = J_l^-1(log E): exact also far from the goal
            jac[3:] = self.rotation_weight * (left_jacobian_inverse(rot_err) @ jac[3:])
        short = (self.min_actuator_tension - eq.actuator_tensions) / self.fs.act_k
        active = short > 0.0
        # f_a = K_a (J_a xi - L0_a): d short/dxi = -J_a, d short/dL0 = +1 (active rows)
        t_rows = -eq.actuator_jacobian * active[:, None]
        res = np.concatenate([res, np.where(active, short, 0.0)])
        jac = np.vstack([jac, t_rows])
        direct = np.zeros((len(res), len(short)))
        direct[-len(short):] = np.diag(active.astype(float))
        return res, jac, direct

    def _lm(self, l0, eq, target, max_iter=None):
        """
        Levenberg-Marquardt from an equilibrium ``eq`` at ``l0``.

        Returns (eq, l0, iterations, path): ``path`` lists the accepted (eq, l0) from the
        start, each a warm-started step of the last (the way a slowly moving robot goes).

        The step is also held inside a trust region on ``max |dL0|`` (grown on good
        agreement between predicted and actual cost decrease, shrunk otherwise) so that
        every equilibrium is warm-started close to the last one and stays on its branch
        (the prototype snaps between branches when a passive rim cable goes slack).
        """
        fs = self.fs
        self.stalled = False  # set when no step within the trust region lowers the cost
        eq, l0 = self._retension(eq, l0)
        path = [(eq, l0)]
        res, jac_x, direct = self._residual(eq, target)
        cost = float(res @ res)
        lam = 1e-9
        radius = self.initial_radius
        it = 0
        tiny = (0.01 * target.position_tol) ** 2
        for it in range(1, (max_iter or self.max_iter) + 1):
            if cost <= tiny:
                break
            dxi = fs.rest_length_jacobian(eq)
            jac = jac_x @ dxi + direct
            jtj, jtr = jac.T @ jac, jac.T @ res
            if not np.any(jtj):
                break  # every actuator slack: nothing moves the end-effector
            improved = small = crawl = False
            diag = np.diag(np.diag(jtj)) + 1e-12 * np.trace(jtj) * np.eye(len(l0))
            for _ in range(12):
                step = -np.linalg.solve(jtj + lam * diag, jtr)
                size = float(np.max(np.abs(step)))
                if size > radius:
                    step *= radius / size
                predicted = cost - float(np.sum((res + jac @ step) ** 2))
                trial = np.maximum(l0 + step, 0.2 * l0)
                start = fs.displace(eq, dxi @ (trial - l0))
                try:
                    eq_t = fs.solve_vectors(self.passive_l0, trial, start)
                except ForwardStaticsError:
                    radius *= 0.25
                    lam *= 10.0
                    continue
                res_t, jac_t, direct_t = self._residual(eq_t, target)
                cost_t = float(res_t @ res_t)
                if self._jumped(res, res_t, jac @ step):
                    radius *= 0.5
                    continue
                if cost_t < cost:
                    ratio = (cost - cost_t) / max(predicted, 1e-300)
                    if ratio > 0.5:
                        radius = min(2.0 * radius, self.max_radius)
                        lam = max(lam / 10.0, 1e-12)
                    elif ratio < 0.1:
                        radius *= 0.5
                    improved = True
                    small = float(np.max(np.abs(trial - l0))) <= 1e-13
                    eq_t, trial = self._retension(eq_t, trial)
                    res_t, jac_t, direct_t = self._residual(eq_t, target)
                    eq, l0, res, jac_x, direct = eq_t, trial, res_t, jac_t, direct_t
                    path.append((eq, l0))
                    # crawling (< 1e-4 of the cost per step, e.g. along a kink where a
                    # passive cable goes slack): as good as stalled
                    crawl = cost - float(res_t @ res_t) < 1e-4 * cost
                    cost = float(res_t @ res_t)
                    break
                radius *= 0.25
                lam *= 4.0
            if not improved or small or (crawl and cost > tiny):
                self.stalled = not improved or crawl
                break
        return eq, l0, it, path

    def _jumped(self, res, res_new, predicted_change):
        """
        Return True when a step left the equilibrium branch it started on.

        The same rest lengths can hold the prototype in more than one stable equilibrium;
        a warm-started equilibrium that moved far from the linear prediction (by more than
        half the predicted change plus ``branch_tol``) snapped to another one.
        """
        miss = float(np.linalg.norm(res_new - res - predicted_change))
        return miss > 0.5 * float(np.linalg.norm(predicted_change)) + self.branch_tol

    def _retension(self, eq, l0):
        """
        Move a slack actuator's rest length to just below its route length.

        A slack actuator does not move the equilibrium, so its Jacobian column is zero and
        the least-squares step would never shorten it again; at the taut boundary the
        equilibrium is the same (to a tension of ``K_a L 1e-9``) and the column is live.
        """
        slack = eq.actuator_tensions <= 0.0
        if not np.any(slack):
            return eq, l0
        taut_l0 = l0.copy()
        route_len = self.fs.route @ eq.lengths
        taut_l0[slack] = route_len[slack] * (1.0 - 1e-9)
        try:
            return self.fs.solve_vectors(self.passive_l0, taut_l0, eq), taut_l0
        except ForwardStaticsError:
            return eq, l0

    # ------------------------------------------------------------------ starts
    def atlas(self):
        """Return the reach :class:`Atlas` of this robot (built once per process on first use)."""
        key = _fingerprint(self.model)
        atlas = _ATLAS_CACHE.get(key)
        if atlas is None:
            atlas = _ATLAS_CACHE[key] = Atlas(self)
        return atlas

    def _rank(self, l0s, positions, rotations, jacobians, target, count,
              avoid=()):
        """
        Return the indices of the ``count`` starts with the least predicted cost.

        The prediction is one linearised (Gauss-Newton) step from each start, held to
        ``max_radius`` of rest-length change: a cheap, vectorised guess of how close the
        start's branch comes to the goal.
        """
        res = positions - target.position
        jac = jacobians[:, :3]
        if target.mode == POSE:
            rot_err = _log_batch(rotations @ target.rotation.T)
            res = np.concatenate([res, self.rotation_weight * rot_err], axis=1)
            jac = np.concatenate([jac, self.rotation_weight * jacobians[:, 3:]], axis=1)
        elif target.mode == POSITION_TILT:
            z_ee = rotations[:, :, 2]
            res = np.concatenate([res, self.rotation_weight * (z_ee - target.rotation[:, 2])],
                                 axis=1)
            jac = np.concatenate([jac, -self.rotation_weight * (skew(z_ee) @ jacobians[:, 3:])],
                                 axis=1)
        jt = jac.transpose(0, 2, 1)
        jtj = jt @ jac + 1e-12 * np.eye(jac.shape[2])
        step = -np.linalg.solve(jtj, (jt @ res[:, :, None]))[:, :, 0]
        size = np.abs(step).max(axis=1)
        step *= np.minimum(1.0, 2.0 * self.max_radius / np.maximum(size, 1e-300))[:, None]
        after = res + (jac @ step[:, :, None])[:, :, 0]
        cost = np.einsum('ij,ij->i', after, after)
        chosen, taken = [], [np.asarray(a) for a in avoid]
        for i in np.argsort(cost):  # the best, then others start_spacing of L0 apart
            if all(np.max(np.abs(l0s[i] - t)) > self.start_spacing for t in taken):
                chosen.append(i)
                taken.append(l0s[i])
                if len(chosen) == count:
                    break
        return chosen

    def _quick_starts(self):
        """Return the last goal's solution (if any) and the reference equilibrium."""
        starts = [(self.reference_l0.copy(), self.reference_eq)]
        if self._last is not None:
            starts.insert(0, (self._last_l0.copy(), self._last))
        return starts

    def _ranked(self, starts, target, count, atlas=None, avoid=()):
        """Return up to ``count`` (l0, eq) starts: the given ones and the atlas's, ranked."""
        l0s = [l0 for l0, _ in starts]
        eqs = [eq for _, eq in starts]
        pos = [eq.ee_position for eq in eqs]
        rot = [eq.ee_rotation for eq in eqs]
        jac = [self.pose_jacobian(eq) for eq in eqs]
        if atlas is not None:
            l0s += list(atlas.l0)
            eqs += atlas.equilibria
            pos, rot = np.vstack([np.reshape(pos, (-1, 3)), atlas.positions]), \
                np.concatenate([np.reshape(rot, (-1, 3, 3)), atlas.rotations])
            jac = np.concatenate([np.reshape(jac, (-1, 6, len(self.reference_l0))),
                                  atlas.jacobians])
        order = self._rank(np.asarray(l0s), np.asarray(pos), np.asarray(rot),
                           np.asarray(jac), target, count, avoid)
        return [(np.array(l0s[i], dtype=float), eqs[i]) for i in order]

    # ------------------------------------------------------------------ goals
    def _reached(self, eq, target):
        if float(np.linalg.norm(eq.ee_position - target.position)) > target.position_tol:
            return False
        if target.mode == POSITION:
            return True
        _, tilt, twist = rotation_error(eq.ee_rotation, target.rotation)
        return tilt <= target.tilt_tol and (target.mode == POSITION_TILT or
                                            abs(twist) <= target.twist_tol)

    def _solve(self, target, start_time):
        """
        Solve from the best-ranked start (few iterations), then the best-ranked atlas starts.

        Starts are the last goal's solution, the reference equilibrium and, once built, the
        atlas; the second stage (which builds the atlas on first need) also ranks where the
        first stage stopped; the last resort is the reference, if not tried yet.
        """
        best, error, total = None, None, 0
        cached = _ATLAS_CACHE.get(_fingerprint(self.model)) if self.use_atlas else None
        starts = self._quick_starts()
        plan = self._ranked(starts, target, 1, cached)
        tried = []
        for stage in range(3):
            if stage == 1:
                if not self.use_atlas:
                    continue
                plan = self._ranked(starts, target, self.atlas_starts,
                                    self.atlas(), avoid=tried)
            elif stage == 2:  # last resort: the whole way from upright
                if any(np.array_equal(t, self.reference_l0) for t in tried):
                    break
                plan = [(self.reference_l0.copy(), self.reference_eq)]
            cap = self.quick_iter if stage == 0 else self.max_iter
            for l0, eq in plan:
                tried.append(l0)
                try:
                    eq, l0, iters, path = self._lm(l0, eq, target, cap)
                except ForwardStaticsError as exc:
                    error = exc
                    continue
                total += iters
                res, _, _ = self._residual(eq, target)
                cost = float(res @ res)
                if best is None or cost < best[0]:
                    best = (cost, eq, l0, path)
                if self._reached(eq, target):
                    return self._finish(eq, l0, total, target, start_time, path)
                if self._stationary(eq, target):
                    # a smooth least-squares minimum off the goal: the nearest reachable
                    # pose from the best-ranked start (other starts would cost ~40
                    # iterations each); a stalled start (a kink where a passive cable goes
                    # slack) leaves the next atlas start to try
                    _, eq, l0, path = best
                    return self._finish(eq, l0, total, target, start_time, path)
                starts.append((l0, eq))
        if best is None:
            return self._failure(error, target, start_time)
        _, eq, l0, path = best
        return self._finish(eq, l0, total, target, start_time, path)

    def _stationary(self, eq, target, tol=1e-6):
        """
        Return True at a least-squares minimum: the residual orthogonal to what L0 moves.

        ``|J^T r| <= tol |J| |r|`` with ``J = d residual / dL0`` (a slack or untaut
        actuator's rows included), i.e. no direction of the rest lengths reduces the cost.
        """
        res, jac_x, direct = self._residual(eq, target)
        jac = jac_x @ self.fs.rest_length_jacobian(eq) + direct
        scale = float(np.linalg.norm(jac)) * float(np.linalg.norm(res))
        return scale > 0.0 and float(np.linalg.norm(jac.T @ res)) <= tol * scale

    def _finish(self, eq, l0, total, target, start_time, path=()):
        """
        Judge the answer (a best effort is always an equilibrium the robot can keep).

        An equilibrium that a small nudge topples is replaced by the path's last one that
        holds.
        """
        unstable = None
        if not self.holds_under_perturbation(eq, l0):
            unstable = eq
            eq, l0 = self._last_holding(list(path)[:-1])
        self._last, self._last_l0 = eq, np.array(l0, dtype=float)
        result = self._result(eq, l0, total, target, start_time, unstable)
        return result

    def _last_holding(self, path):
        """
        Return the last (eq, l0) of a path that holds under the nudge.

        Bisection: a path from a stable start leaves stability once, where it nears a
        fold. The reference equilibrium when even the start does not hold.
        """
        if not path or not self.holds_under_perturbation(*path[0]):
            return self.reference_eq, self.reference_l0.copy()
        good, bad = 0, len(path)
        while bad - good > 1:
            mid = (good + bad) // 2
            if self.holds_under_perturbation(*path[mid]):
                good = mid
            else:
                bad = mid
        return path[good]

    def holds_under_perturbation(self, eq, l0):
        """
        Return True when the equilibrium comes back after a nudge of ``perturbation`` m.

        The nudge moves the bodies along the softest mode of the reduced Hessian (both
        signs), scaled so that no body point moves more than ``perturbation``; forward
        statics from there must return to within a tenth of the nudge. A positive definite
        Hessian alone does not show this: near a fold the basin can be smaller than any
        disturbance the real robot meets.
        """
        return self.fs.holds_under_perturbation(self.passive_l0, l0, eq, self.perturbation)

    def _failure(self, exc, target, start_time):
        quat = None if target.rotation is None else \
            kinematics.matrix_to_quat(target.rotation).tolist()
        code = exc.code if isinstance(exc, ForwardStaticsError) else 'UNKNOWN'
        result = IKResult('SOLVER_ERROR', f'forward statics failed: {exc}',
                          target.position.tolist(), quat, self.model)
        result.extra = {'ik': 'underactuated', 'mode': target.mode, 'forward_statics': code}
        result.solve_time = time.perf_counter() - start_time
        return result

    def _reasons(self, eq, l0, target, pos_err, tilt_err, twist_err):
        """Return why an equilibrium does not meet a target (empty: it does)."""
        model = self.model
        reasons = []
        if pos_err > target.position_tol:
            reasons.append(f'position error {pos_err * 1000:.3f} mm > '
                           f'{target.position_tol * 1000:g} mm')
        if target.mode != POSITION and tilt_err > target.tilt_tol:
            reasons.append(f'tilt error {math.degrees(tilt_err):.4f} deg > '
                           f'{math.degrees(target.tilt_tol):.4g} deg')
        if target.mode == POSE and abs(twist_err) > target.twist_tol:
            reasons.append(f'twist error {math.degrees(twist_err):.4f} deg > '
                           f'{math.degrees(target.twist_tol):.4g} deg (three cables set bend '
                           'direction, bend angle and contraction; the twist follows from '
                           'them: mode position_tilt leaves it free)')
        tilt = kinematics.rotation_angle(_tilt_only(eq.ee_rotation))
        if tilt > model.limits['max_bend'] + 1e-9:
            reasons.append(f'bend {math.degrees(tilt):.2f} deg exceeds the limit '
                           f'{math.degrees(model.limits["max_bend"]):.2f} deg')
        low = [f'{model.actuator_names[a]} {eq.actuator_tensions[a]:.3g} N'
               for a in range(len(l0))
               if eq.actuator_tensions[a] < self.min_actuator_tension * (1.0 - 1e-6)]
        if low:
            reasons.append(f'actuator tension below {self.min_actuator_tension:g} N: '
                           + ', '.join(low))
        if model.l0_min > 0 and np.any(l0 < model.l0_min):
            reasons.append(f'actuator rest length below l0_min {model.l0_min:g} m')
        return reasons

    def _result(self, eq, l0, iters, target, start_time, unstable=None):
        model = self.model
        pos_err = float(np.linalg.norm(eq.ee_position - target.position))
        goal_rot = eq.ee_rotation if target.mode == POSITION else target.rotation
        ori_err, tilt_err, twist_err = rotation_error(eq.ee_rotation, goal_rot)
        reasons = self._reasons(eq, l0, target, pos_err, tilt_err, twist_err)
        if unstable is not None:
            moved = float(np.linalg.norm(unstable.ee_position - target.position))
            reasons.append(f'the nearest equilibrium found ({moved * 1000:.3f} mm from the '
                           f'goal) topples under a {self.perturbation * 1000:g} mm nudge; '
                           'the best effort is the last stable one on the way')
        code = 'UNREACHABLE' if reasons else 'OK'
        message = ('goal unreachable: ' + '; '.join(reasons)) if reasons else ''
        config = self.equilibrium_configuration(eq)
        statics = self.equilibrium_statics(eq, l0, config)
        quat = kinematics.matrix_to_quat(goal_rot).tolist()
        result = IKResult(code, message, target.position.tolist(), quat, model, config=config,
                          statics=statics, position_error=pos_err, orientation_error=ori_err)
        result.residual = statics.residual
        cables = model.cable_names
        result.extra = {
            'ik': 'underactuated', 'mode': target.mode, 'iterations': iters,
            'tilt_error': tilt_err, 'twist_error': twist_err,
            'min_eigenvalue': eq.min_eigenvalue, 'max_force': eq.max_force,
            'max_moment': eq.max_moment,
            'slack_passive_cables': [cables[i] for i in np.flatnonzero(
                self.fs.passive & (eq.tensions <= 0.0))],
            'equilibrium': eq,
        }
        result.solve_time = time.perf_counter() - start_time
        return result

    def equilibrium_configuration(self, eq):
        """Return a :class:`kinematics.Configuration` of the equilibrium poses."""
        bend, direction, twist = kinematics.decompose_quat(eq.ee_quat)
        spacing = np.linalg.norm(np.diff(eq.positions, axis=0), axis=1)
        contraction = 1.0 - float(spacing.mean()) / self.model.spacing
        return kinematics.Configuration(eq.rotations, eq.positions, eq.ee_position,
                                        eq.ee_rotation, bend, direction, twist, contraction)

    def equilibrium_statics(self, eq, l0, config):
        """Return the :class:`StaticsResult` of an equilibrium (tensions, rest lengths)."""
        rest = solution_rest_lengths(self.model, self.passive_l0, l0, eq)
        q = eq.tensions / eq.lengths
        residual, bar_q = self.ik.statics.node_residual(config, q)
        return StaticsResult(True, 'OK', '', q, eq.lengths, eq.tensions, rest,
                             eq.actuator_tensions, np.array(l0, dtype=float), bar_q,
                             residual, eq.iterations)

    def _target(self, position, orientation_xyzw, frame_id, mode, position_tolerance,
                angle_tolerance):
        """Return (:class:`Target`, error message or '') of a goal."""
        ptol, atol, err = goal_tolerances(self.model, mode, position_tolerance,
                                          angle_tolerance)
        if err:
            return None, err
        if mode == POSITION:
            orientation_xyzw = None
        pos, quat, err = check_goal(frame_id, position, orientation_xyzw)
        if err:
            return None, err
        if mode != POSITION and quat is None:
            return None, f'goal mode {mode} needs an orientation'
        rot = None if quat is None else kinematics.quat_to_matrix(quat)
        if position_tolerance is None:
            ptol = self.position_tol
        given = angle_tolerance is not None
        return Target(pos, rot, mode, ptol, atol if given else self.orientation_tol,
                      atol if given else self.twist_tol), ''

    def solve_pose(self, position, orientation_xyzw, frame_id=BASE_FRAME, mode=POSE,
                   position_tolerance=None, angle_tolerance=None):
        """
        Solve for an end-effector goal in ``hedra_base``.

        :param mode: ``pose`` (position and orientation, weighted), ``position_tilt``
            (position and the end-effector z axis; twist free) or ``position`` (the
            orientation, which may be None, is what the equilibrium gives)
        :param position_tolerance: OK within this position error, m (default: the IK's
            ``position_tol``, from the profile's ``tolerances.goal_position``)
        :param angle_tolerance: OK within this tilt (and, in pose mode, twist) error, rad
            (default: ``orientation_tol`` / ``twist_tol``, from ``tolerances.goal_angle``)
        :return: :class:`IKResult` (``extra['ik'] == 'underactuated'``, ``extra['tilt_error']``
            and ``extra['twist_error']`` in rad)
        """
        start = time.perf_counter()
        target, err = self._target(position, orientation_xyzw, frame_id, mode,
                                   position_tolerance, angle_tolerance)
        if err:
            return IKResult.invalid(err, position, orientation_xyzw, self.model, start,
                                    ik='underactuated')
        result = self._solve(target, start)
        if target.mode == POSE and result.code == 'UNREACHABLE':
            result = self._twist_free(result, target, start)
        return result

    def solve_from(self, equilibrium, actuator_rest_lengths, position, orientation_xyzw,
                   mode=POSE, position_tolerance=None, angle_tolerance=None):
        """
        Solve a goal from one known equilibrium only: a continuation step.

        Levenberg-Marquardt from ``equilibrium`` (at ``actuator_rest_lengths``), with the
        same branch-jump check, tension floor and nudge test as :meth:`solve_pose`, but no
        other start (no reach atlas, no upright restart): an intermediate goal of a path
        is wanted where the path's branch comes nearest, not wherever the robot could.

        :return: :class:`IKResult` as :meth:`solve_pose`
        """
        start = time.perf_counter()
        target, err = self._target(position, orientation_xyzw, BASE_FRAME, mode,
                                   position_tolerance, angle_tolerance)
        if err:
            return IKResult.invalid(err, position, orientation_xyzw, self.model, start,
                                    ik='underactuated')
        l0 = np.array(actuator_rest_lengths, dtype=float).reshape(-1)
        try:
            eq, l0, iters, path = self._lm(l0, equilibrium, target)
        except ForwardStaticsError as exc:
            return self._failure(exc, target, start)
        return self._finish(eq, l0, iters, target, start, path)

    def _twist_free(self, result, target, start):
        """
        Retry an UNREACHABLE pose goal with its twist free (position and z axis alone).

        When that equilibrium's twist is within the tolerance too, it is the pose goal's
        answer (the weighted pose cost can stall where the twist-free one does not);
        otherwise the pose answer stays, its message saying how far off the twist is.
        """
        last = self._last, self._last_l0
        free = self._solve(Target(target.position, target.rotation, POSITION_TILT,
                                  target.position_tol, target.tilt_tol, target.twist_tol),
                           time.perf_counter())
        if free.code == 'OK' and abs(free.extra['twist_error']) <= target.twist_tol:
            eq = free.extra['equilibrium']
            l0 = np.asarray(free.statics.actuator_rest_lengths, dtype=float)
            return self._result(eq, l0, free.extra['iterations'], target, start)
        self._last, self._last_l0 = last
        if free.code == 'OK':
            result.message += (f'; its position and z axis are reachable (mode '
                               f'position_tilt) with the twist '
                               f'{math.degrees(free.extra["twist_error"]):.2f} deg off')
        result.solve_time += free.solve_time
        return result

    def solve_position(self, position, frame_id=BASE_FRAME, position_tolerance=None):
        """Solve for an end-effector position goal (orientation free)."""
        return self.solve_pose(position, None, frame_id, POSITION, position_tolerance)

    def solve_shape(self, bend, direction, twist=0.0, contraction=0.0):
        """Solve for the end-effector pose of named shape parameters (pose mode; rad)."""
        start = time.perf_counter()
        values, err = check_shape(bend, direction, twist, contraction)
        if err:
            return IKResult.invalid(err, None, None, self.model, start, ik='underactuated')
        wanted = kinematics.shape_configuration(self.model, *(float(v) for v in values))
        target = Target(np.asarray(wanted.ee_position, dtype=float),
                        np.asarray(wanted.ee_rotation, dtype=float), POSE, self.position_tol,
                        self.orientation_tol, self.twist_tol)
        return self._solve(target, start)


def _tilt_only(rot):
    """Return the swing part of ``rot`` (the rotation taking z to the rotated z)."""
    z = rot[:, 2]
    axis = np.cross([0.0, 0.0, 1.0], z)
    s = float(np.linalg.norm(axis))
    angle = math.atan2(s, float(z[2]))
    if s < 1e-15:
        return np.eye(3) if z[2] > 0 else np.diag([1.0, -1.0, -1.0])
    return kinematics.axis_angle_matrix(axis / s, angle)
