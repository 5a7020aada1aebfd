"""HIL scenario files (TOML): what to fly, what breaks, how the link and the clock behave.

Example (``scenarios/*.toml``; ``testbed/hil/default.toml`` = the embedded default)::

    name = "6dof-thr9-mpc"
    vehicle = "6dof"            # or "3dof"
    maneuver = "representative" # or "reverse"
    duration_s = 100.0          # [s sim]
    seed = 0
    noise = false               # sensor noise
    truth_errors = false        # thrust / inertia errors, table slope

    [clock]
    mode = "lockstep"           # "paced" | "realtime"
    factor = 10.0               # paced only: sim seconds per wall second

    [controller]
    name = "mpc"                # the ground MPC (the only one the HIL ground runs)
    prediction = true           # delay compensation (thesis 5.3)
    compute_time_s = 1.5        # modelled solve time [s sim]
    margin_s = 0.5              # deadline = c T - margin
    attitude_error = "half-angle"
    mpc_variant = "tuned"       # or "thesis" (averaged-force prediction model, ch. 6 exactly)
    [controller.mpc]            # MPCProblem.thesis overrides (Q, R, horizon ...)

    [[failures]]                # physical failures in the plant (detected by the valve
    thruster = 9                # driver and reported over CAN: the satellite and the
    mode = "stuck-off"          # ground learn them within one period / request)
    start_time_s = 0.0

    [link]                      # both directions; [link.up] / [link.down] override
    latency_s = 0.02
    jitter_s = 0.0
    loss = 0.0
    bandwidth_bps = 18000.0
    outages = [[40.0, 50.0]]    # [start, end] [s sim]

    [satellite]
    kind = "emulated"           # "firmware" = the C firmware (satellite_fw/build/tfr_fw)
    safe_mode = "fallback"      # or "null"
    link_timeout_s = 3.0
    hold_periods = 8            # default 2 c

    [[events]]                  # orchestrator actions during the run
    type = "kill-ground"        # also: "inject" (Zenoh failure injection),
    at_s = 30.0                 #       "forge-schedule" (unsigned TFR_SCHEDULE)
    restart = true
    down_s = 10.0               # restart 10 s [sim] later

Unknown keys are errors (typos must not pass silently).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"
CLOCK_MODES = ("lockstep", "paced", "realtime")
EVENT_TYPES = ("kill-ground", "inject", "forge-schedule")


@dataclass(frozen=True)
class ClockSpec:
    mode: str = "lockstep"
    factor: float = 10.0


@dataclass(frozen=True)
class ControllerSpec:
    name: str = "mpc"
    prediction: bool = True
    compute_time_s: float = 1.5
    margin_s: float = 0.5
    attitude_error: str = "half-angle"
    mpc: dict = field(default_factory=dict)
    mpc_variant: str = "tuned"                # "tuned" | "thesis" (groundstation.mpc.controller)


@dataclass(frozen=True)
class FailureSpec:
    thruster: int
    mode: str = "stuck-off"
    start_time_s: float = 0.0
    thrust_factor: float = 1.0


@dataclass(frozen=True)
class SatelliteSpec:
    kind: str = "emulated"
    safe_mode: str = "fallback"
    link_timeout_s: float = 3.0
    hold_periods: int | None = None


@dataclass(frozen=True)
class EventSpec:
    """type : "kill-ground" | "inject" | "forge-schedule"; at_s : sim time [s].
    restart : restart the killed ground station, ``down_s`` [s sim] later (0: at once).
    thruster / mode : for "inject"."""

    type: str
    at_s: float
    restart: bool = True
    down_s: float = 0.0
    thruster: int = 0
    mode: str = "stuck-off"


@dataclass(frozen=True)
class Scenario:
    name: str = "default"
    vehicle: str = "6dof"
    maneuver: str = "representative"
    duration_s: float = 100.0
    seed: int = 0
    noise: bool = False
    truth_errors: bool = False
    clock: ClockSpec = field(default_factory=ClockSpec)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    failures: tuple[FailureSpec, ...] = ()
    link: dict = field(default_factory=dict)
    satellite: SatelliteSpec = field(default_factory=SatelliteSpec)
    events: tuple[EventSpec, ...] = ()
    source: str = "<embedded default>"

    def __post_init__(self):
        if self.vehicle not in ("6dof", "3dof"):
            raise ValueError(f"scenario vehicle must be 6dof or 3dof, got {self.vehicle!r}")
        if self.clock.mode not in CLOCK_MODES:
            raise ValueError(f"clock mode must be one of {CLOCK_MODES}, got {self.clock.mode!r}")
        if not self.clock.factor > 0:
            raise ValueError(f"clock factor must be > 0, got {self.clock.factor}")
        if not self.duration_s > 0:
            raise ValueError(f"duration must be > 0 s, got {self.duration_s}")
        if self.controller.name != "mpc":
            raise ValueError(f"the HIL ground station runs the MPC (controller 'mpc'), got "
                             f"{self.controller.name!r}; baseline controllers run offline with `tfr-hil sim`")
        if self.controller.mpc_variant not in ("tuned", "thesis"):
            raise ValueError(f"controller mpc_variant must be tuned or thesis, got {self.controller.mpc_variant!r}")
        if self.satellite.kind not in ("emulated", "firmware"):
            raise ValueError(f"satellite kind must be emulated or firmware, got {self.satellite.kind!r}")
        for e in self.events:
            if e.type not in EVENT_TYPES:
                raise ValueError(f"event type must be one of {EVENT_TYPES}, got {e.type!r}")
        n = 12 if self.vehicle == "6dof" else 6
        for f in (*self.failures, *(e for e in self.events if e.type == "inject")):
            if not 1 <= f.thruster <= n:
                raise ValueError(f"thruster {f.thruster} out of range 1..{n} for {self.vehicle}")

    @property
    def failed(self) -> list[int]:
        return [f.thruster for f in self.failures]

    def link_json(self) -> dict:
        """{"up": {...}, "down": {...}} for the relay: [link] keys apply to both directions."""
        base = {k: v for k, v in self.link.items() if k not in ("up", "down")}
        return {"up": {**base, **self.link.get("up", {})}, "down": {**base, **self.link.get("down", {})}}


def _build(cls, d: dict, where: str):
    names = {f.name for f in fields(cls)}
    bad = set(d) - names
    if bad:
        raise ValueError(f"{where}: unknown keys {sorted(bad)}; known: {sorted(names)}")
    return cls(**d)


def from_dict(d: dict, source: str = "<dict>") -> Scenario:
    d = dict(d)
    sub = {"clock": ClockSpec, "controller": ControllerSpec, "satellite": SatelliteSpec}
    for key, cls in sub.items():
        if key in d:
            d[key] = _build(cls, d[key], f"{source} [{key}]")
    d["failures"] = tuple(_build(FailureSpec, f, f"{source} [[failures]]") for f in d.get("failures", ()))
    d["events"] = tuple(_build(EventSpec, e, f"{source} [[events]]") for e in d.get("events", ()))
    d["source"] = source
    return _build(Scenario, d, source)


DEFAULT_PATH = Path(__file__).with_name("default.toml")
"""The embedded default scenario (package data; `tfr-hil run` without a file)."""


def load(path: str | Path | None) -> Scenario:
    """Load a scenario TOML (None: the embedded default); ValueError with the file name on bad content."""
    p = DEFAULT_PATH if path is None else Path(path)
    if not p.is_file():
        raise ValueError(f"scenario file {p} not found")
    try:
        d = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{p}: {e}") from None
    return from_dict(d, str(p))


def with_overrides(s: Scenario, **kw) -> Scenario:
    """Apply CLI overrides (None = keep); nested: clock_mode, factor, prediction, satellite_kind."""
    top = {k: v for k, v in kw.items() if v is not None and k in {f.name for f in fields(Scenario)}}
    if kw.get("failed") is not None:
        top["failures"] = tuple(FailureSpec(int(t)) for t in kw["failed"])
    clock = s.clock
    if kw.get("clock_mode") is not None:
        clock = replace(clock, mode=kw["clock_mode"])
    if kw.get("factor") is not None:
        clock = replace(clock, factor=kw["factor"])
    ctrl = s.controller
    if kw.get("prediction") is not None:
        ctrl = replace(ctrl, prediction=kw["prediction"])
    if kw.get("controller") is not None:
        ctrl = replace(ctrl, name=kw["controller"])
    if kw.get("attitude_error") is not None:
        ctrl = replace(ctrl, attitude_error=kw["attitude_error"])
    if kw.get("mpc_variant") is not None:
        ctrl = replace(ctrl, mpc_variant=kw["mpc_variant"])
    sat = s.satellite if kw.get("satellite_kind") is None else replace(s.satellite, kind=kw["satellite_kind"])
    return replace(s, clock=clock, controller=ctrl, satellite=sat, **top)
