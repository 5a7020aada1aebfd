"""PD laws of thesis eqs 4.9-4.14, multi-rate as on SPHERES (ch. 6 baseline).

Translation (inertial frame, eqs 4.9-4.11):  f = -Kp (r - r_ref) - Kd (v - v_ref),
    Kp = wn^2 m I, Kd = 2 zeta wn m I  (position loop 0.5 Hz, wn 0.2 rad/s, zeta 0.7).
Attitude (body frame, eqs 4.12-4.14):  tau = -Kp e_q - Kd (w - w_ref),
    Kp = 2 wn^2 J, Kd = 2 zeta wn J  (attitude loop 1 Hz, wn 0.4 rad/s, zeta 0.7),
    e_q = vec(q (x) q_ref^-1) = -vec(q_ref (x) q^-1), the vector part of the
    error quaternion (eq. 3.10), signed so that a small rotation d [rad] about
    body axis a gives e_q = +d/2 a and tau = -wn^2 J d a. As in the thesis the
    scalar part's sign is not used (no shortest-path flip): past 180 deg the
    law keeps turning the long way, which matters only once a run tumbles.
3DOF: the planar analogue, Kp = wn^2 J on the angle error wrapped to (-pi, pi].

Multi-rate: each loop samples the state at its own rate and holds its
output (zero-order hold) in between; the position loop holds its *inertial*
force, which is rotated into the body frame with the current attitude every
control period. The summed body wrench goes to the allocator every period.
With a failure the held force and the freshly recomputed torque ask for
wrenches the thrusters cannot give together: the loops fight (Fig. 6-3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from satellite_fw.gnc.allocation import Allocation, Allocator
from sim_plant.dynamics import dcm, q_error_vec, rot2


@dataclass(frozen=True)
class PDGains:
    """Natural frequencies [rad/s], damping ratios [-] and loop periods [s] (thesis 6.1.1)."""

    wn_pos: float = 0.2
    zeta_pos: float = 0.7
    period_pos_s: float = 2.0
    wn_att: float = 0.4
    zeta_att: float = 0.7
    period_att_s: float = 1.0

    def __post_init__(self):
        for name in ("wn_pos", "zeta_pos", "period_pos_s", "wn_att", "zeta_att", "period_att_s"):
            val = getattr(self, name)
            if not np.isfinite(val) or val <= 0:
                raise ValueError(f"PD gain {name} must be finite and > 0, got {val}")


class PDController:
    """Multi-rate PD + an allocator. ``step(k, t, x)`` -> per-thruster forces [N].

    x_ref : reference state (same layout as x; its velocities and rates are
    the reference rates). After each step ``last`` holds the Allocation (the
    allocated wrench) and ``last_command`` the commanded body wrench.
    """

    def __init__(self, vehicle, allocator: Allocator, x_ref: np.ndarray, gains: PDGains | None = None,
                 name: str = "pd"):
        self.v, self.alloc, self.g, self.name = vehicle, allocator, gains or PDGains(), name
        self.x_ref = self._check_ref(x_ref)
        T = vehicle.period
        self._n_pos = max(1, round(self.g.period_pos_s / T))
        self._n_att = max(1, round(self.g.period_att_s / T))
        self._f_inertial: np.ndarray | None = None
        self._tau: np.ndarray | None = None
        self.last: Allocation | None = None
        self.last_command: np.ndarray | None = None

    def _check_ref(self, x_ref) -> np.ndarray:
        r = np.asarray(x_ref, float)
        if r.shape != (self.v.nx,) or not np.all(np.isfinite(r)):
            raise ValueError(f"reference state must be {self.v.nx} finite values, got shape {r.shape}")
        return r

    def set_reference(self, x_ref: np.ndarray, resample: bool = False) -> None:
        """New reference; ``resample`` makes both loops recompute at the next step."""
        self.x_ref = self._check_ref(x_ref)
        if resample:
            self._f_inertial = self._tau = None

    def force_inertial(self, x: np.ndarray) -> np.ndarray:
        """Eq. 4.9: inertial force [N]."""
        g, m, r = self.g, self.v.mass, self.x_ref
        n = 3 if self.v.dof == 6 else 2
        pos, vel = x[0:n], x[n:2 * n]
        return -(g.wn_pos ** 2 * m) * (pos - r[0:n]) - (2 * g.zeta_pos * g.wn_pos * m) * (vel - r[n:2 * n])

    def torque(self, x: np.ndarray) -> np.ndarray:
        """Eq. 4.12: body torque [N m]."""
        g, J, r = self.g, self.v.inertia, self.x_ref
        if self.v.dof == 6:
            e_q = -q_error_vec(x[6:10], r[6:10])
            return -(2 * g.wn_att ** 2 * J) * e_q - (2 * g.zeta_att * g.wn_att * J) * (x[10:13] - r[10:13])
        dth = (x[4] - r[4] + np.pi) % (2 * np.pi) - np.pi
        return np.array([-(g.wn_att ** 2 * J[0]) * dth - (2 * g.zeta_att * g.wn_att * J[0]) * (x[5] - r[5])])

    def sample_force(self, k: int, x: np.ndarray) -> np.ndarray:
        """The position loop's held inertial force [N] for period k (resampled on its own rate)."""
        if self._f_inertial is None or k % self._n_pos == 0:
            self._f_inertial = self.force_inertial(x)
        return self._f_inertial

    def wrench(self, k: int, t: float, x: np.ndarray) -> np.ndarray:
        """Body wrench [f_b; tau] for period k, each loop sampled at its own rate."""
        self.sample_force(k, x)
        if self._tau is None or k % self._n_att == 0:
            self._tau = self.torque(x)
        R = dcm(x[6:10]) if self.v.dof == 6 else rot2(x[4]).T  # inertial -> body
        return np.concatenate([R @ self._f_inertial, self._tau])

    def allocate(self, w_body: np.ndarray) -> np.ndarray:
        self.last_command = w_body
        self.last = self.alloc.allocate(w_body)
        return self.last.forces

    def step(self, k: int, t: float, x: np.ndarray) -> np.ndarray:
        return self.allocate(self.wrench(k, t, x))
