"""Paper B's five subjects (``subjects_paperB.toml`` in the scenario folder, written by
``tools/paperB_plant.py``) applied to a paper-B scenario: each subject's ``exo_dual``
table goes to the scenario's exo_dual instance, ``human_left`` and ``human_right`` to the
instances of those names. The estimator is given the drawing hand's intention F_d, as
(16) takes it."""
from __future__ import annotations

from pathlib import Path

from ...cosim import Scenario, ScenarioError
from ...cosim.paths import scenario_dir
from ...cosim.schema import load_toml

SUBJECTS_FILE_NAME = "subjects_paperB.toml"
HUMANS = ("human_left", "human_right")


def subjects_file() -> Path:
    return scenario_dir() / SUBJECTS_FILE_NAME


def load_subjects(path: Path | None = None) -> dict[str, dict]:
    """name -> {sex, age, height_m, weight_kg, completion_time, exo_dual: {...}, human_left: {...}, ...}."""
    path = path or subjects_file()
    table = load_toml(path, "paper B's subjects")
    subjects = table.get("subjects")
    if not isinstance(subjects, dict) or not subjects:
        raise ScenarioError(path, "subjects", "missing table of subjects")
    for name, s in subjects.items():
        for key in ("exo_dual",) + HUMANS:
            if not isinstance(s.get(key), dict):
                raise ScenarioError(path, f"subjects.{name}.{key}", "missing table of parameters")
    return subjects


def flat(params: dict) -> dict:
    """The FMU's scalar names for a table whose values may be lists of lists:
    ``{"joint.origin_xyz": [[x, y, z], ...]}`` -> ``{"joint[1].origin_xyz[1]": x, ...}``,
    ``{"M": [[a, b]]}`` -> ``{"M[1,1]": a, "M[1,2]": b}``; flat lists and scalars as they
    are (the scenario expands those)."""
    out = {}
    for key, value in params.items():
        if not isinstance(value, list) or not any(isinstance(v, list) for v in value):
            out[key] = value
            continue
        head, _, tail = key.partition(".")
        for i, row in enumerate(value):
            for j, x in enumerate(row):
                out[f"{head}[{i + 1}].{tail}[{j + 1}]" if tail else f"{key}[{i + 1},{j + 1}]"] = float(x)
    return out


def plant_instance(scenario: Scenario) -> str:
    names = [n for n, inst in scenario.instances.items() if inst.fmu.stem == "exo_dual"]
    if len(names) != 1:
        raise ScenarioError(scenario.source, "instances", f"paper B needs one exo_dual instance, found {names}")
    return names[0]


def apply(scenario: Scenario, subject: dict, *, overrides: dict | None = None) -> Scenario:
    """`scenario` with `subject`'s parameters, then `overrides` ({instance: {parameter: value}})."""
    tables = {plant_instance(scenario): subject["exo_dual"], **{h: subject[h] for h in HUMANS}}
    if "estimator" in scenario.instances:
        tables["estimator"] = {k: subject["human_left"][k] for k in ("fd_a", "fd_b")}
    values = {}
    for inst, params in tables.items():
        if inst not in scenario.instances:
            raise ScenarioError(scenario.source, f"instances.{inst}", "paper B's subjects need this instance")
        values.update({("instances", inst, "parameters", k): v for k, v in flat(params).items()})
    for inst, params in (overrides or {}).items():
        values.update({("instances", inst, "parameters", k): v for k, v in params.items()})
    return scenario.with_overrides(values)
