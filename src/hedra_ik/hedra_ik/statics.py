"""
Force-density inverse statics: ``A q = p`` over the free bodies, solved as a QP.

The node equations of a rigid tetrahedron (12 per body) hold for some bar forces exactly
when the net force and moment of the cable forces and loads on the body vanish: its 6 bars
span the 6-dimensional space of self-equilibrated node loads. So the bar force densities
are eliminated exactly by summing the node equations per body (6 equations per free body);
they are recovered afterwards from the node equations to report the node residual.

QP: minimise ``sum f^2 / (2K) = 1/2 q^T diag(l^2/K) q`` over the cables subject to the
per-body equilibrium, equal tension along every clustered actuator's route, and box bounds
``q_min <= q <= min(K (1 - l0_min / l), f_max / l)``. A persistent, warm-started
``proxsuite.proxqp.dense.QP`` solves it; the active set is then polished exactly.
"""

from dataclasses import dataclass, field
from functools import partial

import numpy as np
import proxsuite
from scipy.linalg import cho_factor, cho_solve

from hedra_ik.model import BAR_PAIRS

_OUT = proxsuite.proxqp.QPSolverOutput
_BIG = 1e12


@dataclass
class QPProblem:
    """The inverse-statics QP of one configuration (dense)."""

    h_diag: np.ndarray  # diag of the Hessian, l^2 / K
    a_eq: np.ndarray  # equality matrix (equilibrium rows, then equal-tension rows)
    b_eq: np.ndarray
    lower: np.ndarray  # box bounds on q
    upper: np.ndarray
    lengths: np.ndarray  # cable lengths, m
    nodes: np.ndarray  # world node positions (4N, 3)
    n_equilibrium: int  # number of equilibrium rows in a_eq


@dataclass
class StaticsResult:
    """Force densities, tensions and rest lengths of one configuration."""

    ok: bool
    code: str  # 'OK', 'INFEASIBLE' or 'SOLVER_ERROR'
    message: str = ''
    q: np.ndarray = None
    lengths: np.ndarray = None
    tensions: np.ndarray = None
    rest_lengths: np.ndarray = None
    actuator_tensions: np.ndarray = None
    actuator_rest_lengths: np.ndarray = None
    bar_q: np.ndarray = None  # (N-1, 6) bar force densities of the free bodies (<0: push)
    residual: float = float('nan')  # N, largest |A q - p| over the free nodes' equations
    iterations: int = 0
    extra: dict = field(default_factory=dict)


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


class StaticsSolver:
    """Inverse statics of one model, with a persistent warm-started proxsuite QP."""

    def __init__(self, model, eps_abs=1e-9, max_iter=500, polish=True):
        """Prepare the index tables of ``model`` (a :class:`hedra_ik.model.RobotModel`)."""
        self.model = model
        self.eps_abs = eps_abs
        self.max_iter = max_iter
        self.polish = polish
        n = model.n_bodies
        self.m = model.n_cables
        self.ia = model.cable_nodes[:, 0]
        self.ib = model.cable_nodes[:, 1]
        self.ka = self.ia // 4
        self.kb = self.ib // 4
        self.n_eq_bodies = 6 * (n - 1)
        pairs = []
        for act in model.actuators:
            pairs.extend(zip(act.route_index[:-1], act.route_index[1:]))
        self.pairs = np.array(pairs, dtype=int).reshape(-1, 2)
        self.n_eq = self.n_eq_bodies + len(self.pairs)
        self.moment_scale = 1.0 / model.h
        bl = np.zeros((12, 6))
        for col, (i, j) in enumerate(BAR_PAIRS):
            d = model.nodes_local[i] - model.nodes_local[j]
            bl[3 * i:3 * i + 3, col] = d
            bl[3 * j:3 * j + 3, col] = -d
        self.bar_local = bl
        self.bar_pinv = np.linalg.pinv(bl)
        self.act_first = np.array([a.route_index[0] for a in model.actuators], dtype=int)
        self.act_k = np.array([a.stiffness for a in model.actuators])
        self.route_matrix = np.zeros((len(model.actuators), self.m))
        for row, act in enumerate(model.actuators):
            self.route_matrix[row, list(act.route_index)] = 1.0
        self.incidence = np.zeros((model.n_nodes, self.m))
        self.incidence[self.ia, np.arange(self.m)] = -1.0
        self.incidence[self.ib, np.arange(self.m)] = 1.0
        n_free = n - 1
        self._cols = np.arange(self.m)
        self._sel = self.ka >= 1
        self._flat_a = (self.ka[self._sel] - 1)
        self._flat_b = (self.kb - 1)
        self._zeros3 = np.zeros((self.m, n_free, 6))
        self._qp = None
        self._warm = False

    # ----------------------------------------------------------------- equations
    def problem(self, config):
        """Return the :class:`QPProblem` of a configuration (body poses)."""
        model = self.model
        nodes = model.node_positions(config.rotations, config.positions)
        d = nodes[self.ia] - nodes[self.ib]
        lengths = np.sqrt(np.einsum('ij,ij->i', d, d))
        origins = config.positions
        mom_a = _cross(nodes[self.ia] - origins[self.ka], d) * self.moment_scale
        mom_b = -_cross(nodes[self.ib] - origins[self.kb], d) * self.moment_scale
        n_free = model.n_bodies - 1
        a3 = self._zeros3.copy()
        cols, sel = self._cols, self._sel
        a3[cols[sel], self._flat_a] = np.concatenate([d[sel], mom_a[sel]], axis=1)
        a3[cols, self._flat_b] = np.concatenate([-d, mom_b], axis=1)
        a_eq = np.zeros((self.n_eq, self.m))
        a_eq[:self.n_eq_bodies] = a3.reshape(self.m, -1).T
        rows = self.n_eq_bodies + np.arange(len(self.pairs))
        if len(self.pairs):
            a_eq[rows, self.pairs[:, 0]] = lengths[self.pairs[:, 0]]
            a_eq[rows, self.pairs[:, 1]] = -lengths[self.pairs[:, 1]]
        loads = model.node_loads.reshape(model.n_bodies, 4, 3)[1:]
        rel = nodes.reshape(model.n_bodies, 4, 3)[1:] - origins[1:, None, :]
        b_eq = np.zeros(self.n_eq)
        b3 = b_eq[:self.n_eq_bodies].reshape(n_free, 6)
        b3[:, :3] = loads.sum(axis=1)
        b3[:, 3:] = _cross(rel, loads).sum(axis=1) * self.moment_scale
        k = model.stiffness
        lower = np.full(self.m, model.q_min)
        upper = k * (1.0 - max(model.l0_min, 0.0) / lengths)
        if model.max_tension > 0:
            upper = np.minimum(upper, model.max_tension / lengths)
        return QPProblem(lengths ** 2 / k, a_eq, b_eq, lower, upper, lengths, nodes,
                         self.n_eq_bodies)

    def node_residual(self, config, q, nodes=None):
        """
        Recover bar force densities and return (largest node residual in N, bar_q).

        Independent of the reduction: the cable forces and loads on each free body's four
        nodes are balanced by the body's six bars in the least-squares sense, and the
        largest remaining component over all free nodes is the residual.
        """
        model = self.model
        if nodes is None:
            nodes = model.node_positions(config.rotations, config.positions)
        d = nodes[self.ia] - nodes[self.ib]
        force = self.incidence @ (q[:, None] * d)
        total = (force + model.node_loads).reshape(model.n_bodies, 4, 3)[1:]
        rot = config.rotations[1:]
        local = np.einsum('kji,knj->kni', rot, total).reshape(-1, 12)
        bar_q = local @ self.bar_pinv.T
        rest = (local - bar_q @ self.bar_local.T).reshape(-1, 4, 3)
        world = np.einsum('kij,knj->kni', rot, rest)
        return float(np.abs(world).max()), bar_q

    # ----------------------------------------------------------------- solving
    def _constraint_text(self):
        model = self.model
        parts = [f'q >= q_min = {model.q_min:g} N/m']
        if model.max_tension > 0:
            parts.append(f'tension <= {model.max_tension:g} N')
        if model.l0_min > 0:
            parts.append(f'rest length >= {model.l0_min:g} m')
        if len(self.pairs):
            parts.append('equal tension along each clustered actuator')
        return ', '.join(parts)

    def _solve_qp(self, prob):
        """Solve in scaled variables ``x = f / sqrt(K)`` (``q = D x``), so that H = I."""
        n, n_eq = self.m, self.n_eq
        scale = np.sqrt(self.model.stiffness) / prob.lengths
        a_eq = prob.a_eq * scale
        lower = prob.lower / scale
        upper = np.minimum(prob.upper, _BIG) / scale
        guess = proxsuite.proxqp.InitialGuess
        if self._qp is None:
            self._qp = proxsuite.proxqp.dense.QP(n, n_eq, 0, True)
            self._qp.settings.eps_abs = self.eps_abs
            self._qp.settings.eps_rel = 0.0
            self._qp.settings.max_iter = self.max_iter
            self._qp.settings.verbose = False
            self._warm = False
        qp = self._qp
        if not self._warm:
            # The initial-guess mode is only changed right after solve(): proxsuite 0.8.0
            # crashes when it changes between init() and the first solve().
            qp.settings.initial_guess = guess.EQUALITY_CONSTRAINED_INITIAL_GUESS
            qp.init(np.eye(n), np.zeros(n), a_eq, prob.b_eq, None, None, None, lower, upper)
            qp.solve()
            qp.settings.initial_guess = guess.WARM_START_WITH_PREVIOUS_RESULT
        else:
            qp.update(A=a_eq, b=prob.b_eq, l_box=lower, u_box=upper,
                      update_preconditioner=False)
            qp.solve()
        return qp.results, scale

    def _polish(self, prob, q):
        """Solve the equality QP exactly on the active set of ``q``."""
        tol = 1e-7 * np.maximum(1.0, np.abs(prob.lower))
        at_low = q <= prob.lower + tol
        at_up = q >= prob.upper - 1e-7 * np.maximum(1.0, np.abs(prob.upper))
        fixed = at_low | at_up
        free = ~fixed
        qp = np.where(at_low, prob.lower, np.where(at_up, prob.upper, q))
        a_free = prob.a_eq[:, free]
        rhs = prob.b_eq - prob.a_eq[:, fixed] @ qp[fixed]
        hinv = 1.0 / prob.h_diag[free]
        mmat = (a_free * hinv) @ a_free.T
        try:
            factor = cho_factor(mmat)
            solve = partial(cho_solve, factor)
        except np.linalg.LinAlgError:
            pinv = np.linalg.pinv(mmat)
            solve = pinv.__matmul__
        q_free = hinv * (a_free.T @ solve(rhs))
        for _ in range(2):  # iterative refinement on the equations themselves
            q_free += hinv * (a_free.T @ solve(rhs - a_free @ q_free))
        qp[free] = q_free
        return qp

    def solve(self, config):
        """
        Solve the inverse statics of a configuration.

        A warm-started solve that fails (not converged, or polished residual above the
        tolerance) is repeated once from a cold start before the failure is reported.

        :param config: :class:`hedra_ik.kinematics.Configuration`
        :return: :class:`StaticsResult`
        """
        was_warm = self._warm
        result = self._solve_once(config)
        if not result.ok and was_warm and result.extra.get('qp_ran'):
            self._warm = False
            result = self._solve_once(config)
            result.extra['cold_retry'] = True
        return result

    def _solve_once(self, config):
        model = self.model
        prob = self.problem(config)
        bad = np.nonzero(prob.lower > prob.upper)[0]
        if len(bad):
            name = model.cable_names[bad[0]]
            return StaticsResult(False, 'INFEASIBLE',
                                 f'cable {name}: q_min {prob.lower[bad[0]]:g} N/m is above its '
                                 f'upper bound {prob.upper[bad[0]]:g} N/m (max tension or '
                                 'minimum rest length)')
        try:
            res, scale = self._solve_qp(prob)
        except (RuntimeError, ValueError) as exc:
            self._warm = False
            return StaticsResult(False, 'SOLVER_ERROR', f'proxsuite failed: {exc}')
        status = res.info.status
        q = np.array(res.x) * scale
        ran = {'qp_ran': True}
        if status != _OUT.PROXQP_SOLVED or not np.all(np.isfinite(q)):
            self._warm = False
            pri = res.info.pri_res
            return StaticsResult(
                False, 'INFEASIBLE',
                f'no equilibrium with every cable taut ({self._constraint_text()}): proxsuite '
                f'{str(status).split(".")[-1]}, primal residual {pri:.3g} N',
                iterations=res.info.iter, extra=ran)
        self._warm = True
        q = np.clip(q, prob.lower, prob.upper)
        result = self._finish(config, prob, q, res.info.iter)
        result.extra.update(ran)
        if self.polish and result.residual > 0.1 * model.tolerances['residual']:
            polished = self._polish(prob, q)
            if np.all(polished >= prob.lower - 1e-9) and np.all(polished <= prob.upper + 1e-9):
                better = self._finish(config, prob, np.clip(polished, prob.lower, prob.upper),
                                      res.info.iter)
                if better.residual < result.residual:
                    better.extra.update(ran, polished=True)
                    result = better
        return result

    def _finish(self, config, prob, q, iterations):
        model = self.model
        residual, bar_q = self.node_residual(config, q, prob.nodes)
        lengths = prob.lengths
        tensions = q * lengths
        rest = lengths - tensions / model.stiffness
        act_t = tensions[self.act_first]
        act_l0 = self.route_matrix @ lengths - act_t / self.act_k
        result = StaticsResult(True, 'OK', '', q, lengths, tensions, rest, act_t, act_l0,
                               bar_q, residual, iterations)
        if residual > model.tolerances['residual']:
            result.ok = False
            result.code = 'SOLVER_ERROR'
            result.message = (f'equilibrium residual {residual:.3g} N above the tolerance '
                              f'{model.tolerances["residual"]:g} N')
        return result


def full_equations(model, config):
    """
    Node-level equations with bars as unknowns (for checks and comparison).

    :return: (A, p, n_cables) with ``A [q_cables; q_bars] = p`` over every free node;
        the bar columns are those of bodies 1..N-1 in spec order.
    """
    nodes = model.node_positions(config.rotations, config.positions)
    members = [tuple(x) for x in model.cable_nodes]
    members += [b for b in model.bars if b[0] >= 4]
    n_free = 4 * (model.n_bodies - 1)
    amat = np.zeros((3 * n_free, len(members)))
    for col, (a, b) in enumerate(members):
        d = nodes[a] - nodes[b]
        if a >= 4:
            amat[3 * (a - 4):3 * (a - 3), col] = d
        if b >= 4:
            amat[3 * (b - 4):3 * (b - 3), col] = -d
    p = model.node_loads[4:].reshape(-1)
    return amat, p, model.n_cables
