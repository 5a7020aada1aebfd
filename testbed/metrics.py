"""Run metrics with the definitions of SPEC sect. 5.

Completed (settled) at t_c: from t_c to the end of the run, which must be at
least 20 s later, position error <= 0.05 m, attitude error <= 5 deg, speed
<= 0.005 m/s and rate <= 0.5 deg/s, checked on the truth state sampled at
every control period boundary. Completion time = t_c - t_start.
Fuel = propellant used as a percentage of one tank.
"""

from __future__ import annotations

import numpy as np

from sim_plant.dynamics import attitude_error_deg
from sim_plant.goal import Tolerances, errors

DEFAULT_TOLERANCES = Tolerances()


def completion_time(dof: int, t: np.ndarray, X: np.ndarray, x_ref: np.ndarray,
                    tol: Tolerances = DEFAULT_TOLERANCES) -> float | None:
    """Settling time [s from t[0]] of the sampled truth trajectory, or None."""
    ok = np.array([all(e <= lim for e, lim in zip(errors(dof, x, x_ref),
                                                  (tol.position_m, tol.attitude_deg, tol.speed_m_s,
                                                   tol.rate_deg_s), strict=True)) for x in X])
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    i = 0 if bad.size == 0 else bad[-1] + 1
    if t[-1] - t[i] < tol.hold_s:
        return None
    return float(t[i] - t[0])


def summary(vehicle, t: np.ndarray, X: np.ndarray, x_ref: np.ndarray, thrusters, controller: str,
            failed: list[int]) -> dict:
    """The run-summary fields of SPEC sect. 6a common to `sim` and `run`."""
    dof = vehicle.dof
    tc = completion_time(dof, t, X, x_ref)
    pe, ae, _, _ = errors(dof, X[-1], x_ref)
    rates = [errors(dof, x, x_ref)[3] for x in X]
    return {
        "completed": tc is not None,
        "completion_time_s": tc,
        "fuel_pct": 100.0 * thrusters.propellant_used / vehicle.tank_capacity,
        "final_position_error_m": pe,
        "final_attitude_error_deg": ae,
        "max_rate_deg_s": float(max(rates)),
        "thruster_on_time_s": [round(float(x), 6) for x in thrusters.on_time_total],
        "thruster_fire_count": [int(c) for c in thrusters.fire_count],
        "controller": controller,
        "failed": list(failed),
        "vehicle": vehicle.name,
    }


def estimate_rms(dof: int, t: np.ndarray, X: np.ndarray, Xe: np.ndarray, window_s: float = 30.0) -> dict:
    """RMS of the estimate against the truth over the last ``window_s`` of the run (SPEC 6a
    ``estimate_rms``): position [m] (norm of the error vector), attitude [deg] (rotation
    angle between the two attitudes), rate [deg/s] (norm). X, Xe: (n, nx) at the times t."""
    sel = t >= t[-1] - window_s - 1e-9
    X, Xe = np.asarray(X)[sel], np.asarray(Xe)[sel]
    if dof == 6:
        dp = np.linalg.norm(X[:, 0:3] - Xe[:, 0:3], axis=1)
        da = np.array([attitude_error_deg(a, b) for a, b in zip(Xe[:, 6:10], X[:, 6:10], strict=True)])
        dw = np.linalg.norm(X[:, 10:13] - Xe[:, 10:13], axis=1)
    else:
        dp = np.linalg.norm(X[:, 0:2] - Xe[:, 0:2], axis=1)
        da = np.array([attitude_error_deg(a[4:5], b[4:5]) for a, b in zip(Xe, X, strict=True)])
        dw = np.abs(X[:, 5] - Xe[:, 5])

    def rms(e):
        return float(np.sqrt(np.mean(np.square(e))))
    return {"position_m": rms(dp), "attitude_deg": rms(da), "rate_deg_s": float(np.degrees(rms(dw))),
            "window_s": window_s}
