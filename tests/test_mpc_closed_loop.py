"""MPC closed-loop outcomes (issue 5 targets; thesis Table 6.3 and sect. 6.2.2).

Each run is done once per module (fixtures) and asserted on settling
(SPEC sect. 5, testbed.metrics), not on internals. The runs use the
default ("tuned") MPC variant; the thesis variant's reproduction is tested
beside the variants themselves.
"""

import numpy as np
import pytest

from testbed.sim import SimOptions, run_sim


def _run(**kw):
    return run_sim(SimOptions(controller="mpc", **kw))


@pytest.fixture(scope="module")
def six_d0():
    return _run(vehicle="6dof", failed=(9,), duration_s=80.0, delay_periods=0)


@pytest.fixture(scope="module")
def three_pred():
    return _run(vehicle="3dof", failed=(5,), duration_s=100.0, delay_periods=2, prediction=True)


@pytest.fixture(scope="module")
def three_nopred():
    return _run(vehicle="3dof", failed=(5,), duration_s=100.0, delay_periods=2, prediction=False)


def _never_commands_failed(res, vehicle_mask_pairs):
    """On the raw outputs (issue 11 item 7): every solve's controls inside the failure bounds before
    problem.py's clip (bound_excess), the controller's forces before the loop's safety mask (res.U),
    and the mask never had to act."""
    for rec in res.controller.records:
        assert np.all(np.isfinite(rec.result.U))
        assert rec.result.bound_excess <= 1e-12
    forces = res.U
    for thr in vehicle_mask_pairs:
        assert np.all(forces[:, thr - 1] == 0.0)
    assert res.summary["safety_mask_acted"] == 0


def test_6dof_thr9_delay0_completes_and_never_fires_thruster_9(six_d0):
    s = six_d0.summary
    assert s["completed"], s
    _never_commands_failed(six_d0, [9])


@pytest.fixture(scope="module")
def six_d4():
    return _run(vehicle="6dof", failed=(9,), duration_s=90.0, delay_periods=4)


def test_6dof_thr9_delay4_completes_within_issue_bound(six_d4):
    s = six_d4.summary
    assert s["completed"], s
    assert s["completion_time_s"] <= 42.0    # issue 5 bound (reference 39.5 s); measured 39 s
    _never_commands_failed(six_d4, [9])


def test_6dof_thr9_delay0_completion_time(six_d0):
    # issue 5 bound; thesis Table 6.3 35 s, reference implementation 35.5 s; measured 35 s
    assert six_d0.summary["completion_time_s"] <= 36.0


def test_6dof_thr9_reverse_completes_within_reference():
    s = _run(vehicle="6dof", failed=(9,), maneuver="reverse", duration_s=80.0).summary
    assert s["completed"], s
    assert s["completion_time_s"] <= 38.0    # reference 38 s; measured 31 s (95 s before the windowed model)


def test_6dof_nominal_completes():
    s = _run(vehicle="6dof", duration_s=60.0).summary
    assert s["completed"], s
    assert s["completion_time_s"] <= 33.0    # measured 31 s


def test_3dof_thr5_delay2_with_prediction_completes(three_pred):
    s = three_pred.summary
    assert s["completed"], s
    assert s["completion_time_s"] <= 45.0    # reference 38.7 s (half-angle error); measured 39 s
    _never_commands_failed(three_pred, [5])


def test_3dof_thr5_delay2_without_prediction_fails(three_nopred):
    s = three_nopred.summary
    assert not s["completed"]
    assert s["final_position_error_m"] > 0.05
    _never_commands_failed(three_nopred, [5])


def test_variant_weights():
    """"thesis" flies Table 6.2 / 6.5 weights; "tuned" replaces only the 6DOF ones
    (controller.TUNED_WEIGHTS_6DOF), the same for every failure mask."""
    from types import SimpleNamespace

    from groundstation.mpc.controller import TUNED_WEIGHTS_6DOF, make_mpc
    from sim_plant.vehicle import load_vehicle

    v6, v3 = load_vehicle("6dof"), load_vehicle("3dof")
    th = make_mpc(v6, v6.mask([9]), np.zeros(13), SimpleNamespace(mpc_variant="thesis")).problem
    np.testing.assert_array_equal(th.Q, [10] * 3 + [1000] * 3 + [10] * 3 + [100] * 3)   # Table 6.2
    np.testing.assert_array_equal(th.R, np.ones(6))
    for failed in ([], [9], [1, 3]):
        tu = make_mpc(v6, v6.mask(failed), np.zeros(13), SimpleNamespace()).problem
        np.testing.assert_array_equal(tu.Q, TUNED_WEIGHTS_6DOF["Q"])
        np.testing.assert_array_equal(tu.R, TUNED_WEIGHTS_6DOF["R"])
    t3 = make_mpc(v3, v3.mask([5]), np.zeros(6), SimpleNamespace()).problem
    np.testing.assert_array_equal(t3.R, [1000, 1000, 500])     # Table 6.5 (3DOF unchanged)


def test_tuned_keeps_near_feasible_best_guess_over_restart():
    """A 6DOF solve (thr 9 failed) from a noisy state beside the goal (recorded at t = 32 s of
    `sim --controller mpc --failed 9 --noise`) whose warm-started SQP ends with a terminal
    residual of ~2e-4: the tuned variant (feas_tol = TUNED_FEAS_TOL) returns that best guess
    (the cost of the solve without restarts) instead of a restart plan that is feasible but
    worse; the plan stays inside the 5 deg completion band."""
    import dataclasses
    from types import SimpleNamespace

    from groundstation.mpc.controller import TUNED_FEAS_TOL, make_mpc
    from sim_plant.maneuvers import maneuver
    from sim_plant.vehicle import load_vehicle
    from testbed.metrics import errors

    x = np.array([3.0360116825153133e-01, 2.9425944712030372e-01, 3.0360959522809244e-01, 2.8929512893489858e-04,
                  8.0532250976172656e-04, 6.1687306522747586e-04, -2.6743983274400945e-02, 1.3474091158247813e-02,
                  1.8345819487241122e-02, 9.9938312930198070e-01, 2.1808600181019020e-02, -1.0801104968790596e-03,
                  -1.5853224118077904e-02])
    ws = np.array([
        [-2.7129905736976369e-04, -2.5616034848520083e-04, 9.5687407394756121e-05, -4.2577038139493550e-04,
         -6.6434836800873670e-04, -1.7435139343410243e-04],
        [-1.0933035754421240e-04, -9.9152638220788815e-05, 1.0583285332665800e-05, -3.0892124091552503e-04,
         -3.6096086991158874e-04, -1.2587151500549105e-05],
        [4.2055293012536316e-05, 4.6208784069523834e-05, 0.0, -1.4068637354479571e-04,
         -4.0120581999726450e-05, 1.0670668738226473e-04],
        [1.8877960824316206e-04, 1.8975242601336413e-04, 0.0, -3.3813128366200607e-05,
         2.2789888426391177e-04, 2.7125842378887912e-04],
        [0.0] * 6])
    v = load_vehicle("6dof")
    _, x_ref = maneuver(6, "representative")
    pr = make_mpc(v, v.mask([9]), x_ref, SimpleNamespace()).problem
    assert pr.feas_tol == TUNED_FEAS_TOL
    res = pr.solve(x, x_ref, warm_start=ws)
    alone = dataclasses.replace(pr, restarts=0).solve(x, x_ref, warm_start=ws)
    assert 1e-6 < res.violation <= TUNED_FEAS_TOL         # a best guess, not a feasible point
    assert res.cost == pytest.approx(alone.cost, rel=1e-12)
    assert max(errors(6, xx, x_ref)[1] for xx in res.X) <= 5.0
    assert np.all(res.U[:, 2] >= 0.0)                      # pair 3's negative side is thruster 9
    assert res.bound_excess <= 1e-12                       # in the solver's raw output (issue 11 item 7)


def test_hold_mode_caps_its_sqp_iterations():
    """The 6DOF tuned hold mode solves with at most HOLD_MAX_ITER SQP iterations (controller.py: a
    nearly singular minimum near the goal converges linearly) and the longer convexification
    sequence HOLD_AUG_TRIES; outside the hold both are the problem's own, and a hold solve from a
    state in the band stays under the cap."""
    from types import SimpleNamespace

    from groundstation.mpc.controller import HOLD_AUG_TRIES, HOLD_MAX_ITER, make_mpc
    from sim_plant.maneuvers import maneuver
    from sim_plant.vehicle import load_vehicle

    v = load_vehicle("6dof")
    _, x_ref = maneuver(6, "representative")
    c = make_mpc(v, v.mask([9]), x_ref, SimpleNamespace(delay_periods=0))
    x = x_ref.copy()
    x[0:3] += 0.02                       # 35 mm off, at rest: inside the hold band
    x[10] = np.radians(0.3)
    rec = c.solve_at(0, x)
    assert c.hold
    assert c._near_problem().sqp.max_iter == HOLD_MAX_ITER < c.problem.sqp.max_iter
    assert c._near_problem().sqp.aug_tries == HOLD_AUG_TRIES > c.problem.sqp.aug_tries
    assert rec.result.iterations <= HOLD_MAX_ITER * (1 + c.problem.restarts)
