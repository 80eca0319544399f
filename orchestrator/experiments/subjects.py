"""Subjects and roles (paper A, Sec. II).

A scenario's ``[subjects]`` names a group of the subject profiles (``subjects.toml``
in the scenario folder); its two subjects' ``human_hand`` profiles go to the
scenario's two human instances, in role order. With ``roles = "auto"`` the
calibration scenario (EX2: each subject alone) runs first, and the subject with the
lower L2[e] becomes the master.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..cosim import ScenarioError, load_toml, scenario_dir

ROLE_MODES = ("none", "fixed", "auto")
SUBJECTS_FILE_NAME = "subjects.toml"


@dataclass(frozen=True)
class Subjects:
    group: int
    roles: str
    humans: tuple[str, ...]
    calibration: Path | None
    calibration_time: float | None


def subjects_file() -> Path:
    return scenario_dir() / SUBJECTS_FILE_NAME


def load_subjects(path: Path | None = None) -> dict[str, dict]:
    """The subject profiles: name -> {group, fim, ..., human_hand: {parameters}}."""
    path = path or subjects_file()
    table = load_toml(path, "the subject profiles")
    if not isinstance(table.get("subjects"), dict):
        raise ScenarioError(path, "subjects", "missing table of subjects")
    return table["subjects"]


def subject_groups(subjects: dict | None = None) -> tuple[int, ...]:
    """The groups of the subject profiles (paper A's three pairs: 1, 2, 3), in order."""
    subjects = subjects or load_subjects()
    return tuple(sorted({s["group"] for s in subjects.values()}))


def group_pair(group: int, subjects: dict | None = None) -> list[str]:
    """The two subjects of a group, in file order."""
    subjects = subjects or load_subjects()
    pair = [name for name, s in subjects.items() if s["group"] == group]
    if len(pair) != 2:
        raise ScenarioError(subjects_file(), f"group {group}", f"needs exactly two subjects, found {pair}")
    return pair


def assign_roles(errors: dict[str, float]) -> tuple[str, str]:
    """Paper A, Sec. II: the subject closer to the target (lower L2[e] when tracking alone)
    is the master. A tie keeps the given order."""
    if len(errors) != 2:
        raise ValueError(f"role assignment needs two subjects, got {list(errors)}")
    (a, ea), (b, eb) = errors.items()
    return (a, b) if ea <= eb else (b, a)
