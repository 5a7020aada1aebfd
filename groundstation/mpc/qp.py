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

import importlib.util
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

if importlib.util.find_spec("groundstation.mpc._qpcore") is None:   # no fallback: the loop exists once, in C
    raise ImportError("groundstation.mpc._qpcore is not built: run scripts/setup.sh "
                      "(pip install -e . compiles groundstation/mpc/_qpcore.c)")
from groundstation.mpc import _qpcore  # noqa: E402  (compiled by pip install -e . / scripts/setup.sh)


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


def _active_set(H, g, A_eq, b_eq, A_in, b_in, lo, hi, x, side, W_in, max_iter, tol):
    """Phase-2 loop from a feasible x with initial working set (side, W_in); the loop
    itself is compiled (_qpcore.c: per iteration the KKT system on the free variables
    by LU with partial pivoting, the minimum-norm least-squares solution if it is
    singular, then the multiplier or ratio test of the module docstring).
    Returns (x, side, W_in, lam, iterations, optimal)."""
    n, ne, ni = x.size, A_eq.shape[0], A_in.shape[0]
    x = np.array(x, dtype=float)
    side = np.array(side, dtype=np.int8)
    W = np.zeros(ni, dtype=np.int64)
    W[:len(W_in)] = W_in
    lam = np.zeros(ne + ni)
    f64 = np.ascontiguousarray
    it, ok, nW, nlam = _qpcore.active_set(f64(H, dtype=float), f64(g, dtype=float), f64(A_eq, dtype=float),
                                          f64(A_in, dtype=float), f64(b_in, dtype=float), f64(lo, dtype=float),
                                          f64(hi, dtype=float), x, side, W, lam, n, ne, ni, len(W_in),
                                          int(max_iter), float(tol))
    return x, side, W[:nW].tolist(), lam[:nlam], it, bool(ok)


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


@dataclass
class ElasticQPResult:
    """Result of ``solve_elastic_qp``: x = [p, s+, s-], status, iterations, lam_eq (ne,)."""

    x: np.ndarray
    status: QPStatus
    iterations: int
    lam_eq: np.ndarray


def solve_elastic_qp(H, g, J, c, nu: float, eps: float, lo, hi, z0, max_iter: int,
                     tol: float = 1e-10, feas_tol: float = 1e-9) -> ElasticQPResult | None:
    """The SQP's elastic QP (sqp.py module docstring), without general inequalities:
        min 1/2 p^T H p + g^T p + nu 1^T (s+ + s-) + eps/2 |s|^2
        s.t. J p - s+ + s- = -c,   lo <= p <= hi,   s+, s- >= 0,
    assembled and solved in the compiled loop from the start z0 = [p0, s+, s-] (the same
    QP, start and loop as ``solve_qp`` on the assembled arrays; without its Python-side
    assembly and result bookkeeping). None if z0 is not feasible (then ``solve_qp``, with
    its phase 1, is the one to call)."""
    n, ne = g.size, c.size
    z = np.array(z0, dtype=float)
    lam = np.empty(ne)
    f64 = np.ascontiguousarray
    it, st = _qpcore.elastic_qp(f64(H, dtype=float), f64(g, dtype=float), f64(J, dtype=float),
                                f64(c, dtype=float), float(nu), float(eps), f64(lo, dtype=float),
                                f64(hi, dtype=float), z, lam, n, ne, int(max_iter), float(tol), float(feas_tol))
    if st == 2:
        return None
    return ElasticQPResult(z, QPStatus.OPTIMAL if st == 0 else QPStatus.MAX_ITER, it, lam)

