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
from orchestrator.cosim import load
from orchestrator.cosim.fmu_export import fmi_headers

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
