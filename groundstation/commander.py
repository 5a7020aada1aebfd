"""Ground commands to the satellite: target state, controller selection, known failure mask.

The ground flies the on-board controllers (PD with an allocator, the piecewise planner) by command
(protocol/tfr.xml: TFR_TARGET_STATE, TFR_CONTROLLER_SELECT, TFR_FAILURE_MASK; the satellite applies
each at its next period boundary and answers TFR_COMMAND_ACK). ``select(name, k)`` queues the mask,
the target and the selection in that order (the satellite judges them in arrival order, so the mask
is known before the controller is built). Command ids are 16 (k + 1) + n, n = 0..15 within period k:
strictly increasing, and still so after a ground-station restart (the satellite refuses older ids as
STALE). Commands not acked are sent again every ``resend_periods`` periods (a lossy link); a refusal
is final (reported, not retried).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from protocol.mavlink import dialect
from protocol.messages import CommandResult, Controller

STATE_LEN = 13


def controller_by_name(name: str) -> Controller:
    """TFR_CONTROLLER of a CLI name ("mpc", "pd-mix", ..., "piecewise"); ValueError if unknown."""
    try:
        return Controller[name.upper().replace("-", "_")]
    except KeyError:
        names = [c.name.lower().replace("_", "-") for c in Controller]
        raise ValueError(f"unknown controller {name!r}: choose one of {names}") from None


@dataclass
class Pending:
    msg: object
    last_sent_k: int


@dataclass
class CommandSender:
    """wire_vehicle : TFR_VEHICLE value. Every method returns the messages to send now."""

    wire_vehicle: int
    resend_periods: int = 3
    pending: dict[int, Pending] = field(default_factory=dict)
    verdicts: dict[str, int] = field(default_factory=dict)
    _k: int = -1
    _n: int = 0

    def _id(self, k: int) -> int:
        if k != self._k:
            self._k, self._n = k, 0
        if self._n > 15:
            raise ValueError(f"more than 16 commands in period {k}")
        self._n += 1
        return 16 * (k + 1) + self._n - 1

    def _queue(self, msg, k: int) -> object:
        self.pending[msg.command_id] = Pending(msg, k)
        return msg

    def target(self, x_goal, x_start, k: int, t: float):
        def pad(x):
            x = [float(v) for v in np.asarray(x, float)]
            return x + [float("nan")] * (STATE_LEN - len(x))

        m = dialect().MAVLink_tfr_target_state_message(round(t * 1e6), self._id(k), pad(x_goal), pad(x_start),
                                                       self.wire_vehicle)
        return self._queue(m, k)

    def mask(self, mask_bits: int, k: int, t: float):
        return self._queue(dialect().MAVLink_tfr_failure_mask_message(round(t * 1e6), self._id(k), int(mask_bits),
                                                                      self.wire_vehicle), k)

    def controller(self, name: str, k: int, t: float):
        c = controller_by_name(name)
        return self._queue(dialect().MAVLink_tfr_controller_select_message(round(t * 1e6), self._id(k), int(c),
                                                                           self.wire_vehicle), k)

    def select(self, name: str, x_goal, x_start, mask_bits: int, k: int, t: float) -> list:
        """Mask, target and selection for controller ``name`` (a TFR_CONTROLLER name, "pd-mix" style)."""
        controller_by_name(name)  # ValueError before anything is queued
        return [self.mask(mask_bits, k, t), self.target(x_goal, x_start, k, t), self.controller(name, k, t)]

    def resend(self, k: int) -> list:
        out = []
        for p in self.pending.values():
            if k - p.last_sent_k >= self.resend_periods:
                p.last_sent_k = k
                out.append(p.msg)
        return out

    def on_ack(self, m) -> dict:
        """A TFR_COMMAND_ACK: the command is settled (accepted, duplicate or refused); returns a report."""
        res = CommandResult(int(m.result))
        self.verdicts[res.name] = self.verdicts.get(res.name, 0) + 1
        self.pending.pop(int(m.command_id), None)
        return {"command_id": int(m.command_id), "command": int(m.command), "k_apply": int(m.k_apply),
                "result": res.name, "detail": int(m.detail), "controller": Controller(int(m.controller)).name,
                "failure_mask": int(m.failure_mask)}
