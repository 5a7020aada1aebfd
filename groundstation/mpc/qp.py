"""Primal active-set QP solver with a phase-1 (thesis App. B.2, Nocedal & Wright 16.3).

Problem
-------
    min_x  1/2 x^T H x + g^T x
    s.t.   A_eq x  = b_eq          (always in the working set)
           A_in x <= b_in          (general inequalities)
           lo <= x <= hi           (box; an active bound fixes the variable)

H must be positive definite on the null space of the working set (the SQP
passes a convexified exact, Gauss-Newton or damped-BFGS matrix plus a small diagonal).

Phase 1: if no feasible start is known, the elastic problem
    min 1^T (s+ + s- + s_in) + eps/2 |x - x_bar|^2
    s.t. A_eq x + s+ - s- = b_eq,  A_in x - s_in <= b_in,  box,  s >= 0
has the obvious feasible start x = clip(x_bar), s = residuals, and is solved
by the same active-set loop; a positive optimal slack means infeasible.

Each iteration solves the equality-constrained QP on the free variables F
(variables not fixed at a bound) with working rows W:
    [ H_FF   A_WF^T ] [ p_F ]   [ -(H x + g)_F ]
    [ A_WF   0      ] [ lam ] = [  0           ]
p = 0 -> check signs: lam_i >= 0 for active inequalities, and for a variable
at a bound the bound multiplier nu_i = -side_i (H x + g + A_W^T lam)_i >= 0
(side = +1 upper, -1 lower); drop the most negative. p != 0 -> step
alpha = min(1, ratio to the nearest blocking bound/inequality), add it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np


class QPStatus(Enum):
    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"          # phase 1 found no feasible point; x = least violation
    MAX_ITER = "max_iter"              # iteration cap; x is feasible, not optimal


@dataclass
class QPResult:
    """Solution of ``solve_qp``.

    x : solution. status : QPStatus. iterations : active-set iterations
    (phase 1 + phase 2). lam_eq : multipliers of A_eq x = b_eq (L = q + lam^T (A x - b)).
    lam_in : multipliers of A_in x <= b_in (>= 0). nu : bound multipliers
    (>= 0 at an active bound, 0 otherwise). side : -1 at lower, +1 at upper, 0 free.
    violation : max constraint violation of x. obj : objective value.
    """

    x: np.ndarray
    status: QPStatus
    iterations: int
    lam_eq: np.ndarray
    lam_in: np.ndarray
    nu: np.ndarray
    side: np.ndarray
    violation: float
    obj: float
    active_in: list[int] = field(default_factory=list)


def _as2d(A, n):
    return np.zeros((0, n)) if A is None else np.atleast_2d(np.asarray(A, dtype=float))


def _as1d(b, k):
    return np.zeros(k) if b is None else np.asarray(b, dtype=float).reshape(-1)


def violation(x, A_eq, b_eq, A_in, b_in, lo, hi) -> float:
    """Largest violation of the constraints at x (0 if feasible)."""
    v = [0.0]
    if A_eq.shape[0]:
        v.append(np.max(np.abs(A_eq @ x - b_eq)))
    if A_in.shape[0]:
        v.append(np.max(A_in @ x - b_in))
    v.append(np.max(lo - x))
    v.append(np.max(x - hi))
    return float(max(v))


try:                                   # numpy's LU gufunc without the np.linalg.solve wrapper
    from numpy.linalg import _umath_linalg as _ul  # (half the call overhead on these small systems)

    def _lu_solve(K, rhs):
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            return _ul.solve1(K, rhs, signature="dd->d")  # NaN (no exception) if singular

    _lu_solve(np.eye(2), np.ones(2))   # a private API: check it once here, not in the QP loop
except (ImportError, AttributeError, TypeError, ValueError):  # pragma: no cover - other numpy builds
    def _lu_solve(K, rhs):
        return np.linalg.solve(K, rhs)


def _solve_kkt(K, rhs):
    try:
        sol = _lu_solve(K, rhs)
        if np.isfinite(sol).all():
            return sol
    except np.linalg.LinAlgError:
        pass
    return np.linalg.lstsq(K, rhs, rcond=None)[0]


def _active_set(H, g, A_eq, b_eq, A_in, b_in, lo, hi, x, side, W_in, max_iter, tol):
    """Phase-2 loop from a feasible x with initial working set (side, W_in)."""
    n = x.size
    ne = A_eq.shape[0]
    x = x.copy()
    side = side.copy()
    W_in = list(W_in)
    lam = np.zeros(ne + len(W_in))
    gscale = 1.0 + np.max(np.abs(g), initial=0.0)
    ni = A_in.shape[0]
    it = 0
    # per-iteration numpy overhead matters here (30-50 variables, hundreds of
    # iterations per SQP solve): plain index arrays, no context managers
    while it < max_iter:
        it += 1
        free = side == 0
        idx = np.flatnonzero(free)
        Aw = np.vstack([A_eq, A_in[W_in]]) if W_in else A_eq
        nF, nW = idx.size, Aw.shape[0]
        grad = H @ x + g
        AwF = Aw[:, idx]
        K = np.zeros((nF + nW, nF + nW))
        K[:nF, :nF] = H[idx[:, None], idx]
        K[:nF, nF:] = AwF.T
        K[nF:, :nF] = AwF
        rhs = np.zeros(nF + nW)
        rhs[:nF] = -grad[idx]
        sol = _solve_kkt(K, rhs)
        p = np.zeros(n)
        p[idx] = sol[:nF]
        lam = sol[nF:]
        pnorm = float(np.abs(p).max()) if n else 0.0
        if pnorm <= tol * (1.0 + (float(np.abs(x).max()) if n else 0.0)):
            # multipliers at x: inequality rows and bounds
            r = grad + Aw.T @ lam
            nu = -side * r
            lam_in = lam[ne:]
            jb = int(np.argmin(nu)) if n else 0
            nub = nu[jb] if n else 0.0
            ji = int(np.argmin(lam_in)) if lam_in.size else -1
            lmi = lam_in[ji] if lam_in.size else 0.0
            thr = -tol * gscale
            if nub >= thr and lmi >= thr:
                return x, side, W_in, lam, it, True
            if nub <= lmi:
                side[jb] = 0
            else:
                W_in.pop(ji)
            continue
        # ratio test over free variables and inactive inequality rows (every
        # divisor below is > 0: p > 0, p < 0, A_in p > 1e-14 |p| with |p| > 0);
        # p = 0 on fixed variables, so pF != 0 selects the moving free ones
        alpha, block = 1.0, None
        pF = sol[:nF]
        mv = pF != 0.0
        if mv.any():
            im, pm = idx[mv], pF[mv]
            pos = pm > 0
            ra = (np.where(pos, hi[im], lo[im]) - x[im]) / pm     # +inf for an infinite bound
            k = int(np.argmin(ra))
            if ra[k] < alpha:
                alpha, block = max(float(ra[k]), 0.0), ("b", int(im[k]), 1 if pos[k] else -1)
        if ni:
            inact = np.ones(ni, bool)
            inact[W_in] = False
            ap = A_in @ p
            cand = np.flatnonzero(inact & (ap > 1e-14 * pnorm))
            if cand.size:
                ra = (b_in[cand] - A_in[cand] @ x) / ap[cand]
                k = int(np.argmin(ra))
                if ra[k] < alpha:
                    alpha, block = max(ra[k], 0.0), ("i", int(cand[k]), 0)
        x = x + alpha * p
        if block is not None:
            kind, j, s = block
            if kind == "b":
                side[j] = s
                x[j] = hi[j] if s > 0 else lo[j]
            else:
                W_in.append(j)
    return x, side, W_in, lam, it, False


def _check(H, g, A_eq, b_eq, A_in, b_in, lo, hi):
    n = g.size
    if H.shape != (n, n):
        raise ValueError(f"H has shape {H.shape}, expected ({n}, {n})")
    for name, A, b in (("A_eq", A_eq, b_eq), ("A_in", A_in, b_in)):
        if A.shape[1] != n or A.shape[0] != b.size:
            raise ValueError(f"{name} has shape {A.shape} with {b.size} right-hand sides; expected (k, {n})")
    if lo.size != n or hi.size != n:
        raise ValueError(f"bounds must have length {n}")
    if np.any(lo > hi):
        raise ValueError("lower bound above upper bound")
    for name, a in (("H", H), ("g", g), ("A_eq", A_eq), ("b_eq", b_eq), ("A_in", A_in), ("b_in", b_in)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or inf")


def solve_qp(H, g, A_eq=None, b_eq=None, A_in=None, b_in=None, lo=None, hi=None,
             x0=None, max_iter: int | None = None, tol: float = 1e-10,
             feas_tol: float = 1e-9, check: bool = True) -> QPResult:
    """Solve the convex QP above (see module docstring).

    ``x0`` is used as the start if it is feasible (the working set is then
    the bounds and inequalities active at x0); otherwise phase 1 runs from
    it. Never raises on an infeasible or degenerate problem: the status says.
    ``check=False`` skips the shape/NaN validation (callers that built the
    arrays themselves, e.g. the SQP).
    """
    H = np.asarray(H, dtype=float)
    g = np.asarray(g, dtype=float).reshape(-1)
    n = g.size
    A_eq, A_in = _as2d(A_eq, n), _as2d(A_in, n)
    b_eq, b_in = _as1d(b_eq, A_eq.shape[0]), _as1d(b_in, A_in.shape[0])
    lo = np.full(n, -np.inf) if lo is None else np.asarray(lo, dtype=float).reshape(-1)
    hi = np.full(n, np.inf) if hi is None else np.asarray(hi, dtype=float).reshape(-1)
    if check:
        _check(H, g, A_eq, b_eq, A_in, b_in, lo, hi)
    ne, ni = A_eq.shape[0], A_in.shape[0]
    if max_iter is None:
        max_iter = 10 * (n + ne + ni) + 20
    xb = np.zeros(n) if x0 is None else np.clip(np.asarray(x0, float).reshape(-1), lo, hi)
    iters = 0
    if violation(xb, A_eq, b_eq, A_in, b_in, lo, hi) > feas_tol:
        # ---- phase 1 on the elastic problem, variables [x, s+, s-, s_in]
        fin = np.isfinite(xb)
        xb = np.where(fin, xb, 0.0)
        rq = b_eq - A_eq @ xb
        ri = A_in @ xb - b_in
        m1 = n + 2 * ne + ni
        eps = 1e-8
        H1 = eps * np.eye(m1)
        g1 = np.concatenate([-eps * xb, np.ones(2 * ne + ni)])
        A1 = np.hstack([A_eq, np.eye(ne), -np.eye(ne), np.zeros((ne, ni))])
        I1 = np.hstack([A_in, np.zeros((ni, 2 * ne)), -np.eye(ni)])
        lo1 = np.concatenate([lo, np.zeros(2 * ne + ni)])
        hi1 = np.concatenate([hi, np.full(2 * ne + ni, np.inf)])
        z = np.concatenate([xb, np.maximum(rq, 0), np.maximum(-rq, 0), np.maximum(ri, 0)])
        side1 = np.where(z <= lo1, -1, np.where(z >= hi1, 1, 0)).astype(np.int8)
        W1 = [i for i in range(ni) if I1[i] @ z >= 0.0 and z[n + 2 * ne + i] == 0.0]
        z, side1, _, _, it1, _ = _active_set(H1, g1, A1, b_eq, I1, b_in, lo1, hi1, z, side1, W1,
                                             max_iter, tol)
        iters += it1
        xb = z[:n]
        if violation(xb, A_eq, b_eq, A_in, b_in, lo, hi) > feas_tol:
            return QPResult(xb, QPStatus.INFEASIBLE, iters, np.zeros(ne), np.zeros(ni), np.zeros(n),
                            np.zeros(n, np.int8), violation(xb, A_eq, b_eq, A_in, b_in, lo, hi),
                            float(0.5 * xb @ H @ xb + g @ xb))
    side = np.where(xb <= lo, -1, np.where(xb >= hi, 1, 0)).astype(np.int8)
    W_in = [i for i in range(ni) if A_in[i] @ xb >= b_in[i] - feas_tol] if ni else []
    x, side, W_in, lam, it2, ok = _active_set(H, g, A_eq, b_eq, A_in, b_in, lo, hi, xb, side, W_in,
                                              max_iter, tol)
    iters += it2
    return _result(H, g, A_eq, b_eq, A_in, b_in, lo, hi, x, side, W_in, lam, iters,
                   QPStatus.OPTIMAL if ok else QPStatus.MAX_ITER)


def _result(H, g, A_eq, b_eq, A_in, b_in, lo, hi, x, side, W_in, lam, iters, status):
    ne, ni = A_eq.shape[0], A_in.shape[0]
    lam_eq = lam[:ne].copy() if lam.size >= ne else np.zeros(ne)
    lam_in = np.zeros(ni)
    if W_in and lam.size == ne + len(W_in):
        lam_in[W_in] = lam[ne:]
    r = H @ x + g + A_eq.T @ lam_eq + A_in.T @ lam_in
    nu = np.where(side != 0, -side * r, 0.0)
    return QPResult(x, status, iters, lam_eq, lam_in, nu, side,
                    violation(x, A_eq, b_eq, A_in, b_in, lo, hi), float(0.5 * x @ H @ x + g @ x), W_in)
