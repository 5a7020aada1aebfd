"""Conformance of the C on-board FDI (satellite_fw/src/fdi.c) with its Python reference
(satellite_fw/gnc/fdi.py): the same recorded inputs give the same verdicts (alarm edges, health,
isolation time and onset, exactly) and the same residuals and statistics to 1e-9.

Recorded inputs: the (time, commanded on-times, known mask, estimator rate, attitude, position-fix
innovation) sequence the FDI saw in
noisy `tfr-hil sim` runs with truth errors (stuck-off and stuck-on failures, 6DOF and 3DOF, and a
nominal flight), replayed into a fresh Python FDI and a fresh C one (fdi_init / fdi_update through
ctypes on satellite_fw/build/libtfr_gnc.so). Expected values: the Python reference itself; each
failure case must also isolate the injected thruster, so the isolation path is compared.
"""

from __future__ import annotations

import ctypes
import math
import os
from pathlib import Path

import numpy as np
import pytest

import testbed.sim as sim
from satellite_fw.gnc.fdi import FDI, HEALTH
from sim_plant.vehicle import load_vehicle

LIB = Path(__file__).resolve().parents[1] / "satellite_fw" / "build" / "libtfr_gnc.so"
pytestmark = pytest.mark.skipif(not os.access(LIB, os.R_OK), reason="libtfr_gnc.so not built: make -C satellite_fw")
MAXT, MAXB = 12, 16


class Period(ctypes.Structure):
    _fields_ = [("t", ctypes.c_double), ("t0", ctypes.c_double), ("r", ctypes.c_double * 3),
                ("Si", (ctypes.c_double * 3) * 3), ("sig", ((ctypes.c_double * 3) * MAXT) * 2),
                ("sig_first", ((ctypes.c_double * 3) * MAXT) * 2), ("fresh", ctypes.c_bool),
                ("nu", ctypes.c_double * 3), ("Sr", ctypes.c_double), ("K", ctypes.c_double * 3),
                ("dz", (((ctypes.c_double * 3) * 3) * MAXT) * 2)]


class CFdi(ctypes.Structure):
    """struct fdi of include/fdi.h (its size is checked against fdi_sizeof)."""

    _fields_ = [("v", ctypes.c_void_p), ("m", ctypes.c_int), ("a", (ctypes.c_double * 3) * MAXT),
                ("health", ctypes.c_uint8 * MAXT), ("buf", Period * MAXB), ("n_buf", ctypes.c_int),
                ("have_prev", ctypes.c_bool), ("prev_t", ctypes.c_double), ("prev_w", ctypes.c_double * 3),
                ("prev_m", ctypes.c_double), ("have_att", ctypes.c_bool),
                ("prev_att", ctypes.c_double * 4), ("prev_n", ctypes.c_int), ("alarm", ctypes.c_bool),
                ("n_alarms", ctypes.c_uint32), ("last_alarm_t", ctypes.c_double), ("D", ctypes.c_double),
                ("r_last", ctypes.c_double * 3), ("iso_t", ctypes.c_double * MAXT),
                ("iso_onset", ctypes.c_double * MAXT), ("iso_margin", ctypes.c_double * MAXT),
                ("n_iso", ctypes.c_int), ("held", ctypes.c_uint32), ("e_known", (ctypes.c_double * 3) * 3),
                ("partner", ctypes.c_int * MAXT), ("pulse_s", ctypes.c_double * MAXT),
                ("judged", ctypes.c_double * MAXT), ("want", ctypes.c_int), ("last_pulse_t", ctypes.c_double),
                ("n_pulses", ctypes.c_uint32), ("pair_pulse_t", ctypes.c_double * MAXT),
                ("n_unfit", ctypes.c_uint32), ("want_lead", ctypes.c_bool), ("want_idle", ctypes.c_bool),
                ("alone_done", ctypes.c_bool * MAXT), ("new_bits", ctypes.c_uint16), ("n_pair_iso", ctypes.c_uint32)]


@pytest.fixture(scope="module")
def lib():
    lib = ctypes.CDLL(str(LIB))
    lib.vehicle_find.restype = ctypes.c_void_p
    lib.vehicle_find.argtypes = [ctypes.c_char_p]
    lib.fdi_sizeof.restype = ctypes.c_ulong
    dp = ctypes.POINTER(ctypes.c_double)
    lib.fdi_init.argtypes = [ctypes.POINTER(CFdi), ctypes.c_void_p]
    lib.fdi_update.argtypes = [ctypes.POINTER(CFdi), ctypes.c_double, dp, ctypes.c_uint16, dp, dp, dp, ctypes.c_double,
                               dp]
    lib.fdi_update.restype = ctypes.c_int
    lib.fdi_excite.argtypes = [ctypes.POINTER(CFdi), ctypes.c_double, dp, ctypes.c_uint16, dp]
    lib.fdi_excite.restype = ctypes.c_int
    assert lib.fdi_sizeof() == ctypes.sizeof(CFdi)
    return lib


def _record(**kw) -> tuple[list, dict, dict]:
    """Run the offline loop with a recording FDI; return its update inputs, the summary and the
    velocity [m/s] each excite call was given, by period start."""
    calls, vels = [], {}

    class Recording(FDI):
        def update(self, t, on_times, mask, omega, att=None, pos_inn=None, pos_S=math.nan, pos_K=None):
            calls.append((t, None if on_times is None else np.array(on_times, float), np.array(mask, bool),
                          np.array(omega, float).ravel(), None if att is None else np.array(att, float),
                          None if pos_inn is None else np.array(pos_inn, float), pos_S,
                          None if pos_K is None else np.array(pos_K, float)))
            super().update(t, on_times, mask, omega, att=att, pos_inn=pos_inn, pos_S=pos_S, pos_K=pos_K)

        def excite(self, t, on_times, mask=None, vel=None):
            vels[t] = None if vel is None else np.array(vel, float)
            return super().excite(t, on_times, mask, vel)

    orig, sim.FDI = sim.FDI, Recording
    try:
        s = sim.run_sim(sim.SimOptions(noise=True, truth_errors=True, announce=False, **kw)).summary
    finally:
        sim.FDI = orig
    return calls, s, vels


CASES = {
    "6dof-off-9": dict(vehicle="6dof", controller="pd-mix", failed=(9,), failure_time_s=5.0, duration_s=40.0),
    "6dof-on-3": dict(vehicle="6dof", controller="pd-mix", failed=(3,), failure_time_s=5.0,
                      failure_mode="stuck-on", duration_s=20.0),
    "6dof-on-8-mpc": dict(vehicle="6dof", controller="mpc", failed=(8,), failure_time_s=10.0,
                          failure_mode="stuck-on", duration_s=13.0, estimator="kf", seed=4),
    "6dof-on-1-t0-mpc": dict(vehicle="6dof", controller="mpc", failed=(1,), failure_time_s=0.0,  # isolated
                             failure_mode="stuck-on", duration_s=6.0, estimator="kf", seed=0),  # while held
    "6dof-off-9-mpc": dict(vehicle="6dof", controller="mpc", failed=(9,), failure_time_s=10.0,  # test pulses,
                           duration_s=60.0, estimator="kf", seed=0),  # then the quiet hold
    "3dof-off-5": dict(vehicle="3dof", controller="pd-mix", failed=(5,), failure_time_s=5.0, duration_s=40.0),
    "3dof-on-2": dict(vehicle="3dof", controller="pd-mix", failed=(2,), failure_time_s=5.0,
                      failure_mode="stuck-on", duration_s=20.0),
    "6dof-off-9+10-mpc": dict(vehicle="6dof", controller="mpc", failed=(9, 10), failure_time_s=10.0,  # a pure-
                              duration_s=95.0, estimator="kf", seed=0),  # force pair fired together: declared
                              # as a pair (one at a time it was 9 at 59 s and 10 at 88 s, after 2 stuck-on
                              # refusals for fit)
    "6dof-off-4+10-mpc": dict(vehicle="6dof", controller="mpc", failed=(4, 10), failure_time_s=10.0,  # idle
                              duration_s=40.0, estimator="kf", seed=2),  # tests; 4 tested alone (10 failed)
    "6dof-off-2+9-mpc": dict(vehicle="6dof", controller="mpc", failed=(2, 9), failure_time_s=10.0,  # healthy
                             duration_s=40.0, estimator="kf", seed=1),  # 3 tested alone once (9 failed)
    "6dof-nominal": dict(vehicle="6dof", controller="pd-mix", duration_s=120.0, seed=3),
}


@pytest.mark.parametrize("case", list(CASES))
def test_c_fdi_replays_the_python_verdicts(lib, case):
    kw = CASES[case]
    calls, summary, vels = _record(**kw)
    v = load_vehicle(kw["vehicle"])
    py = FDI(v)
    c = CFdi()
    lib.fdi_init(ctypes.byref(c), lib.vehicle_find(kw["vehicle"].encode()))
    dp = ctypes.POINTER(ctypes.c_double)
    def ptr(a):
        return None if a is None else np.ascontiguousarray(a, float).ctypes.data_as(dp)

    fresh = 0
    np.testing.assert_array_equal(list(c.partner)[:v.n_thrusters], py.partner)
    np.testing.assert_array_equal(list(c.pulse_s)[:v.n_thrusters], py.pulse_s)
    pulses = quiet_withheld = quiet_fired = 0
    for k, (t, on, mask, w, att, inn, S, K) in enumerate(calls):
        n_iso = len(py.isolations)
        py.update(t, on, mask, w, att=att, pos_inn=inn, pos_S=S, pos_K=K)
        if K is not None:  # the C gain is [r, v, d] (d = 0 without the disturbance state)
            K = np.concatenate([K, np.zeros(3 - len(K))])
        fresh += inn is not None
        bits = int(sum(1 << i for i in np.flatnonzero(mask)))
        got = lib.fdi_update(ctypes.byref(c), t, ptr(on), bits, ptr(w), ptr(att), ptr(inn), S, ptr(K))
        assert [HEALTH[h] for h in c.health[:v.n_thrusters]] == list(py.health), t
        assert bool(c.alarm) == py.alarm and c.n_alarms == len(py.alarms) and c.held == py.held, t
        assert (math.isnan(c.D) and math.isnan(py.D)) or c.D == pytest.approx(py.D, rel=1e-9, abs=1e-12), t
        np.testing.assert_allclose(list(c.r_last)[:py.m], py.r_last, rtol=1e-9, atol=1e-15)
        # the excitation request (and whether it is an ambiguous leader's), the fit refusals
        assert c.want == py.want and bool(c.want_lead) == py.want_lead and c.n_unfit == py.unfit, t
        assert bool(c.want_idle) == py.want_idle, t
        assert c.n_pair_iso == py.pair_isolations, t
        np.testing.assert_allclose(np.array(c.e_known)[:py.nax], py.e_known, rtol=1e-9, atol=1e-12)
        new = py.isolations[n_iso:]  # one, or a pair declared together (the lower first)
        assert got == (new[0].thruster if new else 0), t
        assert c.new_bits == sum(1 << (i.thruster - 1) for i in new), t
        for iso in new:
            assert c.iso_t[iso.thruster - 1] == iso.t and c.iso_onset[iso.thruster - 1] == iso.onset_s
            assert c.iso_margin[iso.thruster - 1] == pytest.approx(iso.margin, rel=1e-9)
        if k + 1 < len(calls) and calls[k + 1][1] is not None:  # the test pulse on the next period's on-times
            nxt = np.zeros(MAXT)
            nxt[:v.n_thrusters] = calls[k + 1][1]
            vel = vels.get(t)
            is_quiet = vel is not None and np.linalg.norm(vel) <= py.cfg.quiet_speed \
                and np.linalg.norm(py.prev[1]) <= py.cfg.quiet_rate
            wanted, n_py = py.want >= 0, len(py.pulses)
            want = py.excite(t, nxt[:v.n_thrusters], mask, vel)
            quiet_withheld += is_quiet and wanted and len(py.pulses) == n_py
            quiet_fired += is_quiet and len(py.pulses) > n_py
            pulses += lib.fdi_excite(ctypes.byref(c), t, nxt.ctypes.data_as(dp), bits, ptr(vel))
            np.testing.assert_array_equal(nxt[:v.n_thrusters], want)
            assert c.n_pulses == len(py.pulses) and c.last_pulse_t == py.last_pulse_t, t
            np.testing.assert_array_equal(list(c.pair_pulse_t)[:v.n_thrusters], py.pair_pulse_t)
            np.testing.assert_array_equal(list(c.judged)[:v.n_thrusters], py.judged)
            np.testing.assert_array_equal(list(c.alone_done)[:v.n_thrusters], py.alone_done)
    assert c.n_iso == len(py.isolations)
    assert pulses == len(py.pulses)
    if case == "6dof-on-1-t0-mpc":
        assert py.held > 0 and py.isolations[0].t > 1.0  # declared while held, on the translation channel
    if case == "6dof-off-9-mpc":
        assert summary["fdi"]["pulses"] > 0  # the recorded on-times carry test pulses
        # settled from ~38 s of the 60 s: pulses the quiet budget withheld and ones it let through
        assert quiet_withheld > 0 and quiet_fired > 0
    assert fresh > len(calls) // 2  # the translation channel had its inputs in most periods
    if case == "6dof-off-4+10-mpc":  # idle tests in motion, 4 alone once its partner 10 is isolated
        assert any(p == 0 for _, _, p in py.pulses) and any(p > 0 and i != 10 for _, i, p in py.pulses)
        assert sorted((i.thruster, i.mode) for i in py.isolations) == [(4, "stuck-off"), (10, "stuck-off")]
    elif case == "6dof-off-2+9-mpc":  # 3's partner 9 known failed: 3 tested alone, once, and healthy
        assert [i for _, i, p in py.pulses if p == 0] == [3] and py.alone_done[2]
        assert sorted((i.thruster, i.mode) for i in py.isolations) == [(2, "stuck-off"), (9, "stuck-off")]
    elif case == "6dof-off-9+10-mpc":  # both valves declared together, as the pair hypothesis
        assert sorted((i.thruster, i.mode) for i in py.isolations) == [(9, "stuck-off"), (10, "stuck-off")]
        assert py.pair_isolations == 1 and py.isolations[0].t == py.isolations[1].t
        # within one isolation window (W_iso periods) of the first commanded firing, the onset still in it:
        # the pair fits every period from its onset on (measured: 5 periods); one valve at a time, the
        # second came 78 periods after it
        first = min(e["first_commanded_s"] for e in summary["fdi"]["events"])
        assert py.isolations[0].t - first <= py.cfg.W_iso * v.period
    elif kw.get("failed"):  # the isolation path was exercised: the injected thruster, in its mode
        (ev,) = summary["fdi"]["events"]
        assert ev["isolated_as"] == kw.get("failure_mode", "stuck-off")
        assert any(i.thruster == kw["failed"][0] for i in py.isolations)
    else:
        assert py.isolations == [] and summary["fdi"]["false_alarms"] == 0
