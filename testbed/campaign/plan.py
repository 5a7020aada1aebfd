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
    """Everything that changes the outcome of one run, except the failure set and maneuver.

    controller : a ``testbed.sim.CONTROLLERS`` key. vehicle : "6dof" | "3dof".
    duration_s : run length [s]. seed : plant RNG seed. delay_periods : MPC processing
    delay [control periods]. prediction : MPC delay compensation. mpc_variant : None
    (the controller's default) or an ``opts.extra["mpc_variant"]`` value.
    """

    controller: str = "mpc"
    vehicle: str = "6dof"
    duration_s: float = 300.0
    seed: int = 0
    delay_periods: int = 0
    prediction: bool = True
    mpc_variant: str | None = None

    def __post_init__(self):
        from testbed.sim import CONTROLLERS

        if self.controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {self.controller!r}: choose one of {sorted(CONTROLLERS)}")
        if self.vehicle not in ("6dof", "3dof"):
            raise ValueError(f"unknown vehicle {self.vehicle!r}: choose 6dof or 3dof")
        object.__setattr__(self, "duration_s", float(self.duration_s))
        if not self.duration_s > 0:
            raise ValueError(f"duration must be > 0 s, got {self.duration_s}")
        if self.delay_periods < 0:
            raise ValueError(f"delay periods must be >= 0, got {self.delay_periods}")

    def physics(self) -> dict:
        """The settings that must agree between all runs of one output directory."""
        d = asdict(self)
        d.pop("controller")
        return d

    def sim_options(self, failed: tuple[int, ...], maneuver: str):
        from testbed.sim import SimOptions

        extra = {"mpc_variant": self.mpc_variant} if self.mpc_variant else {}
        return SimOptions(vehicle=self.vehicle, controller=self.controller, failed=tuple(failed),
                          maneuver=maneuver, duration_s=self.duration_s, delay_periods=self.delay_periods,
                          prediction=self.prediction, seed=self.seed, extra=extra)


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
    """One run: a failure set on a maneuver, with its class (``representative``: it is the class's)."""

    controller: str
    failed: tuple[int, ...]
    maneuver: str
    size: int
    class_index: int
    representative: bool

    @property
    def key(self) -> tuple:
        return run_key(self.controller, self.failed, self.maneuver)


def run_key(controller: str, failed, maneuver: str) -> tuple:
    """Identity of a run inside one output directory (its settings are the directory's)."""
    return (controller, tuple(int(i) for i in failed), maneuver)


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


def build_plan(settings: CampaignSettings, sizes, maneuvers, all_combinations: bool = False) -> list[RunSpec]:
    """The runs of a campaign: sizes x (class representatives | all combinations) x maneuvers."""
    specs = []
    for size in sizes:
        for c in classes(settings.vehicle, size):
            for failed in (c.members if all_combinations else (c.representative,)):
                for man in maneuvers:
                    specs.append(RunSpec(settings.controller, failed, man, size, c.index,
                                         failed == c.representative))
    return specs
