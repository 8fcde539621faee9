"""
Forward statics: where the robot comes to rest for given cable and actuator rest lengths.

The equilibrium poses of the free bodies ``1 .. N-1`` minimise the potential energy

``V = sum_passive 1/2 K (l - l0)_+^2 + sum_actuators 1/2 K_a (sum_route l_s - L0)_+^2
- sum_nodes load_n . x_n``

(tension-only cables: a cable with ``l <= l0`` contributes nothing; a clustered actuator is
one tension over frictionless eyelets). Each body is parametrised about the current estimate
by a translation and a world-frame rotation-vector increment ``w``
(``x = exp([w]) R n + p + dp``), re-linearised every iteration. The gradient is the negated
net force and moment on every free body (N, N m, moments about the body origin); the Hessian
is exact for this parametrisation at ``w = 0`` (material and geometric cable stiffness, the
slack/taut switch, and the second-order rotation terms of cable forces and gravity).

Newton steps with a Levenberg shift when the Hessian is not positive definite, a trust
region on the step and a backtracking (Armijo) line search on ``V``. Converged when the
largest net force and moment are below the tolerances; the equilibrium is accepted only when
the Hessian there (the reduced stiffness, fixed base removed) is positive definite.
Failures are a :class:`ForwardStaticsError` with a ``code``, never a silent answer.
"""

from dataclasses import dataclass, field
import math

import numpy as np

from hedra_ik.kinematics import matrix_to_quat

OK = 'OK'
DIVERGED = 'DIVERGED'
MAX_ITERATIONS = 'MAX_ITERATIONS'
UNSTABLE = 'UNSTABLE'
INVALID_INPUT = 'INVALID_INPUT'


class ForwardStaticsError(RuntimeError):
    """Forward statics found no stable equilibrium; ``code`` says why, ``result`` the state."""

    def __init__(self, code, message, result=None):
        """Store the failure ``code`` (DIVERGED, MAX_ITERATIONS, UNSTABLE, INVALID_INPUT)."""
        super().__init__(f'{code}: {message}')
        self.code = code
        self.message = message
        self.result = result


def skew(v):
    """Return the cross-product matrices of vectors ``v`` (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _cross(a, b):
    """Return the cross products of (..., 3) arrays (cheaper than np.cross for small ones)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def exp_so3(w):
    """Return the rotation matrices of rotation vectors ``w`` (..., 3) (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    k = skew(w)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta ** 2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta ** 2 / 24.0, (1.0 - np.cos(safe)) / safe ** 2)
    return np.eye(3) + a * k + b * (k @ k)


def log_so3(rot):
    """Return the rotation vector of a rotation matrix."""
    q = matrix_to_quat(rot)
    s = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2)
    if s < 1e-300:
        return np.zeros(3)
    return np.asarray(q[:3]) / s * (2.0 * math.atan2(s, q[3]))


@dataclass
class Evaluation:
    """Energy, gradient and (optionally) Hessian at one configuration."""

    energy: float
    gradient: np.ndarray  # (6(N-1),): per free body [dV/dp, dV/dw]
    hessian: np.ndarray = None  # (6(N-1), 6(N-1))
    lengths: np.ndarray = None  # (m,) cable segment lengths
    units: np.ndarray = None  # (m, 3) unit vectors a -> b
    tensions: np.ndarray = None  # (m,) segment tensions
    actuator_tensions: np.ndarray = None
    actuator_jacobian: np.ndarray = None  # (n_act, 6(N-1)): dL_a / dxi
    nodes: np.ndarray = None


@dataclass
class ForwardStaticsResult:
    """A stable equilibrium (or, attached to an error, the state where it stopped)."""

    code: str
    message: str
    rotations: np.ndarray  # (N, 3, 3)
    positions: np.ndarray  # (N, 3)
    ee_position: np.ndarray
    ee_rotation: np.ndarray
    energy: float
    max_force: float  # N, largest net force on a free body
    max_moment: float  # N m, largest net moment on a free body
    min_eigenvalue: float  # smallest eigenvalue of the reduced Hessian
    iterations: int
    tensions: np.ndarray = None  # (m,) per cable segment, N
    lengths: np.ndarray = None  # (m,)
    actuator_tensions: np.ndarray = None
    hessian: np.ndarray = None
    actuator_jacobian: np.ndarray = None
    extra: dict = field(default_factory=dict)

    @property
    def ok(self):
        """Return True for a converged, stable equilibrium."""
        return self.code == OK

    @property
    def ee_quat(self):
        """Return the end-effector orientation ``[x, y, z, w]``."""
        return matrix_to_quat(self.ee_rotation)

    def ee_jacobian(self, h):
        """
        Return d(ee position, ee rotation vector)/d(xi) (6, 6(N-1)).

        :param h: body height (the end-effector sits at the top body's local (0, 0, h))
        """
        n = self.rotations.shape[0]
        jac = np.zeros((6, 6 * (n - 1)))
        r = self.ee_rotation[:, 2] * h
        col = 6 * (n - 2)
        jac[:3, col:col + 3] = np.eye(3)
        jac[:3, col + 3:col + 6] = -skew(r)
        jac[3:, col + 3:col + 6] = np.eye(3)
        return jac


class ForwardStatics:
    """Forward statics of one :class:`hedra_ik.model.RobotModel`."""

    def __init__(self, model, force_tol=1e-9, moment_tol=1e-10, max_iter=100,
                 max_step=None, max_rotation=0.3, divergence_distance=None,
                 stability_tol=1e-9):
        """
        Prepare the index tables.

        :param force_tol: convergence: largest net force on a free body, N
        :param moment_tol: convergence: largest net moment on a free body, N m
        :param max_iter: iteration cap (MAX_ITERATIONS beyond it)
        :param max_step: trust region: largest body translation per step, m (default h)
        :param max_rotation: trust region: largest body rotation per step, rad
        :param divergence_distance: DIVERGED when a body moves farther than this from the
            start, m (default: twice the robot's reach)
        :param stability_tol: UNSTABLE when the smallest reduced-Hessian eigenvalue is below
            ``-stability_tol * largest``; a zero mode (|eig| within that) is reported as
            UNSTABLE too (not an isolated equilibrium)
        """
        self.model = model
        self.force_tol = force_tol
        self.moment_tol = moment_tol
        self.max_iter = max_iter
        self.max_step = model.h if max_step is None else max_step
        self.max_rotation = max_rotation
        reach = (model.n_bodies - 1) * model.spacing + model.h
        self.divergence_distance = 2.0 * reach if divergence_distance is None \
            else divergence_distance
        self.stability_tol = stability_tol
        self.n = model.n_bodies
        self.dof = 6 * (self.n - 1)
        self.ia = model.cable_nodes[:, 0]
        self.ib = model.cable_nodes[:, 1]
        self.m = model.n_cables
        self.stiffness = model.stiffness.copy()
        self.owner = np.full(self.m, -1)
        for a, act in enumerate(model.actuators):
            self.owner[list(act.route_index)] = a
        self.passive = self.owner < 0
        self.act_k = np.array([a.stiffness for a in model.actuators])
        self.n_act = len(model.actuators)
        self.route = np.zeros((self.n_act, self.m))
        for a, act in enumerate(model.actuators):
            self.route[a, list(act.route_index)] = 1.0
        self.loads = model.node_loads.copy()
        self._owner0 = np.maximum(self.owner, 0)
        self.incidence = np.zeros((model.n_nodes, self.m))
        self.incidence[self.ib, np.arange(self.m)] = 1.0
        self.incidence[self.ia, np.arange(self.m)] = -1.0
        self._prepare_hessian()

    def _prepare_hessian(self):
        """Index tables for the dense assembly in :meth:`_hessian`."""
        nn, dof = 3 * self.model.n_nodes, self.dof
        free_nodes = np.arange(4, self.model.n_nodes)
        col0 = 6 * (free_nodes // 4 - 1)
        self._gmat = np.zeros((nn, dof))
        ax = np.arange(3)
        rows = 3 * free_nodes[:, None] + ax
        self._gmat[rows, col0[:, None] + ax] = 1.0
        r3 = rows[:, :, None]
        c3 = (col0[:, None] + 3 + ax)[:, None, :]
        self._g_rot_flat = (r3 * dof + c3).reshape(-1)
        self._w = np.zeros((self.m, nn))
        seg = np.arange(self.m)[:, None]
        self._w_flat_b = (seg * nn + 3 * self.ib[:, None] + ax).reshape(-1)
        self._w_flat_a = (seg * nn + 3 * self.ia[:, None] + ax).reshape(-1)
        self._hx = np.zeros((nn, nn))
        n_nodes = self.model.n_nodes
        i, j = np.meshgrid(np.arange(n_nodes), np.arange(n_nodes), indexing='ij')
        self._kron_rows = (3 * i.reshape(-1)[:, None] + ax)
        self._kron_cols = (3 * j.reshape(-1)[:, None] + ax)
        bodies = np.arange(self.n - 1)
        hr = 6 * bodies[:, None, None] + 3 + ax[:, None]
        hc = 6 * bodies[:, None, None] + 3 + ax[None, :]
        self._h_rot_flat = (hr * dof + hc).reshape(-1)

    # ------------------------------------------------------------------ inputs
    def rest_vectors(self, cable_rest_lengths=None, actuator_rest_lengths=None):
        """
        Return (passive rest lengths (m,), actuator rest lengths (n_act,)) as arrays.

        :param cable_rest_lengths: dict name -> m or array over every cable; passive cables
            missing from it take the model's ``as_built_rest_lengths``; entries of actuated
            cables are ignored (their actuator's clustered length rules)
        :param actuator_rest_lengths: dict name -> m or array in actuator order
        :raises ForwardStaticsError: INVALID_INPUT for missing, non-finite or non-positive
        """
        model = self.model
        l0 = np.full(self.m, np.nan)
        built = model.as_built_rest_lengths
        for i, name in enumerate(model.cable_names):
            if self.passive[i] and name in built:
                l0[i] = built[name]
        if isinstance(cable_rest_lengths, dict):
            for name, value in cable_rest_lengths.items():
                if name not in model.cable_index:
                    raise ForwardStaticsError(INVALID_INPUT, f'unknown cable {name!r}')
                l0[model.cable_index[name]] = float(value)
        elif cable_rest_lengths is not None:
            arr = np.asarray(cable_rest_lengths, dtype=float).reshape(-1)
            if arr.size != self.m:
                raise ForwardStaticsError(INVALID_INPUT, f'{arr.size} cable rest lengths, '
                                          f'model has {self.m} cables')
            l0 = arr.copy()
        if isinstance(actuator_rest_lengths, dict):
            missing = [a for a in model.actuator_names if a not in actuator_rest_lengths]
            if missing:
                raise ForwardStaticsError(INVALID_INPUT, f'no rest length for actuator(s) '
                                          f'{", ".join(missing)}')
            act = np.array([float(actuator_rest_lengths[a]) for a in model.actuator_names])
        else:
            act = np.asarray(actuator_rest_lengths, dtype=float).reshape(-1)
            if act.size != self.n_act:
                raise ForwardStaticsError(INVALID_INPUT, f'{act.size} actuator rest lengths, '
                                          f'model has {self.n_act} actuators')
        bad = [model.cable_names[i] for i in np.flatnonzero(self.passive)
               if not (np.isfinite(l0[i]) and l0[i] > 0.0)]
        if bad:
            raise ForwardStaticsError(INVALID_INPUT, 'passive cable rest length missing, '
                                      f'non-finite or <= 0: {", ".join(bad[:6])}')
        bad = [model.actuator_names[a] for a in range(self.n_act)
               if not (np.isfinite(act[a]) and act[a] > 0.0)]
        if bad:
            raise ForwardStaticsError(INVALID_INPUT, 'actuator rest length non-finite or '
                                      f'<= 0: {", ".join(bad)}')
        return np.where(self.passive, l0, 0.0), act

    # ------------------------------------------------------------------ energy
    def evaluate(self, rotations, positions, l0, act_l0, hessian=True):
        """
        Return the :class:`Evaluation` of the energy at body poses (rotations, positions).

        :param l0: passive rest lengths (m,) (entries of actuated cables unused)
        :param act_l0: clustered actuator rest lengths (n_act,)
        :param hessian: also build the exact Hessian and the actuator Jacobian
        """
        model = self.model
        nodes = model.node_positions(rotations, positions)
        d = nodes[self.ib] - nodes[self.ia]
        lengths = np.sqrt(np.einsum('ij,ij->i', d, d))
        units = d / lengths[:, None]
        stretch = lengths - l0
        taut_p = self.passive & (stretch > 0.0)
        t = np.where(taut_p, self.stiffness * stretch, 0.0)
        act_len = self.route @ lengths
        act_stretch = act_len - act_l0
        act_taut = act_stretch > 0.0
        act_t = np.where(act_taut, self.act_k * act_stretch, 0.0)
        energy = 0.5 * float(t @ np.where(taut_p, stretch, 0.0))
        energy += 0.5 * float(act_t @ np.where(act_taut, act_stretch, 0.0))
        energy -= float(np.einsum('ij,ij->', self.loads, nodes))
        t = np.where(self.passive, t, act_t[self._owner0])
        gx = self.incidence @ (t[:, None] * units) - self.loads  # dV/dx per node
        rel = nodes.reshape(self.n, 4, 3) - positions[:, None, :]
        gxb = gx.reshape(self.n, 4, 3)
        grad = np.concatenate([gxb.sum(axis=1), _cross(rel, gxb).sum(axis=1)], axis=1)
        ev = Evaluation(energy, grad[1:].reshape(-1), lengths=lengths, units=units,
                        tensions=t, actuator_tensions=act_t, nodes=nodes)
        if hessian:
            self._hessian(ev, rel.reshape(-1, 3), gxb, rel, taut_p, act_taut)
        return ev

    def _hessian(self, ev, rel_nodes, gxb, rel, taut_p, act_taut):
        """
        Exact Hessian in (dp, w) per free body, and dL_a/dxi.

        With ``G = dx/dxi`` (node Jacobians ``[I, -[r]x]``), the cable part is
        ``G^T (kron(L_beta, I3) + W^T diag(k - beta) W) G``: ``beta = f / l`` (geometric
        stiffness), ``L_beta`` the node Laplacian weighted by ``beta``, ``W`` the segments'
        ``+-u`` rows and ``k`` the material stiffness of taut passive cables; clustered
        actuators add ``K_a J_a^T J_a`` with ``J_a = sum_route dl_s/dxi``.
        """
        u, t = ev.units, ev.tensions
        gmat = self._gmat
        gmat.reshape(-1)[self._g_rot_flat] = -skew(rel_nodes[4:]).reshape(-1)
        w = self._w
        w.reshape(-1)[self._w_flat_b] = u.reshape(-1)
        w.reshape(-1)[self._w_flat_a] = -u.reshape(-1)
        jl = w @ gmat  # (m, dof): dl_s / dxi
        beta = t / ev.lengths
        lap = (self.incidence * beta) @ self.incidence.T
        hx = self._hx
        hx[self._kron_rows, self._kron_cols] = lap.reshape(-1)[:, None]
        h = gmat.T @ (hx @ gmat)
        coef = np.where(taut_p, self.stiffness, 0.0) - beta
        h += (jl.T * coef) @ jl
        # second-order rotation terms: 1/2 (g r^T + r g^T) - (g . r) I, summed per body
        gr = np.einsum('kni,knj->kij', gxb[1:], rel[1:])
        rot = 0.5 * (gr + gr.transpose(0, 2, 1)) \
            - np.trace(gr, axis1=1, axis2=2)[:, None, None] * np.eye(3)
        h.reshape(-1)[self._h_rot_flat] += rot.reshape(-1)
        ja = self.route @ jl
        kt = np.where(act_taut, self.act_k, 0.0)
        h += (ja.T * kt) @ ja
        ev.hessian = 0.5 * (h + h.T)
        ev.actuator_jacobian = ja

    # ------------------------------------------------------------------ solving
    def _step(self, ev):
        """Newton step; Levenberg shift until the Hessian is positive definite."""
        h, g = ev.hessian, ev.gradient
        scale = max(1e-12, float(np.max(np.abs(np.diag(h)))))
        shift = 0.0
        for _ in range(40):
            try:
                chol = np.linalg.cholesky(h + shift * np.eye(self.dof))
                y = np.linalg.solve(chol, -g)
                return np.linalg.solve(chol.T, y), shift
            except np.linalg.LinAlgError:
                shift = max(1e-8 * scale, 10.0 * shift)
        return -g / scale, shift

    def _clip(self, step):
        s = step.reshape(-1, 6)
        move = float(np.max(np.linalg.norm(s[:, :3], axis=1)))
        turn = float(np.max(np.linalg.norm(s[:, 3:], axis=1)))
        factor = min(1.0, self.max_step / max(move, 1e-300),
                     self.max_rotation / max(turn, 1e-300))
        return step * factor

    def _apply(self, rotations, positions, step):
        s = step.reshape(-1, 6)
        rot = rotations.copy()
        pos = positions.copy()
        pos[1:] += s[:, :3]
        rot[1:] = exp_so3(s[:, 3:]) @ rotations[1:]
        return rot, pos

    def _residuals(self, grad):
        g = grad.reshape(-1, 6)
        return (float(np.max(np.linalg.norm(g[:, :3], axis=1))),
                float(np.max(np.linalg.norm(g[:, 3:], axis=1))))

    def solve(self, cable_rest_lengths=None, actuator_rest_lengths=None, start=None,
              check_stability=True):
        """
        Find the stable equilibrium nearest (downhill of) a start configuration.

        :param cable_rest_lengths: see :meth:`rest_vectors` (passive default: as built)
        :param actuator_rest_lengths: clustered rest length per actuator (dict or array)
        :param start: (rotations (N,3,3), positions (N,3)) or an object with ``rotations``
            and ``positions`` (e.g. a :class:`hedra_ik.kinematics.Configuration` or a
            previous result); body 0 is taken from the model (fixed at ``hedra_base``)
        :param check_stability: raise UNSTABLE when the reduced Hessian is not positive
            definite at the solution
        :return: :class:`ForwardStaticsResult` with code OK
        :raises ForwardStaticsError: DIVERGED, MAX_ITERATIONS, UNSTABLE or INVALID_INPUT
        """
        l0, act = self.rest_vectors(cable_rest_lengths, actuator_rest_lengths)
        return self.solve_vectors(l0, act, start, check_stability)

    def _start(self, start):
        if start is None:
            from hedra_ik.kinematics import shape_configuration
            start = shape_configuration(self.model, 0.0, 0.0)
        if hasattr(start, 'rotations'):
            rot, pos = start.rotations, start.positions
        else:
            rot, pos = start
        rot = np.array(rot, dtype=float).reshape(self.n, 3, 3)
        pos = np.array(pos, dtype=float).reshape(self.n, 3)
        if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(pos))):
            raise ForwardStaticsError(INVALID_INPUT, 'start configuration is not finite')
        rot[0] = self.model.twist_rotations[0]
        pos[0] = 0.0
        return rot, pos

    def solve_vectors(self, l0, act_l0, start=None, check_stability=True):
        """Solve with rest lengths as arrays (see :meth:`rest_vectors`)."""
        act_l0 = np.asarray(act_l0, dtype=float).reshape(-1)
        if act_l0.size != self.n_act or not np.all(np.isfinite(act_l0)) or \
                np.any(act_l0 <= 0.0):
            raise ForwardStaticsError(INVALID_INPUT, 'actuator rest lengths must be '
                                      f'{self.n_act} finite values > 0, got {act_l0.tolist()}')
        rot, pos = self._start(start)
        pos0 = pos.copy()
        ev = self.evaluate(rot, pos, l0, act_l0)
        it = 0
        shift = 0.0
        while True:
            force, moment = self._residuals(ev.gradient)
            if force <= self.force_tol and moment <= self.moment_tol:
                break
            if it >= self.max_iter:
                res = self._result(MAX_ITERATIONS, rot, pos, ev, it)
                raise ForwardStaticsError(
                    MAX_ITERATIONS, f'no equilibrium after {it} iterations (net force '
                    f'{force:.3g} N, moment {moment:.3g} N m)', res)
            it += 1
            step, shift = self._step(ev)
            step = self._clip(step)
            slope = float(ev.gradient @ step)
            alpha = 1.0
            for _ in range(30):
                r_new, p_new = self._apply(rot, pos, alpha * step)
                ev_new = self.evaluate(r_new, p_new, l0, act_l0)
                drop = ev_new.energy - ev.energy
                slack = 1e-13 * (abs(ev.energy) + 1.0)
                if drop <= 1e-4 * alpha * slope + slack:
                    break
                alpha *= 0.5
            else:
                res = self._result(DIVERGED, rot, pos, ev, it)
                raise ForwardStaticsError(DIVERGED, 'line search found no descent (net force '
                                          f'{force:.3g} N, moment {moment:.3g} N m)', res)
            rot, pos = r_new, p_new
            if not np.all(np.isfinite(pos)) or \
                    float(np.max(np.linalg.norm(pos - pos0, axis=1))) > \
                    self.divergence_distance:
                res = self._result(DIVERGED, rot, pos, ev_new, it, (l0, act_l0))
                raise ForwardStaticsError(
                    DIVERGED, f'a body moved more than {self.divergence_distance:.3g} m from '
                    'the start (energy unbounded below: too few taut cables?)', res)
            ev = ev_new
        res = self._result(OK, rot, pos, ev, it)
        res.extra['last_shift'] = shift
        if check_stability:
            eig = res.min_eigenvalue
            largest = res.extra['max_abs_eigenvalue']
            if eig <= self.stability_tol * largest:
                res.code = UNSTABLE
                res.message = (f'equilibrium is not stable: smallest reduced-Hessian '
                               f'eigenvalue {eig:.3g} (largest {largest:.3g})')
                raise ForwardStaticsError(UNSTABLE, res.message, res)
        return res

    def _result(self, code, rot, pos, ev, it, rest=None):
        if ev.hessian is None and np.all(np.isfinite(pos)):
            ev = self.evaluate(rot, pos, *rest)
        force, moment = self._residuals(ev.gradient)
        try:
            eigs = np.linalg.eigvalsh(ev.hessian)
            eig, top = float(eigs[0]), float(np.max(np.abs(eigs)))
        except (np.linalg.LinAlgError, ValueError, TypeError):
            eig = top = float('nan')
        ee_rot = rot[-1] @ self.model.ee_orientation_local()
        ee_pos = pos[-1] + rot[-1][:, 2] * self.model.h
        result = ForwardStaticsResult(code, '', rot, pos, ee_pos, ee_rot, ev.energy, force,
                                      moment, eig, it, ev.tensions, ev.lengths,
                                      ev.actuator_tensions, ev.hessian, ev.actuator_jacobian)
        result.extra['max_abs_eigenvalue'] = top
        return result

    # ------------------------------------------------------------------ sensitivities
    def rest_length_jacobian(self, result):
        """
        Return d(xi)/d(L0_a) (6(N-1), n_act) at an equilibrium, by implicit differentiation.

        ``g(xi, L0) = 0`` gives ``dxi/dL0 = -H^-1 dg/dL0`` with ``dg/dL0_a = -K_a J_a^T`` for
        a taut actuator (0 for a slack one).
        """
        taut = result.actuator_tensions > 0.0
        rhs = (result.actuator_jacobian.T * np.where(taut, self.act_k, 0.0))
        return np.linalg.solve(result.hessian, rhs)

    def predict(self, result, act_l0_old, act_l0_new):
        """
        Return a first-order predicted start (rotations, positions) for new rest lengths.

        ``xi = dxi/dL0 (L0_new - L0_old)`` applied to an equilibrium ``result``: a warm start
        that usually saves Newton iterations when the rest lengths move a little.
        """
        change = np.asarray(act_l0_new, dtype=float) - np.asarray(act_l0_old, dtype=float)
        step = self.rest_length_jacobian(result) @ change
        return self._apply(result.rotations, result.positions, self._clip(step))


def solution_rest_lengths(model, cable_rest_lengths, actuator_rest_lengths, result):
    """
    Return the per-segment rest length of every cable at an equilibrium.

    Passive cables keep theirs; a clustered segment gets ``l_s - f / K_s`` (so the route's
    segments sum to the actuator's ``L0``).
    """
    out = np.array(cable_rest_lengths, dtype=float)
    for a, act in enumerate(model.actuators):
        idx = list(act.route_index)
        out[idx] = result.lengths[idx] - result.actuator_tensions[a] / model.stiffness[idx]
    return out
