"""Sufficient STLC test (thesis sect. 3.3.2, App. A) and the Table 3.3 / CLI contract."""

import json

import numpy as np
import pytest
import sympy as sp

from groundstation.analysis.analyze import ControllabilityAnalyzer
from groundstation.analysis.lie import BracketEvaluator
from groundstation.analysis.model import ThrusterSet, pair_model, rest_point
from groundstation.analysis.stlc import stlc_test
from groundstation.analysis.table import TABLE_3_3, build_table, single_and_double_sets
from sim_plant.vehicle import load_vehicle

CASES = [(row.vehicle, row.label, c, row.stlc) for row in TABLE_3_3 for c in row.cases]
ATTITUDES = {"6dof": (0.3, -0.2, 0.5), "3dof": 0.7}  # a generic zero-velocity attitude [rad]


def _case_id(case) -> str:
    vehicle, _, failed, _ = case
    return f"{vehicle}-fail-{'-'.join(map(str, failed)) or 'none'}"


@pytest.fixture(scope="module")
def analyzers():
    """Identity-attitude analyzers and generic-attitude ones (bracket caches shared per module)."""
    return {(name, gen): ControllabilityAnalyzer(load_vehicle(name), attitude=ATTITUDES[name] if gen else None)
            for name in ("6dof", "3dof") for gen in (False, True)}


@pytest.mark.parametrize("case", CASES, ids=[_case_id(c) for c in CASES])
def test_table_3_3_row(analyzers, case):
    """Thesis Table 3.3, one concrete failure set per case (identity attitude, at rest)."""
    vehicle, _, failed, thesis_stlc = case
    rep = analyzers[(vehicle, False)].analyze(failed)
    assert rep.stlc.passed is thesis_stlc, rep.stlc.reason
    assert rep.stlc.drift_zero
    # Sect. 3.3.1: the linearisation is positive-span controllable only without failures.
    assert rep.lti.positive_span_controllable is (failed == ())


@pytest.mark.parametrize("case", CASES, ids=[_case_id(c) for c in CASES])
def test_table_3_3_row_generic_attitude(analyzers, case):
    """Same verdicts at a non-identity zero-velocity attitude ("from any zero-velocity state", sect. 3.3.2)."""
    vehicle, _, failed, thesis_stlc = case
    assert analyzers[(vehicle, True)].analyze(failed).stlc.passed is thesis_stlc


def test_3dof_no_failure_spanning_set_eq_3_42(analyzers):
    rep = analyzers[("3dof", False)].analyze(())
    assert rep.stlc.spanning == ("g1", "g2", "g3", "[f,g1]", "[f,g2]", "[f,g3]")
    assert rep.stlc.larc_degree == 2 and rep.stlc.bad_checked == ("f",)


def test_3dof_thrusters_1_4_failed_eq_a3_a4(analyzers):
    """Good brackets up to degree 3 are {g2, g3, [f,g2], [f,g3]} (A.3); the bad
    [g2,[f,g2]] and [g3,[f,g3]] (A.4) are not neutralised."""
    s = analyzers[("3dof", False)].analyze((1, 4)).stlc
    assert s.spanning == ("g2", "g3", "[f,g2]", "[f,g3]")
    assert s.bad_not_neutralised == ("[g2,[f,g2]]", "[g3,[f,g3]]")
    assert s.decided_degree == 3 and s.larc_degree is None


def test_3dof_thrusters_2_5_failed_eq_a5_a7(analyzers):
    """LARC at degree 4 (A.5/A.6); bad brackets of A.7 are neutralised."""
    s = analyzers[("3dof", False)].analyze((2,)).stlc
    assert s.larc_degree == 4
    assert {"[g1,[f,g1]]", "[g3,[f,g3]]"} <= set(s.bad_checked)
    assert s.bad_not_neutralised == ()
    # The thesis's own spanning set (A.5) is full rank too.
    ts = ThrusterSet.from_vehicle(load_vehicle("3dof"))
    sysm = pair_model(ts, [2])
    ev = BracketEvaluator(sysm.x, {"f": sysm.f, "g1": sysm.g[0], "g3": sysm.g[1]}, rest_point(ts))
    keys = ["g1", "g3", ("f", "g1"), ("f", "g3"), ("g1", ("f", "g3")), (("f", "g1"), ("f", "g3"))]
    assert np.linalg.matrix_rank(np.array([ev.value(k) for k in keys])) == 6


def test_3dof_degree_4_is_needed(analyzers):
    """With the limit at 3 the 2/5 case cannot pass: the LARC needs degree 4."""
    an = ControllabilityAnalyzer(load_vehicle("3dof"), max_degree=3)
    s = an.analyze((2,)).stlc
    assert not s.passed and s.rank == 5 and "inconclusive" in s.reason


def test_6dof_no_failure_eq_a10(analyzers):
    s = analyzers[("6dof", False)].analyze(()).stlc
    assert s.spanning == tuple(f"g{k}" for k in range(1, 7)) + tuple(f"[f,g{k}]" for k in range(1, 7))
    assert s.larc_degree == 2


def test_6dof_thrusters_1_7_failed_eq_a12_a13(analyzers):
    """Degree <= 3 good brackets are not full rank (A.12); of the bad brackets of
    A.13, [g2,[f,g2]] is neutralised and some are not (see the module report:
    with the Table 6.1 geometry it is 2 of 5, the thesis says 4)."""
    s = analyzers[("6dof", False)].analyze((1, 7)).stlc
    assert s.rank == 11 and s.larc_degree is None and s.decided_degree == 3
    thesis_bad = {f"[g{k},[f,g{k}]]" for k in range(2, 7)}
    assert thesis_bad <= set(s.bad_checked)
    assert "[g2,[f,g2]]" not in s.bad_not_neutralised
    assert set(s.bad_not_neutralised) == {"[g3,[f,g3]]", "[g4,[f,g4]]"}


def test_drift_not_zero_fails():
    """Condition 1: away from zero velocity the drift f is a bad bracket that nothing neutralises."""
    ts = ThrusterSet.from_vehicle(load_vehicle("3dof"))
    sysm = pair_model(ts)
    pt = dict(rest_point(ts))
    pt[sysm.x[2]] = sp.Rational(1, 10)  # vx = 0.1 m/s
    s = stlc_test(sysm, pt)
    assert not s.passed and not s.drift_zero and s.bad_not_neutralised == ("f",)


def test_extended_6dof_table():
    """All 78 single/double failure sets: symmetry classes agree, none passes the test."""
    res = build_table(extended=True)
    assert res.all_match
    assert len(res.extended) == 78 == len(single_and_double_sets(12))
    assert sum(len(c) for c in res.classes) == 78
    js = res.to_json()
    assert all(c["consistent"] for c in js["extended_6dof"]["classes"])
    assert not any(r["stlc"] or r["lti_positive_span_controllable"] for r in js["extended_6dof"]["rows"])
    assert res.wall_time_s < 60


# ------------------------------------------------------------------------- CLI
def _run(argv):
    from testbed.cli import main

    return main(argv)


def test_cli_json_contract(capsys):
    rc = _run(["analyze", "controllability", "--vehicle", "6dof", "--failed", "9", "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    obj = json.loads(out)  # exactly one JSON object
    assert out.strip().count("\n") == 0
    assert obj["lti_rank_controllable"] is True
    assert obj["lti_positive_span_controllable"] is False
    assert obj["stlc"] is False
    assert obj["failed"] == [9] and obj["lti_rank"] == 12
    assert "[g5,[f,g5]]" in obj["bad_brackets_not_neutralised"]


def test_cli_no_failed_means_no_failure(capsys):
    assert _run(["analyze", "controllability", "--vehicle", "3dof", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["failed"] == [] and obj["stlc"] and obj["lti_positive_span_controllable"]
    assert obj["spanning_brackets"][-1] == "[f,g3]"


def test_cli_human_output_lists_brackets(capsys):
    assert _run(["analyze", "controllability", "--vehicle", "3dof", "--failed", "5"]) == 0
    out = capsys.readouterr().out
    assert "[g1,[f,g3]]" in out and "passed (STLC)" in out and "NOT controllable" in out


def test_cli_table_reproduces_table_3_3(capsys):
    assert _run(["analyze", "table", "--no-extended", "--markdown"]) == 0
    out = capsys.readouterr().out
    assert "MISMATCH" not in out and out.count("| ok |") == len(TABLE_3_3)
    assert _run(["analyze", "controllability", "--table", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["all_match"] is True


def test_cli_bad_thruster_id(capsys):
    assert _run(["analyze", "controllability", "--vehicle", "6dof", "--failed", "0", "--json"]) == 2
    err = capsys.readouterr()
    assert "unknown thruster id 0 for 6dof" in err.err and err.out == ""


def test_bad_degree_rejected():
    with pytest.raises(ValueError, match="max_degree must be >= 1"):
        ControllabilityAnalyzer(load_vehicle("3dof"), max_degree=0)
    ts = ThrusterSet.from_vehicle(load_vehicle("3dof"))
    with pytest.raises(ValueError, match="max_degree must be >= 1"):
        stlc_test(pair_model(ts), rest_point(ts), max_degree=0)
