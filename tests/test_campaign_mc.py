"""Monte Carlo campaigns: intervals, failure injection times, seeds, rerun of one record, bad input.

Wilson score intervals are checked against Newcombe (Stat. Med. 17 (1998) 857, Table I,
method 3) and the closed forms at k = 0 and k = n; quantiles against hand values.
"""

import json

import numpy as np
import pytest

from sim_plant.vehicle import load_vehicle
from testbed.campaign.plan import CampaignSettings, build_plan, parse_failure_times
from testbed.campaign.runner import run_campaign
from testbed.campaign.stats import median_p95, rate, wilson
from testbed.campaign.store import load_records
from testbed.cli import main
from testbed.sim import SimOptions, run_sim

Z2 = 1.959963984540054 ** 2  # Phi^-1(0.975)^2


@pytest.mark.parametrize(("k", "n", "lo", "hi"), [(81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605),
                                                  (0, 20, 0.0, 0.1611), (1, 29, 0.0061, 0.1718)])
def test_wilson_interval_matches_newcombe(k, n, lo, hi):
    got = wilson(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-5)


@pytest.mark.parametrize("n", [1, 7, 66, 220])
def test_wilson_interval_closed_forms_at_the_ends(n):
    assert wilson(n, n) == pytest.approx((n / (n + Z2), 1.0), rel=1e-12)
    assert wilson(0, n) == pytest.approx((0.0, Z2 / (n + Z2)), rel=1e-12)
    if n > 1:
        lo, hi = wilson(n // 2, n)
        assert 0 < lo < (n // 2) / n < hi < 1


def test_rate_and_quantiles_by_hand():
    assert rate(12, 12) == {"k": 12, "n": 12, "pct": 100.0, "ci95_pct": [75.8, 100.0]}  # 12 / (12 + z^2)
    assert rate(0, 0) == {"k": 0, "n": 0, "pct": None, "ci95_pct": None}
    # 1..20: median 10.5; p95 at fractional index 0.95 * 19 = 18.05 -> 19 + 0.05 * (20 - 19)
    assert median_p95([*range(1, 21), None]) == {"median": 10.5, "p95": 19.05, "n": 20}
    assert median_p95([]) == {"median": None, "p95": None, "n": 0}
    with pytest.raises(ValueError, match="successes"):
        wilson(3, 2)


def test_failure_time_injects_in_the_plant_at_that_instant():
    """Thruster 9 fails at 12.05 s: the run equals the nominal one up to 12 s; the plant cuts thruster 9's
    12 s firing at 12.05 s (its window is longer), and the controller is told from the 13 s period on."""
    v = load_vehicle("6dof")
    nominal = run_sim(SimOptions(controller="pd-mix", duration_s=30))
    late = run_sim(SimOptions(controller="pd-mix", failed=(9,), failure_time_s=12.05, duration_s=30))
    on9 = np.array([v.on_times(u)[8] for u in nominal.U])
    assert on9[8] > 0 and on9[12] > 0.05  # it fires before the failure, longer than 50 ms at 12 s
    np.testing.assert_array_equal(late.X[:13], nominal.X[:13])
    assert not np.array_equal(late.X[13], nominal.X[13])
    assert late.summary["thruster_on_time_s"][8] == pytest.approx(on9[:12].sum() + 0.05, abs=1e-9)
    assert np.all(late.U[13:, 8] == 0) and late.summary["failure_time_s"] == 12.05
    assert main(["sim", "--failed", "9", "--failure-time", "-1", "--duration", "5"]) == 2


def test_seeds_draw_their_own_dispersions_and_rerun_lands_on_the_same_record(tmp_path, capsys):
    out = tmp_path / "mc"
    argv = ["campaign", "--controller", "pd-mix", "--sizes", "1", "--maneuvers", "representative", "--duration",
            "25", "--seeds", "2", "--failure-times", "0,5", "--jobs", "2", "--out", str(out), "--json"]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    assert (s["runs"]["ran"], s["seeds"], s["failure_times_s"], s["method"]) == (48, [0, 1], [0.0, 5.0], "all")
    assert s["settings"]["noise"] and s["settings"]["truth_errors"] and not s["extrapolated"]
    e = s["by_size"]["1"]
    assert e["draws"] == 4 and e["basis"] == {"measured": 48, "expanded": 0, "missing": 0}
    assert e["rates"]["both"]["combinations"]["n"] == 48 and e["rates"]["both"]["combinations"]["ci95_pct"]
    recs = load_records(out)
    assert len({r["id"] for r in recs}) == 48
    by = {(r["seed"], r["failure_time_s"]): r for r in recs if r["failed"] == [3]}
    assert by[(0, 0.0)]["fuel_pct"] != by[(1, 0.0)]["fuel_pct"]  # each seed its own noise and truth errors
    assert by[(0, 0.0)]["fuel_pct"] != by[(0, 5.0)]["fuel_pct"]  # and the failure time matters
    rec = by[(1, 5.0)]
    assert rec["sim_options"]["seed"] == 1 and rec["sim_options"]["failure_time_s"] == 5.0
    assert main(["campaign", "rerun", rec["id"], "--out", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["identical"] and r["same_outcome"] and r["now"]["fuel_pct"] == rec["fuel_pct"]
    # a record whose stored outcome is not what its options fly: rerun says so and exits 1
    lines = (out / "results.jsonl").read_text().splitlines()
    forged = [json.loads(x) for x in lines]
    for f in forged:
        if f["id"] == rec["id"]:
            f["completed"], f["completion_time_s"] = (not f["completed"]), 7.0
    (out / "results.jsonl").write_text("".join(json.dumps(f) + "\n" for f in forged))
    assert main(["campaign", "rerun", rec["id"][:8], "--out", str(out)]) == 1
    assert "DIFFERENT outcome" in capsys.readouterr().err


def test_classes_are_labelled_extrapolated(tmp_path, capsys):
    s = CampaignSettings(controller="pd-mix", duration_s=20)
    assert run_campaign(s, build_plan(s, (2,), ("representative",)), tmp_path, jobs=1).ran == 7
    assert main(["report", str(tmp_path), "--json"]) == 0
    e = json.loads(capsys.readouterr().out)["coverage"]["pd-mix"]["by_size"]["2"]
    assert e["extrapolated"] and e["basis"] == {"measured": 7, "expanded": 59, "missing": 0}
    assert e["rates"]["both"]["combinations"] == {"k": 0, "n": 66, "pct": 0.0, "ci95_pct": None,
                                                  "extrapolated": True}
    assert e["rates"]["both"]["classes"]["ci95_pct"] == [0.0, 35.4]  # z^2 / (7 + z^2)
    assert "extrapolated" in (tmp_path / "report.md").read_text()


@pytest.mark.parametrize(("argv", "msg"), [
    (["--seeds", "0"], "--seeds must be >= 1"),
    (["--seeds", "3", "--no-noise", "--no-truth-errors"], "identical runs"),
    (["--failure-times", "0,x"], "--failure-times takes comma-separated seconds"),
    (["--failure-times", "400"], "must lie in [0, 300)"),
    (["--executor", "dask"], "needs --scheduler"),
    (["--executor", "dask", "--scheduler", "127.0.0.1:8786"], "tcp://HOST:PORT"),
    (["--scheduler", "tcp://127.0.0.1:8786"], "--scheduler is for --executor dask"),
    (["--workers", "2"], "--workers takes N >= 1 with --executor dask-local"),
    (["--executor", "dask-local", "--workers", "0"], "--workers takes N >= 1"),
    (["--estimator", "kf", "--controller", "nope"], "unknown controller"),
])
def test_bad_campaign_input_is_one_clear_line(tmp_path, capsys, argv, msg):
    assert main(["campaign", "--out", str(tmp_path / "c"), *argv]) == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "c" / "results.jsonl").exists()


def test_bad_rerun_input_is_one_clear_line(tmp_path, capsys):
    assert main(["campaign", "rerun", "xyz", "--out", str(tmp_path)]) == 2
    assert "no results.jsonl" in capsys.readouterr().err
    (tmp_path / "results.jsonl").write_text(json.dumps({"id": "abcdef012345", "controller": "pd-mix"}) + "\n")
    assert main(["campaign", "rerun", "xyz", "--out", str(tmp_path)]) == 2
    assert "4 to 12 hex digits" in capsys.readouterr().err
    assert main(["campaign", "rerun", "abcd", "--out", str(tmp_path)]) == 2
    assert "has no sim_options" in capsys.readouterr().err
    assert main(["campaign", "rerun", "0123", "--out", str(tmp_path)]) == 2
    assert "no record with id '0123'" in capsys.readouterr().err
    assert parse_failure_times("10, 0,10", 300) == (10.0, 0.0)
