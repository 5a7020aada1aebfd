"""`tfr-hil campaign` and `tfr-hil report` (SPEC sect. 6 and 6a)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

CLASSES_NOTE = ("by classes (--classes): one representative per rotation-symmetry class simulated; the "
                "over-combinations figures are EXTRAPOLATED, every member given its representative's outcome "
                "(the thesis's method, Table 6.3), which these maneuvers do not bear out; the default simulates "
                "every combination")


def add_parser(sub) -> None:
    """Registers the `campaign` (and `campaign rerun`) and `report` subcommands (cli.py's optional hook)."""
    import argparse

    p = sub.add_parser("campaign", help="a controller over failure sets and initial conditions (coverage)",
                       description="Run a controller over failure sets x maneuvers x seeds x failure times; "
                                   "results appended to OUT/results.jsonl (resumable: re-run the same command "
                                   "to continue). `campaign rerun RECORD_ID` flies one record again.")
    p.add_argument("--controller", default="mpc", help="a CONTROLLERS key (default mpc)")
    p.add_argument("--vehicle", default="6dof", choices=["6dof", "3dof"])
    p.add_argument("--sizes", default="1,2,3", help="failure-set sizes, e.g. 1,2,3")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--all", dest="all", action="store_true", default=True,
                   help="simulate every combination (default)")
    g.add_argument("--classes", dest="all", action="store_false",
                   help="one representative per symmetry class; combination figures extrapolated")
    p.add_argument("--maneuvers", default="representative,reverse", help="initial conditions")
    p.add_argument("--duration", type=float, default=300.0, help="run length [s] (default 300)")
    p.add_argument("--seed", type=int, default=0, help="the first seed (default 0)")
    p.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="Monte Carlo: N seeds (--seed ... --seed+N-1), each drawing its own sensor noise and "
                        "truth errors (both on unless --no-noise / --no-truth-errors); default: one seed, "
                        "noise-free")
    p.add_argument("--noise", action=argparse.BooleanOptionalAction, default=None,
                   help="sensor noise (default: on with --seeds, else off)")
    p.add_argument("--truth-errors", action=argparse.BooleanOptionalAction, default=None,
                   help="thrust/direction/inertia errors and table slope (default: on with --seeds, else off)")
    p.add_argument("--estimator", choices=["truth", "kf"], default="truth",
                   help="controller input: truth (measured with --noise) or the satellite's Kalman filter")
    p.add_argument("--announce-failures", action="store_true",
                   help="tell the controller the failed set at the failure time (oracle); default: only what "
                        "the on-board FDI isolates (SPEC 6b)")
    p.add_argument("--failure-times", default="0", metavar="LIST",
                   help="failure injection times [s], e.g. 0,10,30 (default 0: failed from the start)")
    p.add_argument("--delay-periods", type=int, default=0, help="MPC processing delay [control periods]")
    p.add_argument("--no-prediction", action="store_true", help="MPC: no delay-compensating prediction")
    p.add_argument("--mpc-variant", default=None, help="MPC variant (e.g. tuned, thesis); default: the MPC's")
    p.add_argument("--executor", default="local", choices=["local", "dask", "dask-local"],
                   help="local process pool (--jobs, default), a Dask cluster (--scheduler) or a Dask "
                        "LocalCluster on 127.0.0.1 (--workers)")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="local worker processes")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="Dask scheduler (--executor dask)")
    p.add_argument("--workers", type=int, default=None, help="dask-local worker processes (default --jobs)")
    p.add_argument("--out", default=None, help="output directory (default out/campaign-CONTROLLER)")
    p.add_argument("--retry-errors", action="store_true", help="re-run runs recorded as errors")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.set_defaults(func=cmd_campaign)
    rsub = p.add_subparsers(dest="action", metavar="{rerun}")
    rr = rsub.add_parser("rerun", help="fly one record again and check it lands on the same outcome",
                         description="Fly a record again from its sim_options; exit 1 if the outcome "
                                     "(status, completed, completion time) differs.")
    rr.add_argument("record_id", metavar="RECORD_ID", help="a record's id (or a unique prefix of >= 4 digits)")
    rr.add_argument("--out", action="append", default=None, metavar="DIR",
                    help="campaign directory to look in (repeatable; default every out/*/ with results)")
    rr.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    rr.set_defaults(func=cmd_rerun)

    r = sub.add_parser("report", help="coverage tables (and plots) from campaign directories")
    r.add_argument("dirs", nargs="+", metavar="DIR", help="campaign output directories (results.jsonl)")
    r.add_argument("--markdown", action="store_true", help="print Markdown instead of rich tables")
    r.add_argument("--plot", action="store_true", help="write coverage.png, time_fuel.png, distributions.png")
    r.add_argument("--out", default=None, help="where report.md and plots go (default: the first DIR)")
    r.add_argument("--json", action="store_true", help="print the coverage object on stdout")
    r.set_defaults(func=cmd_report)


def _dispersions(a) -> tuple[int, bool, bool]:
    """(seeds, noise, truth_errors) from the flags; ValueError on a pointless combination."""
    seeds = 1 if a.seeds is None else a.seeds
    if seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {seeds}")
    mc = a.seeds is not None
    noise = mc if a.noise is None else a.noise
    truth = mc if a.truth_errors is None else a.truth_errors
    if seeds > 1 and not (noise or truth):
        raise ValueError(f"--seeds {seeds} with --no-noise and --no-truth-errors would fly identical runs: "
                         f"keep noise or truth errors on, or use one seed")
    return seeds, noise, truth


def cmd_campaign(a) -> int:
    from testbed.campaign.plan import (
        CampaignSettings,
        build_plan,
        parse_failure_times,
        parse_maneuvers,
        parse_sizes,
    )
    from testbed.campaign.runner import run_campaign
    from testbed.campaign.stats import median_p95
    from testbed.campaign.store import check_settings, code_version, load_records
    from testbed.campaign.summary import coverage

    seeds, noise, truth = _dispersions(a)
    settings = CampaignSettings(controller=a.controller, vehicle=a.vehicle, duration_s=a.duration, seed=a.seed,
                                delay_periods=a.delay_periods, prediction=not a.no_prediction,
                                mpc_variant=a.mpc_variant, noise=noise, truth_errors=truth, estimator=a.estimator,
                                announce=a.announce_failures)
    sizes, mans = parse_sizes(a.sizes), parse_maneuvers(a.maneuvers)
    times = parse_failure_times(a.failure_times, settings.duration_s)
    if a.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {a.jobs}")
    if a.workers is not None and (a.executor != "dask-local" or a.workers < 1):
        raise ValueError(f"--workers takes N >= 1 with --executor dask-local, got {a.workers} with {a.executor}")
    if a.executor == "dask" and not a.scheduler:
        raise ValueError("--executor dask needs --scheduler tcp://HOST:PORT (or use --executor dask-local)")
    if a.scheduler and a.executor != "dask":
        raise ValueError(f"--scheduler is for --executor dask, not {a.executor}")
    if a.scheduler:
        from testbed.campaign.executors import parse_scheduler

        parse_scheduler(a.scheduler)
    out = Path(a.out or f"out/campaign-{a.controller}")
    check_settings(out, settings)  # before the progress bar: a clear error, no half-drawn bar
    specs = build_plan(settings, sizes, mans, a.all, seeds, times)
    cb, prog = _progress(f"campaign {a.controller}")
    with prog:
        res = run_campaign(settings, specs, out, a.jobs, a.retry_errors, cb, executor=a.executor,
                           workers=a.workers, scheduler=a.scheduler)
    recs = [r for r in load_records(out) if r["controller"] == a.controller]
    cov = coverage(recs, sizes, mans, [a.controller]).get(a.controller, {})
    summary = {"controller": a.controller, "vehicle": a.vehicle, "out": str(out), "method": "all" if a.all else
               "classes", "extrapolated": not a.all,
               "note": "every combination simulated" if a.all else CLASSES_NOTE,
               "settings": settings.physics(), "sizes": list(sizes), "maneuvers": list(mans),
               "seeds": list(range(settings.seed, settings.seed + seeds)), "failure_times_s": list(times),
               "executor": a.executor, "workers": res.workers,
               "runs": {"planned": res.planned, "skipped_existing": res.skipped, "ran": res.ran,
                        "errors": res.errors, "retried": res.retried, "duplicates_dropped": res.duplicates},
               "interrupted": res.interrupted, "wall_time_s": res.wall_time_s,
               "runs_per_hour": round(3600.0 * res.ran / res.wall_time_s, 1) if res.ran and res.wall_time_s else None,
               "run_cost": {"cpu_s": median_p95(res.run_cpu_s), "wall_s": median_p95(res.run_wall_s)},
               **{k: cov.get(k) for k in ("by_size", "code")}}
    msg = (f"campaign {a.controller}: {res.ran} run(s) in {res.wall_time_s:g} s on {res.workers} worker(s) "
           f"({a.executor}), {res.skipped} already in {out}, {res.errors} error(s)"
           + (f", {res.retried} resubmitted after a worker died" if res.retried else ""))
    print(msg + (" -- interrupted; re-run the same command to resume" if res.interrupted else ""), file=sys.stderr)
    codes = cov.get("code") or []
    if len(codes) > 1:
        print(f"tfr-hil: warning: {out} holds {a.controller} runs of {len(codes)} code versions "
              f"({', '.join(codes)}): the coverage mixes them", file=sys.stderr)
    elif codes and codes[0] != code_version():
        print(f"tfr-hil: warning: {out}'s runs were flown by code {codes[0]}, this is {code_version()}",
              file=sys.stderr)
    if a.json:
        print(json.dumps(summary))
    else:
        from testbed.campaign.report import print_tables

        print_tables({a.controller: cov}, markdown=False, note=summary["note"])
    return 130 if res.interrupted else 0


def cmd_rerun(a) -> int:
    from testbed.campaign.rerun import options_from_record, rerun
    from testbed.campaign.store import RESULTS, find_record

    dirs = [Path(d) for d in a.out] if a.out else sorted(p.parent for p in Path("out").glob(f"*/{RESULTS}"))
    for d in dirs:
        if not (d / RESULTS).exists():
            raise ValueError(f"{d} has no {RESULTS} (not a campaign output directory)")
    where, rec = find_record(a.record_id, dirs)
    o = options_from_record(rec)  # a clear error before anything flies
    print(f"rerun {rec['id']} from {where}: {o.controller} failed {list(o.failed)} {o.maneuver} "
          f"seed {o.seed} failure at {o.failure_time_s:g} s", file=sys.stderr)
    r = rerun(rec)
    r["dir"] = str(where)
    if a.json:
        print(json.dumps(r))
    verdict = ("identical" if r["identical"] else "same outcome" if r["same_outcome"] else "DIFFERENT outcome")
    print(f"rerun {rec['id']}: {verdict} (then {r['then']['status']} completed={r['then']['completed']} "
          f"t_c={r['then']['completion_time_s']}; now {r['now']['status']} completed={r['now']['completed']} "
          f"t_c={r['now']['completion_time_s']}; code then {r['code_then']}, now {r['code_now']})"
          + (f"; differences: {r['differences']}" if r["differences"] else ""), file=sys.stderr)
    return 0 if r["same_outcome"] else 1


def cmd_report(a) -> int:
    from testbed.campaign.report import write_report

    dirs = [Path(d) for d in a.dirs]
    for d in dirs:
        if not (d / "results.jsonl").exists():
            raise ValueError(f"{d} has no results.jsonl (not a campaign output directory)")
    cov, md_path, plots = write_report(dirs, Path(a.out) if a.out else dirs[0], markdown=a.markdown,
                                       plot=a.plot, quiet=a.json)
    print(f"report: {md_path}" + "".join(f", {p}" for p in plots), file=sys.stderr)
    if a.json:
        print(json.dumps({"report": str(md_path), "plots": [str(p) for p in plots], "coverage": cov}))
    return 0


def _progress(label: str):
    """A rich progress bar on stderr: (callback(done, total, record), context manager)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn, TimeRemainingColumn

    prog = Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), "eta", TimeRemainingColumn(), console=Console(stderr=True))
    task = prog.add_task(label, total=None)
    counts = {"ok": 0, "failed": 0, "refused": 0, "error": 0}

    def cb(done, total, rec):
        kind = rec["status"] if rec["status"] in ("error", "refused") else "ok" if rec["completed"] else "failed"
        counts[kind] += 1
        prog.update(task, completed=done, total=total,
                    description=f"{label} [green]{counts['ok']} completed[/] [yellow]{counts['failed']} not[/] "
                                f"[blue]{counts['refused']} refused[/] [red]{counts['error']} err[/]")

    return cb, prog



