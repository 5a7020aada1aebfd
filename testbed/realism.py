"""`tfr-hil realism`: the issue-13 acceptance table, offline, over seeds (noise and truth errors on).

Each row is one `tfr-hil sim` configuration flown for every seed; the table gives how many
completed (SPEC 5, truth state), the median completion time and fuel of the completed runs and
the estimate RMS (position mm, attitude deg, rate deg/s over the last 30 s), median and max over
the seeds. Long: keep
it out of the test suite (20 seeds x 8 rows is ~160 runs of up to 300 s sim).

    tfr-hil realism --seeds 0-19 --jobs 2            # the table
    tfr-hil realism --seeds 0-4 --rows mpc6,pd       # a subset
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Row:
    """One configuration: name, `sim` options, what issue 13 asks of it."""

    name: str
    opts: dict
    wants: str
    seeds: bool = True  # False: noise-free, one run (seed irrelevant)
    extra: dict = field(default_factory=dict)


# The issue's commands carry no --announce-failures, so every row flies the `tfr-hil sim` CLI's
# default: failures found by the on-board FDI (SimOptions.announce defaults to True, the oracle;
# rows say announce explicitly). A "-announced" row is its command with --announce-failures (the
# oracle arm); the noise-free 35 s / 39 s of the issue were measured announced, before the FDI.
REAL = {"noise": True, "truth_errors": True, "estimator": "kf", "duration_s": 300.0, "announce": False}
IDEAL = {"vehicle": "6dof", "controller": "mpc", "failed": (9,), "duration_s": 300.0}
ROWS = (
    Row("mpc6", {"vehicle": "6dof", "controller": "mpc", "failed": (9,), "delay_periods": 4, **REAL},
        ">= 19/20, median <= 45 s, fuel <= 2.0 %"),
    Row("mpc6-announced", {"vehicle": "6dof", "controller": "mpc", "failed": (9,), "delay_periods": 4,
                           **REAL, "announce": True}, "(oracle arm of mpc6)"),
    Row("mpc6-ideal-d0", {**IDEAL, "announce": False}, "(noise-free)", seeds=False),
    Row("mpc6-ideal-d4", {**IDEAL, "delay_periods": 4, "announce": False}, "(noise-free)", seeds=False),
    Row("mpc6-ideal-d0-announced", {**IDEAL, "announce": True}, "35 s (noise-free, as when filed)",
        seeds=False),
    Row("mpc6-ideal-d4-announced", {**IDEAL, "delay_periods": 4, "announce": True},
        "39 s (noise-free, as when filed)", seeds=False),
    Row("piecewise", {"vehicle": "6dof", "controller": "piecewise", "failed": (9,), **REAL},
        ">= 19/20 (thesis hardware 90 s, 2.5 %)"),
    Row("pd", {"vehicle": "6dof", "controller": "pd-mix", **REAL}, "20/20"),
    Row("pd-thr9", {"vehicle": "6dof", "controller": "pd-mix", "failed": (9,), **REAL}, "fails (thesis)"),
    Row("mpc3", {"vehicle": "3dof", "controller": "mpc", "failed": (5,), "delay_periods": 2, **REAL},
        ">= 19/20"),
    Row("mpc3-nopred", {"vehicle": "3dof", "controller": "mpc", "failed": (5,), "delay_periods": 2,
                        "prediction": False, **REAL}, "fails (thesis Fig. 6-13)"),
)


def _one(job: tuple[str, dict, int]) -> dict:
    from testbed.sim import SimOptions, run_sim

    name, opts, seed = job
    s = run_sim(SimOptions(**opts, seed=seed)).summary
    keep = ("completed", "completion_time_s", "fuel_pct", "final_position_error_m", "final_attitude_error_deg",
            "estimate_rms")
    return {"row": name, "seed": seed, **{k: s.get(k) for k in keep}}


def _median(xs):
    xs = [x for x in xs if x is not None]
    return float(np.median(xs)) if xs else None


def table(results: list[dict], rows) -> list[dict]:
    out = []
    for r in rows:
        rs = [x for x in results if x["row"] == r.name]
        done = [x for x in rs if x["completed"]]
        est = [x["estimate_rms"] for x in rs if x.get("estimate_rms")]
        out.append({
            "row": r.name, "completed": len(done), "runs": len(rs),
            "median_completion_s": _median([x["completion_time_s"] for x in done]),
            "median_fuel_pct": _median([x["fuel_pct"] for x in done]),
            "median_est_position_mm": _median([1e3 * e["position_m"] for e in est]),
            "median_est_attitude_deg": _median([e["attitude_deg"] for e in est]),
            "median_est_rate_deg_s": _median([e["rate_deg_s"] for e in est]),
            "max_est_position_mm": max([1e3 * e["position_m"] for e in est], default=None),
            "max_est_attitude_deg": max([e["attitude_deg"] for e in est], default=None),
            "max_est_rate_deg_s": max([e["rate_deg_s"] for e in est], default=None),
            "failed_seeds": [x["seed"] for x in rs if not x["completed"]], "wants": r.wants,
        })
    return out


def _seeds(text: str) -> list[int]:
    try:
        if "-" in text:
            a, b = text.split("-")
            return list(range(int(a), int(b) + 1))
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds takes A-B or a comma list, got {text!r}") from None


def cmd_realism(a) -> int:
    names = [r.name for r in ROWS]
    want = names if a.rows is None else [s for s in a.rows.split(",") if s]
    bad = sorted(set(want) - set(names))
    if bad:
        print(f"tfr-hil realism: error: unknown rows {bad}: choose from {names}", file=sys.stderr)
        return 2
    rows = [r for r in ROWS if r.name in want]
    jobs = [(r.name, r.opts, s) for r in rows for s in (a.seeds if r.seeds else [0])]
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        results = list(ex.map(_one, jobs))
    tab = table(results, rows)
    if a.json:
        print(json.dumps({"seeds": a.seeds, "table": tab, "runs": results}, default=float))
        return 0

    def f(x, fmt):
        return "-" if x is None else format(x, fmt)
    print("estimate RMS over the last 30 s (median / max over the seeds): position mm, attitude deg, rate deg/s")
    print(f"{'row':24s} {'done':>6s} {'t_c med':>8s} {'fuel med':>8s} {'est mm':>11s} {'est deg':>11s} "
          f"{'est deg/s':>13s}  wants / failed seeds")
    for t in tab:
        print(f"{t['row']:24s} {t['completed']:>3d}/{t['runs']:<2d} {f(t['median_completion_s'], '8.1f')} "
              f"{f(t['median_fuel_pct'], '8.2f')} {f(t['median_est_position_mm'], '5.2f')}/"
              f"{f(t['max_est_position_mm'], '<5.2f')} {f(t['median_est_attitude_deg'], '5.3f')}/"
              f"{f(t['max_est_attitude_deg'], '<5.3f')} {f(t['median_est_rate_deg_s'], '6.4f')}/"
              f"{f(t['max_est_rate_deg_s'], '<6.4f')}  {t['wants']} / {t['failed_seeds']}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("realism", help="issue-13 acceptance table over seeds (offline, noise + truth errors)")
    p.add_argument("--seeds", type=_seeds, default=list(range(20)), help="A-B or a comma list (default 0-19)")
    p.add_argument("--rows", default=None, help=f"comma list of rows (default all: {','.join(r.name for r in ROWS)})")
    p.add_argument("--jobs", type=int, default=2, help="worker processes")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_realism)
