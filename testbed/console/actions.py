"""Operator actions of the console: what each sends on the bus and which reply confirms it.

Every action is checked here before anything is sent (a bad value is a ValueError
naming it and what is allowed), goes out with a fresh ``id`` and is confirmed by the
reply that echoes that id:

=============  ==========================================  =====================================
action         sent                                        confirmed by
=============  ==========================================  =====================================
target         tfr/gs/cmd/target {"position"}               tfr/gs/event command "target"
inject         tfr/plant/inject {"thruster", "mode"}        tfr/plant/event inject | inject-rejected
failures       tfr/gs/cmd/failures {"failed": [ids]}        tfr/gs/event command "failures"
controller     tfr/gs/cmd/controller {"controller"}         tfr/gs/event command "controller"
safe           tfr/gs/cmd/controller {"controller": "safe"}  tfr/gs/event command "controller",
                                                           then the satellite's TFR_COMMAND_ACK
mpc            tfr/gs/cmd/controller {"controller": "mpc"}   the same, naming the MPC
pause, resume  tfr/plant/control {"action"}                 tfr/plant/event paused | resumed
=============  ==========================================  =====================================

A ground station that does not know a command answers "unknown command"; the
console reports that as *unsupported* ("not supported by this run"), never as done.
"safe" commands the satellite's safe mode (TFR_CONTROLLER_SELECT with TFR_CONTROLLER_SAFE,
protocol/tfr.xml): it stops executing ground schedules and flies its configured safe-mode
behaviour at once, confirmed by its ack; "mpc" hands control back to the ground MPC.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.bus import KEY_CONTROL, KEY_INJECT
from sim_plant.thrusters import FailureMode
from testbed.sim import CONTROLLERS as SIM_CONTROLLERS

KEY_GS_CMD = "tfr/gs/cmd/{what}"
"""The ground-station daemon's command keys (groundstation/daemon.py)."""
CONTROLLERS = tuple(sorted(SIM_CONTROLLERS))
"""Controller names offered for a switch: the `--controller` names of `tfr-hil sim`."""
N_THRUSTERS_MAX = 12


@dataclass(frozen=True)
class Outgoing:
    """One bus message of an action and the predicate over view records that confirms it."""

    key: str
    payload: dict
    confirms: object  # callable(record) -> bool
    followup: object = None
    """callable(record) -> bool: a second confirmation awaited after a "done" (the satellite's ack)."""


def _ids(v, what: str) -> list[int]:
    if not isinstance(v, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in v):
        raise ValueError(f"{what}: a list of thruster ids 1..{N_THRUSTERS_MAX} expected, got {v!r}")
    bad = [i for i in v if not 1 <= i <= N_THRUSTERS_MAX]
    if bad:
        raise ValueError(f"{what}: thruster ids must be 1..{N_THRUSTERS_MAX}, got {bad}")
    return sorted(set(v))


def _gs(what: str, payload: dict, aid: str) -> Outgoing:
    return Outgoing(KEY_GS_CMD.format(what=what), {**payload, "id": aid},
                    lambda r: r["key"] == "tfr/gs/event" and r.get("type") == "command" and r.get("id") == aid)


def _plant(payload: dict, types: tuple[str, ...], aid: str, key: str) -> Outgoing:
    return Outgoing(key, {**payload, "id": aid},
                    lambda r: r["key"] == "tfr/plant/event" and r.get("type") in types and r.get("id") == aid)


def _select(controller: str, aid: str) -> Outgoing:
    """The ground station commands the satellite (TFR_CONTROLLER_SELECT); its TFR_COMMAND_ACK comes
    back on tfr/gs/command naming the controller it now flies."""
    wire = controller.upper().replace("-", "_")
    out = _gs("controller", {"controller": controller}, aid)
    return Outgoing(out.key, out.payload, out.confirms,
                    lambda r: r["key"] == "tfr/gs/command" and r.get("controller") == wire)


def build(action: str, params: dict, aid: str) -> Outgoing:
    """The bus message of ``action`` with ``params`` (ValueError if either is not allowed)."""
    if not isinstance(params, dict):
        raise ValueError(f"parameters must be a JSON object, got {type(params).__name__}")
    if action == "target":
        pos = params.get("position")
        if (not isinstance(pos, list) or len(pos) not in (2, 3)
                or not all(isinstance(x, int | float) and math.isfinite(x) for x in pos)):
            raise ValueError(f"target: position must be 2 (3DOF) or 3 (6DOF) finite numbers [m], got {pos!r}")
        return _gs("target", {"position": [float(x) for x in pos]}, aid)
    if action == "inject":
        th = params.get("thruster")
        if not isinstance(th, int) or isinstance(th, bool) or not 1 <= th <= N_THRUSTERS_MAX:
            raise ValueError(f"inject: thruster must be an id 1..{N_THRUSTERS_MAX}, got {th!r}")
        mode = params.get("mode", FailureMode.STUCK_OFF.value)
        if mode not in [m.value for m in FailureMode]:
            raise ValueError(f"inject: mode must be one of {[m.value for m in FailureMode]}, got {mode!r}")
        return _plant({"thruster": th, "mode": mode}, ("inject", "inject-rejected"), aid, KEY_INJECT)
    if action == "failures":
        return _gs("failures", {"failed": _ids(params.get("failed"), "failures")}, aid)
    if action == "controller":
        c = params.get("controller")
        if c not in CONTROLLERS:
            raise ValueError(f"controller must be one of {list(CONTROLLERS)}, got {c!r}")
        return _select(c, aid)
    if action in ("safe", "mpc"):
        return _select(action, aid)
    if action in ("pause", "resume"):
        return _plant({"action": action}, ("paused", "resumed", "control-rejected"), aid, KEY_CONTROL)
    raise ValueError(f"unknown action {action!r}: one of {list(ACTIONS)}")


ACTIONS = ("target", "inject", "failures", "controller", "safe", "mpc", "pause", "resume")


def followup_verdict(reply: dict | None) -> tuple[str, str]:
    """(status, text) of the second confirmation (None: it did not come in time)."""
    if reply is None:
        return "unconfirmed", "ground station accepted it; no acknowledgement from the satellite in time"
    ok = reply.get("result") in ("ACCEPTED", "DUPLICATE")
    return ("done" if ok else "rejected"), (f"satellite: {reply.get('result')} controller {reply.get('controller')}"
                                            f" from period {reply.get('k_apply')}")


def verdict(reply: dict) -> tuple[str, str]:
    """(status, text) of a confirming reply: status "done", "rejected" or "unsupported"."""
    if reply["key"] == "tfr/gs/event":
        if reply.get("ok"):
            return "done", f"ground station applied '{reply.get('what')}'"
        err = str(reply.get("error", ""))
        if err.startswith("unknown command"):
            return "unsupported", f"not supported by this run (ground station: {err})"
        return "rejected", f"ground station refused: {err}"
    t = reply.get("type")
    if t == "inject":
        return "done", f"plant: thruster {reply.get('thruster')} {reply.get('mode')} from t = " \
                       f"{reply.get('start_time_s', 0):.0f} s"
    if t in ("paused", "resumed"):
        extra = " (already so)" if reply.get("unchanged") else ""
        return "done", f"plant clock {t} at t = {reply.get('t', 0):.0f} s{extra}"
    return "rejected", f"plant refused: {reply.get('reason', t)}"
