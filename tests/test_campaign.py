"""Campaign planning, bad input and the report's numbers (no simulation; SPEC 5, 6a)."""

import json

import pytest

from sim_plant.vehicle import load_vehicle
from testbed.campaign.plan import (
    CampaignSettings,
    build_plan,
    class_of,
    classes,
    combinations,
    parse_maneuvers,
    parse_sizes,
)
from testbed.campaign.report import write_report
from testbed.campaign.store import check_settings
from testbed.campaign.summary import coverage
from testbed.cli import main
from testbed.coverage import failure_classes


@pytest.mark.parametrize(("size", "n_combos", "n_classes"), [(1, 12, 1), (2, 66, 7), (3, 220, 21)])
def test_enumeration_matches_the_coverage_module(size, n_combos, n_classes):
    combos = combinations("6dof", size)
    assert len(combos) == len(set(combos)) == n_combos
    cls = classes("6dof", size)
    assert len(cls) == len(failure_classes(load_vehicle("6dof"), size)) == n_classes
    members = [m for c in cls for m in c.members]
    assert sorted(members) == sorted(combos)  # every combination in exactly one class
    assert all(class_of("6dof", size)[m].index == c.index for c in cls for m in c.members)
    assert all(c.representative == min(c.members) for c in cls)


def test_plan_by_classes_and_all():
    s = CampaignSettings(controller="piecewise")
    mans = ("representative", "reverse")
    by_cls = build_plan(s, (1, 2, 3), mans)
    assert len(by_cls) == 29 * 2 and all(r.representative for r in by_cls)
    every = build_plan(s, (1, 2, 3), mans, all_combinations=True)
    assert len(every) == 298 * 2 and sum(r.representative for r in every) == 58
    assert len({r.key for r in every}) == len(every)


def test_bad_input_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(ValueError, match="unknown controller 'nope'"):
        CampaignSettings(controller="nope")
    with pytest.raises(ValueError, match=r"sizes must be among \(1, 2, 3\).*'1,4'"):
        parse_sizes("1,4")
    with pytest.raises(ValueError, match="comma-separated integers"):
        parse_sizes("two")
    with pytest.raises(ValueError, match="--maneuvers takes"):
        parse_maneuvers("representative,sideways")
    with pytest.raises(ValueError, match="duration must be > 0"):
        CampaignSettings(duration_s=0)
    check_settings(tmp_path, CampaignSettings(controller="piecewise", duration_s=60))
    check_settings(tmp_path, CampaignSettings(controller="mpc", duration_s=60))  # same physics: fine
    with pytest.raises(ValueError, match=r"different settings \(duration_s: 60.0 there, 90.0 now\)"):
        check_settings(tmp_path, CampaignSettings(controller="piecewise", duration_s=90))
    for argv, msg in ((["--controller", "nope"], "unknown controller"), (["--sizes", "4"], "sizes must be"),
                      (["--jobs", "0"], "--jobs must be >= 1"),
                      (["--controller", "piecewise", "--duration", "90"], "different settings")):
        assert main(["campaign", "--out", str(tmp_path), *argv]) == 2
        assert msg in capsys.readouterr().err
    assert main(["report", str(tmp_path / "none")]) == 2
    assert "no results.jsonl" in capsys.readouterr().err


def _rec(failed, maneuver, completed, t=None, fuel=None, status="ok"):
    return {"controller": "mpc", "vehicle": "6dof", "failed": list(failed), "maneuver": maneuver,
            "status": status, "completed": completed, "completion_time_s": t, "fuel_pct": fuel, "code": "test"}


@pytest.fixture
def hand_written(tmp_path):
    """Singles: the class completes both ways. Doubles, one run per class representative: classes 1-5
    complete both ways, class 6 only the representative maneuver, class 7 neither; plus one more
    member of class 1 simulated, failing on reverse (so class 1 is not handled once measured)."""
    recs = [_rec((1,), "representative", True, 40.0, 2.0), _rec((1,), "reverse", True, 50.0, 3.0)]
    cls = classes("6dof", 2)
    for i, c in enumerate(cls):
        rep = c.representative
        recs.append(_rec(rep, "representative", i < 6, 60.0 + i if i < 6 else None, 1.0 if i < 6 else None))
        recs.append(_rec(rep, "reverse", i < 5, 70.0 + i if i < 5 else None, 1.5 if i < 5 else None))
    other = cls[0].members[1]
    recs += [_rec(other, "representative", False), _rec(other, "reverse", False),
             _rec(other, "representative", True, 65.0, 1.2)]  # a retry: the last record wins
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs) + '{"truncated')
    return tmp_path, [len(c.members) for c in cls]


def test_report_numbers_from_hand_written_results(hand_written, capsys):
    d, sizes = hand_written
    assert sizes == [6, 12, 12, 12, 6, 6, 12]
    cov, md, plots = write_report([d], d, markdown=True, plot=True)
    e1, e2 = cov["mpc"]["by_size"]["1"], cov["mpc"]["by_size"]["2"]
    assert e1["handled"]["both"] == {"combinations": 12, "combinations_pct": 100.0, "classes": 1,
                                     "classes_pct": 100.0}
    assert (e1["median_completion_time_s"], e1["median_fuel_pct"]) == (45.0, 2.5)
    # doubles, both maneuvers: classes 2-5 handled (class 1 has a measured failing member)
    assert e2["handled"]["both"]["classes"] == 4 and e2["handled"]["both"]["classes_pct"] == 57.1
    # combinations: class 1 = 5 expanded ok + 1 measured failing; classes 2-5 = 12+12+12+6
    assert e2["handled"]["both"]["combinations"] == 5 + 42 and e2["handled"]["both"]["combinations_pct"] == 71.2
    assert e2["handled"]["representative"]["combinations"] == 54  # 66 minus class 7 (12 members)
    assert e2["handled"]["reverse"]["classes"] == 4 and e2["handled"]["representative"]["classes"] == 6
    assert e2["basis"] == {"measured": 8, "expanded": 58, "missing": 0}
    text = md.read_text()
    # classes: 4/7 with its 95 % Wilson interval (scipy.stats.binomtest(4, 7).proportion_ci("wilson"):
    # 0.2505, 0.8418); combinations expanded from classes carry no interval, they are extrapolated
    assert "| double | 57.1 % (4/7) [25.0, 84.2] | 71.2 % (47/66) extrapolated | 42.8 % | 85.7 % |" in text
    assert e2["rates"]["both"]["combinations"]["extrapolated"] and e2["extrapolated"]
    assert "| 2 | 1 | 1,2 | 6 | 2/2 62 s 1.10 % | 1/2 70 s 1.50 % |" in text
    assert "| 2 | 7 | " in text and text.rstrip().endswith("| no | no |")
    assert [p.name for p in plots] == ["coverage.png", "time_fuel.png", "distributions.png"]
    assert all(p.stat().st_size for p in plots)
    assert "code versions" not in text
    recs = [json.loads(x) for x in (d / "results.jsonl").read_text().splitlines()[:-1]]
    recs[0]["code"] = "other"
    (d / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    assert "WARNING mpc: its records come from 2 code versions" in write_report([d], d)[1].read_text()
    out = capsys.readouterr()
    assert "### Failure cases handled" in out.out and "unreadable line skipped" in out.err


def test_coverage_restricted_to_sizes_and_maneuvers(hand_written):
    d, _ = hand_written
    recs = [json.loads(x) for x in (d / "results.jsonl").read_text().splitlines()[:-1]]
    cov = coverage(recs, sizes=[2], maneuvers=["representative"])["mpc"]
    assert list(cov["by_size"]) == ["2"] and cov["maneuvers"] == ["representative"]
    assert cov["by_size"]["2"]["handled"]["both"] == cov["by_size"]["2"]["handled"]["representative"]


def test_settling_diagnostics_tell_never_from_not_held():
    import numpy as np

    from sim_plant.dynamics import rest_state
    from testbed.campaign.report import why_lines
    from testbed.campaign.settling import settling

    ref = rest_state(6, [0.3, 0.3, 0.3])
    t = np.arange(101.0)
    X = np.repeat(ref[None], t.size, axis=0)
    X[:30, 0] -= np.linspace(0.3, 0.06, 30)  # in position tolerance from t = 30 s
    X[90, 10] = np.radians(1.0)  # a 1 deg/s rate kick at 90 s: not held to the end
    d = settling(6, t, X, ref)
    assert (d["first_in_tolerance_s"], d["last_violation_s"]) == (30.0, 90.0)
    assert d["violations_after_first"] == {"position": 0, "attitude": 0, "speed": 0, "rate": 1}
    assert d["in_tolerance_pct"] == round(100 * 70 / 71, 1)
    assert settling(6, t, X + 1.0, ref)["first_in_tolerance_s"] is None
    recs = [{**_rec((1,), "representative", False), "settling": d},
            {**_rec((2,), "representative", False), "settling": settling(6, t, X + 1.0, ref)}]
    (line,) = why_lines(recs)
    assert line.startswith("mpc: 2 runs not completed: 1 never inside all four tolerances, 1 inside them "
                           "(median first at 30 s, then in tolerance 99 % of the time)") and line.endswith("rate 1")
