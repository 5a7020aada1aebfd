"""Hardware-like wiring of a HIL run: a CAN bus with nodes (``tfr-hil canbus``) and a serial radio
(pairs of serial pseudo-terminals, socat) in place of the plant-owned pty and the UDP sockets.

CAN (``[can] interface = "canbus"``)::

    plant --slcan pty--+
    satellite --pty----+-- tfr-hil canbus (protocol.can_hub) --- canbus.json (command arrival)
    logger --pty-------+   (the logger node writes can.log, candump format)

Radio (``[radio] transport = "serial"``), two socat pty pairs at ``baud``::

    satellite serial:A0 ==pty pair== A1 relay (link emulator) B1 ==pty pair== B0 serial: ground

A pty pair does not limit the rate; the link emulator models the radio (as over UDP) and the
summary reports the bytes each serial line carried per second against the line's 8N1 capacity
(baud / 10 bytes/s).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

PY_CANBUS = ["-m", "protocol.can_hub"]


def start_canbus(pg, py: str, out: Path, echo: bool, wait_file) -> dict[str, str]:
    """Start the bus (nodes plant, satellite, logger) and the logging node; return {node: pty}."""
    argv = [py, *PY_CANBUS, "--nodes", "plant,satellite,logger", "--ready-file", str(out / "canbus.ready"),
            "--out", str(out)] + ["--echo"] * echo
    pg.start("canbus", argv)
    nodes = wait_file(out / "canbus.ready", pg, "canbus")["nodes"]
    pg.start("canlog", [py, *PY_CANBUS, "log", "--channel", nodes["logger"], "--out", str(out / "can.log")])
    return nodes


def start_serial_pairs(pg, out: Path, names: tuple[str, ...], timeout_s: float = 10.0) -> dict[str, tuple[str, str]]:
    """One socat pty pair per name: {name: (end0, end1)} as symlinks in out/tty/ (raw, no echo)."""
    socat = shutil.which("socat")
    if socat is None:
        from testbed.hil.orchestrator import HilError

        raise HilError("--radio serial needs socat (scripts/setup.sh installs it: apt-get install socat)")
    d = out / "tty"
    d.mkdir(exist_ok=True)
    pairs = {}
    for name in names:
        ends = (d / f"{name}0", d / f"{name}1")
        for e in ends:
            e.unlink(missing_ok=True)
        pg.start(f"socat-{name}", [socat, f"pty,raw,echo=0,link={ends[0]}", f"pty,raw,echo=0,link={ends[1]}"])
        pairs[name] = tuple(str(e) for e in ends)
    t_end = time.monotonic() + timeout_s
    while not all(Path(e).exists() for p in pairs.values() for e in p):
        if time.monotonic() > t_end:
            from testbed.hil.orchestrator import HilError

            raise HilError(f"socat did not create the serial pty pairs in {d} within {timeout_s:g} s")
        time.sleep(0.02)
    return pairs


def radio_throughput(relay: dict, baud: int, sim_s: float, wall_s: float) -> dict:
    """Measured throughput of each serial line (satellite line A, ground line B), per direction,
    in bytes per sim second and per wall second, and the busier direction's share of the 8N1
    line capacity baud / 10 [bytes/s] (a full-duplex line carries that much each way)."""
    cap = baud / 10.0
    tr = relay.get("transport", {})
    out = {"baud": baud, "capacity_Bps": cap, "sim_s": round(sim_s, 3), "wall_s": round(wall_s, 3)}
    for side, name in (("a", "satellite_line"), ("b", "ground_line")):
        s = tr.get(side, {})
        line = {"send_errors": int(s.get("send_errors", 0))}
        for key, d in (("bytes_received", "to_relay"), ("bytes_sent", "from_relay")):
            n = int(s.get(key, 0))
            line[d] = {"bytes": n, "Bps_sim": round(n / sim_s, 1) if sim_s > 0 else None,
                       "Bps_wall": round(n / wall_s, 1) if wall_s > 0 else None}
        busiest = max(line["to_relay"]["bytes"], line["from_relay"]["bytes"])
        line["utilisation_sim"] = round(busiest / sim_s / cap, 4) if sim_s > 0 else None
        out[name] = line
    return out


def hardware_summary(sc, out: Path, relay: dict, sim_s: float, wall_s: float) -> dict:
    """Summary entries of the hardware-like wiring (none for the default pty + UDP wiring):
    ``can_bus`` (nodes, frames, command arrival after the sync frame per node) and ``radio``
    (measured serial-line throughput) and ``observer`` (frames copied to it)."""
    import json

    res: dict = {}
    if sc.can.interface == "canbus":
        try:
            bus = json.loads((out / "canbus.json").read_text())
        except (OSError, ValueError):
            bus = {}
        res["can_bus"] = {"interface": "canbus", "frames": bus.get("frames"), "echo": bus.get("echo"),
                          "cmd_arrival_ms": bus.get("cmd_arrival_ms", {}),
                          "nodes": {n: {k: d.get(k, 0) for k in ("rx_from_node", "tx", "tx_dropped_full",
                                                                 "tx_dropped_closed")}
                                    for n, d in bus.get("nodes", {}).items()}}
    if sc.radio.transport == "serial":
        res["radio"] = {"transport": "serial", **radio_throughput(relay, sc.radio.baud, sim_s, wall_s)}
    if sc.radio.observer:
        res["observer"] = relay.get("transport", {}).get("observer", {})
    return res
