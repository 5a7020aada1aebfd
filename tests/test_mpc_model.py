"""Prediction model: fused dynamics == f, sensitivities vs finite differences, benchmark reference values."""

import numpy as np
import pytest

from groundstation.mpc.model import AttitudeError
from groundstation.mpc.problem import MPCProblem
from groundstation.mpc.sensitivities import f_fused, f_jacobians, rollout_sens
from sim_plant.dynamics import f, params_from_vehicle, rk4
from sim_plant.vehicle import load_vehicle
from testbed.bench import REFERENCE, check_reference, instances

CASES = [("6dof", 1.0, 4, 5), ("3dof", 1.0, 2, 10)]


def _state(name, rng):
    v = load_vehicle(name)
    x = 0.3 * rng.normal(size=v.nx)
    if v.nx == 13:
        x[6:10] /= np.linalg.norm(x[6:10])
    return v, x


@pytest.mark.parametrize("name", ["6dof", "3dof"])
def test_fused_equals_f_and_jacobians_match_fd(name):
    rng = np.random.default_rng(3)
    v, x = _state(name, rng)
    p = params_from_vehicle(v)
    u = 0.02 * rng.normal(size=v.n_pairs)
    xd, A, B = f_fused(x, u, p)
    np.testing.assert_allclose(xd, f(0, x, u, p), rtol=0, atol=1e-12)
    eps = 1e-6
    Af = np.array([(f(0, x + eps * e, u, p) - f(0, x - eps * e, u, p)) / (2 * eps) for e in np.eye(v.nx)]).T
    Bf = np.array([(f(0, x, u + eps * e, p) - f(0, x, u - eps * e, p)) / (2 * eps) for e in np.eye(v.n_pairs)]).T
    A2, B2 = f_jacobians(0, x, u, p)
    for an, fd in ((A, Af), (B, Bf), (A2, Af), (B2, Bf)):
        assert np.max(np.abs(an - fd)) <= 1e-6 * max(1.0, np.max(np.abs(fd)))


@pytest.mark.parametrize("name,h,n,P", CASES, ids=[c[0] for c in CASES])
def test_rollout_equals_rk4_of_f(name, h, n, P):
    rng = np.random.default_rng(1)
    v, x0 = _state(name, rng)
    p = params_from_vehicle(v)
    U = rng.uniform(-v.u_pair_max, v.u_pair_max, size=(P, v.n_pairs))
    X, _ = rollout_sens(x0, U, p, h, n)
    ref = [x0]
    for j in range(P):
        ref.append(rk4(f, 0.0, ref[-1], U[j], p, h, n))
    np.testing.assert_allclose(X, np.array(ref), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name,h,n,P", CASES, ids=[c[0] for c in CASES])
def test_sensitivities_match_finite_differences(name, h, n, P):
    rng = np.random.default_rng(2)
    v, x0 = _state(name, rng)
    x0 *= 0.3
    if v.nx == 13:
        x0[6:10] /= np.linalg.norm(x0[6:10])
    p = params_from_vehicle(v)
    U = rng.uniform(-v.u_pair_max, v.u_pair_max, size=(P, v.n_pairs))
    _, S = rollout_sens(x0, U, p, h, n)
    eps = 1e-7
    Sf = np.zeros_like(S)
    for k in range(U.size):
        d = np.zeros(U.size)
        d[k] = eps
        Xp, _ = rollout_sens(x0, U + d.reshape(U.shape), p, h, n, sens=False)
        Xm, _ = rollout_sens(x0, U - d.reshape(U.shape), p, h, n, sens=False)
        Sf[:, :, k] = (Xp - Xm) / (2 * eps)
    rel = np.max(np.abs(S - Sf)) / np.max(np.abs(Sf))
    assert rel <= 1e-6


@pytest.mark.parametrize("att", list(AttitudeError), ids=lambda a: a.value)
def test_residual_jacobian_matches_fd(att):
    v = load_vehicle("3dof")
    pr = MPCProblem.thesis(v, v.mask([5]), attitude_error=att)
    mdl = pr.model(np.array([0.1, -0.1, 0.01, 0.0, 2.5, 0.01]), np.array([.3, .3, 0, 0, 0, 0]))
    z = np.random.default_rng(0).uniform(-1, 1, 30)
    r, Jr, c, Jc, _ = mdl.evaluate(z, True)
    eps = 1e-6
    Jf = np.array([(mdl.evaluate(z + eps * e, False)[0] - mdl.evaluate(z - eps * e, False)[0]) / (2 * eps)
                   for e in np.eye(30)]).T
    assert np.max(np.abs(Jr - Jf)) <= 1e-6 * np.max(np.abs(Jf))


def test_benchmark_reference_values_to_1e9():
    """mpc-benchmark.md reference J and x_p at U = 0 and U_k = umax sin(k+1)."""
    out = check_reference()
    assert len(out) == len(REFERENCE)
    for key, err in out.items():
        assert err["J_error"] <= 1e-9 and err["x_p_error"] <= 1e-9, key


def test_half_angle_error_distinguishes_180_degrees():
    v = load_vehicle("3dof")
    ref = np.array([.3, .3, 0, 0, 0, 0])
    flipped = np.array([.3, .3, 0, 0, np.pi, 0])
    sine = MPCProblem.thesis(v, attitude_error=AttitudeError.SINE).model(flipped, ref)
    half = MPCProblem.thesis(v).model(flipped, ref)
    z = np.zeros(30)
    assert sine.evaluate(z, False)[2][4] == pytest.approx(0.0, abs=1e-15)   # thesis sin: blind at 180 deg
    assert abs(half.evaluate(z, False)[2][4]) == pytest.approx(2.0)        # half angle: 2 sin(90 deg)


@pytest.mark.parametrize("kw,match", [
    (dict(Q=np.ones(5)), r"Q must have shape \(12,\)"),
    (dict(R=np.array([1.0, np.nan, 1, 1, 1, 1])), "NaN"),
    (dict(horizon=0), "horizon must be >= 1"),
], ids=["Q-shape", "R-nan", "horizon"])
def test_problem_checked_once(kw, match):
    with pytest.raises(ValueError, match=match):
        MPCProblem.thesis(load_vehicle("6dof"), **kw)


def test_solve_rejects_bad_state():
    inst = instances()[0]
    with pytest.raises(ValueError, match=r"x0 must have shape \(13,\)"):
        inst.problem.solve(np.zeros(6), inst.x_ref)
    with pytest.raises(ValueError, match="NaN"):
        inst.problem.solve(np.full(13, np.nan), inst.x_ref)


def test_nan_warm_start_is_counted_and_logged(caplog):
    """Issue 11 item 6: non-finite warm-start entries were silently zeroed. They are counted in the
    result and logged; the solve equals the one from the same start with those entries at 0."""
    inst = instances()[0]
    P, m = inst.problem.horizon, inst.problem.n_controls
    w = np.full((P, m), 0.005)
    w[1, 2], w[3, 0] = np.nan, np.inf
    with caplog.at_level("WARNING", logger="groundstation.mpc.problem"):
        res = inst.problem.solve(inst.x0, inst.x_ref, warm_start=w)
    assert res.warm_start_nonfinite == 2
    assert any("2 non-finite entries" in r.getMessage() for r in caplog.records)
    ref = inst.problem.solve(inst.x0, inst.x_ref, warm_start=np.where(np.isfinite(w), w, 0.0))
    assert ref.warm_start_nonfinite == 0
    assert np.array_equal(res.U, ref.U)


# ---------------------------------------------------------------- windowed actuation (issue 5, plant timing)
def _windowed(name, substeps=None):
    from groundstation.mpc.problem import Actuation

    v = load_vehicle(name)
    kw = {} if substeps is None else {"substeps": substeps}
    return v, MPCProblem.thesis(v, actuation=Actuation.WINDOWED, **kw)


@pytest.mark.parametrize("name", ["6dof", "3dof"])
def test_windowed_schedule_is_window_then_coast_per_period(name):
    v, pr = _windowed(name)
    sch = pr.schedule
    assert len(sch) == 2 * pr.step_periods
    assert sum(h for h, _ in sch) == pytest.approx(pr.step_length, abs=1e-12)
    for i in range(pr.step_periods):
        (hw, sw), (hc, sc) = sch[2 * i], sch[2 * i + 1]
        assert (hw, hc) == pytest.approx((v.window, v.period - v.window))
        assert (sw, sc) == pytest.approx((v.period / v.window, 0.0))
    # impulse per period = u T, as the averaged model and the plant
    assert sum(h * s for h, s in pr.period_schedule) == pytest.approx(v.period)
    # the averaged (thesis / benchmark) problem keeps its held-input sub-steps
    assert MPCProblem.thesis(v).schedule is None


def _windowed_case(name, seed):
    """(vehicle, a small random state with |q| = 1, the windowed problem, random in-bound
    pair controls (p, m)) for the windowed-rollout checks."""
    rng = np.random.default_rng(seed)
    v, x0 = _state(name, rng)
    x0 *= 0.3
    if v.nx == 13:
        x0[6:10] /= np.linalg.norm(x0[6:10])
    _, pr = _windowed(name)
    return v, x0, pr, rng.uniform(-v.u_pair_max, v.u_pair_max, size=(pr.horizon, v.n_pairs))


@pytest.mark.parametrize("name", ["6dof", "3dof"])
def test_windowed_rollout_equals_rk4_per_substep(name):
    v, x0, pr, U = _windowed_case(name, 4)
    p = pr.params
    X, _ = rollout_sens(x0, U, p, 1.0, 1, schedule=pr.schedule)
    ref = [x0]
    for j in range(pr.horizon):
        x = ref[-1]
        for h, s in pr.schedule:
            x = rk4(f, 0.0, x, s * U[j], p, h, 1, normalize=False)
        if v.nx == 13:
            x = x.copy()
            x[6:10] /= np.linalg.norm(x[6:10])
        ref.append(x)
    np.testing.assert_allclose(X, np.array(ref), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["6dof", "3dof"])
def test_windowed_sensitivities_match_finite_differences(name):
    v, x0, pr, U = _windowed_case(name, 5)
    p, sch = pr.params, pr.schedule
    _, S = rollout_sens(x0, U, p, 1.0, 1, schedule=sch)
    eps = 1e-7
    Sf = np.zeros_like(S)
    for k in range(U.size):
        d = np.zeros(U.size)
        d[k] = eps
        Xp, _ = rollout_sens(x0, U + d.reshape(U.shape), p, 1.0, 1, sens=False, schedule=sch)
        Xm, _ = rollout_sens(x0, U - d.reshape(U.shape), p, 1.0, 1, sens=False, schedule=sch)
        Sf[:, :, k] = (Xp - Xm) / (2 * eps)
    assert np.max(np.abs(S - Sf)) / np.max(np.abs(Sf)) <= 1e-6


def test_windowed_residual_jacobian_matches_fd():
    v, pr = _windowed("6dof")
    pr = MPCProblem.thesis(v, v.mask([9]), actuation=pr.actuation)
    x0 = np.r_[0.0, 0, 0, 0.02, 0.02, 0.02, 0, 0, np.sin(0.05), np.cos(0.05), 0, 0, 0.01]
    mdl = pr.model(x0, np.r_[0.3, 0.3, 0.3, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0])
    z = np.random.default_rng(0).uniform(-1, 1, 30)
    _, Jr, _, _, _ = mdl.evaluate(z, True)
    eps = 1e-6
    Jf = np.array([(mdl.evaluate(z + eps * e, False)[0] - mdl.evaluate(z - eps * e, False)[0]) / (2 * eps)
                   for e in np.eye(30)]).T
    assert np.max(np.abs(Jr - Jf)) <= 1e-6 * np.max(np.abs(Jf))


def _plant_states(v, x0, U, step_periods, max_step_s):
    from sim_plant.plant import Plant, PlantConfig

    pl = Plant(v, x0, PlantConfig(max_step_s=max_step_s))
    out = [pl.x.copy()]
    for u in U:
        for _ in range(step_periods):
            pl.step(v.on_times(v.pairs_to_thrusters(u)))
        out.append(pl.x.copy())
    return np.array(out)


@pytest.mark.parametrize("name", ["6dof", "3dof"])
def test_windowed_model_matches_the_plant(name):
    """Nominal plant (sim_plant.plant.Plant, no errors, no noise) driven with the same pair
    controls. Controls in {-u_max, 0, u_max}: every on-time is the whole window, so the plant's
    quantisation/clamping changes nothing and the two differ only by integration error:
    < 1e-6 with the model's RK4 refined to <= 0.05 s window sub-steps. At the default
    resolution (one RK4 step per window and per coast) the error stays < 1e-3 here even at
    |w| ~ 1 rad/s (4th order). The averaged (thesis) model is off by centimetres."""
    v = load_vehicle(name)
    x0 = (np.r_[-0.3, -0.3, -0.3, 0.01, 0, -0.01, 0, 0, np.sin(0.05), np.cos(0.05), 0.01, -0.02, 0.03]
          if v.nx == 13 else np.r_[0.0, 0, 0.01, 0, 0.3, 0.02])
    _, pr = _windowed(name)
    U = pr.umax * np.random.default_rng(0).choice([-1.0, 0.0, 1.0], size=(pr.horizon, pr.n_controls))
    Xp = _plant_states(v, x0, U, pr.step_periods, 0.01)
    fine = MPCProblem.thesis(v, actuation=pr.actuation, substeps=pr.step_periods * 8)
    Xf, _ = rollout_sens(x0, U, pr.params, 1.0, 1, sens=False, schedule=fine.schedule)
    Xd, _ = rollout_sens(x0, U, pr.params, 1.0, 1, sens=False, schedule=pr.schedule)
    Xa, _ = rollout_sens(x0, U, pr.params, pr.step_length / pr.substeps, pr.substeps, sens=False)
    assert np.max(np.abs(Xf - Xp)) < 1e-6
    assert np.max(np.abs(Xd - Xp)) < 1e-3
    assert np.max(np.abs(Xa - Xp)) > 1e-2


@pytest.mark.parametrize("actuation", ["averaged", "windowed"])
def test_delay_predictor_uses_the_problem_actuation(actuation):
    """MPCController._predict (delay compensation) == the problem's own model over whole steps."""
    from groundstation.mpc.controller import MPCController

    v = load_vehicle("6dof")
    pr = MPCProblem.thesis(v, actuation=actuation)
    x0 = np.r_[-0.3, -0.3, -0.3, 0.01, 0, -0.01, 0, 0, np.sin(0.05), np.cos(0.05), 0.01, -0.02, 0.03]
    ctrl = MPCController(pr, np.r_[np.zeros(9), 1.0, np.zeros(3)])
    u = pr.umax * np.array([1.0, -1, 0.5, 0, -0.3, 1])
    ctrl._schedule = {i: u for i in range(pr.step_periods)}
    x = ctrl._predict(0, x0, pr.step_periods)
    # the model's rollout, one "step" per period (the predictor renormalises per period)
    Xm, _ = rollout_sens(x0, np.tile(u, (pr.step_periods, 1)), pr.params, 1.0, 1, sens=False,
                         schedule=pr.period_schedule)
    np.testing.assert_allclose(x, Xm[-1], rtol=0, atol=1e-12)
    # and one whole prediction step of the MPC model (renormalised once) to the same 1e-7
    Xs, _ = pr.model(x0, x0).rollout(np.tile(u / pr.umax, pr.horizon), False)
    np.testing.assert_allclose(x, Xs[1], rtol=0, atol=1e-7)


def test_variants_thesis_exact_and_tuned_windowed():
    """make_mpc: "thesis" = averaged actuation, no window lead, no dead-band (ch. 6 exactly);
    "tuned" (default) = windowed actuation, no lead needed."""
    from types import SimpleNamespace

    from groundstation.mpc.controller import make_mpc
    from groundstation.mpc.problem import Actuation

    for name in ("6dof", "3dof"):
        v = load_vehicle(name)
        x_ref = np.zeros(v.nx)
        th = make_mpc(v, v.mask([]), x_ref, SimpleNamespace(mpc_variant="thesis"))
        assert th.problem.actuation is Actuation.AVERAGED and th.problem.schedule is None
        assert th.options.near_goal_band is None
        tu = make_mpc(v, v.mask([]), x_ref, SimpleNamespace())
        assert tu.problem.actuation is Actuation.WINDOWED
        band = (0.05, 5.0, 0.005, 0.5)  # SPEC sect. 5
        if v.dof == 3:
            assert tu.options.near_goal_band == band
        else:  # the 6DOF hold: entered in the band (attitude, rate up to 2x), left beyond 2x
            assert tu.options.near_goal_band == (0.05, 10.0, 0.005, 1.0)
            assert tu.options.near_goal_exit == tuple(2.0 * b for b in band)
        with pytest.raises(ValueError, match="mpc_variant"):
            make_mpc(v, v.mask([]), x_ref, SimpleNamespace(mpc_variant="fast"))


def _check_weighted_hessian(mdl, z, W):
    """Model.evaluate(hess=True)'s sum_j W_j . d^2 e_j / dz^2 at z: symmetric, and equal to
    central differences of the analytic error Jacobian (W: (p, ne) weights)."""
    P, ne = W.shape
    n = z.size
    H = mdl.evaluate(z, True, hess=True)[5][1](W)

    def grad(z):
        Jr = mdl.evaluate(z, True)[1]
        return np.einsum("jk,jkn->n", W, Jr[:P * ne].reshape(P, ne, n) / mdl.sqrtQ[:, None])
    eps = 1e-6
    Hf = np.array([(grad(z + eps * e) - grad(z - eps * e)) / (2 * eps) for e in np.eye(n)]).T
    assert np.max(np.abs(H - H.T)) <= 1e-12 * np.max(np.abs(H))
    assert np.max(np.abs(H - Hf)) <= 1e-6 * np.max(np.abs(Hf))


@pytest.mark.parametrize("att", list(AttitudeError), ids=lambda a: a.value)
@pytest.mark.parametrize("windowed", [False, True], ids=["averaged", "windowed"])
def test_3dof_exact_second_order_term_matches_fd(att, windowed):
    """Model.evaluate(hess=True): sum_j W_j . d^2 e_j / dz^2 against central differences of
    the analytic error Jacobian (itself checked against differences of e above)."""
    from groundstation.mpc.problem import Actuation

    v = load_vehicle("3dof")
    pr = MPCProblem.thesis(v, v.mask([5]), attitude_error=att,
                           actuation=Actuation.WINDOWED if windowed else Actuation.AVERAGED)
    mdl = pr.model(np.array([0.1, -0.1, 0.01, 0.0, 2.5, 0.01]), np.array([.3, .3, 0, 0, 0, 0]))
    rng = np.random.default_rng(4)
    z = rng.uniform(-1, 1, 30)
    W = rng.normal(size=(10, 6))
    _check_weighted_hessian(mdl, z, W)


@pytest.mark.parametrize("windowed", [False, True], ids=["averaged", "windowed"])
def test_6dof_exact_second_order_term_matches_fd(windowed):
    """6DOF Model.evaluate(hess=True) (adjoint sweep through the RK4 stages and the
    renormalisation, groundstation.mpc.sensitivities.weighted_hessian6): against central differences
    of the analytic error Jacobian (checked against differences of e above)."""
    from groundstation.mpc.problem import Actuation

    v = load_vehicle("6dof")
    pr = MPCProblem.thesis(v, v.mask([9]), actuation=Actuation.WINDOWED if windowed else Actuation.AVERAGED)
    x0 = np.array([0.0, 0.1, -0.1, 0.01, 0.0, 0.02, 0.1, -0.2, 0.3, 0.0, 0.02, -0.01, 0.03])
    x0[6:10] /= np.linalg.norm(x0[6:10])
    mdl = pr.model(x0, np.array([.3, .3, .3, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0]))
    rng = np.random.default_rng(6)
    z = rng.uniform(-1, 1, 30)
    W = rng.normal(size=(5, 12))
    _check_weighted_hessian(mdl, z, W)


def test_6dof_hold_mode_hysteresis_and_deadband():
    """The tuned 6DOF MPC's hold mode (MPCController.solve_at): entered when the state is inside
    near_goal_band, kept while it stays inside near_goal_exit (a state between the two bands
    does not enter it from outside), left beyond near_goal_exit; in it the position reference is
    the state's position clipped to the dead-band box around the goal."""
    from types import SimpleNamespace

    from groundstation.mpc.controller import make_mpc
    from groundstation.mpc.problem import TerminalKind

    v = load_vehicle("6dof")
    x_ref = np.zeros(13)
    x_ref[9] = 1.0

    def state(dx):  # at rest, position error dx [m] along x, goal attitude
        x = x_ref.copy()
        x[0] = dx
        return x
    ctrl = make_mpc(v, v.mask([9]), x_ref, SimpleNamespace())
    enter, leave = ctrl.options.near_goal_band[0], ctrl.options.near_goal_exit[0]
    between = 0.5 * (enter + leave)
    seen = []
    orig = ctrl._near_problem().solve

    def spy(x0, ref, **kw):
        seen.append(ref.copy())
        return orig(x0, ref, **kw)
    object.__setattr__(ctrl._near, "solve", spy)  # a frozen dataclass: record the hold's references
    ctrl.solve_at(0, state(between))
    assert not ctrl.hold and not seen            # outside the entry band: full terminal
    ctrl.solve_at(4, state(0.5 * enter))
    assert ctrl.hold and ctrl._near.terminal is TerminalKind.VELOCITY
    d = ctrl.options.hold_deadband_m
    assert seen[-1][0] == pytest.approx(d)       # 25 mm error, 10 mm box: reference at +d
    ctrl.solve_at(8, state(between))
    assert ctrl.hold                             # between the bands: kept (hysteresis)
    ctrl.solve_at(12, state(1.5 * leave))
    assert not ctrl.hold                         # beyond the exit band: left
