"""Paper B's five subjects (``subjects_paperB.toml`` in the scenario folder, written by
``tools/paperB_plant.py``), and what a subject sets in a paper-B scenario (the
``[paper_b]`` table's extension applies it before a run)."""
from __future__ import annotations

from pathlib import Path

from ...cosim import Scenario, ScenarioError, load_toml, scenario_dir
from .roles import Roles

SUBJECTS_FILE_NAME = "subjects_paperB.toml"
HUMANS = ("human_left", "human_right")  # the subjects file's tables, by role (roles.py)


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


def parameters_of(scenario: Scenario, subject: dict) -> dict[str, dict]:
    """{instance: parameters} of `subject` for `scenario`, by role: exo_dual's table to the
    plant, each human's to the hand it drives, and the drawing hand's F_d to the
    estimator, if there is one, as (16) takes it. Values may be lists of lists (the engine
    flattens them row by row)."""
    roles = Roles.of(scenario)
    out = {roles.plant: dict(subject["exo_dual"])}
    for human in HUMANS:
        out[roles.instance(human)] = dict(subject[human])
    if roles.estimator is not None:
        out[roles.estimator] = {k: subject["human_left"][k] for k in ("fd_a", "fd_b")}
    return out
