"""HIL subcommands of `tfr-hil` (loaded by testbed/cli.py): run, plant, satellite, groundstation, relay,
monitor. `run` follows SPEC 6a; `--json` prints exactly one JSON object on stdout, progress goes to stderr."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from protocol.connection import BAUDS
from testbed.hil.scenario import CAN_BITRATES


def _ids(text: str):
    from testbed.cli import _ids as ids

    return ids(text)


def add_run_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", type=Path, help="scenario TOML (default: the embedded default)")
    p.add_argument("--satellite", choices=["emulated", "firmware"], default=None)
    p.add_argument("--clock", choices=["lockstep", "paced", "realtime"], default=None)
    p.add_argument("--factor", type=float, default=None, help="paced: sim seconds per wall second")
    p.add_argument("--vehicle", choices=["6dof", "3dof"], default=None)
    from testbed.hil.scenario import CONTROLLERS

    p.add_argument("--controller", choices=CONTROLLERS, default=None,
                   help="mpc (the ground MPC) or an on-board one: pd-mix, pd-pinv, pd-active-set, "
                        "pd-active-set-weighted, piecewise (commanded over MAVLink, flown by the satellite)")
    p.add_argument("--failed", type=_ids, default=None, help="failed-off thruster ids, e.g. 9 or 3,9")
    p.add_argument("--failure-time", type=float, default=None, metavar="S",
                   help="injection time of the failures [s sim] (default: the scenario's start_time_s, 0)")
    from testbed.hil.scenario import FAILURE_MODES

    p.add_argument("--failure-mode", choices=FAILURE_MODES, default=None, help="mode of the failures")
    p.add_argument("--announce-failures", action="store_true", default=None,
                   help="the plant reports failures over CAN (the oracle); default: only the on-board FDI")
    p.add_argument("--maneuver", choices=["representative", "reverse"], default=None)
    p.add_argument("--duration", type=float, default=None, help="run length [s sim]")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--noise", action="store_true", default=None)
    p.add_argument("--truth-errors", action="store_true", default=None)
    p.add_argument("--ideal", action="store_true",
                   help="no sensor noise and no truth errors (scenarios fly with both by default)")
    p.add_argument("--attitude-error", choices=["half-angle", "sin"], default=None)
    p.add_argument("--mpc-variant", choices=["tuned", "thesis"], default=None,
                   help="ground MPC variant (default: the scenario's, tuned)")
    p.add_argument("--no-prediction", action="store_true", help="MPC without the delay-compensating prediction")
    p.add_argument("--delay-periods", type=int, default=None,
                   help="accepted for symmetry with `sim`; in `run` the delay is the MPC's real c")
    p.add_argument("--can-interface", choices=["pty", "canbus"], default=None,
                   help="CAN wiring: pty (the plant is the adapter) or canbus (tfr-hil canbus: plant, satellite "
                        "and a logger as nodes on their own slcan ptys)")
    p.add_argument("--can-bitrate", type=int, choices=CAN_BITRATES, default=None, metavar="BIT/S",
                   help="CAN bit rate [bit/s] (default 500000; the LAWICEL S0..S8 rates)")
    p.add_argument("--radio", choices=["udp", "serial"], default=None,
                   help="MAVLink wiring: udp, or serial (socat pty pairs at --baud, the link emulator between)")
    p.add_argument("--baud", type=int, choices=BAUDS, default=None, metavar="BAUD",
                   help="serial radio line rate [bit/s] (default 57600)")
    p.add_argument("--observer", default=None, metavar="CONN",
                   help="send a copy of every delivered MAVLink frame here, e.g. udpout:127.0.0.1:14550 (MAVProxy)")
    p.add_argument("--passphrase-file", default=None, metavar="FILE",
                   help="link key = SHA-256 of the passphrase in FILE (mode 0600), as MAVProxy's `signing key`")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<scenario>-<time>)")
    p.add_argument("--console", action="store_true",
                   help="also serve the web console on 127.0.0.1 (prints its URL and the operator token's path)")


def scenario_from_args(a):
    """The scenario `run` flies: the TOML (or the embedded default) with every flag applied (SPEC 6a:
    `run` takes the `sim` flags); ValueError with one line on any bad value."""
    from testbed.hil import scenario as scn

    sc = scn.load(a.scenario)
    sc = scn.with_overrides(sc, vehicle=a.vehicle, maneuver=a.maneuver, duration_s=a.duration, seed=a.seed,
                            noise=a.noise, truth_errors=a.truth_errors, failed=a.failed, clock_mode=a.clock,
                            factor=a.factor, prediction=False if a.no_prediction else None,
                            controller=a.controller, attitude_error=a.attitude_error, satellite_kind=a.satellite,
                            mpc_variant=a.mpc_variant, can_interface=a.can_interface, can_bitrate=a.can_bitrate,
                            radio_transport=a.radio, baud=a.baud, observer=a.observer,
                            passphrase_file=a.passphrase_file, failure_time_s=a.failure_time,
                            failure_mode=a.failure_mode, announce_failures=a.announce_failures)
    if a.ideal:
        if a.noise or a.truth_errors:
            raise ValueError("--ideal turns sensor noise and truth errors off: do not combine it with "
                             "--noise or --truth-errors")
        sc = scn.ideal(sc)
    from sim_plant.vehicle import load_vehicle

    c = load_vehicle(sc.vehicle).update_factor
    if a.delay_periods is not None and a.delay_periods != c:
        raise ValueError(f"--delay-periods {a.delay_periods}: in `run` the delay is real, the MPC's update "
                         f"factor c = {c} for {sc.vehicle}")
    return sc


def cmd_run(a) -> int:
    from testbed.cli import print_summary
    from testbed.hil.orchestrator import HilError, run_hil

    sc = scenario_from_args(a)
    out = a.out or Path("runs") / f"{sc.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    total = sc.duration_s
    prog = Progress(TextColumn("[progress.description]{task.description}"), BarColumn(),
                    TextColumn("t = {task.completed:.0f}/{task.total:.0f} s sim"), TimeElapsedColumn(),
                    console=Console(stderr=True), transient=True)
    task = prog.add_task(f"HIL {sc.name} ({sc.clock.mode})", total=total)
    try:
        with prog:
            s = run_hil(sc, out, progress=lambda d: prog.update(task, completed=float(d["t"])),
                        console=getattr(a, "console", False))
    except HilError as e:
        print(f"tfr-hil run: error: {e}", file=sys.stderr)
        return 3
    if not a.json:
        s = {k: v for k, v in s.items() if k not in ("events", "link")} | {"link": {
            k: s["link"][k] for k in ("sent", "lost", "duplicated", "rejected")}}
    print_summary(s, a.json)
    return 0


def _passthrough(module: str):
    def run(a) -> int:
        import importlib

        return importlib.import_module(module).main(a.rest)
    return run


PASSTHROUGH = (("plant", "sim_plant.process", "the plant process alone (clock owner)"),
               ("satellite", "satellite_fw.emulated.process", "the emulated satellite alone"),
               ("groundstation", "groundstation.daemon", "the ground-station MPC daemon alone"),
               ("relay", "testbed.hil.relay", "the link relay alone"),
               ("canbus", "protocol.can_hub", "a CAN bus with one slcan pty per node"))
"""Subcommands that hand every argument to one process's own parser (testbed/cli.py dispatches them
before its own parsing: argparse's REMAINDER does not take a leading --flag)."""


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="the whole HIL loop as separate processes (scenario TOML)")
    add_run_flags(p)
    p.set_defaults(func=cmd_run)
    for name, module, help_ in PASSTHROUGH:
        q = sub.add_parser(name, help=help_, add_help=False)
        q.add_argument("rest", nargs=argparse.REMAINDER)
        q.set_defaults(func=_passthrough(module))
    m = sub.add_parser("monitor", help="live state, plan and solver stats over Zenoh (rich)")
    m.add_argument("--zenoh-connect", action="append", required=True, metavar="tcp/127.0.0.1:PORT")
    m.add_argument("--duration", type=float, default=None, help="stop after this many wall seconds")
    m.set_defaults(func=lambda a: __import__("testbed.hil.monitor", fromlist=["main"]).run(
        a.zenoh_connect, a.duration))
