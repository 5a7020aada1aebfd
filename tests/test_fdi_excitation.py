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


def test_no_pulse_while_quiet_the_band_speed_and_rate():
    """A vehicle at rest or holding (estimated speed and rate inside the SPEC 5 band's, sim_plant.goal)
    is not pulsed; the same firings with a speed above the band's are (the rule, not a tuning)."""
    from sim_plant.goal import Tolerances

    band = Tolerances()
    v = load_vehicle("6dof")
    f = FDI(v)
    assert f.cfg.quiet_speed == band.speed_m_s and f.cfg.quiet_rate == pytest.approx(math.radians(band.rate_deg_s))
    for vel, pulsed in ((np.zeros(3), False), (np.array([0.0, 0.0, 0.9 * band.speed_m_s]), False),
                        (np.array([0.0, 0.0, 1.1 * band.speed_m_s]), True), (None, True)):
        f = FDI(v)
        mask = np.zeros(v.n_thrusters, bool)
        f.update(0.0, None, mask, np.zeros(3))
        on = np.zeros(v.n_thrusters)
        on[0] = 0.001
        f.update(1.0, on, mask, np.zeros(3))
        assert f.want == 0  # briefly fired, never judged: a pulse is pending
        out = f.excite(1.0, on, mask, vel)
        assert (len(f.pulses) == 1) == pulsed and (out[0] > on[0]) == pulsed and (out[6] > 0) == pulsed
    # and the rate: above the band's rate a still vehicle is not quiet
    f = FDI(v)
    w = np.array([0.0, 0.0, 1.5 * f.cfg.quiet_rate])
    f.update(0.0, None, mask, w)
    f.update(1.0, on, mask, w + f.a[0] * 0.001)
    assert f.want == 0
    f.excite(1.0, on, mask, np.zeros(3))
    assert len(f.pulses) == 1


def test_no_pulse_in_the_settled_hold_of_a_recorded_run():
    """`tfr-hil sim --controller mpc --failed 1 --failure-time 10 --noise --truth-errors --estimator kf`
    (seed 0, 60 s): the MPC settles by ~31 s with thruster 1 idle and its failure unseen; before this
    rule the FDI pulsed a pair every ~2 s in the settled hold (83 pulses in 300 s, the first at 42 s,
    all inside the band; issue 15). Now none is fired while the truth is inside the SPEC 5 band, and
    the FDI did want to pulse there (the rule withheld them)."""
    import testbed.sim as sim
    from sim_plant.goal import Tolerances, errors

    band = Tolerances()
    made, withheld = [], [0]

    class Recording(FDI):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            made.append(self)

        def excite(self, t, on_times, mask=None, vel=None):
            n = len(self.pulses)
            out = super().excite(t, on_times, mask, vel)
            withheld[0] += self.want >= 0 and len(self.pulses) == n and vel is not None \
                and np.linalg.norm(vel) <= self.cfg.quiet_speed
            return out

    orig, sim.FDI = sim.FDI, Recording
    try:
        r = sim.run_sim(sim.SimOptions(controller="mpc", failed=(1,), failure_time_s=10.0, noise=True,
                                       truth_errors=True, estimator="kf", announce=False, duration_s=60.0))
    finally:
        sim.FDI = orig
    (f,) = made
    inside = [all(e <= lim for e, lim in zip(errors(6, x, r.x_ref), (band.position_m, band.attitude_deg,
                                                                     band.speed_m_s, band.rate_deg_s),
                                             strict=True)) for x in r.X]
    assert sum(inside) > 20  # the run does settle in the 60 s
    in_band_pulses = [p for p in f.pulses if inside[int(round(p[0]))]]
    assert in_band_pulses == []
    assert withheld[0] > 0
