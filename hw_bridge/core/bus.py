"""ctypes mirror of ``hilcore.h``'s transport.c and buscycle.c: the frame, the bus's
layout, what one cycle received and the bus's counts, and the functions over them.
``layout`` builds a bus's ``HcBusLayout`` from its configuration, as ``BusCycle`` is
set up (``runtime/cycle.py``: its constructor and ``watch``)."""
from __future__ import annotations

import ctypes
import os

from orchestrator.cosim import ComponentError

from ..protocol import pdo
from ..protocol.config import BusConfig
from ..runtime import safety
from . import library

MAX_DRIVES, MAX_OWN, MAX_EMCY = 8, 32, 8
SENT = ("SYNC", "RPDO", "heartbeat")  # HC_SENT_* by number, in safety.send_failed's words (cycle.py's)
HEARTBEAT_BASE = 0x700
ERROR_TEXT = 256  # bytes for an open's reason


class HcFrame(ctypes.Structure):
    _fields_ = [("id", ctypes.c_uint32), ("len", ctypes.c_uint8), ("extended", ctypes.c_uint8),
                ("error_frame", ctypes.c_uint8), ("data", ctypes.c_uint8 * 8), ("t", ctypes.c_double)]


class HcBusLayout(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("node_id", ctypes.c_uint8 * MAX_DRIVES),
                ("rpdo_cob", ctypes.c_uint32 * MAX_DRIVES), ("motion_cob", ctypes.c_uint32 * MAX_DRIVES),
                ("status_cob", ctypes.c_uint32 * MAX_DRIVES), ("status_start", ctypes.c_int * MAX_DRIVES),
                ("counter_max", ctypes.c_int), ("sensor_cob", ctypes.c_uint32), ("sensor_len", ctypes.c_int),
                ("heartbeat_cob", ctypes.c_uint32), ("heartbeat_period", ctypes.c_double),
                ("own_cob", ctypes.c_uint32 * MAX_OWN), ("n_own", ctypes.c_int)]


class HcCycleRx(ctypes.Structure):
    _fields_ = [("motion_ok", ctypes.c_int * MAX_DRIVES), ("position", ctypes.c_int32 * MAX_DRIVES),
                ("velocity", ctypes.c_int32 * MAX_DRIVES), ("status_ok", ctypes.c_int * MAX_DRIVES),
                ("statusword", ctypes.c_uint16 * MAX_DRIVES), ("torque_actual", ctypes.c_int16 * MAX_DRIVES),
                ("sensor_ok", ctypes.c_int), ("sensor", ctypes.c_uint8 * 8), ("send_error", ctypes.c_int),
                ("send_error_what", ctypes.c_int), ("sync", ctypes.c_long), ("t_sync", ctypes.c_double),
                ("latency", ctypes.c_double), ("missed", ctypes.c_int), ("n_emcy", ctypes.c_int),
                ("emcy_drive", ctypes.c_uint8 * MAX_EMCY), ("emcy_code", ctypes.c_uint16 * MAX_EMCY),
                ("emcy_register", ctypes.c_uint8 * MAX_EMCY)]


class HcBusStats(ctypes.Structure):
    _fields_ = [(name, ctypes.c_long) for name in ("syncs_sent", "failed_sends", "missed_cycles", "bad_frames",
                                                   "echoes_dropped", "other_frames", "bad_datagrams")] + [
        ("heartbeat_sent", ctypes.c_double), ("drive_heartbeat_t", ctypes.c_double * MAX_DRIVES),
        ("drive_heartbeat_state", ctypes.c_uint8 * MAX_DRIVES), ("drive_heartbeat_gap", ctypes.c_double * MAX_DRIVES)]


def core() -> ctypes.CDLL:
    """The loaded core with this module's prototypes declared."""
    lib = library()
    if getattr(lib, "_bus_declared", False):
        return lib
    tr, bus = ctypes.c_void_p, ctypes.c_void_p
    frame = ctypes.POINTER(HcFrame)
    for name, restype, argtypes in (
            ("hc_open_udp", tr, [ctypes.c_char_p, ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_size_t]),
            ("hc_open_socketcan", tr, [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_size_t]),
            ("hc_send", ctypes.c_int, [tr, frame]),
            ("hc_recv", ctypes.c_int, [tr, frame, ctypes.c_double]),
            ("hc_close", None, [tr]),
            ("hc_socketcan_pack", ctypes.c_int, [frame, ctypes.c_void_p, ctypes.c_size_t]),
            ("hc_socketcan_unpack", ctypes.c_int, [ctypes.c_void_p, ctypes.c_size_t, frame]),
            ("hc_bus_new", bus, [ctypes.POINTER(HcBusLayout), tr]),
            ("hc_bus_send", None, [bus, ctypes.c_long, ctypes.c_uint16, ctypes.POINTER(ctypes.c_int16)]),
            ("hc_bus_collect", None, [bus, ctypes.c_double, ctypes.POINTER(HcCycleRx)]),
            ("hc_bus_stats", None, [bus, ctypes.POINTER(HcBusStats)]),
            ("hc_bus_inject_send_errors", None, [bus, ctypes.c_long, ctypes.c_long]),
            ("hc_bus_seed_heartbeat", None, [bus, ctypes.c_int, ctypes.c_double, ctypes.c_uint8]),
            ("hc_bus_free", None, [bus])):
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, argtypes
    lib._bus_declared = True
    return lib


def _opened(handle, interface: str, channel: str, reason: ctypes.Array) -> int:
    if not handle:
        raise ComponentError("bus", "open", None, f"cannot open {interface}:{channel}: {reason.value.decode()}")
    return handle


def open_udp(group: str, port: int, rcvbuf: int = 0) -> int:
    """A udp_multicast transport (an opaque handle); `rcvbuf`: SO_RCVBUF bytes, 0 the system's.

    Raises
    ------
    ComponentError
        It cannot be opened (the message names the group and the reason).
    """
    reason = ctypes.create_string_buffer(ERROR_TEXT)
    return _opened(core().hc_open_udp(group.encode(), port, rcvbuf, reason, ERROR_TEXT),
                   "udp_multicast", f"{group}:{port}", reason)


def open_socketcan(ifname: str) -> int:
    """A SocketCAN raw transport on `ifname` (an opaque handle); raises as ``open_udp``."""
    reason = ctypes.create_string_buffer(ERROR_TEXT)
    return _opened(core().hc_open_socketcan(ifname.encode(), reason, ERROR_TEXT), "socketcan", ifname, reason)


def frame(cob_id: int, data: bytes = b"", *, extended: bool = False, error_frame: bool = False) -> HcFrame:
    """An ``HcFrame`` to send."""
    return HcFrame(cob_id, len(data), extended, error_frame, (ctypes.c_uint8 * 8)(*data))


def layout(config: BusConfig, sensor: tuple[int, int], cob_ids: list[dict]) -> HcBusLayout:
    """The core's layout of `config`'s bus: `sensor` the force frame's (COB-ID, length),
    `cob_ids` per drive its configured COB-IDs (layout -> COB-ID, as ``BusCycle.watch``
    gets them), the own COB-IDs ``config.own_cob_ids()``."""
    own = sorted(config.own_cob_ids())
    if config.joints > MAX_DRIVES or len(own) > MAX_OWN or len(cob_ids) != config.joints:
        raise ValueError(f"{config.joints} drives, {len(own)} own COB-IDs and {len(cob_ids)} drives' COB-IDs: "
                         f"the core takes up to {MAX_DRIVES} drives and {MAX_OWN} own COB-IDs, one set per drive")
    out = HcBusLayout(n=config.joints, counter_max=pdo.sync_overflow(config.status_every),
                      sensor_cob=sensor[0], sensor_len=sensor[1], heartbeat_cob=HEARTBEAT_BASE + config.master_id,
                      heartbeat_period=config.safety.heartbeat_ms * 1e-3, n_own=len(own))
    for i, (node, cobs) in enumerate(zip(config.node_ids, cob_ids)):
        out.node_id[i], out.status_start[i] = node, pdo.status_start(i, config.status_every)
        out.rpdo_cob[i], out.motion_cob[i], out.status_cob[i] = (cobs[p] for p in (pdo.COMMAND, pdo.MOTION, pdo.STATUS))
    for i, cob in enumerate(own):
        out.own_cob[i] = cob
    return out


def send_error_text(code: int, what: int) -> str:
    """A failed send (-errno `code` of a HC_SENT_* frame) in safety.py's words."""
    return safety.send_failed(SENT[what], os.strerror(-code))


class CoreBus:
    """One bus's cycle in the core (``hc_bus_*``); it owns `transport` from now on."""

    def __init__(self, bus_layout: HcBusLayout, transport: int):
        self.lib, self.n = core(), bus_layout.n
        self.handle = self.lib.hc_bus_new(ctypes.byref(bus_layout), transport)
        if not self.handle:
            self.lib.hc_close(transport)
            raise ValueError("the core refused the bus's layout")
        self._permille = (ctypes.c_int16 * MAX_DRIVES)()
        self._rx, self._stats = HcCycleRx(), HcBusStats()

    def send(self, k: int, command: tuple[int, list[int]] | None) -> None:
        """As ``BusCycle.send``: SYNC, then with `command` = (controlword, per-mille per
        drive) the RPDOs and, when due, the bridge's heartbeat."""
        if command is None:
            self.lib.hc_bus_send(self.handle, k, 0, None)
            return
        controlword, permille = command
        self._permille[:self.n] = permille
        self.lib.hc_bus_send(self.handle, k, controlword, self._permille)

    def collect(self, deadline: float) -> HcCycleRx:
        """The cycle's frames until all are in or `deadline` (perf_counter s) passes; the
        returned struct is overwritten by the next call."""
        self.lib.hc_bus_collect(self.handle, deadline, ctypes.byref(self._rx))
        return self._rx

    def seed_heartbeat(self, drive: int, heard: tuple[float, int]) -> None:
        """Drive `drive`'s last heartbeat before the hand-over: (perf_counter s, NMT state)."""
        self.lib.hc_bus_seed_heartbeat(self.handle, drive, heard[0], heard[1])

    def inject_send_errors(self, first: int, cycles: int) -> None:
        """Every send of cycles [first, first + cycles) fails (a test's fault)."""
        self.lib.hc_bus_inject_send_errors(self.handle, first, cycles)

    def stats(self) -> HcBusStats:
        self.lib.hc_bus_stats(self.handle, ctypes.byref(self._stats))
        return self._stats

    def close(self) -> None:
        if self.handle:
            self.lib.hc_bus_free(self.handle)
            self.handle = None

