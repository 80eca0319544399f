"""Port names, parsed and resolved in one place: every reference a user writes (a
scenario's wiring, parameters, open inputs and ``[record]``, ``--set``, a sweep's paths,
the experiments' metrics) goes through here.

A port reference is ``instance.port``, split once at its first dot (``split_port_ref``):
the instance is a scenario's instance name (no dot), the port may itself hold dots
(``arm.joint[2].q0``, ``filt.lowpass.y_norm``, ``filt.body.frame_a.r_0[1]``). The port is
then matched exactly against that instance's declared ports, its FMU's model description
(``resolve``): a declared name is itself, a vector's base name its elements; anything
else is an error that names the near misses (difflib). A field path (``--set``, a sweep's
``path``) is split the same way (``field_path``): ``instances.arm.parameters.joint[1].q0``
is the parameter ``joint[1].q0`` of ``arm``.

A port name follows FMI's structured naming: parts joined by dots, each optionally
indexed, ``x``, ``tau[1]``, ``J[2,5]`` (a matrix, row then column), ``joint[2].q0`` (an
element of a record array). Its **base name** is the name without its indices and its
**index** the indices in order: ``tau[1]`` is element (1,) of ``tau``; ``joint[2].q0`` is
element (2,) of ``joint.q0``, the FMU table's ``q0`` vector of the joints (not of
``joint``, which is no port); ``joint[1].origin_xyz[3]`` is element (1, 3) of
``joint.origin_xyz``; ``x`` is its own base, with no index. A part may be a quoted name
(FMI's q-name, Modelica's quoted identifier), which may hold dots and brackets:
``monitor.'u.norm'`` is one name of two parts. The scalar ports of a base
name, in index order, are what a vector name expands to (``expand``, below), and what a
list of values is spread over (parameters, start values).

A malformed name (an empty part, an index that is not an unsigned integer, a bracket
without its pair, text after an index) is a ``ValueError``; a caller that reads names it
did not write (an FMU's variables) treats such a name as a base of its own.
"""
from __future__ import annotations

import difflib
import re
from dataclasses import dataclass
from collections.abc import Mapping
from functools import lru_cache

# one part: a name without dots, brackets or quotes, or a quoted name ('u.norm', with
# backslash escapes), then at most one index, [3] or [2,5]; then a dot or the end
_PART = re.compile(r"([^.\[\]']+|'(?:[^'\\]|\\.)+')(?:\[(\d+(?:,\d+)*)\])?(\.|\Z)")


@dataclass(frozen=True)
class PortName:
    """A parsed port name: ``joint[2].q0`` is ``PortName("joint.q0", (2,))``."""
    base: str
    index: tuple[int, ...] = ()

    @property
    def indexed(self) -> bool:
        return bool(self.index)


@lru_cache(maxsize=None)
def port_name(name: str) -> PortName:
    """The base name and index of a port name (module docstring); a ValueError for a
    malformed one. Cached: a run parses ~150 names against every port of a component."""
    if not isinstance(name, str):
        raise ValueError(f"{name!r} is not a port name")
    bases, index, at = [], [], 0
    while True:
        m = _PART.match(name, at)
        if m is None or (m.group(3) == "." and m.end() == len(name)):
            raise ValueError(f"{name!r} is not a port name (parts like x, x[1], x[1,2] or 'quoted', joined by dots)")
        bases.append(m.group(1))
        if m.group(2):
            index += [int(i) for i in m.group(2).split(",")]
        at = m.end()
        if at == len(name):
            return PortName(".".join(bases), tuple(index))


def base_name(name: str) -> str:
    """``joint[2].q0`` -> ``joint.q0``; ``tau[1]`` -> ``tau``; a malformed name is itself
    (a name an FMU declares but that does not follow the structured convention)."""
    try:
        return port_name(name).base
    except ValueError:
        return name


def element_index(name: str) -> tuple[int, ...]:
    """``joint[1].origin_xyz[3]`` -> (1, 3); () for a scalar or a malformed name."""
    try:
        return port_name(name).index
    except ValueError:
        return ()


def split_instance(text: str) -> tuple[str, str]:
    """``arm.joint[2].q0`` -> ("arm", "joint[2].q0"), unchecked: the split alone, for
    names this program wrote itself (a trace's columns)."""
    instance, _, port = text.partition(".")
    return instance, port


def split_port_ref(text: str) -> tuple[str, str]:
    """``arm.joint[2].q0`` -> ("arm", "joint[2].q0"): split once at the first dot; a
    ValueError if either side is empty or the port is not a port name."""
    if not isinstance(text, str):
        raise ValueError(f"{text!r} is not 'instance.port'")
    instance, port = split_instance(text)
    if not instance or not port or not valid_instance_name(instance):
        raise ValueError(f"{text!r} is not 'instance.port'")
    try:
        port_name(port)
    except ValueError:
        raise ValueError(f"{text!r} is not 'instance.port': {port!r} is not a port name") from None
    return instance, port


# an instance name is what a reference splits off at its first dot: no dot, bracket or
# quote in it; and no control character, since a name is a column of results.csv and an
# attribute of an SSD (also the scenario's JSON Schema's pattern for the names under [instances])
INSTANCE_NAME = r"^[^.\[\]'\x00-\x1f\x7f]+$"


def valid_instance_name(name: str) -> bool:
    """Whether `name` can name an instance (``INSTANCE_NAME``)."""
    return re.fullmatch(INSTANCE_NAME, name) is not None


def field_path(text: str) -> tuple[str, ...]:
    """A dotted path to a scenario field as its keys: split at every dot, except that
    the name after ``instances.NAME.parameters.`` is one key, a port name that may hold
    dots (``instances.arm.parameters.joint[1].q0`` -> ("instances", "arm", "parameters",
    "joint[1].q0"))."""
    keys = text.split(".")
    if len(keys) > 4 and keys[0] == "instances" and keys[2] == "parameters":
        return (*keys[:3], ".".join(keys[3:]))
    return tuple(keys)


def resolve(ports: Mapping, name: str, causalities: tuple[str, ...] | None = None, what: str = "port") -> list[str]:
    """The scalar ports `name` stands for among `ports` (an instance's declared ports, its
    model description's variables), matched exactly: a declared name is itself, a
    vector's base name its elements in index order (``expand``). Otherwise a ValueError,
    ``no port 'lowpass.y_nrom' (did you mean 'lowpass.y_norm'?)`` (``no {what}``), with
    the near misses among the ports of `causalities` (all if None)."""
    names = expand(ports, name)
    if names:
        return names
    raise ValueError(f"no {what} {name!r}{near_misses(ports, name, causalities)}")


def near_misses(ports: Mapping, name: str, causalities: tuple[str, ...] | None = None) -> str:
    """`` (did you mean 'a', 'b'?)`` for the declared names and base names closest to
    `name` (difflib), or ``""``."""
    candidates = [p for p, info in ports.items()
                  if causalities is None or getattr(info, "causality", None) in causalities]
    candidates = list(dict.fromkeys([*candidates, *map(base_name, candidates)]))
    close = difflib.get_close_matches(name, candidates, n=3, cutoff=0.6)
    return f" (did you mean {', '.join(map(repr, close))}?)" if close else ""


def expand(ports: Mapping, name: str) -> list[str]:
    """The scalar port names behind `name`: ``q`` -> ``q[1], q[2]``; ``joint.q0`` ->
    ``joint[1].q0, joint[2].q0``; a matrix ``J`` -> ``J[1,1], J[1,2], ...`` row by row; a
    scalar or an indexed name -> itself. Empty if unknown."""
    if name in ports:
        return [name]
    return list(_by_base_name(ports).get(name, ()))


_BASE_INDEX: dict[int, tuple[dict, dict[str, tuple[str, ...]], int]] = {}


def _by_base_name(ports: Mapping) -> dict[str, tuple[str, ...]]:
    """base name -> its scalar ports in index order, once per ports table: a run expands
    ~150 names, and a scan of every port per name was ~1 ms of a 6 ms run. Keyed by the
    table's identity (the entry keeps it alive, so the id is not reused while cached);
    a table is not changed once a component has given it out (an FMU's is read-only)."""
    hit = _BASE_INDEX.get(id(ports))
    if hit is not None and hit[0] is ports and len(ports) == hit[2]:
        return hit[1]
    groups: dict[str, list[str]] = {}
    for p in ports:
        groups.setdefault(base_name(p), []).append(p)
    index = {b: tuple(sorted(v, key=element_index)) for b, v in groups.items()}
    if len(_BASE_INDEX) >= 256:
        _BASE_INDEX.clear()
    _BASE_INDEX[id(ports)] = (ports, index, len(ports))
    return index
