"""Plug-ins by name, as python-can finds its interfaces: registered in this process,
or advertised by an installed package through an entry point in `group`. The engine
looks a plug-in up by the name a scenario file or the command line gives, and never
imports the package that provides it."""
from __future__ import annotations

import warnings
from importlib.metadata import entry_points
from typing import Generic, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    """Named plug-ins of one kind. An entry point's object is a class (instantiated
    with no arguments) or an instance."""

    def __init__(self, group: str, kind: str):
        self.group, self.kind = group, kind
        self._items: dict[str, T] = {}
        self._advertised = None

    def register(self, name: str, item: T) -> None:
        self._items[name] = item

    def _entry_points(self):
        # read once per process: scanning the installed distributions costs ~3 ms, and
        # every scenario parse and run asks (a sweep worker runs thousands)
        if self._advertised is None:
            self._advertised = {ep.name: ep for ep in entry_points(group=self.group)}
        return self._advertised

    def names(self) -> list[str]:
        return sorted(set(self._items) | set(self._entry_points()))

    def get(self, name: str) -> T | None:
        """The plug-in called `name`, or None."""
        if name not in self._items:
            ep = self._entry_points().get(name)
            if ep is None:
                return None
            item = ep.load()
            self._items[name] = item() if isinstance(item, type) else item
        return self._items[name]

    def all(self) -> dict[str, T]:
        """Every plug-in that loads. One that fails to import is left out with a warning
        naming it, so that a broken plug-in does not take the others down."""
        out = {}
        for name in self.names():
            try:
                out[name] = self.get(name)
            except Exception as e:  # an installed plug-in that cannot be imported
                warnings.warn(f"{self.kind} plug-in {name!r} ({self.group}) failed to load: {e}", stacklevel=2)
        return out
