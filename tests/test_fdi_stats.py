"""testbed.fdi_stats (issue 15's statistics): a small real nominal batch and the bad-input path.

Expected values: nominal flight under noise has no failure to find, so the FDI must report no false
alarm and no isolation (issue 15's false-alarm criterion); flight time = runs x duration."""

from __future__ import annotations

import json

from testbed import fdi_stats


def test_nominal_batch_counts_flight_time_and_no_false_alarm(tmp_path, capsys):
    out = tmp_path / "nominal.jsonl"
    rc = fdi_stats.main(["nominal", "--seeds", "1", "--duration", "30", "--controllers", "pd-mix",
                         "--jobs", "1", "--out", str(out)])
    assert rc == 0
    agg = json.loads(capsys.readouterr().out)
    assert agg["runs"] == 2 and agg["flight_h"] == round(2 * 30 / 3600, 2)
    assert agg["false_alarms"] == 0 and agg["isolations"] == 0
    recs = [json.loads(line) for line in out.read_text().splitlines()]
    assert {r["maneuver"] for r in recs} == {"representative", "reverse"}


def test_bad_counts_exit_2_one_line(capsys):
    assert fdi_stats.main(["nominal", "--seeds", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--seeds" in err


def test_bad_recovery_arms_or_doubles_exit_2_one_line(capsys):
    for argv in (["--arms", "fdi,psychic"], ["--doubles", "7+8,13+1"], ["--doubles", "7-8"]):
        assert fdi_stats.main(["recovery", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--arms" in err and "--doubles" in err and "Traceback" not in err
