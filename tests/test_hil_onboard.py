"""The thesis's hardware experiments in the HIL loop (issue 14): the on-board controllers fly on the
satellite (the C firmware and its Python twin), the ground commands them over signed MAVLink.

Expected values and their sources: the offline loop `tfr-hil sim` with the same controller (the same
Python flight software on the truth state; completion within 10 %, thesis hardware 90 s / 2.5 %, Table 6.3);
thesis Figs 6-11 / 6-12 (3DOF PD + mixing matrix completes without a failure, not with thruster 5 failed);
the twin flown in the same test (lockstep runs are deterministic: truth bit-identical). Noise-free
(the scenario default at the time of writing). tests/conftest.py checks no child survives.
"""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from testbed.hil import scenario as scn
from testbed.hil.orchestrator import FIRMWARE_BIN, run_hil
from testbed.sim import SimOptions, run_sim

pytestmark = pytest.mark.skipif(not os.access(FIRMWARE_BIN, os.X_OK),
                                reason="C firmware not built: make -C satellite_fw")


def _sc(**kw):
    sat = kw.pop("satellite", "firmware")
    # noise-free, as the offline references; the failure announced (the oracle: the ground commands the
    # mask the on-board controller is built for, as offline)
    sc = replace(scn.with_overrides(scn.ideal(scn.load(None)), **kw), announce_failures=True)
    return replace(sc, satellite=replace(sc.satellite, kind=sat))


def test_piecewise_flies_on_board_as_offline_never_commanding_the_failed_thruster(tmp_path):
    sc = _sc(controller="piecewise", failed=(9,), duration_s=300.0)
    fw = run_hil(sc, tmp_path / "fw")
    em = run_hil(replace(sc, satellite=replace(sc.satellite, kind="emulated")), tmp_path / "em")
    ref = run_sim(SimOptions(controller="piecewise", failed=(9,), duration_s=300.0)).summary
    assert ref["completed"] and fw["completed"], (ref, fw)
    assert abs(fw["completion_time_s"] - ref["completion_time_s"]) <= 0.10 * ref["completion_time_s"]
    # never commanded: the allocator's raw output before any masking, and the on-times on the CAN wire
    assert fw["failed_thruster_commands"] == {"controller_raw_periods": 0, "wire_on_time_s": 0.0}
    sat = json.loads((tmp_path / "fw" / "satellite.json").read_text())
    assert sat["stats"]["local_periods"] >= 290 and sat["stats"]["commands_refused"] == 0
    assert sat["firmware"]["compute_us"]["controller"] == "piecewise"
    Xf, Xe = (np.load(tmp_path / d / "truth.npz")["X"] for d in ("fw", "em"))
    assert em["completed"] and np.array_equal(Xf, Xe)  # lockstep: twin and firmware bit for bit
    assert (tmp_path / "fw" / "thrusters.png").stat().st_size > 0  # the Fig. 6-9 raster of the run


def test_3dof_pd_mix_completes_without_failure_and_not_with_thruster_5(tmp_path):
    ok = run_hil(_sc(vehicle="3dof", controller="pd-mix", failed=()), tmp_path / "none")
    em = run_hil(_sc(vehicle="3dof", controller="pd-mix", failed=(), satellite="emulated"), tmp_path / "none_em")
    bad = run_hil(_sc(vehicle="3dof", controller="pd-mix", failed=(5,)), tmp_path / "thr5")
    assert ok["completed"] and em["completed"] and not bad["completed"], (ok, bad)  # thesis Figs 6-11, 6-12
    assert ok["controller"] == "pd-mix" and ok["satellite"] == "firmware"
    X = [np.load(tmp_path / d / "truth.npz")["X"] for d in ("none", "none_em")]
    assert np.array_equal(X[0], X[1])
    # the mixing matrix is failure-unaware: its raw output does ask for thruster 5; the wire never carries it
    assert bad["failed_thruster_commands"]["controller_raw_periods"] > 0
    assert bad["failed_thruster_commands"]["wire_on_time_s"] == 0.0


def _acks(out_dir) -> list[dict]:
    return [r for r in map(json.loads, (out_dir / "timeline.jsonl").read_text().splitlines())
            if r.get("key") == "tfr/gs/command"]


def test_commanded_safe_mode_holds_the_pose_and_hands_back_to_the_mpc(tmp_path):
    """scenarios/commanded_safe.toml: safe mode commanded at 20 s (TFR_CONTROLLER_SAFE), the MPC at
    40 s. The ground sends each switch at the phase it is due (k = 20, 40); the relay forwards it at its
    next phase, so the satellite applies it at k + 2 (22, 42) and acks it. It flies its fallback safe
    mode in between (every period between the two acks is a safe period, no ground schedule) and holds
    its pose: at the hand-back it is inside the SPEC 5 band's position (0.05 m) and speed (0.005 m/s)
    tolerances of the pose at entry. The MPC then completes the maneuver. Firmware and twin fly the
    same lockstep run bit for bit."""
    sc = scn.ideal(scn.load(Path(__file__).parents[1] / "scenarios" / "commanded_safe.toml"))
    X = {}
    for sat in ("firmware", "emulated"):
        res = run_hil(replace(sc, satellite=replace(sc.satellite, kind=sat)), tmp_path / sat)
        acks = _acks(tmp_path / sat)
        assert [(a["controller"], a["result"], a["k_apply"]) for a in acks] == [("SAFE", "ACCEPTED", 22),
                                                                              ("MPC", "ACCEPTED", 42)]
        st = json.loads((tmp_path / sat / "satellite.json").read_text())["stats"]
        assert st["safe_entries"] == 1 and st["safe_periods"] == 20 and st["commands_refused"] == 0
        X[sat] = np.load(tmp_path / sat / "truth.npz")["X"]
        assert np.linalg.norm(X[sat][42, 0:3] - X[sat][22, 0:3]) <= 0.05
        assert np.linalg.norm(X[sat][42, 3:6]) <= 0.005
        assert res["completed"], res
    assert np.array_equal(X["firmware"], X["emulated"])


def test_mpc_to_piecewise_switch_keeps_control(tmp_path):
    """Issue 14: the ground MPC flies, at 20 s a scenario event selects the on-board piecewise planner
    (scenarios/mpc_to_piecewise.toml, noise and truth errors on, as every scenario). The satellite
    applies it at period 22 (the ground sends it at its phase 20, the relay forwards it at phase 21)
    and flies it to the end with no safe-mode entry; the firmware never opens thruster 9 on its raw
    command once switched, and the vehicle does not tumble: after the switch its truth rate stays
    below the FDI's 30 deg/s rotation limit (satellite_fw.gnc.fdi.FDIConfig.rate_limit). And it
    completes (SPEC 5, on the truth): the planner nulls the rates and the brakable speed, re-plans with
    the Euler corrections before the translation and returns by two rotations (on 62bd4af it ended
    0.054 m off; flown to 600 s it still drifts out of the band after ~500 s, the README says so)."""
    from satellite_fw.gnc.fdi import FDIConfig

    root = Path(__file__).resolve().parents[1]
    sc = scn.load(root / "scenarios" / "mpc_to_piecewise.toml")
    assert sc.noise and sc.truth_errors
    s = run_hil(replace(sc, satellite=replace(sc.satellite, kind="firmware")), tmp_path / "fw")
    assert s["engage_period"] == 22, s
    assert s["failed_thruster_commands"]["controller_raw_periods"] == 0
    st = json.loads((tmp_path / "fw" / "satellite.json").read_text())["stats"]
    assert st["safe_entries"] == 0 and st["safe_periods"] == 0
    X = np.load(tmp_path / "fw" / "truth.npz")["X"]
    assert np.linalg.norm(X[22:, 10:13], axis=1).max() < FDIConfig.rate_limit  # the class default [rad/s]
    assert s["completed"], (s["final_position_error_m"], s["final_attitude_error_deg"])
