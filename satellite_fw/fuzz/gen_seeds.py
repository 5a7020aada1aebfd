"""Write the seed corpus of the libFuzzer targets (satellite_fw/fuzz/corpus/<target>/).

The seeds are real protocol bytes made by the Python side: MAVLink 2 frames signed by
``protocol.mavlink.FrameEncoder`` with the fuzz-only key of ``fuzz_mav_link.c``, schedule parts
split by ``protocol.messages.encode_schedule``, CAN frames encoded by ``protocol.can_bus.CanCodec``
from ``protocol/tfr.dbc`` and their LAWICEL lines. Each is wrapped in the input format that the
target's file comment describes. Run from the repository root::

    .venv/bin/python satellite_fw/fuzz/gen_seeds.py

Deterministic: the same bytes on every run (the corpus is committed, a few hundred bytes a file).
"""

from __future__ import annotations

import math
import re
import struct
import sys
from pathlib import Path

import numpy as np

from protocol.can_bus import CanCodec, _lawicel_frame
from protocol.mavlink import FrameEncoder, SigningConfig
from protocol.messages import Layout, SatMode, Schedule, ScheduleAck, StateEstimate, Vehicle, encode_schedule
from sim_plant.process import sensor_frames
from sim_plant.sensors import Measurement
from sim_plant.vehicle import Vehicle as PlantVehicle
from sim_plant.vehicle import load_vehicle

HERE = Path(__file__).resolve().parent
CORPUS = HERE / "corpus"

# rx ids in fuzz_can_rx.c's order (its record selector indexes this list)
CAN_RX_ORDER = ["THR_STATUS", "PLANT_HEARTBEAT", "PLANT_SYNC", "SENS_POS", "SENS_VEL", "SENS_ATT", "SENS_RATE"]


def fuzz_key() -> bytes:
    """The key the MAVLink target verifies with (FUZZ_KEY_HEX in fuzz_mav_link.c, one source)."""
    m = re.search(r'#define FUZZ_KEY_HEX "([0-9a-f]{64})"', (HERE / "fuzz_mav_link.c").read_text())
    if m is None:
        sys.exit("gen_seeds: FUZZ_KEY_HEX not found in fuzz_mav_link.c")
    return bytes.fromhex(m.group(1))


def schedules() -> list[Schedule]:
    """A 6DOF thruster schedule in 2 parts and a 3DOF pair schedule in 1 part, values within u_max."""
    u6 = np.zeros((5, 12))
    u6[0, [0, 4]] = 0.01
    u6[2, 7] = 0.02
    u3 = np.array([[0.01, -0.02, 0.0], [0.0, 0.04, -0.01]])
    return [Schedule(7, 14, 10, 4, u6, Layout.THRUSTERS, Vehicle.SIXDOF, cost=2.5, solve_ms=12.0, time_us=11_500_000),
            Schedule(8, 12, 10, 1, u3, Layout.PAIRS, Vehicle.THREEDOF, time_us=11_600_000)]


def raw_records(frames: list[bytes]) -> bytes:
    """fuzz_mav_link raw records (head 0, length, bytes; <= 255 a record) making one datagram."""
    out = bytearray()
    data = b"".join(frames)
    for i in range(0, len(data), 255):
        chunk = data[i : i + 255]
        out += bytes([0, len(chunk)]) + chunk
    out += bytes([0x80, 0])  # an empty raw record with bit 7: parse the datagram
    return bytes(out)


def mav_seeds() -> dict[str, bytes]:
    sign = SigningConfig(key=fuzz_key(), link_id=0)
    enc = FrameEncoder(255, 190, sign)
    s6, s3 = schedules()
    parts6 = [enc.encode(m, 11.5) for m in encode_schedule(s6)]
    parts3 = [enc.encode(m, 11.6) for m in encode_schedule(s3)]
    est = StateEstimate(11_700_000, 11, Vehicle.SIXDOF, np.r_[np.zeros(6), [0, 0, 0, 1], np.zeros(3)],
                        mode=SatMode.MPC).to_message()
    ack = ScheduleAck(11_800_000, 7, 14, 11, 0).to_message()
    misc = [enc.encode(est, 11.7), enc.encode(ack, 11.8)]
    unsigned = FrameEncoder(255, 190, None).encode(ack, 11.9)
    # built records: head 1 (signed), 2 (unsigned), 3 (other key), 5 (signed, one corrupted byte)
    built = bytes([1, 0x80, 255, 190, 0, 10, 0, 30, 0]) + bytes(30)
    built += bytes([2, 0x81, 255, 190, 0, 10, 0, 20, 1]) + bytes(range(20))
    built += bytes([0x85, 0x80, 255, 190, 0, 20, 0, 8, 2]) + bytes(8) + bytes([3, 0x40])
    # first byte: configuration (0: datagrams; 1 + 2 cut: stream mode, each datagram read in two parts)
    return {
        "schedule_6dof_2_parts": b"\x00" + raw_records(parts6),
        "schedule_3dof_and_replay": b"\x00" + raw_records(parts3) + raw_records(parts3),
        "estimate_ack_unsigned": b"\x00" + raw_records(misc + [unsigned]),
        "built_frames": b"\x00" + built,
        "stream_schedule_split": bytes([1 + 2 * 50]) + raw_records(parts6),
        "stream_built_split": bytes([1 + 2 * 90]) + built,
    }


def can_period(codec: CanCodec, vehicle: PlantVehicle, k: int, r: tuple[float, float, float],
               q: tuple[float, float, float, float], fault_mask: int = 0, fix: bool = True) -> list:
    """One period as the plant sends it: THR_STATUS, PLANT_HEARTBEAT, then sim_plant.process.sensor_frames
    (PLANT_SYNC, the fix when ``fix``, the period's gyro samples SENS_RATE sub = 0..N-1)."""
    n = vehicle.sensors.gyro_samples_per_period
    t = float(k)
    if vehicle.dof == 6:
        pos, att, gyro = np.array(r), np.array(q), np.tile([0.01, -0.02, 0.005], (n, 1))
    else:
        pos, att, gyro = np.array(r[:2]), np.array([2 * math.atan2(q[2], q[3])]), np.full((n, 1), 0.005)
    meas = Measurement(t, k, pos, att, gyro[-1], gyro=gyro, gyro_t=t - 1 + np.arange(1, n + 1) / n, fix=fix)
    return [
        codec.encode("THR_STATUS", {"k16": k, "open_mask": 0, "fault_mask": fault_mask, "tank_pct": 97.5,
                                    "watchdog": 0}),
        codec.encode("PLANT_HEARTBEAT", {"seq": k, "state": 1, "clock_mode": 0, "vehicle": 1, "watchdog": 0,
                                         "time_ms": k * 1000}),
        *sensor_frames(codec, vehicle, k, t, meas),
    ]


def can_seeds(codec: CanCodec) -> dict[str, bytes]:
    names = {codec.db.get_message_by_name(n).frame_id: i for i, n in enumerate(CAN_RX_ORDER)}

    def records(cfg: int, frames: list) -> bytes:
        out = bytearray([cfg])
        for f in frames:
            out += bytes([names[f.arbitration_id], 0, 8]) + bytes(f.data)
        return bytes(out)

    six, three = load_vehicle("6dof"), load_vehicle("3dof")
    q45 = (math.sin(math.pi / 8), 0.0, 0.0, math.cos(math.pi / 8))
    p6 = [f for k in range(2) for f in can_period(codec, six, k, (0.1, -0.2, 0.05), q45, fix=k == 0)]
    p3 = [f for k in range(2) for f in can_period(codec, three, k, (0.3, 0.1, 0.0), (0, 0, 0.2, 0.98), 1 << 4)]
    # ground heard at the first period, then silent past the 3 s link timeout: safe mode (fallback)
    safe = [f for k in (0, 5) for f in can_period(codec, six, k, (0.2, 0.0, -0.1), q45, 1 << 8)]
    return {"periods_6dof": records(0x00, p6), "periods_3dof_failed_5": records(0x01, p3),
            "safe_mode_6dof": records(0x10, safe)}


def lawicel_seeds(codec: CanCodec) -> dict[str, bytes]:
    lines = b"".join(_lawicel_frame(f) for f in can_period(codec, load_vehicle("3dof"), 3, (0.1, 0.2, 0.3),
                                                            (0, 0, 0, 1)))
    replies = b"\r\rz\r\aV1013\r" + b"t0108" + b"00" * 8 + b"\r"  # ok, ok, tx ack, error, version, frame
    odd = b"\nt12300\rT1FFFFFFF0\rr7FF8\rt8001\rt0102AB\r" + b"x" * 70 + b"\r\a"
    return {"period_lines": bytes([31]) + lines, "replies": bytes([0]) + replies,
            "edge_lines": bytes([4]) + odd.lower().replace(b"t1fffffff0", b"T1FFFFFFF0")}


def sched_seeds() -> dict[str, bytes]:
    """fuzz_sched_buf records from the Python encoder's parts: op 0 (first part) / 2 (next), raw floats."""

    def values(m) -> bytes:
        out = bytearray()
        for x in m.u:
            out += bytes([9]) if math.isnan(x) else bytes([15]) + struct.pack("<f", x)
        return bytes(out)

    out = {}
    for s, cfg in zip(schedules(), (0x0E, 0x05), strict=True):
        msgs = encode_schedule(s)
        m0 = msgs[0]
        chans = 0x80 | (0x04 if s.layout == Layout.PAIRS else 0)
        # vehicle byte 1: this vehicle; k_start offset from the commit point (10) = k_start - 10
        head = bytes([0x80]) + struct.pack("<I", s.schedule_id) + bytes(
            [chans, 1, m0.n_steps, m0.step_periods, 0, (s.k_start - 10) & 0xFF, 0])
        rec = bytes([cfg, 0, 0]) + bytes([0]) + head + values(m0)
        for m in msgs[1:]:
            rec += bytes([2]) + values(m)
        rec += bytes([3, 7]) * 3  # time passes: commit_end 10 -> 31
        out[f"schedule_{s.vehicle.name.lower()}"] = rec
    return out


def main() -> None:
    codec = CanCodec()
    sets = {"fuzz_mav_link": mav_seeds(), "fuzz_can_rx": can_seeds(codec), "fuzz_lawicel": lawicel_seeds(codec),
            "fuzz_sched_buf": sched_seeds()}
    for target, seeds in sets.items():
        d = CORPUS / target
        d.mkdir(parents=True, exist_ok=True)
        for name, data in seeds.items():
            (d / name).write_bytes(data)
        print(f"gen_seeds: {target}: {len(seeds)} seeds, {sum(map(len, seeds.values()))} bytes in {d}")


if __name__ == "__main__":
    main()
