"""Safe mode of the satellite after link loss (SPEC sect. 2 "Failsafe").

Documented behaviour:

* Entry: the link is lost (no valid signed ground frame for ``link_timeout_s``)
  *and* the schedule has run out (no accepted schedule covers the period, or
  the newest one is older than ``hold_periods``). Until then the satellite
  keeps flying the schedule it has (thesis 5.3).
* ``fallback`` (default): on-board PD (thesis eqs 4.9-4.14) with the
  failure-aware active-set allocator (thesis 4.2.2), holding the position
  and attitude estimated at entry, at rest.
  ``null``: all valves closed.
* Exit: as soon as ground frames are heard again the satellite commits null
  thrust for the next request window (so the ground's prediction is exact),
  sends the request, and switches back to MPC at k + c when the schedule
  arrives.

The C firmware ports the same PD + allocator (satellite_fw/gnc is the
reference implementation).
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from satellite_fw.gnc.allocation import ActiveSetAllocator
from satellite_fw.gnc.pd import PDController
from sim_plant.vehicle import Vehicle


class SafeKind(StrEnum):
    FALLBACK = "fallback"
    NULL = "null"


class SafeMode:
    """``on_times(k, x, failed)`` [s] per thruster while in safe mode."""

    def __init__(self, vehicle: Vehicle, kind: SafeKind = SafeKind.FALLBACK):
        self.v, self.kind = vehicle, SafeKind(kind)
        self._ctrl = None
        self._mask = None
        self.active = False

    def enter(self, x: np.ndarray, failed: np.ndarray) -> None:
        """Start holding the estimated pose ``x`` (velocities and rates zeroed)."""
        self.active = True
        hold = np.array(x, float)
        if self.v.dof == 6:
            hold[3:6], hold[10:13] = 0.0, 0.0
        else:
            hold[2:4], hold[5] = 0.0, 0.0
        self._hold = hold
        self._build(failed)

    def _build(self, failed: np.ndarray) -> None:
        self._mask = np.asarray(failed, bool).copy()
        if self.kind is SafeKind.NULL:
            self._ctrl = None
            return
        self._ctrl = PDController(self.v, ActiveSetAllocator(self.v, self._mask), self._hold, name="safe-pd")

    def exit(self) -> None:
        self.active = False

    def on_times(self, k: int, x: np.ndarray, failed: np.ndarray) -> np.ndarray:
        if self._ctrl is None:
            return np.zeros(self.v.n_thrusters)
        if not np.array_equal(failed, self._mask):
            self._build(failed)
        forces = np.asarray(self._ctrl.step(k, k * self.v.period, x), float)
        forces[np.asarray(failed, bool)] = 0.0
        return self.v.on_times(forces)
