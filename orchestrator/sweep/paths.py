"""A sweep PATH: its shape, checked when the file is read, and the scenario-table keys it
stands for in a scenario (an instance glob matched against the scenario's instances).
The syntax is in ``spec``'s docstring."""
from __future__ import annotations

import fnmatch
from pathlib import Path

from ..cosim import Scenario, ScenarioError, Table


def check_path(table: Table, text: str, key: str | None = None) -> None:
    """A PATH's shape (its targets are checked on the scenario); `key` is the field that
    holds it, when the path is not the key itself."""
    parts = text.split(".")
    if not text or not all(parts):
        raise table.error(key or text, f"{text!r} is not a dotted path such as instances.ctrl_a.parameters.r")
    fixed = [p for i, p in enumerate(parts) if not (i == 1 and parts[0] == "instances")]
    if any(c in p for p in fixed for c in "*?["):
        raise table.error(key or text, f"{text!r}: only the instance name of a path (instances.NAME...) may be a glob")


def concrete_paths(text: str, scenario: Scenario, source: Path, where: str) -> list[tuple[str, ...]]:
    """The scenario-table key tuples a sweep PATH stands for in `scenario`."""
    parts = text.split(".")
    if parts[0] != "instances" or len(parts) < 3:
        return [tuple(parts)]
    names = [n for n in scenario.instances if fnmatch.fnmatchcase(n, parts[1])]
    if not names:
        raise ScenarioError(source, where, f"no instance of {scenario.name} matches {parts[1]!r} "
                            f"(instances: {', '.join(scenario.instances)})")
    rest = parts[2:]
    if rest[0] == "parameters" and len(rest) > 1:
        rest = ["parameters", ".".join(rest[1:])]
    return [("instances", n, *rest) for n in names]

