"""Declarative MPC problem (thesis 4.4, Tables 6.2 and 6.5) and its ``solve``.

A problem is data (frozen dataclass, checked once in ``__post_init__``); the
solve is a verb returning an ``MPCResult``. Formulation: single shooting over
piecewise-constant bilateral pair controls, RK4 sub-steps, error coordinates,
quadratic cost, terminal equality e_p = 0 (all / velocity-only / none), box
bounds from the failure mask. See model.py for the equations and sqp.py for
the solver.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from enum import Enum
from functools import cached_property

import numpy as np

from groundstation.mpc.model import AttitudeError, Model, terminal_rows
from groundstation.mpc.sqp import Evaluation, HessianKind, SQPOptions, SQPStatus, sqp
from sim_plant.dynamics import RigidBodyParams, params_from_vehicle
from sim_plant.vehicle import Vehicle

_log = logging.getLogger(__name__)


class Actuation(Enum):
    """How a pair control u [N, average force over a control period] acts in the model."""

    AVERAGED = "averaged"    # force u over the whole period (thesis; mpc-benchmark.md)
    WINDOWED = "windowed"    # force u T / w in the thrust window [0, w], 0 in [w, T] (the plant)


# Sub-step schedule of one MPC step of s control periods (period T, window w):
#   averaged:  n x (h = s T / n, scale 1)                 x' = f(x, u)        on [0, s T]
#   windowed:  per period i = 0..s-1, with n_w = max(1, n // s) sub-steps per part,
#              n_w x (w / n_w, T / w)   then   n_w x ((T - w) / n_w, 0)
#              i.e. x' = f(x, (T/w) u) on [iT, iT + w],  x' = f(x, 0) on [iT + w, (i+1) T].
# Both deliver the impulse u T per period; the windowed one delivers it where the
# plant does (valves open at the start of the period, sim_plant/plant.py), so the
# state at every period boundary matches the plant when every on-time equals the
# window (|u| in {0, u_max}); a pair with 0 < |u| < u_max fires at peak thrust for
# u/u_peak T < w in the plant, the same impulse, centred up to (w - on)/2 earlier.
# Sensitivities: d(force)/du = scale_i, carried by rollout_sens per sub-step.
def substep_schedule(actuation: Actuation, period: float, window: float, step_periods: int,
                     substeps: int) -> tuple[tuple[float, float], ...] | None:
    """(h_i [s], input scale_i [-]) of the RK4 sub-steps of one MPC step; None for
    averaged actuation (rollout_sens then uses ``substeps`` equal sub-steps of the
    held input, the benchmark's arithmetic exactly)."""
    if actuation is Actuation.AVERAGED:
        return None
    n_w = max(1, substeps // step_periods)
    one = [(window / n_w, period / window)] * n_w
    if period - window > 1e-12:
        one += [((period - window) / n_w, 0.0)] * n_w
    return tuple(one * step_periods)


class TerminalKind(Enum):
    ALL = "all"              # e_p = 0 on every component (thesis choice)
    VELOCITY = "velocity"    # only velocities and rates
    NONE = "none"            # no terminal constraint


@dataclass(frozen=True, eq=False)
class MPCProblem:
    """One MPC problem, as data.

    Attributes
    ----------
    vehicle : the vehicle (thesis Table 6.1 / 6.4).
    params : nominal rigid-body parameters with pair inputs.
    period : control period T [s].
    update_factor : c, control periods between re-solves.
    horizon : p, prediction steps.
    step_periods : control periods per prediction step (step length = step_periods * T).
    substeps : RK4 sub-steps per prediction step.
    Q : (ne,) diagonal state-error weights (12 for 6DOF, 6 for 3DOF).
    R : (m,) diagonal pair-control weights [1/N^2].
    lo, hi : (m,) pair-control bounds [N] (from the failure mask).
    terminal : TerminalKind.
    attitude_error : 3DOF attitude error form (ignored for 6DOF).
    sqp : SQPOptions of the solver.
    restarts : if a solve ends with |terminal residual| > feas_tol (a local
        minimum of the infeasibility, e.g. B_ii from U = 0), retry from up to
        this many seeded pseudo-random points in the box while time remains,
        keeping the best (feasible first, then lowest cost).
    feas_tol : terminal residual regarded as feasible [units of e].
    actuation : Actuation of the prediction model (AVERAGED: thesis, benchmark;
        WINDOWED: the plant's start-of-period thrust window ``vehicle.window``).
    """

    vehicle: Vehicle
    params: RigidBodyParams
    period: float
    update_factor: int
    horizon: int
    step_periods: int
    substeps: int
    Q: np.ndarray
    R: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    terminal: TerminalKind = TerminalKind.ALL
    attitude_error: AttitudeError = AttitudeError.HALF_ANGLE
    sqp: SQPOptions = field(default_factory=SQPOptions)
    restarts: int = 8
    feas_tol: float = 1e-6
    actuation: Actuation = Actuation.AVERAGED
    u_offset: np.ndarray | None = None

    def __post_init__(self):
        v = self.vehicle
        ne = 12 if v.nx == 13 else 6
        m = v.n_pairs
        for name, a, k in (("Q", self.Q, ne), ("R", self.R, m), ("lo", self.lo, m), ("hi", self.hi, m)):
            a = np.asarray(a, dtype=float)
            if a.shape != (k,):
                raise ValueError(f"{name} must have shape ({k},) for {v.name}, got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} contains NaN or inf")
            object.__setattr__(self, name, a)
        if np.any(self.Q < 0) or np.any(self.R < 0):
            raise ValueError("Q and R must be non-negative")
        if np.any(self.lo > self.hi):
            raise ValueError("lo must not exceed hi")
        for name in ("update_factor", "horizon", "step_periods", "substeps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1")
        if self.period <= 0:
            raise ValueError("period must be > 0")
        object.__setattr__(self, "actuation", Actuation(self.actuation))
        if self.params.D.shape[1] != m:
            raise ValueError("params must use pair inputs (params_from_vehicle(vehicle))")
        if self.u_offset is not None:
            off = np.asarray(self.u_offset, dtype=float)
            if off.shape != (m,) or not np.all(np.isfinite(off)):
                raise ValueError(f"u_offset must be {m} finite pair forces [N], got {off.tolist()}")
            object.__setattr__(self, "u_offset", off)

    # ------------------------------------------------------------ factories
    @classmethod
    def thesis(cls, vehicle: Vehicle, mask: np.ndarray | None = None, **overrides) -> MPCProblem:
        """Thesis parameters: Table 6.2 (6DOF: c = 4, p = 5, 4 s steps, +-0.02 N) or
        Table 6.5 with the benchmark Q (3DOF: c = 2, p = 10, 2 s steps, +-0.04 N)."""
        lo, hi = vehicle.pair_bounds(mask)
        if vehicle.dof == 6:
            base = dict(update_factor=vehicle.update_factor, horizon=5, step_periods=4, substeps=4,
                        Q=np.array([10.0] * 3 + [1000.0] * 3 + [10.0] * 3 + [100.0] * 3), R=np.ones(6))
        else:
            base = dict(update_factor=vehicle.update_factor, horizon=10, step_periods=2, substeps=2,
                        Q=np.array([100.0, 100, 100, 100, 10, 1000]), R=np.array([1000.0, 1000, 500]))
        base.update(overrides)
        return cls(vehicle=vehicle, params=params_from_vehicle(vehicle), period=vehicle.period,
                   lo=lo, hi=hi, **base)

    # ------------------------------------------------------------ derived
    @property
    def step_length(self) -> float:
        """Prediction step [s]."""
        return self.step_periods * self.period

    @property
    def n_controls(self) -> int:
        return self.vehicle.n_pairs

    @cached_property
    def umax(self) -> float:
        """Scale of the decision variables [N]: z = U / umax."""
        return float(max(np.max(np.abs(self.lo)), np.max(np.abs(self.hi)), 1e-12))

    @cached_property
    def schedule(self) -> tuple[tuple[float, float], ...] | None:
        """Sub-step schedule of one prediction step (substep_schedule); None = averaged."""
        return substep_schedule(self.actuation, self.period, self.vehicle.window, self.step_periods,
                                self.substeps)

    @property
    def period_schedule(self) -> tuple[tuple[float, float], ...]:
        """Sub-step schedule (h_i [s], scale_i) of one control period (the delay
        predictor): averaged = one RK4 step of T, as the thesis's predictor."""
        if self.actuation is Actuation.AVERAGED:
            return ((self.period, 1.0),)
        return substep_schedule(self.actuation, self.period, self.vehicle.window, 1,
                                max(1, self.substeps // self.step_periods))

    @cached_property
    def _model_constants(self) -> tuple:
        """(sqrt Q, sqrt R, terminal rows) of ``model`` (the problem is immutable; read-only
        arrays, shared by every model of this problem)."""
        out = (np.sqrt(self.Q), np.sqrt(self.R), terminal_rows(self.vehicle.nx, self.terminal.value))
        for a in out:
            a.setflags(write=False)
        return out

    def model(self, x0: np.ndarray, x_ref: np.ndarray) -> Model:
        x0 = self._state(x0, "x0")
        x_ref = self._state(x_ref, "reference")
        sqrtQ, sqrtR, rows = self._model_constants
        return Model(self.params, self.step_length / self.substeps, self.substeps, self.horizon,
                     sqrtQ, sqrtR, self.umax, rows, self.attitude_error, x0, x_ref, schedule=self.schedule,
                     u_offset=self.u_offset)

    def _state(self, x, name) -> np.ndarray:
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (self.vehicle.nx,):
            raise ValueError(f"{name} must have shape ({self.vehicle.nx},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name} contains NaN or inf")
        return x

    def _rank(self, res, cw) -> tuple[int, float]:
        """Order of SQP results: feasible ones first by cost, then by residual."""
        feasible = res.violation / np.max(cw, initial=1.0) <= self.feas_tol
        return (0, res.f) if feasible else (1, res.violation)

    # ------------------------------------------------------------ the verb
    def solve(self, x0, reference, warm_start: np.ndarray | None = None,
              deadline: float | None = None, options: SQPOptions | None = None) -> MPCResult:
        """Solve from state ``x0`` towards ``reference`` (both (nx,)).

        warm_start : (p, m) pair controls [N] (e.g. the shifted previous
        solution, eq. 5.5) or None (U = 0). deadline : wall-clock budget [s]
        from now, or None. Returns the best iterate on any early stop; its
        controls are always inside [lo, hi].
        """
        t0 = time.perf_counter()
        mdl = self.model(x0, reference)
        P, m = self.horizon, self.n_controls
        s = self.umax
        zlo, zhi = np.tile(self.lo / s, P), np.tile(self.hi / s, P)
        if warm_start is None:
            z0 = np.zeros(P * m)
        else:
            w = np.asarray(warm_start, dtype=float)
            if w.shape != (P, m):
                raise ValueError(f"warm_start must have shape ({P}, {m}), got {w.shape}")
            bad = int(np.count_nonzero(~np.isfinite(w)))
            if bad:  # counted in the result and logged, then replaced by 0 (no thrust)
                _log.warning("warm start has %d non-finite entries of %d; replaced by 0", bad, w.size)
            z0 = (np.where(np.isfinite(w), w, 0.0) / s).ravel()
        cw = mdl.sqrtQ[mdl.rows]          # constraints scaled like the residuals

        opts = options or self.sqp
        exact = opts.hessian is HessianKind.EXACT and mdl.has_hessian
        W2 = 2.0 * mdl.sqrtQ ** 2

        def evaluate(z, der):
            out = mdl.evaluate(z, der, hess=exact)
            r, Jr, c, Jc = out[:4]
            if der:
                hess2 = None
                if exact:
                    e, second = out[5]

                    def hess2(lam_eq, lam_in, e=e, second=second):
                        # 2 sum r_i nabla^2 r_i + sum lam_k nabla^2 c_k, r = sqrtQ e, c = cw e_p[rows]
                        W = W2 * e
                        W[-1, mdl.rows] += lam_eq * cw
                        return second(W)
                return Evaluation(float(r @ r), 2.0 * Jr.T @ r, c * cw, Jc * cw[:, None], Jr=Jr, r=r,
                                  hess2=hess2)
            return Evaluation(float(r @ r), c_eq=c * cw)

        if deadline is not None:
            opts = SQPOptions(**{**opts.__dict__, "deadline": t0 + deadline})
        res = sqp(evaluate, z0, zlo, zhi, opts)
        its, qits = res.iterations, res.qp_iterations
        rng = None                        # seeded on first use (a Generator costs ~30 us a solve)
        ropts = None                      # the random restarts' options, built when one is needed
        # restart points: U = 0 first when the solve was warm-started (a shifted
        # warm start can sit in a poor basin; U = 0 is the thesis's cold start),
        # then seeded pseudo-random points in the box
        zero = np.clip(np.zeros(P * m), zlo, zhi)
        starts = [zero] if warm_start is not None and not np.array_equal(np.clip(z0, zlo, zhi), zero) else []
        for i in range(self.restarts):
            if self._rank(res, cw)[0] == 0:
                break
            if opts.deadline is not None and time.perf_counter() >= opts.deadline:
                break
            if i >= len(starts) and rng is None:
                rng = np.random.default_rng(12345)
                ropts = SQPOptions(**{**opts.__dict__, "max_iter": min(opts.max_iter, 40)})
            zs = starts[i] if i < len(starts) else rng.uniform(zlo, zhi)
            cand = sqp(evaluate, zs, zlo, zhi, ropts if i >= len(starts) else opts)
            its, qits = its + cand.iterations, qits + cand.qp_iterations
            if self._rank(cand, cw) < self._rank(res, cw):
                res = cand
        raw = (res.x * s).reshape(P, m)  # the solver's own output, before the clip below
        excess = float(max(np.max(np.tile(self.lo, (P, 1)) - raw, initial=0.0),
                            np.max(raw - np.tile(self.hi, (P, 1)), initial=0.0)))
        z = np.clip(res.x, zlo, zhi)
        U = np.clip((z * s).reshape(P, m), self.lo, self.hi)
        r, _, c, _, X = mdl.evaluate(z, False)
        return MPCResult(status=res.status, U=U, X=X, cost=float(r @ r),
                         violation=float(np.max(np.abs(c), initial=0.0)), iterations=its,
                         wall_time=time.perf_counter() - t0, terminal_residual=c, qp_iterations=qits,
                         warm_start_nonfinite=0 if warm_start is None else bad, bound_excess=excess)


@dataclass
class MPCResult:
    """Result of ``MPCProblem.solve``.

    status : SQPStatus. U : (p, m) pair controls [N], within bounds. X : (p+1, nx)
    predicted states at the step ends (X[0] = x0). cost : J. violation : max
    |terminal residual| [units of e]. iterations : SQP iterations. wall_time [s].
    """

    status: SQPStatus
    U: np.ndarray
    X: np.ndarray
    cost: float
    violation: float
    iterations: int
    wall_time: float
    terminal_residual: np.ndarray
    qp_iterations: int = 0
    warm_start_nonfinite: int = 0
    """Non-finite warm-start entries replaced by 0 (also logged as a warning)."""
    bound_excess: float = 0.0
    """Largest amount [N] by which the solver's raw controls left [lo, hi] before U was clipped
    (tests assert on it: U itself is always inside the bounds)."""


__all__ = ["MPCProblem", "MPCResult", "Actuation", "substep_schedule", "TerminalKind", "AttitudeError",
           "HessianKind", "SQPStatus"]
