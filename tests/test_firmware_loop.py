"""The C firmware (satellite_fw/build/tfr_fw) as the satellite process: full HIL loop and robustness.

Expected values cite their source: the emulated satellite (the Python twin, satellite_fw/emulated) flown
in the same test on the same scenario and seed (lockstep: both runs are deterministic), SPEC sect. 5 for
"completed". The robustness tests drive the binary with a fake plant (a pty speaking LAWICEL, no physics)
and a fake ground (a signed protocol.mavlink endpoint). tests/conftest.py checks no child survives.
"""

from __future__ import annotations

import json
import os
import queue
import random
import select
import signal
import subprocess
import threading
import time
import tty
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from testbed.hil import orchestrator
from testbed.hil import scenario as scn
from testbed.hil.orchestrator import FIRMWARE_BIN, run_hil
from testbed.hil.scenario import EventSpec

pytestmark = pytest.mark.skipif(not os.access(FIRMWARE_BIN, os.X_OK),
                                reason="C firmware not built: make -C satellite_fw")

# thesis 6.2: 3DOF, thruster 5 failed, c = 2; noise-free (the firmware-vs-twin comparisons need one plant)
# the failure announced by the plant (the oracle): these compare the loops, tests/test_fdi_health.py the FDI
THREE = replace(scn.ideal(scn.load(scn.SCENARIO_DIR / "3dof_thr5.toml")), announce_failures=True)
TRAJ_TOL_M = 1e-6
"""Firmware vs emulated truth trajectory [m]: same estimator, buffer, on-time and safe-mode arithmetic in
double precision, so the lockstep runs agree to rounding (observed: bit-identical)."""


def _both(sc, tmp_path):
    fw = run_hil(replace(sc, satellite=replace(sc.satellite, kind="firmware")), tmp_path / "fw")
    em = run_hil(replace(sc, satellite=replace(sc.satellite, kind="emulated")), tmp_path / "em")
    Xf, Xe = (np.load(tmp_path / d / "truth.npz")["X"] for d in ("fw", "em"))
    return fw, em, Xf, Xe


def _require_same_ground(fw, em):
    """Lockstep is deterministic: the ground answers both satellites alike (same verdicts, same number of
    solves). Issue 11 item 8: this used to be an expected-failure marker, which skipped the only
    Python-against-C comparison.
    deadline_misses is not compared: it counts solves whose *wall* time exceeded c T - margin, a
    measurement of the machine, not an input of the lockstep physics."""
    assert fw["schedule_verdicts"] == em["schedule_verdicts"]
    assert fw["solver"]["solves"] == em["solver"]["solves"]


def test_3dof_thesis_experiment_through_firmware_matches_emulated(tmp_path):
    sc = replace(THREE, duration_s=70.0)
    fw, em, Xf, Xe = _both(sc, tmp_path)
    assert fw["satellite"] == "firmware" and fw["completed"], fw
    assert set(fw["schedule_verdicts"]) <= {"ACCEPTED", "LATE"} and fw["schedule_verdicts"]["ACCEPTED"] >= 30
    sat = json.loads((tmp_path / "fw" / "satellite.json").read_text())
    assert sat["firmware"]["implementation"] == "c" and sat["firmware"]["can"]["tx_dropped"] == 0
    assert sat["wire_rejected"] == {}  # every ground frame verified with the C signing code
    _require_same_ground(fw, em)
    assert em["completed"]
    assert fw["completion_time_s"] == pytest.approx(em["completion_time_s"], abs=1.0)
    assert Xf.shape == Xe.shape
    assert np.max(np.abs(Xf[:, 0:2] - Xe[:, 0:2])) < TRAJ_TOL_M


def test_link_outage_safe_mode_and_recovery_matches_emulated(tmp_path):
    """8 s outage mid-maneuver: the firmware runs out its schedule, enters the fallback safe mode
    (PD + active-set allocation, ported to C), returns to MPC, completes; exactly as the twin."""
    sc = replace(THREE, duration_s=80.0, link={"outages": [[12.0, 20.0]]})
    fw, em, Xf, Xe = _both(sc, tmp_path)
    st = fw["satellite_stats"]
    assert st["link_lost_events"] >= 1 and st["safe_entries"] >= 1 and st["safe_periods"] > 0
    ev = [json.loads(x) for x in (tmp_path / "fw" / "satellite_events.jsonl").read_text().splitlines()]
    t_safe = min(e["t"] for e in ev if e["type"] == "safe-mode")
    t_back = min(e["t"] for e in ev if e["type"] == "mode" and e["mode"] == "MPC" and e["t"] > t_safe)
    assert 12.0 < t_safe < 20.0 and t_back > 20.0
    assert fw["completed"], fw
    _require_same_ground(fw, em)
    assert st == em["satellite_stats"]
    assert np.max(np.abs(Xf[:, 0:2] - Xe[:, 0:2])) < TRAJ_TOL_M


def test_forged_unsigned_schedule_is_rejected_by_firmware(tmp_path):
    # The plant announces the event at t = 5 s and holds the lockstep clock until the forgery is sent;
    # fly on long enough for the nack to reach the ground.
    sc = replace(THREE, duration_s=50.0, events=(EventSpec("forge-schedule", 5.0),),
                 satellite=replace(THREE.satellite, kind="firmware"))
    s = run_hil(sc, tmp_path)
    assert s["schedule_verdicts"].get("UNSIGNED", 0) >= 1 and s["schedules_rejected"] >= 1
    acks = [d for d in map(json.loads, open(tmp_path / "timeline.jsonl")) if d["key"] == "tfr/gs/ack"]
    assert any(a["result"] == "UNSIGNED" for a in acks)  # the nack reached the ground
    ev = [json.loads(x) for x in (tmp_path / "satellite_events.jsonl").read_text().splitlines()]
    assert any(e["type"] == "schedule" and e["result"] == "UNSIGNED" for e in ev)
    assert s["max_rate_deg_s"] < 10.0  # the full-thrust forgery never flew


def test_missing_firmware_binary_gives_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(orchestrator, "FIRMWARE_BIN", tmp_path / "no_such_tfr_fw")
    with pytest.raises(orchestrator.HilError, match="C firmware is not built"):
        run_hil(replace(THREE, satellite=replace(THREE.satellite, kind="firmware")), tmp_path)


# ------------------------------------------------------------------ fake plant / ground


class FakePlant:
    """Plant side of a pty speaking LAWICEL (as protocol's SlcanPtyServer): answers C/S6/O with CR,
    acks frames with z, queues the firmware's frames; the test writes whatever it likes."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.frames: queue.Queue = queue.Queue()
        self.opened = threading.Event()
        self.lock = threading.Lock()
        self.stop = False
        self.paused = False  # True: stop reading the pty (a plant that hangs)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def write(self, data: bytes, timeout: float = 10.0) -> None:
        t_end = time.monotonic() + timeout
        with self.lock:
            view = memoryview(data)
            while view:
                assert time.monotonic() < t_end, "pty full: the firmware stopped reading (deadlock)"
                try:
                    n = os.write(self.master, view)
                    view = view[n:]
                except BlockingIOError:
                    select.select([], [self.master], [], 0.05)

    def _run(self):
        buf = b""
        while not self.stop:
            r, _, _ = select.select([self.master], [], [], 0.05)
            if not r or self.paused:
                continue
            try:
                buf += os.read(self.master, 4096)
            except (BlockingIOError, OSError):
                continue
            while b"\r" in buf:
                line, buf = buf.split(b"\r", 1)
                s = line.decode("ascii", "replace")
                if s[:1] == "t":
                    self.frames.put((int(s[1:4], 16), bytes.fromhex(s[5:])))
                    self.write(b"z\r")
                else:
                    self.write(b"\r")
                    if s == "O":
                        self.opened.set()

    def close(self):
        self.stop = True
        self.thread.join(2.0)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


def _line(msg) -> bytes:
    return f"t{msg.arbitration_id:03X}{len(msg.data)}{bytes(msg.data).hex().upper()}\r".encode()


def _period_lines(codec, vehicle, k: int) -> bytes:
    from sim_plant.process import sensor_frames
    from sim_plant.sensors import Measurement

    n = vehicle.sensors.gyro_samples_per_period  # every gyro sample of the period, as the plant sends
    meas = Measurement(float(k), k, np.array([0.01 * k, 0.0]), np.array([0.0]), np.array([0.0]),
                       gyro=np.zeros((n, 1)))
    st = codec.encode("THR_STATUS", {"k16": (k - 1) % 65536, "open_mask": 0, "fault_mask": 1 << 4,
                                     "tank_pct": 100.0, "watchdog": 0}, k)
    return b"".join(_line(m) for m in [st, *sensor_frames(codec, vehicle, k, float(k), meas)])


def _start_fw(tmp_path: Path, pty: str, peer: int, *extra: str) -> tuple[subprocess.Popen, dict]:
    ready = tmp_path / "fw.ready"
    argv = [str(FIRMWARE_BIN), "--vehicle", "3dof", "--can", pty, "--mav-peer", str(peer), "--key",
            str(tmp_path / "link.key"), "--out", str(tmp_path), "--ready-file", str(ready), *extra]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    orchestrator.STARTED.append(p.pid)
    t_end = time.monotonic() + 10
    while not ready.exists():
        assert p.poll() is None, p.stdout.read().decode()
        assert time.monotonic() < t_end, "firmware not ready"
        time.sleep(0.01)
    return p, json.loads(ready.read_text())


def _wait_cmd(plant: FakePlant, k: int) -> None:
    got = set()
    t_end = time.monotonic() + 5.0
    while got != {0x30, 0x31}:
        left = t_end - time.monotonic()
        assert left > 0, f"no thruster command for period {k}: the firmware stopped flying"
        try:
            fid, data = plant.frames.get(timeout=left)
        except queue.Empty:
            continue
        if fid in (0x30, 0x31) and int.from_bytes(data[0:2], "little") == k:
            got.add(fid)


def test_garbage_on_the_pty_and_udp_never_stops_the_firmware(tmp_path):
    from protocol.can_bus import CanCodec
    from protocol.mavlink import MavlinkEndpoint, SigningConfig, write_key_file
    from protocol.messages import Layout, Schedule, ScheduleAck, ScheduleResult, encode_schedule
    from protocol.messages import Vehicle as WV
    from sim_plant.vehicle import load_vehicle

    rng = random.Random(7)
    key = write_key_file(tmp_path / "link.key")
    ground = MavlinkEndpoint(255, 190, SigningConfig(key, link_id=0))
    plant = FakePlant()
    codec, v = CanCodec(), load_vehicle("3dof")
    p = None
    try:
        p, ready = _start_fw(tmp_path, plant.path, ground.address[1])
        assert plant.opened.wait(5.0)
        junk_lines = [b"t0108ZZZZZZZZZZZZZZZZ\r", b"t12\r", b"t0209" + b"00" * 9 + b"\r", b"A" * 500 + b"\r",
                      b"T1FFFFFFF8" + b"00" * 8 + b"\r", b"t7FF8" + b"11" * 8 + b"\r", b"t0204AABBCCDD\r",
                      b"\a\a\r\n\r", b"r0100\r"]
        attacker = MavlinkEndpoint(255, 190, None, peer=("127.0.0.1", ready["port"]))
        forged = encode_schedule(Schedule(10**9, 12, 10, 1, np.full((3, 3), 0.04), Layout.PAIRS, WV.THREEDOF))
        n_periods = 25
        for k in range(n_periods):
            plant.write(bytes(rng.getrandbits(8) for _ in range(300)) + b"\r" + rng.choice(junk_lines))
            for _ in range(5):
                n = rng.randrange(0, 400)
                attacker.sock.sendto(bytes([0xFD] * (k % 2)) + bytes(rng.getrandbits(8) for _ in range(n)),
                                     attacker.peer)
            if k == 10:
                for m in forged:
                    attacker.send(m, float(k))
            if k % 2 == 0:
                ground.peer = ("127.0.0.1", ready["port"])
                ground.send(ground.mod.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), float(k))
            plant.write(_period_lines(codec, v, k))
            _wait_cmd(plant, k)
            assert p.poll() is None
        time.sleep(0.1)
        rx = ground.poll(float(n_periods))
        assert not ground.counters.rejected  # every firmware frame verifies with the Python signing code
        names = [r.msg.get_type() for r in rx]
        assert names.count("TFR_STATE_ESTIMATE") == n_periods and "TFR_SCHEDULE_REQUEST" in names
        acks = [ScheduleAck.from_message(r.msg) for r in rx if r.msg.get_type() == "TFR_SCHEDULE_ACK"]
        assert any(a.result is ScheduleResult.UNSIGNED for a in acks)
        os.killpg(p.pid, signal.SIGTERM)
        assert p.wait(5.0) == 0
        sat = json.loads((tmp_path / "satellite.json").read_text())
        fw = sat["firmware"]
        assert fw["periods"] == n_periods
        assert fw["can"]["malformed_lines"] > 0 and fw["can"]["rx_errors"] > 0
        assert sat["wire_rejected"].get("unsigned", 0) >= len(forged) and sat["wire_rejected"].get("bad_magic", 0) > 0
        assert sat["schedules"].get("UNSIGNED", 0) == len(forged)
        attacker.close()
    finally:
        if p is not None and p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(2.0)
        ground.close()
        plant.close()


def test_plant_that_stops_reading_cannot_deadlock_the_firmware(tmp_path):
    """Integration notes' pty trap: the plant stops reading while it keeps sending periods. The firmware
    must keep reading (its writes are non-blocking; what does not fit is dropped and counted)."""
    from protocol.can_bus import CanCodec
    from protocol.mavlink import write_key_file
    from sim_plant.vehicle import load_vehicle

    write_key_file(tmp_path / "link.key")
    plant = FakePlant()
    codec, v = CanCodec(), load_vehicle("3dof")
    p, _ = _start_fw(tmp_path, plant.path, 9)
    try:
        assert plant.opened.wait(5.0)
        plant.paused = True
        for k in range(600):  # ~600 x 3 frames x 23 bytes back: far beyond the pty and firmware buffers
            plant.write(_period_lines(codec, v, k))
        time.sleep(0.3)
        assert p.poll() is None
        plant.paused = False
        time.sleep(0.5)  # the plant drains what the firmware had queued (frames beyond that were dropped)
        plant.write(_period_lines(codec, v, 600))
        _wait_cmd(plant, 600)  # still flying once the plant reads again
        os.killpg(p.pid, signal.SIGTERM)
        assert p.wait(5.0) == 0
        can = json.loads((tmp_path / "satellite.json").read_text())["firmware"]["can"]
        assert can["tx_dropped"] > 0
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(2.0)
        plant.close()


def test_firmware_exits_cleanly_after_the_plant_closed_the_pty(tmp_path):
    """As the twin: a closed pty is a silent plant; the process exits 0 after --idle-exit (or SIGTERM)."""
    from protocol.mavlink import write_key_file

    write_key_file(tmp_path / "link.key")
    plant = FakePlant()
    p, _ = _start_fw(tmp_path, plant.path, 9, "--idle-exit", "1.0")
    try:
        assert plant.opened.wait(5.0)
        plant.close()
        assert p.wait(5.0) == 0
        log = p.stdout.read()
        assert b"plant closed the CAN pty" in log and b"plant silent" in log
        assert json.loads((tmp_path / "satellite.json").read_text())["firmware"]["periods"] == 0
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(2.0)


@pytest.mark.parametrize("args, mode, match", [
    (["--mav-peer", "0"], 0o600, "--mav-peer must be an integer"),
    (["--update-factor", "9"], 0o600, "--update-factor must be an integer"),
    (["--safe-mode", "panic"], 0o600, "--safe-mode must be fallback or null"),
    (["--vehicle", "7dof"], 0o600, "unknown vehicle"),
    (["--link-timeout", "nan"], 0o600, "--link-timeout must be a finite number"),
    ([], 0o644, "accessible by group/others"),
    (["--can", "/dev/no-such-pty"], 0o600, "cannot open CAN adapter"),
], ids=["peer-port", "update-factor", "safe-mode", "vehicle", "timeout-nan", "key-mode", "no-pty"])
def test_bad_arguments_give_a_clear_error(tmp_path, args, mode, match):
    from protocol.mavlink import write_key_file

    kf = tmp_path / "link.key"
    write_key_file(kf)
    os.chmod(kf, mode)
    base = {"--can": "/dev/null", "--mav-peer": "9", "--key": str(kf)}
    for i in range(0, len(args), 2):
        base[args[i]] = args[i + 1]
    argv = [str(FIRMWARE_BIN), *[x for kv in base.items() for x in kv]]
    res = subprocess.run(argv, capture_output=True, text=True, timeout=20)
    assert res.returncode == 2
    assert "tfr_fw: error:" in res.stderr and match in res.stderr, res.stderr


def _start_twin(tmp_path: Path, pty: str, peer: int) -> tuple[subprocess.Popen, dict]:
    import sys

    ready = tmp_path / "twin.ready"
    argv = [sys.executable, "-m", "satellite_fw.emulated.process", "--vehicle", "3dof", "--can", pty,
            "--mav-peer", str(peer), "--key", str(tmp_path / "link.key"), "--out", str(tmp_path),
            "--ready-file", str(ready)]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    orchestrator.STARTED.append(p.pid)
    t_end = time.monotonic() + 30
    while not ready.exists():
        assert p.poll() is None, p.stdout.read().decode()
        assert time.monotonic() < t_end, "twin not ready"
        time.sleep(0.01)
    return p, json.loads(ready.read_text())


BAD_CAN_LINES = [b"t7FF8" + b"11" * 8 + b"\r",          # unknown id
                 b"t0204AABBCCDD\r",                     # SENS_POS with 4 data bytes
                 b"T000000208" + b"00" * 8 + b"\r",      # extended id
                 b"r0208\r",                             # remote frame
                 b"t0308" + b"00" * 8 + b"\r"]           # THR_CMD_1: a firmware frame, not for the satellite
"""Well-formed LAWICEL lines of CAN frames the satellite must refuse (can_io.c can_rx_push)."""


@pytest.mark.parametrize("kind", ["firmware", "emulated"])
def test_refused_can_frames_are_counted_alike_in_firmware_and_twin(tmp_path, kind):
    """Issue 11 item 12: the twin hard-coded rx_errors 0 in FW_HEARTBEAT and dropped CAN decode errors
    uncounted. Both implementations get the same 5 refused frames before every period; FW_HEARTBEAT
    of period k must say rx_errors = 5 (k + 1) in both."""
    from protocol.can_bus import CanCodec
    from protocol.mavlink import write_key_file
    from sim_plant.vehicle import load_vehicle

    write_key_file(tmp_path / "link.key")
    plant = FakePlant()
    codec, v = CanCodec(), load_vehicle("3dof")
    p = None
    try:
        p, _ = (_start_fw if kind == "firmware" else _start_twin)(tmp_path, plant.path, 9)
        assert plant.opened.wait(10.0)
        seen = {}
        for k in range(6):
            plant.write(b"".join(BAD_CAN_LINES) + _period_lines(codec, v, k))
            t_end = time.monotonic() + 10.0
            while k not in seen:
                assert time.monotonic() < t_end, f"no FW_HEARTBEAT for period {k}"
                try:
                    fid, data = plant.frames.get(timeout=0.5)
                except queue.Empty:
                    continue
                if fid == 0x51:
                    import can

                    _, sig = codec.decode(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
                    seen[int(sig["k"])] = int(sig["rx_errors"])
        assert seen == {k: len(BAD_CAN_LINES) * (k + 1) for k in range(6)}
    finally:
        if p is not None and p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
            p.wait(5.0)
        plant.close()


def test_twin_refuses_to_start_without_a_key_as_the_firmware_does(tmp_path):
    """Issue 11 item 12: the twin ran an unsigned link when started without --key; the C firmware
    refuses. Both exit 2 with one line."""
    import sys

    fw = subprocess.run([str(FIRMWARE_BIN), "--can", "/dev/null", "--mav-peer", "9"], capture_output=True,
                        text=True, timeout=20)
    twin = subprocess.run([sys.executable, "-m", "satellite_fw.emulated.process", "--can", "/dev/null",
                           "--mav-peer", "9"], capture_output=True, text=True, timeout=60)
    assert fw.returncode == twin.returncode == 2
    assert "--key FILE is required" in fw.stderr
    assert twin.stderr.strip().splitlines() == [
        "tfr-hil satellite: error: --key FILE is required: the satellite never runs an unsigned link"]
