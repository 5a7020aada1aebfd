"""Link relay process: protocol's sim-time LinkEmulator between satellite and ground, phase-locked to the plant.

Frames are submitted at the sim time of their own signing timestamp (every
frame on this link is signed with sim time), so delays, losses and queueing
depend only on the seed and the frame sequence. Delivery happens only at
the plant's phase "cmd" k (Zenoh ``tfr/plant/clock``): every frame due at or
before (k + 1) T is forwarded, then ``tfr/sync/relay {k}`` is published.
The satellite acts at period boundaries, so this resolution loses nothing
it could observe. A frame that reaches the relay after its phase (a slow
ground reply, an operator's command) goes out at the next phase in lockstep,
so runs stay reproducible. In paced and real time a ground frame goes out as
soon as it arrives if it is due by the sim time already reached, (k + 1) T:
the satellite still applies it only at that boundary, so the link model is
unchanged, but an operator's command takes effect a period sooner (one
period, not two, from the click to the satellite's ack).

Outages, loss, jitter, duplication, reordering and the 18 kbps cap are the
emulator's (``protocol.link_emulator`` docstring). Statistics are published on
``tfr/link/stats`` every 10 periods and written to ``relay.json`` at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import select
import signal
import sys
from pathlib import Path

from protocol.bus import KEY_ALIVE, KEY_CLOCK, KEY_SYNC, open_zenoh, put_json
from protocol.link_emulator import Direction, LinkConfig, LinkEmulator, LinkRelay, Outage
from protocol.mavlink import MAVLINK_EPOCH_UNIX_S

KEY_LINK_STATS = "tfr/link/stats"


def link_config(d: dict | None) -> LinkConfig:
    """LinkConfig from a dict (scenario TOML / JSON); unknown keys are a ValueError."""
    d = dict(d or {})
    known = set(LinkConfig.__dataclass_fields__)
    bad = set(d) - known
    if bad:
        raise ValueError(f"unknown link settings {sorted(bad)}; known: {sorted(known)}")
    if "outages" in d:
        d["outages"] = tuple(Outage(*o) if not isinstance(o, dict) else Outage(**o) for o in d["outages"])
    return LinkConfig(**d)


def run(up: LinkConfig, down: LinkConfig, seed: int, period: float, connect: list[str], peer_b: int | None,
        out: Path | None, ready: Path | None, conn_a: str | None = None, conn_b: str | None = None,
        observer: str | None = None, epoch_offset: int = 0, far_a: str | None = None,
        far_b: str | None = None) -> int:
    emu = LinkEmulator(up, down, seed)
    # The ground reads only when its phase comes (after our sync): wait until its tty holds what we
    # wrote. The satellite reads as soon as bytes come: a short wait only.
    far = {Direction.UP: (far_b, 2.0), Direction.DOWN: (far_a, 0.003)}
    relay = LinkRelay(emu, peer_b=("127.0.0.1", peer_b) if peer_b else None, conn_a=conn_a, conn_b=conn_b,
                      observer=observer, epoch_offset=epoch_offset,
                      far_ends={d: v for d, v in far.items() if v[0]})
    if ready:
        tmp = ready.with_suffix(".tmp")
        tmp.write_text(json.dumps({"port_a": relay.ports[0], "port_b": relay.ports[1], "pid": os.getpid()}))
        tmp.replace(ready)
    z = open_zenoh(connect)
    q: queue.Queue = queue.Queue()

    def on_clock(sample):
        try:
            q.put(json.loads(sample.payload.to_bytes()))
        except ValueError:
            pass

    sub = z.declare_subscriber(KEY_CLOCK, on_clock)
    token = z.liveliness().declare_token(KEY_ALIVE.format(who="relay"))
    stats = {}
    lockstep = True
    try:
        while True:
            try:
                ev = q.get(timeout=1.0) if lockstep else q.get_nowait()
            except queue.Empty:
                if not lockstep and select.select([relay.side_b.fileno()], [], [], 0.01)[0]:
                    relay.pump()  # paced / real time: a ground frame goes down as it arrives (see above)
                continue
            if ev.get("phase") == "end":
                break
            if ev.get("phase") != "cmd":
                continue
            k = int(ev["k"])
            lockstep = ev.get("mode", "lockstep") == "lockstep"
            wait_s = 2.0 if lockstep else 0.25 * period
            if relay.side_a.stream:  # the satellite's period-k frames (its k + 1-th heartbeat) are in
                relay.wait_heartbeats(Direction.UP, k + 1, wait_s)
            if relay.side_b.stream and k >= 1 and relay.heartbeats[Direction.DOWN] >= k - 1:
                relay.wait_heartbeats(Direction.DOWN, k, wait_s)  # the ground's reply to phase k - 1
            relay.advance((k + 1) * period)
            put_json(z, KEY_SYNC.format(who="relay"), {"k": k})
            if k % 10 == 0:
                stats = {"k": k, **emu.summary(), "undeliverable": relay.undeliverable}
                put_json(z, KEY_LINK_STATS, stats)
    finally:
        stats = {**emu.summary(), "undeliverable": relay.undeliverable, "transport": relay.transport_stats()}
        if out:
            (out / "relay.json").write_text(json.dumps(stats, indent=1))
        token.undeclare()
        sub.undeclare()
        z.close()
        relay.close()
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tfr-hil relay", description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="{}", help='JSON {"up": {LinkConfig}, "down": {LinkConfig}}')
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--period", type=float, default=1.0, help="control period T [s]")
    ap.add_argument("--zenoh-connect", action="append", default=[], required=True)
    ap.add_argument("--peer-b", type=int, help="ground station UDP port (default: learned)")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--ready-file", type=Path)
    ap.add_argument("--conn-a", help="satellite side as a connection string (default UDP on 127.0.0.1)")
    ap.add_argument("--conn-b", help="ground side as a connection string (default UDP on 127.0.0.1)")
    ap.add_argument("--far-a", help="serial radio: the tty end the satellite opened (socat pair), for FIONREAD")
    ap.add_argument("--far-b", help="serial radio: the tty end the ground opened (socat pair), for FIONREAD")
    ap.add_argument("--observer", help="connection string that gets a copy of every delivered frame (MAVProxy)")
    ap.add_argument("--signing-epoch", type=float, default=None,
                    help="Unix time [s] of sim t = 0 in the signing timestamps (as the two ends)")
    a = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    try:
        cfg = json.loads(a.config)
        epoch = 0 if a.signing_epoch is None else round((a.signing_epoch - MAVLINK_EPOCH_UNIX_S) * 1e5)
        return run(link_config(cfg.get("up")), link_config(cfg.get("down")), a.seed, a.period, a.zenoh_connect,
                   a.peer_b, a.out, a.ready_file, a.conn_a, a.conn_b, a.observer, epoch,
                   a.far_a, a.far_b)
    except ValueError as e:
        print(f"tfr-hil relay: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
