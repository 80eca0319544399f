"""ctypes front of ``stepper.c``, the master's algorithm in C (its one copy).

Used when every component is an FMU: it calls the FMUs' entry points directly, so a
step costs C calls rather than Python-level ctypes calls. ``make fmus`` builds it into
``build/lib``; ``paths.native_library`` says where it is looked for."""
from __future__ import annotations

import ctypes
from ctypes import POINTER, Structure, c_double, c_int, c_long, c_size_t, c_uint, c_void_p

import numpy as np

from ..paths import native_library

CALLS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")  # stepper.c's CALL_* of an FMI 2.0 slot (profile's columns)
STOP_REQUESTED = 8  # stepper_run: a slot's stop_request ended the run (not a failure)


class Slot(Structure):
    """stepper.c's Slot: the FMI 2.0 fields, then an FMI 3.0 slot's (``fmi3`` = 1)."""
    _fields_ = [("instance", c_void_p), ("set_real", c_void_p), ("get_real", c_void_p), ("do_step", c_void_p),
                ("in_vr", POINTER(c_uint)), ("in_index", POINTER(c_long)), ("n_in", c_size_t),
                ("in_buf", POINTER(c_double)), ("out_vr", POINTER(c_uint)), ("n_out", c_size_t),
                ("out", POINTER(c_double)),
                ("fmi3", c_int), ("set_float64", c_void_p), ("get_float64", c_void_p), ("do_step3", c_void_p),
                ("in_vr3", POINTER(c_uint)), ("n_in_vr3", c_size_t), ("in_values", POINTER(c_double)),
                ("n_in_values", c_size_t), ("in_pos", POINTER(c_long)),
                ("out_vr3", POINTER(c_uint)), ("n_out_vr3", c_size_t), ("out_values", POINTER(c_double)),
                ("n_out_values", c_size_t), ("out_pos", POINTER(c_long)), ("stop_request", c_void_p)]


class Failure(Structure):
    _fields_ = [("slot", c_int), ("call", c_int), ("status", c_int), ("step", c_long)]


_lib = None


def available() -> bool:
    return native_library() is not None


def _library():
    global _lib
    if _lib is None:
        lib = ctypes.CDLL(str(native_library()))
        lib.stepper_run.argtypes = [POINTER(Slot), c_int, POINTER(c_double), c_long, c_long, c_double, c_int,
                                    POINTER(c_long), c_int, POINTER(c_double), POINTER(Failure), POINTER(c_double),
                                    POINTER(c_int), c_int]
        lib.stepper_run.restype = c_int
        lib.stepper_initialize.argtypes = [POINTER(Slot), c_int, POINTER(c_double), c_long, POINTER(c_double),
                                           POINTER(c_int), POINTER(c_int), POINTER(Failure)]
        lib.stepper_initialize.restype = c_int
        lib.stepper_read_outputs.argtypes = [POINTER(Slot), c_int, POINTER(Failure)]
        lib.stepper_read_outputs.restype = c_int
        _lib = lib
    return _lib


def is_slot(binding) -> bool:
    """A binding stepper.c can drive that is not an FMU's: it fills its own ``Slot``
    (``fill_slot``) with C functions of FMI 2.0's signatures (the HIL core's arm)."""
    return hasattr(binding, "fill_slot")


class NativeLoop:
    """The slots of a list of ``FmuBinding`` objects (or bindings that fill their own
    slot, ``is_slot``), in stepping order, over one signal vector (`rec_index`: the
    slots ``run`` records; ``record`` sets them later). `schedule`: the Gauss-Seidel
    step's (call, slot) pairs for a system with deferred slots (``stepper.c``'s
    scheduled_step), else None."""

    def __init__(self, bindings, signals: np.ndarray, rec_index=(), jacobi: bool = False, schedule=None):
        self._lib = _library()
        self.bindings = bindings
        self._keep = []
        self.slots = (Slot * len(bindings))()
        for slot, b in zip(self.slots, bindings):
            in_index = np.ascontiguousarray(b.in_index, dtype=np.int64)
            self._keep.append(in_index)
            slot.in_index = in_index.ctypes.data_as(POINTER(c_long))
            if is_slot(b):
                b.fill_slot(slot)
                continue
            slot.instance = b.instance
            slot.n_in, slot.n_out, slot.out = b.n_in, b.n_out, b.out_ptr
            if b.fmi3:
                slot.fmi3 = 1
                slot.set_float64 = ctypes.cast(b.set_float64, c_void_p).value
                slot.get_float64 = ctypes.cast(b.get_float64, c_void_p).value
                slot.do_step3 = ctypes.cast(b.do_step, c_void_p).value
                slot.in_vr3, slot.n_in_vr3, slot.in_pos = b.in_vrs, b.n_in_vr, b.in_pos_ptr
                slot.in_values, slot.n_in_values = b.in_values_ptr, b.in_values.size
                slot.out_vr3, slot.n_out_vr3, slot.out_pos = b.out_vrs, b.n_out_vr, b.out_pos_ptr
                slot.out_values, slot.n_out_values = b.out_values_ptr, b._out_handle.n_values
            else:
                slot.set_real = ctypes.cast(b.set_real, c_void_p).value
                slot.get_real = ctypes.cast(b.get_real, c_void_p).value
                slot.do_step = ctypes.cast(b.do_step, c_void_p).value
                slot.in_vr, slot.in_buf, slot.out_vr = b.in_vrs, b.in_ptr, b.out_vrs
        self.signals = signals
        self._signals_ptr = signals.ctypes.data_as(POINTER(c_double))
        self._before = np.empty_like(signals)  # stepper_initialize's scratch
        self.record(rec_index)
        self.jacobi = int(jacobi)
        self._ops = None if schedule is None else np.ascontiguousarray(schedule, dtype=np.intc).reshape(-1)
        self._ops_ptr = None if self._ops is None else self._ops.ctypes.data_as(POINTER(c_int))
        self.failure = Failure()
        self.busy = None  # profile(): seconds per slot and call (set, step, get)
        self.passes, self.converged = 0, False  # what initialize() did

    def record(self, rec_index) -> None:
        """The slots of ``signals`` that ``run`` copies into its rows after each step."""
        self.rec_index = np.ascontiguousarray(rec_index, dtype=np.int64)
        self._rec_ptr = self.rec_index.ctypes.data_as(POINTER(c_long))

    def profile(self) -> np.ndarray:
        """Starts adding up each FMI call's wall time, per slot: rows in stepping order,
        columns set, step, get (fmi2SetReal, fmi2DoStep, fmi2GetReal, or FMI 3.0's
        fmi3SetFloat64, fmi3DoStep, fmi3GetFloat64: ``bindings[j].calls``; two clock
        reads per call)."""
        self.busy = np.zeros((len(self.bindings), len(CALLS)))
        return self.busy

    def initialize(self) -> None:
        """Inside the FMUs' initialization mode: propagate to a fixed point
        (``stepper_initialize``); ``passes`` and ``converged`` say how it went."""
        passes, converged = c_int(), c_int()
        self._check(self._lib.stepper_initialize(self.slots, len(self.bindings), self._signals_ptr, self.signals.size,
                                                 self._before.ctypes.data_as(POINTER(c_double)), ctypes.byref(passes),
                                                 ctypes.byref(converged), ctypes.byref(self.failure)), 0.0)
        self.passes, self.converged = passes.value, bool(converged.value)

    def read_outputs(self) -> None:
        """After initialization mode: every FMU's outputs read, in order."""
        self._check(self._lib.stepper_read_outputs(self.slots, len(self.bindings), ctypes.byref(self.failure)), 0.0)

    def run(self, k0: int, n_steps: int, h: float, rows: np.ndarray) -> int:
        """Steps k0 .. k0 + n_steps - 1, recording into `rows` (n_steps x n_rec, C order).
        Returns the steps done: fewer once a slot asked to end the run (``STOP_REQUESTED``)."""
        assert rows.flags.c_contiguous and rows.shape == (n_steps, self.rec_index.size)
        status = self._lib.stepper_run(self.slots, len(self.bindings), self._signals_ptr, k0, n_steps, h,
                                       self.jacobi, self._rec_ptr, int(self.rec_index.size),
                                       rows.ctypes.data_as(POINTER(c_double)), ctypes.byref(self.failure),
                                       None if self.busy is None else self.busy.ctypes.data_as(POINTER(c_double)),
                                       self._ops_ptr, 0 if self._ops is None else self._ops.size // 2)
        if status == STOP_REQUESTED:
            return self.failure.step - k0
        if status:
            self._check(status, self.failure.step * h)
        return n_steps

    def step_call(self) -> tuple[int, int, int, int, int, int, int]:
        """What a caller in C needs to run ``stepper_run`` itself (the HIL core's simulated
        exoskeleton steps its physics once per command, hw_bridge/core/device.c): the
        addresses of the function, the slots, the signals, the schedule (0: none) and the
        Failure, with the slots' count and the schedule's length. Valid while this loop lives."""
        ops = 0 if self._ops is None else self._ops.ctypes.data
        return (ctypes.cast(self._lib.stepper_run, c_void_p).value, ctypes.addressof(self.slots), len(self.bindings),
                self.signals.ctypes.data, ops, 0 if self._ops is None else self._ops.size // 2,
                ctypes.addressof(self.failure))

    def fail(self, time: float) -> None:
        """Raise the error of the failure stepper_run recorded (a caller of ``step_call``'s)."""
        self._check(self.failure.status, time)

    def _check(self, status: int, time: float) -> None:
        if status:
            f = self.failure
            binding = self.bindings[f.slot]
            if is_slot(binding):  # raises, as FmuComponent.fail does
                binding.failed(f.call, f.status, time)
            else:
                binding.fmu.fail(binding.calls[f.call], f.status, time)
