"""`tfr-hil run` flags through the scenario override path (issue 11 item 1, SPEC 6a / 6b).

SPEC 6a: `run` takes every `sim` flag. Each flag of `tfr-hil run --help` is applied alone to the
embedded default; it must either change the scenario that would fly or be refused with a
ValueError (exit 2, one line), never another exception. A flag added to the parser later is
covered automatically.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from testbed.hil import scenario as scn
from testbed.hil.cli import add_run_flags, scenario_from_args

ROOT = Path(__file__).resolve().parents[1]
NOT_SCENARIO = {"json", "out", "help", "console"}
"""Flags that choose the output (or what watches the run), not the scenario."""
LANDS_IN = {
    "scenario": lambda s: s.source,
    "satellite": lambda s: s.satellite.kind,
    "clock": lambda s: s.clock.mode,
    "factor": lambda s: s.clock.factor,
    "vehicle": lambda s: s.vehicle,
    "controller": lambda s: s.controller.name,
    "failed": lambda s: tuple(s.failed),
    "maneuver": lambda s: s.maneuver,
    "duration": lambda s: s.duration_s,
    "seed": lambda s: s.seed,
    "noise": lambda s: s.noise,
    "truth_errors": lambda s: s.truth_errors,
    "ideal": lambda s: not s.noise and not s.truth_errors,  # issue 13: both off
    "attitude_error": lambda s: s.controller.attitude_error,
    "mpc_variant": lambda s: s.controller.mpc_variant,
    "no_prediction": lambda s: not s.controller.prediction,
    "delay_periods": lambda s: 4 if s.vehicle == "6dof" else 2,  # accepted only when it is the real c
    "can_interface": lambda s: s.can.interface,
    "can_bitrate": lambda s: s.can.bitrate,
    "radio": lambda s: s.radio.transport,
    "baud": lambda s: s.radio.baud,
    "observer": lambda s: s.radio.observer,
    "passphrase_file": lambda s: s.radio.passphrase_file,
    "failure_time": lambda s: s.failures[0].start_time_s,  # every failure of the run (the default's 9)
    "failure_mode": lambda s: s.failures[0].mode,
    "announce_failures": lambda s: s.announce_failures,
}
"""Where each flag's value must land in the scenario (a new flag needs its line here)."""
SAMPLES = {"observer": ["udpout:127.0.0.1:14550", "udpin:127.0.0.1:0", "14550"]}
"""Values of a string flag with a grammar of its own (the generic samples are not in it)."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tfr-hil run", exit_on_error=False)
    add_run_flags(p)
    return p


def _values(act: argparse.Action) -> list[list[str]]:
    """Argument lists that exercise one flag: every choice, the flag alone, or typed samples."""
    flag = act.option_strings[-1]
    if act.dest in SAMPLES:
        return [[flag, x] for x in SAMPLES[act.dest]]
    if act.nargs == 0:
        return [[flag]]
    if act.choices:
        return [[flag, str(c)] for c in act.choices]
    samples = {"can_bitrate": ["250000", "1000000"], "baud": ["115200", "57600"],
               "observer": ["udpout:127.0.0.1:14550"], "passphrase_file": ["/nonexistent/passphrase"]}.get(act.dest)
    if samples is None:
        samples = {float: ["7.5", "250"], int: ["3", "4", "2"]}.get(act.type, ["5", "none", "1,7"])
    return [[flag, x] for x in samples]


def _flags():
    return [a for a in _parser()._actions if a.option_strings and a.dest not in NOT_SCENARIO]


def test_scenario_positional_loads_the_file():
    f = scn.SCENARIO_DIR / "link_outage.toml"
    assert LANDS_IN["scenario"](scenario_from_args(_parser().parse_args([str(f)]))) == str(f)


@pytest.mark.parametrize("act", _flags(), ids=lambda a: a.option_strings[-1])
def test_every_run_flag_goes_through_the_override_path(act):
    assert act.dest in LANDS_IN, f"{act.option_strings[-1]}: say in LANDS_IN where its value goes"
    landed = 0
    for argv in _values(act):
        a = _parser().parse_args(argv)
        try:
            sc = scenario_from_args(a)
        except ValueError as e:  # a refusal: exit 2 with one line
            assert "\n" not in str(e) and str(e)
            continue
        want = getattr(a, act.dest)
        assert LANDS_IN[act.dest](sc) == (tuple(want) if isinstance(want, tuple) else want), argv
        landed += 1
    assert landed, f"{act.option_strings[-1]}: every value was refused"


def test_failed_none_clears_the_default_failure():
    """SPEC 6b: `--failed none` clears the failure list (the embedded default has thruster 9)."""
    assert scn.load(None).failed == [9]
    assert scenario_from_args(_parser().parse_args(["--failed", "none"])).failures == ()
    assert scenario_from_args(_parser().parse_args(["--failed", "3,9"])).failed == [3, 9]


def test_vehicle_override_carries_the_failure_to_the_same_physical_thruster():
    """Digest sect. 2: 6DOF thruster 9 (-y force, -z torque) is 3DOF thruster 5, and back."""
    sc = scenario_from_args(_parser().parse_args(["--vehicle", "3dof"]))
    assert (sc.vehicle, sc.failed) == ("3dof", [5])
    three = scn.SCENARIO_DIR / "3dof_thr5.toml"
    assert scenario_from_args(_parser().parse_args([str(three), "--vehicle", "6dof"])).failed == [9]
    # 6DOF thruster 1 (+x force, +y torque) acts out of the plane: no 3DOF counterpart
    thr1 = replace(scn.load(None), failures=(scn.FailureSpec(1),))
    with pytest.raises(ValueError, match="no single 3dof counterpart.*--failed"):
        scn.with_overrides(thr1, vehicle="3dof")
    assert scn.with_overrides(thr1, vehicle="3dof", failed=(2,)).failed == [2]


def _cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "testbed.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


def test_sim_failed_none_means_no_failure():
    r = _cli("sim", "--failed", "none", "--duration", "5", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["failed"] == []


def test_run_controller_mpc_prints_one_json_object(tmp_path):
    """The issue's reproduction: `tfr-hil run --controller mpc --duration 30 --json` crashed in
    with_overrides; now it flies and prints exactly one JSON object."""
    r = _cli("run", "--controller", "mpc", "--duration", "30", "--json", "--out", str(tmp_path / "run"))
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout)
    assert s["controller"] == "mpc" and s["failed"] == [9] and s["duration_s"] == 30.0
    # issue 13: the default is realistic, and the summary says so with the estimate's accuracy
    assert s["noise"] is True and s["truth_errors"] is True and s["seed"] == 0
    assert set(s["estimate_rms"]) >= {"position_m", "attitude_deg", "rate_deg_s"}
    assert 0 < s["estimate_rms"]["attitude_deg"] < 5.0
