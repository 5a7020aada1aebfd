"""A CAN bus with nodes for one machine: one slcan (LAWICEL) adapter on a pseudo-terminal per node.

``tfr-hil canbus`` (``python -m protocol.can_hub``) stands in for a bus with a USB-CAN adapter
per node: the plant, the satellite (C firmware or twin) and a logger each open their own pty
with python-can's ``slcan`` interface (or, in C, as a serial port), exactly as they would open
``/dev/ttyACM0`` with a real adapter on a real bus::

    plant --slcan pty--+
    satellite --pty----+-- hub: every frame to every other open node, one global order
    logger --pty-------+        (a node sees its own frames only with --echo)

Ordering: a frame is forwarded under one lock in the order frames arrive, so every node sees
the same sequence, as on a wire where arbitration serialises frames. A node that has not opened
its channel (LAWICEL ``O``/``L``) gets nothing, like a closed adapter. No write ever blocks
(``SlcanPtyServer``'s bounded, dropping buffers; pty deadlock trap in the integration notes).

Timing: the hub stamps each frame with its wall clock on arrival. For every node that sends
THR_CMD_n it records when the last command frame of period k arrived after the PLANT_SYNC of k
(``cmd_arrival_ms``: p50 / p95 / max), the real-time budget a board must meet.

``python -m protocol.can_hub log --channel PTY --out can.log`` is the logging node: it listens
(``L``, listen-only), stamps frames with the sim time of the last PLANT_SYNC and writes a
candump-format log (``protocol.logs.CanLogWriter``).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import can
import numpy as np

from protocol.can_bus import SlcanPtyServer

SYNC_ID = 0x10
THR_CMD_IDS = (0x30, 0x31, 0x32)


def _sync_k(data: bytes) -> int:
    """PLANT_SYNC k (bits 40..63, little-endian) mod 2^16, the THR_CMD k16 it answers."""
    return int.from_bytes(bytes(data[5:8]), "little") & 0xFFFF


def _sync_time_s(data: bytes) -> float:
    """PLANT_SYNC time_us (bits 0..39) [s]."""
    return int.from_bytes(bytes(data[0:5]), "little") * 1e-6


class CanHub:
    """The bus: ``nodes`` names, one :class:`SlcanPtyServer` each (``paths[name]``)."""

    def __init__(self, nodes: list[str], echo: bool = False) -> None:
        if len(set(nodes)) != len(nodes) or not nodes:
            raise ValueError(f"node names must be distinct and non-empty, got {nodes}")
        self.echo = echo
        self._lock = threading.Lock()
        self.t0 = time.monotonic()
        self.frames = 0
        self.rx: Counter[str] = Counter()
        self._sync_at: dict[int, float] = {}
        self._cmd_last: dict[tuple[str, int], float] = {}
        self.cmd_arrival_s: dict[str, list[float]] = {}
        self.adapters: dict[str, SlcanPtyServer] = {}
        for name in nodes:
            self.adapters[name] = SlcanPtyServer(listeners=[self._forwarder(name)], queue_frames=False)

    @property
    def paths(self) -> dict[str, str]:
        return {n: a.path for n, a in self.adapters.items()}

    def _forwarder(self, src: str):
        def on_frame(msg: can.Message) -> None:
            with self._lock:
                now = time.monotonic()
                self.frames += 1
                self.rx[src] += 1
                self._time(src, msg, now)
                for name, ad in self.adapters.items():
                    if name != src or self.echo:
                        ad.send(msg)
        return on_frame

    # A period's command is complete when its last THR_CMD frame is in: arrival(k) = max over the
    # frames of k of (t_frame - t_sync(k)), closed when the next sync goes out.
    def _time(self, src: str, msg: can.Message, now: float) -> None:
        if msg.is_extended_id or msg.is_remote_frame:
            return
        if msg.arbitration_id == SYNC_ID and len(msg.data) == 8:
            self._close_periods()
            self._sync_at[_sync_k(msg.data)] = now
        elif msg.arbitration_id in THR_CMD_IDS and len(msg.data) == 8:
            k16 = int.from_bytes(bytes(msg.data[0:2]), "little")
            t_sync = self._sync_at.get(k16)
            if t_sync is not None:
                key = (src, k16)
                self._cmd_last[key] = max(self._cmd_last.get(key, 0.0), now - t_sync)

    def _close_periods(self) -> None:
        for (node, _), dt in self._cmd_last.items():
            self.cmd_arrival_s.setdefault(node, []).append(dt)
        self._cmd_last.clear()
        if len(self._sync_at) > 8:
            for k in sorted(self._sync_at)[:-8]:
                del self._sync_at[k]

    def stats(self) -> dict:
        with self._lock:
            self._close_periods()
            out = {"nodes": {}, "frames": self.frames, "echo": self.echo,
                   "wall_s": round(time.monotonic() - self.t0, 3)}
            for name, ad in self.adapters.items():
                out["nodes"][name] = {"pty": ad.path, "rx_from_node": self.rx[name], "open": ad.is_open,
                                      "bitrate_cmd": ad.bitrate_cmd, **dict(ad.counters)}
            out["cmd_arrival_ms"] = {n: arrival_summary(v) for n, v in self.cmd_arrival_s.items()}
        return out

    def close(self) -> None:
        for ad in self.adapters.values():
            ad.close()


def arrival_summary(dts_s: list[float]) -> dict:
    """p50 / p95 / max [ms] and the count of command arrivals after the sync frame."""
    a = np.asarray(dts_s, float) * 1e3
    if a.size == 0:
        return {"n": 0, "p50": None, "p95": None, "max": None}
    return {"n": int(a.size), "p50": round(float(np.percentile(a, 50)), 3),
            "p95": round(float(np.percentile(a, 95)), 3), "max": round(float(a.max()), 3)}


# ------------------------------------------------------------------ the logging node


def run_logger(interface: str, channel: str, bitrate: int, out: Path, stop: threading.Event) -> int:
    """Listen on the bus, write every frame to ``out`` (candump format) stamped with sim time."""
    from protocol.can_bus import open_bus
    from protocol.logs import CanLogWriter

    log = CanLogWriter(out)
    bus = open_bus(interface, channel, bitrate, listen_only=True)
    t_sim = 0.0
    try:
        while not stop.is_set():
            msg = bus.recv(0.2)
            if msg is None:
                continue
            if msg.arbitration_id == SYNC_ID and not msg.is_extended_id and len(msg.data) == 8:
                t_sim = _sync_time_s(msg.data)
            msg.is_rx = True
            log.write(msg, t_sim)
    finally:
        bus.shutdown()
        log.stop()
    return log.frames


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tfr-hil canbus", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd")
    ap.add_argument("--nodes", default="plant,satellite,logger", help="comma-separated node names")
    ap.add_argument("--echo", action="store_true", help="nodes also receive their own frames")
    ap.add_argument("--ready-file", type=Path, help="write {nodes: {name: pty}, pid} here once open")
    ap.add_argument("--out", type=Path, help="write canbus.json (counters, command arrival) here at exit")
    lg = sub.add_parser("log", help="the logging node: candump-format log of every frame")
    lg.add_argument("--interface", default="slcan")
    lg.add_argument("--channel", required=True)
    lg.add_argument("--bitrate", type=int, default=500_000)
    lg.add_argument("--out", type=Path, required=True, dest="log_out", help="log file (.log candump, .asc, .csv)")
    a = ap.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        if a.cmd == "log":
            n = run_logger(a.interface, a.channel, a.bitrate, a.log_out, stop)
            print(f"canbus log: {n} frames -> {a.log_out}", file=sys.stderr)
            return 0
        hub = CanHub([n for n in a.nodes.split(",") if n], echo=a.echo)
    except (ValueError, can.CanError, OSError) as e:
        print(f"tfr-hil canbus: error: {e}", file=sys.stderr)
        return 2
    try:
        if a.ready_file:
            tmp = a.ready_file.with_suffix(".tmp")
            tmp.write_text(json.dumps({"nodes": hub.paths, "pid": os.getpid()}))
            tmp.replace(a.ready_file)
        for name, path in hub.paths.items():
            print(f"canbus: node {name}: slcan pty {path}", file=sys.stderr, flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        if a.out:
            a.out.mkdir(parents=True, exist_ok=True)
            (a.out / "canbus.json").write_text(json.dumps(hub.stats(), indent=1))
        hub.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
