"""The compiled 6DOF plant integration (sim_plant/_plantcore.c) against the numpy path it replaces
(sim_plant.dynamics.f and rk4, Plant._segments): the same trajectory and gyro samples to the last
bit, over random commands with failures mid-period, truth errors and noise."""

import numpy as np
import pytest

import sim_plant.plant as plant_mod
from sim_plant.maneuvers import maneuver
from sim_plant.plant import Plant, PlantConfig
from sim_plant.thrusters import ThrusterFailure
from sim_plant.vehicle import load_vehicle

V6 = load_vehicle("6dof")


def _pair(cfg: PlantConfig) -> tuple[Plant, Plant]:
    x0, _ = maneuver(6, "representative")
    x0 = x0.copy()
    x0[10:13] = [0.3, -0.2, 0.5]  # a tumbling start: every term of f is active
    pa, pb = Plant(V6, x0, cfg), Plant(V6, x0, cfg)
    pb.compiled = False
    for p in (pa, pb):
        p.inject(ThrusterFailure(9, start_time_s=12.3))
        p.inject(ThrusterFailure(2, mode="stuck-on", start_time_s=50.45))
    return pa, pb


@pytest.mark.parametrize("cfg", [PlantConfig(), PlantConfig(seed=3, noise=True, truth_errors=True)],
                         ids=["ideal", "noise+truth-errors"])
def test_compiled_plant_is_the_numpy_path_bit_for_bit(cfg):
    pa, pb = _pair(cfg)
    rng = np.random.default_rng(5)
    for _ in range(120):
        on = np.where(rng.random(12) < 0.4, rng.random(12) * V6.period, 0.0)
        ra, rb = pa.step(on), pb.step(on)
        assert ra.truth.tobytes() == rb.truth.tobytes()
        assert ra.measurement.gyro.tobytes() == rb.measurement.gyro.tobytes()
    assert np.linalg.norm(pa.x[10:13]) > 0.1  # still tumbling: the comparison covered the rate terms


def test_blas_probe_decides_the_rounding(monkeypatch):
    """The probed summation (fused or not) is the one that matches; the other one differs, so
    the probe is what makes the kernel exact, not luck."""
    monkeypatch.setattr(plant_mod, "_FUSED", plant_mod._FUSED ^ 3)
    pa, pb = _pair(PlantConfig())
    on = np.full(12, 0.1)
    for _ in range(10):
        pa.step(on)
        pb.step(on)
    assert pa.x.tobytes() != pb.x.tobytes()
    assert np.max(np.abs(pa.x - pb.x)) < 1e-10  # a rounding difference, not a different model
