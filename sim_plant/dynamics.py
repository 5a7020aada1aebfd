"""Equations of motion, once (thesis eqs 3.22 and 3.24), and RK4.

One signature for every use, as python-control's ``f(t, x, u, params)``: the
plant calls it with "truth" parameters and per-thruster forces, the MPC with
nominal parameters and bilateral pair controls. Only ``params`` differs.

6DOF state (13): x = [r (3) m, v (3) m/s, q (4) scalar-last, w (3) rad/s]
    rdot = v
    vdot = (1/m) C(q)^T D u + f_ext / m
    qdot = 0.5 Omega(w) q
    wdot = J^-1 (L u - w x (J w))
3DOF state (6): x = [x, y, vx, vy, theta, w]
    [vx, vy]dot = (1/m) R(theta) D u + f_ext / m,   thetadot = w,   wdot = L u / J

C(q) maps inertial to body components (thesis eq. 3.8), in the homogeneous
quadratic form so that it does not assume |q| = 1 inside RK4 stages:
    C = (q4^2 - |qv|^2) I + 2 qv qv^T - 2 q4 [qv x].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class RigidBodyParams:
    """Parameters of ``f``.

    mass : [kg]. inertia : principal moments (3,) or (1,) [kg m^2].
    D : body force per unit input (3 x m or 2 x m). L : torque per unit input
    (3 x m or 1 x m) [m]. f_ext : constant inertial disturbance force [N]
    (e.g. the 3DOF table slope).
    """

    mass: float
    inertia: np.ndarray
    D: np.ndarray
    L: np.ndarray
    f_ext: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def dof(self) -> int:
        return 6 if self.D.shape[0] == 3 else 3


def params_from_vehicle(vehicle, per_thruster: bool = False) -> RigidBodyParams:
    """Nominal parameters: pair inputs (MPC) or per-thruster inputs (plant)."""
    if per_thruster:
        D, L = vehicle.directions.T.copy(), vehicle.torques.T.copy()
    else:
        D, L = vehicle.D, vehicle.L
    return RigidBodyParams(vehicle.mass, np.array(vehicle.inertia, float), D, L,
                           np.zeros(3 if vehicle.dof == 6 else 2))


def blas_fused() -> int:
    """How numpy's BLAS sums small products, for compiled kernels that reproduce numpy's rounding
    (sim_plant/_plantcore.c, satellite_fw/gnc/_filtercore.c): bit 0 a transposed 3 x 3 matrix times
    a vector (dcm(q).T @ F), bit 1 a dot product of 3 or 4 values, bit 2 a 6 x 6 matrix product,
    bit 3 a 6 x 6 times a transposed 6 x 6; a bit is set when that product fuses its multiply-adds
    (acc = fma(a_k, b_k, acc) in k order, one rounding each; unset: acc + a_k b_k, two).
    Probe: 1 (-1) + (1 + 2^-27)(1 - 2^-27) = -2^-54 exactly; fused it comes out so, unfused 0."""
    e = 2.0 ** -27
    a, b = np.array([1.0, 1.0 + e, 0.0, 0.0]), np.array([-1.0, 1.0 - e, 0.0, 0.0])
    C = np.zeros((3, 3))  # laid out as dcm(q): C-ordered, used transposed; column 0 = (1, 1 + e, 0)
    C[:2, 0] = 1.0, 1.0 + e
    A, B = np.zeros((6, 6)), np.zeros((6, 6))
    A[0, :2] = 1.0, 1.0 + e
    B[:2, 0] = -1.0, 1.0 - e
    Bt = np.ascontiguousarray(B.T)
    probes = ((C.T @ b[:3])[0], a[:3] @ b[:3], (A @ B)[0, 0], (A @ Bt.T)[0, 0])
    bits = [float(v) != 0.0 for v in probes]
    bits[1] = bits[1] and float(a @ b) != 0.0
    return sum(int(v) << i for i, v in enumerate(bits))


BLAS_FUSED = blas_fused()


# ----------------------------------------------------------- attitude algebra
def skew(a) -> np.ndarray:
    """[a x] with [a x] b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def dcm(q) -> np.ndarray:
    """C(q): inertial -> body rotation matrix of a scalar-last quaternion (eq. 3.8)."""
    q1, q2, q3, q4 = q
    return np.array([
        [q4*q4 + q1*q1 - q2*q2 - q3*q3, 2*(q1*q2 + q4*q3), 2*(q1*q3 - q4*q2)],
        [2*(q1*q2 - q4*q3), q4*q4 - q1*q1 + q2*q2 - q3*q3, 2*(q2*q3 + q4*q1)],
        [2*(q1*q3 + q4*q2), 2*(q2*q3 - q4*q1), q4*q4 - q1*q1 - q2*q2 + q3*q3],
    ])


def rot2(theta: float) -> np.ndarray:
    """R(theta): body -> inertial in the plane (eq. 3.23)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def body_to_inertial(att) -> np.ndarray:
    """C(q)^T for a quaternion (4,), R(theta) for a scalar angle."""
    a = np.asarray(att, dtype=float)
    return dcm(a).T if a.size == 4 else rot2(float(a.reshape(-1)[0]))


def _cross3(a, b) -> np.ndarray:
    """a x b of two 3-vectors: np.cross's products and differences, without its per-call
    axis handling (a large share of a closed-loop run's attitude-error evaluations)."""
    a1, a2, a3 = a
    b1, b2, b3 = b
    return np.array([a2 * b3 - a3 * b2, a3 * b1 - a1 * b3, a1 * b2 - a2 * b1])


def qmul(a, b) -> np.ndarray:
    """Scalar-last product with C(a (x) b) = C(a) C(b):
    a (x) b = [a4 bv + b4 av - av x bv ; a4 b4 - av . bv]."""
    av, bv = np.asarray(a[:3]), np.asarray(b[:3])
    return np.concatenate([a[3] * bv + b[3] * av - _cross3(av, bv), [a[3] * b[3] - av @ bv]])


def qconj(q) -> np.ndarray:
    return np.array([-q[0], -q[1], -q[2], q[3]])


def q_error_vec(q, q_ref) -> np.ndarray:
    """Vector part of q_e = q_ref (x) q^-1 (mpc-benchmark.md sect. 1):
    vec(q_e) = q4 qr_v - qr4 q_v + qr_v x q_v."""
    return q[3] * q_ref[:3] - q_ref[3] * q[:3] + _cross3(q_ref[:3], q[:3])


def attitude_error_deg(att, att_ref) -> float:
    """Rotation angle between attitude and reference [deg], in [0, 180]."""
    a, r = np.asarray(att, float), np.asarray(att_ref, float)
    if a.size == 4:
        qe = qmul(r, qconj(a)) / (np.linalg.norm(a) * np.linalg.norm(r))
        return float(np.degrees(2.0 * np.arctan2(np.linalg.norm(qe[:3]), abs(qe[3]))))
    d = (float(r.reshape(-1)[0]) - float(a.reshape(-1)[0]) + np.pi) % (2 * np.pi) - np.pi
    return float(abs(np.degrees(d)))


def quat_from_axis_angle(axis, angle: float) -> np.ndarray:
    """Scalar-last quaternion of a rotation by ``angle`` [rad] about ``axis``."""
    ax = np.asarray(axis, float)
    ax = ax / np.linalg.norm(ax)
    return np.concatenate([np.sin(angle / 2) * ax, [np.cos(angle / 2)]])


def quat_to_euler_deg(q) -> np.ndarray:
    """Euler angles (roll, pitch, yaw) [deg], 3-2-1 sequence, of the body attitude."""
    C = dcm(q)
    roll = np.arctan2(C[1, 2], C[2, 2])
    pitch = -np.arcsin(np.clip(C[0, 2], -1.0, 1.0))
    yaw = np.arctan2(C[0, 1], C[0, 0])
    return np.degrees([roll, pitch, yaw])


# ------------------------------------------------------------ equations of motion
def f(t: float, x: np.ndarray, u: np.ndarray, p: RigidBodyParams) -> np.ndarray:
    """State derivative of the rigid body (6DOF if len(x) == 13, else 3DOF). ``t`` unused."""
    if x.shape[0] == 13:
        q, w = x[6:10], x[10:13]
        q1, q2, q3, q4 = q
        w1, w2, w3 = w
        Fb = p.D @ u
        vdot = dcm(q).T @ Fb / p.mass + p.f_ext / p.mass
        qdot = 0.5 * np.array([w3*q2 - w2*q3 + w1*q4,
                               -w3*q1 + w1*q3 + w2*q4,
                               w2*q1 - w1*q2 + w3*q4,
                               -w1*q1 - w2*q2 - w3*q3])
        J = p.inertia
        Jw = J * w
        wdot = (p.L @ u - _cross3(w, Jw)) / J        # np.cross was a quarter of a closed-loop run
        return np.concatenate([x[3:6], vdot, qdot, wdot])
    th = x[4]
    c, s = np.cos(th), np.sin(th)
    Fb = p.D @ u
    acc = np.array([c * Fb[0] - s * Fb[1], s * Fb[0] + c * Fb[1]]) / p.mass + p.f_ext / p.mass
    return np.array([x[2], x[3], acc[0], acc[1], x[5], (p.L @ u)[0] / p.inertia[0]])


def normalize_attitude(x: np.ndarray) -> np.ndarray:
    """Renormalise the quaternion of a 6DOF state (no-op for 3DOF)."""
    if x.shape[0] == 13:
        x = x.copy()
        x[6:10] /= np.linalg.norm(x[6:10])
    return x


def rk4(fun, t: float, x: np.ndarray, u: np.ndarray, p, h: float, n: int = 1,
        normalize: bool = True) -> np.ndarray:
    """``n`` classical RK4 sub-steps of length ``h`` [s] with constant ``u``.

    The quaternion is renormalised once at the end (``normalize``), as the
    MPC benchmark specifies (mpc-benchmark.md sect. 1).
    """
    for i in range(n):
        ti = t + i * h
        k1 = fun(ti, x, u, p)
        k2 = fun(ti + h / 2, x + h / 2 * k1, u, p)
        k3 = fun(ti + h / 2, x + h / 2 * k2, u, p)
        k4 = fun(ti + h, x + h * k3, u, p)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return normalize_attitude(x) if normalize else x


def rest_state(dof: int, position, attitude=None) -> np.ndarray:
    """A state at rest at ``position`` [m] with ``attitude`` (quaternion or theta [rad])."""
    pos = np.asarray(position, float)
    if dof == 6:
        q = np.array([0, 0, 0, 1.0]) if attitude is None else np.asarray(attitude, float)
        return np.concatenate([pos, np.zeros(3), q, np.zeros(3)])
    th = 0.0 if attitude is None else float(attitude)
    return np.array([pos[0], pos[1], 0.0, 0.0, th, 0.0])
