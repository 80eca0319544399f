"""The bridges' part in the engine's runner, as observers (with ``rt.RealTime``):
``Arming`` enables the drives once the initial values are propagated, before the first
step; ``SafeStop`` ends the run when a bridge has finished its safe stop after a trip,
and at the end of every run (complete, Ctrl-C or an exception) stops every armed arm
the same safe way: quick stop and zero torque for the stop cycles, then disabled."""
from __future__ import annotations

import logging

from orchestrator.cosim import Observer

from . import safety

log = logging.getLogger("hw_bridge")


class Arming(Observer):
    """The explicit arm step of every bridge (``CanArm.arm``)."""

    def __init__(self, bridges):
        self.bridges = list(bridges)

    def initialized(self, execution) -> None:
        for bridge in self.bridges:
            bridge.arm()


class SafeStop(Observer):
    """Stops the run after a trip, and every arm at the run's end. Placed before the
    real-time set-up and the simulated devices, so that the stop runs while they are
    still there."""

    every_step = True  # a trip must end the run at the next step

    def __init__(self, bridges):
        self.bridges = list(bridges)

    def should_stop(self) -> bool:
        return any(b.stopped for b in self.bridges)

    def finished(self, error: BaseException | None) -> None:
        if error is None:
            kind, detail, fault = safety.END, "the run is complete", False
        elif isinstance(error, KeyboardInterrupt):
            kind, detail, fault = safety.INTERRUPTED, "Ctrl-C", True
        else:
            kind, detail, fault = safety.EXCEPTION, f"{type(error).__name__}: {error}", True
        for bridge in self.bridges:
            try:
                bridge.safe_stop(kind, detail, fault=fault)
            except Exception as e:  # the other arms still stop, and the observers after this one still finish
                log.exception("%s: safe stop failed", bridge.name)
                bridge.supervisor.note(bridge.cycles, "stop_failed", f"{type(e).__name__}: {e}")
