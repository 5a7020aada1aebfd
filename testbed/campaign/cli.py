"""`tfr-hil campaign` and `tfr-hil report` (SPEC sect. 6 and 6a)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

CLASSES_NOTE = ("by classes: one representative per rotation-symmetry class simulated; the over-combinations "
                "figures give every member its representative's outcome (the thesis's method, Table 6.3); "
                "use --all to simulate every combination")


def add_parser(sub) -> None:
    """Registers the `campaign` and `report` subcommands (cli.py's optional hook)."""
    p = sub.add_parser("campaign", help="a controller over failure sets and initial conditions (coverage)",
                       description="Run a controller over failure sets x maneuvers; results appended to "
                                   "OUT/results.jsonl (resumable: re-run the same command to continue).")
    p.add_argument("--controller", default="mpc", help="a CONTROLLERS key (default mpc)")
    p.add_argument("--vehicle", default="6dof", choices=["6dof", "3dof"])
    p.add_argument("--sizes", default="1,2,3", help="failure-set sizes, e.g. 1,2,3")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--classes", dest="all", action="store_false", default=False,
                   help="one representative per symmetry class (default)")
    g.add_argument("--all", dest="all", action="store_true", help="every combination")
    p.add_argument("--maneuvers", default="representative,reverse", help="initial conditions")
    p.add_argument("--duration", type=float, default=300.0, help="run length [s] (default 300)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--delay-periods", type=int, default=0, help="MPC processing delay [control periods]")
    p.add_argument("--no-prediction", action="store_true", help="MPC: no delay-compensating prediction")
    p.add_argument("--mpc-variant", default=None, help="MPC variant (e.g. tuned, thesis); default: the MPC's")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="worker processes")
    p.add_argument("--out", default=None, help="output directory (default out/campaign-CONTROLLER)")
    p.add_argument("--retry-errors", action="store_true", help="re-run runs recorded as errors")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.set_defaults(func=cmd_campaign)

    r = sub.add_parser("report", help="coverage tables (and plots) from campaign directories")
    r.add_argument("dirs", nargs="+", metavar="DIR", help="campaign output directories (results.jsonl)")
    r.add_argument("--markdown", action="store_true", help="print Markdown instead of rich tables")
    r.add_argument("--plot", action="store_true", help="write coverage.png and time_fuel.png")
    r.add_argument("--out", default=None, help="where report.md and plots go (default: the first DIR)")
    r.add_argument("--json", action="store_true", help="print the coverage object on stdout")
    r.set_defaults(func=cmd_report)


def cmd_campaign(a) -> int:
    from testbed.campaign.plan import CampaignSettings, build_plan, parse_maneuvers, parse_sizes
    from testbed.campaign.runner import run_campaign
    from testbed.campaign.store import check_settings, load_records
    from testbed.campaign.summary import coverage

    settings = CampaignSettings(controller=a.controller, vehicle=a.vehicle, duration_s=a.duration, seed=a.seed,
                                delay_periods=a.delay_periods, prediction=not a.no_prediction,
                                mpc_variant=a.mpc_variant)
    sizes, mans = parse_sizes(a.sizes), parse_maneuvers(a.maneuvers)
    if a.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {a.jobs}")
    out = Path(a.out or f"out/campaign-{a.controller}")
    check_settings(out, settings)  # before the progress bar: a clear error, no half-drawn bar
    specs = build_plan(settings, sizes, mans, a.all)
    cb, prog = _progress(f"campaign {a.controller}")
    with prog:
        res = run_campaign(settings, specs, out, a.jobs, a.retry_errors, cb)
    recs = [r for r in load_records(out) if r["controller"] == a.controller]
    cov = coverage(recs, sizes, mans, [a.controller]).get(a.controller, {})
    summary = {"controller": a.controller, "vehicle": a.vehicle, "out": str(out), "method": "all" if a.all else
               "classes", "note": "every combination simulated" if a.all else CLASSES_NOTE,
               "settings": settings.physics(), "sizes": list(sizes), "maneuvers": list(mans),
               "runs": {"planned": res.planned, "skipped_existing": res.skipped, "ran": res.ran,
                        "errors": res.errors}, "interrupted": res.interrupted, "wall_time_s": res.wall_time_s,
               **{k: cov.get(k) for k in ("by_size", "code")}}
    msg = (f"campaign {a.controller}: {res.ran} run(s) in {res.wall_time_s:g} s, {res.skipped} already in {out}"
           f", {res.errors} error(s)")
    print(msg + (" -- interrupted; re-run the same command to resume" if res.interrupted else ""), file=sys.stderr)
    if len(cov.get("code") or []) > 1:
        print(f"tfr-hil: warning: {out} holds {a.controller} runs of {len(cov['code'])} code versions "
              f"({', '.join(cov['code'])}): the coverage mixes them", file=sys.stderr)
    if a.json:
        print(json.dumps(summary))
    else:
        from testbed.campaign.report import print_tables

        print_tables({a.controller: cov}, markdown=False, note=summary["note"])
    return 130 if res.interrupted else 0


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



