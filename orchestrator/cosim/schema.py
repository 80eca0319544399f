"""One validation helper for every file the project reads (scenario files, the
plug-ins' tables such as the CAN bridge's): a table, where it sits, and typed getters
that raise ``ScenarioError`` naming the file and the dotted field.

    t = Table(raw, source, "instances.arm_a.can")
    t.only("interface", "channel", "bitrate")
    bitrate = t.integer("bitrate", default=1_000_000, lo=10_000, hi=1_000_000)
"""
from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path

from .errors import ScenarioError
from .userpaths import file_problem, reason

_MISSING = object()
# The largest TOML file read: our files are under 10 kB, and tomllib parses ~1.7 MB/s here, so a
# file at the limit is read in about half a second (a 200,000-value sweep axis is 1.8 MB)
MAX_TOML_BYTES = 2**20


def load_toml(path: str | Path, what: str = "file") -> dict:
    """Read a TOML file: the one file-loading helper. A path that is no readable regular
    file (missing, a folder, a FIFO, or refused by the OS: a name too long, a loop, no
    permission) or bad TOML is a ``ScenarioError`` naming the file (`what` says what it
    should have been), and so is a file above ``MAX_TOML_BYTES``, refused before it is
    parsed."""
    path = Path(path)
    problem = file_problem(path)
    if problem is not None:
        problem = "is a folder, not a TOML file" if problem.startswith("is a folder") else problem
        raise ScenarioError(path, "file", f"{problem} ({what})")
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size > MAX_TOML_BYTES:
                raise ScenarioError(path, "file", f"{size / 2**20:.1f} MiB, above the limit of "
                                    f"{MAX_TOML_BYTES / 2**20:.0f} MiB for a TOML file "
                                    "(orchestrator.cosim.schema.MAX_TOML_BYTES)")
            return tomllib.load(f)
    except OSError as e:
        raise ScenarioError(path, "file", f"cannot be read: {reason(e)} ({what})") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(path, "TOML", str(e)) from None
    except UnicodeDecodeError as e:
        raise ScenarioError(path, "TOML", f"not UTF-8 text: {e}") from None


class Table:
    """A parsed TOML table at `where` in `source`."""

    def __init__(self, value, source: str | Path, where: str = ""):
        self.source, self.where = source, where
        if not isinstance(value, dict):
            raise ScenarioError(source, where or "file", f"must be a table, got {type(value).__name__}")
        self.value = value

    # ------------------------------------------------------------------ names and errors
    def field(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def error(self, key: str, reason: str) -> ScenarioError:
        return ScenarioError(self.source, self.field(key), reason)

    def __contains__(self, key: str) -> bool:
        return key in self.value

    def keys(self):
        return self.value.keys()

    def only(self, *allowed: str) -> None:
        """Reject any key outside `allowed`."""
        for key in self.value:
            if key not in allowed:
                raise self.error(key, f"unknown key (allowed: {', '.join(allowed)})")

    def _get(self, key, default):
        value = self.value.get(key, default)
        if value is _MISSING:
            raise self.error(key, "missing")
        return value

    # ------------------------------------------------------------------ getters
    def table(self, key: str, *, required: bool = False) -> "Table":
        value = self.value.get(key)
        if value is None:
            if required:
                raise self.error(key, "missing table")
            value = {}
        if not isinstance(value, dict):
            raise self.error(key, f"must be a table, got {type(value).__name__}")
        return Table(value, self.source, self.field(key))

    def number(self, key: str, *, default=_MISSING, lo: float = -math.inf, hi: float = math.inf,
               lo_open: bool = False, positive: bool = False) -> float:
        """A finite number in [lo, hi] ((lo, hi] with `lo_open`; > 0 with `positive`)."""
        value = self._get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"must be a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value}")
        if positive and not value > 0:
            raise self.error(key, f"must be > 0, got {value}")
        if value > hi or value < lo or (lo_open and value == lo):
            raise self.error(key, f"must be in {'(' if lo_open else '['}{lo:g}, {hi:g}], got {value!r}")
        return float(value)

    def integer(self, key: str, *, default=_MISSING, lo: int, hi: int) -> int:
        value = self._get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise self.error(key, f"must be an integer in [{lo}, {hi}], got {value!r}")
        return value

    def string(self, key: str, *, default=_MISSING, choices=None, nonempty: bool = False) -> str:
        value = self._get(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {type(value).__name__} {value!r}")
        if nonempty and not value:
            raise self.error(key, "must be a non-empty string")
        if choices and value not in choices:
            raise self.error(key, f"{value!r} is not one of {', '.join(choices)}")
        return value

    def strings(self, key: str, *, default=_MISSING, length: int | None = None) -> list[str]:
        value = self._get(key, default)
        if not (isinstance(value, list) and all(isinstance(v, str) for v in value)) or (
                length is not None and len(value) != length):
            size = f"{length} " if length is not None else ""
            raise self.error(key, f"must be a list of {size}strings, got {value!r}")
        return list(value)

    def numbers(self, key: str, *, default=_MISSING, length: int | None = None, positive: bool = False,
                what: str = "") -> tuple[float, ...]:
        """A non-empty list of finite numbers (all > 0 with `positive`, `length` long if given)."""
        value = self._get(key, default)
        ok = isinstance(value, list) and bool(value) and (length is None or len(value) == length) and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and (x > 0 or not positive)
            for x in value)
        if not ok:
            size = f"{length} " if length is not None else ""
            kind = "positive numbers" if positive else "finite numbers"
            raise self.error(key, f"must be a list of {size}{kind}{what}, got {value!r}")
        return tuple(float(x) for x in value)

    def integers(self, key: str, *, default=_MISSING, lo: int, hi: int) -> tuple[int, ...]:
        value = self._get(key, default)
        if not (isinstance(value, list) and value and all(
                isinstance(x, int) and not isinstance(x, bool) and lo <= x <= hi for x in value)):
            raise self.error(key, f"must be a non-empty list of integers in [{lo}, {hi}], got {value!r}")
        return tuple(value)

    def path(self, key: str, *, default=_MISSING, must_exist: bool = True) -> Path:
        """A path, relative to the file's folder unless absolute."""
        value = self._get(key, default)
        if isinstance(value, Path):
            path = value
        elif isinstance(value, str) and value:
            path = Path(value)
        else:
            raise self.error(key, f"must be a path, got {value!r}")
        if not path.is_absolute():
            try:
                path = (Path(self.source).parent / path).resolve()
            except (OSError, RuntimeError, ValueError) as e:
                raise self.error(key, f"{path}: {reason(e)}") from None
        problem = file_problem(path) if must_exist else None
        if problem is not None:
            raise self.error(key, f"{path} {problem}")
        return path
