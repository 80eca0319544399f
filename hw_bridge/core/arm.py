"""ctypes front of the core's pacer (``pacer.c``) and arm slot (``armslot.c``): the run's
shared clock, and one arm as a slot of the engine's native loop (``CoreArmBinding``),
so that the whole 1 kHz cycle, the controllers' FMUs with it, runs in C."""
from __future__ import annotations

import ctypes
import math
from ctypes import POINTER, Structure, c_double, c_int, c_long, c_uint, c_uint16, c_void_p

import numpy as np

from orchestrator.cosim import Binding

from ..runtime.rt import timing_report
from . import Owned, library

MAX_DRIVES, MAX_FORCE = 8, 3
CALLS = ("hc_arm_set_real", "hc_arm_do_step", "hc_arm_get_real")  # stepper.c's CALL_* of an arm slot


class ArmSpec(Structure):
    _fields_ = [("n", c_int), ("nf", c_int), ("planar", c_int), ("link", c_double * 2),
                ("counts_per_rad", c_double * MAX_DRIVES), ("rated_joint", c_double * MAX_DRIVES),
                ("stop_cycles", c_int), ("max_stop_attempts", c_int), ("cw_enabled", c_uint16),
                ("cw_quick_stop", c_uint16), ("capacity", c_long)]


class ArmState(Structure):
    _fields_ = [("last_cycle", c_long), ("cycles", c_long), ("stop_from", c_long), ("stop_left", c_int),
                ("stopping", c_int), ("stopped", c_int), ("armed", c_int), ("stop_request", c_int),
                ("missed_run_max", c_long),
                ("q", c_double * MAX_DRIVES), ("qd", c_double * MAX_DRIVES),
                ("tau_applied", c_double * MAX_DRIVES), ("f", c_double * MAX_FORCE),
                ("statusword", c_uint16 * MAX_DRIVES)]


def _declare(lib) -> None:
    if getattr(lib, "_arm_declared", False):
        return
    for name, res, args in (
            ("hc_pacer_new", c_void_p, [c_double, c_double, c_double, c_int, c_double, c_long]),
            ("hc_pacer_wait", c_int, [c_void_p, c_long]),
            ("hc_pacer_synced", c_double, [c_void_p, c_long, c_double]),
            ("hc_pacer_deadline", c_double, [c_void_p, c_long, c_double]),
            ("hc_pacer_starts", c_long, [c_void_p, POINTER(POINTER(c_double))]),
            ("hc_pacer_misses", c_long, [c_void_p, POINTER(POINTER(c_long))]),
            ("hc_pacer_cycle", c_long, [c_void_p]),
            ("hc_pacer_free", None, [c_void_p]),
            ("hc_arm_new", c_void_p, [POINTER(ArmSpec), c_void_p, c_void_p]),
            ("hc_arm_attach", None, [c_void_p, c_void_p]),
            ("hc_arm_stop_request", c_void_p, [c_void_p]),
            ("hc_arm_set_real", c_int, [c_void_p, POINTER(c_uint), ctypes.c_size_t, POINTER(c_double)]),
            ("hc_arm_get_real", c_int, [c_void_p, POINTER(c_uint), ctypes.c_size_t, POINTER(c_double)]),
            ("hc_arm_do_step", c_int, [c_void_p, c_double, c_double, c_int]),
            ("hc_arm_state", None, [c_void_p, POINTER(ArmState)]),
            ("hc_arm_set_statusword", None, [c_void_p, POINTER(c_uint16)]),
            ("hc_arm_set_measurement", None, [c_void_p] + [POINTER(c_double)] * 4),
            ("hc_arm_cpu", c_long, [c_void_p, POINTER(POINTER(c_double))]),
            ("hc_arm_latency", c_long, [c_void_p, POINTER(POINTER(c_double))]),
            ("hc_arm_offsets", c_long, [c_void_p, POINTER(POINTER(c_double))]),
            ("hc_arm_inject_stall", None, [c_void_p, c_long, c_long, c_double]),
            ("hc_arm_watch_process", None, [c_void_p, c_int]),
            ("hc_arm_free", None, [c_void_p])):
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    lib._arm_declared = True


def _lib():
    lib = library()
    _declare(lib)
    return lib


class CorePacer(Owned):
    """``rt.Pacer``'s interface over the core's pacer (``pacer.c``), which every bus of the
    run shares: the native loop's arms wait on it in C; the Python side's cycles (the safe
    stop after the run) on the same clock, through here.

    Parameters are ``rt.Pacer``'s; `capacity`: the cycles whose start is kept (the run's
    steps and its stop's; later ones are counted in ``cycles`` only)."""

    in_core = True  # rt.core_pacer
    FREE = "hc_pacer_free"

    def __init__(self, period: float, deadline: float = 0.8, spin: float = 1e-4, paced: bool = True,
                 unpaced_timeout: float = 0.02, capacity: int = 1 << 20):
        self.period, self.deadline, self.spin, self.paced = period, deadline, spin, paced
        self.capacity = capacity
        self.unpaced_timeout = unpaced_timeout
        self._lib = _lib()
        self.handle = self._lib.hc_pacer_new(period, deadline, spin, int(paced), unpaced_timeout, capacity)
        if not self.handle:
            raise MemoryError(f"the core's pacer for {capacity} cycles")

    def wait(self, k: int) -> bool:
        return bool(self._lib.hc_pacer_wait(self.handle, k))

    @property
    def cycle(self) -> int:
        return int(self._lib.hc_pacer_cycle(self.handle))

    def synced(self, k: int, t: float) -> float:
        return float(self._lib.hc_pacer_synced(self.handle, k, t))

    def cycle_deadline(self, k: int, offset: float = 0.0) -> float:
        return float(self._lib.hc_pacer_deadline(self.handle, k, offset))

    @property
    def starts(self) -> np.ndarray:
        return self._doubles(self._lib.hc_pacer_starts)

    @property
    def misses(self) -> list[int]:
        ptr = POINTER(c_long)()
        n = self._lib.hc_pacer_misses(self.handle, ctypes.byref(ptr))
        return [int(ptr[i]) for i in range(n)]

    def report(self) -> dict:
        return timing_report(self.starts, self.misses, self.period, self.paced)


class CoreArm(Owned):
    """One arm's slot in the core (``armslot.c``): made with the arm's scaling and its
    watchdogs (``watchdogs.Watchdogs``), given the bus when the arming hands it over.

    Parameters
    ----------
    config : the arm's ``BusConfig``
    joints : its ``scaling.JointScaling``
    n_force : force components the arm publishes
    link_lengths : (l1, l2) of a planar two-link arm, or None
    pacer : the run's ``CorePacer``
    watchdogs : the arm's watchdogs in the core
    capacity : cycles whose CPU time is kept
    """

    FREE = "hc_arm_free"

    def __init__(self, config, joints, n_force: int, link_lengths, pacer: CorePacer, watchdogs, *,
                 cw_enabled: int, cw_quick_stop: int, max_stop_attempts: int, capacity: int):
        self._lib = _lib()
        n = config.joints
        # the gate passes |tau| <= max_torque, which rounds to at most one per-mille above the floor
        if any(p + 1 > (1 << 15) - 1 for p in joints.max_permille):
            raise ValueError(f"a torque limit of {max(joints.max_permille)} per-mille does not fit the RPDO's int16")
        spec = ArmSpec(n=n, nf=n_force, planar=int(link_lengths is not None), stop_cycles=config.safety.stop_cycles,
                       max_stop_attempts=max_stop_attempts, cw_enabled=cw_enabled, cw_quick_stop=cw_quick_stop,
                       capacity=capacity)
        if link_lengths is not None:
            spec.link[:] = list(link_lengths)
        spec.counts_per_rad[:n] = joints.counts_per_rad
        spec.rated_joint[:n] = joints.rated_joint
        self.pacer, self.watchdogs = pacer, watchdogs  # kept: the C arm points at both
        self.handle = self._lib.hc_arm_new(ctypes.byref(spec), pacer.handle, watchdogs.handle)
        if not self.handle:
            raise ValueError(f"the core refused the arm's layout ({n} drives, {n_force} force components)")
        self.stop_request = self._lib.hc_arm_stop_request(self.handle)

    def attach(self, bus) -> None:
        """The run's cycle gets the bus (``bus.CoreBus``), or, with None, no longer has it."""
        self._lib.hc_arm_attach(self.handle, None if bus is None else bus.handle)

    def watch_process(self, pidfd: int) -> None:
        """The next cycle after the process of `pidfd` has ended trips SIMULATOR_EXITED."""
        self._lib.hc_arm_watch_process(self.handle, pidfd)

    def inject_stall(self, first: int, cycles: int, seconds: float) -> None:
        """After each of cycles [first, first + cycles) the loop stalls `seconds` (a test's fault)."""
        self._lib.hc_arm_inject_stall(self.handle, first, cycles, seconds)

    def state(self) -> ArmState:
        state = ArmState()
        self._lib.hc_arm_state(self.handle, ctypes.byref(state))
        return state

    def set_measurement(self, q, qd, f, tau_applied) -> None:
        """The outputs until the first cycle's: the initial measurement."""
        arrays = [np.ascontiguousarray(a, dtype=float) for a in (q, qd, f, tau_applied)]
        self._lib.hc_arm_set_measurement(self.handle, *(a.ctypes.data_as(POINTER(c_double)) for a in arrays))

    def set_statusword(self, words) -> None:
        self._lib.hc_arm_set_statusword(self.handle, (c_uint16 * MAX_DRIVES)(*words))

    def cpu_times(self) -> np.ndarray:
        """The core's CPU time per cycle, s (its begin and its finish, not the FMUs')."""
        return self._doubles(self._lib.hc_arm_cpu)

    def latency(self) -> np.ndarray:
        """SYNC to the cycle's last frame, s, per cycle that received any."""
        return self._doubles(self._lib.hc_arm_latency)

    def sync_offsets(self) -> np.ndarray:
        """Per cycle, s: this bus's SYNC after the cycle's first."""
        return self._doubles(self._lib.hc_arm_offsets)


class CoreArmBinding(Binding):
    """The arm as a slot of stepper.c (``native.is_slot``): its C functions in the slot,
    deferred (its step sends SYNC; its outputs, read first, wait for the answers). The
    Python loop (an observer needs every step) calls the same functions through ctypes.
    Handles are ``CanArm.resolve``'s: ("in", i) has value reference i, ("out", i) i."""

    deferred = True

    def __init__(self, arm, inputs, in_index, outputs, signals, out_offset):
        super().__init__(arm, inputs, in_index, outputs, signals, out_offset)
        self.arm, self.core = arm, arm.core
        self._lib = _lib()
        self.n_in, self.n_out = len(inputs), len(outputs)
        self.in_vrs = (c_uint * max(self.n_in, 1))(*[i for _, i in self._in_handle])
        self.out_vrs = (c_uint * max(self.n_out, 1))(*[i for _, i in self._out_handle])
        if any(kind != "in" for kind, _ in self._in_handle) or any(kind != "out" for kind, _ in self._out_handle):
            raise ValueError(f"{arm.name}: an input wired as an output or the other way round")
        self.in_ptr = self.in_buffer.ctypes.data_as(POINTER(c_double))
        self.out_ptr = ctypes.cast(signals.ctypes.data + 8 * out_offset, POINTER(c_double))
        self.calls = CALLS

    def fill_slot(self, slot) -> None:
        slot.instance = self.core.handle
        slot.set_real = ctypes.cast(self._lib.hc_arm_set_real, c_void_p).value
        slot.get_real = ctypes.cast(self._lib.hc_arm_get_real, c_void_p).value
        slot.do_step = ctypes.cast(self._lib.hc_arm_do_step, c_void_p).value
        slot.in_vr, slot.in_buf, slot.out_vr = self.in_vrs, self.in_ptr, self.out_vrs
        slot.n_in, slot.n_out, slot.out = self.n_in, self.n_out, self.out_ptr
        slot.stop_request = self.core.stop_request

    def failed(self, call: int, status: int, time: float) -> None:
        """stepper.c's failure of one of the slot's calls: raised as the bridge's error."""
        self.arm.core_failed(CALLS[call], time)

    # the Python loop's calls, the same C functions
    def push(self) -> None:
        if self.n_in:
            np.take(self._signals, self.in_index, out=self.in_buffer)
            if self._lib.hc_arm_set_real(self.core.handle, self.in_vrs, self.n_in, self.in_ptr):
                self.arm.core_failed(CALLS[0], math.nan)

    def begin(self, time: float, step_size: float) -> None:
        if self._lib.hc_arm_do_step(self.core.handle, time, step_size, 1):
            self.arm.core_failed(CALLS[1], time)

    def finish(self) -> None:
        self.pull()

    def pull(self) -> None:
        if self._lib.hc_arm_get_real(self.core.handle, self.out_vrs, self.n_out, self.out_ptr):
            self.arm.core_failed(CALLS[2], math.nan)

    def step(self, time: float, step_size: float) -> None:
        self.begin(time, step_size)
        self.finish()
