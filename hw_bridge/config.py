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
    link_lengths  m, for the kinematics helper that gives x and xd (default [0.32, 0.28])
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
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.scenario import ScenarioError

DATA = Path(__file__).resolve().parent / "data"
DRIVE_EDS = DATA / "exo_drive.eds"
SENSOR_DBC = DATA / "ft_sensor.dbc"
COUNTS_PER_LINE = 4  # quadrature


@dataclass(frozen=True)
class SensorConfig:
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
    interface: str
    channel: str
    node_ids: tuple[int, ...]
    gear_ratio: tuple[float, ...]
    rated_torque: tuple[float, ...]
    max_torque: tuple[float, ...]
    bitrate: int = 1_000_000
    encoder_lines: int = 2048
    link_lengths: tuple[float, ...] = (0.32, 0.28)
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
        """Every COB-ID this bridge transmits: on a bus that echoes (udp_multicast), a
        received frame with one of these ids is our own."""
        ids = {0x000, 0x080, 0x700 + self.master_id}
        for n in self.node_ids:
            ids |= {0x200 + n, 0x600 + n}
        return ids


def parse(options: dict, source, where: str) -> BusConfig:
    """Validate an arm's ``can`` table; errors name ``where.key``."""
    def err(key, reason):
        return ScenarioError(source, f"{where}.{key}", reason)

    allowed = ("interface", "channel", "bitrate", "node_ids", "gear_ratio", "encoder_lines", "rated_torque",
               "max_torque", "link_lengths", "master_id", "max_bus_load", "status_every", "force_sensor", "safety")
    _unknown(options, allowed, err)
    for key in ("interface", "channel"):
        if not isinstance(options.get(key), str) or not options[key]:
            raise err(key, f"must be a non-empty string, got {options.get(key)!r}")
    node_ids = _int_list(options, "node_ids", err, lo=1, hi=127)
    if len(set(node_ids)) != len(node_ids):
        raise err("node_ids", f"node ids must be distinct, got {list(node_ids)}")
    n = len(node_ids)
    kw = dict(interface=options["interface"], channel=options["channel"], node_ids=node_ids,
              gear_ratio=_positive_list(options, "gear_ratio", n, err),
              rated_torque=_positive_list(options, "rated_torque", n, err),
              max_torque=_positive_list(options, "max_torque", n, err))
    if "bitrate" in options:
        kw["bitrate"] = _int(options, "bitrate", err, lo=10_000, hi=1_000_000)
    if "encoder_lines" in options:
        kw["encoder_lines"] = _int(options, "encoder_lines", err, lo=1, hi=1 << 20)
    if "link_lengths" in options:
        kw["link_lengths"] = _positive_list(options, "link_lengths", 2, err)
    if "master_id" in options:
        kw["master_id"] = _int(options, "master_id", err, lo=1, hi=127)
        if kw["master_id"] in node_ids:
            raise err("master_id", f"{kw['master_id']} is also a drive's node id")
    if "max_bus_load" in options:
        kw["max_bus_load"] = _float(options, "max_bus_load", err, lo=0.0, hi=1.0)
    if "status_every" in options:
        kw["status_every"] = _int(options, "status_every", err, lo=1, hi=240)
    for i, (tau, rated, ratio) in enumerate(zip(kw["max_torque"], kw["rated_torque"], kw["gear_ratio"])):
        if tau / (rated * ratio) * 1000 > 0x7FFF:
            raise err("max_torque", f"joint {i + 1}: {tau} N.m is {tau / (rated * ratio):.0f} x the rated joint "
                      "torque, beyond 0x6072's per-mille range")
    sensor = options.get("force_sensor", {})
    if not isinstance(sensor, dict):
        raise err("force_sensor", "must be a table")
    kw["sensor"] = _sensor(sensor, source, where + ".force_sensor")
    safety = options.get("safety", {})
    if not isinstance(safety, dict):
        raise err("safety", "must be a table")
    kw["safety"] = _safety(safety, source, where + ".safety")
    return BusConfig(**kw)


def _sensor(table, source, where) -> SensorConfig:
    def err(key, reason):
        return ScenarioError(source, f"{where}.{key}", reason)
    _unknown(table, ("dbc", "frame", "signals", "counter", "status", "max_force"), err)
    kw = {}
    if "dbc" in table:
        path = Path(table["dbc"]) if isinstance(table["dbc"], str) else None
        if path is None:
            raise err("dbc", "must be a path")
        path = path if path.is_absolute() else (Path(source).parent / path).resolve()
        if not path.is_file():
            raise err("dbc", f"{path} does not exist")
        kw["dbc"] = path
    for key in ("frame", "counter", "status"):
        if key in table:
            if not isinstance(table[key], str):
                raise err(key, f"must be a string, got {table[key]!r}")
            kw[key] = table[key]
    if "signals" in table:
        sig = table["signals"]
        if not (isinstance(sig, list) and len(sig) == 2 and all(isinstance(s, str) for s in sig)):
            raise err("signals", f"must name the two task-space force signals, got {sig!r}")
        kw["signals"] = tuple(sig)
    if "max_force" in table:
        kw["max_force"] = _float(table, "max_force", err, lo=0.0, hi=math.inf)
    config = SensorConfig(**kw)
    import cantools
    try:
        frame = cantools.database.load_file(str(config.dbc)).get_message_by_name(config.frame)
    except KeyError:
        raise err("frame", f"{config.frame!r} is not a frame of {config.dbc}") from None
    except Exception as e:  # cantools raises its own parse errors
        raise err("dbc", f"cannot read {config.dbc}: {e}") from None
    names = {s.name for s in frame.signals}
    for sig in config.signals:
        if sig not in names:
            raise err("signals", f"{sig!r} is not a signal of {config.frame} (has {', '.join(sorted(names))})")
    for key in ("counter", "status"):
        if getattr(config, key) and getattr(config, key) not in names:
            raise err(key, f"{getattr(config, key)!r} is not a signal of {config.frame}")
    return config


def _safety(table, source, where) -> SafetyConfig:
    def err(key, reason):
        return ScenarioError(source, f"{where}.{key}", reason)
    names = SafetyConfig.__dataclass_fields__
    _unknown(table, tuple(names), err)
    kw = {k: (_float(table, k, err, lo=0.05, hi=1.0) if k == "deadline" else _int(table, k, err, lo=1, hi=100_000))
          for k in table}
    config = SafetyConfig(**kw)
    if config.heartbeat_timeout_ms <= config.heartbeat_ms:
        raise err("heartbeat_timeout_ms", f"{config.heartbeat_timeout_ms} ms must exceed the producer time "
                  f"{config.heartbeat_ms} ms")
    return config


def _unknown(table, allowed, err):
    for key in table:
        if key not in allowed:
            raise err(key, f"unknown key (allowed: {', '.join(allowed)})")


def _int(table, key, err, *, lo, hi) -> int:
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise err(key, f"must be an integer in [{lo}, {hi}], got {v!r}")
    return v


def _float(table, key, err, *, lo, hi) -> float:
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo < v <= hi:
        raise err(key, f"must be a finite number in ({lo:g}, {hi:g}], got {v!r}")
    return float(v)


def _int_list(table, key, err, *, lo, hi) -> tuple[int, ...]:
    v = table.get(key)
    if not (isinstance(v, list) and v and all(isinstance(x, int) and not isinstance(x, bool) and lo <= x <= hi
                                              for x in v)):
        raise err(key, f"must be a non-empty list of integers in [{lo}, {hi}], got {v!r}")
    return tuple(v)


def _positive_list(table, key, n, err) -> tuple[float, ...]:
    v = table.get(key)
    ok = isinstance(v, list) and len(v) == n and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0 for x in v)
    if not ok:
        raise err(key, f"must be a list of {n} positive numbers (one per drive), got {v!r}")
    return tuple(float(x) for x in v)
