"""Hardware in the loop: run a scenario whose arms have ``backend = "can"``, through the
engine's one run pipeline (``run_scenario``), so that its results carry the same
metadata, metrics and files as any run, plus the HIL report and events.

``plan`` splits the scenario with the engine's graph edits. For each CAN arm:

- the **wearer** is the instance that drives the arm FMU's inputs the bridge does not
  have (``u``, the human's force): a human wearing a real arm is part of the hardware.
  It leaves the co-simulation with its connections (``Scenario.without``); with
  ``--simulate`` it goes to the simulated exoskeleton, with the instances it watches
  (the target on the screen) and its prepared parameters (its subject's profile);
- the **controller** is the instance that drives the arm's ``tau``; its ``violation``
  output, if it has one, is wired to the bridge's supervisor.

Nothing else in the scenario changes. The run's observers arm the drives, stop the run
after a trip, stop every arm safely at the end, pace it in real time, inject the loop
faults, and keep the report (``metadata["hil"]``, ``events.json``) and the simulated
devices' logs (``device_log.json``). SIGINT and SIGTERM take the same safe stop
(``runtime.observers.Interrupts``), or the arming's roll-back; ``run`` then raises
``Interrupted``. A run that does not complete publishes its HIL files as a set of
their own, which replaces the results folder whole, as any run's results do.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from orchestrator.cosim import (CosimError, Observer, PortRef, RunResult, Scenario, ScenarioError, base_name, build,
                                fresh_folder, initial_inputs, prepare, run_scenario, write_json)

from .files import fmu_ports
from .protocol.config import BusConfig
from .protocol.transport import open_bus
from .runtime.bridge import CanArm
from .runtime.observers import Arming, Interrupts, SafeStop
from .core.arm import CorePacer
from .runtime.rt import Pacer, RealTime, switch_interval
from .runtime.safety import ArmingError
from .sim.devices import SimulatedArms
from .sim.faults import BRIDGE_SIDE, FaultPlan, FaultyBus, LoopStall

UDP_GROUP, UDP_PORT = "239.74.163", 43130  # out_of_process: arm i on group UDP_GROUP.(10 + i), port UDP_PORT + i
PHYSICS_STOP = (10, 60.0)  # the simulated physics' stop time: a x the run's + b s (stop cycles step it too)


@dataclass(frozen=True)
class HardwareArm:
    """One CAN arm of a plan."""
    name: str
    config: BusConfig
    wearer: str | None      # the instance that wears it (taken out of the co-simulation)
    controller: str | None  # the instance that drives its torque
    physics: Scenario       # the simulated exoskeleton's part: the arm as its FMU, the wearer, what it watches


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM during an armed HIL run, raised by ``run`` once every arm has
    made its safe stop and the HIL files are written; the message is one line."""

    def __init__(self, signal_name: str, message: str):
        super().__init__(message)
        self.signal_name = signal_name


@dataclass(frozen=True)
class HilPlan:
    """A scenario split for hardware in the loop (``plan``)."""
    scenario: Scenario      # the co-simulated part, with the bridges
    arms: tuple[HardwareArm, ...]


# ---------------------------------------------------------------------- the plan
def plan(scenario: Scenario) -> HilPlan:
    """The co-simulated part of `scenario` and its hardware arms (see the module doc).

    Raises
    ------
    ScenarioError
        No instance has ``backend = "can"``, or a wearer also drives something else.
    """
    names = [n for n, inst in scenario.instances.items() if isinstance(inst.options, BusConfig)]
    if not names:
        raise ScenarioError(scenario.source, "instances", "no instance has backend = \"can\"; run it with "
                            "`exo-cosim run`")
    arms = []
    for name in names:
        wearer = _wearer(scenario, name)
        arms.append(HardwareArm(name, scenario.instances[name].options, wearer, _controller(scenario, name),
                                _physics(scenario, name, wearer)))
    reduced = scenario
    for hw in arms:
        reduced = _bridged(reduced.without(hw.wearer) if hw.wearer else reduced, hw)
    return HilPlan(reduced, tuple(arms))


def _fmu_inputs(scenario: Scenario, name: str) -> list[str]:
    """The base names of the inputs of `name`'s FMU, in order."""
    ports = fmu_ports(scenario.instances[name].fmu).values()
    return list(dict.fromkeys(base_name(p.name) for p in ports if p.causality == "input"))


def _wearer(scenario: Scenario, arm: str) -> str | None:
    """The instance driving the arm FMU's inputs that the bridge does not have."""
    physical = set(_fmu_inputs(scenario, arm)) - set(CanArm.INPUTS)
    drivers = {a.instance for a, b in scenario.connections if b.instance == arm and base_name(b.port) in physical}
    if len(drivers) > 1:
        raise ScenarioError(scenario.source, "wiring.connections", f"{' and '.join(sorted(drivers))} all drive "
                            f"inputs of the CAN arm {arm} that are physics ({', '.join(sorted(physical))}); one "
                            "instance, the human wearing it, may")
    if not drivers:
        return None
    wearer = drivers.pop()
    for i, (a, b) in enumerate(scenario.connections):
        if a.instance == wearer and b.instance != arm:
            raise ScenarioError(scenario.source, f"wiring.connections[{i}]", f"{wearer} wears the CAN arm {arm} but "
                                f"also drives {b}; a human in the hardware can feed only its arm")
    return wearer


def _controller(scenario: Scenario, arm: str) -> str | None:
    """The one instance driving the arm's torque, if there is one."""
    drivers = {a.instance for a, b in scenario.connections if b.instance == arm and base_name(b.port) == "tau"}
    return drivers.pop() if len(drivers) == 1 else None


def _physics(scenario: Scenario, arm: str, wearer: str | None) -> Scenario:
    """The part of `scenario` the hardware replaces: the arm (as its FMU), its wearer and
    the instances the wearer watches, with the connections among them. The arm's
    inputs that nothing there drives (its torque: the drives do) are left open."""
    keep = {arm}
    if wearer:
        keep |= {wearer} | {a.instance for a, b in scenario.connections if b.instance == wearer}
    a, b = PHYSICS_STOP
    physics = scenario.with_backend(arm, "fmu").subsystem(keep, name=f"{scenario.name}-{arm}-hardware",
                                                          stop_time=scenario.stop_time * a + b)
    driven = {base_name(d.port) for _, d in physics.connections if d.instance == arm}
    return physics.with_open_inputs(arm, [p for p in _fmu_inputs(scenario, arm) if p not in driven])


def _bridged(scenario: Scenario, hw: HardwareArm) -> Scenario:
    """`scenario` with the bridge's own inputs accounted for: the controller's
    ``violation`` wired to it (else left open), and no open input the bridge lacks."""
    inst = scenario.instances[hw.name]
    kept = [p for p in inst.open_inputs if base_name(p) in CanArm.INPUTS]
    if kept != list(inst.open_inputs):
        scenario = scenario.with_overrides({("instances", hw.name, "open_inputs"): kept})
    target = PortRef(hw.name, "violation")
    if any(b == target for _, b in scenario.connections):
        return scenario
    ctrl = hw.controller
    flag = fmu_ports(scenario.instances[ctrl].fmu).get("violation") if ctrl else None
    if flag is not None and flag.causality == "output":
        return scenario.connect(f"{ctrl}.violation", str(target))
    return scenario.with_open_inputs(hw.name, ["violation"])


# ---------------------------------------------------------------------- runs
def run(scenario: Scenario, *, out_dir=None, simulate: bool = False, faults: dict[str, FaultPlan] | None = None,
        paced: bool = True, progress: bool = True, on_armed: Callable[[list[str]], None] | None = None,
        cycle: str = "auto") -> RunResult:
    """Arm the drives and run `scenario` against its CAN arms (the explicit arm step:
    ``dry_run`` leaves them disabled).

    Parameters
    ----------
    scenario : a scenario with at least one ``backend = "can"`` arm
    out_dir : where the results go (as for any run, plus events.json and, with
        `simulate`, device_log.json); after a failure from the arming on (Ctrl-C
        included) the HIL files alone are published there, replacing the folder whole
    simulate : answer each bus with a simulated exoskeleton (FMU physics)
    faults : arm instance -> faults to inject (by its simulated exoskeleton and bus)
    paced : pace at the scenario's step in real time (False: as fast as the bus answers)
    progress : show progress bars
    on_armed : called with the arms' names once every drive is enabled
    cycle : where the 1 kHz cycle runs: "core" (in C, ``hw_bridge/core``: the native
        loop steps the arms and the controllers' FMUs outside the interpreter), "python"
        (the Python cycle, ``runtime.cycle``), or "auto": the core where it can
        (``core_cycle``)

    Returns
    -------
    The engine's ``RunResult``; ``metadata["hil"]`` holds the HIL report (timing,
    scheduling, each bridge's events, latency and bus load, the simulated devices),
    ``files`` its ``events.json`` and ``device_log.json``.

    Raises
    ------
    Interrupted
        SIGINT or SIGTERM once the drives were being armed: after the safe stop (or the
        arming's roll-back), with the HIL files published (a KeyboardInterrupt; before
        arming, the signal's own, and nothing is published).
    ArmingError
        The arming failed and was rolled back (``CanArm.arm``): one line, naming the
        cause and what became of every arm's drives.
    CosimError
        A fault that does not fit the arm or the run (``check_faults``), or ``cycle =
        "core"`` where the core cannot run the cycle (the message says why).
    """
    hil = _planned(scenario, simulate)
    faults = check_faults(scenario, faults, simulate=simulate, hil=hil)
    in_core = core_cycle(hil, faults, cycle)
    prepared = prepare(scenario, progress=progress)
    deadline = min(hw.config.safety.deadline for hw in hil.arms)
    pacer = CorePacer(scenario.step_size, deadline=deadline, paced=paced, capacity=run_cycles(scenario) + STOP_MARGIN) \
        if in_core else Pacer(scenario.step_size, deadline=deadline, paced=paced)
    with Interrupts() as interrupts, switch_interval(), \
            _devices(hil, scenario, prepared, faults, simulate, in_core) as devices:
        bridges = _bridges(hil, pacer, faults)
        devices.watch(bridges)
        realtime = RealTime(paced, lock_memory=in_core)
        record = HilRecord(bridges, pacer, realtime, devices)
        # the bridge's side of the faults: the core injects its own (CanArm.inject)
        stalls = [] if in_core else [LoopStall(*faults[n].loop_stall, cycle=lambda: pacer.cycle)
                                     for n in bridges if faults[n].loop_stall]
        # Observers are called in this order, at the start and at the end. Interrupts comes
        # first: from the run's end on no signal interrupts the rest. Real time (its garbage
        # collection included) is set up before arming, so that the drives' first cycle
        # follows their enabling at once; the safe stop finishes before real time is left
        # and before the simulated devices stop.
        observers = [interrupts, record, SafeStop(bridges.values(), interrupts, in_core=in_core), realtime,
                     Arming(bridges.values(), on_armed, interrupts), devices, *stalls]
        try:
            result = run_scenario(hil.scenario, out_dir=out_dir, progress=progress, prepared=prepared,
                                  components=bridges, observers=observers, engine="native" if in_core else "python",
                                  label=f"HIL {scenario.name}")
        except BaseException as e:
            if out_dir is not None and record.ran:  # what happened, for a run that did not complete
                _publish(out_dir, observers)
            if record.ran and (isinstance(e, KeyboardInterrupt) or interrupts.received):
                raise _interrupted(interrupts.received or "SIGINT", bridges, out_dir) from e
            if isinstance(e, ArmingError):
                raise ArmingError(f"{_outcomes(bridges)}{_where(out_dir)}") from e
            raise
        finally:
            realtime.finished(None)  # the runner skips finished() when arming fails; a no-op otherwise
    if interrupts.ignored:  # a signal during the end of a complete run: the results are whole, and it still counts
        raise _interrupted(interrupts.ignored[0], bridges, out_dir)
    return result


STOP_MARGIN = 1000  # cycles the core's buffers keep beyond the run's: its safe stop's
CORE_INTERFACES = ("udp_multicast", "socketcan")  # the transports the core speaks (hw_bridge/core/transport.c)


def core_cycle(hil: HilPlan, faults: dict[str, FaultPlan], cycle: str = "auto") -> bool:
    """Whether the run's cycle runs in the core: `cycle` "core" or "python", or "auto":
    the core when it can.

    Raises
    ------
    CosimError
        An unknown `cycle`, or "core" where the core cannot run the cycle: it is not built,
        or a bus's interface is one it does not speak (it speaks udp_multicast and
        socketcan; python-can's other interfaces run the Python cycle).
    """
    if cycle not in ("auto", "core", "python"):
        raise CosimError(f"cycle: must be auto, core or python, got {cycle!r}")
    if cycle == "python":
        return False
    from .core import available
    why = None
    if not available():
        why = "the HIL core is not built (make fmus builds build/lib/libhilcore.so)"
    for hw in hil.arms:
        if why is None and hw.config.interface not in CORE_INTERFACES:
            why = (f"{hw.name}'s bus is {hw.config.interface}; the core speaks {' and '.join(CORE_INTERFACES)} "
                   "(--in-process puts the simulated exoskeleton on the virtual bus)")
    if why is not None and cycle == "core":
        raise CosimError(f"--cycle core: {why}")
    return why is None


def _interrupted(signal_name: str, bridges: dict[str, CanArm], out_dir) -> Interrupted:
    return Interrupted(signal_name, f"interrupted by {signal_name}: {_outcomes(bridges)}{_where(out_dir)}")


def _outcomes(bridges: dict[str, CanArm]) -> str:
    """What became of each arm (``CanArm.outcome``), on one line."""
    return "; ".join(f"{name}: {b.outcome()}" for name, b in bridges.items())


def _where(out_dir) -> str:
    return f"; events in {Path(out_dir) / 'events.json'}" if out_dir is not None else ""


def _publish(out_dir, observers) -> None:
    """The HIL files of a run that did not complete, published as a set of their own
    that replaces `out_dir` whole (the engine's ``fresh_folder``, as ``run_scenario``
    publishes a complete run): never beside an earlier run's results."""
    with fresh_folder(Path(out_dir)) as folder:
        for o in observers:
            for name, payload in o.files().items():
                write_json(folder / name, payload)


def dry_run(scenario: Scenario, *, simulate: bool = False, progress: bool = True) -> dict:
    """Configure and check every drive (the bridges' initialization), enable none, take
    no step.

    Returns
    -------
    ``{"dry_run": True, "armed": False, "bus_load": {arm: description}}``
    """
    hil = _planned(scenario, simulate)
    prepared = prepare(scenario, progress=progress)
    with switch_interval(), _devices(hil, scenario, prepared, {}, simulate):
        bridges = _bridges(hil, Pacer(scenario.step_size, paced=False), {})
        system = build(hil.scenario, prepared.parameters, bridges)
        try:
            initial_inputs(system)
        finally:
            system.terminate()
    return {"dry_run": True, "armed": False, "bus_load": {n: b.load.describe() for n, b in bridges.items()}}


def run_cycles(scenario: Scenario) -> int:
    """The number of run cycles (steps) of `scenario`: a fault's cycle is below it."""
    return int(round(scenario.stop_time / scenario.step_size))


def can_arms(scenario: Scenario) -> dict[str, BusConfig]:
    """The ``backend = "can"`` instances of `scenario` and their can tables."""
    return {n: inst.options for n, inst in scenario.instances.items() if isinstance(inst.options, BusConfig)}


def check_faults(scenario: Scenario, faults: dict[str, FaultPlan] | None, *, simulate: bool = True,
                 hil: HilPlan | None = None) -> dict[str, FaultPlan]:
    """Every CAN arm's faults (none for an arm not named), each checked against its arm
    and the run: the arm is a CAN arm, node ids are its drives', cycles are within
    the run, every value has its shape (``FaultPlan.check``), and the faults the
    simulated exoskeleton injects come with `simulate`.

    Raises
    ------
    CosimError
        ``faults[ARM]: ...``, naming the fault and the reason.
    """
    arms = can_arms(scenario) if hil is None else {hw.name: hw.config for hw in hil.arms}
    faults = dict(faults or {})
    for name, plan in faults.items():
        if name not in arms:
            raise CosimError(f"faults[{name}]: {name} is not a CAN arm of {scenario.name} "
                             f"(its CAN arms: {', '.join(arms)})")
        try:
            plan.check(node_ids=arms[name].node_ids, cycles=run_cycles(scenario))
        except ValueError as e:
            raise CosimError(f"faults[{name}]: {e}") from None
        device = [f for f in plan.given() if f not in BRIDGE_SIDE]
        if device and not simulate:
            raise CosimError(f"faults[{name}]: {', '.join(device)} are injected by the simulated exoskeleton: "
                             "they need --simulate")
    return {name: faults.get(name, FaultPlan()) for name in arms}


def out_of_process(scenario: Scenario) -> Scenario:
    """`scenario` with each CAN arm on the ``virtual`` interface (whose bus exists only
    within one process) moved to ``udp_multicast`` on a group and port of its own, so
    that its simulated exoskeleton runs in a process of its own (``SimulatedArms``), not
    in the bridge's interpreter, whose 1 kHz thread its threads would share the
    interpreter lock with. For a process in a private network namespace
    (``netns.enter``): udp_multicast is python-can's, loopback only there.

    Raises
    ------
    ScenarioError
        A virtual arm beside one on an interface that is no network (SocketCAN): no
        private namespace can hold both.
    """
    arms = can_arms(scenario)
    virtual = [n for n, c in arms.items() if c.interface == "virtual"]
    other = [n for n, c in arms.items() if c.interface not in ("virtual", "udp_multicast")]
    if virtual and other:
        raise ScenarioError(scenario.source, f"instances.{other[0]}.can.interface", f"{other[0]} is on "
                            f"{arms[other[0]].interface} beside the virtual bus of {virtual[0]}, which --simulate moves "
                            "to udp_multicast in a private network namespace; put both on one kind, or add --in-process")
    return scenario.with_overrides({key: value for i, name in enumerate(virtual) for key, value in (
        (f"instances.{name}.can.interface", "udp_multicast"),
        (f"instances.{name}.can.channel", f"{UDP_GROUP}.{10 + i}:{UDP_PORT + i}"))})


def _planned(scenario: Scenario, simulate: bool) -> HilPlan:
    """The plan, refused early for a bus that nothing can answer."""
    hil = plan(scenario)
    for hw in hil.arms:
        if hw.config.interface == "virtual" and not simulate:
            raise ScenarioError(scenario.source, f"instances.{hw.name}.can.interface", "a virtual bus exists only "
                                "within this process: nothing answers on it without --simulate")
    return hil


def _devices(hil: HilPlan, scenario: Scenario, prepared, faults, simulate: bool, core: bool = True) -> SimulatedArms:
    """The run's simulated exoskeletons (none without `simulate`), their cycle in the
    core with the bridge's (`core`)."""
    return SimulatedArms(hil.arms if simulate else (), scenario, prepared.parameters, faults, core=core)


def _bridges(hil: HilPlan, pacer: Pacer, faults: dict[str, FaultPlan]) -> dict[str, CanArm]:
    """One bridge per arm on the run's clock; with send errors injected, on a faulty bus
    (the SDO of its set-up and safe stop; the core's cycle fails its own sends, as the
    faulty bus does the Python cycle's)."""
    bridges = {}
    for hw in hil.arms:
        errors = faults.get(hw.name, FaultPlan()).send_errors
        bus = FaultyBus(open_bus(hw.config), *errors, cycle=lambda: pacer.cycle) if errors else None
        bridges[hw.name] = CanArm.for_instance(hil.scenario.instances[hw.name], hil.scenario, pacer=pacer, bus=bus)
        bridges[hw.name].inject(send_errors=errors, loop_stall=faults.get(hw.name, FaultPlan()).loop_stall)
    return bridges


class HilRecord(Observer):
    """The HIL report of a run: ``metadata["hil"]`` and ``events.json``. First among the
    observers: ``ran`` says that the run got as far as arming."""

    def __init__(self, bridges: dict[str, CanArm], pacer: Pacer, realtime: RealTime, devices: SimulatedArms):
        self.bridges, self.pacer, self.realtime, self.devices = bridges, pacer, realtime, devices
        self.ran = False

    def initialized(self, execution) -> None:
        self.ran = True

    def report(self) -> dict:
        return {"timing": self.pacer.report(), "scheduling": self.realtime.scheduling,
                "bridges": {n: b.report() for n, b in self.bridges.items()},
                "simulated_exoskeletons": self.devices.reports(),
                "events": [dict(e.as_dict(), arm=n) for n, b in self.bridges.items() for e in b.supervisor.events]}

    def metadata(self) -> dict:
        return {"hil": self.report(), "simulated": bool(self.devices.arms)}

    def files(self) -> dict[str, object]:
        return {"events.json": self.report()}


def tripped(report: dict) -> list[str]:
    """The arms of a HIL report (``metadata["hil"]``) that made a safe stop on a fault."""
    return [name for name, b in report["bridges"].items() if b["tripped"]]


def format_report(report: dict) -> str:
    """The console summary of a HIL report (``metadata["hil"]``)."""
    t = report["timing"]
    lines = [f"cycles {t['cycles']}, rate {t['rate_hz']:.1f} Hz, period jitter p50 {t['jitter_p50_ms']:.3f} ms, "
             f"p99 {t['jitter_p99_ms']:.3f} ms, max {t['jitter_max_ms']:.3f} ms, deadline misses "
             f"{t['deadline_misses']} ({report['scheduling']})"]
    for name, b in report["bridges"].items():
        where = (f", the core's CPU per cycle p50 {b['core_cpu_p50_us']:.1f} us, p99 {b['core_cpu_p99_us']:.1f} us"
                 if b.get("cycle") == "core" else ", the Python cycle")
        lines.append(f"{name}: bus load {b['bus_load']:.1%}, SYNC->TPDO latency p50 {b['latency_p50_ms']:.3f} ms, "
                     f"p99 {b['latency_p99_ms']:.3f} ms, max {b['latency_max_ms']:.3f} ms{where}")
        if b["tripped"]:
            tr = b["tripped"]
            line = f"{name}: SAFE STOP at cycle {tr['cycle']} ({tr['kind']}: {tr['detail']})"
            # a stop that never reached the drives (a dead bus) is said here, not only in events.json
            unconfirmed = [e["detail"] for e in b["events"] if e["kind"] == "stop_unconfirmed"]
            if unconfirmed:
                line += f"; NOT confirmed: {unconfirmed[0]}"
            lines.append(line)
    return "\n".join(lines)
