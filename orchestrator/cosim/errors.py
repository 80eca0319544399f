"""Exception types of the engine. Each carries the context a user needs: which
component, which call and when, or which file and which field."""
from __future__ import annotations

from pathlib import Path


class CosimError(Exception):
    """Base of every error of the engine and of its plug-ins."""


class ComponentError(CosimError):
    """A component call failed. Names the instance, the call and the simulation time,
    and carries the messages the component logged."""

    def __init__(self, instance: str, call: str, time: float | None, detail: str = "",
                 messages: list[str] | None = None):
        self.instance, self.call, self.time = instance, call, time
        self.messages = list(messages or [])
        where = f"{instance}: {call}" + (f" at t = {time:.6g} s" if time is not None else "")
        text = where + (f": {detail}" if detail else "")
        if self.messages:  # on the same line: an error is one line
            text += " (" + "; ".join(m.strip() for m in self.messages) + ")"
        super().__init__(text)


class UnknownPortError(CosimError):
    """A port or parameter name does not exist on a component."""


class ScenarioError(CosimError):
    """A file (scenario, plug-in table, sweep) is malformed. The message names the
    file, the field and the reason."""

    def __init__(self, source: str | Path, field_name: str, reason: str):
        self.source, self.field, self.reason = str(source), field_name, reason
        super().__init__(f"{source}: {field_name}: {reason}")


class NotFoundError(CosimError):
    """A file the engine needs (an FMU, the native library, a scenario) is in none of
    the places it looks; the message lists them."""
