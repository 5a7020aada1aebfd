"""Conformance of the C on-board GN&C (satellite_fw/src: pd.c, alloc.c, piecewise.c, onboard.c) with its
Python reference (satellite_fw/gnc): the same recorded inputs give the same forces to 1e-9 N.

Recorded inputs: the truth states of a closed-loop `tfr-hil sim` run of the Python controller (so the
piecewise leg logic walks through every leg), plus states perturbed by a seeded random walk (so the
allocators see saturating and sign-changing wrenches), replayed into a fresh Python controller
(satellite_fw.gnc.registry.onboard) and a fresh C one (onboard_init / onboard_step through ctypes on
satellite_fw/build/libtfr_gnc.so, built by the Makefile), for every on-board controller and a set of
failure masks. Expected values: the Python reference itself.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

import numpy as np
import pytest

from satellite_fw.gnc.registry import ONBOARD, onboard
from sim_plant.maneuvers import maneuver
from sim_plant.vehicle import load_vehicle
from testbed.sim import SimOptions, run_sim

LIB = Path(__file__).resolve().parents[1] / "satellite_fw" / "build" / "libtfr_gnc.so"
pytestmark = pytest.mark.skipif(not os.access(LIB, os.R_OK), reason="libtfr_gnc.so not built: make -C satellite_fw")
TOL_N = 1e-9

MASKS = {"6dof": [(), (9,), (3,), (1, 7), (3, 9), (5, 11)], "3dof": [(), (5,), (1,), (2, 6)]}
CONTROLLERS = [n for n in ONBOARD if n not in ("mpc", "safe")]  # "safe": flown by the loop's safe mode


class CGnc:
    """ctypes view of onboard.h."""

    def __init__(self):
        self.lib = lib = ctypes.CDLL(str(LIB))
        lib.vehicle_find.restype = ctypes.c_void_p
        lib.vehicle_find.argtypes = [ctypes.c_char_p]
        lib.onboard_sizeof.restype = ctypes.c_size_t
        dp = ctypes.POINTER(ctypes.c_double)
        lib.onboard_init.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_uint16, dp, dp]
        lib.onboard_step.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_double, dp, dp]
        lib.onboard_leg.argtypes = [ctypes.c_void_p]

    def controller(self, vehicle: str, kind: int, mask_bits: int, x0, xg):
        buf = ctypes.create_string_buffer(self.lib.onboard_sizeof())
        v = self.lib.vehicle_find(vehicle.encode())
        rc = self.lib.onboard_init(buf, v, kind, mask_bits, _dp(x0), _dp(xg))
        return buf, rc

    def step(self, buf, k: int, t: float, x, n: int) -> np.ndarray:
        f = np.zeros(n)
        rc = self.lib.onboard_step(buf, k, t, _dp(x), f.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        assert rc == 0
        return f


def _dp(a):
    a = np.ascontiguousarray(a, float)
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


@pytest.fixture(scope="module")
def cg():
    return CGnc()


def _recorded(vehicle: str, failed: tuple[int, ...], controller: str) -> np.ndarray:
    """Closed-loop truth states of the Python controller, then a seeded random walk around them."""
    dur = 120.0 if controller == "piecewise" else 40.0
    res = run_sim(SimOptions(vehicle=vehicle, controller=controller, failed=failed, duration_s=dur))
    X = res.X[:-1].copy()
    rng = np.random.default_rng(len(failed) * 31 + CONTROLLERS.index(controller))
    walk = X[-20:] + np.cumsum(rng.normal(0.0, 0.02, X[-20:].shape), axis=0)
    if vehicle == "6dof":
        walk[:, 6:10] /= np.linalg.norm(walk[:, 6:10], axis=1, keepdims=True)
    return np.vstack([X, walk])


def _mask(v, failed):
    m = v.mask(list(failed))
    return m, int(sum(1 << (i - 1) for i in failed))


@pytest.mark.parametrize("vehicle", ["6dof", "3dof"])
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_c_matches_python_on_recorded_inputs(cg, vehicle, controller):
    v = load_vehicle(vehicle)
    x0, xg = maneuver(v.dof, "representative")
    checked = 0
    for failed in MASKS[vehicle]:
        mask, bits = _mask(v, failed)
        try:
            py = onboard(controller, v, mask, x0, xg)
        except ValueError:
            buf, rc = cg.controller(vehicle, ONBOARD[controller], bits, x0, xg)
            assert controller == "piecewise" and rc < 0, (failed, rc)  # both refuse the unplannable set
            continue
        buf, rc = cg.controller(vehicle, ONBOARD[controller], bits, x0, xg)
        assert rc == 0, (failed, rc)
        X = _recorded(vehicle, failed, controller if controller != "pd-mix" or not failed else "pd-active-set")
        worst = 0.0
        for k, x in enumerate(X):
            t = k * v.period
            f_py = np.asarray(py.step(k, t, x), float)
            f_c = cg.step(buf, k, t, x, v.n_thrusters)
            worst = max(worst, float(np.max(np.abs(f_py - f_c))))
            assert np.all(f_c[mask] == 0.0)
        assert worst <= TOL_N, f"{controller} {vehicle} failed {failed}: max |f_py - f_c| = {worst:.3g} N"
        if controller == "piecewise":
            assert py.i == cg.lib.onboard_leg(buf)
            assert py.i >= 1  # the recorded run walked through leg changes
        checked += 1
    assert checked >= 2



@pytest.mark.parametrize("vehicle,failed", [("6dof", (9,)), ("6dof", (4, 9)), ("3dof", (1,))])
def test_piecewise_c_matches_python_under_truth_errors_and_noise(cg, vehicle, failed):
    """The robustness branches of the tracker (thrust-vector tilt and force gate of the translation,
    one-way force brake, rate-only torque rows, brake while turning) on the states of a run with the
    truth model's errors and sensor noise (the Kalman filter's estimates, what the controller saw)."""
    v = load_vehicle(vehicle)
    x0, xg = maneuver(v.dof, "representative")
    mask, bits = _mask(v, failed)
    res = run_sim(SimOptions(vehicle=vehicle, controller="piecewise", failed=failed, duration_s=150.0,
                             noise=True, truth_errors=True, estimator="kf", seed=3))
    py = onboard("piecewise", v, mask, x0, xg)
    buf, rc = cg.controller(vehicle, ONBOARD["piecewise"], bits, x0, xg)
    assert rc == 0
    worst = 0.0
    for k, x in enumerate(res.X[:-1]):
        f_py = np.asarray(py.step(k, k * v.period, x), float)
        f_c = cg.step(buf, k, k * v.period, x, v.n_thrusters)
        worst = max(worst, float(np.max(np.abs(f_py - f_c))))
    assert worst <= TOL_N, f"max |f_py - f_c| = {worst:.3g} N"
    assert py.i == cg.lib.onboard_leg(buf) and py.i >= 2  # through the translation leg


def _switch_states(seconds: float = 23.0, after: int = 120):
    """The MPC flies the 6DOF maneuver with thruster 9 failed for ``seconds``; then the on-board piecewise
    controller (planned from the maneuver start, as the ground commands it) flies on from that state."""
    from sim_plant.plant import Plant
    from sim_plant.thrusters import ThrusterFailure

    v = load_vehicle("6dof")
    mask = v.mask([9])
    x0, xg = maneuver(6, "representative")
    xs = run_sim(SimOptions(controller="mpc", failed=(9,), duration_s=seconds)).X[-1]
    plant = Plant(v, xs)
    plant.inject(ThrusterFailure(9))
    ctrl = onboard("piecewise", v, mask, x0, xg)
    X = [plant.x.copy()]
    for k in range(after):
        plant.step(v.on_times(np.where(mask, 0.0, ctrl.step(k, k * v.period, plant.x))))
        X.append(plant.x.copy())
    return v, mask, x0, xg, np.array(X), ctrl


def test_piecewise_replan_after_a_switch_c_matches_python(cg):
    """A switch from the MPC mid-maneuver (23 s: 22 deg off, 3.6 deg/s, 12 mm/s): the planner nulls the
    rates first (inside the 0.1 deg/s leg tolerance within 15 s: the satellite stays under control),
    then re-plans from there with return rotations to the goal attitude; C and Python agree to 1e-9."""
    v, mask, x0, xg, X, ctrl = _switch_states()
    t_re = [t for t, _, label in ctrl.leg_log if label.startswith("re-plan")]
    assert len(t_re) == 1 and t_re[0] <= 15.0
    assert np.degrees(np.linalg.norm(X[int(t_re[0]), 10:13])) <= 0.1  # LegTolerances.rate_deg_s
    py = onboard("piecewise", v, mask, x0, xg)
    buf, rc = cg.controller("6dof", ONBOARD["piecewise"], 1 << 8, x0, xg)
    assert rc == 0
    worst = 0.0
    for k, x in enumerate(X[:-1]):
        f_py = np.asarray(py.step(k, k * v.period, x), float)
        f_c = cg.step(buf, k, k * v.period, x, v.n_thrusters)
        worst = max(worst, float(np.max(np.abs(f_py - f_c))))
    assert worst <= TOL_N, f"max |f_py - f_c| = {worst:.3g} N"
    assert py.i == cg.lib.onboard_leg(buf) and py.i >= 2


def test_piecewise_replan_after_the_fdi_isolation_c_matches_python(cg, monkeypatch):
    """The FDI default (thruster 9 not announced; noise, truth errors, Kalman filter): the FDI isolates it a
    few seconds in, the controller is rebuilt with the mask and flown from the state the failure-unaware plan
    left (turned, rotating), nulls the rates and re-plans with the Euler corrections before the translation
    and two return rotations. The rebuilt controller's recorded inputs (the filter's estimates, from the
    rebuild on) replayed into C and Python give the same forces to 1e-9."""
    import testbed.sim as sim

    v = load_vehicle("6dof")
    x0, xg = maneuver(6, "representative")
    built = []  # per controller the sim built: its (k, t, x) inputs

    def recording(vehicle, mask, x_ref, opts, factory=sim.CONTROLLERS["piecewise"]):
        ctrl, log = factory(vehicle, mask, x_ref, opts), []
        built.append((np.asarray(mask, bool).copy(), log))
        step = ctrl.step
        ctrl.step = lambda k, t, x: (log.append((k, t, np.array(x, float))), step(k, t, x))[1]
        return ctrl

    monkeypatch.setitem(sim.CONTROLLERS, "piecewise", recording)
    res = run_sim(SimOptions(controller="piecewise", failed=(9,), duration_s=150.0, noise=True, truth_errors=True,
                             estimator="kf", seed=3, announce=False))
    assert [i["thruster"] for i in res.summary["fdi"]["isolations"]] == [9]
    assert len(built) == 2 and list(np.flatnonzero(built[1][0])) == [8] and 1 <= built[1][1][0][0] <= 15
    py = onboard("piecewise", v, v.mask([9]), x0, xg)
    buf, rc = cg.controller("6dof", ONBOARD["piecewise"], 1 << 8, x0, xg)
    assert rc == 0
    worst = 0.0
    for k, t, x in built[1][1]:
        f_py = np.asarray(py.step(k, t, x), float)
        f_c = cg.step(buf, k, t, x, v.n_thrusters)
        worst = max(worst, float(np.max(np.abs(f_py - f_c))))
    assert worst <= TOL_N, f"max |f_py - f_c| = {worst:.3g} N"
    kinds = [leg.kind.value for leg in py.plan.legs]
    assert any(label.startswith("re-plan") for _, _, label in py.leg_log) and len(kinds) >= 5
    assert kinds[-3:] == ["translate", "rotate", "rotate"] and py.plan.legs[-1].axis == 1
    assert py.i == cg.lib.onboard_leg(buf) == len(kinds) - 1  # through every leg to the hold
