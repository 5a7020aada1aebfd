"""The satellite's control loop as pure logic (time and frames come in as arguments).

One call per control period k, after the plant's sensor sample of k arrived::

    out = loop.step(k, t, sample, fault_bits, received, rejected)

1. thruster health: the plant's fault bits (THR_STATUS) join the known-failed
   mask; a change is reported to the ground (TFR_THRUSTER_HEALTH), used by
   the schedule validation and the estimator at once, and a schedule request
   goes up in this period (the MPC re-plans for the new mask at once);
2. inbound ground frames: any valid signed frame proves the link; schedule
   parts go to the buffer (verdict -> TFR_SCHEDULE_ACK, counted); schedule
   frames refused by the wire (unsigned, bad signature, replay) are nacked too;
   ground commands (target, controller, failure mask) are judged and applied
   here, at the period boundary, in arrival order (commands.py; TFR_COMMAND_ACK);
3. estimation (Kalman filter, estimator.py) and fault detection and isolation
   (fdi.py) on the estimator's rate: a thruster it isolates stuck-off joins the
   detected mask (reported at once, and the ground is asked for a schedule at
   once so the MPC re-plans without it); stuck-on ones are reported;
4. at a request period (k == commit_end), when the ground MPC flies:
   commit the on-times of k..k+c-1 from the buffer (null thrust where none is
   scheduled while the link is up, the safe mode while it is down), send
   TFR_SCHEDULE_REQUEST with them;
5. the on-times of period k: the on-board controller's (mode LOCAL; it needs
   no link), the committed ones, or the safe mode's (also when commanded:
   TFR_CONTROLLER_SAFE).

Outbound MAVLink messages are returned, never sent from here (the process
module owns sockets), so the C firmware can mirror this file function by function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from protocol.mavlink import Reject, dialect
from protocol.messages import (
    COMMAND_MSG_IDS,
    REQUEST_ON_TIME_SLOTS,
    CommandResult,
    SatMode,
    ScheduleAck,
    ScheduleRequest,
    ScheduleResult,
    StateEstimate,
    controller_name,
)
from satellite_fw.emulated.commands import Commands
from satellite_fw.emulated.schedule import ScheduleBuffer, bits_mask, mask_bits, wire_vehicle
from satellite_fw.gnc.estimator import Estimator
from satellite_fw.gnc.fdi import FDI, translation_inputs
from satellite_fw.gnc.safe_mode import SafeKind, SafeMode
from sim_plant.vehicle import Vehicle

_WIRE_TO_RESULT = {Reject.UNSIGNED: ScheduleResult.UNSIGNED, Reject.BAD_SIGNATURE: ScheduleResult.BAD_SIGNATURE,
                   Reject.REPLAY: ScheduleResult.REPLAY, Reject.STALE_STREAM: ScheduleResult.REPLAY}
SCHEDULE_MSG_ID = 43702
UINT32_MAX = 2 ** 32 - 1  # TFR_THRUSTER_HEALTH.isolated_ms: not isolated


@dataclass(frozen=True)
class SatelliteConfig:
    """update_factor : c [periods] between requests; None: the vehicle TOML's mpc_update_factor
    (thesis 6DOF 4, 3DOF 2).
    link_timeout_s : no ground frame for this long [s sim] = link lost.
    hold_periods : longest a schedule is flown after its k_start [periods]
    (default 2 c). safe : safe-mode kind. health_every : TFR_THRUSTER_HEALTH
    period [periods]."""

    update_factor: int | None = None
    link_timeout_s: float = 3.0
    hold_periods: int | None = None
    safe: SafeKind = SafeKind.FALLBACK
    health_every: int = 10


@dataclass
class Sample:
    """One period's metrology from CAN: global fix position [m], attitude (quaternion or [theta])
    (``fix`` False: none this period), rate [rad/s] (the last gyro sample), gyro (N, 3 or 1) [rad/s]."""

    position: np.ndarray
    attitude: np.ndarray
    rate: np.ndarray
    gyro: np.ndarray | None = None
    fix: bool = True


def sample_from_frames(v: Vehicle, fr: dict) -> tuple[int, float, Sample] | None:
    """(k, t [s], Sample) of one period's decoded CAN frames (signals in physical units, tfr.dbc):
    ``fr["sync"]`` PLANT_SYNC, ``fr["SENS_POS"]`` / ``fr["SENS_ATT"]`` the fix (absent: none this
    period), ``fr["gyro"]`` {sub: SENS_RATE}. None if a gyro sample is missing (the period is dropped,
    as in the C firmware). 3DOF: the planar position, theta = 2 atan2(q3, q4), the z rate."""
    k, t = int(fr["sync"]["k"]), float(fr["sync"]["time_us"]) * 1e-6
    p, a, g = fr.get("SENS_POS"), fr.get("SENS_ATT"), fr.get("gyro", {})
    n = v.sensors.gyro_samples_per_period
    if sorted(g) != list(range(n)):
        return None
    fix = p is not None and a is not None
    pos = np.array([p["r_x"], p["r_y"], p["r_z"]]) if fix else np.zeros(3)
    q = np.array([a["q1"], a["q2"], a["q3"], a["q4"]]) if fix else np.zeros(4)
    W = np.array([[g[j]["w_x"], g[j]["w_y"], g[j]["w_z"]] for j in range(n)])
    if v.dof == 6:
        return k, t, Sample(pos, q, W[-1], W, fix)
    return k, t, Sample(pos[:2], np.array([2 * np.arctan2(q[2], q[3])]), W[-1, 2:3], W[:, 2:3], fix)


@dataclass
class StepOutput:
    on_times: np.ndarray
    mode: SatMode
    messages: list = field(default_factory=list)
    events: list = field(default_factory=list)


class SatelliteLoop:
    def __init__(self, vehicle: Vehicle, cfg: SatelliteConfig = SatelliteConfig()):
        if cfg.update_factor is None:
            cfg = replace(cfg, update_factor=vehicle.update_factor)
        if cfg.update_factor < 1 or cfg.update_factor * vehicle.n_thrusters > REQUEST_ON_TIME_SLOTS:
            raise ValueError(f"update factor {cfg.update_factor} does not fit a request for {vehicle.name}")
        self.v, self.cfg = vehicle, cfg
        self.c = cfg.update_factor
        self.buffer = ScheduleBuffer(vehicle, cfg.hold_periods or 2 * self.c)
        self.est = Estimator(vehicle)
        self.fdi = FDI(vehicle)
        self.safe = SafeMode(vehicle, cfg.safe)
        self.failed = np.zeros(vehicle.n_thrusters, bool)
        self.detected = np.zeros(vehicle.n_thrusters, bool)
        self.commit_end = 0
        self.committed: dict[int, np.ndarray | None] = {}
        self.last_heard_t: float | None = None
        self.last_on: np.ndarray | None = None
        self.mode = SatMode.BOOT
        self.on_total = np.zeros(vehicle.n_thrusters)
        self.fires = np.zeros(vehicle.n_thrusters, int)
        self.wire = wire_vehicle(vehicle)
        self.cmds = Commands(vehicle, int(self.wire))
        self.stats = {"requests": 0, "safe_periods": 0, "mpc_periods": 0, "idle_periods": 0,
                      "safe_entries": 0, "link_lost_events": 0, "local_periods": 0, "commands": 0,
                      "commands_refused": 0, "failed_commanded": 0}
        self._link_ok = False
        self._health_dirty = True

    # ---------------------------------------------------------------- helpers
    def link_ok(self, t: float) -> bool:
        return self.last_heard_t is not None and t - self.last_heard_t <= self.cfg.link_timeout_s

    def _ack(self, out, k: int, t: float) -> object:
        return ScheduleAck(round(t * 1e6), int(out.schedule_id), int(out.k_start), k, out.result,
                           self.buffer.rejected_total, int(out.parts_received), int(out.detail)).to_message()

    def _health(self, k: int, t: float):
        n = self.v.n_thrusters
        pad = 12 - n
        on = self.fdi.health == "stuck-on"
        state = [2 if f else 3 if o else 1 for f, o in zip(self.failed, on, strict=True)] + [0] * pad
        conf, iso_ms = [0] * 12, [UINT32_MAX] * 12
        for i in self.fdi.isolations:
            conf[i.thruster - 1] = min(255, max(1, round(i.margin)))
            iso_ms[i.thruster - 1] = round(i.t * 1e3)
        return dialect().MAVLink_tfr_thruster_health_message(
            round(t * 1e6), k, [0.0 if f else 1.0 for f in self.failed] + [math.nan] * pad,
            self.on_total.tolist() + [math.nan] * pad, self.fires.tolist() + [0] * pad,
            mask_bits(self.failed | on), 0, state, n, conf, iso_ms)

    def _command(self, msg, k: int, t: float, msgs: list, events: list) -> None:
        """Judge and apply one ground command at this period boundary (commands.py); ack it."""
        was = self.cmds.controller
        res, detail = self.cmds.handle(msg, self.detected)
        self.stats["commands"] += 1
        self.stats["commands_refused"] += res != CommandResult.ACCEPTED
        msgs.append(self.cmds.ack(msg, res, detail, k, t, self.detected))
        events.append({"type": "command", "command": msg.get_type(), "id": int(msg.command_id),
                       "result": res.name, "detail": int(detail)})
        self._set_failed(self.cmds.known(self.detected))
        if self.cmds.controller != was:
            self._controller_changed(k, events)

    def _controller_changed(self, k: int, events: list) -> None:
        events.append({"type": "controller", "controller": controller_name(self.cmds.controller)})
        if self.cmds.mpc:
            self.commit_end = k  # back to the ground: commit and request at once

    def _set_failed(self, failed: np.ndarray) -> None:
        if not np.array_equal(failed, self.failed):
            self.failed = failed
            self._health_dirty = True
        self.buffer.set_failed(self.failed)

    def _health_step(self, k: int, fault_bits: int, events: list) -> None:
        """1. The plant's fault bits join the detected mask; the on-board controller is rebuilt for it."""
        detected = self.detected | bits_mask(fault_bits, self.v.n_thrusters)
        if not np.array_equal(detected, self.detected):
            self.detected = detected
            known = self.cmds.known(detected)
            events.append({"type": "health", "failed": [int(i) + 1 for i in np.flatnonzero(known)]})
            if self.cmds.onboard and not self.cmds.rebuild(detected):
                self._controller_changed(k, events)
            if not self.cmds.onboard:
                self.commit_end = k  # re-plan now: this period's request carries the new mask
        self._set_failed(self.cmds.known(self.detected))

    def _fdi_step(self, k: int, t: float, events: list) -> None:
        """3b. FDI on this period's estimate; a stuck-off isolation joins the detected mask (as the
        plant's fault bits do) and asks the ground for a schedule at once."""
        n_iso, n_alarms = len(self.fdi.isolations), len(self.fdi.alarms)
        self.fdi.update(t, self.last_on, self.failed, self.est.rate, **translation_inputs(self.est))
        if len(self.fdi.alarms) > n_alarms:
            events.append({"type": "fdi-alarm"})
        off = 0  # one thruster, or two valves declared together (a pair failed off): one mask change
        for iso in self.fdi.isolations[n_iso:]:
            events.append({"type": "fdi", "thruster": iso.thruster, "mode": iso.mode, "onset_s": iso.onset_s,
                           "margin": round(iso.margin, 3)})
            self._health_dirty = True
            if iso.mode == "stuck-off":
                off |= 1 << (iso.thruster - 1)
        if off:
            self._health_step(k, off, events)

    def _inbound(self, k: int, t: float, received, rejected, msgs: list, events: list) -> None:
        """2. Any verified frame proves the link; schedules to the buffer, then the commands, judged in
        arrival order (the C loop gets them in two arrays: the same order)."""
        commands = []
        for r in received:
            self.last_heard_t = t
            name = r.msg.get_type()
            if name == "TFR_SCHEDULE":
                out = self.buffer.offer(r.msg, self.commit_end)
                if out is not None:
                    msgs.append(self._ack(out, k, t))
                    events.append({"type": "schedule", "id": int(out.schedule_id), "k_start": int(out.k_start),
                                   "result": out.result.name, "detail": int(out.detail)})
            elif name in COMMAND_MSG_IDS:
                commands.append(r.msg)
        for bad in rejected:
            res = _WIRE_TO_RESULT.get(bad.reason)
            if bad.msg_id == SCHEDULE_MSG_ID and res is not None:
                self.buffer.count(res)
                msgs.append(ScheduleAck(round(t * 1e6), 0, 0, k, res, self.buffer.rejected_total).to_message())
                events.append({"type": "schedule", "id": 0, "result": res.name, "detail": 0})
        for m in commands:
            self._command(m, k, t, msgs, events)
        for out in self.buffer.expire(self.commit_end):
            msgs.append(self._ack(out, k, t))

    def _commit(self, k: int, t: float, x: np.ndarray, link: bool, msgs: list) -> None:
        """4. At a request period: commit the on-times of k..k+c-1 and send TFR_SCHEDULE_REQUEST."""
        v = self.v
        self.committed = {}
        for j in range(k, k + self.c):
            f = self.buffer.forces(j)
            if f is not None:
                f = np.where(self.failed, 0.0, f)
                self.committed[j] = v.on_times(f)
            elif link or self.last_heard_t is None:
                self.committed[j] = np.zeros(v.n_thrusters)
            else:
                self.committed[j] = None  # safe mode, computed on board
        self.commit_end = k + self.c
        on_rep = np.array([c if c is not None else np.zeros(v.n_thrusters)
                           for c in (self.committed[j] for j in range(k, k + self.c))])
        d = np.zeros(3)
        d[: self.est.disturbance.size] = self.est.disturbance  # 2 (3DOF) or 3 axes
        msgs.append(ScheduleRequest(round(t * 1e6), k, self.wire, x, on_rep, mask_bits(self.failed),
                                    self.mode, tuple(d), self.est.disturbance_sigma).to_message())
        self.stats["requests"] += 1

    def _onboard_on_times(self, k: int, t: float, x: np.ndarray) -> np.ndarray:
        """The on-board controller's on-times; its raw forces on a known-failed thruster are counted."""
        v = self.v
        if not np.all(np.isfinite(x[: v.nx])):
            return np.zeros(v.n_thrusters)  # an unusable estimate: valves stay closed
        ctrl = self.cmds.ctrl
        forces = np.asarray(ctrl.step(k, t, x), float)
        # Raw: the allocator's own output before any masking (its mask or the loop's).
        raw = (ctrl.pd if hasattr(ctrl, "pd") else ctrl).last.raw
        self.stats["failed_commanded"] += int(np.any(raw[self.failed] > 0.0) or np.any(forces[self.failed] > 0.0))
        return v.on_times(np.where(self.failed, 0.0, forces))

    def _this_period(self, k: int, t: float, x: np.ndarray, events: list) -> tuple[np.ndarray, SatMode]:
        """5. This period's on-times and mode: on-board controller, committed ones, or safe mode."""
        if self.cmds.onboard:
            if self.safe.active:
                self.safe.exit()
                events.append({"type": "safe-exit"})
            self.stats["local_periods"] += 1
            return self._onboard_on_times(k, t, x), SatMode.LOCAL
        on = self.committed.get(k)
        if self.cmds.safe or on is None:
            if not self.safe.active:
                self.safe.enter(x, self.failed)
                self.stats["safe_entries"] += 1
                events.append({"type": "safe-mode", "kind": self.safe.kind.value})
            self.stats["safe_periods"] += 1
            mode = SatMode.SAFE_FALLBACK if self.safe.kind is SafeKind.FALLBACK else SatMode.SAFE_NULL
            return self.safe.on_times(k, x, self.failed), mode
        if self.safe.active:
            self.safe.exit()
            events.append({"type": "safe-exit"})
        covered = self.buffer.forces(k) is not None
        self.stats["mpc_periods" if covered else "idle_periods"] += 1
        return on, SatMode.MPC if covered else SatMode.IDLE

    # ---------------------------------------------------------------- step
    def step(self, k: int, t: float, sample: Sample, fault_bits: int, received=(), rejected=()) -> StepOutput:
        msgs, events = [], []
        self._health_step(k, fault_bits, events)
        self._inbound(k, t, received, rejected, msgs, events)
        # 3. estimate, link
        x = self.est.step(self.last_on, self.failed, sample.position, sample.attitude, sample.rate,
                          sample.gyro, sample.fix)
        self._fdi_step(k, t, events)
        link = self.link_ok(t)
        if self._link_ok and not link:
            self.stats["link_lost_events"] += 1
            events.append({"type": "link-lost"})
        elif link and not self._link_ok and self.last_heard_t is not None and k > 0:
            events.append({"type": "link-up"})
        self._link_ok = link
        if self.cmds.mpc and k >= self.commit_end:
            self._commit(k, t, x, link, msgs)
        on, mode = self._this_period(k, t, x, events)
        on = np.where(self.failed, 0.0, on)
        if mode not in (SatMode.SAFE_FALLBACK, SatMode.SAFE_NULL):
            # the FDI's test pulse (balanced pair; none while quiet: the estimate's speed and rate)
            nf = 3 if self.v.dof == 6 else 2
            on = self.fdi.excite(t, on, self.failed, x[nf:2 * nf])
        if mode != self.mode:
            events.append({"type": "mode", "mode": mode.name})
        self.mode = mode
        self.last_on = on
        self.on_total += on
        self.fires += on > 0
        msgs.append(StateEstimate(round(t * 1e6), k, self.wire, x, mask_bits(self.failed), math.nan,
                                  mode).to_message())
        if self._health_dirty or k % self.cfg.health_every == 0:
            msgs.append(self._health(k, t))
            self._health_dirty = False
        return StepOutput(on, mode, msgs, events)
