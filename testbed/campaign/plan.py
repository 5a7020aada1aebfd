"""What a campaign runs: settings, failure classes, the list of runs (SPEC sect. 5).

A failure case is a set of failed-off thrusters (1-based ids). Failure sets of
one size are grouped into rotation-symmetry classes by the colleague's
``testbed.coverage.failure_classes`` (6DOF: 12 rotations ->
1 single, 7 double, 21 triple classes over 12 / 66 / 220 combinations). A
campaign runs either one representative per class (the lexicographically
smallest member; the thesis's method) or every combination (``all``), on
each selected maneuver.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass
from functools import cache

from sim_plant.maneuvers import MANEUVERS

SIZES = (1, 2, 3)


@dataclass(frozen=True)
class CampaignSettings:
    """Everything that changes the outcome of one run, except the failure set, maneuver, seed and
    failure time (those are a run's own, ``RunSpec``).

    controller : a ``testbed.sim.CONTROLLERS`` key. vehicle : "6dof" | "3dof".
    duration_s : run length [s]. seed : the first plant RNG seed (a campaign of ``--seeds N``
    flies seed .. seed + N - 1). delay_periods : MPC processing delay [control periods].
    prediction : MPC delay compensation. mpc_variant : None (the controller's default) or an
    ``opts.extra["mpc_variant"]`` value. noise / truth_errors : the plant's sensor noise and
    truth errors (thrust, direction, inertia, table slope), drawn per seed. estimator : what the
    controller sees ("truth" | "kf", ``testbed.sim.SimOptions``). announce : the controller is told
    the failed set at the failure time (the oracle); False: only what the on-board FDI isolates
    reaches it (SPEC 6b; the CLI's default, ``--announce-failures`` gives the oracle). The API
    default True is what every campaign flew before the FDI existed (a ``campaign.json`` without
    the key is read as such).
    """

    controller: str = "mpc"
    vehicle: str = "6dof"
    duration_s: float = 300.0
    seed: int = 0
    delay_periods: int = 0
    prediction: bool = True
    mpc_variant: str | None = None
    noise: bool = False
    truth_errors: bool = False
    estimator: str = "truth"
    announce: bool = True

    def __post_init__(self):
        from testbed.sim import CONTROLLERS, ESTIMATORS

        if self.controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {self.controller!r}: choose one of {sorted(CONTROLLERS)}")
        if self.vehicle not in ("6dof", "3dof"):
            raise ValueError(f"unknown vehicle {self.vehicle!r}: choose 6dof or 3dof")
        object.__setattr__(self, "duration_s", float(self.duration_s))
        if not self.duration_s > 0:
            raise ValueError(f"duration must be > 0 s, got {self.duration_s}")
        if self.delay_periods < 0:
            raise ValueError(f"delay periods must be >= 0, got {self.delay_periods}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {self.estimator!r}: choose one of {ESTIMATORS}")

    def physics(self) -> dict:
        """The settings that must agree between all runs of one output directory (the seed
        is each run's own)."""
        d = asdict(self)
        d.pop("controller")
        d.pop("seed")
        return d

    def sim_options(self, failed: tuple[int, ...], maneuver: str, seed: int | None = None,
                    failure_time_s: float = 0.0):
        from testbed.sim import SimOptions

        extra = {"mpc_variant": self.mpc_variant} if self.mpc_variant else {}
        return SimOptions(vehicle=self.vehicle, controller=self.controller, failed=tuple(failed),
                          maneuver=maneuver, duration_s=self.duration_s, delay_periods=self.delay_periods,
                          prediction=self.prediction, seed=self.seed if seed is None else int(seed),
                          noise=self.noise, truth_errors=self.truth_errors, estimator=self.estimator,
                          failure_time_s=failure_time_s, announce=self.announce, extra=extra)


@dataclass(frozen=True)
class FailureClass:
    """One symmetry class: ``members`` sorted, ``members[0]`` is the representative."""

    size: int
    index: int
    members: tuple[tuple[int, ...], ...]

    @property
    def representative(self) -> tuple[int, ...]:
        return self.members[0]


@dataclass(frozen=True)
class RunSpec:
    """One run: a failure set on a maneuver at one seed and failure time [s], with its class
    (``representative``: it is the class's)."""

    controller: str
    failed: tuple[int, ...]
    maneuver: str
    size: int
    class_index: int
    representative: bool
    seed: int = 0
    failure_time_s: float = 0.0

    @property
    def key(self) -> tuple:
        return run_key(self.controller, self.failed, self.maneuver, self.seed, self.failure_time_s)


def run_key(controller: str, failed, maneuver: str, seed: int = 0, failure_time_s: float = 0.0) -> tuple:
    """Identity of a run inside one output directory (its other settings are the directory's)."""
    return (controller, tuple(int(i) for i in failed), maneuver, int(seed), float(failure_time_s))


def record_key(r: dict) -> tuple:
    """``run_key`` of a record (records written before seeds and failure times: seed 0, time 0)."""
    return run_key(r["controller"], r["failed"], r["maneuver"], r.get("seed") or 0, r.get("failure_time_s") or 0.0)


def parse_sizes(text: str) -> tuple[int, ...]:
    """"1,2,3" -> (1, 2, 3); only the thesis's sizes 1..3 (Table 6.3)."""
    try:
        sizes = tuple(sorted({int(s) for s in str(text).split(",") if s.strip()}))
    except ValueError:
        raise ValueError(f"--sizes takes comma-separated integers, got {text!r}") from None
    bad = [s for s in sizes if s not in SIZES]
    if not sizes or bad:
        raise ValueError(f"failure-set sizes must be among {SIZES} (thesis Table 6.3), got {text!r}")
    return sizes


def parse_maneuvers(text: str) -> tuple[str, ...]:
    """"representative,reverse" -> a tuple of known maneuver names (order kept, no repeats)."""
    names = tuple(dict.fromkeys(s.strip() for s in str(text).split(",") if s.strip()))
    bad = [n for n in names if n not in MANEUVERS]
    if not names or bad:
        raise ValueError(f"--maneuvers takes a comma-separated subset of {MANEUVERS}, got {text!r}")
    return names


@cache
def _vehicle(name: str):
    from sim_plant.vehicle import load_vehicle

    return load_vehicle(name)


@cache
def classes(vehicle: str, size: int) -> tuple[FailureClass, ...]:
    """The rotation-symmetry classes of failure sets of ``size`` (via control.coverage)."""
    from testbed.coverage import failure_classes

    return tuple(FailureClass(size, i, tuple(orbit))
                 for i, orbit in enumerate(failure_classes(_vehicle(vehicle), size)))


def combinations(vehicle: str, size: int) -> list[tuple[int, ...]]:
    """Every failure set of ``size`` (1-based ids, sorted)."""
    return list(itertools.combinations(range(1, _vehicle(vehicle).n_thrusters + 1), size))


def class_of(vehicle: str, size: int) -> dict[tuple[int, ...], FailureClass]:
    """Failure set -> its class."""
    return {m: c for c in classes(vehicle, size) for m in c.members}


def build_plan(settings: CampaignSettings, sizes, maneuvers, all_combinations: bool = False,
               seeds: int = 1, failure_times=(0.0,)) -> list[RunSpec]:
    """The runs of a campaign: sizes x (class representatives | all combinations) x maneuvers
    x seeds (settings.seed .. settings.seed + seeds - 1) x failure times [s]."""
    if seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {seeds}")
    specs = []
    for size in sizes:
        for c in classes(settings.vehicle, size):
            for failed in (c.members if all_combinations else (c.representative,)):
                for man in maneuvers:
                    for seed in range(settings.seed, settings.seed + seeds):
                        for tf in failure_times:
                            specs.append(RunSpec(settings.controller, failed, man, size, c.index,
                                                 failed == c.representative, seed, float(tf)))
    return specs


def parse_failure_times(text: str, duration_s: float) -> tuple[float, ...]:
    """"0,10,30" -> (0.0, 10.0, 30.0): failure injection times [s], each in [0, duration)."""
    try:
        times = tuple(dict.fromkeys(float(s) for s in str(text).split(",") if s.strip()))
    except ValueError:
        raise ValueError(f"--failure-times takes comma-separated seconds, e.g. 0,10,30; got {text!r}") from None
    bad = [t for t in times if not (t == t and 0.0 <= t < duration_s)]
    if not times or bad:
        raise ValueError(f"--failure-times must lie in [0, {duration_s:g}) s (the run length), got {text!r}")
    return times
