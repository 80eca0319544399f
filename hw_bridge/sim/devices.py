"""The simulated exoskeletons of one HIL run, one per CAN arm: in this process for the
``virtual`` interface (its buses exist only within one process), in a child process
for any other (``process``). They answer from before the bridges initialize until the
run's end; as an observer of the engine's runner they stop once the arms have stopped
safely, and give the run their reports and logs (``device_log.json``). A child that ends
during the run trips its arm's supervisor in the next cycle (``SIMULATOR_EXITED``, naming
it), before the silent bus would trip a frame watchdog."""
from __future__ import annotations

from orchestrator.cosim import Observer

from ..runtime.safety import SIMULATOR_EXITED
from .exoskeleton import SimExoskeleton
from .faults import FaultPlan
from .process import ChildExoskeleton, child_spec


class SimulatedArms(Observer):
    """Start with ``with SimulatedArms(...) as devices``; stopped at the run's end or on
    leaving the block, whichever comes first.

    Parameters
    ----------
    arms : the plan's hardware arms (``hil.HardwareArm``), each with its physics
    scenario : the scenario the plan came from (its instances and file)
    parameters : the run's prepared parameters (``Preparation.parameters``)
    faults : arm name -> what its simulated exoskeleton injects
    core : a device in a process of its own serves its run cycle in the HIL core
        (``core.device``) when it can; False: in Python
    """

    def __init__(self, arms=(), scenario=None, parameters: dict | None = None,
                 faults: dict[str, FaultPlan] | None = None, *, core: bool = True):
        self.arms, self.scenario, self.core = list(arms), scenario, core
        self.parameters, self.faults = parameters or {}, faults or {}
        self.devices: dict = {}
        self.final: dict[str, dict] = {}
        self.bridges: dict = {}  # arm name -> its bridge (``CanArm``), whose supervisor a child's exit trips

    def __enter__(self) -> "SimulatedArms":
        try:
            for hw in self.arms:
                plan = self.faults.get(hw.name, FaultPlan())
                params = {n: p for n, p in self.parameters.items() if n in hw.physics.instances}
                if hw.config.interface == "virtual":
                    self.devices[hw.name] = SimExoskeleton(hw.config, hw.name, hw.physics, params, plan).start()
                else:
                    self.devices[hw.name] = ChildExoskeleton(hw.name, child_spec(
                        hw.name, self.scenario.instances[hw.name], self.scenario.source, hw.physics, params, plan, core=self.core))
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self) -> None:
        """Stop every device (again: a no-op) and keep its final report."""
        for name, device in self.devices.items():
            self.final[name] = device.stop()

    def step_complete(self, step: int, time: float) -> None:
        """Trip the arm of a child that has ended, from the next cycle (`step`) on (an arm
        whose cycle runs in the core: the core watches the child itself, ``watch``)."""
        for name, device in self.devices.items():
            if self.bridges[name].core is not None:
                continue
            if isinstance(device, ChildExoskeleton) and (gone := device.exited()):
                supervisor = self.bridges[name].supervisor
                if not any(e.kind == SIMULATOR_EXITED for e in supervisor.events):
                    supervisor.trip(step, SIMULATOR_EXITED, gone)

    def watch(self, bridges: dict) -> None:
        """The bridges of the run, each given its child's process to watch."""
        self.bridges = bridges
        for name, device in self.devices.items():
            if isinstance(device, ChildExoskeleton):
                bridges[name].watch_process(device.pid, device.exited)

    def finished(self, error) -> None:
        self.stop()

    def reports(self) -> dict[str, dict]:
        """Each device's report without its log."""
        return {name: {k: v for k, v in r.items() if k != "log"} for name, r in self.final.items()}

    def files(self) -> dict[str, object]:
        if not self.final:
            return {}
        return {"device_log.json": {name: r.get("log", []) for name, r in self.final.items()}}
