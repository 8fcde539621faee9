"""
Underactuated IK: the actuator rest lengths whose equilibrium puts the end-effector nearest a goal.

For a robot whose passive cables are fixed at their as-built rest lengths (profile
``prototype``: three clustered actuators), the reachable end-effector poses form a
3-parameter family (bend direction, bend angle and contraction; twist is not independent).
For a goal this module finds the actuator rest lengths ``L0`` minimising

- ``position`` mode: ``|p_ee(L0) - p_goal|^2`` (orientation free), or
- ``pose`` mode: ``|p_ee - p_goal|^2 + w^2 |log(R_ee R_goal^T)|^2`` (``w`` in m/rad),

where ``p_ee(L0), R_ee(L0)`` is the forward-statics equilibrium
(:class:`hedra_ik.forward_statics.ForwardStatics`). Levenberg-Marquardt on the unknowns
``L0``, with the Jacobian by implicit differentiation of the equilibrium
(``dxi/dL0 = -H^-1 dg/dL0``), starting from the force-density solution's actuator rest
lengths (:class:`hedra_ik.solver.IKSolver`) and warm-starting every equilibrium from the
previous one. A goal not met within the tolerances is UNREACHABLE with the nearest
reachable pose; the result is an :class:`hedra_ik.solver.IKResult` whose document is the
usual ``hedra.solution/1`` (passive cables at as-built lengths, body poses and tensions of
the equilibrium).
"""

import math
import time

import numpy as np

from hedra_ik import kinematics
from hedra_ik.forward_statics import (ForwardStatics, ForwardStaticsError, log_so3,
                                      solution_rest_lengths)
from hedra_ik.solver import _vector, BASE_FRAME, IKResult, IKSolver, normalise_quaternion
from hedra_ik.statics import StaticsResult

POSITION = 'position'
POSE = 'pose'


class UnderactuatedIK:
    """Goal -> actuator rest lengths through forward statics (passive cables as built)."""

    def __init__(self, profile='prototype', overrides=None, position_tol=None,
                 orientation_tol=None, rotation_weight=None, max_iter=40,
                 min_actuator_tension=0.0, **fs_options):
        """
        Build the force-density solver (start values, as-built lengths) and forward statics.

        :param profile: an :class:`IKSolver`, a :class:`RobotModel`, or a profile name/dict
        :param overrides: profile field overrides
        :param position_tol: reachable when the position error is within this, m
            (default: the profile's ``tolerances.position``)
        :param orientation_tol: pose mode: reachable when the orientation error is within
            this, rad (default: the profile's ``tolerances.orientation``)
        :param rotation_weight: pose mode: metres per radian of orientation error in the
            cost (default: the reach ``(N-1) rho h + h``)
        :param max_iter: Levenberg-Marquardt iteration cap
        :param min_actuator_tension: every actuator is kept at least this taut, N (a goal
            that needs less is UNREACHABLE)
        :param fs_options: options of :class:`ForwardStatics`
        """
        self.ik = profile if isinstance(profile, IKSolver) else IKSolver(profile, overrides)
        self.model = self.ik.model
        model = self.model
        self.fs = ForwardStatics(model, **fs_options)
        tol = model.tolerances
        self.position_tol = tol['position'] if position_tol is None else position_tol
        self.orientation_tol = tol['orientation'] if orientation_tol is None \
            else orientation_tol
        reach = (model.n_bodies - 1) * model.spacing + model.h
        self.rotation_weight = reach if rotation_weight is None else rotation_weight
        self.max_iter = max_iter
        self.min_actuator_tension = min_actuator_tension
        self.initial_radius = 0.002  # m of actuator rest length per step
        self.max_radius = 0.005
        self.branch_tol = 1e-3  # m of end-effector motion off the linear prediction
        self.use_atlas = True
        self.quick_iter = 12  # iterations for the quick starts before the atlas is tried
        self.atlas_reach = 0.06  # m of rest-length change along the atlas ramps
        self._atlas = None
        self.passive_l0, _ = self.fs.rest_vectors(None, self.ik.reference.statics
                                                  .actuator_rest_lengths)
        ref = self.ik.reference
        self.reference_l0 = np.array(ref.statics.actuator_rest_lengths, dtype=float)
        self._last = None  # last equilibrium (warm start)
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

    def _residual(self, eq, goal_pos, goal_rot, mode):
        """
        Return (residual, d residual / d xi, d residual / d L0 direct part).

        Rows: position error (m); in pose mode the weighted orientation error; then, per
        actuator, the tension shortfall ``(f_min - f_a)_+ / K_a`` (m), which keeps every
        actuator taut (a slack actuator does not move the end-effector and would stall the
        least squares on a flat, kinked cost).
        """
        pos_err = eq.ee_position - goal_pos
        jac = eq.ee_jacobian(self.model.h)
        if mode == POSITION:
            res, jac = pos_err, jac[:3]
        else:
            rot_err = log_so3(eq.ee_rotation @ goal_rot.T)
            res = np.concatenate([pos_err, self.rotation_weight * rot_err])
            jac[3:] *= self.rotation_weight
        short = (self.min_actuator_tension - eq.actuator_tensions) / self.fs.act_k
        active = short > 0.0
        # f_a = K_a (J_a xi - L0_a): d short/dxi = -J_a, d short/dL0 = +1 (active rows)
        t_rows = -eq.actuator_jacobian * active[:, None]
        res = np.concatenate([res, np.where(active, short, 0.0)])
        jac = np.vstack([jac, t_rows])
        direct = np.zeros((len(res), len(short)))
        direct[-len(short):] = np.diag(active.astype(float))
        return res, jac, direct

    def _lm(self, l0, start, goal_pos, goal_rot, mode, max_iter=None):
        """
        Levenberg-Marquardt on the actuator rest lengths; returns (eq, l0, iterations).

        The step is also held inside a trust region on ``max |dL0|`` (grown on good
        agreement between predicted and actual cost decrease, shrunk otherwise) so that
        every equilibrium is warm-started close to the last one and stays on its branch
        (the prototype snaps between branches when a passive rim cable goes slack).
        """
        eq = self.fs.solve_vectors(self.passive_l0, l0, start)
        eq, l0 = self._retension(eq, l0)
        res, jac_x, direct = self._residual(eq, goal_pos, goal_rot, mode)
        cost = float(res @ res)
        lam = 1e-9
        radius = self.initial_radius
        it = 0
        tiny = (0.01 * self.position_tol) ** 2
        for it in range(1, (max_iter or self.max_iter) + 1):
            if cost <= tiny:
                break
            jac = jac_x @ self.fs.rest_length_jacobian(eq) + direct
            jtj, jtr = jac.T @ jac, jac.T @ res
            if not np.any(jtj):
                break  # every actuator slack: nothing moves the end-effector
            improved = small = False
            for _ in range(12):
                diag = np.diag(np.diag(jtj)) + 1e-12 * np.trace(jtj) * np.eye(3)
                step = -np.linalg.solve(jtj + lam * diag, jtr)
                size = float(np.max(np.abs(step)))
                if size > radius:
                    step *= radius / size
                predicted = cost - float(np.sum((res + jac @ step) ** 2))
                trial = np.maximum(l0 + step, 0.2 * l0)
                try:
                    eq_t = self.fs.solve_vectors(self.passive_l0, trial,
                                                 self.fs.predict(eq, l0, trial))
                except ForwardStaticsError:
                    radius *= 0.25
                    lam *= 10.0
                    continue
                res_t, jac_t, direct_t = self._residual(eq_t, goal_pos, goal_rot, mode)
                cost_t = float(res_t @ res_t)
                if self._jumped(res, res_t, jac @ step):
                    radius *= 0.25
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
                    res_t, jac_t, direct_t = self._residual(eq_t, goal_pos, goal_rot, mode)
                    eq, l0, res, jac_x, direct = eq_t, trial, res_t, jac_t, direct_t
                    cost = float(res_t @ res_t)
                    break
                radius *= 0.25
                lam *= 4.0
            if not improved or small:
                break
        return eq, l0, it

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

    # ------------------------------------------------------------------ goals
    def _starts(self, fd):
        """Quick starts (few iterations): the last goal's solution, the force-density one."""
        starts = []
        if self._last is not None:
            starts.append((self._last_l0.copy(), self._last))
        st = fd.statics if fd is not None else None
        if st is not None and st.ok and fd.config is not None:
            starts.append((np.array(st.actuator_rest_lengths, dtype=float), fd.config))
        return starts

    def _reachable_cost(self, mode):
        if mode == POSITION:
            return self.position_tol ** 2
        return min(self.position_tol, self.rotation_weight * self.orientation_tol) ** 2

    def atlas(self):
        """
        Return the reach atlas: quasi-static equilibria along ramps of rest lengths.

        Built once on first use (about a thousand warm-started equilibria): pull direction
        phi (every 30 deg) shortens actuator a by ``s cos(phi - 120 a deg)`` for s up to
        ``atlas_reach`` in 1 mm steps, plus a common shortening; every 4th equilibrium is
        kept as a start for goals the direct starts miss (the prototype's equilibria depend
        on the path, and a least-squares path from the upright pose can run into the soft
        regions where passive rims go slack).
        """
        if self._atlas is not None:
            return self._atlas
        entries = []
        angles = np.array([0.0, 2.0 * math.pi / 3.0, -2.0 * math.pi / 3.0])
        patterns = [-np.cos(phi - angles) for phi in np.radians(np.arange(0.0, 360.0, 30.0))]
        patterns.append(-np.ones(3))
        ref = self.ik.reference.config
        for pattern in patterns:
            eq, last_l0 = ref, None
            for i, s_len in enumerate(np.arange(0.001, self.atlas_reach + 1e-12, 0.001)):
                l0 = self.reference_l0 + s_len * pattern
                start = eq if last_l0 is None else self.fs.predict(eq, last_l0, l0)
                try:
                    new = self.fs.solve_vectors(self.passive_l0, l0, start)
                except ForwardStaticsError:
                    break
                last_l0 = l0
                before = getattr(eq, 'ee_position', new.ee_position)
                if np.linalg.norm(new.ee_position - before) > 0.01:
                    break  # snapped: the branch ends here
                eq = new
                if i % 4 == 3:
                    entries.append((l0, eq))
        self._atlas = entries
        return entries

    def _atlas_starts(self, goal_pos, count=3):
        entries = self.atlas()
        if not entries:
            return []
        dist = [float(np.linalg.norm(eq.ee_position - goal_pos)) for _, eq in entries]
        return [(entries[i][0].copy(), entries[i][1]) for i in np.argsort(dist)[:count]]

    def _solve(self, goal_pos, goal_rot, mode, fd, start_time):
        """Quick starts first, then the nearest atlas equilibria, then the reference."""
        best, error, total = None, None, 0
        plan = [(l0, start, self.quick_iter) for l0, start in self._starts(fd)]
        stage = 0
        while plan or stage < 2:
            if not plan:
                stage += 1
                if stage == 1 and self.use_atlas:
                    plan = [(l0, st, self.max_iter) for l0, st in self._atlas_starts(goal_pos)]
                elif stage == 2:
                    plan = [(self.reference_l0.copy(), self.ik.reference.config,
                             self.max_iter)]
                continue
            l0, start, cap = plan.pop(0)
            try:
                eq, l0, iters = self._lm(l0, start, goal_pos, goal_rot, mode, cap)
            except ForwardStaticsError as exc:
                error = exc
                continue
            total += iters
            res, _, _ = self._residual(eq, goal_pos, goal_rot, mode)
            cost = float(res @ res)
            if best is None or cost < best[0]:
                best = (cost, eq, l0)
            if cost <= self._reachable_cost(mode):
                break
        if best is None:
            return self._failure(error, goal_pos, goal_rot, mode, start_time)
        _, eq, l0 = best
        self._last, self._last_l0 = eq, l0.copy()
        return self._result(eq, l0, total, goal_pos, goal_rot, mode, start_time)

    def _failure(self, exc, goal_pos, goal_rot, mode, start_time):
        quat = None if goal_rot is None else kinematics.matrix_to_quat(goal_rot).tolist()
        result = IKResult('SOLVER_ERROR', f'forward statics failed: {exc}', goal_pos.tolist(),
                          quat, self.model)
        result.extra = {'ik': 'underactuated', 'mode': mode, 'forward_statics': exc.code}
        result.solve_time = time.perf_counter() - start_time
        return result

    def _result(self, eq, l0, iters, goal_pos, goal_rot, mode, start_time):
        model = self.model
        pos_err = float(np.linalg.norm(eq.ee_position - goal_pos))
        if mode == POSITION:
            goal_rot = eq.ee_rotation
        ori_err = kinematics.rotation_angle(eq.ee_rotation.T @ goal_rot)
        reasons = []
        if pos_err > self.position_tol:
            reasons.append(f'position error {pos_err * 1000:.3f} mm > '
                           f'{self.position_tol * 1000:g} mm')
        if mode == POSE and ori_err > self.orientation_tol:
            reasons.append(f'orientation error {math.degrees(ori_err):.4f} deg > '
                           f'{math.degrees(self.orientation_tol):.4g} deg (three cables set '
                           'bend direction, bend angle and contraction, not twist)')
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
        code = 'UNREACHABLE' if reasons else 'OK'
        message = ('goal unreachable: ' + '; '.join(reasons)) if reasons else ''
        config = self.equilibrium_configuration(eq)
        statics = self.equilibrium_statics(eq, l0, config)
        quat = kinematics.matrix_to_quat(goal_rot).tolist()
        result = IKResult(code, message, goal_pos.tolist(), quat, model, config=config,
                          statics=statics, position_error=pos_err, orientation_error=ori_err)
        result.residual = statics.residual
        cables = model.cable_names
        result.extra = {
            'ik': 'underactuated', 'mode': mode, 'iterations': iters,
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

    def solve_pose(self, position, orientation_xyzw, frame_id=BASE_FRAME, mode=POSE):
        """
        Solve for an end-effector pose goal in ``hedra_base``.

        :param mode: ``pose`` (position and orientation, weighted) or ``position``
            (position priority: the orientation is what the equilibrium gives)
        :return: :class:`IKResult` (``extra['ik'] == 'underactuated'``)
        """
        start = time.perf_counter()
        fd = self.ik.solve_pose(position, orientation_xyzw, frame_id)
        if fd.code == 'INVALID_GOAL':
            return fd
        pos, _ = _vector(position, 3, 'position')
        quat, _ = normalise_quaternion(orientation_xyzw)
        rot = kinematics.quat_to_matrix(quat)
        return self._solve(pos, rot, mode, fd, start)

    def solve_position(self, position, frame_id=BASE_FRAME):
        """Solve for an end-effector position goal (orientation free)."""
        start = time.perf_counter()
        fd = self.ik.solve_position(position, frame_id)
        if fd.code == 'INVALID_GOAL':
            return fd
        pos, _ = _vector(position, 3, 'position')
        return self._solve(pos, None, POSITION, fd, start)

    def solve_shape(self, bend, direction, twist=0.0, contraction=0.0):
        """Solve for the pose of named shape parameters (pose mode; rad)."""
        start = time.perf_counter()
        fd = self.ik.solve_shape(bend, direction, twist, contraction)
        if fd.code == 'INVALID_GOAL':
            return fd
        pos = np.asarray(fd.goal_position, dtype=float)
        rot = kinematics.quat_to_matrix(fd.goal_orientation)
        return self._solve(pos, rot, POSE, fd, start)


def _tilt_only(rot):
    """Return the swing part of ``rot`` (the rotation taking z to the rotated z)."""
    z = rot[:, 2]
    axis = np.cross([0.0, 0.0, 1.0], z)
    s = float(np.linalg.norm(axis))
    angle = math.atan2(s, float(z[2]))
    if s < 1e-15:
        return np.eye(3) if z[2] > 0 else np.diag([1.0, -1.0, -1.0])
    return kinematics.axis_angle_matrix(axis / s, angle)


IK_CHOICES = ('force_density', 'underactuated')


def solver_for(profile='paper_sim', overrides=None):
    """
    Return the IK a profile selects: its ``ik`` field.

    ``ik: underactuated`` (the built-in ``prototype``) gives an :class:`UnderactuatedIK`
    (forward statics, passive cables held at their as-built rest lengths: what the real
    prototype can do); ``force_density`` (``paper_sim``, and any profile without the field)
    the paper's :class:`IKSolver` (every cable's rest length is set). A YAML file or dict
    inherits the field from its ``base`` and may override it (``ik: force_density`` in
    ``config/prototype_force_density.yaml``).
    Both answer ``solve_pose``, ``solve_position`` and ``solve_shape`` with an
    :class:`IKResult` and have a ``model``.

    :param profile: a profile name, YAML path or dict (anything ``load_profile`` takes)
    :param overrides: profile field overrides (``ik`` may be one of them)
    :raises ValueError: on an invalid profile or ``ik`` value, naming the field
    """
    from hedra_ik.profiles import load_profile
    data = load_profile(profile, overrides)
    choice = data.get('ik', 'force_density')
    if choice not in IK_CHOICES:
        raise ValueError(f'profile.ik: must be one of {IK_CHOICES}, got {choice!r}')
    solver = IKSolver(data)
    return UnderactuatedIK(solver) if choice == 'underactuated' else solver
