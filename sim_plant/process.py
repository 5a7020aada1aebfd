"""The plant process: owner of simulation time, CAN adapter side, Zenoh truth.

Data flow of one control period k (SPEC sect. 2; every timestamp is sim time)::

    plant --Zenoh clock {k, phase "tick"}--> everyone
    plant --CAN THR_STATUS(k-1), PLANT_HEARTBEAT, PLANT_SYNC(k), SENS_*(k)--> satellite
    satellite --CAN THR_CMD_1..3(k), FW_HEARTBEAT--> plant
    plant --Zenoh clock {k, phase "cmd"}--> link relay, ground station
    relay --Zenoh tfr/sync/relay {k}-->  ground --Zenoh tfr/sync/ground {k}--> plant
    plant: Plant.step(on_times) ; --Zenoh tfr/plant/truth {k+1, t, x}-->

Clock modes
-----------
* ``lockstep``: as fast as the loop allows. The plant waits for the
  satellite's THR_CMD of every period (wall timeout ``cmd_timeout_s`` ->
  :class:`LockstepTimeout`, never a hang) and for the "done" of each live
  participant (relay, ground station; liveliness tokens on ``tfr/alive/*``),
  so a slow MPC solve costs wall time, not simulation time.
* ``paced`` (factor N) / ``realtime`` (N = 1): period k starts at wall time
  k T / N. The plant waits for THR_CMD only until the end of the period's
  wall slot; the other participants are not waited for. Results equal the
  lockstep ones as long as every reply meets its deadline.

Pause / resume (any clock mode): ``tfr/plant/control`` {"action": "pause"} holds the
clock at the next period boundary (no period runs, sim time stands still for every
participant; PLANT_HEARTBEAT state PAUSED every second keeps the satellite's idle
watchdog quiet) until {"action": "resume"}; paced slots restart from there.

Thruster watchdog: a period without a complete THR_CMD (paced/realtime) is
flown with all valves closed, and ``watchdog`` is set in THR_STATUS and
PLANT_HEARTBEAT. A THR_CMD for another period (k16 mismatch) is ignored.

CAN runs as LAWICEL ASCII (slcan) over a pseudo-terminal: this process is the
adapter; the satellite opens the pty slave with python-can's ``slcan``
interface (or the C firmware with its own LAWICEL code).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

import numpy as np

from protocol.bus import (
    KEY_ALIVE,
    KEY_CLOCK,
    KEY_CONTROL,
    KEY_EVENT,
    KEY_EVENT_DONE,
    KEY_INJECT,
    KEY_SYNC,
    KEY_TRUTH,
    PARTICIPANTS,
    open_zenoh,
    put_json,
)
from sim_plant.plant import Plant, PlantConfig
from sim_plant.thrusters import ThrusterFailure
from sim_plant.vehicle import Vehicle, load_vehicle


class ClockMode(StrEnum):
    LOCKSTEP = "lockstep"
    PACED = "paced"
    REALTIME = "realtime"


CLOCK_CODE = {ClockMode.LOCKSTEP: 0, ClockMode.PACED: 1, ClockMode.REALTIME: 2}


class LockstepTimeout(RuntimeError):
    """A participant did not answer within the lockstep wall-clock timeout."""


# ------------------------------------------------------------ CAN frames
def sensor_frames(codec, vehicle: Vehicle, k: int, t: float, meas) -> list:
    """PLANT_SYNC(k); the global fix if the period has one: SENS_POS, SENS_VEL (velocity is not
    measured: valid 0), SENS_ATT; then the period's gyro samples, SENS_RATE sub = 0..N-1, each
    stamped with its sample time (3DOF: z invalid, attitude as a rotation about +z)."""
    seq = meas.seq % 256
    p = np.zeros(3)
    p[: meas.position.size] = meas.position
    gyro = np.asarray(meas.rate, float).reshape(1, -1) if meas.gyro is None else np.asarray(meas.gyro, float)
    if vehicle.dof == 6:
        q, W, valid_p, valid_w = meas.attitude / np.linalg.norm(meas.attitude), gyro, 7, 7
    else:
        th = float(meas.attitude[0])
        q = np.array([0.0, 0.0, np.sin(th / 2), np.cos(th / 2)])
        W = np.zeros((gyro.shape[0], 3))
        W[:, 2] = gyro[:, 0]
        valid_p, valid_w = 3, 4
    enc = codec.encode
    out = [enc("PLANT_SYNC", {"time_us": round(t * 1e6), "k": k}, t)]
    if meas.fix:
        out += [enc("SENS_POS", {"seq": seq, "valid": valid_p, "r_x": p[0], "r_y": p[1], "r_z": p[2]}, t),
                enc("SENS_VEL", {"seq": seq, "valid": 0, "v_x": 0.0, "v_y": 0.0, "v_z": 0.0}, t),
                enc("SENS_ATT", {"seq": seq, "q1": q[0], "q2": q[1], "q3": q[2], "q4": q[3]}, t)]
    ts = [t] * W.shape[0] if meas.gyro_t is None else list(meas.gyro_t)
    n = W.shape[0]
    for j in range(n):
        # the last sample is the period end (t); earlier ones keep their own sample time
        out.append(enc("SENS_RATE", {"seq": seq, "valid": valid_w, "sub": j, "w_x": W[j, 0], "w_y": W[j, 1],
                                     "w_z": W[j, 2]}, min(float(ts[j]), t) if j < n - 1 else t))
    return out


def on_times_from_frames(vehicle: Vehicle, got: dict[int, dict]) -> np.ndarray:
    """Per-thruster on-times [s] of one period's decoded THR_CMD_f frames ({f: signals}, on_i in ms),
    clipped to [0, T] (the plant quantises them to its valve quantum in Plant.step)."""
    on = np.zeros(vehicle.n_thrusters)
    for f, sig in got.items():
        for j in range(4):
            i = 4 * (f - 1) + j
            if i < vehicle.n_thrusters:
                on[i] = float(sig[f"on_{i + 1}"]) / 1e3
    return np.clip(on, 0.0, vehicle.period)


# ----------------------------------------------------------- the process
@dataclass
class PlantProcessConfig:
    """Options of the plant process.

    vehicle : "6dof" | "3dof" | TOML path. x0 : initial truth state. duration_s :
    run length [s sim]. clock / factor : clock mode and pace (paced only).
    failures : failures known at start (any start time). announce_failures : THR_STATUS.fault_mask
    reports them (the valve driver as an oracle); False (default): 0, a failure is only physical and
    the satellite must find it itself (issue 15). cmd_timeout_s : lockstep
    wall timeout for THR_CMD and for each live participant's done [s wall].
    absent_factor : lockstep only: while a participant that was alive is gone
    (e.g. a crashed ground station), the plant paces at this many sim seconds
    per wall second instead of racing ahead, so an outage has a bounded sim length.
    out_dir : where truth.npz, plant.json and can.log go (None: nowhere).
    require : participants (e.g. "relay", "ground") whose liveliness tokens must be
    seen before period 0, so no run starts without them (any clock mode);
    join_timeout_s : wall limit for that [s]; LockstepTimeout names the missing ones.
    events : scheduled events {"type", "at_s", ...}, executed by the clock owner at their sim time
    (``PlantProcess._scheduled``): "inject" (a failure {"thruster", "mode", "thrust_factor"}) is
    injected with start time exactly at_s; any other type is an orchestrator action (kill or restart
    the ground, forge a schedule): announced at the first period boundary at or after at_s, and in
    lockstep the clock waits (cmd_timeout_s) until the orchestrator says it is done.
    """

    vehicle: str = "6dof"
    x0: tuple[float, ...] | None = None
    duration_s: float = 120.0
    seed: int = 0
    noise: bool = False
    truth_errors: bool = False
    clock: ClockMode = ClockMode.LOCKSTEP
    factor: float = 1.0
    failures: list[ThrusterFailure] = field(default_factory=list)
    announce_failures: bool = False
    cmd_timeout_s: float = 30.0
    participant_timeout_s: float = 60.0
    absent_factor: float = 10.0
    out_dir: Path | None = None
    require: tuple[str, ...] = ()
    join_timeout_s: float = 30.0
    can_interface: str = "pty"
    can_channel: str | None = None
    can_bitrate: int = 500_000
    events: list[dict] = field(default_factory=list)

    def __post_init__(self):
        for i, ev in enumerate(self.events):
            at = ev.get("at_s") if isinstance(ev, dict) else None
            if isinstance(at, bool) or not isinstance(at, int | float) or not (np.isfinite(at) and at >= 0):
                raise ValueError(f"event #{i + 1} {ev!r}: needs a finite at_s >= 0 [s sim]")
            if ev.get("type") == "inject":  # checked now, not when it is due
                try:
                    ThrusterFailure(int(ev["thruster"]), ev.get("mode", "stuck-off"), float(at),
                                    float(ev.get("thrust_factor", 1.0)))
                except (KeyError, TypeError, ValueError) as e:
                    raise ValueError(f"event #{i + 1} {ev!r}: not a valid failure ({e})") from None
        unknown = set(self.require) - set(PARTICIPANTS)
        if unknown:
            raise ValueError(f"unknown participants {sorted(unknown)}: choose from {list(PARTICIPANTS)}")


class PlantProcess:
    """Runs the plant against a satellite on ``self.can.path``; one ``run()`` per process."""

    def __init__(self, cfg: PlantProcessConfig, session=None):
        self.cfg = cfg
        self.v = load_vehicle(cfg.vehicle)
        x0 = np.asarray(cfg.x0, float) if cfg.x0 is not None else None
        if x0 is None:
            from sim_plant.dynamics import rest_state

            x0 = rest_state(self.v.dof, [-0.3] * 3 if self.v.dof == 6 else [0.0, 0.0])
        self.plant = Plant(self.v, x0, PlantConfig(seed=cfg.seed, noise=cfg.noise,
                                                   truth_errors=cfg.truth_errors))
        for fl in cfg.failures:
            self.plant.inject(fl)
        for ev in cfg.events:  # a scheduled failure is in the thruster model from the start, active from at_s
            if ev.get("type") == "inject":
                self.plant.inject(ThrusterFailure(int(ev["thruster"]), ev.get("mode", "stuck-off"),
                                                  float(ev["at_s"]), float(ev.get("thrust_factor", 1.0))))
        from protocol.can_bus import CanCodec, open_plant_can
        from protocol.logs import CanLogWriter

        self.codec = CanCodec()
        self.n_cmd_frames = (self.v.n_thrusters + 3) // 4
        self.can_log = None
        if cfg.out_dir is not None:
            cfg.out_dir.mkdir(parents=True, exist_ok=True)
            if cfg.can_interface == "pty":  # on a bus, a listening node writes the log (candump)
                self.can_log = CanLogWriter(cfg.out_dir / "can.log")
        self.can = open_plant_can(cfg.can_interface, cfg.can_channel, cfg.can_bitrate, log=self.can_log)
        self.can_bad_frames = 0
        self.z = session
        self._lock = threading.Lock()
        self._inject_q: list[dict] = []
        self._control_q: list[dict] = []
        self.paused_s = 0.0
        self._events_done: set[int] = set()
        self._events_left = sorted(range(len(cfg.events)), key=lambda i: cfg.events[i]["at_s"])
        self._done: dict[str, int] = {w: -1 for w in PARTICIPANTS}
        self._alive: dict[str, bool] = {w: False for w in PARTICIPANTS}
        self._seen: dict[str, bool] = {w: False for w in PARTICIPANTS}
        self._cond = threading.Condition(self._lock)
        self._subs = []
        self.watchdog_trips = 0
        self.waits = {w: 0.0 for w in ("satellite", *PARTICIPANTS)}
        self.events: list[dict] = []

    # -- Zenoh callbacks (zenoh threads)
    def _on_inject(self, sample):
        try:
            d = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self._inject_q.append(d)

    def _on_control(self, sample):
        try:
            d = json.loads(sample.payload.to_bytes())
        except ValueError:
            d = {}
        if not isinstance(d, dict) or d.get("action") not in ("pause", "resume"):
            self._event({"type": "control-rejected", "id": d.get("id") if isinstance(d, dict) else None,
                         "reason": "action must be 'pause' or 'resume'"})
            return
        with self._cond:
            self._control_q.append(d)
            self._cond.notify_all()

    def _hold(self, k: int, t: float) -> float:
        """Pause/resume at the boundary before period k; returns the wall time spent paused [s].

        While paused no period runs (sim time stands still for every participant) and a
        PLANT_HEARTBEAT with state PAUSED goes to the satellite every second, so its
        idle watchdog does not take the plant for gone."""
        paused, t_pause = False, 0.0
        while True:
            with self._cond:
                q, self._control_q = self._control_q, []
                if not q and paused:
                    self._cond.wait(1.0)
                    q, self._control_q = self._control_q, []
            for d in q:
                resume = d["action"] == "resume"
                if paused and resume:
                    self._event({"type": "resumed", "id": d.get("id"), "k": k, "t": t})
                elif not paused and not resume:
                    t_pause = time.monotonic()
                    self._event({"type": "paused", "id": d.get("id"), "k": k, "t": t})
                else:  # resume while running / pause while paused: nothing changes
                    self._event({"type": "resumed" if resume else "paused", "id": d.get("id"), "k": k, "t": t,
                                 "unchanged": True})
                paused = not resume
            if not paused:
                return time.monotonic() - t_pause if t_pause else 0.0
            hb = {"seq": k % 256, "state": 2, "clock_mode": CLOCK_CODE[self.cfg.clock],
                  "vehicle": 1 if self.v.dof == 6 else 2, "watchdog": 0, "time_ms": round(t * 1e3) % 2**32}
            self._send([self.codec.encode("PLANT_HEARTBEAT", hb, t)])

    def _on_event_done(self, sample):
        try:
            i = int(json.loads(sample.payload.to_bytes())["index"])
        except (ValueError, KeyError, TypeError):
            return
        with self._cond:
            self._events_done.add(i)
            self._cond.notify_all()

    def _on_sync(self, sample):
        who = str(sample.key_expr).rsplit("/", 1)[-1]
        try:
            k = int(json.loads(sample.payload.to_bytes())["k"])
        except (ValueError, KeyError, TypeError):
            return
        with self._cond:
            if who in self._done:
                self._done[who] = max(self._done[who], k)
                self._cond.notify_all()

    def _on_alive(self, sample):
        import zenoh

        who = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._cond:
            if who in self._alive:
                self._alive[who] = sample.kind == zenoh.SampleKind.PUT
                self._seen[who] = self._seen[who] or self._alive[who]
                self._cond.notify_all()
        self._event({"type": "alive" if self._alive.get(who) else "gone", "who": who})

    def _event(self, ev: dict) -> None:
        ev.setdefault("t", self.plant.t)
        self.events.append(ev)
        if self.z is not None:
            put_json(self.z, KEY_EVENT, ev)

    def _subscribe(self):
        if self.z is None:
            return
        self._subs = [
            self.z.declare_subscriber(KEY_INJECT, self._on_inject),
            self.z.declare_subscriber(KEY_CONTROL, self._on_control),
            self.z.declare_subscriber(KEY_EVENT_DONE, self._on_event_done),
            self.z.declare_subscriber(KEY_SYNC.format(who="*"), self._on_sync),
            self.z.liveliness().declare_subscriber(KEY_ALIVE.format(who="*"), self._on_alive, history=True),
        ]

    def close(self):
        for s in self._subs:
            s.undeclare()
        self._subs = []
        self.can.close()
        if self.can_log is not None:
            self.can_log.stop()

    # -- helpers
    def _send(self, frames):
        for m in frames:
            self.can.send(m)

    def wait_open(self, timeout_s: float) -> None:
        """Wait until the satellite opened the CAN channel (LAWICEL 'O'); LockstepTimeout otherwise."""
        t_end = time.monotonic() + timeout_s
        while not self.can.is_open:
            if time.monotonic() > t_end:
                raise LockstepTimeout(f"no satellite opened the CAN pty {self.can.path} within {timeout_s:g} s wall")
            time.sleep(0.01)

    def _apply_injections(self, t: float):
        with self._lock:
            q, self._inject_q = self._inject_q, []
        for d in q:
            try:
                fl = ThrusterFailure(int(d["thruster"]), d.get("mode", "stuck-off"),
                                     max(float(d.get("start_time_s", t)), t),
                                     float(d.get("thrust_factor", 1.0)), float(d.get("misalignment_deg", 0.0)),
                                     tuple(d.get("axis", (0.0, 0.0, 1.0))))
                self.plant.inject(fl)
            except (ValueError, KeyError, TypeError) as e:
                self._event({"type": "inject-rejected", "reason": str(e), "request": d, "id": d.get("id")})
                continue
            self._event({"type": "inject", "thruster": fl.thruster, "mode": fl.mode.value,
                         "start_time_s": fl.start_time_s, "id": d.get("id")})

    def _scheduled(self, t: float) -> None:
        """Execute the scheduled events due in the period starting at t (the plant owns the clock, so
        an event at_s = 10.0 happens at sim time 10.0, not when some observer notices the time)."""
        T = self.v.period
        while self._events_left:
            i = self._events_left[0]
            ev = self.cfg.events[i]
            at = float(ev["at_s"])
            if ev.get("type") == "inject":  # in the model since __init__: announce it in its period
                if at >= t + T - 1e-9:
                    return
                self._event({"type": "inject", "thruster": int(ev["thruster"]), "mode": ev.get("mode", "stuck-off"),
                             "start_time_s": at, "scheduled": True})
            else:
                if at > t + 1e-9:
                    return
                self._event({"type": "scheduled", "index": i, "what": ev.get("type"), "at_s": at, "t": t})
                if self.cfg.clock is ClockMode.LOCKSTEP:
                    self._wait_event_done(i, t)
            self._events_left.pop(0)

    def _wait_event_done(self, i: int, t: float) -> None:
        deadline = time.monotonic() + self.cfg.cmd_timeout_s
        with self._cond:
            while i not in self._events_done:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise LockstepTimeout(f"lockstep: scheduled event #{i + 1} {self.cfg.events[i]} at t = {t:g} s "
                                          f"not executed by the orchestrator within {self.cfg.cmd_timeout_s:g} s wall")
                self._cond.wait(min(left, 0.2))

    def _fault_mask(self, t: float) -> int:
        m = 0
        if not self.cfg.announce_failures:
            return m
        for fl in self.plant.thrusters.failures:
            if fl.start_time_s <= t:
                m |= 1 << (fl.thruster - 1)
        return m

    def _wait_cmd(self, k: int, wall_deadline: float | None) -> np.ndarray | None:
        """Collect THR_CMD_1..n for period k; None if the deadline passes (watchdog)."""
        got: dict[int, dict] = {}
        t_wall0 = time.monotonic()
        limit = wall_deadline if wall_deadline is not None else t_wall0 + self.cfg.cmd_timeout_s
        while len(got) < self.n_cmd_frames:
            now = time.monotonic()
            if now >= limit:
                if wall_deadline is None:
                    raise LockstepTimeout(
                        f"lockstep: no complete thruster command for period {k} (t = {k * self.v.period:g} s)"
                        f" from the satellite within {self.cfg.cmd_timeout_s:g} s wall; got frames "
                        f"{sorted(got)} on {self.can.path}. Is the satellite process running?")
                return None
            msg = self.can.recv(min(0.05, limit - now))
            if msg is None:
                continue
            try:
                name, sig = self.codec.decode(msg)
            except ValueError:
                self.can_bad_frames += 1
                continue
            if name.startswith("THR_CMD_") and int(sig["k16"]) == k % 65536:
                got[int(name[-1])] = sig
        self.waits["satellite"] += time.monotonic() - t_wall0
        return on_times_from_frames(self.v, got)

    def _wait_participants(self, k: int, expected: list[str]):
        """Lockstep barrier: wait for done(k) of every participant that was alive when phase
        "cmd" k was published (a participant that joins later has not seen that phase)."""
        t0 = time.monotonic()
        with self._cond:
            for who in expected:
                while self._alive[who] and self._done[who] < k:
                    left = t0 + self.cfg.participant_timeout_s - time.monotonic()
                    if left <= 0:
                        raise LockstepTimeout(f"lockstep: participant {who!r} alive but silent for "
                                              f"{self.cfg.participant_timeout_s:g} s wall at period {k}")
                    self._cond.wait(min(left, 0.5))
                self.waits[who] += time.monotonic() - t0

    def _wait_joined(self) -> None:
        """Start barrier: block until every required participant is alive (bounded)."""
        deadline = time.monotonic() + self.cfg.join_timeout_s
        with self._cond:
            while not all(self._alive[w] for w in self.cfg.require):
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = [w for w in self.cfg.require if not self._alive[w]]
                    raise LockstepTimeout(f"participants {missing} did not join within "
                                          f"{self.cfg.join_timeout_s:g} s wall; not starting the clock")
                self._cond.wait(min(left, 0.2))

    # -- main loop
    def run(self, progress=None) -> dict:
        """Fly ``duration_s``; returns the plant result (also written to out_dir)."""
        cfg, v, p = self.cfg, self.v, self.plant
        n = int(round(cfg.duration_s / v.period))
        self._subscribe()
        if self.z is None and any(ev.get("type") != "inject" for ev in cfg.events):
            raise ValueError("scheduled orchestrator events need a Zenoh session (--zenoh-connect)")
        if self.cfg.require:
            if self.z is None:
                raise ValueError("require needs a Zenoh session (participants join over Zenoh)")
            self._wait_joined()
        ts, X, ON = [p.t], [p.x.copy()], []
        meas = p.measure()
        wall0 = time.monotonic()
        pace = cfg.factor if cfg.clock is ClockMode.PACED else 1.0
        wd = 0
        try:
            for k in range(n):
                t = p.t
                if self.z is not None:
                    held = self._hold(k, t)
                    wall0 += held
                    self.paused_s += held
                self._scheduled(t)
                self._apply_injections(t)
                if self.z is not None:
                    put_json(self.z, KEY_CLOCK, {"k": k, "t": t, "phase": "tick", "mode": cfg.clock.value})
                status = {"k16": (k - 1) % 65536, "open_mask": 0, "fault_mask": self._fault_mask(t),
                          "tank_pct": 100 * p.thrusters.tank_fraction, "watchdog": wd}
                hb = {"seq": k % 256, "state": 1, "clock_mode": CLOCK_CODE[cfg.clock],
                      "vehicle": 1 if v.dof == 6 else 2, "watchdog": wd, "time_ms": round(t * 1e3) % 2**32}
                self.can.set_time(t)
                self._send([self.codec.encode("THR_STATUS", status, t), self.codec.encode("PLANT_HEARTBEAT", hb, t)]
                           + sensor_frames(self.codec, v, k, t, meas))
                if cfg.clock is ClockMode.LOCKSTEP:
                    on = self._wait_cmd(k, None)
                else:
                    on = self._wait_cmd(k, wall0 + (k + 0.9) * v.period / pace)
                wd = int(on is None)
                if on is None:
                    self.watchdog_trips += 1
                    self._event({"type": "watchdog", "k": k})
                    on = np.zeros(v.n_thrusters)
                with self._lock:
                    expected = [w for w in PARTICIPANTS if self._alive[w]]
                if self.z is not None:
                    put_json(self.z, KEY_CLOCK, {"k": k, "t": t, "phase": "cmd", "mode": cfg.clock.value})
                if cfg.clock is ClockMode.LOCKSTEP:
                    t_wait = time.monotonic()
                    self._wait_participants(k, expected)
                    if any(self._seen[w] and not self._alive[w] for w in PARTICIPANTS):
                        time.sleep(max(0.0, v.period / cfg.absent_factor - (time.monotonic() - t_wait)))
                res = p.step(on)
                meas = res.measurement
                ts.append(res.t)
                X.append(res.truth)
                ON.append(res.on_times)
                if self.z is not None:
                    put_json(self.z, KEY_TRUTH, {"k": k + 1, "t": res.t, "x": res.truth.tolist(),
                                                 "on_times": res.on_times.tolist(),
                                                 "fault_mask": self._fault_mask(res.t)})
                if progress:
                    progress(k + 1, n)
                if cfg.clock is not ClockMode.LOCKSTEP:
                    sleep = wall0 + (k + 1) * v.period / pace - time.monotonic()
                    if sleep > 0:
                        time.sleep(sleep)
        finally:
            wall = time.monotonic() - wall0
            if self.z is not None:
                put_json(self.z, KEY_CLOCK, {"k": p.k, "t": p.t, "phase": "end", "mode": cfg.clock.value})
        th = p.thrusters
        result = {
            "vehicle": v.name, "duration_s": p.t, "periods": p.k, "wall_time_s": wall,
            "real_time_factor": p.t / wall if wall > 0 else None, "clock": cfg.clock.value,
            "watchdog_trips": self.watchdog_trips, "can": dict(self.can.counters),
            "can_bad_frames": self.can_bad_frames, "propellant_used": th.propellant_used,
            "on_time_total": th.on_time_total.tolist(), "fire_count": th.fire_count.tolist(),
            "failures": [{"thruster": f.thruster, "mode": f.mode.value, "start_time_s": f.start_time_s}
                         for f in th.failures],
            "wait_s": self.waits, "events": self.events, "paused_s": self.paused_s,
        }
        if cfg.out_dir is not None:
            np.savez(cfg.out_dir / "truth.npz", t=np.array(ts), X=np.array(X),
                     on_times=np.array(ON) if ON else np.zeros((0, v.n_thrusters)))
            (cfg.out_dir / "plant.json").write_text(json.dumps(result, indent=1))
        return result


# ------------------------------------------------------------------- CLI
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", default="6dof")
    p.add_argument("--x0", type=lambda s: tuple(float(v) for v in s.split(",")), default=None,
                   help="initial state, comma-separated (default: the representative maneuver start)")
    p.add_argument("--duration", type=float, default=120.0, help="run length [s sim]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", action="store_true")
    p.add_argument("--truth-errors", action="store_true")
    p.add_argument("--clock", choices=[m.value for m in ClockMode], default="lockstep")
    p.add_argument("--factor", type=float, default=1.0, help="pace factor (paced mode)")
    p.add_argument("--failure", action="append", default=[], metavar="JSON",
                   help='failure at start, e.g. \'{"thruster": 9, "start_time_s": 0}\' (repeatable)')
    p.add_argument("--announce-failures", action="store_true",
                   help="report failures in THR_STATUS.fault_mask (default: 0, the satellite's FDI finds them)")
    p.add_argument("--zenoh-connect", action="append", default=[], metavar="tcp/127.0.0.1:PORT")
    p.add_argument("--zenoh-listen", action="append", default=[], metavar="tcp/127.0.0.1:PORT")
    p.add_argument("--ready-file", type=Path, help="write {pty, pid} here once the CAN pty is open")
    p.add_argument("--out", type=Path, default=None, help="output folder (truth.npz, plant.json, can.log)")
    p.add_argument("--cmd-timeout", type=float, default=30.0, help="lockstep wall timeout [s]")
    p.add_argument("--start-delay", type=float, default=0.0,
                   help="wall seconds to wait after the pty opens before period 0 (standalone use)")
    p.add_argument("--start-file", type=Path, help="wait until this file exists before period 0")
    p.add_argument("--require", type=lambda s: tuple(w for w in s.split(",") if w), default=(),
                   help="participants that must be alive before period 0, e.g. relay,ground")
    p.add_argument("--join-timeout", type=float, default=30.0, help="wall limit for --require [s]")
    p.add_argument("--can-interface", default="pty",
                   help="pty (default: the plant is the slcan adapter on a pseudo-terminal) or a python-can "
                        "interface to join a bus as a node: slcan (USB-CAN adapter or tfr-hil canbus pty), "
                        "socketcan, virtual, ...")
    p.add_argument("--can-channel", default=None, help="python-can channel, e.g. /dev/ttyACM0, can0")
    p.add_argument("--can-bitrate", type=int, default=500_000, help="CAN bit rate [bit/s]")
    p.add_argument("--event", action="append", default=[], metavar="JSON",
                   help='scheduled event at its exact sim time, e.g. \'{"type": "inject", "at_s": 10, '
                        '"thruster": 9}\' (repeatable; other types wait for the orchestrator in lockstep)')


def run_from_args(a) -> int:
    if a.clock == "paced" and not (np.isfinite(a.factor) and a.factor > 0):
        raise ValueError(f"--factor must be > 0, got {a.factor}")
    fails = [ThrusterFailure(**json.loads(s)) for s in a.failure]
    cfg = PlantProcessConfig(vehicle=a.vehicle, x0=a.x0, duration_s=a.duration, seed=a.seed, noise=a.noise,
                             truth_errors=a.truth_errors, clock=ClockMode(a.clock), factor=a.factor,
                             failures=fails, announce_failures=a.announce_failures, cmd_timeout_s=a.cmd_timeout,
                             out_dir=a.out,
                             require=a.require, join_timeout_s=a.join_timeout, can_interface=a.can_interface,
                             can_channel=a.can_channel, can_bitrate=a.can_bitrate,
                             events=[json.loads(s) for s in a.event])
    session = open_zenoh(a.zenoh_connect, a.zenoh_listen) if (a.zenoh_connect or a.zenoh_listen) else None
    proc = None
    try:
        proc = PlantProcess(cfg, session)
        if a.ready_file:
            tmp = a.ready_file.with_suffix(".tmp")
            tmp.write_text(json.dumps({"pty": proc.can.path, "pid": os.getpid()}))
            tmp.replace(a.ready_file)
        print(f"plant: CAN slcan pty {proc.can.path}", file=sys.stderr, flush=True)
        if a.start_file:
            while not a.start_file.exists():
                time.sleep(0.02)
        time.sleep(a.start_delay)
        proc.wait_open(a.cmd_timeout)
        res = proc.run()
        print(json.dumps({k: res[k] for k in ("periods", "wall_time_s", "real_time_factor",
                                              "watchdog_trips")}), file=sys.stderr)
    finally:
        if proc is not None:
            proc.close()
        if session is not None:
            session.close()
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tfr-hil plant", description="plant process (clock owner)")
    add_arguments(ap)
    try:
        return run_from_args(ap.parse_args(argv))
    except (ValueError, LockstepTimeout) as e:
        print(f"tfr-hil plant: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
