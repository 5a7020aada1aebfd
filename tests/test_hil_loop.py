"""Loopback HIL: plant, link relay, emulated satellite and ground MPC as separate processes (lockstep/paced).

Expected values cite their source: the offline loop run in the test (`tfr-hil sim` semantics,
testbed.sim.run_sim) for the same scenario and delay, SPEC sect. 5 for "completed".
Every run writes to tmp_path; tests/conftest.py checks that no child process survives a test.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from testbed.hil import scenario as scn
from testbed.hil.orchestrator import HilError, run_hil
from testbed.hil.scenario import ClockSpec, EventSpec, FailureSpec
from testbed.sim import SimOptions, run_sim

# 6DOF representative, thruster 9 failed, MPC, lockstep; noise-free (as the offline references here);
# the failure announced by the plant (the oracle, as the offline references' default: these tests are
# about the loop, not the FDI; tests/test_fdi_health.py flies it unannounced)
SIX = replace(scn.ideal(scn.load(None)), announce_failures=True)
THREE = replace(SIX, name="3dof-thr5", vehicle="3dof", duration_s=80.0, failures=(FailureSpec(5),))


def _timeline(out, key):
    with open(out / "timeline.jsonl") as f:
        return [d for d in map(json.loads, f) if d["key"] == key]


@pytest.fixture(scope="module")
def six_hil(tmp_path_factory):
    out = tmp_path_factory.mktemp("six")
    return run_hil(SIX, out), out


def test_6dof_thr9_mpc_full_loop_matches_offline(six_hil):
    """c = 4 real periods of delay (request at k, schedule applied at k + 4) vs the offline loop
    for the same scenario: `tfr-hil sim --delay-periods 4 --estimator kf` (same MPC, the same
    Kalman filter on the plant's measurements; the HIL adds only the CAN quantisation and the
    real processes and link). Issue 7: completion time within 10 %."""
    s, out = six_hil
    off_res = run_sim(SimOptions(vehicle="6dof", controller="mpc", failed=(9,), duration_s=SIX.duration_s,
                                 delay_periods=4, estimator="kf"))
    off = off_res.summary
    plans = _timeline(out, "tfr/gs/plan")
    assert plans and all(p["k_start"] - p["request_k"] == 4 for p in plans)
    assert s["schedules_rejected"] == 0 and s["solver"]["solves"] == len(plans)
    assert s["real_time_factor"] > 1.0
    # Same path to within 15 cm mid-maneuver (the nonlinear MPC solved from a CAN-quantised KF
    # estimate lands in nearby local optima) and the same end state to 1 cm.
    tr = np.load(out / "truth.npz")
    offX = off_res.X
    assert np.max(np.abs(tr["X"][:, 0:3] - offX[:, 0:3])) < 0.15
    assert np.linalg.norm(tr["X"][-1, 0:3] - offX[-1, 0:3]) < 0.01
    assert off["completed"], off
    assert s["completed"], s
    assert abs(s["completion_time_s"] - off["completion_time_s"]) <= 0.1 * off["completion_time_s"]


@pytest.mark.parametrize("prediction", [True, False], ids=["prediction", "no-prediction"])
def test_3dof_thesis_experiment_needs_prediction(tmp_path, prediction):
    """Thesis 6.2: 2 periods of delay, 3DOF thruster 5 (thesis "thruster 9"): completes only with
    the prediction step (digest 6a: without it the loop fails)."""
    sc = replace(THREE, controller=replace(THREE.controller, prediction=prediction))
    s = run_hil(sc, tmp_path)
    assert all(p["k_start"] - p["request_k"] == 2 for p in _timeline(tmp_path, "tfr/gs/plan"))
    assert s["completed"] is prediction, s


def test_lockstep_and_paced_give_the_same_trajectory(tmp_path):
    """Same scenario and seed, lockstep vs paced x2 (every reply meets its deadline): identical
    truth to 1e-9 (the physics never sees wall time)."""
    sc = replace(SIX, duration_s=24.0)
    run_hil(sc, tmp_path / "lock")
    b = run_hil(replace(sc, clock=ClockSpec("paced", 2.0)), tmp_path / "paced")
    assert b["watchdog_trips"] == 0 and b["solver"]["deadline_misses"] == 0
    Xa, Xb = np.load(tmp_path / "lock" / "truth.npz")["X"], np.load(tmp_path / "paced" / "truth.npz")["X"]
    assert Xa.shape == Xb.shape
    assert np.max(np.abs(Xa - Xb)) < 1e-9


def test_link_outage_safe_mode_and_recovery(tmp_path):
    """10 s radio outage mid-maneuver: schedule runs out, safe mode (PD + active set), MPC again, completes."""
    sc = replace(SIX, duration_s=110.0, link={**SIX.link, "outages": [[20.0, 30.0]]})
    s = run_hil(sc, tmp_path)
    st = s["satellite_stats"]
    assert st["link_lost_events"] >= 1 and st["safe_entries"] >= 1 and st["safe_periods"] > 0
    assert s["link"]["lost"] > 0
    ev = [json.loads(x) for x in (tmp_path / "satellite_events.jsonl").read_text().splitlines()]
    t_safe = min(e["t"] for e in ev if e["type"] == "safe-mode")
    t_back = min(e["t"] for e in ev if e["type"] == "mode" and e["mode"] == "MPC" and e["t"] > t_safe)
    assert 20.0 < t_safe < 34.0 and t_back > 30.0
    assert s["completed"], s


def test_ground_station_killed_and_restarted(tmp_path):
    """SIGKILL of the ground process at 20 s, restarted 10 s later: the satellite runs out its
    schedule, holds in safe mode; the new daemon resumes with the next request it receives."""
    sc = replace(SIX, duration_s=110.0, events=(EventSpec("kill-ground", 20.0, restart=True, down_s=10.0),))
    s = run_hil(sc, tmp_path)
    solves = _timeline(tmp_path, "tfr/gs/solver")
    ks = [d["request_k"] for d in solves]
    assert ks == sorted(ks) and any(k >= 32 for k in ks)  # answers again after the restart
    assert "resumed after request" in (tmp_path / "logs" / "ground.log").read_text()
    # executed at their sim times (issue 11 item 11: the plant announces them and holds the clock)
    assert [(e["type"], e["t"]) for e in s["events"] if e["type"].startswith("orchestrator:")] == [
        ("orchestrator:kill-ground", 20.0), ("orchestrator:restart-ground", 30.0)]
    assert s["satellite_stats"]["safe_entries"] >= 1
    assert s["completed"], s


def test_lossy_jittery_link(tmp_path):
    """30 % loss each way, 0.5 s (1 sigma) jitter: documented outcome = completes later
    (lost schedules are covered by the previous plan, then null thrust until the next one)."""
    sc = replace(SIX, duration_s=120.0, link={**SIX.link, "loss": 0.3, "jitter_s": 0.5})
    s = run_hil(sc, tmp_path)
    assert s["link"]["lost"] > 0.2 * s["link"]["sent"]
    assert s["completed"], s


def test_forged_unsigned_schedule_is_rejected(tmp_path):
    sc = replace(SIX, duration_s=30.0, events=(EventSpec("forge-schedule", 10.0),))
    s = run_hil(sc, tmp_path)
    assert s["schedule_verdicts"].get("UNSIGNED", 0) >= 1
    assert s["schedules_rejected"] >= 1
    acks = _timeline(tmp_path, "tfr/gs/ack")
    assert any(a["result"] == "UNSIGNED" for a in acks)  # the nack reached the ground
    assert s["max_rate_deg_s"] < 10.0  # the full-thrust forgery never flew


def test_failure_scheduled_at_10_s_starts_at_10_s_and_reaches_mpc_within_one_request_cycle(tmp_path):
    """Issue 11 item 11: scenarios/inject_midrun.toml schedules thruster 9 at 10.0 s; the orchestrator
    fired it off the recorder's lagging sim time and it started at 11.0 s. The plant (clock owner)
    executes it: it starts at exactly 10.0 s."""
    sc = scn.load(scn.SCENARIO_DIR / "inject_midrun.toml")
    assert [(e.type, e.at_s, e.thruster) for e in sc.events] == [("inject", 10.0, 9)]
    sc = replace(sc, duration_s=40.0, announce_failures=True)  # THR_STATUS reports it (the oracle)
    s = run_hil(sc, tmp_path)
    inj = [e for e in _timeline(tmp_path, "tfr/plant/event") if e["type"] == "inject"]
    assert len(inj) == 1
    t_f = inj[0]["start_time_s"]
    assert t_f == 10.0 and inj[0]["t"] == 10.0  # injected at the start of the period containing 10.0 s
    plant = json.loads((tmp_path / "plant.json").read_text())
    assert plant["failures"] == [{"thruster": 9, "mode": "stuck-off", "start_time_s": 10.0}]
    masks = {round(d["t"], 6): d["fault_mask"] for d in _timeline(tmp_path, "tfr/plant/truth")}
    assert masks[10.0] == 1 << 8 and masks[9.0] == 0  # THR_STATUS reports it from period 10 on
    first = min(d["request_k"] for d in _timeline(tmp_path, "tfr/gs/solver") if 9 in d["mask"])
    assert t_f <= first <= np.ceil(t_f) + 4  # within one request cycle (c = 4 periods)
    assert s["failed"] == [9]


def test_firmware_satellite_gives_a_clear_error_when_not_built(tmp_path, monkeypatch):
    from testbed.hil import orchestrator

    monkeypatch.setattr(orchestrator, "FIRMWARE_BIN", tmp_path / "missing" / "tfr_fw")
    with pytest.raises(HilError, match="C firmware"):
        run_hil(replace(SIX, satellite=replace(SIX.satellite, kind="firmware")), tmp_path)


def test_ground_dying_unplanned_fails_the_run(tmp_path):
    """Issue 11 item 3: the orchestrator did not watch the ground process, so a run whose ground
    daemon died went on and exited 0. A death no scenario event planned is a HilError (exit 3)."""
    import os
    import signal
    import threading
    import time

    def kill_ground_once_it_answers():
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end:
            tl = tmp_path / "timeline.jsonl"
            if (tmp_path / "ground.ready").exists() and tl.exists() and '"tfr/gs/solver"' in tl.read_text():
                os.kill(json.loads((tmp_path / "ground.ready").read_text())["pid"], signal.SIGKILL)
                return
            time.sleep(0.05)

    th = threading.Thread(target=kill_ground_once_it_answers, daemon=True)
    th.start()
    with pytest.raises(HilError, match="ground exited unexpectedly"):
        run_hil(replace(SIX, duration_s=60.0), tmp_path)
    th.join(5)
