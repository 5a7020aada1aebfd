"""Schedule split / reassembly / validation, schedule requests, the signed UDP endpoint, key files."""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest

from protocol.mavlink import (
    FrameEncoder,
    FrameParser,
    KeyFileError,
    MavlinkEndpoint,
    Reject,
    SigningConfig,
    load_key_file,
    write_key_file,
)
from protocol.messages import (
    Layout,
    Schedule,
    ScheduleAck,
    ScheduleAssembler,
    ScheduleError,
    ScheduleRequest,
    ScheduleResult,
    StateEstimate,
    Vehicle,
    encode_schedule,
)

U_MAX = 0.1  # [N] about the SPHERES thruster peak (thesis 1.2: "approximately 0.1 N")


def sched(u, layout=Layout.THRUSTERS, vehicle=Vehicle.SIXDOF, sid=7, k_start=104):
    return Schedule(sid, k_start, k_start - 4, 4, np.asarray(u, dtype=float), layout, vehicle, cost=3.5)


def wire(m):
    """The message as a receiver sees it: packed to a MAVLink 2 frame and parsed back."""
    good, bad = FrameParser(None).parse(FrameEncoder(1, 1, None).encode(m, 0.0))
    assert not bad
    return good[0].msg


def f32(a):
    return np.asarray(a, dtype=np.float32).astype(float)


@pytest.mark.parametrize(("vehicle", "layout", "n_steps", "parts"), [
    (Vehicle.SIXDOF, Layout.THRUSTERS, 5, 2),   # 60 values -> 48 + 12
    (Vehicle.SIXDOF, Layout.PAIRS, 5, 1),       # 30 values (thesis 6DOF MPC: p = 5, 6 pairs)
    (Vehicle.THREEDOF, Layout.PAIRS, 20, 2),    # 3 pairs x 20 steps = 60 values
    (Vehicle.SIXDOF, Layout.THRUSTERS, 20, 5),  # the largest schedule
], ids=["6dof-thr", "6dof-pairs", "3dof-pairs", "max"])
def test_schedule_split_and_reassemble_any_order(vehicle, layout, n_steps, parts):
    rng = np.random.default_rng(n_steps)
    n_ch = vehicle.n_thrusters if layout is Layout.THRUSTERS else vehicle.n_thrusters // 2
    lo = 0.0 if layout is Layout.THRUSTERS else -U_MAX
    u = rng.uniform(lo, U_MAX, size=(n_steps, n_ch))
    msgs = [wire(m) for m in encode_schedule(sched(u, layout, vehicle))]
    assert len(msgs) == parts
    asm = ScheduleAssembler(vehicle, u_max=U_MAX)
    outs = [asm.add(m, k_now=100) for m in reversed(msgs)]
    assert outs[:-1] == [None] * (parts - 1)
    assert outs[-1].result is ScheduleResult.ACCEPTED
    np.testing.assert_array_equal(outs[-1].schedule.u, f32(u))
    assert outs[-1].schedule.control_at(104 + 4 * n_steps - 1) is not None
    assert outs[-1].schedule.control_at(104 + 4 * n_steps) is None


def _outcome(u, vehicle=Vehicle.SIXDOF, layout=Layout.THRUSTERS, k_now=100, failed=0, mutate=None):
    msgs = encode_schedule(sched(np.zeros_like(u) if mutate else u, layout, vehicle))
    if mutate:
        mutate(msgs, u)
    asm = ScheduleAssembler(Vehicle.SIXDOF, u_max=U_MAX, failed_mask=failed)
    out = None
    for m in msgs:
        out = asm.add(m, k_now) or out
    return out, asm


def _inject_nan(msgs, u):
    msgs[0].u[3] = math.nan


def test_nan_control_rejected_with_reason():
    out, asm = _outcome(np.zeros((5, 12)), mutate=_inject_nan)
    assert out.result is ScheduleResult.NAN and asm.rejected == {ScheduleResult.NAN: 1}


def test_encoder_refuses_nan_and_oversized_schedules():
    with pytest.raises(ScheduleError, match="NAN"):
        encode_schedule(sched(np.full((5, 12), math.nan)))
    with pytest.raises(ScheduleError, match="OVERSIZE"):
        encode_schedule(sched(np.zeros((21, 12))))
    with pytest.raises(ScheduleError, match="MALFORMED"):
        encode_schedule(sched(np.zeros((5, 7))))


def test_oversized_and_malformed_parts_rejected():
    m = encode_schedule(sched(np.zeros((5, 12))))[0]
    asm = ScheduleAssembler(Vehicle.SIXDOF)
    m.part_count = 6
    assert asm.add(m, 0).result is ScheduleResult.OVERSIZE
    m.part_count, m.n_channels = 2, 7
    assert asm.add(m, 0).result is ScheduleResult.MALFORMED
    a, b = encode_schedule(sched(np.zeros((5, 12))))
    b.cost = 99.0  # parts disagree on metadata
    asm.add(a, 0)
    assert asm.add(b, 0).result is ScheduleResult.MALFORMED


@pytest.mark.parametrize(("failed", "u_entry", "expect", "detail"), [
    (1 << 8, (0, 8, 0.01), ScheduleResult.FAILED_THRUSTER, 9),   # thruster 9 fires while failed
    (1 << 8, (0, 2, 0.01), ScheduleResult.ACCEPTED, 0),          # thruster 3 is fine
    (0, (2, 0, 0.5), ScheduleResult.OUT_OF_RANGE, 3),            # 0.5 N > u_max, step index 2 -> detail 3
    (0, (0, 0, -0.01), ScheduleResult.OUT_OF_RANGE, 1),          # negative force on a thruster
])
def test_validation_thruster_layout(failed, u_entry, expect, detail):
    u = np.zeros((5, 12))
    s, j, v = u_entry
    u[s, j] = v
    out, _ = _outcome(u, failed=failed)
    assert (out.result, out.detail) == (expect, detail)


def test_pair_layout_failed_thruster_sign():
    # pair 3 = thruster 3 minus thruster 9 (i + 6 opposes i): a negative pair value fires 9
    u = np.zeros((5, 6))
    u[1, 2] = +0.02
    assert _outcome(u, layout=Layout.PAIRS, failed=1 << 8)[0].result is ScheduleResult.ACCEPTED
    u[1, 2] = -0.02
    out, _ = _outcome(u, layout=Layout.PAIRS, failed=1 << 8)
    assert (out.result, out.detail) == (ScheduleResult.FAILED_THRUSTER, 9)


def test_late_duplicate_stale_wrong_vehicle_incomplete():
    asm = ScheduleAssembler(Vehicle.SIXDOF, u_max=U_MAX)
    u = np.zeros((5, 12))
    assert asm.add(encode_schedule(sched(u, sid=5))[0], k_now=104) is None
    assert asm.add(encode_schedule(sched(u, sid=5))[1], k_now=104).result is ScheduleResult.LATE
    ok = [asm.add(m, 100) for m in encode_schedule(sched(u, sid=8))][-1]
    assert ok.result is ScheduleResult.ACCEPTED
    assert [asm.add(m, 100) for m in encode_schedule(sched(u, sid=8))][-1].result is ScheduleResult.DUPLICATE
    assert [asm.add(m, 100) for m in encode_schedule(sched(u, sid=6))][-1].result is ScheduleResult.STALE
    s3 = encode_schedule(sched(np.zeros((5, 3)), Layout.PAIRS, Vehicle.THREEDOF, sid=9))
    assert asm.add(s3[0], 100).result is ScheduleResult.WRONG_VEHICLE
    asm.add(encode_schedule(sched(u, sid=10))[0], 100)  # second part lost
    assert [o.result for o in asm.expire(103)] == []
    assert [o.result for o in asm.expire(104)] == [ScheduleResult.INCOMPLETE]
    assert asm.rejected == {r: 1 for r in (ScheduleResult.LATE, ScheduleResult.DUPLICATE, ScheduleResult.STALE,
                                           ScheduleResult.WRONG_VEHICLE, ScheduleResult.INCOMPLETE)}


def test_schedule_request_round_trip_and_nan_state():
    on = np.array([[0.1, 0.0, 0.2] * 4] * 4)  # [s], c = 4 periods x 12 thrusters (thesis 6DOF MPC)
    x = np.r_[[-0.3] * 3, [0.0] * 3, [0, 0, 0, 1], [0.0] * 3]
    req = ScheduleRequest(4_000_000, 4, Vehicle.SIXDOF, x, on, failure_mask=1 << 8)
    back = ScheduleRequest.from_message(wire(req.to_message()))
    np.testing.assert_allclose(back.on_time_s, on, atol=0.5e-4)  # 0.1 ms quantisation
    np.testing.assert_array_equal(back.x, f32(x))
    assert back.failure_mask == 1 << 8
    x[3] = math.nan
    with pytest.raises(ValueError, match="non-finite state"):
        ScheduleRequest.from_message(wire(ScheduleRequest(0, 4, Vehicle.SIXDOF, x, on).to_message()))
    with pytest.raises(ValueError, match="exceed"):
        ScheduleRequest(0, 4, Vehicle.SIXDOF, x, np.zeros((5, 12))).to_message()
    with pytest.raises(ValueError, match="13 entries"):
        StateEstimate(0, 0, Vehicle.SIXDOF, np.zeros(6)).to_message()


def test_state_estimate_3dof_pads_with_nan():
    m = StateEstimate(10, 1, Vehicle.THREEDOF, np.arange(6.0), propellant=0.5).to_message()
    assert all(math.isnan(v) for v in m.x[6:])
    assert StateEstimate.from_message(m).x.tolist() == list(range(6))


# ---------------------------------------------------------------- endpoint + keys


@pytest.fixture
def key_file(tmp_path):
    p = tmp_path / "link.key"
    write_key_file(p)
    return p


def _wait_poll(ep, n, t_sim=0.0, timeout=2.0):
    got, t0 = [], time.monotonic()
    while len(got) < n and time.monotonic() - t0 < timeout:
        got += ep.poll(t_sim)
        time.sleep(0.001)
    return got


def test_key_file_permissions_and_format(tmp_path, key_file):
    assert len(load_key_file(key_file)) == 32
    os.chmod(key_file, 0o644)
    with pytest.raises(KeyFileError, match="chmod 600"):
        load_key_file(key_file)
    bad = tmp_path / "bad.key"
    bad.write_text("zz\n")
    os.chmod(bad, 0o600)
    with pytest.raises(KeyFileError, match="64 hex"):
        load_key_file(bad)
    with pytest.raises(KeyFileError, match="cannot read"):
        load_key_file(tmp_path / "missing.key")


def test_signed_udp_schedule_exchange_and_rejections(key_file, tmp_path):
    sig = SigningConfig.from_key_file(key_file)
    with MavlinkEndpoint(1, 1, sig) as sat, MavlinkEndpoint(255, 190, SigningConfig.from_key_file(key_file),
                                                            peer=sat.address) as gnd:
        msgs = encode_schedule(sched(np.full((5, 12), 0.01)))
        for m in msgs:
            gnd.send(m, 100.2)
        got = _wait_poll(sat, 2)
        asm = ScheduleAssembler(Vehicle.SIXDOF, u_max=U_MAX)
        outs = [asm.add(r.msg, 100) for r in got]
        assert outs[-1].result is ScheduleResult.ACCEPTED
        sat.send(ScheduleAck(100_300_000, 7, 104, 100, ScheduleResult.ACCEPTED, parts_received=2).to_message(), 100.3)
        ack = _wait_poll(gnd, 1)
        assert ScheduleAck.from_message(ack[0].msg).result is ScheduleResult.ACCEPTED
        # an intruder without the key: unsigned, and signed with a wrong key; then a replay
        with MavlinkEndpoint(255, 190, None, peer=sat.address) as rogue:
            rogue.send(msgs[0], 101.0)
        with MavlinkEndpoint(255, 190, SigningConfig(bytes(32)), peer=sat.address) as rogue:
            rogue.send(msgs[0], 101.0)
        gnd.sock.sendto(got[0].frame, sat.address)
        c, late, t_end = sat.counters, [], time.monotonic() + 10.0
        while c.total_rejected() < 3 and time.monotonic() < t_end:  # bounded wait until all 3 were read
            late += sat.poll()
        assert late == []
        assert c.rejected == {Reject.UNSIGNED: 1, Reject.BAD_SIGNATURE: 1, Reject.REPLAY: 1}
        assert c.rejected_by_msg[(Reject.UNSIGNED, "TFR_SCHEDULE")] == 1
        assert c.accepted == 2
