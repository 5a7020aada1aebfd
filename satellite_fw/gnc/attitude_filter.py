"""Attitude filters on gyro samples and global attitude fixes (the on-board estimator's rotation part).

6DOF: multiplicative EKF (Lefferts, Markley, Shuster 1982). Estimate q^ (scalar-last,
inertial -> body, as sim_plant.dynamics) and gyro bias b^; error state
dx = [dtheta (body frame, q = dq(dtheta) (x) q^), db = b - b^], covariance P (6 x 6).

    gyro interval of length dt between samples w_a, w_b (trapezoid):
        w^ = (w_a + w_b) / 2 - b^,   q^+ = e(w^ dt) (x) q^,   e(phi) = [sin(|phi|/2) phi/|phi|, cos(|phi|/2)]
        Phi = [[C(e(w^ dt)), -dt I], [0, I]],   P+ = Phi P Phi^T + diag(s_w^2 dt^2 I, s_u^2 dt I)
    global fix q_m = dq(n) (x) q (n ~ N(0, s_att^2 I)):
        q_e = q_m (x) q^-1 (sign: q_e4 >= 0),  y = 2 vec(q_e)  (the innovation),  H = [I 0]
        S = H P H^T + s_att^2 I,  K = P H^T S^-1,  dx = K y
        q^ <- e(dtheta) (x) q^ (normalised),  b^ <- b^ + db,  P <- (I - K H) P (I - K H)^T + K R K^T (Joseph)

3DOF: the same filter in the plane: x = [theta, b], Phi = [[1, -dt], [0, 1]],
innovation y = wrap(theta_m - theta^) to (-pi, pi].

Each update keeps its innovation y and S (``last_innovation``) for fault detection.
The C port (satellite_fw/src/estimator.c) follows these steps operation by operation.
"""

from __future__ import annotations

import importlib.util

import numpy as np

if importlib.util.find_spec("satellite_fw.gnc._filtercore") is None:  # no silent fallback: unbuilt = set-up error
    raise ImportError("satellite_fw.gnc._filtercore is not built: run scripts/setup.sh "
                      "(pip install -e . compiles satellite_fw/gnc/_filtercore.c)")
from satellite_fw.gnc import _filtercore  # noqa: E402  (compiled by pip install -e . / scripts/setup.sh)
from sim_plant.dynamics import BLAS_FUSED, dcm, qconj, qmul  # noqa: E402


def rotvec_quat(phi: np.ndarray) -> np.ndarray:
    """e(phi): scalar-last quaternion of the rotation vector phi [rad]."""
    a = float(np.sqrt(phi @ phi))
    if a == 0.0:
        return np.array([0.0, 0.0, 0.0, 1.0])
    return np.concatenate([np.sin(a / 2) / a * phi, [np.cos(a / 2)]])


class MEKF:
    """6DOF attitude + gyro-bias MEKF. s_w : gyro white noise per sample [rad/s]; s_u : bias random
    walk [rad/s/sqrt(s)]; s_att : fix noise [rad]; s_b0 : initial bias 1-sigma [rad/s]."""

    def __init__(self, s_w: float, s_u: float, s_att: float, s_b0: float):
        self.s_w, self.s_u, self.s_att, self.s_b0 = s_w, s_u, s_att, s_b0
        self.q = np.array([0.0, 0.0, 0.0, 1.0])
        self.b = np.zeros(3)
        self.P = np.zeros((6, 6))
        self.w_prev: np.ndarray | None = None
        self.last_innovation: tuple[np.ndarray, np.ndarray] | None = None
        self.init = False

    def start(self, q_m: np.ndarray, w0: np.ndarray) -> None:
        self.q = q_m / np.linalg.norm(q_m)
        self.b = np.zeros(3)
        self.P = np.diag([self.s_att ** 2] * 3 + [self.s_b0 ** 2] * 3)
        self.w_prev = np.asarray(w0, float).copy()
        self.init = True

    def propagate(self, w_m: np.ndarray, dt: float) -> None:
        wh = 0.5 * (self.w_prev + w_m) - self.b
        dq = rotvec_quat(wh * dt)
        q = qmul(dq, self.q)
        self.q = q / np.linalg.norm(q)
        Phi = np.eye(6)
        Phi[0:3, 0:3] = dcm(dq)
        Phi[0:3, 3:6] = -dt * np.eye(3)
        Qd = np.diag([(self.s_w * dt) ** 2] * 3 + [self.s_u ** 2 * dt] * 3)
        self.P = Phi @ self.P @ Phi.T + Qd
        self.w_prev = np.asarray(w_m, float).copy()

    def propagate_all(self, W: np.ndarray, dt: float) -> None:
        """``propagate`` through the samples W (N, 3) [rad/s] in turn, in one call of the compiled
        kernel (satellite_fw/gnc/_filtercore.c: the same arithmetic, the same bits)."""
        q, P = self.q.copy(), np.array(self.P, float)
        w_prev = np.array(self.w_prev, float)
        Qd = np.diag([(self.s_w * dt) ** 2] * 3 + [self.s_u ** 2 * dt] * 3)
        _filtercore.mekf_propagate(q, P, w_prev, np.ascontiguousarray(W, float), np.ascontiguousarray(self.b, float),
                                   float(dt), Qd, BLAS_FUSED)
        self.q, self.P, self.w_prev = q, P, w_prev

    def update(self, q_m: np.ndarray) -> None:
        qe = qmul(q_m / np.linalg.norm(q_m), qconj(self.q))
        if qe[3] < 0:
            qe = -qe
        y = 2.0 * qe[:3]
        S = self.P[0:3, 0:3] + self.s_att ** 2 * np.eye(3)
        K = self.P[:, 0:3] @ np.linalg.inv(S)
        dx = K @ y
        q = qmul(rotvec_quat(dx[0:3]), self.q)
        self.q = q / np.linalg.norm(q)
        self.b = self.b + dx[3:6]
        IKH = np.eye(6)
        IKH[:, 0:3] -= K
        self.P = IKH @ self.P @ IKH.T + self.s_att ** 2 * (K @ K.T)
        self.last_innovation = (y, S)


class PlanarAttitudeKF:
    """3DOF attitude + gyro-bias KF: x = [theta, b] [rad, rad/s]; same parameters as MEKF."""

    def __init__(self, s_w: float, s_u: float, s_att: float, s_b0: float):
        self.s_w, self.s_u, self.s_att, self.s_b0 = s_w, s_u, s_att, s_b0
        self.th, self.b = 0.0, 0.0
        self.P = np.zeros((2, 2))
        self.w_prev = 0.0
        self.last_innovation: tuple[np.ndarray, np.ndarray] | None = None
        self.init = False

    def start(self, th_m: float, w0: float) -> None:
        self.th, self.b = float(th_m), 0.0
        self.P = np.diag([self.s_att ** 2, self.s_b0 ** 2])
        self.w_prev = float(w0)
        self.init = True

    def propagate(self, w_m: float, dt: float) -> None:
        self.th += (0.5 * (self.w_prev + float(w_m)) - self.b) * dt
        Phi = np.array([[1.0, -dt], [0.0, 1.0]])
        self.P = Phi @ self.P @ Phi.T + np.diag([(self.s_w * dt) ** 2, self.s_u ** 2 * dt])
        self.w_prev = float(w_m)

    def update(self, th_m: float) -> None:
        y = (float(th_m) - self.th + np.pi) % (2 * np.pi) - np.pi
        S = self.P[0, 0] + self.s_att ** 2
        K = self.P[:, 0] / S
        self.th += K[0] * y
        self.b += K[1] * y
        IKH = np.eye(2)
        IKH[:, 0] -= K
        self.P = IKH @ self.P @ IKH.T + self.s_att ** 2 * np.outer(K, K)
        self.last_innovation = (np.array([y]), np.array([[S]]))
