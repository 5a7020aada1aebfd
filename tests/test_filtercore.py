"""The compiled MEKF propagation (satellite_fw/gnc/_filtercore.c) against the numpy steps of
MEKF.propagate it stands for: the same attitude, covariance and estimator output to the last bit,
on a closed-loop-like stream of gyro samples (noise, bias, fixes, commanded firings)."""

import numpy as np

from satellite_fw.gnc.attitude_filter import MEKF
from satellite_fw.gnc.estimator import Estimator
from sim_plant.maneuvers import maneuver
from sim_plant.plant import Plant, PlantConfig
from sim_plant.vehicle import load_vehicle

V6 = load_vehicle("6dof")


def test_propagate_all_is_propagate_in_turn():
    rng = np.random.default_rng(7)
    a, b = (MEKF(1e-3, 1e-6, 0.02, 1e-3) for _ in range(2))
    q0, w0 = rng.standard_normal(4), rng.standard_normal(3) * 0.1
    for f in (a, b):
        f.start(q0, w0)
    W = rng.standard_normal((20, 3)) * 0.2
    W[5] = -W[4]  # with the bias estimate still 0, a zero rotation vector (the identity branch)
    a.propagate_all(W, 0.05)
    for w in W:
        b.propagate(w, 0.05)
    assert a.q.tobytes() == b.q.tobytes() and a.P.tobytes() == b.P.tobytes()
    assert a.w_prev.tobytes() == b.w_prev.tobytes()
    assert not np.allclose(a.P, np.diag(np.diag(a.P)))  # the covariance coupled attitude and bias


def test_estimator_output_is_bit_identical_in_a_noisy_tumble():
    x0, _ = maneuver(6, "representative")
    x0 = x0.copy()
    x0[10:13] = [0.2, -0.1, 0.3]
    plant = Plant(V6, x0, PlantConfig(seed=2, noise=True, truth_errors=True))
    ea, eb = Estimator(V6), Estimator(V6)
    eb.compiled = False
    mask = np.zeros(12, bool)
    rng = np.random.default_rng(3)
    on = None
    for _ in range(60):
        res = plant.step(np.where(rng.random(12) < 0.3, 0.1, 0.0) if on is not None else np.zeros(12))
        m = res.measurement
        xa = ea.step(on, mask, m.position, m.attitude, m.rate, m.gyro, m.fix)
        xb = eb.step(on, mask, m.position, m.attitude, m.rate, m.gyro, m.fix)
        assert xa.tobytes() == xb.tobytes()
        assert ea.att_kf.P.tobytes() == eb.att_kf.P.tobytes()
        on = res.on_times
    assert np.linalg.norm(ea.att_kf.b) > 0  # the bias estimate moved: the fixes were used
