"""The emulated satellite process: CAN (slcan pty) to the plant, MAVLink (UDP) to the ground.

Per period it collects the plant's frames (THR_STATUS, PLANT_SYNC k, SENS_POS,
SENS_VEL, SENS_ATT, SENS_RATE of one seq), drains the MAVLink socket, runs
:class:`SatelliteLoop.step`, sends its MAVLink messages *first* and then
THR_CMD_1..n + FW_HEARTBEAT (so a lockstep plant that saw the command knows
the link relay already holds the period's frames). Exits on SIGTERM/SIGINT
or when the plant has been silent for ``idle_exit_s`` wall seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

from protocol.mavlink import MAVLINK_EPOCH_UNIX_S, MavlinkEndpoint, SigningConfig, dialect, load_signing_key
from satellite_fw.emulated.loop import SatelliteConfig, SatelliteLoop, sample_from_frames
from satellite_fw.gnc.safe_mode import SafeKind
from sim_plant.vehicle import load_vehicle

SAT_SYSID, SAT_COMPID = 1, 1


class SatelliteProcess:
    def __init__(self, vehicle: str, pty: str, peer_port: int | None, key: bytes, cfg: SatelliteConfig,
                 out_dir: Path | None = None, idle_exit_s: float = 60.0, conn: str | None = None,
                 epoch_s: float = MAVLINK_EPOCH_UNIX_S):
        from protocol.can_bus import CanCodec, SlcanClient
        from protocol.logs import TlogWriter

        self.v = load_vehicle(vehicle)
        self.loop = SatelliteLoop(self.v, cfg)
        self.codec = CanCodec()
        self.rx_names = {m.name for m in self.codec.db.messages if "PLANT" in m.senders}  # tfr.dbc transmitters
        self.tlog = TlogWriter(out_dir / "satellite.tlog") if out_dir else None
        self.ep = MavlinkEndpoint(SAT_SYSID, SAT_COMPID, SigningConfig(key, link_id=1, epoch_s=epoch_s),
                                  peer=None if conn else ("127.0.0.1", peer_port), tlog=self.tlog, conn=conn)
        self.can = SlcanClient(pty)
        self.idle_exit_s = idle_exit_s
        self.events_f = open(out_dir / "satellite_events.jsonl", "w") if out_dir else None  # noqa: SIM115
        self.hb_seq = 0

    @property
    def rx_errors(self) -> int:
        """CAN frames refused (extended/remote, unknown id, wrong length, undecodable): FW_HEARTBEAT
        rx_errors, saturated at 65535 on the wire as in the C firmware (can_io.c)."""
        return sum(self.codec.rejected.values())

    def close(self):
        import can

        try:
            self.can.close()
        except (can.CanError, OSError):
            pass  # the plant closed the pty first: nothing left to tell it
        self.ep.close()
        if self.tlog:
            self.tlog.close()
        if self.events_f:
            self.events_f.close()

    def run(self) -> None:
        frames: dict[str, dict] = {}
        fault_bits = 0
        last_rx = time.monotonic()
        while True:
            msg = self.can.recv(0.2)
            if msg is None:
                if time.monotonic() - last_rx > self.idle_exit_s:
                    print("satellite: plant silent, exiting", file=sys.stderr)
                    return
                continue
            last_rx = time.monotonic()
            try:
                name, sig = self.codec.decode(msg)
            except ValueError:  # counted by reason in codec.rejected (rx_errors, as the C firmware)
                continue
            if name not in self.rx_names:  # not sent by the plant: the C firmware's can_rx_push rejects it too
                self.codec.rejected["not_for_satellite"] += 1
                continue
            if name == "THR_STATUS":
                fault_bits = int(sig["fault_mask"])
            elif name == "PLANT_SYNC":
                frames = {"sync": sig}
            elif name == "SENS_RATE" and "sync" in frames:
                frames.setdefault("gyro", {})[int(sig["sub"])] = sig
                if int(sig["sub"]) == self.v.sensors.gyro_samples_per_period - 1:
                    self._period(frames, fault_bits)
                    frames = {}
            elif name.startswith("SENS_") and "sync" in frames:
                frames[name] = sig

    def _period(self, fr: dict, fault_bits: int) -> None:
        got = sample_from_frames(self.v, fr)
        if got is None:
            return  # a gyro sample is missing: drop the period (as the C firmware)
        k, t, sample = got
        self.can.set_time(t)
        good, bad = self.ep.poll_all(t)
        out = self.loop.step(k, t, sample, fault_bits, good, bad)
        for m in out.messages:
            self.ep.send(m, t)
        hb = dialect().MAVLink_heartbeat_message(0, 8, 0, int(out.mode), 4, 3)
        self.ep.send(hb, t)
        for m in self.codec.encode_thruster_command(k, out.on_times, t):
            self.can.send(m)
        self.can.send(self.codec.encode("FW_HEARTBEAT", {"seq": self.hb_seq % 256, "mode": int(out.mode),
                                                         "k": k % 2**24, "rx_errors": min(self.rx_errors, 65535)}, t))
        self.hb_seq += 1
        if self.events_f:
            for ev in out.events:
                self.events_f.write(json.dumps({"k": k, "t": t, **ev}) + "\n")
            self.events_f.flush()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", default="6dof")
    p.add_argument("--can", required=True, metavar="PTY", help="plant's slcan pty (printed by tfr-hil plant)")
    p.add_argument("--mav-peer", type=int, default=None, metavar="PORT",
                   help="UDP port on 127.0.0.1 to send MAVLink to (link relay side A or the ground)")
    p.add_argument("--mav", default=None, metavar="CONN",
                   help="instead of --mav-peer: udpin:HOST:PORT, udpout:HOST:PORT, tcpin:, tcp:, serial:DEVICE:BAUD")
    p.add_argument("--key", type=Path, default=None,
                   help="signing key file (64 hex, mode 0600); this or --passphrase-file is required: the "
                        "satellite never runs an unsigned link")
    p.add_argument("--passphrase-file", type=Path, default=None,
                   help="instead of --key: a file (mode 0600) with a passphrase; key = SHA-256 (as MAVProxy)")
    p.add_argument("--signing-epoch", type=float, default=None,
                   help="Unix time [s] of sim t = 0 for signing timestamps (default: the MAVLink epoch)")
    p.add_argument("--update-factor", type=int, default=None,
                   help="c [periods] (default: the vehicle TOML's mpc_update_factor)")
    p.add_argument("--link-timeout", type=float, default=3.0, help="link lost after this much silence [s sim]")
    p.add_argument("--hold-periods", type=int, default=None, help="schedule flown at most this long (2 c)")
    p.add_argument("--safe-mode", choices=[k.value for k in SafeKind], default="fallback")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--ready-file", type=Path)
    p.add_argument("--idle-exit", type=float, default=60.0, help="exit after this long without CAN [s wall]")


def run_from_args(a) -> int:
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    v = load_vehicle(a.vehicle)
    c = a.update_factor or v.update_factor
    cfg = SatelliteConfig(update_factor=c, link_timeout_s=a.link_timeout, hold_periods=a.hold_periods,
                          safe=SafeKind(a.safe_mode))
    if (a.mav is None) == (a.mav_peer is None):
        raise ValueError("give exactly one of --mav CONN or --mav-peer PORT")
    if a.key is None and a.passphrase_file is None:  # as the C firmware (main.c)
        raise ValueError("--key FILE is required: the satellite never runs an unsigned link")
    key = load_signing_key(a.key, a.passphrase_file)
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
    epoch = MAVLINK_EPOCH_UNIX_S if a.signing_epoch is None else a.signing_epoch
    proc = SatelliteProcess(a.vehicle, a.can, a.mav_peer, key, cfg, a.out, a.idle_exit, a.mav, epoch)
    try:
        if a.ready_file:
            port = proc.ep.address[1] if hasattr(proc.ep.transport, "address") else None
            a.ready_file.write_text(json.dumps({"port": port, "pid": os.getpid()}))
        proc.run()
    finally:
        stats = {"stats": proc.loop.stats, "schedules": proc.loop.buffer.counts,
                 "can": {"rx_errors": proc.rx_errors, "rejected": dict(proc.codec.rejected)},
                 "rejected_total": proc.loop.buffer.rejected_total,
                 "wire_rejected": {str(r): n for r, n in proc.ep.counters.rejected.items()},
                 "accepted_frames": proc.ep.counters.accepted}
        if a.out:
            (a.out / "satellite.json").write_text(json.dumps(stats, indent=1))
        proc.close()
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tfr-hil satellite", description="emulated satellite (Python twin)")
    add_arguments(ap)
    try:
        return run_from_args(ap.parse_args(argv))
    except ValueError as e:
        print(f"tfr-hil satellite: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
