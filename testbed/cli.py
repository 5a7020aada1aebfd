"""`tfr-hil`: the one command-line entry point (SPEC sect. 6a).

`--json` prints exactly one JSON object on stdout; progress and logs go to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys

from sim_plant.vehicle import parse_thruster_ids as _ids


def add_sim_flags(p: argparse.ArgumentParser) -> None:
    """Flags shared by `sim` and `run` (SPEC 6a)."""
    from testbed.sim import CONTROLLERS

    p.add_argument("--vehicle", choices=["6dof", "3dof"], default="6dof")
    p.add_argument("--controller", choices=sorted(CONTROLLERS), default="pd-mix")
    p.add_argument("--failed", type=_ids, default=(), help="failed-off thruster ids, e.g. 9 or 3,9")
    p.add_argument("--maneuver", choices=["representative", "reverse"], default="representative")
    p.add_argument("--duration", type=float, default=300.0, help="run length [s]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", action="store_true", help="sensor noise on")
    p.add_argument("--truth-errors", action="store_true", help="thrust/inertia errors and table slope on")
    p.add_argument("--attitude-error", choices=["half-angle", "sin"], default="half-angle",
                   help="3DOF MPC attitude error form (thesis: sin)")
    p.add_argument("--mpc-variant", choices=["tuned", "thesis"], default=None,
                   help="MPC variant: tuned (default; thrust-window prediction model) or thesis (averaged model)")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")


def _progress(label: str):
    """A rich progress bar on stderr; returns (callback, context manager)."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TimeElapsedColumn

    prog = Progress("[progress.description]{task.description}", BarColumn(), "{task.completed}/{task.total}",
                    TimeElapsedColumn(), console=Console(stderr=True), transient=True)
    task = prog.add_task(label, total=None)

    def cb(done, total):
        prog.update(task, completed=done, total=total)

    return cb, prog


def print_summary(s: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(s))
        return
    from rich.console import Console
    from rich.table import Table

    tab = Table(title=f"{s.get('vehicle')} {s.get('maneuver', '')} | {s['controller']} | failed {s['failed']}")
    tab.add_column("metric")
    tab.add_column("value")
    for k, val in s.items():
        if isinstance(val, float):
            val = f"{val:.4g}"
        tab.add_row(k, str(val))
    Console().print(tab)


def sim_options(a):
    """The SimOptions a parsed `tfr-hil sim` command line flies."""
    from testbed.sim import SimOptions

    return SimOptions(vehicle=a.vehicle, controller=a.controller, failed=a.failed, maneuver=a.maneuver,
                      duration_s=a.duration, delay_periods=a.delay_periods, prediction=not a.no_prediction,
                      seed=a.seed, noise=a.noise, truth_errors=a.truth_errors, attitude_error=a.attitude_error,
                      mpc_variant=a.mpc_variant, estimator=a.estimator, failure_time_s=a.failure_time,
                      failure_mode=a.failure_mode, announce=a.announce_failures,
                      engage_period=a.engage_period, can_frames=a.can_frames,
                      extra={} if a.mpc_max_iter is None else {"mpc_max_iter": a.mpc_max_iter})


def cmd_sim(a) -> int:
    from testbed.sim import run_sim

    opts = sim_options(a)
    cb, prog = _progress(f"sim {a.vehicle} {a.controller}")
    with prog:
        res = run_sim(opts, cb)
    if a.plot:
        from testbed.plots import plot_run

        res.summary["plots"] = [str(p) for p in plot_run(res, a.plot)]
    print_summary(res.summary, a.json)
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tfr-hil", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("sim", help="offline closed loop (no network)")
    add_sim_flags(p)
    p.add_argument("--delay-periods", type=int, default=0, help="MPC processing delay [control periods]")
    p.add_argument("--estimator", choices=["truth", "kf"], default="truth",
                   help="controller input: truth state, or the satellite's Kalman filter (as in the HIL loop)")
    p.add_argument("--no-prediction", action="store_true", help="MPC: no delay-compensating prediction")
    p.add_argument("--failure-time", type=float, default=0.0, metavar="S",
                   help="sim time [s] at which the --failed thrusters fail (default 0: from the start)")
    p.add_argument("--failure-mode", default="stuck-off", metavar="MODE",
                   help="mode of the --failed thrusters: stuck-off (default) or stuck-on")
    p.add_argument("--announce-failures", action="store_true",
                   help="tell the controller the failed mask (oracle); default: only the on-board FDI's isolation")
    p.add_argument("--mpc-max-iter", type=int, default=None, metavar="N",
                   help="MPC: at most N SQP iterations per solve, no restarts (1: real-time iteration)")
    p.add_argument("--engage-period", type=int, default=0, metavar="K",
                   help="build and fly the controller from period K on, valves closed before (the estimator "
                        "and FDI run); `run` engages an on-board controller at 2, when the ground's commands "
                        "reach the satellite (its summary's engage_period)")
    p.add_argument("--can-frames", action="store_true",
                   help="the satellite's inputs as `run` carries them over CAN: measurements and on-times at "
                        "the tfr.dbc frames' resolution (with --engage-period, --estimator kf and the same "
                        "seed an on-board run flies `run --satellite emulated`'s trajectory to the bit)")
    p.add_argument("--plot", metavar="DIR", help="write PNG plots to DIR")
    p.set_defaults(func=cmd_sim)
    for hook in _HOOKS:
        hook(sub)
    return ap


# Subcommands contributed by other modules (each exposes add_parser(subparsers)), by the
# command names they register. Only the module of the command being run is imported
# (``tfr-hil sim`` loads no solver, symbolic algebra or Zenoh: measured with
# ``python -X importtime``); help and unknown commands import them all, to list them.
_COMMAND_MODULES = {
    "bench": "testbed.bench",
    "analyze": "groundstation.analysis.cli",
    **dict.fromkeys(("run", "plant", "satellite", "groundstation", "relay", "monitor"), "testbed.hil.cli"),
    **dict.fromkeys(("campaign", "report"), "testbed.campaign"),
    "console": "testbed.console.cli",
    "realism": "testbed.realism",
}


def _subcommand_hooks(argv: list[str]):
    """add_parser functions of the modules the command line needs (``_COMMAND_MODULES``)."""
    import importlib

    cmd = next((w for w in argv if not w.startswith("-")), None)
    if cmd == "sim":
        mods: list[str] = []
    elif cmd in _COMMAND_MODULES:
        mods = [_COMMAND_MODULES[cmd]]
    else:
        mods = list(dict.fromkeys(_COMMAND_MODULES.values()))
    return [importlib.import_module(mod).add_parser for mod in mods]


_HOOKS: list = []


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] != ["sim"]:  # sim is this module's own command: no need to load the HIL one's table
        from testbed.hil.cli import PASSTHROUGH

        for name, module, _ in PASSTHROUGH:
            if argv[:1] == [name]:
                import importlib

                return importlib.import_module(module).main(argv[1:])
    _HOOKS[:] = _subcommand_hooks(argv)
    a = build_parser().parse_args(argv)
    try:
        return a.func(a)
    except ValueError as e:
        print(f"tfr-hil: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
