"""Ground commands of the satellite (the Python twin of satellite_fw/src/commands.c).

TFR_TARGET_STATE, TFR_CONTROLLER_SELECT and TFR_FAILURE_MASK are judged in arrival order at the
period boundary (SatelliteLoop.step) and answered with TFR_COMMAND_ACK. Checks, in this order:
vehicle (WRONG_VEHICLE); command id against the last applied one (DUPLICATE if equal, STALE if older);
then the content: target entries finite (NAN), inside the workspace (OUT_OF_RANGE: |r| <= 10 m,
|v| <= 1 m/s, |w| <= 1 rad/s, 3DOF |theta| <= pi), 6DOF quaternions of unit norm within 1e-6
(BAD_QUATERNION); controller a TFR_CONTROLLER value (UNKNOWN_CONTROLLER), on-board ones only after a
target (NO_TARGET; TFR_CONTROLLER_SAFE needs none); mask bits below n_thrusters (BAD_MASK); and
the controller must build for the resulting controller / mask / target (piecewise: NOT_PLANNABLE).
A refused command changes nothing; an accepted one rebuilds the on-board controller from scratch
(fresh PD loops, a new plan).

The known failure mask is the operator's mask (the last accepted TFR_FAILURE_MASK) OR the failures
the satellite detected itself.
"""

from __future__ import annotations

import math

import numpy as np

from protocol.messages import CommandResult, Controller, controller_name
from satellite_fw.emulated.schedule import bits_mask, mask_bits
from satellite_fw.gnc.registry import onboard
from sim_plant.vehicle import Vehicle

LIMIT_POS_M, LIMIT_VEL_M_S, LIMIT_RATE_RAD_S, QUAT_TOL = 10.0, 1.0, 1.0, 1e-6


def _check_state(v: Vehicle, x, offset: int) -> tuple[CommandResult, int] | None:
    """NAN / OUT_OF_RANGE with detail offset + index + 1, or None if x is a usable state."""
    nf = 3 if v.dof == 6 else 2
    rate = range(10, 13) if v.dof == 6 else range(5, 6)
    for i in range(v.nx):
        if not math.isfinite(x[i]):
            return CommandResult.NAN, offset + i + 1
    for i in range(v.nx):
        lim = (LIMIT_POS_M if i < nf else LIMIT_VEL_M_S if i < 2 * nf else LIMIT_RATE_RAD_S if i in rate
               else (math.pi if v.dof == 3 else math.inf))
        if abs(x[i]) > lim:
            return CommandResult.OUT_OF_RANGE, offset + i + 1
    return None


class Commands:
    """Command state: last applied id, operator mask, target, selected controller and its instance."""

    def __init__(self, vehicle: Vehicle, wire_vehicle: int):
        self.v, self.wire = vehicle, int(wire_vehicle)
        self.last_id = 0
        self.op_mask = np.zeros(vehicle.n_thrusters, bool)
        self.x_goal: np.ndarray | None = None
        self.x_start: np.ndarray | None = None
        self.controller = Controller.MPC
        self.ctrl = None  # the on-board controller object (None for the MPC)

    @property
    def onboard(self) -> bool:
        """An on-board flight controller (PD or piecewise) flies."""
        return self.controller not in (Controller.MPC, Controller.SAFE)

    @property
    def mpc(self) -> bool:
        """The ground MPC flies: schedules are committed and requested."""
        return self.controller == Controller.MPC

    @property
    def safe(self) -> bool:
        """Commanded safe mode (TFR_CONTROLLER_SAFE)."""
        return self.controller == Controller.SAFE

    def known(self, detected: np.ndarray) -> np.ndarray:
        return detected | self.op_mask

    def _build(self, controller, mask, x_start, x_goal):
        """The controller instance, or raise ValueError (the planner cannot plan)."""
        if controller in (Controller.MPC, Controller.SAFE):
            return None
        return onboard(controller_name(controller), self.v, mask, x_start, x_goal)

    def rebuild(self, detected: np.ndarray) -> bool:
        """After a detected failure: rebuild for the new mask; False (and back to the MPC) if impossible."""
        try:
            self.ctrl = self._build(self.controller, self.known(detected), self.x_start, self.x_goal)
            return True
        except ValueError:
            self.controller, self.ctrl = Controller.MPC, None
            return False

    def handle(self, msg, detected: np.ndarray) -> tuple[CommandResult, int]:
        """Judge one command message; apply it if valid. Returns (result, detail)."""
        if int(msg.vehicle) != self.wire:
            return CommandResult.WRONG_VEHICLE, 0
        if msg.command_id == self.last_id:
            return CommandResult.DUPLICATE, 0
        if msg.command_id < self.last_id:
            return CommandResult.STALE, 0
        ctrl, mask, x_start, x_goal = self.controller, self.op_mask, self.x_start, self.x_goal
        kind = msg.get_type()
        if kind == "TFR_TARGET_STATE":
            xg, xs = (np.array(a[: self.v.nx], float) for a in (msg.x_goal, msg.x_start))
            for x, off, q in ((xg, 0, 1), (xs, 13, 2)):
                bad = _check_state(self.v, x, off)
                if bad is not None:
                    return bad
                if self.v.dof == 6 and abs(math.sqrt(float(x[6:10] @ x[6:10])) - 1.0) > QUAT_TOL:
                    return CommandResult.BAD_QUATERNION, q
            x_goal, x_start = xg, xs
        elif kind == "TFR_CONTROLLER_SELECT":
            if msg.controller not in {int(c) for c in Controller}:
                return CommandResult.UNKNOWN_CONTROLLER, int(msg.controller)
            ctrl = Controller(msg.controller)
            if ctrl not in (Controller.MPC, Controller.SAFE) and x_goal is None:
                return CommandResult.NO_TARGET, 0
        else:  # TFR_FAILURE_MASK
            high = int(msg.failure_mask) >> self.v.n_thrusters
            if high:
                return CommandResult.BAD_MASK, self.v.n_thrusters + (high & -high).bit_length()
            mask = bits_mask(int(msg.failure_mask), self.v.n_thrusters)
        try:
            inst = self._build(ctrl, detected | mask, x_start, x_goal)
        except ValueError:
            return CommandResult.NOT_PLANNABLE, 0
        self.controller, self.op_mask, self.x_start, self.x_goal, self.ctrl = ctrl, mask, x_start, x_goal, inst
        self.last_id = int(msg.command_id)
        return CommandResult.ACCEPTED, 0

    def ack(self, msg, result: CommandResult, detail: int, k: int, t: float, detected: np.ndarray):
        from protocol.mavlink import dialect

        return dialect().MAVLink_tfr_command_ack_message(
            round(t * 1e6), int(msg.command_id), int(msg.get_msgId()), k, mask_bits(self.known(detected)),
            int(result), int(detail), int(self.controller))
