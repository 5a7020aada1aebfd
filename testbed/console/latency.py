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
    import httpx

    period_wall = 1.0 / factor  # the vehicle's control period is 1 s (vehicle TOML)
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
        token = Path(info["token_file"]).read_text().strip()
        with httpx.Client(base_url=info["url"], headers={"X-Console-Token": token}, timeout=30) as c:
            t_end = time.monotonic() + 60
            while not any(r.get("key") == "tfr/gs/state" for r in c.get("/api/history").json()):
                if time.monotonic() > t_end:
                    raise RuntimeError("no ground telemetry on the console within 60 s wall")
                time.sleep(0.2)
            n, total = 0, cycles * len(CYCLE)
            for _ in range(cycles):
                for name, body in CYCLE:
                    time.sleep(rng.uniform(0.0, period_wall))
                    r = c.post(f"/api/action/{name}", json=body).json()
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

