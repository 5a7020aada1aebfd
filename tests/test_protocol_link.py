"""Link emulator: statistics over thousands of seeded frames, outages, and pacing independence of the UDP relay."""

from __future__ import annotations

import json
import math
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
from scipy import stats

from protocol.link_emulator import Direction, LinkConfig, LinkEmulator, Outage
from protocol.mavlink import FrameEncoder, SigningConfig, dialect

N = 4000


def run_stream(cfg: LinkConfig, n=N, spacing=0.2, size=100, seed=3):
    emu = LinkEmulator(up=cfg, seed=seed)
    for i in range(n):
        emu.submit(Direction.UP, i.to_bytes(4, "little") + bytes(size - 4), i * spacing)
    out = emu.deliverable(math.inf)
    return emu, out


def test_latency_distribution_loss_and_duplication():
    cfg = LinkConfig(latency_s=0.1, jitter_s=0.02, loss=0.1, duplicate=0.05, bandwidth_bps=1e12)
    emu, out = run_stream(cfg)
    c = emu.counters[Direction.UP]
    first = {}
    for d in out:
        first.setdefault(d.data[:4], d)
    delays = np.array([d.t_deliver - d.t_submit for d in first.values()])
    # configured: delay ~ N(0.1, 0.02) (truncation at 0 is 5 sigma away); KS test against it
    assert stats.kstest(delays, "norm", args=(0.1, 0.02)).pvalue > 0.01
    assert abs(delays.mean() - 0.1) < 4 * 0.02 / math.sqrt(len(delays))
    assert abs(delays.std() / 0.02 - 1) < 0.05
    # loss and duplication: binomial, 4 sigma
    p_loss = c.lost_random / c.sent
    assert abs(p_loss - 0.1) < 4 * math.sqrt(0.1 * 0.9 / c.sent)
    delivered_once = c.sent - c.lost_random
    assert abs(c.duplicated / delivered_once - 0.05) < 4 * math.sqrt(0.05 * 0.95 / delivered_once)
    assert c.delivered == delivered_once + c.duplicated == len(out)
    assert c.submitted == N and c.dropped_queue == 0 and c.lost_outage == 0


def test_bandwidth_cap_and_queue():
    # 200-byte frames offered at 20/s = 32 kbit/s into an 18 kbit/s radio with a 4 kB queue
    cfg = LinkConfig(latency_s=0.0, bandwidth_bps=18_000, queue_bytes=4096)
    emu, out = run_stream(cfg, n=2000, spacing=0.05, size=200)
    c = emu.counters[Direction.UP]
    t = np.array([d.t_deliver for d in out])
    rate_bps = 8 * 200 * (len(out) - 1) / (t[-1] - t[0])
    assert rate_bps == pytest.approx(18_000, rel=1e-6)  # back to back at exactly the cap
    assert c.dropped_queue > 0 and c.max_backlog_bytes <= 4096
    assert c.dropped_queue + c.delivered == c.submitted
    # under-loaded link: delay is just the serialisation time 8 * 200 / 18000 s
    emu, out = run_stream(cfg, n=200, spacing=1.0, size=200)
    assert all(d.t_deliver - d.t_submit == pytest.approx(8 * 200 / 18_000) for d in out)


def test_outage_reorder_and_determinism():
    cfg = LinkConfig(latency_s=0.05, jitter_s=0.001, reorder=0.1, reorder_delay_s=0.5, bandwidth_bps=1e12,
                     outages=(Outage(100.0, 200.0),))
    emu, out = run_stream(cfg)
    c = emu.counters[Direction.UP]
    # frames submitted every 0.2 s in [100, 200] s: 501 of them fall into the outage
    assert c.lost_outage == 501
    seqs = [int.from_bytes(d.data[:4], "little") for d in out]
    assert not any(500 <= s <= 1000 for s in seqs)
    assert abs(c.reordered / c.sent - 0.1) < 4 * math.sqrt(0.09 / c.sent)
    assert seqs != sorted(seqs)
    emu2, out2 = run_stream(cfg)
    assert [(d.t_deliver, d.data) for d in out2] == [(d.t_deliver, d.data) for d in out]
    _, out3 = run_stream(cfg, seed=4)
    assert [d.t_deliver for d in out3] != [d.t_deliver for d in out]


def test_bad_configuration_and_time_going_backwards():
    with pytest.raises(ValueError, match="probability"):
        LinkConfig(loss=1.5)
    emu = LinkEmulator()
    emu.submit("up", b"x", 5.0)
    with pytest.raises(ValueError, match="non-decreasing"):
        emu.submit("up", b"x", 4.0)
    emu.submit("down", b"x", 1.0)  # directions are independent


def _relay_run(pace_s: float, steps=600):
    """Drive the relay process in lockstep; return (delivered frame seqs in order, relay stats)."""
    cfg = {"up": {"latency_s": 0.08, "jitter_s": 0.03, "loss": 0.1, "duplicate": 0.05, "reorder": 0.05,
                  "in_order": False}}
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.0)
    proc = subprocess.Popen([sys.executable, "-m", "protocol.link_emulator", "--seed", "11", "--config",
                             json.dumps(cfg), "--peer-b", str(rx.getsockname()[1])], stdout=subprocess.PIPE, text=True)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ctrl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ctrl.settimeout(5.0)
    try:
        ports = json.loads(proc.stdout.readline())
        enc = FrameEncoder(1, 1, SigningConfig(bytes(range(32))))
        seen = []
        for i in range(steps):
            t = 0.05 * i
            msg = dialect().MAVLink_tfr_schedule_ack_message(i, i, 0, 0, 0, 0, 0, 1)  # detail=1: no trimming
            tx.sendto(enc.encode(msg, t), ("127.0.0.1", ports["port_a"]))
            ctrl.sendto(b"T" + struct.pack("<d", t), ("127.0.0.1", ports["control_port"]))
            assert ctrl.recv(16)[:1] == b"A"
            while True:
                try:
                    seen.append(int.from_bytes(rx.recv(512)[10:14], "little"))
                except BlockingIOError:
                    break
            if pace_s:
                time.sleep(pace_s)
        ctrl.sendto(b"S", ("127.0.0.1", ports["control_port"]))
        summary = json.loads(ctrl.recv(65535))
        ctrl.sendto(b"Q", ("127.0.0.1", ports["control_port"]))
        ctrl.recv(16)
        proc.wait(timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        for s in (rx, tx, ctrl):
            s.close()
    return seen, summary


def test_relay_process_is_independent_of_real_time_pacing():
    fast = _relay_run(0.0)
    slow = _relay_run(0.002)
    assert fast == slow
    seen, summary = fast
    up = summary["up"]
    assert up["submitted"] == 600 and up["lost_random"] > 20 and up["duplicated"] > 5
    assert len(seen) == up["delivered"]
    assert seen != sorted(seen)  # jitter and reordering happened


def test_relay_puts_frames_on_the_air_at_their_stamp_in_stamp_order():
    """A frame signed ahead of the relay's sim time (a schedule carrying its modelled solve time) is
    held until then; one signed earlier on another stream but sent after it (an operator's command)
    goes first, and is delivered at once if due by the sim time reached. The satellite's parser
    accepts both streams (MAVLink 2 replay state is per link id, system, component)."""
    from protocol.link_emulator import LinkRelay
    from protocol.mavlink import FrameParser, MavlinkEndpoint

    key = bytes(range(32))
    sat = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sat.bind(("127.0.0.1", 0))
    sat.settimeout(0.0)
    relay = LinkRelay(LinkEmulator(down=LinkConfig(latency_s=0.02)), peer_a=sat.getsockname())
    ground = MavlinkEndpoint(2, 1, SigningConfig(key, link_id=2), peer=("127.0.0.1", relay.ports[1]))
    d = dialect()
    try:
        relay.advance(5.0)  # the relay's phase: sim time (k + 1) T = 5 s
        ground.send(d.MAVLink_tfr_schedule_ack_message(1, 1, 0, 0, 0, 0, 0, 1), 5.5)  # stamped ahead
        ground.send(d.MAVLink_tfr_schedule_ack_message(2, 2, 0, 0, 0, 0, 0, 1), 4.0, stream=1)  # sent after
        time.sleep(0.05)
        assert relay.pump() == 1  # the command only: due 4.0 s + 0.02 s + serialisation <= 5 s
        assert relay.transport_stats()["held"] == {"up": 0, "down": 1}
        assert relay.advance(6.0) == 1  # the schedule goes on the air at 5.5 s
        assert relay.transport_stats()["held"] == {"up": 0, "down": 0}
        time.sleep(0.05)
        frames = []
        while True:
            try:
                frames.append(sat.recv(512))
            except BlockingIOError:
                break
        parser = FrameParser(SigningConfig(key, link_id=1))
        got = [parser.parse(f) for f in frames]
        assert [[(r.msg.schedule_id, r.link_id) for r in g] for g, _ in got] == [[(2, 3)], [(1, 2)]]
        assert all(not bad for _, bad in got)
        # the main stream's later frames still pass the replay check; an older one on it does not
        ok, bad = parser.parse(ground.send(d.MAVLink_tfr_schedule_ack_message(3, 3, 0, 0, 0, 0, 0, 1), 6.0))
        assert len(ok) == 1 and not bad
        replay = frames[1]
        ok, bad = parser.parse(replay)
        assert not ok and bad[0].reason == "replay"
    finally:
        relay.close()
        ground.close()
        sat.close()
