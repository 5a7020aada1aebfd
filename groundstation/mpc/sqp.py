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
of C by + rho_aug C^T C (gradient shifted by rho_aug C^T c, so the QP is unchanged; a large
diagonal on variables at a bound), and Gauss-Newton elsewhere or when no moderate
rho_aug suffices. Evaluations are derived lazily: trial points without derivatives, the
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

from groundstation.mpc.qp import QPStatus, solve_elastic_qp, solve_qp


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
    aug_tries : length of the rho sequence rho_0 10^i, i < aug_tries, that makes the exact Hessian
    positive definite by + rho C^T C (``_convexify_aug``); where none does, the iteration is
    Gauss-Newton. rho must exceed |negative curvature| / sigma_min(C)^2, and rho_0 = max diag H /
    max diag C^T C assumes C's rows about equally strong: 3 covers rho up to 100 rho_0. The 6DOF
    MPC's hold mode sets 5 (groundstation.mpc.controller.HOLD_AUG_TRIES).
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
    aug_tries: int = 3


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
    """(l1 norm, max norm) of the constraint violation (computed once per Evaluation: the
    merit, the tests and the result ask for it several times an iteration)."""
    cached = ev.__dict__.get("_viol")
    if cached is not None:
        return cached
    ev.__dict__["_viol"] = out = _violation(ev)
    return out


def _violation(ev: Evaluation) -> tuple[float, float]:
    v1, vm = 0.0, 0.0
    if ev.c_eq is not None and ev.c_eq.size:
        a = np.abs(ev.c_eq)
        v1, vm = float(a.sum()), float(a.max())
    if ev.c_in is not None and ev.c_in.size:
        a = np.maximum(ev.c_in, 0.0)
        v1, vm = v1 + float(a.sum()), max(vm, float(a.max()))
    return v1, vm



_EPS_SLACK = 1e-12        # Hessian diagonal of the elastic slacks (strictly convex QP)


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
                   fixed: np.ndarray | None = None, tries: int = 3) -> tuple[np.ndarray | None, float]:
    """(H, rho): Hs if positive definite; else Hs + rho C^T C for the smallest rho of a
    short geometric sequence (``tries`` factors of 10 from dmax / max diag C^T C) that
    makes it so, or (None, 0) if none does. Adding rho C^T C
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
    for _ in range(tries):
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
    return _Solver(evaluate, x0, lo, hi, options).run()


class _Solver:
    """State of one ``sqp`` run; one method per step of an iteration: Hessian
    (``hessian``), QP step (``qp_step``), penalty update and infeasible-basin stop
    (``update_penalty``), line search on the merit (``line_search``), quasi-Newton
    update (``update_hessian_model``)."""

    def __init__(self, evaluate, x0, lo, hi, options: SQPOptions):
        self.t0 = time.perf_counter()
        self.evaluate, self.o = evaluate, options
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        self.x = np.clip(np.asarray(x0, float).copy(), self.lo, self.hi)
        if not np.all(np.isfinite(self.x)):
            raise ValueError("initial guess contains NaN")
        self.n = n = self.x.size
        self.ev = ev = evaluate(self.x, True)
        self.ne = ne = 0 if ev.c_eq is None else ev.c_eq.size
        self.ni = ni = 0 if ev.c_in is None else ev.c_in.size
        self.nu = options.nu0                 # l1 penalty weight of the merit and the elastic QP
        self.B = np.eye(n)                    # damped BFGS matrix (BFGS)
        self.A2 = np.zeros((n, n))            # structured second-order term (STRUCTURED)
        self.full_prev = False                # last step was a full step (use A2 only then)
        self.consistent = ne == 0             # last QP needed no slacks (EXACT: second-order term on)
        self.lam_eq, self.lam_in = np.zeros(ne), np.zeros(ni)
        self.qp_its = 0
        self.k = 0
        self.stall = 0                        # iterations in the infeasible basin (update_penalty)

    # ------------------------------------------------------------ small helpers
    def over(self) -> bool:
        return self.o.deadline is not None and time.perf_counter() > self.o.deadline

    def merit(self, e: Evaluation) -> float:
        return e.f + self.nu * _viol(e)[0]

    def kkt_converged(self, e: Evaluation) -> bool:
        """Stationarity of the Lagrangian projected on the box (a variable at a bound may
        keep the gradient component pushing into it), feasibility, complementarity."""
        o, x = self.o, self.x
        if _viol(e)[1] > o.ctol:
            return False
        gl = e.grad.copy()
        if self.ne:
            gl += e.J_eq.T @ self.lam_eq
        if self.ni:
            gl += e.J_in.T @ self.lam_in
            if np.max(np.abs(self.lam_in * e.c_in), initial=0.0) > o.tol or np.min(self.lam_in, initial=0.0) < 0:
                return False
        gl = np.where(x <= self.lo, np.minimum(gl, 0.0), np.where(x >= self.hi, np.maximum(gl, 0.0), gl))
        return float(np.max(np.abs(gl), initial=0.0)) <= o.tol * (1.0 + float(np.max(np.abs(e.grad))))

    # ------------------------------------------------------------ the iteration
    def run(self) -> SQPResult:
        o, n, ne = self.o, self.n, self.ne
        status = SQPStatus.MAX_ITER
        while self.k < o.max_iter:
            if self.over():
                status = SQPStatus.DEADLINE
                break
            self.k += 1
            if self.k > 1 and self.consistent and self.kkt_converged(self.ev):
                # first-order optimality at x with the last QP's multipliers (O(|p|^2) after a
                # full Newton step): the confirming QP (and the Hessian for it) is not needed
                status = SQPStatus.CONVERGED
                self.k -= 1
                break
            H, rho_aug = self.hessian()
            q = self.qp_step(self.ev, H, None, rho_aug=rho_aug)
            self.qp_its += q.iterations
            p = q.x[:n]
            s = q.x[n:n + ne] + q.x[n + ne:] if ne else np.zeros(0)   # |elastic slacks|
            self.lam_eq = q.lam_eq if ne else self.lam_eq
            self.consistent = not ne or float(np.sum(s)) <= o.ctol
            self.lam_in = q.lam_in if self.ni else self.lam_in
            if float(np.max(np.abs(p), initial=0.0)) <= o.tol:
                status = self.finish_negligible_step(p)
                break
            if q.status is QPStatus.INFEASIBLE:       # only the hard inequalities can do this
                status = SQPStatus.INFEASIBLE
                break
            if self.update_penalty(s):
                status = SQPStatus.INFEASIBLE
                break
            phi0, D = self.merit(self.ev), self.merit_derivative(p, s)
            if -D <= o.ftol * (1.0 + abs(phi0)) and _viol(self.ev)[1] <= o.ctol:
                status = SQPStatus.CONVERGED           # predicted merit decrease negligible
                break
            step = self.line_search(p, s, H, rho_aug, phi0, min(D, -1e-16))
            if step is None:
                status = SQPStatus.DEADLINE if self.over() else SQPStatus.LINE_SEARCH_FAILED
                break
            a, x_new, ev_new = step
            # STRUCTURED: the secant term is trusted only after a full step (a local
            # regime); after a backtracked step the next iteration is plain Gauss-Newton.
            self.full_prev = a == 1.0
            if ev_new is None:
                ev_new = self.evaluate(x_new, True)    # derivatives only at the accepted point
            if abs(self.merit(ev_new) - phi0) <= 1e-15 * (1.0 + abs(phi0)) and _viol(ev_new)[1] <= o.ctol:
                self.x, self.ev = x_new, ev_new
                status = SQPStatus.CONVERGED
                break
            self.update_hessian_model(x_new, ev_new)
            self.x, self.ev = x_new, ev_new
        # the iterate is the best seen: every accepted step lowered the merit
        return SQPResult(np.clip(self.x, self.lo, self.hi), status, float(self.ev.f), _viol(self.ev)[1], self.k,
                         self.lam_eq, self.lam_in, time.perf_counter() - self.t0, self.qp_its)

    def finish_negligible_step(self, p: np.ndarray) -> SQPStatus:
        """|p| <= tol: CONVERGED if feasible, else INFEASIBLE (stationary point of the
        infeasibility). A consistent linearisation with the residual just above ctol (a
        quadratically converging step) takes the step instead of stopping short."""
        o = self.o
        vm = _viol(self.ev)[1]
        if vm > o.ctol and self.consistent:
            xt = np.clip(self.x + p, self.lo, self.hi)
            et = self.evaluate(xt, False)
            if np.isfinite(et.f) and _viol(et)[1] < vm:
                self.x, self.ev = xt, et
                vm = _viol(et)[1]
        return SQPStatus.CONVERGED if vm <= o.ctol else SQPStatus.INFEASIBLE

    # ------------------------------------------------------------ Hessian
    def hessian(self) -> tuple[np.ndarray, float]:
        """(H, rho_aug): the QP Hessian of this iteration and the weight rho_aug of the
        augmented term rho_aug C^T C it contains (0 unless _convexify_aug added one)."""
        o, ev = self.o, self.ev
        if o.hessian is HessianKind.BFGS:
            return self.B, 0.0
        rho_aug = 0.0
        H = 2.0 * ev.Jr.T @ ev.Jr
        dmax = 1.0 + np.max(np.abs(np.diag(H)))
        if o.hessian is HessianKind.EXACT and ev.hess2 is not None and self.consistent and self.full_prev:
            # exact term only in the local phase: the linearised constraints consistent
            # (in the elastic phase the multipliers are the penalty nu, not estimates,
            # and the indefinite term only adds QP work, B_ii) and the last step full.
            # If no moderate rho C^T C makes it convex (_convexify_aug), this iteration
            # stays Gauss-Newton (eigenvalue clipping would cost Newton's convergence).
            Ha, rho_aug = _convexify_aug(H + ev.hess2(self.lam_eq, self.lam_in), ev.J_eq if self.ne else None,
                                         (self.x <= self.lo) | (self.x >= self.hi), o.aug_tries)
            if Ha is not None:
                H = Ha
            else:
                rho_aug = 0.0
        elif o.hessian in (HessianKind.STRUCTURED, HessianKind.EXACT) and self.full_prev:
            # H = 2 Jr^T Jr + A, A ~ 2 sum r_i nabla^2 r_i + sum lam_j nabla^2 c_j
            # (secant model, may be indefinite), convexified by eigenvalue clipping.
            H = _convexify(H, self.A2, o.eig_floor)
        H[np.diag_indices(self.n)] += o.mu * dmax
        return H, rho_aug

    def update_hessian_model(self, x_new: np.ndarray, ev_new: Evaluation) -> None:
        """Quasi-Newton update after an accepted step x -> x_new: SR1 on the secant
        term A2 (STRUCTURED, and EXACT without hess2), damped BFGS on B (BFGS)."""
        o, x, ev, ne, ni = self.o, self.x, self.ev, self.ne, self.ni
        if ev_new.r is not None and (o.hessian is HessianKind.STRUCTURED or (
                o.hessian is HessianKind.EXACT and ev_new.hess2 is None)):
            # Secant pair of the non-Gauss-Newton part (Dennis-Gay-Welsch):
            #   y# = 2 (Jr+ - Jr)^T r+ + (C+ - C)^T lam_eq + (G+ - G)^T lam_in ~ A s
            # SR1 update  A += (y# - A s)(y# - A s)^T / ((y# - A s)^T s), skipped when
            # the denominator is tiny (|.| < 1e-8 |s| |y# - A s|).
            sv = x_new - x
            yv = 2.0 * (ev_new.Jr - ev.Jr).T @ ev_new.r
            if ne:
                yv = yv + (ev_new.J_eq - ev.J_eq).T @ self.lam_eq
            if ni:
                yv = yv + (ev_new.J_in - ev.J_in).T @ self.lam_in
            rv = yv - self.A2 @ sv
            den = float(rv @ sv)
            if abs(den) > 1e-8 * float(np.linalg.norm(sv) * np.linalg.norm(rv)) and abs(den) > 1e-300:
                self.A2 = self.A2 + np.outer(rv, rv) / den
        if o.hessian is HessianKind.BFGS:
            lam_eq, lam_in = self.lam_eq, self.lam_in
            gl0 = ev.grad + (ev.J_eq.T @ lam_eq if ne else 0) + (ev.J_in.T @ lam_in if ni else 0)
            gl1 = ev_new.grad + (ev_new.J_eq.T @ lam_eq if ne else 0) + (ev_new.J_in.T @ lam_in if ni else 0)
            sv, yv = x_new - x, gl1 - gl0
            B = self.B
            Bs = B @ sv
            sBs, sy = float(sv @ Bs), float(sv @ yv)
            if sBs > 1e-300:
                th = 1.0 if sy >= 0.2 * sBs else 0.8 * sBs / (sBs - sy)
                r = th * yv + (1 - th) * Bs
                self.B = B - np.outer(Bs, Bs) / sBs + np.outer(r, r) / float(sv @ r)

    # ------------------------------------------------------------ QP step
    def qp_step(self, e: Evaluation, H: np.ndarray, ceq_rhs: np.ndarray | None, p_start: np.ndarray | None = None,
                rho_aug: float = 0.0):
        """Solve the elastic QP of the module docstring at x (``ceq_rhs`` replaces c, the
        second-order correction; ``p_start`` its start)."""
        # H may contain rho_aug C^T C (_convexify_aug); the matching gradient shift
        # rho_aug C^T c makes the added term rho_aug/2 |C p + c|^2 = rho_aug/2 |s+ - s-|^2,
        # zero without slacks. Variables [p (n), s+ (ne), s- (ne)].
        n, ne, ni, x = self.n, self.ne, self.ni, self.x
        c = e.c_eq if ceq_rhs is None else ceq_rhs
        if ne and not ni:
            # the MPC's QP (equality rows only): assembled and solved in one compiled call
            g = e.grad + rho_aug * (e.J_eq.T @ c) if rho_aug else e.grad
            z0 = self.elastic_start(e, c, np.zeros(n) if p_start is None else p_start.copy())
            q = solve_elastic_qp(H, g, e.J_eq, c, self.nu, _EPS_SLACK, self.lo - x, self.hi - x, z0,
                                 self.o.qp_max_iter)
            if q is not None:
                return q
        m = n + 2 * ne
        Hq = np.zeros((m, m))
        Hq[:n, :n] = H
        Hq[n:, n:] = _EPS_SLACK * np.eye(2 * ne)
        gq = np.concatenate([e.grad + rho_aug * (e.J_eq.T @ c) if rho_aug else e.grad, np.full(2 * ne, self.nu)])
        Aeq = np.hstack([e.J_eq, -np.eye(ne), np.eye(ne)]) if ne else None
        lo_q = np.concatenate([self.lo - x, np.zeros(2 * ne)])
        hi_q = np.concatenate([self.hi - x, np.full(2 * ne, np.inf)])
        p0 = np.zeros(n) if p_start is None else p_start.copy()
        z0 = self.elastic_start(e, c, p0) if ne else p0
        Ain = np.hstack([e.J_in, np.zeros((ni, 2 * ne))]) if ni else None
        return solve_qp(Hq, gq, Aeq, -c if ne else None, Ain, -e.c_in if ni else None, lo_q, hi_q, x0=z0,
                        max_iter=self.o.qp_max_iter, check=False)

    def elastic_start(self, e: Evaluation, c: np.ndarray, p0: np.ndarray) -> np.ndarray:
        """Start [p0, s+, s-] of the elastic QP (feasible: the slacks take the residual)."""
        # start at the least-norm correction of the linearised constraint on the
        # variables off their bounds, so that few slacks start positive (the
        # second-order correction starts from the step it corrects: its bounds
        # are already the right working set). Before the first consistent QP (at
        # the start and while the slacks are active, the linearisation inconsistent
        # in the box) start at p = 0 instead: the least-norm point then only moves
        # many variables onto bounds that the QP releases again one by one
        # (B_ii: 512 -> ~310 active-set iterations, A_iii 189 -> ~80)
        x = self.x
        xs = x + p0
        free = (xs > self.lo) & (xs < self.hi)
        if free.any() and self.consistent:
            p0[free] += _least_norm(e.J_eq[:, free], -(c + e.J_eq @ p0))
            p0 = np.clip(p0, self.lo - x, self.hi - x)
        res = c + e.J_eq @ p0                          # linearised residual at p0
        res[np.abs(res) < 1e-14 * (1.0 + np.abs(c))] = 0.0
        return np.concatenate([p0, np.maximum(res, 0.0), np.maximum(-res, 0.0)])

    # ------------------------------------------------------------ penalty, merit, line search
    def update_penalty(self, s: np.ndarray) -> bool:
        """nu >= 2 |multipliers| when the QP slacks s are inactive, x10 while they are active.
        Returns True to stop (INFEASIBLE) in an infeasible basin: the linearisation stays
        inconsistent in the box (slacks active) although nu is past nu_max; doubling nu
        further only ill-conditions the QP (B_ii: 10+ more iterations, ~100 ms, ending at
        the same infeasible stationary point), so the caller restarts (MPCProblem.solve)."""
        o = self.o
        lmax = max(np.max(np.abs(self.lam_eq), initial=0.0), np.max(np.abs(self.lam_in), initial=0.0))
        if lmax >= 0.99 * self.nu and np.sum(s) > o.ctol and self.nu < o.nu_max:
            self.nu *= 10.0                        # slacks active: push harder on feasibility
        else:
            self.nu = max(self.nu, 2.0 * lmax)
        if self.nu > o.nu_max and np.sum(s) > o.ctol:
            self.stall += 1
            return self.stall > o.nu_stall
        self.stall = 0
        return False

    def merit_derivative(self, p: np.ndarray, s: np.ndarray) -> float:
        """Model derivative D = grad f^T p - nu (|c|_1 - |s|_1) - nu |d+|_1 of the merit along p."""
        ev, nu = self.ev, self.nu
        v1 = _viol(ev)[0]
        dv_in = float(np.sum(np.maximum(ev.c_in, 0.0))) if self.ni else 0.0
        return float(ev.grad @ p) - nu * (v1 - dv_in - float(np.sum(s))) - nu * dv_in

    def line_search(self, p, s, H, rho_aug, phi0, D) -> tuple[float, np.ndarray, Evaluation | None] | None:
        """Armijo backtracking on the merit with one second-order correction after a
        rejected full step; (step length, accepted point, its Evaluation with derivatives
        if it has them, else None) or None. In the local phase (linearisation consistent,
        last step full) the full step is nearly always accepted, so its trial point is
        evaluated with derivatives at once (f and c are the same either way)."""
        o, ev, x, ne = self.o, self.ev, self.x, self.ne
        a = 1.0
        # first step, elastic (slacks active): nu is still nu0-ish, a penalty rather than a
        # multiplier estimate, and the merit can accept a step that the linearisation of c
        # badly mispredicts (B_ii_guess: the attitude constraint sin(theta_r - theta) near
        # its turning point; theta overshoots into the theta ~ 0 basin where the terminal
        # y-velocity is unreachable, 22 iterations and 3 restarts); the ratio test
        # _lin_ratio halves such a step as well (B_ii_guess: 6 iterations, no restart)
        ratio_test = ne > 0 and o.lin_ratio > 0 and self.k == 1 and float(np.sum(s)) > o.ctol
        Cp = ev.J_eq @ p if ratio_test else None
        local = self.consistent and self.full_prev
        for bt in range(o.max_backtracks):
            if self.over():
                break
            xt = np.clip(x + a * p, self.lo, self.hi)
            der = local and bt == 0
            et = self.evaluate(xt, der)                # else derivatives only once accepted
            if np.isfinite(et.f) and self.merit(et) <= phi0 + 1e-4 * a * D:
                if ratio_test and _lin_ratio(ev.c_eq, ev.c_eq + a * Cp, et.c_eq) < o.lin_ratio:
                    a *= 0.5
                    continue
                return a, xt, et if der else None
            if bt == 0 and ne and et.c_eq is not None and np.isfinite(et.f):
                # second-order correction: re-solve with c <- c(x + p) - C p
                qs = self.qp_step(ev, H, et.c_eq - ev.J_eq @ p, p_start=p, rho_aug=rho_aug)
                self.qp_its += qs.iterations
                xs = np.clip(x + qs.x[:self.n], self.lo, self.hi)
                es = self.evaluate(xs, False)
                if np.isfinite(es.f) and self.merit(es) <= phi0 + 1e-4 * D:
                    return a, xs, None
            a *= 0.5
        return None
