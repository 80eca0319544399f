"""One validation helper for every file the project reads (scenario files, the
plug-ins' tables such as the CAN bridge's): a table, where it sits, and typed getters
that raise ``ScenarioError`` naming the file and the dotted field.

    t = Table(raw, source, "instances.arm_a.can")
    t.only("interface", "channel", "bitrate")
    bitrate = t.integer("bitrate", default=1_000_000, lo=10_000, hi=1_000_000)

A table whose keys are data, ``Field``s read by those getters, is checked with
``Table.read`` and written as JSON Schema by ``json_schema``: one description serves
the loader and the editors (docs/scenario.schema.json).
"""
from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path
from typing import Callable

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


class Field:
    """One key of a table: the ``Table`` getter that reads it, the getter's keyword
    arguments (``default``, ``lo``, ``choices``, ...), and what the key means. `optional`:
    a key without a default that may be left out (read only when present). A ``table``
    field holds `fields`, and a ``tables`` field a table of such tables, under any name
    that `names` (a regular expression) allows; either without `fields` is a table that
    its owner checks by code alone."""

    def __init__(self, getter: str, description: str, *, optional: bool = False,
                 fields: dict[str, "Field"] | None = None, names: str | None = None, **args):
        self.getter, self.description, self.optional = getter, description, optional
        self.fields, self.names, self.args = fields, names, args

    @property
    def required(self) -> bool:
        if self.getter in ("table", "tables", "values"):  # an absent table is an empty one
            return self.args.get("required", False)
        return not self.optional and "default" not in self.args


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

    def read(self, fields: dict[str, Field], *, also: tuple[str, ...] = ()) -> dict:
        """Check the table against `fields` (no other key but those `also` names, which
        the caller reads) and return the fields' values, each read by its getter: a
        missing key gives its default, an optional one None."""
        self.only(*fields, *also)
        out = {}
        for key, f in fields.items():
            if f.optional and key not in self:
                out[key] = None
            elif f.getter in ("table", "tables"):
                out[key] = self.table(key, **f.args)
            else:
                out[key] = getattr(self, f.getter)(key, **f.args)
        return out

    def _get(self, key, default):
        value = self.value.get(key, default)
        if value is _MISSING:
            raise self.error(key, "missing")
        return value

    # ------------------------------------------------------------------ getters
    def table(self, key: str, *, required: bool = False, nonempty: bool = False) -> "Table":
        value = self.value.get(key)
        if value is None:
            if required:
                raise self.error(key, "missing table")
            value = {}
        if not isinstance(value, dict):
            raise self.error(key, f"must be a table, got {type(value).__name__}")
        if nonempty and not value:
            raise self.error(key, f"no {key}")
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

    def pairs(self, key: str, *, default=_MISSING, what: str) -> list[tuple[str, str]]:
        """A list of pairs of strings, such as connections ``[a, b]``; `what` names a pair's
        members in the messages (``"src.port", "dst.port"``)."""
        value = self._get(key, default)
        if not isinstance(value, list):
            raise self.error(key, f"must be a list of [{what}] pairs")
        for i, pair in enumerate(value):
            if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(p, str) for p in pair)):
                raise ScenarioError(self.source, f"{self.field(key)}[{i}]", f"must be a pair [{what}], got {pair!r}")
        return [tuple(pair) for pair in value]

    def values(self, key: str) -> dict:
        """A table of settings ``name = value | [values]``, each value a finite number, a
        boolean or a string (a list not empty)."""
        table = self.table(key)
        for name, value in table.value.items():
            values = value if isinstance(value, list) else [value]
            if not values:
                raise table.error(name, "empty list")
            for v in values:
                if not isinstance(v, (bool, int, float, str)):
                    raise table.error(name, f"must be a number, boolean, string or a list of them, got {v!r}")
                if isinstance(v, float) and not math.isfinite(v):
                    raise table.error(name, f"must be finite, got {v}")
        return dict(table.value)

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


# ---------------------------------------------------------------------- JSON Schema
def _number(a: dict) -> dict:
    out = {"type": "number"}
    if a.get("positive"):
        out["exclusiveMinimum"] = 0
    if a.get("lo", -math.inf) > -math.inf:
        out["exclusiveMinimum" if a.get("lo_open") else "minimum"] = a["lo"]
    if a.get("hi", math.inf) < math.inf:
        out["maximum"] = a["hi"]
    return out


def _sized(a: dict, items: dict, *, nonempty: bool) -> dict:
    out = {"type": "array", "items": items}
    if a.get("length") is not None:
        out["minItems"] = out["maxItems"] = a["length"]
    elif nonempty:
        out["minItems"] = 1
    return out


_SCALAR = {"type": ["number", "boolean", "string"]}
# What each getter accepts, as JSON Schema, from its keyword arguments. Finiteness is the
# getters' alone: TOML writes inf and nan, JSON Schema has no word for them.
_GETTERS: dict[str, Callable[[dict], dict]] = {
    "number": _number,
    "integer": lambda a: {"type": "integer", "minimum": a["lo"], "maximum": a["hi"]},
    "string": lambda a: {"type": "string", **({"enum": list(a["choices"])} if a.get("choices") else {}),
                         **({"minLength": 1} if a.get("nonempty") else {})},
    "strings": lambda a: _sized(a, {"type": "string"}, nonempty=False),
    "numbers": lambda a: _sized(a, _number(a), nonempty=True),
    "integers": lambda a: _sized(a, {"type": "integer", "minimum": a["lo"], "maximum": a["hi"]}, nonempty=True),
    "pairs": lambda a: {"type": "array", "items": {"type": "array", "items": {"type": "string"},
                                                   "minItems": 2, "maxItems": 2}},
    "values": lambda a: {"type": "object", "additionalProperties": {
        "anyOf": [_SCALAR, {"type": "array", "items": _SCALAR, "minItems": 1}]}},
    "path": lambda a: {"type": "string", "minLength": 1},
}


def json_schema(f: Field, extra: dict[str, dict] | None = None) -> dict:
    """`f` as JSON Schema: what its getter accepts, its default and its description; a
    table's own fields (plus `extra`, key -> schema, for keys others own) with every
    other key refused, as ``Table.only`` refuses them."""
    if f.getter in ("table", "tables"):
        out = {"type": "object"}
        if f.fields is not None:
            out.update(properties={k: json_schema(v) for k, v in f.fields.items()} | (extra or {}),
                       additionalProperties=False)
            required = [k for k, v in f.fields.items() if v.required]
            if required:
                out["required"] = required
        if f.getter == "tables":
            out = {"type": "object", "additionalProperties": out}
            if f.names is not None:
                out["propertyNames"] = {"pattern": f.names}
        if f.args.get("nonempty"):
            out["minProperties"] = 1
    else:
        out = _GETTERS[f.getter](f.args)
    if "default" in f.args:
        out["default"] = f.args["default"]
    return {"description": f.description, **out}
