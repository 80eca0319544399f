"""Real-time pacing of the 1 kHz cycle: sleep-then-spin on an integer schedule, and the
run's real-time set-up as an observer of the engine's runner (``RealTime``).

Cycle k starts at ``t0 + k * period`` (never accumulated; after a cycle that starts
more than a period late, t0 moves so that the missed slots are skipped, not
burst through). The thread sleeps until
``spin`` before the start, then spins on the monotonic clock. Under SCHED_FIFO (when the
process may use it) this keeps the period error p99 under 0.05 ms here; plain sleep
gives 0.1-0.4 ms (docs/hardware.md). Every cycle that starts later than its deadline is a miss.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from orchestrator.cosim import Observer

BUS_SWITCH_INTERVAL = 1e-4  # s: the GIL switch interval while bus threads share the process
BRIDGE_PRIORITY = 50        # SCHED_FIFO priority of the bridge's 1 kHz thread


@contextmanager
def switch_interval(seconds: float = BUS_SWITCH_INTERVAL):
    """Lower the GIL switch interval for the block (and restore it after), so that the
    bus threads of this process (canopen's notifier, SDO, heartbeats) are not starved by
    the 1 kHz thread or by the FMUs' computations."""
    before = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(before)


def enable_realtime(priority: int = BRIDGE_PRIORITY) -> str:
    """Put the calling thread under SCHED_FIFO if permitted, and say what was done."""
    if os.environ.get("EXO_COSIM_NO_FIFO"):
        return "SCHED_OTHER (EXO_COSIM_NO_FIFO is set)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO priority {priority}"
    except (PermissionError, OSError, AttributeError) as e:
        return f"SCHED_OTHER (SCHED_FIFO not permitted: {e})"


def lock_memory() -> str:
    """mlockall(MCL_CURRENT | MCL_FUTURE): no page fault of the process's own memory
    inside the cycle (the core's buffers are allocated before it); says what was done."""
    MCL_CURRENT, MCL_FUTURE = 1, 2
    if _libc().mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        return f"memory not locked (mlockall: {os.strerror(ctypes.get_errno())})"
    return "memory locked (mlockall)"


def unlock_memory() -> None:
    _libc().munlockall()


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)


def leave_realtime() -> None:
    """Back to SCHED_OTHER (a no-op where SCHED_FIFO was never granted)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (PermissionError, OSError, AttributeError):
        pass


@dataclass
class Pacer:
    """The shared clock of every bus in one run: the first caller at cycle k waits for
    its start; later callers in the same cycle go at once. Each bus's answers are due
    by the cycle's deadline shifted by how much later than the cycle's first SYNC its
    own SYNC left (``synced``, ``cycle_deadline``)."""
    period: float
    deadline: float = 0.8   # a cycle starting later than this fraction of a period is a miss
    spin: float = 1e-4      # s spun before each start
    paced: bool = True      # False: run as fast as the bus answers (tests, simulated devices)
    unpaced_timeout: float = 0.02  # s an unpaced cycle waits for its answers
    starts: list = field(default_factory=list)
    misses: list = field(default_factory=list)  # cycles that started past their deadline
    _t0: float | None = None
    _cycle: int = -1
    _first_sync: tuple[int, float] = (-1, 0.0)  # (cycle, perf_counter time) of the cycle's first SYNC

    def wait(self, k: int) -> bool:
        """Wait for the start of cycle `k`; False if it started past its deadline."""
        if k == self._cycle:
            return not (self.misses and self.misses[-1] == k)
        self._cycle = k
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now - k * self.period
        if not self.paced:
            self.starts.append(now)
            return True
        target = self._t0 + k * self.period
        if target - now > self.spin:
            time.sleep(target - now - self.spin)
        while (now := time.perf_counter()) < target:
            pass
        self.starts.append(now)
        if now - target > self.deadline * self.period:
            self.misses.append(k)
            if now - target > self.period:  # skip the slots that are gone rather than burst to catch up
                self._t0 = now - k * self.period
            return False
        return True

    @property
    def cycle(self) -> int:
        """The cycle started last."""
        return self._cycle

    def synced(self, k: int, t: float) -> float:
        """A bus sent cycle `k`'s SYNC at perf_counter time `t`: how much later than the
        cycle's first SYNC, s (0 for the first bus)."""
        if self._first_sync[0] != k:
            self._first_sync = (k, t)
        return t - self._first_sync[1]

    def cycle_deadline(self, k: int, offset: float = 0.0) -> float:
        """perf_counter time by which cycle k's answers must be in, on a bus whose SYNC
        left `offset` s after the cycle's first SYNC (``synced``)."""
        if not self.paced:
            return time.perf_counter() + self.unpaced_timeout
        return self._t0 + (k + self.deadline) * self.period + offset

    def report(self) -> dict:
        """Period jitter (|actual period - nominal|) p50/p99/max in ms and the misses."""
        return timing_report(self.starts, self.misses, self.period, self.paced)


def core_pacer(pacer) -> bool:
    """The run's clock is the HIL core's (``core.arm.CorePacer``): the arms run their
    cycle in C."""
    return getattr(pacer, "in_core", False)


def timing_report(starts, misses, period: float, paced: bool) -> dict:
    """A run's timing from its cycles' start times (perf_counter s) and missed cycles:
    period jitter (|actual period - nominal|) p50/p99/max in ms, the misses and the rate."""
    periods = np.diff(np.asarray(starts))
    jitter = np.abs(periods - period) * 1e3 if periods.size else np.zeros(1)
    return {"cycles": len(starts), "paced": paced, "period_ms": period * 1e3,
            "jitter_p50_ms": float(np.percentile(jitter, 50)), "jitter_p99_ms": float(np.percentile(jitter, 99)),
            "jitter_max_ms": float(jitter.max()), "deadline_misses": len(misses),
            "deadline_miss_cycles": list(misses),
            "rate_hz": float(1.0 / periods.mean()) if periods.size else 0.0}


class RealTime(Observer):
    """The run's real-time set-up, from before arming to the end: SCHED_FIFO when
    `paced` (and permitted), and the garbage collector frozen and disabled, so that no
    collection pause lands inside the 1 kHz loop (they reached 100 ms here). Placed
    before the arming (a collection between arming and the first cycle starves the
    devices' heartbeats) and after the observers whose ``finished`` must still run
    under it (the safe stop). ``finished`` is idempotent."""

    def __init__(self, paced: bool, *, lock_memory: bool = False):
        self.paced, self.lock_memory = paced, lock_memory
        self.scheduling = "unpaced" if not paced else "not started"
        self._active = False

    def initialized(self, execution) -> None:
        self._active = True
        if self.paced:
            self.scheduling = enable_realtime()
            if self.lock_memory:
                self.scheduling += f", {lock_memory()}"
        gc.collect()
        gc.freeze()    # what exists now is never scanned again,
        gc.disable()   # and nothing is collected during the run

    def finished(self, error) -> None:
        if not self._active:
            return
        self._active = False
        gc.enable()
        gc.unfreeze()
        if self.paced:
            leave_realtime()
            if self.lock_memory:
                unlock_memory()
