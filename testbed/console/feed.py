"""The console's data feed: bus samples -> view records, kept in order for every page.

A *view record* is one Zenoh sample of the run, made ready for the page: states
split into position [m], Euler angles (roll, pitch, yaw, 3-2-1) [deg] and body
rates [deg/s]; ``ts`` is its simulation time [s] (its own ``t``, else the sim time
of the last clock or truth sample before it). Live and replay produce the same
records: live from a Zenoh subscription on ``tfr/**``, replay from the run's
``timeline.jsonl`` (which the orchestrator writes from the same subscription).
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
from pathlib import Path

import numpy as np

from sim_plant.dynamics import quat_to_euler_deg

SKIPPED = ("tfr/sync/",)
"""Key prefixes never shown (the lockstep barrier: two samples a period, no information)."""
STATE_KEYS = ("tfr/plant/truth", "tfr/gs/state")


def split_state(x) -> dict:
    """A 13-element 6DOF state (r, v, q, w) or 6-element 3DOF state (x, y, vx, vy, theta, w)
    as {"pos" [m], "vel" [m/s], "att" [deg], "rate" [deg/s]}."""
    x = np.asarray(x, float)
    if x.size == 13:
        return {"pos": x[0:3].tolist(), "vel": x[3:6].tolist(), "att": quat_to_euler_deg(x[6:10]).tolist(),
                "rate": np.degrees(x[10:13]).tolist()}
    if x.size == 6:
        return {"pos": x[0:2].tolist(), "vel": x[2:4].tolist(), "att": [math.degrees(x[4])],
                "rate": [math.degrees(x[5])]}
    raise ValueError(f"state of {x.size} elements: 13 (6DOF) or 6 (3DOF) expected")


def finite(obj):
    """JSON for the browser has no NaN: NaN and inf become None (null)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, list):
        return [finite(v) for v in obj]
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    return obj


class ViewMaker:
    """Turns bus samples, in arrival order, into view records (keeps the current sim time)."""

    def __init__(self):
        self.t_now = 0.0

    def make(self, key: str, d: dict, wall: float | None = None) -> dict | None:
        if key.startswith(SKIPPED) or not isinstance(d, dict):
            return None
        r = {k: v for k, v in d.items() if k not in ("key", "wall")}
        try:
            if key in STATE_KEYS and "x" in d:
                r.update(split_state(r.pop("x")))
                if "x_ref" in d:
                    r["goal"] = split_state(r.pop("x_ref"))
            elif key == "tfr/gs/plan" and "X" in d:
                parts = [split_state(x) for x in d["X"]]
                for f in ("pos", "att", "rate"):
                    r[f] = [p[f] for p in parts]
                for f in ("X", "U", "x_req", "x_pred"):
                    r.pop(f, None)
        except (ValueError, TypeError):
            return None
        if key in ("tfr/plant/clock", "tfr/plant/truth") and isinstance(d.get("t"), int | float):
            self.t_now = float(d["t"])
        t = d.get("t")
        r["ts"] = float(t) if isinstance(t, int | float) and math.isfinite(t) else self.t_now
        r["key"] = key
        if wall is not None:
            r["wall"] = wall
        return finite(r)


def load_timeline(path: Path) -> list[dict]:
    """The view records of a finished run's ``timeline.jsonl`` (ValueError naming the line if corrupt)."""
    vm, out = ViewMaker(), []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                d = json.loads(line)
                key = d["key"]
            except (ValueError, KeyError, TypeError):
                raise ValueError(f"{path}:{n}: not a timeline record (one JSON object with a 'key' per line)") from None
            r = vm.make(key, d, d.get("wall"))
            if r is not None:
                out.append(r)
    return out


class Feed:
    """View records in arrival order, fanned out to every connected page, plus reply waiters.

    ``push`` may be called from any thread (Zenoh callbacks); everything else runs in the
    asyncio loop given to ``attach``."""

    def __init__(self, records: list[dict] | None = None):
        self.records: list[dict] = list(records or [])
        self.vm = ViewMaker()
        self.loop: asyncio.AbstractEventLoop | None = None
        self.clients: set[asyncio.Queue] = set()
        self.waiters: list[tuple] = []
        self._lock = threading.Lock()

    def attach(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop

    def push(self, key: str, d: dict, wall: float | None = None) -> None:
        with self._lock:
            r = self.vm.make(key, d, wall)
        if r is not None and self.loop is not None:
            self.loop.call_soon_threadsafe(self._dispatch, r)

    def _dispatch(self, r: dict) -> None:
        self.records.append(r)
        for q in self.clients:
            q.put_nowait(r)
        for w in list(self.waiters):
            pred, fut = w
            if not fut.done() and pred(r):
                fut.set_result(r)
                self.waiters.remove(w)

    def wait_for(self, pred) -> asyncio.Future:
        """A future resolved with the first record after now for which ``pred(record)`` holds."""
        fut = self.loop.create_future()
        self.waiters.append((pred, fut))
        return fut

    def forget(self, fut) -> None:
        self.waiters = [w for w in self.waiters if w[1] is not fut]
