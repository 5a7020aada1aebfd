"""HIL pieces without processes: satellite loop (validation, k + c switch, safe mode), estimator,
ground station request handling, scenario files, plant lockstep timeout. Bad input -> clear error."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from groundstation.daemon import GroundStation
from protocol.mavlink import Reject, Rejected
from protocol.messages import Layout, Schedule, ScheduleRequest, encode_schedule
from protocol.messages import Vehicle as WV
from satellite_fw.emulated.loop import Sample, SatelliteConfig, SatelliteLoop
from satellite_fw.gnc.estimator import Estimator
from sim_plant.dynamics import rest_state
from sim_plant.maneuvers import maneuver
from sim_plant.vehicle import load_vehicle
from testbed.hil import scenario as scn

V6 = load_vehicle("6dof")


class _Rx:
    """A verified frame as protocol.mavlink.Received carries it (only .msg is used)."""

    def __init__(self, msg):
        self.msg = msg


def _sample(x):
    return Sample(x[0:3], x[6:10], x[10:13])


def _sched(sid, k_start, u=None, steps=5):
    u = np.zeros((steps, 6)) if u is None else u
    return [_Rx(m) for m in encode_schedule(Schedule(sid, k_start, k_start - 4, 4, u, Layout.PAIRS, WV.SIXDOF))]


def _loop(**kw):
    return SatelliteLoop(V6, SatelliteConfig(update_factor=4, **kw))


def _run(loop, k, frames=(), bad=(), fault=0):
    x = rest_state(6, [0.1, 0.0, 0.0])
    return loop.step(k, float(k), _sample(x), fault, list(frames), list(bad))


def _results(out):
    return [m.result for m in out.messages if m.get_type() == "TFR_SCHEDULE_ACK"]


def test_request_commits_c_periods_and_switch_happens_at_k_plus_c():
    loop = _loop()
    out = _run(loop, 0)
    req = [m for m in out.messages if m.get_type() == "TFR_SCHEDULE_REQUEST"][0]
    assert req.k == 0 and req.update_factor == 4
    for k in range(1, 4):
        _run(loop, k)
    u = np.zeros((5, 6))
    u[:, 0] = 0.01  # pair 1 positive: thruster 1
    out = _run(loop, 4, _sched(1, 4, u))  # arrives at the boundary of k_start: accepted
    assert _results(out) == [0]
    assert out.on_times[0] == pytest.approx(V6.on_times(V6.pairs_to_thrusters(u[0]))[0])
    assert out.mode.name == "MPC"


@pytest.mark.parametrize("case, expect", [
    ("late", 1), ("nan", 4), ("range", 11), ("failed", 6), ("stale", 13), ("duplicate", 12)],
    ids=lambda x: str(x))
def test_schedule_rejections_are_nacked_and_counted(case, expect):
    loop = _loop()
    for k in range(0, 4):
        _run(loop, k, fault=1 << 8 if case == "failed" else 0)  # thruster 9 known failed
    _run(loop, 4, _sched(7, 8))  # accepted, id 7
    u = np.zeros((5, 6))
    frames = {"late": _sched(8, 4), "stale": _sched(6, 12), "duplicate": _sched(7, 8)}.get(case)
    if case == "nan":
        u[1, 2] = math.nan
    elif case == "range":
        u[0, 0] = 1.0
    elif case == "failed":
        u[0, 2] = -0.01  # pair 3 negative = thruster 9
    if frames is None:
        frames = _sched(8, 12, u) if case != "nan" else [_Rx(m) for m in encode_schedule(
            Schedule(8, 12, 8, 4, np.zeros((5, 6)), Layout.PAIRS, WV.SIXDOF))]
        if case == "nan":
            frames[0].msg.u[6 + 2] = math.nan
    out = _run(loop, 5, frames, fault=1 << 8 if case == "failed" else 0)
    assert _results(out) == [expect]
    assert loop.buffer.rejected_total == 1


def test_unsigned_schedule_frame_is_nacked():
    loop = _loop()
    out = _run(loop, 0, bad=[Rejected(Reject.UNSIGNED, 43702, "unsigned")])
    assert _results(out) == [7] and loop.buffer.counts == {"UNSIGNED": 1}


def test_link_loss_runs_out_schedule_then_safe_mode_then_back():
    loop = _loop(link_timeout_s=3.0)
    _run(loop, 0, [_Rx(m.msg) for m in _sched(1, 4)][:1])  # hears the ground
    for k in range(1, 4):
        _run(loop, k)
    _run(loop, 4, _sched(2, 4))
    modes = [_run(loop, k).mode.name for k in range(5, 16)]  # silence: link lost after 3 s
    assert modes[:7] == ["MPC"] * 7  # schedule flown out (hold 2 c = 8 periods from k_start 4)
    assert "SAFE_FALLBACK" in modes and loop.stats["safe_entries"] == 1
    out = _run(loop, 16, _sched(3, 20))  # link back: request at 16 commits null thrust
    assert out.mode.name == "IDLE"
    for k in range(17, 20):
        _run(loop, k)
    assert _run(loop, 20).mode.name == "MPC"


def test_estimator_velocity_converges_from_positions():
    est = Estimator(V6)
    x = rest_state(6, [0.0, 0.0, 0.0])
    for k in range(30):
        x = x.copy()
        x[0:3] = np.array([0.001, -0.002, 0.0005]) * k
        est.step(np.zeros(12) if k else None, np.zeros(12, bool), x[0:3], x[6:10], x[10:13])
    assert np.allclose(est.x[3:6], [0.001, -0.002, 0.0005], atol=2e-5)


def test_ground_refuses_nan_request_and_answers_valid_one():
    v = load_vehicle("3dof")
    gs = GroundStation(v, maneuver(3)[1])
    m = ScheduleRequest(0, 0, WV.THREEDOF, np.array([0, 0, 0, 0, 0, 0.0]), np.zeros((2, 6))).to_message()
    m.x[1] = math.nan
    with pytest.raises(ValueError, match="non-finite"):
        ScheduleRequest.from_message(m)
    req = ScheduleRequest(0, 0, WV.THREEDOF, np.zeros(6), np.zeros((2, 6)), failure_mask=1 << 4)
    out = gs.handle_request(req, 0.0)
    assert out.schedule.k_start == 2 and out.schedule.schedule_id == 1 and out.mask == [5]
    assert np.all(out.schedule.u[:, 1] >= 0)  # thruster 5 = pair 2 negative side: never commanded
    assert gs.ctrl.records[-1].result.bound_excess <= 1e-12  # by the solver itself, before any clip
    assert gs.handle_request(req, 0.0) is None  # same request twice: answered once
    with pytest.raises(ValueError, match="commits 3 periods"):
        gs.handle_request(replace(req, k=4, on_time_s=np.zeros((3, 6))), 4.0)


@pytest.mark.parametrize("cmd", [
    ("params", {"Q": [1.0, 2.0]}), ("params", {"margin_s": "abc"}), ("params", {"attitude_error": "cos"}),
    ("params", {"horizon": 0}), ("target", np.full(6, math.nan)), ("target", np.zeros(4))],
    ids=["Q-shape", "margin-type", "attitude-error", "horizon", "target-nan", "target-shape"])
def test_refused_command_leaves_the_ground_station_as_it_was(cmd):
    """Issue 11 item 2: a refused set_params / set_target stored its bad value first, and the next
    failure-mask change rebuilt the MPC from it: every request failed. Build, check, then swap."""
    v = load_vehicle("3dof")
    gs = GroundStation(v, maneuver(3)[1])
    cfg, x_ref, ctrl = gs.cfg, gs.x_ref.copy(), gs.ctrl
    what, val = cmd
    with pytest.raises(ValueError):
        gs.set_params(val) if what == "params" else gs.set_target(val)
    assert gs.cfg == cfg and np.array_equal(gs.x_ref, x_ref) and gs.ctrl is ctrl
    req = ScheduleRequest(0, 0, WV.THREEDOF, np.zeros(6), np.zeros((2, 6)), failure_mask=1 << 4)
    out = gs.handle_request(req, 0.0)  # a new failure mask: the MPC is rebuilt from the kept settings
    assert out is not None and out.mask == [5] and np.all(np.isfinite(out.schedule.u))
    gs.set_params({"margin_s": 0.25})  # a good command still applies
    assert gs.cfg.margin_s == 0.25 and gs.deadline_s == pytest.approx(2 * v.period - 0.25)


def test_ground_counts_frames_that_do_not_decode_and_keeps_running(signed_link):
    """Issue 11 item 3: an ack with an unknown result code raised in ScheduleAck.from_message outside
    any guard and the daemon exited. Every frame is decoded inside the counted-rejection path: real
    signed frames over loopback UDP, a real Zenoh session."""
    from groundstation.daemon import DaemonProcess
    from protocol.messages import ScheduleAck, ScheduleResult, StateEstimate

    v = load_vehicle("3dof")
    z, ground, sat = signed_link
    proc = DaemonProcess(GroundStation(v, maneuver(3)[1]), ground, z, None, "relay", v.period)
    bad_ack = ScheduleAck(0, 1, 2, 0, ScheduleResult.ACCEPTED).to_message()
    bad_ack.result = 99  # no such TFR_SCHEDULE_RESULT
    bad_state = StateEstimate(0, 0, WV.THREEDOF, np.zeros(6)).to_message()
    bad_state.vehicle = 7  # no such TFR_VEHICLE
    for m in (bad_ack, bad_state, ScheduleAck(0, 1, 2, 0, ScheduleResult.LATE).to_message()):
        sat.send(m, 0.0)
    proc.phase(0)  # used to raise ValueError: 99 is not a valid ScheduleResult
    assert proc.link["bad_frames"] == {"TFR_SCHEDULE_ACK": 1, "TFR_STATE_ESTIMATE": 1}
    assert proc.link["acks"] == {"LATE": 1} and proc.link["received"] == 3


def test_solver_status_goes_to_the_wire_from_the_status_enum():
    """Issue 11 item 13: the status was mapped by string, so "infeasible" and "line search failed"
    went out as NUMERICAL_ERROR and TFR_SOLVER_INFEASIBLE was never sent. Every SQPStatus member
    has its TFR_SOLVER_STATUS (tfr.xml)."""
    from groundstation.daemon import WIRE_STATUS, wire_status
    from groundstation.mpc.sqp import SQPStatus
    from protocol.messages import SolverStatus as W

    assert set(WIRE_STATUS) == set(SQPStatus)
    expect = {SQPStatus.CONVERGED: W.OPTIMAL, SQPStatus.MAX_ITER: W.MAX_ITER, SQPStatus.DEADLINE: W.DEADLINE,
              SQPStatus.INFEASIBLE: W.INFEASIBLE, SQPStatus.LINE_SEARCH_FAILED: W.NUMERICAL_ERROR}
    assert {s: wire_status(s, 0.0, 1e-6) for s in SQPStatus} == expect
    assert wire_status(SQPStatus.CONVERGED, 2e-3, 1e-6) is W.INFEASIBLE  # residual above 1e3 feas_tol
    assert wire_status(SQPStatus.MAX_ITER, 2e-3, 1e-6) is W.MAX_ITER


def test_update_factor_comes_from_the_vehicle_description(tmp_path):
    """Issue 11 item 10: c was written in eight places. A vehicle TOML with mpc_update_factor = 3: the MPC,
    the ground station and the satellite twin all use c = 3."""
    from groundstation.mpc.problem import MPCProblem
    from sim_plant.vehicle import VEHICLE_DIR

    p = tmp_path / "v.toml"
    text = (VEHICLE_DIR / "sphere_3dof.toml").read_text()
    p.write_text(text.replace("mpc_update_factor = 2", "mpc_update_factor = 3"))
    v = load_vehicle(p)
    assert v.update_factor == 3 and load_vehicle("3dof").update_factor == 2 and V6.update_factor == 4
    assert MPCProblem.thesis(v).update_factor == 3
    assert GroundStation(v, maneuver(3)[1]).c == 3
    assert SatelliteLoop(v).c == 3 and SatelliteLoop(V6).c == 4


def test_scenario_errors_are_clear(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('vehicle = "6dof"\nduraton_s = 3\n')
    with pytest.raises(ValueError, match="unknown keys.*duraton_s"):
        scn.load(p)
    p.write_text('[clock]\nmode = "fast"\n')
    with pytest.raises(ValueError, match=r"\[clock\] mode = .fast.: must be one of lockstep, paced, realtime"):
        scn.load(p)
    with pytest.raises(ValueError, match="not found"):
        scn.load(tmp_path / "missing.toml")


def test_embedded_default_is_the_spec_default():
    """Issue 7 / SPEC 6a: the embedded default is the 6DOF representative maneuver with
    thruster 9 failed under MPC in lockstep; `load(None)` reads the packaged file."""
    d = scn.load(None)
    assert d.source == str(scn.DEFAULT_PATH)
    assert (d.vehicle, d.maneuver, d.controller.name, d.clock.mode) == ("6dof", "representative", "mpc", "lockstep")
    assert [(f.thruster, f.mode, f.start_time_s) for f in d.failures] == [(9, "stuck-off", 0.0)]


def test_default_and_every_scenario_are_realistic_and_ideal_turns_both_off():
    """Issue 13: the embedded default and every shipped scenario fly with noise and truth errors;
    `--ideal` (scenario.ideal) turns both off."""
    for sc in [scn.load(None), *(scn.load(p) for p in sorted(scn.SCENARIO_DIR.glob("*.toml")))]:
        assert sc.noise and sc.truth_errors, sc.name
        i = scn.ideal(sc)
        assert not i.noise and not i.truth_errors and i.vehicle == sc.vehicle and i.failures == sc.failures


def test_run_ideal_with_noise_is_a_clear_error():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "testbed.cli", "run", "--ideal", "--noise", "--json"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--ideal turns sensor noise and truth errors off" in r.stderr
    assert "Traceback" not in r.stderr


def test_plant_lockstep_timeout_is_a_clear_error():
    from sim_plant.process import LockstepTimeout, PlantProcess, PlantProcessConfig

    p = PlantProcess(PlantProcessConfig(duration_s=3.0, cmd_timeout_s=0.3))
    try:
        with pytest.raises(LockstepTimeout, match="no satellite opened the CAN pty"):
            p.wait_open(0.2)
        p.can.is_open = True  # pretend a peer opened the channel but never answers
        with pytest.raises(LockstepTimeout, match="no complete thruster command for period 0"):
            p.run()
    finally:
        p.close()
