"""Where the engine finds what it does not carry: the built FMUs, the native stepping
library and the scenario files. The installed package does not depend on a checkout's
layout; each is looked up in a documented order:

1. an environment variable (``EXO_COSIM_FMU_DIR``, ``EXO_COSIM_LIB_DIR``,
   ``EXO_COSIM_SCENARIO_DIR``): when set, only there;
2. the ``build/`` (or ``scenarios/``) folder of the current directory;
3. the same folder of the source tree this package was installed from (an editable
   install, as ``make`` does).

A missing FMU or scenario folder is a ``NotFoundError`` naming every place looked in.
The native library is optional: without it the master steps in Python.
"""
from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from .errors import NotFoundError

FMU_DIR_ENV, LIB_DIR_ENV, SCENARIO_DIR_ENV = "EXO_COSIM_FMU_DIR", "EXO_COSIM_LIB_DIR", "EXO_COSIM_SCENARIO_DIR"
SOURCE_TREE = Path(__file__).resolve().parents[2]
NATIVE_LIBRARY = "libstepper.so"


def _candidates(env: str, relative: str) -> list[Path]:
    return list(_places(os.environ.get(env) or None, os.getcwd(), relative))


@lru_cache(maxsize=64)
def _places(env_value: str | None, cwd: str, relative: str) -> tuple[Path, ...]:
    """Resolved once per setting and working directory: a sweep's worker looks up its
    folders several times a run, and resolving the paths each time was ~1 ms a run."""
    if env_value:
        return (Path(env_value).expanduser(),)
    found = [Path(cwd) / relative, SOURCE_TREE / relative]
    return tuple(dict.fromkeys(p.resolve() for p in found))


def _is(place: Path, kind: str) -> bool:
    """``place.is_dir()`` / ``is_file()``, False for a path the OS refuses to look up
    (a name too long in the environment variable, a loop): the error lists it."""
    try:
        return getattr(place, kind)()
    except (OSError, ValueError):
        return False


def _first_dir(env: str, relative: str, what: str, hint: str) -> Path:
    places = _candidates(env, relative)
    for place in places:
        if _is(place, "is_dir"):
            return place
    raise NotFoundError(f"no {what} folder: looked in {', '.join(map(str, places))} "
                        f"(set {env}, or {hint})")


def fmu_dir() -> Path:
    """The folder of the built FMUs (``<name>.fmu``)."""
    return _first_dir(FMU_DIR_ENV, "build/fmus", "FMU", "build them with `make fmus`")


def fmu_search_note() -> str:
    """Where FMUs are looked for, for error messages."""
    return f"{FMU_DIR_ENV} or {' then '.join(map(str, _candidates(FMU_DIR_ENV, 'build/fmus')))}"


def native_library(name: str = NATIVE_LIBRARY) -> Path | None:
    """A built C library of the project's (by default the C stepping loop), or None when
    it is not built (for the stepping loop: the Python loop is used)."""
    for place in _candidates(LIB_DIR_ENV, "build/lib"):
        if _is(place / name, "is_file"):
            return place / name
    return None


def scenario_dir() -> Path:
    """The folder of the scenario files (``<name>.toml``)."""
    return _first_dir(SCENARIO_DIR_ENV, "scenarios", "scenario", "pass a scenario file's path")


def native_source() -> Path:
    """The C source of the native stepping library (``native/stepper.c``), for a worker
    that has to build the library for its own platform."""
    return Path(__file__).resolve().parent / "native" / "stepper.c"


def search_environment(*, fmus: str | Path | None = None, scenarios: str | Path | None = None,
                       library: str | Path | None = None) -> dict[str, str]:
    """The environment variables that make the engine look only in these places (1.
    above): the folder of the built FMUs, of the scenario files, and the native library
    itself (``<folder>/libstepper.so``; its folder is what is set). A place not given
    is not set."""
    env = {}
    if fmus is not None:
        env[FMU_DIR_ENV] = str(fmus)
    if scenarios is not None:
        env[SCENARIO_DIR_ENV] = str(scenarios)
    if library is not None:
        env[LIB_DIR_ENV] = str(Path(library).parent)
    return env
