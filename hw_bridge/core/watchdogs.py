"""ctypes front of the core's watchdogs (``watchdogs.c``): the spec from a bus's
configuration and its force sensor's DBC, the cycle's calls, and the core's events as
``safety.Event`` in safety.py's own kinds and words (the same functions word both).
"""
from __future__ import annotations

import ctypes
import math
from ctypes import POINTER, c_double, c_int, c_int16, c_int32, c_long, c_uint8, c_uint16, c_uint32

from canopen.emcy import EmcyError

from ..runtime import safety
from . import Owned, library
from .bus import HcBusStats, HcCycleRx, send_error_text

MAX_DRIVES, MAX_EMCY, MAX_FORCE, RING_EVENTS = 8, 8, 3, 4096  # hilcore.h's HC_MAX_*, HC_RING_EVENTS


class WatchdogSpecError(ValueError):
    """A configuration the core's watchdogs cannot hold (e.g. a big-endian force signal)."""




class HcSignal(ctypes.Structure):
    _fields_ = [("start_bit", c_int), ("length", c_int), ("is_signed", c_int), ("scale", c_double),
                ("offset", c_double)]


class HcWatchdogSpec(ctypes.Structure):
    _fields_ = [("n", c_int), ("node_id", c_uint8 * MAX_DRIVES), ("max_torque", c_double * MAX_DRIVES),
                ("tpdo_missing_cycles", c_int), ("sensor_missing_cycles", c_int), ("stall_cycles", c_int),
                ("overrun_cycles", c_int), ("heartbeat_timeout", c_double),
                ("n_force", c_int), ("force", HcSignal * MAX_FORCE), ("has_counter", c_int), ("has_status", c_int),
                ("counter", HcSignal), ("status", HcSignal), ("max_force", c_double)]


class HcEvent(ctypes.Structure):
    _fields_ = [("cycle", c_long), ("kind", c_int), ("trip", c_int), ("bound", c_int), ("index", c_int),
                ("code", c_long), ("value", c_double * MAX_FORCE)]


# hilcore.h's HC_EV_* (from 1), in order
(DEADLINE_OVERRUN, BARRIER_VIOLATION, TORQUE_REJECTED, SEND_ERROR, TPDO_MISSING, DRIVE_FAULT, HEARTBEAT_LOST,
 EMCY, SENSOR_IMPLAUSIBLE, SENSOR_STALLED, SENSOR_MISSING, SIMULATOR_EXITED) = range(1, 13)


def _prototypes(lib: ctypes.CDLL) -> ctypes.CDLL:
    if getattr(lib, "_watchdog_prototypes", False):
        return lib
    p = POINTER
    for name, restype, argtypes in (
            ("hc_wd_new", ctypes.c_void_p, [p(HcWatchdogSpec)]),
            ("hc_wd_command", c_int, [ctypes.c_void_p, c_long, c_int, p(c_double), c_double, p(c_double)]),
            ("hc_wd_received", c_int, [ctypes.c_void_p, c_long, p(HcCycleRx), p(c_uint16), p(HcBusStats), c_double,
                                       p(c_double)]),
            ("hc_wd_tripped", c_int, [ctypes.c_void_p]),
            ("hc_wd_trip", None, [ctypes.c_void_p, c_long, c_int]),
            ("hc_wd_drain", c_int, [ctypes.c_void_p, p(HcEvent), c_int]),
            ("hc_wd_dropped", c_long, [ctypes.c_void_p]),
            ("hc_wd_free", None, [ctypes.c_void_p])):
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, argtypes
    lib._watchdog_prototypes = True
    return lib


def signal_spec(message, name: str) -> HcSignal:
    """The core's layout of DBC signal `name` of cantools' `message`: Intel byte order,
    an integer, and within the 8 bytes the core reads."""
    s = message.get_signal_by_name(name)
    where = f"signal {name} of frame {message.name}"
    if s.byte_order != "little_endian":
        raise WatchdogSpecError(f"{where} is big-endian (Motorola): the core decodes Intel byte order only")
    if s.is_float:
        raise WatchdogSpecError(f"{where} is an IEEE float: the core decodes integer signals only")
    if not (1 <= s.length and s.start + s.length <= 64):
        raise WatchdogSpecError(f"{where} (bits {s.start}..{s.start + s.length - 1}) is not within 8 bytes")
    return HcSignal(s.start, s.length, int(s.is_signed), float(s.scale), float(s.offset))


def sensor_signals(out, sensor, message) -> None:
    """The force frame's signals into a core struct with ``force``, ``has_counter``,
    ``counter``, ``has_status`` and ``status`` (the watchdogs' decode, the device's encode)."""
    for j, name in enumerate(sensor.signals):
        out.force[j] = signal_spec(message, name)
    out.has_counter, out.has_status = bool(sensor.counter), bool(sensor.status)
    if sensor.counter:
        out.counter = signal_spec(message, sensor.counter)
    if sensor.status:
        out.status = signal_spec(message, sensor.status)


def spec(config, force) -> HcWatchdogSpec:
    """The core's bounds and sensor layout for a bus (``protocol.config.BusConfig``) and
    its force sensor's scaling (``protocol.scaling.ForceScaling``)."""
    sensor, bounds = config.sensor, config.safety
    if config.joints > MAX_DRIVES or len(sensor.signals) > MAX_FORCE:
        raise WatchdogSpecError(f"the core holds up to {MAX_DRIVES} drives and {MAX_FORCE} force signals, "
                                f"not {config.joints} and {len(sensor.signals)}")
    out = HcWatchdogSpec()
    out.n = config.joints
    for i, (nid, m) in enumerate(zip(config.node_ids, config.max_torque)):
        out.node_id[i], out.max_torque[i] = nid, float(m)
    out.tpdo_missing_cycles, out.sensor_missing_cycles = bounds.tpdo_missing_cycles, bounds.sensor_missing_cycles
    out.stall_cycles, out.overrun_cycles = bounds.stall_cycles, bounds.overrun_cycles
    out.heartbeat_timeout = bounds.heartbeat_timeout_ms * 1e-3  # as safety.Watchdogs compares
    out.n_force = len(sensor.signals)
    sensor_signals(out, sensor, force.message)
    out.max_force = float(sensor.max_force)
    return out


class Watchdogs(Owned):
    """One bus's watchdogs in the core: ``safety.Watchdogs``'s calls, and its events.

    Parameters
    ----------
    config : the bus's configuration (``protocol.config.BusConfig``)
    force : the force sensor's scaling (``protocol.scaling.ForceScaling``)
    step_size : s per cycle (an event's time is its cycle times this)
    """

    FREE = "hc_wd_free"

    def __init__(self, config, force, step_size: float):
        self.config, self.h, self.handle = config, step_size, None
        self.n, self.nf = config.joints, len(config.sensor.signals)
        self._lib = _prototypes(library())
        self._spec = spec(config, force)
        self.handle = self._lib.hc_wd_new(ctypes.byref(self._spec))
        if not self.handle:
            raise WatchdogSpecError("hc_wd_new refused the spec (or is out of memory)")
        self._tau, self._tau_out = (c_double * MAX_DRIVES)(), (c_double * MAX_DRIVES)()
        self._statusword, self._force = (c_uint16 * MAX_DRIVES)(), (c_double * MAX_FORCE)()
        self._events = (HcEvent * RING_EVENTS)()
        self.exit_detail = None  # the words of a watched process's end (``CanArm.watch_process``)


    def command(self, k: int, on_time: bool, tau, violation: float) -> list[float] | None:
        """The torque cycle `k` may send, or None for quick stop with zero torque."""
        for i in range(self.n):
            self._tau[i] = tau[i]
        if not self._lib.hc_wd_command(self.handle, k, int(on_time), self._tau, violation, self._tau_out):
            return None
        return list(self._tau_out[:self.n])

    def received(self, k: int, rx: HcCycleRx, statusword, stats: HcBusStats, now: float) -> list[float] | None:
        """What cycle `k` received, each drive's latest statusword and the bus's
        heartbeats at `now`: the force to publish (N), or None to keep the last one."""
        for i in range(self.n):
            self._statusword[i] = statusword[i]
        if not self._lib.hc_wd_received(self.handle, k, ctypes.byref(rx), self._statusword, ctypes.byref(stats),
                                        now, self._force):
            return None
        return list(self._force[:self.nf])

    @property
    def tripped(self) -> bool:
        return bool(self._lib.hc_wd_tripped(self.handle))

    @property
    def dropped(self) -> int:
        """Events the full ring dropped."""
        return self._lib.hc_wd_dropped(self.handle)

    def drain(self, max_events: int = RING_EVENTS) -> list[safety.Event]:
        """Up to `max_events` of the core's events, oldest first, as safety.py words them."""
        n = self._lib.hc_wd_drain(self.handle, self._events, min(max_events, RING_EVENTS))
        return [self.event(self._events[i]) for i in range(n)]

    def event(self, ev: HcEvent) -> safety.Event:
        kind, detail = self._words(ev)
        if ev.bound:
            detail = safety.counted(detail, ev.bound)
        return safety.Event(ev.cycle, ev.cycle * self.h, kind, detail, bool(ev.trip))

    def _words(self, ev: HcEvent) -> tuple[str, str]:
        """safety.py's kind and detail of one core event."""
        cfg, i = self.config, ev.index
        node = cfg.node_ids[i] if 0 <= i < self.n else None
        if ev.kind == DEADLINE_OVERRUN:
            return safety.DEADLINE_OVERRUN, safety.OVERRUN_DETAIL
        if ev.kind == BARRIER_VIOLATION:
            return safety.BARRIER_VIOLATION, safety.BARRIER_DETAIL
        if ev.kind == TORQUE_REJECTED:
            return safety.TORQUE_REJECTED, safety.torque_rejected(i, ev.value[0], float(cfg.max_torque[i]))
        if ev.kind == SEND_ERROR:
            return safety.SEND_ERROR, send_error_text(ev.code, i)
        if ev.kind == TPDO_MISSING:
            return f"{safety.TPDO_MISSING}:{node}", safety.tpdo_missing(node)
        if ev.kind == DRIVE_FAULT:
            return safety.DRIVE_FAULT, safety.drive_fault(node, ev.code)
        if ev.kind == HEARTBEAT_LOST:
            timeout = cfg.safety.heartbeat_timeout_ms
            if ev.code >= 0:
                return safety.HEARTBEAT_LOST, safety.not_operational(node, ev.code)
            age = None if ev.value[0] < 0 else ev.value[0]
            return safety.HEARTBEAT_LOST, safety.heartbeat_lost(node, age, timeout)
        if ev.kind == EMCY:
            if node is None:
                return safety.EMCY, safety.emcy_overflow(ev.code, MAX_EMCY)
            return safety.EMCY, safety.emcy(node, EmcyError(ev.code, int(ev.value[0]), b"", math.nan))
        if ev.kind == SENSOR_IMPLAUSIBLE:
            force = list(ev.value[:self.nf])
            return safety.SENSOR_IMPLAUSIBLE, safety.sensor_implausible(force, ev.code, cfg.sensor.max_force)
        if ev.kind == SENSOR_STALLED:
            return safety.SENSOR_STALLED, safety.sensor_stalled(ev.code)
        if ev.kind == SENSOR_MISSING:
            return safety.SENSOR_MISSING, safety.SENSOR_MISSING_DETAIL
        if ev.kind == SIMULATOR_EXITED:  # what became of it, from the process's owner (sim/process.py)
            return safety.SIMULATOR_EXITED, (self.exit_detail() if self.exit_detail else None) or "its process ended"
        raise ValueError(f"unknown core event kind {ev.kind}")
