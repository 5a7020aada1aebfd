"""Campaign plots (SPEC sect. 6: coverage tables as plots)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from testbed.campaign.report import SIZE_NAMES, THESIS, base_name
from testbed.campaign.store import latest
from testbed.campaign.summary import BOTH


def plot_coverage(cov: dict, path: Path) -> Path:
    """Handled [%] per failure-set size, bars per controller; left over classes, right over
    combinations; 95 % Wilson intervals as error bars (none on extrapolated bars, which are
    hatched); the thesis's Table 6.3 values as black ticks on the bars of its controllers."""
    from testbed.plots import _mpl

    plt = _mpl()
    sizes = sorted({s for e in cov.values() for s in e["by_size"]})
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    w = 0.8 / max(len(cov), 1)
    x = np.arange(len(sizes))
    ticked: set = set()  # thesis legends, once per controller
    for ax, kind in zip(axes, ("classes", "combinations"), strict=True):
        for i, (c, e) in enumerate(cov.items()):
            vals = [e["by_size"][s]["handled"][BOTH][kind + "_pct"] if s in e["by_size"] else 0 for s in sizes]
            rr = [e["by_size"][s]["rates"][BOTH][kind] if s in e["by_size"] else {} for s in sizes]
            ci = [r.get("ci95_pct") or [v, v] for r, v in zip(rr, vals, strict=True)]
            err = np.array([[v - lo for (lo, _), v in zip(ci, vals, strict=True)],
                            [hi - v for (_, hi), v in zip(ci, vals, strict=True)]])
            xs = x + (i - (len(cov) - 1) / 2) * w
            bars = ax.bar(xs, vals, w, label=c, color=f"C{i}", yerr=err, capsize=3, ecolor="0.3",
                          hatch=["//" if r.get("extrapolated") else "" for r in rr])
            for b, v, (_, hi) in zip(bars, vals, ci, strict=True):
                ax.text(b.get_x() + b.get_width() / 2, max(v, hi) + 1, f"{v:.0f}", ha="center", fontsize=8)
            th = THESIS.get(base_name(c))
            if th:
                first = ax is axes[0] and base_name(c) not in ticked
                ticked.add(base_name(c))
                ax.scatter(x + (i - (len(cov) - 1) / 2) * w, [th[s] for s in sizes], marker="_", s=400,
                           color="k", zorder=3, label=f"thesis {base_name(c)}" if first else None)
        ax.set_xticks(x, [SIZE_NAMES.get(s, s) for s in sizes])
        ax.set_title(f"failure cases handled, over {kind} (95 % Wilson; hatched: extrapolated)", fontsize=9)
        ax.set_ylim(0, 110)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("handled from both maneuvers [%]")
    axes[0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_time_fuel(records: list[dict], path: Path) -> Path:
    """Completion time [s] vs fuel [% of one tank] of the completed runs; colour = controller,
    marker = failure-set size."""
    from testbed.plots import _mpl

    plt = _mpl()
    recs = [r for r in latest(records).values() if r["completed"]]
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    markers = {1: "o", 2: "s", 3: "^"}
    for i, c in enumerate(sorted({r["controller"] for r in recs})):
        for s, mk in markers.items():
            pts = [(r["completion_time_s"], r["fuel_pct"]) for r in recs if r["controller"] == c
                   and len(r["failed"]) == s]
            if pts:
                t, f = zip(*pts, strict=True)
                ax.scatter(t, f, marker=mk, color=f"C{i}", alpha=0.7, label=f"{c}, {SIZE_NAMES[str(s)]}")
    ax.set_xlabel("completion time [s]")
    ax.set_ylabel("fuel [% of one tank]")
    ax.set_title("completed runs")
    ax.grid(alpha=0.3)
    if recs:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_distributions(records: list[dict], path: Path) -> Path:
    """Completion time [s] (left) and fuel [% of one tank] (right) of the completed runs as box
    plots per controller and failure-set size: box = quartiles, line = median, whiskers = 5th and
    95th percentiles, dots beyond them; n completed runs under each box."""
    from testbed.plots import _mpl

    plt = _mpl()
    recs = [r for r in latest(records).values() if r["completed"]]
    groups = sorted({(r["controller"], len(r["failed"])) for r in recs})
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, key, label in ((axes[0], "completion_time_s", "completion time [s]"),
                           (axes[1], "fuel_pct", "fuel [% of one tank]")):
        data = [[r[key] for r in recs if (r["controller"], len(r["failed"])) == g and r[key] is not None]
                for g in groups]
        if data:
            bp = ax.boxplot(data, whis=(5, 95), patch_artist=True, widths=0.6)
            ctrls = sorted({g[0] for g in groups})
            for patch, g in zip(bp["boxes"], groups, strict=True):
                patch.set_facecolor(f"C{ctrls.index(g[0])}")
                patch.set_alpha(0.6)
            ax.set_xticks(range(1, len(groups) + 1),
                          [f"{c}\n{SIZE_NAMES[str(s)]}\nn={len(d)}" for (c, s), d in zip(groups, data, strict=True)],
                          fontsize=8)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_title("completed runs: median, quartiles, 5-95 % whiskers", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
