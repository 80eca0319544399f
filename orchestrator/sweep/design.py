"""Parameters a sweep designs for each run (``[sweep] design_gains``): the extensions'
designs (``Extension.designs``, e.g. a human's gains from its mass, strength and delay),
redone for every instance whose design inputs the sweep sets."""
from __future__ import annotations

from ..cosim import ParameterDesign, Preparation, Scenario, ScenarioError, registered_extensions, start_values
from .checks import describe
from .spec import Spec


def designed(spec: Spec, scenario: Scenario, overrides: dict, labels: dict, index: int,
             prepared: Preparation) -> Scenario:
    """The run with designed parameters for every instance whose design the sweep changes
    (the designs of every registered extension, by the instance's FMU)."""
    if not spec.design_gains:
        return scenario
    designs = {d.fmu: d for ext in registered_extensions() for d in ext.designs()}
    touched: dict[str, tuple[str, ParameterDesign]] = {}
    for keys, (_, origin) in overrides.items():
        if len(keys) == 4 and keys[0] == "instances" and keys[2] == "parameters":
            inst = scenario.instances.get(keys[1])
            design = designs.get(inst.fmu.stem) if inst is not None else None
            if design is not None and keys[3] in design.inputs:
                touched.setdefault(keys[1], (origin, design))
    if not touched:
        return scenario
    if prepared.pending:
        inst, (origin, _) = next(iter(touched.items()))
        raise ScenarioError(spec.source, origin, f"run {index}: sets {inst}'s subject, but {scenario.name}'s "
                            f"preparation, which the gains are designed from, is made only when it runs ("
                            f"{prepared.pending}; sort exchangeable draws with monte_carlo.sorted)")
    profiles = prepared.parameters
    out = {}
    for name, (origin, design) in touched.items():
        inst = scenario.instances[name]
        own, profile = inst.parameters, profiles.get(name, {})
        if design.skip(own) or design.skip(profile):
            continue
        for k in design.outputs:
            if ("instances", name, "parameters", k) in overrides:
                raise ScenarioError(spec.source, overrides[("instances", name, "parameters", k)][1],
                                    f"sets {name}.{k}, which design_gains = true designs; set design_gains = false "
                                    "to give the gains yourself")
        values = {k: start_values(inst.fmu, k) for k in design.inputs}
        values.update({k: v for k, v in profile.items() if k in design.inputs})
        values.update({k: v for k, v in own.items() if k in design.inputs})
        try:
            outputs = design.design(values)
        except ValueError as e:
            raise ScenarioError(spec.source, origin, f"run {index} ({describe(labels)}): {name}: {e}") from None
        out.update({("instances", name, "parameters", k): v for k, v in outputs.items()})
    return scenario.with_overrides(out) if out else scenario
