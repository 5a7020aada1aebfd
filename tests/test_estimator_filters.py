"""The on-board estimator (satellite_fw/gnc/estimator.py, attitude_filter.py) and its C port.

* C and Python agree to 1e-9 on the same recorded inputs (a noisy closed loop with truth errors,
  a failed thruster, periods without a global fix), 6DOF MEKF and 3DOF planar filter.
* The filter's statistics on the plant's metrology (vehicle TOML noise): the normalised estimation
  error squared of the attitude stays near its dimension (chi-square, analytic covariance), and the
  hold accuracy meets issue 13 (attitude <= 0.5 deg, rate <= 0.05 deg/s, position <= 3 mm RMS).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from satellite_fw.gnc.estimator import Estimator
from satellite_fw.gnc.registry import pd_active_set
from sim_plant.dynamics import qconj, qmul
from sim_plant.maneuvers import maneuver
from sim_plant.plant import Plant, PlantConfig
from sim_plant.thrusters import ThrusterFailure
from sim_plant.vehicle import load_vehicle
from testbed.metrics import estimate_rms

ROOT = Path(__file__).resolve().parents[1]
REPLAY = ROOT / "satellite_fw" / "build" / "est_replay"


def _fly(vehicle: str, seed: int, periods: int, failed=(), no_fix_every: int = 0, hold: bool = False):
    """PD (active-set allocation) on the Python estimate; returns the inputs per period, the
    estimates, truth and the estimator. ``hold``: start at the goal (the hold of issue 13)."""
    v = load_vehicle(vehicle)
    x0, x_ref = maneuver(v.dof, "representative")
    if hold:
        x0 = x_ref.copy()
    plant = Plant(v, x0, PlantConfig(seed=seed, noise=True, truth_errors=True))
    for t in failed:
        plant.inject(ThrusterFailure(t))
    mask = v.mask(list(failed))
    ctrl = pd_active_set(v, mask, x_ref, None)
    est = Estimator(v)
    m = plant.measure()
    rows, xs, X, NEES, D = [], [], [], [], []
    on_prev = None
    for k in range(periods + 1):
        fix = m.fix and not (no_fix_every and k % no_fix_every == no_fix_every - 1)
        rows.append((on_prev, mask.copy(), m, fix))
        x = est.step(on_prev, mask, m.position, m.attitude, m.rate, m.gyro, fix)
        xs.append(x.copy())
        D.append(est.disturbance)
        X.append(plant.x.copy())
        NEES.append(_attitude_nees(v, est, plant.x))
        if k == periods:
            break
        on = v.on_times(np.where(mask, 0.0, np.asarray(ctrl.step(k, plant.t, x), float)))
        res = plant.step(on)
        on_prev, m = res.on_times, res.measurement
    return v, rows, np.array(xs), np.array(X), np.array(NEES), np.array(D)


def _attitude_nees(v, est, x_true) -> float:
    """e^T P_aa^-1 e of the attitude error e (body frame; 3DOF: theta error)."""
    a = est.att_kf
    if v.dof == 6:
        qe = qmul(x_true[6:10], qconj(a.q))
        e = 2 * np.sign(qe[3]) * qe[:3]
        return float(e @ np.linalg.solve(a.P[:3, :3], e))
    e = (x_true[4] - a.th + np.pi) % (2 * np.pi) - np.pi
    return float(e * e / a.P[0, 0])


def _replay_input(v, rows) -> str:
    lines = [v.name]
    for on_prev, mask, m, fix in rows:
        on = np.zeros(v.n_thrusters) if on_prev is None else on_prev
        bits = sum(1 << i for i in np.flatnonzero(mask))
        g = np.zeros((m.gyro.shape[0], 3))
        g[:, : m.gyro.shape[1]] = m.gyro
        pos = np.zeros(3)
        pos[: m.position.size] = m.position
        att = np.zeros(4)
        att[: m.attitude.size] = m.attitude
        rate = np.zeros(3)
        rate[: m.rate.size] = m.rate
        vals = [int(on_prev is not None), *on, bits, g.shape[0], *g.ravel(), int(not fix), *pos, *att, *rate]
        lines.append(" ".join(repr(float(x)) if isinstance(x, float | np.floating) else str(x) for x in vals))
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def replay_bin() -> Path:
    subprocess.run(["make", "-s", "-C", str(ROOT / "satellite_fw"), "build/est_replay"], check=True)
    return REPLAY


@pytest.mark.parametrize("vehicle,failed", [("6dof", (9,)), ("3dof", (5,))])
def test_c_port_agrees_with_python_reference(replay_bin, vehicle, failed):
    v, rows, xs, _, _, ds = _fly(vehicle, seed=3, periods=120, failed=failed, no_fix_every=7)
    out = subprocess.run([str(replay_bin)], input=_replay_input(v, rows), capture_output=True, text=True,
                         check=True).stdout
    xc = np.array([[float(s) for s in line.split()] for line in out.splitlines()])
    ref = np.hstack([xs, ds])  # the state, then the disturbance estimate (est_replay's columns)
    assert xc.shape == ref.shape
    assert np.max(np.abs(xc - ref)) <= 1e-9, np.max(np.abs(xc - ref), axis=0)
    # the inputs were not trivial: the estimate moved and some periods had no fix
    assert np.ptp(xs[:, 0]) > 0.01 and sum(not r[3] for r in rows) >= 10


def test_c_replay_refuses_unknown_vehicle(replay_bin):
    res = subprocess.run([str(replay_bin)], input="4dof\n", capture_output=True, text=True)
    assert res.returncode == 2 and "unknown vehicle 4dof" in res.stderr


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hold_accuracy_meets_issue_13(seed):
    """6DOF hold at the goal, TOML noise and truth errors: RMS over the last 30 s of 150 s."""
    v, _, xs, X, _, _ = _fly("6dof", seed=seed, periods=150, hold=True)
    t = np.arange(len(X)) * v.period
    rms = estimate_rms(6, t, X, xs)
    assert rms["attitude_deg"] <= 0.5 and rms["rate_deg_s"] <= 0.05 and rms["position_m"] <= 3e-3, rms


@pytest.mark.parametrize("vehicle", ["6dof", "3dof"])
def test_attitude_nees_is_consistent(vehicle):
    """Average NEES over a 200 s hold, 3 seeds: for a consistent filter E[NEES] = n (3 or 1).
    Bound: 3 x 200 (correlated) samples, so a loose 0.5 n .. 2 n band (a 10x overconfident
    or 10x pessimistic covariance falls outside it)."""
    n = 3 if vehicle == "6dof" else 1
    nees = np.concatenate([_fly(vehicle, seed=s, periods=200, hold=True)[4][20:] for s in range(3)])
    assert 0.5 * n <= nees.mean() <= 2.0 * n, nees.mean()


def test_sim_summary_carries_noise_truth_errors_seed_and_estimate_rms():
    from testbed.sim import SimOptions, run_sim

    s = run_sim(SimOptions(controller="pd-mix", duration_s=40.0, seed=4, noise=True, truth_errors=True,
                           estimator="kf")).summary
    assert (s["noise"], s["truth_errors"], s["seed"]) == (True, True, 4)
    e = s["estimate_rms"]
    assert 0 < e["position_m"] < 0.01 and 0 < e["attitude_deg"] < 2 and 0 < e["rate_deg_s"] < 0.2
    ideal = run_sim(SimOptions(controller="pd-mix", duration_s=40.0, estimator="kf")).summary["estimate_rms"]
    assert ideal["attitude_deg"] < 0.05 * e["attitude_deg"]  # noise-free metrology: (nearly) exact
