"""Control allocation: body wrench in, per-thruster average forces out (thesis 4.2).

One interface for every method (as PX4 separates effectiveness from
allocation): ``Allocator.allocate(wrench) -> Allocation``. The wrench is
[f_body; tau] [N, N m] (6 for 6DOF, 3 for 3DOF: fx, fy, tau_z). Per-thruster
forces are average forces over the period in [0, u_max] [N]; a thruster
marked failed in the allocator's mask always gets exactly 0.

The per-thruster effectiveness is B_t = [directions^T; torques^T]
(dof x n_thr), from sim_plant.vehicle. The thesis writes B(q) with an
inertial force row block (eq. 4.16); with a force weight that is a multiple
of I (as here) the body-frame problem has the same solution.

Methods (``ALLOCATORS`` maps a name to the class):

* ``mix``: precomputed mixing matrix, failure-unaware (SPHERES baseline, ch. 6);
* ``pinv``: redistributed pseudoinverse (4.2.1), <= n_thr passes;
* ``active-set``: min (B u - w)^T W (B u - w) s.t. 0 <= u <= u_max (4.2.2),
  solved by the project's primal active-set solver (control/active_set.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from satellite_fw.gnc.active_set import QPStatus, solve_bounded_lsq
from sim_plant.vehicle import Vehicle

#: Thesis 6.1.2 tuned weighting: 0.95 on each torque, 0.05 on each force.
TUNED_WEIGHTS_6DOF = (0.05, 0.05, 0.05, 0.95, 0.95, 0.95)

#: Pseudoinverse cutoff of the redistributed pseudoinverse: singular values <= PINV_RCOND * sigma_max
#: count as zero. Well above rounding (an exactly rank-deficient B_c has "zero" singular values of
#: ~1e-16 sigma_max, which numpy's default 1e-15 may or may not drop), far below any real direction.
PINV_RCOND = 1e-10


@dataclass(frozen=True)
class Allocation:
    """forces : per-thruster [N] in [0, u_max]; achieved : B_t @ forces, the allocated
    wrench [N, N m]; iterations : passes (pinv) or active-set iterations (0 for mix).
    raw : the method's forces clipped to [0, u_max] BEFORE the failure mask zeroes its
    thrusters (what the method itself commands a failed thruster; the mixing matrix does)."""

    forces: np.ndarray
    achieved: np.ndarray
    iterations: int = 0
    raw: np.ndarray | None = None


class Allocator:
    """Base: holds the vehicle, the (known) failure mask and u_max [N].

    Subclasses implement ``_solve(w) -> (forces, iterations)``; ``allocate``
    validates the wrench, enforces [0, u_max] and the mask, and reports the
    achieved wrench.
    """

    name = "base"

    def __init__(self, vehicle: Vehicle, mask: np.ndarray | None = None, umax: float | None = None):
        self.v = vehicle
        self.mask = np.zeros(vehicle.n_thrusters, bool) if mask is None else np.asarray(mask, bool)
        if self.mask.shape != (vehicle.n_thrusters,):
            raise ValueError(f"failure mask must have {vehicle.n_thrusters} entries, got {self.mask.shape}")
        self.umax = vehicle.u_pair_max if umax is None else float(umax)
        if not np.isfinite(self.umax) or self.umax <= 0:
            raise ValueError(f"u_max must be > 0 N, got {self.umax}")
        self.Bt = vehicle.B_thrusters()

    def allocate(self, wrench) -> Allocation:
        w = np.asarray(wrench, float)
        if w.shape != (self.Bt.shape[0],) or not np.all(np.isfinite(w)):
            raise ValueError(f"wrench must be {self.Bt.shape[0]} finite values, got {w}")
        u, iters = self._solve(w)
        u = np.clip(u, 0.0, self.umax)
        raw = u.copy()
        u[self.mask] = 0.0
        return Allocation(u, self.Bt @ u, iters, raw)

    def _solve(self, w: np.ndarray) -> tuple[np.ndarray, int]:  # pragma: no cover - interface
        raise NotImplementedError


class MixingAllocator(Allocator):
    """Precomputed mixing matrix (the SPHERES baseline, thesis ch. 6).

    Pair controls u_p = M w with M = pinv([D; L]) computed once, split into
    per-thruster forces by sign, each clipped to [0, u_max]. It does not
    know about failures: a failed thruster's share is simply lost (the mask
    only zeroes the command), which is why this baseline fails (Fig. 6-3).
    """

    name = "mix"

    def __init__(self, vehicle: Vehicle, mask=None, umax=None):
        super().__init__(vehicle, mask, umax)
        self.M = np.linalg.pinv(np.vstack([vehicle.D, vehicle.L]))

    def _solve(self, w):
        return self.v.pairs_to_thrusters(self.M @ w), 0


class RedistributedPinvAllocator(Allocator):
    """Redistributed pseudoinverse (thesis 4.2.1, eq. 4.19), failure-aware.

    Failed thrusters' columns of B are zeroed from the start. Then, with
    w_c = w - B u_sat and B_c = B with the columns of saturated thrusters zeroed:

        repeat:  u = pinv(B_c) w_c
                 every not-yet-saturated u_i outside [0, u_max] is clipped, stored
                 in u_sat, and its column zeroed
        until no new violation;   return u + u_sat

    Each pass fixes at least one more thruster, so there are at most n_thr
    passes (plus the final check). It may stop short of an attainable wrench
    (Bodson 2002), which the thesis blames for Fig. 6-4.
    """

    name = "pinv"

    def _solve(self, w):
        lo, hi = 0.0, self.umax
        fixed = self.mask.copy()
        u_sat = np.zeros(self.Bt.shape[1])
        Bc = self.Bt.copy()
        Bc[:, fixed] = 0.0
        wc = w.copy()
        tol = 1e-12 * self.umax
        for npass in range(1, self.Bt.shape[1] + 2):
            u = np.linalg.pinv(Bc, rcond=PINV_RCOND) @ wc
            viol = ~fixed & ((u < lo - tol) | (u > hi + tol))
            if not viol.any():
                u[fixed] = 0.0
                return u + u_sat, npass
            u_sat[viol] = np.clip(u[viol], lo, hi)
            fixed |= viol
            Bc[:, fixed] = 0.0
            wc = w - self.Bt @ u_sat
        return u_sat, npass  # pragma: no cover - every thruster fixed: loop ends above


class ActiveSetAllocator(Allocator):
    """Weighted least-squares allocation by the active-set method (thesis 4.2.2, eq. 4.20).

        min_u (B u - w)^T W (B u - w)   s.t.   0 <= u_i <= u_max,  u_i = 0 if failed

    solved as bounded least squares with A = W^(1/2) B, b = W^(1/2) w.

    weights : diagonal of W, one per wrench row (6DOF: fx fy fz tx ty tz);
    default W = I; ``TUNED_WEIGHTS_6DOF`` is the thesis's 0.95 torque / 0.05 force.
    """

    name = "active-set"

    def __init__(self, vehicle: Vehicle, mask=None, umax=None, weights=None):
        super().__init__(vehicle, mask, umax)
        nw = self.Bt.shape[0]
        wdiag = np.ones(nw) if weights is None else np.asarray(weights, float)
        if wdiag.shape != (nw,) or not np.all(np.isfinite(wdiag)) or np.any(wdiag <= 0):
            raise ValueError(f"weights must be {nw} positive values (diagonal of W), got {weights}")
        self.weights = wdiag
        self._sqrtw = np.sqrt(wdiag)
        self._A = self._sqrtw[:, None] * self.Bt
        self._hi = np.where(self.mask, 0.0, self.umax)
        self.last_status = QPStatus.OPTIMAL

    def _solve(self, w):
        res = solve_bounded_lsq(self._A, self._sqrtw * w, np.zeros_like(self._hi), self._hi)
        self.last_status = res.status
        return res.x, res.iterations


ALLOCATORS: dict[str, type[Allocator]] = {
    MixingAllocator.name: MixingAllocator,
    RedistributedPinvAllocator.name: RedistributedPinvAllocator,
    ActiveSetAllocator.name: ActiveSetAllocator,
}
