"""Typed views of the TFR messages, and the thruster-schedule split / reassembly / validation.

Schedule layout on the wire (TFR_SCHEDULE, 48 float32 values per part)::

    steps_per_part = 48 // n_channels           (6DOF: 4 thruster steps or 8 pair steps)
    part p carries steps  p*steps_per_part .. min(n_steps, (p+1)*steps_per_part) - 1
    u[(s - first_step) * n_channels + j] = control of step s, channel j   [N]
    unused entries NaN; every part repeats the metadata.

Step s is applied during periods k_start + s*step_periods .. k_start + (s+1)*step_periods - 1.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from protocol.mavlink import dialect

_D = dialect()
# Sizes and units from protocol/tfr.xml (TFR_REQUEST_LIMITS, TFR_SCHEDULE_LIMITS): the one source
# the C firmware compiles against too.
VALUES_PER_PART = _D.TFR_SCHEDULE_VALUES_PER_PART
MAX_STEPS = _D.TFR_SCHEDULE_MAX_STEPS
MAX_PARTS = _D.TFR_SCHEDULE_MAX_PARTS
MAX_PENDING = _D.TFR_SCHEDULE_MAX_PENDING
"""Partial schedules kept at once by the assembler."""
STATE_LEN = 13
ON_TIME_UNIT_S = 1.0 / _D.TFR_ON_TIME_UNITS_PER_S
"""Unit of TFR_SCHEDULE_REQUEST.on_time [s] (0.1 ms; the same double as 1e-4)."""
ON_TIME_UNUSED = 0xFFFF
REQUEST_ON_TIME_SLOTS = _D.TFR_REQUEST_ON_TIME_SLOTS


class Vehicle(enum.IntEnum):
    """TFR_VEHICLE; ``n_thrusters`` and ``state_len`` follow from it."""

    SIXDOF = 1
    THREEDOF = 2

    @property
    def n_thrusters(self) -> int:
        return 12 if self is Vehicle.SIXDOF else 6

    @property
    def state_len(self) -> int:
        return 13 if self is Vehicle.SIXDOF else 6


class Layout(enum.IntEnum):
    """TFR_CONTROL_LAYOUT: one value per thruster, or per bilateral pair."""

    THRUSTERS = 0
    PAIRS = 1


class SolverStatus(enum.IntEnum):
    OPTIMAL = 0
    MAX_ITER = 1
    DEADLINE = 2
    INFEASIBLE = 3
    NUMERICAL_ERROR = 4


class ScheduleResult(enum.IntEnum):
    """TFR_SCHEDULE_RESULT: 0 = accepted, otherwise the nack reason (same values as tfr.xml)."""

    ACCEPTED = 0
    LATE = 1
    INCOMPLETE = 2
    MALFORMED = 3
    NAN = 4
    OVERSIZE = 5
    FAILED_THRUSTER = 6
    UNSIGNED = 7
    BAD_SIGNATURE = 8
    REPLAY = 9
    WRONG_VEHICLE = 10
    OUT_OF_RANGE = 11
    DUPLICATE = 12
    STALE = 13


class SatMode(enum.IntEnum):
    BOOT = 0
    IDLE = 1
    MPC = 2
    SAFE_NULL = 3
    SAFE_FALLBACK = 4
    LOCAL = 5


def _dialect_enum(cls_name: str, xml_name: str, prefix: str) -> type[enum.IntEnum]:
    """An IntEnum of a tfr.xml enum, read from the generated dialect (names without ``prefix``)."""
    entries = dialect().enums[xml_name]
    return enum.IntEnum(cls_name, {e.name.removeprefix(prefix): int(v) for v, e in sorted(entries.items())
                                   if not e.name.endswith("_ENUM_END")})


CommandResult = _dialect_enum("CommandResult", "TFR_COMMAND_RESULT", "TFR_COMMAND_")
"""TFR_COMMAND_RESULT: ACCEPTED = 0, DUPLICATE, STALE, WRONG_VEHICLE, UNKNOWN_CONTROLLER, NO_TARGET, ..."""
Controller = _dialect_enum("Controller", "TFR_CONTROLLER", "TFR_CONTROLLER_")
"""TFR_CONTROLLER: MPC = 0, PD_MIX, PD_PINV, PD_ACTIVE_SET, PD_ACTIVE_SET_WEIGHTED, PIECEWISE, SAFE."""
ThrusterState = _dialect_enum("ThrusterState", "TFR_THRUSTER_STATE", "TFR_THRUSTER_")
"""TFR_THRUSTER_STATE: UNKNOWN = 0, OK, FAILED_OFF, FAILED_ON, DEGRADED, MISALIGNED."""
COMMAND_MSG_IDS = {n: getattr(dialect(), f"MAVLINK_MSG_ID_{n}")
                   for n in ("TFR_TARGET_STATE", "TFR_CONTROLLER_SELECT", "TFR_FAILURE_MASK")}
"""Ground-to-satellite commands (TFR_COMMAND_ACK.command names one of these ids)."""


def controller_name(c: int) -> str:
    """CLI name of a TFR_CONTROLLER value: "mpc", "pd-mix", ..., "piecewise", "safe"."""
    return Controller(c).name.lower().replace("_", "-")


class ScheduleError(ValueError):
    """A schedule that cannot be sent or was refused: carries the nack ``result`` and ``detail``."""

    def __init__(self, result: ScheduleResult, message: str, detail: int = 0) -> None:
        super().__init__(f"{result.name}: {message}")
        self.result = result
        self.detail = detail


def _state_array(x: Any, vehicle: Vehicle) -> list[float]:
    """Pad a state vector to 13 float32 entries with NaN; the used part must have state_len entries."""
    x = np.asarray(x, dtype=float).ravel()
    if x.size != vehicle.state_len:
        raise ValueError(f"{vehicle.name} state has {vehicle.state_len} entries, got {x.size}")
    return list(x) + [math.nan] * (STATE_LEN - x.size)


# ---------------------------------------------------------------- state estimate / request


@dataclass(frozen=True)
class StateEstimate:
    """TFR_STATE_ESTIMATE. x: state (13 for 6DOF, 6 for 3DOF; units in tfr.xml); propellant: tank fraction."""

    time_us: int
    k: int
    vehicle: Vehicle
    x: np.ndarray
    failure_mask: int = 0
    propellant: float = math.nan
    mode: SatMode = SatMode.MPC

    def to_message(self) -> Any:
        return dialect().MAVLink_tfr_state_estimate_message(
            self.time_us, self.k, _state_array(self.x, self.vehicle), self.propellant,
            self.failure_mask, int(self.vehicle), int(self.mode))

    @classmethod
    def from_message(cls, m: Any) -> StateEstimate:
        v = Vehicle(m.vehicle)
        return cls(m.time_us, m.k, v, np.array(m.x[: v.state_len]), m.failure_mask, m.propellant, SatMode(m.mode))


@dataclass(frozen=True)
class ScheduleRequest:
    """TFR_SCHEDULE_REQUEST (thesis 5.3): state at period k + on-times committed for k..k+c-1.

    on_time_s: array (c, n_thrusters) of valve on-times [s], quantised to 0.1 ms on the wire.
    disturbance: the filter's constant inertial disturbance acceleration estimate (3,) [m/s^2]
    (3DOF: x, y, 0), float32 on the wire; disturbance_sigma its 1-sigma per axis [m/s^2], 0: none.
    """

    time_us: int
    k: int
    vehicle: Vehicle
    x: np.ndarray
    on_time_s: np.ndarray
    failure_mask: int = 0
    mode: SatMode = SatMode.MPC
    disturbance: tuple[float, float, float] = (0.0, 0.0, 0.0)
    disturbance_sigma: float = 0.0

    def to_message(self) -> Any:
        n = self.vehicle.n_thrusters
        on = np.asarray(self.on_time_s, dtype=float).reshape(-1, n) if np.size(self.on_time_s) else np.zeros((0, n))
        if on.size > REQUEST_ON_TIME_SLOTS:
            raise ValueError(f"{on.shape[0]} periods x {n} thrusters exceed the {REQUEST_ON_TIME_SLOTS} on-time slots")
        if not np.all(np.isfinite(on)) or np.any(on < 0) or np.any(on > 6.5534):
            raise ValueError("on-times must be finite and within 0..6.5534 s")
        raw = [int(round(t / ON_TIME_UNIT_S)) for t in on.ravel()]
        raw += [ON_TIME_UNUSED] * (REQUEST_ON_TIME_SLOTS - len(raw))
        d = np.zeros(3)
        d[: np.size(self.disturbance)] = np.asarray(self.disturbance, float).reshape(-1)[:3]
        if not (np.all(np.isfinite(d)) and np.isfinite(self.disturbance_sigma) and self.disturbance_sigma >= 0):
            raise ValueError("disturbance must be finite and its sigma finite and >= 0")
        return dialect().MAVLink_tfr_schedule_request_message(
            self.time_us, self.k, _state_array(self.x, self.vehicle), raw, self.failure_mask,
            int(self.vehicle), on.shape[0], n, int(self.mode), [float(a) for a in d], float(self.disturbance_sigma))

    @classmethod
    def from_message(cls, m: Any) -> ScheduleRequest:
        """Decode and validate; raises ValueError (never returns a request with NaN state)."""
        try:
            v = Vehicle(m.vehicle)
        except ValueError as e:
            raise ValueError(f"unknown vehicle {m.vehicle}") from e
        if m.n_thrusters != v.n_thrusters or m.update_factor * m.n_thrusters > REQUEST_ON_TIME_SLOTS:
            raise ValueError(f"bad request counts c={m.update_factor} n_thrusters={m.n_thrusters}")
        x = np.array(m.x[: v.state_len], dtype=float)
        if not np.all(np.isfinite(x)):
            raise ValueError(f"request for k={m.k} has a non-finite state {x.tolist()}")
        raw = np.array(m.on_time[: m.update_factor * m.n_thrusters], dtype=float)
        if np.any(raw == ON_TIME_UNUSED):
            raise ValueError("request marks a committed on-time as unused")
        on = (raw * ON_TIME_UNIT_S).reshape(m.update_factor, m.n_thrusters)
        d = tuple(float(a) for a in m.disturbance)
        sd = float(m.disturbance_sigma)
        if not (np.all(np.isfinite(d)) and np.isfinite(sd) and sd >= 0):
            d, sd = (0.0, 0.0, 0.0), 0.0  # an unusable estimate: none (the MPC models no disturbance)
        return cls(m.time_us, m.k, v, x, on, m.failure_mask, SatMode(m.mode), d, sd)


@dataclass(frozen=True)
class ScheduleAck:
    """TFR_SCHEDULE_ACK: verdict on a schedule id."""

    time_us: int
    schedule_id: int
    k_start: int
    k_now: int
    result: ScheduleResult
    rejected_total: int = 0
    parts_received: int = 0
    detail: int = 0

    def to_message(self) -> Any:
        return dialect().MAVLink_tfr_schedule_ack_message(
            self.time_us, self.schedule_id, self.k_start, self.k_now, self.rejected_total,
            int(self.result), self.parts_received, self.detail)

    @classmethod
    def from_message(cls, m: Any) -> ScheduleAck:
        return cls(m.time_us, m.schedule_id, m.k_start, m.k_now, ScheduleResult(m.result), m.rejected_total,
                   m.parts_received, m.detail)


# ---------------------------------------------------------------- schedule


@dataclass(frozen=True)
class Schedule:
    """A thruster schedule: ``u`` has shape (n_steps, n_channels) [N].

    Channels: thrusters 1..n (Layout.THRUSTERS, u >= 0) or pairs (Layout.PAIRS,
    pair j = thruster j+1 minus thruster j+1+n/2, signed).
    """

    schedule_id: int
    k_start: int
    request_k: int
    step_periods: int
    u: np.ndarray
    layout: Layout
    vehicle: Vehicle
    solver_status: SolverStatus = SolverStatus.OPTIMAL
    cost: float = math.nan
    solve_ms: float = math.nan
    iterations: int = 0
    time_us: int = 0

    @property
    def n_steps(self) -> int:
        return int(self.u.shape[0])

    @property
    def n_channels(self) -> int:
        return int(self.u.shape[1])

    def control_at(self, k: int) -> np.ndarray | None:
        """Controls for period k [N], or None outside the schedule."""
        s = (k - self.k_start) // self.step_periods
        return self.u[s] if k >= self.k_start and s < self.n_steps else None


def n_channels_for(vehicle: Vehicle, layout: Layout) -> int:
    n = vehicle.n_thrusters
    return n if layout is Layout.THRUSTERS else n // 2


def encode_schedule(s: Schedule) -> list[Any]:
    """Split a schedule into TFR_SCHEDULE messages; raises ScheduleError if it cannot be sent."""
    u = np.asarray(s.u, dtype=float)
    if u.ndim != 2 or u.shape[1] != n_channels_for(s.vehicle, s.layout):
        why = f"u shape {u.shape} does not fit {s.vehicle.name}/{s.layout.name}"
        raise ScheduleError(ScheduleResult.MALFORMED, why)
    if not 1 <= u.shape[0] <= MAX_STEPS:
        raise ScheduleError(ScheduleResult.OVERSIZE, f"{u.shape[0]} steps, allowed 1..{MAX_STEPS}")
    if not np.all(np.isfinite(u)):
        raise ScheduleError(ScheduleResult.NAN, "non-finite control value")
    if not (1 <= s.step_periods <= 255 and 0 < s.schedule_id < 2**32 and 0 <= s.request_k <= s.k_start < 2**32):
        raise ScheduleError(ScheduleResult.MALFORMED, "bad step_periods, schedule_id or k_start/request_k")
    per = VALUES_PER_PART // u.shape[1]
    parts = -(-u.shape[0] // per)
    msgs = []
    for p in range(parts):
        block = u[p * per : (p + 1) * per].ravel().tolist()
        block += [math.nan] * (VALUES_PER_PART - len(block))
        msgs.append(dialect().MAVLink_tfr_schedule_message(
            s.time_us, s.schedule_id, s.k_start, s.request_k, s.cost, s.solve_ms, block, s.iterations,
            s.step_periods, u.shape[0], p * per, p, parts, u.shape[1], int(s.layout), int(s.vehicle),
            int(s.solver_status)))
    return msgs


_META = ("time_us", "schedule_id", "k_start", "request_k", "step_periods", "n_steps", "part_count",
         "n_channels", "layout", "vehicle", "solver_status", "iterations")


def _meta(m: Any) -> tuple:
    # cost/solve_ms compared bitwise so NaN == NaN
    return tuple(getattr(m, f) for f in _META) + (np.float32(m.cost).tobytes(), np.float32(m.solve_ms).tobytes())


@dataclass
class ScheduleAssembler:
    """Reassembles TFR_SCHEDULE parts and validates complete schedules (satellite side).

    ``add(msg, k_now)`` returns None while parts are missing, else an Outcome:
    (result, schedule or None, detail). Validation order: structure (MALFORMED,
    OVERSIZE), NaN, vehicle, range (|u| <= u_max [N]), failed thrusters, id
    order (DUPLICATE, STALE), lateness (k_now >= k_start). ``expire(k_now)``
    returns INCOMPLETE outcomes for partial schedules whose k_start has come.
    Every non-accepted outcome is counted in ``rejected``.
    """

    vehicle: Vehicle
    u_max: float = math.inf
    failed_mask: int = 0
    pending: dict[int, dict[int, Any]] = field(default_factory=dict)
    newest_id: int = 0
    rejected: dict[ScheduleResult, int] = field(default_factory=dict)

    @dataclass(frozen=True)
    class Outcome:
        result: ScheduleResult
        schedule_id: int
        k_start: int
        schedule: Schedule | None = None
        detail: int = 0
        parts_received: int = 0

    def _out(self, result: ScheduleResult, m: Any, sched: Schedule | None = None, detail: int = 0,
             parts: int = 0) -> ScheduleAssembler.Outcome:
        if result is not ScheduleResult.ACCEPTED:
            self.rejected[result] = self.rejected.get(result, 0) + 1
        return self.Outcome(result, m.schedule_id, m.k_start, sched, detail, parts)

    def add(self, m: Any, k_now: int) -> ScheduleAssembler.Outcome | None:
        n_ch = m.n_channels
        if not (1 <= m.part_count <= MAX_PARTS and m.n_steps <= MAX_STEPS):
            return self._out(ScheduleResult.OVERSIZE, m)
        valid_ch = {n_channels_for(v, lay) for v in Vehicle for lay in Layout}
        if (n_ch not in valid_ch or m.layout not in (0, 1) or m.n_steps == 0 or m.step_periods == 0
                or m.schedule_id == 0):
            return self._out(ScheduleResult.MALFORMED, m)
        per = VALUES_PER_PART // n_ch
        if -(-m.n_steps // per) != m.part_count or m.part_index >= m.part_count or m.first_step != m.part_index * per:
            return self._out(ScheduleResult.MALFORMED, m)
        if m.schedule_id not in self.pending and len(self.pending) >= MAX_PENDING:
            oldest = min(self.pending)  # bounded memory: the oldest partial schedule gives way
            self._out(ScheduleResult.INCOMPLETE, next(iter(self.pending.pop(oldest).values())))
        parts = self.pending.setdefault(m.schedule_id, {})
        if parts and _meta(next(iter(parts.values()))) != _meta(m):
            del self.pending[m.schedule_id]
            return self._out(ScheduleResult.MALFORMED, m, parts=len(parts))
        parts.setdefault(m.part_index, m)  # a duplicated part is ignored
        if len(parts) < m.part_count:
            return None
        del self.pending[m.schedule_id]
        values = np.concatenate([np.asarray(parts[p].u[: min(per, m.n_steps - p * per) * n_ch], dtype=float)
                                 for p in range(m.part_count)])
        return self._validate(m, values.reshape(m.n_steps, n_ch), k_now)

    def _validate(self, m: Any, u: np.ndarray, k_now: int) -> ScheduleAssembler.Outcome:
        pc = m.part_count
        if not np.all(np.isfinite(u)):
            return self._out(ScheduleResult.NAN, m, parts=pc, detail=int(np.argwhere(~np.isfinite(u))[0, 0]) + 1)
        if m.vehicle != self.vehicle or m.n_channels != n_channels_for(self.vehicle, Layout(m.layout)):
            return self._out(ScheduleResult.WRONG_VEHICLE, m, parts=pc)
        layout = Layout(m.layout)
        lo = 0.0 if layout is Layout.THRUSTERS else -self.u_max
        tol = 1e-6 * (1.0 if math.isinf(self.u_max) else self.u_max)
        bad = np.argwhere((u < lo - tol) | (u > self.u_max + tol))
        if bad.size:
            return self._out(ScheduleResult.OUT_OF_RANGE, m, parts=pc, detail=int(bad[0, 0]) + 1)
        n = self.vehicle.n_thrusters
        for t in range(1, n + 1):
            if not self.failed_mask >> (t - 1) & 1:
                continue
            if layout is Layout.THRUSTERS:
                used = np.any(u[:, t - 1] > 0)
            else:  # pair j fires thruster j+1 when positive, j+1+n/2 when negative
                j, sign = (t - 1, 1) if t <= n // 2 else (t - 1 - n // 2, -1)
                used = np.any(sign * u[:, j] > 0)
            if used:
                return self._out(ScheduleResult.FAILED_THRUSTER, m, parts=pc, detail=t)
        if m.schedule_id == self.newest_id:
            return self._out(ScheduleResult.DUPLICATE, m, parts=pc)
        if m.schedule_id < self.newest_id:
            return self._out(ScheduleResult.STALE, m, parts=pc)
        if k_now >= m.k_start:
            return self._out(ScheduleResult.LATE, m, parts=pc)
        self.newest_id = m.schedule_id
        sched = Schedule(m.schedule_id, m.k_start, m.request_k, m.step_periods, u, layout, self.vehicle,
                         SolverStatus(m.solver_status) if m.solver_status in SolverStatus._value2member_map_
                         else SolverStatus.NUMERICAL_ERROR, m.cost, m.solve_ms, m.iterations, m.time_us)
        return self._out(ScheduleResult.ACCEPTED, m, sched, parts=pc)

    def expire(self, k_now: int) -> list[ScheduleAssembler.Outcome]:
        """Drop partial schedules whose k_start <= k_now; one INCOMPLETE outcome each."""
        out = []
        for sid in [s for s, p in self.pending.items() if next(iter(p.values())).k_start <= k_now]:
            parts = self.pending.pop(sid)
            out.append(self._out(ScheduleResult.INCOMPLETE, next(iter(parts.values())), parts=len(parts)))
        return out
