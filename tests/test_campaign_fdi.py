"""Campaigns through the on-board FDI (SPEC 6b: failures are not announced unless
--announce-failures): the setting in the directory, the records, the FDI figures of the
report and the FDI-against-oracle table (issue 15's bounds: 5 points, 10 s).

Expected FDI figures are counted by hand from the records' own ``summary.fdi`` (the
definitions of testbed.sim.fdi_summary); the real runs are short PD runs.
"""

import json

import pytest

from testbed.campaign.plan import CampaignSettings
from testbed.campaign.report import fdi_table, fdi_vs_oracle
from testbed.campaign.store import check_settings, load_records
from testbed.campaign.summary import announced, coverage, fdi_stats, labelled
from testbed.cli import main

ARGV = ["campaign", "--controller", "pd-mix", "--sizes", "1", "--maneuvers", "representative",
        "--duration", "20", "--jobs", "1", "--json"]


def test_cli_default_is_the_fdi_and_the_oracle_is_a_flag(tmp_path, capsys):
    assert main([*ARGV, "--out", str(tmp_path / "fdi")]) == 0
    assert main([*ARGV, "--announce-failures", "--out", str(tmp_path / "oracle")]) == 0
    capsys.readouterr()
    fdi, orc = load_records(tmp_path / "fdi"), load_records(tmp_path / "oracle")
    assert len(fdi) == len(orc) == 12
    assert all(r["announce"] is False and r["sim_options"]["announce"] is False
               and r["summary"]["announced"] is False for r in fdi)
    assert all(r["announce"] is True and r["summary"]["announced"] is True for r in orc)
    # the two settings cannot share one results file
    assert main([*ARGV, "--out", str(tmp_path / "fdi"), "--announce-failures"]) == 2
    assert "announce: False there, True now" in capsys.readouterr().err
    # ids differ (the option is part of what a run flies), so a rerun finds each one
    assert not {r["id"] for r in fdi} & {r["id"] for r in orc}


def test_a_directory_written_before_the_fdi_reads_as_the_oracle(tmp_path):
    """campaign.json of the earlier code has no "announce": those runs told the controller."""
    old = CampaignSettings().physics()
    old.pop("announce")
    (tmp_path / "campaign.json").write_text(json.dumps({"settings": old}))
    check_settings(tmp_path, CampaignSettings(announce=True))
    with pytest.raises(ValueError, match="announce: True there, False now"):
        check_settings(tmp_path, CampaignSettings(announce=False))
    assert announced({"controller": "mpc"}) and announced({"sim_options": {"announce": True}})
    assert not announced({"announce": False})


def _rec(failed, events, false_alarms=0, completed=True, t=40.0, announce=False, seed=0):
    return {"controller": "mpc", "vehicle": "6dof", "failed": list(failed), "maneuver": "representative",
            "seed": seed, "failure_time_s": 0.0, "status": "ok", "announce": announce, "completed": completed,
            "completion_time_s": t if completed else None, "fuel_pct": 1.5 if completed else None,
            "summary": {"fdi": {"events": events, "false_alarms": false_alarms}}}


def _ev(tid, first, iso, mode="stuck-off", as_=None):
    return {"thruster": tid, "mode": mode, "injected_s": 0.0, "first_commanded_s": first,
            "isolated_s": iso, "isolated_as": as_ if as_ is not None else (mode if iso is not None else None)}


def test_fdi_figures_by_hand():
    recs = [_rec([1], [_ev(1, 2.0, 3.0)]),
            _rec([2], [_ev(2, 5.0, 7.0)], false_alarms=1),
            _rec([3, 4], [_ev(3, 1.0, 2.0), _ev(4, None, None)]),  # 4 never commanded: not seen
            _rec([5], [_ev(5, 4.0, 6.0, as_="stuck-on")]),  # isolated in the wrong mode
            _rec([6], [_ev(6, 1.0, 2.0)], announce=True)]  # oracle: not an FDI run
    f = fdi_stats(recs)
    assert (f["runs"], f["failures"], f["commanded"]) == (4, 5, 4)
    assert (f["isolated_correctly"]["k"], f["isolated_correctly"]["n"]) == (3, 5)
    assert (f["isolated_correctly_of_commanded"]["k"], f["isolated_correctly_of_commanded"]["n"]) == (3, 4)
    # latencies of the correct isolations after the first firing: 1, 2, 1 -> median 1; p95 at index 1.9
    assert f["latency_after_first_firing_s"] == {"median": 1.0, "p95": 1.9, "n": 3}
    assert f["latency_after_injection_s"]["median"] == 3.0  # 3, 7, 2
    assert (f["runs_with_false_alarm"], f["runs_all_isolated"]) == (1, 2)
    assert fdi_stats([recs[-1]]) is None


def test_fdi_against_oracle_is_reported_apart_with_the_issue_15_bounds():
    combos = [(i,) for i in range(1, 13)]
    fdi = [_rec(f, [_ev(f[0], 1.0, 2.0)], t=45.0, completed=f != (12,)) for f in combos]
    orc = [_rec(f, [], t=40.0, announce=True) for f in combos]
    recs = labelled(fdi + orc)
    assert {r["controller"] for r in recs} == {"mpc (FDI)", "mpc (oracle)"}
    assert {r["base_controller"] for r in recs} == {"mpc"}
    assert labelled(recs) == recs  # idempotent
    cov = coverage(recs, sizes=(1,), maneuvers=("representative",))
    assert cov["mpc (FDI)"]["by_size"]["1"]["handled"]["both"]["combinations"] == 11
    assert cov["mpc (oracle)"]["by_size"]["1"]["failures_known_by"] == "oracle"
    head, rows = fdi_vs_oracle(cov)
    # 11/12 = 91.7 % vs 100 %: -8.3 points, outside the 5-point bound; median 45 vs 40 s: +5 s
    assert rows == [["mpc", "single", "11/12 (91.7 %) [64.6, 98.5]", "12/12 (100.0 %) [75.8, 100.0]", "-8.3",
                     "45.0", "40.0", "+5.0", "no"]]
    h, r = fdi_table(cov)
    assert len(r) == 1 and r[0][:4] == ["mpc (FDI)", "single", "12", "12 (12)"]
    # one controller only one way: plain name, no comparison
    only = coverage(labelled(fdi), sizes=(1,), maneuvers=("representative",))
    assert list(only) == ["mpc"] and fdi_vs_oracle(only) is None
    # the oracle arm still running (singles 1..6 recorded; 7..12 take their class's outcome): the
    # table is given, labelled, without an interval (this raised a TypeError before)
    part = coverage(labelled(fdi + orc[:6]), sizes=(1,), maneuvers=("representative",))
    (row,) = fdi_vs_oracle(part)[1]
    assert row[3] == "12/12 (100.0 %) (extrapolated, no interval)"


def test_report_of_real_fdi_and_oracle_campaigns(tmp_path, capsys):
    assert main([*ARGV, "--out", str(tmp_path / "fdi")]) == 0
    assert main([*ARGV, "--announce-failures", "--out", str(tmp_path / "oracle")]) == 0
    capsys.readouterr()
    assert main(["report", str(tmp_path / "fdi"), str(tmp_path / "oracle"), "--out", str(tmp_path),
                 "--json"]) == 0
    cov = json.loads(capsys.readouterr().out)["coverage"]
    assert set(cov) == {"pd-mix (FDI)", "pd-mix (oracle)"}
    recs = load_records(tmp_path / "fdi")
    f = cov["pd-mix (FDI)"]["by_size"]["1"]["fdi"]
    right = sum(e["isolated_as"] == e["mode"] for r in recs for e in r["summary"]["fdi"]["events"])
    assert (f["runs"], f["failures"], f["isolated_correctly"]["k"]) == (12, 12, right)
    md = (tmp_path / "report.md").read_text()
    assert "## On-board FDI (failures not announced)" in md and "## FDI against the oracle" in md
    assert "found by the on-board FDI (not announced)" in md and "announced (oracle)" in md
