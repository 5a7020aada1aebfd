"""Coverage from campaign records (SPEC sect. 5, thesis Table 6.3).

A *draw* is one (seed, failure time [s]) pair: with ``--seeds N`` and
``--failure-times LIST`` every failure set is flown N x len(LIST) times, each
seed drawing its own sensor noise and truth errors. A *trial* is one failure
set at one draw. For each controller and failure-set size:

* **over combinations** (12 / 66 / 220 for 6DOF): a trial takes its own record
  when it was simulated, else its class representative's at the same draw
  (``expanded``: the thesis's "using the thruster symmetries"; it assumes the
  rotated maneuver behaves like the simulated one, which is false for these
  maneuvers, so such figures are labelled *extrapolated*); ``basis`` counts
  measured / expanded / missing trials;
* **over classes** (1 / 7 / 21): a class is handled at a draw when every
  simulated member completed at it;
* per maneuver and ``both`` (= completes from every selected initial
  condition, as the thesis counts "handled");
* ``rates``: the handled fractions with 95 % Wilson score intervals
  (testbed.campaign.stats) over the trials (combinations) or class-draws; an
  interval is given for the combinations only when no trial was extrapolated.
  The interval treats trials as independent: the draws of one failure set
  share its geometry, so it describes these failure sets under dispersions,
  not other vehicles;
* completion time [s] and fuel [% of one tank] over the completed runs, as
  median and p95;
* ``fdi`` (runs whose failures were not announced, so the on-board FDI had to
  find them; SPEC 6b ``fdi`` of each run summary): per injected failure,
  whether it was commanded after its injection (a valve never opened cannot
  be seen), isolated in its true mode, and the isolation latency [s] after
  its first commanded firing and after its injection (median / p95); runs
  with a false alarm or an isolation naming a healthy thruster.

A controller's records flown with the failures announced (the oracle) and
through the FDI are reported apart when one report holds both:
``labelled`` names them "CTRL (FDI)" and "CTRL (oracle)".
"""

from __future__ import annotations

from collections import defaultdict

from testbed.campaign.plan import class_of, classes, combinations
from testbed.campaign.stats import median_p95, rate
from testbed.campaign.store import latest

BOTH = "both"


def _pct(a: int, b: int) -> float:
    return round(100.0 * a / b, 1) if b else 0.0


def _median(xs) -> float | None:
    return median_p95(xs)["median"]


def draws_of(recs: dict) -> list[tuple[int, float]]:
    """The (seed, failure time [s]) draws present in records keyed by ``record_key``."""
    return sorted({(k[3], k[4]) for k in recs})


def _index(recs: dict) -> dict:
    """(failed, maneuver) -> {draw: record}."""
    out: dict = defaultdict(dict)
    for k, r in recs.items():
        out[(k[1], k[2])][(k[3], k[4])] = r
    return out


def class_rows(recs: dict, controller: str, vehicle: str, size: int, maneuvers) -> list[dict]:
    """Per class: representative, members, and per maneuver simulated / completed run counts
    (over members and draws), median completion time [s] and fuel [%] of its completed runs."""
    idx = _index({k: r for k, r in recs.items() if k[0] == controller})
    rows = []
    for c in classes(vehicle, size):
        row = {"size": size, "class": c.index, "representative": list(c.representative),
               "members": len(c.members), "maneuvers": {}}
        for m in maneuvers:
            rs = [r for f in c.members for r in idx.get((f, m), {}).values()]
            ok = [r for r in rs if r["completed"]]
            row["maneuvers"][m] = {"simulated": len(rs), "completed": len(ok),
                                   "errors": sum(r["status"] == "error" for r in rs),
                                   "refused": sum(r["status"] == "refused" for r in rs),
                                   "completion_time_s": _median(r["completion_time_s"] for r in ok),
                                   "fuel_pct": _median(r["fuel_pct"] for r in ok)}
        rows.append(row)
    return rows


def _class_handled(idx: dict, c, maneuvers, draw) -> bool:
    """At one draw: every simulated member of the class completes from every maneuver (and at
    least one member was simulated from each)."""
    for m in maneuvers:
        rs = [idx[(f, m)][draw] for f in c.members if draw in idx.get((f, m), {})]
        if not rs or not all(r["completed"] for r in rs):
            return False
    return True


def announced(r: dict) -> bool:
    """Was the controller told the failures (the oracle)? Records before the FDI existed were."""
    a = r.get("announce")
    if a is None:
        a = (r.get("sim_options") or {}).get("announce", True)
    return bool(a)


def labelled(records: list[dict]) -> list[dict]:
    """The records, those of a controller flown both with and without the oracle renamed (copies)
    "CTRL (oracle)" / "CTRL (FDI)" so that their coverage is counted apart; ``base_controller``
    keeps the name."""
    def base(r):
        return r.get("base_controller", r["controller"])

    kinds: dict[str, set] = defaultdict(set)
    for r in records:
        kinds[base(r)].add(announced(r))
    out = []
    for r in records:
        c = base(r)
        name = c + (" (oracle)" if announced(r) else " (FDI)") if len(kinds[c]) > 1 else c
        out.append({**r, "controller": name, "base_controller": c})
    return out


def fdi_stats(runs: list[dict]) -> dict | None:
    """The FDI figures of runs (records) flown without the oracle; None if there are none with an
    ``fdi`` summary. Latencies [s]: isolation time minus the failed thruster's first commanded
    firing at or after the injection (``after_first_firing``) and minus the injection time."""
    runs = [r for r in runs if not announced(r) and r.get("status") == "ok" and (r.get("summary") or {}).get("fdi")]
    if not runs:
        return None
    ev = [e for r in runs for e in r["summary"]["fdi"]["events"]]
    seen = [e for e in ev if e.get("first_commanded_s") is not None]
    right = [e for e in ev if e.get("isolated_as") == e["mode"]]
    lat = [e["isolated_s"] - e["first_commanded_s"] for e in right if e.get("first_commanded_s") is not None]
    return {"runs": len(runs), "failures": len(ev), "commanded": len(seen),
            "isolated_correctly": rate(len(right), len(ev)),
            "isolated_correctly_of_commanded": rate(sum(e.get("isolated_as") == e["mode"] for e in seen),
                                                    len(seen)),
            "latency_after_first_firing_s": median_p95(lat),
            "latency_after_injection_s": median_p95(e["isolated_s"] - e["injected_s"] for e in right),
            "runs_with_false_alarm": sum(bool(r["summary"]["fdi"].get("false_alarms")) for r in runs),
            "runs_all_isolated": sum(all(e.get("isolated_as") == e["mode"] for e in r["summary"]["fdi"]["events"])
                                     for r in runs)}


def size_coverage(recs: dict, controller: str, vehicle: str, size: int, maneuvers) -> dict:
    """The coverage entry of one size (see the module docstring)."""
    mine = {k: r for k, r in recs.items() if k[0] == controller}
    idx = _index(mine)
    draws = draws_of(mine) or [(0, 0.0)]
    cls = class_of(vehicle, size)
    combos = combinations(vehicle, size)
    basis = {"measured": 0, "expanded": 0, "missing": 0}
    outcome: dict[str, dict] = {m: {} for m in maneuvers}
    for f in combos:
        rep = cls[f].representative
        for d in draws:
            kinds = []
            for m in maneuvers:
                own, via = idx.get((f, m), {}).get(d), idx.get((rep, m), {}).get(d)
                r = own or via
                kinds.append("measured" if own else "expanded" if via else "missing")
                outcome[m][(f, d)] = bool(r and r["completed"])
            basis[max(kinds, key=("measured", "expanded", "missing").index)] += 1
    outcome[BOTH] = {fd: all(outcome[m][fd] for m in maneuvers) for fd in outcome[maneuvers[0]]}
    cs = classes(vehicle, size)
    handled, rates = {}, {}
    measured = basis["expanded"] == 0 and basis["missing"] == 0
    for m in (*maneuvers, BOTH):
        mans = maneuvers if m == BOTH else (m,)
        n = sum(outcome[m].values())
        k = sum(_class_handled(idx, c, mans, d) for c in cs for d in draws)
        handled[m] = {"combinations": n, "combinations_pct": _pct(n, len(combos) * len(draws)),
                      "classes": k, "classes_pct": _pct(k, len(cs) * len(draws))}
        comb = rate(n, len(combos) * len(draws))
        if not measured:
            comb["ci95_pct"] = None
        rates[m] = {"combinations": {**comb, "extrapolated": not measured},
                    "classes": rate(k, len(cs) * len(draws))}
    sim = [r for k, r in mine.items() if len(k[1]) == size and k[2] in maneuvers]
    ok = [r for r in sim if r["completed"]]
    runs = {m: rate(sum(r["completed"] for r in sim if r["maneuver"] == m),
                    sum(r["maneuver"] == m for r in sim)) for m in maneuvers}
    return {"combinations": len(combos), "classes": len(cs), "basis": basis,
            "draws": len(draws), "seeds": sorted({d[0] for d in draws}),
            "failure_times_s": sorted({d[1] for d in draws}), "extrapolated": not measured,
            "simulated_runs": len(sim), "errors": sum(r["status"] == "error" for r in sim),
            "refused": sum(r["status"] == "refused" for r in sim), "handled": handled, "rates": rates,
            "runs_completed": runs,
            "completion_time_s": median_p95(r["completion_time_s"] for r in ok),
            "fuel_pct": median_p95(r["fuel_pct"] for r in ok),
            "median_completion_time_s": _median(r["completion_time_s"] for r in ok),
            "median_fuel_pct": _median(r["fuel_pct"] for r in ok),
            "failures_known_by": _known_by(sim), "fdi": fdi_stats(sim),
            "per_maneuver_median_completion_time_s": {
                m: _median(r["completion_time_s"] for r in ok if r["maneuver"] == m) for m in maneuvers}}


def _known_by(runs: list[dict]) -> str | None:
    kinds = {announced(r) for r in runs}
    return None if not kinds else "mixed" if len(kinds) > 1 else "oracle" if kinds.pop() else "fdi"


def basis_note(basis: dict) -> str:
    if basis["expanded"] == 0 and basis["missing"] == 0:
        return "every combination simulated"
    parts = [f"{basis['measured']} simulated",
             f"{basis['expanded']} extrapolated (expanded from their class representative)"]
    if basis["missing"]:
        parts.append(f"{basis['missing']} missing (counted not handled)")
    return ", ".join(parts)


def coverage(records: list[dict], sizes=None, maneuvers=None, controllers=None) -> dict:
    """Controller -> {"vehicle", "maneuvers", "by_size": {size: entry}} over the records' last versions."""
    recs = latest(labelled(records))
    out = {}
    for ctrl in controllers or sorted({r["controller"] for r in recs.values()}):
        mine = {k: r for k, r in recs.items() if r["controller"] == ctrl}
        if not mine:
            continue
        vehicle = next(iter(mine.values()))["vehicle"]
        mans = tuple(maneuvers or [m for m in ("representative", "reverse")
                                   if any(r["maneuver"] == m for r in mine.values())])
        szs = sizes or sorted({len(r["failed"]) for r in mine.values()})
        by_size = {}
        for s in szs:
            e = size_coverage(mine, ctrl, vehicle, s, mans)
            e["combinations_note"] = basis_note(e["basis"])
            by_size[str(s)] = e
        out[ctrl] = {"vehicle": vehicle, "maneuvers": list(mans), "by_size": by_size,
                     "code": sorted({r.get("code", "unknown") for r in mine.values()})}
    return out

