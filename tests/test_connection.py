"""MAVLink endpoints by connection string (protocol.connection), passphrase keys, and the same in the
C firmware (serial HAL, SHA-256 key). Expected values: the grammar of MAVProxy / pymavlink connection
strings; FIPS 180-2 (SHA-256 test vector); MAVProxy's signing module (key = sha256(ascii passphrase)).
Real sockets and ptys on the loopback only."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
import tty

import pytest

from protocol.connection import BadConnection, ConnSpec, StreamFramer, parse_connection
from protocol.mavlink import (
    FrameParser,
    KeyFileError,
    MavlinkEndpoint,
    SigningConfig,
    dialect,
    key_from_passphrase,
    load_passphrase_file,
    load_signing_key,
    write_key_file,
)

FIPS_ABC = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
"""SHA-256("abc"), FIPS 180-2 appendix B.1."""


@pytest.mark.parametrize("text, spec", [
    ("udpin:127.0.0.1:14550", ConnSpec("udpin", "127.0.0.1", 14550)),
    ("udp:127.0.0.1:0", ConnSpec("udpin", "127.0.0.1", 0)),
    ("udpout:localhost:14550", ConnSpec("udpout", "127.0.0.1", 14550)),
    ("tcpin:127.0.0.1:5760", ConnSpec("tcpin", "127.0.0.1", 5760)),
    ("tcp:10.1.2.3:5760", ConnSpec("tcp", "10.1.2.3", 5760)),
    ("serial:/dev/ttyUSB0:57600", ConnSpec("serial", device="/dev/ttyUSB0", baud=57600)),
    ("serial:/dev/serial/by-id/usb-FTDI:x:115200", ConnSpec("serial", device="/dev/serial/by-id/usb-FTDI:x",
                                                             baud=115200)),
], ids=["udpin", "udp-alias", "udpout-localhost", "tcpin", "tcp", "serial", "serial-colon-in-path"])
def test_connection_strings_parse(text, spec):
    assert parse_connection(text) == spec
    assert parse_connection(str(spec)) == spec


@pytest.mark.parametrize("text, match", [
    ("14550", "expected KIND"), ("udpx:127.0.0.1:1", "unknown kind"), ("udpin:127.0.0.1", "HOST:PORT"),
    ("udpin:127.0.0.256:1", "IPv4"), ("udpin:example.org:1", "IPv4"), ("udpin:127.0.0.1:70000", "0..65535"),
    ("udpout:127.0.0.1:0", "peer's port"), ("serial:/dev/ttyUSB0:57601", "baud"),
    ("serial:/dev/ttyUSB0", "DEVICE:BAUD"),
], ids=["no-kind", "kind", "no-port", "octet", "hostname", "port-range", "udpout-port0", "baud", "no-baud"])
def test_bad_connection_strings_name_the_problem(text, match):
    with pytest.raises(BadConnection, match=match) as e:
        parse_connection(text)
    assert "allowed: udpin:HOST:PORT" in str(e.value) and "\n" not in str(e.value)


def test_passphrase_key_is_mavproxys_sha256():
    assert key_from_passphrase("abc").hex() == FIPS_ABC
    # MAVProxy's signing module: hashlib.sha256(passphrase.encode('ascii')).digest()
    assert key_from_passphrase("tfr-hil-demo") == hashlib.sha256(b"tfr-hil-demo").digest()
    for bad in ("", "two words", "caf\u00e9", "x" * 65):
        with pytest.raises(KeyFileError, match="printable ASCII"):
            key_from_passphrase(bad)


def test_passphrase_file_and_key_choice(tmp_path):
    pf = tmp_path / "pass"
    pf.write_text("abc\n")
    os.chmod(pf, 0o600)
    assert load_passphrase_file(pf).hex() == FIPS_ABC
    kf = tmp_path / "link.key"
    key = write_key_file(kf)
    assert load_signing_key(kf, None) == key and load_signing_key(None, pf).hex() == FIPS_ABC
    with pytest.raises(KeyFileError, match="exactly one of"):
        load_signing_key(kf, pf)
    os.chmod(pf, 0o644)
    with pytest.raises(KeyFileError, match="group/others"):
        load_passphrase_file(pf)
    pf.write_text("abc\ndef\n")
    os.chmod(pf, 0o600)
    with pytest.raises(KeyFileError, match="exactly one line"):
        load_passphrase_file(pf)


def test_stream_framer_cuts_frames_split_anywhere():
    key = key_from_passphrase("abc")
    mod = dialect()
    from protocol.mavlink import FrameEncoder

    enc = FrameEncoder(1, 1, SigningConfig(key))
    frames = [enc.encode(mod.MAVLink_heartbeat_message(0, 8, 0, i, 4, 3), 0.1 * i) for i in range(5)]
    stream = b"\x00junk" + b"".join(frames)
    for cut in (1, 3, 7, 50):
        f, parser, got = StreamFramer(), FrameParser(SigningConfig(key)), []
        for i in range(0, len(stream), cut):
            for chunk in f.feed(stream[i:i + cut]):
                got += parser.parse(chunk)[0]
        assert [r.msg.custom_mode for r in got] == list(range(5))
        assert parser.counters.rejected == {"bad_magic": 1}


def _pair(kind_a: str, kind_b_fmt: str, key: bytes):
    a = MavlinkEndpoint(1, 1, SigningConfig(key, link_id=1), conn=kind_a)
    b = MavlinkEndpoint(255, 190, SigningConfig(key, link_id=2), conn=kind_b_fmt.format(port=a.address[1]))
    return a, b


@pytest.mark.parametrize("a, b", [("udpin:127.0.0.1:0", "udpout:127.0.0.1:{port}"),
                                  ("tcpin:127.0.0.1:0", "tcp:127.0.0.1:{port}")], ids=["udp", "tcp"])
def test_signed_round_trip_over_connection_strings(a, b):
    key = key_from_passphrase("abc")
    sat, gnd = _pair(a, b, key)
    mod = dialect()
    try:
        got_sat, got_gnd = [], []
        t_end = time.monotonic() + 5
        k = 0
        while (not got_sat or not got_gnd) and time.monotonic() < t_end:
            gnd.send(mod.MAVLink_heartbeat_message(6, 8, 0, k, 4, 3), 0.01 * k)
            got_sat += sat.poll()
            if got_sat:  # udpin / tcpin answer whoever spoke
                sat.send(mod.MAVLink_heartbeat_message(0, 8, 0, 7, 4, 3), 0.01 * k)
            got_gnd += gnd.poll()
            k += 1
            time.sleep(0.01)
        assert got_sat and all(r.signed for r in got_sat)
        assert got_gnd and got_gnd[0].msg.custom_mode == 7 and got_gnd[0].signed
        assert sat.counters.total_rejected() == 0 and gnd.counters.total_rejected() == 0
    finally:
        sat.close()
        gnd.close()


def test_serial_endpoint_on_a_pty_speaks_signed_frames():
    """serial:PTY:57600 against the pty's master side (a radio modem's other end)."""
    key = key_from_passphrase("abc")
    master, slave = os.openpty()
    tty.setraw(master)
    try:
        ep = MavlinkEndpoint(1, 1, SigningConfig(key), conn=f"serial:{os.ttyname(slave)}:57600")
        mod = dialect()
        frame = ep.send(mod.MAVLink_heartbeat_message(0, 8, 0, 42, 4, 3), 1.0)
        assert os.read(master, 512) == frame
        from protocol.mavlink import FrameEncoder

        enc = FrameEncoder(255, 190, SigningConfig(key, link_id=2))
        wire = enc.encode(mod.MAVLink_heartbeat_message(6, 8, 0, 5, 4, 3), 2.0)
        os.write(master, wire[:9])
        assert ep.poll() == []  # half a frame: wait for the rest, nothing rejected
        os.write(master, wire[9:])
        t_end = time.monotonic() + 2
        got = []
        while not got and time.monotonic() < t_end:
            got = ep.poll()
        assert [r.msg.custom_mode for r in got] == [5] and ep.counters.total_rejected() == 0
        ep.close()
    finally:
        os.close(master)
        os.close(slave)


def test_serial_device_that_does_not_exist_is_a_clear_error():
    with pytest.raises(BadConnection, match="cannot open serial device /dev/no-such-tty"):
        MavlinkEndpoint(1, 1, None, conn="serial:/dev/no-such-tty:57600")


@pytest.mark.parametrize("module, extra", [
    ("groundstation.daemon", ["--vehicle", "3dof"]),
    ("satellite_fw.emulated.process", ["--vehicle", "3dof", "--can", "/dev/null"]),
], ids=["ground", "satellite"])
@pytest.mark.parametrize("args, match", [
    (["--mav", "udpin:127.0.0.1"], "bad connection string"),
    (["--mav", "serial:/dev/no-such-tty:57600"], "cannot open serial device"),
    (["--mav", "udpout:127.0.0.1:9", "--mav-peer", "9"], "exactly one of --mav"),
    (["--mav", "udpout:127.0.0.1:9", "--passphrase-file", "{tmp}/nopass"], "cannot read signing passphrase"),
    (["--mav", "udpout:127.0.0.1:9", "--passphrase-file", "{tmp}/pass", "--key", "{tmp}/link.key"],
     "exactly one of --key"),
], ids=["bad-string", "no-device", "both-endpoints", "no-passphrase-file", "key-and-passphrase"])
def test_bad_endpoint_or_key_exits_2_with_one_line(tmp_path, module, extra, args, match):
    write_key_file(tmp_path / "link.key")
    (tmp_path / "pass").write_text("abc\n")
    os.chmod(tmp_path / "pass", 0o600)
    args = [a.format(tmp=tmp_path) for a in args]
    if "--key" not in args and "--passphrase-file" not in args:
        args += ["--key", str(tmp_path / "link.key")]
    res = subprocess.run([sys.executable, "-m", module, *extra, *args], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and match in lines[0], res.stderr


# ------------------------------------------------------------------ the C firmware

def _fw_or_skip():
    """The firmware binary; the set-up always builds it, so a missing one fails (never skipped)."""
    from testbed.hil.orchestrator import FIRMWARE_BIN

    assert os.access(FIRMWARE_BIN, os.X_OK), f"C firmware not built ({FIRMWARE_BIN}): run scripts/setup.sh"
    return FIRMWARE_BIN


@pytest.mark.parametrize("args, match", [
    (["--mav", "udpin:127.0.0.1"], "bad connection string"),
    (["--mav", "tcp:127.0.0.1:5760"], "udpin:, udpout: or serial:"),
    (["--mav", "serial:/dev/no-such-tty:57600"], "cannot open serial device"),
    (["--mav", "serial:/dev/ttyUSB0:1234"], "baud"),
    (["--mav", "udpout:127.0.0.1:9", "--mav-peer", "9"], "exactly one of --mav"),
    (["--mav", "udpout:127.0.0.1:9", "--passphrase-file", "{tmp}/pass", "--key", "{tmp}/link.key"],
     "exactly one of --key"),
    (["--mav", "udpout:127.0.0.1:9", "--passphrase-file", "{tmp}/badpass"], "printable ASCII"),
], ids=["bad-string", "tcp", "no-device", "baud", "both-endpoints", "key-and-passphrase", "bad-passphrase"])
def test_firmware_bad_endpoint_or_passphrase_exits_2(tmp_path, args, match):
    fw = _fw_or_skip()
    write_key_file(tmp_path / "link.key")
    for name, text in (("pass", "abc\n"), ("badpass", "two words\n")):
        (tmp_path / name).write_text(text)
        os.chmod(tmp_path / name, 0o600)
    args = [a.format(tmp=tmp_path) for a in args]
    if "--key" not in args and "--passphrase-file" not in args:
        args += ["--key", str(tmp_path / "link.key")]
    from tests.test_firmware_loop import FakePlant

    plant = FakePlant()
    try:
        res = subprocess.run([str(fw), "--vehicle", "3dof", "--can", plant.path, *args], capture_output=True,
                             text=True, timeout=20)
    finally:
        plant.close()
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and "tfr_fw: error:" in lines[0] and match in lines[0], res.stderr


def test_firmware_over_serial_with_a_passphrase_key(tmp_path):
    """tfr_fw --mav serial:PTY:57600 --passphrase-file: its frames verify with sha256(passphrase) (what
    MAVProxy derives), a ground heartbeat signed with that key is accepted, and a period's
    TFR_STATE_ESTIMATE arrives as whole frames on the byte stream."""
    from protocol.can_bus import CanCodec
    from protocol.mavlink import FrameEncoder
    from sim_plant.vehicle import load_vehicle
    from tests.test_firmware_loop import FakePlant, _period_lines, _wait_cmd

    fw = _fw_or_skip()
    pf = tmp_path / "pass"
    pf.write_text("tfr-hil-demo\n")
    os.chmod(pf, 0o600)
    key = hashlib.sha256(b"tfr-hil-demo").digest()
    master, slave = os.openpty()
    tty.setraw(master)
    os.set_blocking(master, False)
    plant = FakePlant()
    p = subprocess.Popen([str(fw), "--vehicle", "3dof", "--can", plant.path, "--mav",
                          f"serial:{os.ttyname(slave)}:57600", "--passphrase-file", str(pf), "--out", str(tmp_path),
                          "--ready-file", str(tmp_path / "fw.ready")], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, start_new_session=True)
    from testbed.hil import orchestrator

    orchestrator.STARTED.append(p.pid)
    try:
        assert plant.opened.wait(10), "firmware never opened the CAN adapter"
        codec, v = CanCodec(), load_vehicle("3dof")
        parser, framer, got = FrameParser(SigningConfig(key)), StreamFramer(), []
        enc = FrameEncoder(255, 190, SigningConfig(key, link_id=2))
        mod = dialect()
        for k in range(3):
            os.write(master, enc.encode(mod.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), k))
            plant.write(_period_lines(codec, v, k))
            _wait_cmd(plant, k)
        t_end = time.monotonic() + 5
        while time.monotonic() < t_end and {"HEARTBEAT", "TFR_STATE_ESTIMATE"} - {r.msg.get_type() for r in got}:
            try:
                data = os.read(master, 4096)
            except BlockingIOError:
                time.sleep(0.02)
                continue
            for chunk in framer.feed(data):
                got += parser.parse(chunk)[0]
        types = {r.msg.get_type() for r in got}
        assert {"HEARTBEAT", "TFR_STATE_ESTIMATE"} <= types, types
        assert parser.counters.total_rejected() == 0 and all(r.signed for r in got)
    finally:
        p.send_signal(15)
        p.wait(10)
        plant.close()
        os.close(master)
        os.close(slave)
    sat = json.loads((tmp_path / "satellite.json").read_text())
    assert sat["accepted_frames"] >= 3 and sat["wire_rejected"] == {}  # our heartbeats verified in C
