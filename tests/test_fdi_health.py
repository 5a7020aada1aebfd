"""TFR_THRUSTER_HEALTH from the on-board FDI to the ground's MPC mask (issue 15).

Round trip: a HIL run (twin and C firmware) with thruster 9 stuck off at 10 s and nothing announced
(the plant's THR_STATUS.fault_mask stays 0): the satellite's FDI isolates it, the ground receives the
health frame (state FAILED_OFF, confidence >= the FDI's isolation margin threshold, isolation time)
and the MPC solves the very request of that period with thruster 9 masked. Ground side: real signed
frames over loopback UDP into the daemon; a good frame sets the mask and rebuilds the MPC (its bounds
on the failed thruster's pair), malformed and out-of-range ones are counted and change nothing.
Expected values: the dialect (tfr.xml: TFR_THRUSTER_STATE, UINT32_MAX = not isolated), the FDI's
llr threshold (satellite_fw.gnc.fdi.FDIConfig), the issue's 5 s isolation bound.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from groundstation.daemon import ISOLATED_NONE, GroundStation
from protocol.messages import ThrusterState
from satellite_fw.gnc.fdi import FDIConfig
from sim_plant.maneuvers import maneuver
from sim_plant.vehicle import load_vehicle
from testbed.hil import scenario as scn
from testbed.hil.orchestrator import FIRMWARE_BIN, run_hil

LLR = FDIConfig.__dataclass_fields__["llr"].default


def _timeline(out, key):
    with open(out / "timeline.jsonl") as f:
        return [d for d in map(json.loads, f) if d.get("key") == key]


@pytest.mark.parametrize("kind", ["emulated", "firmware"])
def test_health_round_trip_sets_the_mpc_mask_unannounced(kind, tmp_path):
    if kind == "firmware" and not os.access(FIRMWARE_BIN, os.X_OK):
        pytest.fail("C firmware not built: make -C satellite_fw (the set-up builds it)")
    sc = scn.with_overrides(scn.load(None), failed=(9,), failure_time_s=10.0, duration_s=30.0, satellite_kind=kind)
    assert not sc.announce_failures  # the default: the oracle is off
    s = run_hil(sc, tmp_path)
    (ev,) = s["fdi"]["events"]
    assert ev["isolated_as"] == "stuck-off" and ev["first_commanded_s"] >= 10.0
    assert ev["isolated_s"] - ev["first_commanded_s"] <= 5.0
    assert s["fdi"]["false_alarms"] == 0
    plant = json.loads((tmp_path / "plant.json").read_text())
    assert plant["failures"][0]["start_time_s"] == 10.0
    health = [h for h in _timeline(tmp_path, "tfr/gs/health") if h["state"][8] == ThrusterState.FAILED_OFF]
    first = health[0]
    assert first["k"] == round(ev["isolated_s"])  # sent in the period of the isolation
    assert first["confidence"][8] > LLR and first["isolated_s"][8] == ev["isolated_s"]
    assert all(c == 0 for i, c in enumerate(first["confidence"]) if i != 8)
    assert first["mask"] == [9]
    solves = _timeline(tmp_path, "tfr/gs/solver")
    before = [r for r in solves if r["request_k"] < first["k"]]
    after = [r for r in solves if r["request_k"] >= first["k"]]
    assert all(r["mask"] == [] for r in before)  # nothing told the ground before the FDI
    assert after[0]["request_k"] == first["k"] and after[0]["mask"] == [9]  # re-planned at once


@pytest.mark.parametrize("kind", ["emulated", "firmware"])
def test_a_pair_declared_together_reaches_the_mpc_in_one_mask_change(kind, tmp_path):
    """5 + 6 (+z force, opposite x torques: a pure-force pair) failed off from t = 0: the MPC's first
    z firings use both, so the satellite declares them together as the pair hypothesis
    (satellite_fw.gnc.fdi FDI._isolate_pair; C new_bits), and the ground's first health frame with
    either FAILED_OFF has both, and the request of that period is solved with both masked."""
    if kind == "firmware" and not os.access(FIRMWARE_BIN, os.X_OK):
        pytest.fail("C firmware not built: make -C satellite_fw (the set-up builds it)")
    sc = scn.with_overrides(scn.load(None), failed=(5, 6), failure_time_s=0.0, duration_s=20.0, satellite_kind=kind)
    s = run_hil(sc, tmp_path)
    ev = s["fdi"]["events"]
    assert [e["isolated_as"] for e in ev] == ["stuck-off", "stuck-off"]
    assert ev[0]["isolated_s"] == ev[1]["isolated_s"]  # one declaration
    assert s["fdi"]["false_alarms"] == 0
    health = [h for h in _timeline(tmp_path, "tfr/gs/health")
              if ThrusterState.FAILED_OFF in (h["state"][4], h["state"][5])]
    first = health[0]
    assert first["state"][4] == first["state"][5] == ThrusterState.FAILED_OFF and first["mask"] == [5, 6]
    solves = _timeline(tmp_path, "tfr/gs/solver")
    after = [r for r in solves if r["request_k"] >= first["k"]]
    assert after[0]["request_k"] == first["k"] and after[0]["mask"] == [5, 6]
    assert all(r["mask"] in ([], [5, 6]) for r in solves)  # never one of them alone


def _health_msg(n=12, state=None, failed_mask=0, conf=None, iso=None, t_us=20_000_000):
    from protocol.mavlink import dialect

    state = state or [1] * n
    return dialect().MAVLink_tfr_thruster_health_message(
        t_us, 20, [1.0] * 12, [0.0] * 12, [0] * 12, failed_mask, 0, state + [0] * (12 - n), n,
        conf or [0] * 12, iso or [ISOLATED_NONE] * 12)


def test_daemon_mask_from_health_and_bad_frames_counted(signed_link):
    from groundstation.daemon import DaemonProcess

    v = load_vehicle("6dof")
    z, ground, sat = signed_link
    gs = GroundStation(v, maneuver(6)[1])
    proc = DaemonProcess(gs, ground, z, None, "relay", v.period)
    ctrl0 = gs.ctrl
    st = [1] * 12
    bad = [
        _health_msg(state=st[:8] + [7] + st[9:]),                     # no such TFR_THRUSTER_STATE
        _health_msg(state=st[:8] + [0] + st[9:]),                     # UNKNOWN for a used thruster
        _health_msg(failed_mask=1 << 12),                             # thruster 13 of 12
        _health_msg(n=6, state=[1] * 6),                              # a 3DOF frame to a 6DOF ground
        _health_msg(state=st[:8] + [2] + st[9:], iso=[ISOLATED_NONE] * 8 + [25_000] + [ISOLATED_NONE] * 3),
    ]                                                                 # ^ isolated after the frame's time
    for m in bad:
        sat.send(m, 0.0)
    proc.phase(0)
    assert proc.link["bad_frames"] == {"TFR_THRUSTER_HEALTH": 5}
    assert not gs.mask.any() and gs.ctrl is ctrl0  # nothing changed
    good = _health_msg(state=st[:8] + [int(ThrusterState.FAILED_OFF)] + st[9:], failed_mask=1 << 8,
                       conf=[0] * 8 + [75] + [0] * 3, iso=[ISOLATED_NONE] * 8 + [13_000] + [ISOLATED_NONE] * 3)
    sat.send(good, 1.0)
    proc.phase(1)
    assert proc.link["bad_frames"] == {"TFR_THRUSTER_HEALTH": 5}
    assert np.flatnonzero(gs.mask).tolist() == [8] and gs.ctrl is not ctrl0  # rebuilt at once
    pair = next(p for p, (a, b) in enumerate(v.pairs) if 8 in (a, b))
    lo, hi = gs.ctrl.problem.lo[pair], gs.ctrl.problem.hi[pair]
    assert (lo == 0.0) != (hi == 0.0)  # the pair keeps only its healthy side (thesis 6.1)
    on = _health_msg(state=st[:2] + [int(ThrusterState.FAILED_ON)] + st[3:8] + [2] + st[9:], failed_mask=0x104)
    sat.send(on, 2.0)
    proc.phase(2)
    assert gs.stuck_on.tolist() == [i == 2 for i in range(12)] and np.flatnonzero(gs.mask).tolist() == [8]
