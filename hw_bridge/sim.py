"""The simulated exoskeleton: CiA 402 drives and a force sensor on a python-can bus,
moved by the ``exo_arm`` and ``human_hand`` FMUs.

Each drive is a canopen ``LocalNode`` (the same EDS as the bridge's) with a CiA 402
state machine (fault, fault reset, quick stop, cyclic synchronous torque), a heartbeat
producer (0x1017) and consumer (0x1016), EMCY on faults, and its own PDO engine, which
reads the mapping the bridge wrote by SDO from its object dictionary. On each SYNC:

1. every drive checks its heartbeat consumer;
2. once all drives have been enabled, the physics has taken one step since the last
   SYNC with the torques the drives hold (the RPDOs received before this SYNC; zero for
   a drive that is not in OPERATION ENABLED). The step runs as soon as every drive has
   its command, so that the measurement is ready at the SYNC; if a command is late,
   the step runs at the SYNC with the torque held from before;
3. the drives send their TPDOs (position and velocity every SYNC, statusword and torque
   actual when their SYNC start value comes round) and the sensor sends its force frame.

Faults are injected on the way out (``FaultPlan``): frames dropped, lost in a burst,
delayed, sent with a wrong length, a drive fault with EMCY, an EMCY alone, a stalled,
silent or implausible sensor, a lost heartbeat.
"""
from __future__ import annotations

import argparse
import gc
import json
import logging
import random
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import can
import canopen
import numpy as np
from canopen.network import MessageListener
from canopen.sdo.exceptions import SdoAbortedError

from orchestrator import graph, master
from orchestrator.scenario import parse as parse_scenario

from . import pdo
from .config import DRIVE_EDS, BusConfig
from .scaling import ForceScaling, JointScaling

log = logging.getLogger("hw_bridge.sim")

# statusword values of the CiA 402 states (bit 4 voltage enabled, bit 9 remote)
STATUSWORD = {"NOT READY TO SWITCH ON": 0x0200, "SWITCH ON DISABLED": 0x0240, "READY TO SWITCH ON": 0x0231,
              "SWITCHED ON": 0x0233, "OPERATION ENABLED": 0x0237, "QUICK STOP ACTIVE": 0x0217,
              "FAULT REACTION ACTIVE": 0x021F, "FAULT": 0x0218}
EMCY_HEARTBEAT, EMCY_DRIVE_FAULT, EMCY_WARNING = 0x8130, 0x2310, 0x4210


@dataclass
class FaultPlan:
    """Faults to inject, in run cycles (cycle k = the k-th SYNC after the drives were
    enabled). Every field is off by default."""
    drop: float = 0.0                         # probability that each drive or sensor frame is lost
    burst: tuple[int, int] | None = None      # (first cycle, cycles): every frame lost
    delay: tuple[int, int, float] | None = None  # (first cycle, cycles, seconds): frames sent late
    drive_fault: tuple[int, int] | None = None   # (cycle, node id): the drive faults, with EMCY
    emcy: tuple[int, int] | None = None       # (cycle, node id): an EMCY alone (a warning)
    sensor_stall: int | None = None           # cycle from which the sensor repeats its last frame
    sensor_silent: int | None = None          # cycle from which the sensor sends nothing
    sensor_spike: int | None = None           # cycle at which the sensor reads beyond full scale
    wrong_length: int | None = None           # cycle from which position TPDOs are one byte short
    heartbeat_loss: int | None = None         # cycle at which the drives stop their heartbeat
    send_errors: tuple[int, int] | None = None   # bridge side: (first cycle, cycles) every send fails
    loop_stall: tuple[int, int, float] | None = None  # loop side: (first cycle, cycles, seconds) of extra work
    seed: int = 1

    @classmethod
    def from_dict(cls, table: dict) -> "FaultPlan":
        unknown = set(table) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown fault(s) {sorted(unknown)} (known: {', '.join(cls.__dataclass_fields__)})")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in table.items()})


class SimDrive:
    """One CiA 402 drive in cyclic synchronous torque."""

    def __init__(self, network: canopen.Network, node_id: int, index: int, config: BusConfig):
        self.id, self.index = node_id, index
        self.gear = config.gear_ratio[index]
        self.node = canopen.LocalNode(node_id, str(DRIVE_EDS))
        network.add_node(self.node)
        self.node.add_write_callback(self._on_write)
        self.state = "NOT READY TO SWITCH ON"
        self._cw = 0
        self.target = 0       # 0x6071 as received, per-mille; applied at the next SYNC
        self.applied = 0      # per-mille acting during the current step
        self.master_seen: float | None = None
        self.tpdos: list = []
        self.rpdo: list = []
        self.rpdo_subscriptions: list = []
        self.fresh = False  # a command arrived since the last SYNC
        self._cached = {pdo.MODES_DISPLAY: 0, pdo.MAX_TORQUE: self._u(pdo.MAX_TORQUE), pdo.RATED_TORQUE: 0,
                        pdo.CONSUMER_HEARTBEAT: 0}
        self._set_state("SWITCH ON DISABLED")  # transition 1, automatic after power-up

    # -- object dictionary
    def _u(self, index, sub=0, signed=False) -> int:
        return int.from_bytes(self.node.get_data(index, sub), "little", signed=signed)

    def _store(self, index, value, size, sub=0, signed=False):
        self.node.data_store.setdefault(index, {})[sub] = int(value).to_bytes(size, "little", signed=signed)

    def _on_write(self, index, subindex, od, data):
        value = int.from_bytes(data, "little", signed=index in (pdo.MODES_OF_OPERATION, pdo.TARGET_TORQUE))
        if index in self._cached:
            self._cached[index] = value  # read at every SYNC: kept beside the object dictionary
        if index == pdo.CONTROLWORD:
            self.controlword(int.from_bytes(data, "little"))
        elif index == pdo.MODES_OF_OPERATION:
            mode = int.from_bytes(data, "little", signed=True)
            if mode not in (0, pdo.CYCLIC_SYNCHRONOUS_TORQUE):
                raise SdoAbortedError(0x06090030)  # value range exceeded: only CST is supported
            self._store(pdo.MODES_DISPLAY, mode, 1, signed=True)
            self._cached[pdo.MODES_DISPLAY] = mode
        elif index == pdo.TARGET_TORQUE:
            self.target = int.from_bytes(data, "little", signed=True)

    # -- CiA 402 state machine
    def _set_state(self, state: str):
        self.state = state
        self._store(pdo.STATUSWORD, STATUSWORD[state], 2)

    def controlword(self, cw: int):
        """The device side of CiA 402, Fig. "state machine": transitions 2-12, 15, 16."""
        rising_reset = cw & 0x80 and not self._cw & 0x80
        self._cw = cw
        s = self.state
        if s == "FAULT":
            if rising_reset:
                self._store(0x603F, 0, 2)
                self._store(0x1001, 0, 1)
                self._set_state("SWITCH ON DISABLED")  # 15
            return
        if s in ("FAULT REACTION ACTIVE", "NOT READY TO SWITCH ON"):
            return
        disable_voltage, quick_stop = (cw & 0x02) == 0, (cw & 0x06) == 0x02
        shutdown, switch_on, enable = (cw & 0x87) == 0x06, (cw & 0x8F) == 0x07, (cw & 0x8F) == 0x0F
        if s == "OPERATION ENABLED" and quick_stop:
            self._set_state("QUICK STOP ACTIVE")  # 11: zero torque (CST quick stop); with option
            # code 2 (0x605A, set by the bridge) the drive then leaves for switch on disabled
        elif disable_voltage or quick_stop:
            self._set_state("SWITCH ON DISABLED")  # 7, 9, 10, 12
        elif shutdown and s in ("SWITCH ON DISABLED", "SWITCHED ON", "OPERATION ENABLED"):
            self._set_state("READY TO SWITCH ON")  # 2, 6, 8
        elif switch_on and s in ("READY TO SWITCH ON", "OPERATION ENABLED"):
            self._set_state("SWITCHED ON")  # 3, 5
        elif enable and s == "READY TO SWITCH ON":
            self._set_state("SWITCHED ON")  # 3 (switch on + enable in one word: 3 now, 4 next)
        elif enable and s in ("SWITCHED ON", "QUICK STOP ACTIVE"):
            self._set_state("OPERATION ENABLED")  # 4, 16

    def fault(self, code: int):
        """Fault reaction: torque off, FAULT, error code, EMCY."""
        if self.state == "FAULT":
            return
        self._set_state("FAULT REACTION ACTIVE")
        self._store(0x603F, code, 2)
        self._store(0x1001, 0x01, 1)
        self._set_state("FAULT")  # 14
        self.node.emcy.send(code, 0x01)

    # -- torque
    def latch_torque(self) -> float:
        """At SYNC: the per-mille received before it becomes the acting torque (N.m at the joint)."""
        c = self._cached
        enabled = self.state == "OPERATION ENABLED" and c[pdo.MODES_DISPLAY] == pdo.CYCLIC_SYNCHRONOUS_TORQUE
        limit = c[pdo.MAX_TORQUE]
        self.applied = max(-limit, min(limit, self.target)) if enabled else 0
        self._store(pdo.TORQUE_ACTUAL, self.applied, 2, signed=True)
        return self.applied * c[pdo.RATED_TORQUE] / 1e6 * self.gear

    # -- heartbeat consumer (0x1016 sub 1 = producer id << 16 | ms)
    def heartbeat_expired(self, now: float) -> bool:
        timeout = (self._cached[pdo.CONSUMER_HEARTBEAT] & 0xFFFF) * 1e-3
        return bool(timeout) and self.master_seen is not None and now - self.master_seen > timeout

    def master_id(self) -> int:
        return (self._cached[pdo.CONSUMER_HEARTBEAT] >> 16) & 0x7F

    # -- PDO engine: the mapping the bridge wrote, read back from the object dictionary
    def load_pdos(self):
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


class SimExoskeleton:
    """Drives, sensor and physics of one arm on one bus.

    Parameters
    ----------
    config : the arm's ``can`` table (parsed): node ids, scaling, the sensor's DBC
    physics : ``physics_scenario`` output: the arm FMU and the human wearing it
    faults : what to inject
    bus : an open bus (tests); otherwise one is opened from ``config``
    """

    def __init__(self, config: BusConfig, physics: dict, faults: FaultPlan | None = None,
                 bus: can.BusABC | None = None):
        self.config, self.faults = config, faults or FaultPlan()
        self._rng = random.Random(self.faults.seed)
        self.joints = JointScaling(config)
        self.force = ForceScaling(config.sensor)
        scenario = parse_scenario(physics["scenario"], physics.get("source", "<simulated exoskeleton>"))
        self.arm = physics["arm"]
        self.system = graph.build(scenario, physics.get("extra", {}))
        observed = [(self.arm, p) for p in ("q[1]", "q[2]", "qd[1]", "qd[2]", "f_sensor[1]", "f_sensor[2]")]
        self.stepper = master.Stepper(self.system, observed)
        self._arm_component = self.system.components[self.arm]
        self._tau_handle = self._arm_component.resolve([f"tau[{i + 1}]" for i in range(config.joints)])
        self._slots = self.stepper.index(self.arm, [p for _, p in observed])
        self.bus = bus
        self.started = False
        self.cycle = 0            # run cycles (SYNCs since all drives were enabled)
        self.syncs = 0
        self.log: list[dict] = []  # one row per SYNC
        self.injected: list[dict] = []
        self._sensor_counter = 0
        self._encoded: tuple[int, bytes] = (-1, b"")
        self._last_sensor: bytes | None = None
        self._lock = threading.RLock()
        self._advanced = False
        self._tau = [0.0] * config.joints

    # -- lifecycle
    def start(self, *, notifier: bool = True) -> "SimExoskeleton":
        """Bring the drives up on the bus. With `notifier`, a canopen notifier thread
        receives; without, the caller receives with ``serve`` (a process of its own)."""
        if self.bus is None:
            from .bridge import open_bus
            self.bus = open_bus(self.config)
        self.network = canopen.Network(self.bus)
        if notifier:
            self.network.connect()
        self.drives = [SimDrive(self.network, nid, i, self.config) for i, nid in enumerate(self.config.node_ids)]
        for d in self.drives:
            self.network.subscribe(0x700 + self.config.master_id, self._on_master_heartbeat)
            self.network.subscribe(0x000, lambda *_a, d=d: self._on_nmt(d))
            d.node.nmt.send_command(0x81)  # reset: boot-up message
            d.node.nmt.send_command(0x80)  # pre-operational
        self.network.subscribe(0x080, self._on_sync)
        self._measure()
        return self

    def serve(self, stop: threading.Event) -> None:
        """Receive and answer in the calling thread until `stop` is set. Without the
        notifier's thread handoff a python-can round trip between two processes here is
        0.14 ms p50 / 0.43 ms p99 instead of 0.47 / 1.15 ms."""
        listener = MessageListener(self.network)
        while not stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is not None:
                listener.on_message_received(msg)

    def stop(self) -> None:
        try:
            for d in getattr(self, "drives", []):
                d.node.nmt.stop_heartbeat()
            if getattr(self, "network", None) is not None:
                self.network.disconnect()
        finally:
            self.system.terminate()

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
            if d.master_id() == can_id - 0x700:
                d.master_seen = now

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
        for d in self.drives:
            if d.heartbeat_expired(now):
                d.fault(EMCY_HEARTBEAT)
        if self.started:
            self._inject_state_faults(k)
        if not self.started and all(d.state == "OPERATION ENABLED" for d in self.drives):
            self.started = True
        if self.started and not self._advanced:
            self._advance()  # no fresh command since the last SYNC: the held torque acts
        self._advanced = False
        for d in self.drives:
            d.fresh = False
        n = self.config.joints
        f = self._measured[2 * n:2 * n + 2]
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
                         "states": [d.state for d in self.drives], "q": self._measured[:n].tolist(),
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
        n = self.config.joints
        # the force frame of the next SYNC, encoded now rather than on the SYNC-to-TPDO path
        self._encoded = (self._sensor_counter + 1, self.force.encode(self._measured[2 * n:2 * n + 2],
                                                                     self._sensor_counter + 1))
        for i, d in enumerate(self.drives):
            d._store(pdo.POSITION_ACTUAL, self.joints.counts(i, self._measured[i]), 4, signed=True)
            d._store(pdo.VELOCITY_ACTUAL, self.joints.counts(i, self._measured[n + i]), 4, signed=True)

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
        return {"syncs": self.syncs, "cycles": self.cycle, "injected": self.injected,
                "faults": asdict(self.faults)}


def physics_scenario(scenario, arm: str, human: str | None, extra: dict) -> dict:
    """The part of `scenario` the hardware replaces: the arm (as its FMU), the human
    wearing it, and the instances the human watches (the target on the screen), with
    the connections among them. The arm's torque is left open: the drives drive it."""
    raw = scenario.raw
    keep = {arm} | ({human} if human else set())
    conns = [c for c in raw.get("wiring", {}).get("connections", [])]
    if human:
        keep |= {a.split(".")[0] for a, b in conns if b.split(".")[0] == human}
    sub_conns = [[a, b] for a, b in conns if a.split(".")[0] in keep and b.split(".")[0] in keep]
    instances = {}
    for name in (n for n in raw["instances"] if n in keep):  # declaration order: it breaks Gauss-Seidel ties
        spec = {k: v for k, v in raw["instances"][name].items() if k not in ("backend", "can")}
        spec["fmu"] = str(scenario.instances[name].fmu)
        instances[name] = spec
    instances[arm]["open_inputs"] = ["tau"] + ([] if human else ["u"])
    sub = {"scenario": {"name": f"{scenario.name}-{arm}-hardware", "stop_time": scenario.stop_time * 10 + 60,
                        "step_size": scenario.step_size, "algorithm": scenario.algorithm},
           "instances": instances, "wiring": {"connections": sub_conns}}
    return {"scenario": sub, "source": str(scenario.source), "arm": arm,
            "extra": {k: v for k, v in extra.items() if k in keep}}


def main(argv=None) -> int:
    """``python -m hw_bridge.sim SPEC.json``: run a simulated exoskeleton until killed
    (SIGTERM/SIGINT), then write its report beside the spec."""
    import signal
    from .config import parse
    from .rt import enable_realtime
    ap = argparse.ArgumentParser(prog="python -m hw_bridge.sim", description=main.__doc__)
    ap.add_argument("spec", type=Path)
    args = ap.parse_args(argv)
    spec = json.loads(args.spec.read_text())
    logging.basicConfig(level=logging.WARNING, format="sim: %(message)s")
    config = parse(spec["can"], spec["source"], spec["where"])
    print(f"simulated exoskeleton on {config.interface}:{config.channel}: {enable_realtime(60)}", flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    sim = SimExoskeleton(config, spec["physics"], FaultPlan.from_dict(spec.get("faults", {})))
    try:
        sim.start(notifier=False)
        gc.collect()
        gc.freeze()
        gc.disable()  # a device answers within a cycle: no collection pause (its log only grows)
        print("ready", flush=True)
        sim.serve(stop)
        report = sim.report()
        report["log"] = sim.log
    finally:
        sim.stop()
    from orchestrator.recorder import write_json
    write_json(args.spec.with_suffix(".report.json"), report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
