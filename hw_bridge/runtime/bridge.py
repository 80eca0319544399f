"""The CAN bridge: a component with the arm FMU's measured ports, backed by CiA 402
drives and a force sensor on one CANopen bus.

Ports (the subset of the arm FMU that hardware measures, plus honest sources):

- inputs: ``tau[n]`` (N.m, joint side), ``violation`` (the controller's barrier flag;
  the HIL runner wires it; > 0.5 trips the supervisor);
- outputs: ``q``, ``qd`` (drive encoders, 0x6064/0x606C), ``f_sensor[2]`` (the force
  sensor, through its DBC), ``tau_applied`` (the drives' torque actual 0x6077, updated
  every ``status_every`` cycles), and, for a planar two-link arm, ``x[2]``, ``xd[2]``
  from the kinematics helper;
- parameters: the arm FMU's, which describe the arm: the kinematics helper takes its
  link lengths from them (the simulated exoskeleton's physics uses them all).

The FMU's other ports (``qdd``, ``xdd``, ``x_hand``, ``xd_hand``, the ``u`` input) are
physics the hardware does not measure; wiring one is an error that says so.

Timing: the drives latch and answer at SYNC k and apply the torque of RPDO k at SYNC
k + 1, so the torque commanded from the outputs of step k - 1 acts over step k + 1:
one cycle of latency more than the FMU arm, which answers within its step.
"""
from __future__ import annotations

import logging
import math
import os
import time

import can
import numpy as np
from canopen.profiles.p402 import State402

from orchestrator.cosim import (Binding, Component, ComponentError, PortInfo, ScenarioError, UnknownPortError, base_name,
                                expand)

from ..files import fmu_ports
from ..protocol import busload, pdo
from ..protocol.config import BusConfig
from ..protocol.scaling import ForceScaling, JointScaling
from . import kinematics, safety
from .cycle import BusCycle
from .drive import Drive
from .rt import Pacer, core_pacer
from .stop import MAX_STOP_ATTEMPTS, StopSequence, stop_safely

log = logging.getLogger("hw_bridge")

WARMUP_CYCLES = 50      # unarmed cycles at initialization (a cold first cycle took 0.7 ms to answer)
UNITS = {"q": "rad", "qd": "rad/s", "x": "m", "xd": "m/s", "f_sensor": "N", "tau_applied": "N.m"}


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
    """One arm on one bus, as the engine's component: its ports, the set-up and arming of
    its drives, the stepping of its cycle under the supervisor's watchdogs, and its
    report. The safe stop is its ``stop`` (``stop.StopSequence``), which shares the
    bus's cycle count and the arm's armed state with the stepping.

    Parameters
    ----------
    name : instance name
    config : the arm's ``can`` table, parsed (``protocol.config.parse``)
    model : the arm FMU's ports (``files.fmu_ports``): its parameters and the ports
        the hardware lacks
    step_size : the cycle, s (the scenario's step)
    pacer : the run's shared clock (one per run, shared by every bus)
    bus : an open python-can bus to use instead of opening ``config``'s (tests, faults)
    """

    INPUTS = ("tau", "violation")  # the base names of its inputs

    def __init__(self, name: str, config: BusConfig, model: dict[str, PortInfo], *, step_size: float = 1e-3,
                 pacer: Pacer | None = None, bus: can.BusABC | None = None):
        self.name, self.config, self.h = name, config, step_size
        self.pacer = pacer or Pacer(step_size, deadline=config.safety.deadline)
        n = self.n = config.joints
        self.nf = len(config.sensor.signals)  # force components: the task space's
        self.joints = JointScaling(config)
        self.force = ForceScaling(config.sensor)
        self.supervisor = safety.Supervisor(name, config.max_torque, config.safety.stop_cycles, step_size)
        self.watchdogs = safety.Watchdogs(self.supervisor, config, self.force)
        self.load = busload.check(config, step_size, sensor_bytes=self.force.length)
        self.cycle = BusCycle(config, self.pacer, (self.force.frame_id, self.force.length), bus)
        self.drives = [Drive(self.cycle.network, i, config, name) for i in range(n)]
        self.stop = StopSequence(name, self.drives, self.cycle, self.pacer, self.supervisor, config.safety)
        self.model = model
        self.planar = len(expand(model, "x")) == 2 and n == 2
        self._parameters = {p.name: p.start for p in model.values() if p.causality == "parameter"}
        self.link_lengths = self._kinematics(self._parameters) if self.planar else None
        self._ports = self._declare_ports()
        self._in_names = [f"tau[{i + 1}]" for i in range(n)] + ["violation"]
        self._out_names = [p for p, info in self._ports.items() if info.causality == "output"]
        self._in = np.zeros(n + 1)
        self._out = np.zeros(len(self._out_names))
        self._q, self._qd, self._tau_applied, self._f = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(self.nf)
        self.connected = False
        self.arming: str | None = None  # why the last arming failed and what became of each drive
        self._touched: list[Drive] = []   # the drives the arming touched, in that order
        self.cycles = 0  # the last run cycle collected
        self._missing: list[int] = []  # drives whose position TPDO the last cycle lacked
        self._f_missing = True         # the last cycle had no force frame
        # the cycle in C (hw_bridge/core) when the run's clock is the core's: the native
        # loop steps the arm as a slot of its own, the watchdogs run inside it (``bind``)
        self.core = None
        self._cob_ids: list[dict] = []  # per drive, its PDOs' COB-IDs as configured
        self._faults: dict = {}  # the bridge's side of the faults the core injects (``inject``)
        self._watched = None       # (pid, words of its end) of the simulated exoskeleton (``watch_process``)
        self._pidfd: int | None = None

    @classmethod
    def for_instance(cls, instance, scenario, *, pacer: Pacer | None = None,
                     bus: can.BusABC | None = None) -> "CanArm":
        """The bridge for `scenario`'s `instance` (``backend = "can"``): its parsed can
        table, and its FMU's model description for the ports and parameters.

        Raises
        ------
        ScenarioError
            The can table's drives do not match the FMU's joints.
        """
        model = fmu_ports(instance.fmu)
        joints = len(expand(model, "tau"))
        if joints != instance.options.joints:
            raise ScenarioError(scenario.source, f"instances.{instance.name}.can.node_ids",
                                f"{instance.options.joints} drives for the {joints} joints of {instance.fmu.name}")
        return cls(instance.name, instance.options, model, step_size=scenario.step_size, pacer=pacer, bus=bus)

    def _core_arm(self):
        from ..core.arm import CoreArm
        from ..core.watchdogs import Watchdogs
        capacity = self.pacer.capacity
        return CoreArm(self.config, self.joints, self.nf, self.link_lengths, self.pacer,
                       Watchdogs(self.config, self.force, self.h), cw_enabled=State402.CW_OPERATION_ENABLED,
                       cw_quick_stop=State402.CW_QUICK_STOP, max_stop_attempts=MAX_STOP_ATTEMPTS,
                       capacity=capacity)

    def _declare_ports(self) -> dict[str, PortInfo]:
        n = self.n
        ports = {f"tau[{i + 1}]": PortInfo(f"tau[{i + 1}]", "input", "N.m", -m, m, 0.0)
                 for i, m in enumerate(self.config.max_torque)}
        ports["violation"] = PortInfo("violation", "input", "1", None, None, 0.0)
        outs = [f"{p}[{i + 1}]" for p in ("q", "qd") for i in range(n)]
        if self.planar:
            outs += [f"{p}[{i + 1}]" for p in ("x", "xd") for i in range(2)]
        outs += [f"f_sensor[{i + 1}]" for i in range(self.nf)] + [f"tau_applied[{i + 1}]" for i in range(n)]
        ports.update({o: PortInfo(o, "output", UNITS[base_name(o)], None, None, None) for o in outs})
        ports.update({p.name: p for p in self.model.values() if p.causality == "parameter"})
        return ports

    def _kinematics(self, parameters: dict) -> tuple[float, float]:
        try:
            return kinematics.link_lengths(parameters)
        except ValueError as e:
            raise ComponentError(self.name, "set_parameters", None, str(e)) from None

    @property
    def armed(self) -> bool:
        """The arming completed and the safe stop has not ended it."""
        return self.stop.armed

    @property
    def stopped(self) -> bool:
        """The safe stop is over, or the stop cycles of a trip during the run went out."""
        self.synchronize()
        return self.stop.stopped

    # ---------------------------------------------------------------- component interface
    def ports(self) -> dict[str, PortInfo]:
        return dict(self._ports)

    def describe(self) -> str:
        return f"the CAN bridge on {self.config.interface}:{self.config.channel}"

    def missing_port_hint(self, port: str) -> str | None:
        names = expand(self.model, port)
        if not names:
            return None
        measured = ", ".join(dict.fromkeys(base_name(p) for p in self._out_names))
        if self.model[names[0]].causality == "input":
            return (f"the hardware takes no {port}: it acts on the real arm (hil takes the instance that drives "
                    f"it out of the co-simulation); the bridge's inputs are tau and violation")
        return f"the hardware does not measure {port}; it measures {measured}"

    def resolve(self, names: list[str]) -> object:
        handle = []
        for n in names:
            if n in self._in_names:
                handle.append(("in", self._in_names.index(n)))
            elif n in self._out_names:
                handle.append(("out", self._out_names.index(n)))
            else:
                raise UnknownPortError(f"{self.name}: no port {n!r} ({self.describe()} has "
                                       f"{', '.join(self._in_names + self._out_names)})")
        return handle

    def set_parameters(self, values: dict[str, float]) -> None:
        """The arm's parameters (validated by the engine against the FMU's): kept, and
        the link lengths taken from them."""
        unknown = [k for k in values if k not in self._parameters]
        if unknown:
            raise UnknownPortError(f"{self.name}: {', '.join(unknown)} are not parameters of {self.describe()}")
        self._parameters.update(values)
        if self.planar:
            self.link_lengths = self._kinematics(self._parameters)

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

    def bind(self, inputs, in_index, outputs, signals, out_offset) -> Binding:
        if core_pacer(self.pacer):  # made now: the parameters (the link lengths) are set
            from ..core.arm import CoreArmBinding
            if self.core is None:
                self.core = self._core_arm()
            self.core.set_measurement(self._q, self._qd, self._f, self._tau_applied)
            return CoreArmBinding(self, inputs, in_index, outputs, signals, out_offset)
        return CanBinding(self, inputs, in_index, outputs, signals, out_offset)

    # ---------------------------------------------------------------- lifecycle
    def initialize(self, start_time: float, stop_time: float | None = None) -> None:
        """Open the bus, configure the drives by SDO, start them (NMT), and latch the
        initial measurement. The drives stay disabled until ``arm``."""
        try:
            self.cycle.connect()
            self.connected = True
            nmt = self.cycle.network.nmt
            nmt.state = "PRE-OPERATIONAL"  # broadcast: SDO configuration
            self._cob_ids = []
            for drive in self.drives:
                self._cob_ids.append(drive.configure(self.joints))
                self.cycle.watch(drive.index, self._cob_ids[-1])
            nmt.state = "OPERATIONAL"      # broadcast: PDOs flow on SYNC
            self._wait_heartbeats()
            for _ in range(WARMUP_CYCLES):  # SYNCs without commands: both sides' cycle paths run once
                self._take(-1, self.cycle.run(-1, None))  # before the first one that counts, and the
                time.sleep(self.h)                        # last one is the initial measurement
            if self._missing or self._f_missing:
                raise ComponentError(self.name, "initialize", start_time,
                                     f"no answer to SYNC from {self._missing_description()}")
            for drive in self.drives:
                drive.statusword = drive.read(pdo.STATUSWORD)
            self._publish()
        except BaseException:
            self._disconnect()
            raise

    def arm(self, hold=None) -> None:
        """The explicit step before any torque can reach the arm, one transaction:

        1. the bridge's heartbeat starts (``BusCycle.start_heartbeat``: from its own
           thread until the run's first cycle takes it over), and every drive's heartbeat
           consumer is set to it and read back (``Drive.watch_bridge``);
        2. one more heartbeat, then every drive is checked (``Drive.check``: its own
           heartbeat and NMT state, its mode, its state): its answers come after that
           heartbeat, so its consumer is watching, before any drive is enabled;
        3. each drive in turn is walked to OPERATION ENABLED in cyclic synchronous
           torque (``Drive.enable``), and the run's cycle gets the bus.

        Any failure on the way in (an SDO timeout or abort, a wrong state, a drive that
        does not answer, an exception, a signal) rolls the arming back (``StopSequence.roll_back``)
        before it is raised: ``ArmingError``, naming the cause and what became of each
        drive (``arming``), or the signal's KeyboardInterrupt.

        `hold` (``observers.Interrupts.holding``): a context under which a signal is
        recorded instead of raised; the transaction stops at the next step with it, and
        nothing interrupts the roll-back.
        """
        if not self.connected:
            raise safety.SafetyError(f"{self.name}: arm before initialize")
        self.arming, self._touched = None, []
        self.stop.undisabled.clear()
        with (hold or _NoHold)() as held:
            step = "starting the bridge's heartbeat"
            try:
                self.cycle.start_heartbeat()
                for drive in self.drives:
                    step = f"drive {drive.id}: setting its heartbeat consumer (0x1016:1)"
                    _check(held)
                    drive.watch_bridge()
                step = "sending the bridge's heartbeat"
                _check(held)
                if not self.cycle.beat():
                    raise safety.ArmingError(self.cycle.heartbeat_error or "the bridge's heartbeat is not running")
                for drive in self.drives:
                    step = f"drive {drive.id}: checking it before any drive is enabled"
                    _check(held)
                    try:
                        drive.check()
                    finally:  # found with torque, even if its check then failed: the roll-back disables it
                        if drive.touched:
                            self._touched.append(drive)
                for drive in self.drives:
                    step = f"drive {drive.id}: walking it to OPERATION ENABLED"
                    _check(held)
                    if drive not in self._touched:
                        self._touched.append(drive)
                    drive.enable()
                step = "handing the bus to the run's cycle"
                _check(held)
                self.cycle.start_pumping(self._core_cycle())
            except BaseException as e:
                if isinstance(e, safety.ArmingError):
                    cause = str(e)
                elif isinstance(e, KeyboardInterrupt):
                    cause = f"interrupted by {held.received or str(e) or 'KeyboardInterrupt'} ({step})"
                else:
                    cause = f"{step}: {type(e).__name__}: {' '.join(str(e).split())}"
                self.arming = self.stop.roll_back(self._touched, cause)
                self._touched = []
                if isinstance(e, Exception):
                    raise safety.ArmingError(f"{self.name}: arming failed: {self.arming}") from e
                raise
        self.stop.armed = True
        log.info("%s: armed: %d drives in OPERATION ENABLED, cyclic synchronous torque", self.name, self.n)
        if held.received:  # came after the last step: the run's safe stop takes it
            raise KeyboardInterrupt(held.received)

    def step(self, time_: float, step_size: float) -> None:
        self.begin_step(time_, step_size)
        self.finish_step()

    def begin_step(self, time_: float, step_size: float) -> None:
        """Wait for the cycle's start; send SYNC and the RPDOs (the gated torque, or quick
        stop and zero torque once the supervisor has tripped)."""
        if not self.armed:
            raise safety.SafetyError(f"{self.name}: the drives are not armed; call arm() first (an explicit step)")
        k = self.stop.last_cycle = int(round(time_ / self.h))
        tau = self.watchdogs.command(k, self.pacer.wait(k), self._in[:self.n], self._in[self.n])
        self.watchdogs.expect_counter(self.cycle)
        self.cycle.send(k, self._command(tau))

    def finish_step(self) -> None:
        """Collect the cycle's TPDOs and force frame (until the deadline), run the
        watchdogs, and publish the outputs."""
        k = self.stop.last_cycle
        rx = self.cycle.collect(k)
        self._take(k, rx)
        force = self.watchdogs.received(k, rx, self.drives)
        if force is not None:
            self._f[:] = force
        if self.supervisor.stopping:
            self.stop.stop_cycle_in_run(rx.send_error is None)
        self._publish()

    def terminate(self) -> None:
        """Stop safely if still armed, disable the drives, and release the bus."""
        try:
            if self.armed:
                self.safe_stop(safety.END, "the run is complete", fault=False)
            self.stop.disable()  # drives enabled by an arming that did not complete
        finally:
            self._disconnect()

    # ---------------------------------------------------------------- the core's cycle
    def _core_cycle(self):
        """The core's cycle on this arm's bus (its own socket), handed the bus at the end
        of the arming; None when the arm runs its cycle in Python."""
        if self.core is None:
            return None
        from ..core.cycle import CoreCycle
        cycle = CoreCycle(self.config, (self.force.frame_id, self.force.length), self._cob_ids)
        if self._watched is not None:
            self._pidfd = os.pidfd_open(self._watched[0])
            self.core.watch_process(self._pidfd)
            self.core.watchdogs.exit_detail = self._watched[1]
        if self._faults.get("send_errors"):
            cycle.bus.inject_send_errors(*self._faults["send_errors"])
        if self._faults.get("loop_stall"):
            self.core.inject_stall(*self._faults["loop_stall"])
        for i, drive in enumerate(self.drives):
            if drive.heartbeat is not None:
                cycle.bus.seed_heartbeat(i, drive.heartbeat)
        cycle.released = self._core_released
        self.core.set_statusword([d.statusword for d in self.drives])
        self.core.attach(cycle.bus)
        return cycle

    def _core_released(self, stats) -> None:
        """The core gave the bus back: each drive's last heartbeat and longest gap as the
        core saw them, so that canopen's next heartbeat continues from there."""
        for i, drive in enumerate(self.drives):
            if stats.drive_heartbeat_t[i] > -math.inf:
                drive.heartbeat = (stats.drive_heartbeat_t[i], stats.drive_heartbeat_state[i])
            drive.heartbeat_gap = max(drive.heartbeat_gap, stats.drive_heartbeat_gap[i])

    def watch_process(self, pid: int, ended) -> None:
        """The simulated exoskeleton's process, for the core's cycle to watch: once it has
        ended, the next cycle trips ``SIMULATOR_EXITED`` with `ended()`'s words (the
        Python cycle's is ``sim.devices.SimulatedArms``'s look after every step)."""
        self._watched = (pid, ended)

    def inject(self, *, send_errors=None, loop_stall=None) -> None:
        """Faults at the bridge's side for the core's cycle (sim/faults.py's send_errors
        and loop_stall; the Python cycle gets them from ``FaultyBus`` and ``LoopStall``)."""
        self._faults = {"send_errors": send_errors, "loop_stall": loop_stall}

    def synchronize(self) -> None:
        """What the core did since the last call, into the Python side's record: its
        events into the supervisor (the first trip its ``tripped``), the stop's state, the
        cycle count and the drives' statuswords. A no-op without the core."""
        if self.core is None:
            return
        sup, state = self.supervisor, self.core.state()
        for event in self.core.watchdogs.drain():
            sup.events.append(event)
            if event.trip and sup.tripped is None:
                sup.tripped = event
        if state.stopping:
            sup.stop_left, sup.stop_from = state.stop_left, state.stop_from
            self.stop.stopped = bool(state.stopped)
        if state.last_cycle >= 0:
            self.stop.last_cycle = max(self.stop.last_cycle, state.last_cycle)
            self.cycles = max(self.cycles, state.cycles)
        for i, drive in enumerate(self.drives):
            drive.statusword = state.statusword[i]

    def core_failed(self, call: str, time_: float) -> None:
        """A call of the arm's slot failed (stepper.c, or the Python loop's): the arm was
        not armed, or its safe stop is over."""
        self.synchronize()
        if not self.armed or self.cycle.core is None:
            raise safety.SafetyError(f"{self.name}: the drives are not armed; call arm() first (an explicit step)")
        raise ComponentError(self.name, call, None if math.isnan(time_) else time_,
                             "the core refused the call (its safe stop is over)")

    # ---------------------------------------------------------------- safe stop
    def safe_stop(self, kind: str, detail: str, *, fault: bool = True) -> None:
        """Quick stop + zero torque for the stop cycles, then disable the drives: on a
        fault (`fault`: Ctrl-C, an exception in the loop) or at the normal end of a run.
        Does nothing unless the drives are armed. ``stop_safely`` stops several arms."""
        stop_safely([self.stop], kind, detail, fault=fault)

    # ---------------------------------------------------------------- the cycle's data
    def _command(self, tau) -> tuple[int, list[int]]:
        if tau is None:
            return self.stop.command
        return State402.CW_OPERATION_ENABLED, [self.joints.permille(i, t) for i, t in enumerate(tau)]

    def _take(self, k: int, rx) -> None:
        """The measurement of one cycle's frames (kept from before where one is missing)."""
        self._missing = [i for i, m in enumerate(rx.motion) if m is None]
        self._f_missing = rx.sensor is None
        self.cycles = max(self.cycles, k)
        for i, m in enumerate(rx.motion):
            if m is not None:
                self._q[i], self._qd[i] = self.joints.rad(i, m[0]), self.joints.rad(i, m[1])
        for i, s in enumerate(rx.status):
            if s is not None:
                self.drives[i].statusword = s[0]
                self._tau_applied[i] = self.joints.torque(i, s[1])

    def _publish(self) -> None:
        n, nf, out = self.n, self.nf, self._out
        out[:n], out[n:2 * n] = self._q, self._qd
        j = 2 * n
        if self.planar:
            out[j:j + 4] = kinematics.planar_fk(self._q, self._qd, self.link_lengths)
            j += 4
        out[j:j + nf], out[j + nf:j + nf + n] = self._f, self._tau_applied

    # ---------------------------------------------------------------- set-up helpers
    def _wait_heartbeats(self) -> None:
        timeout = time.perf_counter() + 3 * self.config.safety.heartbeat_ms * 1e-3 + 0.2
        while time.perf_counter() < timeout:
            if all(d.operational for d in self.drives):
                return
            time.sleep(1e-3)
        silent = [d.id for d in self.drives if not d.operational]
        raise ComponentError(self.name, "initialize", None, f"drives {silent} send no operational heartbeat "
                             f"after NMT start on {self.config.interface}:{self.config.channel}")

    def _missing_description(self) -> str:
        parts = [f"drive {self.drives[i].id}" for i in self._missing]
        if self._f_missing:
            parts.append(f"the force sensor (frame 0x{self.force.frame_id:03X})")
        return ", ".join(parts)

    def _disconnect(self) -> None:
        if self._pidfd is not None:
            os.close(self._pidfd)
            self._pidfd = None
        if self.connected:
            self.connected = False
            if (failure := self.cycle.disconnect()):
                log.warning("%s: disconnect: %s", self.name, failure)

    # ---------------------------------------------------------------- reports
    def report(self) -> dict:
        """What the results keep: events, timing, bus load, frames dropped as own echoes."""
        self.synchronize()
        core = self.core
        lat = np.concatenate([self.cycle.latency, core.latency() if core else []]) * 1e3
        offsets = np.concatenate([self.cycle.sync_offsets, core.sync_offsets() if core else []]) * 1e3
        lat, offsets = (a if a.size else np.zeros(1) for a in (lat, offsets))
        gaps = {d.id: d.heartbeat_gap for d in self.drives}
        sup = self.supervisor
        return {**self._core_report(), "events": [e.as_dict() for e in sup.events], "tripped": sup.tripped.as_dict() if sup.tripped else None,
                "cycles": self.cycles + 1, "bus_load": self.load.fraction, "bus_load_detail": self.load.describe(),
                "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p99_ms": float(np.percentile(lat, 99)),
                "latency_max_ms": float(lat.max()), "bad_length_frames": self.cycle.bad_frames,
                # this bus's SYNC after the cycle's first (0 for the first bus)
                "sync_offset_p50_ms": float(np.percentile(offsets, 50)),
                "sync_offset_p99_ms": float(np.percentile(offsets, 99)), "sync_offset_max_ms": float(offsets.max()),
                "missed_cycles": self.cycle.missed_cycles, "failed_sends": self.cycle.failed_sends,
                # the longest run of cycles with a frame past its deadline: what a frame watchdog's bound must exceed
                "missed_run_max": max(self.cycle.missed_run_max, core.state().missed_run_max if core else 0),
                "heartbeat_max_gap_ms": {str(i): g * 1e3 for i, g in gaps.items() if g},
                "own_echoes_dropped": self.cycle.echo.dropped, "arming": self.arming,
                # perf_counter s (as the simulated devices' drive_events): what the drives' consumers count from
                "last_heartbeat": None if self.cycle.heartbeat_sent == -math.inf else self.cycle.heartbeat_sent}

    def _core_report(self) -> dict:
        """Where the cycle ran and, for the core, its CPU time per cycle (µs; its begin
        and finish, not the controllers' FMUs) and the events its full ring dropped."""
        if self.core is None:
            return {"cycle": "python"}
        cpu = self.core.cpu_times() * 1e6
        cpu = cpu if cpu.size else np.zeros(1)
        return {"cycle": "core", "core_cpu_p50_us": float(np.percentile(cpu, 50)),
                "core_cpu_p99_us": float(np.percentile(cpu, 99)), "core_cpu_max_us": float(cpu.max()),
                "core_events_dropped": self.core.watchdogs.dropped}

    def outcome(self) -> str:
        """What became of the arm, in a few words (``hil`` prints it after a failure or
        a signal)."""
        if self.arming is not None:
            return f"arming failed: {self.arming}"
        return self.stop.outcome()


class _NoHold:
    """No interrupt handling of its own (a bridge armed outside the HIL runner): a
    signal raises where it lands, and the arming's transaction rolls back from there."""
    received = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _check(held) -> None:
    """A signal recorded while the arming holds them: stop at this step."""
    if held.received:
        raise KeyboardInterrupt(held.received)
