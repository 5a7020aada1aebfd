"""On-board fault detection and isolation (FDI) of the thrusters: Python reference.

Inputs per control period k (what the satellite already has): the on-times it commanded
tau_k [s] per thruster, the vehicle's influence coefficients (torque per newton l_i [m], peak
thrust F [N], inertia J [kg m^2]) and the estimator's body rate omega_k [rad/s] (the mean of
the coast gyro samples after the last valve closed, minus the bias estimate; see
satellite_fw.gnc.estimator). The residual is the measured minus the predicted rate change:

    r_k = (omega_{k+1} - omega_k) - [ J^-1 sum_i F tau_i l_i  -  J^-1 (omega_k x J omega_k) T ]

Under "nominal" r_k ~ N(0, S_k) with (gyro white noise sigma_g per sample, n_k coast samples,
relative impulse spread s_t of the vehicle's [truth] class: thrust scale, direction, inertia)

    S_k = sigma_g^2 (1/n_k + 1/n_{k+1}) I  +  s_t^2 sum_i g_i g_i^T,   g_i = J^-1 F tau_i l_i.

Detection: windowed chi-square, D_k = sum_{j=k-W+1..k} r_j^T S_j^-1 r_j  >  chi2_{1-p}(W m)
(m = rate axes), the residual of the health the FDI currently believes; short firings whose
missing impulse hides in the noise are caught by the isolation likelihood itself (below, with a
higher threshold), evaluated every period.

Isolation (Wilson & Sutter style: each thruster's firing periods against its idle ones, so
thrusters with the same torque are told apart by *when* they fired): hypothesis h = (thruster
i, mode, onset o) changes the predicted rate change of periods j >= o by a signature
    stuck-off:  s_j = -g_i(tau_j)                     (non-zero only where i was commanded)
    stuck-on :  s_j = a_i (T + m_{j+1} - m_j) - g_i   (a_i = J^-1 F l_i: open all period;
                                                       m_j = mean time of period j's coast samples)
log-likelihood over the isolation window L_h = -1/2 sum_j (r_j - s_j)^T S_j^-1 (r_j - s_j);
"nominal" is s = 0. After an alarm, the best (i, mode) maximised over the onset is declared
when it beats nominal and every other (thruster, mode) by a log-likelihood ratio lambda; a stuck-on
winner also has to fit by itself: its quadratic -2 L_h (with the log-determinants) at most the
chi-square quantile chi2_{1-p_fit}(d), d = the window's residual components (m per rate period,
n_axes per fix). A valve open all period has a large signature known up to its thrust spread, so one
that does not fit its own window is no stuck-on valve. Two valves of a pure-force pair failed off
together (6DOF 9 + 10 or 7 + 8, whose torques cancel) fit no single fault, and the stuck-on valve that
explained them least badly was declared (-2 L = 1947 over d = 48, where true single faults give
-2 L ~ d: 0.4-44 over 6-48), the first of a chain of four false stuck-on declarations (issue 15).
Stuck-off winners are not held to it: the first of two such failures cannot fit before the second is
known, and declaring it is how the second is found (9 at 22 s, then 10 at 25 s).
Pairs (two valves failed off at one onset): when no single (thruster, mode) is declared, the pair
hypotheses h = (i, j, onset) are judged too. Their signature is the sum of the members' (rate and
translation are linear in the missing impulses), so from the single terms
    q_ij = q_i + q_j - q0 + 2 s_i^T S^-1 s_j   per rate period,   the same with mu_i + mu_j per fix;
the best pair of nominal valves is declared (both at once) when it leads nominal, every single and
every other pair by lambda and fits by itself (the chi-square test above), once both were commanded in
PAIR_MIN_PERIODS periods of the window. A pure-force pair fired together (6DOF 9 + 10: -y force, torques
cancelling) has no rate signature and twice a single's translation one, so no single fits it; one at a
time, 9 + 10 failed at 10 s (MPC, seed 0, fdi_stats recovery) were declared at 59 and 88 s, after two
stuck-on refusals, and the run never completed; as a pair, both at 15 s, completed at 41 s.
Translation (every hypothesis, both modes): the estimator's translation Kalman filter (per inertial
axis, state [r, v(, d)], transition F, gain K_j of each fix; satellite_fw.gnc.estimator) predicts
with the commanded impulses, so a fault adds to its state error the impulse the filter did not
model, per period j with the filter's on-times tau (R_j: attitude at the period start, A = F/m):
    stuck-off:  dz = -A R d_i [tau (T - tau/2), tau]
    stuck-on :  dz =  A R d_i [T^2/2 - tau (T - tau/2), T - tau]        ([dr, dv] per axis)
and the fix innovation carries its response (the signature of a GLR test, Willsky & Jones 1976):
    e_j^- = F e_{j-1}^+ + dz_j,   mu_j = H e_j^- (added to the innovation),   e_j^+ = e_j^- - K_j mu_j,
e = 0 before the onset. Innovations are white with variance S_r per axis, so each fix adds
|nu - mu|^2 / S_r to the hypothesis's quadratic (|nu|^2 / S_r to nominal's); a stuck-on valve's own
thrust uncertainty inflates it per axis to S_r + s_t^2 mu^2 (with its log-determinant). Faults
already isolated are subtracted from nu the same way (the filter never learns a stuck-on force).
This is what tells apart thrusters with the same torque (6DOF 1 and 8) and pure-force pairs
(7 + 8 fired together, 3DOF 1 and 4 with no torque at all).

Excitation (the issue's test pulse): a thruster that is commanded, but so briefly that its period's
stuck-off signature energy g^T S^-1 g stays below judge_d2 (1 ms a period on SPHERES: 0.5, i.e.
0.7 sigma), and that has not been judged (a period above judge_d2) for judge_periods, or the leader
of an ambiguous hypothesis set, is given a test pulse in the next period: tau_x added to it and to its
balanced partner (the thruster with the opposite force direction and torque, 6DOF 1 and 7), so a
healthy pair adds no force and no torque, and a failed one leaves the partner's impulse alone (a
rate change of about sqrt(pulse_d2) sigma). tau_x = sqrt(pulse_d2) sigma_r / |a_i| rounded up to
the valve quantum, at most pulse_max_s; no pulse when either valve lacks room in the window, when
any commanded on-time is at the window (the controller is saturated), above half the rate limit,
or within pulse_gap periods of the last pulse. Worst case (a failed valve): one unbalanced
impulse F tau_x (SPHERES: 1.1 ms N, 0.25 deg/s), which the next fix reports.
While the vehicle is quiet (the estimated speed and body rate both inside the SPEC 5 goal band's
speed and rate limits, sim_plant.goal.Tolerances: 5 mm/s, 0.5 deg/s; settled or holding), a pair is
pulsed at most once per quiet_pulse_periods (60 periods; pulses in motion do not count, nor the
follow-up pulse of an ambiguous leader, whose stuck-off already beats nominal). There the
pulses cost more than in motion: each pair's pulse leaves the truth errors' share of its impulses
behind (~2e-5 m/s), a failed partner one 0.25 deg/s kick against the band's 0.5 deg/s, and a pulse
every ~2 periods in the hold walked settled vehicles out of the band (issue 15: 25/36 single failures
completed with pulses, 36/36 announced). With no pulse at all while quiet, the failures of thrusters
the approach leaves idle (6DOF 1-6) were found late or never (33/36 completed; in the detection
campaign 48 of 348 observable stuck-off runs not isolated within 60 s). One pulse per pair per minute
of quiet finds them at the start of the hold and keeps the walk small.
Idle test (only clearly in motion: not with the estimated speed and rate both within twice the
quiet limits, where the vehicle arrives or settles): a thruster the controller did not command in
the last period and that has not been judged (or idle-tested) for idle_periods gets a pulse on it and its partner, the
longest-untested first, when no brief firing waits. Found in the hold, a failure's test pulse
leaves the partner's impulse in the one direction the remaining valves cannot brake without rotating
(thr 3 failed: no pure +y force; measured, issue 15: -0.8 mm/s that the hold carried from 1.7 to
5 cm); announced in the hold, without a kick, the same failures complete as if announced at 10 s
(thr 1, 3, 5, 6 at 50 s, seeds 0-2: 12/12 at 31-32 s). Found in motion, the
approach re-plans with it. In motion the commanded firings' impulse spread (s_t^2 g g^T) swamps
the quiet pulse (a 50 ms pulse in the approach: 21 mrad/s residual, D = 39 against 61), so the idle
pulse is sized for the coming period: the shortest on-time from pulse_s up whose stuck-off energy
under that period's commanded on-times reaches idle_d2 = 80 (an isolation margin of ~40 nats; a
balanced pair's own spread caps it at 1 / (2 s_t^2) = 94), else pulse_max_s. (Sized for judge_d2 =
40, the isolation needs 20 nats without an alarm and often missed: 6DOF 1 + 7 found 1 at 55 and 94 s
in two of three seeds, against 19-22 s.)
A thruster whose partner the FDI has isolated is tested alone, once: then no
firing of it nets zero (6DOF 1 with 7 failed: every combination adds +x force or +y torque), and
its failure was never found; a healthy one's pulse is a kick the others take back only by rotating.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from sim_plant.dynamics import body_to_inertial
from sim_plant.goal import Tolerances
from sim_plant.vehicle import Vehicle

HEALTH = ("nominal", "stuck-off", "stuck-on")
ONSET_TIE_NATS = 1e-6  # onsets whose log-likelihoods differ by less are equally likely [nats]
# a pair's members must both be commanded in this many periods of the window before the pair is a
# hypothesis: two coincident failures are rarer than one, and in a single period one disturbance of the
# right shape fakes them (a loop whose measured state never moves: 1 + 8 fired for +y torque, no rate
# seen, declared as a pair after one period)
PAIR_MIN_PERIODS = 2


def _chi2_sf(x: float, k: int) -> float:
    """P(X > x) for X ~ chi-square with k (integer) degrees of freedom, closed form with y = x/2:
    even k: e^-y sum_{j<k/2} y^j / j!;  odd k: erfc(sqrt y) + e^-y sum_{j=1..(k-1)/2} y^(j-1/2) / G(j+1/2)."""
    y = x / 2.0
    if k % 2 == 0:
        return sum(math.exp(j * math.log(y) - y - math.lgamma(j + 1)) if y > 0 else float(j == 0)
                   for j in range(k // 2))
    tail = sum(math.exp((j - 0.5) * math.log(y) - y - math.lgamma(j + 0.5)) for j in range(1, (k + 1) // 2)) \
        if y > 0 else 0.0
    return math.erfc(math.sqrt(y)) + tail


def _chi2_isf(p: float, dof: int) -> float:
    """Upper-tail chi-square quantile x with P(X > x) = p (bisection on ``_chi2_sf``; the threshold
    constant, computed once at configuration)."""
    lo, hi = 0.0, 10.0 * dof + 200.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _chi2_sf(mid, dof) > p else (lo, mid)
    return 0.5 * (lo + hi)


@functools.cache
def fit_threshold(p: float, dof: int) -> float:
    """chi2_{1-p}(dof): the largest -2 log-likelihood a declared hypothesis may have over ``dof``
    residual components (0 for none; the firmware gets the table from gen_vehicle.py)."""
    return 0.0 if dof <= 0 else _chi2_isf(p, dof)


@dataclass(frozen=True)
class FDIConfig:
    """W : detection window [periods]. W_iso : isolation window [periods]. p_false : false-alarm
    probability of one detection test. llr : isolation log-likelihood ratio threshold [nats] after
    an alarm. llr_quiet : the same without an alarm (small firings that only add up over the
    isolation window; for a fixed signature of energy d^2 the nominal LLR is N(-d^2/2, d^2), so
    P(LLR > 20) <= Phi(-sqrt(40)) ~ 1e-10 per hypothesis and period).
    sigma_gyro : gyro white noise per sample [rad/s]. n_gyro : gyro samples per period.
    impulse_sigma : relative 1-sigma of a commanded rate impulse (thrust scale, direction,
    inertia of the vehicle's [truth] class). inertia_sigma : relative per-axis inertia error bound
    for the gyroscopic term (3 sigma of the [truth] class). rate_limit : above this body rate [rad/s] (a rotation
    of more than ~0.5 rad per period, e.g. a vehicle spun up by a stuck-on valve) the one-period
    gyroscopic prediction is not trusted: no rate test; while no fault is known the isolation goes on
    with the translation channel alone (and the rate periods still in its window), else the FDI holds.
    Excitation (module doc): judge_d2 : a period's stuck-off signature energy that judges a
    thruster [-]; judge_periods : how long a judgement lasts [periods]; pulse_d2 : the test pulse's
    target energy [-]; pulse_max_s : its longest on-time [s]; pulse_gap : periods between pulses;
    quiet_speed [m/s] / quiet_rate [rad/s] : a vehicle whose estimated speed and rate are both at or
    below these is quiet (fdi_config: the SPEC 5 band's); quiet_pulse_periods : while quiet, a pair is
    pulsed at most once per this many periods. p_fit : the declared hypothesis's own fit test
    (module doc: chi-square tail probability of its quadratic). idle_periods : in motion, a thruster
    neither commanded in the last period nor judged for this many periods gets an idle test pulse
    (module doc; 0: none); idle_d2 : the energy the idle test pulse is sized for [-]."""

    sigma_gyro: float
    n_gyro: int
    impulse_sigma: float
    inertia_sigma: float = 0.0
    W: int = 3
    W_iso: int = 8
    p_false: float = 1e-9
    llr: float = 12.0
    llr_quiet: float = 20.0
    rate_limit: float = np.radians(30.0)
    judge_d2: float = 40.0
    judge_periods: int = 10
    pulse_d2: float = 144.0
    pulse_max_s: float = 0.05
    pulse_gap: int = 2
    quiet_speed: float = 0.0
    quiet_rate: float = 0.0
    quiet_pulse_periods: int = 60
    p_fit: float = 1e-9
    idle_periods: int = 10
    idle_d2: float = 80.0
    pairs: bool = True


def fdi_config(v: Vehicle, **kw) -> FDIConfig:
    """The FDI's tuning from the vehicle's [sensors] and [truth] classes (floors as the estimator)."""
    s, t = v.sensors, v.truth
    band = Tolerances()
    kw = {"quiet_speed": band.speed_m_s, "quiet_rate": float(np.radians(band.rate_deg_s)), **kw}
    st = float(np.sqrt(t.thrust_scale_sigma ** 2 + np.radians(t.direction_error_deg) ** 2
                       + t.inertia_scale_sigma ** 2))
    return FDIConfig(sigma_gyro=np.radians(max(s.rate_deg_s, 1e-3)), n_gyro=int(s.gyro_samples_per_period),
                     impulse_sigma=max(st, 0.01), inertia_sigma=3.0 * max(t.inertia_scale_sigma, 0.01), **kw)


def translation_inputs(est) -> dict:
    """``update``'s attitude and position-innovation keywords from a satellite_fw.gnc.estimator
    Estimator after its step (no innovation unless this step's fix updated its translation filter)."""
    inn = est.kf.last_innovation if est.pos_fresh else None
    return {"att": est.att, "pos_inn": None if inn is None else inn[0],
            "pos_S": math.nan if inn is None else float(inn[1]),
            "pos_K": None if inn is None else est.kf.last_gain}


@dataclass
class Isolation:
    """A declared fault: 1-based thruster id, mode ("stuck-off" | "stuck-on"), time [s sim] of the
    declaration, onset estimate [s sim] and the log-likelihood margin [nats] over the runner-up."""

    thruster: int
    mode: str
    t: float
    onset_s: float
    margin: float


class FDI:
    """Thruster FDI over the estimator's rate and position innovations. Call ``update`` once per
    period after the estimator; ``excite`` on the next period's on-times before they go out."""

    def __init__(self, vehicle: Vehicle, cfg: FDIConfig | None = None):
        self.v = vehicle
        self.cfg = cfg or fdi_config(vehicle)
        c = self.cfg
        self.threshold = _chi2_isf(c.p_false, c.W * self.m)
        J = np.asarray(vehicle.inertia, float)
        self.a = vehicle.peak_thrust * vehicle.torques / J  # (n, m): rate accel of an open valve [rad/s^2]
        self.nax = 3 if vehicle.dof == 6 else 2
        T = vehicle.period
        # the translation filter's transition, always with the disturbance state (K_d = 0 without it)
        self.Fz = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
        self.e_known = np.zeros((self.nax, 3))  # filter state error of the faults isolated so far
        self.health = np.array(["nominal"] * vehicle.n_thrusters, dtype=object)
        self.buf: list[dict] = []
        self.prev = None  # (t, omega, n_coast, m_coast) of the last period
        self.prev_att = None  # the estimator's attitude at the last period end (this period's start)
        self.alarm = False
        self.alarms: list[float] = []  # rising edges of the detection test [s sim]
        self.isolations: list[Isolation] = []
        self.held = 0  # periods held above rate_limit
        self.D = math.nan  # last detection statistic (NaN while held)
        self.r_last = np.zeros(self.m)  # last rate residual [rad/s]
        # excitation: balanced partner (opposite direction and torque; -1: none), pulse on-time [s]
        n = vehicle.n_thrusters
        eff = np.hstack([vehicle.directions, vehicle.torques])
        self.partner = np.array([next((j for j in range(n) if np.all(np.abs(eff[j] + eff[i]) < 1e-9)), -1)
                                 for i in range(n)])
        s0 = c.sigma_gyro * math.sqrt(2.0 / c.n_gyro)  # rate residual 1-sigma of a quiet period [rad/s]
        q = vehicle.on_time_quantum
        an = np.sqrt(np.sum(self.a * self.a, axis=1))
        raw = np.where(an > 0, math.sqrt(c.pulse_d2) * s0 / np.where(an > 0, an, 1.0), c.pulse_max_s)
        self.pulse_s = np.minimum(np.ceil(raw / q - 1e-9) * q, c.pulse_max_s)
        self.judged = np.full(n, -np.inf)  # last period end [s] a thruster was judged
        self.want = -1  # thruster (0-based) to pulse next, or -1
        self.want_lead = False  # ... asked for as the leader of an ambiguous hypothesis set
        self.want_idle = False  # ... asked for as an idle thruster (not while quiet)
        self.alone_done = np.zeros(n, bool)  # tested alone once (its partner known failed)
        self.last_pulse_t = -np.inf
        self.pair_pulse_t = np.full(n, -np.inf)  # start of the last period its pair was pulsed quiet [s]
        self.pulses: list[tuple[float, int, int]] = []  # (period start [s], thruster, partner), 1-based
        self.unfit = 0  # stuck-on winners refused for their own fit (module doc)
        self.pair_isolations = 0  # two valves declared at once (_isolate_pair)

    @property
    def m(self) -> int:
        return 3 if self.v.dof == 6 else 1

    @property
    def stuck_off(self) -> np.ndarray:
        """Mask of thrusters isolated stuck-off (what the controller is given)."""
        return self.health == "stuck-off"

    def _coast(self, on_times: np.ndarray | None, mask: np.ndarray) -> tuple[int, float]:
        """(number, mean time [s from period start]) of the coast gyro samples the estimator averaged
        (the same rule as satellite_fw.gnc.estimator.Estimator.step)."""
        n, T = self.cfg.n_gyro, self.v.period
        dt = T / n
        t_last = 0.0 if on_times is None else float(np.max(np.where(mask, 0.0, on_times), initial=0.0))
        j0 = min(n - 1, max(0, int(np.ceil(t_last / dt - 1e-9)) - 1))
        return n - j0, dt * (j0 + 1 + n) / 2

    def excite(self, t: float, on_times: np.ndarray, mask: np.ndarray | None = None,
               vel: np.ndarray | None = None) -> np.ndarray:
        """The on-times [s] of the period starting at ``t`` [s sim] with the pending test pulse added
        (module doc), or unchanged; never on a valve in ``mask`` (known failed); while quiet (``vel``
        [m/s], the estimator's velocity, 3 or 2 values, and the last rate both inside quiet_speed /
        quiet_rate; ``vel`` None: not quiet) only on a pair not pulsed for quiet_pulse_periods. The
        caller sends what this returns to the valves."""
        on = np.array(on_times, float)
        i = self.want
        if i < 0 or self.prev is None:
            return on
        c, v = self.cfg, self.v
        idle = self.want_idle
        p, tau = int(self.partner[i]), float(self.pulse_s[i])
        win = v.window
        known = np.zeros(v.n_thrusters, bool) if mask is None else np.asarray(mask, bool)
        w = float(np.linalg.norm(self.prev[1]))
        quiet = vel is not None and float(np.linalg.norm(vel)) <= c.quiet_speed and w <= c.quiet_rate
        # idle tests only clearly in motion: not within twice the quiet limits (arriving, settling)
        near = vel is not None and float(np.linalg.norm(vel)) <= 2 * c.quiet_speed and w <= 2 * c.quiet_rate
        # the budget is for judging brief firings; a pair the likelihood already points at is tested
        # (idle tests only clearly in motion)
        quiet_ok = (not near) if idle else (
            not quiet or self.want_lead or t - self.pair_pulse_t[i] >= c.quiet_pulse_periods * v.period - 1e-9)
        # an idle thruster whose partner the FDI isolated is tested alone (no balanced pair is left;
        # a partner only in the told mask, e.g. announced: no test, as for a brief firing's pulse)
        alone = idle and p >= 0 and self.health[p] != "nominal" and not bool(known[i])
        if idle and p >= 0:
            tau = self._idle_tau(i, p, on, known, alone)
        ok = (p >= 0 and tau > 0 and self.health[i] == "nominal" and not known[i]
              and (alone or (self.health[p] == "nominal" and not known[p]))
              and t - self.last_pulse_t >= c.pulse_gap * v.period - 1e-9
              and float(np.max(on, initial=0.0)) < win - 1e-12
              and on[i] + tau <= win + 1e-12 and (alone or on[p] + tau <= win + 1e-12)
              and w < c.rate_limit / 2 and quiet_ok)
        if ok:
            if quiet:  # the quiet budget counts the pulses fired while quiet
                self.pair_pulse_t[i] = self.pair_pulse_t[p] = t
            on[i] += tau
            if not alone:
                on[p] += tau
            self.last_pulse_t = t
            self.pulses.append((t, i + 1, 0 if alone else p + 1))
            if idle:  # tested: the next idle test of these valves after idle_periods
                self.judged[i] = t
                if not alone:
                    self.judged[p] = t
            self.alone_done[i] |= alone
            self.want = -1
        return on

    def _idle_tau(self, i: int, p: int, on: np.ndarray, known: np.ndarray, alone: bool) -> float:
        """The idle test's on-time [s]: the shortest pulse_s[i] + j q (q: the valve quantum) whose
        stuck-off signature in the coming period has energy g_i^T S^-1 g_i >= idle_d2, with g = a (the
        on-times with the pulse) and S the update's s_g^2 (1/n_k + 1/n_{k+1}) I + s_t^2 g^T g (the
        gyroscopic terms left out); pulse_max_s if none up to it does."""
        c, v = self.cfg, self.v
        q, base = v.on_time_quantum, float(self.pulse_s[i])
        j = 0
        while base + j * q <= c.pulse_max_s + 1e-12:
            tau = base + j * q
            o = on.copy()
            o[i] += tau
            if not alone:
                o[p] += tau
            n_c, _ = self._coast(o, known)
            o[self.stuck_off] = 0.0
            g = self.a * o[:, None]
            S = c.sigma_gyro ** 2 * (1 / n_c + 1 / self.prev[2]) * np.eye(self.m) + c.impulse_sigma ** 2 * (g.T @ g)
            if float(g[i] @ np.linalg.inv(S) @ g[i]) >= c.idle_d2:
                return tau
            j += 1
        return c.pulse_max_s

    def update(self, t: float, on_times: np.ndarray | None, mask: np.ndarray, omega: np.ndarray,
               att=None, pos_inn=None, pos_S: float = math.nan, pos_K=None) -> None:
        """One period ending at ``t`` [s sim]: ``on_times`` [s] the period's commanded on-times (None
        for the estimator's first call), ``mask`` the known-failed mask the estimator used,
        ``omega`` the estimator's body rate at the period end [rad/s] (3 or 1 values); ``att`` its
        attitude then (quaternion or [theta]), ``pos_inn`` [m] / ``pos_S`` [m^2] / ``pos_K`` the
        position fix's innovation, its variance and the filter gain [r, v(, d)] of this period (None:
        no fix this period)."""
        att_start, self.prev_att = self.prev_att, (None if att is None else np.asarray(att, float).copy())
        w = np.asarray(omega, float).reshape(self.m)
        n_c, m_c = self._coast(on_times, mask)
        prev, self.prev = self.prev, (t, w, n_c, m_c)
        if prev is None or on_times is None:
            return
        v, c, T = self.v, self.cfg, self.v.period
        tau = np.asarray(on_times, float).copy()
        on = self.health == "stuck-on"
        tau[self.stuck_off] = 0.0
        g = self.a * tau[:, None]  # (n, m) rate change per thruster [rad/s]
        alpha_on = self.a * (T + m_c - prev[3])  # (n, m) rate change of a valve open all period
        pred = g[~on].sum(axis=0) + alpha_on[on].sum(axis=0)
        S = c.sigma_gyro ** 2 * (1 / n_c + 1 / prev[2]) * np.eye(self.m) + c.impulse_sigma ** 2 * (g.T @ g)
        if v.dof == 6:
            # gyroscopic term at the midpoint rate; half of it as model uncertainty (large rates)
            J = np.asarray(v.inertia, float)
            wm = prev[1] + pred / 2
            gyro = np.cross(wm, J * wm) / J * T
            pred = pred - gyro
            # the vehicle's inertia error (constant over a run, so a bound, not noise that averages out):
            # d/dJ of (J_k - J_j) w_j w_k / J_i T gives var_i = (s_J T w_j w_k / J_i)^2 (J_j^2 + J_k^2)
            wjk = wm[[1, 2, 0]] * wm[[2, 0, 1]]
            jj = J[[1, 2, 0]] ** 2 + J[[2, 0, 1]] ** 2
            S = S + np.diag((c.impulse_sigma * gyro) ** 2 + (0.5 * np.cross(pred, J * pred) / J * T) ** 2
                            + (c.inertia_sigma * T * wjk / J) ** 2 * jj)
        r = (w - prev[1]) - pred
        self.r_last = r
        # translation: per hypothesis the impulse the filter did not model, (2, n, nax, 3) [m, m/s, 0]
        nax, n = self.nax, v.n_thrusters
        dz = np.zeros((2, n, nax, 3))
        if att_start is not None:
            R = body_to_inertial(att_start if v.dof == 6 else att_start[0])
            d = (R @ v.directions[:, :nax].T).T  # (n, nax) inertial force directions
            A = v.peak_thrust / v.mass
            te = np.where(mask, 0.0, np.asarray(on_times, float))  # the filter's on-times
            dz[0, :, :, 0] = -A * d * (te * (T - te / 2))[:, None]
            dz[0, :, :, 1] = -A * d * te[:, None]
            # a valve open all period turns with the body: its mean direction, the chord of the
            # directions at the period start and end (d where the end attitude is missing)
            de = d if att is None else (body_to_inertial(self.prev_att if v.dof == 6 else self.prev_att[0])
                                        @ v.directions[:, :nax].T).T
            dm = 0.5 * (d + de)
            dz[1, :, :, 0] = A * (dm * (T * T / 2) - d * (te * (T - te / 2))[:, None])
            dz[1, :, :, 1] = A * (dm * T - d * te[:, None])
        # the faults already isolated, propagated through the filter and taken out of the innovation
        self.e_known = self.e_known @ self.Fz.T + dz[0][self.stuck_off].sum(axis=0) + dz[1][on].sum(axis=0)
        fresh = pos_inn is not None and pos_K is not None and pos_S > 0
        Kg = np.zeros(3)
        nu = np.zeros(nax)
        if fresh:
            Kg[:len(pos_K)] = np.asarray(pos_K, float)
            mu = self.e_known[:, 0].copy()
            nu = np.asarray(pos_inn, float)[:nax] - mu
            self.e_known = self.e_known - mu[:, None] * Kg[None, :]
        held = max(np.linalg.norm(w), np.linalg.norm(prev[1])) > c.rate_limit
        if held:
            self.held += 1
            self.D = math.nan
            if np.any(self.health != "nominal"):  # a known fault spinning the vehicle: hold
                self.buf.clear()
                self.alarm = False
                return
        # held: the rate channel is not trusted (no rate term, Si = 0); the translation channel goes on
        Si = np.zeros((self.m, self.m)) if held else np.linalg.inv(S)
        # (2, n, m): stuck-off, stuck-on signatures; the onset period of a stuck-on valve: open from
        # the period start to the coast mean time m_k (the previous coast had no extra thrust)
        sig = np.stack([-g, alpha_on - g])
        sig_first = np.stack([-g, self.a * m_c - g])
        self.buf.append({"t": t, "t0": t - T, "r": r, "Si": Si, "sig": sig, "sig_first": sig_first,
                         "fresh": fresh, "nu": nu, "Sr": float(pos_S) if fresh else 1.0, "K": Kg, "dz": dz})
        self.buf = self.buf[-max(c.W, c.W_iso):]
        if held:
            self.want, self.want_lead, self.want_idle = -1, False, False
            if self.alarm:
                self._isolate(t, c.llr)
            elif self._isolate(t, c.llr_quiet):
                self.alarms.append(t)
            return
        D = self.D = sum(float(b["r"] @ b["Si"] @ b["r"]) for b in self.buf[-c.W:])
        # excitation bookkeeping: this period's stuck-off signature energy per thruster
        energy = np.einsum("ni,ij,nj->n", g, Si, g)
        self.judged[energy >= c.judge_d2] = t
        cand = ((self.health == "nominal") & (np.asarray(on_times, float) > 0) & (energy < c.judge_d2)
                & (t - self.judged > c.judge_periods * T - 1e-9) & (self.partner >= 0))
        self.want = int(np.argmin(np.where(cand, self.judged, np.inf))) if np.any(cand) else -1
        self.want_lead = self.want_idle = False
        if self.want < 0 and c.idle_periods > 0:
            # idle test (module doc): the longest-untested idle thruster, if no brief firing waits
            # a valve whose partner is known failed only once: its healthy pulse is a kick the others
            # cannot take back without rotating; none for a valve in the told mask or with its partner
            # only there
            pk = self.partner >= 0
            p_failed, p_told = np.zeros(n, bool), np.zeros(n, bool)
            p_failed[pk] = self.health[self.partner[pk]] != "nominal"
            p_told[pk] = np.asarray(mask, bool)[self.partner[pk]]
            idle = (pk & (self.health == "nominal") & (np.asarray(on_times, float) <= 0)
                    & (t - self.judged > c.idle_periods * T - 1e-9) & ~(p_failed & self.alone_done)
                    & ~(p_told & ~p_failed) & ~np.asarray(mask, bool))
            if np.any(idle):
                self.want, self.want_idle = int(np.argmin(np.where(idle, self.judged, np.inf))), True
        was, self.alarm = self.alarm, D > self.threshold
        if self.alarm and not was:
            self.alarms.append(t)
        if self.alarm:
            self._isolate(t, c.llr)
        elif self._isolate(t, c.llr_quiet):
            self.alarms.append(t)  # small firings accumulated: the isolation is the detection

    def _translation(self, buf: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Translation quadratic terms over the window: nominal's per period (K,), each onset's sum
        over its periods (K, 2, n), each onset's filter state error at the end (K, 2, n, nax, 3) and
        each onset's stuck-off pair cross term 2 sum mu_i . mu_j / S_r (K, n, n)."""
        K = len(buf)
        E = np.zeros((K,) + buf[0]["dz"].shape)
        Q = np.zeros((K,) + buf[0]["dz"].shape[:2])
        C = np.zeros((K,) + buf[0]["dz"].shape[1:2] * 2)
        q0 = np.zeros(K)
        e2 = self.cfg.impulse_sigma ** 2
        for k, b in enumerate(buf):
            E[:k + 1] = E[:k + 1] @ self.Fz.T + b["dz"]
            if not b["fresh"]:
                continue
            mu = E[:k + 1, :, :, :, 0]  # (onsets, 2, n, nax)
            dd = b["nu"] - mu
            Sr = b["Sr"]
            q = dd * dd / Sr
            Sh = Sr + e2 * mu[:, 1] * mu[:, 1]  # stuck-on: its own thrust uncertainty
            q[:, 1] = dd[:, 1] * dd[:, 1] / Sh + np.log1p(e2 * mu[:, 1] * mu[:, 1] / Sr)
            Q[:k + 1] += q.sum(axis=-1)
            q0[k] = float(b["nu"] @ b["nu"]) / Sr
            C[:k + 1] += 2.0 * np.einsum("oia,oja->oij", mu[:, 0], mu[:, 0]) / Sr
            E[:k + 1] = E[:k + 1] - mu[..., None] * b["K"]
        return q0, Q, E, C

    def _isolate_pair(self, t: float, llr: float, buf: list[dict], q0r, qo, Si, q0t, Qo, Ct, E, L_nom: float,
                      L_single: float, dof: int) -> bool:
        """Two valves failed off at one onset (module doc): the pair's signature is the sum of its
        members', so per period (r - s_i - s_j)^T Si (r - s_i - s_j) = q_i + q_j - q0 + 2 s_i^T Si s_j,
        and per fix the same with mu_i + mu_j (Ct). Declared when the best pair leads nominal, every
        single hypothesis and every other pair by ``llr`` and fits by itself (-2 L within
        chi2_{1-p_fit}(dof)). qo (K, n) / Qo (onset, n): the stuck-off singles' rate terms per period and
        translation sums per onset; q0r / q0t: nominal's rate and translation per period."""
        K, n = len(buf), self.v.n_thrusters
        g = np.stack([b["sig"][0] for b in buf])  # (K, n, m): the stuck-off signatures -g
        X = 2.0 * np.einsum("kim,kmp,kjp->kij", g, Si, g)
        per = qo[:, :, None] + qo[:, None, :] - q0r[:, None, None] + X  # (K, n, n) rate, per period
        q0 = q0r + q0t
        c0 = np.concatenate([[0.0], np.cumsum(q0)])
        suf = np.concatenate([np.cumsum(per[::-1], axis=0)[::-1], np.zeros((1, n, n))])
        t0 = np.concatenate([np.cumsum(q0t[::-1])[::-1], [0.0]])  # nominal's translation from o on
        Lp = -0.5 * (c0[:K, None, None] + suf[:K] + Qo[:, :, None] + Qo[:, None, :] - t0[:K, None, None] + Ct)
        ok = (self.health == "nominal")
        # periods in which both members were commanded (a stuck-off signature: rate or velocity)
        fired = np.stack([np.any(b["sig"][0] != 0.0, axis=1) | np.any(b["dz"][0, :, :, 1] != 0.0, axis=1)
                          for b in buf]).astype(int)  # (K, n)
        both = fired.T @ fired  # (n, n)
        valid = np.triu(np.ones((n, n), bool), 1) & ok[:, None] & ok[None, :] & (both >= PAIR_MIN_PERIODS)
        Lb = np.where(valid, np.max(Lp, axis=0), -np.inf)  # (n, n)
        flat = np.sort(Lb.ravel())[::-1]
        i, j = np.unravel_index(int(np.argmax(Lb)), Lb.shape)
        margin = float(flat[0] - max(L_nom, L_single, flat[1]))
        if not (margin > llr) or -2.0 * float(flat[0]) > fit_threshold(self.cfg.p_fit, dof):
            return False
        o = K - 1 - int(np.argmax((Lp[:, i, j] >= flat[0] - ONSET_TIE_NATS)[::-1]))
        for tid in (i, j):
            self.health[tid] = "stuck-off"
            self.isolations.append(Isolation(int(tid) + 1, "stuck-off", t, buf[o]["t0"], margin))
        self.e_known = self.e_known + E[o, 0, i] + E[o, 0, j]
        self.buf.clear()
        self.alarm = False
        self.want = -1
        self.pair_isolations += 1
        return True

    def _isolate(self, t: float, llr: float) -> bool:
        """Likelihood over (thruster, mode, onset) in the isolation window; declare the best when
        it leads nominal and every other (thruster, mode) by ``llr`` nats. True if declared."""
        buf = self.buf[-self.cfg.W_iso:]
        # per period j: quadratic terms  q0_j = r^T Si r,  q_h,j = (r - s)^T Si (r - s)
        q0 = np.array([b["r"] @ b["Si"] @ b["r"] for b in buf])
        Si = np.stack([b["Si"] for b in buf])
        d = np.stack([b["r"][None, None, :] - b["sig"] for b in buf])  # (K, 2, n, m)
        qh = np.einsum("kabi,kij,kabj->kab", d, Si, d)  # (K, 2, n)
        d1 = np.stack([b["r"][None, None, :] - b["sig_first"] for b in buf])
        q1 = np.einsum("kabi,kij,kabj->kab", d1, Si, d1)  # as the onset period
        # a stuck-on valve's own thrust is uncertain (relative s_t, as a commanded impulse): its
        # hypotheses have covariance S + s_t^2 s s^T (Sherman-Morrison on the quadratic, plus the
        # log-determinant ratio log(1 + s_t^2 s^T Si s))
        e2 = self.cfg.impulse_sigma ** 2
        for q, key in ((qh, "sig"), (q1, "sig_first")):
            sg = np.stack([b[key][1] for b in buf])  # (K, n, m)
            dd = np.stack([b["r"] for b in buf])[:, None, :] - sg
            Ss = np.einsum("kij,knj->kni", Si, sg)  # Si s
            ss = np.einsum("kni,kni->kn", sg, Ss)
            ds = np.einsum("kni,kni->kn", dd, Ss)
            q[:, 1, :] += -e2 * ds * ds / (1.0 + e2 * ss) + np.log1p(e2 * ss)
        q0r = q0
        q0t, Qt, E, Ct = self._translation(buf)
        q0 = q0 + q0t
        K = len(buf)
        # onset o: periods < o nominal, o the onset period, > o faulty (rate), >= o faulty (translation);
        # L = -1/2 (sum_{j<o} q0 + q1_o + sum_{j>o} qh + Qt_o)
        c0 = np.concatenate([[0.0], np.cumsum(q0)])  # prefix sums of q0
        ch = np.concatenate([np.zeros((1,) + qh.shape[1:]), np.cumsum(qh[::-1], axis=0)])[::-1]  # suffix
        L = -0.5 * (c0[:K, None, None] + q1 + ch[1:K + 1] + Qt)  # (onset, mode, thruster)
        Lb = np.max(L, axis=0)  # (mode, thruster)
        # onsets before the thruster's first informative period tie (up to rounding): the latest onset
        # within ONSET_TIE_NATS of the best, so the estimate does not hang on the last bits
        best_o = K - 1 - np.argmax((L >= Lb - ONSET_TIE_NATS)[::-1], axis=0)
        Lb[0, self.health != "nominal"] = -np.inf  # already isolated: not a new hypothesis
        Lb[1, self.health != "nominal"] = -np.inf
        L_nom = -0.5 * c0[K]
        flat = np.sort(Lb.ravel())[::-1]
        mode, i = np.unravel_index(int(np.argmax(Lb)), Lb.shape)
        margin = float(flat[0] - max(L_nom, flat[1]))
        dof = sum(self.m for b in buf if b["Si"][0, 0] > 0) + self.nax * sum(bool(b["fresh"]) for b in buf)
        if margin <= llr:
            # ambiguous: the leader explains the data but not better than the runner-up: test it
            if flat[0] - L_nom > llr and mode == 0 and self.partner[i] >= 0:
                self.want, self.want_lead, self.want_idle = int(i), True, False
            return self.cfg.pairs and self._isolate_pair(t, llr, buf, q0r, qh[:, 0], Si, q0t, Qt[:, 0], Ct, E,
                                                         L_nom, float(flat[0]), dof)
        # a stuck-on winner must fit by itself (module doc): -2 L against chi2_{1-p_fit}(components)
        if mode == 1 and -2.0 * float(flat[0]) > fit_threshold(self.cfg.p_fit, dof):
            self.unfit += 1
            return self.cfg.pairs and self._isolate_pair(t, llr, buf, q0r, qh[:, 0], Si, q0t, Qt[:, 0], Ct, E,
                                                         L_nom, float(flat[0]), dof)
        self.health[i] = HEALTH[1 + mode]
        self.isolations.append(Isolation(int(i) + 1, HEALTH[1 + mode], t, buf[best_o[mode, i]]["t0"], margin))
        self.e_known = self.e_known + E[best_o[mode, i], mode, i]
        self.buf.clear()
        self.alarm = False
        self.want = -1
        return True
