"""A simulated CiA 402 drive in cyclic synchronous torque: a canopen ``LocalNode`` with
the bridge's EDS, the device side of the CiA 402 state machine (canopen's transition
table and statusword patterns, with the command decoding of a device), the heartbeat
consumer (0x1016) on the drive's own clock, EMCY on faults, and its own PDO engine,
which reads the mapping the bridge wrote by SDO from its object dictionary.

What a test needs to see of the arming is kept: each drive's states and its consumer's
watching, with their times (``history``), and the SDO requests it received from the
bridge's first heartbeat on (``sdo_requests``). Two faults act there: an SDO server that
goes silent from a given request (``sdo_silent_from``) and an interlock that keeps the
drive out of OPERATION ENABLED (``refuse_enable``)."""
from __future__ import annotations

import math
import threading
import time
from typing import Callable

import canopen
from canopen.profiles.p402 import State402
from canopen.sdo.exceptions import SdoAbortedError

from ..files import drive_dictionary
from ..protocol import pdo

VALUE_RANGE_EXCEEDED = 0x06090030  # SDO abort code
EMCY_HEARTBEAT = 0x8130  # CiA 301 error code: life guard or heartbeat error
REMOTE, VOLTAGE_ENABLED = 0x0200, 0x0010  # statusword bits 9 and 4, which canopen's state patterns leave out
NO_VOLTAGE = ("NOT READY TO SWITCH ON", "SWITCH ON DISABLED")

# The bits each device control command fixes (CiA 402, "device control commands"): a
# master's table names one controlword per transition, a device decodes a family of them.
COMMAND_MASK = {State402.CW_DISABLE_VOLTAGE: 0x02, State402.CW_QUICK_STOP: 0x06, State402.CW_SHUTDOWN: 0x87,
                State402.CW_SWITCH_ON: 0x8F, State402.CW_OPERATION_ENABLED: 0x8F}
# transitions by controlword: canopen's table without the automatic ones and the fault
# reset (an edge, see ``SimDrive.controlword``), plus those of CiA 402 it leaves out (a
# master walks one path; a device answers every command)
AUTOMATIC = ("START", "NOT READY TO SWITCH ON", "FAULT REACTION ACTIVE")  # states a device leaves by itself
TRANSITIONS = [(start, target, cw) for (start, target), cw in State402.TRANSITIONTABLE.items()
               if start not in AUTOMATIC and cw in COMMAND_MASK] + [
    ("READY TO SWITCH ON", "SWITCH ON DISABLED", State402.CW_QUICK_STOP),   # 7 by quick stop
    ("SWITCHED ON", "SWITCH ON DISABLED", State402.CW_QUICK_STOP),          # 10 by quick stop
    # 12: with quick-stop option 2 (0x605A, which the bridge sets) the drive leaves quick stop by itself
    ("QUICK STOP ACTIVE", "SWITCH ON DISABLED", State402.CW_QUICK_STOP),
    ("READY TO SWITCH ON", "SWITCHED ON", State402.CW_OPERATION_ENABLED),   # 3: switch on and enable in one word
]


def transition(state: str, cw: int) -> str | None:
    """The state the command `cw` takes a drive in `state` to (``TRANSITIONS``), or None
    if it leaves it where it is (FAULT's reset is ``SimDrive.controlword``'s)."""
    for start, target, command in TRANSITIONS:
        if start == state and cw & COMMAND_MASK[command] == command:
            return target
    return None


def statusword(state: str) -> int:
    """The statusword of a drive in `state`: canopen's pattern of the state, remote
    (bit 9), and voltage enabled (bit 4) once the power stage has voltage."""
    return State402.SW_MASK[state][1] | REMOTE | (0 if state in NO_VOLTAGE else VOLTAGE_ENABLED)


class HeartbeatConsumer:
    """A drive's heartbeat consumer (0x1016 sub 1 = producer id << 16 | ms), on the
    drive's own clock as on a real drive: a timer thread that wakes at the consumer
    deadline, whatever the bus carries. A dead bus brings no SYNC, so a check at SYNC
    would never fire. As in CiA 301 it starts monitoring at the first heartbeat
    received, and fires once per loss: `expired(now, last_seen)` is called in the timer's
    thread, with perf_counter times. ``start`` and ``stop`` run the thread. Heartbeats
    heard by the HIL core's device cycle (``core.device``), which does not wake this
    thread for each, are in ``heard_elsewhere()``: read before the consumer fires."""

    def __init__(self, name: str, expired: Callable[[float, float], None],
                 note: Callable[[str], None] = lambda what: None):
        self.name, self._expired, self._note = name, expired, note
        self.value = 0          # 0x1016 sub 1
        self.seen: float | None = None  # perf_counter time of the last heartbeat from the producer
        self._fired = False     # expired since the last heartbeat
        self._handled = False   # and its expiry handled (the drive's fault reaction)
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self._stopping = False
        self.heard_elsewhere: Callable[[], float] = lambda: 0.0  # the latest such heartbeat (0: none)

    @property
    def producer(self) -> int:
        return (self.value >> 16) & 0x7F

    @property
    def timeout(self) -> float:
        """The consumer time, s (0: not monitoring)."""
        return (self.value & 0xFFFF) * 1e-3

    def configure(self, value: int) -> None:
        """A write of 0x1016 sub 1: monitoring starts again at the next heartbeat (a
        heartbeat seen before it does not count: it would expire at once)."""
        with self._cv:
            was = self.timeout
            self.value, self.seen, self._fired, self._handled = value, None, False, False
            if was and not self.timeout:
                self._note("heartbeat consumer off")
            self._cv.notify_all()

    def heartbeat(self, now: float) -> None:
        with self._cv:
            if self.seen is None and self.timeout:
                self._note("heartbeat consumer watching")
            self.seen, self._fired, self._handled = now, False, False
            self._cv.notify_all()

    def settle(self, margin: float = 0.05) -> None:
        """Wait until a consumer that is watching has fired, or until `margin` s past
        its deadline: a real drive outlives the bridge's process, and its consumer
        still fires after the bridge has stopped waiting for it."""
        with self._cv:
            if not self.timeout or self.seen is None or self._handled or self._stopping:
                return
            end = max(self.seen, self.heard_elsewhere()) + self.timeout + margin
            self._cv.wait_for(lambda: self._handled or time.perf_counter() > end, max(0.0, end - time.perf_counter()))

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
            self._thread.start()

    def stop(self) -> None:
        with self._cv:
            self._stopping = True
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(1.0)

    def _run(self) -> None:
        while True:
            with self._cv:
                if self._stopping:
                    return
                if not self.timeout or self.seen is None or self._fired:
                    self._cv.wait()
                    continue
                left = self.seen + self.timeout - time.perf_counter()
                if left <= 0 and self.heard_elsewhere() > self.seen:
                    self.seen = self.heard_elsewhere()
                    continue
                if left > 0:
                    self._cv.wait(left)
                    continue
                self._fired, seen = True, self.seen
            self._expired(time.perf_counter(), seen)
            with self._cv:
                self._handled = self.seen == seen  # (unless a heartbeat came meanwhile)
                self._cv.notify_all()  # settle() waits for it


class SimDrive:
    """One CiA 402 drive in cyclic synchronous torque.

    Parameters
    ----------
    network : the simulated exoskeleton's canopen network
    node_id : the drive's node id
    index : its joint (0-based): its gear ratio in `config`
    config : the bus's configuration
    on_heartbeat_lost : called in the consumer's timer thread as ``(drive, now,
        last_seen)`` when the heartbeat it consumes is older than the consumer time
        (default: the drive's fault reaction)
    """

    def __init__(self, network: canopen.Network, node_id: int, index: int, config,
                 on_heartbeat_lost: Callable[["SimDrive", float, float], None] | None = None):
        self.id, self.index = node_id, index
        self.gear = config.gear_ratio[index]
        # the drive's own encoder: 4 counts per line (quadrature) of the motor's encoder, so
        # counts per joint rad = 4 x lines x gear / 2 pi; the bridge converts with its own
        # code (protocol/scaling.py), and a scaling error there does not cancel out here
        self._counts_per_rad = 4 * config.encoder_lines * self.gear / (2 * math.pi)
        self.node = canopen.LocalNode(self.id, drive_dictionary(self.id))
        network.add_node(self.node)
        network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        network.subscribe(self.node.sdo.rx_cobid, self._on_sdo_request)  # counted, and silenced by the fault
        self.node.add_write_callback(self._on_write)
        self.history: list[dict] = []  # {"t", "state"} on each change; {"t", "event"} of the heartbeat consumer
        self.heard_bridge: float | None = None  # perf_counter time of the bridge's first heartbeat: arming begins
        self.sdo_requests: list[str] = []  # from the bridge's first heartbeat on, e.g. "upload 0x6041:0"
        self.sdo_silent_from: int | None = None  # fault: from this request on (1: the first) none is answered
        self.refuse_enable = False  # fault: an interlock (e.g. safe torque off) keeps it out of OPERATION ENABLED
        self.on_fault: Callable[[dict], None] = lambda what: None  # told when a fault of the arming acts
        self.state = "NOT READY TO SWITCH ON"
        self._cw = 0
        self.target = 0       # 0x6071 as received, per-mille; applied at the next SYNC
        self.applied = 0      # per-mille acting during the current step
        lost = on_heartbeat_lost or (lambda drive, now, seen: drive.fault(EMCY_HEARTBEAT))
        self.consumer = HeartbeatConsumer(f"drive {node_id} heartbeat consumer", lambda now, seen: lost(self, now, seen),
                                          self._note)
        self.tpdos: list = []
        self.rpdo: list = []
        self.rpdo_subscriptions: list = []
        self.fresh = False  # a command arrived since the last SYNC
        self._cached = {pdo.MODES_DISPLAY: 0, pdo.MAX_TORQUE: self._u(pdo.MAX_TORQUE), pdo.RATED_TORQUE: 0}
        self._set_state("SWITCH ON DISABLED")  # transition 1, automatic after power-up

    # -- object dictionary
    def _u(self, index, sub=0, signed=False) -> int:
        return int.from_bytes(self.node.get_data(index, sub), "little", signed=signed)

    def store(self, index, value, size, sub=0, signed=False):
        """Write an object of the drive's dictionary, as its firmware does."""
        self.node.data_store.setdefault(index, {})[sub] = int(value).to_bytes(size, "little", signed=signed)

    def _on_write(self, index, subindex, od, data):
        value = int.from_bytes(data, "little", signed=index in (pdo.MODES_OF_OPERATION, pdo.TARGET_TORQUE))
        if index in self._cached:
            self._cached[index] = value  # read at every SYNC: kept beside the object dictionary
        if index == pdo.CONTROLWORD:
            self.controlword(int.from_bytes(data, "little"))
        elif index == pdo.MODES_OF_OPERATION:
            if value not in (0, pdo.CYCLIC_SYNCHRONOUS_TORQUE):
                raise SdoAbortedError(VALUE_RANGE_EXCEEDED)  # only CST is supported
            self.store(pdo.MODES_DISPLAY, value, 1, signed=True)
            self._cached[pdo.MODES_DISPLAY] = value
        elif index == pdo.TARGET_TORQUE:
            self.target = value
        elif index == pdo.CONSUMER_HEARTBEAT and subindex == 1:
            self.consumer.configure(value)

    def _note(self, event: str) -> None:
        self.history.append({"t": time.perf_counter(), "event": event})

    def hear_bridge(self, now: float) -> None:
        """The bridge's heartbeat was received (whatever the consumer's setting)."""
        if self.heard_bridge is None:
            self.heard_bridge = now

    def _on_sdo_request(self, can_id, data, timestamp):
        if self.heard_bridge is not None:
            command, index, sub = data[0] & 0xE0, int.from_bytes(data[1:3], "little"), data[3]
            kind = {0x40: "upload", 0x20: "download", 0x80: "abort"}.get(command, f"command 0x{command:02X}")
            self.sdo_requests.append(f"{kind} 0x{index:04X}:{sub}")
            n = len(self.sdo_requests)
            if self.sdo_silent_from is not None and n >= self.sdo_silent_from:
                if n == self.sdo_silent_from:
                    self.on_fault({"fault": "sdo_timeout", "node": self.id, "request": n,
                                   "sdo": self.sdo_requests[-1]})
                return  # neither acted on nor answered
        self.node.sdo.on_request(can_id, data, timestamp)

    # -- CiA 402 state machine
    def _set_state(self, state: str):
        if state != self.state:
            self.history.append({"t": time.perf_counter(), "state": state})
        self.state = state
        self.store(pdo.STATUSWORD, statusword(state), 2)

    def controlword(self, cw: int):
        """The device side of CiA 402's state machine: a fault reset on the rising edge
        of bit 7 in FAULT, otherwise the transition the command selects (``TRANSITIONS``)."""
        reset = State402.CW_SWITCH_ON_DISABLED  # bit 7: fault reset
        rising_reset = cw & reset and not self._cw & reset
        self._cw = cw
        if self.state == "FAULT":
            if rising_reset:
                self.store(pdo.ERROR_CODE, 0, 2)
                self.store(pdo.ERROR_REGISTER, 0, 1)
                self._set_state("SWITCH ON DISABLED")  # 15
            return
        target = transition(self.state, cw)
        if target == "OPERATION ENABLED" and self.refuse_enable:
            self.on_fault({"fault": "refuse_enable", "node": self.id, "state": self.state})
        elif target is not None:
            self._set_state(target)

    def fault(self, code: int):
        """Fault reaction: torque off at once, FAULT, error code, EMCY."""
        if self.state == "FAULT":
            return
        self.applied = 0
        self.store(pdo.TORQUE_ACTUAL, 0, 2, signed=True)
        self._set_state("FAULT REACTION ACTIVE")
        self.store(pdo.ERROR_CODE, code, 2)
        self.store(pdo.ERROR_REGISTER, 0x01, 1)
        self._set_state("FAULT")  # 14
        self.node.emcy.send(code, 0x01)

    # -- measurement
    def position_counts(self, rad: float) -> int:
        """A joint angle or rate (rad, rad/s) as the drive reports it in 0x6064 or 0x606C."""
        counts = round(rad * self._counts_per_rad)
        if not -(1 << 31) <= counts < (1 << 31):
            raise OverflowError(f"drive {self.id}: {rad} rad is {counts} counts, beyond int32")
        return counts

    # -- torque
    def latch_torque(self) -> float:
        """At SYNC: the per-mille received before it becomes the acting torque (N.m at the joint)."""
        c = self._cached
        enabled = self.state == "OPERATION ENABLED" and c[pdo.MODES_DISPLAY] == pdo.CYCLIC_SYNCHRONOUS_TORQUE
        limit = c[pdo.MAX_TORQUE]
        self.applied = max(-limit, min(limit, self.target)) if enabled else 0
        self.store(pdo.TORQUE_ACTUAL, self.applied, 2, signed=True)
        return self.applied * c[pdo.RATED_TORQUE] / 1e6 * self.gear

    # -- PDO engine: the mapping the bridge wrote, read back from the object dictionary
    def load_pdos(self):
        """Read the PDO communication and mapping parameters (0x1400/0x1600,
        0x1800/0x1A00) the bridge wrote, as the drive enters NMT operational."""
        self.tpdos = []
        for k in range(2):
            cob = self._u(0x1800 + k, 1)
            if cob & 0x80000000:
                continue
            entries = [self._u(0x1A00 + k, s) for s in range(1, self._u(0x1A00 + k) + 1)]
            self.tpdos.append((cob & 0x7FF, self._u(0x1800 + k, 2), self._u(0x1800 + k, 6), entries))
        self.rpdo = []
        for k in range(2):
            cob = self._u(0x1400 + k, 1)
            if not cob & 0x80000000:
                entries = [self._u(0x1600 + k, s) for s in range(1, self._u(0x1600 + k) + 1)]
                self.rpdo.append((cob & 0x7FF, entries))

    def on_rpdo(self, entries, data: bytes):
        """Unpack an RPDO by its mapping; writes go through the object dictionary."""
        if len(data) != sum(e & 0xFF for e in entries) // 8:
            return  # wrong length: ignored, as CiA 301 requires
        offset = 0
        for e in entries:
            index, sub, size = e >> 16, (e >> 8) & 0xFF, (e & 0xFF) // 8
            chunk = bytes(data[offset:offset + size])
            offset += size
            if index >= 0x1000:
                self.node.set_data(index, sub, chunk)

    def tpdo_frames(self, counter: int) -> list[tuple[int, bytes, bool]]:
        """(COB-ID, data, is_position_pdo) of the TPDOs due at this SYNC."""
        frames = []
        for cob, trans, start, entries in self.tpdos:
            if trans == 0 or trans > 240:
                continue  # acyclic or event-driven: not used on this bus
            if trans > 1 and (counter - start) % trans:
                continue  # every trans-th SYNC, from the SYNC whose counter is the start value
            data = b"".join(self.node.get_data(e >> 16, (e >> 8) & 0xFF) for e in entries)
            frames.append((cob, data, any(e >> 16 == pdo.POSITION_ACTUAL for e in entries)))
        return frames
