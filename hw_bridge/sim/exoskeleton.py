"""The simulated exoskeleton: CiA 402 drives (``drive.SimDrive``) and a force sensor on
a python-can bus, moved by the arm FMU and the human wearing it (their part of the
scenario, ``hil.plan``).

On each SYNC:

1. once all drives have been enabled (from that SYNC on: run cycle 0), the state
   faults due in this cycle are injected;
2. once started, the physics has taken one step since the last SYNC with the torques
   the drives hold (the RPDOs received before this SYNC; zero for a drive that is not
   in OPERATION ENABLED). The step runs as soon as every drive has its command, so
   that the measurement is ready at the SYNC; if a command is late, the step runs at
   the SYNC with the torque held from before;
3. the drives send their TPDOs (position and velocity every SYNC, statusword and torque
   actual when their SYNC start value comes round) and the sensor sends its force frame.

Faults are injected on the way out (``faults.FaultPlan``): frames dropped, lost in a
burst, delayed, sent with a wrong length, a drive fault with EMCY, an EMCY alone, a
stalled, silent or implausible sensor, a lost heartbeat; and at arming, before cycle 0,
a drive's SDO server that goes silent and a drive that refuses OPERATION ENABLED.

Each drive consumes the bridge's heartbeat on its own clock (``drive.HeartbeatConsumer``,
a timer thread, not a check at SYNC): when the bus dies, no SYNC comes, and the drive
still faults and drops its torque within the consumer time. Such events are in the
report (``drive_events``), with their perf_counter times, and so is each drive's
history of states and consumer events and the SDO requests of its arming (``drives``).
"""
from __future__ import annotations

import logging
import os
import random
import threading
import time
from dataclasses import asdict

import can
import canopen
import numpy as np
from canopen.network import MessageListener

from orchestrator.cosim import Scenario, Stepper, build

from ..protocol import pdo
from ..protocol.config import BusConfig
from ..protocol.scaling import ForceScaling
from ..protocol.transport import UDP_RECEIVE_BUFFER, open_bus, udp_address
from .drive import EMCY_HEARTBEAT, SimDrive
from .faults import FaultPlan

log = logging.getLogger("hw_bridge.sim")


def device_bus(config: BusConfig) -> can.BusABC:
    """The device's bus: on udp_multicast, python-can's datagrams through the HIL core's
    transport when it is built (``core.canbus``: decoded in C, the device's own echoes
    dropped there; a Python device spent about 60 % of a CPU at 1 kHz, most of it in
    python-can's receive, and fell behind for several cycles after a hiccup); else
    python-can's bus."""
    from .. import core
    if config.interface == "udp_multicast" and core.available():
        from ..core.canbus import CoreUdpBus
        return CoreUdpBus(*udp_address(config.channel), UDP_RECEIVE_BUFFER)
    return open_bus(config)

def answer_times(log: list[dict]) -> dict:
    """How long the device took from a run cycle's SYNC to its last frame sent (p50, p99,
    max ms; None for no run cycle): its part of each cycle's SYNC-to-TPDO latency."""
    answers = [row["t_sent"] - row["t"] for row in log if row["cycle"] is not None]
    if not answers:
        return {"answer_p50_ms": None, "answer_p99_ms": None, "answer_max_ms": None}
    p50, p99 = np.percentile(answers, [50, 99]) * 1e3
    return {"answer_p50_ms": float(p50), "answer_p99_ms": float(p99), "answer_max_ms": max(answers) * 1e3}


EMCY_DRIVE_FAULT, EMCY_WARNING = 0x2310, 0x4210  # CiA 301 error codes
NMT_BASE, SYNC_COB_ID, HEARTBEAT_BASE = 0x000, 0x080, 0x700


class SimExoskeleton:
    """Drives, sensor and physics of one arm on one bus.

    Parameters
    ----------
    config : the arm's ``can`` table (parsed): node ids, scaling, the sensor's DBC
    arm : the arm's instance name in `physics`
    physics : the arm (as its FMU, its torque open) and the human wearing it, with what
        the human watches (``hil.plan``)
    parameters : the prepared parameters of `physics`'s instances (the subject's profile)
    faults : what to inject
    bus : an open bus (tests); otherwise one is opened from ``config`` at ``start``
    """

    def __init__(self, config: BusConfig, arm: str, physics: Scenario, parameters: dict | None = None,
                 faults: FaultPlan | None = None, bus: can.BusABC | None = None):
        self.config, self.arm, self.faults = config, arm, faults or FaultPlan()
        self._rng = random.Random(self.faults.seed)
        self.force = ForceScaling(config.sensor)
        n, nf = config.joints, len(config.sensor.signals)
        self.system = build(physics, parameters or {})
        observed = [f"{p}[{i + 1}]" for p, count in (("q", n), ("qd", n), ("f_sensor", nf)) for i in range(count)]
        self.stepper = Stepper(self.system, [(arm, p) for p in observed])
        self._arm_component = self.system.components[arm]
        self._tau_handle = self._arm_component.resolve([f"tau[{i + 1}]" for i in range(n)])
        self._slots = self.stepper.index(arm, observed)
        self._q, self._qd, self._f = slice(0, n), slice(n, 2 * n), slice(2 * n, 2 * n + nf)
        self.network = canopen.Network(bus)
        self.drives = [SimDrive(self.network, nid, i, config, self._heartbeat_lost)
                       for i, nid in enumerate(config.node_ids)]
        for d in self.drives:  # the faults of the arming
            d.refuse_enable = self.faults.refuse_enable == d.id
            if self.faults.sdo_timeout and self.faults.sdo_timeout[0] == d.id:
                d.sdo_silent_from = self.faults.sdo_timeout[1]
            d.on_fault = self._arming_fault
        self.network.subscribe(HEARTBEAT_BASE + config.master_id, self._on_master_heartbeat)
        for d in self.drives:
            self.network.subscribe(NMT_BASE, lambda *_a, d=d: self._on_nmt(d))
        self.network.subscribe(SYNC_COB_ID, self._on_sync)
        self.started = False
        self.cycle = 0            # run cycles (SYNCs since all drives were enabled)
        self.syncs = 0
        self.syncs_in_core = 0  # of them, served by the HIL core's cycle (core.device)
        self.log: list[dict] = []  # one row per SYNC
        self.injected: list[dict] = []
        self.drive_events: list[dict] = []  # what the drives did on their own (heartbeat consumer)
        self._sensor_counter = 0
        self._encoded: tuple[int, bytes] = (-1, b"")
        self._last_sensor: bytes | None = None
        self._lock = threading.RLock()
        self._advanced = False
        self._tau = [0.0] * n
        self._final: dict | None = None
        self._core = None  # core.device.CoreDevice while ``serve`` runs the cycle in C
        self._measure()

    # -- lifecycle
    def start(self, *, notifier: bool = True) -> "SimExoskeleton":
        """Bring the drives up on the bus. With `notifier`, a canopen notifier thread
        receives; without, the caller receives with ``serve`` (a process of its own)."""
        if self.network.bus is None:
            self.network.bus = device_bus(self.config)
        if notifier:
            self.network.connect()
        for d in self.drives:
            d.consumer.start()
            d.node.nmt.state = "RESET"            # boot-up message
            d.node.nmt.state = "PRE-OPERATIONAL"  # and the heartbeat producer starts
        return self

    def serve(self, stop: threading.Event, *, core: bool = True) -> None:
        """Receive and answer in the calling thread until `stop` is set. Without the
        notifier's thread handoff a python-can round trip between two processes here is
        0.14 ms p50 / 0.43 ms p99 instead of 0.47 / 1.15 ms. With `core` (and the HIL core
        built, on its bus), the run's SYNCs and RPDOs are served in C (``core.device``)
        while every drive is in OPERATION ENABLED and no planned fault acts; the rest here."""
        listener = MessageListener(self.network)
        device = self._core_device() if core else None
        while not stop.is_set():
            if device is not None and device.usable() is None:
                self._serve_core(device, listener, stop)
                continue
            msg = self.network.bus.recv(0.05)
            if msg is not None:
                listener.on_message_received(msg)
        if device is not None:
            device.flush()

    def _core_device(self):
        from .. import core
        if not core.available():
            return None
        from ..core.device import CoreDevice
        device = CoreDevice(self)
        if device.refusal:
            log.warning("simulated exoskeleton: its cycle stays in Python: %s", device.refusal)
            return None
        self._core = device
        return device

    def _serve_core(self, device, listener, stop: threading.Event) -> None:
        """The C cycle until it hands something back (or `stop` is set, looked at every
        50 ms), and what it hands back, as the Python device's handlers would take it
        (canopen's listener logs a handler's error and goes on)."""
        from ..core import device as dev
        from ..core.canbus import message
        failures = device.state.send_failures
        with self._lock:
            device.put()
            while True:
                status, frame = device.serve(time.perf_counter() + 0.05)
                if status == dev.LOG_FULL:
                    device.flush()
                elif status != dev.TIMEOUT or stop.is_set():
                    break
            device.take(measure=status != dev.MEASURE)
        if device.state.send_failures > failures:
            log.warning("simulated exoskeleton: %d sends failed (the last: %s)", device.state.send_failures - failures,
                        os.strerror(-device.state.send_error))
        if status == dev.FRAME:
            listener.on_message_received(message(frame))
        elif status in (dev.MEASURE, dev.STEP_FAILED):
            try:
                with self._lock:
                    if status == dev.MEASURE:
                        self._measure()
                    else:
                        device.raise_failure()
            except Exception:
                log.exception("simulated exoskeleton: the physics' step on a command failed")
        elif status == dev.INTERRUPTED:
            time.sleep(1e-4)  # for the drive's consumer thread, which takes the lock
        elif status < 0:
            raise can.CanOperationError(f"simulated exoskeleton: receiving failed: {os.strerror(-status)}", -status)

    def stop(self) -> dict:
        """Stop the drives, release the bus and the FMUs; the final report with the log
        (one row per SYNC). Idempotent."""
        if self._final is None:
            try:
                for d in self.drives:  # a consumer still watching fires as on a real drive, which outlives the run
                    d.consumer.settle()
                for d in self.drives:
                    d.consumer.stop()
                    d.node.nmt.stop_heartbeat()
                if self.network.bus is not None:
                    self.network.disconnect()
            finally:
                self.system.terminate()
                log_rows = [r for entry in self.log for r in (entry.rows() if hasattr(entry, "rows") else (entry,))]
                self._final = {**self.report(), **answer_times(log_rows), "log": log_rows}
        return self._final

    # -- bus handlers (the network's notifier thread)
    def _on_nmt(self, drive: SimDrive):
        for cob, callback in drive.rpdo_subscriptions:
            self.network.unsubscribe(cob, callback)
        drive.rpdo_subscriptions = []
        if drive.node.nmt.state == "OPERATIONAL":  # PDOs run on the mapping configured by then
            drive.load_pdos()
            for cob, entries in drive.rpdo:
                callback = (lambda _id, data, _ts, d=drive, e=entries: self._on_command(d, e, data))
                self.network.subscribe(cob, callback)
                drive.rpdo_subscriptions.append((cob, callback))

    def _on_master_heartbeat(self, can_id, data, timestamp):
        now = time.perf_counter()
        for d in self.drives:
            d.hear_bridge(now)
            if d.consumer.producer == can_id - HEARTBEAT_BASE:
                d.consumer.heartbeat(now)

    def _arming_fault(self, what: dict) -> None:
        """A fault of the arming acted (once per drive and fault is recorded): before
        run cycle 0, so its cycle is None."""
        entry = {"cycle": None, **what}
        if not any(i["fault"] == what["fault"] and i.get("node") == what["node"] for i in self.injected):
            self.injected.append(entry)

    def _heartbeat_lost(self, drive: SimDrive, now: float, seen: float):
        """A drive's heartbeat consumer expired (its timer thread): the fault reaction
        (torque off, FAULT, EMCY 0x8130), recorded. The C cycle, if it serves, hands the
        device back first (it holds the lock while it serves)."""
        core = self._core
        if core is not None:
            core.hand_back()
        with self._lock:
            if core is not None:
                core.handed_back()
            before = drive.state
            drive.fault(EMCY_HEARTBEAT)
            self.drive_events.append({"t": now, "node": drive.id, "event": "heartbeat_consumer_expired",
                                      "last_heartbeat": seen, "state_before": before, "state": drive.state,
                                      "permille": drive.applied, "cycle": self.cycle})

    def _on_sync(self, can_id, data, timestamp):
        with self._lock:
            try:
                self._sync(data[0] if data else 0)
            except Exception:  # canopen only logs callback exceptions; keep the evidence
                log.exception("simulated exoskeleton: SYNC handler failed")
                raise

    def _sync(self, counter: int):
        now = time.perf_counter()
        self.syncs += 1
        k = self.cycle
        if not self.started and all(d.state == "OPERATION ENABLED" for d in self.drives):
            self.started = True  # this SYNC is run cycle 0
        if self.started:
            self._inject_state_faults(k)
        if self.started and not self._advanced:
            self._advance()  # no fresh command since the last SYNC: the held torque acts
        self._advanced = False
        for d in self.drives:
            d.fresh = False
        f = self._measured[self._f]
        frames = [(cob, data, pos) for d in self.drives for cob, data, pos in d.tpdo_frames(counter)]
        frames.append((self.force.frame_id, self._sensor_frame(f, k), False))
        started = self.started
        if started:
            self.cycle += 1
        for cob, data, is_position in frames:
            self._transmit(k, cob, data, is_position)
        sent = time.perf_counter()
        # the log after the answer: it is not on the SYNC-to-TPDO path
        self.log.append({"sync": self.syncs, "t": now, "t_sent": sent, "counter": counter,
                         "cycle": k if started else None, "tau": list(self._tau),
                         "permille": [d.applied for d in self.drives], "target": [d.target for d in self.drives],
                         "states": [d.state for d in self.drives], "q": self._measured[self._q].tolist(),
                         "f": f.tolist()})

    def _on_command(self, drive: SimDrive, entries, data):
        """An RPDO: the drive takes it; once every drive has its command for this
        cycle, the physics runs ahead to the next SYNC, so that the measurement is
        ready when the SYNC comes (as on a real arm, whose state evolves meanwhile)."""
        with self._lock:
            drive.on_rpdo(entries, data)
            drive.fresh = True
            if self.started and not self._advanced and all(d.fresh for d in self.drives):
                self._advance()

    def _advance(self):
        """One physics step with the torques the drives hold, and the new measurement
        in their objects 0x6064 and 0x606C."""
        self._tau = [d.latch_torque() for d in self.drives]
        self._arm_component.set_inputs(self._tau_handle, np.array(self._tau))
        self.stepper.step()
        self._advanced = True
        self._measure()

    def _measure(self):
        self._measured = self.stepper.signals[self._slots]
        q, qd = self._measured[self._q], self._measured[self._qd]
        # the force frame of the next SYNC, encoded now rather than on the SYNC-to-TPDO path
        self._encoded = (self._sensor_counter + 1, self.force.encode(self._measured[self._f],
                                                                     self._sensor_counter + 1))
        for i, d in enumerate(self.drives):
            d.store(pdo.POSITION_ACTUAL, d.position_counts(q[i]), 4, signed=True)
            d.store(pdo.VELOCITY_ACTUAL, d.position_counts(qd[i]), 4, signed=True)

    def _inject_state_faults(self, k: int):
        plan = self.faults
        if plan.drive_fault and plan.drive_fault[0] == k:
            self._drive(plan.drive_fault[1]).fault(EMCY_DRIVE_FAULT)
            self.injected.append({"cycle": k, "fault": "drive_fault", "node": plan.drive_fault[1]})
        if plan.emcy and plan.emcy[0] == k:
            self._drive(plan.emcy[1]).node.emcy.send(EMCY_WARNING, 0x08)
            self.injected.append({"cycle": k, "fault": "emcy", "node": plan.emcy[1]})
        if plan.heartbeat_loss == k:
            for d in self.drives:
                d.node.nmt.stop_heartbeat()
            self.injected.append({"cycle": k, "fault": "heartbeat_loss"})

    def _drive(self, node_id: int) -> SimDrive:
        for d in self.drives:
            if d.id == node_id:
                return d
        raise ValueError(f"no simulated drive with node id {node_id}")

    def _sensor_frame(self, f, k: int) -> bytes | None:
        plan = self.faults
        started = self.started
        self._sensor_counter += 1  # one sample per SYNC, sent or not
        if started and plan.sensor_silent is not None and k >= plan.sensor_silent:
            return None
        if started and plan.sensor_stall is not None and k >= plan.sensor_stall and self._last_sensor:
            return self._last_sensor
        if started and plan.sensor_spike == k:
            f = np.asarray(f) + 10 * self.force.full_scale
            self._last_sensor = self.force.encode(f, self._sensor_counter)
        elif self._encoded[0] == self._sensor_counter:
            self._last_sensor = self._encoded[1]  # encoded when the physics ran ahead
        else:
            self._last_sensor = self.force.encode(f, self._sensor_counter)
        return self._last_sensor

    def _transmit(self, k: int, cob: int, data: bytes | None, is_position: bool):
        if data is None:
            return
        plan, running = self.faults, self.started
        if running and plan.burst and plan.burst[0] <= k < plan.burst[0] + plan.burst[1]:
            self.injected.append({"cycle": k, "fault": "burst", "cob_id": cob})
            return
        if running and plan.drop and self._rng.random() < plan.drop:
            self.injected.append({"cycle": k, "fault": "drop", "cob_id": cob})
            return
        if running and is_position and plan.wrong_length is not None and k >= plan.wrong_length:
            data = data[:-1]
        if running and plan.delay and plan.delay[0] <= k < plan.delay[0] + plan.delay[1]:
            threading.Timer(plan.delay[2], self._send, (cob, data)).start()
            return
        self._send(cob, data)

    def _send(self, cob: int, data: bytes):
        try:
            self.network.send_message(cob, data)
        except can.CanError as e:  # a simulated device that cannot send is silent
            log.warning("simulated exoskeleton: send 0x%03X failed: %s", cob, e)

    def report(self) -> dict:
        """SYNCs seen (and of them, served in the HIL core), run cycles, every fault
        injected, and the plan."""
        return {"syncs": self.syncs, "syncs_in_core": self.syncs_in_core, "cycles": self.cycle, "injected": self.injected,
                "drive_events": self.drive_events, "faults": asdict(self.faults),
                "drives": {str(d.id): {"state": d.state, "history": list(d.history), "heard_bridge": d.heard_bridge,
                                       "sdo_requests": list(d.sdo_requests)} for d in self.drives}}
