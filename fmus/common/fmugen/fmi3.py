"""The FMI 3.0 view of a :class:`~fmugen.table.Model`: its variables, modelDescription.xml
and sources/buildDescription.xml.

The FMI 3.0 FMU of a variant is the same C model behind fmus/common/fmi3/fmi3_glue.c, a
thin FMI 3.0 layer over the FMI 2.0 glue; so its variables are the FMI 2.0 scalars,
grouped:

- a variable with dims and a plain name (``tau``, ``J``) is one FMI 3.0 array variable
  of those dimensions;
- a member of an array of structures (``joint.origin_xyz``, dims ``[n, 3]``) is, per
  structure, one variable ``joint[i].origin_xyz`` of the remaining dimensions (FMI 3.0
  has arrays, not structures);
- anything else is a scalar of the same name.

A variable's value reference is that of its first FMI 2.0 scalar, so the two versions
number their variables alike and the glue maps an FMI 3.0 reference to FMI 2.0 scalars
with one table (``MODEL_FMI3_COUNT`` in model_vars.h). The independent variable
``time`` takes the first free reference, ``MODEL_NUM_SCALARS``.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

from .render import _element, _serialize, _xml_number
from .table import UNITS, Model, TableError, Variable

# FMI 3.0's type element of each table type
TYPE_ELEMENT = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
TIME_NAME = "time"


@dataclass
class Fmi3Variable:
    name: str
    vr: int               # the value reference of its first FMI 2.0 scalar
    var: Variable         # the table variable it is part of
    first: int            # index of its first element within var
    dims: list[int]       # FMI 3.0 dimensions ([] for a scalar)

    @property
    def count(self) -> int:
        n = 1
        for d in self.dims:
            n *= d
        return n

    @property
    def elements(self) -> range:
        return range(self.first, self.first + self.count)


def variables(model: Model) -> list[Fmi3Variable]:
    """The FMI 3.0 variables, by value reference."""
    out = []
    for v in model.variables:
        if not v.dims:
            out.append(Fmi3Variable(v.name, v.first_vr, v, 0, []))
        elif "." not in v.name:
            out.append(Fmi3Variable(v.name, v.first_vr, v, 0, list(v.dims)))
        else:
            head, tail = v.name.split(".", 1)
            per_struct = 1
            for d in v.dims[1:]:
                per_struct *= d
            for i in range(v.dims[0]):
                out.append(Fmi3Variable(f"{head}[{i + 1}].{tail}", v.first_vr + i * per_struct, v,
                                        i * per_struct, list(v.dims[1:])))
    if any(f.name == TIME_NAME for f in out):
        raise TableError(f"{model.table_path}: a variable is named {TIME_NAME!r}, the FMI 3.0 independent variable")
    return out


def count_table(model: Model) -> list[int]:
    """Per FMI 2.0 scalar, the scalars of the FMI 3.0 variable that starts there (0: none)."""
    counts = [0] * sum(v.count for v in model.variables)
    for f in variables(model):
        counts[f.vr] = f.count
    return counts


def render_model_description(model: Model, log_categories) -> str:
    """modelDescription.xml for FMI 3.0 co-simulation, from the same table as FMI 2.0's
    (FMI 3.0 names the sources in sources/buildDescription.xml, not here)."""
    fvars = variables(model)
    time_vr = sum(v.count for v in model.variables)
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": model.variant, "instantiationToken": model.guid,
        "description": model.description, "version": model.version,
        "generationTool": "exo-cosim fmugen", "variableNamingConvention": "structured"})
    _element(root, "CoSimulation", modelIdentifier=model.variant,
             canHandleVariableCommunicationStepSize="true",
             canGetAndSetFMUState=str(model.fmu_state).lower(),
             canSerializeFMUState=str(model.fmu_state).lower(),
             hasEventMode="false", providesIntermediateUpdate="false", maxOutputDerivativeOrder="0")
    units = _element(root, "UnitDefinitions")
    for u in sorted({v.unit for v in model.variables if v.unit} | {"s"}):
        unit = _element(units, "Unit", name=u)
        if UNITS[u]:
            _element(unit, "BaseUnit", **dict(sorted(UNITS[u].items())))
    categories = _element(root, "LogCategories")
    for cat, desc in log_categories:
        _element(categories, "Category", name=cat, description=desc.replace("fmi2", "fmi3"))
    de = model.default_experiment
    if de:
        _element(root, "DefaultExperiment",
                 **{k: repr(de[k]) for k in ("startTime", "stopTime", "tolerance", "stepSize") if k in de})

    mv = _element(root, "ModelVariables")
    _element(mv, "Float64", name=TIME_NAME, valueReference=time_vr, causality="independent",
             variability="continuous", description="Simulation time", unit="s")
    for f in fvars:
        v = f.var
        numeric = v.type not in ("Boolean", "String")
        start = None
        if v.start and v.type != "String":
            start = " ".join(_xml_number(v.start[k], v.type) for k in f.elements)
        el = _element(mv, TYPE_ELEMENT[v.type], name=f.name, valueReference=f.vr, causality=v.causality,
                      variability=v.variability, initial="exact" if v.causality == "parameter" else None,
                      description=v.full_description or None, start=start,
                      min=_xml_number(v.min, v.type) if numeric and v.min is not None else None,
                      max=_xml_number(v.max, v.type) if numeric and v.max is not None else None,
                      unit=v.unit if v.type == "Real" else None)
        if v.type == "String" and v.start:
            _element(el, "Start", value=str(v.start[0]))
        for d in f.dims:
            _element(el, "Dimension", start=d)

    # the FMI 2.0 dependencies, per output variable the union over its elements, by the
    # FMI 3.0 variables that hold the inputs
    owner = {}
    for f in fvars:
        for k in range(f.count):
            owner[f.vr + k] = f.vr
    structure = _element(root, "ModelStructure")
    outputs = [f for f in fvars if f.var.causality == "output"]
    for tag, initial in (("Output", False), ("InitialUnknown", True)):
        for f in outputs:
            per_element = model.dependencies(f.var, initial)
            deps = sorted({owner[d] for k in f.elements for d in per_element[k]})
            _element(structure, tag, valueReference=f.vr, dependencies=" ".join(map(str, deps)),
                     dependenciesKind=" ".join("dependent" for _ in deps) if deps else None)
    return _serialize(root)


def render_build_description(model: Model, c_sources: list[str]) -> str:
    """sources/buildDescription.xml: how to compile the sources into the FMI 3.0 binary."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = _element(root, "BuildConfiguration", modelIdentifier=model.variant)
    source_set = _element(config, "SourceFileSet", language="C99")
    for src in c_sources:
        _element(source_set, "SourceFile", name=src)
    return _serialize(root)


__all__ = ["Fmi3Variable", "TIME_NAME", "count_table", "render_build_description",
           "render_model_description", "variables"]
