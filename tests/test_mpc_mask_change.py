"""The MPC across a mask change in flight (issue 15: the FDI isolates a thruster while the MPC holds).

The tuned 6DOF hold (groundstation.mpc.controller HOLD_6DOF) is entered inside the SPEC 5 band (position
part: 5 cm) and left only beyond twice it (10 cm): hysteresis for a hold entered from an approach planned
with the mask. A hold carried over a mask change (MPCController.carry_over) is left at the entry band, so
the re-planned approach removes an error the hold could only remove by rotating. Expected values: the
bands' definitions (sim_plant.goal.Tolerances and HOLD_6DOF), on real solves.
"""

from __future__ import annotations

from groundstation.mpc.controller import HOLD_6DOF, make_mpc
from sim_plant.maneuvers import maneuver
from sim_plant.vehicle import load_vehicle
from testbed.sim import SimOptions


def _ctrl(failed):
    v = load_vehicle("6dof")
    _, x_ref = maneuver(6, "representative")
    return make_mpc(v, v.mask(failed), x_ref, SimOptions(controller="mpc")), x_ref


def _at(x_ref, dr):
    x = x_ref.copy()
    x[0] += dr
    return x


def test_a_carried_hold_is_left_at_the_entry_band_an_ordinary_one_at_the_exit():
    entry, exit_ = HOLD_6DOF["near_goal_band"][0], HOLD_6DOF["near_goal_exit"][0]
    dr = 0.5 * (entry + exit_)  # between the two bands (7.5 cm)
    old, x_ref = _ctrl([])
    old.hold = True  # holding when thruster 3 is isolated
    new, _ = _ctrl([3])
    new.carry_over(old)
    assert new.hold
    new.solve_at(0, _at(x_ref, dr))
    assert not new.hold  # left: the approach re-plans with the new mask
    new.solve_at(4, _at(x_ref, 0.5 * entry))
    assert new.hold  # the next hold (inside the entry band) ...
    new.solve_at(8, _at(x_ref, dr))
    assert new.hold  # ... is an ordinary one again: kept up to the exit band
    ordinary, _ = _ctrl([3])
    ordinary.hold = True
    ordinary.solve_at(0, _at(x_ref, dr))
    assert ordinary.hold


def test_carry_over_of_a_controller_not_holding_changes_nothing():
    old, x_ref = _ctrl([])
    new, _ = _ctrl([3])
    new.carry_over(old)
    assert not new.hold
    new.solve_at(0, _at(x_ref, 0.5 * HOLD_6DOF["near_goal_band"][0]))
    assert new.hold
    new.solve_at(4, _at(x_ref, 0.5 * (HOLD_6DOF["near_goal_band"][0] + HOLD_6DOF["near_goal_exit"][0])))
    assert new.hold  # hysteresis as before
