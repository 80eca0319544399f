"""Hardware in the loop: run a scenario whose arms have ``backend = "can"``.

For each CAN arm, the human wearing it is part of the hardware: the scenario's
``[arms.ROLE].human`` instance and its connections leave the co-simulation (its subject
profile goes to the simulated exoskeleton, if one is used), the arm's FMU parameters go
to the simulated exoskeleton too, and the controller's ``violation`` output is wired to
the bridge's supervisor. Nothing else in the scenario changes.

With ``simulate``, a simulated exoskeleton answers on each arm's bus: in this process
for the ``virtual`` interface, in a child process for any other (``udp_multicast``
in a private network namespace, in the end-to-end test).
"""
from __future__ import annotations

import copy
import gc
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import can
import numpy as np

from orchestrator import experiments, graph, master
from orchestrator.recorder import write_json
from orchestrator.scenario import Scenario, ScenarioError, parse

from . import safety
from .bridge import CanArm, open_bus
from .config import BusConfig, parse as parse_can
from .rt import Pacer, enable_realtime, leave_realtime
from .sim import FaultPlan, SimExoskeleton, physics_scenario

ROOT = Path(__file__).resolve().parent.parent


@dataclass
class HardwareArm:
    name: str
    config: BusConfig
    physics: dict       # the simulated exoskeleton's part of the scenario
    options: dict       # the raw can table (for a child process)


@dataclass
class HilResult:
    scenario: Scenario
    trace: master.Trace
    metrics: dict
    report: dict
    subjects: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    device_logs: dict = field(default_factory=dict)  # arm -> one row per SYNC from its simulated exoskeleton


def plan(scenario: Scenario, extra: dict) -> tuple[Scenario, list[HardwareArm]]:
    """The co-simulated part of `scenario` and its hardware arms (see the module doc)."""
    raw = copy.deepcopy(scenario.raw)
    hardware = []
    for name, inst in scenario.instances.items():
        if inst.backend != "can":
            continue
        where = f"instances.{name}.can"
        config = parse_can(inst.options, scenario.source, where)
        role = next((r for r, a in scenario.arms.items() if a["arm"] == name), None)
        arm = scenario.arms.get(role, {})
        human, controller = arm.get("human"), arm.get("controller")
        hardware.append(HardwareArm(name, config, physics_scenario(scenario, name, human, extra), dict(inst.options)))
        raw["instances"][name].pop("parameters", None)  # the hardware's own; the simulated exoskeleton uses them
        if human:
            others = [c for c in raw["wiring"]["connections"] if human in (c[0].split(".")[0], c[1].split(".")[0])
                      and name not in (c[0].split(".")[0], c[1].split(".")[0])
                      and c[1].split(".")[0] != human]
            if others:
                raise ScenarioError(scenario.source, f"arms.{role}.human", f"{human} wears the CAN arm {name} but "
                                    f"also drives {others[0][1]}; a human in the hardware can feed only its arm")
            del raw["instances"][human]
            raw["wiring"]["connections"] = [c for c in raw["wiring"]["connections"]
                                            if human not in (c[0].split(".")[0], c[1].split(".")[0])]
            del raw["arms"][role]["human"]
            raw.get("record", {}).get("signals", [])[:] = [
                s for s in raw.get("record", {}).get("signals", []) if s.split(".")[0] != human]
        if controller:
            raw["wiring"]["connections"].append([f"{controller}.violation", f"{name}.violation"])
    if not hardware:
        raise ScenarioError(scenario.source, "instances", "no instance has backend = \"can\"; run it with "
                            "`exo-cosim run`")
    raw.pop("subjects", None)  # assigned already: the profiles travel in `extra`
    return parse(raw, scenario.source), hardware


def run(scenario: Scenario, *, out_dir: Path | None = None, simulate: bool = False, arm: bool = False,
        faults: dict[str, FaultPlan] | None = None, paced: bool = True, progress: bool = True) -> HilResult:
    """Run `scenario` against its CAN arms.

    Parameters
    ----------
    simulate : answer each bus with a simulated exoskeleton (FMU physics)
    arm : enable the drives and run; without it the drives are configured, checked and
        left disabled (a dry run), and no step is taken
    faults : arm instance -> faults injected by its simulated exoskeleton and bus
    paced : pace at the scenario's step in real time (False: as fast as the bus answers)
    """
    faults = faults or {}
    sys.setswitchinterval(1e-4)  # the bus threads share this process: do not let the GIL starve them
    assignment, calibration, extra = experiments.subject_parameters(scenario, progress=progress)
    reduced, hardware = plan(scenario, extra)
    unknown = set(faults) - {hw.name for hw in hardware}
    if unknown:
        raise ScenarioError(scenario.source, "faults", f"{sorted(unknown)} are not CAN arms")
    pacer = Pacer(scenario.step_size, deadline=min(hw.config.safety.deadline for hw in hardware), paced=paced)
    sims, children, system = [], [], None
    stall = None
    sched = "unpaced" if not paced else None
    try:
        if simulate:
            for hw in hardware:
                plan_ = faults.get(hw.name, FaultPlan())
                if hw.config.interface == "virtual":
                    sims.append((hw.name, SimExoskeleton(hw.config, hw.physics, plan_).start()))
                else:
                    children.append((hw.name, _spawn_sim(hw, plan_, scenario)))
        system = graph.build(reduced, {k: v for k, v in extra.items() if k in reduced.instances})
        bridges = [c for c in system.components.values() if isinstance(c, CanArm)]
        for b in bridges:
            b.pacer = pacer
            plan_ = faults.get(b.name, FaultPlan())
            if plan_.send_errors:
                b.bus = FaultyBus(b.bus or open_bus(b.config), *plan_.send_errors,
                                  cycle=lambda b=b: b._k if b.armed else -1)
            if plan_.loop_stall:
                stall = plan_.loop_stall
        record = experiments.record_list(reduced)
        if not arm:
            return _dry_run(reduced, system, bridges)
        stopped = lambda: any(b.should_stop() for b in bridges)  # noqa: E731
        if stall is not None:
            stopped = _stalling(stopped, pacer, stall)
        sched = enable_realtime() if paced else sched
        gc.collect()
        gc.freeze()    # what exists now is never scanned again,
        gc.disable()   # and no collection pause lands inside the 1 kHz loop (they reached 100 ms here)
        try:
            trace = master.run(system, record, progress=progress, label=f"HIL {scenario.name}", engine="python",
                               on_start=lambda: [b.arm() for b in bridges], should_stop=stopped)
            for b in bridges:  # the run is complete: stop the arm at once, the same safe way as on a fault
                b.emergency_stop(safety.END, "the run is complete", fault=False)
        except KeyboardInterrupt:
            for b in bridges:
                if b.armed:
                    b.emergency_stop(safety.INTERRUPTED, "Ctrl-C")
            raise
        except Exception as e:
            for b in bridges:
                if b.armed:
                    b.emergency_stop(safety.EXCEPTION, f"{type(e).__name__}: {e}")
            raise
        finally:
            gc.enable()
            gc.unfreeze()
            if paced:
                leave_realtime()
            _save_events(out_dir, bridges, pacer, sched)
    finally:
        if system is not None:
            system.terminate()
        sim_reports = {name: s.report() for name, s in sims}
        device_logs = {name: s.log for name, s in sims}
        for _, s in sims:
            s.stop()
        sim_reports.update({name: _stop_child(child) for name, child in children})
        device_logs.update({name: sim_reports[name].pop("log", []) for name, _ in children})
        if out_dir is not None and device_logs:
            write_json(Path(out_dir) / "device_log.json", device_logs)
    report = _report(bridges, pacer, sched, sim_reports)
    result_metrics = experiments.compute_metrics(reduced, trace)
    meta = {"scenario": scenario.name, "source": str(scenario.source), "hil": report, "subjects": assignment,
            "calibration": calibration, "steps": trace.data.shape[0] - 1, "step_size": scenario.step_size,
            "order": trace.order, "simulated": simulate, "parameters": system.parameters}
    result = HilResult(reduced, trace, result_metrics, report, assignment, meta, device_logs)
    if out_dir is not None:
        experiments.save(result, Path(out_dir))
    return result


def _dry_run(reduced, system, bridges):
    """Configure and check every drive (initialization), enable none, take no step."""
    master.initial_inputs(system)
    report = {"dry_run": True, "bus_load": {b.name: b.load.describe() for b in bridges}, "armed": False}
    trace = master.Trace([], np.zeros((1, 0)), reduced.step_size, list(system.order), reduced.algorithm)
    return HilResult(reduced, trace, {}, report)


def _stalling(stopped, pacer: Pacer, stall):
    """Inject a loop overrun: after cycle `first`, the loop stalls `seconds` once per
    cycle for `cycles` cycles (a slow computation in the loop)."""
    first, cycles, seconds = stall

    def check():
        if first <= pacer.cycle < first + cycles:
            time.sleep(seconds)
        return stopped()
    return check


def _report(bridges, pacer, sched, sims) -> dict:
    return {"timing": pacer.report(), "scheduling": sched, "bridges": {b.name: b.report() for b in bridges},
            "simulated_exoskeletons": sims,
            "events": [dict(e.as_dict(), arm=b.name) for b in bridges for e in b.supervisor.events]}


def _save_events(out_dir, bridges, pacer, sched) -> None:
    """events.json first, so that a run that ends in an exception still leaves it."""
    if out_dir is not None:
        write_json(Path(out_dir) / "events.json", _report(bridges, pacer, sched, {}))


def format_report(report: dict) -> str:
    t = report["timing"]
    lines = [f"cycles {t['cycles']}, rate {t['rate_hz']:.1f} Hz, period jitter p50 {t['jitter_p50_ms']:.3f} ms, "
             f"p99 {t['jitter_p99_ms']:.3f} ms, max {t['jitter_max_ms']:.3f} ms, deadline misses "
             f"{t['deadline_misses']} ({report['scheduling']})"]
    for name, b in report["bridges"].items():
        lines.append(f"{name}: bus load {b['bus_load']:.1%}, SYNC->TPDO latency p50 {b['latency_p50_ms']:.3f} ms, "
                     f"p99 {b['latency_p99_ms']:.3f} ms, max {b['latency_max_ms']:.3f} ms")
        if b["tripped"]:
            tr = b["tripped"]
            lines.append(f"{name}: SAFE STOP at cycle {tr['cycle']} ({tr['kind']}: {tr['detail']})")
    return "\n".join(lines)


# ---------------------------------------------------------------- injected bus faults
class FaultyBus(can.BusABC):
    """The bridge's bus with send errors: every send in run cycles [first, first + cycles)
    raises ``can.CanOperationError``; `cycle` tells the bridge's current run cycle."""

    def __init__(self, inner: can.BusABC, first: int, cycles: int, cycle):
        self.inner, self.first, self.cycles, self.cycle = inner, first, cycles, cycle
        self.failed = 0
        super().__init__(channel=getattr(inner, "channel_info", "faulty"))

    def send(self, msg: can.Message, timeout=None) -> None:
        if self.first <= self.cycle() < self.first + self.cycles:
            self.failed += 1
            raise can.CanOperationError(f"injected send error in cycle {self.cycle()}")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


# ---------------------------------------------------------------- simulated exoskeleton in a child process
def _spawn_sim(hw: HardwareArm, faults: FaultPlan, scenario: Scenario):
    spec = {"can": hw.options, "source": str(scenario.source), "where": f"instances.{hw.name}.can",
            "physics": hw.physics, "faults": {k: v for k, v in asdict(faults).items()
                                              if k not in ("send_errors", "loop_stall")}}
    tmp = Path(tempfile.mkdtemp(prefix=f"simexo-{hw.name}-"))
    spec_path = tmp / "spec.json"
    spec_path.write_text(json.dumps(spec))
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    output = spec_path.with_suffix(".log")
    with open(output, "w") as sink:  # a file, not a pipe: a full pipe would block the device mid-run
        proc = subprocess.Popen([sys.executable, "-m", "hw_bridge.sim", str(spec_path)], stdout=sink,
                                stderr=subprocess.STDOUT, text=True, env=env)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if "ready" in output.read_text().split():
            return proc, spec_path
        time.sleep(0.05)
    proc.kill()
    raise RuntimeError(f"the simulated exoskeleton for {hw.name} did not start: {output.read_text()[-2000:]}")


def _stop_child(child) -> dict:
    proc, spec_path = child
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        return {"error": "did not stop"}
    report = spec_path.with_suffix(".report.json")
    if report.exists():
        return json.loads(report.read_text())
    return {"error": spec_path.with_suffix(".log").read_text()[-2000:]}
