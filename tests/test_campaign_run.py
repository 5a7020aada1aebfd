"""Campaigns that simulate: resume, a crashing controller, Ctrl-C, and the CLI end to end (SPEC 6, 6a)."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from testbed import sim
from testbed.campaign.plan import CampaignSettings, build_plan
from testbed.campaign.runner import run_campaign
from testbed.campaign.store import load_records
from testbed.cli import main

MANS = ("representative", "reverse")


def _lines(d):
    return (d / "results.jsonl").read_text().splitlines()


def test_second_invocation_runs_nothing_new(tmp_path):
    s = CampaignSettings(controller="pd-mix", duration_s=20)
    specs = build_plan(s, (1, 2), ("representative",))
    first = run_campaign(s, specs, tmp_path, jobs=2)
    assert (first.planned, first.skipped, first.ran, first.errors) == (8, 0, 8, 0)
    with open(tmp_path / "results.jsonl", "a") as f:
        f.write('{"controller": "pd-mix", "fai')  # a record torn by a kill: that run is simply missing
    before = _lines(tmp_path)
    again = run_campaign(s, specs, tmp_path, jobs=2)
    assert (again.skipped, again.ran) == (8, 0) and _lines(tmp_path) == before
    more = run_campaign(s, build_plan(s, (1, 2), MANS), tmp_path, jobs=1)  # extending the selection
    assert (more.skipped, more.ran) == (8, 8) and len(load_records(tmp_path)) == 16


@pytest.fixture
def boom_controller(monkeypatch):
    """A registry entry "boom" that raises on the reverse maneuver (pd-mix otherwise); removed afterwards."""
    def factory(vehicle, mask, x_ref, opts):
        if opts.maneuver == "reverse":
            raise RuntimeError("injected controller crash")
        return sim.CONTROLLERS["pd-mix"](vehicle, mask, x_ref, opts)

    monkeypatch.setitem(sim.CONTROLLERS, "boom", factory)
    yield "boom"
    monkeypatch.undo()
    assert "boom" not in sim.CONTROLLERS


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_crashed_run_is_recorded_and_the_campaign_goes_on(tmp_path, boom_controller, jobs):
    s = CampaignSettings(controller=boom_controller, duration_s=20)
    specs = build_plan(s, (1, 2), ("reverse", "representative"))
    res = run_campaign(s, specs, tmp_path, jobs=jobs)
    assert (res.ran, res.errors) == (16, 8)
    recs = load_records(tmp_path)
    bad = [r for r in recs if r["status"] == "error"]
    assert {r["maneuver"] for r in bad} == {"reverse"} and not any(r["completed"] for r in bad)
    assert all(r["error"] == "RuntimeError: injected controller crash" and "traceback" in r for r in bad)
    assert all(r["status"] == "ok" and r["fuel_pct"] > 0 for r in recs if r["maneuver"] == "representative")
    assert run_campaign(s, specs, tmp_path, jobs=jobs).ran == 0  # errors count as done ...
    assert run_campaign(s, specs, tmp_path, jobs=jobs, retry_errors=True).ran == 8  # ... unless retried


def test_ctrl_c_stops_cleanly_and_keeps_what_is_done(tmp_path):
    argv = [sys.executable, "-m", "testbed.cli", "campaign", "--controller", "pd-mix", "--sizes", "2,3",
            "--duration", "100", "--jobs", "2", "--out", str(tmp_path), "--json"]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "results.jsonl").exists() or not _lines(tmp_path):
            assert time.monotonic() < deadline and p.poll() is None
            time.sleep(0.1)
        os.killpg(p.pid, signal.SIGINT)  # as the terminal does: the whole foreground group
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130, err
    summary = json.loads(out)
    # every double and triple on both maneuvers: 2 x (66 + 220) = 572 runs, far more than fit between the
    # first record and the SIGINT, so the interruption always lands mid-campaign (the 56-run class
    # campaign this test used could finish first under load)
    assert summary["runs"]["planned"] == 572
    assert summary["interrupted"] and 0 < summary["runs"]["ran"] < 572 and "resume" in err
    kept = load_records(tmp_path)
    assert len(kept) == summary["runs"]["ran"] and all(r["status"] == "ok" for r in kept)


def test_tiny_real_campaign_through_the_cli(tmp_path, capsys):
    out = tmp_path / "pw"
    # the oracle (--announce-failures): the thesis's planner knows the failure (Table 6.3)
    argv = ["campaign", "--controller", "piecewise", "--sizes", "1", "--classes", "--duration", "110",
            "--announce-failures", "--jobs", "1", "--out", str(out), "--json"]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    assert (s["method"], s["runs"]["ran"], s["interrupted"]) == ("classes", 2, False)
    assert "expanded" in s["by_size"]["1"]["combinations_note"] and "thesis" in s["note"]
    e = s["by_size"]["1"]
    assert e["handled"]["both"] == {"combinations": 12, "combinations_pct": 100.0, "classes": 1,
                                    "classes_pct": 100.0}
    assert 60 < e["median_completion_time_s"] < 110 and e["basis"] == {"measured": 1, "expanded": 11,
                                                                      "missing": 0}
    assert main(argv) == 0 and json.loads(capsys.readouterr().out)["runs"]["skipped_existing"] == 2
    assert main(["report", str(out), "--plot", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["coverage"]["piecewise"]["by_size"]["1"]["handled"]["both"]["classes_pct"] == 100.0
    assert sorted(p.name for p in out.iterdir()) == ["campaign.json", "coverage.png", "distributions.png",
                                                     "report.md", "results.jsonl", "time_fuel.png"]
    # 1/1 class: Wilson [1/(1 + z^2), 1] = [20.7, 100] %; the 12 combinations are extrapolated from it
    assert ("| single | 100.0 % (1/1) [20.7, 100.0] | 100.0 % (12/12) extrapolated | 100.0 % | 100.0 % |"
            in (out / "report.md").read_text())
