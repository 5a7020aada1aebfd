"""A stuck-on thruster in the MPC's prediction (issue 15): the constant force it is.

Expected values: the plant itself (sim_plant.plant.Plant, noise-free, no truth errors) with the
thruster failed stuck-on and no commands: its valve is open all period, so the prediction from rest
with zero commanded controls must follow it (RK4 of the same rigid-body equations: agreement to the
integrators' error: 1 % of the displacement the valve causes over one MPC step). The ground
station builds that offset from a TFR_THRUSTER_HEALTH stuck-on state and never commands the stuck
valve (its pair side is bounded to 0, thesis sect. 4.4 as for a failed-off side).
"""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.daemon import GroundStation, stuck_on_offset
from groundstation.mpc.problem import MPCProblem
from protocol.messages import ThrusterState
from sim_plant.maneuvers import maneuver
from sim_plant.plant import Plant, PlantConfig
from sim_plant.thrusters import FailureMode, ThrusterFailure
from sim_plant.vehicle import load_vehicle


def _plant_after(v, x0, n, fail=None):
    plant = Plant(v, x0, PlantConfig(seed=0, noise=False, truth_errors=False))
    if fail is not None:
        plant.inject(ThrusterFailure(fail, mode=FailureMode.STUCK_ON, start_time_s=0.0))
    for _ in range(n):
        res = plant.step(np.zeros(v.n_thrusters))
    return res.truth


@pytest.mark.parametrize("vehicle, tid", [("6dof", 3), ("6dof", 9), ("3dof", 2)])
def test_prediction_with_stuck_on_offset_follows_the_plant(vehicle, tid):
    """The stuck valve's effect over one MPC step (failed minus nominal, plant and prediction alike)."""
    v = load_vehicle(vehicle)
    x0 = maneuver(v.dof)[0]
    stuck = np.zeros(v.n_thrusters, bool)
    stuck[tid - 1] = True
    prob = MPCProblem.thesis(v, stuck, u_offset=stuck_on_offset(v, stuck))
    z0 = np.zeros(prob.horizon * prob.n_controls)
    X = prob.model(x0, x0).rollout(z0, False)[0]
    Xn = MPCProblem.thesis(v, stuck).model(x0, x0).rollout(z0, False)[0]
    n = prob.step_periods
    d_plant = _plant_after(v, x0, n, tid) - _plant_after(v, x0, n)
    pos = slice(0, 3) if v.dof == 6 else slice(0, 2)
    moved = np.linalg.norm(d_plant[pos])
    # at most F t^2 / 2m (less as the valve's torque turns the vehicle and its force with it)
    t = n * v.period
    bound = v.peak_thrust * t ** 2 / (2 * v.mass)
    assert 0.5 * bound < moved <= bound * (1 + 1e-9)
    assert np.linalg.norm((X[1] - Xn[1])[pos] - d_plant[pos]) < 1e-2 * moved


def test_ground_station_models_a_reported_stuck_on_valve():
    v = load_vehicle("6dof")
    gs = GroundStation(v, maneuver(6)[1])
    state = np.full(12, int(ThrusterState.OK))
    state[2] = ThrusterState.FAILED_ON
    assert gs.set_health(state)
    pr = gs.ctrl.problem
    p = next(k for k, (a, b) in enumerate(v.pairs) if 2 in (a, b))
    side = 1.0 if v.pairs[p][0] == 2 else -1.0
    assert pr.u_offset[p] == side * v.peak_thrust and np.count_nonzero(pr.u_offset) == 1
    assert (pr.hi[p] if side > 0 else -pr.lo[p]) == 0.0  # the stuck valve is never commanded
    assert not gs.set_health(state)  # the same report again: nothing to rebuild
