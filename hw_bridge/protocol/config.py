"""The ``can`` table of an arm instance: bus, drives, force sensor, safety limits.

Schema (every key is checked; unknown keys are errors naming the field)::

    [instances.ARM.can]
    interface     python-can interface: "socketcan", "virtual", "udp_multicast", ...
    channel       e.g. "can0", a virtual channel name, or a multicast group ("group:port" gives
                  udp_multicast buses their own port, so that they do not hear each other)
    bitrate       bit/s (default 1_000_000)
    node_ids      CANopen node id of each joint's drive, e.g. [1, 2]
    gear_ratio    joint : motor reduction per joint, e.g. [100, 100]
    encoder_lines lines per motor revolution (x4 quadrature; default 2048)
    rated_torque  motor rated torque per drive, N.m (written to 0x6076 in mN.m)
    max_torque    joint torque limit per joint, N.m (written to 0x6072 in per-mille)
    master_id     node id of this bridge's heartbeat (default 127)
    max_bus_load  refuse a configuration whose bus load is above this fraction (0.70)
    status_every  the statusword + torque-actual TPDO is sent every N-th SYNC (10)
    [instances.ARM.can.force_sensor]
    dbc           DBC file describing the sensor's frames (relative to the scenario)
    frame         the frame carrying the forces (default "FT_FORCE")
    signals       signal names of the task-space force components (default ["Fx", "Fy"])
    counter       rolling-counter signal, or "" for none (default "Counter")
    status        status signal (bit 0 overload, bit 1 fault), or "" (default "Status")
    max_force     N; a larger |F| is implausible (default 150)
    [instances.ARM.can.safety]
    tpdo_missing_cycles, sensor_missing_cycles, stall_cycles, overrun_cycles,
    heartbeat_ms, heartbeat_timeout_ms, stop_cycles, deadline (fraction of the cycle)

The arm's geometry is not here: the kinematics helper takes it from the arm instance's
parameters (its FMU's start values and the scenario's overrides), the same values the
simulated exoskeleton's physics uses. Nor are the human wearing the arm and its
controller: ``hil.plan`` finds them by the wiring (the instance that drives the arm's
``u``, the one that drives its ``tau``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

from orchestrator.cosim import Table

from ..files import SENSOR_DBC, sensor_frame

COUNTS_PER_LINE = 4  # quadrature
PER_DRIVE = " (one per drive)"


@dataclass(frozen=True)
class SensorConfig:
    """The force sensor: its DBC frame and signals, and the plausibility limit."""
    dbc: Path = SENSOR_DBC
    frame: str = "FT_FORCE"
    signals: tuple[str, ...] = ("Fx", "Fy")
    counter: str = "Counter"
    status: str = "Status"
    max_force: float = 150.0


@dataclass(frozen=True)
class SafetyConfig:
    """Watchdog bounds, in cycles unless the name says otherwise. The reaction to each
    (quick stop, then zero torque) starts in the cycle the bound is crossed."""
    tpdo_missing_cycles: int = 3     # consecutive cycles without a drive's position TPDO
    sensor_missing_cycles: int = 3   # consecutive cycles without a valid force frame
    stall_cycles: int = 5            # consecutive force frames with an unchanged counter
    overrun_cycles: int = 5          # consecutive cycles that missed their deadline
    heartbeat_ms: int = 20           # producer time of the drives and of this bridge
    heartbeat_timeout_ms: int = 100  # a drive silent this long is lost (consumer time)
    stop_cycles: int = 5             # cycles of quick stop + zero torque before disabling
    deadline: float = 0.8            # TPDOs must arrive within this fraction of the cycle


@dataclass(frozen=True)
class BusConfig:
    """One arm's bus: interface, drives, scaling, budget, sensor and safety bounds."""
    interface: str
    channel: str
    node_ids: tuple[int, ...]
    gear_ratio: tuple[float, ...]
    rated_torque: tuple[float, ...]
    max_torque: tuple[float, ...]
    bitrate: int = 1_000_000
    encoder_lines: int = 2048
    master_id: int = 127
    max_bus_load: float = 0.70
    status_every: int = 10
    sensor: SensorConfig = field(default_factory=SensorConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    @property
    def joints(self) -> int:
        return len(self.node_ids)

    @property
    def counts_per_rad(self) -> tuple[float, ...]:
        """Encoder counts (at the motor) per joint radian."""
        return tuple(self.encoder_lines * COUNTS_PER_LINE * n / (2 * math.pi) for n in self.gear_ratio)

    def own_cob_ids(self) -> set[int]:
        """Every COB-ID this bridge transmits (NMT, SYNC, its heartbeat, the RPDOs and
        SDO requests): on a bus that echoes (udp_multicast), a received frame with one
        of these ids is our own."""
        ids = {0x000, 0x080, 0x700 + self.master_id}
        for n in self.node_ids:
            ids |= {0x200 + n, 0x600 + n}
        return ids


# the keys that have defaults in the dataclasses; each is validated only when present
_OPTIONAL = {"bitrate": dict(lo=10_000, hi=1_000_000), "encoder_lines": dict(lo=1, hi=1 << 20),
             "master_id": dict(lo=1, hi=127), "status_every": dict(lo=1, hi=240)}
KEYS = ("interface", "channel", "bitrate", "node_ids", "gear_ratio", "encoder_lines", "rated_torque",
        "max_torque", "master_id", "max_bus_load", "status_every", "force_sensor", "safety")


def parse(table: Table) -> BusConfig:
    """Validate an arm's ``can`` table.

    Parameters
    ----------
    table : the table, where it sits (``instances.ARM.can``) and its file

    Returns
    -------
    The bus, drives, sensor and safety configuration.

    Raises
    ------
    ScenarioError
        Naming the field (``instances.ARM.can.KEY``) and the reason.
    """
    table.only(*KEYS)
    node_ids = table.integers("node_ids", lo=1, hi=127)
    if len(set(node_ids)) != len(node_ids):
        raise table.error("node_ids", f"node ids must be distinct, got {list(node_ids)}")
    n = len(node_ids)
    kw = dict(interface=table.string("interface", nonempty=True), channel=table.string("channel", nonempty=True),
              node_ids=node_ids, **{key: table.numbers(key, length=n, positive=True, what=PER_DRIVE)
                                    for key in ("gear_ratio", "rated_torque", "max_torque")})
    kw.update({key: table.integer(key, **bounds) for key, bounds in _OPTIONAL.items() if key in table})
    if kw.get("master_id") in node_ids:
        raise table.error("master_id", f"{kw['master_id']} is also a drive's node id")
    if "max_bus_load" in table:
        kw["max_bus_load"] = table.number("max_bus_load", lo=0.0, hi=1.0, lo_open=True)
    for i, (tau, rated, ratio) in enumerate(zip(kw["max_torque"], kw["rated_torque"], kw["gear_ratio"])):
        if tau / (rated * ratio) * 1000 > 0x7FFF:
            raise table.error("max_torque", f"joint {i + 1}: {tau} N.m is {tau / (rated * ratio):.0f} x the rated "
                              "joint torque, beyond 0x6072's per-mille range")
    return BusConfig(**kw, sensor=_sensor(table.table("force_sensor")), safety=_safety(table.table("safety")))


def _sensor(table: Table) -> SensorConfig:
    table.only(*(f.name for f in fields(SensorConfig)))
    kw = {key: table.string(key) for key in ("frame", "counter", "status") if key in table}
    if "dbc" in table:
        kw["dbc"] = table.path("dbc")
    if "signals" in table:
        kw["signals"] = tuple(table.strings("signals", length=2))
    if "max_force" in table:
        kw["max_force"] = table.number("max_force", lo=0.0, lo_open=True)
    config = SensorConfig(**kw)
    try:
        frame = sensor_frame(config.dbc, config.frame)
    except KeyError:
        raise table.error("frame", f"{config.frame!r} is not a frame of {config.dbc}") from None
    except Exception as e:  # cantools raises its own parse errors
        raise table.error("dbc", f"cannot read {config.dbc}: {e}") from None
    names = {s.name for s in frame.signals}
    for sig in config.signals:
        if sig not in names:
            raise table.error("signals", f"{sig!r} is not a signal of {config.frame} (has {', '.join(sorted(names))})")
    for key in ("counter", "status"):
        if getattr(config, key) and getattr(config, key) not in names:
            raise table.error(key, f"{getattr(config, key)!r} is not a signal of {config.frame}")
    return config


def _safety(table: Table) -> SafetyConfig:
    table.only(*(f.name for f in fields(SafetyConfig)))
    kw = {k: table.number(k, lo=0.05, hi=1.0, lo_open=True) if k == "deadline" else
          table.integer(k, lo=1, hi=100_000) for k in table.keys()}
    config = SafetyConfig(**kw)
    if config.heartbeat_timeout_ms <= config.heartbeat_ms:
        raise table.error("heartbeat_timeout_ms", f"{config.heartbeat_timeout_ms} ms must exceed the producer time "
                          f"{config.heartbeat_ms} ms")
    return config
