"""Exception types of the orchestrator. Each carries the context a user needs."""


class CosimError(Exception):
    """Base of every orchestrator error."""


class ComponentError(CosimError):
    """A component call failed. Names the instance, the call and the simulation time,
    and carries the messages the component logged."""

    def __init__(self, instance: str, call: str, time: float | None, detail: str = "",
                 messages: list[str] | None = None):
        self.instance, self.call, self.time = instance, call, time
        self.messages = list(messages or [])
        where = f"{instance}: {call}" + (f" at t = {time:.6g} s" if time is not None else "")
        text = where + (f": {detail}" if detail else "")
        if self.messages:
            text += "\n  " + "\n  ".join(self.messages)
        super().__init__(text)


class UnknownPortError(CosimError):
    """A port or parameter name does not exist on a component."""
