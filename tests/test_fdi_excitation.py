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


def _fly(failed: int | tuple | None, excite: bool, periods: int, seed: int = 0, tid: int | None = 1,
         known: tuple = (), vel=None, isolated: tuple = ()):
    """Thruster ``tid`` commanded 1 ms every period from t = 0 (None: no thruster commanded); the true
    rate changes by the impulses of the working valves; the estimator's rate is the coast mean (noise
    sigma_g / sqrt n). ``known``: thrusters in the known-failed mask (also failed in truth); ``vel``:
    the estimated velocity given to excite (None: not quiet); ``isolated``: declared stuck-off at the
    start (as the FDI's own earlier isolation)."""
    v = load_vehicle("6dof")
    f = FDI(v)
    for tf in isolated:
        f.health[tf - 1] = "stuck-off"
    rng = np.random.default_rng(seed)
    s = f.cfg.sigma_gyro / math.sqrt(f.cfg.n_gyro)
    w = np.zeros(3)
    mask = v.mask(list(known))
    f.update(0.0, None, mask, w + rng.normal(0, s, 3))
    for k in range(periods):
        on = np.zeros(v.n_thrusters)
        if tid is not None:
            on[tid - 1] = 0.001
        if excite:
            on = f.excite(float(k), on, mask, vel)
        on = np.where(mask, 0.0, on)
        works = ~mask
        for tf in (() if failed is None else np.atleast_1d(failed)):
            works[int(tf) - 1] = False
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
    # per pair: the brief firing's pulse at most once per judge_periods, an idle pair's at most once
    # per idle_periods (both rules mark the pulsed valves tested)
    per_pair = {}
    for _, i, p in f.pulses:
        per_pair[frozenset((i, p))] = per_pair.get(frozenset((i, p)), 0) + 1
    assert per_pair.get(frozenset((1, 7)), 0) >= 1
    assert max(per_pair.values()) <= 300 // min(f.cfg.judge_periods, f.cfg.idle_periods) + 1


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("failed", [3, 5, 12])
def test_an_idle_stuck_off_valve_is_found_in_motion(failed, seed):
    """No thruster commanded at all (the approach's idle valves): in motion the idle test pulses each
    pair within 6 pulse gaps, and the failed valve is isolated stuck-off in the period after its pulse
    (before the idle test: never pulsed, never found)."""
    f = _fly(failed, excite=True, periods=20, seed=seed, tid=None)
    assert [(i.thruster, i.mode) for i in f.isolations] == [(failed, "stuck-off")]
    first = min(t for t, i, p in f.pulses if failed in (i, p))
    assert f.isolations[0].t <= first + 2.0
    t_iso = f.isolations[0].t
    assert all(p > 0 for t, _, p in f.pulses if t < t_iso)  # balanced pairs while all are healthy
    # afterwards the failed valve's partner is tested alone, never the failed valve itself
    assert all(failed not in (i, p) for t, i, p in f.pulses if t >= t_iso)


@pytest.mark.parametrize("speed_x", [0.0, 1.0, 1.9])
def test_no_idle_test_while_quiet_or_nearly(speed_x):
    """The same flight but quiet or nearly (estimated speed within twice the band's 5 mm/s, rate 0):
    no idle pulse, so an arriving or settled vehicle is not kicked (the quiet rule's budget is for
    brief firings only)."""
    f = _fly(3, excite=True, periods=40, seed=0, tid=None, vel=np.array([speed_x * 0.005, 0.0, 0.0]))
    assert f.pulses == [] and f.isolations == []


def test_idle_tests_beyond_twice_the_quiet_speed():
    f = _fly(3, excite=True, periods=20, seed=0, tid=None, vel=np.array([0.011, 0.0, 0.0]))
    assert [(i.thruster, i.mode) for i in f.isolations] == [(3, "stuck-off")]


@pytest.mark.parametrize("seed", range(3))
def test_an_idle_valve_whose_partner_is_known_failed_is_tested_alone(seed):
    """6DOF 1 and 7 are partners; with 7 isolated no firing of 1 nets zero force and torque, so 1 is
    pulsed alone (partner 0 in the record) and its stuck-off found (before: never pulsed)."""
    f = _fly(1, excite=True, periods=20, seed=seed, tid=None, known=(7,), isolated=(7,))
    assert [(i.thruster, i.mode) for i in f.isolations] == [(1, "stuck-off")]
    assert (1, 0) in [(i, p) for _, i, p in f.pulses]
    assert all(7 not in (i, p) for _, i, p in f.pulses)  # never on the known-failed valve


def test_a_partner_only_told_in_the_mask_gets_no_alone_test():
    """7 in the told mask (announced), not isolated by the FDI: 1 is not tested alone."""
    f = _fly(None, excite=True, periods=30, seed=0, tid=None, known=(7,))
    assert all(1 not in (i, p) and p != 0 for _, i, p in f.pulses) and len(f.pulses) > 5


def test_a_healthy_valve_whose_partner_is_known_failed_is_tested_alone_once():
    """A healthy 1 pulsed alone adds +x force and +y torque that, with 7 failed, only a rotation takes
    back: one such test, then 1 is left to its commanded firings (the other pairs go on)."""
    f = _fly(7, excite=True, periods=60, seed=0, tid=None, known=(7,), isolated=(7,))
    assert f.isolations == []
    assert [(i, p) for _, i, p in f.pulses if i == 1 or p == 1] == [(1, 0)]
    assert len(f.pulses) > 5  # the idle pairs are still tested


def _pending(f, v, t, w=None):
    """Period ending at t [s] with thruster 1 fired 1 ms (too brief to judge): a pulse is pending."""
    w = np.zeros(3) if w is None else w
    mask = np.zeros(v.n_thrusters, bool)
    on = np.zeros(v.n_thrusters)
    on[0] = 0.001
    f.update(t, on, mask, w)
    assert f.want == 0
    return on, mask


def test_while_quiet_a_pair_is_pulsed_once_per_quiet_pulse_periods():
    """Quiet = estimated speed and rate inside the SPEC 5 band's (sim_plant.goal); then a pair gets one
    pulse per quiet_pulse_periods, in motion one every pulse_gap periods as before (the rule)."""
    from sim_plant.goal import Tolerances

    band = Tolerances()
    v = load_vehicle("6dof")
    cfg = FDI(v).cfg
    assert cfg.quiet_speed == band.speed_m_s and cfg.quiet_rate == pytest.approx(math.radians(band.rate_deg_s))
    still, slow = np.zeros(3), np.array([0.0, 0.0, 0.9 * band.speed_m_s])
    moving = np.array([0.0, 0.0, 1.1 * band.speed_m_s])
    for vel, second in ((still, False), (slow, False), (moving, True), (None, True)):
        f = FDI(v)
        f.update(0.0, None, np.zeros(v.n_thrusters), np.zeros(3))
        on, mask = _pending(f, v, 1.0)
        out = f.excite(1.0, on, mask, vel)
        assert len(f.pulses) == 1 and out[0] > on[0] and out[6] > 0  # the pair's first pulse: always
        for k in range(2, 2 + cfg.pulse_gap + 1):
            on, mask = _pending(f, v, float(k))
        f.excite(float(k), on, mask, vel)  # past the pulse gap, within quiet_pulse_periods
        assert (len(f.pulses) == 2) == second
    # after quiet_pulse_periods the quiet pair is pulsed again
    f = FDI(v)
    f.update(0.0, None, np.zeros(v.n_thrusters), np.zeros(3))
    on, mask = _pending(f, v, 1.0)
    f.excite(1.0, on, mask, still)
    t = 1.0 + cfg.quiet_pulse_periods * v.period
    on, mask = _pending(f, v, t)
    f.excite(t, on, mask, still)
    assert len(f.pulses) == 2
    # and the rate: above the band's rate a still vehicle is not quiet
    f = FDI(v)
    w = np.array([0.0, 0.0, 1.5 * cfg.quiet_rate])
    f.update(0.0, None, np.zeros(v.n_thrusters), w)
    for k in (1, 4):
        w = w + f.a[0] * 0.001
        on, mask = _pending(f, v, float(k), w)
        f.excite(float(k), on, mask, still)
    assert len(f.pulses) == 2


QUIET_BUDGET = 60  # periods: the quiet pulse budget of satellite_fw.gnc.fdi's module doc


def test_the_settled_hold_of_a_recorded_run_pulses_each_pair_once_a_minute():
    """`tfr-hil sim --controller mpc --failed 1 --failure-time 10 --noise --truth-errors --estimator kf`
    (seed 0, 100 s): the MPC settles by ~31 s with thruster 1 idle. Before the quiet budget the FDI
    pulsed a pair every ~2 s in the settled hold (83 pulses in 300 s, the first at 42 s, all inside
    the band, pairs repeating every ~10 s; issue 15). Now, while the truth is inside the SPEC 5 band
    and the FDI's estimate is quiet (its rule: estimated speed and rate inside the band's; at the band's
    edge the two differ by the estimate's error, e.g. truth 0.475 deg/s, estimate 0.515 deg/s at 89 s
    with the hold of issue 13's session 7), no pair is pulsed twice within quiet_pulse_periods, and
    the budget did withhold pulses there."""
    import testbed.sim as sim
    from sim_plant.goal import Tolerances, errors

    band = Tolerances()
    made, withheld, quiet_at = [], [0], {}

    class Recording(FDI):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            made.append(self)

        def excite(self, t, on_times, mask=None, vel=None):
            n = len(self.pulses)
            # quiet as the FDI judges it: the estimate's speed and last rate (FDI.excite)
            w = np.inf if self.prev is None else float(np.linalg.norm(self.prev[1]))
            quiet_at[t] = vel is not None and np.linalg.norm(vel) <= self.cfg.quiet_speed and w <= self.cfg.quiet_rate
            out = super().excite(t, on_times, mask, vel)
            withheld[0] += self.want >= 0 and len(self.pulses) == n and vel is not None \
                and np.linalg.norm(vel) <= self.cfg.quiet_speed
            return out

    orig, sim.FDI = sim.FDI, Recording
    try:
        r = sim.run_sim(sim.SimOptions(controller="mpc", failed=(1,), failure_time_s=10.0, noise=True,
                                       truth_errors=True, estimator="kf", announce=False, duration_s=100.0))
    finally:
        sim.FDI = orig
    (f,) = made
    inside = [all(e <= lim for e, lim in zip(errors(6, x, r.x_ref), (band.position_m, band.attitude_deg,
                                                                     band.speed_m_s, band.rate_deg_s),
                                             strict=True)) for x in r.X]
    assert sum(inside) > 40  # the run does settle
    last: dict[frozenset, float] = {}
    for t, i, p in f.pulses:
        if inside[int(round(t))] and quiet_at[t]:
            pair = frozenset((i, p))
            assert t - last.get(pair, -math.inf) >= QUIET_BUDGET * f.v.period, (t, i, p)
            last[pair] = t
    assert withheld[0] > 0
    assert f.cfg.quiet_pulse_periods == QUIET_BUDGET
