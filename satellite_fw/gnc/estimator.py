"""The satellite's state estimator: gyro samples and global fixes (CAN) -> full state estimate.

Translation: one linear Kalman filter per inertial axis with state z = [r, v] (the global fix
measures r only; velocity is estimated), augmented with a constant disturbance acceleration d,
z = [r, v, d], on a vehicle whose [truth] class has one (the 3DOF table slope: offset-free MPC
takes the estimate as a known force, groundstation.mpc.controller).

    Prediction over one period T with the thrust the satellite commanded:
    thruster i fires for tau_i at the start of the period with inertial
    acceleration a_i = F_peak / m * C(q)^T d_i (q = attitude at period start,
    failed thrusters excluded), then the body coasts:
        r+ = r + v T + d T^2 / 2 + sum_i a_i tau_i (T - tau_i / 2)
        v+ = v + d T + sum_i a_i tau_i
        d+ = d
    i.e. z+ = F z + b with F = [[1, T, T^2/2], [0, 1, T], [0, 0, 1]] ([[1, T], [0, 1]] without d);
    process noise: a white acceleration of spectral density s_a on (r, v),
    Q = s_a [[T^3/3, T^2/2], [T^2/2, T]], a random walk of d, Q_dd = s_d T, plus the commanded
    impulse's own uncertainty (thrust magnitude and direction spread
    s_t = sqrt(s_scale^2 + s_dir^2) of the vehicle's [truth] class, not its draw): with
    g_i = F_peak / m tau_i and h_i = g_i (T - tau_i / 2),  Q += s_t^2 sum_i [[h_i^2, h_i g_i], [h_i g_i, g_i^2]].
    Update with y = r_meas (when the period has a fix):  H = [1, 0(, 0)], R = sigma_r^2,
        K = P H^T / (H P H^T + R),  z = z + K (y - H z),  P = (I - K H) P.
    First fix: z = [y, 0(, 0)], P = diag(sigma_r^2, v0_sigma^2(, d0_sigma^2)).

Rotation: satellite_fw.gnc.attitude_filter (6DOF MEKF with gyro bias, 3DOF planar KF),
propagated through the period's gyro samples, updated with the fix.
Rate output: the mean of the period's gyro samples taken after the last valve closed
(torque-free coast, the rate is constant to first order), minus the bias estimate;
all samples when nothing fired.

Tuning is vehicle data: ``estimator_config(vehicle)`` (the C firmware's constants are
generated from it). The C port (satellite_fw/src/estimator.c) mirrors this file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from satellite_fw.gnc.attitude_filter import MEKF, PlanarAttitudeKF
from sim_plant.dynamics import body_to_inertial
from sim_plant.vehicle import Vehicle


@dataclass(frozen=True)
class EstimatorConfig:
    """sigma_r : position fix 1-sigma [m] (floor 0.1 mm = CAN resolution). accel_psd :
    white-acceleration spectral density [m^2/s^3]. v0_sigma : initial velocity 1-sigma [m/s].
    thrust_sigma : relative 1-sigma of a commanded impulse. sigma_att : attitude fix 1-sigma [rad].
    sigma_gyro : gyro white noise per sample [rad/s]. bias_walk : gyro bias random walk
    [rad/s/sqrt(s)]. bias0_sigma : initial bias 1-sigma [rad/s]. n_gyro : gyro samples per period.
    dist0_sigma : prior 1-sigma of the constant disturbance acceleration per axis [m/s^2] (0: no
    disturbance state). dist_walk : its random walk [m/s^2/sqrt(s)]."""

    sigma_r: float = 2e-3
    accel_psd: float = 1e-9
    v0_sigma: float = 0.01
    thrust_sigma: float = 0.0
    sigma_att: float = np.radians(1.0)
    sigma_gyro: float = np.radians(0.1)
    bias_walk: float = 1e-6
    bias0_sigma: float = np.radians(0.05)
    n_gyro: int = 1
    dist0_sigma: float = 0.0
    dist_walk: float = 0.0


def estimator_config(v: Vehicle) -> EstimatorConfig:
    """The filter's tuning from the vehicle's [sensors] and [truth] classes (floors keep the
    filter well conditioned when the metrology is noise-free).

    Disturbance state: on when the [truth] class has a table slope (3DOF), prior 1-sigma
    d0 = g sin(slope) per axis (the class's size, not the run's direction), random walk
    s_d = d0 / 10 per sqrt(100 s) (the slope is constant; the walk only keeps the gain from
    vanishing over a long hold). The white acceleration then only covers the unmodelled rest:
    s_a = 1e-9 m^2/s^3 (the 6DOF value).
    Without it (6DOF): an unmodelled constant acceleration a would bias a constant-velocity filter's
    position by about a / w^2, w = (s_a / sigma_r^2)^(1/4) its bandwidth (T = 1 s); s_a is chosen
    so that bias is sigma_r / 2: s_a = sigma_r^2 (2 a / sigma_r)^2, and at least 1e-9 m^2/s^3 (a = 0
    in 6DOF: no table)."""
    s, t = v.sensors, v.truth
    sigma_r = max(s.position_m, 1e-4)
    a_dist = 9.80665 * np.sin(t.table_slope_rad)
    thrust_sigma = float(np.hypot(t.thrust_scale_sigma, np.radians(t.direction_error_deg)))
    dist = a_dist > 0
    accel_psd = 1e-9 if dist else max(1e-9, sigma_r ** 2 * (2 * a_dist / sigma_r) ** 2)
    return EstimatorConfig(
        sigma_r=sigma_r, accel_psd=accel_psd, thrust_sigma=thrust_sigma,
        sigma_att=np.radians(max(s.attitude_deg, 0.05)), sigma_gyro=np.radians(max(s.rate_deg_s, 1e-3)),
        bias0_sigma=np.radians(max(s.gyro_bias_deg_s, 1e-3)), n_gyro=int(s.gyro_samples_per_period),
        dist0_sigma=float(a_dist), dist_walk=float(a_dist / 10 / np.sqrt(100.0)))


class TranslationKF:
    """Per-axis KF (axes share F, Q, R; P is 2x2 per axis, 3x3 with the disturbance state)."""

    def __init__(self, vehicle: Vehicle, cfg: EstimatorConfig | None = None):
        self.v = vehicle
        self.cfg = cfg or estimator_config(vehicle)
        self.n = 3 if vehicle.dof == 6 else 2
        self.dist = self.cfg.dist0_sigma > 0
        self.z = None  # (n, 2) [r, v] or (n, 3) [r, v, d] per axis
        T = vehicle.period
        s = self.cfg.accel_psd
        if self.dist:
            self.F = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
            self.Q = np.zeros((3, 3))
            self.Q[:2, :2] = s * np.array([[T ** 3 / 3, T ** 2 / 2], [T ** 2 / 2, T]])
            self.Q[2, 2] = self.cfg.dist_walk ** 2 * T
        else:
            self.F = np.array([[1.0, T], [0.0, 1.0]])
            self.Q = s * np.array([[T ** 3 / 3, T ** 2 / 2], [T ** 2 / 2, T]])
        self.P = None
        self.last_innovation: tuple[np.ndarray, float] | None = None
        self.last_gain: np.ndarray | None = None  # K of the last update (ns,), for the FDI's translation channel

    @property
    def disturbance(self) -> np.ndarray:
        """Estimated constant inertial disturbance acceleration d per axis [m/s^2] (zeros without
        the disturbance state or before the first fix)."""
        if self.z is None or not self.dist:
            return np.zeros(self.n)
        return self.z[:, 2].copy()

    @property
    def disturbance_sigma(self) -> float:
        """1-sigma of each axis's disturbance estimate [m/s^2] (sqrt P_dd; 0 without the state)."""
        return 0.0 if self.P is None or not self.dist else float(np.sqrt(self.P[2, 2]))

    def predict(self, on_times: np.ndarray, att, failed: np.ndarray) -> None:
        if self.z is None:
            return
        v, T = self.v, self.v.period
        tau = np.where(failed, 0.0, np.asarray(on_times, float))
        a = v.peak_thrust / v.mass * (body_to_inertial(att) @ v.directions.T)  # (n, n_thr)
        dv = a @ tau
        dr = a @ (tau * (T - tau / 2))
        b = [dr, dv, np.zeros(self.n)] if self.dist else [dr, dv]
        self.z = self.z @ self.F.T + np.stack(b, axis=1)
        g = v.peak_thrust / v.mass * tau
        h = g * (T - tau / 2)
        st2 = self.cfg.thrust_sigma ** 2
        self.P = self.F @ self.P @ self.F.T + self.Q
        self.P[:2, :2] += st2 * np.array([[h @ h, h @ g], [h @ g, g @ g]])

    def update(self, r_meas: np.ndarray) -> None:
        r = np.asarray(r_meas, float)[: self.n]
        ns = 3 if self.dist else 2
        if self.z is None:
            self.z = np.zeros((self.n, ns))
            self.z[:, 0] = r
            self.P = np.diag([self.cfg.sigma_r ** 2, self.cfg.v0_sigma ** 2, self.cfg.dist0_sigma ** 2][:ns])
            return
        R = self.cfg.sigma_r ** 2
        S = self.P[0, 0] + R
        K = self.P[:, 0] / S
        inn = r - self.z[:, 0]
        self.z = self.z + np.outer(inn, K)
        H = np.zeros(ns)
        H[0] = 1.0
        self.P = (np.eye(ns) - np.outer(K, H)) @ self.P
        self.last_innovation = (inn, S)
        self.last_gain = K.copy()


class Estimator:
    """Full state estimate x (13 or 6) from the period's gyro samples and global fix."""

    def __init__(self, vehicle: Vehicle, cfg: EstimatorConfig | None = None):
        self.v = vehicle
        self.cfg = cfg or estimator_config(vehicle)
        c = self.cfg
        self.kf = TranslationKF(vehicle, c)
        cls = MEKF if vehicle.dof == 6 else PlanarAttitudeKF
        self.att_kf = cls(c.sigma_gyro, c.bias_walk, c.sigma_att, c.bias0_sigma)
        self.rate = np.zeros(3 if vehicle.dof == 6 else 1)
        self.samples = 0
        self.pos_fresh = False  # this step's fix updated the translation filter (kf.last_innovation is new)
        self.compiled = True  # the MEKF's compiled propagation (False: the numpy steps; same bits)

    @property
    def disturbance(self) -> np.ndarray:
        """Constant inertial disturbance acceleration estimate [m/s^2] (TranslationKF.disturbance)."""
        return self.kf.disturbance

    @property
    def disturbance_sigma(self) -> float:
        """Its 1-sigma per axis [m/s^2] (TranslationKF.disturbance_sigma)."""
        return self.kf.disturbance_sigma

    @property
    def valid(self) -> bool:
        return self.samples > 0

    @property
    def att(self) -> np.ndarray:
        a = self.att_kf
        return a.q.copy() if self.v.dof == 6 else np.array([a.th])

    def step(self, on_times_prev: np.ndarray | None, failed: np.ndarray, pos, att, rate,
             gyro: np.ndarray | None = None, fix: bool = True) -> np.ndarray:
        """One period: predict with last period's on-times, propagate the attitude through the
        period's gyro samples ``gyro`` (N, 3 or 1) [rad/s] (None: ``rate`` as the one sample),
        update with the fix (pos, att) when ``fix``. Returns x."""
        v, a = self.v, self.att_kf
        six = v.dof == 6
        g = np.asarray(rate if gyro is None else gyro, float).reshape(-1, 3 if six else 1)
        q_m = np.asarray(att, float)
        if six and np.linalg.norm(q_m) <= 0.5:
            fix = False  # an all-zero attitude frame is invalid
        if not a.init:
            self.kf.update(pos)
            if six:
                a.start(q_m if fix else np.array([0, 0, 0, 1.0]), g[-1])
            else:
                a.start(float(q_m[0]), float(g[-1, 0]))
        else:
            if on_times_prev is not None:
                self.kf.predict(on_times_prev, self.att if six else self.att[0], failed)
            dt = v.period / g.shape[0]
            if six and self.compiled:
                a.propagate_all(g, dt)
            else:
                for w in g:
                    a.propagate(w if six else w[0], dt)
            if fix:
                self.kf.update(pos)
                a.update(q_m if six else q_m[0])
        self.pos_fresh = bool(fix) and self.kf.last_innovation is not None and self.samples > 0
        # rate: coast samples (after the last valve closed) minus the bias estimate
        n = g.shape[0]
        t_last = 0.0 if on_times_prev is None else float(np.max(np.where(failed, 0.0, on_times_prev), initial=0.0))
        j0 = min(n - 1, max(0, int(np.ceil(t_last / (v.period / n) - 1e-9)) - 1))
        self.rate = g[j0:].mean(axis=0) - (a.b if six else np.array([a.b]))
        self.samples += 1
        return self.x

    @property
    def x(self) -> np.ndarray:
        z = self.kf.z
        if self.v.dof == 6:
            return np.concatenate([z[:, 0], z[:, 1], self.att, self.rate])
        return np.array([z[0, 0], z[1, 0], z[0, 1], z[1, 1], self.att[0], self.rate[0]])
