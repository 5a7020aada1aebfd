"""`tfr-hil monitor`: live state, plan and solver statistics from Zenoh in the terminal (rich Live).

Connects as a Zenoh client to a running HIL loop (``tfr-hil run`` prints the
endpoint) and subscribes to ``tfr/**``; never publishes. Ctrl-C (or
``--duration``) ends it; the session is closed in ``finally``.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np

from sim_plant.dynamics import quat_to_euler_deg


class MonitorState:
    """Latest samples per topic (filled from Zenoh threads)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.last: dict[str, dict] = {}
        self.solver: list[dict] = []
        self.events: list[dict] = []

    def on_sample(self, sample):
        try:
            d = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        key = str(sample.key_expr)
        with self.lock:
            self.last[key] = d
            if key == "tfr/gs/solver":
                self.solver.append(d)
            if key.endswith("/event") or key == "tfr/gs/ack" and d.get("result") != "ACCEPTED":
                self.events = (self.events + [d])[-6:]

    def render(self):
        from rich.table import Table

        with self.lock:
            last, solver, events = dict(self.last), list(self.solver), list(self.events)
        tab = Table(title="tfr-hil monitor", show_lines=False)
        tab.add_column("item")
        tab.add_column("value")
        clk = last.get("tfr/plant/clock", {})
        tab.add_row("sim time", f"{clk.get('t', 0):.0f} s ({clk.get('mode', '?')}, phase {clk.get('phase', '?')})")
        tr = last.get("tfr/plant/truth")
        if tr:
            tab.add_row("truth", _fmt_state(np.asarray(tr["x"])))
        st = last.get("tfr/gs/state")
        if st:
            tab.add_row("estimate (ground)", _fmt_state(np.asarray(st["x"])) + f"  mode {st['mode']}")
        pl = last.get("tfr/gs/plan")
        if pl:
            X = np.asarray(pl["X"])
            tab.add_row("plan", f"request k={pl['request_k']} -> k_start {pl['k_start']}, end state "
                        + _fmt_state(X[-1]))
        if solver:
            ms = np.array([s["ms"] for s in solver])
            s = solver[-1]
            tab.add_row("solver", f"{len(ms)} solves, median {np.median(ms):.0f} ms, p95 "
                        f"{np.percentile(ms, 95):.0f} ms, misses {sum(x['deadline_miss'] for x in solver)}; last "
                        f"{s['status']} {s['ms']:.0f} ms, {s['iterations']} it, mask {s['mask']}")
        lk = last.get("tfr/gs/link")
        if lk:
            tab.add_row("link (ground)", f"sent {lk.get('sent')}, received {lk.get('received')}, "
                        f"acks {lk.get('acks')}, rejected {lk.get('schedules_rejected')}")
        ls = last.get("tfr/link/stats")
        if ls:
            tab.add_row("link (relay)", " | ".join(
                f"{d}: sent {ls[d]['sent']} lost {ls[d]['lost']} dup {ls[d]['duplicated']}" for d in ("up", "down")))
        for e in events:
            tab.add_row("event", json.dumps(e)[:100])
        return tab


def _fmt_state(x: np.ndarray) -> str:
    if x.size == 13:
        e = quat_to_euler_deg(x[6:10])
        return (f"r {np.round(x[0:3], 3).tolist()} m, |v| {np.linalg.norm(x[3:6]):.4f} m/s, "
                f"rpy {np.round(e, 1).tolist()} deg, |w| {np.degrees(np.linalg.norm(x[10:13])):.2f} deg/s")
    return (f"r {np.round(x[0:2], 3).tolist()} m, |v| {np.linalg.norm(x[2:4]):.4f} m/s, "
            f"theta {np.degrees(x[4]):.1f} deg, w {np.degrees(x[5]):.2f} deg/s")


def run(connect: list[str], duration_s: float | None = None) -> int:
    from rich.console import Console
    from rich.live import Live

    from protocol.bus import open_zenoh

    state = MonitorState()
    z = open_zenoh(connect)
    sub = None
    try:
        sub = z.declare_subscriber("tfr/**", state.on_sample)
        t_end = None if duration_s is None else time.monotonic() + duration_s
        with Live(state.render(), console=Console(stderr=True), refresh_per_second=4) as live:
            while t_end is None or time.monotonic() < t_end:
                time.sleep(0.25)
                live.update(state.render())
    except KeyboardInterrupt:
        pass
    finally:
        if sub is not None:
            sub.undeclare()
        z.close()
    return 0
