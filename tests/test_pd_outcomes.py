"""PD laws + allocators in closed loop, 6DOF, thesis maneuvers (thesis 6.1.1-6.1.2, Figs 6-2..6-7).

Each run lasts as long as the thesis figure it reproduces; "completes" is SPEC 5
(20 s of hold before the end of the run). Outcomes, not internals, are asserted.
"""

import numpy as np
import pytest

from satellite_fw.gnc.pd import PDGains
from testbed.metrics import errors
from testbed.sim import SimOptions, run_sim


def _run(controller, failed, maneuver, duration):
    return run_sim(SimOptions(controller=controller, failed=failed, maneuver=maneuver, duration_s=duration))


def test_fig_6_2_pd_mix_no_failure_settles_with_small_overshoot():
    r = _run("pd-mix", (), "representative", 90)
    assert r.summary["completed"]
    overshoot = np.max(r.X[:, 0:3] - 0.3, axis=0)
    assert np.all(overshoot > 0.0) and np.all(overshoot < 0.05 * 0.6)  # "slight overshoot" of a 0.6 m step
    assert r.summary["max_rate_deg_s"] < 0.1  # attitude held


def test_fig_6_3_pd_mix_thruster_9_never_settles():
    r = _run("pd-mix", (9,), "representative", 180)
    assert not r.summary["completed"]
    E = np.array([errors(6, x, r.x_ref) for x in r.X])
    reached = np.flatnonzero(E[:, 0] < 0.1)[0]
    assert E[reached:, 0].max() > 0.2  # drifts away again on a curved path
    assert r.summary["max_rate_deg_s"] > 10.0  # and tumbles


def test_fig_6_4_pd_pinv_thruster_9_spins_up_about_z():
    r = _run("pd-pinv", (9,), "representative", 180)
    assert not r.summary["completed"]
    w = np.degrees(r.X[:, 10:13])
    assert np.abs(w[:, 2]).max() > 20.0
    assert np.abs(w[:, 0:2]).max() < 1.0  # the spin is about body z


def test_fig_6_5_pd_active_set_thruster_9_settles():
    r = _run("pd-active-set", (9,), "representative", 90)
    assert r.summary["completed"] and r.summary["completion_time_s"] <= 70.0
    assert r.summary["max_rate_deg_s"] > 5.0  # it rotates to stop (the "lucky" recovery)


def test_fig_6_6_pd_active_set_reverse_reaches_position_but_spins_about_plus_z():
    r = _run("pd-active-set", (9,), "reverse", 120)
    assert not r.summary["completed"]
    pe, _, speed, _ = errors(6, r.X[-1], r.x_ref)
    assert pe < 0.05 and speed < 0.005
    assert np.degrees(r.X[-1, 12]) > 10.0


def test_fig_6_7_weighted_active_set_reverse_does_not_settle():
    r = _run("pd-active-set-weighted", (9,), "reverse", 180)
    assert not r.summary["completed"]


def test_pd_gains_are_the_thesis_gains():
    """Eqs 4.10-4.14 with the 6.1.1 values: Kp = wn^2 m, Kd = 2 zeta wn m; Kp = 2 wn^2 J, Kd = 2 zeta wn J."""
    from satellite_fw.gnc.allocation import MixingAllocator
    from satellite_fw.gnc.pd import PDController
    from sim_plant.dynamics import quat_from_axis_angle, rest_state
    from sim_plant.vehicle import load_vehicle

    v = load_vehicle("6dof")
    pd = PDController(v, MixingAllocator(v), rest_state(6, [0, 0, 0]))
    x = rest_state(6, [0.1, 0, 0])
    x[4] = 0.01
    np.testing.assert_allclose(pd.force_inertial(x), [-0.04 * 4.3 * 0.1, -2 * 0.7 * 0.2 * 4.3 * 0.01, 0])
    x = rest_state(6, [0, 0, 0], quat_from_axis_angle([0, 0, 1], 0.02))
    x[12] = 0.003
    tau_z = -2 * 0.16 * 0.021 * np.sin(0.01) - 2 * 0.7 * 0.4 * 0.021 * 0.003
    assert pd.torque(x)[2] == pytest.approx(tau_z)


def test_position_loop_runs_at_half_the_attitude_rate():
    """Multi-rate (6.1.1): the inertial force is resampled every 2 s, the torque every 1 s."""
    from satellite_fw.gnc.allocation import MixingAllocator
    from satellite_fw.gnc.pd import PDController
    from sim_plant.dynamics import rest_state
    from sim_plant.vehicle import load_vehicle

    v = load_vehicle("6dof")
    pd = PDController(v, MixingAllocator(v), rest_state(6, [0, 0, 0]))
    w0 = pd.wrench(0, 0.0, rest_state(6, [0.1, 0, 0]))
    w1 = pd.wrench(1, 1.0, rest_state(6, [0.05, 0, 0]))
    w2 = pd.wrench(2, 2.0, rest_state(6, [0.05, 0, 0]))
    assert w1[0] == w0[0] and w2[0] == pytest.approx(w0[0] / 2)


@pytest.mark.parametrize("field,val", [("wn_pos", 0.0), ("zeta_att", -1.0), ("period_pos_s", float("nan"))])
def test_bad_gains_raise(field, val):
    with pytest.raises(ValueError, match=f"PD gain {field} must be finite and > 0"):
        PDGains(**{field: val})
