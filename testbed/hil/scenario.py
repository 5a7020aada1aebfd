"""HIL scenario files (TOML): what to fly, what breaks, how the link and the clock behave.

Example (``scenarios/*.toml``; ``testbed/hil/default.toml`` = the embedded default)::

    name = "6dof-thr9-mpc"
    vehicle = "6dof"            # or "3dof"
    maneuver = "representative" # or "reverse"
    duration_s = 100.0          # [s sim]
    seed = 0
    noise = true                # sensor noise (every shipped scenario has it on; `run --ideal`: off)
    truth_errors = true         # thrust / inertia errors, table slope

    [clock]
    mode = "lockstep"           # "paced" | "realtime"
    factor = 10.0               # paced only: sim seconds per wall second

    [controller]
    name = "mpc"                # the ground MPC; or an on-board controller the ground commands over
                                # MAVLink: pd-mix, pd-pinv, pd-active-set, pd-active-set-weighted, piecewise
    prediction = true           # delay compensation (thesis 5.3)
    compute_time_s = 1.5        # modelled solve time [s sim]
    margin_s = 0.5              # deadline = c T - margin
    attitude_error = "half-angle"
    mpc_variant = "tuned"       # or "thesis" (averaged-force prediction model, ch. 6 exactly)
    [controller.mpc]            # MPCProblem.thesis overrides (Q, R, horizon ...)

    announce_failures = false   # true: the plant's valve driver reports failures over CAN (the
                                # oracle; the satellite and the ground learn them within one period
                                # / request); false: only the satellite's FDI finds them (issue 15)
    [[failures]]                # physical failures in the plant
    thruster = 9
    mode = "stuck-off"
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

    [can]                       # the CAN wiring
    interface = "pty"           # the plant is the satellite's slcan adapter (default), or "canbus":
    bitrate = 500000            #   tfr-hil canbus, plant / satellite / logger as nodes on their own ptys
    echo = false                # canbus: nodes also receive their own frames

    [radio]                     # the MAVLink wiring
    transport = "udp"           # or "serial": socat pty pairs satellite <-> relay <-> ground
    baud = 57600                # serial line rate [bit/s]
    observer = ""               # connection string that gets every delivered frame (MAVProxy)
    passphrase_file = ""        # link key = sha256(passphrase) (MAVProxy's); "" = a random key file

    [[events]]                  # orchestrator actions during the run
    type = "kill-ground"        # also: "inject" (Zenoh failure injection),
    at_s = 30.0                 #       "forge-schedule" (unsigned TFR_SCHEDULE),
                                #       "controller" (the ground commands controller = "piecewise", ...)
    restart = true
    down_s = 10.0               # restart 10 s [sim] later

Unknown keys are errors (typos must not pass silently).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"
CLOCK_MODES = ("lockstep", "paced", "realtime")
EVENT_TYPES = ("kill-ground", "inject", "forge-schedule", "controller")
FAILURE_MODES = ("stuck-off", "stuck-on", "degraded", "misaligned")
CAN_WIRINGS = ("pty", "canbus")
CAN_BITRATES = (10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)
"""The classic CAN rates [bit/s] a LAWICEL adapter opens with (S0..S8)."""
RADIO_TRANSPORTS = ("udp", "serial")
"""sim_plant.thrusters.FailureMode values (the plant's failure models)."""
CONTROLLERS = ("mpc", "pd-mix", "pd-pinv", "pd-active-set", "pd-active-set-weighted", "piecewise")
"""HIL controllers: the ground MPC and the on-board ones (TFR_CONTROLLER, protocol/tfr.xml)."""
EVENT_CONTROLLERS = (*CONTROLLERS, "safe")
"""What a "controller" event may select: a HIL controller, or "safe" (TFR_CONTROLLER_SAFE, the
satellite's commanded safe mode)."""


# ---------------------------------------------------------------- value rules
# Each rule checks one value and returns it normalised (TOML ints become floats for
# float fields), or raises ValueError("must be ..."): the caller adds file and key.
def _kind(x) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}.get(
        type(x), f"a {type(x).__name__}")


def _one_of(*choices):
    def rule(x):
        if x not in choices:
            raise ValueError(f"must be one of {', '.join(map(str, choices))}")
        return x
    return rule


def _number(lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False, allow_inf: bool = False,
            unit: str = ""):
    """A finite number in [lo, hi] ((lo, hi] with lo_open); inf allowed only with allow_inf."""
    what = (f"{'> ' if lo_open else '>= '}{lo:g}" if lo > -math.inf else "") + \
        (f"{' and ' if lo > -math.inf else ''}<= {hi:g}" if hi < math.inf else "")
    text = f"must be a {'' if allow_inf else 'finite '}number{' ' + what if what else ''}{' ' + unit if unit else ''}"

    def rule(x):
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise ValueError(f"{text} (got {_kind(x)})")
        x = float(x)
        if math.isnan(x) or (math.isinf(x) and not allow_inf) or x < lo or x > hi or (lo_open and x == lo):
            raise ValueError(text)
        return x
    return rule


def _integer(lo: int, hi: int | None = None, optional: bool = False):
    text = f"must be an integer >= {lo}" + (f" and <= {hi}" if hi is not None else "")

    def rule(x):
        if x is None and optional:
            return None
        if isinstance(x, bool) or not isinstance(x, int):
            raise ValueError(f"{text} (got {_kind(x)})")
        if x < lo or (hi is not None and x > hi):
            raise ValueError(text)
        return x
    return rule


def _bool(x):
    if not isinstance(x, bool):
        raise ValueError(f"must be true or false (got {_kind(x)})")
    return x


def _text(x):
    if not isinstance(x, str):
        raise ValueError(f"must be a string (got {_kind(x)})")
    return x


def _table(x):
    if not isinstance(x, dict):
        raise ValueError(f"must be a table (got {_kind(x)})")
    return x


LINK_PROBABILITIES = ("loss", "duplicate", "reorder")


def _link(x):
    """[link] (both directions) with optional [link.up] / [link.down]: protocol.link_emulator.LinkConfig keys."""
    from protocol.link_emulator import LinkConfig

    _table(x)
    known = {f.name for f in fields(LinkConfig)}
    for part, d in [("", x), *((f"{k}.", x[k]) for k in ("up", "down") if k in x)]:
        _table(d)
        for k, val in d.items():
            if not part and k in ("up", "down"):
                continue
            if k not in known:
                raise ValueError(f"unknown key {part}{k}; known: {', '.join(sorted(known))}")
            try:
                if k == "outages":
                    _outages(val)
                elif k in LINK_PROBABILITIES:
                    _number(0.0, 1.0)(val)
                elif k in ("overhead_bytes", "queue_bytes"):
                    _integer(int(k == "queue_bytes"))(val)
                elif k == "in_order":
                    _bool(val)
                else:
                    _number(0.0, allow_inf=k == "bandwidth_bps", lo_open=k == "bandwidth_bps")(val)
            except ValueError as e:
                raise ValueError(f"{part}{k} = {val!r}: {e}") from None
    return x


def _outages(x):
    ok = isinstance(x, list) and all(
        isinstance(o, list) and len(o) == 2 and all(not isinstance(t, bool) and isinstance(t, int | float)
                                                    and math.isfinite(t) for t in o) and 0 <= o[0] < o[1]
        for o in x)
    if not ok:
        raise ValueError("must be a list of [start, end] pairs [s sim] with 0 <= start < end")
    return x


def _checked(obj, rules: dict) -> None:
    """Apply ``rules`` (field -> rule) to a frozen dataclass in place; ValueError "key = value: must be ..."."""
    for name, rule in rules.items():
        val = getattr(obj, name)
        try:
            object.__setattr__(obj, name, rule(val))
        except ValueError as e:
            raise ValueError(f"{name} = {val!r}: {e}") from None


# ---------------------------------------------------------------- the scenario
@dataclass(frozen=True)
class ClockSpec:
    mode: str = "lockstep"
    factor: float = 10.0

    def __post_init__(self):
        _checked(self, {"mode": _one_of(*CLOCK_MODES), "factor": _number(0.0, lo_open=True)})


@dataclass(frozen=True)
class ControllerSpec:
    name: str = "mpc"
    prediction: bool = True
    compute_time_s: float = 1.5
    margin_s: float = 0.5
    attitude_error: str = "half-angle"
    mpc: dict = field(default_factory=dict)
    mpc_variant: str = "tuned"                # "tuned" | "thesis" (groundstation.mpc.controller)

    def __post_init__(self):
        _checked(self, {"name": _one_of(*CONTROLLERS), "prediction": _bool, "compute_time_s": _number(0.0, unit="s"),
                        "margin_s": _number(0.0, unit="s"), "attitude_error": _one_of("half-angle", "sin"),
                        "mpc": _table, "mpc_variant": _one_of("tuned", "thesis")})


@dataclass(frozen=True)
class FailureSpec:
    thruster: int
    mode: str = "stuck-off"
    start_time_s: float = 0.0
    thrust_factor: float = 1.0

    def __post_init__(self):
        _checked(self, {"thruster": _integer(1), "mode": _one_of(*FAILURE_MODES),
                        "start_time_s": _number(0.0, unit="s"), "thrust_factor": _number(0.0, 1.0)})


@dataclass(frozen=True)
class SatelliteSpec:
    kind: str = "emulated"
    safe_mode: str = "fallback"
    link_timeout_s: float = 3.0
    hold_periods: int | None = None

    def __post_init__(self):
        _checked(self, {"kind": _one_of("emulated", "firmware"), "safe_mode": _one_of("fallback", "null"),
                        "link_timeout_s": _number(0.0, lo_open=True, unit="s"),
                        "hold_periods": _integer(1, optional=True)})


def _conn_or_empty(x):
    from protocol.connection import parse_connection

    _text(x)
    if x:
        parse_connection(x)
    return x


@dataclass(frozen=True)
class CanSpec:
    """interface: "pty" (the plant is the satellite's slcan adapter) or "canbus" (``tfr-hil canbus``:
    plant, satellite and a logger as nodes, one slcan pty each; a board on a real adapter joins a
    bus with ``tfr-hil plant --can-interface slcan --can-channel DEV``). bitrate [bit/s]. echo:
    canbus nodes also receive their own frames."""

    interface: str = "pty"
    bitrate: int = 500_000
    echo: bool = False

    def __post_init__(self):
        _checked(self, {"interface": _one_of(*CAN_WIRINGS), "bitrate": _one_of(*CAN_BITRATES),
                        "echo": _bool})


@dataclass(frozen=True)
class RadioSpec:
    """transport: "udp" or "serial" (two socat pty pairs at ``baud`` [bit/s], the link emulator
    between them). observer: connection string that gets a copy of every delivered frame
    (MAVProxy). passphrase_file: derive the link key from this passphrase file (SHA-256, as
    MAVProxy) instead of a random key file."""

    transport: str = "udp"
    baud: int = 57600
    observer: str = ""
    passphrase_file: str = ""

    def __post_init__(self):
        from protocol.connection import BAUDS

        _checked(self, {"transport": _one_of(*RADIO_TRANSPORTS), "baud": _one_of(*BAUDS),
                        "observer": _conn_or_empty, "passphrase_file": _text})


@dataclass(frozen=True)
class EventSpec:
    """type : "kill-ground" | "inject" | "forge-schedule" | "controller"; at_s : sim time [s].
    restart : restart the killed ground station, ``down_s`` [s sim] later (0: at once).
    thruster / mode : for "inject". controller : for "controller" (an EVENT_CONTROLLERS name)."""

    type: str
    at_s: float
    restart: bool = True
    down_s: float = 0.0
    thruster: int = 0
    mode: str = "stuck-off"
    controller: str = ""

    def __post_init__(self):
        _checked(self, {"type": _one_of(*EVENT_TYPES), "at_s": _number(0.0, unit="s"), "restart": _bool,
                        "down_s": _number(0.0, unit="s"), "thruster": _integer(0 if self.type != "inject" else 1),
                        "mode": _one_of(*FAILURE_MODES),
                        "controller": _one_of(*EVENT_CONTROLLERS) if self.type == "controller" else _one_of("")})


@dataclass(frozen=True)
class Scenario:
    name: str = "default"
    vehicle: str = "6dof"
    maneuver: str = "representative"
    duration_s: float = 100.0
    seed: int = 0
    noise: bool = True  # realistic by default (issue 13); `tfr-hil run --ideal`: off
    truth_errors: bool = True
    announce_failures: bool = False  # the oracle on request only (issue 15)
    clock: ClockSpec = field(default_factory=ClockSpec)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    failures: tuple[FailureSpec, ...] = ()
    link: dict = field(default_factory=dict)
    satellite: SatelliteSpec = field(default_factory=SatelliteSpec)
    events: tuple[EventSpec, ...] = ()
    can: CanSpec = field(default_factory=CanSpec)
    radio: RadioSpec = field(default_factory=RadioSpec)
    source: str = "<embedded default>"

    def __post_init__(self):
        _checked(self, {"name": _text, "vehicle": _one_of("6dof", "3dof"),
                        "maneuver": _one_of("representative", "reverse"),
                        "duration_s": _number(0.0, lo_open=True, unit="s"), "seed": _integer(0),
                        "noise": _bool, "truth_errors": _bool, "announce_failures": _bool})
        try:
            _link(self.link)
        except ValueError as e:
            raise ValueError(f"[link] {e}") from None
        n = 12 if self.vehicle == "6dof" else 6
        for what, items in (("failures", self.failures), ("events", self.events)):
            for i, f in enumerate(items):
                if (what == "failures" or f.type == "inject") and not 1 <= f.thruster <= n:
                    raise ValueError(f"[[{what}]] #{i + 1} thruster = {f.thruster}: must be 1..{n} for "
                                     f"{self.vehicle}")

    @property
    def failed(self) -> list[int]:
        return [f.thruster for f in self.failures]

    def link_json(self) -> dict:
        """{"up": {...}, "down": {...}} for the relay: [link] keys apply to both directions."""
        base = {k: v for k, v in self.link.items() if k not in ("up", "down")}
        return {"up": {**base, **self.link.get("up", {})}, "down": {**base, **self.link.get("down", {})}}


def _build(cls, d, where: str, **extra):
    """cls(**d) with the file and table named in every error: ``where`` is "FILE:" or "FILE: [table]"."""
    if not isinstance(d, dict):
        raise ValueError(f"{where} must be a table (got {_kind(d)})")
    names = {f.name for f in fields(cls)} - set(extra)
    bad = set(d) - names
    if bad:
        raise ValueError(f"{where} unknown keys {sorted(bad)}; known: {sorted(names)}")
    missing = {f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING} - set(d)
    if missing:
        raise ValueError(f"{where} missing keys {sorted(missing)}")
    try:
        return cls(**d, **extra)
    except ValueError as e:
        raise ValueError(f"{where} {e}") from None


def _array(d: dict, key: str, where: str) -> list:
    val = d.get(key, [])
    if not isinstance(val, list):
        raise ValueError(f"{where} {key} must be an array of tables [[{key}]] (got {_kind(val)})")
    return val


def from_dict(d: dict, source: str = "<dict>") -> Scenario:
    """A Scenario from a parsed TOML table; ValueError "SOURCE: [where] key = value: must be ..." (one line)."""
    d = dict(d)
    sub = {"clock": ClockSpec, "controller": ControllerSpec, "satellite": SatelliteSpec, "can": CanSpec,
           "radio": RadioSpec}
    for key, cls in sub.items():
        if key in d:
            d[key] = _build(cls, d[key], f"{source}: [{key}]")
    for key, cls in (("failures", FailureSpec), ("events", EventSpec)):
        d[key] = tuple(_build(cls, f, f"{source}: [[{key}]] #{i + 1}")
                       for i, f in enumerate(_array(d, key, f"{source}:")))
    return _build(Scenario, d, f"{source}:", source=source)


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


def ideal(s: Scenario) -> Scenario:
    """The scenario without sensor noise and truth errors (`tfr-hil run --ideal`)."""
    return replace(s, noise=False, truth_errors=False)


def with_overrides(s: Scenario, **kw) -> Scenario:
    """Apply CLI overrides (None = keep); nested: clock_mode, factor, prediction, controller, attitude_error,
    mpc_variant, satellite_kind. ``failed`` () clears the failures (`--failed none`, SPEC 6b).

    A new ``vehicle`` without ``failed`` carries the scenario's failures (and injections) over to the
    same physical thruster of the other vehicle (force direction and torque in the plane; 6DOF 9 is
    3DOF 5, digest sect. 2); a thruster without a counterpart is an error naming ``--failed``."""
    top = {k: kw[k] for k in ("vehicle", "maneuver", "duration_s", "seed", "noise", "truth_errors",
                              "announce_failures") if kw.get(k) is not None}
    if kw.get("failed") is not None:
        top["failures"] = tuple(FailureSpec(int(t)) for t in kw["failed"])
    elif kw.get("vehicle") not in (None, s.vehicle):
        top["failures"] = tuple(replace(f, thruster=counterpart(s.vehicle, kw["vehicle"], f.thruster))
                                for f in s.failures)
        top["events"] = tuple(replace(e, thruster=counterpart(s.vehicle, kw["vehicle"], e.thruster))
                              if e.type == "inject" else e for e in s.events)
    for key, name in (("failure_time_s", "start_time_s"), ("failure_mode", "mode")):
        if kw.get(key) is not None:  # --failure-time / --failure-mode: every failure of the run
            top["failures"] = tuple(replace(f, **{name: kw[key]}) for f in top.get("failures", s.failures))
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
    can = s.can
    for key, name in (("can_interface", "interface"), ("can_bitrate", "bitrate")):
        if kw.get(key) is not None:
            can = replace(can, **{name: kw[key]})
    radio = s.radio
    for key, name in (("radio_transport", "transport"), ("baud", "baud"), ("observer", "observer"),
                      ("passphrase_file", "passphrase_file")):
        if kw.get(key) is not None:
            radio = replace(radio, **{name: kw[key]})
    return replace(s, clock=clock, controller=ctrl, satellite=sat, can=can, radio=radio, **top)


def counterpart(src: str, dst: str, thruster: int) -> int:
    """The thruster of vehicle ``dst`` with the same in-plane force direction and z torque as ``src``'s.

    6DOF thruster i acts in the 3DOF plane when its direction has no z part and its torque only a z
    part; the 3DOF match has direction d[:2] and torque t_z (thesis Fig. 3-4 vs Table 6.1)."""
    from sim_plant.vehicle import load_vehicle

    a, b = load_vehicle(src), load_vehicle(dst)
    six, three = (a, b) if a.dof == 6 else (b, a)

    def planar(i):  # 6DOF thruster index -> (dx, dy, tz) if it acts in the plane, else None
        d, t = six.directions[i], six.torques[i]
        return (d[0], d[1], t[2]) if abs(d[2]) < 1e-12 and max(abs(t[0]), abs(t[1])) < 1e-12 else None

    if not 1 <= thruster <= a.n_thrusters:
        raise ValueError(f"thruster {thruster}: must be 1..{a.n_thrusters} for {src}")
    if a is b:
        return thruster
    if a.dof == 6:
        key = planar(thruster - 1)
        cand = [] if key is None else [j for j in range(three.n_thrusters)
                                       if _close(key, (*three.directions[j], three.torques[j][0]))]
    else:
        key = (*three.directions[thruster - 1], three.torques[thruster - 1][0])
        cand = [j for j in range(six.n_thrusters) if planar(j) is not None and _close(planar(j), key)]
    if len(cand) != 1:
        raise ValueError(f"--vehicle {dst}: the scenario's failed {src} thruster {thruster} has no single "
                         f"{dst} counterpart; give the failures with --failed (ids 1..{b.n_thrusters} or none)")
    return cand[0] + 1


def _close(a, b) -> bool:
    return all(abs(x - y) < 1e-9 for x, y in zip(a, b, strict=True))
