"""A CAN bus with nodes (protocol.can_hub, ``tfr-hil canbus``), the plant as a python-can node, and the
serial radio (socat pty pairs) in HIL runs.

Expected values: the runs of the default wiring (plant-owned pty, UDP) flown in the same test on the
same scenario and seed (lockstep is deterministic: the wiring must not change the trajectory); a CAN
bus's delivery rule (every node but the sender, one order); the 8N1 line capacity baud / 10 bytes/s.
Real processes, ptys and sockets only; tests/conftest.py checks no child survives.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import replace

import can
import numpy as np
import pytest

from protocol.can_bus import CanNode, open_bus, open_plant_can
from protocol.can_hub import CanHub, arrival_summary
from testbed.hil import scenario as scn
from testbed.hil.orchestrator import FIRMWARE_BIN, run_hil

THREE = scn.ideal(scn.load(scn.SCENARIO_DIR / "3dof_thr5.toml"))  # noise-free: compares transports on one plant


def _wait_open(hub: CanHub, names) -> None:
    """python-can's slcan open does not wait for the adapter's replies: wait until it is on the bus."""
    t_end = time.monotonic() + 5
    while not all(hub.adapters[n].is_open for n in names):
        assert time.monotonic() < t_end, "slcan nodes did not open"
        time.sleep(0.01)


def _collect(bus: can.BusABC, out: list, stop: threading.Event) -> None:
    while not stop.is_set():
        m = bus.recv(0.05)
        if m is not None:
            out.append((m.arbitration_id, bytes(m.data)))


@pytest.mark.parametrize("echo", [False, True], ids=["no-echo", "echo"])
def test_every_node_sees_every_frame_in_one_order(echo):
    hub = CanHub(["a", "b", "c", "closed"], echo=echo)
    buses = {n: open_bus("slcan", hub.paths[n]) for n in "abc"}
    _wait_open(hub, "abc")
    got = {n: [] for n in "abc"}
    stop = threading.Event()
    readers = [threading.Thread(target=_collect, args=(buses[n], got[n], stop)) for n in "abc"]
    for t in readers:
        t.start()
    try:
        def burst(src: str, base: int) -> None:
            for i in range(40):
                buses[src].send(can.Message(arbitration_id=base, data=i.to_bytes(2, "little"), is_extended_id=False))

        senders = [threading.Thread(target=burst, args=("a", 0x100)), threading.Thread(target=burst, args=("c", 0x200))]
        for t in senders:
            t.start()
        for t in senders:
            t.join()
        t_end = time.monotonic() + 10
        want = {"a": 40 + 40 * echo, "b": 80, "c": 40 + 40 * echo}
        while any(len(got[n]) < want[n] for n in "abc") and time.monotonic() < t_end:
            time.sleep(0.02)
    finally:
        stop.set()
        for t in readers:
            t.join()
        for b in buses.values():
            b.shutdown()
        st = hub.stats()
        hub.close()
    assert {n: len(got[n]) for n in "abc"} == want
    assert sorted(got["b"]) == sorted([(0x100, i.to_bytes(2, "little")) for i in range(40)]
                                      + [(0x200, i.to_bytes(2, "little")) for i in range(40)])
    if echo:  # one global order: every node saw the same sequence
        assert got["a"] == got["b"] == got["c"]
    else:
        assert [f for f in got["b"] if f[0] == 0x200] == got["a"] and [f for f in got["b"] if f[0] == 0x100] == got["c"]
    assert st["nodes"]["closed"]["tx_dropped_closed"] == 80  # a node that never opened gets nothing


def test_command_arrival_is_measured_from_the_sync_frame():
    hub = CanHub(["plant", "fw"])
    plant, fw = (open_bus("slcan", hub.paths[n]) for n in ("plant", "fw"))
    _wait_open(hub, ("plant", "fw"))
    try:
        for k in range(5):
            plant.send(can.Message(arbitration_id=0x10, is_extended_id=False,
                                   data=(k * 10**6).to_bytes(5, "little") + k.to_bytes(3, "little")))
            m = fw.recv(5.0)
            assert m is not None and m.arbitration_id == 0x10
            for fid in (0x30, 0x31):
                fw.send(can.Message(arbitration_id=fid, is_extended_id=False, data=k.to_bytes(2, "little") + bytes(6)))
            time.sleep(0.05)
        st = hub.stats()
    finally:
        plant.shutdown()
        fw.shutdown()
        hub.close()
    arr = st["cmd_arrival_ms"]["fw"]
    assert arr["n"] == 5 and 0 < arr["p50"] <= arr["p95"] <= arr["max"]
    assert "plant" not in st["cmd_arrival_ms"]


def test_arrival_summary_percentiles():
    s = arrival_summary([i * 1e-3 for i in range(1, 101)])  # 1..100 ms: numpy's linear percentiles
    assert s == {"n": 100, "p50": 50.5, "p95": 95.05, "max": 100.0}


def test_plant_joins_a_virtual_bus_as_a_node():
    plant = open_plant_can("virtual", "tfr-test-bus")
    other = can.Bus(interface="virtual", channel="tfr-test-bus")
    try:
        assert plant.is_open and plant.send(can.Message(arbitration_id=0x10, data=bytes(8), is_extended_id=False))
        assert other.recv(2.0).arbitration_id == 0x10
        other.send(can.Message(arbitration_id=0x30, data=bytes(8), is_extended_id=False))
        plant.set_time(12.5)
        m = plant.recv(2.0)
        assert m.arbitration_id == 0x30 and m.timestamp == 12.5  # re-stamped with sim time
    finally:
        plant.close()
        other.shutdown()


@pytest.mark.parametrize("kw, match", [
    ({"interface": "nosuchcan", "channel": "x"}, "unknown CAN interface 'nosuchcan'"),
    ({"interface": "slcan", "channel": None}, "needs --can-channel"),
    ({"interface": "slcan", "channel": "/dev/no-such-adapter"}, "cannot open CAN interface slcan"),
    ({"interface": "virtual", "channel": "x", "bitrate": 5}, "bitrate must be"),
], ids=["interface", "no-channel", "no-device", "bitrate"])
def test_bad_can_interface_is_a_clear_error(kw, match):
    with pytest.raises(ValueError, match=match):
        CanNode(**kw)


def test_plant_with_a_bad_can_interface_exits_2_with_one_line():
    res = subprocess.run([sys.executable, "-m", "sim_plant.process", "--can-interface", "slcan", "--can-channel",
                          "/dev/no-such-adapter"], capture_output=True, text=True, timeout=60)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and "cannot open CAN interface slcan" in lines[0], res.stderr


@pytest.mark.parametrize("d, match", [
    ({"can": {"interface": "socketcan"}}, r"\[can\] interface = 'socketcan': must be one of pty, canbus"),
    ({"can": {"bitrate": 5}}, r"\[can\] bitrate = 5: must be one of 10000, 20000, 50000"),
    ({"radio": {"transport": "carrier-pigeon"}}, r"\[radio\] transport = 'carrier-pigeon': must be one of"),
    ({"radio": {"baud": 12345}}, r"\[radio\] baud = 12345: must be one of 9600"),
    ({"radio": {"observer": "udpout:127.0.0.1"}}, r"\[radio\] observer = .*bad connection string"),
    ({"radio": {"bogus": 1}}, "unknown keys"),
], ids=["can-interface", "can-bitrate", "transport", "baud", "observer", "unknown-key"])
def test_bad_wiring_in_a_scenario_is_refused(d, match):
    with pytest.raises(ValueError, match=match):
        scn.from_dict(d)


def test_run_with_a_bad_radio_flag_exits_2(tmp_path):
    res = subprocess.run([sys.executable, "-m", "testbed.cli", "run", "--radio", "serial", "--baud", "1234",
                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and "--baud: invalid choice: 1234 (choose from 9600" in lines[-1]
    assert "Traceback" not in res.stderr


# ------------------------------------------------------------------ whole runs

needs_fw = pytest.mark.skipif(not os.access(FIRMWARE_BIN, os.X_OK), reason="C firmware not built")
needs_socat = pytest.mark.skipif(shutil.which("socat") is None, reason="socat missing: scripts/setup.sh installs it")


@needs_fw
@needs_socat
def test_firmware_on_the_bus_and_serial_radio_fly_todays_trajectory(tmp_path):
    """Acceptance: the firmware as a bus node (tfr-hil canbus, own pty; plant another node) gives the
    trajectory of today's wiring; the same over serial pty pairs at 57600 baud completes and reports
    the measured line throughput."""
    sc = replace(THREE, duration_s=70.0, satellite=replace(THREE.satellite, kind="firmware"))
    ref = run_hil(sc, tmp_path / "pty")
    bus = run_hil(replace(sc, can=replace(sc.can, interface="canbus")), tmp_path / "bus")
    ser = run_hil(replace(sc, can=replace(sc.can, interface="canbus"), radio=replace(sc.radio, transport="serial")),
                  tmp_path / "serial")
    X = {n: np.load(tmp_path / n / "truth.npz")["X"] for n in ("pty", "bus", "serial")}
    assert ref["completed"], ref
    for s, name in ((bus, "bus"), (ser, "serial")):
        assert X[name].shape == X["pty"].shape
        assert np.array_equal(X[name], X["pty"]), f"{name}: max |dx| {np.abs(X[name] - X['pty']).max()}"
        assert s["completed"] and s["schedule_verdicts"] == ref["schedule_verdicts"]
        arr = s["can_bus"]["cmd_arrival_ms"]["satellite"]
        assert arr["n"] == 70 and arr["p50"] <= arr["p95"] <= arr["max"]
        assert s["can_bus"]["nodes"]["logger"]["tx_dropped_full"] == 0
    # the logging node's candump file holds what the plant's adapter logged in today's wiring
    log_bus, log_pty = ((tmp_path / n / "can.log").read_text().splitlines() for n in ("bus", "pty"))
    assert len(log_bus) == len(log_pty) and {ln.split()[2] for ln in log_bus} == {ln.split()[2] for ln in log_pty}
    r = ser["radio"]
    assert r["baud"] == 57600 and r["capacity_Bps"] == 5760.0
    up = r["satellite_line"]["to_relay"]
    assert up["bytes"] > 0 and up["Bps_sim"] == pytest.approx(up["bytes"] / 70.0, rel=1e-3)
    assert r["ground_line"]["from_relay"]["bytes"] == up["bytes"]  # lossless link: all of it reached the ground
    assert 0 < r["satellite_line"]["utilisation_sim"] < 1
    assert "radio" not in ref and "can_bus" not in ref  # the default summary is unchanged


@needs_fw
def test_real_time_run_over_the_bus_reports_command_arrival(tmp_path):
    sc = replace(THREE, duration_s=6.0, clock=replace(THREE.clock, mode="realtime"),
                 satellite=replace(THREE.satellite, kind="firmware"), can=replace(THREE.can, interface="canbus"))
    s = run_hil(sc, tmp_path)
    arr = s["can_bus"]["cmd_arrival_ms"]["satellite"]
    assert arr["n"] == 6 - s["watchdog_trips"] and arr["p50"] <= arr["p95"] <= arr["max"]


def test_hardware_guide_can_table_is_generated_from_the_dbc(tmp_path, monkeypatch):
    from protocol import boarddoc

    assert boarddoc.main(["--check"]) == 0, "docs/hardware.md CAN table is stale: run python -m protocol.boarddoc"
    import cantools

    db = cantools.database.load_file(str(boarddoc.DBC_PATH))
    text = boarddoc.DOC_PATH.read_text()
    assert all(f"| 0x{m.frame_id:03X} | `{m.name}` |" in text for m in db.messages)
    stale = tmp_path / "hardware.md"
    stale.write_text(f"x\n{boarddoc.BEGIN}\n| old |\n{boarddoc.END}\ny\n")
    monkeypatch.setattr(boarddoc, "DOC_PATH", stale)
    assert boarddoc.main(["--check"]) == 1 and boarddoc.main([]) == 0 and boarddoc.main(["--check"]) == 0
    assert stale.read_text().startswith("x\n") and stale.read_text().endswith("\ny\n")
