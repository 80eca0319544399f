"""The CAN bridge: a component with the arm FMU's measured ports, backed by CiA 402
drives and a force sensor on one CANopen bus.

Ports (the subset of ``exo_arm`` that hardware measures, plus honest sources):

- inputs: ``tau[n]`` (N.m, joint side), ``violation`` (the controller's barrier flag;
  the HIL runner wires it; > 0.5 trips the supervisor);
- outputs: ``q``, ``qd`` (drive encoders, 0x6064/0x606C), ``f_sensor[2]`` (the force
  sensor, through its DBC), ``tau_applied`` (the drives' torque actual 0x6077, updated
  every ``status_every`` cycles), and ``x[2]``, ``xd[2]`` from the kinematics helper.
  ``qdd``, ``xdd``, ``x_hand``, ``xd_hand`` and the ``u`` input are physics of the arm
  FMU that the hardware does not measure; they are not ports here.

The bridge owns one phase-locked cycle per bus (``step``): wait for the cycle's start,
send SYNC (with counter), then each drive's RPDO (controlword + target torque), then
collect the TPDOs and the force frame until the deadline. canopen does the protocol
(EDS, SDO configuration, PDO packing, NMT, heartbeat and EMCY consumers, the 402 state
walk); its periodic senders are not used for the cycle, because they drift apart.

Timing: the drives latch and answer at SYNC k and apply the torque of RPDO k at SYNC
k + 1, so the torque commanded from the outputs of step k - 1 acts over step k + 1:
one cycle of latency more than the FMU arm, which answers within its step.
"""
from __future__ import annotations

import logging
import math
import threading
import time

import can
import canopen
import numpy as np
from canopen.network import MessageListener
from canopen.profiles.p402 import BaseNode402, State402
from canopen.sdo.exceptions import SdoError

from orchestrator.component import Binding, Component, PortInfo
from orchestrator.errors import ComponentError, UnknownPortError

from . import busload, pdo, safety
from .config import DRIVE_EDS, BusConfig
from .kinematics import planar_fk
from .rt import Pacer
from .scaling import ForceScaling, JointScaling

log = logging.getLogger("hw_bridge")

CW_ENABLE, CW_QUICK_STOP, CW_DISABLE_VOLTAGE = (State402.CW_OPERATION_ENABLED, State402.CW_QUICK_STOP,
                                                State402.CW_DISABLE_VOLTAGE)
SW_FAULT = 0x0008
NMT_OPERATIONAL = 0x05
SDO_TIMEOUT = 0.3  # s per SDO request during configuration
MAX_STOP_ATTEMPTS = 50  # cycles spent trying to get the quick stop out on a failing bus
WARMUP_CYCLES = 50      # unarmed cycles at initialization (a cold first cycle took 0.7 ms to answer)


class EchoFilter(can.Listener):
    """Drops frames with a COB-ID this bridge itself transmits: udp_multicast delivers a
    bus's own frames back to it even with receive_own_messages=False."""

    def __init__(self, own_ids: set[int], inner: can.Listener):
        self.own_ids, self.inner, self.dropped = own_ids, inner, 0

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id in self.own_ids and not msg.is_error_frame:
            self.dropped += 1
            return
        self.inner.on_message_received(msg)


def open_bus(config: BusConfig) -> can.BusABC:
    """A python-can bus for `config`; the bitrate only matters to real interfaces."""
    kwargs = {"interface": config.interface, "channel": config.channel, "receive_own_messages": False}
    if config.interface == "udp_multicast" and config.channel.rpartition(":")[2].isdigit():
        # "group:port": every group on one port would hear the others' frames
        group, _, port = config.channel.rpartition(":")
        kwargs.update(channel=group, port=int(port))
    elif config.interface != "virtual":
        kwargs["bitrate"] = config.bitrate
    try:
        return can.Bus(**kwargs)
    except Exception as e:
        raise ComponentError("bus", "open", None, f"cannot open {config.interface}:{config.channel}: {e}") from None


class CanBinding(Binding):
    """The bridge's hot-loop I/O: a deferred binding, so that the master finishes the
    bus cycle (waits for the TPDOs) only when the outputs are needed."""

    deferred = True

    def begin(self, time_: float, step_size: float) -> None:
        self.component.begin_step(time_, step_size)

    def finish(self) -> None:
        self.component.finish_step()
        self.pull()


class CanArm(Component):
    """One arm on one bus.

    Parameters
    ----------
    name : instance name
    config : the arm's ``can`` table, parsed (``hw_bridge.config.parse``)
    step_size : the cycle, s (the scenario's step)
    pacer : the run's shared clock (one per run, shared by every bus)
    bus : an open python-can bus to use instead of opening ``config``'s (tests inject one)
    """

    def __init__(self, name: str, config: BusConfig, *, step_size: float = 1e-3, pacer: Pacer | None = None,
                 bus: can.BusABC | None = None):
        self.name, self.config, self.h = name, config, step_size
        self.pacer = pacer or Pacer(step_size, deadline=config.safety.deadline)
        self.bus = bus
        n = self.n = config.joints
        self.joints = JointScaling(config)
        self.force = ForceScaling(config.sensor)
        self.supervisor = safety.Supervisor(name, config.max_torque, config.safety.stop_cycles, step_size)
        self.load = busload.check(config, step_size, sensor_bytes=self.force.length)
        self.planar = n == 2
        outs = [f"{p}[{i + 1}]" for p in ("q", "qd") for i in range(n)]
        if self.planar:
            outs += [f"{p}[{i + 1}]" for p in ("x", "xd") for i in range(2)]
        outs += [f"f_sensor[{i + 1}]" for i in range(2)] + [f"tau_applied[{i + 1}]" for i in range(n)]
        units = {"q": "rad", "qd": "rad/s", "x": "m", "xd": "m/s", "f_sensor": "N", "tau_applied": "N.m"}
        self._ports = {f"tau[{i + 1}]": PortInfo(f"tau[{i + 1}]", "input", "N.m", -m, m, 0.0)
                       for i, m in enumerate(config.max_torque)}
        self._ports["violation"] = PortInfo("violation", "input", "1", None, None, 0.0)
        self._ports.update({o: PortInfo(o, "output", units[o.split("[")[0]], None, None, None) for o in outs})
        self._in_names = [f"tau[{i + 1}]" for i in range(n)] + ["violation"]
        self._out_names = outs
        self._in = np.zeros(n + 1)
        self._out = np.zeros(len(outs))
        self._q, self._qd = np.zeros(n), np.zeros(n)
        self._tau_applied, self._f = np.zeros(n), np.zeros(2)
        self.network: canopen.Network | None = None
        self.nodes: list[BaseNode402] = []
        self.armed = self.stopped = False
        self.cycles = 0
        self.latency: list[float] = []       # SYNC to last expected frame, s
        self.echo: EchoFilter | None = None
        self._cv = threading.Condition()
        self._pumping = False  # during the run the loop thread receives (see _pump)
        self._k = -1           # the cycle begun last
        self._send_failures = 0
        self._pending: set = set()
        self._sensor_data: bytes | None = None  # the cycle's force frame
        self._emcy: list = []
        self._heartbeat: dict[int, tuple[float, int]] = {}
        self.heartbeat_gap: dict[int, float] = {}  # longest interval between a drive's heartbeats, s
        self._last_counter: int | None = None
        self._counter_offset: int | None = None
        self._sync_counter_max = pdo.sync_overflow(config.status_every)
        self._status_start = [pdo.status_start(i, config.status_every) for i in range(n)]
        self._heartbeat_period, self._heartbeat_sent = config.safety.heartbeat_ms * 1e-3, -math.inf

    # ---------------------------------------------------------------- component interface
    def ports(self) -> dict[str, PortInfo]:
        return dict(self._ports)

    def resolve(self, names: list[str]) -> object:
        for n in names:
            if n not in self._ports:
                raise UnknownPortError(f"{self.name}: no port {n!r} (the CAN arm has {', '.join(self._ports)})")
        return [("in", self._in_names.index(n)) if n in self._in_names else ("out", self._out_names.index(n))
                for n in names]

    def set_parameters(self, values: dict[str, float]) -> None:
        if values:
            raise UnknownPortError(f"{self.name}: the CAN arm takes no parameters ({', '.join(values)}); "
                                   "its configuration is the can table")

    def set_inputs(self, handle, values) -> None:
        for (kind, i), v in zip(handle, values):
            if kind != "in":
                raise ComponentError(self.name, "set_inputs", None, "cannot set an output")
            self._in[i] = v

    def get_outputs(self, handle) -> np.ndarray:
        return np.array([self._out[i] if kind == "out" else self._in[i] for kind, i in handle])

    def enter_initialization(self, start_time: float, stop_time: float | None = None) -> None:
        # measure at once, so that the master's initial propagation sees the real arm
        self.initialize(start_time, stop_time)

    def exit_initialization(self) -> None:
        pass

    def initialize(self, start_time: float, stop_time: float | None = None) -> None:
        """Open the bus, configure the drives by SDO, start them (NMT), and latch the
        initial measurement with one SYNC. The drives stay disabled until ``arm``."""
        try:
            self._connect()
            for i, node in enumerate(self.nodes):
                self._configure(i, node)
            self.network.nmt.send_command(0x01)  # start remote nodes: PDOs flow on SYNC
            self._wait_heartbeats()
            for _ in range(WARMUP_CYCLES):  # SYNCs without commands: both sides' cycle paths run once
                self._cycle(-1, None)   # before the first one that counts, and the last one is the
                time.sleep(self.h)      # initial measurement
            if self._missing_motion or self._sensor_data is None:
                raise ComponentError(self.name, "initialize", start_time,
                                     f"no answer to SYNC from {self._missing_description()}")
            for i, node in enumerate(self.nodes):
                self._statusword[i] = self._sdo_read(node, pdo.STATUSWORD)
            self._publish()
        except BaseException:
            self._disconnect()
            raise

    def arm(self) -> None:
        """Walk every drive's CiA 402 state machine to OPERATION ENABLED (canopen's
        BaseNode402 state walk, over SDO) in cyclic synchronous torque. The explicit
        step before any torque can reach the arm."""
        if self.network is None:
            raise safety.SafetyError(f"{self.name}: arm before initialize")
        # the walk reads the statusword by SDO: this bridge maps it in a slower TPDO it collects itself
        logging.getLogger("canopen.profiles.p402").setLevel(logging.ERROR)
        for i, node in enumerate(self.nodes):
            mode = self._sdo_read(node, pdo.MODES_DISPLAY, signed=True)
            if mode != pdo.CYCLIC_SYNCHRONOUS_TORQUE:
                raise safety.SafetyError(f"{self.name}: drive {node.id} is in mode {mode}, not cyclic synchronous "
                                         "torque (10); refusing to enable it")
            state = node.state
            if state == "FAULT":
                code = self._sdo_read(node, 0x603F)
                raise safety.SafetyError(f"{self.name}: drive {node.id} is in FAULT (error code 0x{code:04X}); "
                                         "clear the fault before arming")
            try:
                node.state = "OPERATION ENABLED"
            except (RuntimeError, ValueError, SdoError) as e:
                raise safety.SafetyError(f"{self.name}: drive {node.id} did not reach OPERATION ENABLED "
                                         f"from {state}: {e}") from None
            self._statusword[i] = node.statusword
        self.armed = True
        self._start_pumping()
        log.info("%s: armed: %d drives in OPERATION ENABLED, cyclic synchronous torque", self.name, self.n)

    def step(self, time_: float, step_size: float) -> None:
        self.begin_step(time_, step_size)
        self.finish_step()

    def begin_step(self, time_: float, step_size: float) -> None:
        """Wait for the cycle's start; send SYNC and the RPDOs (the gated torque, or quick
        stop and zero torque once the supervisor has tripped)."""
        if not self.armed:
            raise safety.SafetyError(f"{self.name}: the drives are not armed; call arm() first (an explicit step)")
        k = self._k = int(round(time_ / self.h))
        on_time = self.pacer.wait(k)
        sup = self.supervisor
        sup.count(k, safety.DEADLINE_OVERRUN, not on_time, self.config.safety.overrun_cycles,
                  "the cycle started past its deadline")
        tau = None
        if not sup.stopping:
            if self._in[self.n] > 0.5:
                sup.trip(k, safety.BARRIER_VIOLATION, "the controller reports a barrier violation")
            else:
                tau = sup.gate(k, self._in[:self.n])
        self._send_cycle(k, tau)

    def finish_step(self) -> None:
        """Collect the cycle's TPDOs and force frame (until the deadline), run the
        watchdogs, and publish the outputs."""
        k, sup = self._k, self.supervisor
        self._collect(k)
        self._watch(k)
        if sup.stopping:
            self._count_stop_cycle(k)
            self.stopped = sup.stop_left <= 0 or k - sup.tripped.cycle >= MAX_STOP_ATTEMPTS
        self._publish()

    def bind(self, inputs, in_index, outputs, signals, out_offset) -> "CanBinding":
        return CanBinding(self, inputs, in_index, outputs, signals, out_offset)

    def terminate(self) -> None:
        """Stop safely if still armed, disable the drives, and release the bus."""
        try:
            if self.armed and self.network is not None:
                if not self.stopped:
                    self.emergency_stop(safety.END, "the run is complete", fault=False)
                self._stop_pumping()
                for node in self.nodes:
                    try:
                        node.sdo.download(pdo.CONTROLWORD, 0, CW_DISABLE_VOLTAGE.to_bytes(2, "little"))
                    except Exception as e:  # the bus may be the reason we stop
                        self.supervisor.note(self.cycles, "disable_failed", f"drive {node.id}: {e}")
        finally:
            self.armed = False
            self._disconnect()

    # ---------------------------------------------------------------- safe stop
    def emergency_stop(self, kind: str, detail: str, *, fault: bool = True) -> None:
        """Send quick stop + zero torque for the stop cycles now: Ctrl-C or an exception
        in the loop (`fault`), or the normal end of a run."""
        k = self._k  # the last cycle whose RPDO may have carried torque
        if not self.supervisor.stopping:
            if fault:
                self.supervisor.trip(k, kind, detail)
            else:
                self.supervisor.note(k, kind, detail)
                self.supervisor.stop_left = self.supervisor.stop_cycles
        attempts = 0
        while self.supervisor.stop_left > 0 and self.network is not None and attempts < MAX_STOP_ATTEMPTS:
            k += 1
            attempts += 1
            self.pacer.wait(k)
            self._cycle(k, None)
            self._count_stop_cycle(k)
        if self.supervisor.stop_left > 0:
            self.supervisor.note(k, "stop_unconfirmed", f"quick stop not sent in {attempts} cycles; the drives' "
                                 "heartbeat consumers stop them")
        self.stopped = True
        self._k = k

    def _count_stop_cycle(self, k: int) -> None:
        """A stop cycle counts only if its quick-stop RPDOs reached the bus."""
        if self._send_failures == 0:
            self.supervisor.stop_left -= 1

    def should_stop(self) -> bool:
        return self.stopped

    # ---------------------------------------------------------------- the cycle
    def _cycle(self, k: int, tau) -> None:
        """SYNC, RPDOs, then the TPDOs and the force frame until the deadline. `tau` None:
        quick stop with zero torque (or, before arming, no RPDO at all)."""
        self._send_cycle(k, tau)
        self._collect(k)

    def _send_cycle(self, k: int, tau) -> None:
        counter = k % self._sync_counter_max + 1 if k >= 0 else 1
        due_status = {i for i, s in enumerate(self._status_start) if s == 0 or s == counter}
        expect = {("motion", i) for i in range(self.n)} | {("status", i) for i in due_status} | {"sensor"}
        if self._pumping:
            self._pump(None)  # frames that came after the last deadline are late: dropped with the old cycle
        with self._cv:
            self._pending = set(expect)
            self._rx_cycle = {}
        t_sync = time.perf_counter()
        self._send(k, 0x080, bytes([counter]), "SYNC")
        if k >= 0:
            if tau is None:
                cw, permille = CW_QUICK_STOP, [0] * self.n
            else:
                cw, permille = CW_ENABLE, [self.joints.permille(i, t) for i, t in enumerate(tau)]
            for i, node in enumerate(self.nodes):
                self._send(k, self._command[i].cob_id, self._command_codec.pack(cw, permille[i]), "RPDO")
            if t_sync - self._heartbeat_sent >= self._heartbeat_period:  # by time: cycles may stretch
                self._heartbeat_sent = t_sync
                self._send(k, 0x700 + self.config.master_id, bytes([NMT_OPERATIONAL]), "heartbeat")
        self._t_sync = t_sync

    def _collect(self, k: int) -> None:
        t_sync = self._t_sync
        deadline = self.pacer.cycle_deadline(k) if k >= 0 else t_sync + 0.05
        if self._pumping:
            self._pump(deadline)
        else:
            with self._cv:
                self._cv.wait_for(lambda: not self._pending, timeout=max(0.0, deadline - time.perf_counter()))
        with self._cv:
            got, missing = dict(self._rx_cycle), set(self._pending)
        if got:
            self.latency.append(max(t for _, t in got.values()) - t_sync)
        self._missing_motion = [i for i in range(self.n) if ("motion", i) in missing]
        for i in range(self.n):
            if ("motion", i) in got:
                position, velocity = self._motion_codec.unpack(got[("motion", i)][0])
                self._q[i], self._qd[i] = self.joints.rad(i, position), self.joints.rad(i, velocity)
            if ("status", i) in got:
                self._statusword[i], torque = self._status_codec.unpack(got[("status", i)][0])
                self._tau_applied[i] = self.joints.torque(i, torque)
        self._sensor_data = got["sensor"][0] if "sensor" in got else None
        self.cycles = max(self.cycles, k)

    def _pump(self, deadline: float | None) -> None:
        """Receive in the loop's own thread (no handoff from a notifier thread): until the
        cycle's frames are in or the deadline passes; with no deadline, drain what is queued."""
        while True:
            timeout = 0.0 if deadline is None else deadline - time.perf_counter()
            if timeout < 0 or (deadline is not None and not self._pending):
                return
            msg = self.bus.recv(timeout)
            if msg is None:
                return
            self.echo.on_message_received(msg)

    def _start_pumping(self) -> None:
        """The run's cycles receive in the loop thread; SDO needs the notifier back after."""
        self.network.notifier.stop(1.0)
        self._pumping = True

    def _stop_pumping(self) -> None:
        if self._pumping and self.network is not None:
            self._pumping = False
            self.network.notifier = can.Notifier(self.bus, self.network.listeners, self.network.NOTIFIER_CYCLE)

    def _send(self, k: int, cob_id: int, data: bytes, what: str) -> None:
        if cob_id == 0x080:
            self._send_failures = 0  # counted per cycle, from its SYNC on
        try:
            self.network.send_message(cob_id, data)
        except can.CanError as e:
            self._send_failures += 1
            self.supervisor.count(k, safety.SEND_ERROR, True, self.config.safety.tpdo_missing_cycles,
                                  f"sending {what} failed: {e}")

    def _watch(self, k: int) -> None:
        """The watchdogs of one cycle, on what it received."""
        sup, cfg = self.supervisor, self.config.safety
        if self._send_failures == 0:
            sup.count(k, safety.SEND_ERROR, False, cfg.tpdo_missing_cycles, "")
        now = time.perf_counter()
        for i, node in enumerate(self.nodes):
            sup.count(k, self._tpdo_kind[i], i in self._missing_motion, cfg.tpdo_missing_cycles,
                      lambda nid=node.id: f"no position TPDO from drive {nid} by the deadline")
            if self._statusword[i] & SW_FAULT:
                sup.trip(k, safety.DRIVE_FAULT, f"drive {node.id} statusword 0x{self._statusword[i]:04X} has the "
                         "fault bit")
            seen = self._heartbeat.get(node.id)
            if seen is None or now - seen[0] > cfg.heartbeat_timeout_ms * 1e-3:
                age = "never" if seen is None else f"{(now - seen[0]) * 1e3:.0f} ms ago"
                sup.trip(k, safety.HEARTBEAT_LOST, f"drive {node.id}: last heartbeat {age} "
                         f"(timeout {cfg.heartbeat_timeout_ms} ms)")
            elif seen[1] != NMT_OPERATIONAL:
                sup.trip(k, safety.HEARTBEAT_LOST, f"drive {node.id} reports NMT state 0x{seen[1]:02X}, "
                         "not operational")
        while self._emcy:
            node_id, err = self._emcy.pop(0)
            if err.code:
                sup.trip(k, safety.EMCY, f"drive {node_id}: EMCY 0x{err.code:04X} ({err.get_desc() or 'no text'}), "
                         f"error register 0x{err.register:02X}")
        self._watch_sensor(k)

    def _watch_sensor(self, k: int) -> None:
        sup, cfg, scfg = self.supervisor, self.config.safety, self.config.sensor
        data = self._sensor_data
        valid = data is not None
        if valid:
            force, counter, status = self.force.decode(data)
            if status or not all(abs(f) <= scfg.max_force for f in force):  # NaN fails the test too
                sup.trip(k, safety.SENSOR_IMPLAUSIBLE, f"force {np.round(force, 3).tolist()} N, status 0x{status:02X} "
                         f"(limit {scfg.max_force:g} N)")
            else:
                self._f[:] = force
            if scfg.counter:
                # the counter advances once per SYNC: a frame with another count is a stalled
                # sensor (the same count again) or a late frame of an earlier cycle
                stalled = counter == self._last_counter
                expected = None if self._counter_offset is None else (k + self._counter_offset) % 256
                late = not stalled and expected is not None and counter != expected
                if self._counter_offset is None or not late:
                    self._counter_offset = (counter - k) % 256
                self._last_counter = counter
                sup.count(k, safety.SENSOR_STALLED, stalled, cfg.stall_cycles,
                          lambda: f"force frame counter stuck at {counter}")
                valid = not late
        sup.count(k, safety.SENSOR_MISSING, not valid, cfg.sensor_missing_cycles,
                  "no valid force frame by the deadline")

    def _publish(self) -> None:
        n, out = self.n, self._out
        out[:n], out[n:2 * n] = self._q, self._qd
        j = 2 * n
        if self.planar:
            out[j:j + 4] = planar_fk(self._q, self._qd, self.config.link_lengths)
            j += 4
        out[j:j + 2], out[j + 2:j + 2 + n] = self._f, self._tau_applied

    # ---------------------------------------------------------------- setup
    def _connect(self) -> None:
        cfg = self.config
        if self.bus is None:
            self.bus = open_bus(cfg)
        self.network = canopen.Network(self.bus)
        self.network.NOTIFIER_CYCLE = 0.05  # the notifier stops within this when the run starts
        self.echo = EchoFilter(cfg.own_cob_ids(), MessageListener(self.network))
        self.network.listeners = [self.echo]
        self.network.connect()
        self._statusword = [0] * self.n
        self._command, self._motion, self._status = [], [], []
        od = canopen.import_od(str(DRIVE_EDS))
        self._command_codec, self._motion_codec, self._status_codec = (
            layout.codec(od) for layout in (pdo.COMMAND, pdo.MOTION, pdo.STATUS))
        self._tpdo_kind = [f"{safety.TPDO_MISSING}:{nid}" for nid in cfg.node_ids]
        for i, nid in enumerate(cfg.node_ids):
            node = BaseNode402(nid, str(DRIVE_EDS))
            node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT
            self.network.add_node(node)
            node.emcy.add_callback(lambda err, nid=nid: self._emcy.append((nid, err)))
            node.nmt.add_heartbeat_callback(lambda state, nid=nid: self._on_heartbeat(nid, state))
            self.nodes.append(node)
        self.network.subscribe(self.force.frame_id, self._receiver("sensor", self.force.length))

    def _configure(self, i: int, node: BaseNode402) -> None:
        """SDO configuration of one drive (NMT pre-operational): identity, CST mode,
        torque scaling and limits, heartbeat producer and consumer, the PDO mapping."""
        cfg, sc = self.config, self.config.safety
        self.network.nmt.send_command(0x80)  # enter pre-operational: SDO configuration
        device_type = self._sdo_read(node, 0x1000)
        if device_type & 0xFFFF != 402:
            raise ComponentError(self.name, "initialize", None, f"node {node.id} has device type 0x{device_type:08X}, "
                                 "not a CiA 402 drive")
        writes = [(pdo.MODES_OF_OPERATION, 0, pdo.CYCLIC_SYNCHRONOUS_TORQUE, 1, True),
                  (pdo.RATED_TORQUE, 0, self.joints.rated_mNm[i], 4, False),
                  (pdo.MAX_TORQUE, 0, self.joints.max_permille[i], 2, False),
                  (pdo.QUICK_STOP_OPTION, 0, 2, 2, True),
                  (pdo.SYNC_OVERFLOW, 0, self._sync_counter_max, 1, False),
                  (pdo.PRODUCER_HEARTBEAT, 0, sc.heartbeat_ms, 2, False),
                  (pdo.CONSUMER_HEARTBEAT, 1, (cfg.master_id << 16) | sc.heartbeat_timeout_ms, 4, False)]
        for index, sub, value, size, signed in writes:
            self._sdo_write(node, index, sub, value.to_bytes(size, "little", signed=signed))
        node.tpdo.read(from_od=True)
        node.rpdo.read(from_od=True)
        for layout, maps in ((pdo.COMMAND, self._command), (pdo.MOTION, self._motion), (pdo.STATUS, self._status)):
            m = (node.rpdo if layout.kind == "rpdo" else node.tpdo)[layout.number]
            m.clear()
            for index, _ in layout.objects:
                m.add_variable(index)
            m.cob_id = layout.cob_base + node.id
            m.trans_type = cfg.status_every if layout.every_status else 1
            if layout.kind == "tpdo":
                m.sync_start_value = self._status_start[i] if layout.every_status else 0
            m.enabled = True
            try:
                m.save()
            except SdoError as e:
                raise ComponentError(self.name, "initialize", None, f"drive {node.id}: writing {layout.name} "
                                     f"failed: {e}") from None
            self.network.unsubscribe(m.cob_id)  # this bridge collects the cycle itself
            if layout.kind == "tpdo":
                key = "motion" if layout is pdo.MOTION else "status"
                self.network.subscribe(m.cob_id, self._receiver((key, i), layout.bytes))
            maps.append(m)

    def _receiver(self, key, length: int):
        def on_frame(can_id, data, timestamp):
            if len(data) != length:
                self._bad_frames = getattr(self, "_bad_frames", 0) + 1
                return  # a frame of the wrong length is no frame (counted; the watchdog sees it as missing)
            with self._cv:
                self._rx_cycle[key] = (bytes(data), time.perf_counter())
                self._pending.discard(key)
                if not self._pending:
                    self._cv.notify()
        return on_frame

    def _on_heartbeat(self, node_id: int, state: int) -> None:
        now = time.perf_counter()
        last = self._heartbeat.get(node_id)
        if last is not None:
            self.heartbeat_gap[node_id] = max(self.heartbeat_gap.get(node_id, 0.0), now - last[0])
        self._heartbeat[node_id] = (now, state)

    def _wait_heartbeats(self) -> None:
        timeout = time.perf_counter() + 3 * self.config.safety.heartbeat_ms * 1e-3 + 0.2
        while time.perf_counter() < timeout:
            if all(self._heartbeat.get(n.id, (0, 0))[1] == NMT_OPERATIONAL for n in self.nodes):
                return
            time.sleep(1e-3)
        silent = [n.id for n in self.nodes if self._heartbeat.get(n.id, (0, 0))[1] != NMT_OPERATIONAL]
        raise ComponentError(self.name, "initialize", None, f"drives {silent} send no operational heartbeat "
                             f"after NMT start on {self.config.interface}:{self.config.channel}")

    def _missing_description(self) -> str:
        parts = [f"drive {self.nodes[i].id}" for i in self._missing_motion]
        if self._sensor_data is None:
            parts.append(f"the force sensor (frame 0x{self.force.frame_id:03X})")
        return ", ".join(parts)

    def _sdo_read(self, node, index: int, sub: int = 0, *, signed: bool = False) -> int:
        try:
            return int.from_bytes(node.sdo.upload(index, sub), "little", signed=signed)
        except (SdoError, can.CanError) as e:
            raise ComponentError(self.name, "initialize", None, f"drive {node.id}: SDO read 0x{index:04X}:{sub} on "
                                 f"{self.config.interface}:{self.config.channel} failed: {e}") from None

    def _sdo_write(self, node, index: int, sub: int, data: bytes) -> None:
        try:
            node.sdo.download(index, sub, data)
        except (SdoError, can.CanError) as e:
            raise ComponentError(self.name, "initialize", None, f"drive {node.id}: SDO write 0x{index:04X}:{sub} "
                                 f"failed: {e}") from None

    def _disconnect(self) -> None:
        if self.network is not None:
            try:
                self.network.disconnect()
            except Exception as e:  # pragma: no cover - shutting down a broken bus
                log.warning("%s: disconnect: %s", self.name, e)
            self.network = None
            self.bus = None

    # ---------------------------------------------------------------- reports
    def report(self) -> dict:
        """What the results keep: events, timing, bus load, frames dropped as own echoes."""
        lat = np.asarray(self.latency) * 1e3 if self.latency else np.zeros(1)
        return {"events": [e.as_dict() for e in self.supervisor.events],
                "tripped": self.supervisor.tripped.as_dict() if self.supervisor.tripped else None,
                "cycles": self.cycles + 1, "bus_load": self.load.fraction, "bus_load_detail": self.load.describe(),
                "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p99_ms": float(np.percentile(lat, 99)),
                "latency_max_ms": float(lat.max()), "bad_length_frames": getattr(self, "_bad_frames", 0),
                "heartbeat_max_gap_ms": {str(n): g * 1e3 for n, g in self.heartbeat_gap.items()},
                "own_echoes_dropped": self.echo.dropped if self.echo else 0}
