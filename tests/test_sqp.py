"""The project's SQP on problems with known solutions (thesis Table 5.1 / eq. 5.4)."""

import dataclasses

import numpy as np
import pytest

from groundstation.mpc.sqp import Evaluation, HessianKind, SQPOptions, SQPStatus, sqp
from testbed.bench import instances, rosenbrock

# Rosenbrock s.t. x1^2 + x2^2 <= 1.5: KKT point on the circle, computed to 1e-12 by
# solving grad f + 2 lam x = 0, |x|^2 = 1.5 with scipy fsolve (xtol 1e-14), lam = 0.03865.
X_STAR = np.array([0.907233960511089, 0.82275545631455])


@pytest.mark.parametrize("hessian", [HessianKind.BFGS, HessianKind.GAUSS_NEWTON], ids=lambda h: h.value)
def test_rosenbrock_disc(hessian):
    r = rosenbrock(hessian)
    assert r["status"] == "converged"
    np.testing.assert_allclose(r["x"], X_STAR, atol=1e-6)
    assert r["max_violation"] <= 1e-9


def test_rosenbrock_reference_point_is_kkt():
    x = X_STAR
    g = np.array([-2 * (1 - x[0]) - 400 * x[0] * (x[1] - x[0] ** 2), 200 * (x[1] - x[0] ** 2)])
    lam = -g / (2 * x)
    assert lam[0] == pytest.approx(lam[1], rel=1e-9) and lam[0] > 0
    assert x @ x == pytest.approx(1.5, abs=1e-11)


def _quad_eval(H, g, A, b):
    def ev(x, der):
        f = 0.5 * x @ H @ x + g @ x
        return Evaluation(f, H @ x + g if der else None, A @ x - b, A if der else None,
                          Jr=np.linalg.cholesky(H).T / np.sqrt(2) if der else None)
    return ev


def test_equality_constrained_qp_one_step():
    """min 1/2 |x|^2 + g^T x s.t. A x = b: the analytic KKT solution."""
    H, g = np.eye(3), np.array([1.0, -2.0, 0.5])
    A, b = np.array([[1.0, 1.0, 1.0]]), np.array([1.0])
    r = sqp(_quad_eval(H, g, A, b), np.zeros(3), np.full(3, -10.0), np.full(3, 10.0),
            SQPOptions(hessian=HessianKind.BFGS))
    lam = (A @ -g - b) / 3.0
    np.testing.assert_allclose(r.x, -g - A[0] * lam, atol=1e-8)
    assert r.status is SQPStatus.CONVERGED


def test_inactive_bound_is_ignored():
    """min (x - 0.3)^2 + (y + 2)^2 with x in [-1, 1] (inactive), y in [-1, 1] (active at -1)."""
    def ev(x, der):
        r = np.array([x[0] - 0.3, x[1] + 2.0])
        return Evaluation(float(r @ r), 2 * r if der else None, Jr=np.eye(2) if der else None)
    res = sqp(ev, np.array([0.9, 0.9]), -np.ones(2), np.ones(2))
    np.testing.assert_allclose(res.x, [0.3, -1.0], atol=1e-10)
    assert res.status is SQPStatus.CONVERGED


def test_deadline_returns_in_bounds_best_guess():
    inst = next(i for i in instances() if i.name == "A_ii")
    pr = inst.problem
    res = pr.solve(inst.x0, inst.x_ref, deadline=0.0)  # already past at the first check: deterministic
    assert res.status is SQPStatus.DEADLINE and res.iterations == 0
    assert np.all(np.isfinite(res.U)) and np.all(np.isfinite(res.X))
    assert np.all(res.U >= pr.lo) and np.all(res.U <= pr.hi)
    assert res.U[:, 2].min() >= 0.0                     # thruster 9 (pair 3, negative side) never fires
    assert res.bound_excess <= 1e-12                    # ... in the solver's raw output, not only after the clip


# Best-known optima, docs/mpc-benchmark.md "Best-known optima" (CasADi + IPOPT).
@pytest.mark.parametrize("name,best", [("B_i", 69.3769), ("B_ii_guess", 411.452), ("A_i", 30.6496),
                                       ("A_ii", 45.0893), ("A_iii", 10.4634)])
def test_exact_hessian_reaches_the_benchmark_optimum(name, best):
    inst = next(i for i in instances() if i.name == name)
    r = inst.problem.solve(inst.x0, inst.x_ref, warm_start=inst.U0, options=SQPOptions(hessian=HessianKind.EXACT))
    assert r.status is SQPStatus.CONVERGED
    assert abs(r.cost - best) / best <= 1e-5              # the reference is given to 6 digits
    assert r.violation <= 1e-9


def test_exact_hessian_is_newton_on_b_i():
    """B_i with the exact 3DOF Lagrangian Hessian: Newton-SQP, quadratic convergence
    (CasADi sqpmethod with the exact Hessian needs 4 iterations, mpc-benchmark.md sect. 5),
    against 7 linearly converging Gauss-Newton iterations."""
    inst = next(i for i in instances() if i.name == "B_i")
    r = inst.problem.solve(inst.x0, inst.x_ref, options=SQPOptions(hessian=HessianKind.EXACT))
    g = inst.problem.solve(inst.x0, inst.x_ref, options=SQPOptions(hessian=HessianKind.GAUSS_NEWTON))
    assert r.iterations <= 5 < g.iterations
    assert abs(r.cost - g.cost) <= 1e-9 * g.cost


def test_least_norm_start_matches_lstsq():
    """The QP start's least-norm correction equals numpy lstsq (the minimum-norm
    solution), also for a rank-deficient matrix where the normal equations fail."""
    from groundstation.mpc.sqp import _least_norm

    rng = np.random.default_rng(5)
    A = rng.normal(size=(6, 20))
    b = rng.normal(size=6)
    np.testing.assert_allclose(_least_norm(A, b), np.linalg.lstsq(A, b, rcond=None)[0], atol=1e-12)
    A[3] = A[1]                                         # rank 5
    b[3] = b[1]
    np.testing.assert_allclose(_least_norm(A, b), np.linalg.lstsq(A, b, rcond=None)[0], atol=1e-10)


def test_exact_hessian_converges_faster_than_gauss_newton_on_a_iii():
    """A_iii: Gauss-Newton ignores the constraint curvature (multipliers ~13 at the
    optimum) and converges linearly (31 iterations); the exact Lagrangian Hessian
    (6DOF adjoint sweep) reaches the same optimum in far fewer."""
    inst = next(i for i in instances() if i.name == "A_iii")
    r = inst.problem.solve(inst.x0, inst.x_ref, options=SQPOptions(hessian=HessianKind.EXACT))
    g = inst.problem.solve(inst.x0, inst.x_ref, options=SQPOptions(hessian=HessianKind.GAUSS_NEWTON))
    assert r.status is SQPStatus.CONVERGED and g.status is SQPStatus.CONVERGED
    assert abs(r.cost - g.cost) <= 1e-8 * g.cost
    assert 2 * r.iterations <= g.iterations


def test_newton_on_a_qp_stops_after_one_step():
    """min 1/2 |x|^2 + g^T x s.t. A x = b with the exact (Gauss-Newton = true) Hessian:
    the first QP step is the analytic KKT solution, and the first-order check at the new
    point (with the QP's multipliers) stops there without a confirming second QP."""
    H, g = np.eye(3), np.array([1.0, -2.0, 0.5])
    A, b = np.array([[1.0, 1.0, 1.0]]), np.array([1.0])
    r = sqp(_quad_eval(H, g, A, b), np.zeros(3), np.full(3, -10.0), np.full(3, 10.0),
            SQPOptions(hessian=HessianKind.GAUSS_NEWTON))
    lam = (A @ -g - b) / 3.0
    np.testing.assert_allclose(r.x, -g - A[0] * lam, atol=1e-12)
    assert r.status is SQPStatus.CONVERGED and r.iterations == 1


def test_lin_ratio_is_the_worst_significant_constraint_ratio():
    """_lin_ratio: actual / predicted drop of |c_i|, minimum over the constraints that carry
    at least a tenth of the predicted l1 drop (hand-computed example)."""
    from groundstation.mpc.sqp import _lin_ratio

    c = np.array([1.0, -2.0, 0.01])
    lin = np.array([0.0, 0.0, 0.0])          # predicted drops 1, 2, 0.01 (the last one is < 0.3)
    act = np.array([0.5, -0.2, 5.0])         # actual drops 0.5, 1.8 (and -4.99: ignored)
    assert _lin_ratio(c, lin, act) == pytest.approx(0.5)
    assert _lin_ratio(c, c, act) == 1.0      # no predicted drop: nothing to test


def test_b_ii_guess_first_step_ratio_test_avoids_the_infeasible_basin():
    """B_ii from U0 = umax [0.5, 0.5, 0] (mpc-benchmark.md): the first Newton step on the
    sin attitude constraint near its turning point overshoots into the theta ~ 0 basin where
    the terminal y-velocity is unreachable (IPOPT from U = 0 stops there: residual 9.3e-3).
    With the first-step ratio test the SQP reaches the best-known optimum 411.452 without a
    restart (measured 6 iterations); without it, 22 iterations over three restarts."""
    inst = next(i for i in instances() if i.name == "B_ii_guess")
    pr = dataclasses.replace(inst.problem, restarts=0)
    r = pr.solve(inst.x0, inst.x_ref, warm_start=inst.U0)
    assert r.status is SQPStatus.CONVERGED and r.violation <= 1e-9
    assert abs(r.cost - 411.452) / 411.452 <= 1e-5
    assert r.iterations <= 8
    off = pr.solve(inst.x0, inst.x_ref, warm_start=inst.U0, options=SQPOptions(lin_ratio=0.0))
    assert off.violation > 1e-3                 # the basin, without restarts


def test_convexify_aug_reaches_a_weak_constraint_direction():
    """H = diag(4, 4, -160) is indefinite, but positive definite on the null space of C = [[58, 0, 0],
    [0, 0, 1]] (only x2 is free there: curvature 4). H + rho C^T C has the eigenvalue -160 + rho in x3,
    so it is positive definite iff rho > 160; the sequence starts at rho_0 = max |diag H| / max diag C^T C
    = 160 / 58^2 = 0.0476, so 160 is 3364 rho_0: beyond three factors of 10 (C's rows of very unequal
    strength, as the hold mode's terminal rows with a failed thruster: singular values 58 ... 1.0, 0.19).
    With 5 tries (the hold mode's) the result is H + rho C^T C with the first rho of the sequence above
    160, 1e4 rho_0 = 476; the default 3 tries end at 100 rho_0 = 4.76 and return None."""
    from groundstation.mpc.sqp import _convexify_aug

    H = np.diag([4.0, 4.0, -160.0])
    C = np.array([[58.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert _convexify_aug(H, C)[0] is None
    Ha, rho = _convexify_aug(H, C, tries=5)
    assert Ha is not None
    assert rho == pytest.approx(160.0 / 58.0 ** 2 * 1e4)
    np.testing.assert_allclose(Ha, H + rho * C.T @ C)
    np.linalg.cholesky(Ha)
    # with curvature -160 on the null space too, no rho suffices
    assert _convexify_aug(np.diag([4.0, -160.0, -160.0]), C, tries=5)[0] is None
