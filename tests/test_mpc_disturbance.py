"""Offset-free 3DOF MPC: the on-board filter's disturbance state and the MPC's known force (issue 13).

* The disturbance estimate converges to the table slope the plant applies (sim_plant.plant: f_ext =
  m g sin(slope) [cos az, sin az], the vehicle TOML's [truth] class), within the filter's own 4-sigma.
* With it in the prediction model, the 3DOF MPC completes under noise and truth errors (failure cases
  whose thrusters can hold the goal against the slope), and without delay compensation it still fails
  (thesis Fig. 6-13, sect. 6.2.2).
* Thruster 5 failed with the TOML's slope: no static hold exists in the completion band (a linear
  program, below), which is why that acceptance item is not met (README, realism section).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from satellite_fw.gnc.estimator import Estimator
from sim_plant.goal import Tolerances, errors
from sim_plant.maneuvers import maneuver
from sim_plant.plant import Plant, PlantConfig
from sim_plant.vehicle import load_vehicle
from testbed.sim import SimOptions, run_sim


def _slope_accel(plant: Plant) -> np.ndarray:
    """The constant inertial acceleration the plant applies [m/s^2] (its f_ext / m)."""
    return plant.params.f_ext / plant.params.mass


@pytest.mark.parametrize("seed", range(5))
def test_disturbance_estimate_converges_to_the_table_slope(seed):
    """Coasting 120 s on the table (TOML noise and truth errors, no thrust): the estimate is within 4
    of the filter's own sigma of the injected slope acceleration on each axis, and within 10 % in
    norm (the slope is 1.96e-4 m/s^2; 120 position fixes at 2 mm determine a constant acceleration
    to ~sqrt(720) sigma_r / t^2 = 3.6e-6 m/s^2, least squares of a parabola)."""
    v = load_vehicle("3dof")
    x0, _ = maneuver(3)
    plant = Plant(v, x0, PlantConfig(seed=seed, noise=True, truth_errors=True))
    a = _slope_accel(plant)
    assert np.linalg.norm(a) > 1e-4  # the truth class does have a slope
    est, mask, on = Estimator(v), v.mask([]), None
    m = plant.measure()
    for _ in range(121):
        est.step(on, mask, m.position, m.attitude, m.rate, m.gyro, m.fix)
        res = plant.step(np.zeros(v.n_thrusters))
        on, m = res.on_times, res.measurement
    d, sd = est.disturbance, est.disturbance_sigma
    assert 0 < sd < 2e-5
    assert np.all(np.abs(d - a) <= 4 * sd), (d, a, sd)
    assert np.linalg.norm(d - a) <= 0.1 * np.linalg.norm(a), (d, a)


def test_6dof_filter_has_no_disturbance_state():
    """No table on the ISS (6DOF TOML slope 0): no disturbance state, the estimate is 0."""
    v = load_vehicle("6dof")
    est = Estimator(v)
    est.step(None, v.mask([]), np.zeros(3), np.array([0, 0, 0, 1.0]), np.zeros(3))
    assert not est.kf.dist and np.all(est.disturbance == 0) and est.disturbance_sigma == 0


def _hold_feasible(vehicle, failed, f_ext, theta) -> bool:
    """Is there a pair control u in the failure bounds with R(theta) D u + f_ext = 0 and L u = 0
    (a static hold of position and attitude at theta)? Linear program, feasibility only."""
    lo, hi = vehicle.pair_bounds(vehicle.mask(list(failed)))
    c, s = np.cos(theta), np.sin(theta)
    A = np.vstack([np.array([[c, -s], [s, c]]) @ vehicle.D, vehicle.L])
    b = np.concatenate([-f_ext, [0.0]])
    res = linprog(np.zeros(lo.size), A_eq=A, b_eq=b, bounds=list(zip(lo, hi, strict=True)), method="highs")
    return res.status == 0


def test_thruster_5_cannot_hold_the_goal_against_the_tomls_slope():
    """With thruster 5 (-y, -z torque) failed, the only body -y force is thruster 6's, which comes with
    +z torque that only thruster 3 (+y) can cancel: zero-torque body forces have y >= 0. The TOML's
    slope (azimuth 45 deg) pushes +y, so no attitude inside the completion band (|theta| <= 5 deg)
    admits a static hold; thrusters 1..3 failed or none can hold it (they keep -x and -y)."""
    v = load_vehicle("3dof")
    x0, _ = maneuver(3)
    f = Plant(v, x0, PlantConfig(truth_errors=True)).params.f_ext
    band = np.radians(np.linspace(-Tolerances().attitude_deg, Tolerances().attitude_deg, 11))
    assert not any(_hold_feasible(v, (5,), f, th) for th in band)
    assert not any(_hold_feasible(v, (6,), f, th) for th in band)
    assert not any(_hold_feasible(v, (4,), f, th) for th in band)
    for failed in [(), (1,), (2,), (3,)]:
        assert all(_hold_feasible(v, failed, f, th) for th in band), failed
    # the flip (thesis Fig. 6-13's "angular flip"): at theta = 180 deg thruster 5's loss is harmless
    assert _hold_feasible(v, (5,), f, np.pi)


def _mpc3(**kw):
    return run_sim(SimOptions(vehicle="3dof", controller="mpc", delay_periods=2, duration_s=300.0, noise=True,
                              truth_errors=True, estimator="kf", **kw))


@pytest.mark.parametrize("failed,seed", [((3,), 0), ((), 1)])
def test_3dof_mpc_with_truth_errors_completes_on_the_filters_estimate(failed, seed):
    """Noise, truth errors (slope), the satellite's filter, 2-period delay with prediction: completes,
    and the disturbance the MPC modelled at the end is the slope within 20 %."""
    res = _mpc3(failed=failed, seed=seed)
    s = res.summary
    assert s["completed"], s
    v = load_vehicle("3dof")
    a = _slope_accel(Plant(v, maneuver(3)[0], PlantConfig(seed=seed, truth_errors=True)))
    d = res.controller.disturbance
    assert np.linalg.norm(d - a) <= 0.2 * np.linalg.norm(a), (d, a)


def test_3dof_thr5_with_the_thesis_sin_error_holds_the_goal_position_after_a_flip():
    """Thesis sect. 6.2.2 (Fig. 6-13, hardware, thruster 5 here): the MPC with the thesis's attitude
    error sin(theta_ref - theta) "is able to reach the desired position by executing an angular flip"
    (here with the failure known from the start, SimOptions.announce: through the FDI the re-plan
    begins near theta = 0 and does not flip).
    sin() is also zero at theta_ref + 180 deg, where thruster 5's loss is harmless against the slope
    (the LP above): over the last 30 s of 300 the position, speed and rate are inside the SPEC-5 band
    and the attitude is within the band of 180 deg, so by SPEC 5 (attitude about theta_ref) it is not
    completed. Seeds 0..19 all end so (README, realism section)."""
    res = _mpc3(failed=(5,), seed=3, attitude_error="sin", announce=True)
    tol = Tolerances()
    E = np.array([errors(3, x, res.x_ref) for x in res.X])[res.t >= res.t[-1] - 30.0]
    assert not res.summary["completed"], res.summary
    assert np.all(E[:, 0] <= tol.position_m) and np.all(E[:, 2] <= tol.speed_m_s), E[:, [0, 2]].max(axis=0)
    assert np.all(E[:, 3] <= tol.rate_deg_s), E[:, 3].max()
    assert np.all(np.abs(180.0 - E[:, 1]) <= tol.attitude_deg), E[:, 1].min()


def test_3dof_thr5_truth_errors_without_prediction_fails():
    """Thesis Fig. 6-13 / sect. 6.2.2: without the delay compensation the 3DOF MPC fails."""
    s = _mpc3(failed=(5,), seed=0, prediction=False).summary
    assert not s["completed"], s


def test_request_carries_the_filters_disturbance_to_the_ground_model():
    """TFR_SCHEDULE_REQUEST's extension fields: the satellite filter's estimate and sigma, packed to an
    unsigned MAVLink 2 frame and parsed back (float32), reach the ground station's MPC, which then
    models it (significant: 1.4e-4 / 1e-5 m/s^2 is 14 sigma); a request without a disturbance state
    (sigma 0, e.g. an older satellite or 6DOF) leaves the model without one."""
    from groundstation.daemon import GroundStation
    from protocol.mavlink import FrameEncoder, FrameParser
    from protocol.messages import ScheduleRequest
    from protocol.messages import Vehicle as WV

    def wire(m):
        good, bad = FrameParser(None).parse(FrameEncoder(1, 1, None).encode(m, 0.0))
        assert not bad
        return ScheduleRequest.from_message(good[0].msg)

    v = load_vehicle("3dof")
    x0 = np.array([0.1, 0.1, 0, 0, 0, 0.0])
    d = (1.4e-4, 1.3e-4, 0.0)
    req = wire(ScheduleRequest(0, 0, WV.THREEDOF, x0, np.zeros((2, 6)), 0, disturbance=d,
                               disturbance_sigma=1e-5).to_message())
    assert np.allclose(req.disturbance, d, rtol=1e-7) and req.disturbance_sigma == pytest.approx(1e-5, rel=1e-7)
    gs = GroundStation(v, maneuver(3)[1])
    assert gs.handle_request(req, 0.0) is not None
    assert np.allclose(gs.ctrl.disturbance, d[:2], rtol=1e-7)
    gs2 = GroundStation(v, maneuver(3)[1])
    gs2.handle_request(wire(ScheduleRequest(0, 0, WV.THREEDOF, x0, np.zeros((2, 6))).to_message()), 0.0)
    assert np.all(gs2.ctrl.disturbance == 0)


def test_twin_request_carries_its_filters_disturbance():
    """The Python twin (satellite_fw/emulated) on a coasting table with the slope: its TFR_SCHEDULE_REQUEST
    carries its filter's disturbance estimate and sigma (float32 on the wire)."""
    from satellite_fw.emulated.loop import Sample, SatelliteConfig, SatelliteLoop

    v = load_vehicle("3dof")
    plant = Plant(v, maneuver(3)[0], PlantConfig(seed=2, noise=True, truth_errors=True))
    loop = SatelliteLoop(v, SatelliteConfig(update_factor=2))
    m, reqs = plant.measure(), []
    for k in range(40):
        out = loop.step(k, float(k), Sample(m.position, m.attitude, m.rate, m.gyro, m.fix), 0)
        reqs += [(r, loop.est.disturbance, loop.est.disturbance_sigma) for r in out.messages
                 if r.get_type() == "TFR_SCHEDULE_REQUEST"]
        m = plant.step(np.zeros(v.n_thrusters)).measurement
    assert len(reqs) == 20
    last, d, sd = reqs[-1]
    assert np.linalg.norm(d) > 1e-4 and sd > 0  # the slope has been estimated
    assert list(last.disturbance) == [*d, 0.0] and last.disturbance_sigma == sd


def test_hil_firmware_sends_the_disturbance_and_the_ground_models_it(tmp_path):
    """The HIL loop with the C firmware, 3DOF realistic (noise, truth errors, slope), no failure, 50 s
    lockstep: the disturbance the ground's MPC modelled at the last solve (tfr/gs/solver in the
    timeline) is the plant's slope within 20 % (a ground that got none models 0; offline, the same
    case latches the estimate at 24 s and is within 5 % at 48 s)."""
    import json
    import os
    from dataclasses import replace

    from testbed.hil import scenario as scn
    from testbed.hil.orchestrator import FIRMWARE_BIN, run_hil

    assert os.access(FIRMWARE_BIN, os.X_OK), "the set-up builds the firmware"
    sc = replace(scn.load(scn.SCENARIO_DIR / "3dof_thr5.toml"), duration_s=50.0, failures=())
    assert sc.noise and sc.truth_errors
    run_hil(replace(sc, satellite=replace(sc.satellite, kind="firmware")), tmp_path)
    with open(tmp_path / "timeline.jsonl") as f:
        sol = [d for d in map(json.loads, f) if d.get("key") == "tfr/gs/solver"]
    d = np.array(sol[-1]["disturbance"])
    v = load_vehicle("3dof")
    a = _slope_accel(Plant(v, maneuver(3)[0], PlantConfig(seed=sc.seed, truth_errors=True)))
    assert np.linalg.norm(d - a) <= 0.2 * np.linalg.norm(a), (d, a)
