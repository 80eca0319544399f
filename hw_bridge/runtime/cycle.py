"""One bus's phase-locked cycle: send SYNC (with its counter), then each drive's RPDO
(controlword + per-mille target torque) and, every heartbeat period, the bridge's
heartbeat; then collect the position/velocity TPDOs, the status TPDOs that are due and
the force frame, until the bus's deadline.

The heartbeat tells the drives that the bridge commands them: during the run it goes
out only in a cycle whose SYNC and RPDOs went out. A bus on which they fail is left
silent, so that the drives' heartbeat consumers stop the arm even when the heartbeat
frame alone would still pass. Before the run, while the bridge arms the drives by SDO
(no cycle runs then: 20-90 ms here), a thread of its own sends it every heartbeat
period (``start_heartbeat``), so that every drive's consumer is watching before the
drive is enabled; the run's first cycle takes it over.

Each bus has its own deadline: the cycle's (``Pacer.cycle_deadline``) shifted by the
time its SYNC left after the cycle's first SYNC on any bus (``sync_offsets``). The
engine begins every bus's cycle before any controller steps (``master.DeferredNeeds``),
so arm_b's SYNC leaves right after arm_a's RPDOs; before, it waited for arm_a's answers
and controller, about 0.3 ms (docs/hardware.md).

canopen's periodic SYNC and RPDO senders are not used: they drift apart (in an earlier
measurement here, 2.5 % of cycles carried a stale RPDO). Two ways of receiving: while
the drives are configured (SDO) canopen's notifier thread receives; during the run the
loop's own thread does (``start_pumping``), which saves a thread handoff per frame.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import can
import canopen
from canopen.network import MessageListener
from canopen.nmt import NMT_STATES
from canopen.profiles.p402 import State402

from ..files import drive_dictionary
from ..protocol import pdo
from ..protocol.transport import UDP_RECEIVE_BUFFER, EchoFilter, discard_pending, open_bus, set_receive_buffer
from .safety import counter_offset, send_failed

NMT_OPERATIONAL = {name: code for code, name in NMT_STATES.items()}["OPERATIONAL"]
SYNC_COB_ID, HEARTBEAT_BASE = 0x080, 0x700
UNARMED_WAIT = 0.05  # s an unarmed cycle (initialization) waits for its answers


@dataclass
class Received:
    """What one cycle received by its deadline (None: not received)."""
    motion: list            # per drive: (position, velocity) in encoder counts
    status: list            # per drive: (statusword, torque actual per-mille), when due
    sensor: bytes | None    # the force frame
    send_error: str | None  # the first send of the cycle that failed
    sync: int | None = None  # SYNCs sent on the bus up to this cycle's; None if its SYNC failed


class BusCycle:
    """The cycle of one bus (see the module doc).

    Parameters
    ----------
    config : the bus's configuration (``protocol.config.BusConfig``)
    pacer : the run's clock (``rt.Pacer``): the cycle's deadline
    sensor : the force frame's (COB-ID, length)
    bus : an open python-can bus to use instead of opening `config`'s
    """

    def __init__(self, config, pacer, sensor: tuple[int, int], bus: can.BusABC | None = None):
        self.config, self.pacer, self.n = config, pacer, config.joints
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.05  # the notifier stops within this when the run starts
        self.echo = EchoFilter(config.own_cob_ids(), MessageListener(self.network))
        self.network.listeners = [self.echo]
        od = drive_dictionary()
        self._command_codec, self._motion_codec, self._status_codec = (
            layout.codec(od) for layout in (pdo.COMMAND, pdo.MOTION, pdo.STATUS))
        self._command_cobs: list[int | None] = [None] * self.n
        self._counter_max = pdo.sync_overflow(config.status_every)
        self._status_start = [pdo.status_start(i, config.status_every) for i in range(self.n)]
        self._heartbeat = (bytes([NMT_OPERATIONAL]), HEARTBEAT_BASE + config.master_id)
        self._heartbeat_period = config.safety.heartbeat_ms * 1e-3
        self._heartbeat_sent = -math.inf  # perf_counter time of the bridge's last heartbeat (heartbeat_sent)
        self.heartbeat_error: str | None = None  # the last heartbeat of the arming's thread that failed
        self._beat_lock = threading.Lock()
        self._beat_stop: threading.Event | None = None  # set: the arming's heartbeat thread stops
        self._beat_next = 0.0
        self._cv = threading.Condition()
        self._pending: set = set()        # frames of the current cycle still awaited
        self._frames: dict = {}           # key -> (data, perf_counter time) of the current cycle
        self._pumping = False
        self._t_sync = 0.0
        self._offset = 0.0                # this bus's SYNC after the cycle's first SYNC, s
        self._send_error: str | None = None
        self.bad_frames = 0               # frames of a watched COB-ID with the wrong length
        self.missed_cycles = 0            # run cycles with an expected frame still missing at the deadline
        self.missed_run = self.missed_run_max = 0  # consecutive such cycles: now, the longest
        self.failed_sends = 0             # frames whose send failed
        self.syncs_sent = 0               # every device on the bus counts the SYNCs it receives
        self._sync: int | None = None     # syncs_sent after this cycle's SYNC (None: it failed)
        self.latency: list[float] = []    # SYNC to the last frame received, per cycle, s
        self.sync_offsets: list[float] = []  # per run cycle, s: this bus's SYNC after the cycle's first
        self._counter_of = None           # the force frame's counter (expect_counter)
        self._counter_offset: int | None = None
        self.network.subscribe(sensor[0], self._receiver("sensor", sensor[1]))
        self.core = None  # the core's cycle on the bus (``core.cycle.CoreCycle``) while it has it

    @property
    def heartbeat_sent(self) -> float:
        """perf_counter time of the bridge's last heartbeat on the bus (-inf: none yet),
        the core's while it has the bus."""
        if self.core is not None:
            return max(self._heartbeat_sent, self.core.heartbeat_sent())
        return self._heartbeat_sent

    @heartbeat_sent.setter
    def heartbeat_sent(self, t: float) -> None:
        self._heartbeat_sent = t

    # ---------------------------------------------------------------- set-up
    def connect(self) -> None:
        """Open the bus (unless one was given) and start canopen's notifier."""
        if self.network.bus is None:
            self.network.bus = open_bus(self.config)
        self.network.connect()

    def watch(self, index: int, cob_ids: dict) -> None:
        """Drive `index`'s PDOs are configured with `cob_ids` (layout -> COB-ID): its RPDO
        goes out every cycle, its TPDOs are collected."""
        self._command_cobs[index] = cob_ids[pdo.COMMAND]
        for layout, key in ((pdo.MOTION, "motion"), (pdo.STATUS, "status")):
            self.network.subscribe(cob_ids[layout], self._receiver((key, index), layout.bytes))

    def start_pumping(self, core=None) -> None:
        """From now on the loop's thread receives; canopen's notifier stops. Marked
        first: if stopping the notifier is interrupted, ``stop_pumping`` starts a new
        one (SDO needs it to disable the drives). With `core` (``core.cycle.CoreCycle``,
        its own socket on the bus's channel), the core sends and receives the cycle
        instead, from its first cycle on; the arming's heartbeat stops at once, and the
        core's first cycle sends the next."""
        self._pumping = True
        self.network.notifier.stop(1.0)
        if core is not None:
            self.stop_heartbeat()
            self.core = core
            # python-can's socket hears the whole run too, unread: the kernel's smallest
            # buffer drops it at once, rather than a 4 MiB backlog to drain at the end
            set_receive_buffer(self.network.bus, 0)

    def stop_pumping(self) -> None:
        """canopen's notifier receives again (SDO needs it). After the core's cycle: its
        counts join the bus's, and what its own socket queued meanwhile (the run's
        frames, the drives' old heartbeats) is dropped unread."""
        if self._pumping and self.network.bus is not None:
            self._pumping = False
            if self.core is not None:
                self._take_back()
            self.network.notifier = can.Notifier(self.network.bus, self.network.listeners,
                                                 self.network.NOTIFIER_CYCLE)

    def _take_back(self) -> None:
        core, self.core = self.core, None
        stats = core.close()
        self._heartbeat_sent = max(self._heartbeat_sent, stats.heartbeat_sent)
        self.bad_frames += stats.bad_frames
        self.missed_cycles += stats.missed_cycles
        self.failed_sends += stats.failed_sends
        self.syncs_sent += stats.syncs_sent
        self.echo.dropped += stats.echoes_dropped
        self.latency.extend(core.latency)
        discard_pending(self.network.bus)  # the run's last frames, the drives' old heartbeats
        if self.config.interface == "udp_multicast":
            set_receive_buffer(self.network.bus, UDP_RECEIVE_BUFFER)

    # ---------------------------------------------------------------- the heartbeat of the arming
    def start_heartbeat(self) -> None:
        """The bridge's heartbeat from now on, every heartbeat period, from a thread of
        its own, until the run's first cycle (``send`` with a cycle >= 0) takes it over
        or ``stop_heartbeat``. A send that fails is not counted (``heartbeat_sent``
        keeps the last that went out); the next period tries again, as the cycle does."""
        if self._beat_stop is not None:
            return
        self._beat_stop = stop = threading.Event()
        self._beat_next = time.perf_counter()
        threading.Thread(target=self._beat_loop, args=(stop,), name="bridge heartbeat (arming)", daemon=True).start()

    def beat(self, _thread: threading.Event | None = None) -> bool:
        """One heartbeat now, while the arming's heartbeat runs (and the next one a
        period later); True if it went out."""
        with self._beat_lock:
            current = self._beat_stop
            if current is None or current.is_set() or _thread not in (None, current):
                return False
            now = time.perf_counter()
            self._beat_next = now + self._heartbeat_period
            try:
                self.network.send_message(self._heartbeat[1], self._heartbeat[0])
            except can.CanError as e:
                self.heartbeat_error = f"sending the heartbeat failed: {e}"
                return False
            self.heartbeat_sent = now
            return True

    def stop_heartbeat(self) -> None:
        """The arming's heartbeat stops: none goes out after this returns (the thread
        ends on its own). A no-op if it is not running."""
        with self._beat_lock:
            if self._beat_stop is not None:
                self._beat_stop.set()
                self._beat_stop = None

    @property
    def beating(self) -> bool:
        """The arming's heartbeat is running."""
        return self._beat_stop is not None

    def _beat_loop(self, stop: threading.Event) -> None:
        while not stop.wait(max(0.0, self._beat_next - time.perf_counter())):
            self.beat(stop)

    def disconnect(self) -> str | None:
        """Release the bus; returns why that failed, if it did."""
        self.stop_heartbeat()
        try:
            if self.core is not None:  # a run that never disabled a drive: the core's socket and counts too
                self._take_back()
            if self.network.bus is not None:
                self.network.disconnect()
        except Exception as e:  # shutting down a broken bus
            return str(e)
        return None

    # ---------------------------------------------------------------- the cycle
    def expect_counter(self, counter_of, offset: int | None) -> None:
        """The force frame's counter as the supervision expects it in the cycles sent from
        now on (as the core's ``hc_bus_expect_counter``): `counter_of` reads a frame's
        counter (None: it has none), `offset` = counter - SYNCs sent, mod 256 (None: not
        learnt yet). A force frame off it is not this cycle's (an earlier cycle's, late; or
        a stalled sensor's): it does not complete the cycle, which waits on for its own
        until the deadline, and is the cycle's frame only if none of its own comes. Taken
        as this cycle's, a late answer would complete the window while this cycle's answer
        is still on its way, which would then complete the next window: a cascade of frames
        one cycle old that only ended at sensor_missing_cycles (issue 28's one-arm stops)."""
        self._counter_of = counter_of if offset is not None else None
        self._counter_offset = offset

    def _stale(self, data: bytes) -> bool:
        return (self._counter_of is not None and self._sync is not None
                and counter_offset(self._counter_of(data), self._sync) != self._counter_offset)

    def run(self, k: int, command: tuple[int, list[int]] | None) -> Received:
        """One whole cycle: ``send`` then ``collect``."""
        self.send(k, command)
        return self.collect(k)

    def send(self, k: int, command: tuple[int, list[int]] | None) -> None:
        """SYNC for cycle `k` (counter 1..overflow), then the drives' RPDOs with
        `command` = (controlword, per-mille per drive); None sends SYNC alone
        (initialization, before any drive is enabled)."""
        if k >= 0 and self._beat_stop is not None:
            self.stop_heartbeat()  # the run's cycle takes the heartbeat over, from the last one sent
        if self.core is not None:  # the safe stop's cycles after the core's run
            self._t_sync = time.perf_counter()
            self._offset = self.pacer.synced(k, self._t_sync)
            self.core.send(k, command)
            return
        counter = k % self._counter_max + 1 if k >= 0 else 1
        due_status = {i for i, s in enumerate(self._status_start) if s == 0 or s == counter}
        expect = {("motion", i) for i in range(self.n)} | {("status", i) for i in due_status} | {"sensor"}
        if self._pumping:
            self._pump(None)  # frames that came after the last deadline are late: dropped with the old cycle
        with self._cv:
            self._pending = expect
            self._frames = {}
        self._send_error = None
        self._t_sync = t_sync = time.perf_counter()
        self._offset = self.pacer.synced(k, t_sync) if k >= 0 else 0.0
        if k >= 0:
            self.sync_offsets.append(self._offset)
        self._sync = None
        if self._send(SYNC_COB_ID, bytes([counter]), "SYNC"):
            self.syncs_sent += 1
            self._sync = self.syncs_sent
        if command is None:
            return
        controlword, permille = command
        for cob_id, p in zip(self._command_cobs, permille):
            self._send(cob_id, self._command_codec.pack(controlword, p), "RPDO")
        # by time (cycles may stretch), and only after a SYNC and RPDOs that went out (module doc)
        if self._send_error is None and t_sync - self.heartbeat_sent >= self._heartbeat_period:
            if self._send(self._heartbeat[1], self._heartbeat[0], "heartbeat"):
                self.heartbeat_sent = t_sync

    def collect(self, k: int) -> Received:
        """The cycle's frames, up to its deadline; at once for a run cycle whose SYNC
        did not go out, since nothing answers it (unpaced, each such cycle would idle
        the whole wait, and a dead bus would pass 20 times slower than in real time)."""
        if self.core is not None:
            return self.core.collect(self.pacer.cycle_deadline(k, self._offset))
        if k >= 0 and self._sync is None:
            deadline = time.perf_counter()
        else:
            deadline = self.pacer.cycle_deadline(k, self._offset) if k >= 0 else self._t_sync + UNARMED_WAIT
        if self._pumping:
            self._pump(deadline)
        else:
            with self._cv:
                self._cv.wait_for(lambda: not self._pending, timeout=max(0.0, deadline - time.perf_counter()))
        with self._cv:
            got = dict(self._frames)
            missed = bool(self._pending)
        if missed and k >= 0:
            self.missed_cycles += 1
        if k >= 0:
            self.missed_run = self.missed_run + 1 if missed else 0
            self.missed_run_max = max(self.missed_run_max, self.missed_run)
        if got:
            self.latency.append(max(t for _, t in got.values()) - self._t_sync)
        motion = [self._motion_codec.unpack(got[("motion", i)][0]) if ("motion", i) in got else None
                  for i in range(self.n)]
        status = [self._status_codec.unpack(got[("status", i)][0]) if ("status", i) in got else None
                  for i in range(self.n)]
        return Received(motion, status, got["sensor"][0] if "sensor" in got else None, self._send_error, self._sync)

    def disable_by_pdo(self, index: int) -> bool:
        """Drive `index`'s RPDO with disable voltage and zero torque, then a SYNC (a
        synchronous RPDO acts at the next one): what is left to disable a drive whose
        SDO does not answer. Only while no cycle runs (a failed arming): the SYNC makes
        the other drives latch their held target, which the arming set to zero. True if
        both went out; nothing confirms that the drive acted on them."""
        rpdo = self._send(self._command_cobs[index], self._command_codec.pack(State402.CW_DISABLE_VOLTAGE, 0), "RPDO")
        sync = self._send(SYNC_COB_ID, bytes([1]), "SYNC")
        if sync:
            self.syncs_sent += 1
        return rpdo and sync

    def _send(self, cob_id: int, data: bytes, what: str) -> bool:
        """Send one frame; False (and the cycle's first send error kept) if it failed."""
        try:
            self.network.send_message(cob_id, data)
        except can.CanError as e:
            self.failed_sends += 1
            if self._send_error is None:
                self._send_error = send_failed(what, e)
            return False
        return True

    def _pump(self, deadline: float | None) -> None:
        """Receive in the loop's own thread (no handoff from a notifier thread): until the
        cycle's frames are in or the deadline passes; with no deadline, drain what is queued."""
        bus = self.network.bus
        while True:
            timeout = 0.0 if deadline is None else deadline - time.perf_counter()
            if timeout < 0 or (deadline is not None and not self._pending):
                return
            msg = bus.recv(timeout)
            if msg is None:
                return
            self.echo.on_message_received(msg)

    def _receiver(self, key, length: int):
        def on_frame(can_id, data, timestamp):
            with self._cv:
                if len(data) != length:
                    self.bad_frames += 1
                    return  # a frame of the wrong length is no frame (the watchdog sees it as missing)
                own = not (key == "sensor" and self._stale(data))
                if not (own or key in self._pending):
                    return  # an earlier cycle's, after the cycle's own: the own one stays
                self._frames[key] = (bytes(data), time.perf_counter())
                if own:  # an earlier cycle's frame is the cycle's only if none of its own comes
                    self._pending.discard(key)
                    if not self._pending:
                        self._cv.notify()
        return on_frame
