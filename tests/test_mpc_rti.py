"""The MPC's iteration cap (``--mpc-max-iter``; 1 = real-time iteration, thesis 7.3 future work):
every solve of the run stops within the cap, no restart runs, the summary names the cap; the
default run is the uncapped solver; a bad cap exits 2 with one line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from testbed.sim import SimOptions, run_sim

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("cap", [1, 2])
def test_capped_solves_stop_within_the_cap(cap):
    r = run_sim(SimOptions(controller="mpc", failed=(9,), duration_s=40.0, extra={"mpc_max_iter": cap}))
    recs = r.controller.records
    assert recs and all(rec.result.iterations <= cap for rec in recs)  # restarts would add iterations
    assert r.summary["mpc_max_iter"] == cap
    assert r.controller.problem.restarts == 0


def test_default_is_uncapped():
    r = run_sim(SimOptions(controller="mpc", failed=(9,), duration_s=8.0))
    assert "mpc_max_iter" not in r.summary
    assert r.controller.problem.sqp.max_iter == 100 and r.controller.problem.restarts > 0
    assert max(rec.result.iterations for rec in r.controller.records) > 1  # the cold start iterates


@pytest.mark.parametrize("value", ["0", "-1"])
def test_bad_cap_exits_2_with_one_line(value):
    p = subprocess.run([sys.executable, "-m", "testbed.cli", "sim", "--controller", "mpc", "--duration", "1",
                        "--mpc-max-iter", value], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.strip().splitlines() == [f"tfr-hil: error: mpc max iterations must be an integer >= 1, "
                                             f"got {value}"]
