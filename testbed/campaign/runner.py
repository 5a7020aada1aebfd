"""Runs a campaign's plan over worker processes, appending each result as it finishes.

Workers are forked after the controller packages are imported (they inherit the
code of the campaign's start, recorded as ``code`` in each record, and the
controller registry, so a test can swap a factory in) with single-threaded BLAS (OMP/OPENBLAS_NUM_THREADS=1 and
numpy's OpenBLAS set to one thread) and ignore SIGINT: Ctrl-C in the parent
cancels what has not started, terminates the running workers and keeps every
record already written (re-run the same command to resume). ``jobs=1`` runs in
this process. A run that raises is recorded with ``status: "error"`` and the
campaign goes on; the piecewise planner's refusal (the structural test of
``piecewise.capability`` fails) is ``status: "refused"`` (not handled).
"""

from __future__ import annotations

import os
import signal
import time
import traceback
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from datetime import UTC, datetime
from multiprocessing import get_context
from pathlib import Path

from testbed.campaign.plan import CampaignSettings, RunSpec
from testbed.campaign.store import ResultWriter, check_settings, code_version, latest, load_records

SUMMARY_FIELDS = ("completed", "completion_time_s", "fuel_pct", "final_position_error_m",
                  "final_attitude_error_deg", "max_rate_deg_s")


@dataclass
class CampaignRun:
    """Counts of one invocation: ``planned`` runs, ``skipped`` (already in the file), ``ran`` now,
    of which ``errors``; ``interrupted`` by Ctrl-C; ``wall_time_s`` [s]."""

    planned: int = 0
    skipped: int = 0
    ran: int = 0
    errors: int = 0
    interrupted: bool = False
    wall_time_s: float = 0.0


def _init_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    from groundstation.mpc.blas import single_thread_blas

    single_thread_blas()


def preload() -> None:
    """Import the controller packages now, so forked workers run the code of the campaign's start
    (its ``code_version``) even if files change on disk meanwhile (lazy imports included)."""
    import importlib
    import pkgutil

    import groundstation.mpc
    import satellite_fw.gnc

    for pkg in (satellite_fw.gnc, groundstation.mpc):
        for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            importlib.import_module(m.name)


def _plannable(settings: CampaignSettings, failed) -> bool:
    from satellite_fw.gnc.piecewise import capability
    from testbed.campaign.plan import _vehicle

    v = _vehicle(settings.vehicle)
    return capability(v, v.mask(list(failed))).plannable(v.dof)


def _base(settings: CampaignSettings, spec: RunSpec, code: str) -> dict:
    """A record's identity and settings, outcome fields empty (not completed)."""
    return {"controller": spec.controller, "vehicle": settings.vehicle, "failed": list(spec.failed),
            "size": spec.size, "class_index": spec.class_index, "representative": spec.representative,
            "maneuver": spec.maneuver, "duration_s": settings.duration_s, "seed": settings.seed,
            "status": "ok", "error": None, **{k: None for k in SUMMARY_FIELDS}, "completed": False,
            "code": code}


def run_one(settings: CampaignSettings, spec: RunSpec, code: str = "unknown") -> dict:
    """Simulate one run; never raises (an exception becomes an error record)."""
    rec = _base(settings, spec, code)
    t0 = time.perf_counter()
    try:
        if spec.controller == "piecewise" and not _plannable(settings, spec.failed):
            rec.update(status="refused", error="piecewise: fewer than two torques and one force left")
        else:
            from testbed.campaign.settling import settling
            from testbed.sim import run_sim

            res = run_sim(settings.sim_options(spec.failed, spec.maneuver))
            s = res.summary
            rec.update({k: s.get(k) for k in SUMMARY_FIELDS})
            rec["settling"] = settling(6 if settings.vehicle == "6dof" else 3, res.t, res.X, res.x_ref)
            rec["completed"] = bool(s["completed"])
            rec["summary"] = s
    except Exception as e:  # noqa: BLE001 (recorded, the campaign goes on)
        tb = traceback.format_exception(type(e), e, e.__traceback__)
        rec.update(status="error", error=f"{type(e).__name__}: {e}", traceback="".join(tb[-3:]))
    rec["wall_time_s"] = round(time.perf_counter() - t0, 3)
    rec["finished_at"] = datetime.now(UTC).isoformat(timespec="seconds")
    return rec


def pending(out: Path, specs: list[RunSpec], retry_errors: bool = False) -> list[RunSpec]:
    """The specs with no record in ``out`` yet (or only an error record, with ``retry_errors``)."""
    done = latest(load_records(out))
    return [s for s in specs if s.key not in done or (retry_errors and done[s.key]["status"] == "error")]


def run_campaign(settings: CampaignSettings, specs: list[RunSpec], out: Path, jobs: int = 2,
                 retry_errors: bool = False,
                 progress: Callable[[int, int, dict], None] | None = None) -> CampaignRun:
    """Run the specs not yet in ``out`` on ``jobs`` workers; ``progress(done, total, record)``."""
    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    out = Path(out)
    check_settings(out, settings)
    todo = pending(out, specs, retry_errors)
    res = CampaignRun(planned=len(specs), skipped=len(specs) - len(todo))
    preload()
    code = code_version()
    n_before = len(load_records(out))
    writer = ResultWriter(out)
    t0 = time.perf_counter()

    def record(rec):
        writer.append(rec)
        res.ran += 1
        res.errors += rec["status"] == "error"
        if progress:
            progress(res.ran, len(todo), rec)

    try:
        if jobs == 1 or len(todo) <= 1:
            for spec in todo:
                record(run_one(settings, spec, code))
        else:
            _pool(settings, todo, jobs, code, record)
    except KeyboardInterrupt:
        res.interrupted = True
    finally:
        writer.close()
        res.wall_time_s = round(time.perf_counter() - t0, 1)
    if res.interrupted:
        # the file is the truth: a Ctrl-C between a record's write and its count (it can
        # land at any bytecode, and in a pool the signal may be taken by another thread)
        # would otherwise leave a kept record the summary does not count
        new = load_records(out)[n_before:]
        res.ran, res.errors = len(new), sum(r.get("status") == "error" for r in new)
    return res


def _pool(settings, todo, jobs, code, record) -> None:
    ex = ProcessPoolExecutor(max_workers=min(jobs, len(todo)), mp_context=get_context("fork"),
                             initializer=_init_worker)
    futs = {ex.submit(run_one, settings, s, code): s for s in todo}
    try:
        left = set(futs)
        while left:
            done, left = wait(left, return_when=FIRST_COMPLETED)
            for f in done:
                try:
                    rec = f.result()
                except Exception as e:  # noqa: BLE001 (a worker died: record it, go on)
                    rec = run_error(settings, futs[f], code, e)
                record(rec)
    except KeyboardInterrupt:
        for f in futs:
            f.cancel()
        for p in list((getattr(ex, "_processes", None) or {}).values()):  # our own workers, by object
            p.terminate()
        ex.shutdown(wait=True, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def run_error(settings: CampaignSettings, spec: RunSpec, code: str, e: BaseException) -> dict:
    """The record of a run whose worker process failed (e.g. killed)."""
    rec = _base(settings, spec, code)
    rec.update(status="error", error=f"{type(e).__name__}: {e}")
    return rec
