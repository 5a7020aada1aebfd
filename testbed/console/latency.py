"""Operator-action latency of the live console, click to confirmation [ms wall], on a paced run.

``tfr-hil bench console`` starts ``tfr-hil run --console --clock paced --factor F`` (the real
processes: plant, satellite, relay, ground station, console) and posts operator actions to the
console's HTTP API with the run's token, as the page does. Each action goes out at a uniformly
random point of the control period, after the previous one was confirmed, so the figures sample
every phase of the period rather than one. The latency is the console's own: from the action's
command on the bus to the reply that confirms it (the satellite's TFR_COMMAND_ACK for *safe*,
*mpc* and *controller*; the plant's event for *pause* and *resume*; the ground's for *target*).

The bound it checks against, in paced and real time: the relay forwards a ground command as it
arrives (testbed/hil/relay.py), the satellite applies it at its next period boundary and acks in
that period, so a command is confirmed at most one period (T / factor wall) plus the processing
after the click.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# one cycle: the commanded safe mode and back, an on-board controller and back, pause and resume
CYCLE = (("safe", {}), ("mpc", {}), ("controller", {"controller": "piecewise"}), ("mpc", {}),
         ("pause", {}), ("resume", {}))


def _wait_ready(path: Path, proc: subprocess.Popen, timeout_s: float) -> dict:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if proc.poll() is not None:
            raise RuntimeError(f"tfr-hil run exited ({proc.returncode}) before its console was up")
        if path.exists():
            return json.loads(path.read_text())
        time.sleep(0.1)
    raise RuntimeError(f"no console within {timeout_s:g} s wall")


def measure(cycles: int = 5, factor: float = 2.0, satellite: str = "emulated", seed: int = 0,
            out: Path | None = None, progress=None) -> dict:
    """Fly a paced run and post ``cycles`` x CYCLE actions; per action the latencies [ms wall]."""
    from sim_plant.vehicle import load_vehicle

    period_wall = load_vehicle("6dof").period / factor  # the run's default vehicle
    out = Path(out or tempfile.mkdtemp(prefix="tfr-console-latency-"))
    out.mkdir(parents=True, exist_ok=True)
    # enough sim time for every action (at most ~2 periods each) and the start-up
    duration = 60.0 + 3.0 * len(CYCLE) * cycles
    cmd = [sys.executable, "-m", "testbed.cli", "run", "--console", "--clock", "paced", "--factor", f"{factor:g}",
           "--failed", "none", "--duration", f"{duration:g}", "--satellite", satellite, "--seed", str(seed),
           "--out", str(out)]
    log = open(out / "bench-console.log", "w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    rng = random.Random(seed)
    lat: dict[str, list[float]] = {}
    failures: list[dict] = []
    try:
        info = _wait_ready(out / "console.ready", proc, 120)
        client = _Client(info["url"], Path(info["token_file"]).read_text().strip())
        t_end = time.monotonic() + 60
        while not any(r.get("key") == "tfr/gs/state" for r in client.get("/api/history")):
            if time.monotonic() > t_end:
                raise RuntimeError("no ground telemetry on the console within 60 s wall")
            time.sleep(0.2)
        n, total = 0, cycles * len(CYCLE)
        for _ in range(cycles):
            for name, body in CYCLE:
                time.sleep(rng.uniform(0.0, period_wall))
                r = client.post(f"/api/action/{name}", body)
                if r.get("status") != "done":
                    failures.append(r)
                else:
                    lat.setdefault(name, []).append(r["latency_ms"])
                n += 1
                if progress:
                    progress(n, total)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)  # the run stops its processes in its finally
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        log.close()
    rows = {k: {"n": len(v), "median_ms": float(np.median(v)), "p95_ms": float(np.percentile(v, 95)),
                "max_ms": float(np.max(v))} for k, v in lat.items()}
    return {"factor": factor, "satellite": satellite, "period_wall_s": period_wall, "actions": rows,
            "not_confirmed": failures, "out": str(out)}


class _Client:
    """The console's HTTP API as the page uses it (stdlib urllib; the token in X-Console-Token)."""

    def __init__(self, url: str, token: str):
        self.url, self.token = url.rstrip("/"), token

    def _req(self, path: str, body: dict | None = None):
        import urllib.error
        import urllib.request

        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method="GET" if body is None else "POST",
                                     headers={"X-Console-Token": self.token, "Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                return json.loads(r.read())
        except urllib.error.HTTPError as e:  # a refused action still answers its record
            return json.loads(e.read())

    def get(self, path: str):
        return self._req(path)

    def post(self, path: str, body: dict) -> dict:
        return self._req(path, body)
