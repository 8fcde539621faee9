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
region on the step and a backtracking (Armijo) line search on ``V``; once a full Newton step
has cut the residual a thousandfold, chord steps on its factor finish (the Hessian is built
only where a step or the result needs it). Converged when the
largest net force and moment are below the tolerances; the equilibrium is accepted only when
the Hessian there (the reduced stiffness, fixed base removed) is positive definite.
Failures are a :class:`ForwardStaticsError` with a ``code``, never a silent answer.
"""

from dataclasses import dataclass, field
import math

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs, dsyevr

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


_SKEW_AT = np.array([1, 2, 3, 5, 6, 7])  # flat (row-major) entries of [w]x ...
_SKEW_COMP = np.array([2, 1, 2, 0, 1, 0])  # ... the component of w there ...
_SKEW_SIGN = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])  # ... and its sign
_DIAG_AT = np.array([0, 4, 8])


def exp_so3(w):
    """Return the rotation matrices of rotation vectors ``w`` (..., 3) (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    flat = w.reshape(-1, 3)
    if len(flat) <= 16:  # one body per free body: plain floats beat numpy's call overhead
        return _exp_so3_few(flat).reshape(w.shape[:-1] + (3, 3))
    t2 = np.einsum('ij,ij->i', flat, flat)
    theta = np.sqrt(t2)
    small = theta < 1e-6
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(safe) / safe)  # sin(t) / t
    half = np.sin(0.5 * safe) / safe
    b = np.where(small, 0.5 - t2 / 24.0, 2.0 * half * half)  # (1 - cos t) / t^2
    out = (b[:, None, None] * (flat[:, :, None] * flat[:, None, :])).reshape(-1, 9)
    out[:, _SKEW_AT] += (a[:, None] * flat)[:, _SKEW_COMP] * _SKEW_SIGN
    out[:, _DIAG_AT] += (1.0 - b * t2)[:, None]
    return out.reshape(w.shape[:-1] + (3, 3))


def _exp_so3_few(flat):
    out = np.empty((len(flat), 3, 3))
    for i, (x, y, z) in enumerate(flat.tolist()):
        t2 = x * x + y * y + z * z
        if t2 < 1e-12:
            a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
        else:
            t = math.sqrt(t2)
            a = math.sin(t) / t
            half = math.sin(0.5 * t) / t
            b = 2.0 * half * half  # (1 - cos t) / t^2 without cancellation
        c = 1.0 - b * t2
        bx, by, bz = b * x, b * y, b * z
        out[i] = ((c + bx * x, bx * y - a * z, bx * z + a * y),
                  (bx * y + a * z, c + by * y, by * z - a * x),
                  (bx * z - a * y, by * z + a * x, c + bz * z))
    return out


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
    pending: tuple = None  # what the Hessian needs when it was not built (see complete)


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
    iterations: int
    tensions: np.ndarray = None  # (m,) per cable segment, N
    lengths: np.ndarray = None  # (m,)
    actuator_tensions: np.ndarray = None
    hessian: np.ndarray = None
    actuator_jacobian: np.ndarray = None
    extra: dict = field(default_factory=dict)
    chol: np.ndarray = None  # upper Cholesky factor of ``hessian`` (when positive definite)
    _eigs: np.ndarray = None

    @property
    def eigenvalues(self):
        """Return the eigenvalues of the reduced Hessian, ascending (computed on first use)."""
        if self._eigs is None:
            try:
                self._eigs = np.linalg.eigvalsh(self.hessian)
            except (np.linalg.LinAlgError, ValueError, TypeError):
                self._eigs = np.array([float('nan')])
        return self._eigs

    @property
    def min_eigenvalue(self):
        """Return the smallest eigenvalue of the reduced Hessian (stiffness), N/m or N m."""
        return float(self.eigenvalues[0])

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

    # a full Newton step that cut the residual (against its tolerances) by at least this
    # factor is in its quadratic range: the next step may reuse its factorised Hessian
    _CHORD_DROP = 1e-3
    _CHORD_KEEP = 0.1  # ... and so may the step after a chord step that cut it tenfold

    def __init__(self, model, force_tol=1e-9, moment_tol=1e-10, max_iter=100,
                 max_step=None, max_rotation=0.3, divergence_distance=None,
                 stability_tol=1e-9, chord_steps=True):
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
        :param chord_steps: once a full Newton step has cut the residual a thousandfold,
            finish with chord steps on its factorised Hessian (no Hessian built at those
            iterates; the solution's own is, as always); False: Newton steps only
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
        self.chord_steps = chord_steps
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
        """Index tables for :meth:`_hessian` and masks for :meth:`evaluate`."""
        n_nodes = self.model.n_nodes
        nn, dof = 3 * n_nodes, self.dof
        free_nodes = np.arange(4, n_nodes)
        col0 = 6 * (free_nodes // 4 - 1)
        self._gmat = np.zeros((nn, dof))
        ax = np.arange(3)
        rows = 3 * free_nodes[:, None] + ax
        self._gmat[rows, col0[:, None] + ax] = 1.0
        # -[r]x of each free node into its rotation columns: (row, col) = value of r
        # entries (0,1) = r2, (0,2) = -r1, (1,0) = -r2, (1,2) = r0, (2,0) = r1, (2,1) = -r0
        sk_r = np.array([0, 0, 1, 1, 2, 2])
        sk_c = np.array([1, 2, 0, 2, 0, 1])
        self._sk_comp = np.array([2, 1, 2, 0, 1, 0])
        self._sk_sign = np.array([1.0, -1.0, -1.0, 1.0, 1.0, -1.0])
        self._g_rot_flat = ((3 * free_nodes[:, None] + sk_r) * dof
                            + col0[:, None] + 3 + sk_c).reshape(-1)
        self._w = np.zeros((self.m, nn))
        seg = np.arange(self.m)[:, None]
        self._w_flat_b = (seg * nn + 3 * self.ib[:, None] + ax).reshape(-1)
        self._w_flat_a = (seg * nn + 3 * self.ia[:, None] + ax).reshape(-1)
        bodies = np.arange(self.n - 1)
        hr = 6 * bodies[:, None, None] + 3 + ax[:, None]
        hc = 6 * bodies[:, None, None] + 3 + ax[None, :]
        self._h_rot_flat = (hr * dof + hc).reshape(-1)
        self._active = (~self.passive).astype(float)
        self._loads_flat = self.loads.reshape(-1)
        self._nodes_local = np.ascontiguousarray(self.model.nodes_local)
        self._eye = np.eye(dof)
        self._incidence_t = np.ascontiguousarray(self.incidence.T)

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
        rel = self._nodes_local @ rotations.transpose(0, 2, 1)  # (N, 4, 3): R n
        nodes = (rel + positions[:, None, :]).reshape(-1, 3)
        d = self._incidence_t @ nodes  # node b - node a per segment
        lengths = np.sqrt(np.einsum('ij,ij->i', d, d))
        units = d / lengths[:, None]
        stretch = lengths - l0
        taut_p = self.passive & (stretch > 0.0)
        sp = np.where(taut_p, stretch, 0.0)
        act_stretch = self.route @ lengths - act_l0
        act_taut = act_stretch > 0.0
        sa = np.where(act_taut, act_stretch, 0.0)
        act_t = self.act_k * sa
        tp = self.stiffness * sp
        energy = 0.5 * float(tp @ sp + act_t @ sa) - float(self._loads_flat @ nodes.reshape(-1))
        t = tp + act_t[self._owner0] * self._active
        gxb = (self.incidence @ (t[:, None] * units) - self.loads).reshape(self.n, 4, 3)
        grad = np.empty((self.n - 1, 6))
        grad[:, :3] = gxb[1:].sum(axis=1)
        # moments sum_n r_n x g_n from gr_ij = sum_n g_i r_j (also a Hessian term)
        gr = np.einsum('kni,knj->kij', gxb[1:], rel[1:])
        grad[:, 3] = gr[:, 2, 1] - gr[:, 1, 2]
        grad[:, 4] = gr[:, 0, 2] - gr[:, 2, 0]
        grad[:, 5] = gr[:, 1, 0] - gr[:, 0, 1]
        ev = Evaluation(energy, grad.reshape(-1), lengths=lengths, units=units,
                        tensions=t, actuator_tensions=act_t, nodes=nodes)
        if hessian:
            self._hessian(ev, rel, gr, taut_p, act_taut)
        else:
            ev.pending = (rel, gr, taut_p, act_taut)
        return ev

    def complete(self, ev):
        """Build the Hessian and actuator Jacobian of an evaluation made without them."""
        if ev.hessian is None and ev.pending is not None:
            self._hessian(ev, *ev.pending)
            ev.pending = None
        return ev

    def gradients(self, rotations, positions, l0, act_l0):
        """
        Return the energy gradients of several configurations at once, (B, 6(N-1)).

        The same gradient as :meth:`evaluate` (net force and moment on every free body,
        negated) for body poses ``rotations`` (B, N, 3, 3) and ``positions`` (B, N, 3):
        one pass of array operations for the whole batch.
        """
        batch = len(positions)
        rel = self._nodes_local @ rotations.transpose(0, 1, 3, 2)  # (B, N, 4, 3)
        nodes = (rel + positions[:, :, None, :]).reshape(batch, -1, 3)
        d = self._incidence_t @ nodes
        lengths = np.sqrt(np.einsum('bij,bij->bi', d, d))
        units = d / lengths[:, :, None]
        sp = np.maximum(lengths - l0, 0.0) * self.passive
        sa = np.maximum(lengths @ self.route.T - act_l0, 0.0)
        t = self.stiffness * sp + (self.act_k * sa)[:, self._owner0] * self._active
        gxb = (self.incidence @ (t[:, :, None] * units) - self.loads).reshape(
            batch, self.n, 4, 3)
        grad = np.empty((batch, self.n - 1, 6))
        grad[:, :, :3] = gxb[:, 1:].sum(axis=2)
        gr = np.einsum('bkni,bknj->bkij', gxb[:, 1:], rel[:, 1:])
        grad[:, :, 3] = gr[:, :, 2, 1] - gr[:, :, 1, 2]
        grad[:, :, 4] = gr[:, :, 0, 2] - gr[:, :, 2, 0]
        grad[:, :, 5] = gr[:, :, 1, 0] - gr[:, :, 0, 1]
        return grad.reshape(batch, -1)

    def _hessian(self, ev, rel, gr, taut_p, act_taut):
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
        r = rel[1:].reshape(-1, 3)
        gmat.reshape(-1)[self._g_rot_flat] = (r[:, self._sk_comp] * self._sk_sign).reshape(-1)
        w = self._w
        uf = u.reshape(-1)
        w.reshape(-1)[self._w_flat_b] = uf
        w.reshape(-1)[self._w_flat_a] = -uf
        jl = w @ gmat  # (m, dof): dl_s / dxi
        beta = t / ev.lengths
        lap = (self.incidence * beta) @ self.incidence.T
        # G^T kron(L, I3) G without forming the Kronecker product
        h = gmat.T @ (lap @ gmat.reshape(self.model.n_nodes, -1)).reshape(gmat.shape)
        coef = self.stiffness * taut_p - beta
        ja = self.route @ jl
        kt = self.act_k * act_taut
        h += (jl.T * coef) @ jl + (ja.T * kt) @ ja
        # second-order rotation terms: 1/2 (g r^T + r g^T) - (g . r) I, summed per body
        rot = 0.5 * (gr + gr.transpose(0, 2, 1))
        tr = gr[:, 0, 0] + gr[:, 1, 1] + gr[:, 2, 2]
        for i in range(3):
            rot[:, i, i] -= tr
        h.reshape(-1)[self._h_rot_flat] += rot.reshape(-1)
        ev.hessian = 0.5 * (h + h.T)
        ev.actuator_jacobian = ja

    # ------------------------------------------------------------------ solving
    def _step(self, ev):
        """Return the Newton step, the Levenberg shift it took and the factor (None if shifted)."""
        h, g = ev.hessian, ev.gradient
        chol, info = dpotrf(h, lower=0, clean=0)
        if info == 0:
            return dpotrs(chol, -g, lower=0)[0], 0.0, chol
        scale = max(1e-12, float(np.max(np.abs(np.diag(h)))))
        shift = 1e-8 * scale
        for _ in range(40):
            chol, info = dpotrf(h + shift * self._eye, lower=0, clean=0)
            if info == 0:
                return dpotrs(chol, -g, lower=0)[0], shift, None
            shift *= 10.0
        return -g / scale, shift, None

    def _clip(self, step):
        s = step.reshape(-1, 2, 3)
        sq = np.einsum('kij,kij->ki', s, s).max(axis=0)
        move, turn = math.sqrt(sq[0]), math.sqrt(sq[1])
        factor = min(1.0, self.max_step / max(move, 1e-300),
                     self.max_rotation / max(turn, 1e-300))
        return step * factor if factor < 1.0 else step

    def _apply(self, rotations, positions, step):
        s = step.reshape(-1, 6)
        rot = rotations.copy()
        pos = positions.copy()
        pos[1:] += s[:, :3]
        rot[1:] = exp_so3(s[:, 3:]) @ rotations[1:]
        return rot, pos

    def _residuals(self, grad):
        g = grad.reshape(-1, 2, 3)
        sq = np.einsum('kij,kij->ki', g, g).max(axis=0)
        return math.sqrt(sq[0]), math.sqrt(sq[1])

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

    def solve_vectors(self, l0, act_l0, start=None, check_stability=True, max_iter=None):
        """Solve with rest lengths as arrays (see :meth:`rest_vectors`); ``max_iter`` caps."""
        max_iter = self.max_iter if max_iter is None else max_iter
        act_l0 = np.asarray(act_l0, dtype=float).reshape(-1)
        if act_l0.size != self.n_act or not np.all(np.isfinite(act_l0)) or \
                np.any(act_l0 <= 0.0):
            raise ForwardStaticsError(INVALID_INPUT, 'actuator rest lengths must be '
                                      f'{self.n_act} finite values > 0, got {act_l0.tolist()}')
        rot, pos = self._start(start)
        pos0 = pos.copy()
        ev = self.evaluate(rot, pos, l0, act_l0, hessian=False)
        it = 0
        shift = 0.0
        chord = None  # the last full Newton step's factor while the chord step may use it
        size_before, chord_drop, chords = math.inf, self._CHORD_DROP, 0
        while True:
            force, moment = self._residuals(ev.gradient)
            if force <= self.force_tol and moment <= self.moment_tol:
                break
            if it >= max_iter:
                res = self._result(MAX_ITERATIONS, rot, pos, self.complete(ev), it)
                raise ForwardStaticsError(
                    MAX_ITERATIONS, f'no equilibrium after {it} iterations (net force '
                    f'{force:.3g} N, moment {moment:.3g} N m)', res)
            it += 1
            size = max(force / self.force_tol, moment / self.moment_tol)
            if chord is not None and size <= chord_drop * size_before:
                # quadratic convergence: the residual fell a thousandfold in the last full
                # Newton step, so that step's factor finishes the solve (chord steps, each
                # tenfold at least) without a Hessian here; the final one is built all the same
                step, shift = dpotrs(chord, -ev.gradient, lower=0)[0], 0.0
                chord_drop = self._CHORD_KEEP
                chords += 1
            else:
                step, shift, chord = self._step(self.complete(ev))
                chord_drop = self._CHORD_DROP
                if not self.chord_steps:
                    chord = None
            size_before = size
            step = self._clip(step)
            slope = float(ev.gradient @ step)
            alpha = 1.0
            for _ in range(30):
                r_new, p_new = self._apply(rot, pos, alpha * step)
                ev_new = self.evaluate(r_new, p_new, l0, act_l0, hessian=False)
                drop = ev_new.energy - ev.energy
                slack = 1e-13 * (abs(ev.energy) + 1.0)
                if drop <= 1e-4 * alpha * slope + slack:
                    break
                alpha *= 0.5
                chord = None  # a damped step is no quadratic convergence
            else:
                res = self._result(DIVERGED, rot, pos, self.complete(ev), it)
                raise ForwardStaticsError(DIVERGED, 'line search found no descent (net force '
                                          f'{force:.3g} N, moment {moment:.3g} N m)', res)
            rot, pos = r_new, p_new
            moved = pos - pos0
            # one test for both: a NaN fails the comparison too
            if not float(np.einsum('ij,ij->i', moved, moved).max()) <= \
                    self.divergence_distance ** 2:
                res = self._result(DIVERGED, rot, pos, ev_new, it, (l0, act_l0))
                raise ForwardStaticsError(
                    DIVERGED, f'a body moved more than {self.divergence_distance:.3g} m from '
                    'the start (energy unbounded below: too few taut cables?)', res)
            ev = ev_new
        res = self._result(OK, rot, pos, self.complete(ev), it)
        res.extra['last_shift'] = shift
        res.extra['chord_steps'] = chords
        if check_stability and not self._stable(res):
            res.code = UNSTABLE
            res.message = (f'equilibrium is not stable: smallest reduced-Hessian '
                           f'eigenvalue {res.min_eigenvalue:.3g} (largest '
                           f'{float(np.max(np.abs(res.eigenvalues))):.3g})')
            raise ForwardStaticsError(UNSTABLE, res.message, res)
        return res

    def _stable(self, res):
        """
        Return True when the reduced Hessian is positive definite (and store its factor).

        Stable means every eigenvalue above ``stability_tol`` times a bound of the largest
        (the largest absolute row sum): a Cholesky factorisation of the shifted Hessian
        decides, the eigenvalues are computed only for a refusal's message.
        """
        h = res.hessian
        bound = float(np.max(np.abs(h).sum(axis=1)))
        _, info = dpotrf(h - (self.stability_tol * bound) * self._eye, lower=0, clean=0)
        if info != 0:
            return False
        chol, info = dpotrf(h, lower=0, clean=0)
        res.chol = chol if info == 0 else None
        return True

    def _result(self, code, rot, pos, ev, it, rest=None):
        if ev.hessian is None and np.all(np.isfinite(pos)):
            ev = self.evaluate(rot, pos, *rest)
        force, moment = self._residuals(ev.gradient)
        ee_rot = rot[-1] @ self.model.ee_orientation_local()
        ee_pos = pos[-1] + rot[-1][:, 2] * self.model.h
        return ForwardStaticsResult(code, '', rot, pos, ee_pos, ee_rot, ev.energy, force,
                                    moment, it, ev.tensions, ev.lengths, ev.actuator_tensions,
                                    ev.hessian, ev.actuator_jacobian)

    def displace(self, result, step):
        """
        Return body poses (rotations, positions) moved by ``step`` from an equilibrium.

        :param result: an equilibrium (or anything with ``rotations`` and ``positions``)
        :param step: (6(N-1),) per free body [translation, world rotation vector], clipped
            to the trust region (``max_step``, ``max_rotation``)
        """
        return self._apply(result.rotations, result.positions,
                           self._clip(np.asarray(step, dtype=float)))

    def holds_under_perturbation(self, l0, act_l0, result, size, return_tol=None, quick=True):
        """
        Return True when an equilibrium comes back after a nudge of ``size`` m.

        The nudge moves the bodies along the softest mode of the reduced Hessian, both
        signs, scaled so that no body origin moves more than ``size`` (a rotation counts
        with the robot's reach as lever); the equilibrium found from there must be within
        ``return_tol`` (default ``size / 10``) of the original end-effector. A positive
        definite Hessian does not show this alone: near a fold the basin of an equilibrium
        can be smaller than any disturbance the robot meets.

        The return from each nudged pose is first tried with chord steps (the
        equilibrium's own factorised Hessian, gradients only): when they contract
        steadily to the equilibrium, it came back. Anything else (slow contraction, a
        growing residual, a landing elsewhere) is decided by the full Newton solve from the
        nudged pose, which is also what ``quick=False`` always does.

        :param l0: passive rest lengths (m,), :param act_l0: actuator rest lengths
        """
        if size <= 0.0:
            return True
        tol = 0.1 * size if return_tol is None else return_tol
        mode = self.softest_mode(result)
        shape = mode.reshape(-1, 2, 3)
        reach = (self.model.n_bodies - 1) * self.model.spacing + self.model.h
        scale = max(float(np.max(np.linalg.norm(shape[:, 0], axis=1))),
                    reach * float(np.max(np.linalg.norm(shape[:, 1], axis=1))), 1e-300)
        step = (size / scale) * mode
        act_l0 = np.asarray(act_l0, dtype=float)
        starts = [self.displace(result, sign * step) for sign in (1.0, -1.0)]
        returned = self._chord_returns(l0, act_l0, result, starts, tol) if quick \
            else [False, False]
        for start, done in zip(starts, returned):
            if done:
                continue
            try:  # a return takes a few iterations; a long search is a fall
                back = self.solve_vectors(l0, act_l0, start, max_iter=min(self.max_iter, 40))
            except ForwardStaticsError:
                return False
            if float(np.linalg.norm(back.ee_position - result.ee_position)) > tol:
                return False
        return True

    def holds_under_perturbation_many(self, items, size, return_tol=None):
        """
        Return, per equilibrium, what :meth:`holds_under_perturbation` answers.

        :param items: sequence of (passive rest lengths (m,), actuator rest lengths,
            equilibrium)

        The same test, batched: the nudges of every equilibrium (both signs) return by
        chord steps together, each with its own equilibrium's factorised Hessian, in one
        pass of array operations per step; a nudge that does not settle back that way is
        decided by the full Newton solve from it, as in the single test. Many small
        equilibria cost little more than one: numpy's per-call overhead is paid per batch.
        """
        items = list(items)
        if size <= 0.0 or not items:
            return [True] * len(items)
        tol = 0.1 * size if return_tol is None else return_tol
        reach = (self.model.n_bodies - 1) * self.model.spacing + self.model.h
        count = len(items)
        modes = np.array([self.softest_mode(result) for _, _, result in items])
        # the nudges of every equilibrium, both signs: the scaling of the single test, the
        # trust region of _clip and the update of _apply, batched
        shape = modes.reshape(count, -1, 2, 3)
        shape = np.sqrt(np.einsum('bkij,bkij->bki', shape, shape))  # per body: move, turn
        scale = np.maximum(np.maximum(shape[:, :, 0].max(axis=1),
                                      reach * shape[:, :, 1].max(axis=1)), 1e-300)
        steps = (size / scale)[:, None] * modes
        steps = np.concatenate([steps, -steps]).reshape(2 * count, -1, 2, 3)
        sq = np.einsum('bkij,bkij->bki', steps, steps).max(axis=1)
        factor = np.minimum(1.0, np.minimum(
            self.max_step / np.maximum(np.sqrt(sq[:, 0]), 1e-300),
            self.max_rotation / np.maximum(np.sqrt(sq[:, 1]), 1e-300)))
        steps = steps * factor[:, None, None, None]
        results = [result for _, _, result in items] * 2
        rot = np.array([r.rotations for r in results])
        pos = np.array([r.positions for r in results])
        pos[:, 1:] += steps[:, :, 0]
        rot[:, 1:] = exp_so3(steps[:, :, 1]) @ rot[:, 1:]
        order = list(range(count)) * 2
        inverses = [self._inverse(result) for result in results[:count]] * 2
        chord = [j for j in range(2 * count) if inverses[j] is not None]
        undecided = [j for j in range(2 * count) if inverses[j] is None]
        if chord:
            returned = self._chord_returns_many(
                np.array([items[order[j]][0] for j in chord], dtype=float),
                np.array([items[order[j]][1] for j in chord], dtype=float),
                rot[chord], pos[chord], np.array([inverses[j] for j in chord]),
                np.array([results[j].ee_position for j in chord]), tol)
            undecided += [j for j, done in zip(chord, returned) if not done]
        undecided = [(order[j], (rot[j], pos[j])) for j in sorted(undecided)]
        out = [True] * len(items)
        for k, start in undecided:
            if not out[k]:
                continue
            l0, act_l0, result = items[k]
            try:  # a return takes a few iterations; a long search is a fall
                back = self.solve_vectors(l0, np.asarray(act_l0, dtype=float), start,
                                          max_iter=min(self.max_iter, 40))
            except ForwardStaticsError:
                out[k] = False
                continue
            if float(np.linalg.norm(back.ee_position - result.ee_position)) > tol:
                out[k] = False
        return out

    def _inverse(self, result):
        """Return the inverse of an equilibrium's reduced Hessian from its factor, or None."""
        chol = result.chol
        if chol is None:
            chol, info = dpotrf(result.hessian, lower=0, clean=0)
            if info != 0:
                return None
            result.chol = chol
        # triangular solves against the identity: LAPACK's dpotri is far slower here
        # (OpenBLAS threads for a 30 x 30 matrix)
        inverse, info = dpotrs(chol, self._eye, lower=0)
        return inverse if info == 0 else None

    def _step_many(self, rot, pos, live, steps):
        """Clip each start's step as ``_clip`` does and apply it in place as ``_apply``."""
        steps = steps.reshape(len(live), -1, 2, 3)
        sq = np.einsum('bkij,bkij->bki', steps, steps).max(axis=1)
        factor = np.minimum(1.0, np.minimum(
            self.max_step / np.maximum(np.sqrt(sq[:, 0]), 1e-300),
            self.max_rotation / np.maximum(np.sqrt(sq[:, 1]), 1e-300)))
        steps = steps * factor[:, None, None, None]
        pos[live, 1:] += steps[:, :, 0]
        rot[live, 1:] = exp_so3(steps[:, :, 1]) @ rot[live, 1:]

    def _chord_returns_many(self, l0, act_l0, rot, pos, inverses, ee, tol, max_iter=12,
                            rate=0.5):
        """
        Return, per start pose, True when chord steps settle it back on its equilibrium.

        :meth:`_chord_returns` for a batch of starts, each with its own rest lengths
        ``l0`` (B, m) and ``act_l0`` (B, n_act), the inverse of its equilibrium's Hessian
        (B, dof, dof) and that equilibrium's end-effector ``ee`` (B, 3): the same steps,
        tolerances and contraction rule.
        """
        batch = len(pos)
        out = np.zeros(batch, dtype=bool)
        live = np.arange(batch)
        hist = np.full((batch, 2), np.inf)  # the last two residual sizes per start
        for _ in range(max_iter + 1):
            grads = self.gradients(rot[live], pos[live], l0[live], act_l0[live])
            g = grads.reshape(len(live), -1, 2, 3)
            sq = np.einsum('bkij,bkij->bki', g, g).max(axis=1)
            force, moment = np.sqrt(sq[:, 0]), np.sqrt(sq[:, 1])
            done = (force <= self.force_tol) & (moment <= self.moment_tol)
            if done.any():
                j = live[done]
                top = pos[j, -1] + rot[j, -1][:, :, 2] * self.model.h
                out[j] = np.linalg.norm(top - ee[j], axis=1) <= tol
            size = np.maximum(force / self.force_tol, moment / self.moment_tol)
            h = hist[live]
            keep = ~done & np.isfinite(size) & (size <= rate * h[:, 0]) & (size <= h[:, 1])
            if not keep.any():
                break
            live, grads, size = live[keep], grads[keep], size[keep]
            hist[live, 0] = hist[live, 1]
            hist[live, 1] = size
            steps = -np.einsum('bij,bj->bi', inverses[live], grads)
            self._step_many(rot, pos, live, steps)
        return out.tolist()

    def softest_mode(self, result):
        """Return the unit eigenvector of the smallest reduced-Hessian eigenvalue."""
        # LAPACK's MRRR for the one pair needed: a full eigh of these small matrices costs
        # more, mostly in BLAS threads
        w, v, _, _, info = dsyevr(result.hessian, compute_v=1, range='I', il=1, iu=1)
        if info != 0:
            _, vectors = np.linalg.eigh(result.hessian)
            return vectors[:, 0]
        return v[:, 0]

    def _chord_returns(self, l0, act_l0, result, starts, tol, max_iter=12, rate=0.5):
        """
        Return, per start pose, True when chord steps from it settle back onto ``result``.

        Chord steps ``-H^-1 g`` with the equilibrium's own factorised Hessian ``H``
        (gradients only; all starts in one batch). A start counts as returned once its
        largest net force and moment are within the tolerances with its end-effector
        within ``tol`` of the equilibrium's, the steps having shrunk the residual (both
        against their tolerances) by ``rate`` every two steps and never let it grow.
        Anything else is False (undecided: the caller's full solve decides).
        """
        out = [False] * len(starts)
        chol = result.chol
        if chol is None:
            chol, info = dpotrf(result.hessian, lower=0, clean=0)
            if info != 0:
                return out
            result.chol = chol
        rot = np.array([r for r, _ in starts])
        pos = np.array([p for _, p in starts])
        live = list(range(len(starts)))
        sizes = [[math.inf, math.inf] for _ in starts]
        for _ in range(max_iter + 1):
            grads = self.gradients(rot[live], pos[live], l0, act_l0)
            keep = []
            for j, g in zip(live, grads):
                force, moment = self._residuals(g)
                if force <= self.force_tol and moment <= self.moment_tol:
                    ee = pos[j, -1] + rot[j, -1][:, 2] * self.model.h
                    out[j] = float(np.linalg.norm(ee - result.ee_position)) <= tol
                    continue
                size = max(force / self.force_tol, moment / self.moment_tol)
                hist = sizes[j]
                if size > rate * hist[-2] or size > hist[-1] or not math.isfinite(size):
                    continue
                hist.append(size)
                keep.append((j, g))
            if not keep:
                return out
            live = [j for j, _ in keep]
            steps = dpotrs(chol, -np.array([g for _, g in keep]).T, lower=0)[0].T
            self._step_many(rot, pos, live, steps)
        return out

    # ------------------------------------------------------------------ sensitivities
    def rest_length_jacobian(self, result):
        """
        Return d(xi)/d(L0_a) (6(N-1), n_act) at an equilibrium, by implicit differentiation.

        ``g(xi, L0) = 0`` gives ``dxi/dL0 = -H^-1 dg/dL0`` with ``dg/dL0_a = -K_a J_a^T`` for
        a taut actuator (0 for a slack one).
        """
        taut = result.actuator_tensions > 0.0
        rhs = (result.actuator_jacobian.T * np.where(taut, self.act_k, 0.0))
        chol = result.chol
        if chol is not None:
            return dpotrs(chol, rhs, lower=0)[0]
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
