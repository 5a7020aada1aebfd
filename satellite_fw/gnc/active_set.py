"""Primal active-set solver for bounded linear least squares (thesis 4.2.2, App. B.2).

Problem (the control-allocation QP of eq. 4.20 with A = W^(1/2) B, b = W^(1/2) w):

    min_x  0.5 |A x - b|^2 + 0.5 eps |x|^2     s.t.  lo <= x <= hi

``eps`` is a tiny tie-break (default 1e-12 |A|_F^2): A has a null space
(opposite thrusters cancel), so the unregularised optimum is not unique in x;
the tie-break picks the least-effort optimum and makes the reduced Hessian
positive definite, so the classical finite-termination argument of the primal
active-set method (Nocedal & Wright, Alg. 16.3) applies. The optimal A x moves
by O(eps), far below the 1e-8 the tests ask for.

Only numpy: the controller must not depend on scipy (tests compare with
scipy.optimize.lsq_linear as the reference).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class QPStatus(StrEnum):
    OPTIMAL = "optimal"
    MAX_ITER = "max-iter"


@dataclass(frozen=True)
class BLSResult:
    """x : solution; status : QPStatus; iterations : active-set changes + steps;
    active : -1 at lower bound, +1 at upper bound, 0 free (per variable)."""

    x: np.ndarray
    status: QPStatus
    iterations: int
    active: np.ndarray


def solve_bounded_lsq(A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                      x0: np.ndarray | None = None, eps: float | None = None,
                      max_iter: int | None = None) -> BLSResult:
    """Solve min 0.5|Ax - b|^2 + 0.5 eps|x|^2 s.t. lo <= x <= hi by a primal active set.

    Parameters
    ----------
    A : (p, n). b : (p,). lo, hi : (n,) with lo <= hi (lo == hi fixes a variable,
        e.g. a failed thruster at 0). x0 : feasible-ized start (clipped), default lo.
    eps : tie-break weight, default 1e-12 |A|_F^2. max_iter : default 5 n + 10.
    """
    A = np.asarray(A, float)
    b = np.asarray(b, float)
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    p, n = A.shape
    if b.shape != (p,) or lo.shape != (n,) or hi.shape != (n,):
        raise ValueError(f"shapes: A {A.shape}, b {b.shape}, lo {lo.shape}, hi {hi.shape} do not match")
    if np.any(lo > hi) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("bounds must be finite with lo <= hi")
    eps = 1e-12 * max(float(np.sum(A * A)), 1e-300) if eps is None else float(eps)
    max_iter = 5 * n + 10 if max_iter is None else int(max_iter)
    x = np.clip(lo if x0 is None else np.asarray(x0, float), lo, hi)
    fixed = lo == hi
    # Working set: every variable sitting on a bound starts active (-1 lower, +1 upper).
    act = np.where(x <= lo, -1, np.where(x >= hi, 1, 0))
    x = np.where(act == -1, lo, np.where(act == 1, hi, x))
    # Augmented least-squares form of the regularised objective: |[A; sqrt(eps) I] x - [b; 0]|^2.
    se = np.sqrt(eps)
    scale = max(1.0, float(np.max(np.abs(hi - lo))))
    it = 0
    while it < max_iter:
        it += 1
        free = act == 0
        r = b - A @ x
        # -- Equality-constrained subproblem on the current face (active bounds held):
        #    min_p |A_F p - r|^2 + eps |x_F + p|^2   ->   augmented least squares, p_A = 0.
        step = np.zeros(n)
        if free.any():
            AF = np.vstack([A[:, free], se * np.eye(int(free.sum()))])
            rhs = np.concatenate([r, -se * x[free]])
            step[free] = np.linalg.lstsq(AF, rhs, rcond=None)[0]
        if np.linalg.norm(step) <= 1e-13 * scale:
            # -- x minimises the face. KKT multipliers of the active bounds from the
            #    gradient g = A^T (A x - b) + eps x:  at a lower bound lambda = g_i,
            #    at an upper bound lambda = -g_i; all >= 0 means x is optimal.
            g = A.T @ (A @ x - b) + eps * x
            lam = np.where(act == -1, g, np.where(act == 1, -g, np.inf))
            lam[fixed] = np.inf
            j = int(np.argmin(lam))
            if lam[j] >= -1e-15 * max(1.0, float(np.abs(g).max())):
                return BLSResult(x, QPStatus.OPTIMAL, it, act)
            act[j] = 0  # drop the most negative multiplier's bound
            continue
        # -- Step towards the face minimum, stopped by the first bound it would cross:
        #    alpha = min(1, min_i (bound_i - x_i) / p_i) over free i moving towards a bound.
        alpha, block, side = 1.0, -1, 0
        for i in np.flatnonzero(free):
            if step[i] < 0:
                a_i, s_i = (lo[i] - x[i]) / step[i], -1
            elif step[i] > 0:
                a_i, s_i = (hi[i] - x[i]) / step[i], 1
            else:
                continue
            if a_i < alpha:
                alpha, block, side = max(a_i, 0.0), i, s_i
        x = x + alpha * step
        if block >= 0:
            act[block] = side
            x[block] = lo[block] if side < 0 else hi[block]
        x = np.clip(x, lo, hi)
    return BLSResult(x, QPStatus.MAX_ITER, it, act)
