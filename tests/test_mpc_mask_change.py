"""The MPC across a mask change in flight (issue 15: the FDI isolates a thruster while the MPC holds).

The tuned 6DOF hold (groundstation.mpc.controller HOLD_6DOF) is entered inside the SPEC 5 band (position
part: 5 cm) and left only beyond twice it (10 cm): hysteresis for a hold entered from an approach planned
with the mask. A hold carried over a mask change (MPCController.carry_over) is left at the entry band, so
the re-planned approach removes an error the hold could only remove by rotating. Expected values: the
bands' definitions (sim_plant.goal.Tolerances and HOLD_6DOF), on real solves.
"""

from __future__ import annotations

import numpy as np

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


def _flown_old(x0, periods):
    """A failure-unaware controller (delay 4, as `sim --delay-periods 4`) flown for ``periods`` from x0."""
    v = load_vehicle("6dof")
    _, x_ref = maneuver(6, "representative")
    old = make_mpc(v, v.mask([]), x_ref, SimOptions(controller="mpc", delay_periods=4))
    for k in range(periods):
        old.step(k, float(k), x0)
    return v, x_ref, old


def test_take_over_keeps_the_committed_periods_masked_and_re_plans_at_once():
    """The offline loop's re-plan after an isolation at period 13 is the satellite's: a request at once
    (satellite_fw.emulated.loop _health_step sets commit_end = k) whose periods 13..16 are the buffer's
    on-times with the failed valve closed (_commit), then a solve every c = 4 periods from 13. Before,
    the new controller flew nothing until its first solve at 16 plus the delay: 13..19 coasted."""
    x0, _ = maneuver(6, "representative")
    v, x_ref, old = _flown_old(x0, 13)
    new = make_mpc(v, v.mask([9]), x_ref, SimOptions(controller="mpc", delay_periods=4))
    new.carry_over(old)
    new.take_over(old, 13)
    thr = []
    for k in range(13, 18):
        thr.append(new.step(k, float(k), x0))
    assert [r.k for r in new.records] == [13, 17]  # at once, then every c
    assert new.records[0].k_start == 17
    for i, k in enumerate(range(13, 17)):
        want = v.pairs_to_thrusters(old._schedule[k])
        want[8] = 0.0  # thruster 9 closed, as the satellite's buffer has it
        assert np.array_equal(thr[i], want)
    assert any(np.any(v.pairs_to_thrusters(old._schedule[k])[np.arange(12) != 8] > 0) for k in range(13, 17))
    assert np.array_equal(thr[4], v.pairs_to_thrusters(new.records[0].result.U[0]))  # the re-plan flies from 17


def test_take_over_does_not_warm_start_from_the_old_masks_plan():
    x0, _ = maneuver(6, "representative")
    v, x_ref, old = _flown_old(x0, 13)
    assert old.warm_start is not None
    new = make_mpc(v, v.mask([9]), x_ref, SimOptions(controller="mpc", delay_periods=4))
    new.take_over(old, 13)
    assert new.warm_start is None


def test_the_daemon_re_plans_a_new_mask_cold_and_a_new_target_warm():
    """GroundStation: a mask change (TFR_THRUSTER_HEALTH or the request's failure mask) rebuilds the MPC
    without the old mask's plan as warm start (as the offline loop, take_over); a target change keeps it."""
    from groundstation.daemon import GroundStation
    from protocol.messages import ThrusterState

    v = load_vehicle("6dof")
    x0, x_ref = maneuver(6, "representative")
    gs = GroundStation(v, x_ref)
    gs.ctrl.solve_at(0, x0)
    assert gs.ctrl.warm_start is not None
    gs.set_target(x_ref)
    assert gs.ctrl.warm_start is not None  # a new target: warm
    st = np.ones(12, int)
    st[8] = int(ThrusterState.FAILED_OFF)
    assert gs.set_health(st)
    assert gs.ctrl.warm_start is None and np.flatnonzero(gs.mask).tolist() == [8]
