"""FDI statistics over offline runs (issue 15): detection/isolation, false alarms, FDI vs oracle.

    python -m testbed.fdi_stats detection [--seeds 5] [--times 0,10,30] [--jobs 2] [--out F.jsonl]
    python -m testbed.fdi_stats nominal   [--seeds 30] [--duration 300] [--controllers mpc,pd-mix]
    python -m testbed.fdi_stats recovery  [--seeds 3] [--duration 300] [--arms fdi,oracle[,fdi-nopulse]]
                                          [--doubles 7+8,9+10] (singles and doubles, FDI vs oracle)

Every run is `tfr-hil sim` (testbed.sim.run_sim) with sensor noise and truth errors, the satellite's
Kalman filter (``--estimator kf``) and the MPC unless named; failures not announced unless the
"oracle" arm. One JSON record per run goes to ``--out`` (JSON lines); the aggregate is printed as one
JSON object. Definitions:
  latency [periods] = (detected_s - onset) / T, onset = the injection for stuck-on (the valve is open
  from then on) and the failed thruster's first commanded firing at or after the injection for
  stuck-off (before it the failure is unobservable: a closed valve that is never opened);
  correct isolation = the injected thruster isolated in its mode and no other thruster isolated,
  over the observable runs (stuck-on: all; stuck-off: commanded after the injection);
  false alarm = testbed.sim.fdi_events_summary's count (alarms before the injection or in a nominal
  run, and isolations of a healthy thruster).
  pulses = the FDI's test pulses in the run (satellite_fw.gnc.fdi FDI.excite; they command the
  thruster, so a pulse is a commanded firing); fuel_pct = the run summary's.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def _one(kw: dict) -> dict:
    from testbed.sim import SimOptions, run_sim

    t0 = time.process_time()
    s = run_sim(SimOptions(noise=True, truth_errors=True, estimator="kf", **kw)).summary
    f = s["fdi"]
    return {**{k: (list(v) if isinstance(v, tuple) else v) for k, v in kw.items()},
            "completed": s["completed"], "completion_time_s": s["completion_time_s"], "fuel_pct": s["fuel_pct"],
            "fdi": f,
            "cpu_s": round(time.process_time() - t0, 3)}


def _fly(runs: list[dict], jobs: int, out: Path | None) -> list[dict]:
    recs = []
    with ProcessPoolExecutor(max_workers=jobs) as ex, (open(out, "w") if out else open("/dev/null", "w")) as fo:
        for r in ex.map(_one, runs):
            recs.append(r)
            fo.write(json.dumps(r) + "\n")
            fo.flush()
            print(f"fdi_stats: {len(recs)}/{len(runs)}", file=sys.stderr, flush=True)
    return recs


def detection(a) -> dict:
    times = [float(x) for x in a.times.split(",")]
    runs = [dict(controller=a.controller, failed=(tid,), failure_mode=mode, failure_time_s=tf, seed=seed,
                 duration_s=tf + a.after, announce=False)
            for tid, mode, tf, seed in itertools.product(range(1, 13), ("stuck-off", "stuck-on"), times,
                                                         range(a.seeds))]
    recs = _fly(runs, a.jobs, a.out)
    lat, ok, obs, unobs, per = [], 0, 0, [], {}
    for r in recs:
        (ev,) = r["fdi"]["events"]
        onset = ev["injected_s"] if ev["mode"] == "stuck-on" else ev["first_commanded_s"]
        if onset is None:
            unobs.append([ev["thruster"], ev["mode"], ev["injected_s"], r["seed"]])
            continue
        obs += 1
        good = ev["isolated_as"] == ev["mode"] and all(i["thruster"] == ev["thruster"]
                                                        for i in r["fdi"]["isolations"])
        ok += good
        if not good:
            per.setdefault("wrong_or_missed", []).append([ev["thruster"], ev["mode"], ev["injected_s"], r["seed"],
                                                          ev["isolated_as"]])
        if ev["detected_s"] is not None:
            lat.append(round(ev["detected_s"] - onset, 6))
    return {"runs": len(recs), "observable": obs, "unobservable": len(unobs), "unobservable_runs": unobs,
            "correct_isolation": ok, "correct_isolation_pct": round(100.0 * ok / max(obs, 1), 2),
            "detected": len(lat), "latency_mean_periods": round(statistics.fmean(lat), 3) if lat else None,
            "latency_max_periods": max(lat) if lat else None,
            "false_alarms": sum(r["fdi"]["false_alarms"] for r in recs), **per,
            "cpu_s": round(sum(r["cpu_s"] for r in recs), 1)}


def nominal(a) -> dict:
    runs = [dict(controller=c, maneuver=m, seed=s, duration_s=a.duration, announce=False)
            for c, m, s in itertools.product(a.controllers.split(","), ("representative", "reverse"),
                                             range(a.seeds))]
    recs = _fly(runs, a.jobs, a.out)
    return {"runs": len(recs), "flight_h": round(sum(r["duration_s"] for r in recs) / 3600.0, 2),
            "false_alarms": sum(r["fdi"]["false_alarms"] for r in recs),
            "isolations": sum(len(r["fdi"]["isolations"]) for r in recs),
            "pulses": sum(r["fdi"].get("pulses", 0) for r in recs),
            "cpu_s": round(sum(r["cpu_s"] for r in recs), 1)}


DOUBLES = [(1, 7), (3, 9), (5, 11), (2, 9), (4, 10), (6, 12), (1, 9), (3, 11), (7, 8), (9, 10)]
"""Double failures of the recovery comparison (a fixed, stated set; not tuned)."""


ARMS = ("fdi", "oracle", "fdi-nopulse")
"""Recovery arms: on-board FDI with its test pulses, the oracle (--announce-failures), the FDI without
pulses (it only listens: what the pulses change)."""


def recovery(a) -> dict:
    arms = a.arms.split(",")
    doubles = DOUBLES if a.doubles is None else [tuple(int(x) for x in p.split("+")) for p in a.doubles.split(",")]
    sets = [(t,) for t in range(1, 13)] + doubles
    runs = [dict(controller=a.controller, failed=fs, failure_time_s=a.failure_time, seed=s, duration_s=a.duration,
                 announce=arm == "oracle", fdi_pulses=arm != "fdi-nopulse")
            for fs, s, arm in itertools.product(sets, range(a.seeds), arms)]
    recs = _fly(runs, a.jobs, a.out)
    out = {}
    for kind, n in (("single", 1), ("double", 2)):
        for arm in arms:
            rs = [r for r in recs if len(r["failed"]) == n and r["announce"] == (arm == "oracle")
                  and r.get("fdi_pulses", True) == (arm != "fdi-nopulse")]
            done = [r["completion_time_s"] for r in rs if r["completed"]]
            out[f"{kind}_{arm}"] = {"runs": len(rs), "completed": len(done),
                                    "completion_pct": round(100.0 * len(done) / max(len(rs), 1), 1),
                                    "median_time_s": statistics.median(done) if done else None,
                                    "median_fuel_pct": round(statistics.median(r["fuel_pct"] for r in rs), 3)
                                    if rs else None,
                                    "pulses_mean": round(statistics.fmean(r["fdi"].get("pulses", 0) for r in rs), 1)
                                    if rs else None}
    out["cpu_s"] = round(sum(r["cpu_s"] for r in recs), 1)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbed.fdi_stats", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    for name in ("detection", "nominal", "recovery"):
        p = sub.add_parser(name)
        p.add_argument("--jobs", type=int, default=2)
        p.add_argument("--out", type=Path, default=None)
        p.add_argument("--controller", default="mpc")
    sub.choices["detection"].add_argument("--seeds", type=int, default=5)
    sub.choices["detection"].add_argument("--times", default="0,10,30")
    sub.choices["detection"].add_argument("--after", type=float, default=60.0,
                                          help="run length after the injection [s sim]")
    sub.choices["nominal"].add_argument("--seeds", type=int, default=30)
    sub.choices["nominal"].add_argument("--controllers", default="mpc,pd-mix")
    sub.choices["recovery"].add_argument("--seeds", type=int, default=3)
    sub.choices["recovery"].add_argument("--failure-time", type=float, default=10.0)
    sub.choices["recovery"].add_argument("--arms", default="fdi,oracle", help=f"comma list of {', '.join(ARMS)}")
    sub.choices["recovery"].add_argument("--doubles", default=None,
                                         help="doubles as A+B,C+D (default: fdi_stats.DOUBLES)")
    for name in ("nominal", "recovery"):
        sub.choices[name].add_argument("--duration", type=float, default=300.0, help="run length [s sim]")
    a = ap.parse_args(argv)
    if a.jobs < 1 or getattr(a, "seeds", 1) < 1:
        print("fdi_stats: --jobs and --seeds must be >= 1", file=sys.stderr)
        return 2
    if a.what == "recovery":
        bad = [x for x in a.arms.split(",") if x not in ARMS]
        try:
            pairs = [] if a.doubles is None else [[int(x) for x in p.split("+")] for p in a.doubles.split(",")]
        except ValueError:
            pairs = None
        if bad or pairs is None or any(len(p) != 2 or not all(1 <= x <= 12 for x in p) for p in pairs):
            print(f"fdi_stats: --arms must be a comma list of {', '.join(ARMS)}; --doubles pairs A+B of "
                  "thrusters 1-12", file=sys.stderr)
            return 2
    print(json.dumps({"detection": detection, "nominal": nominal, "recovery": recovery}[a.what](a)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
