"""Every baseline technique runs from `tfr-hil sim` and writes its plots (issue 4, SPEC 6a)."""

import json

import pytest

from testbed.cli import main

CONTROLLERS = ["pd-mix", "pd-pinv", "pd-active-set", "pd-active-set-weighted", "piecewise"]


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_sim_runs_and_plots(controller, tmp_path, capsys):
    rc = main(["sim", "--controller", controller, "--failed", "9", "--duration", "40", "--json",
               "--plot", str(tmp_path)])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["controller"] == controller and s["failed"] == [9] and len(s["thruster_on_time_s"]) == 12
    assert s["thruster_on_time_s"][8] == 0.0
    assert s["safety_mask_acted"] == 0  # the controller itself never commanded thruster 9 (issue 11 item 7)
    for name in ("states.png", "thrusters.png"):
        p = tmp_path / name
        assert p.stat().st_size > 10_000 and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_piecewise_refusal_is_a_clean_cli_error(capsys):
    assert main(["sim", "--controller", "piecewise", "--failed", "1,9", "--duration", "5", "--json",
                 "--announce-failures"]) == 2
    assert "needs two body torques and one body force" in capsys.readouterr().err
