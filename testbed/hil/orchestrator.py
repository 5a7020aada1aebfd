"""`tfr-hil run`: start plant, link relay, ground station and satellite as separate processes, fly a scenario.

Process diagram (all on 127.0.0.1, ports picked free at run time)::

                       Zenoh router (this process, tcp/127.0.0.1:Z)
            clock/truth/inject |   sync/alive  |  state/plan/solver/link  | timeline.jsonl
    +-------------+  slcan pty  +-------------+  UDP  +-------+  UDP  +---------------+
    | plant       |<----------->| satellite   |<----->| relay |<----->| ground station |
    | (clock)     |   CAN       | (emulated   | MAV 2 | (link |  MAV 2| (MPC daemon)   |
    +-------------+             |  or C fw)   |       |  emu) |       +---------------+
                                +-------------+       +-------+

Every child runs in its own process group (``start_new_session``); all are
stopped by pgid in ``finally`` (SIGTERM, then SIGKILL), whatever happens.
Outputs in ``--out``: summary.json, timeline.jsonl (every Zenoh sample with
wall and sim time), truth.npz, can.log, satellite.tlog, ground.tlog,
plant/relay/satellite JSON, process logs in logs/, states.png, thrusters.png.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from testbed.hil import wiring
from testbed.hil.scenario import Scenario

PY = sys.executable
STARTED: list[int] = []
"""Pids (= process-group ids) of every child started in this interpreter; tests check they are gone."""


class HilError(RuntimeError):
    """A HIL run could not be started or did not finish (message says which process and why)."""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log: Path


@dataclass
class ProcessGroup:
    """Children started in their own sessions; ``stop_all`` kills them by process group."""

    log_dir: Path
    children: dict[str, Child] = field(default_factory=dict)
    pids: list[int] = field(default_factory=list)

    def start(self, name: str, argv: list[str]) -> Child:
        log = self.log_dir / f"{name}.log"
        fh = open(log, "ab")  # noqa: SIM115 - handed to the child
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        p = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             start_new_session=True, env=env)
        fh.close()
        ch = Child(name, p, log)
        self.children[name] = ch
        self.pids.append(p.pid)
        STARTED.append(p.pid)
        return ch

    def tail(self, name: str, n: int = 15) -> str:
        ch = self.children.get(name)
        if ch is None or not ch.log.exists():
            return ""
        return "\n".join(ch.log.read_text(errors="replace").splitlines()[-n:])

    def stop(self, name: str, sig=signal.SIGTERM, wait_s: float = 5.0) -> None:
        ch = self.children.get(name)
        if ch is None:
            return
        _kill_group(ch.proc, sig, wait_s)

    def stop_all(self) -> None:
        for ch in reversed(list(self.children.values())):
            _kill_group(ch.proc, signal.SIGTERM, 5.0)


def _kill_group(p: subprocess.Popen, sig, wait_s: float) -> None:
    if p.poll() is None:
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            pass
        try:
            p.wait(wait_s)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(p.pid, signal.SIGKILL)  # stragglers in the group, even if the leader exited
    except (ProcessLookupError, PermissionError):
        pass
    try:
        p.wait(2.0)
    except subprocess.TimeoutExpired:
        pass


def _wait_file(path: Path, pg: ProcessGroup, name: str, timeout: float = 60.0) -> dict:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if path.exists():
            try:
                return json.loads(path.read_text())
            except ValueError:
                pass
        ch = pg.children[name]
        if ch.proc.poll() is not None:
            raise HilError(f"{name} exited with code {ch.proc.returncode} during start-up:\n{pg.tail(name)}")
        time.sleep(0.02)
    raise HilError(f"{name} did not become ready within {timeout:g} s:\n{pg.tail(name)}")


class Recorder:
    """Zenoh subscriber on tfr/** writing timeline.jsonl and keeping what the summary needs."""

    def __init__(self, session, path: Path, on_truth=None):
        self.f = open(path, "w")  # noqa: SIM115 - closed in close()
        self.lock = threading.Lock()
        self.t0 = time.monotonic()
        self.solver: list[dict] = []
        self.plans: list[dict] = []
        self.link: dict = {}
        self.events: list[dict] = []
        self.scheduled: list[dict] = []
        self.t_sim = 0.0
        self.on_truth = on_truth
        self.sub = session.declare_subscriber("tfr/**", self._cb)

    def _cb(self, sample):
        key = str(sample.key_expr)
        try:
            d = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self.lock:
            if self.f.closed:
                return
            self.f.write(json.dumps({"wall": round(time.monotonic() - self.t0, 4), "key": key, **d}) + "\n")
            if key == "tfr/gs/solver":
                self.solver.append(d)
            elif key == "tfr/gs/plan":
                self.plans.append(d)
            elif key == "tfr/gs/link":
                self.link = d
            elif key in ("tfr/plant/event", "tfr/gs/event"):
                self.events.append(d)
                if key == "tfr/plant/event" and d.get("type") == "scheduled":
                    self.scheduled.append(d)  # executed by the supervisor, acknowledged to the plant
        if key == "tfr/plant/truth":
            self.t_sim = float(d["t"])
            if self.on_truth:
                self.on_truth(d)

    def close(self):
        self.sub.undeclare()
        with self.lock:
            self.f.close()


FIRMWARE_BIN = Path(__file__).resolve().parents[2] / "satellite_fw" / "build" / "tfr_fw"
"""The C firmware (``make -C satellite_fw``); same command line and ready file as the Python twin."""

FIRMWARE_ENV = "TFR_FIRMWARE"
"""Environment variable naming another build of the firmware to fly with ``--satellite firmware``,
e.g. the ASan/UBSan build ``satellite_fw/build/asan/tfr_fw`` (``make -C satellite_fw asan``)."""


def satellite_program(kind: str) -> list[str]:
    """argv prefix of the satellite process: the emulated twin or the C firmware (same arguments follow).

    The firmware binary is ``$TFR_FIRMWARE`` when set (it must then be executable), else FIRMWARE_BIN.
    """
    if kind == "emulated":
        return [PY, "-m", "satellite_fw.emulated.process"]
    if kind == "firmware":
        chosen = os.environ.get(FIRMWARE_ENV)
        if chosen:
            if not os.access(chosen, os.X_OK):
                raise HilError(f"--satellite firmware: {FIRMWARE_ENV}={chosen} is not an executable file; "
                               "name a firmware build (e.g. satellite_fw/build/asan/tfr_fw from "
                               "`make -C satellite_fw asan`) or unset it for satellite_fw/build/tfr_fw")
            return [str(Path(chosen).resolve())]
        if not os.access(FIRMWARE_BIN, os.X_OK):
            raise HilError(f"--satellite firmware: the C firmware is not built ({FIRMWARE_BIN} missing); "
                           "run `make -C satellite_fw` (or scripts/setup.sh), or use --satellite emulated")
        return [str(FIRMWARE_BIN)]
    raise HilError(f"unknown satellite kind {kind!r}: emulated or firmware")


def _forge_unsigned_schedule(sat_port: int, vehicle, k_start: int) -> None:
    """Send one *unsigned* TFR_SCHEDULE straight to the satellite (an attacker on the radio)."""
    from protocol.mavlink import MavlinkEndpoint
    from protocol.messages import Layout, Schedule, encode_schedule
    from protocol.messages import Vehicle as WireVehicle

    wv = WireVehicle.SIXDOF if vehicle.dof == 6 else WireVehicle.THREEDOF
    u = np.full((5, vehicle.n_pairs), vehicle.u_pair_max)
    s = Schedule(10**9, k_start, k_start - 1, 4, u, Layout.PAIRS, wv)
    with MavlinkEndpoint(255, 190, None, peer=("127.0.0.1", sat_port)) as ep:
        for m in encode_schedule(s):
            ep.send(m, 0.0)


def run_hil(sc: Scenario, out: Path, progress=None, wall_timeout_s: float | None = None,
            console: bool = False) -> dict:
    """Fly scenario ``sc`` with separate processes; return the run summary (also out/summary.json).

    console : also start the web console (testbed/console) on the run's bus, with a fresh
    operator token in out/console.token (mode 0600); it stops with the run.

    Steps: prepare the output folder and link key; open the run's Zenoh router; start the
    plant and the relay; start the ground station and the satellite on the ports they
    report; release the plant's start barrier; supervise until the plant ends."""
    from protocol.bus import open_zenoh
    from sim_plant.maneuvers import maneuver
    from sim_plant.vehicle import load_vehicle

    sat_prog = satellite_program(sc.satellite.kind)
    v = load_vehicle(sc.vehicle)
    x0, x_ref = maneuver(v.dof, sc.maneuver)
    key_file = _prepare_out(out)
    key_args = ["--passphrase-file", sc.radio.passphrase_file] if sc.radio.passphrase_file else ["--key", str(key_file)]
    if sc.radio.passphrase_file:
        from protocol.mavlink import load_passphrase_file

        load_passphrase_file(sc.radio.passphrase_file)  # a bad file is a clear error before any process starts
    epoch = float(int(time.time()))  # signing timestamps: Unix time of sim t = 0, as MAVLink tools expect
    zep = f"tcp/127.0.0.1:{free_port()}"
    z = open_zenoh(listen=[zep], mode="router")
    print(f"tfr-hil run: {sc.name} -> {out}; live view: tfr-hil monitor --zenoh-connect {zep}",
          file=sys.stderr, flush=True)
    pg = ProcessGroup(out / "logs")
    rec = None
    c = v.update_factor
    try:
        rec = Recorder(z, out / "timeline.jsonl", progress)
        if console:
            pg.start("console", [PY, "-m", "testbed.console.cli", "--zenoh-connect", zep, "--out", str(out),
                                 "--new-token", "--ready-file", str(out / "console.ready")])
        bus = wiring.start_canbus(pg, PY, out, sc.can.echo, _wait_file) if sc.can.interface == "canbus" else None
        bus_args = ["--can-interface", "slcan", "--can-channel", bus["plant"],
                    "--can-bitrate", str(sc.can.bitrate)] if bus else []
        pg.start("plant", _plant_argv(sc, out, x0, zep) + bus_args)
        tty = wiring.start_serial_pairs(pg, out, ("sat", "gnd")) if sc.radio.transport == "serial" else None
        mav_sat, mav_gnd = (f"serial:{tty[n][0]}:{sc.radio.baud}" for n in ("sat", "gnd")) if tty else (None, None)
        gport = free_udp_port()
        relay_argv = [PY, "-m", "testbed.hil.relay", "--config", json.dumps(sc.link_json()),
                      "--seed", str(sc.seed), "--period", str(v.period), "--zenoh-connect", zep,
                      "--peer-b", str(gport), "--out", str(out), "--ready-file", str(out / "relay.ready"),
                      "--signing-epoch", repr(epoch)]
        relay_argv += ["--conn-a", f"serial:{tty['sat'][1]}:{sc.radio.baud}",
                       "--conn-b", f"serial:{tty['gnd'][1]}:{sc.radio.baud}",
                       "--far-a", tty["sat"][0], "--far-b", tty["gnd"][0]] if tty else []
        relay_argv += ["--observer", sc.radio.observer] if sc.radio.observer else []
        pg.start("relay", relay_argv)
        plant = _wait_file(out / "plant.ready", pg, "plant")
        relay = _wait_file(out / "relay.ready", pg, "relay")
        gs_cmd = _ground_argv(sc, out, v, x0, x_ref, gport, relay["port_b"], key_args, zep, mav_gnd, epoch)
        pg.start("ground", gs_cmd)
        pg.start("satellite", [*sat_prog, *_satellite_args(sc, out, bus["satellite"] if bus else plant["pty"],
                                                            relay["port_a"], key_args, c, mav_sat, epoch)])
        _wait_file(out / "ground.ready", pg, "ground")
        sat = _wait_file(out / "sat.ready", pg, "satellite")
        if console:
            info = _wait_file(out / "console.ready", pg, "console")
            print(f"tfr-hil run: console {info['url']} (operator token in {info['token_file']}, mode 0600; "
                  f"replay afterwards: tfr-hil console --replay {out})", file=sys.stderr, flush=True)
        # The plant itself waits (bounded) for the relay's and ground's liveliness tokens
        # before period 0 (--require), so no start-up race can fly a run without them.
        (out / "start").write_text("go")
        wall = _supervise(sc, pg, rec, z, gs_cmd, sat["port"], v, c,
                          wall_timeout_s or max(600.0, 20.0 * sc.duration_s), out)
        time.sleep(0.3)  # last relay/ground samples
    finally:
        pg.stop_all()
        if rec is not None:
            rec.close()
        z.close()
    return summarize(sc, out, rec, wall)


def _prepare_out(out: Path) -> Path:
    """Create the output folder, clear the previous run's hand-shake files; return the link key path
    (a new random key unless one is there)."""
    from protocol.mavlink import write_key_file

    out.mkdir(parents=True, exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    for stale in ("ground_state.json", "plant.json", "plant.ready", "relay.ready", "ground.ready", "sat.ready",
                  "start", "console.ready"):
        (out / stale).unlink(missing_ok=True)
    key_file = out / "link.key"
    if not key_file.exists():
        write_key_file(key_file)
    return key_file


def _plant_argv(sc: Scenario, out: Path, x0, zep: str) -> list[str]:
    argv = [PY, "-m", "sim_plant.process", "--vehicle", sc.vehicle,
            "--x0=" + ",".join(repr(float(x)) for x in x0), "--duration", str(sc.duration_s),
            "--seed", str(sc.seed), "--clock", sc.clock.mode,
            "--factor", str(1.0 if sc.clock.mode == "realtime" else sc.clock.factor),
            "--zenoh-connect", zep, "--ready-file", str(out / "plant.ready"), "--out", str(out),
            "--start-file", str(out / "start"), "--require", "relay,ground"]
    argv += ["--noise"] * sc.noise + ["--truth-errors"] * sc.truth_errors
    argv += ["--announce-failures"] * sc.announce_failures
    for f in sc.failures:
        argv += ["--failure", json.dumps({"thruster": f.thruster, "mode": f.mode,
                                          "start_time_s": f.start_time_s, "thrust_factor": f.thrust_factor})]
    for ev in plant_events(sc):
        argv += ["--event", json.dumps(ev)]
    return argv


def _ground_argv(sc: Scenario, out: Path, v, x0, x_ref, port: int, mav_peer: int, key_args: list[str],
                 zep: str, mav: str | None = None, epoch: float | None = None) -> list[str]:
    n = 3 if v.dof == 6 else 2
    factor = None if sc.clock.mode == "lockstep" else (1.0 if sc.clock.mode == "realtime" else sc.clock.factor)
    argv = [PY, "-m", "groundstation.daemon", "--vehicle", sc.vehicle,
            "--target=" + ",".join(repr(float(x)) for x in x_ref[: 3 if v.dof == 6 else 2]),
            "--compute-time", str(sc.controller.compute_time_s), "--margin", str(sc.controller.margin_s),
            "--attitude-error", sc.controller.attitude_error, "--mpc", json.dumps(sc.controller.mpc),
            "--mpc-variant", sc.controller.mpc_variant,
            *(["--mav", mav] if mav else ["--port", str(port), "--mav-peer", str(mav_peer)]), *key_args,
            "--zenoh-connect", zep, "--state", str(out / "ground_state.json"), "--out", str(out),
            "--ready-file", str(out / "ground.ready")]
    argv += ["--signing-epoch", repr(epoch)] if epoch is not None else []
    argv += ["--no-prediction"] * (not sc.controller.prediction)
    switches = [{"at_s": ev.at_s, "controller": ev.controller} for ev in sc.events if ev.type == "controller"]
    argv += ["--scheduled", json.dumps(switches)] if switches else []
    argv += ["--realtime-factor", str(factor)] if factor else []
    if sc.controller.name != "mpc":  # flown on board: the ground commands mask, target (and start), controller
        argv += ["--controller", sc.controller.name, "--start=" + ",".join(repr(float(x)) for x in x0[:n])]
        argv += ["--failed", ",".join(str(t) for t in sc.failed)] if sc.failed and sc.announce_failures else []
    return argv


def _satellite_args(sc: Scenario, out: Path, can_pty: str, mav_peer: int, key_args: list[str], c: int,
                    mav: str | None = None, epoch: float | None = None) -> list[str]:
    args = ["--vehicle", sc.vehicle, "--can", can_pty,
            *(["--mav", mav] if mav else ["--mav-peer", str(mav_peer)]), *key_args, "--update-factor", str(c),
            "--link-timeout", str(sc.satellite.link_timeout_s), "--safe-mode", sc.satellite.safe_mode,
            "--out", str(out), "--ready-file", str(out / "sat.ready")]
    if sc.satellite.hold_periods:
        args += ["--hold-periods", str(sc.satellite.hold_periods)]
    args += ["--signing-epoch", repr(epoch)] if epoch is not None else []
    return args


def plant_events(sc: Scenario) -> list[dict]:
    """The scenario's events as the plant executes them at their sim time (sim_plant.process:
    PlantProcessConfig.events): an injection is the plant's own; the others are announced by the plant
    and executed here (``_supervise``). A kill-ground with restart adds a restart-ground at at_s + down_s.
    Controller switches are the ground station's own (``--scheduled``, sent at the phase they are due)."""
    out = []
    for ev in sc.events:
        if ev.type == "inject":
            out.append({"type": "inject", "at_s": ev.at_s, "thruster": ev.thruster, "mode": ev.mode})
        elif ev.type == "controller":
            continue
        else:
            out.append({"type": ev.type, "at_s": ev.at_s})
            if ev.type == "kill-ground" and ev.restart:
                out.append({"type": "restart-ground", "at_s": ev.at_s + ev.down_s})
    return out


def _supervise(sc: Scenario, pg: ProcessGroup, rec: Recorder, z, gs_cmd, sat_port: int, v, c: int,
               wall_timeout_s: float, out: Path) -> float:
    """Watch the run until the plant exits: execute the events the plant announces at their sim time
    (kill / restart the ground, forge a schedule; the lockstep plant waits until each is done), stop on
    any process that dies unplanned (``_check_alive``) or the wall limit. Returns the flight's wall time [s]."""
    from protocol.bus import KEY_EVENT_DONE, put_json

    started = wall0 = time.monotonic()
    events = plant_events(sc)
    killed: set[str] = set()  # children stopped on purpose by a scenario event
    plant_p = pg.children["plant"].proc
    while plant_p.poll() is None:
        time.sleep(0.01)
        t = rec.t_sim
        while rec.scheduled:
            d = rec.scheduled.pop(0)
            i = int(d["index"])
            what = events[i]["type"]
            rec.events.append({"type": f"orchestrator:{what}", "t": float(d["t"])})
            if what == "kill-ground":
                pg.stop("ground", signal.SIGKILL, 2.0)
                (out / "ground.ready").unlink(missing_ok=True)
                killed.add("ground")
            elif what == "restart-ground":
                pg.start("ground", gs_cmd)
                _wait_file(out / "ground.ready", pg, "ground")
                killed.discard("ground")
            elif what == "forge-schedule":
                _forge_unsigned_schedule(sat_port, v, int(round(float(d["t"]) / v.period)) + c)
            put_json(z, KEY_EVENT_DONE, {"index": i})
        _check_alive(pg, killed, plant_p, out, t)
        if time.monotonic() - started > wall_timeout_s:
            raise HilError(f"run exceeded {wall_timeout_s:g} s wall at t = {t:g} s")
    wall = time.monotonic() - wall0
    if plant_p.returncode != 0:
        raise HilError(f"plant exited with code {plant_p.returncode}:\n{pg.tail('plant')}")
    return wall


def _check_alive(pg: ProcessGroup, killed: set[str], plant_p, out: Path, t: float) -> None:
    """HilError if a child other than the plant has exited while the run is on (a child a scenario
    event killed aside). The run is over once the plant has written plant.json (it does so before it
    closes the CAN pty, which may end the satellite)."""
    for name in ("satellite", "relay", "ground"):
        if name in killed or pg.children[name].proc.poll() is None:
            continue
        if plant_p.poll() is not None or (out / "plant.json").exists():
            return
        raise HilError(f"{name} exited unexpectedly (code {pg.children[name].proc.returncode}) at t = {t:g} s "
                       f"sim:\n{pg.tail(name)}")


def summarize(sc: Scenario, out: Path, rec: Recorder, wall: float) -> dict:
    """The SPEC 6a run summary from the processes' outputs (metrics.summary, as `tfr-hil sim`)."""
    from sim_plant.maneuvers import maneuver
    from sim_plant.vehicle import load_vehicle
    from testbed.metrics import summary

    v = load_vehicle(sc.vehicle)
    _, x_ref = maneuver(v.dof, sc.maneuver)
    tr = np.load(out / "truth.npz")
    plant = json.loads((out / "plant.json").read_text())
    relay = _read_json(out / "relay.json")
    sat = _read_json(out / "satellite.json")
    th = SimpleNamespace(propellant_used=plant["propellant_used"], on_time_total=np.array(plant["on_time_total"]),
                         fire_count=np.array(plant["fire_count"]))
    failed = sorted({f["thruster"] for f in plant["failures"]})
    s = summary(v, tr["t"], tr["X"], x_ref, th, sc.controller.name, failed)
    ms = np.array([r["ms"] for r in rec.solver]) if rec.solver else np.zeros(0)
    up, down = relay.get("up", {}), relay.get("down", {})
    sched = sat.get("schedules", {})
    s.update({
        "maneuver": sc.maneuver, "duration_s": sc.duration_s, "scenario": sc.name, "seed": sc.seed,
        "noise": sc.noise, "truth_errors": sc.truth_errors, "estimate_rms": _estimate_rms(v, out, tr),
        "clock": sc.clock.mode, "satellite": sc.satellite.kind, "prediction": sc.controller.prediction,
        "mpc_variant": sc.controller.mpc_variant,
        "solver": {"solves": int(ms.size), "median_ms": round(float(np.median(ms)), 3) if ms.size else None,
                   "p95_ms": round(float(np.percentile(ms, 95)), 3) if ms.size else None,
                   "deadline_misses": int(sum(bool(r["deadline_miss"]) for r in rec.solver)),
                   "deadline_s": None},
        "link": {"sent": int(up.get("sent", 0) + down.get("sent", 0)),
                 "lost": int(sum(d.get(k, 0) for d in (up, down) for k in ("lost_random", "lost_outage",
                                                                             "dropped_queue"))),
                 "duplicated": int(up.get("duplicated", 0) + down.get("duplicated", 0)),
                 "rejected": int(sat.get("rejected_total", 0)),
                 "delivered": int(up.get("delivered", 0) + down.get("delivered", 0)),
                 "up": up, "down": down},
        "schedules_rejected": int(sat.get("rejected_total", 0)),
        "schedule_verdicts": sched,
        "satellite_stats": sat.get("stats", {}),
        # The failed thrusters' commands: the on-board controller's raw forces before the loop's masking
        # (periods with one > 0, counted by the satellite) and the on-times on the CAN wire [s].
        "failed_thruster_commands": {
            "controller_raw_periods": sat.get("stats", {}).get("failed_commanded"),
            "wire_on_time_s": float(np.sum(tr["on_times"][:, [t - 1 for t in failed]])) if failed else 0.0},
        "compute_us": sat.get("firmware", {}).get("compute_us"),
        "watchdog_trips": plant.get("watchdog_trips", 0),
        "wall_time_s": round(wall, 3),
        "real_time_factor": round(float(tr["t"][-1]) / wall, 2) if wall > 0 else None,
        "events": [e for e in rec.events if e.get("type") not in ("alive",)][:50],
        "out": str(out),
    })
    s["fdi"] = _fdi_summary(out, tr, plant)
    s["engage_period"] = _engage_period(out)  # None if no on-board controller flew (the MPC)
    s["announce_failures"] = sc.announce_failures
    s.update(wiring.hardware_summary(sc, out, relay, float(tr["t"][-1]), wall))
    c = v.update_factor
    s["solver"]["deadline_s"] = c * v.period - sc.controller.margin_s
    (out / "summary.json").write_text(json.dumps(s, indent=1))
    try:
        s["plots"] = [str(p) for p in _plots(v, tr, x_ref, s, rec, out)]
    except Exception as e:  # noqa: BLE001 - plots must never lose the run's summary
        s["plots_error"] = str(e)
    return s


def _fdi_summary(out: Path, tr, plant: dict) -> dict:
    """The satellite's FDI record (its "fdi-alarm" / "fdi" events in satellite_events.jsonl, twin and
    firmware alike) against the plant's injected failures: the run summary's ``fdi`` as in `sim`."""
    from testbed.sim import fdi_events_summary, first_commanded

    alarms, isos = [], []
    try:
        with open(out / "satellite_events.jsonl") as f:
            for line in f:
                if '"fdi' in line:
                    e = json.loads(line)
                    if e["type"] == "fdi-alarm":
                        alarms.append(float(e["t"]))
                    elif e["type"] == "fdi":
                        isos.append({"thruster": int(e["thruster"]), "mode": e["mode"], "t_s": float(e["t"]),
                                     "onset_s": float(e["onset_s"]), "margin": float(e["margin"])})
    except (OSError, ValueError, KeyError):
        pass
    fails = [(int(f["thruster"]), str(f.get("mode", "stuck-off")), float(f.get("start_time_s", 0.0)))
             for f in plant["failures"]]
    return fdi_events_summary(fails, alarms, isos, first_commanded(tr["t"], tr["on_times"], fails), None)


def _engage_period(out: Path) -> int | None:
    """The first period the satellite flew its on-board controller (mode LOCAL in
    satellite_events.jsonl, twin and firmware alike): `tfr-hil sim --engage-period` of the same run."""
    try:
        with open(out / "satellite_events.jsonl") as f:
            for line in f:
                if '"LOCAL"' in line:
                    e = json.loads(line)
                    if e.get("type") == "mode" and e.get("mode") == "LOCAL":
                        return int(e["k"])
    except (OSError, ValueError, KeyError):
        pass
    return None


def _estimate_rms(v, out: Path, tr) -> dict | None:
    """The satellite's estimate (TFR_STATE_ESTIMATE as the ground received it, tfr/gs/state in
    timeline.jsonl) against the truth at the same period, over the last 30 s (metrics.estimate_rms)."""
    from testbed.metrics import estimate_rms

    est: dict[int, list] = {}
    try:
        with open(out / "timeline.jsonl") as f:
            for line in f:
                if '"tfr/gs/state"' in line:
                    d = json.loads(line)
                    est[int(d["k"])] = d["x"]
    except (OSError, ValueError, KeyError):
        return None
    X = tr["X"]
    ks = sorted(k for k in est if 0 <= k < len(X))
    if not ks:
        return None
    return estimate_rms(v.dof, np.array(ks) * v.period, X[ks], np.array([est[k][: v.nx] for k in ks]))


def _read_json(p: Path) -> dict:
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return {}


def _plots(v, tr, x_ref, s, rec, out):
    from testbed.plots import plot_run

    U = tr["on_times"] / v.period * v.peak_thrust
    preds = []
    for p in rec.plans[:: max(1, len(rec.plans) // 12)]:
        X = np.asarray(p["X"])
        tp = (p["k_start"] + np.arange(X.shape[0]) * p["step_periods"]) * v.period
        preds.append((tp, X))
    res = SimpleNamespace(t=tr["t"], X=tr["X"], U=U, x_ref=x_ref, summary=s, controller=None)
    return plot_run(res, out, title=f"HIL {s['scenario']} ({s['clock']})", predictions=preds)
