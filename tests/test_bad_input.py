"""Bad scenario and vehicle TOML (issue 11 items 4-5, SPEC 6b): exit 2, one line naming the file, the
key and what is allowed; never a traceback, nothing started."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sim_plant.vehicle import VEHICLE_DIR, load_vehicle
from testbed.hil import scenario as scn

ROOT = Path(__file__).resolve().parents[1]

SCENARIO_CASES = [
    # (TOML text, key named in the message, what is allowed) -- the list first
    ('duration_s = "100"', "duration_s = '100'", "finite number > 0 s (got a string)"),
    ('[[failures]]\nthruster = "9"', "[[failures]] #1 thruster = '9'", "integer >= 1 (got a string)"),
    ('[[failures]]\nthruster = 9\nmode = "exploded"', "[[failures]] #1 mode = 'exploded'",
     "one of stuck-off, stuck-on, degraded, misaligned"),
    ('[satellite]\nsafe_mode = "panic"', "[satellite] safe_mode = 'panic'", "one of fallback, null"),
    ('[controller]\nattitude_error = "cos"', "[controller] attitude_error = 'cos'", "one of half-angle, sin"),
    ('maneuver = "sideways"', "maneuver = 'sideways'", "one of representative, reverse"),
    ("duration_s = inf", "duration_s = inf", "finite number > 0 s"),
    ('[[events]]\ntype = "inject"\nat_s = -5\nthruster = 9', "[[events]] #1 at_s = -5", "finite number >= 0 s"),
    ("[satellite]\nhold_periods = -3", "[satellite] hold_periods = -3", "integer >= 1"),
    ("[satellite]\nlink_timeout_s = nan", "[satellite] link_timeout_s = nan", "finite number > 0 s"),
    ("[link]\nloss = 1.5", "[link] loss = 1.5", ">= 0 and <= 1"),
    ("[link.up]\noutages = [[30.0, 20.0]]", "[link] up.outages", "0 <= start < end"),
    ("[[failures]]\nthruster = 13", "[[failures]] #1 thruster = 13", "1..12 for 6dof"),
    ('seed = "x"', "seed = 'x'", "integer >= 0"),
    ("noise = 1", "noise = 1", "true or false"),
    ("[clock]\nfactor = -2", "[clock] factor = -2", "> 0"),
    ('[[events]]\ntype = "explode"\nat_s = 1', "[[events]] #1 type = 'explode'", "kill-ground, inject"),
]


@pytest.mark.parametrize("text,key,allowed", SCENARIO_CASES, ids=[c[1] for c in SCENARIO_CASES])
def test_bad_scenario_names_file_key_and_what_is_allowed(tmp_path, text, key, allowed):
    p = tmp_path / "bad.toml"
    p.write_text(text + "\n")
    with pytest.raises(ValueError) as e:
        scn.load(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{p}: ") and key in msg and allowed in msg, msg


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "testbed.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def test_run_with_a_malformed_scenario_exits_2_with_one_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('duration_s = "100"\n')
    r = _cli("run", str(p), "--json", "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == [
        f"tfr-hil: error: {p}: duration_s = '100': must be a finite number > 0 s (got a string)"]
    assert not (tmp_path / "out").exists()  # nothing started


VEHICLE_CASES = [
    ("mass_kg = 4.3", "mass_kg = -4.3", "mass_kg = -4.3: must be a finite number > 0"),
    ("mass_kg = 4.3", "", "mass_kg is missing: must be a finite number > 0"),
    ("isp_s = 40.0", 'isp_s = "40"', "isp_s = '40': must be a finite number > 0"),
    ("inertia_kg_m2 = [0.023, 0.024, 0.021]", "inertia_kg_m2 = [0.023, 0.0, 0.021]",
     "must be a list of 3 finite numbers > 0"),
    ("position_m = 0.002", "position_m = -0.002", "[sensors] position_m = -0.002: must be a finite number >= 0"),
    ("dof = 6", "dof = 4", "dof = 4: must be 6 or 3"),
    ("mpc_update_factor = 4", "mpc_update_factor = 0", "mpc_update_factor = 0: must be an integer >= 1"),
    ("thrust_window_s = 0.2", "thrust_window_s = 1.5", "thrust_window_s = 1.5: must be in (0, control_period_s]"),
]


@pytest.mark.parametrize("old,new,expect", VEHICLE_CASES, ids=[c[2].split(":")[0] for c in VEHICLE_CASES])
def test_bad_vehicle_names_file_key_and_what_is_allowed(tmp_path, old, new, expect):
    text = (VEHICLE_DIR / "sphere_6dof.toml").read_text()
    assert old in text
    p = tmp_path / "v.toml"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(ValueError) as e:
        load_vehicle(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{p}: ") and expect in msg, msg


def test_plant_with_a_bad_vehicle_file_exits_2_with_one_line(tmp_path):
    p = tmp_path / "v.toml"
    p.write_text((VEHICLE_DIR / "sphere_6dof.toml").read_text().replace("mass_kg = 4.3", "", 1))
    r = _cli("plant", "--vehicle", str(p), "--duration", "1")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"tfr-hil plant: error: {p}: mass_kg is missing: must be a finite "
                                             "number > 0"]
