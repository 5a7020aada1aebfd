"""`tfr-hil report`: thesis Table 6.3 layout, per-class table, plots (SPEC sect. 6).

Tables are built as (header, rows) of strings, then rendered as Markdown or
rich. ``report.md`` goes into the output directory; with ``plot`` also
``coverage.png`` (handled % per size, over classes and over combinations, with
95 % Wilson intervals, the thesis's figures as black ticks), ``time_fuel.png``
(completion time [s] versus fuel [% of one tank] of every completed run) and
``distributions.png`` (their distributions per size: median, quartiles, p5-p95).
Runs whose failures only the on-board FDI could find add an FDI table (isolations,
latencies, false alarms); a report holding one controller both ways adds FDI against
the oracle (issue 15: completion within 5 points, median time at most 10 s longer).
"""

from __future__ import annotations

from pathlib import Path

from testbed.campaign.store import load_records
from testbed.campaign.summary import BOTH, class_rows, coverage, labelled

#: Thesis Table 6.3 (6DOF): failure cases handled [%], computed over symmetry classes
#: (42.8 = 3/7, 4.8 = 1/21, 85.7 = 6/7, 71.4 = 15/21); thruster 9 failed: completion time [s], fuel [%].
THESIS = {"piecewise": {"1": 100.0, "2": 42.8, "3": 4.8, "time_s": 90.0, "fuel_pct": 2.5},
          "mpc": {"1": 100.0, "2": 85.7, "3": 71.4, "time_s": 35.0, "fuel_pct": 2.6}}
SIZE_NAMES = {"1": "single", "2": "double", "3": "triple"}
#: issue 15's FDI-vs-oracle bounds: completion rate within 5 points, median time at most 10 s longer
FDI_VS_ORACLE = {"rate_points": 5.0, "median_time_s": 10.0}


def base_name(label: str) -> str:
    """"mpc (FDI)" -> "mpc" (summary.labelled's suffixes)."""
    return label.split(" (")[0]


def _cell(r: dict, h: dict, kind: str, n: int) -> str:
    """"92.4 % (61/66) [83.4, 96.7]": handled [%], count, 95 % Wilson interval [%]; an
    extrapolated figure says so instead of carrying an interval."""
    txt = f"{h[kind + '_pct']:.1f} % ({h[kind]}/{n})"
    rr = r[kind]
    if rr.get("extrapolated"):
        return txt + " extrapolated"
    return txt + (f" [{rr['ci95_pct'][0]:.1f}, {rr['ci95_pct'][1]:.1f}]" if rr.get("ci95_pct") else "")


def _thr9(records, controller: str, key: str) -> str:
    """The thesis's case (thruster 9 failed, representative maneuver), when it was simulated: its
    value, or over several draws the median and k/n completed."""
    from testbed.campaign.stats import median_p95
    from testbed.campaign.store import latest

    rs = [r for r in latest(records or []).values() if r["controller"] == controller
          and list(r["failed"]) == [9] and r["maneuver"] == "representative"]
    if not rs:
        return "not run"
    ok = [r for r in rs if r["completed"]]
    fmt = ".1f" if key == "completion_time_s" else ".2f"
    if len(rs) == 1:
        return _num(ok[0][key], fmt) if ok else "not completed"
    return f"{_num(median_p95(r[key] for r in ok)['median'], fmt)} ({len(ok)}/{len(rs)} completed)"


def table_6_3(cov: dict, records: list[dict] | None = None) -> tuple[list[str], list[list[str]]]:
    """Rows: failure cases handled per size (both maneuvers; with 95 % Wilson intervals), then the
    thruster-9 case's completion time [s] and fuel [%] (thesis Table 6.3), then per size the
    completion time and fuel of the completed runs as median / p95."""
    head = ["failure cases handled"]
    for c in cov:
        head += [f"{c} (classes)", f"{c} (combinations)"]
    head += [f"thesis {c}" for c in THESIS]
    sizes = sorted({s for e in cov.values() for s in e["by_size"]})
    rows = []
    for s in sizes:
        row = [SIZE_NAMES.get(s, s)]
        for e in cov.values():
            b = e["by_size"].get(s)
            if not b:
                row += ["-", "-"]
                continue
            h, r = b["handled"][BOTH], b["rates"][BOTH]
            row += [_cell(r, h, "classes", b["classes"] * b["draws"]),
                    _cell(r, h, "combinations", b["combinations"] * b["draws"])]
        rows.append(row + [f"{THESIS[c][s]:.1f} %" for c in THESIS])
    for label, key, th in (("completion time, thruster 9 failed [s]", "completion_time_s", "time_s"),
                           ("fuel, thruster 9 failed [% tank]", "fuel_pct", "fuel_pct")):
        rows.append([label, *[x for c in cov for x in (_thr9(records, c, key), "")],
                     *[f"{THESIS[c][th]:g}" for c in THESIS]])
    for s in sizes:
        for label, key, fmt in ((f"completion time, {SIZE_NAMES.get(s, s)}s, median / p95 [s]",
                                 "completion_time_s", ".1f"),
                                (f"fuel, {SIZE_NAMES.get(s, s)}s, median / p95 [% tank]", "fuel_pct", ".2f")):
            row = [label]
            for e in cov.values():
                q = e["by_size"].get(s, {}).get(key) or {}
                row += [f"{_num(q.get('median'), fmt)} / {_num(q.get('p95'), fmt)}" if q.get("n") else "-", ""]
            rows.append(row + ["-" for _ in THESIS])
    return head, rows


def _num(v, fmt: str = ".1f") -> str:
    return "-" if v is None else format(v, fmt)


def _outcome(m: dict) -> str:
    n, k = m["simulated"], m["completed"]
    if n == 0:
        return "-"
    if n == 1:
        if m["errors"]:
            return "error"
        if m["refused"]:
            return "refused"
        return f"yes {_num(m['completion_time_s'], '.0f')} s {_num(m['fuel_pct'], '.2f')} %" if k else "no"
    txt = f"{k}/{n}"
    return txt + (f" {_num(m['completion_time_s'], '.0f')} s {_num(m['fuel_pct'], '.2f')} %" if k else "")


def class_table(records: list[dict], cov: dict) -> tuple[list[str], list[list[str]]]:
    """One row per class: representative, members, then per controller and maneuver the outcome
    (yes/no with completion time [s] and fuel [%]; k/n completed when several members ran)."""
    from testbed.campaign.store import latest

    recs = latest(records)
    head = ["size", "class", "representative", "members"]
    cols = [(c, m) for c, e in cov.items() for m in e["maneuvers"]]
    head += [f"{c} {m}" for c, m in cols]
    sizes = sorted({int(s) for e in cov.values() for s in e["by_size"]})
    vehicle = next(iter(cov.values()))["vehicle"]
    per = {c: {s: class_rows(recs, c, vehicle, s, cov[c]["maneuvers"]) for s in sizes} for c in cov}
    rows = []
    first = per[next(iter(cov))]
    for s in sizes:
        for i, base in enumerate(first[s]):
            row = [str(s), str(base["class"] + 1), ",".join(map(str, base["representative"])), str(base["members"])]
            row += [_outcome(per[c][s][i]["maneuvers"][m]) for c, m in cols]
            rows.append(row)
    return head, rows


def fdi_table(cov: dict) -> tuple[list[str], list[list[str]]] | None:
    """Per controller and size, over its runs flown without the oracle: failures injected, those
    commanded after the injection, isolated in their true mode (k/n, %, 95 % Wilson), isolation
    latency after the first commanded firing and after the injection [s] (median / p95), runs with
    a false alarm (or an isolation of a healthy thruster). None when no run used the FDI."""
    head = ["controller", "size", "runs", "failures (commanded)", "isolated in their mode",
            "of the commanded", "latency after first firing [s] median / p95",
            "latency after injection [s] median / p95", "runs with a false alarm"]
    rows = []
    for c, e in cov.items():
        for sz, b in e["by_size"].items():
            f = b.get("fdi")
            if not f:
                continue
            rows.append([c, SIZE_NAMES.get(sz, sz), str(f["runs"]), f"{f['failures']} ({f['commanded']})",
                         _rate(f["isolated_correctly"]), _rate(f["isolated_correctly_of_commanded"]),
                         _mp(f["latency_after_first_firing_s"]), _mp(f["latency_after_injection_s"]),
                         str(f["runs_with_false_alarm"])])
    return (head, rows) if rows else None


def _rate(r: dict) -> str:
    """"k/n (pct %) [lo, hi]"; combinations not all simulated (a campaign still running or
    --classes: the others take their class's outcome, summary.coverage, and have no interval)
    say so instead of an interval."""
    if not r["n"]:
        return "-"
    ci = r.get("ci95_pct")
    interval = f"[{ci[0]:.1f}, {ci[1]:.1f}]" if ci else "(extrapolated, no interval)"
    return f"{r['k']}/{r['n']} ({r['pct']:.1f} %) {interval}"


def _mp(q: dict, fmt: str = ".1f") -> str:
    return f"{_num(q.get('median'), fmt)} / {_num(q.get('p95'), fmt)}" if q and q.get("n") else "-"


def fdi_vs_oracle(cov: dict) -> tuple[list[str], list[list[str]]] | None:
    """Per controller flown both ways and size: handled from both maneuvers [%] (Wilson 95 %) and
    the median completion time [s] through the FDI and with the oracle, their differences, and
    whether issue 15's bounds (FDI_VS_ORACLE) hold. None unless some controller is in both."""
    head = ["controller", "size", "FDI handled", "oracle handled", "difference [points]",
            "FDI median t_c [s]", "oracle median t_c [s]", "difference [s]", "within the bounds"]
    rows = []
    for c in sorted({base_name(k) for k in cov}):
        f, o = cov.get(f"{c} (FDI)"), cov.get(f"{c} (oracle)")
        if not (f and o):
            continue
        for sz in sorted(set(f["by_size"]) & set(o["by_size"])):
            bf, bo = f["by_size"][sz], o["by_size"][sz]
            rf, ro = bf["rates"][BOTH]["combinations"], bo["rates"][BOTH]["combinations"]
            tf, to = bf["completion_time_s"]["median"], bo["completion_time_s"]["median"]
            dr = None if rf["pct"] is None or ro["pct"] is None else rf["pct"] - ro["pct"]
            dt = None if tf is None or to is None else tf - to
            ok = (dr is not None and dt is not None and dr >= -FDI_VS_ORACLE["rate_points"]
                  and dt <= FDI_VS_ORACLE["median_time_s"])
            rows.append([c, SIZE_NAMES.get(sz, sz), _rate(rf), _rate(ro), _num(dr, "+.1f"), _num(tf), _num(to),
                         _num(dt, "+.1f"), "yes" if ok else "no"])
    return (head, rows) if rows else None


def extra_tables(cov: dict) -> list[tuple[str, list[str], list[list[str]]]]:
    """The FDI tables that apply to these records (title, head, rows)."""
    out = []
    t = fdi_table(cov)
    if t:
        out.append(("On-board FDI (failures not announced)", *t))
    t = fdi_vs_oracle(cov)
    if t:
        out.append(("FDI against the oracle (issue 15: within 5 points, median at most 10 s longer)", *t))
    return out


def md_table(head, rows) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def _rich(title, head, rows):
    from rich.table import Table

    t = Table(title=title)
    for h in head:
        t.add_column(h)
    for r in rows:
        t.add_row(*r)
    return t


def notes(cov: dict) -> list[str]:
    out = []
    for c, e in cov.items():
        for s, b in e["by_size"].items():
            draws = (f"; {b['draws']} draws per failure set (seeds {_span(b['seeds'])}, failure at "
                     f"{', '.join(f'{t:g}' for t in b['failure_times_s'])} s)" if b["draws"] > 1 else "")
            out.append(f"{c}, {SIZE_NAMES.get(s, s)}: combinations: {b['combinations_note']}; "
                       f"{b['simulated_runs']} runs, {b['errors']} errors, {b['refused']} refused{draws}")
        known = sorted({b.get("failures_known_by") or "-" for b in e["by_size"].values()})
        known_txt = {"fdi": "found by the on-board FDI (not announced)", "oracle": "announced (oracle)"}
        out.append(f"{c}: code {', '.join(e['code'])}; maneuvers {', '.join(e['maneuvers'])}; failures "
                   + ", ".join(known_txt.get(k, k) for k in known))
        if len(e["code"]) > 1:
            out.append(f"WARNING {c}: its records come from {len(e['code'])} code versions; the figures mix "
                       f"controllers (re-run into a fresh directory for one version)")
    out.append("handled = completes from every maneuver listed (thesis Table 6.3); a class is handled when "
               "every simulated member is; the thesis's percentages are over classes (3/7 = 42.8 %). "
               "[lo, hi]: 95 % Wilson score interval over the trials (failure set x seed x failure time); "
               "extrapolated: combinations given their class representative's outcome, not simulated.")
    return out


def _span(xs) -> str:
    xs = sorted(xs)
    return f"{xs[0]}..{xs[-1]}" if len(xs) > 2 and xs == list(range(xs[0], xs[-1] + 1)) else ", ".join(map(str, xs))


def why_lines(records: list[dict]) -> list[str]:
    """Plain-language lines on the runs that did not complete (runs with settling diagnostics)."""
    from testbed.campaign.settling import why_not_completed
    from testbed.campaign.store import latest

    out = []
    for c, e in why_not_completed(list(latest(records).values())).items():
        lim = ", ".join(f"{k} {n}" for k, n in e["limits"].items() if n) or "none"
        out.append(f"{c}: {e['runs']} runs not completed: {e['never']} never inside all four tolerances, "
                   f"{e['not_held']} inside them (median first at {_num(e['median_first_in_tolerance_s'], '.0f')}"
                   f" s, then in tolerance {_num(e['median_in_tolerance_pct'], '.0f')} % of the time) but not held "
                   f"to the end; limits broken after the first entry (runs): {lim}")
    return out


def print_tables(cov: dict, markdown: bool = False, note: str | None = None, records=None) -> None:
    from rich.console import Console

    tabs = [("Failure cases handled (thesis Table 6.3 layout)", *table_6_3(cov, records)), *extra_tables(cov)]
    if records is not None:
        tabs.append(("Per symmetry class", *class_table(records, cov)))
    lines = ([note] if note else []) + notes(cov) + (why_lines(records) if records else [])
    if markdown:
        for title, h, r in tabs:
            print(f"### {title}\n\n{md_table(h, r)}\n")
        print("\n".join(f"- {n}" for n in lines))
        return
    con = Console()
    for title, h, r in tabs:
        con.print(_rich(title, h, r))
    for n in lines:
        con.print(f"- {n}", highlight=False)


def report_markdown(cov: dict, records: list[dict], dirs) -> str:
    h1, r1 = table_6_3(cov, records)
    h2, r2 = class_table(records, cov)
    lines = ["# Failure-case coverage campaign", "", "Sources: " + ", ".join(f"`{d}`" for d in dirs), "",
             "## Failure cases handled (thesis Table 6.3 layout)", "", md_table(h1, r1), "",
             *[f"- {n}" for n in notes(cov) + why_lines(records)], "",
             *[x for title, h, r in extra_tables(cov) for x in (f"## {title}", "", md_table(h, r), "")],
             "## Per symmetry class", "",
             "Cells: completed (yes/no, or k/n members) with completion time [s] and fuel [% of one tank].", "",
             md_table(h2, r2), ""]
    return "\n".join(lines)


def write_report(dirs: list[Path], out: Path, markdown: bool = False, plot: bool = False,
                 quiet: bool = False) -> tuple[dict, Path, list[Path]]:
    """Reads the directories' records, prints the tables (unless ``quiet``), writes report.md (+ PNGs)."""
    records = labelled([r for d in dirs for r in load_records(d)])
    if not records:
        raise ValueError(f"no records in {', '.join(map(str, dirs))}")
    vehicles = {r["vehicle"] for r in records}
    if len(vehicles) > 1:
        raise ValueError(f"records of several vehicles ({sorted(vehicles)}): report one vehicle at a time")
    cov = coverage(records)
    out.mkdir(parents=True, exist_ok=True)
    md = out / "report.md"
    md.write_text(report_markdown(cov, records, dirs))
    if not quiet:
        print_tables(cov, markdown=markdown, records=records)
    plots = []
    if plot:
        from testbed.campaign.charts import plot_coverage, plot_distributions, plot_time_fuel

        plots = [plot_coverage(cov, out / "coverage.png"), plot_time_fuel(records, out / "time_fuel.png"),
                 plot_distributions(records, out / "distributions.png")]
    return cov, md, plots
