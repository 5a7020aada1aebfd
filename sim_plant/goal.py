"""The goal band of SPEC sect. 5, in the plant's state layout, shared by every room.

Completed (settled) means position error <= 0.05 m, attitude error <= 5 deg,
speed <= 0.005 m/s and rate <= 0.5 deg/s, held for at least 20 s. The flight
software and the MPC use the same band near the goal; the testbed's metrics
judge runs with it on the truth state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_plant.dynamics import attitude_error_deg


@dataclass(frozen=True)
class Tolerances:
    position_m: float = 0.05
    attitude_deg: float = 5.0
    speed_m_s: float = 0.005
    rate_deg_s: float = 0.5
    hold_s: float = 20.0


def errors(dof: int, x: np.ndarray, x_ref: np.ndarray) -> tuple[float, float, float, float]:
    """(position error [m], attitude error [deg], speed [m/s], rate [deg/s]) of one state."""
    if dof == 6:
        return (float(np.linalg.norm(x[0:3] - x_ref[0:3])), attitude_error_deg(x[6:10], x_ref[6:10]),
                float(np.linalg.norm(x[3:6] - x_ref[3:6])), float(np.degrees(np.linalg.norm(x[10:13]))))
    return (float(np.linalg.norm(x[0:2] - x_ref[0:2])), attitude_error_deg(x[4], x_ref[4]),
            float(np.linalg.norm(x[2:4] - x_ref[2:4])), float(np.degrees(abs(x[5]))))
