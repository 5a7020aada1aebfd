"""`tfr-hil campaign rerun RECORD_ID`: fly one recorded run again from its record alone.

A record's ``sim_options`` is the complete ``testbed.sim.SimOptions`` it flew
(seed, failure time, noise and truth-error switches included), so the same code
lands on the same trajectory. *Same outcome* means the same ``status``,
``completed`` and ``completion_time_s``; ``identical`` also needs every other
summary field (fuel, final errors, peak rate) to be equal.
"""

from __future__ import annotations

import dataclasses

from testbed.campaign.runner import SUMMARY_FIELDS, fly
from testbed.campaign.store import code_version

OUTCOME = ("status", "completed", "completion_time_s")


def options_from_record(rec: dict):
    """The SimOptions of a record; ValueError if the record has none or fields this code lacks."""
    from testbed.sim import SimOptions

    d = rec.get("sim_options")
    if not isinstance(d, dict):
        raise ValueError(f"record {rec.get('id', '?')} has no sim_options (written before records carried "
                         f"them): re-run its campaign to rerun it")
    known = {f.name for f in dataclasses.fields(SimOptions)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"record {rec['id']} sets {', '.join(unknown)}, which this code's SimOptions lacks "
                         f"(recorded with code {rec.get('code')}, this is {code_version()})")
    return SimOptions(**{**d, "failed": tuple(d["failed"])})


def rerun(rec: dict) -> dict:
    """Fly the record again: {"id", "same_outcome", "identical", "then", "now", "differences",
    "code_then", "code_now"}."""
    now = fly(options_from_record(rec))
    keys = ("status", *SUMMARY_FIELDS)
    then = {k: rec.get(k) for k in keys}
    got = {k: now.get(k) for k in keys}
    diff = {k: [then[k], got[k]] for k in keys if then[k] != got[k]}
    return {"id": rec["id"], "same_outcome": all(then[k] == got[k] for k in OUTCOME), "identical": not diff,
            "then": then, "now": got, "differences": diff, "code_then": rec.get("code"),
            "code_now": code_version(), "error": now.get("error")}
