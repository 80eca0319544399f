"""The safety supervisor: the bridge's first duty.

Nothing reaches a drive unless it passes here: every torque is finite and within the
joint's limit, or the cycle sends quick stop and zero torque instead. The watchdogs
(``Watchdogs``) look at every cycle and count consecutive bad ones; crossing a bound
trips the ``Supervisor``, and from that cycle on the bridge sends quick stop with zero
torque for ``stop_cycles`` cycles, then the run ends. Every event is kept with its cycle
and time, for the log and the results.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass

import numpy as np
from canopen.nmt import NMT_STATES
from canopen.profiles.p402 import State402

from orchestrator.cosim import CosimError

log = logging.getLogger("hw_bridge")

# watchdog kinds, as they appear in the results
TPDO_MISSING, HEARTBEAT_LOST, DRIVE_FAULT, EMCY = "tpdo_missing", "heartbeat_lost", "drive_fault", "emcy"
SENSOR_MISSING, SENSOR_IMPLAUSIBLE, SENSOR_STALLED = "sensor_missing", "sensor_implausible", "sensor_stalled"
BARRIER_VIOLATION, DEADLINE_OVERRUN, TORQUE_REJECTED = "barrier_violation", "deadline_overrun", "torque_rejected"
SEND_ERROR, EXCEPTION, INTERRUPTED = "send_error", "exception", "interrupted"
SIMULATOR_EXITED = "simulator_exited"  # the simulated exoskeleton's process ended during the run (--simulate)
END = "end"  # not a fault: the run is complete, and the arm is stopped the same safe way
# the arming's roll-back: why it failed, then each drive it touched, last first
ARMING_FAILED, DISABLED, DISABLE_FAILED = "arming_failed", "disabled", "disable_failed"
LEFT_TO_CONSUMER, NOT_MONITORED = "left_to_consumer", "not_monitored"

# statusword bit 3, set in FAULT and FAULT REACTION ACTIVE: canopen's pattern of FAULT is that bit alone
FAULT_BIT = State402.SW_MASK["FAULT"][1]


# ---------------------------------------------------------------- the events' words
# One function or text per message, shared by these watchdogs and the C core's
# (hw_bridge/core/watchdogs.py words its events with them).
OVERRUN_DETAIL = "the cycle started past its deadline"
BARRIER_DETAIL = "the controller reports a barrier violation"
SENSOR_MISSING_DETAIL = "no valid force frame by the deadline"


def counted(detail: str, bound: int) -> str:
    """The detail of a trip by a count (``Supervisor.count``)."""
    return f"{detail} ({bound} consecutive cycles)"


def torque_rejected(joint: int, tau: float, limit: float) -> str:
    """Joint `joint` (0-based) commanded `tau`, not finite or beyond `limit` N.m."""
    if not math.isfinite(tau):
        return f"joint {joint + 1}: torque command {tau} is not finite"
    return f"joint {joint + 1}: torque command {tau:.6g} N.m beyond the limit {limit:g} N.m"


def send_failed(what: str, reason) -> str:
    """The cycle's first failed send: `what` ("SYNC", "RPDO", "heartbeat") and why."""
    return f"sending {what} failed: {reason}"


def tpdo_missing(node_id: int) -> str:
    return f"no position TPDO from drive {node_id} by the deadline"


def drive_fault(node_id: int, statusword: int) -> str:
    return f"drive {node_id} statusword 0x{statusword:04X} has the fault bit"


def heartbeat_lost(node_id: int, age: float | None, timeout_ms: int) -> str:
    """No heartbeat for `age` s (None: never) beyond the timeout."""
    ago = "never" if age is None else f"{age * 1e3:.0f} ms ago"
    return f"drive {node_id}: last heartbeat {ago} (timeout {timeout_ms} ms)"


def not_operational(node_id: int, state: int) -> str:
    return f"drive {node_id} reports NMT state {NMT_STATES.get(state, 'unknown')} (0x{state:02X}), not operational"


def emcy(node_id: int, error) -> str:
    """A drive's EMCY (canopen's ``EmcyError``) with a code other than 0 (no error)."""
    return (f"drive {node_id}: EMCY 0x{error.code:04X} ({error.get_desc() or 'no text'}), "
            f"error register 0x{error.register:02X}")


def emcy_overflow(count: int, kept: int) -> str:
    """More EMCY frames in one cycle than the C core keeps (hilcore.h's HC_MAX_EMCY)."""
    return f"{count} EMCY frames in one cycle, more than the {kept} kept: the others' codes are unknown"


def sensor_implausible(force, status: int, max_force: float) -> str:
    return f"force {np.round(force, 3).tolist()} N, status 0x{status:02X} (limit {max_force:g} N)"


def counter_offset(counter: int, sync: int) -> int:
    """A force frame's counter less the SYNCs sent, mod 256 (its 8-bit counter's wrap)."""
    return (counter - sync) % 256


def sensor_stalled(counter: int) -> str:
    return f"force frame counter stuck at {counter}"


class SafetyError(CosimError):
    """An operation the supervisor does not allow (e.g. stepping before arming)."""


class ArmingError(SafetyError):
    """The arming failed (``CanArm.arm``): raised once every drive it enabled is
    disabled again; the message says why, and what became of each drive."""


@dataclass
class Event:
    """One supervisor event, as the results keep it."""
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
        self.stop_from: int | None = None  # the cycle the safe stop began (a trip or the run's end)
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
            self.stop_from = cycle
            log.error("%s: cycle %d: %s: %s -> quick stop, zero torque", self.name, cycle, kind, detail)

    def stop_without_fault(self, cycle: int, kind: str, detail: str) -> None:
        """Begin the same safe stop for a reason that is not a fault (the run's end)."""
        self.note(cycle, kind, detail)
        self.stop_left = self.stop_cycles
        self.stop_from = cycle

    def stop_cycle(self, sent: bool) -> None:
        """One cycle of the safe stop; it counts only if its quick-stop RPDOs reached the bus."""
        if sent:
            self.stop_left -= 1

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
            self.trip(cycle, kind, counted(detail() if callable(detail) else detail, bound))

    def gate(self, cycle: int, tau) -> list[float] | None:
        """The torque to send, or None (and a trip) if any element is not finite or
        beyond its joint's limit."""
        for i, (t, m) in enumerate(zip(tau, self.max_torque)):
            if not math.isfinite(t) or abs(t) > m:
                self.trip(cycle, TORQUE_REJECTED, torque_rejected(i, t, m))
                return None
        return [float(t) for t in tau]

    @property
    def stopping(self) -> bool:
        return self.tripped is not None


class Watchdogs:
    """The watchdogs of one bus, cycle by cycle, feeding its supervisor: the cycle's
    start (deadline overruns), the command (the controller's barrier flag, the torque
    gate), and what the cycle received (send errors, position TPDOs, the drives' fault
    bit, heartbeats and EMCY, the force frame).

    Parameters
    ----------
    supervisor : the bus's supervisor
    config : the bus's configuration (``protocol.config.BusConfig``)
    force : the force sensor's scaling (decodes its frames)
    """

    def __init__(self, supervisor: Supervisor, config, force):
        self.supervisor, self.bounds, self.sensor, self.force = supervisor, config.safety, config.sensor, force
        self._tpdo_kind = [f"{TPDO_MISSING}:{nid}" for nid in config.node_ids]
        self._last_counter: int | None = None
        self._counter_offset: int | None = None  # force frame counter - SYNCs sent, mod 256
        self._resumed_offset: int | None = None  # the last stuck frame's, while the sensor is stalled
        self._offset_candidate: int | None = None  # the last fresh frame's, while no offset is learnt

    def expect_counter(self, cycle) -> None:
        """Tell the bus's cycle (``cycle.BusCycle``) the force frame's counter the cycles
        from now on expect: the offset the last frame kept or taught."""
        cycle.expect_counter(self.force.counter_of if self.sensor.counter else None, self._counter_offset)

    def command(self, k: int, on_time: bool, tau, violation: float) -> list[float] | None:
        """The torque cycle `k` may send, or None for quick stop with zero torque."""
        sup = self.supervisor
        sup.count(k, DEADLINE_OVERRUN, not on_time, self.bounds.overrun_cycles, OVERRUN_DETAIL)
        if sup.stopping:
            return None
        if violation > 0.5:
            sup.trip(k, BARRIER_VIOLATION, BARRIER_DETAIL)
            return None
        return sup.gate(k, tau)

    def received(self, k: int, rx, drives, now: float | None = None) -> np.ndarray | None:
        """Check what cycle `k` received (``cycle.Received``) and the drives' state at
        `now` (``time.perf_counter``'s; None: the present).

        Returns
        -------
        The force to publish (N), or None to keep the last one.
        """
        sup, bounds = self.supervisor, self.bounds
        sup.count(k, SEND_ERROR, rx.send_error is not None, bounds.tpdo_missing_cycles, lambda: rx.send_error)
        now = time.perf_counter() if now is None else now
        for i, drive in enumerate(drives):
            sup.count(k, self._tpdo_kind[i], rx.motion[i] is None, bounds.tpdo_missing_cycles,
                      lambda nid=drive.id: tpdo_missing(nid))
            if drive.statusword & FAULT_BIT:
                sup.trip(k, DRIVE_FAULT, drive_fault(drive.id, drive.statusword))
            self._heartbeat(k, drive, now)
            while drive.emcy:
                err = drive.emcy.pop(0)
                if err.code:
                    sup.trip(k, EMCY, emcy(drive.id, err))
        return self._force_frame(k, rx.sensor, rx.sync)

    def _heartbeat(self, k: int, drive, now: float) -> None:
        timeout = self.bounds.heartbeat_timeout_ms
        seen = drive.heartbeat
        if seen is None or now - seen[0] > timeout * 1e-3:
            self.supervisor.trip(k, HEARTBEAT_LOST, heartbeat_lost(drive.id, None if seen is None else now - seen[0],
                                                                   timeout))
        elif NMT_STATES.get(seen[1]) != "OPERATIONAL":
            self.supervisor.trip(k, HEARTBEAT_LOST, not_operational(drive.id, seen[1]))

    def _force_frame(self, k: int, data: bytes | None, sync: int | None) -> np.ndarray | None:
        """The force frame of cycle `k`, whose SYNC was the `sync`-th sent (None: its SYNC
        failed, so no frame of this cycle's can be here)."""
        sup, bounds, sensor = self.supervisor, self.bounds, self.sensor
        valid, publish = data is not None, None
        if valid:
            force, counter, status = self.force.decode(data)
            if status or not all(abs(f) <= sensor.max_force for f in force):  # NaN fails the test too
                sup.trip(k, SENSOR_IMPLAUSIBLE, sensor_implausible(force, status, sensor.max_force))
            else:
                publish = force
            if sensor.counter:
                # the counter advances once per SYNC the sensor receives (the SYNCs sent, not the
                # cycles: a SYNC that failed is none): a frame with another count is a stalled
                # sensor (the same count again) or a late frame of an earlier cycle
                stalled = counter == self._last_counter
                self._last_counter = counter
                late = sync is None
                if not late:
                    offset = counter_offset(counter, sync)
                    if stalled:
                        # its offset from the SYNCs is kept: a sensor whose counter ran on behind
                        # frozen frames comes back on it; one that counts on from the stuck value
                        # comes back on the last stuck frame's, which its first fresh frame may take
                        self._resumed_offset = offset
                    else:
                        if offset == self._resumed_offset:
                            self._counter_offset = offset
                        elif self._counter_offset is None:
                            # learnt from two fresh frames in a row that agree, not from the first:
                            # a first frame that was late (an earlier cycle's, in this one's window)
                            # would set it one off, and every frame on time after it would read as
                            # late, a trip sensor_missing_cycles later (issue 28's start-up stops)
                            if offset == self._offset_candidate:
                                self._counter_offset = offset
                            self._offset_candidate = offset
                        self._resumed_offset = None
                        late = self._counter_offset is not None and offset != self._counter_offset
                sup.count(k, SENSOR_STALLED, stalled, bounds.stall_cycles,
                          lambda: sensor_stalled(counter))
                valid = not late
        sup.count(k, SENSOR_MISSING, not valid, bounds.sensor_missing_cycles, SENSOR_MISSING_DETAIL)
        return publish
