"""CAN codec (Python and generated C), the slcan pty adapter, and both log formats read back by their own readers."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import can
import numpy as np
import pytest
from pymavlink import mavutil

from protocol.can_bus import CanCodec, CanDecodeError, SlcanClient, SlcanPtyServer
from protocol.ctest import build_can_echo
from protocol.logs import CanLogWriter, TlogWriter
from protocol.mavlink import MavlinkEndpoint, SigningConfig, dialect
from protocol.messages import StateEstimate, Vehicle

SAMPLES = {
    "PLANT_SYNC": {"time_us": 123_456_789, "k": 123},
    "SENS_POS": {"seq": 7, "valid": 7, "r_x": -0.3, "r_y": 0.3, "r_z": 1.2345},
    "SENS_VEL": {"seq": 7, "valid": 3, "v_x": 0.01234, "v_y": -0.002, "v_z": 0.0},
    "SENS_ATT": {"seq": 7, "q1": 0.0, "q2": 0.0, "q3": 0.38268, "q4": 0.92388},
    "SENS_RATE": {"seq": 7, "valid": 4, "sub": 19, "w_x": 0.0, "w_y": -0.0123, "w_z": 0.5},
    "THR_STATUS": {"k16": 65535, "open_mask": 0x101, "fault_mask": 0x100, "tank_pct": 97.5, "watchdog": 0},
    "PLANT_HEARTBEAT": {"seq": 1, "state": 1, "clock_mode": 0, "vehicle": 1, "watchdog": 0, "time_ms": 4_000_000},
    "FW_HEARTBEAT": {"seq": 2, "mode": 2, "k": 99, "rx_errors": 0},
}


@pytest.fixture(scope="module")
def codec():
    return CanCodec()


def test_every_frame_is_classic_can_and_round_trips_in_python(codec):
    assert all(m.length == 8 and not m.is_extended_frame for m in codec.db.messages)
    for name, sig in SAMPLES.items():
        got_name, got = codec.decode(codec.encode(name, sig))
        assert got_name == name
        for k, v in sig.items():
            scale = codec.db.get_message_by_name(name).get_signal_by_name(k).scale
            assert got[k] == pytest.approx(v, abs=scale / 2 + 1e-12), (name, k)


def test_thruster_command_split_and_resolution(codec):
    on = np.linspace(0.0, 0.2, 12)  # [s], up to the 200 ms 6DOF window
    frames = codec.encode_thruster_command(70_000, on)
    assert [f.arbitration_id for f in frames] == [0x30, 0x31, 0x32]
    got = {}
    for f in frames:
        _, s = codec.decode(f)
        assert s["k16"] == 70_000 % 65536
        got.update({k: v for k, v in s.items() if k.startswith("on_")})
    np.testing.assert_allclose([got[f"on_{i + 1}"] / 1e3 for i in range(12)], on, atol=0.05e-3)
    assert len(codec.encode_thruster_command(1, [0.1] * 6)) == 2  # 3DOF: thrusters 1..6


def test_bad_can_frames_are_rejected_and_counted(codec):
    with pytest.raises(CanDecodeError, match="unknown CAN id"):
        codec.decode(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8)))
    with pytest.raises(CanDecodeError, match="data bytes"):
        codec.decode(can.Message(arbitration_id=0x10, is_extended_id=False, data=bytes(3)))
    with pytest.raises(ValueError, match="missing signals"):
        codec.encode("PLANT_SYNC", {"k": 1})
    assert codec.rejected == {"unknown_id": 1, "bad_length": 1}


def test_c_pack_unpack_generated_from_the_same_dbc(codec, tmp_path):
    exe = build_can_echo(tmp_path)
    frames = [codec.encode(n, s) for n, s in SAMPLES.items()] + codec.encode_thruster_command(5, np.full(12, 0.1234))
    rng = np.random.default_rng(0)
    for m in codec.db.messages:  # random raw payloads too (every bit pattern is a valid raw value)
        frames.append(can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                                  data=rng.integers(0, 256, 8, dtype=np.uint8).tobytes()))
    lines = "".join(f"{f.arbitration_id:x} {bytes(f.data).hex()}\n" for f in frames) + "7ff 0000000000000000\n"
    res = subprocess.run([str(exe)], input=lines, capture_output=True, text=True, timeout=30)
    out = res.stdout.splitlines()
    assert out[-1] == "7ff ERR -1"
    for f, line in zip(frames, out[:-1], strict=True):
        fid, data = line.split()
        assert int(fid, 16) == f.arbitration_id
        assert bytes.fromhex(data) == python_repack(codec, f), line


def python_repack(codec, f):
    """cantools decode + encode of the raw values (what C's unpack + pack must reproduce bit-exactly)."""
    m = codec.db.get_message_by_frame_id(f.arbitration_id)
    raw = m.decode(bytes(f.data), decode_choices=False, scaling=False)
    return m.encode(raw, scaling=False, strict=False)


def test_slcan_pty_both_ways_and_burst_without_deadlock(codec, tmp_path):
    log_path = tmp_path / "can.log"
    log = CanLogWriter(log_path)
    with SlcanPtyServer(log=log) as srv, SlcanClient(srv.path) as cl:
        srv.set_time(3.0)
        cl.set_time(3.0)
        for f in codec.encode_thruster_command(3, np.full(12, 0.05)):
            assert cl.send(f)
        got = [srv.recv(timeout=2.0) for _ in range(3)]
        assert [codec.decode(m)[0] for m in got] == ["THR_CMD_1", "THR_CMD_2", "THR_CMD_3"]
        assert all(m.timestamp == 3.0 for m in got)  # sim time, not wall time
        # burst of 3000 frames while the client reads through its Notifier: nothing blocks; every
        # frame is either delivered in order or counted as dropped (buffer full)
        for k in range(3000):
            srv.send(codec.encode("PLANT_SYNC", {"time_us": k * 1000, "k": k}))
        tx = srv.counters["tx"]
        assert tx + srv.counters["tx_dropped_full"] == 3000
        ks = []
        while len(ks) < tx:
            m = cl.recv(timeout=10.0)  # bounded wait on the next frame: a stall fails here
            assert m is not None, f"client stalled after {len(ks)} of {tx} frames"
            ks.append(codec.decode(m)[1]["k"])
        assert ks == sorted(ks) and len(set(ks)) == tx
    log.stop()
    frames = list(can.LogReader(str(log_path)))
    assert len(frames) == 3 + srv.counters["tx"]
    assert frames[0].arbitration_id == 0x30 and frames[0].timestamp == pytest.approx(3.0)
    assert bytes(frames[0].data) == bytes(got[0].data)


def test_slcan_server_rejects_garbage_and_never_blocks_without_a_reader(codec):
    with SlcanPtyServer(max_out_bytes=1024) as srv:
        assert not srv.send(codec.encode("PLANT_SYNC", {"time_us": 0, "k": 0}))  # channel not opened yet
        fd = os.open(srv.path, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, b"O\rt10\rt7FF9" + b"00" * 9 + b"\rQ\rt0101AA\r")
            c = srv.counters
            t_end = time.monotonic() + 10.0  # wait (bounded) until the 4 lines after O are read
            while c["rx_malformed"] + c["rx_unknown_cmd"] + c["rx"] < 4 and time.monotonic() < t_end:
                time.sleep(0.01)
            assert c["rx_malformed"] == 2 and c["rx_unknown_cmd"] == 1 and c["rx"] == 1
            sent = [srv.send(codec.encode("PLANT_SYNC", {"time_us": 0, "k": 0})) for _ in range(500)]
            # nobody reads the slave: what exceeds the 1024-byte buffer is dropped and counted, never blocked on
            assert sent.count(False) == c["tx_dropped_full"] > 0 and sent.count(True) == c["tx"]
        finally:
            os.close(fd)


def test_tlog_decoded_by_pymavlink_reader_and_mavlogdump(tmp_path):
    path = tmp_path / "run.tlog"
    key = bytes(range(32))
    with TlogWriter(path) as tlog, MavlinkEndpoint(1, 1, SigningConfig(key), tlog=tlog) as sat, \
            MavlinkEndpoint(255, 190, SigningConfig(key), peer=sat.address, tlog=tlog) as gnd:
        sat.peer = gnd.address
        for k in range(5):
            sat.send(StateEstimate(k * 1_000_000, k, Vehicle.SIXDOF, np.r_[np.zeros(6), 0, 0, 0, 1, np.zeros(3)],
                                   propellant=0.9).to_message(), float(k))
            gnd.send(dialect().MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), float(k))
        got_g, got_s, t_end = [], [], time.monotonic() + 10.0
        while (len(got_g) < 5 or len(got_s) < 5) and time.monotonic() < t_end:  # bounded wait on delivery
            got_g += gnd.poll(4.5)
            got_s += sat.poll(4.5)
        assert len(got_g) == len(got_s) == 5
    # both endpoints log what they send and what they accept: 10 sent + 10 received
    old = mavutil.mavlink
    try:
        mavutil.mavlink = dialect()
        mlog = mavutil.mavlogfile(str(path))  # pymavlink's tlog reader, with the TFR dialect
        msgs = []
        while (m := mlog.recv_match()) is not None:
            msgs.append(m)
        mlog.close()
    finally:
        mavutil.mavlink = old
    types = [m.get_type() for m in msgs]
    assert types.count("TFR_STATE_ESTIMATE") == 10 and types.count("HEARTBEAT") == 10
    est = [m for m in msgs if m.get_type() == "TFR_STATE_ESTIMATE"]
    assert sorted({m.k for m in est}) == [0, 1, 2, 3, 4] and est[0].x[9] == 1.0
    assert min(m._timestamp for m in msgs) == 0.0 and max(m._timestamp for m in msgs) == 4.5  # sim time [s]
    res = subprocess.run([sys.executable, "-m", "protocol.logs", "mavlogdump", "--types", "TFR_STATE_ESTIMATE",
                          str(path)], capture_output=True, text=True, timeout=60, cwd=str(tmp_path),
                         env={**os.environ, "PYTHONPATH": str(_repo_root())})
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("TFR_STATE_ESTIMATE") == 10


def _repo_root():
    from pathlib import Path

    return Path(__file__).resolve().parents[1]


def test_can_log_refuses_block_formats(tmp_path):
    with pytest.raises(ValueError, match="flushed per frame"):
        CanLogWriter(tmp_path / "x.blf")
