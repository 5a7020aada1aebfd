"""The plant: one step verb that advances one control period.

``Plant.step(on_times)`` takes per-thruster valve on-times [s] for the
period [t, t + T], integrates the truth rigid body exactly between valve
edges (each open/close instant is a segment boundary, so on-time resolution
is the 1 ms command quantum, not the integrator step), and returns the
measurement at the end of the period together with the truth state. The
offline simulator, the plant process and the tests all drive it this way.

Truth vs nominal: with ``truth_errors`` the plant draws per-thruster thrust
scale and direction errors and per-axis inertia errors from the vehicle's
``[truth]`` spread (seeded), and applies the 3DOF table slope. The equations
are sim_plant.dynamics.f with a wrench input: D = [I 0], L = [0 I], u = [F_b; tau].
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field

import numpy as np

if importlib.util.find_spec("sim_plant._plantcore") is None:  # no silent fallback: an unbuilt kernel is a set-up error
    raise ImportError("sim_plant._plantcore is not built: run scripts/setup.sh "
                      "(pip install -e . compiles sim_plant/_plantcore.c)")
from sim_plant import _plantcore  # noqa: E402  (compiled by pip install -e . / scripts/setup.sh)
from sim_plant.dynamics import BLAS_FUSED, RigidBodyParams, f, normalize_attitude, rk4  # noqa: E402
from sim_plant.sensors import Measurement, Sensors
from sim_plant.thrusters import ThrusterBank, ThrusterFailure, _rotate
from sim_plant.vehicle import Vehicle

_FUSED = BLAS_FUSED  # how numpy sums: the compiled kernel sums alike


@dataclass(frozen=True)
class PlantConfig:
    """Plant options.

    seed : RNG seed for truth errors and noise. noise : sensor noise on.
    truth_errors : draw thrust/direction/inertia errors and apply table slope.
    max_step_s : largest RK4 step [s] inside a segment.
    """

    seed: int = 0
    noise: bool = False
    truth_errors: bool = False
    max_step_s: float = 0.1


@dataclass
class StepResult:
    """Result of one period: k is the index of the period that just ended."""

    k: int
    t: float
    measurement: Measurement
    truth: np.ndarray
    on_times: np.ndarray


@dataclass
class Plant:
    vehicle: Vehicle
    x0: np.ndarray
    config: PlantConfig = field(default_factory=PlantConfig)

    def __post_init__(self):
        v, c = self.vehicle, self.config
        x0 = np.asarray(self.x0, float)
        if x0.shape != (v.nx,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"initial state must be {v.nx} finite values, got shape {x0.shape}")
        rng = np.random.default_rng(c.seed)
        self._truth_rng, noise_rng = rng.spawn(2)  # same streams as before the gyro model
        n = v.n_thrusters
        scale, dirs, inertia = np.ones(n), None, np.array(v.inertia, float)
        fext = np.zeros(3 if v.dof == 6 else 2)
        if c.truth_errors:
            t = v.truth
            r = self._truth_rng
            scale = 1.0 + t.thrust_scale_sigma * r.standard_normal(n)
            dirs = np.array([_rotate(d, r.standard_normal(3), np.radians(t.direction_error_deg) * r.standard_normal())
                             for d in v.directions])
            inertia = inertia * (1.0 + t.inertia_scale_sigma * r.standard_normal(inertia.size))
            if v.dof == 3 and t.table_slope_rad:
                az = np.radians(t.table_slope_azimuth_deg)
                fext = v.mass * 9.80665 * np.sin(t.table_slope_rad) * np.array([np.cos(az), np.sin(az)])
        d = 3 if v.dof == 6 else 2
        tq = 3 if v.dof == 6 else 1
        self.params = RigidBodyParams(
            v.mass, inertia,
            D=np.hstack([np.eye(d), np.zeros((d, tq))]), L=np.hstack([np.zeros((tq, d)), np.eye(tq)]),
            f_ext=fext)
        self.thrusters = ThrusterBank(v, scale, dirs)
        self.sensors = Sensors(v, noise_rng, enabled=c.noise)
        self.x = normalize_attitude(x0.copy())
        self.k = 0
        # the compiled 6DOF integration (same bits as the numpy path, which 3DOF and tests use)
        self.compiled = True
        self._J, self._fext = (np.ascontiguousarray(a, float) for a in (self.params.inertia, self.params.f_ext))
        self._D, self._L = (np.ascontiguousarray(a, float) for a in (self.params.D, self.params.L))

    @property
    def t(self) -> float:
        """Simulation time at the start of the current period [s]."""
        return self.k * self.vehicle.period

    def inject(self, failure: ThrusterFailure) -> None:
        self.thrusters.inject(failure)

    def measure(self) -> Measurement:
        return self.sensors.measure(self.t, self.x)

    def _segments(self, edges, pieces, gyro_t):
        """Integrate the period's segments (numpy: sim_plant.dynamics.f and rk4); returns the final
        state and the gyro samples."""
        x = self.x
        gyro, j = [], 0
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            act = [p for p in pieces if p.start < b - 1e-12 and p.end > a + 1e-12]
            if act:
                u = np.concatenate([sum(p.force for p in act), sum(p.torque for p in act)])
            else:
                u = np.zeros(self.params.D.shape[1])
            n = max(1, int(np.ceil((b - a) / self.config.max_step_s - 1e-9)))
            x = rk4(f, a, x, u, self.params, (b - a) / n, n)
            while j < gyro_t.size and gyro_t[j] <= b + 1e-12:
                gyro.append(self.sensors.gyro(x))
                j += 1
        return x, gyro

    def _segments6(self, edges, pieces, gyro_t):
        """The same integration in one call of the compiled kernel (sim_plant/_plantcore.c, the
        numpy path's arithmetic to the last bit); the gyro samples are read from the segment ends."""
        p, K = self.params, len(edges) - 1
        x, X = self.x.copy(), np.empty((K, 13))
        wrench = np.array([np.concatenate([pc.force, pc.torque]) for pc in pieces], float).reshape(-1, 6)
        _plantcore.period6(x, np.array(edges, float), np.array([pc.start for pc in pieces], float),
                           np.array([pc.end for pc in pieces], float), wrench, float(p.mass), self._J,
                           self._fext, self._D, self._L, float(self.config.max_step_s), _FUSED, X)
        gyro, j = [], 0
        for k in range(K):
            b = edges[k + 1]
            while j < gyro_t.size and gyro_t[j] <= b + 1e-12:
                gyro.append(self.sensors.gyro(X[k]))
                j += 1
        return x, gyro

    def step(self, on_times) -> StepResult:
        """Advance one control period with per-thruster on-times [s].

        On-times must be finite and in [0, T]; they are clamped to the thrust
        window and quantised by the vehicle (``Vehicle.on_times`` semantics).
        """
        v = self.vehicle
        on = np.asarray(on_times, float)
        if on.shape != (v.n_thrusters,) or not np.all(np.isfinite(on)) or np.any(on < 0) or np.any(on > v.period):
            raise ValueError(f"on-times must be {v.n_thrusters} finite values in [0, {v.period}] s, got {on}")
        on = np.minimum(np.round(on / v.on_time_quantum) * v.on_time_quantum, v.window)
        t0 = self.t
        pieces = self.thrusters.pieces(t0, on)
        # Segment the period at every valve edge and gyro sample instant; the wrench is
        # constant in between.
        gyro_t = self.sensors.gyro_times(t0)
        edges = sorted({t0, t0 + v.period} | {p.start for p in pieces} | {p.end for p in pieces}
                       | set(gyro_t.tolist()))
        if v.dof == 6 and self.compiled:
            x, gyro = self._segments6(edges, pieces, gyro_t)
        else:
            x, gyro = self._segments(edges, pieces, gyro_t)
        self.x = x
        self.k += 1
        meas = self.sensors.measure(self.t, x, np.array(gyro), gyro_t)
        return StepResult(self.k - 1, self.t, meas, x.copy(), on)
