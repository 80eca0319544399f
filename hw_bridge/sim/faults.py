"""Faults to inject, in run cycles (cycle 0 is the first SYNC after the drives were
enabled, the bridge's first run cycle): on the simulated bus by the simulated exoskeleton (``FaultPlan``), and on
the bridge's side of it, send errors (``FaultyBus``) and loop overruns (``LoopStall``,
an observer of the engine's runner). Two faults of the drives act at arming, before
cycle 0: ``sdo_timeout`` (a drive's SDO server goes silent) and ``refuse_enable`` (a
drive that does not enter OPERATION ENABLED). For a drive, arming begins with the first
heartbeat of the bridge it receives: the bridge sends none before it arms."""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, fields

import can

from orchestrator.cosim import Observer

BRIDGE_SIDE = ("send_errors", "loop_stall")  # faults the bridge's process injects, not the device
MAX_SECONDS = 10.0  # the longest delay or loop stall that can be injected


@dataclass
class FaultPlan:
    """Every field is off by default (None; 0 for ``drop``). ``SHAPES`` gives each
    field's elements; ``from_dict`` and ``check`` validate them."""
    drop: float = 0.0                         # probability that each drive or sensor frame is lost
    burst: tuple[int, int] | None = None      # (first cycle, cycles): every frame lost
    delay: tuple[int, int, float] | None = None  # (first cycle, cycles, seconds): frames sent late
    drive_fault: tuple[int, int] | None = None   # (cycle, node id): the drive faults, with EMCY
    emcy: tuple[int, int] | None = None       # (cycle, node id): an EMCY alone (a warning)
    sensor_stall: int | None = None           # cycle from which the sensor repeats its last frame
    sensor_silent: int | None = None          # cycle from which the sensor sends nothing
    sensor_spike: int | None = None           # cycle at which the sensor reads beyond full scale
    wrong_length: int | None = None           # cycle from which position TPDOs are one byte short
    heartbeat_loss: int | None = None         # cycle at which the drives stop their heartbeat
    sdo_timeout: tuple[int, int] | None = None  # (node id, n): silent from its n-th SDO request of the arming
    refuse_enable: int | None = None          # node id: the drive stays SWITCHED ON when told to enable operation
    send_errors: tuple[int, int] | None = None   # bridge side: (first cycle, cycles) every send fails
    loop_stall: tuple[int, int, float] | None = None  # loop side: (first cycle, cycles, seconds) of extra work
    seed: int = 1

    @classmethod
    def from_dict(cls, table: dict, *, node_ids=None, cycles: int | None = None) -> "FaultPlan":
        """From ``{fault: value}`` (lists for the tuples), as ``--fault`` and a child's
        spec give it, every value validated (``parse``), against the arm's `node_ids`
        and the run's number of `cycles` when given.

        Raises
        ------
        ValueError
            A name that is not a fault, or ``NAME=VALUE: the reason`` for a bad value.
        """
        unknown = set(table) - set(SHAPES)
        if unknown:
            raise ValueError(f"unknown fault(s) {sorted(unknown)} (known: {', '.join(SHAPES)})")
        values = {}
        for name, value in table.items():
            try:
                values[name] = parse(name, value, node_ids=node_ids, cycles=cycles)
            except ValueError as e:
                raise ValueError(f"{name}={show(value)}: {e}") from None
        return cls(**values)

    def check(self, *, node_ids=None, cycles: int | None = None) -> None:
        """Validate every field as ``from_dict`` does (for a plan built in code)."""
        FaultPlan.from_dict(asdict(self), node_ids=node_ids, cycles=cycles)

    def device_side(self) -> dict:
        """The faults the simulated exoskeleton injects, as a dict for a child's spec."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in BRIDGE_SIDE}

    def first_run_cycle(self) -> int | None:
        """The first run cycle in which a fault of the device's acts on the bus (None: none
        does; the arming's faults act before cycle 0, the bridge's are not the device's)."""
        starts = [0] if self.drop else []
        for name in ("burst", "delay", "drive_fault", "emcy"):
            if (value := getattr(self, name)) is not None:
                starts.append(value[0])
        starts += [c for c in (self.sensor_stall, self.sensor_silent, self.sensor_spike, self.wrong_length,
                               self.heartbeat_loss) if c is not None]
        return min(starts, default=None)

    def given(self) -> list[str]:
        """The faults that are on."""
        return [f.name for f in fields(self) if f.name != "seed" and getattr(self, f.name) != f.default]


# each fault's elements: one for a scalar, several for a list
SHAPES = {"drop": ("probability",), "burst": ("first cycle", "cycles"),
          "delay": ("first cycle", "cycles", "seconds"), "drive_fault": ("cycle", "node id"),
          "emcy": ("cycle", "node id"), "sensor_stall": ("cycle",), "sensor_silent": ("cycle",),
          "sensor_spike": ("cycle",), "wrong_length": ("cycle",), "heartbeat_loss": ("cycle",),
          "sdo_timeout": ("node id", "request"), "refuse_enable": ("node id",),
          "send_errors": ("first cycle", "cycles"), "loop_stall": ("first cycle", "cycles", "seconds"),
          "seed": ("seed",)}
assert list(SHAPES) == [f.name for f in fields(FaultPlan)]


def show(value) -> str:
    """A fault's value as it would be written on the command line."""
    try:
        return json.dumps(list(value) if isinstance(value, tuple) else value)
    except (TypeError, ValueError):
        return repr(value)


def parse(name: str, value, *, node_ids=None, cycles: int | None = None):
    """Fault `name`'s `value`, validated: the value ``FaultPlan`` holds (a tuple for a
    list). None is "off" (0 for ``drop``, and ``seed`` cannot be off).

    Parameters
    ----------
    node_ids : the arm's drives, which a node id must be one of (not checked if None)
    cycles : the run's number of cycles, which a cycle must be within (not checked if None)

    Raises
    ------
    ValueError
        Naming what is wrong with the value (not the fault: ``from_dict`` adds it).
    """
    shape = SHAPES[name]
    if value is None and name != "seed":
        return 0.0 if name == "drop" else None
    if len(shape) == 1:
        if isinstance(value, (list, tuple)):
            raise ValueError(f"expected one {shape[0]}, not a list")
        return _element(shape[0], value, node_ids, cycles)
    if not isinstance(value, (list, tuple)) or len(value) != len(shape):
        raise ValueError(f"expected [{', '.join(shape)}]")
    return tuple(_element(kind, v, node_ids, cycles) for kind, v in zip(shape, value))


def _element(kind: str, value, node_ids, cycles):
    if kind in ("probability", "seconds"):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{kind} {show(value)} is not a finite number")
        if kind == "probability" and not 0.0 <= value <= 1.0:
            raise ValueError(f"probability {value:g} is not in [0, 1]")
        if kind == "seconds" and not 0.0 < value <= MAX_SECONDS:
            raise ValueError(f"{value:g} s is not in (0, {MAX_SECONDS:g}] s")
        return float(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{kind} {show(value)} is not an integer")
    if kind.endswith("cycle"):
        if value < 0:
            raise ValueError(f"{kind} {value} is negative (cycle 0 is the first run cycle)")
        if cycles is not None and value >= cycles:
            raise ValueError(f"{kind} {value} is not in the run (cycles 0 to {cycles - 1})")
    elif kind == "cycles" and value < 1:
        raise ValueError(f"{value} cycles: at least 1")
    elif kind == "request" and value < 1:
        raise ValueError(f"request {value}: the arming's first SDO request is 1")
    elif kind == "node id" and node_ids is not None and value not in node_ids:
        raise ValueError(f"node id {value} is not one of the arm's drives (node_ids {list(node_ids)})")
    elif kind == "seed" and value < 0:
        raise ValueError(f"seed {value} is negative")
    return value


class FaultyBus(can.BusABC):
    """The bridge's bus with send errors: every send in run cycles [first, first + cycles)
    raises ``can.CanOperationError``; `cycle` tells the current run cycle (the run's
    ``Pacer.cycle``: -1 before the first)."""

    def __init__(self, inner: can.BusABC, first: int, cycles: int, cycle):
        self.inner, self.first, self.cycles, self.cycle = inner, first, cycles, cycle
        self.failed = 0
        super().__init__(channel=getattr(inner, "channel_info", "faulty"))

    def send(self, msg: can.Message, timeout=None) -> None:
        if self.first <= self.cycle() < self.first + self.cycles:
            self.failed += 1
            raise can.CanOperationError(f"injected send error in cycle {self.cycle()}")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), False

    def fileno(self) -> int:
        return self.inner.fileno()

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


class LoopStall(Observer):
    """A loop overrun: after each step of cycles [first, first + cycles), the loop
    stalls `seconds` (a slow computation in the loop). `cycle` tells the current run
    cycle."""

    every_step = True

    def __init__(self, first: int, cycles: int, seconds: float, cycle):
        self.first, self.cycles, self.seconds, self.cycle = first, cycles, seconds, cycle

    def step_complete(self, step: int, time_: float) -> None:
        if self.first <= self.cycle() < self.first + self.cycles:
            time.sleep(self.seconds)
