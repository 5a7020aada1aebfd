"""`tfr-hil realism` flies the issue-13 acceptance commands as the `tfr-hil sim` CLI does.

The issue's commands (README, realism section) carry no --announce-failures, so the
CLI finds the failure with the on-board FDI; SimOptions alone defaults to the oracle. A realism row
built from SimOptions' defaults measured the oracle arm instead (seed 0, thr 9: 65 s announced
against 44 s through the FDI), so each row is checked against the parsed command line here.
"""

from __future__ import annotations

import pytest

from testbed.cli import build_parser, sim_options
from testbed.realism import ROWS
from testbed.sim import SimOptions

REAL = "--noise --truth-errors --estimator kf --duration 300"
COMMANDS = {
    "mpc6": f"--vehicle 6dof --controller mpc --failed 9 {REAL} --delay-periods 4",
    "mpc6-announced": f"--vehicle 6dof --controller mpc --failed 9 {REAL} --delay-periods 4 --announce-failures",
    "mpc6-ideal-d4": "--vehicle 6dof --controller mpc --failed 9 --delay-periods 4 --duration 300",
    "mpc6-ideal-d0-announced": "--vehicle 6dof --controller mpc --failed 9 --duration 300 --announce-failures",
    "piecewise": f"--vehicle 6dof --controller piecewise --failed 9 {REAL}",
    "pd": f"--vehicle 6dof --controller pd-mix {REAL}",
    "mpc3": f"--vehicle 3dof --controller mpc --failed 5 {REAL} --delay-periods 2",
    "mpc3-nopred": f"--vehicle 3dof --controller mpc --failed 5 {REAL} --delay-periods 2 --no-prediction",
}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_each_realism_row_is_the_sim_command_line(name):
    a = build_parser().parse_args(["sim", *COMMANDS[name].split(), "--seed", "3"])
    row = {r.name: r for r in ROWS}[name]
    assert SimOptions(**row.opts, seed=3) == sim_options(a)


def test_the_failure_rows_are_found_on_board_unless_named_announced():
    for r in ROWS:
        assert r.opts["announce"] == r.name.endswith("-announced"), r.name


def test_the_table_gives_median_and_max_of_the_estimate_rms_over_the_seeds():
    from testbed.realism import table

    row = {r.name: r for r in ROWS}["pd"]
    runs = [{"row": "pd", "seed": s, "completed": s != 2, "completion_time_s": 20.0 + s, "fuel_pct": 2.0,
             "estimate_rms": {"position_m": 1e-3 * (s + 1), "attitude_deg": 0.1 * (s + 1), "rate_deg_s": 0.01}}
            for s in range(3)]
    (t,) = table(runs, [row])
    assert (t["completed"], t["runs"], t["failed_seeds"]) == (2, 3, [2])
    assert t["median_completion_s"] == 20.5  # over the completed runs only: (20 + 21) / 2
    assert t["median_est_position_mm"] == 2.0 and t["max_est_position_mm"] == 3.0
    assert t["max_est_attitude_deg"] == pytest.approx(0.3) and t["max_est_rate_deg_s"] == 0.01
