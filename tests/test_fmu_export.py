"""A whole scenario as one FMU (exo-cosim export-fmu): valid, safe under misuse, and the
same run as the orchestrator's under fmpy, libcosim and ecos, bit for bit."""
from __future__ import annotations

import os
import re
import subprocess
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from conftest import ROOT
from orchestrator import experiments
from orchestrator.cli import main
from orchestrator.cosim import graph, load, master
from orchestrator.cosim.fmu_export import export, fmi_headers

SECONDS = 10.0
ARMS = ("arm_m", "arm_f")
SAN_CFLAGS = ["-std=c99", "-D_POSIX_C_SOURCE=200809L", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-O1", "-g",
              "-fno-omit-frame-pointer", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]


@pytest.fixture(scope="module")
def ex4_fmu(tmp_path_factory):
    path = tmp_path_factory.mktemp("fmu") / "EX4_scenario.fmu"
    assert main(["export-fmu", "EX4", str(path), "--group", "1"]) == 0
    return path


@pytest.fixture(scope="module")
def ours():
    scenario = load("EX4").with_overrides({"scenario.stop_time": SECONDS, "subjects.group": 1})
    return experiments.run(scenario, progress=False).trace


def arm_columns(result, prefix=""):
    return {a: np.stack([result[f"{prefix}{a}.x[1]"], result[f"{prefix}{a}.x[2]"]], axis=1) for a in ARMS}


def test_fmpy_validation_finds_no_problems(ex4_fmu):
    assert validate_fmu(str(ex4_fmu)) == []


def test_the_ports_are_the_scenarios(ex4_fmu):
    md = read_model_description(str(ex4_fmu))
    by = {c: [v.name for v in md.modelVariables if v.causality == c] for c in ("parameter", "input", "output")}
    assert "step_size" in by["parameter"] and "ctrl_m.r" in by["parameter"]
    assert by["input"] == []  # EX4 leaves no input open
    assert {"arm_m.x[1]", "arm_f.x[2]", "target.t[1]"} <= set(by["output"])
    assert md.coSimulation.canGetAndSetFMUstate is False
    with zipfile.ZipFile(ex4_fmu) as z:  # the inner FMUs, unpacked, in resources/
        names = set(z.namelist())
    assert {"resources/exo_arm/binaries/linux64/exo_arm.so", "resources/target/resources/target_table.csv",
            "sources/system_fmu.c", "sources/stepper.c"} <= names


def test_fmpy_runs_it_like_the_orchestrator(ex4_fmu, ours):
    res = simulate_fmu(str(ex4_fmu), stop_time=SECONDS, step_size=1e-3, output_interval=1e-3,
                       output=[f"{a}.x[{i}]" for a in ARMS for i in (1, 2)])
    theirs, mine = arm_columns(res), {a: ours[f"{a}.x"] for a in ARMS}
    for a in ARMS:
        assert theirs[a].shape == mine[a].shape
        np.testing.assert_array_equal(theirs[a], mine[a])
    assert np.ptp(mine["arm_m"]) > 1e-2


def test_libcosim_runs_it_like_the_orchestrator(ex4_fmu, ours):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    vr = {v.name: v.valueReference for v in read_model_description(str(ex4_fmu)).modelVariables}
    execution = CosimExecution.from_step_size(step_size=1_000_000)
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(ex4_fmu), instance_name="ex4"))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    refs = {a: [vr[f"{a}.x[1]"], vr[f"{a}.x[2]"]] for a in ARMS}
    rows = {a: [] for a in ARMS}
    for _ in range(int(SECONDS * 1000)):
        assert execution.step()
        for a in ARMS:
            rows[a].append(observer.last_real_values(index, refs[a]))
    for a in ARMS:
        np.testing.assert_array_equal(np.array(rows[a]), ours[f"{a}.x"][1:])


def test_ecos_runs_it_like_the_orchestrator(ex4_fmu, ours):
    try:
        from ecospy import EcosSimulation, EcosSimulationStructure
    except OSError as e:
        pytest.skip(f"ecospy cannot load its library: {e}")
    structure = EcosSimulationStructure()
    structure.add_model("ex4", str(ex4_fmu))
    sim = EcosSimulation(structure=structure, step_size=1e-3)
    try:
        sim.init()
        rows = {a: [] for a in ARMS}
        for _ in range(int(SECONDS * 1000)):
            sim.step(1)
            for a in ARMS:
                rows[a].append([sim.get_real(f"ex4::{a}.x[1]"), sim.get_real(f"ex4::{a}.x[2]")])
        # ecos adds up its time (9.99999999999...): the FMU takes it as the grid
        assert abs(sim.get_time() - SECONDS) < 1e-9
    finally:
        sim.terminate()
        sim.free()
    for a in ARMS:
        np.testing.assert_array_equal(np.array(rows[a]), ours[f"{a}.x"][1:])


# Measured: at 1.5 ms steps the master arm stays within 4.4e-7 m of the 1 ms run over
# 0.3 s (the FMUs then exchange every 1.5 ms, not every 1 ms); the bound is 10x that.
PARTIAL_STEP_BOUND = 5e-6


def test_steps_that_are_not_the_macro_step(ex4_fmu, ours):
    md = read_model_description(str(ex4_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(ex4_fmu))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="ex4")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        rows = []
        for k in range(200):
            fmu.doStep(k * 1.5e-3, 1.5e-3)
            if k % 2 == 1:  # on the 1 ms grid: 3 ms, 6 ms, ...
                rows.append(fmu.getReal([vr["arm_m.x[1]"], vr["arm_m.x[2]"]]))
    finally:
        fmu.terminate()
        fmu.freeInstance()
    grid = ours["arm_m.x"][3:301:3]
    deviation = np.abs(np.array(rows) - grid).max()
    print(f"1.5 ms steps against the 1 ms run: {deviation:.2e} m")
    assert 0 < deviation <= PARTIAL_STEP_BOUND


def test_misuse_under_sanitizers(ex4_fmu, tmp_path):
    """tests/c/fmi_misuse.c against the scenario FMU's own sources, under ASan and UBSan."""
    folder = tmp_path / "unzipped"
    with zipfile.ZipFile(ex4_fmu) as z:
        z.extractall(folder)
    binary = tmp_path / "misuse"
    cmd = [os.environ.get("CC", "cc"), *SAN_CFLAGS, f"-I{fmi_headers()}", f"-I{folder / 'sources'}",
           f'-DSYS_DEFAULT_RESOURCES="{folder / "resources"}"', "-o", str(binary),
           str(ROOT / "tests" / "c" / "fmi_misuse.c"), str(folder / "sources" / "system_glue.c"),
           str(folder / "sources" / "system_fmu.c"), "-ldl", "-lm"]
    build = subprocess.run(cmd, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr[-4000:]
    cases = ["step_size=0", "step_size=-0.001", "ctrl_m.r=0.08@r_safe", "arm_m.joint[1].q0=5@q0",
             "human_m.visual_delay=0.1234@visual_delay"]
    proc = subprocess.run([str(binary), *cases], capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert "Sanitizer" not in out, out[-4000:]
    summary = re.search(r"(\d+) passed, (\d+) failed", proc.stdout)
    assert summary, out[-4000:]
    # the driver's one check that a step of 1.5 internal steps is refused predates
    # canHandleVariableCommunicationStepSize being honoured (issue 17)
    failures = [line for line in proc.stdout.splitlines()
                if line.startswith("not ok") and "is not a multiple of" not in line]
    assert not failures, "\n".join(failures) + "\n" + out[-4000:]
    assert int(summary.group(1)) >= 2 * len(cases) + 20


# ---------------------------------------------------------------------- initialization
def assert_bits_equal(theirs, ours, label):
    theirs, ours = np.ascontiguousarray(theirs, dtype=np.float64), np.ascontiguousarray(ours, dtype=np.float64)
    assert theirs.shape == ours.shape, label
    bad = np.flatnonzero(theirs.view(np.uint64) != ours.view(np.uint64))
    assert bad.size == 0, f"{label}: first difference at row {bad[0]}: {theirs[bad[0]]!r} != {ours[bad[0]]!r}"


def read_results(path):
    with open(path) as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)  # %.17g: every double read back exactly
    return {c: data[:, i] for i, c in enumerate(header)}


# The arm's accelerations and its applied torque are outputs of arm_f that depend directly
# on its torque input, which ctrl_f computes from arm_m's xdd, which depends directly on
# ctrl_m's torque, later in the order: with the target on from t = 0 (no fade-in) the master
# arm starts off its target, and the initial propagation reaches a fixed point in the third
# pass. The scenario FMU used to make two (arm_f.qdd[2] 0 instead of 3.028 at t = 0).
EX3_T0 = ["--set", "instances.target.parameters.fade_in=0",
          "--set", 'record.signals=["arm_f.qdd", "arm_f.xdd", "arm_f.tau_applied"]']


def test_ex3_without_fade_in_is_the_runs_from_t0_to_the_end(tmp_path):
    fmu = tmp_path / "EX3.fmu"
    assert main(["export-fmu", "EX3", str(fmu), *EX3_T0]) == 0
    assert main(["run", "EX3", *EX3_T0, "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    ours = read_results(tmp_path / "run" / "results.csv")
    labels = [c for c in ours if c != "time"]
    theirs = simulate_fmu(str(fmu), stop_time=float(ours["time"][-1]), step_size=1e-3, output_interval=1e-3,
                          output=labels)
    for label in ("arm_f.qdd[2]", "arm_f.xdd[1]", "arm_f.tau_applied[1]"):
        assert ours[label][0] != 0 and theirs[label][0] == ours[label][0], label
    for label in labels:
        assert_bits_equal(theirs[label], ours[label], label)


def test_a_jacobi_scenario_is_the_runs_bit_for_bit(tmp_path):
    """The scenario FMU steps with the scenario's algorithm: EX4 under Jacobi (every
    export above is Gauss-Seidel, where a Jacobi scenario exported as Gauss-Seidel would
    pass) against the orchestrator's run of the same scenario."""
    jacobi = ["--set", "scenario.algorithm=jacobi", "--set", "scenario.stop_time=1.0", "--group", "1"]
    fmu = tmp_path / "EX4_jacobi.fmu"
    assert main(["export-fmu", "EX4", str(fmu), *jacobi]) == 0
    assert main(["run", "EX4", *jacobi, "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    ours = read_results(tmp_path / "run" / "results.csv")
    labels = [c for c in ours if c != "time"]
    theirs = simulate_fmu(str(fmu), stop_time=float(ours["time"][-1]), step_size=1e-3, output_interval=1e-3,
                          output=labels)
    for label in labels:
        assert_bits_equal(theirs[label], ours[label], label)


def ex3_with_open_inputs(values: dict[str, list[float]], seconds: float):
    """EX3 without its target: the master's controller and both humans read the target's
    signals from the system's inputs instead (given as the open inputs' values)."""
    ex3 = load("EX3")
    sc = ex3.subsystem([n for n in ex3.instances if n != "target"], name="EX3_open", stop_time=seconds)
    sc = sc.with_open_inputs("ctrl_m", ["x_ref", "xd_ref", "xdd_ref"])
    for human in ("human_m", "human_f"):
        sc = sc.with_open_inputs(human, ["t", "td", "tdd"])
    names = {"x_ref": "t", "xd_ref": "td", "xdd_ref": "tdd"}
    return sc.with_overrides({**{f"instances.ctrl_m.parameters.{k}": v for k, v in values.items()},
                              **{f"instances.{h}.parameters.{names[k]}": v for h in ("human_m", "human_f")
                                 for k, v in values.items()}})


OPEN_OUTPUTS = ["arm_f.qdd", "arm_f.xdd", "arm_f.tau_applied", "arm_m.xdd", "arm_m.x", "arm_f.x", "ctrl_m.tau",
                "ctrl_f.tau", "human_m.u"]
START = {"x_ref": [0.17, 0.37], "xd_ref": [0.01, -0.02], "xdd_ref": [0.1, 0.05]}  # off the arm's start (0.15, 0.4)


@pytest.fixture(scope="module")
def open_fmu(tmp_path_factory):
    path = tmp_path_factory.mktemp("fmu") / "EX3_open.fmu"
    export(ex3_with_open_inputs(START, 1.0), path, outputs=OPEN_OUTPUTS)
    return path


class Slave:
    """The scenario FMU under fmpy's FMI calls, inputs set in initialization mode."""

    def __init__(self, path, folder):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.inputs = [v for v in self.md.modelVariables if v.causality == "input"]
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.unzipped = extract(str(path), unzipdir=str(folder / path.stem))

    def run(self, inputs: dict[str, float], steps: int, h: float = 1e-3) -> np.ndarray:
        """Outputs after initialization and after each step: (steps + 1) x outputs."""
        fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipped,
                        modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="open")
        fmu.instantiate()
        try:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            for name, value in inputs.items():
                fmu.setReal([self.vr[name]], [value])
            fmu.exitInitializationMode()
            refs = [self.vr[o] for o in self.outputs]
            rows = [fmu.getReal(refs)]
            for k in range(steps):
                fmu.doStep(k * h, h)
                rows.append(fmu.getReal(refs))
            return np.array(rows)
        finally:
            fmu.terminate()
            fmu.freeInstance()


def test_open_inputs_set_in_initialization_mode_give_the_runs_trace(open_fmu, tmp_path):
    """Inputs other than their start values, set inside initialization mode, propagate
    through the loop as the orchestrator's run with those values does."""
    values = {"x_ref": [0.14, 0.41], "xd_ref": [-0.02, 0.01], "xdd_ref": [-0.05, 0.2]}
    sc = ex3_with_open_inputs(values, 0.3)
    system = graph.build(sc, {})
    try:
        ours = master.run(system, OPEN_OUTPUTS)
    finally:
        system.terminate()
    slave = Slave(open_fmu, tmp_path)
    names = {"x_ref": "t", "xd_ref": "td", "xdd_ref": "tdd"}
    inputs = {f"ctrl_m.{k}[{i + 1}]": x for k, v in values.items() for i, x in enumerate(v)}
    inputs.update({f"{h}.{names[k]}[{i + 1}]": x for h in ("human_m", "human_f") for k, v in values.items()
                   for i, x in enumerate(v)})
    assert set(inputs) == {v.name for v in slave.inputs}
    theirs = slave.run(inputs, 300)
    assert ours["arm_f.qdd[2]"][0] != 0
    for j, label in enumerate(slave.outputs):
        assert_bits_equal(theirs[:, j], ours[label], label)


def test_an_input_set_between_steps_reaches_the_outputs_at_once(open_fmu, tmp_path):
    """After a step, an input set without a step moves at once the outputs it feeds
    through (the master's torque), and only outputs that declare it a dependency
    (ModelStructure/Outputs); the step's outputs went unchanged when it did not reach them."""
    slave = Slave(open_fmu, tmp_path)
    declared = {u.variable.name: {d.name for d in (u.dependencies or [])} for u in slave.md.outputs}
    name = "ctrl_m.x_ref[1]"
    fmu = FMU2Slave(guid=slave.md.guid, unzipDirectory=slave.unzipped,
                    modelIdentifier=slave.md.coSimulation.modelIdentifier, instanceName="between")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        for k in range(50):
            fmu.doStep(k * 1e-3, 1e-3)
        refs = [slave.vr[o] for o in slave.outputs]
        before, start = np.array(fmu.getReal(refs)), fmu.getReal([slave.vr[name]])[0]
        fmu.setReal([slave.vr[name]], [start + 0.01])
        moved = np.array(fmu.getReal(refs))
    finally:
        fmu.terminate()
        fmu.freeInstance()
    changed = {o for o, a, b in zip(slave.outputs, before, moved) if a != b}
    feedthrough = {o for o in slave.outputs if name in declared[o]}
    assert changed and changed <= feedthrough, (changed, feedthrough)
    assert {"ctrl_m.tau[1]", "ctrl_m.tau[2]"} <= changed


def test_the_declared_initial_dependencies_hold_every_input_that_moves_an_output(open_fmu, tmp_path):
    """Each input moved alone inside initialization mode: every output it moves at t = 0
    must list it among its InitialUnknowns dependencies. On EX3 with open inputs the
    master's reference reaches the follower's accelerations in the third pass; on paper
    B's scenario, the shipped one with open inputs, the left hand's intention."""
    proposed = tmp_path / "proposed.fmu"
    assert main(["export-fmu", str(ROOT / "scenarios" / "paperB" / "proposed.toml"), str(proposed)]) == 0
    moved_somewhere = {}
    for path in (open_fmu, proposed):
        slave = Slave(path, tmp_path)
        declared = {u.variable.name: {d.name for d in (u.dependencies or [])} for u in slave.md.initialUnknowns}
        base = slave.run({}, 0)[0]
        for v in slave.inputs:
            moved = slave.run({v.name: float(v.start) + 0.01}, 0)[0]
            changed = {o for o, a, b in zip(slave.outputs, base, moved) if a != b}
            undeclared = sorted(o for o in changed if v.name not in declared[o])
            assert not undeclared, f"{path.name}: {v.name} moves {undeclared} at t = 0, undeclared"
            moved_somewhere[(path.name, v.name)] = changed
    assert {"arm_f.qdd[1]", "arm_f.tau_applied[2]"} <= moved_somewhere[(open_fmu.name, "ctrl_m.x_ref[1]")]
    assert moved_somewhere[("proposed.fmu", "human_left.t[1]")] == {"human_left.intention[1]"}
