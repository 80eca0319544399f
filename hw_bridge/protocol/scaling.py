"""Units on the wire and in the co-simulation, both directions.

- Position and velocity: motor encoder counts (``encoder_lines`` x 4 per motor
  revolution) through the gear ratio to joint rad and rad/s.
- Torque: 0x6071/0x6077 are per-mille of the motor rated torque 0x6076 (mN.m); the
  joint torque is the motor torque times the gear ratio (an ideal, lossless gear).
- Force: the sensor's int16 counts to N through its DBC file (cantools).
"""
from __future__ import annotations

import math

import numpy as np

from ..files import sensor_frame
from .config import BusConfig, SensorConfig

INT16, INT32 = (-(1 << 15), (1 << 15) - 1), (-(1 << 31), (1 << 31) - 1)


class ScalingError(ValueError):
    """A value cannot be represented on the wire."""


class JointScaling:
    """Per-joint conversions for one arm. Scalars, joint by joint: they run in the 1 kHz
    loop (the bridge's and the simulated drives'), where numpy's per-call cost dominates."""

    def __init__(self, config: BusConfig):
        self.counts_per_rad = [float(c) for c in config.counts_per_rad]
        self.rated_joint = [t * n for t, n in zip(config.rated_torque, config.gear_ratio)]  # N.m per 1000 per-mille
        self.rated_mNm = [int(round(t * 1000)) for t in config.rated_torque]
        self.max_permille = [int(math.floor(m / r * 1000)) for m, r in zip(config.max_torque, self.rated_joint)]

    def rad(self, joint: int, counts: int) -> float:
        """Encoder counts (0x6064, 0x606C) to rad or rad/s at the joint."""
        return counts / self.counts_per_rad[joint]

    def counts(self, joint: int, rad: float) -> int:
        return _fit(round(rad * self.counts_per_rad[joint]), INT32, "position/velocity counts")

    def torque(self, joint: int, permille: int) -> float:
        """Per-mille of the rated torque (0x6071, 0x6077) to N.m at the joint."""
        return permille * self.rated_joint[joint] / 1000.0

    def permille(self, joint: int, tau: float) -> int:
        """Joint torque (N.m) to 0x6071 per-mille, rounded to the nearest step."""
        return _fit(round(tau / self.rated_joint[joint] * 1000.0), INT16, "per-mille torque")


class ForceScaling:
    """The force sensor's frame through its DBC: counts <-> N."""

    OVERLOAD, FAULT = 0x01, 0x02

    def __init__(self, config: SensorConfig):
        self.config = config
        self.message = sensor_frame(config.dbc, config.frame)
        self.frame_id, self.length = self.message.frame_id, self.message.length
        signal = self.message.get_signal_by_name(config.signals[0])
        self.full_scale = signal.maximum  # the DBC's physical range is the sensor's full scale

    def decode(self, data: bytes) -> tuple[np.ndarray, int, int]:
        """(force [2] N, counter, status) of one frame."""
        values = self.message.decode(bytes(data), decode_choices=False, scaling=True)
        force = np.array([values[s] for s in self.config.signals], dtype=float)
        counter = int(values[self.config.counter]) if self.config.counter else -1
        status = int(values[self.config.status]) if self.config.status else 0
        return force, counter, status

    def counter_of(self, data: bytes) -> int:
        """The rolling counter of one frame (-1: the sensor has none)."""
        return self.decode(data)[1]

    def encode(self, force, counter: int, status: int = 0) -> bytes:
        """One frame for `force` (N); beyond full scale the reading saturates and the
        overload bit is set, as a real sensor does."""
        force = np.asarray(force, dtype=float)
        if not np.all(np.isfinite(force)):
            raise ScalingError(f"non-finite force {force}")
        if np.any(np.abs(force) > self.full_scale):
            status |= self.OVERLOAD
            force = np.clip(force, -self.full_scale, self.full_scale)
        values = {s.name: 0 for s in self.message.signals}
        values.update({name: float(f) for name, f in zip(self.config.signals, force)})
        if self.config.counter:
            values[self.config.counter] = counter % 256
        if self.config.status:
            values[self.config.status] = status
        return self.message.encode(values, scaling=True, strict=True)


def _fit(value: int, limits: tuple[int, int], what: str) -> int:
    if not limits[0] <= value <= limits[1]:
        raise ScalingError(f"{what} {value} is outside [{limits[0]}, {limits[1]}]")
    return int(value)
