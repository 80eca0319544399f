"""ctypes front of ``device.c``: the simulated exoskeleton's run cycle in C (hilcore.h's
device section). ``CoreDevice`` serves a ``SimExoskeleton``'s SYNCs and RPDOs while all
its drives are in OPERATION ENABLED and no fault of its plan acts; what the C side hands
back (any other frame, a command that changes the drive's state, a cycle a fault acts in,
a state the drives cannot report) the Python device handles as before. The spec and the
state are rebuilt from the Python objects before each call and written back after it, so
that between calls the Python device is the one truth (its object dictionaries, its log).
"""
from __future__ import annotations

import ctypes
import threading
from ctypes import POINTER, c_double, c_int, c_int32, c_long, c_uint, c_uint8, c_uint16, c_uint32, c_void_p

import numpy as np

from ..protocol import pdo
from ..runtime.rt import leave_realtime
from ..sim.drive import transition
from . import library
from .bus import MAX_DRIVES, HcFrame
from .watchdogs import MAX_FORCE, HcSignal, WatchdogSpecError, sensor_signals

MAX_PDO, MAX_ENTRIES, MAX_OWN = 2, 8, 64
SRC_CONST, SRC_POSITION, SRC_VELOCITY, SRC_TORQUE_ACTUAL = range(4)
DST_SKIP, DST_CONTROLWORD, DST_TARGET_TORQUE = range(3)
TIMEOUT, FRAME, LOG_FULL, INTERRUPTED, STEP_FAILED, MEASURE = range(6)
SOURCES = {pdo.POSITION_ACTUAL: (SRC_POSITION, 4), pdo.VELOCITY_ACTUAL: (SRC_VELOCITY, 4),
           pdo.TORQUE_ACTUAL: (SRC_TORQUE_ACTUAL, 2)}  # the sizes SimDrive.store writes them with
DESTINATIONS = {pdo.CONTROLWORD: DST_CONTROLWORD, pdo.TARGET_TORQUE: DST_TARGET_TORQUE}
HEARTBEAT_BASE = 0x700
LOG_ROWS = 4096  # rows per chunk of the log: a full chunk joins the log as it is (every 4 s at 1 kHz)


class HcTpdoEntry(ctypes.Structure):
    _fields_ = [("source", c_int), ("size", c_int), ("value", c_uint8 * 8)]


class HcTpdo(ctypes.Structure):
    _fields_ = [("cob", c_uint32), ("trans", c_int), ("start", c_int), ("n", c_int),
                ("entry", HcTpdoEntry * MAX_ENTRIES)]


class HcRpdo(ctypes.Structure):
    _fields_ = [("cob", c_uint32), ("length", c_int), ("n", c_int), ("dest", c_int * MAX_ENTRIES),
                ("size", c_int * MAX_ENTRIES)]


class HcPhysics(ctypes.Structure):
    _fields_ = [("run", c_void_p), ("slots", c_void_p), ("n_slots", c_int), ("signals", c_void_p), ("h", c_double),
                ("jacobi", c_int), ("ops", c_void_p), ("n_ops", c_int), ("failure", c_void_p), ("arm", c_void_p),
                ("set_real", c_void_p), ("tau_vr", c_uint * MAX_DRIVES), ("q_index", c_long * MAX_DRIVES),
                ("qd_index", c_long * MAX_DRIVES), ("f_index", c_long * MAX_FORCE)]


class HcDeviceSpec(ctypes.Structure):
    _fields_ = [("n", c_int), ("nf", c_int), ("n_tpdo", c_int * MAX_DRIVES), ("n_rpdo", c_int * MAX_DRIVES),
                ("tpdo", (HcTpdo * MAX_PDO) * MAX_DRIVES), ("rpdo", (HcRpdo * MAX_PDO) * MAX_DRIVES),
                ("controlword", c_uint16 * MAX_DRIVES), ("enabled", c_int * MAX_DRIVES),
                ("max_torque", c_int32 * MAX_DRIVES), ("rated_torque", c_int32 * MAX_DRIVES),
                ("gear", c_double * MAX_DRIVES), ("counts_per_rad", c_double * MAX_DRIVES),
                ("sensor_cob", c_uint32), ("sensor_len", c_int), ("force", HcSignal * MAX_FORCE),
                ("has_counter", c_int), ("has_status", c_int), ("counter", HcSignal), ("status", HcSignal),
                ("full_scale", c_double), ("overload", c_int), ("heartbeat_cob", c_uint32), ("own_cob", c_uint32 * MAX_OWN), ("n_own", c_int),
                ("python_cycle", c_long), ("physics", HcPhysics), ("log", POINTER(c_double)),
                ("log_capacity", c_long)]


class HcDeviceState(ctypes.Structure):
    _fields_ = [("cycle", c_long), ("syncs", c_long), ("sensor_counter", c_long), ("step", c_long),
                ("started", c_int), ("advanced", c_int), ("fresh", c_int * MAX_DRIVES), ("target", c_int32 * MAX_DRIVES),
                ("applied", c_int32 * MAX_DRIVES), ("tau", c_double * MAX_DRIVES), ("master_heartbeat_t", c_double), ("last_sensor", c_uint8 * 8),
                ("last_sensor_len", c_int), ("log_rows", c_long),
                ("send_failures", c_long), ("send_error", c_int), ("step_status", c_int),
                ("step_failed_in_set", c_int)]


def _declared() -> ctypes.CDLL:
    lib = library()
    if not getattr(lib, "_device_declared", False):
        lib.hc_device_serve.restype = c_int
        lib.hc_device_serve.argtypes = [POINTER(HcDeviceSpec), POINTER(HcDeviceState), c_void_p, c_double,
                                        POINTER(c_int), POINTER(HcFrame)]
        lib.hc_device_sensor_frame.restype = c_int
        lib.hc_device_sensor_frame.argtypes = [POINTER(HcDeviceSpec), POINTER(c_double), c_long, POINTER(c_uint8)]
        lib._device_declared = True
    return lib


def sensor_layout(spec: HcDeviceSpec, force) -> None:
    """The force frame's layout in `spec` from the sensor's scaling (``ForceScaling``)."""
    config = force.config
    if len(config.signals) > MAX_FORCE:
        raise WatchdogSpecError(f"the core holds up to {MAX_FORCE} force signals, not {len(config.signals)}")
    spec.nf, spec.sensor_cob, spec.sensor_len = len(config.signals), force.frame_id, force.length
    sensor_signals(spec, config, force.message)
    spec.full_scale, spec.overload = float(force.full_scale), force.OVERLOAD


def sensor_frame(spec: HcDeviceSpec, force, counter: int) -> bytes:
    """The C side's force frame (for the tests against ``ForceScaling.encode``)."""
    data = (c_uint8 * 8)()
    n = _declared().hc_device_sensor_frame(ctypes.byref(spec), (c_double * MAX_FORCE)(*force), counter, data)
    return bytes(data[:n])


class CoreDevice:
    """The C run cycle of `sim` (a started ``SimExoskeleton`` on a ``CoreUdpBus``).
    ``refusal`` says why it cannot be used (None: it can)."""

    def __init__(self, sim):
        self.sim = sim
        self.refusal: str | None = None
        self._lib = _declared()
        self.spec, self.state = HcDeviceSpec(), HcDeviceState()
        self.interrupt = c_int(0)  # set while another thread waits for the device (hand_back)
        self._waiting, self._waiting_lock = 0, threading.Lock()
        self._frame = HcFrame()
        self._chunk = np.zeros(0)
        self._flushed = 0  # rows of the current chunk already in the log
        self._spares = SpareChunks()
        try:
            self._fixed()
        except (WatchdogSpecError, ValueError) as e:
            self.refusal = str(e)
            return
        for d in sim.drives:  # the bridge's heartbeats the C cycle heard
            d.consumer.heard_elsewhere = lambda: self.state.master_heartbeat_t

    def _fixed(self) -> None:
        """What does not change during the run: the physics' entry points and the layouts."""
        sim, spec = self.sim, self.spec
        from .canbus import CoreUdpBus
        if not isinstance(sim.network.bus, CoreUdpBus):
            raise ValueError("the device's bus is not the core's transport (udp_multicast with the core built)")
        loop = sim.stepper.native
        if loop is None:
            raise ValueError("the physics steps in Python (not every component is an FMU stepper.c can call)")
        binding = next(b for b in loop.bindings if getattr(b, "fmu", None) is sim._arm_component)
        if binding.fmi3:
            raise ValueError("the arm's FMU is FMI 3.0: the core sets an FMI 2.0 arm's torques")
        if len(sim.drives) > MAX_DRIVES:
            raise ValueError(f"the core holds up to {MAX_DRIVES} drives, not {len(sim.drives)}")
        ph = spec.physics
        (ph.run, ph.slots, ph.n_slots, ph.signals, ph.ops, ph.n_ops, ph.failure) = loop.step_call()
        ph.h, ph.jacobi = sim.stepper.h, int(sim.stepper.jacobi)
        ph.arm, ph.set_real = binding.instance, ctypes.cast(binding.set_real, c_void_p).value
        n = len(sim.drives)
        for i, vr in enumerate(sim._tau_handle.vrs):
            ph.tau_vr[i] = vr
        for i in range(n):
            ph.q_index[i], ph.qd_index[i] = int(sim._slots[sim._q][i]), int(sim._slots[sim._qd][i])
        for j, slot in enumerate(sim._slots[sim._f]):
            ph.f_index[j] = int(slot)
        spec.n = n
        sensor_layout(spec, sim.force)
        for i, d in enumerate(sim.drives):
            spec.gear[i], spec.counts_per_rad[i] = d.gear, d._counts_per_rad
        self._width = 5 + 4 * n + spec.nf
        self._new_chunk()

    def _new_chunk(self) -> None:
        self._chunk = self._spares.take((LOG_ROWS, self._width))
        self.spec.log, self.spec.log_capacity = self._chunk.ctypes.data_as(POINTER(c_double)), LOG_ROWS
        self.state.log_rows, self._flushed = 0, 0

    # -- Python -> C
    def usable(self) -> str | None:
        """None if the C cycle can serve the device now, else why not (the Python device
        serves). Fills the spec from the drives' objects."""
        sim = self.sim
        if self.refusal:
            return self.refusal
        if any(d.state != "OPERATION ENABLED" for d in sim.drives):
            return "not every drive is in OPERATION ENABLED"
        first = sim.faults.first_run_cycle()
        if first is not None and sim.cycle >= first:
            return f"a planned fault acts from cycle {first}"
        spec = self.spec
        spec.python_cycle = first if first is not None else 2 ** 62
        for i, d in enumerate(sim.drives):
            if not (reason := self._pdos(i, d)) is None:
                return reason
            if transition("OPERATION ENABLED", d._cw) is not None:  # the C side holds the state where it is
                return f"drive {d.id}'s controlword 0x{d._cw:04X} leaves OPERATION ENABLED"
            c = d._cached
            spec.controlword[i] = d._cw
            spec.enabled[i] = int(c[pdo.MODES_DISPLAY] == pdo.CYCLIC_SYNCHRONOUS_TORQUE)
            spec.max_torque[i], spec.rated_torque[i] = c[pdo.MAX_TORQUE], c[pdo.RATED_TORQUE]
        master = sim.config.master_id
        watching = all(d.heard_bridge is not None and d.consumer.producer == master and d.consumer.seen is not None
                       for d in sim.drives)
        spec.heartbeat_cob = HEARTBEAT_BASE + master if watching else 0
        own = set(sim.network.bus._own) | {spec.sensor_cob}
        own |= {spec.tpdo[i][p].cob for i in range(spec.n) for p in range(spec.n_tpdo[i])}
        own |= {base + d.id for d in sim.drives for base in (0x080, 0x580, HEARTBEAT_BASE)}  # EMCY, SDO answers
        if len(own) > MAX_OWN:
            return f"the device sends {len(own)} COB-IDs; the core drops the echoes of up to {MAX_OWN}"
        for j, cob in enumerate(sorted(own)):
            spec.own_cob[j] = cob
        spec.n_own = len(own)
        return None

    def _pdos(self, i: int, d) -> str | None:
        spec = self.spec
        spec.n_tpdo[i], spec.n_rpdo[i] = len(d.tpdos), len(d.rpdo)
        if len(d.tpdos) > MAX_PDO or len(d.rpdo) > MAX_PDO:
            return f"drive {d.id} has more than {MAX_PDO} PDOs a way"
        for p, (cob, trans, start, entries) in enumerate(d.tpdos):
            out = spec.tpdo[i][p]
            out.cob, out.trans, out.start, out.n = cob, trans, start, len(entries)
            if len(entries) > MAX_ENTRIES:
                return f"drive {d.id}'s TPDO 0x{cob:03X} maps more than {MAX_ENTRIES} objects"
            for e, entry in enumerate(entries):
                index, sub = entry >> 16, (entry >> 8) & 0xFF
                if sub == 0 and index in SOURCES:
                    out.entry[e].source, out.entry[e].size = SOURCES[index]
                else:
                    value = d.node.get_data(index, sub)
                    if len(value) > 8:
                        return f"drive {d.id}'s TPDO 0x{cob:03X} maps 0x{index:04X}:{sub} of {len(value)} bytes"
                    out.entry[e].source, out.entry[e].size = SRC_CONST, len(value)
                    out.entry[e].value[:len(value)] = value
        for p, (cob, entries) in enumerate(d.rpdo):
            out = spec.rpdo[i][p]
            out.cob, out.n, out.length = cob, len(entries), sum(e & 0xFF for e in entries) // 8
            if len(entries) > MAX_ENTRIES:
                return f"drive {d.id}'s RPDO 0x{cob:03X} maps more than {MAX_ENTRIES} objects"
            for e, entry in enumerate(entries):
                index, sub = entry >> 16, (entry >> 8) & 0xFF
                if index >= 0x1000 and (sub != 0 or index not in DESTINATIONS):
                    return f"drive {d.id}'s RPDO 0x{cob:03X} maps 0x{index:04X}:{sub}, which only Python writes"
                out.dest[e] = DST_SKIP if index < 0x1000 else DESTINATIONS[index]
                out.size[e] = (entry & 0xFF) // 8
        return None

    def put(self) -> None:
        """The Python device's cycle state into the C state."""
        sim, st = self.sim, self.state
        st.cycle, st.syncs, st.sensor_counter, st.step = sim.cycle, sim.syncs, sim._sensor_counter, sim.stepper.k
        st.started, st.advanced = int(sim.started), int(sim._advanced)
        for i, d in enumerate(sim.drives):
            st.fresh[i], st.target[i], st.applied[i], st.tau[i] = int(d.fresh), d.target, d.applied, sim._tau[i]
        st.last_sensor_len = 0

    # -- C -> Python
    def take(self, measure: bool = True) -> None:
        """The C state back into the Python device: its counters, its drives' objects (what
        an SDO upload or the Python cycle reads next; with `measure`, the measurement's,
        which the caller otherwise measures itself), and the log's new rows."""
        sim, st = self.sim, self.state
        sim.syncs_in_core += st.syncs - sim.syncs
        sim.cycle, sim.syncs, sim._sensor_counter, sim.stepper.k = st.cycle, st.syncs, st.sensor_counter, st.step
        sim.started, sim._advanced = bool(st.started), bool(st.advanced)
        sim._tau = [st.tau[i] for i in range(len(sim.drives))]
        if st.last_sensor_len:
            sim._last_sensor = bytes(st.last_sensor[:st.last_sensor_len])
        for i, d in enumerate(sim.drives):
            d.fresh, d.target, d.applied = bool(st.fresh[i]), st.target[i], st.applied[i]
            d.store(pdo.TARGET_TORQUE, d.target, 2, signed=True)
            d.store(pdo.TORQUE_ACTUAL, d.applied, 2, signed=True)
        self.flush()
        if measure:
            sim._measure()

    def flush(self) -> None:
        """The log's rows written since the last flush, appended to the device's log (as
        one chunk that ``rows`` expands at the report): a full chunk as it is, since a spare
        replaces it, a part one as a copy, since the C cycle writes on in it. A full chunk
        comes back between a SYNC's answer and the next SYNC: copying it and allocating the
        next one there (fresh memory, its pages faulted in at once under mlockall) took
        0.75-1.2 ms, in both devices of a 2-arm run at once, whose chunks fill in the same
        cycle; the hand-over now takes 0.17-0.41 ms."""
        rows = self.state.log_rows
        if rows > self._flushed:
            part = self._chunk[self._flushed:rows]
            self.sim.log.append(LogChunk(part if rows >= LOG_ROWS else part.copy(), len(self.sim.drives),
                                         self.spec.nf))
            self._flushed = rows
        if rows >= LOG_ROWS:
            self._new_chunk()

    def hand_back(self) -> None:
        """From another thread, before it takes the device's lock (which ``serve``'s caller
        holds): the C cycle returns (HC_DEV_INTERRUPTED) within 2 ms, and does not serve
        again until every such thread has called ``handed_back``."""
        with self._waiting_lock:
            self._waiting += 1
            self.interrupt.value = 1

    def handed_back(self) -> None:
        """The thread of ``hand_back`` has the device's lock."""
        with self._waiting_lock:
            self._waiting -= 1
            self.interrupt.value = int(self._waiting > 0)

    def raise_failure(self) -> None:
        """Raise the error of the FMI call that failed (HC_DEV_STEP_FAILED), as the Python
        device's step would have."""
        sim, st = self.sim, self.state
        t = sim.stepper.k * sim.stepper.h
        if st.step_failed_in_set:
            sim._arm_component.fail(sim._arm_component.calls["set"], st.step_status, t)
        sim.stepper.native.fail(t)

    def serve(self, deadline: float) -> tuple[int, HcFrame]:
        """Until something is Python's: (HC_DEV_*, the frame for HC_DEV_FRAME)."""
        status = self._lib.hc_device_serve(ctypes.byref(self.spec), ctypes.byref(self.state),
                                           self.sim.network.bus._transport, deadline, ctypes.byref(self.interrupt),
                                           ctypes.byref(self._frame))
        return status, self._frame


class SpareChunks:
    """A log chunk allocated ahead, off the cycle, by a thread of its own under SCHED_OTHER:
    ``take`` hands the spare over (allocating one only if none is ready, as at the first
    call) and has the thread make the next. The thread is a daemon that waits while no
    chunk is wanted."""

    def __init__(self):
        self._spare: np.ndarray | None = None
        self._shape: tuple[int, int] | None = None
        self._wanted = threading.Event()
        self._thread: threading.Thread | None = None

    def take(self, shape: tuple[int, int]) -> np.ndarray:
        chunk, self._spare = self._spare, None
        if chunk is None or chunk.shape != shape:
            chunk = self._allocate(shape)
        self._shape = shape
        if self._thread is None:
            self._thread = threading.Thread(target=self._make, name="device log spare", daemon=True)
            self._thread.start()
        self._wanted.set()
        return chunk

    def _make(self) -> None:
        leave_realtime()  # the process's real-time priority is for the cycle, not for this
        while True:
            self._wanted.wait()
            self._wanted.clear()
            if self._spare is None:
                self._spare = self._allocate(self._shape)

    @staticmethod
    def _allocate(shape: tuple[int, int]) -> np.ndarray:
        """np.zeros, whose allocation leaves other Python threads running: beside a busy
        thread, a chunk of 4096 x 19 held it up 0.03 ms at the median (0.54 ms at most, 30
        tries, under mlockall), where an mmap.mmap of the same size, which keeps the
        interpreter lock while its pages are made, held it up 0.54 ms (4.0 ms at most)."""
        return np.zeros(shape)


class LogChunk:
    """Rows of the C cycle's log (hilcore.h's HC_DEV_LOG_WIDTH layout), expanded into the
    Python device's log rows by ``rows``."""

    def __init__(self, rows: np.ndarray, n: int, nf: int):
        self._rows, self._n, self._nf = rows, n, nf

    def rows(self) -> list[dict]:
        n, out = self._n, []
        for r in self._rows:
            out.append({"sync": int(r[0]), "t": float(r[1]), "t_sent": float(r[2]), "counter": int(r[3]),
                        "cycle": int(r[4]), "tau": r[5:5 + n].tolist(),
                        "permille": [int(v) for v in r[5 + n:5 + 2 * n]],
                        "target": [int(v) for v in r[5 + 2 * n:5 + 3 * n]],
                        "states": ["OPERATION ENABLED"] * n, "q": r[5 + 3 * n:5 + 4 * n].tolist(),
                        "f": r[5 + 4 * n:5 + 4 * n + self._nf].tolist()})
        return out
