"""The exported SSP runs unchanged in libcosim (libcosimpy) and reproduces our runs."""
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver

from orchestrator import experiments
from orchestrator.cli import main
from orchestrator.cosim import load

SECONDS = 10.0
NS = 1_000_000  # libcosim's step, 1 ms in ns (its from_ssp_file needs it explicitly)


@pytest.fixture(scope="module")
def ex4_ssp(tmp_path_factory):
    path = tmp_path_factory.mktemp("ssp") / "EX4.ssp"
    assert main(["export-ssp", "EX4", str(path), "--group", "1"]) == 0
    return path


def test_the_archive_holds_the_graph_the_fmus_and_both_step_annotations(ex4_ssp):
    with zipfile.ZipFile(ex4_ssp) as z:
        names = set(z.namelist())
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
    components = {c.get("name"): c.get("source") for c in root.iter(f"{{{ns['ssd']}}}Component")}
    assert set(components) == set(load("EX4").instances)
    assert set(components.values()) <= names
    connections = list(root.iter(f"{{{ns['ssd']}}}Connection"))
    assert any(c.get("startElement") == "estimator" and c.get("endConnector") == "x_ref[1]" for c in connections)
    text = ET.tostring(root).decode()
    assert "FixedStepAlgorithm" in text and "FixedStepMaster" in text and 'baseStepSize="0.001"' in text


def test_libcosim_runs_the_exported_ex4_like_the_orchestrator(ex4_ssp):
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(str(ex4_ssp), step_size=NS)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    arms = ("arm_m", "arm_f")
    index = {a: execution.slave_index_from_instance_name(a) for a in arms}
    refs = {a: [next(v.reference for v in execution.slave_variables(i) if v.name.decode() == n)
                for n in ("x[1]", "x[2]")] for a, i in index.items()}
    x = {a: [] for a in arms}
    for _ in range(int(SECONDS * 1000)):
        execution.step()
        for a in arms:
            x[a].append(observer.last_real_values(index[a], refs[a]))
    ours = {alg: experiments.run(load("EX4").with_overrides({"scenario.stop_time": SECONDS, "subjects.group": 1,
                                                              "scenario.algorithm": alg}), progress=False)
            for alg in ("jacobi", "gauss-seidel")}
    for a in arms:
        theirs = np.array(x[a])
        # libcosim's fixed-step algorithm is Jacobi: step all, then transfer
        jacobi = np.max(np.linalg.norm(theirs - ours["jacobi"].trace[f"{a}.x"][1:], axis=1))
        gs = np.max(np.linalg.norm(theirs - ours["gauss-seidel"].trace[f"{a}.x"][1:], axis=1))
        print(f"{a}: libcosim vs our Jacobi {jacobi:.2e} m, vs our Gauss-Seidel {gs:.2e} m")
        assert jacobi <= 1e-9
        assert gs <= 1e-4
