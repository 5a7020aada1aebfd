"""Ground-station daemon: delay-compensated MPC over the radio link (thesis 5.3, Fig. 5-2).

For each TFR_SCHEDULE_REQUEST (state x_k and the on-times the satellite has
committed for k..k+c-1):

    u_i  = thrusters_to_pairs(on_i / T * F_peak)      committed pair controls [N]
    x^   = propagate x_k over c periods with u_0..u_{c-1}    (the MPC's own
           nominal RK4 model, MPCController._predict; skipped with prediction off)
    U    = MPC solve from x^ (warm start: previous U shifted by c, eq. 5.5)
    send   TFR_SCHEDULE {k_start = k + c, U, step_periods}

Sim-time stamp of the reply: t_send = max(t_request, t_phase) + compute_time_s
(a modelled solve time; in realtime / paced mode the measured one if larger),
so lockstep runs are reproducible and the link emulator delays the reply as
if it had taken that long. Deadline: c T - margin [s]. In lockstep the solver
gets no wall deadline (results must not depend on machine load; the SQP's
iteration caps bound the work) and ``deadline_misses`` counts solves slower
than the real-time deadline; in paced / realtime mode the deadline is passed
to the solver (scaled by 1 / factor) and a solve that hits it is a miss.

Restart safety: schedule ids are ``request k + 1`` (monotonic across
restarts, no state needed to stay valid); the warm start and counters are
saved to ``--state`` after every solve and reloaded on start, so a restarted
daemon resumes with the next request it receives.

Zenoh out: ``tfr/gs/state``, ``tfr/gs/plan``, ``tfr/gs/solver``, ``tfr/gs/link``,
``tfr/gs/health``, ``tfr/gs/ack``, ``tfr/gs/command`` (TFR_COMMAND_ACK verdicts).
Zenoh in: ``tfr/gs/cmd/target`` {"position",
"attitude"} or {"x_ref"}, ``tfr/gs/cmd/failures`` {"failed": [ids]},
``tfr/gs/cmd/controller`` {"controller": "mpc" | "pd-mix" | ... | "piecewise" | "safe"} (an on-board
controller is commanded over MAVLink: mask, target, selection, groundstation/commander.py; the
MPC then stops answering requests; "safe" is TFR_CONTROLLER_SAFE alone: the satellite's commanded
safe mode), ``tfr/gs/cmd/safe`` {} (the same as {"controller": "safe"}),
``tfr/gs/cmd/mode`` {"mode": "mpc" | "pause" | "silent"} ("silent": the ground goes silent, no
schedules, no heartbeats, so the satellite flies out its schedule and enters its safe mode when
the link times out, a link-loss drill; "mpc" ends it), ``tfr/gs/cmd/params``
{"Q", "R", "horizon", "prediction", "compute_time_s", "margin_s"}. Each command is answered by
``tfr/gs/event`` {"type": "command", "what", "ok", "error", "id"} (``id`` echoed from the command).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import queue
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from groundstation.commander import CommandSender, controller_by_name
from groundstation.mpc.controller import MPCController, MPCControllerOptions, variant_settings
from groundstation.mpc.model import AttitudeError
from groundstation.mpc.problem import MPCProblem
from groundstation.mpc.sqp import SQPStatus
from protocol.messages import (
    Layout,
    Schedule,
    ScheduleAck,
    ScheduleRequest,
    SolverStatus,
    StateEstimate,
    ThrusterState,
    encode_schedule,
)
from protocol.messages import Vehicle as WireVehicle
from sim_plant.dynamics import rest_state
from sim_plant.vehicle import Vehicle, load_vehicle

GS_SYSID, GS_COMPID = 255, 190
KEY_GS = "tfr/gs/{what}"
KEY_CMD = "tfr/gs/cmd/{what}"
COMMAND_STREAM = 1
"""Commands (mask, target, controller selection) go up on their own signing stream (link id + 1):
its timestamps are not pushed up by a schedule stamped ahead with the modelled solve time, so the
relay puts an operator's command on the air before that schedule (testbed/hil/relay.py)."""


def _finite(x, lo: float) -> bool:
    """x is a real number (not a bool), finite and >= lo."""
    return not isinstance(x, bool) and isinstance(x, int | float) and math.isfinite(x) and x >= lo


@dataclass(frozen=True)
class DaemonConfig:
    """prediction : delay compensation on (thesis 5.3). compute_time_s : modelled
    solve time [s sim]. margin_s : deadline margin [s]; deadline = c T - margin.
    realtime_factor : None in lockstep, else sim seconds per wall second.
    attitude_error : 3DOF error form. mpc_overrides : MPCProblem.thesis overrides.
    mpc_variant : "tuned" | "thesis" (groundstation.mpc.controller.variant_settings)."""

    prediction: bool = True
    compute_time_s: float = 1.5
    margin_s: float = 0.5
    realtime_factor: float | None = None
    attitude_error: str = "half-angle"
    mpc_overrides: dict = dataclasses.field(default_factory=dict)
    mpc_variant: str = "tuned"

    def __post_init__(self):
        if not isinstance(self.prediction, bool):
            raise ValueError(f"prediction must be true or false, got {self.prediction!r}")
        for name in ("compute_time_s", "margin_s"):
            if not _finite(getattr(self, name), 0.0):
                raise ValueError(f"{name} must be a finite number >= 0 [s], got {getattr(self, name)!r}")
        f = self.realtime_factor
        if f is not None and not (_finite(f, 0.0) and f > 0):
            raise ValueError(f"realtime_factor must be a finite number > 0, got {f!r}")
        if not isinstance(self.mpc_overrides, dict):
            raise ValueError(f"MPC overrides must be a JSON object, got {self.mpc_overrides!r}")


@dataclass
class SolveOutcome:
    schedule: Schedule
    x_pred: np.ndarray
    X: np.ndarray
    wall_ms: float
    deadline_miss: bool
    status: str
    mask: list[int]


WIRE_STATUS = {SQPStatus.CONVERGED: SolverStatus.OPTIMAL, SQPStatus.MAX_ITER: SolverStatus.MAX_ITER,
               SQPStatus.DEADLINE: SolverStatus.DEADLINE, SQPStatus.INFEASIBLE: SolverStatus.INFEASIBLE,
               SQPStatus.LINE_SEARCH_FAILED: SolverStatus.NUMERICAL_ERROR}
"""The SQP's outcome as TFR_SOLVER_STATUS (tfr.xml), one entry per SQPStatus member."""


def wire_status(status: SQPStatus, violation: float, feas_tol: float) -> SolverStatus:
    """TFR_SOLVER_STATUS of a solve: WIRE_STATUS[status]; a "converged" best guess whose terminal
    residual is above 1e3 feas_tol [units of e] is sent as INFEASIBLE (its controls are a fallback)."""
    out = WIRE_STATUS[status]
    if out is SolverStatus.OPTIMAL and violation > feas_tol * 1e3:
        return SolverStatus.INFEASIBLE
    return out


def _overrides(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        out[k] = np.asarray(v, float) if isinstance(v, list) else v
    return out


def stuck_on_offset(v: Vehicle, stuck_on: np.ndarray) -> np.ndarray | None:
    """Pair forces [N] of stuck-on thrusters: the valve open all period gives its peak thrust F on
    its pair (+F on the pair's positive side, -F on its negative side); None if none is stuck on."""
    if not np.any(stuck_on):
        return None
    off = np.zeros(v.n_pairs)
    for p, (pos, neg) in enumerate(v.pairs):
        off[p] = v.peak_thrust * (float(stuck_on[pos]) - float(stuck_on[neg]))
    return off


def health_from_message(m, n_thrusters: int) -> dict:
    """Checked fields of a TFR_THRUSTER_HEALTH frame; ValueError naming the bad field (the frame is
    then counted as bad and changes nothing). ``isolated_s``: per thruster the FDI's isolation time
    [s sim] or None; ``confidence``: its margin [nats] (0: not isolated by the FDI)."""
    n = int(m.n_thrusters)
    if n != n_thrusters:
        raise ValueError(f"thruster health for {n} thrusters, the vehicle has {n_thrusters}")
    state = np.array(m.state[:n], int)
    known = {int(s) for s in ThrusterState}
    if any(int(s) not in known or s == ThrusterState.UNKNOWN for s in state):
        raise ValueError(f"thruster health state {state.tolist()}: each of the {n} entries must be one of "
                         f"{sorted(known - {int(ThrusterState.UNKNOWN)})} (TFR_THRUSTER_STATE)")
    if int(m.failed_mask) >> n:
        raise ValueError(f"thruster health failed_mask {int(m.failed_mask):#x} has bits beyond thruster {n}")
    iso_ms = [int(x) for x in m.isolated_ms[:n]]
    t_ms = int(m.time_us) / 1e3
    if any(x != ISOLATED_NONE and x > t_ms for x in iso_ms):
        raise ValueError(f"thruster health isolated_ms {iso_ms} later than the frame's time {t_ms:g} ms")
    return {"k": int(m.k), "failed_mask": int(m.failed_mask), "state": state,
            "confidence": [int(c) for c in m.confidence[:n]],
            "isolated_s": [None if x == ISOLATED_NONE else x / 1e3 for x in iso_ms]}


ISOLATED_NONE = 2 ** 32 - 1  # TFR_THRUSTER_HEALTH.isolated_ms: not isolated by the FDI


class GroundStation:
    """Delay-compensated MPC on requests; no sockets (the process below owns them)."""

    def __init__(self, vehicle: Vehicle, x_ref: np.ndarray, cfg: DaemonConfig = DaemonConfig(),
                 operator_failed: list[int] | None = None):
        self.v, self.cfg = vehicle, cfg
        self.x_ref = np.asarray(x_ref, float)
        self.operator_mask = vehicle.mask(operator_failed or [])
        self.sat_mask = np.zeros(vehicle.n_thrusters, bool)
        self.health_off = np.zeros(vehicle.n_thrusters, bool)  # stuck-off per TFR_THRUSTER_HEALTH
        self.stuck_on = np.zeros(vehicle.n_thrusters, bool)  # stuck-on per TFR_THRUSTER_HEALTH
        self.paused = False
        self.wire = WireVehicle.SIXDOF if vehicle.dof == 6 else WireVehicle.THREEDOF
        self.records: list[dict] = []
        self.last_request_k = -1
        self._mask_used = None
        self._build()

    # ------------------------------------------------------------ configuration
    @property
    def mask(self) -> np.ndarray:
        return self.operator_mask | self.sat_mask | self.health_off

    def set_health(self, state: np.ndarray) -> bool:
        """The satellite's TFR_THRUSTER_HEALTH states (n,) (TFR_THRUSTER_STATE values): stuck-off ones
        join the MPC's mask (not announced, this is how the ground learns a failure); stuck-on ones
        are kept. The controller is rebuilt at once when the mask changes, so the next request (which
        the satellite sends at once after an isolation) is answered by the re-planned MPC. True if
        the mask changed."""
        st = np.asarray(state, int)
        self.health_off = st == ThrusterState.FAILED_OFF
        on = st == ThrusterState.FAILED_ON
        if np.array_equal(self.mask, self._mask_used) and np.array_equal(on, self.stuck_on):
            return False
        self.stuck_on = on
        self._build(warm=False)
        return True

    def _make(self, cfg: DaemonConfig, x_ref: np.ndarray, mask: np.ndarray) -> MPCController:
        """A controller for (cfg, x_ref, mask); ValueError on any bad value, nothing stored."""
        att = AttitudeError(cfg.attitude_error)
        pov, cov = variant_settings(self.v, cfg.mpc_variant)
        # a stuck-on valve is not commanded (masked) and enters the prediction as the constant force it is
        problem = MPCProblem.thesis(self.v, mask | self.stuck_on, attitude_error=att,
                                    u_offset=stuck_on_offset(self.v, self.stuck_on),
                                    **{**pov, **_overrides(cfg.mpc_overrides)})
        ctrl = MPCController(problem, x_ref, mask, MPCControllerOptions(
            delay_periods=problem.update_factor, prediction=cfg.prediction, deadline_s=None, **cov))
        ctrl.variant = cfg.mpc_variant
        return ctrl

    def _build(self, cfg: DaemonConfig | None = None, x_ref: np.ndarray | None = None, warm: bool = True) -> None:
        """Build and check the controller first, then swap it in with its settings (a refused
        command leaves the daemon as it was). warm: the new controller is warm-started from the old
        one's last solution; not on a mask change (a plan for the old mask is a poor start: the
        offline loop's measurement in MPCController.take_over)."""
        cfg = self.cfg if cfg is None else cfg
        x_ref = self.x_ref if x_ref is None else np.asarray(x_ref, float)
        mask = self.mask.copy()
        ctrl = self._make(cfg, x_ref, mask)
        prev = getattr(self, "ctrl", None)
        if prev is not None:
            if warm:
                ctrl.warm_start = prev.warm_start
            ctrl.carry_over(prev)  # a hold in progress goes on (MPCController.carry_over)
        self.cfg, self.x_ref, self.ctrl, self.c = cfg, ctrl.x_ref, ctrl, ctrl.problem.update_factor
        self._mask_used = mask

    @property
    def deadline_s(self) -> float:
        return self.c * self.v.period - self.cfg.margin_s

    def set_target(self, x_ref: np.ndarray) -> None:
        self._build(x_ref=x_ref)

    def set_operator_failures(self, failed: list[int]) -> None:
        self.operator_mask = self.v.mask(failed)

    def set_params(self, d: dict) -> None:
        known = {"prediction", "compute_time_s", "margin_s", "attitude_error", "mpc_variant"}
        cfg_kw = {k: v for k, v in d.items() if k in known}
        mpc_kw = {k: v for k, v in d.items() if k not in known}
        bad = set(mpc_kw) - set(MPCProblem.__dataclass_fields__)
        if bad:
            raise ValueError(f"unknown controller parameters {sorted(bad)}")
        self._build(cfg=dataclasses.replace(self.cfg, **cfg_kw, mpc_overrides={**self.cfg.mpc_overrides, **mpc_kw}))

    # ------------------------------------------------------------ warm start persistence
    def state(self) -> dict:
        p = self.ctrl.warm_start
        return {"last_request_k": self.last_request_k, "prev_U": None if p is None else p.tolist()}

    def restore(self, d: dict) -> None:
        self.last_request_k = int(d.get("last_request_k", -1))
        if d.get("prev_U") is not None:
            self.ctrl.warm_start = np.asarray(d["prev_U"], float)

    # ------------------------------------------------------------ the solve
    def handle_request(self, req: ScheduleRequest, t_phase: float, wall_deadline_s: float | None = None
                       ) -> SolveOutcome | None:
        """Answer one request; None if paused or the request is older than one already answered."""
        if req.k <= self.last_request_k or self.paused:
            return None
        if req.on_time_s.shape[0] != self.c:
            raise ValueError(f"request k={req.k} commits {req.on_time_s.shape[0]} periods, the MPC's c is {self.c}")
        v, T = self.v, self.v.period
        self.sat_mask = np.array([(req.failure_mask >> i) & 1 for i in range(v.n_thrusters)], bool)
        if not np.array_equal(self.mask, self._mask_used):
            self._build(warm=False)
        ctrl = self.ctrl
        committed = {req.k + i: v.thrusters_to_pairs(np.asarray(on) / T * v.peak_thrust)
                     for i, on in enumerate(req.on_time_s)}
        ctrl.options = dataclasses.replace(ctrl.options, deadline_s=wall_deadline_s)
        # offset-free MPC: the satellite filter's disturbance estimate (3DOF table slope), if it has one
        ctrl.set_disturbance(np.asarray(req.disturbance, float)[: 3 if v.dof == 6 else 2], req.disturbance_sigma)
        t0 = time.perf_counter()
        rec = ctrl.solve_request(req.k, req.x, committed)
        wall = time.perf_counter() - t0
        res = rec.result
        self.last_request_k = req.k
        status = res.status.value
        sstatus = wire_status(res.status, res.violation, ctrl.problem.feas_tol)
        miss = status == "deadline" or wall > self.deadline_s
        model_s = self.cfg.compute_time_s
        if self.cfg.realtime_factor is not None:
            model_s = max(model_s, wall * self.cfg.realtime_factor)
        t_send = max(req.time_us * 1e-6, t_phase) + model_s
        sched = Schedule(req.k + 1, rec.k_start, req.k, ctrl.problem.step_periods, np.asarray(res.U, float),
                         Layout.PAIRS, self.wire, sstatus, float(res.cost), wall * 1e3, int(res.iterations),
                         round(t_send * 1e6))
        out = SolveOutcome(sched, rec.x_start, np.asarray(res.X), wall * 1e3, miss, status,
                           [int(i) + 1 for i in np.flatnonzero(self.mask)])
        self.records.append({"request_k": req.k, "ms": wall * 1e3, "status": status, "miss": miss})
        return out


# ====================================================================== process
class DaemonProcess:
    def __init__(self, gs: GroundStation, endpoint, session, state_file: Path | None, trigger: str,
                 period: float, controller: str = "mpc", x_start: np.ndarray | None = None,
                 scheduled: list[dict] | None = None):
        self.gs, self.ep, self.z = gs, endpoint, session
        self.cmd = CommandSender(int(gs.wire))
        self.x_start = gs.x_ref if x_start is None else np.asarray(x_start, float)
        self.want = None if controller == "mpc" else controller_by_name(controller).name
        gs.paused = self.want is not None
        self.state_file = state_file
        self.trigger = trigger
        self.silent = False  # mode "silent": no schedules, no heartbeats (the satellite's failsafe takes over)
        self.k_phase: int | None = None  # the last phase handled
        # scenario controller switches [{"at_s", "controller"}], executed here at the first phase k with
        # k T >= at_s, so a lockstep run is deterministic (a restarted ground skips those already due)
        self.scheduled = sorted(scheduled or [], key=lambda e: e["at_s"])
        for e in self.scheduled:
            controller_by_name(e["controller"])  # a bad name: ValueError before any socket is used
        self.T = period
        self.q: queue.Queue = queue.Queue()
        self.subs = []
        self.link = {"sent": 0, "received": 0, "acks": {}, "schedules_sent": 0, "requests": 0,
                     "bad_requests": 0, "schedules_rejected": 0, "bad_frames": {}}
        self.last_clock = (0.0, time.monotonic())

    def put(self, what: str, obj: dict) -> None:
        self.z.put(KEY_GS.format(what=what), json.dumps(obj).encode())

    def _enqueue(self, kind):
        def cb(sample):
            try:
                d = json.loads(sample.payload.to_bytes())
            except ValueError:
                return
            if kind == "clock":
                self.last_clock = (float(d.get("t", 0.0)), time.monotonic())
                if d.get("phase") != "cmd" or self.trigger != "clock":
                    return
            self.q.put((kind, d, str(sample.key_expr)))
        return cb

    def subscribe(self):
        from protocol.bus import KEY_CLOCK, KEY_SYNC

        z = self.z
        self.subs = [z.declare_subscriber(KEY_SYNC.format(who="relay"), self._enqueue("phase")),
                     z.declare_subscriber(KEY_CLOCK, self._enqueue("clock")),
                     z.declare_subscriber(KEY_CMD.format(what="*"), self._enqueue("cmd"))]

    def close(self):
        for s in self.subs:
            s.undeclare()
        self.subs = []

    def _command(self, key: str, d: dict) -> None:
        what = key.rsplit("/", 1)[-1]
        gs = self.gs
        try:
            if what == "target":
                x = d.get("x_ref")
                gs.set_target(np.asarray(x, float) if x is not None else
                              rest_state(gs.v.dof, d["position"], d.get("attitude")))
            elif what == "failures":
                gs.set_operator_failures([int(i) for i in d.get("failed", [])])
            elif what == "mode":
                if d.get("mode") not in ("mpc", "pause", "silent"):
                    raise ValueError(f"mode must be 'mpc', 'pause' or 'silent', got {d.get('mode')!r}")
                gs.paused = d["mode"] != "mpc"
                self.silent = d["mode"] == "silent"
            elif what == "safe":
                self.want = controller_by_name("safe").name
            elif what == "params":
                gs.set_params(d)
            elif what == "controller":
                self.want = controller_by_name(str(d.get("controller"))).name
            else:
                raise ValueError(f"unknown command {what!r}")
            if self.want is not None and self.k_phase is not None and not self.silent:
                # up now, stamped with the last phase, not at the next one: in paced and real time the relay
                # forwards it on arrival (lockstep: at its next phase), and the satellite applies it at its
                # next period boundary (console: confirmed within one period of the click)
                self._send_commands(self.k_phase, self.k_phase * self.T)
            self.put("event", {"type": "command", "what": what, "ok": True, "id": d.get("id")})
        except (ValueError, KeyError, TypeError) as e:
            self.put("event", {"type": "command", "what": what, "ok": False, "error": str(e), "id": d.get("id")})

    def _save(self):
        if self.state_file is not None:
            tmp = self.state_file.with_suffix(".tmp")
            tmp.write_text(json.dumps({**self.gs.state(), "link": self.link}))
            tmp.replace(self.state_file)

    def phase(self, k: int) -> None:
        """Handle everything the relay delivered at phase k, then report done."""
        from protocol.bus import KEY_SYNC

        t_phase = k * self.T
        first = self.k_phase is None
        self.k_phase = k
        self._scheduled_commands(k, t_phase, first)
        for r in self.ep.poll(t_phase):
            self.link["received"] += 1
            name = r.msg.get_type()
            try:
                self._handle(r.msg, t_phase)
            except ValueError as e:  # every frame is decoded here: a bad one is counted, never fatal
                if name == "TFR_SCHEDULE_REQUEST":
                    self.link["bad_requests"] += 1
                bad = self.link["bad_frames"]
                bad[name] = bad.get(name, 0) + 1
                self.put("event", {"type": "bad-frame", "message": name, "k": k, "error": str(e)})
        if not self.silent:
            self._send_commands(k, t_phase)
            self.ep.send(self.ep.mod.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), t_phase)
        self.link["sent"] = self.ep.sent
        self.link["rejected_frames"] = {str(r): n for r, n in self.ep.counters.rejected.items()}
        if k % 5 == 0:
            self.put("link", {"k": k, **self.link})
        self.z.put(KEY_SYNC.format(who="ground"), json.dumps({"k": k}).encode())

    def _scheduled_commands(self, k: int, t_phase: float, first: bool) -> None:
        """Scenario switches due at phase k (k T >= at_s) become this phase's wanted controller; at a
        (re)start the ones already past are dropped, not replayed."""
        while self.scheduled and self.scheduled[0]["at_s"] <= t_phase + 1e-9:
            e = self.scheduled.pop(0)
            if first and e["at_s"] <= t_phase - self.T + 1e-9:
                continue
            self.want = controller_by_name(e["controller"]).name
            self.put("event", {"type": "scheduled-command", "what": "controller", "controller": e["controller"],
                               "at_s": e["at_s"], "k": k})

    def _handle(self, m, t_phase: float) -> None:
        """Decode and act on one verified frame; ValueError on a frame that does not decode."""
        gs = self.gs
        name = m.get_type()
        if name == "TFR_SCHEDULE_REQUEST":
            self.link["requests"] += 1
            self._answer(ScheduleRequest.from_message(m), t_phase)
        elif name == "TFR_STATE_ESTIMATE":
            st = StateEstimate.from_message(m)
            if st.vehicle is not gs.wire:
                raise ValueError(f"state estimate for vehicle {st.vehicle.name}, this ground flies {gs.wire.name}")
            self.put("state", {"k": st.k, "t": st.time_us * 1e-6, "x": st.x.tolist(), "mode": int(st.mode),
                               "failure_mask": int(st.failure_mask), "x_ref": gs.x_ref.tolist()})
        elif name == "TFR_SCHEDULE_ACK":
            ack = ScheduleAck.from_message(m)
            key = ack.result.name
            self.link["acks"][key] = self.link["acks"].get(key, 0) + 1
            self.link["schedules_rejected"] = int(ack.rejected_total)
            self.put("ack", {"k": ack.k_now, "schedule_id": ack.schedule_id, "result": key, "detail": ack.detail})
        elif name == "TFR_THRUSTER_HEALTH":
            h = health_from_message(m, gs.v.n_thrusters)
            changed = gs.set_health(h["state"])
            self.put("health", {"k": h["k"], "failed_mask": h["failed_mask"], "state": h["state"].tolist(),
                                "confidence": h["confidence"], "isolated_s": h["isolated_s"],
                                "mask_changed": changed, "mask": [int(i) + 1 for i in np.flatnonzero(gs.mask)]})
        elif name == "TFR_COMMAND_ACK":
            self.put("command", {"k": int(t_phase / self.T + 0.5), **self.cmd.on_ack(m)})

    def _send_commands(self, k: int, t: float) -> None:
        """A wanted controller change goes up now (mask, target, selection); unacked ones again."""
        gs, msgs = self.gs, []
        if self.want is not None:
            name, self.want = self.want.lower().replace("_", "-"), None
            mask = int(sum(1 << int(i) for i in np.flatnonzero(gs.operator_mask)))
            msgs = (self.cmd.select(name, gs.x_ref, self.x_start, mask, k, t) if name not in ("mpc", "safe")
                    else [self.cmd.controller(name, k, t)])
            gs.paused = name != "mpc"
        for m in msgs + self.cmd.resend(k):
            self.ep.send(m, t, stream=COMMAND_STREAM)
        self.link["commands"] = dict(self.cmd.verdicts)

    def _answer(self, req: ScheduleRequest, t_phase: float) -> None:
        gs = self.gs
        f = gs.cfg.realtime_factor
        wall_dl = None if f is None else max(0.05, gs.deadline_s / f - (time.monotonic() - self.last_clock[1]))
        out = gs.handle_request(req, t_phase, wall_dl)
        if out is None:
            return
        s = out.schedule
        for part in encode_schedule(s):
            self.ep.send(part, s.time_us * 1e-6)
        self.link["schedules_sent"] += 1
        self.put("solver", {"request_k": req.k, "k_start": s.k_start, "status": out.status, "ms": out.wall_ms,
                            "iterations": s.iterations, "cost": s.cost, "deadline_miss": out.deadline_miss,
                            "mask": out.mask, "t_send": s.time_us * 1e-6,
                            "disturbance": self.gs.ctrl.disturbance.tolist()})  # modelled a_d [m/s^2]
        self.put("plan", {"request_k": req.k, "k_start": s.k_start, "step_periods": s.step_periods,
                          "x_req": req.x.tolist(), "x_pred": out.x_pred.tolist(), "X": out.X.tolist(),
                          "U": s.u.tolist()})
        self._save()

    def run(self) -> None:
        while True:
            try:
                kind, d, key = self.q.get(timeout=1.0)
            except queue.Empty:
                continue
            if kind == "cmd":
                self._command(key, d)
            elif kind in ("phase", "clock"):
                self.phase(int(d["k"]))


def _scheduled_arg(s: str) -> list[dict]:
    """--scheduled: a JSON list of {"at_s": finite s >= 0, "controller": a TFR_CONTROLLER name}."""
    try:
        v = json.loads(s)
        if not isinstance(v, list):
            raise ValueError("a JSON list expected")
        for e in v:
            if not isinstance(e, dict) or set(e) != {"at_s", "controller"}:
                raise ValueError(f"each entry must be {{\"at_s\", \"controller\"}}, got {e!r}")
            at = e["at_s"]
            if isinstance(at, bool) or not isinstance(at, int | float) or not math.isfinite(at) or at < 0:
                raise ValueError(f"at_s must be a finite number >= 0 [s], got {at!r}")
            controller_by_name(str(e["controller"]))
        return [{"at_s": float(e["at_s"]), "controller": str(e["controller"])} for e in v]
    except ValueError as err:  # json.JSONDecodeError is a ValueError
        raise argparse.ArgumentTypeError(str(err)) from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    from sim_plant.vehicle import parse_thruster_ids as _ids

    p.add_argument("--vehicle", default="6dof")
    p.add_argument("--target", type=lambda s: [float(x) for x in s.split(",")], default=None,
                   help="target position [m], comma-separated (default: the representative maneuver's end)")
    p.add_argument("--failed", type=_ids, default=(), help="failures known by the operator, e.g. 9")
    p.add_argument("--controller", default="mpc",
                   help="mpc (solved here) or an on-board controller commanded over MAVLink: pd-mix, pd-pinv, "
                        "pd-active-set, pd-active-set-weighted, piecewise")
    p.add_argument("--start", type=lambda s: [float(x) for x in s.split(",")], default=None,
                   help="maneuver start position [m] (the piecewise plan's origin; default the maneuver's)")
    p.add_argument("--no-prediction", action="store_true")
    p.add_argument("--compute-time", type=float, default=1.5, help="modelled solve time [s sim]")
    p.add_argument("--margin", type=float, default=0.5, help="deadline margin [s]")
    p.add_argument("--realtime-factor", type=float, default=None, help="paced/realtime: sim s per wall s")
    p.add_argument("--attitude-error", choices=["half-angle", "sin"], default="half-angle")
    p.add_argument("--mpc", default="{}", help="JSON overrides of MPCProblem.thesis (Q, R, horizon ...)")
    p.add_argument("--mpc-variant", choices=["tuned", "thesis"], default="tuned")
    p.add_argument("--port", type=int, default=0, help="local UDP port (keep it across restarts)")
    p.add_argument("--mav-peer", type=int, default=None, help="UDP port on 127.0.0.1 to send to (relay side B)")
    p.add_argument("--mav", default=None, metavar="CONN",
                   help="MAVLink endpoint as a connection string instead of --port/--mav-peer: udpin:HOST:PORT, "
                        "udpout:HOST:PORT, tcpin:HOST:PORT, tcp:HOST:PORT, serial:DEVICE:BAUD")
    p.add_argument("--key", type=Path, default=None, help="signing key file (64 hex characters, mode 0600)")
    p.add_argument("--passphrase-file", type=Path, default=None,
                   help="instead of --key: a file (mode 0600) with a passphrase; key = SHA-256 (as MAVProxy)")
    p.add_argument("--signing-epoch", type=float, default=None,
                   help="Unix time [s] of sim t = 0 for signing timestamps (default: the MAVLink epoch 2015-01-01)")
    p.add_argument("--zenoh-connect", action="append", default=[])
    p.add_argument("--zenoh-listen", action="append", default=[])
    p.add_argument("--trigger", choices=["relay", "clock"], default="relay",
                   help="phase source: the link relay's sync (HIL run) or the plant clock (direct link)")
    p.add_argument("--state", type=Path, help="warm-start / counters file (restart safety)")
    p.add_argument("--scheduled", type=_scheduled_arg, default=[], metavar="JSON",
                   help='scenario controller switches, e.g. \'[{"at_s": 20.0, "controller": "piecewise"}]\': '
                        "sent at the first phase at or after at_s")
    p.add_argument("--out", type=Path)
    p.add_argument("--ready-file", type=Path)


def run_from_args(a) -> int:
    from protocol.bus import KEY_ALIVE, open_zenoh
    from protocol.logs import TlogWriter
    from protocol.mavlink import MAVLINK_EPOCH_UNIX_S, MavlinkEndpoint, SigningConfig, load_signing_key
    from sim_plant.maneuvers import maneuver

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    controller_by_name(a.controller)  # a bad name: exit 2 before any socket is opened
    v = load_vehicle(a.vehicle)
    x_ref = maneuver(v.dof)[1] if a.target is None else rest_state(v.dof, a.target)
    cfg = DaemonConfig(prediction=not a.no_prediction, compute_time_s=a.compute_time, margin_s=a.margin,
                       realtime_factor=a.realtime_factor, attitude_error=a.attitude_error,
                       mpc_overrides=json.loads(a.mpc), mpc_variant=a.mpc_variant)
    gs = GroundStation(v, x_ref, cfg, list(a.failed))
    if a.state and a.state.exists():
        gs.restore(json.loads(a.state.read_text()))
        print(f"groundstation: resumed after request k={gs.last_request_k}", file=sys.stderr)
    if (a.mav is None) == (a.mav_peer is None):
        raise ValueError("give exactly one of --mav CONN or --mav-peer PORT")
    signing = SigningConfig(load_signing_key(a.key, a.passphrase_file), link_id=2,
                            epoch_s=MAVLINK_EPOCH_UNIX_S if a.signing_epoch is None else a.signing_epoch)
    tlog = TlogWriter(a.out / "ground.tlog") if a.out else None
    ep = MavlinkEndpoint(GS_SYSID, GS_COMPID, signing, port=a.port,
                         peer=None if a.mav else ("127.0.0.1", a.mav_peer), tlog=tlog, conn=a.mav)
    z = open_zenoh(a.zenoh_connect, a.zenoh_listen)
    x_start = maneuver(v.dof)[0] if a.start is None else rest_state(v.dof, a.start)
    proc = DaemonProcess(gs, ep, z, a.state, a.trigger, v.period, a.controller, x_start, a.scheduled)
    token = None
    try:
        proc.subscribe()
        token = z.liveliness().declare_token(KEY_ALIVE.format(who="ground"))
        if a.ready_file:
            port = ep.address[1] if hasattr(ep.transport, "address") else None
            a.ready_file.write_text(json.dumps({"port": port, "pid": os.getpid()}))
        proc.run()
    finally:
        if token is not None:
            token.undeclare()
        proc.close()
        z.close()
        ep.close()
        if tlog:
            tlog.close()
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tfr-hil groundstation", description=__doc__.splitlines()[0])
    add_arguments(ap)
    try:
        return run_from_args(ap.parse_args(argv))
    except ValueError as e:
        print(f"tfr-hil groundstation: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
