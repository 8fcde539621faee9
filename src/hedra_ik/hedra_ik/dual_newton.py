"""
Semismooth Newton on the dual of the inverse-statics QP (box bounds, diagonal Hessian).

QP: minimise ``1/2 q^T H q`` subject to ``A q = b`` and ``lo <= q <= up`` with ``H``
diagonal and positive. For multipliers ``lam`` of the equalities, the box-constrained
minimiser of the Lagrangian is explicit, ``q(lam) = clip(H^-1 A^T lam, lo, up)``, so the
stationarity and complementarity conditions hold by construction and only ``A q = b`` is
left: the dual function ``theta(lam)`` is concave and piecewise quadratic with gradient
``b - A q(lam)``. Newton steps use its generalised Hessian ``A_F H_F^-1 A_F^T`` (F: cables
strictly inside their bounds); once F is right a full step is exact, so a warm start from
the previous goal's multipliers typically needs one or two factorisations. An Armijo line
search on ``theta`` keeps it globally convergent. When the start is a square piece (as many
free cables as equations, the usual solution here) and only free cables leave their
bounds, dual simplex pivots swap one cable at a time for one factorisation each. No
convergence (e.g. no taut equilibrium: the dual is then unbounded) returns None and the
caller falls back to proxsuite.

Three interchangeable linear-algebra backends share one interface (``matvec``, ``rmatvec``,
``column(i)``, ``factor(weights, reg)`` returning a solve function that raises on a
singular matrix):

- :class:`DenseOps` for small models,
- :class:`BandedOps` for the body-chain structure without clustered routes: the normal
  matrix is block tridiagonal (6x6 blocks per free body), solved as a band of half-width 11
  with LAPACK's banded Cholesky, so a Newton step costs O(N),
- :class:`SparseOps` (sparse LU) for large models with clustered routes.
"""

import math

import numpy as np
from scipy.linalg.lapack import dpbtrf, dpbtrs, dpotrf, dpotrs
from scipy.sparse import identity
from scipy.sparse.linalg import splu


class DenseOps:
    """Dense ``A`` (n_eq x m)."""

    def __init__(self, amat):
        """Keep the matrix."""
        self.amat = amat
        self.n = amat.shape[0]

    def matvec(self, q):
        """Return ``A q``."""
        return self.amat @ q

    def rmatvec(self, lam):
        """Return ``A^T lam``."""
        return lam @ self.amat

    def column(self, i):
        """Return column ``i`` of ``A``."""
        return self.amat[:, i]

    def factor(self, weights, reg):
        """Return a solve function of ``M + reg mean(diag M) I``, ``M = A diag(w) A^T``."""
        mmat = (self.amat * weights) @ self.amat.T
        if reg:
            diag = mmat.reshape(-1)[::self.n + 1]  # a view (ndarray.flat is slow)
            diag += reg * diag.mean()
        # LAPACK directly: numpy.linalg.solve costs several times more at this size
        chol, info = dpotrf(mmat, lower=0, clean=0, overwrite_a=1)
        return _solver(dpotrs, chol, info)


def _solver(routine, chol, info):
    """Return ``vec -> routine(chol, vec)`` for a Cholesky factor (LAPACK ``info`` checked)."""
    if info != 0:
        raise np.linalg.LinAlgError('normal matrix not positive definite')

    def solve(vec):
        out, status = routine(chol, vec, lower=0)
        if status != 0:
            raise np.linalg.LinAlgError(f'{routine.__name__} failed ({status})')
        return out
    return solve


class SparseOps:
    """Sparse (CSC) ``A``, sparse LU of the normal matrix."""

    def __init__(self, amat):
        """Keep the matrix and its transpose."""
        self.amat = amat.tocsr()
        self.amat_t = amat.T.tocsr()
        self.n = amat.shape[0]

    def matvec(self, q):
        """Return ``A q``."""
        return self.amat @ q

    def rmatvec(self, lam):
        """Return ``A^T lam``."""
        return self.amat_t @ lam

    def column(self, i):
        """Return column ``i`` of ``A``."""
        return self.amat_t[i].toarray().ravel()

    def factor(self, weights, reg):
        """Return a solve function of ``M + reg mean(diag M) I``, ``M = A diag(w) A^T``."""
        scaled = self.amat.multiply(weights[None, :]).tocsr()
        mmat = scaled @ self.amat_t
        if reg:
            mmat = mmat + reg * mmat.diagonal().mean() * identity(self.n, format='csr')
        mmat = mmat.tocsc()
        return splu(mmat).solve


class BandedOps:
    """
    ``A`` of a body chain given per joint: cable columns touch two consecutive bodies.

    ``va[j, c]`` (6,) is cable c of joint j's column on the rows of body j (lower body;
    ignored for joint 0, whose lower body is the fixed base), ``vb[j, c]`` on the rows of
    body j + 1. Row block k - 1 belongs to free body k.
    """

    HALF = 11  # band half-width: two 6x6 blocks

    def __init__(self, va, vb):
        """Keep the per-joint column blocks (n_joints, cables per joint, 6)."""
        self.va, self.vb = va, vb
        nj, nc, _ = va.shape
        self.nj, self.nc = nj, nc
        self.n = 6 * nj
        self._index = _band_index(nj)

    def matvec(self, q):
        """Return ``A q``."""
        qj = q.reshape(self.nj, 1, self.nc)
        out = np.matmul(qj, self.vb)[:, 0, :]
        out[:-1] += np.matmul(qj[1:], self.va[1:])[:, 0, :]
        return out.reshape(-1)

    def rmatvec(self, lam):
        """Return ``A^T lam``."""
        lj = lam.reshape(self.nj, 6, 1)
        out = np.matmul(self.vb, lj)[:, :, 0]
        out[1:] += np.matmul(self.va[1:], lj[:-1])[:, :, 0]
        return out.reshape(-1)

    def column(self, i):
        """Return column ``i`` of ``A`` (cable ``c`` of joint ``j``: ``i = j nc + c``)."""
        j, c = divmod(i, self.nc)
        out = np.zeros((self.nj, 6))
        out[j] = self.vb[j, c]
        if j > 0:
            out[j - 1] = self.va[j, c]
        return out.reshape(-1)

    def factor(self, weights, reg):
        """Return a solve function of ``M + reg mean(diag M) I`` (banded Cholesky)."""
        wj = weights.reshape(self.nj, self.nc, 1)
        wb_t = (self.vb * wj).transpose(0, 2, 1)
        diag = np.matmul(wb_t, self.vb)
        wa_t = (self.va[1:] * wj[1:]).transpose(0, 2, 1)
        diag[:-1] += np.matmul(wa_t, self.va[1:])
        off = np.matmul(wa_t, self.vb[1:])
        idx_d, sel_d, idx_o = self._index
        band = np.zeros((self.HALF + 1, self.n))
        flat = band.reshape(-1)  # a view (ndarray.flat assignment is far slower)
        flat[idx_d] = diag.reshape(-1)[sel_d]
        flat[idx_o] = off.reshape(-1)
        if reg:
            band[self.HALF] += reg * band[self.HALF].mean()
        chol, info = dpbtrf(band, lower=0, overwrite_ab=1)
        return _solver(dpbtrs, chol, info)


_BAND_CACHE = {}


def _band_index(nj):
    """Flat indices into upper band storage of the diagonal and off-diagonal blocks."""
    if nj in _BAND_CACHE:
        return _BAND_CACHE[nj]
    half, n = BandedOps.HALF, 6 * nj
    b, r, s = np.meshgrid(np.arange(nj), np.arange(6), np.arange(6), indexing='ij')
    rows, cols = 6 * b + r, 6 * b + s
    sel_d = (r <= s).reshape(-1)
    idx_d = ((half + rows - cols) * n + cols).reshape(-1)[sel_d]
    rows, cols = 6 * b[:-1] + r[:-1], 6 * (b[:-1] + 1) + s[:-1]
    idx_o = ((half + rows - cols) * n + cols).reshape(-1)
    _BAND_CACHE[nj] = (idx_d, sel_d, idx_o)
    return _BAND_CACHE[nj]


class DualResult:
    """Outcome of :func:`solve_dual`."""

    __slots__ = ('q', 'lam', 'iterations', 'error', 'low', 'up')

    def __init__(self, q, lam, iterations, error, low, up):
        """Store the solution, multipliers, factorisations, ``max |A q - b|``, bounds."""
        self.q, self.lam, self.iterations, self.error = q, lam, iterations, error
        self.low, self.up = low, up  # cables at their lower / upper bound


def _line_maximum(a, c, s, lower, upper, slope0):
    """
    Return the exact maximiser ``t >= 0`` of the dual along a direction, or None (unbounded).

    Along ``lam + t d`` the cables' unclipped force densities are ``a + t c`` and the
    directional derivative is ``phi'(t) = d^T b - s^T clip(a + t c, lower, upper)`` with
    ``s = A^T d`` and ``c = s / h``: piecewise linear and non-increasing. A moving cable is
    free between the times it crosses its two (finite) bounds and adds ``-s_i c_i`` to the
    slope of ``phi'`` there, so the events are the crossing times, clipped at 0 (a cable
    free at ``t = 0`` enters there). They are sorted once and walked in plain floats until
    ``phi'`` drops to 0: the root is usually within the first few events (before the first
    one for a singular piece's step), so this costs a fixed ~15 numpy calls.
    """
    both = np.concatenate((c, c))
    moving = both != 0.0
    times = np.full(len(both), np.inf)  # cables the direction does not move: no event
    np.divide(np.concatenate((lower - a, upper - a)), both, out=times, where=moving)
    np.maximum(times, 0.0, out=times)
    # at a cable's lower-bound time phi' gains slope -s|c| (entering if c > 0, else
    # leaving, where the slope it added is given back), the opposite at the upper one
    gain = s * np.abs(c)
    order = np.argsort(times)
    events = zip(times[order].tolist(), np.concatenate((-gain, gain))[order].tolist())
    t0, v0, slope = 0.0, slope0, 0.0
    for t, change in events:
        if t == math.inf:
            break
        if t > t0:
            v = v0 + slope * (t - t0)
            if v <= 0.0:
                return _root(t0, v0, t, v)
            t0, v0 = t, v
        slope += change
    # after the last event every moving cable is clamped again (both bounds are finite):
    # phi' stays at v0 > 0 and the dual grows without bound along the line
    return None


def _root(t0, v0, t1, v1):
    """Return the root of the line through (t0, v0), (t1, v1) with v0 > 0 >= v1."""
    return t0 + (t1 - t0) * v0 / (v0 - v1) if v0 != v1 else t0


def _singular(free, n_rows):
    """Return True when fewer cables are free than the equations have rows."""
    return int(free.sum()) < n_rows


def _shifts(singular, reg):
    """
    Return the diagonal shifts to try for a Newton matrix.

    A singular one (fewer free cables than rows) is shifted (the ``reg`` note of
    :func:`solve_dual`). Otherwise it is tried unshifted first, which is more accurate (the
    shift's relative error times the condition number, ~1e4 here, shows in the residual);
    rounding can still defeat a tiny shift, hence the larger one last.
    """
    return (reg, 1e4 * reg) if singular else (0.0, reg, 1e4 * reg)


def _factor_and_solve(ops, weights, shifts, rhs):
    """Factor the Newton matrix with the first shift that works; return (solve, x) or Nones."""
    for shift in shifts:
        try:
            solve = ops.factor(weights, shift)
            return solve, solve(rhs)
        except (np.linalg.LinAlgError, RuntimeError, ValueError):
            continue
    return None, None


def _state(q_free, lower, upper):
    """Return each cable's piece: 0 strictly inside its bounds, 1 at lower, 2 at upper."""
    state = (q_free <= lower).view(np.int8)
    return state + 2 * (q_free >= upper).view(np.int8)


def _dual_value(lam, b_eq, h_diag, q, g):
    """Return the dual function at ``lam`` (``q = q(lam)``, ``g = A^T lam``)."""
    return float(lam @ b_eq + q @ (0.5 * h_diag * q - g))


def _result(q, lam, iterations, err, state, solve_state, q_free, lower, upper, masks=None):
    """
    Return the :class:`DualResult`, with the active set to start the next goal from.

    At a degenerate solution some cables sit exactly at a bound while free in the piece
    whose Newton matrix solved it (the upright robot: most rim cables at ``q_min``). That
    piece is the better start for the next goal: its matrix is regular, and a goal that
    lifts those cables off the bound is then one step away instead of one line search per
    cable. ``masks`` are the (low, up) arrays of ``solve_state`` if the caller has them.
    """
    keep = solve_state is not None  # keep the solving piece as the next start
    if keep and state.tobytes() != solve_state.tobytes():
        moved = state != solve_state
        gap = np.minimum(np.abs(q_free - lower), np.abs(q_free - upper))[moved]
        keep = bool(np.all(gap <= 1e-9 * (1.0 + np.maximum(np.abs(lower),
                                                           np.abs(upper))[moved])))
    if not keep:
        return DualResult(q, lam, iterations, err, state == 1, state == 2)
    low, up = masks if masks is not None else (solve_state == 1, solve_state == 2)
    return DualResult(q, lam, iterations, err, low, up)


def _piece_solution(ops, state, hinv, b_eq, lower, upper, reg, masks=None):
    """
    Return (singular, solve, lam): the multipliers solving the equations of a piece.

    ``(A_F H_F^-1 A_F^T) lam = b - A q_fixed`` with the cables of ``state`` 1 / 2 at their
    lower / upper bound (``masks``: those two boolean arrays, if the caller has them); one
    Newton step from anywhere on that piece lands there.
    """
    low, up = masks if masks is not None else (state == 1, state == 2)
    rhs = b_eq - ops.matvec(lower * low + upper * up)
    free = state == 0
    singular = _singular(free, ops.n)
    solve, lam = _factor_and_solve(ops, free * hinv, _shifts(singular, reg), rhs)
    return singular, solve, lam


def _evaluate(ops, lam, hinv, b_eq, lower, upper, g=None):
    """Return ``(g, q_free, state, q, res, err)`` at multipliers ``lam`` (``g = A^T lam``)."""
    if g is None:
        g = ops.rmatvec(lam)
    q_free = g * hinv
    state = _state(q_free, lower, upper)
    q = np.minimum(np.maximum(q_free, lower), upper)
    res = b_eq - ops.matvec(q)
    return g, q_free, state, q, res, float(np.abs(res).max())


def solve_dual(ops, h_diag, b_eq, lower, upper, lam, tol, max_iter=150, reg=1e-14,
               piece=None, max_pivots=8):
    """
    Solve the box-bounded QP from multipliers ``lam``; return a :class:`DualResult` or None.

    With ``piece = (low, up)`` (the previous goal's active bounds), ``lam`` is ignored and
    the start is the solution of the equations with those bounds active,
    ``(A_F H_F^-1 A_F^T) lam = b - A q_fixed``: one Newton step from that piece would land
    there. A warm start from the previous multipliers alone puts every cable that was close
    to a bound on the wrong side of it as soon as the geometry moves.

    Each step goes along the Newton direction of the current piece, shifted by ``reg``
    times its mean diagonal, to the exact maximum of the dual on that line. With more
    active bounds than the equations have rows (common here: many cables at ``q_min``) the
    Newton matrix is singular; the shifted direction then mostly frees the next cable, as
    an active-set step would, and once the active set is right the full step is exact.
    Before those steps, a start on a square piece is pivoted as in the dual simplex method
    (at most ``max_pivots`` times; see the comment in the code). Bounds must be finite.

    :param tol: accept when ``max |A q - b| <= tol`` (N)
    :return: the result; its ``iterations`` count pivots and Newton steps
    """
    hinv = 1.0 / h_diag
    solve, solve_key = None, None  # the factorisation and the piece it belongs to
    solve_state = None
    singular = False
    if piece is not None:
        low, up = piece
        solve_state = low.view(np.int8) + 2 * up.view(np.int8)
        solve_key = solve_state.tobytes()
        singular, solve, lam = _piece_solution(ops, solve_state, hinv, b_eq, lower, upper, reg,
                                               piece)
        if lam is None:
            return None
    start_state = solve_state  # its (low, up) masks are ``piece``
    g, q_free, state, q, res, err = _evaluate(ops, lam, hinv, b_eq, lower, upper)
    # Pivots from a square piece (as many free cables as rows, the usual case here), as
    # in the dual simplex method: while the piece's solution only puts free cables beyond
    # their bounds, move along the direction that changes the worst one alone (from the
    # factorisation at hand) to the exact maximum, where a bound cable takes its place;
    # then solve the new square piece. Anything else goes to the Newton steps below.
    pivots = 0
    while piece is not None and pivots < max_pivots:
        if err <= tol or singular or int((solve_state == 0).sum()) != ops.n:
            break
        moved = state != solve_state
        if not moved.any() or (moved & (state == 0)).any():
            break  # refinement, or a bound cable to free: Newton steps
        beyond = np.maximum(lower - q_free, q_free - upper) * moved
        i = int(beyond.argmax())
        step = solve(ops.column(i))  # A_F^-T e_i up to scale: moves cable i alone
        if state[i] == 1:
            step = -step
        s_dir = ops.rmatvec(step)
        slope = float(res @ step)
        if not slope > 0.0:
            break
        t = _line_maximum(q_free, s_dir * hinv, s_dir, lower, upper, slope)
        if t is None or t <= 0.0:
            return None  # unbounded dual: no taut equilibrium (proxsuite says why)
        lam = lam + t * step
        g = g + t * s_dir
        state = _state(g * hinv, lower, upper)  # the new basis is all the step decides
        basis = solve_state.copy()
        basis[i] = state[i]
        basis[(basis != 0) & (state == 0)] = 0  # the cables the step freed
        key = basis.tobytes()
        singular_b, solve_b, lam_b = _piece_solution(ops, basis, hinv, b_eq, lower, upper,
                                                     reg)
        if lam_b is None or singular_b:
            g, q_free, state, q, res, err = _evaluate(ops, lam, hinv, b_eq, lower, upper, g)
            break
        singular, solve, solve_state, solve_key, lam = False, solve_b, basis, key, lam_b
        g, q_free, state, q, res, err = _evaluate(ops, lam, hinv, b_eq, lower, upper)
        pivots += 1
    for it in range(max_iter):
        if err <= tol:
            return _result(q, lam, pivots + it, err, state, solve_state, q_free, lower,
                           upper, piece if solve_state is start_state else None)
        if not math.isfinite(err):
            return None
        step = None
        key = state.tobytes()
        if solve is not None and key == solve_key:
            try:  # the same piece: reuse its factorisation
                step = solve(res)
            except (np.linalg.LinAlgError, RuntimeError, ValueError):
                step = None
        if step is None:
            free = state == 0
            singular = _singular(free, ops.n)
            if not free.any():
                return None
            solve, step = _factor_and_solve(ops, free * hinv, _shifts(singular, reg), res)
            solve_state, solve_key = state, key
            if step is None:
                return None
        s_dir = ops.rmatvec(step)
        # Same piece at t = 1 as at t = 0 (each cable's state unchanged; along a line a
        # cable cannot leave a state and come back): the dual is quadratic there and the
        # full Newton step is its maximum. A full step onto another piece is taken when it
        # raises the dual enough (Armijo): several bounds may change at once. Otherwise,
        # and always for a singular piece (its shifted step is far too long for a full
        # step), go to the exact maximum on the line.
        full = not singular
        if full:
            g_new = g + s_dir
            state_new = _state(g_new * hinv, lower, upper)
            if state_new.tobytes() != key:
                q_t = np.minimum(np.maximum(g_new * hinv, lower), upper)
                slope = float(res @ step)
                theta = _dual_value(lam, b_eq, h_diag, q, g)
                theta_t = _dual_value(lam + step, b_eq, h_diag, q_t, g_new)
                # a full step onto a singular piece would be followed by one line search
                # per cable it clamped: take the exact maximum on this line instead
                full = theta_t >= theta + 1e-4 * slope and not _singular(state_new == 0, ops.n)
        t = 1.0
        if not full:
            slope = float(res @ step)
            if not math.isfinite(slope) or slope <= 0.0:
                return None
            t = _line_maximum(q_free, s_dir * hinv, s_dir, lower, upper, slope)
            if t is None or t <= 0.0:
                return None  # unbounded dual: no taut equilibrium (proxsuite says why)
        lam = lam + t * step
        g, q_free, state, q, res, err = _evaluate(ops, lam, hinv, b_eq, lower, upper,
                                                  g + t * s_dir)
    if err <= tol:
        return _result(q, lam, pivots + max_iter, err, state, solve_state, q_free, lower,
                       upper)
    return None
