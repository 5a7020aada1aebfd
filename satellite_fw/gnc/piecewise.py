"""Piecewise trajectory planner (thesis 4.3.1, 6.1.3): rotate, rotate, translate, rotate, rotate.

Capability. From the failure mask, a body wrench axis is *available* when the
remaining thrusters can produce a pure wrench along it in both directions
(+e and -e, every other wrench component zero): the cone test
min |B u - c e|, 0 <= u <= u_max, is zero for a small c > 0 (solved with the
project's active-set solver). The planner needs two available body torque axes
a1, a2 and one available body force axis e_f (6DOF).

Plan. With C0^T the start attitude (body -> inertial) and d the unit vector
from the start to the goal position, find angles (alpha, beta) with

    R_a1(alpha) R_a2(beta) e_f = C0 d            (body-axis rotations)

Writing v = R_a2(beta) e_f, the a1-component is preserved by R_a1, so
a1 . v(beta) = a1 . C0 d, i.e. A cos(beta) + B sin(beta) = c with
A = a1.e_f - (a1.a2)(a2.e_f), B = a1.(a2 x e_f), c = a1.C0 d - (a1.a2)(a2.e_f);
alpha is then the angle from v to C0 d about a1. Every ordered torque-axis pair,
force axis, sign and root is tried; the smallest |alpha| + |beta| wins.
Legs: rotate a1 by alpha, rotate a2 by beta, translate to the goal, rotate a2
by -beta, rotate a1 by -alpha (back to the start attitude, which must equal the
goal attitude: both SPEC maneuvers start and end at q = [0, 0, 0, 1]).
3DOF: one available torque and one force axis; legs rotate, translate, rotate.

Tracking. Every leg is tracked by the multi-rate PD laws (pd.py) and the
active-set allocator, with the commanded body wrench restricted to the
available axes (the others are commanded zero), so a failed thruster and its
unusable partners are never asked for. A leg ends when its state errors are
inside ``LegTolerances``; the last leg holds the goal.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from satellite_fw.gnc.active_set import solve_bounded_lsq
from satellite_fw.gnc.allocation import ActiveSetAllocator
from satellite_fw.gnc.pd import PDController, PDGains
from satellite_fw.gnc.registry import tuned_weights
from sim_plant.dynamics import dcm, qmul, quat_from_axis_angle, rot2
from sim_plant.goal import Tolerances, errors

AXES = "xyz"


@dataclass(frozen=True)
class Capability:
    """Available pure-wrench axes (0-based body axes: 0 = x, 1 = y, 2 = z).

    force_axes : body force axes available in both directions.
    torque_axes : body torque axes available in both directions (3DOF: [0] = z).
    """

    force_axes: tuple[int, ...]
    torque_axes: tuple[int, ...]

    def plannable(self, dof: int) -> bool:
        """Two torques and one force (6DOF); one torque and one force (3DOF)."""
        return len(self.force_axes) >= 1 and len(self.torque_axes) >= (2 if dof == 6 else 1)

    def describe(self) -> str:
        f = ",".join(AXES[i] for i in self.force_axes) or "none"
        t = ",".join(AXES[i] for i in self.torque_axes) or "none"
        return f"bidirectional pure forces along body {f}; pure torques about body {t}"


def capability(vehicle, mask: np.ndarray | None = None) -> Capability:
    """Which pure body forces/torques the thrusters outside ``mask`` can produce both ways."""
    mask = np.zeros(vehicle.n_thrusters, bool) if mask is None else np.asarray(mask, bool)
    B = vehicle.B_thrusters()
    nf = 3 if vehicle.dof == 6 else 2
    hi = np.where(mask, 0.0, vehicle.u_pair_max)
    c = 1e-3 * vehicle.u_pair_max * 0.01  # well inside the bounds: a pure cone-membership test

    def ok(row: int) -> bool:
        for sgn in (1.0, -1.0):
            target = np.zeros(B.shape[0])
            target[row] = sgn * c
            x = solve_bounded_lsq(B, target, np.zeros_like(hi), hi).x
            if np.linalg.norm(B @ x - target) > 1e-9 * c:
                return False
        return True

    forces = tuple(i for i in range(nf) if ok(i))
    torques = tuple(i for i in range(B.shape[0] - nf) if ok(nf + i))
    return Capability(forces, torques)


class LegKind(StrEnum):
    ROTATE = "rotate"
    TRANSLATE = "translate"


@dataclass(frozen=True)
class Leg:
    """One leg: kind, body axis (0-based), angle [rad] (rotations), and the absolute reference state."""

    kind: LegKind
    axis: int
    angle: float
    x_ref: np.ndarray = field(repr=False)

    def label(self) -> str:
        if self.kind is LegKind.ROTATE:
            return f"rotate {np.degrees(self.angle):+.1f} deg about body {AXES[self.axis]}"
        return f"translate along body {AXES[self.axis]}"


@dataclass(frozen=True)
class LegTolerances:
    """When a leg is done: rotations on attitude [deg] and rate [deg/s], the
    translation on position [m] and speed [m/s] (errors to the leg's reference)."""

    attitude_deg: float = 1.0
    rate_deg_s: float = 0.1
    position_m: float = 0.01
    speed_m_s: float = 0.001


@dataclass(frozen=True)
class Plan:
    capability: Capability
    force_axis: int
    force_sign: int
    legs: tuple[Leg, ...]
    wrench_rows: np.ndarray = field(repr=False)

    def describe(self) -> list[str]:
        return [leg.label() for leg in self.legs]


def _align(a1, a2, e, d) -> list[tuple[float, float]]:
    """All (alpha, beta) with R_a1(alpha) R_a2(beta) e = d (unit vectors; see module docstring)."""
    A = a1 @ e - (a1 @ a2) * (a2 @ e)
    B = a1 @ np.cross(a2, e)
    c = a1 @ d - (a1 @ a2) * (a2 @ e)
    R = np.hypot(A, B)
    if R < 1e-12 or abs(c) > R * (1 + 1e-12):
        return []
    phi, dev = np.arctan2(B, A), np.arccos(np.clip(c / R, -1.0, 1.0))
    out = []
    # Roots in a fixed order (phi + dev first), one root when they coincide: the C port
    # (src/piecewise.c) visits them in the same order, so ties in the cost resolve alike.
    for beta in (phi + dev,) if dev == 0.0 else (phi + dev, phi - dev):
        beta = (beta + np.pi) % (2 * np.pi) - np.pi
        v = e * np.cos(beta) + np.cross(a2, e) * np.sin(beta) + a2 * (a2 @ e) * (1 - np.cos(beta))
        vp, dp = v - a1 * (a1 @ v), d - a1 * (a1 @ d)
        alpha = float(np.arctan2(a1 @ np.cross(vp, dp), vp @ dp)) if np.linalg.norm(vp) > 1e-12 else 0.0
        out.append((alpha, float(beta)))
    return out


def plan_piecewise(vehicle, mask, x0: np.ndarray, x_goal: np.ndarray) -> Plan:
    """The leg sequence from rest state ``x0`` to rest state ``x_goal``; ValueError if the
    failure set leaves too few axes, or the goal attitude differs from the start attitude."""
    cap = capability(vehicle, mask)
    dof = vehicle.dof
    if not cap.plannable(dof):
        need = "two body torques and one body force" if dof == 6 else "one torque and one body force"
        failed = [int(i) + 1 for i in np.flatnonzero(mask)]
        raise ValueError(f"piecewise planner needs {need} in both directions; failed thrusters {failed} "
                         f"leave {cap.describe()}")
    x0, x_goal = np.asarray(x0, float), np.asarray(x_goal, float)
    nf = 3 if dof == 6 else 2
    rows = np.zeros(nf + (3 if dof == 6 else 1), bool)
    rows[list(cap.force_axes)] = True
    rows[[nf + i for i in cap.torque_axes]] = True
    delta = x_goal[0:nf] - x0[0:nf]
    dist = float(np.linalg.norm(delta))
    if dof == 6:
        if not np.allclose(np.abs(x0[6:10] @ x_goal[6:10]), 1.0, atol=1e-9):
            raise ValueError("piecewise planner: goal attitude must equal the start attitude "
                             "(thesis 4.3.1 plan)")
        return _plan_6dof(cap, rows, x0, x_goal, delta, dist)
    return _plan_3dof(cap, rows, x0, x_goal, delta, dist)


def replan(vehicle, mask, x: np.ndarray, x_goal: np.ndarray, last_axes: tuple[int, ...] = ()) -> Plan:
    """The plan from the rest state ``x`` at any attitude (a re-plan in flight). When the attitude differs
    from the goal's, each candidate of plan_piecewise from ``x``'s position at the goal attitude (its
    translation attitude q2 = R_a2(beta) R_a1(alpha) q_goal, its return rotations -beta, -alpha) gets its
    two outgoing rotations replaced by the proper Euler sequence a-b-a from ``x``'s attitude to q2
    (_euler_legs); the least total angle wins. The corrections are flown before the translation, whose
    position loop takes the stray velocity they leave, and the way back to the goal attitude is the two
    rotations of a plan from rest: a third return rotation, flown about the axis that turns the one-way
    force axis, leaves along it a velocity that no force can brake at the goal attitude (thruster 9
    failed, FDI isolation at 2-8 s: 0.2-0.8 mm/s along +y into the hold, 7 of 20 noisy runs drifted
    out of the band)."""
    x = np.asarray(x, float)
    if vehicle.dof == 6:
        x_goal = np.asarray(x_goal, float)
        x_same = x.copy()
        x_same[6:10] = x_goal[6:10]
        plan = plan_piecewise(vehicle, mask, x_same, x_goal)  # the capability check
        if np.allclose(np.abs(x[6:10] @ x_goal[6:10]), 1.0, atol=1e-9):
            return plan_piecewise(vehicle, mask, x, x_goal)
        delta = x_goal[0:3] - x[0:3]
        return _plan_6dof(plan.capability, plan.wrench_rows, x_same, x_goal, delta, float(np.linalg.norm(delta)),
                          q_start=x[6:10] / np.linalg.norm(x[6:10]), last_axes=last_axes)
    return plan_piecewise(vehicle, mask, x, x_goal)


def _qconj(q):
    return np.array([-q[0], -q[1], -q[2], q[3]])


def _return_legs(i1: int, i2: int, q2, qg, state) -> list[Leg]:
    """Rotations from q2 to qg about body axes a, b, a ((a, b) = (i2, i1) or (i1, i2)): the first two
    put the body a axis on the goal's (_align), the third about a closes the rest; least total angle."""
    I3 = np.eye(3)
    from sim_plant.dynamics import dcm

    best = None
    for a, b in ((i2, i1), (i1, i2)):
        d = dcm(q2) @ (dcm(qg).T @ I3[a])  # the goal's a axis in the q2 body frame
        for g1, g2 in _align(I3[a], I3[b], I3[a], d):
            qa = qmul(quat_from_axis_angle(I3[a], g1), q2)
            qb = qmul(quat_from_axis_angle(I3[b], g2), qa)
            qr = qmul(qg, _qconj(qb))
            g3 = float((2.0 * np.arctan2(qr[a], qr[3]) + np.pi) % (2 * np.pi) - np.pi)
            cost = abs(g1) + abs(g2) + abs(g3)
            if best is None or cost < best[0] - 1e-9:
                best = (cost, a, b, g1, g2, g3, qa, qb)
    _, a, b, g1, g2, g3, qa, qb = best
    return [Leg(LegKind.ROTATE, a, g1, state(qa)), Leg(LegKind.ROTATE, b, g2, state(qb)),
            Leg(LegKind.ROTATE, a, g3, state(np.asarray(qg, float)))]


def _euler_legs(torque_axes, q_from, q_to, state) -> tuple[float, list[Leg]]:
    """(total angle [rad], legs): the least-angle _return_legs from q_from to q_to over the pairs of
    ``torque_axes`` (in their order, the first pair kept on a tie)."""
    best = None
    for i in range(len(torque_axes)):
        for j in range(i + 1, len(torque_axes)):
            legs = _return_legs(torque_axes[i], torque_axes[j], q_from, q_to, state)
            cost = sum(abs(leg.angle) for leg in legs)
            if best is None or cost < best[0] - 1e-9:
                best = (cost, legs)
    return best


def _plan_6dof(cap, rows, x0, x_goal, delta, dist, q_start=None, last_axes=()) -> Plan:
    """The 6DOF plan from ``x0`` (at the goal attitude) to ``x_goal``. ``q_start``: the body's attitude
    when it differs from x0's (replan): the outgoing rotations are then _euler_legs from q_start to
    the candidate's translation attitude, and their angle counts in its cost."""
    from sim_plant.dynamics import dcm

    I3 = np.eye(3)
    q0 = x0[6:10] / np.linalg.norm(x0[6:10])
    r0, rg = x0[0:3], x_goal[0:3]

    def state(r, q):
        x = x_goal.copy()
        x[0:3], x[6:10] = r, q
        return x

    best = None
    if dist > 0:
        d_body = dcm(q0) @ (delta / dist)
        for i1 in cap.torque_axes:
            for i2 in cap.torque_axes:
                if i1 == i2:
                    continue
                for fa in cap.force_axes:
                    for sgn in (1, -1):
                        for alpha, beta in _align(I3[i1], I3[i2], sgn * I3[fa], d_body):
                            cost, pre = abs(alpha) + abs(beta), None
                            if q_start is not None:
                                q1 = qmul(quat_from_axis_angle(I3[i1], alpha), q0)
                                q2 = qmul(quat_from_axis_angle(I3[i2], beta), q1)
                                c_pre, pre = _euler_legs(cap.torque_axes, q_start, q2, lambda q: state(r0, q))
                                cost += c_pre
                            rank = 0 if not last_axes or i1 in last_axes else 1
                            if best is None or rank < best[0][0] or (rank == best[0][0] and cost < best[0][1] - 1e-9):
                                best = ((rank, cost), i1, i2, fa, sgn, alpha, beta, pre)
    if best is None:  # no translation needed (or degenerate): hold the goal (after turning to its attitude)
        fa = cap.force_axes[0]
        legs = [] if q_start is None else _euler_legs(cap.torque_axes, q_start, q0, lambda q: state(rg, q))[1]
        legs = [leg for leg in legs if abs(leg.angle) > 1e-9] + [Leg(LegKind.TRANSLATE, fa, 0.0, x_goal.copy())]
        return Plan(cap, fa, 1, tuple(legs), rows)
    _, i1, i2, fa, sgn, alpha, beta, pre = best
    q1 = qmul(quat_from_axis_angle(I3[i1], alpha), q0)
    q2 = qmul(quat_from_axis_angle(I3[i2], beta), q1)
    legs = (pre if pre is not None else
            [Leg(LegKind.ROTATE, i1, alpha, state(r0, q1)), Leg(LegKind.ROTATE, i2, beta, state(r0, q2))])
    legs += [Leg(LegKind.TRANSLATE, fa, 0.0, state(rg, q2)), Leg(LegKind.ROTATE, i2, -beta, state(rg, q1)),
             Leg(LegKind.ROTATE, i1, -alpha, state(rg, x_goal[6:10]))]
    legs = [leg for leg in legs if leg.kind is LegKind.TRANSLATE or abs(leg.angle) > 1e-9]
    return Plan(cap, fa, sgn, tuple(legs), rows)


def _plan_3dof(cap, rows, x0, x_goal, delta, dist) -> Plan:
    th0 = float(x0[4])
    best = None
    for fa in cap.force_axes:
        for sgn in (1, -1):
            e_ang = fa * np.pi / 2 + (0.0 if sgn > 0 else np.pi)  # body angle of the force direction
            a = np.arctan2(delta[1], delta[0]) - th0 - e_ang if dist > 0 else 0.0
            a = (a + np.pi) % (2 * np.pi) - np.pi
            if best is None or abs(a) < abs(best[2]) - 1e-9:
                best = (fa, sgn, a)
    fa, sgn, a = best

    def state(r, th):
        x = x_goal.copy()
        x[0:2], x[4] = r, th
        return x

    legs = [Leg(LegKind.ROTATE, 2, a, state(x0[0:2], th0 + a)), Leg(LegKind.TRANSLATE, fa, 0.0,
            state(x_goal[0:2], th0 + a)), Leg(LegKind.ROTATE, 2, -a, state(x_goal[0:2], float(x_goal[4])))]
    legs = [leg for leg in legs if leg.kind is LegKind.TRANSLATE or abs(leg.angle) > 1e-9]
    return Plan(cap, fa, sgn, tuple(legs), rows)


def pure_force_capacities(vehicle, mask, axis: int) -> tuple[float, float]:
    """Largest pure body force [N] along +axis and along -axis (zero torque and no other force).

    Bisection on the cone-membership test of ``capability`` with the thruster bounds:
    s is attainable iff min |B u - s e|, 0 <= u <= u_hi, is zero. A direction the thrusters
    outside ``mask`` cannot produce purely has capacity 0 (to the bisection's resolution).
    """
    B = vehicle.B_thrusters()
    hi = np.where(np.asarray(mask, bool), 0.0, vehicle.u_pair_max)
    caps = []
    for sgn in (1.0, -1.0):
        lo_s, hi_s = 0.0, float(hi.sum())
        for _ in range(40):
            mid = 0.5 * (lo_s + hi_s)
            target = np.zeros(B.shape[0])
            target[axis] = sgn * mid
            x = solve_bounded_lsq(B, target, np.zeros_like(hi), hi).x
            attainable = np.linalg.norm(B @ x - target) <= 1e-9 * max(mid, 1e-12)
            lo_s, hi_s = (mid, hi_s) if attainable else (lo_s, mid)
        caps.append(lo_s)
    return caps[0], caps[1]


def pure_force_capacity(vehicle, mask, axis: int) -> float:
    """Largest pure body force [N] along +axis and -axis (the smaller of the two), zero torque."""
    return min(pure_force_capacities(vehicle, mask, axis))


class PiecewiseController:
    """Tracks a ``Plan`` leg by leg with PD + active-set allocation. ``step(k, t, x)`` -> forces [N].

    force_fraction : each commanded body force component is clipped to this
    fraction of that axis's pure-force capacity, so the thrusters keep some
    authority for the attitude loop. Without it (1.0) a saturated translation
    starves the torque, the thrust tilts by a few tenths of a degree, and the
    resulting cross-track velocity along the unavailable body force axis can
    never be removed (a slow drift out of the 5 cm band).

    Robustness to the truth model (thruster magnitude and direction errors, inertia errors):

    * Torque. The attitude loop commands every body torque through the active-set allocator with
      the thesis 6.1.2 weights (0.95 per torque row, 0.05 per force row). About an axis without a
      pure torque both ways (thruster 9 failed: z) the remaining thrusters still give either sign
      at a small cost in force (thruster 4 alone: -z torque with +y force), so the rate and angle
      that misaligned thrusters leave there are corrected instead of turning the body away from
      the leg's attitude for ever. An axis where no working thruster gives one of the signs
      (thrusters 4 and 9 failed: no -z torque at all) only brakes its rate (the PD's damping term):
      a push toward the reference could overshoot where nothing pushes back.
    * Forces likewise: bidirectional axes get the position loop's force; an axis with a pure force
      one way only (thruster 9 failed: +y) only brakes the velocity, in that direction.
    * Thrust vectoring on the translation leg. A misaligned thruster pushes a few per cent of the
      along-track force across track, also along body axes with no pure force, where the position
      loop cannot push back. As on a single-thrust-axis vehicle, the translation leg's attitude
      reference is tilted so that the force axis e_f points along the position loop's inertial force
      f (in the plane of e_f and each unavailable force axis e_u, by a rotation about the available
      torque axis e_f x e_u):
          theta = atan(f_u sat(f_f) / f_lim^2),   |theta| <= tilt_max_deg,
      with f_f, f_u the components of f in the leg reference's body frame, f_lim the force axis's
      clip and sat(f_f) = f_f clipped to +-f_lim, the along-track force flown. At full thrust e_f
      then points along f (tan theta = f_u / f_lim); as the along-track force fades the tilt fades
      with it (no sign flip when f_f crosses zero). The leg ends on its errors to the tilted reference.

    ``leg_log`` records (time [s], leg index, label) at every leg start;
    ``summary_extra()`` reports the plan for the run summary.
    """

    name = "piecewise"

    def __init__(self, vehicle, mask, x0, x_goal, gains: PDGains | None = None,
                 tol: LegTolerances | None = None, force_fraction: float = 0.8, tilt_max_deg: float = 10.0,
                 gate_deg: float = 1.0, v_bias_m_s: float = 0.0005,
                 hold_offset_m: float = 0.02, hold_deadband_deg: float = 1.0,
                 hold_deadband_pure_deg: float = 0.5, hold_deadband_m: float = 0.006,
                 v_cruise_m_s: float = 0.04, return_carrot_deg: float = 20.0, v_margin_m_s: float = 0.003):
        if not 0.0 < force_fraction <= 1.0:
            raise ValueError(f"force_fraction must be in (0, 1], got {force_fraction}")
        self.v = vehicle
        nf = 3 if vehicle.dof == 6 else 2
        self._nf = nf
        caps = np.array([pure_force_capacities(vehicle, mask, i) for i in range(nf)])
        # per axis [N]: +f_hi / -f_lo allowed; a one-way axis (pure force in one direction only)
        # is used that way, the other direction is 0; f_lim: the bidirectional axes' clip
        self._f_hi, self._f_lo = force_fraction * caps[:, 0], force_fraction * caps[:, 1]
        self._mask, self._x0 = np.asarray(mask, bool).copy(), np.asarray(x0, float).copy()
        self._goal = self._hold_point(x_goal, hold_offset_m)
        self.plan = plan_piecewise(vehicle, mask, x0, self._goal)
        self.tol = tol or LegTolerances()
        self._started = self.nulling = False
        self._f_lim = np.where(self.plan.wrench_rows[:nf], np.minimum(self._f_hi, self._f_lo), 0.0)
        self._tilt_max = np.radians(tilt_max_deg)
        # torque rows the PD drives in full: some working thruster gives each sign (purely or not)
        B = vehicle.B_thrusters()[nf:, ~np.asarray(mask, bool)]
        self._tq_pd = np.any(B > 0.0, axis=1) & np.any(B < 0.0, axis=1)
        tcaps = np.array([pure_force_capacities(vehicle, mask, nf + i) for i in range(B.shape[0])])
        self._t_hi, self._t_lo = tcaps[:, 0], tcaps[:, 1]  # pure torque capacity per sign [N m]
        self.gate_deg, self.v_bias, self.hold_deadband_deg = gate_deg, v_bias_m_s, hold_deadband_deg
        self.hold_deadband_pure_deg, self.hold_deadband_m = hold_deadband_pure_deg, hold_deadband_m
        self.v_cruise, self.return_carrot_deg, self.v_margin = v_cruise_m_s, return_carrot_deg, v_margin_m_s
        # one-way force axes (a pure force one way only): s_one = the sign it pushes, 0 elsewhere
        self._s_one = np.where((self._f_hi > 0.0) & (self._f_lo > 0.0), 0.0,
                               np.where(self._f_hi > 0.0, 1.0, np.where(self._f_lo > 0.0, -1.0, 0.0)))
        self.pd = PDController(vehicle, ActiveSetAllocator(vehicle, mask, weights=tuned_weights(vehicle)),
                               self.plan.legs[0].x_ref, gains, name="piecewise")
        self.i = 0
        self.ref = self.plan.legs[0].x_ref  # the current leg's (for translation: tilted) reference
        self.leg_log: list[tuple[float, int, str]] = [(0.0, 0, self.plan.legs[0].label())]

    def _hold_point(self, x_goal, offset: float) -> np.ndarray:
        """The goal moved by ``offset`` [m] against each one-way force axis of the goal attitude (a
        pure force along s e_u only brakes motion along -s e_u: resting on that side, a drift the
        thrusters cannot stop has the whole band to cross, and one they can stop is braked)."""
        x = np.array(x_goal, float)
        nf = self._nf
        s_one = np.where(self._f_hi > 0.0, 1.0, np.where(self._f_lo > 0.0, -1.0, 0.0))
        d_body = np.where((self._f_hi > 0.0) & (self._f_lo > 0.0), 0.0, -s_one * offset)
        R = dcm(x[6:10]).T if nf == 3 else rot2(x[4])  # body -> inertial at the goal attitude
        x[0:nf] = x[0:nf] + R @ d_body
        return x

    def _after_translation(self) -> bool:
        """The current leg comes after the plan's translation (a return rotation or the hold)."""
        return any(leg.kind is LegKind.TRANSLATE for leg in self.plan.legs[:self.i])

    def _att_carrot(self, x: np.ndarray) -> np.ndarray:
        """The rotation leg's reference with its attitude at most return_carrot_deg from the current one
        (along the shortest rotation): the PD then turns at about (wn / 2 zeta) of that per second, and the
        couples' stray force (thrust magnitude and direction errors, a share of each firing) stays small."""
        ref = self.ref.copy()
        lim = np.radians(self.return_carrot_deg)
        if self._nf == 3:
            qn = x[6:10] / np.linalg.norm(x[6:10])
            qe = qmul(ref[6:10], _qconj(qn))  # ref = qe (x) q
            if qe[3] < 0.0:
                qe = -qe
            vn = float(np.linalg.norm(qe[0:3]))
            if 2.0 * np.arctan2(vn, qe[3]) > lim:
                ref[6:10] = qmul(quat_from_axis_angle(qe[0:3] / vn, lim), qn)
        else:
            d = (ref[4] - x[4] + np.pi) % (2 * np.pi) - np.pi
            if abs(d) > lim:
                ref[4] = x[4] + np.sign(d) * lim
        return ref

    def _v_ref(self, x: np.ndarray) -> np.ndarray:
        """The velocity the brake aims at [m/s, inertial]: the reference's, except in a return rotation
        (after the translation, before the hold): along each one-way axis e_u of the goal attitude
        (s_u: the sign its pure force pushes) the velocity is kept on the side that force brakes, at least
        v_margin there, s_u (e_u . v_ref) = min(s_u (e_u . v), -v_margin), while the position is on the
        unbraked side of the hold point (s_u e_u . (r - r_hold) > 0). Beyond it the aim is 0 both ways: the
        body is not pushed further, and a motion toward the braked side is braked too (left alone, a drift
        of 1.35 mm/s through the 30 s of the return rotations carried the body 3.4 cm past the hold point,
        out of the band on the side where no force pushes back). At the goal attitude a velocity along
        +s_u e_u has no stopping force, and the rotations still to fly add a stray velocity of either sign;
        a margin on the braked side absorbs it, the hold then brakes it."""
        nf = self._nf
        v_ref = self.ref[nf:2 * nf].copy()
        if self.v_margin <= 0.0 or self.i == len(self.plan.legs) - 1 or not self._after_translation():
            return v_ref
        R = dcm(self._goal[6:10]).T if nf == 3 else rot2(self._goal[4])  # goal body -> inertial
        for u in np.flatnonzero(self._s_one):
            e, s = R[:, u], self._s_one[u]
            above = s * float(e @ (x[0:nf] - self._goal[0:nf])) > 0.0
            v_ref = v_ref + e * (s * min(s * float(e @ x[nf:2 * nf]), -self.v_margin) if above else 0.0)
        return v_ref

    def _leg_done(self, x: np.ndarray) -> bool:
        leg, tol = self.plan.legs[self.i], self.tol
        pe, ae, sp, rt = errors(self.v.dof, x, self.ref)
        if leg.kind is LegKind.ROTATE:
            return ae <= tol.attitude_deg and rt <= tol.rate_deg_s
        # position: only along the body axes with a force both ways (the leg reference's frame); the
        # thrust vectoring trims the others only while thrusting, and a leg that waited for them
        # could wait for ever (the hold point's offset leaves that error the band to use)
        nf = self._nf
        C = dcm(self.ref[6:10]) if nf == 3 else rot2(self.ref[4]).T
        pe = float(np.linalg.norm(np.where(self.plan.wrench_rows[:nf], C @ (x[0:nf] - self.ref[0:nf]), 0.0)))
        # speed likewise, plus a one-way axis's component on the side its force brakes: a drift the other
        # way has no stopping force in this attitude, and waiting for it to fade stalls the leg for ever
        # (the re-plan rule below then takes the position error it leaves)
        vb = C @ (x[nf:2 * nf] - self.ref[nf:2 * nf])
        sp = float(np.linalg.norm(np.where(self.plan.wrench_rows[:nf] | (self._s_one * vb < 0.0), vb, 0.0)))
        return (pe <= tol.position_m and sp <= tol.speed_m_s
                and ae <= tol.attitude_deg and rt <= tol.rate_deg_s)

    def _tilted(self, k: int, x: np.ndarray) -> np.ndarray:
        """The translation leg's reference, tilted toward the position loop's force (class doc)."""
        leg, nf, fa = self.plan.legs[self.i], self._nf, self.plan.force_axis
        ref = leg.x_ref.copy()
        # carrot: the position reference at most L = (2 zeta / wn) v_cruise ahead, so that the position
        # loop asks for at most v_cruise and the leg can stop in time even when the gate holds the thrust
        g = self.pd.g
        d = ref[0:nf] - x[0:nf]
        L = 2 * g.zeta_pos / g.wn_pos * self.v_cruise
        dn = float(np.linalg.norm(d))
        if dn > L:
            ref[0:nf] = x[0:nf] + d * (L / dn)
        self.pd.set_reference(ref)
        f_in = self.pd.sample_force(k, x)
        f = (dcm(ref[6:10]) if nf == 3 else rot2(ref[4]).T) @ f_in  # in the leg reference's body frame
        torques = self.plan.capability.torque_axes
        for u in range(nf):
            if self.plan.wrench_rows[u]:
                continue
            # body rotation axis e_f x e_u = s e_a (3DOF: x cross y = +z)
            a, s = (3 - fa - u, 1.0 if (u - fa) % 3 == 1 else -1.0) if nf == 3 else (0, 1.0 if fa == 0 else -1.0)
            if a not in torques:
                continue
            lim = self._f_lim[fa]
            # one-way axis: aim the cross-track velocity at -s v_bias, the side its pure force brakes
            s_u = 1.0 if self._f_hi[u] > 0.0 else (-1.0 if self._f_lo[u] > 0.0 else 0.0)
            fu = f[u] - s_u * (2 * self.pd.g.zeta_pos * self.pd.g.wn_pos * self.v.mass) * self.v_bias
            theta = np.arctan(fu * float(np.clip(f[fa], -lim, lim)) / (lim * lim))
            theta = float(np.clip(theta, -self._tilt_max, self._tilt_max))
            if nf == 3:
                ref[6:10] = qmul(quat_from_axis_angle(np.eye(3)[a], s * theta), ref[6:10])
            else:
                ref[4] = ref[4] + s * theta
        return ref

    def _null_step(self, t: float, x: np.ndarray) -> np.ndarray | None:
        """Rate nulling before a re-plan: brake every rate and velocity (damping terms only); once the
        rate and the brakable speed are inside the leg tolerances, re-plan from the state at rest (replan)
        and return None."""
        tol, nf, g, v = self.tol, self._nf, self.pd.g, self.v
        nx = x.size
        # the rate test counts the axes whose braking torque has a pure sign: a rate whose brake needs an
        # impure torque (thruster 9 failed: a +z rate, braked only by thruster 4 with +y force) gets an
        # allocator answer below the on-time quantum and would hold the nulling for ever; the new plan's
        # attitude PD takes it (its angle term asks for more)
        w_b = x[nx - (3 if nf == 3 else 1):]
        pure = np.where(w_b < 0.0, self._t_hi > 0.0, np.where(w_b > 0.0, self._t_lo > 0.0, True))
        # likewise the speed test counts the body velocity components the clipped brake below acts on (a
        # bidirectional axis, a one-way axis on the side its force brakes): the plan starts from rest, and
        # a velocity left when the rates are nulled carries the body away from the plan's start during its
        # first rotations (a switch from the MPC at 22 s, 9 mm/s left: 28 cm off before the translation)
        R = dcm(x[6:10]) if nf == 3 else rot2(x[4]).T
        vb = R @ x[nf:2 * nf]
        brakable = ((self._f_hi > 0.0) & (self._f_lo > 0.0)) | (self._s_one * vb < 0.0)
        if (float(np.degrees(np.linalg.norm(np.where(pure, w_b, 0.0)))) <= tol.rate_deg_s
                and float(np.linalg.norm(np.where(brakable, vb, 0.0))) <= tol.speed_m_s):
            xr = x.copy()
            xr[nf:2 * nf] = 0.0
            xr[nx - (3 if nf == 3 else 1):] = 0.0
            last = tuple(int(u) for u in np.flatnonzero(self._s_one))  # replan: the last rotation about a one-way axis
            self.plan, self.i, self.nulling = replan(v, self._mask, xr, self._goal, last), 0, False
            self.ref = self.plan.legs[0].x_ref
            self.pd.set_reference(self.ref, resample=True)
            self.leg_log.append((float(t), 0, "re-plan: " + self.plan.legs[0].label()))
            return None
        J = np.asarray(v.inertia, float)
        R = dcm(x[6:10]) if nf == 3 else rot2(x[4]).T
        w = np.concatenate([-(2 * g.zeta_pos * g.wn_pos * v.mass) * (R @ x[nf:2 * nf]),
                            -(2 * g.zeta_att * g.wn_att) * J * x[nx - J.size:]])
        w[:nf] = np.clip(w[:nf], -self._f_lo, self._f_hi)
        return self.pd.allocate(w)

    def step(self, k: int, t: float, x: np.ndarray) -> np.ndarray:
        # Re-planning rule: flown from a state that is not at rest at the plan's start (outside the
        # SPEC 5 band around it: a controller switch or a rebuild mid-flight), null the rates first,
        # then plan from there.
        if not self._started:
            self._started = True
            band = Tolerances()
            e = errors(self.v.dof, x, self._x0)
            self.nulling = not (e[0] <= band.position_m and e[1] <= band.attitude_deg
                                and e[2] <= band.speed_m_s and e[3] <= band.rate_deg_s)
            if self.nulling:
                self.leg_log.append((float(t), -1, "null rates"))
        # ... and when a translation ends (on its bidirectional axes) farther than the band from its
        # target, the error along the others is left for a new plan from here
        leg, nf = self.plan.legs[self.i], self._nf
        if (not self.nulling and leg.kind is LegKind.TRANSLATE and self.i < len(self.plan.legs) - 1
                and self._leg_done(x) and np.linalg.norm(x[0:nf] - leg.x_ref[0:nf]) > Tolerances().position_m):
            self.nulling = True
            self.leg_log.append((float(t), -1, "null rates"))
        if self.nulling:
            f = self._null_step(t, x)
            if f is not None:
                return f
        # Leg logic: advance (one leg per period) when the current, non-final leg is inside
        # its tolerances; the PD loops then resample at once against the new reference.
        if self.i < len(self.plan.legs) - 1 and self._leg_done(x):
            self.i += 1
            self.ref = self.plan.legs[self.i].x_ref
            self.pd.set_reference(self.ref, resample=True)
            self.leg_log.append((float(t), self.i, self.plan.legs[self.i].label()))
        gate = 1.0
        if self.plan.legs[self.i].kind is LegKind.TRANSLATE:
            self.ref = self._tilted(k, x)
            self.pd.set_reference(self.ref)
            ae = errors(self.v.dof, x, self.ref)[1]
            gate = min(1.0, self.gate_deg / ae) if ae > 0.0 else 1.0
        rot_carrot = (self.plan.legs[self.i].kind is LegKind.ROTATE and self.return_carrot_deg > 0.0
                      and self._after_translation())
        if rot_carrot:  # a return rotation turns slowly (_att_carrot)
            self.pd.set_reference(self._att_carrot(x))
        w = self.pd.wrench(k, t, x)
        if rot_carrot:
            self.pd.set_reference(self.ref)
        nf = self._f_lim.size
        # forces: the pure-force directions only, clipped to keep attitude authority (class doc); an
        # axis with a pure force one way only only brakes (velocity term; it could push the body
        # toward the goal but never stop it there)
        g, v = self.pd.g, self.v
        R = dcm(x[6:10]) if nf == 3 else rot2(x[4]).T
        brake = -(2 * g.zeta_pos * g.wn_pos * v.mass) * (R @ (x[nf:2 * nf] - self._v_ref(x)))
        # while a rotation leg turns the body (attitude error above its tolerance) the position loop
        # only brakes too: a push along a turning body axis would leave a velocity along axes that
        # may have no pure force to stop it; the position is corrected once the attitude has settled
        turning = (self.plan.legs[self.i].kind is LegKind.ROTATE
                   and errors(v.dof, x, self.ref)[1] > self.tol.attitude_deg)
        w[:nf] = np.where(self.plan.wrench_rows[:nf] & (not turning), w[:nf], brake)
        w[:nf] = np.clip(w[:nf], -self._f_lo, self._f_hi) * gate
        # torques: an axis without a pure torque both ways only brakes its rate (the damping term),
        # through the weighted allocator as far as the thrusters allow
        J, nx = np.asarray(v.inertia, float), x.size
        w_rate = x[nx - J.size:] - self.ref[nx - J.size:]
        w[nf:] = np.where(self._tq_pd, w[nf:], -(2 * g.zeta_att * g.wn_att) * J * w_rate)
        # holding the goal (last leg, attitude settled): a torque of a sign no thruster set gives purely
        # costs a force the hold may not be able to undo (thruster 9 failed: -z torque comes with +y
        # force); answer such torques only above the PD torque of a hold_deadband_deg error, by their
        # excess, so that the estimate's noise does not add up to a drift. The other torques and the
        # bidirectional forces likewise above the PD answer to hold_deadband_pure_deg and hold_deadband_m
        # (about 2.5 and 4 sigma of the hold's estimate noise, 0.2 deg and 1.5 mm): chasing that noise
        # fired short pulses all through the hold, each misaligned thrust (the truth model's 1 deg) added a
        # stray force along the one-way axis, and every short firing of a thruster not judged for 10 s drew
        # an FDI test pulse on a pair (thruster 9 failed, seeds 0 and 19: 51-55 pulses and 3 um/s^2 along
        # +y in the hold, out of the band before 300 s; with the dead-band 8-25 pulses and 0.5-1 um/s^2)
        if self.i == len(self.plan.legs) - 1 and not turning:
            db = g.wn_att ** 2 * J * np.radians(self.hold_deadband_deg)
            db_pure = g.wn_att ** 2 * J * np.radians(self.hold_deadband_pure_deg)
            t = w[nf:]
            impure = ((t > 0.0) & (self._t_hi <= 0.0)) | ((t < 0.0) & (self._t_lo <= 0.0))
            w[nf:] = np.sign(t) * np.maximum(np.abs(t) - np.where(impure, db, db_pure), 0.0)
            f_db = v.mass * g.wn_pos ** 2 * self.hold_deadband_m
            fw = w[:nf]
            w[:nf] = np.where(self.plan.wrench_rows[:nf], np.sign(fw) * np.maximum(np.abs(fw) - f_db, 0.0), fw)
        return self.pd.allocate(w)

    def summary_extra(self) -> dict:
        sign = "+" if self.plan.force_sign > 0 else "-"
        return {"plan": {"legs": self.plan.describe(),
                         "force_axis": sign + AXES[self.plan.force_axis],
                         "leg_start_times_s": [t for t, _, _ in self.leg_log],
                         "legs_completed": self.i}}
