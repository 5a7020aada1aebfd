"""The output directory of a campaign: ``campaign.json`` (settings) and ``results.jsonl``.

One JSON object per line and run, appended (flushed and fsynced) as runs
finish, by the campaign's one writer (the process that submitted the runs,
whatever executed them); the last line for a run key wins (``--retry-errors``
appends again). A truncated last line (a kill mid-write) is skipped with a
warning. Each record carries ``id`` (``record_id`` of its ``sim_options``: the
complete ``testbed.sim.SimOptions`` it flew) so ``campaign rerun ID`` can fly
it again.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

from testbed.campaign.plan import CampaignSettings, record_key

RESULTS = "results.jsonl"
META = "campaign.json"


def check_settings(out: Path, settings: CampaignSettings) -> None:
    """Write ``campaign.json`` on first use; ValueError if the directory holds other settings."""
    out.mkdir(parents=True, exist_ok=True)
    meta = out / META
    want = settings.physics()
    if meta.exists():
        have = json.loads(meta.read_text())["settings"]
        # a key written before it existed had its default then (noise, truth errors, estimator)
        default = {f.name: f.default for f in dataclasses.fields(CampaignSettings)}
        diff = {k: (have.get(k, default[k]), v) for k, v in want.items() if have.get(k, default[k]) != v}
        if diff:
            txt = ", ".join(f"{k}: {a!r} there, {b!r} now" for k, (a, b) in diff.items())
            raise ValueError(f"{out} holds a campaign with different settings ({txt}); "
                             f"use another --out or the same settings")
        return
    meta.write_text(json.dumps({"settings": want}, indent=1) + "\n")


def load_records(out: Path) -> list[dict]:
    """All records of ``out/results.jsonl`` in file order ([] if none)."""
    path = Path(out) / RESULTS
    if not path.exists():
        return []
    recs = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            recs.append(json.loads(line))
        except json.JSONDecodeError:
            print(f"tfr-hil: warning: {path}:{n}: unreadable line skipped", file=sys.stderr)
    return recs


def latest(records: list[dict]) -> dict[tuple, dict]:
    """Run key -> its last record."""
    return {record_key(r): r for r in records}


def record_id(sim_options: dict) -> str:
    """12 hex digits of the SHA-1 of the canonical JSON of a run's complete sim options."""
    return hashlib.sha1(json.dumps(sim_options, sort_keys=True).encode()).hexdigest()[:12]


def find_record(rid: str, dirs) -> tuple[Path, dict]:
    """(directory, last record) whose id starts with ``rid`` in the campaign directories ``dirs``;
    ValueError unless exactly one run matches."""
    rid = rid.strip().lower()
    if len(rid) < 4 or any(c not in "0123456789abcdef" for c in rid):
        raise ValueError(f"a record id is 4 to 12 hex digits (the records' \"id\"), got {rid!r}")
    hits: dict[str, tuple[Path, dict]] = {}
    for d in dirs:
        for r in load_records(d):
            if str(r.get("id", "")).startswith(rid):
                hits[r["id"]] = (Path(d), r)
    if not hits:
        raise ValueError(f"no record with id {rid!r} in {', '.join(map(str, dirs)) or 'no directory'}")
    if len(hits) > 1:
        raise ValueError(f"id {rid!r} is ambiguous: {', '.join(sorted(hits))}")
    return next(iter(hits.values()))


class ResultWriter:
    """Appends one record per line; durable after each ``append``."""

    def __init__(self, out: Path):
        path = Path(out) / RESULTS
        torn = path.exists() and path.stat().st_size and not path.read_bytes().endswith(b"\n")
        self._f = open(path, "a", encoding="utf-8")  # noqa: SIM115 (closed in close())
        if torn:  # a line cut by a kill: end it, so the next record stays readable
            self._f.write("\n")

    def append(self, rec: dict) -> None:
        self._f.write(json.dumps(rec) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


@functools.cache
def code_version() -> str:
    """git HEAD (short), plus "+dirty-<sha1 of the diff>" when the code a run executes (the
    ground station, plant, flight software, the offline loop; not this package or the HIL
    orchestration) has uncommitted edits, so records of different code states stay apart.
    Computed once per process (a worker reports the code it imported)."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                              text=True, timeout=10).stdout.strip()
        diff = subprocess.run(["git", "diff", "HEAD", "--", "groundstation", "sim_plant", "satellite_fw/gnc",
                               "testbed/sim.py", "testbed/metrics.py"], cwd=root, capture_output=True,
                              timeout=20).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (head or "unknown") + (f"+dirty-{hashlib.sha1(diff).hexdigest()[:8]}" if diff else "")
