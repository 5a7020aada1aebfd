"""The FDI's test pulse (satellite_fw.gnc.fdi: translation channel and excitation), on a synthetic
rate channel whose statistics are the FDI's own model (gyro white noise sigma_g per sample, n samples
per coast: the coast mean has variance sigma_g^2 / n), so the expected values are analytic:

- a healthy pulse pair adds no force and no torque (the partner has the opposite direction and
  torque in the vehicle TOML);
- a thruster commanded 1 ms a period has a per-period stuck-off signature energy
  (a tau)^2 / (2 sigma_g^2 / n) well below one nat (SPHERES: 0.5), so without a pulse it stays
  hidden; with the pulse (energy pulse_d2 = 144 by design) it is isolated in the period after;
- a healthy vehicle fired the same way is never declared failed, and pulses come at most once per
  judge_periods per pair.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from satellite_fw.gnc.fdi import FDI
from sim_plant.vehicle import load_vehicle


@pytest.mark.parametrize("name", ["6dof", "3dof"])
def test_every_thruster_has_a_balanced_partner_and_a_bounded_pulse(name):
    v = load_vehicle(name)
    f = FDI(v)
    for i, p in enumerate(f.partner):
        assert p >= 0 and p != i
        np.testing.assert_allclose(v.directions[i] + v.directions[p], 0.0, atol=1e-12)  # no net force
        np.testing.assert_allclose(v.torques[i] + v.torques[p], 0.0, atol=1e-12)  # no net torque
    assert np.all(f.pulse_s > 0) and np.all(f.pulse_s <= f.cfg.pulse_max_s)
    assert np.allclose(np.round(f.pulse_s / v.on_time_quantum) * v.on_time_quantum, f.pulse_s)


def _fly(failed: int | None, excite: bool, periods: int, seed: int = 0, tid: int = 1):
    """Thruster ``tid`` commanded 1 ms every period from t = 0; the true rate changes by the
    impulses of the working valves; the estimator's rate is the coast mean (noise sigma_g / sqrt n)."""
    v = load_vehicle("6dof")
    f = FDI(v)
    rng = np.random.default_rng(seed)
    s = f.cfg.sigma_gyro / math.sqrt(f.cfg.n_gyro)
    w = np.zeros(3)
    mask = np.zeros(v.n_thrusters, bool)
    f.update(0.0, None, mask, w + rng.normal(0, s, 3))
    for k in range(periods):
        on = np.zeros(v.n_thrusters)
        on[tid - 1] = 0.001
        if excite:
            on = f.excite(float(k), on, mask)
        works = np.ones(v.n_thrusters, bool)
        if failed is not None:
            works[failed - 1] = False
        w = w + (f.a * (on * works)[:, None]).sum(axis=0)
        f.update(float(k + 1), on, mask, w + rng.normal(0, s, 3))
    return f


def test_one_ms_firings_alone_hide_a_stuck_off_valve():
    v = load_vehicle("6dof")
    f = FDI(v)
    a = np.linalg.norm(f.a[0])
    energy = (a * 0.001) ** 2 / (2 * f.cfg.sigma_gyro ** 2 / f.cfg.n_gyro)
    assert energy < 1.0  # below the noise
    assert _fly(1, excite=False, periods=30).isolations == []


@pytest.mark.parametrize("seed", range(5))
def test_the_test_pulse_isolates_the_stuck_off_valve(seed):
    f = _fly(1, excite=True, periods=6, seed=seed)
    assert [(i.thruster, i.mode) for i in f.isolations] == [(1, "stuck-off")]
    (t_pulse, tid, partner) = f.pulses[0]
    assert (t_pulse, tid, partner) == (1.0, 1, 7)  # the period after its first (brief) firing
    assert f.isolations[0].t <= t_pulse + 2.0  # the pulse period's end, or one later


def test_healthy_pulses_no_false_isolation_and_bounded_rate():
    f = _fly(None, excite=True, periods=300, seed=7)
    assert f.isolations == []
    assert 1 <= len(f.pulses) <= 300 // f.cfg.judge_periods + 1
