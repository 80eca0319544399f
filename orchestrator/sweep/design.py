"""Parameters a sweep designs for each run (``[sweep] design_gains``): the LQR gains of
every human whose design the sweep changes (``gains``)."""
from __future__ import annotations

from ..cosim import Preparation, Scenario, ScenarioError, start_values
from . import gains
from .checks import describe
from .spec import Spec

HUMAN_FMU = "human_hand"


def designed(spec: Spec, scenario: Scenario, overrides: dict, labels: dict, index: int,
              prepared: Preparation) -> Scenario:
    """The run with designed gains for every human whose design the sweep changes."""
    if not spec.design_gains:
        return scenario
    touched: dict[str, str] = {}
    for keys, (_, origin) in overrides.items():
        if len(keys) == 4 and keys[0] == "instances" and keys[2] == "parameters" and keys[3] in gains.DEPENDS_ON:
            inst = scenario.instances.get(keys[1])
            if inst is not None and inst.fmu.stem == HUMAN_FMU:
                touched.setdefault(keys[1], origin)
    if not touched:
        return scenario
    if prepared.pending:
        inst, origin = next(iter(touched.items()))
        raise ScenarioError(spec.source, origin, f"run {index}: sets {inst}'s subject, but {scenario.name}'s "
                            f"preparation, which the gains are designed from, is made only when it runs ("
                            f"{prepared.pending}; sort exchangeable draws with monte_carlo.sorted)")
    profiles = prepared.parameters
    designed = {}
    for name, origin in touched.items():
        inst = scenario.instances[name]
        own = inst.parameters
        if own.get("passive") or profiles.get(name, {}).get("passive"):
            continue
        for k in gains.GAINS:
            if ("instances", name, "parameters", k) in overrides:
                raise ScenarioError(spec.source, overrides[("instances", name, "parameters", k)][1],
                                    f"sets {name}.{k}, which design_gains = true designs; set design_gains = false "
                                    "to give the gains yourself")
        values = {k: start_values(inst.fmu, k) for k in gains.DEPENDS_ON}
        values.update({k: v for k, v in profiles.get(name, {}).items() if k in gains.DEPENDS_ON})
        values.update({k: v for k, v in own.items() if k in gains.DEPENDS_ON})
        try:
            K = gains.subject_gains(values)
        except ValueError as e:
            raise ScenarioError(spec.source, origin, f"run {index} ({describe(labels)}): {name}: {e}") from None
        designed.update({("instances", name, "parameters", k): v for k, v in K.items()})
    return scenario.with_overrides(designed) if designed else scenario

