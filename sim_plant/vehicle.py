"""Typed vehicle description loaded from ``sim_plant/vehicles/*.toml``.

Everything the rest of the project needs about a vehicle is derived here from
the one data file: the per-thruster effectiveness (body force direction and
torque per newton), the bilateral pairs (thruster i and its exact opposite),
the pair effectiveness ``D``/``L`` used by the MPC (thesis eq. 3.22, Table 6.1),
``B(q)`` (thesis sect. 4.2), pair bounds and failure masks.

Conventions
-----------
* Thruster ids are 1-based as in the thesis (6DOF: Table 6.1, 3DOF: Fig. 3-4);
  arrays are 0-based (index = id - 1).
* A failure *mask* is a boolean array over thrusters, True = failed (off).
* Pair k (0-based) is ``(pos, neg)``: a positive pair control u_k fires
  thruster ``pos`` with average force u_k [N], a negative one fires ``neg``.
"""

from __future__ import annotations

import tomllib
from dataclasses import MISSING, dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

VEHICLE_DIR = Path(__file__).parent / "vehicles"
VEHICLE_FILES = {"6dof": "sphere_6dof.toml", "3dof": "sphere_3dof.toml"}


def parse_thruster_ids(text: str) -> tuple[int, ...]:
    """Comma-separated 1-based thruster ids ("9", "3,9") as a tuple, "none" as () (SPEC 6b: clears a
    scenario's failures); an argparse ``type``.

    Raises ``argparse.ArgumentTypeError`` naming the bad text (range checks are the vehicle's)."""
    import argparse

    if text.strip().lower() == "none":
        return ()
    try:
        return tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--failed takes comma-separated thruster ids or none, got {text!r}"
                                         ) from None


@dataclass(frozen=True)
class SensorNoise:
    """The metrology (SPEC sect. 3; thesis 1.2): rate gyros sampled several times per
    control period, global position/attitude fixes (ultrasound beacons) at a lower rate.

    position_m, attitude_deg : 1-sigma noise of one global fix. rate_deg_s : 1-sigma
    white noise of one gyro sample [deg/s]. gyro_bias_deg_s : 1-sigma of the constant
    per-axis gyro bias drawn per run [deg/s]. gyro_samples_per_period : gyro samples per
    control period (evenly spaced, the last at the period end). fix_every_periods : one
    global fix every this many periods (at the period end). rationale : one sentence per
    value (the source, or why it is an assumption); every value must have one.
    """

    position_m: float
    attitude_deg: float
    rate_deg_s: float
    gyro_bias_deg_s: float = 0.0
    gyro_samples_per_period: int = 1
    fix_every_periods: int = 1
    rationale: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if not 1 <= int(self.gyro_samples_per_period) <= 32:
            raise ValueError(f"gyro_samples_per_period must be 1..32 (CAN SENS_RATE.sub), "
                             f"got {self.gyro_samples_per_period}")
        if int(self.fix_every_periods) < 1:
            raise ValueError(f"fix_every_periods must be >= 1, got {self.fix_every_periods}")
        for name in ("position_m", "attitude_deg", "rate_deg_s", "gyro_bias_deg_s"):
            if not float(getattr(self, name)) >= 0:
                raise ValueError(f"sensors.{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class TruthSpread:
    """Spread of the "truth" parameter errors the plant may draw (seeded)."""

    thrust_scale_sigma: float
    direction_error_deg: float
    inertia_scale_sigma: float
    table_slope_rad: float = 0.0
    table_slope_azimuth_deg: float = 0.0


@dataclass(frozen=True, eq=False)
class Vehicle:
    """A SPHERES vehicle (6DOF or 3DOF), as data.

    Attributes
    ----------
    name : "6dof" or "3dof".
    dof : 6 or 3.
    mass : [kg].
    inertia : principal moments [kg m^2]; 3 values (6DOF) or 1 (3DOF).
    period : control period T [s].
    window : thrust window at the start of each period [s].
    peak_thrust : force of one open valve [N].
    on_time_quantum, min_on_time : valve timing [s].
    tank_capacity : propellant in one tank [kg].
    isp : specific impulse [s].
    directions : (n_thr, d) body force direction per thruster (d = 3 or 2).
    torques : (n_thr, t) torque per newton per thruster [m] (t = 3 or 1).
    update_factor : c, control periods between MPC requests (thesis 5.3: 6DOF 4, 3DOF 2); the one
        source of c for the MPC, the satellite (Python twin and C firmware) and the HIL run.
    """

    name: str
    dof: int
    mass: float
    inertia: np.ndarray
    period: float
    window: float
    peak_thrust: float
    on_time_quantum: float
    min_on_time: float
    tank_capacity: float
    isp: float
    directions: np.ndarray
    torques: np.ndarray
    sensors: SensorNoise
    truth: TruthSpread
    update_factor: int
    source: Path = field(default=Path())

    # ---------------------------------------------------------------- derived
    @property
    def n_thrusters(self) -> int:
        return self.directions.shape[0]

    @property
    def n_pairs(self) -> int:
        return self.n_thrusters // 2

    @property
    def nx(self) -> int:
        """State dimension: 13 (r, v, q scalar-last, w) or 6 (x, y, vx, vy, theta, w)."""
        return 13 if self.dof == 6 else 6

    @property
    def u_pair_max(self) -> float:
        """Largest average force of one thruster over a period [N]:
        peak thrust * window / period (0.02 N 6DOF, 0.04 N 3DOF, digest sect. 1)."""
        return self.peak_thrust * self.window / self.period

    @property
    def mass_flow(self) -> float:
        """Propellant mass flow of one open valve [kg/s]: F / (Isp g0)."""
        return self.peak_thrust / (self.isp * 9.80665)

    @property
    def inertia_matrix(self) -> np.ndarray:
        return np.diag(self.inertia)

    @cached_property
    def pairs(self) -> tuple[tuple[int, int], ...]:
        """Bilateral pairs as 0-based (positive, negative) thruster indices.

        Pair k's positive side is the k-th thruster (in id order) whose exact
        opposite appears later in the list.
        """
        eff = np.hstack([self.directions, self.torques])
        out, used = [], set()
        for i in range(self.n_thrusters):
            if i in used:
                continue
            opp = [j for j in range(i + 1, self.n_thrusters)
                   if j not in used and np.allclose(eff[j], -eff[i])]
            if not opp:
                raise ValueError(f"{self.source}: thruster {i + 1} has no exact opposite")
            used.update((i, opp[0]))
            out.append((i, opp[0]))
        return tuple(out)

    @cached_property
    def D(self) -> np.ndarray:
        """Pair force effectiveness (d x n_pairs): body force per newton of pair control."""
        return np.array([self.directions[p] for p, _ in self.pairs]).T

    @cached_property
    def L(self) -> np.ndarray:
        """Pair torque effectiveness (t x n_pairs) [m]."""
        return np.array([self.torques[p] for p, _ in self.pairs]).T

    @cached_property
    def positions(self) -> np.ndarray:
        """Thruster positions implied by direction d and torque arm t [m].

        The thesis gives only D and L (digest sect. 8). For a unit d with t
        perpendicular to d, r = d x t is the point on the line of action
        closest to the centre of mass: r x d = (d x t) x d = t. 6DOF only;
        used to recompute torques for misaligned thrusters.
        """
        if self.dof != 6:
            raise ValueError("thruster positions are only defined for the 6DOF vehicle")
        return np.cross(self.directions, self.torques)

    def B_thrusters(self, q_or_theta=None) -> np.ndarray:
        """Per-thruster effectiveness [f; tau] (dof x n_thr).

        With an attitude the force rows are inertial (6DOF: C(q)^T d,
        3DOF: R(theta) d); without, they are body-frame.
        """
        from sim_plant.dynamics import body_to_inertial

        F = self.directions.T
        if q_or_theta is not None:
            F = body_to_inertial(q_or_theta) @ F
        return np.vstack([F, self.torques.T])

    def B(self, q_or_theta=None) -> np.ndarray:
        """Pair effectiveness B(q) = [C(q)^T D; L] (thesis sect. 4.2)."""
        from sim_plant.dynamics import body_to_inertial

        F = self.D if q_or_theta is None else body_to_inertial(q_or_theta) @ self.D
        return np.vstack([F, self.L])

    # ---------------------------------------------------------- failure masks
    def mask(self, failed: list[int] | tuple[int, ...] | None) -> np.ndarray:
        """Failure mask (n_thr,) bool from 1-based thruster ids; ValueError if out of range."""
        m = np.zeros(self.n_thrusters, dtype=bool)
        for tid in failed or ():
            if not isinstance(tid, int | np.integer) or not 1 <= tid <= self.n_thrusters:
                raise ValueError(f"thruster id {tid!r} out of range 1..{self.n_thrusters} for {self.name}")
            m[tid - 1] = True
        return m

    def pair_bounds(self, mask: np.ndarray | None = None, umax: float | None = None):
        """Bounds (lo, hi) of the bilateral pair controls [N].

        A failed positive side turns [-a, a] into [-a, 0], a failed negative
        side into [0, a] (thesis sect. 4.4).
        """
        a = self.u_pair_max if umax is None else umax
        lo = -a * np.ones(self.n_pairs)
        hi = a * np.ones(self.n_pairs)
        if mask is not None:
            for k, (p, n) in enumerate(self.pairs):
                if mask[p]:
                    hi[k] = 0.0
                if mask[n]:
                    lo[k] = 0.0
        return lo, hi

    def pairs_to_thrusters(self, u_pair: np.ndarray) -> np.ndarray:
        """Split bilateral pair controls [N] into per-thruster forces >= 0 [N]."""
        f = np.zeros(self.n_thrusters)
        for k, (p, n) in enumerate(self.pairs):
            f[p] = max(u_pair[k], 0.0)
            f[n] = max(-u_pair[k], 0.0)
        return f

    def thrusters_to_pairs(self, f: np.ndarray) -> np.ndarray:
        """Net bilateral pair control [N] of per-thruster forces [N]."""
        return np.array([f[p] - f[n] for p, n in self.pairs])

    def on_times(self, forces: np.ndarray) -> np.ndarray:
        """Average force over a period [N] -> valve on-time [s] (SPEC sect. 2).

        on = F / F_peak * T, clamped to [0, window], quantised to the valve
        quantum (round to nearest), below the minimum on-time -> 0.
        """
        f = np.nan_to_num(np.asarray(forces, dtype=float), nan=0.0)
        on = np.clip(f / self.peak_thrust * self.period, 0.0, self.window)
        on = np.round(on / self.on_time_quantum) * self.on_time_quantum
        on[on < self.min_on_time] = 0.0
        return np.minimum(on, self.window)


def _arr(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


def _num(x) -> bool:
    return not isinstance(x, bool) and isinstance(x, int | float) and np.isfinite(x)


POSITIVE = ("mass_kg", "control_period_s", "thrust_window_s", "peak_thrust_N", "on_time_quantum_s",
            "tank_capacity_kg", "isp_s")
NON_NEGATIVE = ("min_on_time_s",)


def _check(d: dict, path: Path) -> None:
    """Types and ranges of a vehicle TOML; ValueError "PATH: key = value: must be ..." (one line)."""
    def need(key, ok, allowed, where=d, prefix=""):
        if key not in where:
            raise ValueError(f"{path}: {prefix}{key} is missing: {allowed}")
        if not ok(where[key]):
            raise ValueError(f"{path}: {prefix}{key} = {where[key]!r}: {allowed}")

    need("name", lambda x: isinstance(x, str), "must be a string")
    need("dof", lambda x: x in (3, 6) and not isinstance(x, bool), "must be 6 or 3")
    n_ax, n_t = (3, 3) if d["dof"] == 6 else (2, 1)
    for key in POSITIVE:
        need(key, lambda x: _num(x) and x > 0, "must be a finite number > 0")
    for key in NON_NEGATIVE:
        need(key, lambda x: _num(x) and x >= 0, "must be a finite number >= 0")
    need("mpc_update_factor", lambda x: isinstance(x, int) and not isinstance(x, bool) and x >= 1,
         "must be an integer >= 1 (control periods between MPC requests, thesis 5.3)")
    need("inertia_kg_m2", lambda x: isinstance(x, list) and len(x) == n_t and all(_num(i) and i > 0 for i in x),
         f"must be a list of {n_t} finite numbers > 0 [kg m^2]")
    need("thruster", lambda x: isinstance(x, list) and len(x) >= 2 and all(isinstance(t, dict) for t in x),
         "must be an array of [[thruster]] tables")
    for i, t in enumerate(d["thruster"]):
        pre = f"[[thruster]] #{i + 1} "
        need("id", lambda x: isinstance(x, int) and not isinstance(x, bool), "must be an integer", t, pre)
        need("direction", lambda x: isinstance(x, list) and len(x) == n_ax and all(map(_num, x))
             and any(x), f"must be a non-zero list of {n_ax} finite numbers", t, pre)
        need("torque_per_newton_m", lambda x: isinstance(x, list) and len(x) == n_t and all(map(_num, x)),
             f"must be a list of {n_t} finite numbers [m]", t, pre)
    for table, keys in (("sensors", SensorNoise), ("truth", TruthSpread)):
        need(table, lambda x: isinstance(x, dict), "must be a table")
        known = {f for f in keys.__dataclass_fields__}
        required = {f for f, v in keys.__dataclass_fields__.items() if v.default is MISSING}
        for key in sorted((required | set(d[table])) - {"rationale"}):  # [sensors.rationale]: _sensors
            if key not in known:
                raise ValueError(f"{path}: [{table}] unknown key {key}; known: {', '.join(sorted(known))}")
            need(key, lambda x, key=key: _num(x) and (x >= 0 or key == "table_slope_azimuth_deg"),
                 "must be a finite number >= 0", d[table], f"[{table}] ")


def _sensors(path: Path, d: dict) -> SensorNoise:
    """[sensors] with its [sensors.rationale]: every value needs a rationale line."""
    d = dict(d)
    why = d.pop("rationale", {})
    if not isinstance(why, dict) or not all(isinstance(x, str) and x.strip() for x in why.values()):
        raise ValueError(f"{path}: [sensors.rationale] must be a table of non-empty strings")
    missing = sorted(set(d) - set(why))
    if missing:
        raise ValueError(f"{path}: [sensors.rationale] has no entry for {missing}")
    for key in ("gyro_samples_per_period", "fix_every_periods"):
        if key in d and (not isinstance(d[key], int) or isinstance(d[key], bool)):
            raise ValueError(f"{path}: [sensors] {key} = {d[key]!r}: must be an integer")
    return SensorNoise(**d, rationale=dict(why))


def load_vehicle(name_or_path: str | Path) -> Vehicle:
    """Load a vehicle by name ("6dof", "3dof") or TOML path; ValueError (one line: file, key, what is
    allowed) on bad data."""
    path = Path(name_or_path)
    if str(name_or_path) in VEHICLE_FILES:
        path = VEHICLE_DIR / VEHICLE_FILES[str(name_or_path)]
    if not path.is_file():
        raise ValueError(f"unknown vehicle {name_or_path!r}: choose {sorted(VEHICLE_FILES)} or a TOML path")
    try:
        d = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not valid TOML: {e}") from None
    _check(d, path)
    thr = sorted(d["thruster"], key=lambda t: t["id"])
    if [t["id"] for t in thr] != list(range(1, len(thr) + 1)):
        raise ValueError(f"{path}: thruster ids must be 1..n without gaps")
    dirs = _arr([t["direction"] for t in thr])
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    dof = int(d["dof"])
    v = Vehicle(
        name=d["name"], dof=dof, mass=float(d["mass_kg"]), inertia=_arr(d["inertia_kg_m2"]),
        period=float(d["control_period_s"]), window=float(d["thrust_window_s"]),
        peak_thrust=float(d["peak_thrust_N"]), on_time_quantum=float(d["on_time_quantum_s"]),
        min_on_time=float(d["min_on_time_s"]), tank_capacity=float(d["tank_capacity_kg"]),
        isp=float(d["isp_s"]), directions=dirs, torques=_arr([t["torque_per_newton_m"] for t in thr]),
        sensors=_sensors(path, d["sensors"]), truth=TruthSpread(**d["truth"]),
        update_factor=int(d["mpc_update_factor"]), source=path,
    )
    if not 0 < v.window <= v.period:
        raise ValueError(f"{path}: thrust_window_s = {v.window!r}: must be in (0, control_period_s]")
    _ = v.pairs  # validates the pairing
    return v
