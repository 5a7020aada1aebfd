"""Failure-case coverage of a technique (SPEC sect. 5; thesis 6.1.3 and Table 6.3).

A failure case is a set of failed-off thrusters; it is *handled* when the
maneuver completes (SPEC 5). Coverage is reported over all combinations of a
size (12 singles, 66 doubles, 220 triples for 6DOF) for each maneuver, and per
symmetry class.

Symmetry classes. A signed permutation matrix P (a rotation, or with
``proper=False`` also a reflection, of the body axes) is a symmetry of the
vehicle when it maps the thruster set onto itself: force d -> P d, torque arm
t -> det(P) P t (an axial vector). Each such P permutes the thruster ids;
failure sets related by one of these permutations form one class. SPHERES has
12 rotation symmetries (24 with reflections), giving 7 double and 21 triple
classes (5 and 13 with reflections); the thesis's 42.8 % / 4.8 % for the
piecewise planner are 3/7 and 1/21 of the rotation classes (Table 6.3), so
rotations only is the default.

For the piecewise planner the *structural* test (two torques and one force
available, ``piecewise.capability``) decides without simulation whether it can
plan; the simulation decides whether the plan completes.
"""

from __future__ import annotations

import itertools

import numpy as np


def symmetry_permutations(vehicle, proper: bool = True) -> list[tuple[int, ...]]:
    """Thruster permutations (0-based images) induced by the vehicle's axis symmetries;
    ``proper``: rotations only (det P = +1), else reflections too."""
    d = vehicle.directions.shape[1]
    eff = np.hstack([vehicle.directions, vehicle.torques])
    perms = set()
    for order in itertools.permutations(range(d)):
        for signs in itertools.product((1.0, -1.0), repeat=d):
            P = np.zeros((d, d))
            P[range(d), order] = signs
            det = np.linalg.det(P)
            if proper and det < 0:
                continue
            T = P if d == 3 else np.array([[1.0]])  # planar torque is about z: only det flips it
            img = np.hstack([vehicle.directions @ P.T, det * vehicle.torques @ T.T])
            perm = []
            for row in img:
                j = np.flatnonzero(np.all(np.isclose(eff, row, atol=1e-9), axis=1))
                if j.size != 1:
                    break
                perm.append(int(j[0]))
            if len(perm) == vehicle.n_thrusters:
                perms.add(tuple(perm))
    return sorted(perms)


def failure_classes(vehicle, size: int, proper: bool = True) -> list[list[tuple[int, ...]]]:
    """All failure sets of ``size`` (1-based ids, sorted tuples) grouped into symmetry classes."""
    perms = symmetry_permutations(vehicle, proper)
    seen: set[tuple[int, ...]] = set()
    classes = []
    for combo in itertools.combinations(range(1, vehicle.n_thrusters + 1), size):
        if combo in seen:
            continue
        orbit = sorted({tuple(sorted(p[i - 1] + 1 for i in combo)) for p in perms})
        seen.update(orbit)
        classes.append(orbit)
    return classes
