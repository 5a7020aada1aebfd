"""Vehicle data, masks and bounds; the `tfr-hil sim` JSON contract; README <-> CI (issue 2)."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim_plant.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parents[1]
V6 = load_vehicle("6dof")


def test_effective_pair_force_matches_thesis():
    """Digest sect. 1: 200 ms of 0.1 N per 1 s -> 0.02 N (6DOF); 400 ms -> 0.04 N (3DOF)."""
    assert V6.u_pair_max == pytest.approx(0.02)
    assert load_vehicle("3dof").u_pair_max == pytest.approx(0.04)


def test_failure_turns_pair_bound_one_sided():
    """Thesis 4.4: failed thruster 9 (pair 3's negative side) -> u_3 in [0, a]."""
    lo, hi = V6.pair_bounds(V6.mask([9]))
    assert lo[2] == 0.0 and hi[2] == pytest.approx(0.02)
    assert np.all(lo[[0, 1, 3, 4, 5]] == pytest.approx(-0.02))
    lo, hi = V6.pair_bounds(V6.mask([3]))
    assert hi[2] == 0.0 and lo[2] == pytest.approx(-0.02)


@pytest.mark.parametrize("bad", [[0], [13], ["x"]], ids=["zero", "thirteen", "string"])
def test_mask_rejects_bad_ids(bad):
    with pytest.raises(ValueError, match="out of range 1..12"):
        V6.mask(bad)


def test_vehicle_without_opposite_thruster_is_rejected(tmp_path):
    text = (ROOT / "sim_plant/vehicles/sphere_3dof.toml").read_text()
    bad = text.replace("direction = [-1, 0]", "direction = [-1, 1]", 1)
    p = tmp_path / "bad.toml"
    p.write_text(bad)
    with pytest.raises(ValueError, match="has no exact opposite"):
        load_vehicle(p)
    with pytest.raises(ValueError, match="unknown vehicle"):
        load_vehicle("7dof")


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "testbed.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def test_sim_json_contract():
    r = _cli("sim", "--vehicle", "6dof", "--failed", "9", "--duration", "60", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)  # exactly one JSON object on stdout
    for key in ("completed", "completion_time_s", "fuel_pct", "final_position_error_m",
                "final_attitude_error_deg", "max_rate_deg_s", "thruster_on_time_s", "controller", "failed"):
        assert key in s
    assert len(s["thruster_on_time_s"]) == 12 and s["failed"] == [9]
    assert s["thruster_on_time_s"][8] == 0.0  # a failed-off thruster never opens
    assert s["safety_mask_acted"] == 0  # ... because the controller never commanded it, not the mask


def test_safety_mask_is_the_one_place_and_counts_when_it_acts(monkeypatch):
    """Issue 11 item 7: a controller that commands the failed thruster at full force. The loop's one
    safety mask keeps the valve shut and counts every period it had to act; SimResult.U keeps the
    controller's raw command."""
    from testbed import sim

    class Reckless:
        def step(self, k, t, x):
            return np.full(12, 0.1)

    monkeypatch.setitem(sim.CONTROLLERS, "pd-mix", lambda v, mask, x_ref, opts: Reckless())
    r = sim.run_sim(sim.SimOptions(controller="pd-mix", failed=(9,), duration_s=10.0))
    assert r.summary["safety_mask_acted"] == 10
    assert np.all(r.U[:, 8] == 0.1) and r.summary["thruster_on_time_s"][8] == 0.0
    assert r.summary["thruster_on_time_s"][0] == pytest.approx(10 * V6.window)


def test_sim_bad_input_is_a_clear_error():
    r = _cli("sim", "--failed", "13", "--json")
    assert r.returncode == 2 and "out of range 1..12" in r.stderr and r.stdout == ""
    r = _cli("sim", "--failed", "a,b")
    assert r.returncode == 2 and "comma-separated thruster ids" in r.stderr


def test_readme_commands_are_what_ci_runs():
    """The README opens with the two commands; .ci/run runs the test one exactly."""
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```(?:sh|bash)?\n(.*?)```", readme, re.S)
    cmds = [ln.strip() for ln in blocks[0].splitlines() if ln.strip() and not ln.strip().startswith("#")]
    assert len(cmds) == 2, cmds
    ci = [ln.strip() for ln in (ROOT / ".ci/run").read_text().splitlines()
          if ln.strip() and not ln.startswith("#") and not ln.startswith(("set ", "cd "))]
    assert ci == [cmds[1]]
    assert "main" in cmds[0]
