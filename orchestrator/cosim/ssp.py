"""SSP 1.0 export: ``SystemStructure.ssd`` plus the FMUs in ``resources/``, one archive
(``ssp_import`` reads one back: the export of a scenario, imported, runs to the bit as
the scenario does).

The SSD holds the same graph as the scenario: every instance with its parameters
(with the extensions' preparation applied), every scalar connection, the default
experiment and the fixed step, each annotation where its tool reads it: OMSimulator
reads the system's type and step from ``ssd:System/ssd:Annotations``
(``oms:SimulationInformation/oms:FixedStepMaster``), libcosim its algorithm from the
``com.opensimulationplatform`` annotation of ``ssd:DefaultExperiment``
(``osp:Algorithm/osp:FixedStepAlgorithm``), and our import the master's algorithm
from an annotation of its own there (``exo:Master``: without it a Jacobi scenario
came back Gauss-Seidel). The root system is named apart from the
model (``ROOT_SYSTEM``), so that tools that prefix signals with both read
``EX4.root.arm_m.x[1]``. The SSD is built with lxml, the library ``ssp_import`` reads
it with, and checked against fmpy's SSP 1.0 schema before anything is written, by the
check the import makes (``ssp_import.schema_problem``).
Other runners do not propagate initial values through connections the way our master
does inside initialization mode, so every connected input also gets, as its start
value, the value our master propagates to it at t = 0; without that a component whose
initial state depends on its inputs (a delay buffer) would start from zero inputs.
"""
from __future__ import annotations

import zipfile
from pathlib import Path

from lxml import etree

from . import graph, master
from .errors import ScenarioError
from .execution import prepare, require_simulation
from .recorder import atomic_path
from .scenario import Scenario
from .ssp_import import ANNOTATION, FMU_TYPE, NS, SSD_MEMBER, schema_problem

ROOT_SYSTEM = "root"
# every component's values are one parameter set of this name: libcosim applies a
# component's first set, ecos the set named at initialization (init(parameter_set=...))
PARAMETER_SET = "scenario"
_TEXT = {"Boolean": lambda v: "true" if v else "false", "Integer": lambda v: str(int(v)), "String": str}


class _NotXml(ValueError):
    """An attribute value XML 1.0 cannot hold (a control character), for a field the
    export does not check by name (``_text`` does for the scenario's own strings)."""


def _element(parent, tag: str, **attributes):
    """A child `tag` ("prefix:name", a prefix of ``ssp_import.NS``) with `attributes` in
    the order given."""
    prefix, _, name = tag.partition(":")
    try:
        return etree.SubElement(parent, f"{{{NS[prefix]}}}{name}", attributes)
    except ValueError:
        attribute, value = next((k, v) for k, v in attributes.items() if not _holds(v))
        raise _NotXml(f"{value!r}, the {tag} element's {attribute}, cannot be written to an SSD: XML 1.0 holds "
                      "no control characters") from None


def _holds(text: str) -> bool:
    """Whether XML 1.0 can hold `text` as an attribute value."""
    try:
        etree.Element("probe", value=text)
    except ValueError:
        return False
    return True


def _text(scenario: Scenario, field: str, text: str) -> str:
    """`text` as an attribute value; XML 1.0 holds no control characters (lxml refuses
    them, where a template wrote an SSD no reader accepts)."""
    if not _holds(text):
        raise ScenarioError(scenario.source, field, f"{text!r} cannot be written to an SSD: XML 1.0 holds no "
                            "control characters")
    return text


def _value(parent, scenario: Scenario, field: str, type_name: str, value) -> None:
    """An ``ssv`` value element; Real (and any other type) as Python's repr, which reads
    back to the same double."""
    if type_name in _TEXT:
        _element(parent, f"ssv:{type_name}", value=_text(scenario, field, _TEXT[type_name](value)))
    else:
        _element(parent, "ssv:Real", value=repr(float(value)))


def system_structure(scenario: Scenario) -> tuple[bytes, dict[str, Path]]:
    """The SSD document, and the FMU files it references by their archive names."""
    system = graph.build(scenario, prepare(scenario).parameters)
    try:
        parameters = system.parameters
        starts = master.initial_inputs(system)
        ports = system.ports
    finally:
        system.terminate()
    h = repr(scenario.step_size)
    root = etree.Element(f"{{{NS['ssd']}}}SystemStructureDescription",
                         {"version": "1.0", "name": _text(scenario, "scenario.name", scenario.name)},
                         nsmap=NS)
    ssd_system = _element(root, "ssd:System", name=ROOT_SYSTEM,
                          description=_text(scenario, "scenario.description", scenario.description))
    elements = _element(ssd_system, "ssd:Elements")
    files = {}
    for name, inst in scenario.instances.items():
        archive_name = f"resources/{inst.fmu.name}"
        files[archive_name] = inst.fmu
        component = _element(elements, "ssd:Component", name=name, type=FMU_TYPE, source=archive_name)
        connectors = _element(component, "ssd:Connectors")
        for port, info in ports[name].items():
            if info.causality in ("input", "output") and info.type == "Real":
                _element(_element(connectors, "ssd:Connector", name=port, kind=info.causality), "ssc:Real")
        values = dict(parameters[name])
        values.update({i: v for (d, i), v in starts.items() if d == name})
        if values:
            binding = _element(_element(component, "ssd:ParameterBindings"), "ssd:ParameterBinding")
            parameter_set = _element(_element(binding, "ssd:ParameterValues"), "ssv:ParameterSet", version="1.0",
                                     name=PARAMETER_SET)
            listed = _element(parameter_set, "ssv:Parameters")
            for pname, v in values.items():
                _value(_element(listed, "ssv:Parameter", name=pname), scenario,
                       f"instances.{name}.parameters.{pname}", ports[name][pname].type, v)
    connections = _element(ssd_system, "ssd:Connections")
    for s, o, d, i in system.connections:
        _element(connections, "ssd:Connection", startElement=s, startConnector=o, endElement=d, endConnector=i)
    annotation = _element(_element(ssd_system, "ssd:Annotations"), "ssc:Annotation", type="org.openmodelica")
    _element(_element(_element(annotation, "oms:Annotations"), "oms:SimulationInformation"), "oms:FixedStepMaster",
             description="oms-ma", stepSize=h)
    experiment = _element(root, "ssd:DefaultExperiment", startTime="0", stopTime=repr(scenario.stop_time))
    annotations = _element(experiment, "ssd:Annotations")
    annotation = _element(annotations, "ssc:Annotation", type="com.opensimulationplatform")
    _element(_element(annotation, "osp:Algorithm"), "osp:FixedStepAlgorithm", baseStepSize=h)
    _element(_element(annotations, "ssc:Annotation", type=ANNOTATION), "exo:Master", algorithm=scenario.algorithm)
    problem = schema_problem(root)
    if problem is not None:  # a defect of this export, not of the scenario: nothing is written
        raise ScenarioError(scenario.source, "export-ssp", f"the {SSD_MEMBER} written would be {problem}")
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True), files


def export(scenario: Scenario, out: Path) -> Path:
    """Write `scenario` as an SSP archive at `out` (atomically). FMU instances only."""
    require_simulation(scenario)
    try:
        ssd, files = system_structure(scenario)
    except _NotXml as e:
        raise ScenarioError(scenario.source, "export-ssp", str(e)) from None
    out = Path(out)
    with atomic_path(out) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr(SSD_MEMBER, ssd)
            for archive_name, path in files.items():
                z.write(path, archive_name)
    return out
