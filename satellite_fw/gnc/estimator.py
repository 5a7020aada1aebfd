"""State estimation from the CAN sensor frames.

Translation: one linear Kalman filter per inertial axis with state
z = [r, v] (metrology measures r only; velocity is estimated).

    Prediction over one period T with the thrust the satellite commanded:
    thruster i fires for tau_i at the start of the period with inertial
    acceleration a_i = F_peak / m * C(q)^T d_i (q = attitude at period start,
    failed thrusters excluded), then the body coasts:
        r+ = r + v T + sum_i a_i tau_i (T - tau_i / 2)
        v+ = v + sum_i a_i tau_i
    i.e. z+ = F z + b with F = [[1, T], [0, 1]], and process noise of a white
    acceleration of spectral density s_a:  Q = s_a [[T^3/3, T^2/2], [T^2/2, T]].
    Update with y = r_meas:  H = [1, 0], R = sigma_r^2,
        K = P H^T / (H P H^T + R),  z = z + K (y - H z),  P = (I - K H) P.

Attitude and rate: the metrology attitude (renormalised quaternion, or theta)
and the gyro rate are used directly (mm / deg-level metrology, SPEC sect. 3);
the C firmware ports the same structure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_plant.dynamics import body_to_inertial
from sim_plant.vehicle import Vehicle


@dataclass(frozen=True)
class EstimatorConfig:
    """sigma_r : position noise 1-sigma [m] (floor 0.1 mm = CAN resolution).
    accel_psd : white-acceleration spectral density [m^2/s^3]. v0_sigma : initial
    velocity uncertainty [m/s]."""

    sigma_r: float = 1e-3
    accel_psd: float = 1e-9
    v0_sigma: float = 0.01


class TranslationKF:
    """Per-axis KF (axes share F, Q, R; P is 2x2 per axis)."""

    def __init__(self, vehicle: Vehicle, cfg: EstimatorConfig | None = None):
        self.v = vehicle
        self.cfg = cfg or EstimatorConfig(sigma_r=max(vehicle.sensors.position_m, 1e-4))
        self.n = 3 if vehicle.dof == 6 else 2
        self.z = None  # (n, 2): [r, v] per axis
        T = vehicle.period
        self.F = np.array([[1.0, T], [0.0, 1.0]])
        s = self.cfg.accel_psd
        self.Q = s * np.array([[T ** 3 / 3, T ** 2 / 2], [T ** 2 / 2, T]])
        self.P = None

    def predict(self, on_times: np.ndarray, att, failed: np.ndarray) -> None:
        if self.z is None:
            return
        v, T = self.v, self.v.period
        tau = np.where(failed, 0.0, np.asarray(on_times, float))
        a = v.peak_thrust / v.mass * (body_to_inertial(att) @ v.directions.T)  # (n, n_thr)
        dv = a @ tau
        dr = a @ (tau * (T - tau / 2))
        self.z = self.z @ self.F.T + np.stack([dr, dv], axis=1)
        self.P = self.F @ self.P @ self.F.T + self.Q

    def update(self, r_meas: np.ndarray) -> None:
        r = np.asarray(r_meas, float)[: self.n]
        if self.z is None:
            self.z = np.stack([r, np.zeros(self.n)], axis=1)
            self.P = np.diag([self.cfg.sigma_r ** 2, self.cfg.v0_sigma ** 2])
            return
        R = self.cfg.sigma_r ** 2
        S = self.P[0, 0] + R
        K = self.P[:, 0] / S
        self.z = self.z + np.outer(r - self.z[:, 0], K)
        self.P = (np.eye(2) - np.outer(K, [1.0, 0.0])) @ self.P


class Estimator:
    """Full state estimate x (13 or 6) from position, attitude and rate samples."""

    def __init__(self, vehicle: Vehicle, cfg: EstimatorConfig | None = None):
        self.v = vehicle
        self.kf = TranslationKF(vehicle, cfg)
        self.att = np.array([0, 0, 0, 1.0]) if vehicle.dof == 6 else np.zeros(1)
        self.rate = np.zeros(3 if vehicle.dof == 6 else 1)
        self.samples = 0

    @property
    def valid(self) -> bool:
        return self.samples > 0

    def step(self, on_times_prev: np.ndarray | None, failed: np.ndarray, pos, att, rate) -> np.ndarray:
        """One period: predict with last period's on-times, update with the new sample."""
        if on_times_prev is not None:
            self.kf.predict(on_times_prev, self.att if self.v.dof == 6 else self.att[0], failed)
        self.kf.update(pos)
        if self.v.dof == 6:
            q = np.asarray(att, float)
            n = np.linalg.norm(q)
            if n > 0.5:
                self.att = q / n
            self.rate = np.asarray(rate, float)[:3]
        else:
            self.att = np.asarray(att, float)[:1]
            self.rate = np.asarray(rate, float)[:1]
        self.samples += 1
        return self.x

    @property
    def x(self) -> np.ndarray:
        z = self.kf.z
        if self.v.dof == 6:
            return np.concatenate([z[:, 0], z[:, 1], self.att, self.rate])
        return np.array([z[0, 0], z[1, 0], z[0, 1], z[1, 1], self.att[0], self.rate[0]])
