"""bench mpc: solvers of one instance are timed in interleaved rounds."""

import pytest

from testbed.bench import _interleaved


def test_interleaved_rounds_alternate_solvers_and_count_repeats():
    calls = []

    def make(name):
        def fn():
            calls.append(name)
            return {"cost": float(len(calls))}
        return fn
    rows = _interleaved({"a": make("a"), "b": make("b"), "c": make("c")}, {"a": 3, "b": 1, "c": 2})
    # round k runs every solver with repetitions left, in the given order
    assert calls == ["a", "b", "c", "a", "c", "a"]
    assert {s: r["repeats"] for s, r in rows.items()} == {"a": 3, "b": 1, "c": 2}
    assert rows["a"]["cost"] == 6.0 and rows["b"]["cost"] == 2.0   # the last call's result
    assert all(0.0 <= r["median_ms"] <= r["p95_ms"] for r in rows.values())


def test_b_ii_controls_with_cost_407_are_a_feasible_kkt_point_below_the_listed_optimum():
    """An earlier note reported a B_ii optimum of 407.504 below the benchmark's 411.452.
    The controls (tests/data/b_ii_cost_407.json, reproduced with the BFGS SQP from U = 0)
    evaluated on the benchmark's model: J and the terminal residual as CasADi's graph of
    the same NLP gives them, inside the failure box, and a KKT point (the exact-Hessian
    SQP started there confirms optimality in one iteration, IPOPT converged from there)."""
    import json
    from pathlib import Path

    import numpy as np

    from testbed.bench import BEST, instances

    data = json.loads((Path(__file__).parent / "data" / "b_ii_cost_407.json").read_text())
    inst = next(i for i in instances() if i.name == "B_ii")
    pr = inst.problem
    U = np.array(data["U_N"])
    assert np.all(U >= pr.lo) and np.all(U <= pr.hi) and np.all(U[:, 1] >= 0.0)
    r, _, c, _, _ = pr.model(inst.x0, inst.x_ref).evaluate(U.ravel() / pr.umax, False)
    ref = data["casadi_evaluation"]
    assert float(r @ r) == pytest.approx(ref["J"], rel=1e-10)
    assert np.max(np.abs(c)) <= 1e-9 and np.max(np.abs(c)) == pytest.approx(ref["max_abs_e_p"], rel=1e-2)
    assert float(r @ r) < BEST["B_ii"] - 3.9                   # 407.504 vs the listed 411.452
    res = pr.solve(inst.x0, inst.x_ref, warm_start=U)
    assert res.status.value == "converged" and res.iterations <= 1
    assert res.cost == pytest.approx(data["ipopt_from_here"]["J"], rel=1e-8)


def test_comparison_picks_the_fastest_converging_reference():
    from testbed.bench import compare, converged

    def row(ms, viol=1e-12, rel=1e-8):
        r = {"median_ms": ms, "max_violation": viol, "rel_error_vs_best": rel}
        r["converged"] = converged(r)
        return r
    rows = {"sqp": row(2.0), "a": row(1.0, viol=1e-3), "b": row(3.0), "c": row(0.5, rel=0.2), "d": row(4.0)}
    c = compare(rows)
    # a is infeasible, c at another local optimum: b is the fastest reference that converged
    assert (c["fastest_reference"], c["reference_ms"], c["ratio"], c["sqp_converged"]) == ("b", 3.0, 1.5, True)
    assert compare({"sqp": row(2.0), "a": row(1.0, viol=1.0)})["fastest_reference"] is None


def test_zero_repeats_is_refused_with_one_line():
    """Issue 11 item 6: `bench mpc --repeats 0` raised KeyError; now exit 2, one line naming the flag."""
    import subprocess
    import sys
    from pathlib import Path

    for flag in ("--repeats", "--slow-repeats", "--ipopt-repeats"):
        r = subprocess.run([sys.executable, "-m", "testbed.cli", "bench", "mpc", flag, "0"], capture_output=True,
                           text=True, cwd=Path(__file__).resolve().parents[1], timeout=120)
        assert r.returncode == 2 and r.stdout == ""
        assert r.stderr.strip().splitlines() == [f"tfr-hil: error: bench mpc {flag} 0: must be an integer >= 1 "
                                                 "(solves per instance)"]


@pytest.mark.parametrize("argv, msg", [
    (["--cycles", "0"], "bench console --cycles 0: must be an integer >= 1 (action cycles)"),
    (["--factor", "nan"], "bench console --factor nan: must be in (0, 20] (sim s per wall s)"),
    (["--factor", "0"], "bench console --factor 0: must be in (0, 20] (sim s per wall s)"),
])
def test_bench_console_bad_input_exits_2_with_one_line(argv, msg):
    import subprocess
    import sys
    from pathlib import Path

    r = subprocess.run([sys.executable, "-m", "testbed.cli", "bench", "console", *argv], capture_output=True,
                       text=True, cwd=Path(__file__).resolve().parents[1], timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == [f"tfr-hil: error: {msg}"]


def test_bench_console_confirms_every_action_on_a_paced_run(tmp_path):
    """`tfr-hil bench console` end to end: a real paced run with its console, one cycle of operator
    actions through the HTTP API with the run's token; each is confirmed by the process that
    applies it (the satellite's ack for safe / mpc / controller). Latencies are printed, not bounded."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    r = subprocess.run([sys.executable, "-m", "testbed.cli", "bench", "console", "--cycles", "1", "--factor", "4",
                        "--out", str(tmp_path / "run"), "--json"], capture_output=True, text=True,
                       cwd=Path(__file__).resolve().parents[1], timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout)
    assert res["not_confirmed"] == []
    assert {k: v["n"] for k, v in res["actions"].items()} == {"safe": 1, "mpc": 2, "controller": 1, "pause": 1,
                                                             "resume": 1}
    acts = [json.loads(x) for x in (tmp_path / "run" / "timeline.jsonl").read_text().splitlines()
            if '"tfr/console/action"' in x]
    assert [a["action"] for a in acts] == ["safe", "mpc", "controller", "mpc", "pause", "resume"]
    assert "satellite: ACCEPTED controller PIECEWISE" in acts[2]["result"]
