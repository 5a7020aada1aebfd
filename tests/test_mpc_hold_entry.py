"""The 6DOF hold's rate entry (issue 13): near the goal a body rate up to 3 deg/s is braked by the hold.

With delay compensation the hold's first controls fly 4 periods after the solve that enters it and brake
over its first 4 s step, so an entry only below 1 deg/s (2 x the SPEC 5 band's 0.5 deg/s) came a solve
late, and the approach's plan from a rate of 1.5 deg/s at the goal attitude (all 12 terminal components,
20 s ahead) turned the body further instead: 3.4 deg/s and 10.5 deg at the end of its first step, with
thruster 9 failed (the torque about z it lacks in one direction). Expected values: the band (SPEC 5,
sim_plant.goal.Tolerances), on real solves.
"""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.mpc.controller import HOLD_6DOF, make_mpc
from sim_plant.goal import Tolerances, errors
from sim_plant.maneuvers import maneuver
from sim_plant.vehicle import load_vehicle
from testbed.sim import SimOptions


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_rate_at_the_goal_is_braked_into_the_band_within_the_first_step(axis):
    v = load_vehicle("6dof")
    _, x_ref = maneuver(6, "representative")
    ctrl = make_mpc(v, v.mask([9]), x_ref, SimOptions(controller="mpc"))
    x = x_ref.copy()
    x[10 + axis] = np.radians(1.5)  # 3 x the band's rate limit, at the goal otherwise
    rec = ctrl.solve_at(0, x)
    assert ctrl.hold
    tol = Tolerances()
    _, att_deg, _, rate_deg_s = errors(6, rec.result.X[1], x_ref)  # the state after the first 4 s step
    assert rate_deg_s <= tol.rate_deg_s
    assert att_deg <= tol.attitude_deg


def test_the_hold_is_not_entered_beyond_its_rate_entry():
    v = load_vehicle("6dof")
    _, x_ref = maneuver(6, "representative")
    ctrl = make_mpc(v, v.mask([9]), x_ref, SimOptions(controller="mpc"))
    x = x_ref.copy()
    x[12] = 1.1 * np.radians(HOLD_6DOF["near_goal_band"][3])
    ctrl.solve_at(0, x)
    assert not ctrl.hold
