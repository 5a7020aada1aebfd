"""Sequential quadratic programming with an l1 merit line search (thesis App. B.1).

Problem (x scaled so that the box is O(1)):
    min f(x)  s.t.  c(x) = 0,  d(x) <= 0,  lo <= x <= hi.

Iteration k solves the elastic QP (an exact-penalty Sl1QP; always feasible,
so a truly infeasible linearisation still yields a best-effort step):
    min_{p, s+, s-}  1/2 p^T H_k p + grad f^T p + nu 1^T (s+ + s-) + eps/2 |s|^2
    s.t.  c + C p = s+ - s-,   d + G p <= 0,   lo - x <= p <= hi - x,   s >= 0
H_k: Gauss-Newton 2 J_r^T J_r (+ mu I) when f = |r(x)|^2, or the damped BFGS
update of the Lagrangian Hessian (Powell: theta = 1 if s'y >= 0.2 s'Bs, else
0.8 s'Bs / (s'Bs - s'y), y <- theta y + (1 - theta) B s), or (EXACT, the default)
the exact Lagrangian Hessian 2 J_r^T J_r + Evaluation.hess2(lam) in the local phase
(linearisation consistent, last step full), made positive definite on the null space
of C by + rho C^T C (gradient shifted by rho C^T c, so the QP is unchanged; a large
diagonal on variables at a bound), and Gauss-Newton elsewhere or when no moderate
rho suffices. Evaluations are derived lazily: trial points without derivatives, the
accepted one with them.

Merit (exact l1 penalty):  phi(x) = f(x) + nu (|c(x)|_1 + |max(d(x), 0)|_1),
Armijo backtracking phi(x + a p) <= phi(x) + 1e-4 a D with the model
derivative D = grad f^T p - nu (|c|_1 - |s|_1) - nu |d+|_1. If the full step is
rejected, one second-order correction (the QP again with c replaced by
c(x + p) - C p) is tried before backtracking (Maratos effect).

The iterate is always inside the box (the QP keeps it there; it is also
clipped). A wall-clock deadline returns the best iterate seen.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

import numpy as np

from groundstation.mpc.qp import QPStatus, solve_qp


class HessianKind(Enum):
    GAUSS_NEWTON = "gauss-newton"      # needs residual Jacobians (f = |r|^2)
    BFGS = "bfgs"                      # damped BFGS (thesis App. B.1)
    STRUCTURED = "structured"          # Gauss-Newton + SR1 secant model of the rest (needs r, Jr)
    EXACT = "exact"                    # Gauss-Newton + exact second-order term (Evaluation.hess2);
                                       # STRUCTURED where an evaluation has no hess2 (but r),
                                       # plain Gauss-Newton where it has neither


class SQPStatus(Enum):
    CONVERGED = "converged"                # KKT within tolerance, feasible
    INFEASIBLE = "infeasible"              # stationary, but constraint residual above tolerance
    DEADLINE = "deadline"                  # wall-clock deadline; best iterate returned
    MAX_ITER = "max_iter"                  # iteration cap; best iterate returned
    LINE_SEARCH_FAILED = "line_search_failed"


@dataclass
class Evaluation:
    """f, grad (n,), c_eq (ne,), J_eq (ne, n), c_in (ni,), J_in (ni, n), and,
    for Gauss-Newton, the residual Jacobian Jr (nr, n) with f = |r|^2.
    hess2 (HessianKind.EXACT): function (lam_eq, lam_in) -> the rest of the
    Lagrangian Hessian, 2 sum_i r_i nabla^2 r_i + sum_j lam_j nabla^2 c_j (n, n)."""

    f: float
    grad: np.ndarray | None = None
    c_eq: np.ndarray | None = None
    J_eq: np.ndarray | None = None
    c_in: np.ndarray | None = None
    J_in: np.ndarray | None = None
    Jr: np.ndarray | None = None
    r: np.ndarray | None = None
    hess2: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None


@dataclass(frozen=True)
class SQPOptions:
    """Options of ``sqp``.

    hessian : HessianKind. max_iter : SQP iterations. tol : step / KKT
    tolerance on the scaled variables. ctol : constraint tolerance (units of
    c). deadline : absolute ``time.perf_counter()`` [s] or None. nu0 : initial
    l1 penalty (nu_max its cap). mu : Gauss-Newton diagonal regularisation.
    ftol : stop when the predicted merit decrease is below ftol (1 + |phi|).
    qp_max_iter : active-set iterations per QP (a capped QP still returns a
    feasible point with a lower model value, so the step is a descent step).
    nu_stall : iterations allowed with the QP slacks active while nu > nu_max
    before returning INFEASIBLE (a stationary point of the infeasibility).
    lin_ratio : ratio test on the first step (0 disables): if the first QP needs
    slacks, a trial step x + a p that the merit accepts is still rejected (a
    halved) when some equality constraint with a significant predicted reduction
    of |c_i| (at least a tenth of the predicted l1 reduction) achieves less than
    lin_ratio of it (``_lin_ratio``): the linearisation of c at the initial guess
    is not trusted that far. Only the first iteration, where the step comes from an
    arbitrary start and nu is still its initial value, not yet grown towards the
    multipliers; applied on every elastic iteration it was measured to bring no bench
    gain and to change the 3DOF closed loop (thr 5, delay 2: fuel 2.2539 -> 2.2218 %).
    """

    hessian: HessianKind = HessianKind.EXACT
    max_iter: int = 100
    tol: float = 1e-9
    ctol: float = 1e-9
    deadline: float | None = None
    nu0: float = 10.0
    mu: float = 1e-10
    max_backtracks: int = 30
    nu_max: float = 1e4
    ftol: float = 1e-9
    qp_max_iter: int = 120
    eig_floor: float = 1e-6
    nu_stall: int = 0
    lin_ratio: float = 0.25


@dataclass
class SQPResult:
    x: np.ndarray
    status: SQPStatus
    f: float
    violation: float
    iterations: int
    lam_eq: np.ndarray
    lam_in: np.ndarray
    wall_time: float
    qp_iterations: int


def _viol(ev: Evaluation) -> tuple[float, float]:
    """(l1 norm, max norm) of the constraint violation."""
    v1, vm = 0.0, 0.0
    if ev.c_eq is not None and ev.c_eq.size:
        a = np.abs(ev.c_eq)
        v1, vm = float(a.sum()), float(a.max())
    if ev.c_in is not None and ev.c_in.size:
        a = np.maximum(ev.c_in, 0.0)
        v1, vm = v1 + float(a.sum()), max(vm, float(a.max()))
    return v1, vm


def _lin_ratio(c: np.ndarray, lin: np.ndarray, act: np.ndarray) -> float:
    """Trust-region-like quality of the linearisation of c along a step: the least
    actual / predicted reduction of |c_i| over the constraints whose predicted
    reduction |c_i| - |lin_i| is at least a tenth of the predicted l1 reduction
    |c|_1 - |lin|_1 (1.0 if there is none). lin = c + a C p, act = c(x + a p)."""
    pred = np.abs(c) - np.abs(lin)
    tot = float(np.sum(pred))
    sig = pred > 0.1 * tot
    if tot <= 0.0 or not sig.any():
        return 1.0
    return float(np.min((np.abs(c[sig]) - np.abs(act[sig])) / pred[sig]))


def _least_norm(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-norm solution of A y = b: A^T (A A^T)^-1 b when A A^T is well conditioned
    (a fifth of the cost of lstsq's SVD at these sizes), else lstsq."""
    if A.shape[1] >= A.shape[0]:
        G = A @ A.T
        try:
            w = np.linalg.solve(G, b)
            y = A.T @ w
            if np.all(np.isfinite(y)) and np.linalg.norm(A @ y - b) <= 1e-10 * (1.0 + np.linalg.norm(b)):
                return y
        except np.linalg.LinAlgError:
            pass
    return np.linalg.lstsq(A, b, rcond=None)[0]


def _convexify_aug(Hs: np.ndarray, C: np.ndarray | None,
                   fixed: np.ndarray | None = None) -> tuple[np.ndarray | None, float]:
    """(H, rho): Hs if positive definite; else Hs + rho C^T C for the smallest rho of a
    short geometric sequence that makes it so, or (None, 0) if none does. Adding rho C^T C
    (with the gradient shift rho C^T c, see qp_step) leaves the equality-constrained QP
    unchanged: positive definiteness is needed on the null space of C only, which an
    indefinite exact Lagrangian Hessian often has. ``fixed``: variables at a bound; a
    large diagonal there leaves the QP step unchanged while they stay fixed and only
    damps releasing them, so definiteness is decided on the free variables."""
    try:
        np.linalg.cholesky(Hs)
        return Hs, 0.0
    except np.linalg.LinAlgError:
        pass
    if C is None or not C.size:
        return None, 0.0
    CtC = C.T @ C
    dmax = float(np.max(np.abs(np.diag(Hs))))
    rho = dmax / max(float(np.max(np.diag(CtC))), 1e-300)
    if fixed is not None and fixed.any():
        Hs = Hs.copy()
        Hs[fixed, fixed] += 10.0 * dmax
    for _ in range(3):
        Ha = Hs + rho * CtC
        try:
            np.linalg.cholesky(Ha)
            return Ha, rho
        except np.linalg.LinAlgError:
            rho *= 10.0
    return None, 0.0


def _convexify(G: np.ndarray, A: np.ndarray, floor: float) -> np.ndarray:
    """G + A if positive definite (Cholesky test), else its eigenvalues clipped
    from below at floor * max(lambda_max, 1) (keeps the curvature information
    of the positive directions, makes the QP strictly convex)."""
    Hs = G + A
    try:
        np.linalg.cholesky(Hs)
        return Hs
    except np.linalg.LinAlgError:
        wv, V = np.linalg.eigh(Hs)
        wv = np.maximum(wv, floor * max(float(wv[-1]), 1.0))
        return (V * wv) @ V.T


def sqp(evaluate: Callable[[np.ndarray, bool], Evaluation], x0: np.ndarray, lo: np.ndarray,
        hi: np.ndarray, options: SQPOptions = SQPOptions()) -> SQPResult:
    """Minimise with SQP (see module docstring).

    ``evaluate(x, derivatives)`` returns an ``Evaluation`` (derivative fields
    may be None when ``derivatives`` is False).
    """
    t0 = time.perf_counter()
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    x = np.clip(np.asarray(x0, float).copy(), lo, hi)
    if not np.all(np.isfinite(x)):
        raise ValueError("initial guess contains NaN")
    n = x.size
    ev = evaluate(x, True)
    ne = 0 if ev.c_eq is None else ev.c_eq.size
    ni = 0 if ev.c_in is None else ev.c_in.size
    nu = options.nu0
    B = np.eye(n)
    A2 = np.zeros((n, n))                # structured second-order term (STRUCTURED)
    full_prev = False                    # last step was a full step (use A2 only then)
    consistent = ne == 0                 # last QP needed no slacks (EXACT: second-order term on)
    lam_eq, lam_in = np.zeros(ne), np.zeros(ni)
    status = SQPStatus.MAX_ITER
    qp_its = 0
    best = (x.copy(), ev)
    k = 0
    eps_s = 1e-12
    stall = 0

    def over() -> bool:
        return options.deadline is not None and time.perf_counter() > options.deadline

    def kkt_converged(e: Evaluation) -> bool:
        """Stationarity of the Lagrangian projected on the box (a variable at a bound may
        keep the gradient component pushing into it), feasibility, complementarity."""
        if _viol(e)[1] > options.ctol:
            return False
        gl = e.grad.copy()
        if ne:
            gl += e.J_eq.T @ lam_eq
        if ni:
            gl += e.J_in.T @ lam_in
            if np.max(np.abs(lam_in * e.c_in), initial=0.0) > options.tol or np.min(lam_in, initial=0.0) < 0:
                return False
        gl = np.where(x <= lo, np.minimum(gl, 0.0), np.where(x >= hi, np.maximum(gl, 0.0), gl))
        return float(np.max(np.abs(gl), initial=0.0)) <= options.tol * (1.0 + float(np.max(np.abs(e.grad))))

    def merit(e: Evaluation) -> float:
        return e.f + nu * _viol(e)[0]

    def qp_step(e: Evaluation, H: np.ndarray, ceq_rhs: np.ndarray | None, p_start: np.ndarray | None = None,
                rho: float = 0.0):
        # H may contain rho C^T C (_convexify_aug); the matching gradient shift rho C^T c
        # makes the added term rho/2 |C p + c|^2 = rho/2 |s+ - s-|^2, zero without slacks
        # variables [p (n), s+ (ne), s- (ne)]
        m = n + 2 * ne
        Hq = np.zeros((m, m))
        Hq[:n, :n] = H
        Hq[n:, n:] = eps_s * np.eye(2 * ne)
        c = e.c_eq if ceq_rhs is None else ceq_rhs
        gq = np.concatenate([e.grad + rho * (e.J_eq.T @ c) if rho else e.grad, np.full(2 * ne, nu)])
        Aeq = np.hstack([e.J_eq, -np.eye(ne), np.eye(ne)]) if ne else None
        lo_q = np.concatenate([lo - x, np.zeros(2 * ne)])
        hi_q = np.concatenate([hi - x, np.full(2 * ne, np.inf)])
        p0 = np.zeros(n) if p_start is None else p_start.copy()
        if ne:
            # start at the least-norm correction of the linearised constraint on the
            # variables off their bounds, so that few slacks start positive (the
            # second-order correction starts from the step it corrects: its bounds
            # are already the right working set). Before the first consistent QP (at
            # the start and while the slacks are active, the linearisation inconsistent
            # in the box) start at p = 0 instead: the least-norm point then only moves
            # many variables onto bounds that the QP releases again one by one
            # (B_ii: 512 -> ~310 active-set iterations, A_iii 189 -> ~80)
            xs = x + p0
            free = (xs > lo) & (xs < hi)
            if free.any() and consistent:
                p0[free] += _least_norm(e.J_eq[:, free], -(c + e.J_eq @ p0))
                p0 = np.clip(p0, lo - x, hi - x)
            rho = c + e.J_eq @ p0
            rho[np.abs(rho) < 1e-14 * (1.0 + np.abs(c))] = 0.0
            z0 = np.concatenate([p0, np.maximum(rho, 0.0), np.maximum(-rho, 0.0)])
        else:
            z0 = p0
        Ain = np.hstack([e.J_in, np.zeros((ni, 2 * ne))]) if ni else None
        res = solve_qp(Hq, gq, Aeq, -c if ne else None, Ain, -e.c_in if ni else None, lo_q, hi_q, x0=z0,
                       max_iter=options.qp_max_iter, check=False)
        return res

    while k < options.max_iter:
        if over():
            status = SQPStatus.DEADLINE
            break
        k += 1
        if k > 1 and consistent and kkt_converged(ev):
            # first-order optimality at x with the last QP's multipliers (O(|p|^2) after a
            # full Newton step): the confirming QP (and the Hessian for it) is not needed
            status = SQPStatus.CONVERGED
            k -= 1
            break
        rho = 0.0
        if options.hessian is HessianKind.BFGS:
            H = B
        else:
            H = 2.0 * ev.Jr.T @ ev.Jr
            dmax = 1.0 + np.max(np.abs(np.diag(H)))
            if options.hessian is HessianKind.EXACT and ev.hess2 is not None and consistent and full_prev:
                # exact term only in the local phase: the linearised constraints consistent
                # (in the elastic phase the multipliers are the penalty nu, not estimates,
                # and the indefinite term only adds QP work, B_ii) and the last step full.
                # If no moderate rho C^T C makes it convex (_convexify_aug), this iteration
                # stays Gauss-Newton (eigenvalue clipping would cost Newton's convergence).
                Ha, rho = _convexify_aug(H + ev.hess2(lam_eq, lam_in), ev.J_eq if ne else None,
                                         (x <= lo) | (x >= hi))
                if Ha is not None:
                    H = Ha
                else:
                    rho = 0.0
            elif options.hessian in (HessianKind.STRUCTURED, HessianKind.EXACT) and full_prev:
                # H = 2 Jr^T Jr + A, A ~ 2 sum r_i nabla^2 r_i + sum lam_j nabla^2 c_j
                # (secant model, may be indefinite), convexified by eigenvalue clipping.
                H = _convexify(H, A2, options.eig_floor)
            H[np.diag_indices(n)] += options.mu * dmax
        q = qp_step(ev, H, None, rho=rho)
        qp_its += q.iterations
        p = q.x[:n]
        s = q.x[n:n + ne] + q.x[n + ne:] if ne else np.zeros(0)
        lam_eq = q.lam_eq if ne else lam_eq
        consistent = not ne or float(np.sum(s)) <= options.ctol
        lam_in = q.lam_in if ni else lam_in
        v1, vm = _viol(ev)
        pn = float(np.max(np.abs(p), initial=0.0))
        if pn <= options.tol:
            if vm > options.ctol and (not ne or float(np.sum(s)) <= options.ctol):
                # consistent linearisation, negligible step, residual just above ctol (a
                # quadratically converging step): take the step instead of stopping short
                xt = np.clip(x + p, lo, hi)
                et = evaluate(xt, False)
                if np.isfinite(et.f) and _viol(et)[1] < vm:
                    x, ev = xt, et
                    best = (x.copy(), ev)
                    vm = _viol(ev)[1]
            status = SQPStatus.CONVERGED if vm <= options.ctol else SQPStatus.INFEASIBLE
            break
        if q.status is QPStatus.INFEASIBLE:       # only the hard inequalities can do this
            status = SQPStatus.INFEASIBLE
            break
        # penalty update: nu >= 2 |multipliers| when the QP slacks are inactive
        lmax = max(np.max(np.abs(lam_eq), initial=0.0), np.max(np.abs(lam_in), initial=0.0))
        if lmax >= 0.99 * nu and np.sum(s) > options.ctol and nu < options.nu_max:
            nu *= 10.0                             # slacks active: push harder on feasibility
        else:
            nu = max(nu, 2.0 * lmax)
        # infeasible basin: the linearisation stays inconsistent in the box (slacks
        # active) although nu is past nu_max. Doubling nu further only ill-conditions
        # the QP (B_ii: 10+ more iterations, ~100 ms, ending at the same infeasible
        # stationary point); stop and let the caller restart (MPCProblem.solve).
        if nu > options.nu_max and np.sum(s) > options.ctol:
            stall += 1
            if stall > options.nu_stall:
                status = SQPStatus.INFEASIBLE
                break
        else:
            stall = 0
        phi0 = merit(ev)
        dv_in = float(np.sum(np.maximum(ev.c_in, 0.0))) if ni else 0.0
        D = float(ev.grad @ p) - nu * (v1 - dv_in - float(np.sum(s))) - nu * dv_in
        if -D <= options.ftol * (1.0 + abs(phi0)) and vm <= options.ctol:
            status = SQPStatus.CONVERGED           # predicted merit decrease negligible
            break
        D = min(D, -1e-16)
        a, accepted, ev_new, x_new = 1.0, False, None, None
        # first step, elastic (slacks active): nu is still nu0-ish, a penalty rather than a
        # multiplier estimate, and the merit can accept a step that the linearisation of c
        # badly mispredicts (B_ii_guess: the attitude constraint sin(theta_r - theta) near
        # its turning point; theta overshoots into the theta ~ 0 basin where the terminal
        # y-velocity is unreachable, 22 iterations and 3 restarts); the ratio test
        # _lin_ratio halves such a step as well (B_ii_guess: 6 iterations, no restart)
        ratio_test = ne > 0 and options.lin_ratio > 0 and k == 1 and float(np.sum(s)) > options.ctol
        Cp = ev.J_eq @ p if ratio_test else None
        for bt in range(options.max_backtracks):
            if over():
                break
            xt = np.clip(x + a * p, lo, hi)
            et = evaluate(xt, False)               # derivatives only once accepted (below)
            if np.isfinite(et.f) and merit(et) <= phi0 + 1e-4 * a * D:
                if ratio_test and _lin_ratio(ev.c_eq, ev.c_eq + a * Cp, et.c_eq) < options.lin_ratio:
                    a *= 0.5
                    continue
                accepted, x_new, ev_new = True, xt, None
                break
            if bt == 0 and ne and et.c_eq is not None and np.isfinite(et.f):
                # second-order correction: re-solve with c <- c(x + p) - C p
                qs = qp_step(ev, H, et.c_eq - ev.J_eq @ p, p_start=p, rho=rho)
                qp_its += qs.iterations
                xs = np.clip(x + qs.x[:n], lo, hi)
                es = evaluate(xs, False)
                if np.isfinite(es.f) and merit(es) <= phi0 + 1e-4 * D:
                    accepted, x_new, ev_new = True, xs, None
                    break
            a *= 0.5
        if not accepted:
            status = SQPStatus.DEADLINE if over() else SQPStatus.LINE_SEARCH_FAILED
            break
        # STRUCTURED: the secant term is trusted only after a full step (a local
        # regime); after a backtracked step the next iteration is plain Gauss-Newton.
        full_prev = a == 1.0
        if ev_new is None:
            ev_new = evaluate(x_new, True)
        if abs(merit(ev_new) - phi0) <= 1e-15 * (1.0 + abs(phi0)) and _viol(ev_new)[1] <= options.ctol:
            x, ev = x_new, ev_new
            best = (x.copy(), ev)
            status = SQPStatus.CONVERGED
            break
        if ev_new.r is not None and (options.hessian is HessianKind.STRUCTURED or (
                options.hessian is HessianKind.EXACT and ev_new.hess2 is None)):
            # Secant pair of the non-Gauss-Newton part (Dennis-Gay-Welsch):
            #   y# = 2 (Jr+ - Jr)^T r+ + (C+ - C)^T lam_eq + (G+ - G)^T lam_in ~ A s
            # SR1 update  A += (y# - A s)(y# - A s)^T / ((y# - A s)^T s), skipped when
            # the denominator is tiny (|.| < 1e-8 |s| |y# - A s|).
            sv = x_new - x
            yv = 2.0 * (ev_new.Jr - ev.Jr).T @ ev_new.r
            if ne:
                yv = yv + (ev_new.J_eq - ev.J_eq).T @ lam_eq
            if ni:
                yv = yv + (ev_new.J_in - ev.J_in).T @ lam_in
            rv = yv - A2 @ sv
            den = float(rv @ sv)
            if abs(den) > 1e-8 * float(np.linalg.norm(sv) * np.linalg.norm(rv)) and abs(den) > 1e-300:
                A2 = A2 + np.outer(rv, rv) / den
        if options.hessian is HessianKind.BFGS:
            gl0 = ev.grad + (ev.J_eq.T @ lam_eq if ne else 0) + (ev.J_in.T @ lam_in if ni else 0)
            gl1 = ev_new.grad + (ev_new.J_eq.T @ lam_eq if ne else 0) + (ev_new.J_in.T @ lam_in if ni else 0)
            sv, yv = x_new - x, gl1 - gl0
            Bs = B @ sv
            sBs, sy = float(sv @ Bs), float(sv @ yv)
            if sBs > 1e-300:
                th = 1.0 if sy >= 0.2 * sBs else 0.8 * sBs / (sBs - sy)
                r = th * yv + (1 - th) * Bs
                B = B - np.outer(Bs, Bs) / sBs + np.outer(r, r) / float(sv @ r)
        x, ev = x_new, ev_new
        best = (x.copy(), ev)
    x, ev = best
    v1, vm = _viol(ev)
    if status is SQPStatus.MAX_ITER and vm > options.ctol:
        status = SQPStatus.MAX_ITER
    return SQPResult(np.clip(x, lo, hi), status, float(ev.f), vm, k, lam_eq, lam_in,
                     time.perf_counter() - t0, qp_its)
