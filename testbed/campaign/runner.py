"""Runs a campaign's plan on an executor, appending each result as it finishes.

The executor (testbed.campaign.executors: a local process pool, a Dask cluster or
a Dask LocalCluster) only computes records; this process alone writes them, once
per run key (a result for a key already written is dropped and counted in
``duplicates``). Local workers are forked after the controller packages are
imported (they inherit the code of the campaign's start, recorded as ``code`` in
each record, and the controller registry, so a test can swap a factory in); every
worker uses single-threaded BLAS and ignores SIGINT: Ctrl-C here cancels what has
not started, stops the running workers and keeps every record already written
(re-run the same command to resume). ``jobs=1`` with the local executor runs in
this process. A run whose worker process died is submitted again (up to
``MAX_ATTEMPTS`` in all; Dask's scheduler does this itself); a run that raises is
recorded with ``status: "error"`` and the campaign goes on; the piecewise
planner's refusal (the structural test of ``piecewise.capability`` fails) is
``status: "refused"`` (not handled).
"""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, CancelledError, wait
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from testbed.campaign.executors import open_executor
from testbed.campaign.plan import CampaignSettings, RunSpec, record_key
from testbed.campaign.store import ResultWriter, check_settings, code_version, latest, load_records, record_id

#: attempts of one run whose worker process dies (Dask: distributed.scheduler.allowed-failures, 3)
MAX_ATTEMPTS = 3

SUMMARY_FIELDS = ("completed", "completion_time_s", "fuel_pct", "final_position_error_m",
                  "final_attitude_error_deg", "max_rate_deg_s")


@dataclass
class CampaignRun:
    """Counts of one invocation: ``planned`` runs, ``skipped`` (already in the file), ``ran`` now,
    of which ``errors``; ``retried`` submissions after a worker died; ``duplicates`` results dropped
    because their run was already written; ``workers`` (runs at once); ``interrupted`` by Ctrl-C;
    ``wall_time_s`` [s]."""

    planned: int = 0
    skipped: int = 0
    ran: int = 0
    errors: int = 0
    retried: int = 0
    duplicates: int = 0
    workers: int = 1
    interrupted: bool = False
    wall_time_s: float = 0.0
    run_cpu_s: list = dataclasses.field(default_factory=list)  # per run recorded now: CPU [s] ...
    run_wall_s: list = dataclasses.field(default_factory=list)  # ... and wall [s] in its worker


_WORKER_READY = False


def _ensure_worker() -> None:
    """Once per process that runs simulations (a Dask worker is not forked by us)."""
    global _WORKER_READY
    if not _WORKER_READY:
        from groundstation.mpc.blas import single_thread_blas

        single_thread_blas()
        _WORKER_READY = True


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


def _plannable_opts(vehicle: str, failed) -> bool:
    from satellite_fw.gnc.piecewise import capability
    from testbed.campaign.plan import _vehicle

    v = _vehicle(vehicle)
    return capability(v, v.mask(list(failed))).plannable(v.dof)


def sim_options_dict(opts) -> dict:
    """A SimOptions as JSON-ready data (tuples as lists): what ``rerun`` rebuilds it from."""
    d = dataclasses.asdict(opts)
    d["failed"] = list(d["failed"])
    # options added after records were written are left out at their defaults: the ids stay
    for key, default in (("engage_period", 0), ("can_frames", False)):
        if d.get(key) == default:
            d.pop(key)
    return d


def _base(settings: CampaignSettings, spec: RunSpec, code: str) -> dict:
    """A record's identity and settings, outcome fields empty (not completed)."""
    opts = sim_options_dict(settings.sim_options(spec.failed, spec.maneuver, spec.seed, spec.failure_time_s))
    return {"id": record_id(opts), "controller": spec.controller, "vehicle": settings.vehicle,
            "failed": list(spec.failed), "size": spec.size, "class_index": spec.class_index,
            "representative": spec.representative, "maneuver": spec.maneuver, "duration_s": settings.duration_s,
            "seed": spec.seed, "failure_time_s": spec.failure_time_s, "noise": settings.noise,
            "truth_errors": settings.truth_errors, "estimator": settings.estimator,
            "announce": settings.announce, "status": "ok", "error": None, **{k: None for k in SUMMARY_FIELDS},
            "completed": False,
            "code": code, "sim_options": opts}


def run_one(settings: CampaignSettings, spec: RunSpec, code: str | None = None) -> dict:
    """Simulate one run; never raises (an exception becomes an error record). ``code``: the
    code version to record (default: this process's, ``store.code_version``)."""
    _ensure_worker()
    rec = _base(settings, spec, code or code_version())
    rec["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    t0, c0 = time.perf_counter(), time.process_time()
    rec.update(fly(settings.sim_options(spec.failed, spec.maneuver, spec.seed, spec.failure_time_s)))
    rec["wall_time_s"] = round(time.perf_counter() - t0, 3)
    rec["cpu_time_s"] = round(time.process_time() - c0, 3)  # this process's CPU: the run's cost, load aside
    rec["finished_at"] = datetime.now(UTC).isoformat(timespec="seconds")
    return rec


def fly(opts) -> dict:
    """A record's outcome fields for one ``testbed.sim.SimOptions``: ``status`` ("ok" | "refused" |
    "error"), ``error``, the SUMMARY_FIELDS, ``settling`` and the run ``summary``; never raises."""
    out: dict = {"status": "ok", "error": None, **{k: None for k in SUMMARY_FIELDS}, "completed": False}
    try:
        if opts.controller == "piecewise" and not _plannable_opts(opts.vehicle, opts.failed):
            out.update(status="refused", error="piecewise: fewer than two torques and one force left")
            return out
        from testbed.campaign.settling import settling
        from testbed.sim import run_sim

        res = run_sim(opts)
        s = res.summary
        out.update({k: s.get(k) for k in SUMMARY_FIELDS})
        out["settling"] = settling(6 if opts.vehicle == "6dof" else 3, res.t, res.X, res.x_ref)
        out["completed"] = bool(s["completed"])
        out["summary"] = s
    except Exception as e:  # noqa: BLE001 (recorded, the campaign goes on)
        tb = traceback.format_exception(type(e), e, e.__traceback__)
        out.update(status="error", error=f"{type(e).__name__}: {e}", traceback="".join(tb[-3:]))
    return out


def pending(out: Path, specs: list[RunSpec], retry_errors: bool = False) -> list[RunSpec]:
    """The specs with no record in ``out`` yet (or only an error record, with ``retry_errors``)."""
    done = latest(load_records(out))
    return [s for s in specs if s.key not in done or (retry_errors and done[s.key]["status"] == "error")]


def run_campaign(settings: CampaignSettings, specs: list[RunSpec], out: Path, jobs: int = 2,
                 retry_errors: bool = False, progress: Callable[[int, int, dict], None] | None = None,
                 executor: str = "local", workers: int | None = None, scheduler: str | None = None,
                 on_start: Callable[[object], None] | None = None) -> CampaignRun:
    """Run the specs not yet in ``out`` on the ``executor`` ("local": ``jobs`` processes; "dask":
    the cluster at ``scheduler``; "dask-local": a LocalCluster of ``workers``);
    ``progress(done, total, record)``; ``on_start(executor)`` once the executor is up."""
    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    out = Path(out)
    check_settings(out, settings)
    todo = pending(out, specs, retry_errors)
    res = CampaignRun(planned=len(specs), skipped=len(specs) - len(todo))
    preload()
    code = code_version()
    n_before = len(load_records(out))
    retrying = {s.key for s in todo}  # keys whose error record --retry-errors replaces
    written = {k for k in latest(load_records(out)) if k not in retrying}
    writer = ResultWriter(out)
    t0 = time.perf_counter()

    def record(rec):
        key = record_key(rec)
        if key in written:
            res.duplicates += 1
            return
        writer.append(rec)
        written.add(key)
        res.run_cpu_s.append(rec.get("cpu_time_s"))
        res.run_wall_s.append(rec.get("wall_time_s"))
        res.ran += 1
        res.errors += rec["status"] == "error"
        if progress:
            progress(res.ran, len(todo), rec)

    try:
        if executor == "local" and (jobs == 1 or len(todo) <= 1):
            for spec in todo:
                record(run_one(settings, spec, code))
        elif todo:
            ex = open_executor(executor, min(jobs, len(todo)), workers, scheduler)
            res.workers = ex.workers
            if on_start:
                on_start(ex)
            _drive(ex, settings, todo, record, res)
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


class _CtrlC:
    """Ctrl-C as a flag the driving loop polls, not an exception raised at any bytecode.

    ``concurrent.futures.wait`` takes every future's lock in turn; a KeyboardInterrupt raised
    half-way leaves some held, and the pool's manager thread then blocks on them for ever (the
    campaign hung after Ctrl-C about once in a CI run). In the main thread SIGINT only sets the
    flag; the loop raises KeyboardInterrupt itself between waits of at most ``POLL_S``."""

    POLL_S = 0.2

    def __init__(self):
        self.hit = False
        self._old = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._set)
        return self

    def _set(self, signum, frame) -> None:
        self.hit = True

    def check(self) -> None:
        if self.hit:
            raise KeyboardInterrupt

    def __exit__(self, *exc) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def _drive(ex, settings: CampaignSettings, todo: list[RunSpec], record, res: CampaignRun) -> None:
    """Submit every run, record results as they come, resubmit runs whose worker died."""
    attempts = dict.fromkeys((s.key for s in todo), 1)
    futs: dict = {}
    with _CtrlC() as ctrl_c:
        try:
            for s in todo:
                ctrl_c.check()
                futs[ex.submit(run_one, settings, s)] = s
            _collect(ex, settings, futs, attempts, record, res, ctrl_c)
        except BaseException:  # Ctrl-C (or a bug here): stop the workers now, keep what is written
            for f in futs:
                f.cancel()
            ex.interrupt()
            raise
    ex.close()


def _collect(ex, settings: CampaignSettings, futs: dict, attempts: dict, record, res: CampaignRun, ctrl_c) -> None:
    """Record results as they come; resubmit runs whose worker died (up to MAX_ATTEMPTS)."""
    while futs:
        ctrl_c.check()
        done, _ = wait(list(futs), timeout=ctrl_c.POLL_S, return_when=FIRST_COMPLETED)
        for f in done:
            spec = futs.pop(f)
            try:
                rec = f.result()
            except CancelledError:
                continue
            except Exception as e:  # noqa: BLE001 (a worker died or the task failed: retry or record)
                if ex.lost(e) and attempts[spec.key] < MAX_ATTEMPTS:
                    attempts[spec.key] += 1
                    res.retried += 1
                    futs[ex.submit(run_one, settings, spec)] = spec
                    continue
                rec = run_error(settings, spec, code_version(), e)
                rec["attempts"] = attempts[spec.key]
            record(rec)


def run_error(settings: CampaignSettings, spec: RunSpec, code: str, e: BaseException) -> dict:
    """The record of a run whose worker process failed (e.g. killed)."""
    rec = _base(settings, spec, code)
    rec.update(status="error", error=f"{type(e).__name__}: {e}")
    return rec
