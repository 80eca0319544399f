"""Bus budget: the bit load of one arm's cycle, and the refusal of a configuration
that does not fit.

Frame lengths are worst case: a classical CAN data frame with an 11-bit identifier has
47 bits of framing (interframe space included) plus 8 per data byte, and bit stuffing
adds at most one bit per four of the 34 + 8n stuffed bits (Davis et al., "Controller
Area Network (CAN) schedulability analysis: refuted, revisited and revised", 2007).
The load is averaged over the PDO schedule: the statusword/torque TPDO goes every
``status_every`` SYNCs. EMCY and SDO traffic are sporadic and not counted.
"""
from __future__ import annotations

from dataclasses import dataclass

from orchestrator.cosim import CosimError

from .config import BusConfig
from .pdo import COMPACT


class BusLoadError(CosimError):
    """A configuration's cyclic traffic exceeds the bus budget."""


def frame_bits(data_bytes: int) -> int:
    """Worst-case bits on the wire of one standard-id data frame with `data_bytes` bytes."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"a classical CAN frame carries 0-8 data bytes, not {data_bytes}")
    return 47 + 8 * data_bytes + (34 + 8 * data_bytes - 1) // 4


@dataclass(frozen=True)
class BusLoad:
    """The cyclic load of one bus, item by item."""
    items: tuple[tuple[str, float], ...]  # (what, bits per cycle, averaged over the schedule)
    bitrate: int
    cycle: float                          # s

    @property
    def bits_per_cycle(self) -> float:
        return sum(b for _, b in self.items)

    @property
    def fraction(self) -> float:
        return self.bits_per_cycle / (self.bitrate * self.cycle)

    def describe(self) -> str:
        parts = ", ".join(f"{what} {bits:.1f}" for what, bits in self.items)
        return (f"{self.fraction:.1%} of {self.bitrate / 1000:g} kbit/s at {1 / self.cycle:g} Hz "
                f"({self.bits_per_cycle:.1f} bits per cycle: {parts})")


def cycle_load(config: BusConfig, cycle: float, *, sensor_bytes: int = 8, layout=COMPACT) -> BusLoad:
    """The cyclic bit load of `config` at cycle time `cycle` (s) with PDO `layout`."""
    n = config.joints
    heartbeat_per_cycle = cycle * 1000 / config.safety.heartbeat_ms
    items = [("SYNC", frame_bits(1))]
    for pdo in layout:
        every = config.status_every if pdo.every_status else 1
        items.append((f"{pdo.name} x{n}", n * frame_bits(pdo.bytes) / every))
    items.append(("force sensor", frame_bits(sensor_bytes)))
    items.append((f"heartbeats x{n + 1}", (n + 1) * frame_bits(1) * heartbeat_per_cycle))
    return BusLoad(tuple(items), config.bitrate, cycle)


def check(config: BusConfig, cycle: float, *, sensor_bytes: int = 8, layout=COMPACT) -> BusLoad:
    """The load, or ``BusLoadError`` if it is above ``config.max_bus_load``."""
    load = cycle_load(config, cycle, sensor_bytes=sensor_bytes, layout=layout)
    if load.fraction > config.max_bus_load:
        raise BusLoadError(f"bus {config.channel}: the cyclic traffic needs {load.describe()}, above the limit of "
                           f"{config.max_bus_load:.0%}; use fewer joints per bus, a longer cycle, a higher bitrate "
                           f"or a larger status_every")
    return load
