"""SSP 1.0 export: ``SystemStructure.ssd`` plus the FMUs in ``resources/``, one archive
(``ssp_import`` reads one back: the export of a scenario, imported, runs to the bit as
the scenario does).

The SSD holds the same graph as the scenario: every instance with its parameters
(with the extensions' preparation applied), every scalar connection, the default
experiment and the fixed step, each annotation where its tool reads it: OMSimulator
reads the system's type and step from ``ssd:System/ssd:Annotations``
(``oms:SimulationInformation/oms:FixedStepMaster``), libcosim its algorithm from the
``com.opensimulationplatform`` annotation of ``ssd:DefaultExperiment``
(``osp:Algorithm/osp:FixedStepAlgorithm``). The root system is named apart from the
model (``ROOT_SYSTEM``), so that tools that prefix signals with both read
``EX4.root.arm_m.x[1]``. The SSD is valid against the SSP 1.0 schema.
Other runners do not propagate initial values through connections the way our master
does inside initialization mode, so every connected input also gets, as its start
value, the value our master propagates to it at t = 0; without that a component whose
initial state depends on its inputs (a delay buffer) would start from zero inputs.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

from . import graph, master
from .execution import prepare, require_simulation
from .recorder import atomic_path
from .scenario import Scenario

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OMS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
ROOT_SYSTEM = "root"
# every component's values are one parameter set of this name: libcosim applies a
# component's first set, ecos the set named at initialization (init(parameter_set=...))
PARAMETER_SET = "scenario"


def _value(type_name: str, value) -> str:
    if type_name == "Boolean":
        return f'<ssv:Boolean value="{"true" if value else "false"}"/>'
    if type_name == "Integer":
        return f'<ssv:Integer value="{int(value)}"/>'
    if type_name == "String":
        return f"<ssv:String value={quoteattr(str(value))}/>"
    return f'<ssv:Real value="{float(value)!r}"/>'


def system_structure(scenario: Scenario) -> tuple[str, dict[str, Path]]:
    """The SSD text, and the FMU files it references by their archive names."""
    system = graph.build(scenario, prepare(scenario).parameters)
    try:
        parameters = system.parameters
        starts = master.initial_inputs(system)
        ports = system.ports
    finally:
        system.terminate()
    h = scenario.step_size
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription xmlns:ssd="{SSD}" xmlns:ssc="{SSC}" xmlns:ssv="{SSV}" '
             f'xmlns:osp="{OSP}" xmlns:oms="{OMS}" version="1.0" name={quoteattr(scenario.name)}>',
             f'  <ssd:System name="{ROOT_SYSTEM}" description={quoteattr(scenario.description)}>',
             "    <ssd:Elements>"]
    files = {}
    for name, inst in scenario.instances.items():
        archive_name = f"resources/{inst.fmu.name}"
        files[archive_name] = inst.fmu
        lines.append(f'      <ssd:Component name={quoteattr(name)} type="application/x-fmu-sharedlibrary" '
                     f'source={quoteattr(archive_name)}>')
        lines.append("        <ssd:Connectors>")
        for port, info in ports[name].items():
            if info.causality in ("input", "output") and info.type == "Real":
                lines.append(f"          <ssd:Connector name={quoteattr(port)} kind=\"{info.causality}\"><ssc:Real/>"
                             "</ssd:Connector>")
        lines.append("        </ssd:Connectors>")
        values = dict(parameters[name])
        values.update({i: v for (d, i), v in starts.items() if d == name})
        if values:
            lines += ["        <ssd:ParameterBindings>", "          <ssd:ParameterBinding>",
                      "            <ssd:ParameterValues>",
                      f'              <ssv:ParameterSet version="1.0" name="{PARAMETER_SET}">',
                      "                <ssv:Parameters>"]
            for pname, v in values.items():
                lines.append(f"                  <ssv:Parameter name={quoteattr(pname)}>"
                             f"{_value(ports[name][pname].type, v)}</ssv:Parameter>")
            lines += ["                </ssv:Parameters>", "              </ssv:ParameterSet>",
                      "            </ssd:ParameterValues>", "          </ssd:ParameterBinding>",
                      "        </ssd:ParameterBindings>"]
        lines.append("      </ssd:Component>")
    lines += ["    </ssd:Elements>", "    <ssd:Connections>"]
    for s, o, d, i in system.connections:
        lines.append(f"      <ssd:Connection startElement={quoteattr(s)} startConnector={quoteattr(o)} "
                     f"endElement={quoteattr(d)} endConnector={quoteattr(i)}/>")
    lines += ["    </ssd:Connections>",
              "    <ssd:Annotations>",
              '      <ssc:Annotation type="org.openmodelica">',
              "        <oms:Annotations><oms:SimulationInformation>",
              f'          <oms:FixedStepMaster description="oms-ma" stepSize="{h!r}"/>',
              "        </oms:SimulationInformation></oms:Annotations>",
              "      </ssc:Annotation>",
              "    </ssd:Annotations>",
              "  </ssd:System>",
              f'  <ssd:DefaultExperiment startTime="0" stopTime="{scenario.stop_time!r}">',
              "    <ssd:Annotations>",
              '      <ssc:Annotation type="com.opensimulationplatform">',
              f'        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{h!r}"/></osp:Algorithm>',
              "      </ssc:Annotation>",
              "    </ssd:Annotations>",
              "  </ssd:DefaultExperiment>",
              "</ssd:SystemStructureDescription>"]
    return "\n".join(lines) + "\n", files


def export(scenario: Scenario, out: Path) -> Path:
    """Write `scenario` as an SSP archive at `out` (atomically). FMU instances only."""
    require_simulation(scenario)
    ssd, files = system_structure(scenario)
    out = Path(out)
    with atomic_path(out) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", ssd)
            for archive_name, path in files.items():
                z.write(path, archive_name)
    return out
