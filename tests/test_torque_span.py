"""Which 6DOF failure sets leave a body torque direction with no thruster (issue 16, MPC coverage).

The remaining thrusters' torques (vehicle TOML, thesis Table 6.1: L = 0.0965 m [...]) can produce
every body torque with non-negative thrust iff they positively span R^3: rank 3 and some strictly
positive combination sums to zero (Farkas; an LP, w >= 1, V w = 0). Where they do not, one torque
direction is lost. The attitude stays controllable without it (thesis 3.3: the Lie bracket of the
rotations about the two other body axes turns the body about the lost one; e.g. with 1+8 failed, no
+y torque, roll and yaw sequences still reach every pitch), but only through such rotation sequences,
which the MPC's 20 s plans start and do not settle (measured: failure sets 1+8, 2+7, 3+10, 6+11, seed 0,
both maneuvers, noise and truth errors, 8 of 8 runs fail; 1+8 representative announced: 7 mm off, roll
and yaw swinging +-10-15 deg for 250 s, 9.5 deg off at 300 s). So these counts bound the coverage of a
controller that needs the torques spanned: doubles 60/66 = 90.9 %, triples 160/220 = 72.7 % (the thesis's
MPC figures over symmetry classes: 85.7 % and 71.4 %; issue 16 asks >= 95 % and >= 90 %).
"""

import itertools

import numpy as np
from scipy.optimize import linprog

from sim_plant.vehicle import load_vehicle


def _spans(V: np.ndarray) -> bool:
    """Columns of V (3, n) positively span R^3."""
    if np.linalg.matrix_rank(V) < V.shape[0]:
        return False
    n = V.shape[1]
    res = linprog(np.zeros(n), A_eq=V, b_eq=np.zeros(V.shape[0]), bounds=[(1.0, None)] * n, method="highs")
    return res.status == 0


def _lost(k: int) -> list[tuple[int, ...]]:
    T = load_vehicle("6dof").torques              # (12, 3) torque per newton [m]
    return [tuple(i + 1 for i in c) for c in itertools.combinations(range(12), k)
            if not _spans(np.delete(T, c, axis=0).T)]


def test_no_single_failure_loses_a_torque_direction():
    assert _lost(1) == []


def test_the_six_same_torque_pairs_are_the_doubles_that_lose_one():
    # each +-axis body torque comes from exactly two thrusters (Table 6.1): losing both loses it
    T = load_vehicle("6dof").torques
    same = sorted((i + 1, j + 1) for i, j in itertools.combinations(range(12), 2) if np.allclose(T[i], T[j]))
    assert _lost(2) == same == [(1, 8), (2, 7), (3, 10), (4, 9), (5, 12), (6, 11)]


def test_triples_that_lose_one_contain_such_a_pair():
    lost = _lost(3)
    pairs = set(_lost(2))
    assert len(lost) == 60                        # 6 disjoint pairs x 10 third thrusters
    assert all(any(p in pairs for p in itertools.combinations(c, 2)) for c in lost)


def test_over_symmetry_classes_the_lost_torque_sets_match_the_thesis_mpc_figures():
    """Over the symmetry classes the thesis counts (testbed.coverage.failure_classes), the sets that
    lose a torque direction are exactly one of the 7 double classes, leaving 6/7 = 85.7 %, the
    thesis's MPC doubles figure (Table 6.3), and 5 of the 21 triple classes, leaving 16/21 = 76.2 %
    against the thesis's 15/21 = 71.4 %. The classes are whole: a class either loses one or not."""
    from testbed.coverage import failure_classes

    v = load_vehicle("6dof")
    for size, n_classes, n_lost, thesis in [(2, 7, 1, 6), (3, 21, 5, 15)]:
        lost = set(_lost(size))
        classes = failure_classes(v, size)
        hit = [sum(tuple(sorted(c)) in lost for c in cl) for cl in classes]
        assert len(classes) == n_classes
        assert all(h in (0, len(cl)) for h, cl in zip(hit, classes, strict=True))
        assert sum(h > 0 for h in hit) == n_lost
        assert n_classes - n_lost >= thesis
