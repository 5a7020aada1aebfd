"""A real MAVLink client on the link: MAVProxy (PyPI) joins a running HIL link as an observer with the
project's dialect (protocol.mavproxy) and the passphrase, and decodes HEARTBEAT and TFR_STATE_ESTIMATE.

Evidence of decoding: MAVProxy forwards to its ``--out`` only the messages it parsed and whose
signature verified with its key; the test reads that output with the project's own parser (signature
checked with sha256(passphrase)). With a wrong passphrase MAVProxy forwards nothing, while its own
heartbeats, signed with its key, show it was running. Loopback only; every process is stopped.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace

import pytest

from protocol.mavlink import MavlinkEndpoint, SigningConfig, dialect, key_from_passphrase
from testbed.hil import orchestrator
from testbed.hil import scenario as scn

pytest.importorskip("MAVProxy", reason="MAVProxy not installed: scripts/setup.sh installs it")

PASSPHRASE = "tfr-hil-observer"
THREE = scn.load(scn.SCENARIO_DIR / "3dof_thr5.toml")


class MavProxy:
    """``python -m protocol.mavproxy`` listening on udpin:127.0.0.1:port, forwarding to ``out``.

    ``set allow_unsigned 0``: MAVProxy's default accepts frames it cannot verify (pymavlink's
    allow-unsigned callback is asked for bad signatures too); an observer of a signed link must not."""

    def __init__(self, tmp_path, passphrase: str, out_port: int):
        self.port = orchestrator.free_udp_port()
        self.lines: list[str] = []
        argv = [sys.executable, "-m", "protocol.mavproxy", "--master", f"udpin:127.0.0.1:{self.port}",
                "--out", f"udpout:127.0.0.1:{out_port}", "--non-interactive", "--state-basedir", str(tmp_path),
                "--default-modules", "signing", "--cmd", f"set allow_unsigned 0; signing key {passphrase}"]
        self.p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                  text=True, start_new_session=True, cwd=str(tmp_path),
                                  env={**os.environ, "PYTHONPATH": os.getcwd()})
        orchestrator.STARTED.append(self.p.pid)
        self.reader = threading.Thread(target=lambda: self.lines.extend(iter(self.p.stdout.readline, "")),
                                       daemon=True)
        self.reader.start()

    def wait_for(self, text: str, timeout_s: float = 120.0) -> None:
        t_end = time.monotonic() + timeout_s
        while not any(text in ln for ln in self.lines):
            assert self.p.poll() is None, "MAVProxy exited:\n" + "".join(self.lines)
            assert time.monotonic() < t_end, f"MAVProxy never printed {text!r}:\n" + "".join(self.lines)
            time.sleep(0.05)

    def stop(self) -> None:
        if self.p.poll() is None:
            os.killpg(self.p.pid, signal.SIGTERM)
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.p.pid, signal.SIGKILL)
                self.p.wait(5)
        self.reader.join(5)


def _collect(ep: MavlinkEndpoint, want: set[str], timeout_s: float) -> list:
    got: list = []
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and want - {r.msg.get_type() for r in got}:
        got += ep.poll()
        time.sleep(0.05)
    return got


def test_mavproxy_observer_decodes_heartbeat_and_state_estimate(tmp_path):
    key = key_from_passphrase(PASSPHRASE)
    pf = tmp_path / "passphrase"
    pf.write_text(PASSPHRASE + "\n")
    os.chmod(pf, 0o600)
    seen = MavlinkEndpoint(250, 1, SigningConfig(key), conn="udpin:127.0.0.1:0")  # MAVProxy's --out
    mp = MavProxy(tmp_path, PASSPHRASE, seen.address[1])
    try:
        mp.wait_for("Setup signing key")
        sc = replace(THREE, duration_s=20.0, radio=replace(THREE.radio, observer=f"udpout:127.0.0.1:{mp.port}",
                                                             passphrase_file=str(pf)))
        s = orchestrator.run_hil(sc, tmp_path / "run")
        got = _collect(seen, {"HEARTBEAT", "TFR_STATE_ESTIMATE"}, 30.0)
    finally:
        mp.stop()
        seen.close()
    types = {(r.msg.get_type(), r.msg.get_srcSystem()) for r in got}
    assert ("HEARTBEAT", 1) in types and ("TFR_STATE_ESTIMATE", 1) in types, (types, "".join(mp.lines))
    assert ("HEARTBEAT", 255) in types  # the ground's frames too: MAVProxy sees both directions
    assert all(r.signed for r in got) and seen.counters.total_rejected() == 0
    assert s["observer"]["sent"] == s["link"]["delivered"]  # every delivered frame went to the observer
    est = [r.msg for r in got if r.msg.get_type() == "TFR_STATE_ESTIMATE"]
    assert all(0 <= m.k <= 20 for m in est)  # decoded fields, not bytes: period indices of this run


def test_mavproxy_with_a_wrong_passphrase_decodes_nothing(tmp_path):
    key = key_from_passphrase(PASSPHRASE)
    seen = MavlinkEndpoint(250, 1, SigningConfig(key), conn="udpin:127.0.0.1:0")
    mp = MavProxy(tmp_path, "not-the-passphrase", seen.address[1])
    mod = dialect()
    try:
        mp.wait_for("Setup signing key")
        sat = MavlinkEndpoint(1, 1, SigningConfig(key, link_id=1, epoch_s=int(time.time())),
                              conn=f"udpout:127.0.0.1:{mp.port}")
        t_end = time.monotonic() + 60
        k = 0
        while sat.counters.rejected.get("bad_signature", 0) == 0 and time.monotonic() < t_end:
            sat.send(mod.MAVLink_heartbeat_message(0, 8, 0, 1, 4, 3), 0.1 * k)
            sat.send(mod.MAVLink_tfr_state_estimate_message(k * 100_000, k, [0.0] * 13, 100.0, 0, 2, 1), 0.1 * k)
            sat.poll()
            k += 1
            time.sleep(0.1)
        forwarded = seen.poll()
        sat.close()
    finally:
        mp.stop()
        seen.close()
    # MAVProxy's own heartbeats, signed with its (other) key, reached us: it was up and listening ...
    assert sat.counters.rejected.get("bad_signature", 0) >= 1, "".join(mp.lines)
    # ... and it forwarded none of our frames: it could not verify them.
    assert forwarded == [] and k >= 1
