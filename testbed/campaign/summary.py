"""Coverage from campaign records (SPEC sect. 5, thesis Table 6.3).

For each controller and failure-set size:

* **over combinations** (12 / 66 / 220 for 6DOF): a combination takes its own
  record when it was simulated, else its class representative's
  (``expanded``: the thesis's "using the thruster symmetries"; it assumes the
  rotated maneuver behaves like the simulated one, which ``--all`` checks);
  ``basis`` counts measured / expanded / missing combinations;
* **over classes** (1 / 7 / 21): a class is handled when every simulated member
  completed;
* per maneuver and ``both`` (= completes from every selected initial
  condition, as the thesis counts "handled");
* median completion time [s] and fuel [% of one tank] over completed runs.
"""

from __future__ import annotations

import statistics

from testbed.campaign.plan import class_of, classes, combinations, run_key
from testbed.campaign.store import latest

BOTH = "both"


def _pct(a: int, b: int) -> float:
    return round(100.0 * a / b, 1) if b else 0.0


def _median(xs) -> float | None:
    xs = [float(x) for x in xs if x is not None]
    return round(statistics.median(xs), 3) if xs else None


def class_rows(recs: dict, controller: str, vehicle: str, size: int, maneuvers) -> list[dict]:
    """Per class: representative, members, and per maneuver simulated / completed counts,
    median completion time [s] and fuel [%] of its completed runs."""
    rows = []
    for c in classes(vehicle, size):
        row = {"size": size, "class": c.index, "representative": list(c.representative),
               "members": len(c.members), "maneuvers": {}}
        for m in maneuvers:
            rs = [recs[k] for k in (run_key(controller, f, m) for f in c.members) if k in recs]
            ok = [r for r in rs if r["completed"]]
            row["maneuvers"][m] = {"simulated": len(rs), "completed": len(ok),
                                   "errors": sum(r["status"] == "error" for r in rs),
                                   "refused": sum(r["status"] == "refused" for r in rs),
                                   "completion_time_s": _median(r["completion_time_s"] for r in ok),
                                   "fuel_pct": _median(r["fuel_pct"] for r in ok)}
        rows.append(row)
    return rows


def size_coverage(recs: dict, controller: str, vehicle: str, size: int, maneuvers) -> dict:
    """The coverage entry of one size (see the module docstring)."""
    cls = class_of(vehicle, size)
    combos = combinations(vehicle, size)
    basis = {"measured": 0, "expanded": 0, "missing": 0}
    outcome: dict[str, dict] = {m: {} for m in maneuvers}
    for f in combos:
        kinds = []
        for m in maneuvers:
            own, rep = run_key(controller, f, m), run_key(controller, cls[f].representative, m)
            r = recs.get(own) or recs.get(rep)
            kinds.append("measured" if own in recs else "expanded" if rep in recs else "missing")
            outcome[m][f] = bool(r and r["completed"])
        basis[max(kinds, key=("measured", "expanded", "missing").index)] += 1
    outcome[BOTH] = {f: all(outcome[m][f] for m in maneuvers) for f in combos}
    rows = class_rows(recs, controller, vehicle, size, maneuvers)
    handled = {}
    for m in (*maneuvers, BOTH):
        mans = maneuvers if m == BOTH else (m,)
        n = sum(outcome[m].values())
        k = sum(all(r["maneuvers"][x]["simulated"] and r["maneuvers"][x]["completed"] == r["maneuvers"][x]["simulated"]
                    for x in mans) for r in rows)
        handled[m] = {"combinations": n, "combinations_pct": _pct(n, len(combos)),
                      "classes": k, "classes_pct": _pct(k, len(rows))}
    sim = [r for r in recs.values() if r["controller"] == controller and len(r["failed"]) == size
           and r["maneuver"] in maneuvers]
    ok = [r for r in sim if r["completed"]]
    return {"combinations": len(combos), "classes": len(rows), "basis": basis,
            "simulated_runs": len(sim), "errors": sum(r["status"] == "error" for r in sim),
            "refused": sum(r["status"] == "refused" for r in sim), "handled": handled,
            "median_completion_time_s": _median(r["completion_time_s"] for r in ok),
            "median_fuel_pct": _median(r["fuel_pct"] for r in ok),
            "per_maneuver_median_completion_time_s": {
                m: _median(r["completion_time_s"] for r in ok if r["maneuver"] == m) for m in maneuvers}}


def basis_note(basis: dict) -> str:
    if basis["expanded"] == 0 and basis["missing"] == 0:
        return "every combination simulated"
    parts = [f"{basis['measured']} simulated", f"{basis['expanded']} expanded from their class representative"]
    if basis["missing"]:
        parts.append(f"{basis['missing']} missing (counted not handled)")
    return ", ".join(parts)


def coverage(records: list[dict], sizes=None, maneuvers=None, controllers=None) -> dict:
    """Controller -> {"vehicle", "maneuvers", "by_size": {size: entry}} over the records' last versions."""
    recs = latest(records)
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
