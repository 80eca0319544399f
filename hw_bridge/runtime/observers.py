"""The bridges' part in the engine's runner, as observers (with ``rt.RealTime``):
``Interrupts`` turns SIGINT and SIGTERM into the safe-stop path and keeps any later
signal from interrupting it; ``Arming`` enables the drives once the initial values are
propagated, before the first step (each bridge's arming is a transaction: a signal
stops it between its steps, never during its roll-back); ``SafeStop`` ends the run
when a bridge has finished its safe stop after a trip, and at the end of every run
(complete, interrupted or an exception) stops every armed arm the same safe way: quick
stop and zero torque for the stop cycles, on every bus at once, then disabled."""
from __future__ import annotations

import logging
import signal
import threading
from contextlib import contextmanager

from orchestrator.cosim import Observer

from . import safety
from .stop import stop_safely

log = logging.getLogger("hw_bridge")

INTERRUPT_DETAIL = {"SIGINT": "SIGINT (Ctrl-C)", "SIGTERM": "SIGTERM"}


class Interrupts(Observer):
    """SIGINT and SIGTERM during a HIL run: ``with Interrupts() as interrupts:`` around
    the run, and the first of its observers. Installed in the main thread only
    (elsewhere it does nothing).

    The first signal raises where the main thread is, as the handler before it would:
    KeyboardInterrupt for SIGINT, the CLI's ``Terminated`` for SIGTERM (and
    KeyboardInterrupt where SIGTERM had its default action, which would end the process
    with the drives enabled), so that the run unwinds through the safe stop. Once a
    signal was received, or once the run is ending (``finished``, before the safe stop),
    any further signal is recorded (``ignored``) and does nothing: nothing interrupts
    the safe stop, the devices' stop or the writing of the HIL files. While the arming
    holds signals (``holding``) the first one is recorded and raises nothing: the
    arming stops at its next step and rolls back uninterrupted."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.received: str | None = None  # the name of the signal that interrupted the run
        self.ignored: list[str] = []      # signals that came while the run was ending
        self._ending = False
        self._holding = 0
        self._previous: dict = {}

    def __enter__(self) -> "Interrupts":
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def finished(self, error) -> None:
        self._ending = True

    @contextmanager
    def holding(self):
        """Within the block the first signal raises nothing: it is recorded
        (``received``) for the block's owner to act on where it can stop (the arming,
        between its steps); later ones are ignored as always. Yields this observer."""
        self._holding += 1
        try:
            yield self
        finally:
            self._holding -= 1

    def detail(self) -> str:
        """The interruption, as the supervisor records it."""
        return INTERRUPT_DETAIL.get(self.received, "KeyboardInterrupt")

    def _handle(self, signum, frame) -> None:
        name = signal.Signals(signum).name
        previous = self._previous.get(signum)
        if previous is signal.SIG_IGN:
            return  # ignored before the run (nohup, a background job): it stays ignored
        if self._ending or self.received is not None:
            self.ignored.append(name)
            log.warning("%s while the run is ending: the safe stop goes on", name)
            return
        self.received = name
        if self._holding:
            log.warning("%s: the arming stops at its next step", name)
            return
        if callable(previous):
            previous(signum, frame)  # raises KeyboardInterrupt (or the CLI's Terminated)
        raise KeyboardInterrupt(name)


class Arming(Observer):
    """The explicit arm step of every bridge (``CanArm.arm``), each under `interrupts`'
    hold; then `on_armed` is told the bridges' names. A bridge whose arming fails has
    rolled it back; the bridges armed before it are armed, and the run's end stops them
    safely (``SafeStop``)."""

    def __init__(self, bridges, on_armed=None, interrupts: Interrupts | None = None):
        self.bridges, self.on_armed, self.interrupts = list(bridges), on_armed, interrupts

    def initialized(self, execution) -> None:
        for bridge in self.bridges:
            bridge.arm(hold=self.interrupts.holding if self.interrupts else None)
        if self.on_armed is not None:
            self.on_armed([b.name for b in self.bridges])


class SafeStop(Observer):
    """Stops the run after a trip, and every arm at the run's end (``stop.stop_safely``).
    Placed before the real-time set-up and the simulated devices, so that the stop runs
    while they are still there; `interrupts` names the signal of an interrupted run."""

    CORE_CHUNK = 20  # native steps between two looks at the arms and the signals (20 ms at 1 kHz)

    def __init__(self, bridges, interrupts: Interrupts | None = None, *, in_core: bool = False):
        self.bridges = list(bridges)
        self.interrupts = interrupts
        # a trip must end the run at the next step: the Python cycle's supervisor is asked
        # after every step; the core's arm ends the native loop itself (its stop_request),
        # and a signal waits for the end of a short chunk
        self.every_step = not in_core
        self.chunk_steps = self.CORE_CHUNK if in_core else None

    def should_stop(self) -> bool:
        return any(b.stopped for b in self.bridges)

    def finished(self, error: BaseException | None) -> None:
        if error is None:
            kind, detail, fault = safety.END, "the run is complete", False
        elif isinstance(error, KeyboardInterrupt) or (self.interrupts and self.interrupts.received):
            # the signal's exception is raised wherever the main thread is; inside a lock of
            # the threading module it can come out as another one (seen: "RuntimeError:
            # release unlocked lock" from a queue), and the run was still interrupted
            detail = self.interrupts.detail() if self.interrupts else "KeyboardInterrupt"
            kind, fault = safety.INTERRUPTED, True
        else:
            kind, detail, fault = safety.EXCEPTION, f"{type(error).__name__}: {error}", True
        for b in self.bridges:  # what the core's cycle did since the last look: a trip it made goes on
            b.synchronize()
        stop_safely([b.stop for b in self.bridges], kind, detail, fault=fault)
