"""`tfr-hil analyze ...` (SPEC sect. 6a): controllability of a failure case, Table 3.3.

    tfr-hil analyze controllability --vehicle {6dof,3dof} [--failed LIST] [--json]
                                    [--max-degree N] [--attitude-deg A[,B,C]] [--table]
    tfr-hil analyze table [--json | --markdown] [--full] [--no-extended] [--max-degree N]

`testbed.cli` discovers this module and calls ``add_parser``.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def _id_list(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated thruster ids, got {text!r}") from None


def _angles(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated angles [deg], got {text!r}") from None


def add_parser(sub) -> None:
    """Register `analyze` and its subcommands on the top-level subparsers."""
    from groundstation.analysis.analyze import DEFAULT_MAX_DEGREE

    p = sub.add_parser("analyze", help="controllability analysis (thesis sect. 3.3, App. A)")
    asub = p.add_subparsers(dest="analysis", required=True)

    c = asub.add_parser("controllability", help="LTI rank / positive-span and STLC tests of one failure case")
    c.add_argument("--vehicle", choices=["6dof", "3dof"], default="6dof")
    c.add_argument("--failed", type=_id_list, default=(), help="failed-off thruster ids, e.g. 9 or 3,9")
    c.add_argument("--max-degree", type=int, default=DEFAULT_MAX_DEGREE, help="Lie bracket degree limit")
    c.add_argument("--attitude-deg", type=_angles, default=None,
                   help="zero-velocity attitude: theta (3DOF) or roll,pitch,yaw (6DOF) [deg]; default identity")
    c.add_argument("--table", action="store_true", help="print the Table 3.3 reproduction instead")
    c.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    c.set_defaults(func=cmd_controllability)

    t = asub.add_parser("table", help="reproduce thesis Table 3.3 and extend it to all 6DOF single/double failures")
    t.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    t.add_argument("--markdown", action="store_true", help="print Markdown tables")
    t.add_argument("--full", action="store_true", help="also list all 78 6DOF failure sets")
    t.add_argument("--no-extended", action="store_true", help="only the Table 3.3 rows")
    t.add_argument("--max-degree", type=int, default=DEFAULT_MAX_DEGREE, help="Lie bracket degree limit")
    t.set_defaults(func=cmd_table)


def cmd_controllability(a) -> int:
    if a.table:
        a.markdown, a.full, a.no_extended = False, False, False
        return cmd_table(a)
    from groundstation.analysis.analyze import ControllabilityAnalyzer
    from sim_plant.vehicle import load_vehicle

    att = None if a.attitude_deg is None else np.radians(a.attitude_deg)
    rep = ControllabilityAnalyzer(load_vehicle(a.vehicle), attitude=att, max_degree=a.max_degree).analyze(a.failed)
    if a.json:
        print(json.dumps(rep.to_json()))
    else:
        print_report(rep)
    return 0


def cmd_table(a) -> int:
    from groundstation.analysis.table import build_table, extended_rows, full_rows, markdown, print_rich, thesis_rows

    res = build_table(extended=not a.no_extended, max_degree=a.max_degree)
    if a.json:
        print(json.dumps(res.to_json()))
    elif a.markdown:
        blocks = [("Thesis Table 3.3", thesis_rows(res))]
        if res.extended:
            blocks.append(("6DOF single and double failures by symmetry class", extended_rows(res, a.full)))
            if a.full:
                blocks.append(("6DOF, all 78 failure sets", full_rows(res)))
        for title, (head, rows) in blocks:
            print(f"### {title}\n\n{markdown(head, rows)}\n")
    else:
        print_rich(res, full=a.full)
    return 0 if res.all_match else 1


def print_report(rep) -> None:
    """Human-readable report of one case (rich)."""
    from rich.console import Console
    from rich.markup import escape

    con = Console()
    if not con.is_terminal:
        con = Console(width=180)
    li, s = rep.lti, rep.stlc
    yn = lambda b, y="controllable", n="NOT controllable": f"[green]{y}[/]" if b else f"[red]{n}[/]"
    att = "identity attitude" if rep.attitude is None else f"attitude {np.degrees(rep.attitude).round(3).tolist()} deg"
    con.print(f"[bold]{rep.vehicle}[/], failed thrusters: {list(rep.failed) or 'none'} (zero velocity, {att})")
    con.print(f"[bold]LTI[/] ({li.n} states, {li.B.shape[1]} unilateral thruster columns): "
              f"rank {li.rank}/{li.n} -> rank test {yn(li.rank_controllable)}; "
              f"positive span (eq. 3.33) {yn(li.positive_span_controllable)}")
    if li.unreachable:
        con.print(f"  directions outside the cone of M_c: {escape(', '.join(li.unreachable))}")
    if li.zero_rows:
        con.print(f"  zero rows of M_c: {', '.join(li.zero_rows)}")
    removed = f"; removed pairs {list(rep.removed_pairs)}" if rep.removed_pairs else ""
    con.print(f"[bold]STLC[/] sufficient test (symmetric inputs {', '.join(s.inputs) or 'none'}{removed}): "
              f"{yn(s.passed, 'passed (STLC)', 'not passed')}")
    con.print(f"  {escape(s.reason)}")
    con.print(f"  good brackets spanning (rank {s.rank}/{s.n}): {escape(', '.join(s.spanning)) or '-'}")
    if s.bad_not_neutralised:
        con.print(f"  bad brackets not neutralised: {escape(', '.join(s.bad_not_neutralised))}")
    con.print(f"  {s.n_brackets} P. Hall brackets evaluated up to degree {s.decided_degree} "
              f"(limit {s.max_degree}); {rep.wall_time_s:.2f} s")
