"""A sweep PATH: its shape, checked when the file is read, and the scenario-table keys it
stands for in a scenario (an instance glob matched against the scenario's instances).
The syntax is in ``spec``'s docstring."""
from __future__ import annotations

import fnmatch
from pathlib import Path

from ..cosim import Scenario, ScenarioError, Table, field_path


def check_path(table: Table, text: str, key: str | None = None) -> None:
    """A PATH's shape (its targets are checked on the scenario); `key` is the field that
    holds it, when the path is not the key itself."""
    parts = field_path(text)
    if not text or not all(parts):
        raise table.error(key or text, f"{text!r} is not a dotted path such as instances.ctrl_a.parameters.r")
    # the instance may be a glob; a parameter's name is matched against the FMU (it may hold [ ])
    port = len(parts) == 4 and parts[2] == "parameters"
    fixed = [p for i, p in enumerate(parts) if not (parts[0] == "instances" and (i == 1 or (i == 3 and port)))]
    if any(c in p for p in fixed for c in "*?["):
        raise table.error(key or text, f"{text!r}: only the instance name of a path (instances.NAME...) may be a glob")


def concrete_paths(text: str, scenario: Scenario, source: Path, where: str) -> list[tuple[str, ...]]:
    """The scenario-table key tuples a sweep PATH stands for in `scenario`."""
    parts = field_path(text)
    if parts[0] != "instances" or len(parts) < 3:
        return [parts]
    names = [n for n in scenario.instances if fnmatch.fnmatchcase(n, parts[1])]
    if not names:
        raise ScenarioError(source, where, f"no instance of {scenario.name} matches {parts[1]!r} "
                            f"(instances: {', '.join(scenario.instances)})")
    return [("instances", n, *parts[2:]) for n in names]

