"""Plots people would rather look at than read (SPEC sect. 6).

``plot_run`` writes into a directory:

* states.png: position [m], velocity [m/s], Euler angles (roll, pitch, yaw,
  3-2-1) or theta [deg], body rates [deg/s] versus time, the thesis
  Figs 6-2..6-8 layout; the reference is dashed, the time the run completed
  (SPEC 5) a green line, piecewise leg starts grey lines; predicted states
  overlaid when the controller kept its plans (thesis Fig. 6-13);
* thrusters.png: a firing raster, one panel per thruster with its valve
  on-time [s] per control period (thesis Fig. 6-9); failed thrusters shaded red.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim_plant.dynamics import quat_to_euler_deg


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _unwrap_breaks(Y: np.ndarray, jump: float = 180.0) -> np.ndarray:
    """Angles [deg] with NaN inserted where they wrap (so no vertical lines cross the plot)."""
    Y = np.array(Y, float)
    d = np.abs(np.diff(Y, axis=0)) > jump
    Y[1:][d] = np.nan
    return Y


def state_panels(dof: int, X: np.ndarray):
    """(title, unit, columns (n, k), labels) for position, velocity, attitude, rate."""
    if dof == 6:
        eul = np.array([quat_to_euler_deg(x[6:10]) for x in X])
        return [("position", "m", X[:, 0:3], "xyz"), ("velocity", "m/s", X[:, 3:6], "xyz"),
                ("Euler angles", "deg", eul, ["roll", "pitch", "yaw"]),
                ("body rate", "deg/s", np.degrees(X[:, 10:13]), "xyz")]
    return [("position", "m", X[:, 0:2], "xy"), ("velocity", "m/s", X[:, 2:4], "xy"),
            ("attitude", "deg", np.degrees(X[:, 4:5]), ["theta"]),
            ("rate", "deg/s", np.degrees(X[:, 5:6]), ["w"])]


def _title(s: dict, title: str | None) -> str:
    base = title or (f"{s.get('vehicle')} {s.get('maneuver', '')} | {s.get('controller')} "
                     f"| failed {s.get('failed')}")
    tc = s.get("completion_time_s")
    done = f"completed at {tc:.0f} s" if tc is not None else "not completed"
    fuel = s.get("fuel_pct")
    return f"{base} | {done}" + (f" | fuel {fuel:.2f} %" if fuel is not None else "")


def plot_run(res, out_dir, title: str | None = None, predictions=None) -> list[Path]:
    """Write the run's PNGs into ``out_dir``; returns their paths.

    predictions : optional list of (t_array, X_pred) plans to overlay (dashed).
    """
    plt = _mpl()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = res.summary
    dof = 6 if res.X.shape[1] == 13 else 3
    preds = predictions if predictions is not None else getattr(res.controller, "predictions", None)
    panels = state_panels(dof, res.X)
    refs = state_panels(dof, np.asarray(res.x_ref)[None, :])
    legs = (s.get("plan") or {}).get("leg_start_times_s", [])[1:]
    tc = s.get("completion_time_s")
    fig, axs = plt.subplots(2, 2, figsize=(12, 7.5), sharex=True)
    for j, (ax, panel, ref) in enumerate(zip(axs.flat, panels, refs, strict=True)):
        (name, unit, Y, labels), Yr = panel, ref[2]
        Yp = _unwrap_breaks(Y) if j == 2 else Y
        lines = ax.plot(res.t, Yp, lw=1.4)
        for ln, yr in zip(lines, Yr[0], strict=True):
            ax.axhline(yr, color=ln.get_color(), ls="--", lw=0.8, alpha=0.7)
        for tl in legs:
            ax.axvline(tl, color="0.6", lw=0.7, ls=":")
        if tc is not None:
            ax.axvline(res.t[0] + tc, color="tab:green", lw=1.0, alpha=0.8)
        ax.legend(lines, list(labels), fontsize=8, loc="best")
        ax.set_title(name)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3)
    if preds:
        for tp, Xp in preds:
            for ax, (_, _, Y, _) in zip(axs.flat, state_panels(dof, np.asarray(Xp)), strict=True):
                ax.set_prop_cycle(None)
                ax.plot(tp, Y, "--", lw=0.8, alpha=0.6)
    for ax in axs[1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(_title(s, title), fontsize=11)
    key = "solid: truth; flat dashed: goal" + ("; thin dashed: each MPC plan's predicted states" if preds else "")
    fig.text(0.5, 0.005, key + ("; green: completion time" if tc is not None else ""), ha="center",
             fontsize=8, color="0.3")
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    p1 = out / "states.png"
    fig.savefig(p1, dpi=110)
    plt.close(fig)
    p2 = out / "thrusters.png"
    plot_thrusters(res, p2, title)
    return [p1, p2]


def plot_thrusters(res, path, title: str | None = None) -> Path:
    """Firing raster (thesis Fig. 6-9): valve on-time [s] per period, one panel per thruster."""
    from sim_plant.vehicle import load_vehicle

    plt = _mpl()
    s = res.summary
    U = np.asarray(res.U)
    n = U.shape[1]
    v = load_vehicle(s.get("vehicle", "6dof" if n == 12 else "3dof"))
    on = np.array([v.on_times(u) for u in U]) if len(U) else np.zeros((0, n))
    t = np.asarray(res.t)[: len(on)]
    failed = set(s.get("failed", []))
    ncol = 2
    nrow = (n + 1) // ncol
    fig, axs = plt.subplots(nrow, ncol, figsize=(12, 1.0 + 0.9 * nrow), sharex=True, sharey=True)
    for i in range(n):
        ax = axs[i % nrow, i // nrow]  # left column 1..n/2, right column their opposites
        if i + 1 in failed:
            ax.axvspan(t[0] if len(t) else 0, t[-1] + v.period if len(t) else 1, color="tab:red", alpha=0.12)
            ax.text(0.995, 0.8, "failed", transform=ax.transAxes, ha="right", va="top", color="tab:red",
                    fontsize=8)
        k = on[:, i] > 0
        ax.bar(t[k], on[k, i], width=v.period * 0.9, align="edge", color="C0")
        ax.set_ylim(0, v.window * 1.05)
        ax.set_ylabel(f"{i + 1}", rotation=0, labelpad=12, va="center")
        ax.text(0.005, 0.8, f"{on[:, i].sum():.1f} s", transform=ax.transAxes, fontsize=7, va="top",
                color="0.3")
        ax.grid(alpha=0.3)
    for ax in axs[-1]:
        ax.set_xlabel("time [s]")
    fig.supylabel(f"thruster: on-time per period [s] (window {v.window:g} s)", fontsize=9)
    fig.suptitle("thruster firings | " + _title(s, title), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
