"""Radio link emulator in SIMULATION time: latency, jitter, loss, duplication, reordering,
bandwidth cap with a queue, outages; seeded; per-direction settings and counters.

Model of one direction, for a frame of B bytes submitted at sim time t [s]::

    backlog(t)  = bytes submitted earlier whose transmission ends after t
    drop        if backlog(t) + B > queue_bytes                       (tail drop, "dropped_queue")
    tx_start    = max(t, end of the previous transmission)            (one frame on the air at a time)
    tx_end      = tx_start + 8 (B + overhead_bytes) / bandwidth_bps   (serialisation)
    lost        if [tx_start, tx_end] overlaps an outage ("lost_outage"), else with probability loss
    t_deliver   = tx_end + max(0, latency_s + jitter_s * N(0, 1))
                  + reorder_delay_s with probability reorder (the frame is overtaken)
                  otherwise, if in_order, max(t_deliver, previous in-order delivery)
    duplicate   with probability duplicate, a copy at t_deliver + duplicate_delay_s

Every frame draws the same five random numbers from its direction's generator
(seeded from (seed, direction)), so results depend only on the seed and the
sequence of (direction, bytes, t_sim) calls, never on wall-clock pacing.

API: ``submit(direction, data, t_sim)``, ``deliverable(t_sim)`` (pop frames due at or
before t_sim), ``next_delivery_time()``, ``counters[direction]``. :class:`LinkRelay`
puts an emulator between two UDP endpoints; ``python -m protocol.link_emulator``
runs it as a process (see ``--help``).
"""

from __future__ import annotations

import argparse
import enum
import fcntl
import heapq
import json
import math
import os
import select
import socket
import struct
import sys
import termios
import time
from collections import deque
from dataclasses import asdict, dataclass, field

import numpy as np

LOCALHOST = "127.0.0.1"
SPHERES_RADIO_BPS = 18_000.0
"""SPHERES satellite-to-laptop radio rate [bit/s] (thesis 1.2)."""


class Direction(enum.StrEnum):
    UP = "up"  # satellite -> ground (relay side A -> side B)
    DOWN = "down"  # ground -> satellite (side B -> side A)


@dataclass(frozen=True)
class Outage:
    """Link down from start_s to end_s [s sim time]."""

    start_s: float
    end_s: float


@dataclass(frozen=True)
class LinkConfig:
    """Settings of one direction. Times in seconds of sim time, rates in bit/s."""

    latency_s: float = 0.02
    """Mean one-way delay after transmission [s]."""
    jitter_s: float = 0.0
    """Standard deviation of the Gaussian delay jitter [s] (total delay truncated at 0)."""
    loss: float = 0.0
    """Probability that a transmitted frame is lost, 0..1."""
    duplicate: float = 0.0
    """Probability that a delivered frame arrives twice, 0..1."""
    duplicate_delay_s: float = 0.001
    reorder: float = 0.0
    """Probability that a frame is held back by reorder_delay_s and overtaken, 0..1."""
    reorder_delay_s: float = 0.05
    bandwidth_bps: float = SPHERES_RADIO_BPS
    """Channel rate [bit/s]; math.inf for no cap."""
    overhead_bytes: int = 0
    """Radio framing bytes added to every frame for the bandwidth budget."""
    queue_bytes: int = 4096
    """Transmit queue capacity [bytes]; a frame that does not fit is dropped."""
    in_order: bool = True
    """Keep delivery order (jitter never reorders); only ``reorder`` reorders."""
    outages: tuple[Outage, ...] = ()

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {getattr(self, name)}")
        if self.latency_s < 0 or self.jitter_s < 0 or self.bandwidth_bps <= 0 or self.queue_bytes <= 0:
            raise ValueError("latency_s, jitter_s >= 0 and bandwidth_bps, queue_bytes > 0 required")
        for o in self.outages:
            if not o.end_s >= o.start_s:
                raise ValueError(f"outage ends before it starts: {o}")


@dataclass
class LinkCounters:
    """Frame counts of one direction (``sent`` = put on the air)."""

    submitted: int = 0
    sent: int = 0
    dropped_queue: int = 0
    lost_random: int = 0
    lost_outage: int = 0
    duplicated: int = 0
    reordered: int = 0
    delivered: int = 0
    bytes_submitted: int = 0
    bytes_delivered: int = 0
    max_backlog_bytes: int = 0

    @property
    def lost(self) -> int:
        return self.dropped_queue + self.lost_random + self.lost_outage

    def as_dict(self) -> dict[str, int]:
        return {**asdict(self), "lost": self.lost}


@dataclass(frozen=True, order=True)
class Delivery:
    t_deliver: float
    seq: int
    direction: Direction = field(compare=False)
    data: bytes = field(compare=False)
    t_submit: float = field(compare=False)


class _Channel:
    def __init__(self, cfg: LinkConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.free_at = -math.inf
        self.inflight: deque[tuple[float, int]] = deque()  # (tx_end, bytes) not yet off the queue
        self.backlog = 0
        self.last_in_order = -math.inf
        self.last_t = -math.inf
        self.counters = LinkCounters()


class LinkEmulator:
    """Both directions of the link; see the module docstring for the model."""

    def __init__(self, up: LinkConfig | None = None, down: LinkConfig | None = None, seed: int = 0) -> None:
        self.channels = {
            d: _Channel(cfg or LinkConfig(), np.random.default_rng([seed, i]))
            for i, (d, cfg) in enumerate(((Direction.UP, up), (Direction.DOWN, down)))
        }
        self._heap: list[Delivery] = []
        self._seq = 0
        self.now = 0.0

    @property
    def counters(self) -> dict[Direction, LinkCounters]:
        return {d: c.counters for d, c in self.channels.items()}

    def submit(self, direction: Direction | str, data: bytes, t_sim: float) -> None:
        """Hand a frame to the radio at sim time t_sim [s] (non-decreasing per direction)."""
        ch = self.channels[Direction(direction)]
        cfg, c = ch.cfg, ch.counters
        if not math.isfinite(t_sim) or t_sim < ch.last_t - 1e-12:
            raise ValueError(f"sim time must be finite and non-decreasing per direction: {t_sim} < {ch.last_t}")
        ch.last_t = t_sim
        u_loss, u_dup, u_reo = ch.rng.random(3)
        z_main, z_dup = ch.rng.standard_normal(2)
        nbytes = len(data)
        c.submitted += 1
        c.bytes_submitted += nbytes
        while ch.inflight and ch.inflight[0][0] <= t_sim:
            ch.backlog -= ch.inflight.popleft()[1]
        if ch.backlog + nbytes > cfg.queue_bytes:
            c.dropped_queue += 1
            return
        tx_start = max(t_sim, ch.free_at)
        tx_end = tx_start + 8.0 * (nbytes + cfg.overhead_bytes) / cfg.bandwidth_bps
        ch.free_at = tx_end
        ch.inflight.append((tx_end, nbytes))
        ch.backlog += nbytes
        c.max_backlog_bytes = max(c.max_backlog_bytes, ch.backlog)
        c.sent += 1
        if any(o.start_s <= tx_end and tx_start <= o.end_s for o in cfg.outages):
            c.lost_outage += 1
            return
        if u_loss < cfg.loss:
            c.lost_random += 1
            return
        t_del = tx_end + max(0.0, cfg.latency_s + cfg.jitter_s * z_main)
        if u_reo < cfg.reorder:
            t_del += cfg.reorder_delay_s
            c.reordered += 1
        elif cfg.in_order:
            t_del = max(t_del, ch.last_in_order)
            ch.last_in_order = t_del
        self._push(t_del, Direction(direction), data, t_sim)
        if u_dup < cfg.duplicate:
            c.duplicated += 1
            self._push(t_del + cfg.duplicate_delay_s * (1.0 + 0.1 * abs(z_dup)), Direction(direction), data, t_sim)

    def _push(self, t: float, d: Direction, data: bytes, t_submit: float) -> None:
        heapq.heappush(self._heap, Delivery(t, self._seq, d, bytes(data), t_submit))
        self._seq += 1

    def advance(self, t_sim: float) -> list[Delivery]:
        """Set the emulator's clock to t_sim [s] and return the frames due (alias of deliverable)."""
        return self.deliverable(t_sim)

    def deliverable(self, t_sim: float) -> list[Delivery]:
        """Remove and return every frame due at or before t_sim [s], in delivery order."""
        self.now = max(self.now, t_sim)
        out = []
        while self._heap and self._heap[0].t_deliver <= t_sim:
            d = heapq.heappop(self._heap)
            cnt = self.channels[d.direction].counters
            cnt.delivered += 1
            cnt.bytes_delivered += len(d.data)
            out.append(d)
        return out

    def next_delivery_time(self) -> float | None:
        """Sim time [s] of the next pending delivery, or None."""
        return self._heap[0].t_deliver if self._heap else None

    def summary(self) -> dict[str, dict[str, int]]:
        return {str(d): c.as_dict() for d, c in self.counters.items()}


# ---------------------------------------------------------------- UDP relay


def _inq(fd: int) -> int:
    """Bytes waiting to be read on a tty (FIONREAD)."""
    return struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]


def signature_time(frame: bytes, epoch_offset: int = 0) -> float | None:
    """Sim time [s] from a signed MAVLink 2 frame's timestamp (10 us units), or None if unsigned."""
    if len(frame) < 25 or frame[0] != 0xFD or not frame[2] & 1:
        return None
    return (int.from_bytes(frame[-12:-6], "little") - epoch_offset) * 1e-5


class LinkRelay:
    """An emulator between two MAVLink endpoints (UDP on 127.0.0.1, or any connection strings).

    Side A (satellite) sends to ``port_a``; its frames travel UP and leave from
    the B socket to the ground. Side B (ground) sends to ``port_b``; frames travel
    DOWN to A. Peer addresses are given or learned from the first datagram.
    ``conn_a`` / ``conn_b`` (``protocol.connection`` strings, e.g. ``serial:/dev/pts/3:57600``)
    replace the UDP side; stream sides are cut into frames before they are submitted.
    ``observer`` (a connection string) gets a copy of every delivered frame, both directions
    (a MAVProxy or QGroundControl watching the link); what it sends back is counted and dropped.
    Sim time comes from :meth:`advance`; with ``stamp_from_signature`` a signed
    frame goes on the air at the sim time of its own signing timestamp instead: it is held until
    the relay's sim time reaches that stamp, and the held frames are submitted in stamp order
    (arrival order among equal stamps). So a frame stamped ahead (a schedule carrying a modelled
    solve time) does not hold up one stamped earlier but sent after it (an operator's command);
    a frame stamped before one already submitted goes out at that one's time (the radio is a FIFO).
    Call :meth:`pump` (or :meth:`advance`) to move frames.
    """

    def __init__(self, emulator: LinkEmulator, port_a: int = 0, port_b: int = 0,
                 peer_a: tuple[str, int] | None = None, peer_b: tuple[str, int] | None = None,
                 stamp_from_signature: bool = True, epoch_offset: int = 0, conn_a: str | None = None,
                 conn_b: str | None = None, observer: str | None = None,
                 far_ends: dict[Direction, tuple[str, float]] | None = None) -> None:
        from protocol.connection import open_transport

        self.emu = emulator
        self.side_a = open_transport(conn_a) if conn_a else self._udp(port_a, peer_a)
        self.side_b = open_transport(conn_b) if conn_b else self._udp(port_b, peer_b)
        self.observer = open_transport(observer) if observer else None
        self.observer_rx = 0
        self.stamp_from_signature = stamp_from_signature
        self.epoch_offset = epoch_offset
        self.t_sim = 0.0
        self.undeliverable = 0
        self._held: dict[Direction, list] = {Direction.UP: [], Direction.DOWN: []}
        """Per direction, a heap of (stamp [s], arrival no., frame) not yet on the air."""
        self._n_rx = 0
        self.heartbeats = {Direction.UP: 0, Direction.DOWN: 0}
        """HEARTBEAT frames received from side A (UP) and side B (DOWN)."""
        # far_ends {direction of the frames written there: (tty path the reader opened, wait [s])}:
        # opened only to ask the kernel how many bytes wait there (FIONREAD), never read
        self._far = {d: (os.open(p, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK), w)
                     for d, (p, w) in (far_ends or {}).items()}
        self.far_waits_timed_out = 0

    @staticmethod
    def _udp(port: int, peer: tuple[str, int] | None):
        from protocol.connection import ConnSpec, UdpTransport

        t = UdpTransport(ConnSpec("udpin", LOCALHOST, port), bind=(LOCALHOST, port), peer=peer)
        t.learn_peer = False
        t.learn_once = peer is None
        return t

    @staticmethod
    def _bind(port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((LOCALHOST, port))
        s.setblocking(False)
        return s

    @property
    def ports(self) -> tuple[int | None, int | None]:
        return tuple(getattr(t, "address", (None, None))[1] for t in (self.side_a, self.side_b))

    def _drain(self, side, direction: Direction) -> None:
        for data, addr in side.recv():
            if getattr(side, "learn_once", False) and side.peer is None and addr is not None:
                side.peer = addr
            if len(data) >= 10 and data[0] == 0xFD and data[7:10] == b"\0\0\0":
                self.heartbeats[direction] += 1
            t = signature_time(data, self.epoch_offset) if self.stamp_from_signature else None
            heapq.heappush(self._held[direction], (self.t_sim if t is None else t, self._n_rx, data))
            self._n_rx += 1

    def _submit_due(self) -> None:
        """Hand the emulator every held frame stamped at or before the current sim time, in stamp order."""
        for direction, held in self._held.items():
            ch = self.emu.channels[direction]
            while held and held[0][0] <= self.t_sim:
                t, _, data = heapq.heappop(held)
                self.emu.submit(direction, data, max(t, ch.last_t))

    def pump(self) -> int:
        """Read pending frames, forward frames due at the current sim time; return frames forwarded."""
        self._drain(self.side_a, Direction.UP)
        self._drain(self.side_b, Direction.DOWN)
        self._submit_due()
        if self.observer is not None:
            self.observer_rx += len(self.observer.recv())
        n = 0
        pre = {d: _inq(fd) for d, (fd, _) in self._far.items()}
        written = {d: 0 for d in self._far}
        for d in self.emu.deliverable(self.t_sim):
            side = self.side_b if d.direction is Direction.UP else self.side_a
            if side.send(d.data):
                n += 1
                if d.direction in written:
                    written[d.direction] += len(d.data)
            else:
                self.undeliverable += 1
            if self.observer is not None:
                self.observer.send(d.data)
        for d, nbytes in written.items():
            if nbytes:
                self._wait_far(d, pre[d] + nbytes)
        return n

    def _wait_far(self, d: Direction, want: int) -> None:
        """Until the bytes just written reached the reader's tty (a socat hop is another process),
        at most the side's wait [s wall]. A reader that reads at once makes the count drop early:
        that ends the wait by timeout, so keep that side's wait short."""
        fd, wait_s = self._far[d]
        t_end = time.monotonic() + wait_s
        side = self.side_b if d is Direction.UP else self.side_a
        while _inq(fd) < want:
            if time.monotonic() > t_end:
                self.far_waits_timed_out += 1
                return
            side.flush()
            time.sleep(0.0002)

    def wait_heartbeats(self, direction: Direction, n: int, timeout_s: float) -> bool:
        """Read (without forwarding) until ``n`` HEARTBEATs came from that side, at most ``timeout_s``
        [s wall]; True if they did.

        A stream side (a serial radio through socat) adds a process hop that a datagram does not:
        a frame written before the sender's CAN reply may still be in flight when the plant's
        phase arrives. Every endpoint sends one HEARTBEAT per period after its other frames, so
        counting them is a barrier that keeps lockstep runs independent of that hop.
        """
        side = self.side_a if direction is Direction.UP else self.side_b
        t_end = time.monotonic() + timeout_s
        while True:
            self._drain(side, direction)
            if self.heartbeats[direction] >= n:
                return True
            left = t_end - time.monotonic()
            if left <= 0:
                return False
            select.select([side.fileno()], [], [], min(left, 0.05))

    def advance(self, t_sim: float) -> int:
        """Set sim time [s] (non-decreasing) and pump."""
        self.t_sim = max(self.t_sim, t_sim)
        return self.pump()

    def transport_stats(self) -> dict:
        """Bytes and frames through each side (and the observer) of the relay."""
        out = {"a": self.side_a.stats(), "b": self.side_b.stats(), "far_waits_timed_out": self.far_waits_timed_out,
               "held": {str(d): len(h) for d, h in self._held.items()}}  # stamped past the last sim time
        if self.observer is not None:
            out["observer"] = {**self.observer.stats(), "frames_from_observer": self.observer_rx}
        return out

    def close(self) -> None:
        for t in (self.side_a, self.side_b, self.observer):
            if t is not None:
                t.close()
        for fd, _ in self._far.values():
            os.close(fd)

    def __enter__(self) -> LinkRelay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------- process

CTRL_ADVANCE = b"T"  # + float64 little-endian sim time [s]; reply b"A" + uint32 frames forwarded
CTRL_STATS = b"S"  # reply JSON counters
CTRL_QUIT = b"Q"


def _config_from_json(d: dict) -> LinkConfig:
    d = dict(d)
    d["outages"] = tuple(Outage(*o) for o in d.get("outages", ()))
    return LinkConfig(**d)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="MAVLink UDP link emulator in sim time (127.0.0.1 only).")
    ap.add_argument("--port-a", type=int, default=0, help="UDP port the satellite sends to (0: free)")
    ap.add_argument("--port-b", type=int, default=0, help="UDP port the ground station sends to (0: free)")
    ap.add_argument("--peer-a", type=int, help="satellite UDP port (default: learned)")
    ap.add_argument("--peer-b", type=int, help="ground UDP port (default: learned)")
    ap.add_argument("--control-port", type=int, default=0, help="control port: T<f64> advance, S stats, Q quit")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--config", help='JSON {"up": {LinkConfig fields}, "down": {...}}')
    ap.add_argument("--clock", choices=("control", "wall"), default="control",
                    help="sim time from control datagrams, or factor * wall time since start")
    ap.add_argument("--factor", type=float, default=1.0, help="sim seconds per wall second with --clock wall")
    ap.add_argument("--no-signature-time", action="store_true", help="stamp frames with the relay clock only")
    a = ap.parse_args(argv)
    cfg = json.loads(a.config) if a.config else {}
    emu = LinkEmulator(_config_from_json(cfg.get("up", {})), _config_from_json(cfg.get("down", {})), a.seed)
    relay = LinkRelay(emu, a.port_a, a.port_b, (LOCALHOST, a.peer_a) if a.peer_a else None,
                      (LOCALHOST, a.peer_b) if a.peer_b else None, not a.no_signature_time)
    ctrl = LinkRelay._bind(a.control_port)
    print(json.dumps({"port_a": relay.ports[0], "port_b": relay.ports[1], "control_port": ctrl.getsockname()[1]}),
          flush=True)
    t0 = time.monotonic()
    try:
        while True:
            fds = [relay.side_a.fileno(), relay.side_b.fileno(), ctrl]
            r, _, _ = select.select([f for f in fds if f != -1], [], [], 0.005 if a.clock == "wall" else 0.5)
            if a.clock == "wall":
                relay.t_sim = a.factor * (time.monotonic() - t0)
            relay.pump()  # data sockets are drained before any control datagram is read
            if ctrl not in r:
                continue
            while True:
                try:
                    msg, addr = ctrl.recvfrom(65535)
                except BlockingIOError:
                    break
                if msg[:1] == CTRL_ADVANCE and len(msg) == 9:
                    n = relay.advance(struct.unpack("<d", msg[1:])[0])
                    ctrl.sendto(b"A" + struct.pack("<I", n), addr)
                elif msg[:1] == CTRL_STATS:
                    ctrl.sendto(json.dumps({**emu.summary(), "t_sim": relay.t_sim}).encode(), addr)
                elif msg[:1] == CTRL_QUIT:
                    ctrl.sendto(b"q", addr)
                    return 0
    except KeyboardInterrupt:
        return 0
    finally:
        relay.close()
        ctrl.close()


if __name__ == "__main__":
    sys.exit(main())
