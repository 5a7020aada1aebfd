"""Piecewise trajectory planner (thesis 4.3.1, 6.1.3, Table 6.3), 6DOF closed loop (issue 4)."""

import numpy as np
import pytest

from satellite_fw.gnc.piecewise import LegKind, capability, plan_piecewise
from sim_plant.dynamics import dcm, quat_from_axis_angle
from sim_plant.maneuvers import maneuver
from sim_plant.vehicle import load_vehicle
from testbed.coverage import failure_classes, symmetry_permutations
from testbed.sim import SimOptions, run_sim

V6 = load_vehicle("6dof")


def _run(failed, man="representative", duration=120.0):
    return run_sim(SimOptions(controller="piecewise", failed=failed, maneuver=man, duration_s=duration))


def test_thruster_9_completes_and_never_fires_thruster_9():
    """Table 6.3: ~90 s; Figs 6-8/6-9 span 120 s and show thruster 9 unused."""
    r = _run((9,))
    s = r.summary
    assert s["completed"] and s["completion_time_s"] <= 100.0
    assert s["thruster_on_time_s"][8] == 0.0 and s["thruster_fire_count"][8] == 0
    assert np.all(r.U[:, 8] == 0.0) and s["safety_mask_acted"] == 0  # the planner's raw output


def test_thruster_9_plan_is_the_thesis_sequence():
    """6.1.3: rotate about body x, about body y, translate, rotate about y, about x."""
    plan = plan_piecewise(V6, V6.mask([9]), *maneuver(6))
    assert [(leg.kind, leg.axis) for leg in plan.legs] == [
        (LegKind.ROTATE, 0), (LegKind.ROTATE, 1), (LegKind.TRANSLATE, plan.force_axis),
        (LegKind.ROTATE, 1), (LegKind.ROTATE, 0)]
    assert plan.force_axis in (0, 2)  # y is the axis thruster 9 breaks


@pytest.mark.parametrize("failed", [(i,) for i in range(1, 13)], ids=[f"t{i}" for i in range(1, 13)])
def test_every_single_failure_is_handled(failed):
    """6.1.3: any single failure (symmetry argument), here simulated one by one."""
    r = _run(failed)
    assert r.summary["completed"], r.summary["plan"]
    assert r.summary["thruster_on_time_s"][failed[0] - 1] == 0.0


@pytest.mark.parametrize("failed", [(9, 10), (3, 9), (4, 9), (3, 4, 9)], ids=["9+10", "3+9", "4+9", "3+4+9"])
def test_representative_multiple_failures_in_one_thruster_group_are_handled(failed):
    r = _run(failed, "reverse")
    assert r.summary["completed"]


@pytest.mark.parametrize("failed", [(1, 9), (5, 9), (1, 5, 9)], ids=["1+9", "5+9", "1+5+9"])
def test_failures_in_two_groups_are_refused(failed):
    with pytest.raises(ValueError, match="needs two body torques and one body force"):
        plan_piecewise(V6, V6.mask(list(failed)), *maneuver(6))


def test_structural_coverage_matches_thesis_over_symmetry_classes():
    """6.1.3 / Table 6.3: 42.8 % of doubles, 4.8 % of triples, counted over the 7 / 21
    classes of the 12 rotation symmetries (3/7 and 1/21); over all combinations 18/66, 12/220."""
    assert len(symmetry_permutations(V6)) == 12
    counts = {}
    for size in (2, 3):
        classes = failure_classes(V6, size)
        ok = [all(capability(V6, V6.mask(list(c))).plannable(6) for c in orbit) for orbit in classes]
        n_sets = sum(capability(V6, V6.mask(list(c))).plannable(6) for orbit in classes for c in orbit)
        counts[size] = (len(classes), sum(ok), n_sets)
    assert counts == {2: (7, 3, 18), 3: (21, 1, 12)}
    assert 100 * 3 / 7 == pytest.approx(42.8, abs=0.1) and 100 / 21 == pytest.approx(4.8, abs=0.05)


def test_goal_attitude_must_equal_start_attitude():
    x0, goal = maneuver(6)
    goal[6:10] = quat_from_axis_angle([0, 0, 1], 0.5)
    with pytest.raises(ValueError, match="goal attitude must equal the start attitude"):
        plan_piecewise(V6, V6.mask([9]), x0, goal)


def test_3dof_plan_rotate_translate_rotate():
    """The planar analogue needs one torque and one force: thruster 1 (+x, no torque) failed
    completes; thruster 5 (the thesis's "thruster 9") breaks the only torque pair group."""
    r = run_sim(SimOptions(vehicle="3dof", controller="piecewise", failed=(1,), duration_s=150.0))
    assert r.summary["completed"] and r.summary["thruster_on_time_s"][0] == 0.0
    v3 = load_vehicle("3dof")
    with pytest.raises(ValueError, match="needs one torque and one body force"):
        plan_piecewise(v3, v3.mask([5]), *maneuver(3))


def test_hold_point_sits_on_the_side_the_one_way_axis_brakes():
    """Thruster 9 failed: along body y only +y has a pure force (thrusters 3 + 4, Table 6.1), so the
    hold point is the goal moved by hold_offset_m toward -y (at the goal attitude body = inertial);
    with no failure every axis is bidirectional and the hold point is the goal."""
    from satellite_fw.gnc.piecewise import PiecewiseController

    x0, goal = maneuver(6)
    pc = PiecewiseController(V6, V6.mask([9]), x0, goal)
    assert pc._f_hi[1] > 0.0 and pc._f_lo[1] == 0.0
    np.testing.assert_allclose(pc.plan.legs[-1].x_ref[0:3], goal[0:3] + [0.0, -0.02, 0.0], atol=1e-12)
    np.testing.assert_array_equal(PiecewiseController(V6, V6.mask([]), x0, goal).plan.legs[-1].x_ref, goal)


def test_torque_rows_from_the_thruster_geometry():
    """Thruster 9 (-y force, -z torque) failed: +z is pure (3 + 10), -z only with a force (4), so z is
    driven in full; with 4 and 9 failed no thruster gives -z torque and z only brakes its rate."""
    from satellite_fw.gnc.piecewise import PiecewiseController

    x0, goal = maneuver(6)
    pc = PiecewiseController(V6, V6.mask([9]), x0, goal)
    assert list(pc._tq_pd) == [True, True, True] and pc._t_hi[2] > 0.0 and pc._t_lo[2] == 0.0
    assert list(PiecewiseController(V6, V6.mask([4, 9]), x0, goal)._tq_pd) == [True, True, False]


@pytest.mark.parametrize("seed", range(5))
def test_truth_errors_no_leg_left_unfinished(seed):
    """With the truth model's thrust, direction and inertia errors (no noise) the tracker gets through
    every leg to the final hold (before: it stalled in the first rotations or in the translation)."""
    r = run_sim(SimOptions(controller="piecewise", failed=(9,), truth_errors=True, seed=seed, duration_s=150.0))
    assert r.summary["plan"]["legs_completed"] == len(r.summary["plan"]["legs"]) - 1
    assert np.all(r.U[:, 8] == 0.0)


def _at_leg(pc, kind_after_translation: bool):
    """Advance the controller's leg index to the first return rotation (or keep the first leg)."""
    if kind_after_translation:
        pc.i = [j for j, leg in enumerate(pc.plan.legs) if leg.kind is LegKind.TRANSLATE][0] + 1
        pc.ref = pc.plan.legs[pc.i].x_ref
    return pc


def test_return_rotation_keeps_one_way_velocity_on_the_braked_side():
    """Thruster 9 failed: at the goal attitude only +y has a pure force, so a velocity along +y can never be
    stopped. In a return rotation the brake's aim along the goal's y is min(v_y, -v_margin): a +y drift is
    aimed at -v_margin, a drift already beyond -v_margin on the braked side is left alone; x and z (both ways)
    are aimed at the reference's 0. The margin applies while the body is on the +y side of the hold point;
    beyond it (-y side) the aim is 0: neither pushed further nor left drifting away from the hold point (the
    noise-free FDI run: 1.35 mm/s left alone carried it 3.4 cm past). Before the translation the aim is the
    reference's velocity."""
    from satellite_fw.gnc.piecewise import PiecewiseController

    x0, goal = maneuver(6)
    pc = _at_leg(PiecewiseController(V6, V6.mask([9]), x0, goal), True)
    assert pc.plan.legs[pc.i].kind is LegKind.ROTATE and list(pc._s_one) == [0.0, 1.0, 0.0]
    x = pc.ref.copy()
    x[1] = pc._goal[1] + 0.01  # on the unbraked (+y) side of the hold point
    x[3:6] = [0.001, 0.0004, -0.002]
    np.testing.assert_allclose(pc._v_ref(x), [0.0, -pc.v_margin, 0.0], atol=1e-15)
    x[3:6] = [0.001, -0.005, -0.002]
    np.testing.assert_allclose(pc._v_ref(x), [0.0, -0.005, 0.0], atol=1e-15)
    x[1] = pc._goal[1] - 0.01  # beyond the hold point on the braked side: no push, and a drift there braked
    x[3:6] = [0.001, 0.0004, -0.002]
    np.testing.assert_allclose(pc._v_ref(x), [0.0, 0.0, 0.0], atol=1e-15)
    x[3:6] = [0.001, -0.005, -0.002]
    np.testing.assert_allclose(pc._v_ref(x), [0.0, 0.0, 0.0], atol=1e-15)
    first = PiecewiseController(V6, V6.mask([9]), x0, goal)
    np.testing.assert_array_equal(first._v_ref(x), first.ref[3:6])


def test_return_rotation_reference_is_a_carrot():
    """The return rotation's PD reference is at most return_carrot_deg from the current attitude, along the
    rotation to the leg's reference (geometry: the carrot, then the rest of the way, compose to the reference)."""
    from satellite_fw.gnc.piecewise import PiecewiseController, _qconj
    from sim_plant.dynamics import attitude_error_deg, qmul

    x0, goal = maneuver(6)
    pc = _at_leg(PiecewiseController(V6, V6.mask([9]), x0, goal), True)
    x = pc.plan.legs[pc.i - 1].x_ref.copy()  # the attitude the leg starts from
    assert attitude_error_deg(x[6:10], pc.ref[6:10]) > pc.return_carrot_deg
    c = pc._att_carrot(x)
    assert attitude_error_deg(x[6:10], c[6:10]) == pytest.approx(pc.return_carrot_deg, abs=1e-9)
    rest = attitude_error_deg(c[6:10], pc.ref[6:10])
    assert rest + pc.return_carrot_deg == pytest.approx(attitude_error_deg(x[6:10], pc.ref[6:10]), abs=1e-9)
    assert attitude_error_deg(qmul(pc.ref[6:10], _qconj(c[6:10])), [0, 0, 0, 1]) == pytest.approx(rest, abs=1e-9)


def test_translation_leg_ends_despite_a_drift_it_cannot_stop():
    """The translation leg's speed test counts the axes the tracker can act on: thruster 9 failed, a drift
    along +y of the translation attitude (no stopping force) does not hold the leg; the same drift toward -y
    (its pure force brakes it) does."""
    from satellite_fw.gnc.piecewise import PiecewiseController

    x0, goal = maneuver(6)
    pc = PiecewiseController(V6, V6.mask([9]), x0, goal)
    pc.i = [j for j, leg in enumerate(pc.plan.legs) if leg.kind is LegKind.TRANSLATE][0]
    pc.ref = pc.plan.legs[pc.i].x_ref
    x = pc.ref.copy()
    y_in = dcm(pc.ref[6:10]).T @ np.array([0.0, 1.0, 0.0])  # the translation attitude's body y, inertial
    x[3:6] = 0.005 * y_in
    assert pc._leg_done(x)
    x[3:6] = -0.005 * y_in
    assert not pc._leg_done(x)


def test_rate_nulling_does_not_wait_for_a_rate_it_can_only_brake_impurely():
    """Thruster 9 failed: -z torque exists only with +y force (thruster 4 alone), +z purely (3 + 10). Flown
    from outside the band with a +z rate of 0.16 deg/s, the nulling re-plans at once (the new plan's
    attitude PD takes that rate); with a -z rate (braked purely) it first brakes."""
    from satellite_fw.gnc.piecewise import PiecewiseController

    x0, goal = maneuver(6)
    for wz, replans in ((np.radians(0.16), True), (-np.radians(0.16), False)):
        pc = PiecewiseController(V6, V6.mask([9]), x0, goal)
        x = x0.copy()
        x[0] += 0.2  # outside the SPEC 5 band around the plan's start: null, then re-plan
        x[12] = wz
        pc.step(0, 0.0, x)
        assert any(label.startswith("re-plan") for _, _, label in pc.leg_log) is replans, pc.leg_log
        assert pc.nulling is not replans


def test_replan_from_another_attitude_returns_as_a_plan_from_rest():
    """A re-plan at rest away from the goal attitude (the FDI isolates thruster 9 a few seconds in, after the
    failure-unaware plan turned the body): the Euler corrections to the translation attitude fly before the
    translation, and the way back is the two rotations of a plan from rest, -beta then -alpha, the last about
    body y, the axis along which thruster 9 leaves a pure force one way only (a third return rotation about x
    turns that axis and leaves along it a velocity no force brakes at the goal attitude). Geometry: each leg's
    reference is its predecessor's turned by the leg's angle about the leg's body axis."""
    from satellite_fw.gnc.piecewise import replan
    from sim_plant.dynamics import attitude_error_deg, qmul

    x0, goal = maneuver(6)
    mask = V6.mask([9])
    x = x0.copy()
    x[0:3] += [0.004, -0.003, 0.002]
    x[6:10] = quat_from_axis_angle(np.array([0.6, 0.0, 0.8]), np.radians(37.0))  # 37 deg off, about x and z
    plan = replan(V6, mask, x, goal, last_axes=(1,))
    kinds = [leg.kind for leg in plan.legs]
    j = kinds.index(LegKind.TRANSLATE)
    assert kinds[j + 1:] == [LegKind.ROTATE, LegKind.ROTATE] and 1 <= j <= 3
    back, last = plan.legs[j + 1], plan.legs[j + 2]
    assert last.axis == 1 and attitude_error_deg(last.x_ref[6:10], goal[6:10]) < 1e-9
    q = x[6:10]
    for leg in plan.legs:
        if leg.kind is LegKind.ROTATE:
            q = qmul(quat_from_axis_angle(np.eye(3)[leg.axis], leg.angle), q)
        assert attitude_error_deg(q, leg.x_ref[6:10]) < 1e-9, leg.label()
        assert leg.kind is not LegKind.TRANSLATE or np.allclose(leg.x_ref[0:3], goal[0:3])
    assert np.allclose([leg.x_ref[0:3] for leg in plan.legs[:j]], x[0:3])  # corrections in place
    # the translation's force axis points from x to the goal
    e_f = dcm(plan.legs[j].x_ref[6:10]).T @ (plan.force_sign * np.eye(3)[plan.force_axis])
    np.testing.assert_allclose(e_f, (goal[0:3] - x[0:3]) / np.linalg.norm(goal[0:3] - x[0:3]), atol=1e-9)
    assert back.axis == 0 and abs(back.angle) > np.radians(1.0) and abs(last.angle) > np.radians(1.0)


def test_hold_answers_errors_only_beyond_its_dead_band():
    """Holding the goal (the last leg, attitude settled), the bidirectional forces answer a position error
    only beyond hold_deadband_m, by the PD force of the excess (Kp = wn_pos^2 m, pd.py), and a pure torque
    an attitude error only beyond hold_deadband_pure_deg: the estimate's noise (1.5 mm, 0.2 deg in the
    hold) fires nothing. Thruster 9 failed, x is a bidirectional body axis and the body torque about y is
    pure both ways."""
    from satellite_fw.gnc.piecewise import PiecewiseController
    from sim_plant.dynamics import qmul

    x0, goal = maneuver(6)
    mask = V6.mask([9])
    B = V6.B_thrusters()

    def hold(dx=0.0, dth_deg=0.0):
        pc = PiecewiseController(V6, mask, x0, goal)
        pc.i = len(pc.plan.legs) - 1
        pc.ref = pc.plan.legs[pc.i].x_ref
        pc.pd.set_reference(pc.ref, resample=True)
        pc._started = True
        x = pc.ref.copy()
        x[0] += dx
        x[6:10] = qmul(quat_from_axis_angle(np.eye(3)[1], np.radians(dth_deg)), x[6:10])
        return pc, np.where(mask, 0.0, pc.step(0, 0.0, x))

    for dx, dth in ((0.004, 0.0), (-0.005, 0.0), (0.0, 0.4), (0.0, -0.45)):
        pc, u = hold(dx, dth)
        assert pc.hold_deadband_m == 0.006 and pc.hold_deadband_pure_deg == 0.5
        assert np.all(u == 0.0), (dx, dth, u)
    pc, u = hold(0.016)
    g = pc.pd.g
    assert (B @ u)[0] == pytest.approx(-V6.mass * g.wn_pos ** 2 * (0.016 - 0.006), rel=1e-6)
    pc, u = hold(0.0, 1.5)
    assert abs((B @ u)[4]) > 0.0 and np.all(np.abs((B @ u)[[0, 2, 3]]) < 1e-12)
