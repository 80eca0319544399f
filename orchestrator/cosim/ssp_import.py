"""SSP 1.0 import: an archive's ``SystemStructure.ssd`` as a scenario's table, which
``scenario.parse`` then validates as it validates a TOML file's.

The SSD is read with fmpy's SSD reader (``fmpy.ssp.ssd.read_ssd``, lxml), validated against
fmpy's SSP 1.0 schemas (the SSD's and each ``.ssv`` file's); the default experiment and
the step, which that reader leaves out, are read from the same XML. What becomes what:

- each ``ssd:Component`` (an FMU) an instance of the same name; its FMU, a member of the
  archive (extracted once per archive content into ``cache_dir()``) or a file beside
  the archive, is checked as any FMU is;
- each ``ssd:ParameterBinding``'s values, inline ``ssd:ParameterValues`` or an ``.ssv``
  file of the archive (its ``prefix`` taken off each name), the instance's parameters,
  in document order (a later binding wins);
- each ``ssd:Connection`` a connection, between connectors the components declare;
- the FMUs' inputs that no connection drives are open inputs (held at their start
  values, as SSP runners hold them);
- every output connector is recorded;
- ``ssd:DefaultExperiment`` ``stopTime`` the stop time; the step from libcosim's
  ``osp:FixedStepAlgorithm baseStepSize`` or OMSimulator's ``oms:FixedStepMaster
  stepSize`` (the annotations our export writes), else the engine's default; our
  master's algorithm from the ``exo:Master algorithm`` annotation of the default
  experiment (``ANNOTATION``, which our export writes; no other tool names ours), else
  the engine's default.

What the engine cannot run (nested systems, system connectors, parameter mappings,
linear transformations on connections, a component that is no FMU) is refused. Every
refusal is a ``ScenarioError`` of the archive, naming the SSD's element:
``EX4.ssp: SystemStructure.ssd: Component 'arm_m': ...``.
"""
from __future__ import annotations

import hashlib
import os
import zipfile
from pathlib import Path, PurePosixPath

from fmpy.ssp import ssd as fmpy_ssd
from lxml import etree

from .archive import MAX_UNCOMPRESSED
from .errors import CosimError, ScenarioError, one_line, schema_error
from .fmu import declared_ports
from .portnames import near_misses
from .userpaths import reason

SSD_MEMBER = "SystemStructure.ssd"
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
      "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
      "exo": "urn:exo-cosim:ssp"}
ANNOTATION = "exo-cosim"  # the ssc:Annotation type of what only this engine reads (the master's algorithm)
FMU_TYPE = "application/x-fmu-sharedlibrary"  # SSP 1.0's default component type
_VALUE = {"Real": float, "Integer": int, "String": str,
          "Boolean": lambda text: {"true": True, "false": False, "1": True, "0": False}[text]}


def is_ssp(path: Path) -> bool:
    return Path(path).suffix.lower() == ".ssp"


def cache_dir() -> Path:
    """Where FMUs are extracted from SSP archives, one folder per archive content:
    ``$EXO_COSIM_SSP_CACHE``, else ``$XDG_CACHE_HOME/exo-cosim/ssp`` (``~/.cache``)."""
    if os.environ.get("EXO_COSIM_SSP_CACHE"):
        return Path(os.environ["EXO_COSIM_SSP_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "exo-cosim" / "ssp"


def read(path: Path) -> dict:
    """The scenario table of the SSP archive at `path` (module docstring)."""
    path = Path(path)

    def fail(element: str, why: str) -> ScenarioError:
        return ScenarioError(path, f"{SSD_MEMBER}: {element}" if element else SSD_MEMBER, why)

    root = _root(path, fail)
    problem = schema_problem(root)
    if problem is not None:
        raise fail("", problem)
    try:  # the SSD is valid; fmpy's reader validates each .ssv file it reads
        description = fmpy_ssd.read_ssd(str(path), validate=False)
    except (OSError, KeyError, etree.LxmlError, zipfile.BadZipFile) as e:
        raise fail("", _one_line(e)) from None
    except Exception as e:  # fmpy's schema validation raises a bare Exception, one entry a line
        raise fail("", _one_line(e)) from None
    system = description.system
    if any(isinstance(e, fmpy_ssd.System) for e in system.elements):
        nested = next(e for e in system.elements if isinstance(e, fmpy_ssd.System))
        raise fail(f"System {nested.name!r}", "nested systems are not supported; flatten the system")
    if system.connectors:
        raise fail(f"System {system.name!r}: Connectors", "the system's own connectors are not supported "
                   "(a scenario's open inputs are its components' inputs)")
    if system.parameterBindings:
        raise fail(f"System {system.name!r}: ParameterBindings", "bindings of the system are not supported; "
                   "bind parameters on the components")

    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    instances, connectors = {}, {}
    record = []
    for element in system.elements:
        if not isinstance(element, fmpy_ssd.Component):
            raise fail(f"{type(element).__name__} {element.name!r}", "only components (FMUs) are supported")
        here = f"Component {element.name!r}"
        if element.name in instances:
            raise fail(here, "a second component of this name")
        if (element.type or FMU_TYPE) != FMU_TYPE:
            raise fail(here, f"type {element.type!r} is not an FMU ({FMU_TYPE})")
        fmu = _fmu(path, sha, element.source, lambda why: fail(here, why))
        try:
            ports = declared_ports(fmu)
        except CosimError as e:
            raise fail(here, f"source {element.source!r}: {e}") from None
        connectors[element.name] = {c.name: c.kind for c in element.connectors}
        for c in element.connectors:
            if c.name not in ports:
                raise fail(f"{here}: Connector {c.name!r}", f"{fmu.name} has no variable {c.name!r}"
                           + near_misses(ports, c.name))
            if c.kind == "output":
                record.append(f"{element.name}.{c.name}")
        instances[element.name] = {"fmu": str(fmu), "parameters": _parameters(element, ports, fmu, here, fail)}

    wiring = []
    driven = set()
    elements = root.findall("ssd:System/ssd:Connections/ssd:Connection", NS)  # fmpy's, in the same order
    for i, (c, xml) in enumerate(zip(system.connections, elements)):
        here = f"Connection {i + 1} ({c.startElement}.{c.startConnector} -> {c.endElement}.{c.endConnector})"
        if c.startElement is None or c.endElement is None:
            raise fail(here, "a connection to the system's own connectors is not supported")
        if any(etree.QName(child).localname.endswith("Transformation") for child in xml):
            raise fail(here, "transformations on connections are not supported")
        for role, element, connector in (("start", c.startElement, c.startConnector),
                                         ("end", c.endElement, c.endConnector)):
            if element not in connectors:
                raise fail(here, f"{role}Element {element!r} is not a component (components: "
                           f"{', '.join(connectors)})")
            if connector not in connectors[element]:
                raise fail(here, f"{role}Connector {connector!r} is not a connector of component {element!r}"
                           + near_misses(dict.fromkeys(connectors[element]), connector))
        wiring.append([f"{c.startElement}.{c.startConnector}", f"{c.endElement}.{c.endConnector}"])
        driven.add((c.endElement, c.endConnector))
    for name, spec in instances.items():
        ports = declared_ports(spec["fmu"])
        spec["open_inputs"] = [p for p, info in ports.items() if info.causality == "input" and (name, p) not in driven]

    head = {"name": description.name or path.stem, "description": system.description or "",
            **_experiment(root, fail)}
    return {"scenario": head, "instances": instances, "wiring": {"connections": wiring},
            "record": {"signals": list(dict.fromkeys(record))}}


def schema_problem(root, schema: str = "SystemStructureDescription.xsd") -> str | None:
    """Why the XML tree `root` is not valid against fmpy's SSP 1.0 schema `schema` (its
    first error, one line), or None when it is: the one check of an SSD, read
    (``read``) or written (``ssp.export``)."""
    try:
        fmpy_ssd.validate_tree(root, schema)
    except Exception as e:  # fmpy's validation raises a bare Exception, one entry a line
        return _one_line(e)
    return None


def _one_line(e: BaseException) -> str:
    """An exception as one line: fmpy's validation error lists one schema error a line
    after a heading; lxml's syntax error has its line and column, on a line of its own for
    some errors (``errors.one_line``)."""
    if (schema := schema_error(e)) is not None:
        return f"not valid SSP 1.0: {schema}"
    if isinstance(e, KeyError):
        return f"missing from the archive: {e.args[0]}"
    if isinstance(e, OSError):
        return reason(e)
    return one_line(e)


def _root(path: Path, fail):
    """The SSD's XML root, for what fmpy's reader leaves out; a non-zip, a missing SSD or
    bad XML is one line."""
    try:
        with zipfile.ZipFile(path) as z:
            try:
                data = z.read(SSD_MEMBER)
            except KeyError:
                raise fail("", "not in the archive (an SSP holds its system in SystemStructure.ssd)") from None
    except zipfile.BadZipFile:
        raise ScenarioError(path, "file", "not an SSP archive (not a zip file)") from None
    except OSError as e:
        raise ScenarioError(path, "file", f"cannot be read: {reason(e)}") from None
    try:
        return etree.fromstring(data)
    except etree.XMLSyntaxError as e:
        raise fail("", f"malformed XML: {one_line(e)}") from None


# where in the SSD each value of the scenario table's head comes from: a value the scenario
# refuses is named there, not by a TOML field the SSP file does not have
HEAD_ORIGINS = {
    "scenario.name": "System name",
    "scenario.description": "System description",
    "scenario.stop_time": "DefaultExperiment stopTime",
    "scenario.step_size": "DefaultExperiment: osp:FixedStepAlgorithm baseStepSize (or the System's "
                          "oms:FixedStepMaster stepSize)",
    "scenario.algorithm": f"DefaultExperiment: Annotation {ANNOTATION!r}: exo:Master algorithm",
}


def located(error: ScenarioError, path: Path) -> ScenarioError:
    """`error`, raised while the table ``read(path)`` gave was checked, with a field of the
    head renamed to the SSD's element that holds it (``HEAD_ORIGINS``)."""
    if error.source != str(path) or error.field not in HEAD_ORIGINS:
        return error
    return ScenarioError(path, f"{SSD_MEMBER}: {HEAD_ORIGINS[error.field]}", error.reason)


def _experiment(root, fail) -> dict:
    """The scenario table's stop time, and its step and algorithm where the SSD names them."""
    experiment = root.find("ssd:DefaultExperiment", NS)
    if experiment is None or experiment.get("stopTime") is None:
        raise fail("DefaultExperiment", "no stopTime: the scenario's stop time comes from it")
    start = float(experiment.get("startTime", "0"))
    if start != 0:
        raise fail("DefaultExperiment", f"startTime = {start:g}; runs start at 0")
    steps = [e.get("baseStepSize") for e in experiment.iterfind(".//osp:FixedStepAlgorithm", NS)]
    steps += [e.get("stepSize") for e in root.iterfind("ssd:System/ssd:Annotations//oms:FixedStepMaster", NS)]
    steps = [s for s in steps if s is not None]
    head = {"stop_time": float(experiment.get("stopTime"))}
    if steps:
        head["step_size"] = float(steps[0])
    masters = [e.get("algorithm") for e in experiment.iterfind(
        f"ssd:Annotations/ssc:Annotation[@type='{ANNOTATION}']/exo:Master", NS)]
    if masters:
        head["algorithm"] = masters[0]
    return head


def _fmu(ssp: Path, sha: str, source: str | None, fail) -> Path:
    """The file of a component's source: a member of the archive, extracted into the cache
    (once per archive content, written beside and renamed into place), or a file
    relative to the archive's folder."""
    if not source:
        raise fail("no source")
    member = PurePosixPath(source.removeprefix("./"))
    with zipfile.ZipFile(ssp) as z:
        names = set(z.namelist())
        if str(member) in names:
            if member.is_absolute() or ".." in member.parts:
                raise fail(f"source {source!r} lies outside the archive's folder")
            info = z.getinfo(str(member))
            if info.file_size > MAX_UNCOMPRESSED:
                raise fail(f"source {source!r} expands to {info.file_size / 2**20:.0f} MiB, above the limit of "
                           f"{MAX_UNCOMPRESSED / 2**20:.0f} MiB")
            target = cache_dir() / sha / member
            if not target.is_file():
                target.parent.mkdir(parents=True, exist_ok=True)
                partial = target.with_name(f".{target.name}.partial-{os.getpid()}")
                partial.write_bytes(z.read(info))
                os.replace(partial, target)
            return target
    beside = ssp.parent / source
    if beside.is_file():
        return beside.resolve()
    raise fail(f"source {source!r} is neither a member of the archive nor a file beside it")


def _parameters(element, ports, fmu: Path, here: str, fail) -> dict:
    values = {}
    for b, binding in enumerate(element.parameterBindings):
        if binding.parameterMapping:
            raise fail(f"{here}: ParameterBinding {b + 1}", "parameter mappings are not supported")
        prefix = binding.prefix or ""
        for parameter_set in binding.parameterValues:
            for p in parameter_set.parameters:
                name = p.name[len(prefix):] if prefix and p.name.startswith(prefix) else p.name
                what = f"{here}: ParameterBinding {b + 1}" + (f" ({binding.source})" if binding.source else "")
                what += f": Parameter {p.name!r}"
                if name not in ports:
                    raise fail(what, f"{fmu.name} has no variable {name!r}"
                               + near_misses(ports, name, ("parameter", "input")))
                if p.type not in _VALUE:
                    raise fail(what, f"{p.type} values are not supported")
                if p.type != ports[name].type:
                    raise fail(what, f"a {p.type} value, but {name} of {fmu.name} is {ports[name].type}")
                try:
                    values[name] = _VALUE[p.type](p.value)
                except (KeyError, TypeError, ValueError):
                    raise fail(what, f"{p.value!r} is not a {p.type}") from None
    return values
