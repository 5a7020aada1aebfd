"""On-board FDI (satellite_fw.gnc.fdi) in the offline loop, failures not announced (SPEC 6b).

Bounds from issue 15's acceptance: thruster 9 stuck-off at 10 s isolated as stuck-off within 5 s
of its first commanded firing after 10 s and the MPC run completes; no false alarm in nominal
flight. Every run flies with sensor noise on; the MPC run sees the satellite's Kalman filter
(estimator "kf"), the information the HIL loop's controller has.
"""

from __future__ import annotations

import pytest

from testbed.cli import main
from testbed.sim import SimOptions, run_sim


def _fdi(**kw):
    return run_sim(SimOptions(noise=True, announce=False, **kw)).summary


def test_stuck_off_9_isolated_and_mpc_completes():
    s = _fdi(controller="mpc", failed=(9,), failure_time_s=10.0, estimator="kf")  # the satellite's filter
    (ev,) = s["fdi"]["events"]
    assert ev["isolated_as"] == "stuck-off"
    assert ev["first_commanded_s"] is not None and ev["first_commanded_s"] >= 10.0
    assert ev["isolated_s"] - ev["first_commanded_s"] <= 5.0
    assert s["fdi"]["false_alarms"] == 0 and s["fdi"]["missed"] == 0
    assert s["completed"]


def test_stuck_on_9_isolated_as_stuck_on():
    s = _fdi(controller="mpc", failed=(9,), failure_time_s=10.0, failure_mode="stuck-on", duration_s=20.0)
    (ev,) = s["fdi"]["events"]
    assert ev["isolated_as"] == "stuck-on"
    assert s["fdi"]["isolations"][0]["thruster"] == 9  # the first thing the FDI declares
    assert s["fdi"]["false_alarms"] == 0


def test_nominal_noisy_300_s_no_false_alarm():
    s = _fdi(controller="pd-mix", duration_s=300.0)
    assert s["fdi"]["events"] == []
    assert s["fdi"]["false_alarms"] == 0 and s["fdi"]["isolations"] == []


@pytest.mark.parametrize("argv, what", [
    (["--failed", "9", "--failure-mode", "exploded"], "failure mode"),
    (["--failed", "9", "--failure-time", "-1"], "failure time"),
])
def test_bad_fdi_inputs_exit_2_one_line(argv, what, capsys):
    assert main(["sim", "--duration", "5", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and what in err and "Traceback" not in err


@pytest.mark.parametrize("dof", [1, 2, 3, 9, 15])
@pytest.mark.parametrize("p", [0.05, 1e-6, 1e-9])
def test_detection_threshold_is_the_chi_square_quantile(dof, p):
    from scipy.stats import chi2

    from satellite_fw.gnc.fdi import _chi2_isf

    assert _chi2_isf(p, dof) == pytest.approx(chi2.isf(p, dof), rel=1e-9)  # reference: scipy.stats
