"""Campaign plots (SPEC sect. 6: coverage tables as plots)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from testbed.campaign.report import SIZE_NAMES, THESIS
from testbed.campaign.store import latest
from testbed.campaign.summary import BOTH


def plot_coverage(cov: dict, path: Path) -> Path:
    """Handled [%] per failure-set size, bars per controller; left over classes, right over
    combinations; the thesis's Table 6.3 values as black ticks on the bars of its controllers."""
    from testbed.plots import _mpl

    plt = _mpl()
    sizes = sorted({s for e in cov.values() for s in e["by_size"]})
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    w = 0.8 / max(len(cov), 1)
    x = np.arange(len(sizes))
    for ax, kind in zip(axes, ("classes", "combinations"), strict=True):
        for i, (c, e) in enumerate(cov.items()):
            vals = [e["by_size"][s]["handled"][BOTH][kind + "_pct"] if s in e["by_size"] else 0 for s in sizes]
            bars = ax.bar(x + (i - (len(cov) - 1) / 2) * w, vals, w, label=c)
            for b, v in zip(bars, vals, strict=True):
                ax.text(b.get_x() + b.get_width() / 2, v + 1, f"{v:.0f}", ha="center", fontsize=8)
            if c in THESIS:
                ax.scatter(x + (i - (len(cov) - 1) / 2) * w, [THESIS[c][s] for s in sizes], marker="_", s=400,
                           color="k", zorder=3, label=f"thesis {c}" if ax is axes[0] else None)
        ax.set_xticks(x, [SIZE_NAMES.get(s, s) for s in sizes])
        ax.set_title(f"failure cases handled, over {kind}")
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
