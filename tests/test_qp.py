"""Active-set QP vs a reference (scipy) on random convex QPs, degenerate and infeasible cases."""

import numpy as np
import pytest
from scipy.optimize import minimize

from groundstation.mpc.qp import QPStatus, solve_qp


def _kkt_ok(H, g, Aeq, beq, Ain, bin_, lo, hi, r, tol=1e-7):
    """First-order optimality of r (the QP is convex, so KKT = global optimum)."""
    x = r.x
    grad = H @ x + g + Aeq.T @ r.lam_eq + Ain.T @ r.lam_in - np.where(r.side < 0, r.nu, 0) + np.where(
        r.side > 0, r.nu, 0)
    return (np.max(np.abs(grad), initial=0) < tol and r.violation < tol and np.all(r.lam_in >= -tol)
            and np.all(r.nu >= -tol))


@pytest.mark.parametrize("seed", range(25), ids=lambda s: f"seed{s}")
def test_random_convex_qp_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 14))
    ne, ni = int(rng.integers(0, n // 2 + 1)), int(rng.integers(0, 5))
    M = rng.normal(size=(n, n))
    H, g = M @ M.T + 0.1 * np.eye(n), rng.normal(size=n)
    Aeq, beq = rng.normal(size=(ne, n)), 0.3 * rng.normal(size=ne)
    Ain, bin_ = rng.normal(size=(ni, n)), 0.3 * rng.normal(size=ni) + 0.5
    lo, hi = -np.ones(n), np.ones(n)
    r = solve_qp(H, g, Aeq, beq, Ain, bin_, lo, hi)
    cons = ([{"type": "eq", "fun": lambda x: Aeq @ x - beq}] if ne else []) + (
        [{"type": "ineq", "fun": lambda x: bin_ - Ain @ x}] if ni else [])
    ref = minimize(lambda x: 0.5 * x @ H @ x + g @ x, np.zeros(n), jac=lambda x: H @ x + g,
                   bounds=list(zip(lo, hi, strict=True)), constraints=cons, method="SLSQP",
                   options={"ftol": 1e-14, "maxiter": 500})
    if r.status is QPStatus.INFEASIBLE:
        assert not ref.success or np.max(np.abs(Aeq @ ref.x - beq), initial=0) > 1e-6
        return
    assert r.status is QPStatus.OPTIMAL
    assert _kkt_ok(H, g, Aeq, beq, Ain, bin_, lo, hi, r)
    if ref.success:
        assert r.obj <= 0.5 * ref.x @ H @ ref.x + g @ ref.x + 1e-8


def test_degenerate_duplicate_constraints():
    """Duplicated equality rows and a redundant inequality through the optimum."""
    H, g = np.eye(3), np.array([-1.0, -1.0, -1.0])
    Aeq = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    beq = np.array([1.0, 1.0])
    Ain = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 2.0]])
    bin_ = np.array([0.5, 1.0])
    r = solve_qp(H, g, Aeq, beq, Ain, bin_, -np.ones(3), np.ones(3))
    assert r.status is QPStatus.OPTIMAL
    np.testing.assert_allclose(r.x, [0.5, 0.5, 0.5], atol=1e-9)     # analytic solution


def test_infeasible_has_clear_status():
    H, g = np.eye(2), np.zeros(2)
    r = solve_qp(H, g, A_eq=np.array([[1.0, 1.0]]), b_eq=np.array([5.0]), lo=-np.ones(2), hi=np.ones(2))
    assert r.status is QPStatus.INFEASIBLE
    assert r.violation == pytest.approx(3.0, abs=1e-6)             # best: x = [1, 1]
    assert np.all(np.isfinite(r.x))


def test_equality_constrained_qp_analytic():
    """min 1/2 |x|^2 s.t. a^T x = b  ->  x = a b / |a|^2."""
    a = np.array([1.0, 2.0, 3.0])
    r = solve_qp(np.eye(3), np.zeros(3), a[None], np.array([2.0]))
    np.testing.assert_allclose(r.x, a * 2.0 / 14.0, atol=1e-12)
    assert r.lam_eq[0] == pytest.approx(-2.0 / 14.0)


@pytest.mark.parametrize("bad,match", [
    (dict(H=np.eye(3)), "H has shape"),
    (dict(g=np.array([np.nan, 0.0])), "NaN"),
    (dict(lo=np.ones(2), hi=np.zeros(2)), "lower bound above"),
], ids=["shape", "nan", "bounds"])
def test_bad_input_raises(bad, match):
    args = dict(H=np.eye(2), g=np.zeros(2), lo=None, hi=None)
    args.update(bad)
    with pytest.raises(ValueError, match=match):
        solve_qp(args["H"], args["g"], lo=args["lo"], hi=args["hi"])


def test_rank_deficient_working_set_gives_the_minimum_norm_kkt_solution():
    """Equality rows linearly dependent (row 6 = 2 row 1 - row 4 / 2): the KKT matrix
    of the first iteration is singular, so the compiled loop takes the minimum-norm solution.
    Reference: numpy lstsq (SVD, minimum norm) of the same KKT system."""
    from groundstation.mpc.qp import _active_set

    rng = np.random.default_rng(7)
    n = 20
    M = rng.normal(size=(n, n))
    H, g = M @ M.T + n * np.eye(n), rng.normal(size=n)
    A = rng.normal(size=(6, n))
    A[5] = 2.0 * A[0] - 0.5 * A[3]                       # rank 5
    wide = np.full(n, 1e3)                                # no bound becomes active
    x, side, W, lam, it, ok = _active_set(H, g, A, np.zeros(6), np.zeros((0, n)), np.zeros(0), -wide, wide,
                                          np.zeros(n), np.zeros(n, np.int8), [], 10, 1e-10)
    K = np.block([[H, A.T], [A, np.zeros((6, 6))]])
    ref = np.linalg.lstsq(K, np.concatenate([-g, np.zeros(6)]), rcond=None)[0]
    assert ok and it == 2                                 # one step to the optimum, one to confirm it
    np.testing.assert_allclose(x, ref[:n], atol=1e-12)
    np.testing.assert_allclose(lam, ref[n:], atol=1e-10)  # lam splits over the dependent rows as lstsq


def test_compiled_loop_rejects_wrong_buffer_sizes():
    from groundstation.mpc import _qpcore

    n = 3
    args = [np.eye(n).ravel(), np.zeros(n), np.zeros(0), np.zeros(0), np.zeros(0), -np.ones(n), np.ones(n),
            np.zeros(n), np.zeros(n, np.int8), np.zeros(0, np.int64), np.zeros(0)]
    _qpcore.active_set(*args, n, 0, 0, 0, 10, 1e-10)     # consistent sizes: runs
    args[1] = np.zeros(n + 1)
    with pytest.raises(ValueError, match="g has 32 bytes, expected 24"):
        _qpcore.active_set(*args, n, 0, 0, 0, 10, 1e-10)


def test_elastic_qp_is_solve_qp_on_the_assembled_problem():
    """The SQP's fused elastic QP equals solve_qp on the explicitly assembled arrays (same
    start, same loop): same solution, multipliers and iteration count; an infeasible start
    is refused (None) rather than solved differently."""
    from groundstation.mpc.qp import solve_elastic_qp

    rng = np.random.default_rng(3)
    n, ne, nu, eps = 12, 4, 50.0, 1e-12
    M = rng.normal(size=(n, n))
    H, g = M @ M.T + np.eye(n), rng.normal(size=n)
    J, c = rng.normal(size=(ne, n)), rng.normal(size=ne)
    lo, hi = -0.3 * np.ones(n), 0.4 * np.ones(n)
    z0 = np.concatenate([np.zeros(n), np.maximum(c, 0.0), np.maximum(-c, 0.0)])   # J 0 - s+ + s- = -c
    m = n + 2 * ne
    Hq = np.zeros((m, m))
    Hq[:n, :n] = H
    Hq[n:, n:] = eps * np.eye(2 * ne)
    ref = solve_qp(Hq, np.concatenate([g, np.full(2 * ne, nu)]), np.hstack([J, -np.eye(ne), np.eye(ne)]), -c,
                   None, None, np.concatenate([lo, np.zeros(2 * ne)]), np.concatenate([hi, np.full(2 * ne, np.inf)]),
                   x0=z0, max_iter=100)
    q = solve_elastic_qp(H, g, J, c, nu, eps, lo, hi, z0, 100)
    assert ref.status is QPStatus.OPTIMAL and q.status is QPStatus.OPTIMAL
    assert q.iterations == ref.iterations
    np.testing.assert_array_equal(q.x, ref.x)
    np.testing.assert_array_equal(q.lam_eq, ref.lam_eq)
    bad = z0.copy()
    bad[n] += 1.0                                          # the equality rows no longer hold
    assert solve_elastic_qp(H, g, J, c, nu, eps, lo, hi, bad, 100) is None
