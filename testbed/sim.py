"""Offline closed loop (no network): plant <-> controller, one period at a time.

Each period k:  x_k (truth, or a noisy estimate with ``noise``)  ->
controller.step(k, t_k, x_k) -> per-thruster average forces [N] ->
Vehicle.on_times -> Plant.step -> x_{k+1}.

Controllers are registered by name in ``CONTROLLERS``: a factory
``(vehicle, mask, x_ref, options) -> controller`` where the controller has a
``name`` and ``step(k, t, x) -> forces``. The known failure mask given to the
controller equals the injected stuck-off set (a perfect health monitor),
as in the thesis. With ``failure_time_s`` > 0 the plant flies nominally until
then; the failures act in the plant from that instant (to the millisecond,
sim_plant.thrusters) and the controller is rebuilt with the mask at the first
period starting at or after it (the monitor reports at the next period).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from groundstation.mpc.controller import make_mpc
from satellite_fw.gnc import registry as baseline
from satellite_fw.gnc.estimator import Estimator
from satellite_fw.gnc.fdi import FDI, translation_inputs
from sim_plant.maneuvers import maneuver
from sim_plant.plant import Plant, PlantConfig
from sim_plant.thrusters import ThrusterFailure
from sim_plant.vehicle import Vehicle, load_vehicle
from testbed.metrics import estimate_rms, summary


@dataclass(frozen=True)
class SimOptions:
    """Options of one offline run (the `tfr-hil sim` flags).

    vehicle : "6dof" | "3dof". controller : a CONTROLLERS key. failed : 1-based
    ids of thrusters stuck off from ``failure_time_s`` [s sim] on (default 0: from
    the start). duration_s : run length [s].
    delay_periods : processing delay of the MPC [periods]. prediction : MPC
    delay compensation on. seed : RNG seed. noise / truth_errors : plant effects.
    attitude_error : 3DOF MPC attitude error form ("half-angle" | "sin").
    estimator : what the controller sees: "truth" (the truth state, or with
    ``noise`` the measured position/attitude/rate with the true velocity) or "kf"
    (the satellite's own Kalman filter, satellite_fw.gnc.estimator, on the
    plant's measurements: the information the HIL loop's controller has).
    failure_mode : mode of the injected failures (sim_plant.thrusters.FailureMode value).
    announce : the controller is told the stuck-off mask at the failure time (the oracle); False:
    only what the on-board FDI (satellite_fw.gnc.fdi) isolates reaches the controller.
    mpc_variant : MPC variant ("tuned" | "thesis"; None = "tuned" or extra["mpc_variant"]),
    groundstation.mpc.controller.variant_settings.
    engage_period : the period [-] at which the controller is built and first flown; before it the
    valves stay closed while the estimator and the FDI run (`tfr-hil run` with an on-board controller:
    2, the period at which the ground's commands reach the satellite over the link).
    can_frames : the satellite's inputs as `run` carries them over CAN (testbed.sim_wire): the
    measurement and the period's time at the resolution of their frames, the plant flying the
    decoded THR_CMD on-times while the estimator and the FDI use the satellite's own.
    """

    vehicle: str = "6dof"
    controller: str = "pd-mix"
    failed: tuple[int, ...] = ()
    maneuver: str = "representative"
    duration_s: float = 300.0
    delay_periods: int = 0
    prediction: bool = True
    seed: int = 0
    noise: bool = False
    truth_errors: bool = False
    attitude_error: str = "half-angle"
    extra: dict = field(default_factory=dict)
    mpc_variant: str | None = None
    estimator: str = "truth"
    failure_time_s: float = 0.0
    failure_mode: str = "stuck-off"
    announce: bool = True
    engage_period: int = 0
    can_frames: bool = False
    fdi_pulses: bool = True  # the FDI's test pulses go out (False: the FDI only listens; fdi_stats A/B)

    def __post_init__(self):
        if self.failure_mode not in FAILURE_MODES:
            raise ValueError(f"unknown failure mode {self.failure_mode!r}: choose one of {FAILURE_MODES}")
        object.__setattr__(self, "failure_time_s", float(self.failure_time_s))
        if not np.isfinite(self.failure_time_s) or self.failure_time_s < 0:
            raise ValueError(f"failure time must be a finite number of seconds >= 0, got {self.failure_time_s}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {self.estimator!r}: choose one of {ESTIMATORS}")
        if self.controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {self.controller!r}: choose one of {sorted(CONTROLLERS)}")
        if not np.isfinite(self.duration_s) or self.duration_s <= 0:
            raise ValueError(f"duration must be > 0 s, got {self.duration_s}")
        if self.mpc_variant not in (None, "tuned", "thesis"):
            raise ValueError(f"mpc variant must be 'tuned' or 'thesis', got {self.mpc_variant!r}")
        if self.delay_periods < 0:
            raise ValueError(f"delay periods must be >= 0, got {self.delay_periods}")
        if isinstance(self.engage_period, bool) or not isinstance(self.engage_period, int) \
                or self.engage_period < 0:
            raise ValueError(f"engage period must be an integer >= 0 [periods], got {self.engage_period!r}")


ESTIMATORS = ("truth", "kf")
FAILURE_MODES = ("stuck-off", "stuck-on")


ControllerFactory = Callable[[Vehicle, np.ndarray, np.ndarray, SimOptions], object]
CONTROLLERS: dict[str, ControllerFactory] = {
    "pd-mix": baseline.pd_mix,
    "pd-pinv": baseline.pd_pinv,
    "pd-active-set": baseline.pd_active_set,
    "pd-active-set-weighted": baseline.pd_active_set_weighted,
    "piecewise": baseline.piecewise,
    "mpc": make_mpc,
}


@dataclass
class SimResult:
    """Time series (t [s], truth X, the controller's raw forces U per period before the safety mask)
    and the summary."""

    t: np.ndarray
    X: np.ndarray
    U: np.ndarray
    x_ref: np.ndarray
    summary: dict
    controller: object = None


def run_sim(opts: SimOptions, progress: Callable[[int, int], None] | None = None) -> SimResult:
    v = load_vehicle(opts.vehicle)
    failed_mask = v.mask(list(opts.failed))
    x0, x_ref = maneuver(v.dof, opts.maneuver)
    plant = Plant(v, x0, PlantConfig(seed=opts.seed, noise=opts.noise, truth_errors=opts.truth_errors))
    for tid in opts.failed:
        plant.inject(ThrusterFailure(tid, mode=opts.failure_mode, start_time_s=opts.failure_time_s))
    if opts.failure_mode != "stuck-off":
        failed_mask = v.mask([])  # the oracle tells stuck-off masks only (stuck-on: not in the MPC yet)
    # the mask the controller knows: the failed set once the failures have occurred (oracle), or
    # what the FDI has isolated
    told = opts.failure_time_s <= 0 or not opts.failed or not opts.announce
    mask = failed_mask if told and opts.announce else v.mask([])
    n = int(round(opts.duration_s / v.period))
    ts, X, U = [plant.t], [plant.x.copy()], []
    Xe = []
    masked = 0  # periods in which the safety mask zeroed a command to a known-failed thruster
    wall = time.perf_counter()
    x_est = plant.x.copy()
    kf = None
    fdi, fdi_kf = FDI(v), Estimator(v)  # the satellite's FDI on its own filter's rate
    wire = None
    if opts.can_frames:
        from testbed.sim_wire import CanWire

        wire = CanWire(v)
    t_k = plant.t  # the period's start time as the satellite has it (PLANT_SYNC with can_frames)
    if opts.estimator == "kf":
        kf = fdi_kf
        m = plant.measure()
        if wire is not None:
            t_k, m = wire.sample(0, plant.t, m)
        x_est = kf.step(None, mask, m.position, m.attitude, m.rate, m.gyro, m.fix)
        fdi.update(t_k, None, mask, fdi_kf.rate, **translation_inputs(fdi_kf))
    # (with the truth estimator the FDI's filter starts on the first period's measurement: no extra
    # plant.measure(), so the noise stream is the one the runs before the FDI drew)
    first_cmd = {tid: None for tid in opts.failed}  # first commanded firing at/after injection [s]
    ctrl, stale = None, True  # the controller is built at engage_period, rebuilt when the mask changes
    for k in range(n):
        if not told and plant.t >= opts.failure_time_s - 1e-9:
            told, mask, stale = True, failed_mask, True
        if not opts.announce and np.any(fdi.stuck_off != mask):
            mask, stale = fdi.stuck_off.copy(), True  # the FDI's isolation reaches the controller
        if k >= opts.engage_period and stale:
            prev, ctrl, stale = ctrl, CONTROLLERS[opts.controller](v, mask, x_ref, opts), False
            if prev is not None and hasattr(ctrl, "carry_over"):
                ctrl.carry_over(prev)  # a mask change in flight (the MPC's hold goes on: carry_over)
            if prev is not None and hasattr(ctrl, "take_over"):
                ctrl.take_over(prev, k)  # the re-plan as on board: committed periods kept, solve at once
        Xe.append(np.asarray(x_est, float).copy())
        if ctrl is None:  # not engaged yet: valves closed
            raw = np.zeros(v.n_thrusters)
        else:
            if hasattr(ctrl, "set_disturbance"):
                # offset-free MPC: the on-board filter's disturbance estimate (the table slope), sent
                # with the state (with the truth estimator too: the satellite's filter always runs)
                ctrl.set_disturbance(fdi_kf.disturbance, fdi_kf.disturbance_sigma)
            raw = np.asarray(ctrl.step(k, t_k, x_est), float)
        # the one safety mask (a valve driver's): a thruster the controller knows failed is never
        # opened; counted when it has to act, so tests can assert on the controller's raw output
        forces = np.where(mask, 0.0, raw)
        masked += bool(np.any(raw[mask] != 0.0))
        on_sat = v.on_times(forces)
        if not opts.announce and opts.fdi_pulses:
            # the FDI test pulse when one is pending; none while the estimate is quiet (satellite_fw.gnc.fdi)
            on_sat = fdi.excite(t_k, on_sat, mask, _velocity(v, x_est))
        res = plant.step(on_sat if wire is None else wire.on_times(k, t_k, on_sat))
        # the on-times the satellite's estimator and FDI use: its own with can_frames (as on board),
        # else the plant's
        on_est = res.on_times if wire is None else on_sat
        for tid in first_cmd:
            if first_cmd[tid] is None and res.t - v.period >= opts.failure_time_s - 1e-9 \
                    and res.on_times[tid - 1] > 0:
                first_cmd[tid] = res.t - v.period
        U.append(raw)
        ts.append(res.t)
        X.append(res.truth)
        m = res.measurement
        t_k = res.t
        if wire is not None:
            t_k, m = wire.sample(k + 1, res.t, m)
        if kf is None:
            x_est = _estimate(v, res, m, opts)
            first = not fdi_kf.valid
            fdi_kf.step(None if first else on_est, mask, m.position, m.attitude, m.rate, m.gyro, m.fix)
        else:
            first = False
            x_est = kf.step(on_est, mask, m.position, m.attitude, m.rate, m.gyro, m.fix)
        fdi.update(t_k, None if first else on_est, mask, fdi_kf.rate, **translation_inputs(fdi_kf))
        if progress:
            progress(k + 1, n)
    wall = time.perf_counter() - wall
    Xe.append(np.asarray(x_est, float).copy())
    t, X = np.array(ts), np.array(X)
    s = summary(v, t, X, x_ref, plant.thrusters, opts.controller, list(opts.failed))
    s.update({"maneuver": opts.maneuver, "duration_s": opts.duration_s, "delay_periods": opts.delay_periods,
              "prediction": opts.prediction, "seed": opts.seed, "estimator": opts.estimator,
              "failure_time_s": opts.failure_time_s, "safety_mask_acted": masked,
              "noise": opts.noise, "truth_errors": opts.truth_errors,
              "failure_mode": opts.failure_mode, "announced": opts.announce,
              "engage_period": opts.engage_period, "can_frames": opts.can_frames,
              "fdi": fdi_summary(fdi, opts, first_cmd),
              "estimate_rms": estimate_rms(v.dof, t, X, np.array(Xe)),
              "wall_time_s": round(wall, 3),
              "real_time_factor": round(opts.duration_s / wall, 1) if wall > 0 else None})
    stats = getattr(ctrl, "stats", None)
    if callable(stats):
        s["solver"] = stats()
    extra = getattr(ctrl, "summary_extra", None)  # e.g. the piecewise plan (issue 4)
    if callable(extra):
        s.update(extra())
    return SimResult(t, X, np.array(U), x_ref, s, ctrl)


def _velocity(v: Vehicle, x: np.ndarray) -> np.ndarray:
    """The velocity [m/s] of a state (6DOF x[3:6], 3DOF x[2:4])."""
    nf = 3 if v.dof == 6 else 2
    return np.asarray(x, float)[nf:2 * nf]


def fdi_summary(fdi: FDI, opts: SimOptions, first_cmd: dict) -> dict:
    """The run summary's ``fdi`` of an offline run (fdi_events_summary on the FDI's record)."""
    s = fdi_events_summary([(tid, opts.failure_mode, opts.failure_time_s) for tid in opts.failed],
                           fdi.alarms, [{"thruster": i.thruster, "mode": i.mode, "t_s": i.t,
                                         "onset_s": i.onset_s, "margin": i.margin} for i in fdi.isolations],
                           first_cmd, fdi.held)
    return {**s, "pulses": len(fdi.pulses)}  # the FDI's test pulses (satellite_fw.gnc.fdi excite)


def first_commanded(t: np.ndarray, on_times: np.ndarray, failures: list[tuple[int, str, float]]) -> dict:
    """Per failed thruster, the start [s sim] of its first commanded firing at or after its injection
    (``on_times[j]`` [s]: the period starting at ``t[j]``); None if it never fired."""
    out = {}
    for tid, _, t_f in failures:
        j = np.flatnonzero((t[:len(on_times)] >= t_f - 1e-9) & (on_times[:, tid - 1] > 0))
        out[tid] = float(t[j[0]]) if j.size else None
    return out


def fdi_events_summary(failures: list[tuple[int, str, float]], alarms: list[float], isolations: list[dict],
                       first_cmd: dict, held: int | None) -> dict:
    """The run summary's ``fdi`` (SPEC 6b) from injected ``failures`` (thruster, mode, injected [s]),
    the FDI's alarm times [s], its ``isolations`` ({thruster, mode, t_s, onset_s, margin}) and the first
    commanded firing per failed thruster: one event per injected failure (``detected_s``: the first
    alarm at or after the injection; ``isolated_s`` / ``isolated_as``: the first isolation naming the
    thruster; ``first_commanded_s``), ``false_alarms`` (alarms before the first injection, or in a run
    without failures, plus isolations naming a thruster that was not failed) and ``missed`` (failures
    not isolated in their mode by the end of the run)."""
    failed = {tid for tid, _, _ in failures}
    t_first = min((t_f for _, _, t_f in failures), default=None)
    events = []
    for tid, mode, t_f in failures:
        det = next((a for a in alarms if a >= t_f - 1e-9), None)
        iso = next((i for i in isolations if i["thruster"] == tid), None)
        events.append({"thruster": tid, "mode": mode, "injected_s": t_f,
                       "first_commanded_s": first_cmd.get(tid), "detected_s": det,
                       "isolated_s": None if iso is None else iso["t_s"],
                       "isolated_as": None if iso is None else iso["mode"]})
    early = [a for a in alarms if t_first is None or a < t_first - 1e-9]
    wrong = [i for i in isolations if i["thruster"] not in failed]
    wrong = [i for i in wrong if i["t_s"] not in early]  # an isolation without an alarm is its own detection
    return {"events": events, "false_alarms": len(early) + len(wrong),
            "missed": sum(e["isolated_as"] != e["mode"] for e in events), "held_periods": held,
            "isolations": [{**i, "margin": round(i["margin"], 1)} for i in isolations]}


def _estimate(v: Vehicle, res, m, opts: SimOptions) -> np.ndarray:
    """State given to the controller: the truth, or with ``noise`` the truth
    with measured position/attitude/rate substituted (velocity kept from truth:
    the offline loop models a converged navigation filter; the HIL satellite
    runs a real Kalman filter). m: the period's measurement (res.measurement, or as CAN carries it)."""
    x = res.truth.copy()
    if not opts.noise:
        return x
    if v.dof == 6:
        x[0:3], x[6:10], x[10:13] = m.position, m.attitude / np.linalg.norm(m.attitude), m.rate
    else:
        x[0:2], x[4], x[5] = m.position, m.attitude[0], m.rate[0]
    return x
