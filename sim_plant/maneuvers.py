"""Representative maneuvers of SPEC sect. 5 (thesis 6.1 and 6.2)."""

from __future__ import annotations

import numpy as np

from sim_plant.dynamics import rest_state

MANEUVERS = ("representative", "reverse")


def maneuver(dof: int, name: str = "representative") -> tuple[np.ndarray, np.ndarray]:
    """(x0, x_ref) at rest. 6DOF: r [-0.3]*3 -> [0.3]*3 m, q = [0,0,0,1];
    3DOF: [0, 0] -> [0.3, 0.3] m, theta 0. "reverse" swaps the ends."""
    if name not in MANEUVERS:
        raise ValueError(f"unknown maneuver {name!r}: choose one of {MANEUVERS}")
    a, b = ([-0.3] * 3, [0.3] * 3) if dof == 6 else ([0.0, 0.0], [0.3, 0.3])
    if name == "reverse":
        a, b = b, a
    return rest_state(dof, a), rest_state(dof, b)
