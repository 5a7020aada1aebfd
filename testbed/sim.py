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
    mpc_variant : MPC variant ("tuned" | "thesis"; None = "tuned" or extra["mpc_variant"]),
    groundstation.mpc.controller.variant_settings.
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

    def __post_init__(self):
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


ESTIMATORS = ("truth", "kf")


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
        plant.inject(ThrusterFailure(tid, start_time_s=opts.failure_time_s))
    # the mask the controller knows: the failed set once the failures have occurred
    told = opts.failure_time_s <= 0 or not opts.failed
    mask = failed_mask if told else v.mask([])
    ctrl = CONTROLLERS[opts.controller](v, mask, x_ref, opts)
    n = int(round(opts.duration_s / v.period))
    ts, X, U = [plant.t], [plant.x.copy()], []
    Xe = []
    masked = 0  # periods in which the safety mask zeroed a command to a known-failed thruster
    wall = time.perf_counter()
    x_est = plant.x.copy()
    kf = None
    if opts.estimator == "kf":
        from satellite_fw.gnc.estimator import Estimator  # the satellite's filter, not a copy

        kf = Estimator(v)
        m = plant.measure()
        x_est = kf.step(None, mask, m.position, m.attitude, m.rate, m.gyro, m.fix)
    for k in range(n):
        if not told and plant.t >= opts.failure_time_s - 1e-9:
            told, mask = True, failed_mask
            ctrl = CONTROLLERS[opts.controller](v, mask, x_ref, opts)
        Xe.append(np.asarray(x_est, float).copy())
        raw = np.asarray(ctrl.step(k, plant.t, x_est), float)
        # the one safety mask (a valve driver's): a thruster the controller knows failed is never
        # opened; counted when it has to act, so tests can assert on the controller's raw output
        forces = np.where(mask, 0.0, raw)
        masked += bool(np.any(raw[mask] != 0.0))
        res = plant.step(v.on_times(forces))
        U.append(raw)
        ts.append(res.t)
        X.append(res.truth)
        if kf is None:
            x_est = _estimate(v, res, opts)
        else:
            m = res.measurement
            x_est = kf.step(res.on_times, mask, m.position, m.attitude, m.rate, m.gyro, m.fix)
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


def _estimate(v: Vehicle, res, opts: SimOptions) -> np.ndarray:
    """State given to the controller: the truth, or with ``noise`` the truth
    with measured position/attitude/rate substituted (velocity kept from truth:
    the offline loop models a converged navigation filter; the HIL satellite
    runs a real Kalman filter)."""
    x = res.truth.copy()
    if not opts.noise:
        return x
    m = res.measurement
    if v.dof == 6:
        x[0:3], x[6:10], x[10:13] = m.position, m.attitude / np.linalg.norm(m.attitude), m.rate
    else:
        x[0:2], x[4], x[5] = m.position, m.attitude[0], m.rate[0]
    return x
