"""Why a run did not complete: settling diagnostics on the sampled truth (SPEC 5 tolerances).

SPEC 5 "completed" needs every sample from t_c to the end inside all four
limits, so one late excursion resets t_c. These numbers tell "never got
there" from "got there but did not stay".
"""

from __future__ import annotations

import numpy as np

from testbed.metrics import Tolerances, errors

LIMITS = ("position", "attitude", "speed", "rate")


def settling(dof: int, t: np.ndarray, X: np.ndarray, x_ref: np.ndarray, tol: Tolerances | None = None) -> dict:
    """first_in_tolerance_s [s from start] (None if never), last_violation_s [s], in_tolerance_pct
    of the samples after the first entry, and per limit the count of samples out of it after the first entry."""
    tol = tol or Tolerances()
    E = np.array([errors(dof, x, x_ref) for x in X])
    lim = np.array([tol.position_m, tol.attitude_deg, tol.speed_m_s, tol.rate_deg_s])
    bad = E > lim
    ok = ~bad.any(axis=1)
    if not ok.any():
        return {"first_in_tolerance_s": None, "last_violation_s": float(t[-1] - t[0]), "in_tolerance_pct": 0.0,
                "violations_after_first": dict.fromkeys(LIMITS, None)}
    i = int(np.argmax(ok))
    viol = np.flatnonzero(~ok)
    return {"first_in_tolerance_s": float(t[i] - t[0]),
            "last_violation_s": float(t[viol[-1]] - t[0]) if viol.size else None,
            "in_tolerance_pct": round(float(100.0 * ok[i:].mean()), 1),
            "violations_after_first": {k: int(n) for k, n in zip(LIMITS, bad[i:].sum(axis=0), strict=True)}}


def why_not_completed(records: list[dict]) -> dict:
    """Controller -> counts over its simulated, not completed runs that carry diagnostics:
    ``never`` in tolerance, ``not_held`` (reached, then left it), median first entry [s] and
    in-tolerance share [%] of the latter, and which limits were broken after the first entry."""
    out: dict[str, dict] = {}
    for r in records:
        d = r.get("settling")
        if r["status"] != "ok" or r["completed"] or not d:
            continue
        e = out.setdefault(r["controller"], {"runs": 0, "never": 0, "not_held": 0, "first_s": [], "held": [],
                                             "limits": dict.fromkeys(LIMITS, 0)})
        e["runs"] += 1
        if d["first_in_tolerance_s"] is None:
            e["never"] += 1
            continue
        e["not_held"] += 1
        e["first_s"].append(d["first_in_tolerance_s"])
        e["held"].append(d["in_tolerance_pct"])
        for k, n in d["violations_after_first"].items():
            e["limits"][k] += bool(n)
    for e in out.values():
        e["median_first_in_tolerance_s"] = float(np.median(e.pop("first_s"))) if e["not_held"] else None
        e["median_in_tolerance_pct"] = float(np.median(e.pop("held"))) if e["not_held"] else None
    return out
