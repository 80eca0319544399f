"""Running a scenario as an experiment: subjects and roles, the run, its metrics and files.

A scenario's ``[subjects]`` names a group of ``scenarios/subjects.toml``; its two
subjects' ``human_hand`` profiles go to the scenario's two human instances, in role
order. With ``roles = "auto"`` the calibration scenario (EX2: each subject alone) runs
first, and the subject with the lower L2[e] becomes the master (paper A, Sec. II).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import graph, master, metrics
from .recorder import git_revision, write_csv, write_json
from .scenario import Scenario, ScenarioError, group_pair, load, load_subjects


@dataclass
class RunResult:
    scenario: Scenario
    trace: master.Trace
    metrics: dict            # {"arms": {role: {...}}, "mean": {...}}
    subjects: dict[str, str]  # human instance -> subject
    metadata: dict = field(repr=False, default_factory=dict)


def record_list(scenario: Scenario) -> list[str]:
    """What the metrics and figures need, then the scenario's own ``[record]`` signals."""
    refs = [scenario.target] if scenario.target else []
    for arm in scenario.arms.values():
        a, c = arm["arm"], arm["controller"]
        refs += [f"{a}.x", f"{a}.f_sensor", f"{c}.x_ref", f"{c}.tau", f"{c}.region", f"{c}.violation",
                 f"{c}.barrier_margin"]
        if "human" in arm:
            refs.append(f"{arm['human']}.u")
        if "estimator" in arm:
            refs += [f"{arm['estimator']}.t_hat", f"{arm['estimator']}.f_hat"]
    return list(dict.fromkeys(refs + scenario.record))


def assign_subjects(scenario: Scenario, *, progress: bool = False, variant: "Variant | None" = None
                    ) -> tuple[dict[str, str], dict]:
    """Human instance -> subject, and the calibration record when roles are "auto"."""
    sub = scenario.subjects
    if sub is None:
        return {}, {}
    pair = group_pair(sub.group)
    calibration = {}
    if sub.roles == "auto":
        cal = load(sub.calibration)
        overrides = {"subjects.group": sub.group, "subjects.roles": "none"}
        if sub.calibration_time:
            overrides["scenario.stop_time"] = sub.calibration_time
        cal_result = run(cal.with_overrides(overrides), progress=progress, variant=variant)
        errors = {}
        for role, arm in cal.arms.items():
            subject = cal_result.subjects[arm["human"]]
            errors[subject] = cal_result.metrics["arms"][role]["L2_e"]
        pair = list(metrics.assign_roles(errors))
        calibration = {"scenario": str(cal.source), "L2_e_alone": errors, "master": pair[0], "follower": pair[1]}
    return dict(zip(sub.humans, pair)), calibration


def subject_parameters(scenario: Scenario, *, progress: bool = False, variant: "Variant | None" = None):
    """The subject assignment, the calibration record, and the human_hand parameters
    (instance -> parameters) that the assigned subjects' profiles give."""
    assignment, calibration = assign_subjects(scenario, progress=progress, variant=variant)
    profiles = load_subjects() if assignment else {}
    extra = {inst: dict(profiles[subj]["human_hand"]) for inst, subj in assignment.items()}
    if variant is not None and variant.profile_map is not None:
        extra = {inst: variant.profile_map(p) for inst, p in extra.items()}
    return assignment, calibration, extra


@dataclass(frozen=True)
class Variant:
    """A sensitivity variant: parameter overrides for every instance of an FMU, and a map
    of the subjects' human_hand profiles. It applies to the calibration run too."""
    name: str
    description: str
    fmu_parameters: dict = field(default_factory=dict)  # FMU name -> {parameter: value}
    profile_map: object = None                          # callable(dict) -> dict, or None
    only_if: object = None                              # callable(instance parameters) -> bool

    def apply(self, scenario: Scenario) -> Scenario:
        overrides = {}
        for name, inst in scenario.instances.items():
            params = self.fmu_parameters.get(inst.fmu.stem, {})
            if params and (self.only_if is None or self.only_if(inst.parameters)):
                overrides.update({("instances", name, "parameters", k): v for k, v in params.items()})
        return scenario.with_overrides(overrides) if overrides else scenario


def run(scenario: Scenario, *, out_dir: Path | None = None, progress: bool = True,
        variant: Variant | None = None) -> RunResult:
    """Run one scenario; write results.csv, metadata.json, metrics.json and figure.png to
    `out_dir` if given (each atomically: a killed run leaves no partial file), under an
    optional sensitivity `variant`."""
    require_fmus(scenario)
    if variant is not None:
        scenario = variant.apply(scenario)
    assignment, calibration, extra = subject_parameters(scenario, progress=progress, variant=variant)
    system = graph.build(scenario, extra)
    try:
        trace = master.run(system, record_list(scenario), progress=progress, label=f"{scenario.name}")
        guids = {n: getattr(c, "guid", None) for n, c in system.components.items()}
        parameters = system.parameters
    finally:
        system.terminate()
    result_metrics = compute_metrics(scenario, trace)
    meta = {
        "scenario": scenario.name, "source": str(scenario.source), "description": scenario.description,
        "git_revision": git_revision(), "step_size": scenario.step_size, "stop_time": scenario.stop_time,
        "steps": scenario.steps, "algorithm": trace.algorithm, "order": trace.order,
        "order_note": trace.order_note, "engine": trace.engine,
        "fmus": {n: {"fmu": str(i.fmu), "guid": guids[n]} for n, i in scenario.instances.items()},
        "seeds": {n: {k: v for k, v in p.items() if "seed" in k} for n, p in parameters.items()
                  if any("seed" in k for k in p)},
        "subjects": assignment, "calibration": calibration,
        "parameters": parameters,
    }
    result = RunResult(scenario, trace, result_metrics, assignment, meta)
    if out_dir is not None:
        save(result, Path(out_dir))
    return result


def require_fmus(scenario: Scenario) -> None:
    """A scenario with a hardware backend runs only through ``exo-cosim hil``."""
    for name, inst in scenario.instances.items():
        if inst.backend != "fmu":
            raise ScenarioError(scenario.source, f"instances.{name}.backend", f"{inst.backend!r} drives hardware; "
                                "run this scenario with `exo-cosim hil`")


def compute_metrics(scenario: Scenario, trace: master.Trace) -> dict:
    per_arm = {}
    target = trace[scenario.target] if scenario.target else None
    for role, arm in scenario.arms.items():
        a, c = arm["arm"], arm["controller"]
        x = trace[f"{a}.x"]
        per_arm[role] = metrics.arm_metrics(
            trace.time, x, target if target is not None else trace[f"{c}.x_ref"], trace[f"{c}.x_ref"],
            trace[f"{c}.tau"], trace[f"{a}.f_sensor"], trace[f"{c}.region"], trace[f"{c}.violation"],
            trace[f"{arm['estimator']}.f_hat"] if "estimator" in arm else None)
    return {"arms": per_arm, "mean": metrics.average(per_arm) if per_arm else {}}


def save(result: RunResult, out_dir: Path) -> None:
    from .figures import run_figure
    trace = result.trace
    write_csv(out_dir / "results.csv", ["time"] + trace.columns, np.column_stack([trace.time, trace.data]))
    write_json(out_dir / "metadata.json", result.metadata)
    write_json(out_dir / "metrics.json", result.metrics)
    run_figure(out_dir / "figure.png", result)
