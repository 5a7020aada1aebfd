"""Ground commands on the Python twin's loop (satellite_fw/emulated/commands.py, loop.py): target, controller
selection and known failure mask are applied at the period boundary and acked; every invalid value is
refused with its TFR_COMMAND_RESULT reason and changes nothing (the satellite keeps flying what it flew).
The C firmware's loop answers the same table (satellite_fw/tests/test_commands.c). Expected codes:
protocol/tfr.xml (TFR_COMMAND_RESULT descriptions)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.commander import CommandSender, controller_by_name
from protocol.mavlink import dialect
from protocol.messages import CommandResult, Controller, SatMode
from satellite_fw.emulated.loop import Sample, SatelliteConfig, SatelliteLoop
from sim_plant.maneuvers import maneuver
from sim_plant.vehicle import load_vehicle

V6 = load_vehicle("6dof")
X0, XG = maneuver(6, "representative")


class _Rx:
    def __init__(self, msg):
        self.msg = msg


def _step(loop, k, msgs=(), fault=0):
    x = X0
    return loop.step(k, float(k), Sample(x[0:3], x[6:10], x[10:13]), fault, [_Rx(m) for m in msgs], [])


def _acks(out):
    return [(CommandResult(m.result), m.detail) for m in out.messages if m.get_type() == "TFR_COMMAND_ACK"]


def _flying(controller="piecewise", failed=(9,)):
    """A loop flying ``controller`` after mask + target + selection (accepted at k = 0)."""
    loop, snd = SatelliteLoop(V6, SatelliteConfig(update_factor=4)), CommandSender(1)
    mask = sum(1 << (t - 1) for t in failed)
    out = _step(loop, 0, snd.select(controller, XG, X0, mask, 0, 0.0))
    assert _acks(out) == [(CommandResult.ACCEPTED, 0)] * 3
    assert out.mode == SatMode.LOCAL and loop.cmds.controller == controller_by_name(controller)
    return loop, snd


def _snapshot(loop):
    c = loop.cmds
    return (c.controller, c.last_id, c.op_mask.tobytes(), None if c.x_goal is None else c.x_goal.tobytes(),
            None if c.x_start is None else c.x_start.tobytes(), id(c.ctrl), loop.failed.tobytes())


def _target(x_goal, x_start=X0, cid=1000, vehicle=1):
    pad = [math.nan] * 13
    return dialect().MAVLink_tfr_target_state_message(0, cid, list(x_goal) + pad[len(x_goal):],
                                                      list(x_start) + pad[len(x_start):], vehicle)


def _with(x, i, val):
    x = np.array(x, float)
    x[i] = val
    return x


BAD = [
    ("nan goal position", lambda: _target(_with(XG, 1, math.nan)), CommandResult.NAN, 2),
    ("inf start rate", lambda: _target(XG, _with(X0, 11, math.inf)), CommandResult.NAN, 13 + 12),
    ("goal 11 m away", lambda: _target(_with(XG, 0, 11.0)), CommandResult.OUT_OF_RANGE, 1),
    ("goal speed 2 m/s", lambda: _target(_with(XG, 4, 2.0)), CommandResult.OUT_OF_RANGE, 5),
    ("goal quaternion norm 1.01", lambda: _target(_with(XG, 9, 1.01)), CommandResult.BAD_QUATERNION, 1),
    ("start quaternion zero", lambda: _target(XG, _with(X0, 9, 0.0)), CommandResult.BAD_QUATERNION, 2),
    ("goal attitude differs (piecewise)", lambda: _target(_with(_with(XG, 6, math.sqrt(0.5)), 9, math.sqrt(0.5))),
     CommandResult.NOT_PLANNABLE, 0),
    ("wrong vehicle", lambda: _target(XG, vehicle=2), CommandResult.WRONG_VEHICLE, 0),
    (f"controller {len(Controller)}", lambda: dialect().MAVLink_tfr_controller_select_message(
        0, 1000, len(Controller), 1), CommandResult.UNKNOWN_CONTROLLER, len(Controller)),
    ("controller 255", lambda: dialect().MAVLink_tfr_controller_select_message(0, 1000, 255, 1),
     CommandResult.UNKNOWN_CONTROLLER, 255),
    ("mask bit 13", lambda: dialect().MAVLink_tfr_failure_mask_message(0, 1000, 1 << 12, 1), CommandResult.BAD_MASK,
     13),
    ("mask with thrusters 1, 3 (piecewise: one torque axis left)",
     lambda: dialect().MAVLink_tfr_failure_mask_message(0, 1000, 0b101, 1), CommandResult.NOT_PLANNABLE, 0),
    ("stale id", lambda: _target(XG, cid=1), CommandResult.STALE, 0),
]


@pytest.mark.parametrize(("what", "make", "result", "detail"), BAD, ids=[b[0] for b in BAD])
def test_invalid_command_is_refused_with_its_reason_and_changes_nothing(what, make, result, detail):
    ref, _ = _flying()   # flies period 1 without the command ...
    loop, _ = _flying()  # ... and this one receives it
    before = _snapshot(loop)
    out_ref = _step(ref, 1)
    out = _step(loop, 1, [make()])
    assert _acks(out) == [(result, detail)], what
    assert _snapshot(loop) == before
    assert out.mode == SatMode.LOCAL and np.array_equal(out.on_times, out_ref.on_times)


def test_retransmission_is_a_harmless_duplicate_and_an_older_id_is_stale():
    loop, snd = _flying()
    mask_cmd, _, select_cmd = (p.msg for p in snd.pending.values())
    before = _snapshot(loop)
    out = _step(loop, 1, [select_cmd, mask_cmd])
    assert _acks(out) == [(CommandResult.DUPLICATE, 0), (CommandResult.STALE, 0)]
    assert _snapshot(loop) == before


def test_onboard_controller_needs_a_target_first():
    loop, snd = SatelliteLoop(V6, SatelliteConfig(update_factor=4)), CommandSender(1)
    out = _step(loop, 0, [snd.controller("pd-mix", 0, 0.0)])
    assert _acks(out) == [(CommandResult.NO_TARGET, 0)]
    assert loop.cmds.controller == Controller.MPC and out.mode != SatMode.LOCAL


def test_commands_apply_at_the_boundary_and_switch_back_to_mpc_requests_at_once():
    loop, snd = _flying("pd-active-set", failed=())
    assert not [m for m in _step(loop, 1).messages if m.get_type() == "TFR_SCHEDULE_REQUEST"]  # on board: none
    out = _step(loop, 2, [snd.controller("mpc", 2, 2.0)])
    assert _acks(out) == [(CommandResult.ACCEPTED, 0)]
    req = [m for m in out.messages if m.get_type() == "TFR_SCHEDULE_REQUEST"]
    assert len(req) == 1 and req[0].k == 2 and out.mode != SatMode.LOCAL


def test_commanded_safe_mode_needs_no_target_and_stops_requests():
    """TFR_CONTROLLER_SAFE (protocol/tfr.xml): accepted without a target, the satellite flies its safe
    mode (fallback by default) and requests no schedule; the MPC's selection requests at once. From an
    on-board controller too. The C loop: satellite_fw/tests/test_commands.c."""
    loop, snd = SatelliteLoop(V6, SatelliteConfig(update_factor=4)), CommandSender(1)
    out = _step(loop, 0, [snd.controller("safe", 0, 0.0)])
    assert _acks(out) == [(CommandResult.ACCEPTED, 0)] and out.mode == SatMode.SAFE_FALLBACK
    for k in range(1, 9):
        out = _step(loop, k)
        assert out.mode == SatMode.SAFE_FALLBACK
        assert not [m for m in out.messages if m.get_type() == "TFR_SCHEDULE_REQUEST"]
    assert loop.stats["safe_entries"] == 1
    out = _step(loop, 9, [snd.controller("mpc", 9, 9.0)])
    assert _acks(out) == [(CommandResult.ACCEPTED, 0)] and out.mode != SatMode.SAFE_FALLBACK
    assert [m.k for m in out.messages if m.get_type() == "TFR_SCHEDULE_REQUEST"] == [9]
    loop, snd = _flying()
    out = _step(loop, 1, [dialect().MAVLink_tfr_controller_select_message(0, 1000, int(Controller.SAFE), 1)])
    assert _acks(out) == [(CommandResult.ACCEPTED, 0)] and out.mode == SatMode.SAFE_FALLBACK


def test_detected_failure_joins_the_operator_mask_and_the_controller_never_commands_it():
    loop, _ = _flying("pd-active-set", failed=())
    for k in range(1, 30):
        out = _step(loop, k, fault=1 << 8)  # the plant reports thruster 9 stuck off from k = 1
        assert loop.failed[8] and out.on_times[8] == 0.0
    assert loop.stats["failed_commanded"] == 0  # raw controller output, before the loop's masking


# ------------------------------------------------------------------ bad input on the ground side
def test_scenario_controller_names_are_checked():
    from testbed.hil import scenario as scn

    with pytest.raises(ValueError, match="must be one of mpc, pd-mix"):
        scn.from_dict({"controller": {"name": "pd-fancy"}}, "x.toml")
    with pytest.raises(ValueError, match="controller = '': must be one of mpc"):
        scn.from_dict({"events": [{"type": "controller", "at_s": 20.0}]}, "x.toml")
    ok = scn.from_dict({"events": [{"type": "controller", "at_s": 20.0, "controller": "piecewise"}]}, "x.toml")
    assert ok.events[0].controller == "piecewise"


_GS = ["groundstation", "--mav-peer", "9", "--key", "k"]


@pytest.mark.parametrize(("sched", "msg"), [
    ('[{"at_s": 20, "controller": "pd-fancy"}]', "unknown controller 'pd-fancy'"),
    ('[{"at_s": -5, "controller": "safe"}]', "at_s must be a finite number"),
    ('[{"at_s": NaN, "controller": "safe"}]', "at_s must be a finite number"),
    ('[{"at_s": 1, "controller": "safe", "x": 1}]', "each entry must be"),
    ('{"at_s": 1}', "a JSON list expected"),
    ("[{", "--scheduled")])
def test_bad_scheduled_switches_exit_2_with_one_line(sched, msg):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "testbed.cli", *_GS, "--scheduled", sched], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and msg in r.stderr.splitlines()[-1] and "Traceback" not in r.stderr, r


@pytest.mark.parametrize("argv", [["run", "--controller", "pd-fancy"], [*_GS, "--controller", "pd-fancy"]])
def test_unknown_controller_on_the_command_line_exits_2_with_one_line(argv):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "testbed.cli", *argv], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r
    assert "pd-fancy" in r.stderr and "Traceback" not in r.stderr


def test_commander_refuses_an_unknown_controller_before_queueing():
    snd = CommandSender(1)
    with pytest.raises(ValueError, match="unknown controller 'pd-fancy'"):
        snd.select("pd-fancy", XG, X0, 0, 0, 0.0)
    assert snd.pending == {}
