"""MPC controller with delay compensation and warm start (thesis 5.3, eq. 5.5).

Every c control periods (period k with k % c == 0) the controller

1. predicts the state N = ``delay_periods`` periods ahead with the controls
   already scheduled for k..k+N-1 (RK4 of the nominal model, one sub-step per
   period; skipped with ``prediction=False``: it then solves from x_k),
2. solves the MPC from that state, warm-started with the previous solution
   shifted by c periods (eq. 5.5, last step filled with zeros),
3. schedules the new controls from period k+N on (step j covers periods
   k+N+j*s .. k+N+(j+1)*s-1, s = step_periods), replacing what was there.

With N = 0 this is the thesis's 6DOF simulation (solve and apply at once).
``step`` returns per-thruster average forces [N] over period k: the schedule as
solved, unmasked (the solver's bounds keep a failed thruster at 0; the offline
loop's one safety mask counts any period where they did not).
"""

from __future__ import annotations

from dataclasses import astuple, dataclass

import numpy as np

from groundstation.mpc.blas import single_thread_blas
from groundstation.mpc.problem import Actuation, MPCProblem, MPCResult
from sim_plant.dynamics import f, normalize_attitude, rk4
from sim_plant.goal import Tolerances, errors


@dataclass(frozen=True)
class MPCControllerOptions:
    """delay_periods : processing delay N [periods]. prediction : delay
    compensation on. deadline_s : wall-clock budget per solve [s]; None = no
    deadline (offline runs stay deterministic; the SQP's iteration caps bound
    the work). The daemon sets it to what the link delay affords.
    near_goal_band : errors [m, deg, m/s, deg/s] of the (delay-predicted) state inside which
    the controller enters its hold mode: the near-goal terminal constraint
    (``near_goal_terminal``), with ``hold_Q`` and the position dead-band.
    near_goal_exit : errors [m, deg, m/s, deg/s] the state must leave before the hold mode is
    left again (hysteresis; None = the entry band). hold_Q : (ne,) state weights of the hold
    mode (None = the problem's Q). hold_deadband_m : half-width [m] of a box around the goal
    position inside which the hold does not pull the position (its reference is the predicted
    position clipped to the box, per axis); 0 = none. hold_max_iter : SQP iteration cap of the
    hold mode's solves (None = the problem's).
    disturbance : offset-free MPC: the constant inertial disturbance acceleration
    given by ``set_disturbance`` [m/s^2] (the on-board filter's estimate, e.g. of the
    3DOF table slope) enters the delay predictor and the prediction model as the
    known force f_ext = m a_d (RigidBodyParams.f_ext). False: the model has f_ext = 0
    whatever is given (the thesis's controller)."""

    delay_periods: int = 0
    prediction: bool = True
    deadline_s: float | None = None
    near_goal_band: tuple[float, float, float, float] | None = None
    disturbance: bool = False
    near_goal_terminal: str = "velocity"
    near_goal_exit: tuple[float, float, float, float] | None = None
    hold_Q: tuple[float, ...] | None = None
    hold_deadband_m: float = 0.0
    hold_max_iter: int | None = None


@dataclass
class SolveRecord:
    """One solve: period k it was started, the period its schedule starts,
    the predicted state it solved from, and the result (X = predicted states
    at the step ends, X[0] at the schedule start)."""

    k: int
    k_start: int
    x_start: np.ndarray
    result: MPCResult


class MPCController:
    """The MPC as a controller of the offline loop / daemon: ``step(k, t, x)``."""

    name = "mpc"

    def __init__(self, problem: MPCProblem, x_ref: np.ndarray, mask: np.ndarray | None = None,
                 options: MPCControllerOptions = MPCControllerOptions()):
        if options.delay_periods < 0:
            raise ValueError("delay_periods must be >= 0")
        self.problem, self.options = problem, options
        self.x_ref = problem._state(x_ref, "x_ref")
        v = problem.vehicle
        self.mask = np.zeros(v.n_thrusters, bool) if mask is None else np.asarray(mask, bool)
        self._schedule: dict[int, np.ndarray] = {}
        self._prev: np.ndarray | None = None
        self.records: list[SolveRecord] = []
        self.hold = False
        self._hold_carried = False  # in a hold begun before a mask change (carry_over)
        self._phase = 0  # solves at periods k with (k - _phase) % c == 0 (re-phased by take_over)
        self.variant: str | None = None          # set by make_mpc / the daemon (run summaries)
        self.max_iter: int | None = None         # set by make_mpc with an iteration cap (capped_iterations)
        self._h = problem.period
        self._dist = np.zeros(problem.params.f_ext.shape)   # a_d [m/s^2] in the model (options.disturbance)
        self._dist_problems: tuple | None = None            # (a_d bytes, problem, near problem)
        self._dist_on = False                                # the disturbance has been significant
        single_thread_blas()

    def carry_over(self, prev: MPCController) -> None:
        """This controller replaces ``prev`` in flight (a new mask): a hold ``prev`` was in goes on,
        left as soon as the state leaves the entry band (no hysteresis, solve_at), after which the
        approach re-plans with the mask and the next hold is an ordinary one."""
        self.hold = bool(prev.hold)
        self._hold_carried = bool(prev.hold or prev._hold_carried)

    def take_over(self, prev: MPCController, k: int) -> None:
        """The offline loop's in-flight re-plan at period k (a new mask), as the satellite has it
        (satellite_fw.emulated.loop ``_health_step``): the periods k..k+c-1 keep ``prev``'s schedule
        with the valves the new mask excludes closed (the request's committed on-times, from the
        satellite's buffer with its failed mask applied), this controller solves at k (the request
        sent at once) and every c periods from there on. No warm start from ``prev``: its plan is one
        for the old mask (measured, issue 13: thr 9 isolated at 13 s, noise and truth errors, delay 4,
        seeds 20..29, FDI: warm-started 64 s median, cold 45 s). Without it (before), the new
        controller had nothing scheduled until the solve at the next multiple of c plus the delay:
        the vehicle coasted for 7 periods at 61 mm/s (13..19 s) toward the goal."""
        v, c = self.problem.vehicle, self.problem.update_factor
        for kk in range(k, k + c):
            u = prev._schedule.get(kk)
            if u is not None:
                self._schedule[kk] = v.thrusters_to_pairs(np.where(self.mask, 0.0, v.pairs_to_thrusters(u)))
        self._phase = k % c

    def set_disturbance(self, accel, sigma: float) -> None:
        """The estimate of a constant inertial disturbance acceleration a_d [m/s^2] (2 or 3 values)
        and its 1-sigma per axis [m/s^2] (the on-board filter's sqrt P_dd). Used by the next solves
        (``options.disturbance``) once it has been significant: a_d^T a_d / sigma^2 above the
        chi-square threshold DIST_CHI2 (from then on; a latch, so the model does not switch back and
        forth). Before that, and for NaN, sigma <= 0 or a wrong shape, the model keeps f_ext = 0, so
        a run without a disturbance flies the thesis problem's arithmetic exactly."""
        a = np.asarray(accel, float).reshape(-1)
        if not (self.options.disturbance and a.shape == self._dist.shape and np.all(np.isfinite(a))
                and np.isfinite(sigma) and sigma > 0):
            return
        if not self._dist_on and float(a @ a) / sigma ** 2 > DIST_CHI2:
            self._dist_on = True
        if self._dist_on:
            self._dist = a.copy()

    @property
    def disturbance(self) -> np.ndarray:
        """a_d [m/s^2] the model uses now (zeros unless ``options.disturbance``)."""
        return self._dist.copy()

    def _problems(self) -> tuple[MPCProblem, MPCProblem | None]:
        """(problem, near-goal problem) with f_ext = m a_d; the originals while a_d = 0 (so that
        without a disturbance the arithmetic is the thesis problem's exactly)."""
        if not np.any(self._dist):
            return self.problem, None
        key = self._dist.tobytes()
        if self._dist_problems is None or self._dist_problems[0] != key:
            import dataclasses

            p = self.problem.params
            pr = dataclasses.replace(self.problem, params=dataclasses.replace(p, f_ext=p.mass * self._dist))
            self._dist_problems = (key, pr, None)
        return self._dist_problems[1], self._dist_problems[2]

    def _predict(self, k: int, x: np.ndarray, n: int) -> np.ndarray:
        """State n periods ahead with the scheduled pair controls (nominal model,
        the problem's actuation: ``period_schedule`` sub-steps (h_i [s], scale_i)
        per period, quaternion renormalised at each period end).

        The scheduled controls are first rounded to what the valves will fly
        (``flown``: the on-time quantum of the vehicle), so the predicted state is
        the one the satellite will reach, offline as in the HIL loop (where the
        satellite reports its committed on-times)."""
        pr = self._problems()[0]
        p, sched = pr.params, pr.period_schedule
        off = 0.0 if pr.u_offset is None else pr.u_offset  # stuck-on valves: open all period, not windowed
        for i in range(n):
            u = self.flown(self._schedule.get(k + i, np.zeros(pr.n_controls)))
            for h, sc in sched:
                x = rk4(f, 0.0, x, sc * u + off, p, h, 1, normalize=False)
            x = normalize_attitude(x)
        return x

    def flown(self, u: np.ndarray) -> np.ndarray:
        """Pair controls [N] as the valves fly them: u -> per-thruster on-times
        (Vehicle.on_times: clamp to the window, 1 ms quantum) -> average forces -> pairs.
        Idempotent on controls that are already on the grid."""
        v = self.problem.vehicle
        return v.thrusters_to_pairs(v.on_times(v.pairs_to_thrusters(u)) / v.period * v.peak_thrust)

    # ------------------------------------------------------------ public API (daemon)
    @property
    def warm_start(self) -> np.ndarray | None:
        """The last solution (p, m) pair controls [N] the next solve is warm-started
        from (shifted, eq. 5.5), or None (cold start). Settable (clipped to the
        bounds; a wrong shape is ignored) for the daemon's restart state file."""
        return None if self._prev is None else self._prev.copy()

    @warm_start.setter
    def warm_start(self, U) -> None:
        pr = self.problem
        if U is None:
            self._prev = None
            return
        U = np.asarray(U, float)
        if U.shape == (pr.horizon, pr.n_controls) and np.all(np.isfinite(U)):
            self._prev = np.clip(U, pr.lo, pr.hi)

    def solve_request(self, k: int, x_k: np.ndarray, committed: dict[int, np.ndarray]) -> SolveRecord:
        """Solve for a satellite request at period k (thesis 5.3).

        committed : {period: (m,) pair controls [N]} the satellite has scheduled
        and keeps executing (k..k+c-1); they replace whatever this controller had
        scheduled from k on and seed the delay prediction. Then predicts, solves
        (warm-started), schedules from k + delay_periods on and returns the record."""
        for kk in [kk for kk in self._schedule if kk >= k]:
            del self._schedule[kk]
        for kk, u in committed.items():
            self._schedule[int(kk)] = np.asarray(u, float).copy()
        return self.solve_at(k, x_k)

    def _warm_start(self) -> np.ndarray | None:
        if self._prev is None:
            return None
        pr = self.problem
        shift = max(1, int(round(pr.update_factor / pr.step_periods)))
        return np.vstack([self._prev[shift:], np.zeros((min(shift, pr.horizon), pr.n_controls))])

    def solve_at(self, k: int, x: np.ndarray) -> SolveRecord:
        o = self.options
        pr = self._problems()[0]
        N = o.delay_periods
        x = np.asarray(x, float)
        x0 = self._predict(k, x, N) if (o.prediction and N > 0) else x
        if o.near_goal_band is not None:
            # hold mode with hysteresis: entered inside near_goal_band, left only outside
            # near_goal_exit, so estimate noise at the band edge does not toggle the terminal
            # constraint (with all 12 components forced to 0 the MPC re-rotates through the
            # failed axis to null mm errors: measured, issue 13)
            # A hold carried over a mask change (carry_over) is left at the entry band: its
            # hysteresis assumes an approach planned with the mask, which ends on the side of the goal
            # the remaining thrusters can brake; a hold that lost a thruster in the band can sit beyond
            # the band for good where only a rotation removes the error (measured, issue 15: 6 cm,
            # between the 5 cm band and the 10 cm exit, for 180 s).
            exit_band = o.near_goal_band if o.near_goal_exit is None or self._hold_carried else o.near_goal_exit
            self.hold = self._inside(x0, o.near_goal_band) or (self.hold and self._inside(x0, exit_band))
            if self.hold:
                pr = self._near_problem()
            else:
                self._hold_carried = False
        else:
            self.hold = False
        ref = self.x_ref
        if self.hold and o.hold_deadband_m > 0:
            # position dead-band: r_ref = r_goal + clip(r - r_goal, -d, d) per axis, so position
            # errors below d (estimate noise, drift) are not chased; beyond d only the excess is
            n = 3 if pr.vehicle.dof == 6 else 2
            ref = ref.copy()
            ref[0:n] = self.x_ref[0:n] + np.clip(x0[0:n] - self.x_ref[0:n], -o.hold_deadband_m, o.hold_deadband_m)
        res = pr.solve(x0, ref, warm_start=self._warm_start(), deadline=o.deadline_s)
        self._prev = res.U
        k0 = k + N
        s = pr.step_periods
        for kk in [kk for kk in self._schedule if kk >= k0]:
            del self._schedule[kk]
        for j in range(pr.horizon):
            for i in range(s):
                self._schedule[k0 + j * s + i] = res.U[j].copy()
        rec = SolveRecord(k, k0, x0, res)
        self.records.append(rec)
        return rec

    def _near_problem(self) -> MPCProblem:
        """Inside ``near_goal_band`` (errors [m, deg, m/s, deg/s]): the same problem with
        the terminal equality on velocities and rates only (position and attitude
        are pulled by Q alone, no forced rotation to null mm errors)."""
        import dataclasses

        from groundstation.mpc.problem import TerminalKind

        pr, near = self._problems()
        if pr is not self.problem:
            if near is None:
                near = dataclasses.replace(pr, terminal=TerminalKind(self.options.near_goal_terminal),
                                           **self._hold_kw())
                self._dist_problems = (*self._dist_problems[:2], near)
            return near
        if getattr(self, "_near", None) is None:
            self._near = dataclasses.replace(self.problem, terminal=TerminalKind(self.options.near_goal_terminal),
                                             **self._hold_kw())
        return self._near

    def _hold_kw(self) -> dict:
        import dataclasses

        o = self.options
        kw = {} if o.hold_Q is None else {"Q": np.asarray(o.hold_Q, float)}
        if o.hold_max_iter is not None:
            kw["sqp"] = dataclasses.replace(self.problem.sqp, max_iter=min(self.problem.sqp.max_iter, o.hold_max_iter),
                                            aug_tries=max(self.problem.sqp.aug_tries, HOLD_AUG_TRIES))
        return kw

    def _inside(self, x: np.ndarray, band) -> bool:
        return all(e <= b for e, b in zip(errors(self.problem.vehicle.dof, x, self.x_ref), band, strict=True))

    def step(self, k: int, t: float, x: np.ndarray) -> np.ndarray:
        """Per-thruster average forces over period k [N] (x: state at the start of k)."""
        if (k - self._phase) % self.problem.update_factor == 0:
            self.solve_at(k, x)
        u = self._schedule.get(k, np.zeros(self.problem.n_controls))
        return self.problem.vehicle.pairs_to_thrusters(u)

    @property
    def predictions(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(t [s], X_pred) of every solve: the predicted states at the step ends,
        from the schedule start on (for the Fig. 6-13 overlay in testbed.plots)."""
        pr = self.problem
        out = []
        for r in self.records:
            t = (r.k_start + pr.step_periods * np.arange(pr.horizon + 1)) * pr.period
            out.append((t, r.result.X))
        return out

    def summary_extra(self) -> dict:
        """Run-summary fields (testbed/sim.py): the variant and the model's actuation."""
        out = {"mpc_variant": self.variant, "mpc_actuation": self.problem.actuation.value}
        if self.max_iter is not None:
            out["mpc_max_iter"] = self.max_iter
        return out

    def stats(self) -> dict:
        """Solver statistics of the run (SPEC 6a `solver` block)."""
        solved = self.records
        ms = np.array([r.result.wall_time * 1e3 for r in solved]) if solved else np.zeros(1)
        st: dict[str, int] = {}
        for r in self.records:
            st[r.result.status.value] = st.get(r.result.status.value, 0) + 1
        return {"solves": len(solved), "median_ms": round(_median(ms), 3),
                "p95_ms": round(_percentile(ms, 95), 3),
                "deadline_misses": st.get("deadline", 0), "statuses": st,
                "infeasible_solves": sum(r.result.violation > self.problem.feas_tol for r in solved),
                "iterations_median": _median([r.result.iterations for r in solved])
                if solved else 0.0}


def _median(values) -> float:
    """np.median's value ((a + b) / 2 of the middle pair when even) without its numpy.ma import
    (50 ms of a run's start-up; np.percentile imports it too)."""
    s = sorted(float(v) for v in values)
    h = len(s) // 2
    return s[h] if len(s) % 2 else (s[h - 1] + s[h]) / 2


def _percentile(values, q: float) -> float:
    """np.percentile's default (linear) estimate: sorted s, x = (n - 1) q / 100, s_i + (x - i)(s_i+1 - s_i)."""
    s = sorted(float(v) for v in values)
    x = (len(s) - 1) * q / 100.0
    i = min(int(x), len(s) - 1)
    return s[i] if i + 1 >= len(s) else s[i] + (x - i) * (s[i + 1] - s[i])


# Significance of a disturbance estimate before the MPC models it: chi-square with 2 degrees of
# freedom (the plane's two axes) at p = 1e-6, isf = -2 ln p = 27.6 (|a_d| > 5.3 sigma). The table
# slope of the 3DOF truth class (1.96e-4 m/s^2) passes it within ~10 s of coasting (the filter's
# sigma falls below 3e-5 m/s^2); noise-free runs without truth errors (|a_d| < 1 sigma, thrust-window
# model mismatch) never do.
DIST_CHI2 = -2.0 * np.log(1e-6)

# SPEC sect. 5 completion band [m, deg, m/s, deg/s], from the one definition in metrics.
COMPLETION_TOL = astuple(Tolerances())[:4]
MPC_VARIANTS = ("tuned", "thesis")


def variant_settings(vehicle, variant: str = "tuned") -> tuple[dict, dict]:
    """(MPCProblem.thesis overrides, MPCControllerOptions fields) of a variant.

    "thesis": the thesis's controller exactly (averaged actuation: the force u
    spread over the whole period), for the reproduction of ch. 6. "tuned"
    (default): the prediction model fires in the thrust window as the plant does
    (Actuation.WINDOWED). (A state lead of (T - w)/2 on the averaged model and a
    dead-band near the goal, thesis 7.3, were measured in the issue-5 closed
    loops and dropped: the windowed model makes the lead unnecessary, and
    coasting let residual rates drift the attitude out of the band.)
    inside the completion band (SPEC 5: 0.05 m, 5 deg, 0.005 m/s, 0.5 deg/s) the
    terminal equality is on velocities and rates only (``near_goal_band``): with
    all 12 components forced to 0 the MPC re-rotated to null mm position errors
    through the failed axis and kicked the rate past 0.5 deg/s (6DOF thr 9
    delay 4: 105 s -> 34 s in 150 s runs). 6DOF weights: ``TUNED_WEIGHTS_6DOF``
    (3DOF keeps Table 6.5). The same weights for every failure case.
    Offset-free: the on-board filter's disturbance estimate (3DOF table slope) enters the model
    as a known force once significant (``disturbance``, MPCController.set_disturbance).
    """
    if variant not in MPC_VARIANTS:
        raise ValueError(f"mpc_variant must be one of {MPC_VARIANTS}, got {variant!r}")
    if variant == "thesis":
        return {"actuation": Actuation.AVERAGED}, {"near_goal_band": None}
    pov = {"actuation": Actuation.WINDOWED, "feas_tol": TUNED_FEAS_TOL}
    if vehicle.dof == 6:
        pov.update(Q=TUNED_WEIGHTS_6DOF["Q"].copy(), R=TUNED_WEIGHTS_6DOF["R"].copy())
        return pov, {**HOLD_6DOF, "disturbance": True}
    return pov, {"near_goal_band": COMPLETION_TOL, "disturbance": True}


# Terminal residual [units of e: m, m/s, quaternion vector, rad/s] below which the tuned
# variant takes a solve as feasible and tries no restart (MPCProblem.feas_tol; the thesis
# variant and the benchmark keep 1e-6).  Far inside the completion band (SPEC 5), so the
# elastic best guess is as good as a feasible plan, and a restart from a random point,
# preferred for being feasible, can be a far worse plan: in a noisy 6DOF run (thr 9,
# --noise, t = 32 s) the warm solve ended at residual 2.1e-4 with J = 0.057; the restart
# that won had J = 131 (a 360 deg tumble beside the goal: q -> -q has a zero error vector
# part) with the solver of commit 10933d4, J = 0.85 and a 6 deg excursion with the later one.
TUNED_FEAS_TOL = 1e-3

# 6DOF weights of the "tuned" variant: Table 6.2 with velocity x 0.3, attitude x 3
# and R x 3e4.  With the thesis's R = 1 [1/N^2] the control term is negligible
# (R u_max^2 = 4e-4 per pair and step against Q_r |dr|^2 ~ 10 at the start), so the
# MPC is nearly time-optimal and spends 0.8 % of a tank in the first 5 s (all six
# pairs saturated); R = 3e4 makes R u_max^2 = 12 per pair and step, comparable to the
# initial position term, so the MPC trades time for propellant.  Chosen from a grid
# (R x {1e3, 3e3, 1e4, 3e4}, Q_r x {1, 3}, Q_v x {0.3, 1}, Q_att x {1, 3, 10},
# Q_w x {0.3, 1}) scored on seven 6DOF cases (thr 9 delay 0 / 4 / reverse /
# reverse delay 4, no failure, thr 1, thr 5), as the centre of a plateau where the
# neighbours (R x 2e4..5e4, Q_v x 0.2..0.5, Q_att x 2..5, Q_w x 0.6..1) all give
# 35-37 s / 1.50-1.53 % on thr 9 delay 0 (measured in issue 5; README numbers).
TUNED_WEIGHTS_6DOF = {
    "Q": np.array([10.0] * 3 + [300.0] * 3 + [30.0] * 3 + [100.0] * 3),
    "R": np.full(6, 3.0e4),
}


# 6DOF hold mode of the "tuned" variant (issue 13: noise and truth errors).  Measured with
# noise + truth errors, --estimator kf, thr 9, delay 4: with the terminal kind switched on the
# completion band itself the MPC toggled at the band edge (a predicted rate of 0.53 deg/s ->
# all 12 components forced to 0 -> a re-rotation at 1-2 deg/s through the failed axis -> out
# of the band again), and inside it Q_r = 10 against R = 3e4 gave a position loop of period
# ~100 s (LQR omega = (Q/(R m^2))^1/4 = 0.065 rad/s), so errors drifted to the 50 mm edge.
# So: enter the hold in the band with attitude and rate up to twice theirs (the all-components
# terminal near the goal, re-rotating to null attitude, was the slow end of the approach:
# median completion 59 s entering at the band, 52 s at this one, seeds 0-9, failure announced;
# entering at (2, 4, 2, 4) x the band gave 48 s but 46 s noise-free with delay 4, against
# 38 s here and 39 s before); leave it only beyond twice the band (hysteresis); in it
# Q_r x 10 (omega ~0.12 rad/s) and Q_w x 30 (planned rates stay well under the 0.5 deg/s
# limit; x 100 on Q_w with x 3 on Q_v and Q_att was worse, 177 s median over seeds 0-5), and a
# 10 mm position dead-band (fuel 1.87 -> 1.80 % at equal completion, seeds 0-5).
# SQP iteration cap of the 6DOF hold mode's solves. With a failed thruster some hold solves end at a
# nearly singular minimum (reduced Hessian eigenvalue -> 0: the one direction the five usable pairs
# reach only by rotating) and converge linearly: 300-1500 iterations to the 1e-9 tolerance. Measured
# on the 17 hold solves of thr 9, noise, truth errors, delay 4, seed 0 (t = 72..136 s) against each
# solve run to convergence: after 30 iterations the first step's controls, the ones flown before
# the next re-solve, differ by at most 0.9 mN (one solve; 0.22 mN the next largest), against the
# valves' on-time quantum of 0.1 mN (1 ms of 0.1 N per 1 s period) and a 20 mN bound; J within 1 %.
HOLD_MAX_ITER = 30

# The hold's exact-Hessian convexification: rho C^T C with rho up to 1e4 rho_0 (SQPOptions.aug_tries 5;
# the default 3 reaches 100 rho_0). Near the goal with a failed thruster the six terminal velocity rows
# are of very unequal strength (singular values 58, 56, 45, 1.0, 1.0, 0.19: one direction is reached
# only by rotating, then thrusting), and an exact Lagrangian Hessian with eigenvalue -160 needed rho ~
# 4e3 rho_0 while the reduced Hessian was positive definite (2.96). With 3 every such iteration fell
# back to Gauss-Newton, without the constraint curvature (multipliers ~270), and converged linearly:
# thr 9, noise, truth errors, delay 4, seed 0: 30 of 71 solves at the 100-iteration cap, 7.3 s CPU.
# With 5 most of them converge in 9-11 iterations. Only the hold's solves: outside it the arithmetic
# stays that of every recorded run (a 3e-6 change of one approach solve's cost flips the marginal
# on-board piecewise completion of scenarios/mpc_to_piecewise.toml, 232 s of its 300 s).
HOLD_AUG_TRIES = 5

# Not kept (46f3716, reverted): entering the hold at body rates up to 3 deg/s (6 x the band's) with
# Q_att x 3 in it. Thr 9 (FDI, noise + truth errors, delay 4, seeds 0..19) went 46.5 -> 45.0 s before
# the FDI's idle test and stayed at 47.0 s with it (19/20 -> 20/20), but every double at seed 0 (132
# runs, both maneuvers) fell from 57/66 sets handled to 49/66 (117 -> 108 runs completed).
HOLD_6DOF = {
    "near_goal_band": tuple(np.array(COMPLETION_TOL) * (1.0, 2.0, 1.0, 2.0)),
    "near_goal_exit": tuple(np.array(COMPLETION_TOL) * 2.0),
    "hold_Q": tuple(TUNED_WEIGHTS_6DOF["Q"] * np.array([10.0] * 3 + [1.0] * 6 + [30.0] * 3)),
    "hold_deadband_m": 0.01,
    "hold_max_iter": HOLD_MAX_ITER,
}


def make_mpc(vehicle, mask, x_ref, opts) -> MPCController:
    """CONTROLLERS factory for testbed/sim.py: the thesis NLP (Table 6.2 /
    6.5) with the SimOptions delay/prediction/attitude-error switches and the
    variant ``opts.mpc_variant`` (or ``opts.extra["mpc_variant"]``; default
    "tuned"), see ``variant_settings``; ``opts.extra["mpc_max_iter"]``: ``capped_iterations``."""
    from groundstation.mpc.model import AttitudeError

    extra = getattr(opts, "extra", None) or {}
    variant = getattr(opts, "mpc_variant", None) or extra.get("mpc_variant", "tuned")
    pov, cov = variant_settings(vehicle, variant)
    att = AttitudeError(getattr(opts, "attitude_error", "half-angle"))
    problem = MPCProblem.thesis(vehicle, mask, attitude_error=att, **pov)
    max_iter = extra.get("mpc_max_iter")  # in extra, so that campaign record ids stay what they were
    if max_iter is not None:
        problem = capped_iterations(problem, max_iter)
    ctrl = MPCController(problem, x_ref, mask, MPCControllerOptions(
        delay_periods=int(getattr(opts, "delay_periods", 0)), prediction=bool(getattr(opts, "prediction", True)),
        **cov))
    ctrl.variant = variant
    ctrl.max_iter = max_iter
    return ctrl


def capped_iterations(problem: MPCProblem, max_iter: int) -> MPCProblem:
    """The problem with at most ``max_iter`` SQP iterations per solve and no restarts: the
    real-time-iteration scheme (thesis 7.3, future work) at ``max_iter`` = 1, where each solve
    takes one SQP step from the shifted warm start (eq. 5.5) and the next solve continues
    from there; the last iterate is flown whether or not it has converged."""
    import dataclasses

    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise ValueError(f"mpc max iterations must be an integer >= 1, got {max_iter!r}")
    return dataclasses.replace(problem, restarts=0, sqp=dataclasses.replace(problem.sqp, max_iter=max_iter))
