"""bench mpc: solvers of one instance are timed in interleaved rounds."""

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
