"""Faults to inject, in run cycles (cycle k = the k-th SYNC after the drives were
enabled): on the simulated bus by the simulated exoskeleton (``FaultPlan``), and on
the bridge's side of it, send errors (``FaultyBus``) and loop overruns (``LoopStall``,
an observer of the engine's runner)."""
from __future__ import annotations

import time
from dataclasses import dataclass, fields

import can

from orchestrator.cosim import Observer

BRIDGE_SIDE = ("send_errors", "loop_stall")  # faults the bridge's process injects, not the device


@dataclass
class FaultPlan:
    """Every field is off by default."""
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
    send_errors: tuple[int, int] | None = None   # bridge side: (first cycle, cycles) every send fails
    loop_stall: tuple[int, int, float] | None = None  # loop side: (first cycle, cycles, seconds) of extra work
    seed: int = 1

    @classmethod
    def from_dict(cls, table: dict) -> "FaultPlan":
        """From ``{fault: value}`` (lists for the tuples), as ``--fault`` and a child's spec give it.

        Raises
        ------
        ValueError
            A name that is not a fault.
        """
        names = [f.name for f in fields(cls)]
        unknown = set(table) - set(names)
        if unknown:
            raise ValueError(f"unknown fault(s) {sorted(unknown)} (known: {', '.join(names)})")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in table.items()})

    def device_side(self) -> dict:
        """The faults the simulated exoskeleton injects, as a dict for a child's spec."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in BRIDGE_SIDE}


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
