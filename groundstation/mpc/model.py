"""Prediction model of the MPC: error coordinates, least-squares residuals,
terminal constraints and their analytic Jacobians (thesis 4.4, 5.1).

Decision variables are the scaled pair controls z = U / u_max (U (p, m) row
major), so the box is [-1, 1] (or [-1, 0] / [0, 1] for a failed side).

    x_{j+1} = RK4^n_sub(x_j, u_j)                (groundstation.mpc.sensitivities.rollout_sens; with
                                                  windowed actuation the sub-steps follow
                                                  problem.substep_schedule)
    e_j     = err(x_j, x_ref)                    (6DOF: [dr, dv, vec(q_ref (x) q^-1), dw];
                                                  3DOF: [dr, dv, a(th_ref - th), dw] with
                                                  a = 2 sin(./2) (half angle) or sin(.))
    J(z)    = sum_{j=1..p} e_j^T Q e_j + sum_{j=0..p-1} u_j^T R u_j = |r(z)|^2,
    r       = [Q^1/2 e_1; ...; Q^1/2 e_p; R^1/2 u_0; ...; R^1/2 u_{p-1}]
    dr/dz   = [Q^1/2 E_j S_j u_max; R^1/2 u_max]  (E_j = d e / d x at x_j, S_j = d x_j / d U)
    c(z)    = T e_p (terminal selection T: all / velocity-only / none)

Second-order term (``Model.evaluate(..., hess=True)``), exact: 3DOF: theta is linear
in U, so d^2 e_j / dz^2 is cheap (groundstation.mpc.sensitivities.weighted_hessian3 for r, v;
a''(d_j) g_j g_j^T for the attitude error, g_j = d theta_j / dz, d = theta_ref - theta_j,
a'' = -sin d (sine) or -sin(d/2) / 2 (half angle); 0 for w). 6DOF: e is linear in x,
so sum_j W_j . d^2 e_j = d^2 sum_j (E^T W_j) . x_j (weighted_hessian6, one adjoint sweep).
"""

from __future__ import annotations

from enum import Enum

import numpy as np

from groundstation.mpc.sensitivities import rollout_sens, weighted_hessian3, weighted_hessian6
from sim_plant.dynamics import q_error_vec


class AttitudeError(Enum):
    """3DOF attitude error a(d), d = theta_ref - theta [rad]."""

    HALF_ANGLE = "half-angle"     # 2 sin(d/2): zero only at d = 0 (mod 2 pi)
    SINE = "sin"                  # sin(d): thesis 5.1, also zero at d = pi


def error(x: np.ndarray, x_ref: np.ndarray, att: AttitudeError) -> tuple[np.ndarray, np.ndarray]:
    """Error e (ne,) and its Jacobian d e / d x (ne, nx) at one state."""
    if x.shape[0] == 13:
        e = np.empty(12)
        e[0:6] = x[0:6] - x_ref[0:6]
        e[6:9] = q_error_vec(x[6:10], x_ref[6:10])
        e[9:12] = x[10:13] - x_ref[10:13]
        E = np.zeros((12, 13))
        E[0:6, 0:6] = np.eye(6)
        E[9:12, 10:13] = np.eye(3)
        # vec(q_e) = q4 qr_v - qr4 q_v + qr_v x q_v  (linear in q)
        qr = x_ref[6:10]
        E[6:9, 6:9] = -qr[3] * np.eye(3) + np.array([[0, -qr[2], qr[1]], [qr[2], 0, -qr[0]],
                                                     [-qr[1], qr[0], 0]])
        E[6:9, 9] = qr[0:3]
        return e, E
    d = x_ref[4] - x[4]
    e = x - x_ref
    E = np.eye(6)
    if att is AttitudeError.HALF_ANGLE:
        e[4], E[4, 4] = 2.0 * np.sin(0.5 * d), -np.cos(0.5 * d)
    else:
        e[4], E[4, 4] = np.sin(d), -np.cos(d)
    return e, E


def errors(X: np.ndarray, x_ref: np.ndarray, att: AttitudeError,
           E6: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Errors (k, ne) and Jacobians (k, ne, nx) at states X (k, nx), vectorised.
    E6: the (constant) 6DOF error Jacobian at x_ref if already known."""
    k = X.shape[0]
    if X.shape[1] == 13:
        # vec(q_e) = q4 qr_v - qr4 q_v + qr_v x q_v = E_q q  (linear in q)
        E1 = error(X[0], x_ref, att)[1] if E6 is None else E6
        e = X[:, 0:13] @ E1.T
        e[:, 0:6] -= x_ref[0:6]
        e[:, 9:12] -= x_ref[10:13]
        return e, np.broadcast_to(E1, (k, 12, 13))
    d = x_ref[4] - X[:, 4]
    e = X - x_ref
    E = np.broadcast_to(np.eye(6), (k, 6, 6)).copy()
    if att is AttitudeError.HALF_ANGLE:
        e[:, 4], E[:, 4, 4] = 2.0 * np.sin(0.5 * d), -np.cos(0.5 * d)
    else:
        e[:, 4], E[:, 4, 4] = np.sin(d), -np.cos(d)
    return e, E


def terminal_rows(nx: int, kind: str) -> np.ndarray:
    """Indices into e of the terminal equality constraints ("all", "velocity", "none")."""
    ne = 12 if nx == 13 else 6
    if kind == "all":
        return np.arange(ne)
    if kind == "velocity":
        return np.array([3, 4, 5, 9, 10, 11]) if nx == 13 else np.array([2, 3, 5])
    return np.zeros(0, dtype=int)


class Model:
    """Evaluates residuals and constraints of one MPC problem at scaled controls z.

    Built by ``MPCProblem.model(x0, x_ref)``; holds no mutable state besides
    the inputs and a cache of the last 6DOF forward pass (so that derivatives at
    a point just evaluated without them cost only the sensitivity part).
    """

    def __init__(self, params, h: float, n_sub: int, horizon: int, sqrtQ: np.ndarray,
                 sqrtR: np.ndarray, umax: float, rows: np.ndarray, att: AttitudeError,
                 x0: np.ndarray, x_ref: np.ndarray, normalize: bool = True, schedule=None,
                 u_offset: np.ndarray | None = None):
        """h [s], n_sub : RK4 sub-steps of one MPC step with the input held (averaged
        actuation); ``schedule`` (sequence of (h_i [s], scale_i)) replaces them when
        given (windowed actuation, problem.substep_schedule). ``u_offset`` (m,) [N]:
        constant pair forces added to every step's controls (a stuck-on thruster; its
        derivative with respect to the controls is 0, the cost weighs the controls only)."""
        self.params, self.h, self.n_sub, self.P = params, h, n_sub, horizon
        self.schedule = None if schedule is None else tuple(schedule)
        self.sqrtQ, self.sqrtR, self.umax, self.rows, self.att = sqrtQ, sqrtR, umax, rows, att
        self.x0, self.x_ref, self.normalize = x0, x_ref, normalize
        self.m = sqrtR.size
        self.u_offset = None if u_offset is None or not np.any(u_offset) else np.asarray(u_offset, float)
        # 6DOF: the error is linear in the state, its Jacobian depends on x_ref only
        self._E6 = error(x0, x_ref, att)[1] if x0.shape[0] == 13 else None
        self._Ju = np.diag(np.tile(sqrtR, horizon) * umax)      # d (R^1/2 u) / dz, constant
        self._fwd: dict = {}          # last 6DOF forward pass (rollout_sens cache)
        self._last: tuple = (None, None)   # (z bytes, (r, None, c, None, X)) of the last evaluate

    def rollout(self, z: np.ndarray, sens: bool, aux: dict | None = None):
        U = (self.umax * z).reshape(self.P, self.m)
        if self.u_offset is not None:
            U = U + self.u_offset
        return rollout_sens(self.x0, U, self.params, self.h, self.n_sub, self.normalize, sens,
                            schedule=self.schedule, aux=aux, cache=self._fwd)

    @property
    def has_hessian(self) -> bool:
        """Whether ``evaluate(..., hess=True)`` can return the exact second-order term."""
        return True

    def evaluate(self, z: np.ndarray, derivatives: bool, hess: bool = False):
        """(r, Jr, c, Jc, X): residuals, their Jacobian, terminal constraint, states.

        With ``hess`` (and derivatives) a sixth element: ``(e, second)``, the
        errors e (P, ne) and a function ``second(W)`` returning sum_j W_j . d^2 e_j / dz^2
        (N, N) for weights W (P, ne)."""
        key = z.tobytes()
        if not derivatives and self._last[0] == key:
            return self._last[1]          # the point just evaluated (MPCProblem.solve's final states)
        aux = {} if hess and derivatives and self.has_hessian else None
        X, S = self.rollout(z, derivatives, aux)
        if X.shape[1] == 6:
            # 3DOF: errors() without its (P, 6, 6) Jacobian, of which only d e_th / d th is used
            d = self.x_ref[4] - X[1:, 4]
            e = X[1:] - self.x_ref
            if self.att is AttitudeError.HALF_ANGLE:
                e[:, 4], dth = 2.0 * np.sin(0.5 * d), -np.cos(0.5 * d)
            else:
                e[:, 4], dth = np.sin(d), -np.cos(d)
        else:
            e, E = errors(X[1:], self.x_ref, self.att, self._E6)
        re = e * self.sqrtQ
        ru = (self.umax * z).reshape(self.P, self.m) * self.sqrtR
        r = np.concatenate([re.ravel(), ru.ravel()])
        c = e[-1, self.rows]
        self._last = (key, (r, None, c, None, X))
        if not derivatives:
            return r, None, c, None, X
        N = z.size
        if X.shape[1] == 6:
            # 3DOF: E = I except d e_th / d th (per step)
            dE = S[1:] * self.umax                       # (P, ne, N) d e_j / dz
            dE[:, 4] *= dth[:, None]
        else:
            dE = (E @ S[1:]) * self.umax
        Jr = np.empty((r.size, N))
        Jr[:re.size] = (dE * self.sqrtQ[:, None]).reshape(-1, N)
        Jr[re.size:] = self._Ju
        Jc = dE[-1, self.rows]
        if aux is None:
            return r, Jr, c, Jc, X
        um2 = self.umax * self.umax
        if X.shape[1] == 13:
            E6 = self._E6

            def second6(W: np.ndarray) -> np.ndarray:
                # e_j = E6 x_j + const (linear): sum_j W_j . d^2 e_j = d^2 sum_j (E6^T W_j) . x_j
                return um2 * weighted_hessian6(aux, W @ E6)

            return r, Jr, c, Jc, X, (e, second6)
        g = S[1:, 4]                                       # (P, N) d theta_j / dU
        d = self.x_ref[4] - X[1:, 4]
        a2 = -np.sin(d) if self.att is AttitudeError.SINE else -0.5 * np.sin(0.5 * d)

        def second(W: np.ndarray) -> np.ndarray:
            H = weighted_hessian3(aux, W[:, 0:2], W[:, 2:4])
            H += (g.T * (W[:, 4] * a2)) @ g
            return um2 * H

        return r, Jr, c, Jc, X, (e, second)
