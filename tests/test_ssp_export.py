"""The exported SSP is valid SSP 1.0, puts each annotation where its tool reads it, and
runs unchanged in libcosim (libcosimpy) and ecos (ecospy), reproducing our runs; fmpy's
SSP reader finds the parameter values and they arrive in the FMUs.

OMSimulator is not run here: its PyPI package (OMSimulator 3.0 and 2.1) downloads its
binaries from build.openmodelica.org while it installs, which this machine cannot
reach. What it reads (ssd:System/ssd:Annotations for the system type, the step) is
checked on the SSD instead."""
import os
import shutil
import xml.etree.ElementTree as ET
import zipfile

import fmpy
import numpy as np
import pytest
from conftest import fmu_path
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from lxml import etree

from orchestrator import experiments
from orchestrator.cli import main
from orchestrator.cosim import graph, load, master
from orchestrator.cosim.execution import prepare
from orchestrator.cosim.ssp import PARAMETER_SET

SECONDS = 10.0
NS = 1_000_000  # libcosim's step, 1 ms in ns (its from_ssp_file needs it explicitly)
NS_MAP = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
          "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
          "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
          "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"}
SSP_SCHEMA = os.path.join(os.path.dirname(fmpy.__file__), "ssp", "schema", "SystemStructureDescription.xsd")
ARMS = ("arm_m", "arm_f")


@pytest.fixture(scope="module")
def ex4_ssp(tmp_path_factory):
    path = tmp_path_factory.mktemp("ssp") / "EX4.ssp"
    assert main(["export-ssp", "EX4", str(path), "--group", "1"]) == 0
    return path


@pytest.fixture(scope="module")
def ssd(ex4_ssp):
    with zipfile.ZipFile(ex4_ssp) as z:
        return etree.fromstring(z.read("SystemStructure.ssd"))


@pytest.fixture(scope="module")
def ours():
    scenario = load("EX4").with_overrides({"scenario.stop_time": SECONDS, "subjects.group": 1})
    return {alg: experiments.run(scenario.with_overrides({"scenario.algorithm": alg}), progress=False)
            for alg in ("jacobi", "gauss-seidel")}


def test_the_ssd_is_valid_ssp_1_0(ssd):
    schema = etree.XMLSchema(file=SSP_SCHEMA)
    assert schema.validate(ssd), "\n".join(str(e) for e in schema.error_log)


def test_the_archive_holds_the_graph_and_the_fmus(ex4_ssp, ssd):
    with zipfile.ZipFile(ex4_ssp) as z:
        names = set(z.namelist())
    components = {c.get("name"): c.get("source") for c in ssd.iterfind(".//ssd:Component", NS_MAP)}
    assert set(components) == set(load("EX4").instances)
    assert set(components.values()) <= names
    connections = list(ssd.iterfind(".//ssd:Connection", NS_MAP))
    assert any(c.get("startElement") == "estimator" and c.get("endConnector") == "x_ref[1]" for c in connections)


def test_each_annotation_is_where_its_tool_reads_it(ssd):
    system = ssd.find("ssd:System", NS_MAP)
    assert system.get("name") != ssd.get("name")  # signals read EX4.root.arm_m.x[1]
    # OMSimulator: the system's type and step from ssd:System/ssd:Annotations
    master_ = system.findall("ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/oms:Annotations/"
                             "oms:SimulationInformation/oms:FixedStepMaster", NS_MAP)
    assert len(master_) == 1 and master_[0].get("stepSize") == "0.001"
    # libcosim: its algorithm from ssd:DefaultExperiment/ssd:Annotations (cosim/ssp/ssp_parser.cpp)
    algorithm = ssd.findall("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation[@type='com.opensimulationplatform']/"
                            "osp:Algorithm/osp:FixedStepAlgorithm", NS_MAP)
    assert len(algorithm) == 1 and algorithm[0].get("baseStepSize") == "0.001"
    assert len(ssd.findall(".//oms:FixedStepMaster", NS_MAP)) == 1  # and nowhere else


def expected_values():
    """What the SSD should bind per instance: the parameters and the propagated initial inputs."""
    scenario = load("EX4").with_overrides({"subjects.group": 1})
    system = graph.build(scenario, prepare(scenario).parameters)
    try:
        values = {name: dict(p) for name, p in system.parameters.items()}
        for (d, i), v in master.initial_inputs(system).items():
            values[d][i] = v
    finally:
        system.terminate()
    return values


def _number(text) -> float:
    return {"true": 1.0, "false": 0.0}.get(text, None) if text in ("true", "false") else float(text)


def test_fmpy_reads_the_parameter_values_and_they_arrive_in_the_fmus(ex4_ssp):
    from fmpy.ssp.simulation import free_fmu, get_value, instantiate_fmu
    from fmpy.ssp.ssd import read_ssd
    ssp = read_ssd(str(ex4_ssp))  # validates against the schema too
    unzipdir = fmpy.extract(str(ex4_ssp))
    expected = expected_values()
    checked = 0
    for component in ssp.system.elements:
        [binding] = component.parameterBindings
        [parameter_set] = binding.parameterValues
        read = {p.name: p.value for p in parameter_set.parameters}
        assert set(read) == set(expected[component.name])
        for name, value in expected[component.name].items():
            assert _number(read[name]) == float(value), (component.name, name)
        for p in parameter_set.parameters:  # fmpy applies them by the component's path
            p.name = f"{component.name}.{p.name}"
        instantiate_fmu(component, unzipdir, 0.0, SECONDS, parameter_set)
        try:
            for name, value in expected[component.name].items():
                assert float(get_value(component, name)) == float(value), (component.name, name)
                checked += 1
        finally:
            free_fmu(component)
    assert checked > 50


def test_libcosim_runs_the_exported_ex4_like_the_orchestrator(ex4_ssp, ours):
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(str(ex4_ssp), step_size=NS)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    index = {a: execution.slave_index_from_instance_name(a) for a in ARMS}
    refs = {a: [next(v.reference for v in execution.slave_variables(i) if v.name.decode() == n)
                for n in ("x[1]", "x[2]")] for a, i in index.items()}
    x = {a: [] for a in ARMS}
    for _ in range(int(SECONDS * 1000)):
        execution.step()
        for a in ARMS:
            x[a].append(observer.last_real_values(index[a], refs[a]))
    for a in ARMS:
        theirs = np.array(x[a])
        # libcosim's fixed-step algorithm is Jacobi: step all, then transfer
        jacobi = np.max(np.linalg.norm(theirs - ours["jacobi"].trace[f"{a}.x"][1:], axis=1))
        gs = np.max(np.linalg.norm(theirs - ours["gauss-seidel"].trace[f"{a}.x"][1:], axis=1))
        print(f"{a}: libcosim vs our Jacobi {jacobi:.2e} m, vs our Gauss-Seidel {gs:.2e} m")
        assert jacobi <= 1e-9
        assert gs <= 1e-4


def _ecos():
    try:
        from ecospy import EcosSimulation
    except OSError as e:  # its native library needs libtbb12 (make sysdeps installs it)
        pytest.skip(f"ecospy cannot load its library: {e}")
    return EcosSimulation


def test_ecos_runs_the_exported_ex4_like_the_orchestrator(ex4_ssp, ours):
    EcosSimulation = _ecos()
    sim = EcosSimulation(ssp_path=str(ex4_ssp), step_size=1e-3)
    try:
        sim.init(parameter_set=PARAMETER_SET)  # ecos applies the set named here
        x = {a: [] for a in ARMS}
        for _ in range(int(SECONDS * 1000)):
            sim.step(1)
            for a in ARMS:
                x[a].append([sim.get_real(f"{a}::x[1]"), sim.get_real(f"{a}::x[2]")])
        assert abs(sim.get_time() - SECONDS) < 1e-9
    finally:
        sim.terminate()
        sim.free()
    for a in ARMS:
        theirs = np.array(x[a])
        jacobi = np.max(np.linalg.norm(theirs - ours["jacobi"].trace[f"{a}.x"][1:], axis=1))
        gs = np.max(np.linalg.norm(theirs - ours["gauss-seidel"].trace[f"{a}.x"][1:], axis=1))
        print(f"{a}: ecos vs our Jacobi {jacobi:.2e} m, vs our Gauss-Seidel {gs:.2e} m")
        assert jacobi <= 1e-9  # ecos steps all, then transfers: Jacobi too
        assert gs <= 1e-4


def test_text_xml_cannot_hold_is_one_line_at_export_not_an_ssd_the_import_refuses(tmp_path, capsys):
    """The string templates wrote a control character into the SSD as it was; the import
    of that archive then refused it as malformed XML."""
    out = tmp_path / "EX4.ssp"
    code = main(["export-ssp", "EX4", str(out), "--set", 'scenario.description="a\\u0001b"'])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "scenario.description: 'a\\x01b' cannot be written to an SSD: XML 1.0 holds no control characters" in err
    assert not out.exists()


def test_a_control_character_anywhere_in_the_ssd_is_one_line_at_export(tmp_path, capsys):
    """Not only the scenario's own strings: an FMU's file name goes into the SSD too (a
    Component's source), and lxml refused it with a bare ValueError (found in review)."""
    odd = tmp_path / "tar\x01get.fmu"
    shutil.copy(fmu_path("target"), odd)
    scenario = tmp_path / "odd.toml"
    scenario.write_text(f'[scenario]\nname = "odd"\nstop_time = 0.01\n[instances.t]\nfmu = "{odd.as_posix()}"\n'
                        .replace("\x01", "\\u0001"))
    out = tmp_path / "odd.ssp"
    code = main(["export-ssp", str(scenario), str(out)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.strip().isprintable(), err
    assert "export-ssp: 'resources/tar\\x01get.fmu', the ssd:Component element's source, cannot be written to " \
           "an SSD: XML 1.0 holds no control characters" in err
    assert not out.exists()


def test_an_instance_name_with_a_control_character_is_refused_where_it_is_declared(tmp_path, capsys):
    # a name is a column of results.csv and an SSD attribute: refused when loaded, for every command
    scenario = tmp_path / "odd.toml"
    scenario.write_text('[scenario]\nname = "odd"\nstop_time = 0.01\n[instances."t\\u0001"]\nfmu = "target"\n')
    code = main(["export-ssp", str(scenario), str(tmp_path / "odd.ssp")])
    err = capsys.readouterr().err
    assert code == 2 and "instances.t\\x01: 't\\x01' cannot name an instance" in err and "no control character" in err
