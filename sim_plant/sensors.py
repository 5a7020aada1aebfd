"""Metrology model: rate-gyro samples within each period and global position/attitude fixes.

SPHERES (thesis 1.2) carries rate gyros and an ultrasound global metrology
(position to a few mm, attitude to 1-2 deg). The vehicle's ``[sensors]`` gives
the 1-sigma noise of one sample, the gyro bias spread and the two rates:

    gyro sample j of period k, at t_kj = k T + (j + 1) T / N  (j = 0..N-1):
        w_m = w(t_kj) + b + n_j,      n_j ~ N(0, sigma_w^2 I),  b ~ N(0, sigma_b^2 I) once per run
    global fix at the end of every ``fix_every_periods``-th period:
        r_m = r + n_r,  q_m = dq(dtheta) (x) q,  dtheta ~ N(0, sigma_att^2 I)  (3DOF: theta + n)

Velocity is not measured: the satellite estimates it (satellite_fw.gnc.estimator).
With ``enabled=False`` every sample is exact and the bias is zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_plant.dynamics import qmul, quat_from_axis_angle
from sim_plant.vehicle import Vehicle


@dataclass(frozen=True)
class Measurement:
    """The metrology of one period, at its end ``t`` [s].

    position [m] (inertial) and attitude (quaternion scalar-last, or [theta] rad) of the
    global fix (``fix`` False: no fix this period, the values repeat the last one);
    gyro (N, 3 or 1) [rad/s] body-rate samples at gyro_t (N,) [s]; rate = gyro[-1];
    seq: period sample counter.
    """

    t: float
    seq: int
    position: np.ndarray
    attitude: np.ndarray
    rate: np.ndarray
    gyro: np.ndarray | None = None
    gyro_t: np.ndarray | None = None
    fix: bool = True


class Sensors:
    """Noisy (or exact, ``enabled=False``) gyro samples and global fixes of the truth state."""

    def __init__(self, vehicle: Vehicle, rng: np.random.Generator, enabled: bool = True):
        self.v, self.rng, self.enabled, self.seq = vehicle, rng, enabled, 0
        s = vehicle.sensors
        self.k = 1.0 if enabled else 0.0
        nw = 3 if vehicle.dof == 6 else 1
        self.bias = self.k * np.radians(s.gyro_bias_deg_s) * rng.standard_normal(nw)
        self.n_gyro = int(s.gyro_samples_per_period)
        self._last_fix: tuple[np.ndarray, np.ndarray] | None = None

    def gyro_times(self, t0: float) -> np.ndarray:
        """Sample instants [s] of the period starting at t0."""
        T = self.v.period
        return t0 + T * np.arange(1, self.n_gyro + 1) / self.n_gyro

    def gyro(self, x: np.ndarray) -> np.ndarray:
        """One gyro sample of the state x [rad/s]: w + b + n."""
        w = x[10:13] if self.v.dof == 6 else x[5:6]
        return w + self.bias + self.k * np.radians(self.v.sensors.rate_deg_s) * self.rng.standard_normal(w.size)

    def _fix(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, k = self.v.sensors, self.k
        if self.v.dof == 6:
            pos, q = x[0:3].copy(), x[6:10].copy()
            dtheta = k * np.radians(s.attitude_deg) * self.rng.standard_normal(3)
            ang = np.linalg.norm(dtheta)
            att = qmul(quat_from_axis_angle(dtheta, ang), q) if ang > 0 else q
        else:
            pos, att = x[0:2].copy(), x[4:5].copy()
            att = att + k * np.radians(s.attitude_deg) * self.rng.standard_normal(1)
        pos = pos + k * s.position_m * self.rng.standard_normal(pos.size)
        return pos, att

    def measure(self, t: float, x: np.ndarray, gyro: np.ndarray | None = None,
                gyro_t: np.ndarray | None = None) -> Measurement:
        """The period's measurement at its end t with state x; ``gyro`` (N, nw) the samples
        taken during the period (None, e.g. before the first period: N samples of x's rate)."""
        if gyro is None:
            gyro = np.array([self.gyro(x) for _ in range(self.n_gyro)])
            gyro_t = np.full(self.n_gyro, float(t))
        fix = self.seq % int(self.v.sensors.fix_every_periods) == 0 or self._last_fix is None
        if fix:
            self._last_fix = self._fix(x)
        pos, att = (a.copy() for a in self._last_fix)
        self.seq += 1
        return Measurement(t, self.seq, pos, att, gyro[-1].copy(), gyro, gyro_t, fix)
