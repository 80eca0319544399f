"""The way down to no torque: one arm's safe stop (``StopSequence``) and the stop of
several arms together (``stop_safely``).

Every way the drives leave the run ends here: a trip during the run (the supervisor
began the stop, the stepping sent its cycles), the run's end, a signal or an exception
(``stop_safely``), and an arming that failed (``StopSequence.roll_back``). Each sends
quick stop and zero torque while the run's cycle has the bus, disables the drives that
may be enabled, the last first, switches their heartbeat consumers off, and, for a
drive it cannot confirm disabled, hands it over to its heartbeat consumer: the bridge's
heartbeat stops and the stop waits until the consumer has expired, or, for a drive
whose consumer was never confirmed watching, says that nothing stops it but its power.
Each step is an event of the arm's supervisor.
"""
from __future__ import annotations

import logging
import math
import time

from canopen.profiles.p402 import State402

from . import safety

log = logging.getLogger("hw_bridge")

MAX_STOP_ATTEMPTS = 50  # cycles spent trying to get the quick stop out on a failing bus


class StopSequence:
    """The safe stop of one arm's drives on one bus, and the record of what it did.

    The arm's stepping shares two things with it: ``last_cycle``, the cycle begun last
    on the bus (the stepping's, then the stop's own), and ``armed``, set once the arming
    has completed (the stop clears it). ``undisabled`` is emptied when an arming begins.
    ``stopped`` says the arm's safe stop is over (or, during the run, that the stop
    cycles of a trip went out).

    Parameters
    ----------
    name : the arm's instance name
    drives : the arm's drives (``drive.Drive``), in joint order
    cycle : the bus's cycle (``cycle.BusCycle``)
    pacer : the run's clock (``rt.Pacer``)
    supervisor : the bus's supervisor (``safety.Supervisor``): its stop state and events
    bounds : the bus's safety table (``protocol.config``): the heartbeat's period and its
        consumers' timeout
    """

    def __init__(self, name: str, drives, cycle, pacer, supervisor: safety.Supervisor, bounds):
        self.name, self.drives, self.cycle, self.pacer = name, drives, cycle, pacer
        self.supervisor, self.bounds = supervisor, bounds
        self.command = (State402.CW_QUICK_STOP, [0] * len(drives))  # quick stop and zero torque
        self.last_cycle = -1  # the cycle begun last on the bus
        self.armed = self.stopped = False
        self.undisabled: list = []  # drives the bridge tried to disable and could not, since the last arming

    # ---------------------------------------------------------------- the safe stop of an armed arm
    def begin(self, kind: str, detail: str, fault: bool) -> None:
        """Begin the stop (a trip on a `fault`, else a stop for a reason that is no fault),
        unless one is under way (a trip during the run goes on)."""
        sup = self.supervisor
        if sup.stopping or sup.stop_from is not None:
            return
        if fault:  # from the last cycle whose RPDO may have carried torque
            sup.trip(self.last_cycle, kind, detail)
        else:
            sup.stop_without_fault(self.last_cycle, kind, detail)

    def due(self) -> bool:
        """Still sending quick stop: not all stop cycles went out, within the attempts."""
        sup = self.supervisor
        return sup.stop_left > 0 and self.last_cycle - sup.stop_from < MAX_STOP_ATTEMPTS

    def stop_cycle_in_run(self, sent: bool) -> None:
        """A cycle of the stop went out (`sent`: its quick-stop RPDOs reached the bus) in
        the run's stepping, after a trip; ``stopped`` once the stop is no longer due."""
        self.supervisor.stop_cycle(sent)
        self.stopped = not self.due()

    def send(self, k: int) -> None:
        """Stop cycle `k`, on the run's clock: SYNC, then quick stop and zero torque."""
        self.last_cycle = k
        self.pacer.wait(k)
        self.cycle.send(k, self.command)

    def collect(self, k: int) -> None:
        """Stop cycle `k`'s answers; the cycle counts if its RPDOs went out."""
        self.supervisor.stop_cycle(self.cycle.collect(k).send_error is None)

    def end(self) -> None:
        """After the stop cycles: an unconfirmed stop is recorded with what stops the
        drives instead; then the drives are disabled."""
        sup, k = self.supervisor, self.last_cycle
        if sup.stop_left > 0:
            sup.note(k, "stop_unconfirmed", f"quick stop not sent in {k - sup.stop_from} cycles; "
                     f"{self._left_to_consumers()}")
        self.stopped = True
        self.armed = False
        self.disable()

    def failed(self, error: Exception) -> None:
        """The stop itself raised `error`: recorded, and the arm counts as stopped."""
        log.error("%s: safe stop failed: %s", self.name, error, exc_info=error)
        self.supervisor.note(self.last_cycle, "stop_failed", f"{type(error).__name__}: {error}")
        self.stopped = True
        self.armed = False

    def consumer_deadline(self) -> float:
        """perf_counter time by which every drive's heartbeat consumer has expired, if the
        stop was not confirmed (else 0)."""
        if self.supervisor.stop_left <= 0:
            return 0.0
        return self._consumers_expired()

    def disable(self) -> None:
        """Disable every drive that may be enabled, the last first, and switch its
        heartbeat consumer off; one that cannot be disabled keeps its consumer on."""
        drives = [d for d in self.drives if d.enabled or d.touched]
        if not drives:
            return
        self.cycle.stop_pumping()
        sup, k = self.supervisor, self.last_cycle
        for drive in reversed(drives):
            if failure := drive.disable_voltage():
                self.undisabled.append(drive)
                sup.note(k, safety.DISABLE_FAILED, f"drive {drive.id}: {failure}")
            elif failure := drive.consumer_off():
                sup.note(k, safety.DISABLE_FAILED, f"drive {drive.id}: disabled, but {failure}")

    # ---------------------------------------------------------------- the roll-back of a failed arming
    def roll_back(self, touched: list, cause: str) -> str:
        """The arming failed (`cause`): every drive it `touched` is disabled by SDO, the
        last first, and every drive's heartbeat consumer switched off (a disabled drive
        must not fault when the bridge's heartbeat stops); then the heartbeat stops. A
        drive whose SDO does not answer gets disable voltage by PDO at once (so that the
        order holds if it acts on it), and keeps its consumer: if the consumer was
        confirmed watching, the roll-back waits until it has expired (its time plus one
        heartbeat period after the last heartbeat); if not, the drive was never
        monitored, and the record says so. Each step is an event.

        Returns
        -------
        The summary: the cause, and what became of each drive.
        """
        sup, sc, k = self.supervisor, self.bounds, self.last_cycle
        sup.note(k, safety.ARMING_FAILED, cause)
        log.error("%s: arming failed: %s", self.name, cause)
        self.cycle.stop_pumping()
        parts, left = [], []
        for drive in reversed(touched):
            monitored = drive.monitored is not None
            failure = drive.disable_voltage()
            if failure is None:
                sup.note(k, safety.DISABLED, f"drive {drive.id} disabled")
                parts.append(f"drive {drive.id} disabled")
                continue
            pdo_sent = "sent by PDO" if self.cycle.disable_by_pdo(drive.index) else "by PDO failed too"
            sup.note(k, safety.DISABLE_FAILED, f"drive {drive.id}: {failure}; disable voltage {pdo_sent}")
            self.undisabled.append(drive)
            if monitored:
                left.append(drive)
                sup.note(k, safety.LEFT_TO_CONSUMER, f"drive {drive.id} not confirmed disabled: its heartbeat consumer, "
                         f"confirmed watching at the arming, stops it {sc.heartbeat_timeout_ms} ms after the bridge's "
                         "last heartbeat; the bridge stops its heartbeat and waits that long, plus one heartbeat period")
                parts.append(f"drive {drive.id} NOT confirmed disabled ({failure}; disable voltage {pdo_sent}), left "
                             f"to its heartbeat consumer (watching since the arming), which stops it "
                             f"{sc.heartbeat_timeout_ms} ms after the bridge's last heartbeat")
            else:
                sup.note(k, safety.NOT_MONITORED, f"drive {drive.id} not confirmed disabled, and its heartbeat "
                         "consumer was never confirmed watching: it may still be enabled; remove its power")
                parts.append(f"drive {drive.id} NOT confirmed disabled ({failure}; disable voltage {pdo_sent}) and "
                             "never monitored by a heartbeat consumer: it may still be enabled")
        untouched = [d.id for d in self.drives if d not in touched]
        if untouched:
            parts.append(f"{_drives(untouched)} never enabled" if touched else "no drive had been enabled")
        for drive in self.drives:
            if drive not in left and (failure := drive.consumer_off()):
                sup.note(k, safety.DISABLE_FAILED, f"drive {drive.id}: {failure}: it faults once the bridge's "
                         "heartbeat stops (clear the fault before arming again)")
                parts.append(f"drive {drive.id}'s heartbeat consumer could not be switched off: it faults once the "
                             "bridge's heartbeat stops")
        self.cycle.stop_heartbeat()
        if left:
            wait = self._consumers_expired() - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
        return f"{cause}; rolled back: {'; '.join(parts)}"

    # ---------------------------------------------------------------- what became of the drives
    def outcome(self) -> str:
        """What the stop did, in a few words (after an arming that completed)."""
        sup = self.supervisor
        kinds = {e.kind for e in sup.events}
        if kinds & {"stop_unconfirmed", "stop_failed"}:
            if not self.undisabled and "stop_failed" not in kinds:
                return "quick stop NOT confirmed, but the drives were disabled"
            left = self.undisabled or [d for d in self.drives if d.enabled or d.touched]
            watched = [d.id for d in left if d.monitored is not None]
            blind = [d.id for d in left if d.monitored is None]
            text = "safe stop NOT confirmed"
            if watched:
                text += f": {_drives(watched)} left to their heartbeat consumers (watching since the arming)"
            if blind:
                text += f": {_drives(blind)} never monitored by a heartbeat consumer: they may still be enabled"
            return text
        if sup.stop_from is None:
            return "not armed"
        start = "before its first cycle" if sup.stop_from < 0 else f"from cycle {sup.stop_from}"
        if safety.DISABLE_FAILED in kinds:
            return f"quick stop sent {start}, but disabling the drives failed (see events)"
        return f"stopped safely {start}"

    def _left_to_consumers(self) -> str:
        """What stops the drives still enabled when the bridge cannot: their heartbeat
        consumers, if they were confirmed watching at the arming; else nothing."""
        timeout = self.bounds.heartbeat_timeout_ms
        last = self.cycle.heartbeat_sent
        sent = "the bridge never sent a heartbeat" if last == -math.inf else \
            f"the bridge's last heartbeat went out {(time.perf_counter() - last) * 1e3:.0f} ms ago"
        held = [d for d in self.drives if d.enabled or d.touched]
        watched = [d.id for d in held if d.monitored is not None]
        blind = [d.id for d in held if d.monitored is None]
        text = sent
        if watched:
            text += (f"; the heartbeat consumers of {_drives(watched)}, confirmed watching at the arming, stop them "
                     f"{timeout} ms after it")
        if blind:
            text += (f"; {_drives(blind)} never confirmed watched by a heartbeat consumer: nothing stops them but "
                     "their power")
        return text

    def _consumers_expired(self) -> float:
        """perf_counter time by which a heartbeat consumer watching since the bridge's last
        heartbeat has expired, with one heartbeat period of margin for the drives' timers."""
        return self.cycle.heartbeat_sent + (self.bounds.heartbeat_timeout_ms + self.bounds.heartbeat_ms) * 1e-3


def stop_safely(sequences, kind: str, detail: str, *, fault: bool = True) -> None:
    """The safe stop of every armed arm of `sequences` (their ``StopSequence``), together:
    quick stop + zero torque on every bus in the same cycles (on the run's clock), so
    that no arm waits for another's stop, until each bus's stop cycles went out or
    ``MAX_STOP_ATTEMPTS`` cycles have passed since its stop began; then each arm's drives
    are disabled. An arm whose stop was not confirmed (a dead bus) is waited for until
    its drives' heartbeat consumers have expired, counted from the bridge's last
    heartbeat. One arm's failure does not stop the others' (it is logged and noted)."""
    armed = [s for s in sequences if s.armed]
    for s in list(armed):
        try:
            s.begin(kind, detail, fault)
        except Exception as e:
            armed.remove(s)
            s.failed(e)
    going = [s for s in armed if s.due()]
    k = max((s.last_cycle for s in going), default=0)
    while going:
        k += 1
        for phase in ("send", "collect"):
            for s in list(going):
                try:
                    if phase == "send":
                        s.send(k)
                    else:
                        s.collect(k)
                except Exception as e:
                    going.remove(s)
                    armed.remove(s)
                    s.failed(e)
        going = [s for s in going if s.due()]
    for s in armed:
        try:
            s.end()
        except Exception as e:
            s.failed(e)
    wait = max((s.consumer_deadline() for s in armed), default=0.0) - time.perf_counter()
    if wait > 0:
        time.sleep(wait)


def _drives(ids: list[int]) -> str:
    """"drive 2", "drives 1, 2"."""
    return f"drive {ids[0]}" if len(ids) == 1 else f"drives {', '.join(map(str, ids))}"
