"""The HIL loop's CAN hop, for the offline loop (`tfr-hil sim --can-frames`).

In `tfr-hil run` the satellite does not see the plant's measurement but its CAN frames, and the
plant does not fly the satellite's on-times but their THR_CMD frames (protocol/tfr.dbc: position
0.1 mm, quaternion 2/2^14, rate 1e-4 rad/s, on-time 0.1 ms; PLANT_SYNC time in us). ``CanWire``
runs a period's data through the same encoders and decoders as the two processes
(sim_plant.process.sensor_frames / on_times_from_frames, satellite_fw.emulated.loop.sample_from_frames),
so the offline loop gets the satellite's inputs to the bit.
"""

from __future__ import annotations

import numpy as np

from sim_plant.sensors import Measurement
from sim_plant.vehicle import Vehicle


class CanWire:
    """The CAN frames between plant and satellite, without the bus."""

    def __init__(self, vehicle: Vehicle):
        from protocol.can_bus import CanCodec

        self.v, self.codec = vehicle, CanCodec()

    def sample(self, k: int, t: float, meas: Measurement) -> tuple[float, Measurement]:
        """(t [s] as PLANT_SYNC carries it, the measurement as the satellite decodes it) of period k
        starting at t (``meas``: the plant's measurement at t)."""
        from satellite_fw.emulated.loop import sample_from_frames
        from sim_plant.process import sensor_frames

        fr: dict = {}
        for m in sensor_frames(self.codec, self.v, k, t, meas):
            name, sig = self.codec.decode(m)
            if name == "SENS_RATE":
                fr.setdefault("gyro", {})[int(sig["sub"])] = sig
            else:
                fr["sync" if name == "PLANT_SYNC" else name] = sig
        _, t_w, s = sample_from_frames(self.v, fr)
        return t_w, Measurement(t_w, meas.seq, s.position, s.attitude, s.rate, s.gyro, meas.gyro_t, s.fix)

    def on_times(self, k: int, t: float, on: np.ndarray) -> np.ndarray:
        """The on-times [s] the plant decodes from the satellite's THR_CMD frames of period k."""
        from sim_plant.process import on_times_from_frames

        got = {}
        for m in self.codec.encode_thruster_command(k, on, t):
            name, sig = self.codec.decode(m)
            got[int(name[-1])] = sig
        return on_times_from_frames(self.v, got)
