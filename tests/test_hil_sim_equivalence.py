"""`tfr-hil run` with an on-board controller and `tfr-hil sim` fly the same trajectory (issue 14).

With the same seed, vehicle, noise, truth errors, estimator (the satellite's Kalman filter) and
FDI, the HIL loop differs from the offline one only by what is physically between the processes:
the ground's commands reach the satellite over the link at period 2 (the relay forwards phase 0's
frames at phase 1), and the plant and the satellite talk in CAN frames (tfr.dbc resolution). The
offline loop models both with ``engage_period`` and ``can_frames`` (testbed.sim_wire); the plant's
noise stream is consumed in the same order in both (N gyro samples per period, then the fix). The
expected value is therefore the offline truth itself, to the bit, in lockstep (deterministic).
Without the two options the trajectories part from the first period on (the check that this test
can fail). tests/conftest.py checks no child survives.
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest

from testbed.hil import scenario as scn
from testbed.hil.orchestrator import FIRMWARE_BIN, run_hil
from testbed.sim import SimOptions, run_sim

DURATION_S = 30.0


FIRMWARE = pytest.mark.skipif(not os.access(FIRMWARE_BIN, os.X_OK), reason="C firmware not built: make -C satellite_fw")


@pytest.mark.parametrize("controller,seed,satellite,announce", [
    ("piecewise", 1, "emulated", False), ("pd-mix", 2, "emulated", False),
    pytest.param("piecewise", 1, "firmware", False, marks=FIRMWARE)])
def test_onboard_run_flies_the_offline_truth_to_the_bit(tmp_path, controller, seed, satellite, announce):
    """The C firmware too: its arithmetic is the twin's to the bit here (seeds 0..4 over 300 s as well,
    README), so the offline truth is its expected value as well. Not announced (the default of `run`):
    with --announce-failures the satellite's FDI still runs with its test pulses and its isolations join
    the known mask, while `sim --announce-failures` replaces the FDI by the oracle (no pulses)."""
    sc = scn.with_overrides(scn.load(None), controller=controller, failed=(9,), duration_s=DURATION_S, seed=seed,
                            announce_failures=announce or None)
    assert sc.noise and sc.truth_errors and sc.announce_failures == announce and sc.clock.mode == "lockstep"
    sc = replace(sc, satellite=replace(sc.satellite, kind=satellite))
    s = run_hil(sc, tmp_path / "hil")
    X = np.load(tmp_path / "hil" / "truth.npz")["X"]
    assert s["engage_period"] == 2
    opts = SimOptions(controller=controller, failed=(9,), duration_s=DURATION_S, seed=seed, noise=True,
                      truth_errors=True, estimator="kf", delay_periods=4, announce=announce,
                      engage_period=s["engage_period"], can_frames=True)
    off = run_sim(opts)
    assert np.array_equal(X, off.X)
    assert s["fdi"]["events"] == off.summary["fdi"]["events"]
    iso = s["fdi"]["events"][0]["isolated_s"]
    if controller == "piecewise" and iso is not None:
        # once the FDI's mask is known the failed thruster is never asked for: the allocator's raw
        # output (counted on board before any masking) and the on-times on the CAN wire
        assert s["failed_thruster_commands"]["controller_raw_periods"] == 0
        assert not np.any(np.load(tmp_path / "hil" / "truth.npz")["on_times"][int(round(iso)):, 8])
    plain = run_sim(replace(opts, engage_period=0, can_frames=False))
    assert not np.array_equal(X[:3], plain.X[:3])  # the offline default engages at 0 on exact samples
