"""The safety supervisor: the bridge's first duty.

Nothing reaches a drive unless it passes here: every torque is finite and within the
joint's limit, or the cycle sends quick stop and zero torque instead. Watchdogs count
consecutive bad cycles; crossing a bound trips the supervisor, and from that cycle on
the bridge sends quick stop with zero torque for ``stop_cycles`` cycles, then the run
ends. Every event is kept with its cycle and time, for the log and the results.
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass

from orchestrator.errors import CosimError

log = logging.getLogger("hw_bridge")

# watchdog kinds, as they appear in the results
TPDO_MISSING, HEARTBEAT_LOST, DRIVE_FAULT, EMCY = "tpdo_missing", "heartbeat_lost", "drive_fault", "emcy"
SENSOR_MISSING, SENSOR_IMPLAUSIBLE, SENSOR_STALLED = "sensor_missing", "sensor_implausible", "sensor_stalled"
BARRIER_VIOLATION, DEADLINE_OVERRUN, TORQUE_REJECTED = "barrier_violation", "deadline_overrun", "torque_rejected"
SEND_ERROR, EXCEPTION, INTERRUPTED = "send_error", "exception", "interrupted"
END = "end"  # not a fault: the run is complete, and the arm is stopped the same safe way


class SafetyError(CosimError):
    """An operation the supervisor does not allow (e.g. stepping before arming)."""


@dataclass
class Event:
    cycle: int
    time: float        # s of simulation time (cycle * step)
    kind: str
    detail: str
    trip: bool         # True when this event started the safe stop

    def as_dict(self) -> dict:
        return asdict(self)


class Supervisor:
    """Consecutive-cycle counters, the torque gate and the trip state of one bus."""

    def __init__(self, name: str, max_torque, stop_cycles: int, step_size: float):
        self.name = name
        self.max_torque = [float(m) for m in max_torque]
        self.stop_cycles = stop_cycles
        self.h = step_size
        self.events: list[Event] = []
        self.tripped: Event | None = None
        self.stop_left = 0
        self._runs: dict[str, int] = {}

    def note(self, cycle: int, kind: str, detail: str) -> None:
        """Record an event that does not stop the arm (e.g. one missing frame)."""
        self.events.append(Event(cycle, cycle * self.h, kind, detail, False))
        log.info("%s: cycle %d: %s: %s", self.name, cycle, kind, detail)

    def trip(self, cycle: int, kind: str, detail: str) -> None:
        """Start the safe stop (the first trip wins; later ones are recorded)."""
        first = self.tripped is None
        event = Event(cycle, cycle * self.h, kind, detail, first)
        self.events.append(event)
        if first:
            self.tripped = event
            self.stop_left = self.stop_cycles
            log.error("%s: cycle %d: %s: %s -> quick stop, zero torque", self.name, cycle, kind, detail)

    def count(self, cycle: int, kind: str, bad: bool, bound: int, detail) -> None:
        """A watchdog: trip once `kind` has been bad for `bound` consecutive cycles.
        `detail` is a string or a callable giving one (formatted only when needed)."""
        if not bad:
            self._runs[kind] = 0
            return
        run = self._runs[kind] = self._runs.get(kind, 0) + 1
        if run == 1 and bound > 1:
            self.note(cycle, kind, detail() if callable(detail) else detail)
        if run == bound:
            self.trip(cycle, kind, f"{detail() if callable(detail) else detail} ({bound} consecutive cycles)")

    def gate(self, cycle: int, tau) -> list[float] | None:
        """The torque to send, or None (and a trip) if any element is not finite or
        beyond its joint's limit."""
        for i, (t, m) in enumerate(zip(tau, self.max_torque)):
            if not math.isfinite(t):
                self.trip(cycle, TORQUE_REJECTED, f"joint {i + 1}: torque command {t} is not finite")
                return None
            if abs(t) > m:
                self.trip(cycle, TORQUE_REJECTED, f"joint {i + 1}: torque command {t:.6g} N.m beyond the limit "
                          f"{m:g} N.m")
                return None
        return [float(t) for t in tau]

    @property
    def stopping(self) -> bool:
        return self.tripped is not None
