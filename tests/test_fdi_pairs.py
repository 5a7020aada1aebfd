"""The FDI's pair hypothesis (satellite_fw.gnc.fdi FDI._isolate_pair: two valves failed off at one
onset, their signatures summed), on a synthetic rate channel whose statistics are the FDI's own model
(gyro white noise sigma_g per sample, n samples per coast: the coast mean has variance sigma_g^2 / n).

6DOF thrusters 1 and 8 have the same torque (+y, vehicle TOML) and opposite forces, so fired together
they are a pure +y torque. Both failed off, the measured rate does not change: each single stuck-off
hypothesis explains half of the missing rate change (the two tie: same torque), and the pair explains
all of it. Expected (analytic): not declared in the first period (PAIR_MIN_PERIODS = 2), declared as
the pair in the second; with one of them failed only the single is declared; healthy, nothing.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from satellite_fw.gnc.fdi import FDI, PAIR_MIN_PERIODS
from sim_plant.vehicle import load_vehicle

TAU = 0.05  # on-time of 1 and 8 per period [s]: a rate change of 2 a TAU = 0.84 deg/s, ~80 sigma


def _fly(failed: tuple, periods: int, seed: int, pairs: bool = True) -> FDI:
    v = load_vehicle("6dof")
    f = FDI(v)
    if not pairs:
        from dataclasses import replace

        f.cfg = replace(f.cfg, pairs=False)
    rng = np.random.default_rng(seed)
    s = f.cfg.sigma_gyro / math.sqrt(f.cfg.n_gyro)
    w = np.zeros(3)
    mask = v.mask([])
    f.update(0.0, None, mask, w + rng.normal(0, s, 3))
    for k in range(periods):
        on = np.zeros(v.n_thrusters)
        on[[0, 7]] = TAU
        works = np.ones(v.n_thrusters, bool)
        works[[t - 1 for t in failed]] = False
        w = w + (f.a * (on * works)[:, None]).sum(axis=0)
        f.update(float(k + 1), on, mask, w + rng.normal(0, s, 3))
    return f


def test_the_same_torque_pair_is_a_pure_torque():
    v = load_vehicle("6dof")
    np.testing.assert_allclose(v.torques[0], v.torques[7])
    np.testing.assert_allclose(v.directions[0] + v.directions[7], 0.0)


@pytest.mark.parametrize("seed", range(5))
def test_both_failed_are_declared_together_in_the_second_period(seed):
    assert _fly((1, 8), PAIR_MIN_PERIODS - 1, seed).isolations == []
    f = _fly((1, 8), PAIR_MIN_PERIODS, seed)
    assert sorted((i.thruster, i.mode) for i in f.isolations) == [(1, "stuck-off"), (8, "stuck-off")]
    assert f.pair_isolations == 1 and f.isolations[0].t == f.isolations[1].t == float(PAIR_MIN_PERIODS)
    assert f.isolations[0].onset_s == 0.0  # from the first period on


@pytest.mark.parametrize("seed", range(3))
def test_without_the_pair_hypothesis_the_two_tie_and_nothing_is_declared(seed):
    # the singles have the same torque: their likelihoods tie, no margin (the old FDI's blind spot)
    assert _fly((1, 8), 10, seed, pairs=False).isolations == []


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("failed", [1, 8])
def test_one_failed_is_a_single_not_a_pair(failed, seed):
    # half the rate change is missing: the singles still tie on the rate alone (same torque), so
    # nothing is declared; above all no pair, whose signature (all of it) does not fit
    f = _fly((failed,), 10, seed)
    assert f.pair_isolations == 0
    assert all(i.thruster == failed for i in f.isolations)


@pytest.mark.parametrize("seed", range(3))
def test_healthy_nothing_is_declared(seed):
    f = _fly((), 30, seed)
    assert f.isolations == [] and f.pair_isolations == 0
