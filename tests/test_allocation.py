"""Allocators behind one interface (thesis 4.2): mixing, redistributed pseudoinverse, active set (issue 4).

Reference: scipy.optimize.lsq_linear (bounded least squares) run in the test. The
weighted problem min (Bu - w)^T W (Bu - w) has a unique optimal *wrench* B u
(strictly convex in B u) but not a unique u (opposite thrusters cancel), so the
comparison is on the allocated wrench and the cost.
"""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from satellite_fw.gnc.active_set import QPStatus, solve_bounded_lsq
from satellite_fw.gnc.allocation import (
    ALLOCATORS,
    TUNED_WEIGHTS_6DOF,
    ActiveSetAllocator,
    MixingAllocator,
    RedistributedPinvAllocator,
)
from sim_plant.vehicle import load_vehicle

V6 = load_vehicle("6dof")
V3 = load_vehicle("3dof")
MASKS = {"none": [], "t9": [9], "t3+t9": [3, 9], "t1+t2+t9": [1, 2, 9]}


def _attainable(v, mask, rng, n):
    """Wrenches B u of random admissible thruster forces (uniform and corner draws)."""
    out = []
    for k in range(n):
        u = rng.uniform(0, v.u_pair_max, v.n_thrusters) if k % 2 else rng.choice([0.0, v.u_pair_max],
                                                                                   v.n_thrusters)
        u[mask] = 0.0
        out.append(v.B_thrusters() @ u)
    return out


@pytest.mark.parametrize("cls", [RedistributedPinvAllocator, ActiveSetAllocator], ids=["pinv", "active-set"])
@pytest.mark.parametrize("failed", list(MASKS.values()), ids=list(MASKS))
def test_attainable_wrench_is_reproduced(cls, failed):
    mask = V6.mask(failed)
    alloc = cls(V6, mask)
    for w in _attainable(V6, mask, np.random.default_rng(4), 200):
        a = alloc.allocate(w)
        np.testing.assert_allclose(a.achieved, w, atol=1e-10)
        assert np.all(a.forces >= 0) and np.all(a.forces <= V6.u_pair_max)
        assert np.all(a.forces[mask] == 0.0)


def test_pinv_terminates_within_m_passes():
    """Thesis 4.2.1: at most m passes (each fixes one more thruster), here on far-out wrenches."""
    alloc = RedistributedPinvAllocator(V6, V6.mask([9]))
    rng = np.random.default_rng(5)
    for _ in range(300):
        a = alloc.allocate(rng.normal(size=6) * 0.2)
        assert a.iterations <= V6.n_thrusters
        assert np.all(a.forces >= 0) and np.all(a.forces <= V6.u_pair_max) and a.forces[8] == 0.0


@pytest.mark.parametrize("weights", [None, TUNED_WEIGHTS_6DOF], ids=["W=I", "W=tuned"])
@pytest.mark.parametrize("failed", list(MASKS.values()), ids=list(MASKS))
def test_active_set_matches_lsq_linear(weights, failed):
    """Eq. 4.20 on random wrenches, inside and far outside the attainable set."""
    mask = V6.mask(failed)
    alloc = ActiveSetAllocator(V6, mask, weights=weights)
    sw = np.sqrt(alloc.weights)
    B = V6.B_thrusters()[:, ~mask]
    rng = np.random.default_rng(6)
    for k in range(150):
        w = rng.normal(size=6) * np.r_[0.03, 0.03, 0.03, 0.003, 0.003, 0.003] * (0.3, 1.0, 5.0)[k % 3]
        ref = lsq_linear(sw[:, None] * B, sw * w, bounds=(0.0, V6.u_pair_max), method="bvls", tol=1e-15)
        a = alloc.allocate(w)
        np.testing.assert_allclose(a.achieved, B @ ref.x, atol=1e-8, rtol=0)
        cost = np.sum((sw * (a.achieved - w)) ** 2)
        assert cost <= np.sum((sw * (B @ ref.x - w)) ** 2) + 1e-14
        assert np.all(a.forces[mask] == 0.0) and alloc.last_status is QPStatus.OPTIMAL


def test_failed_thruster_gets_exactly_zero_from_every_allocator():
    """Thruster 9 is the one that would make -y force / -z torque (Table 6.1)."""
    w = np.array([0.0, -0.03, 0.0, 0.0, 0.0, -0.002])
    for cls in ALLOCATORS.values():
        a = cls(V6, V6.mask([9])).allocate(w)
        assert a.forces[8] == 0.0, cls.name
        assert np.all((a.forces >= 0) & (a.forces <= V6.u_pair_max)), cls.name


def test_mixing_is_failure_unaware_but_respects_mask_and_bounds():
    a = MixingAllocator(V6, V6.mask([9])).allocate(np.array([0.0, -1.0, 0.0, 0.0, 0.0, 0.0]))
    assert a.forces[8] == 0.0 and a.forces[9] == pytest.approx(V6.u_pair_max)
    assert a.achieved[5] == pytest.approx(V6.u_pair_max * 0.0965)  # the lost partner leaves a +z torque


def test_3dof_active_set_reproduces_attainable_wrench():
    mask = V3.mask([5])
    alloc = ActiveSetAllocator(V3, mask)
    for w in _attainable(V3, mask, np.random.default_rng(7), 50):
        np.testing.assert_allclose(alloc.allocate(w).achieved, w, atol=1e-10)


def test_solver_on_a_small_known_problem():
    """min (x1 - 2)^2 + (x2 + 1)^2, 0 <= x <= 1 -> x = (1, 0), both bounds active."""
    r = solve_bounded_lsq(np.eye(2), np.array([2.0, -1.0]), np.zeros(2), np.ones(2), eps=0.0)
    np.testing.assert_allclose(r.x, [1.0, 0.0])
    assert r.status is QPStatus.OPTIMAL and list(r.active) == [1, -1]


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="wrench must be 6 finite values"):
        ActiveSetAllocator(V6).allocate(np.zeros(5))
    with pytest.raises(ValueError, match="wrench must be 6 finite values"):
        RedistributedPinvAllocator(V6).allocate(np.array([np.nan, 0, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="failure mask must have 12 entries"):
        MixingAllocator(V6, np.zeros(6, bool))
    with pytest.raises(ValueError, match="weights must be 6 positive values"):
        ActiveSetAllocator(V6, weights=(1, 1, 1, 1, 1, 0))
    with pytest.raises(ValueError, match="u_max must be > 0 N"):
        ActiveSetAllocator(V6, umax=0.0)
    with pytest.raises(ValueError, match="lo <= hi"):
        solve_bounded_lsq(np.eye(2), np.zeros(2), np.ones(2), np.zeros(2))
    with pytest.raises(ValueError, match="shapes"):
        solve_bounded_lsq(np.eye(2), np.zeros(3), np.zeros(2), np.ones(2))
