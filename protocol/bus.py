"""The Zenoh bus of one run: its key expressions and a loopback-only session factory.

Zenoh carries telemetry, lockstep barriers and operator commands between the
Python processes (plant, relay, ground station, monitor, console); MAVLink and
CAN carry everything the satellite sees. SPEC sect. 7: no multicast scouting,
no gossip, explicit ``tcp/127.0.0.1:PORT`` endpoints only.
"""

from __future__ import annotations

import json

KEY_CLOCK = "tfr/plant/clock"
"""{"k", "t" [s], "phase": "tick" | "cmd" | "end", "mode"}: the sim clock."""
KEY_TRUTH = "tfr/plant/truth"
"""{"k", "t" [s], "x" (truth state after period k-1), "on_times" [s], "fault_mask"}."""
KEY_INJECT = "tfr/plant/inject"
"""Failure injection, in: {"thruster" (1-based), "mode", "start_time_s", "thrust_factor", ...}."""
KEY_EVENT = "tfr/plant/event"
"""Plant events, out: {"t", "type": "inject" | "watchdog" | "ground-absent" ...}."""
KEY_CONTROL = "tfr/plant/control"
"""Clock control, in: {"action": "pause" | "resume", "id"}; answered by a KEY_EVENT
{"type": "paused" | "resumed" | "control-rejected", "id"} at the next period boundary."""
KEY_CONSOLE_ACTION = "tfr/console/action"
"""Operator actions of the web console with their results, out (recorded in the run's timeline)."""
KEY_EVENT_DONE = "tfr/plant/event-done"
"""In: {"index"}: the orchestrator has executed scheduled event ``index`` the plant announced with an
event {"type": "scheduled", "index", "what", "at_s", "t"}; in lockstep the plant waits for it."""
KEY_SYNC = "tfr/sync/{who}"
"""Lockstep barrier: participant ``who`` finished its work of phase "cmd" k: {"k"}."""
KEY_ALIVE = "tfr/alive/{who}"
"""Liveliness token of a participant (relay, ground); the plant waits only for live ones."""
PARTICIPANTS = ("relay", "ground")


def zenoh_config(connect: list[str] | tuple[str, ...] = (), listen: list[str] | tuple[str, ...] = (),
                 mode: str | None = None):
    """Zenoh config as SPEC sect. 7 requires: no multicast scouting, no gossip,
    explicit loopback endpoints only (a non-loopback endpoint is a ValueError)."""
    import zenoh

    for ep in (*connect, *listen):
        if not ep.startswith("tcp/127.0.0.1:"):
            raise ValueError(f"Zenoh endpoint {ep!r} is not tcp/127.0.0.1:PORT (loopback only)")
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode or ("peer" if listen else "client")))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return c


def open_zenoh(connect=(), listen=(), mode: str | None = None):
    """Open a Zenoh session (caller closes it in ``finally``; undeclare subscribers first)."""
    import zenoh

    return zenoh.open(zenoh_config(connect, listen, mode))


def put_json(session, key: str, obj: dict) -> None:
    session.put(key, json.dumps(obj, allow_nan=True).encode())
