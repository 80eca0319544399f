"""Scenario files: a topology as data (instances, parameters, connections, the run).

Loading is strict. Every malformed file raises ``ScenarioError`` with the file, the
field and the reason, before any FMU is loaded. The schema (every key is checked; an
unknown key is an error, not ignored)::

    [scenario]      name, description, stop_time (s, > 0), step_size (s, > 0, default 0.001),
                    algorithm ("gauss-seidel" | "jacobi"), notes
    [subjects]      group (1..3), roles ("none" | "fixed" | "auto"), humans (instance names,
                    in role order: master first), calibration (scenario file run alone first
                    when roles = "auto"), calibration_time (s)
    [instances.N]   fmu (name in build/fmus, or a path to a .fmu), backend ("fmu" | "can"),
                    parameters = { name = value | [values] }, open_inputs (inputs
                    deliberately left unconnected, held at their start values),
                    can = { ... } (backend = "can" only: the bus, drives and force
                    sensor of the real arm; schema in ``hw_bridge/config.py``)
    [wiring]        connections = list of ["src.port", "dst.port"]; vector ports expand
                    element-wise
    [arms.ROLE]     arm, controller, human, estimator: instances whose signals the
                    metrics read
    [metrics]       target = "instance.port" (the true target)
    [record]        signals = ["instance.port", ...] recorded besides what metrics need
"""
from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .errors import CosimError

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_DIR = ROOT / "scenarios"
FMU_DIR = ROOT / "build" / "fmus"
SUBJECTS_FILE = SCENARIO_DIR / "subjects.toml"

ALGORITHMS = ("gauss-seidel", "jacobi")
ROLE_MODES = ("none", "fixed", "auto")
BACKENDS = ("fmu", "can")
ARM_KEYS = ("arm", "controller", "human", "estimator")


class ScenarioError(CosimError):
    """A scenario file is malformed. The message names the file, the field and the reason."""

    def __init__(self, source: str | Path, field_name: str, reason: str):
        self.source, self.field, self.reason = str(source), field_name, reason
        super().__init__(f"{source}: {field_name}: {reason}")


@dataclass
class Instance:
    name: str
    fmu: Path
    backend: str = "fmu"
    parameters: dict = field(default_factory=dict)
    open_inputs: list[str] = field(default_factory=list)
    options: dict = field(default_factory=dict)  # backend-specific table (``can`` for "can")


@dataclass
class Subjects:
    group: int
    roles: str
    humans: list[str]
    calibration: Path | None
    calibration_time: float | None


@dataclass
class Scenario:
    """A validated scenario. ``raw`` keeps the parsed table for overrides and export."""
    source: Path
    name: str
    description: str
    stop_time: float
    step_size: float
    algorithm: str
    instances: dict[str, Instance]
    connections: list[tuple[str, str]]
    arms: dict[str, dict[str, str]]
    target: str | None
    record: list[str]
    subjects: Subjects | None
    raw: dict = field(repr=False, default_factory=dict)

    @property
    def steps(self) -> int:
        return int(round(self.stop_time / self.step_size))

    def with_overrides(self, overrides: dict) -> "Scenario":
        """A copy with overrides applied and validated again. Keys are dotted paths, e.g.
        ``{"instances.ctrl_a.parameters.r": 0.01, "scenario.stop_time": 5}``, or tuples of
        keys for names that contain dots (``("instances", "arm", "parameters", "joint.q0")``)."""
        raw = copy.deepcopy(self.raw)
        for path, value in overrides.items():
            node = raw
            keys = list(path) if isinstance(path, tuple) else path.split(".")
            path = ".".join(keys)
            for key in keys[:-1]:
                if not isinstance(node.get(key, {}), dict):
                    raise ScenarioError(self.source, path, f"{key} is not a table")
                node = node.setdefault(key, {})
            node[keys[-1]] = value
        return parse(raw, self.source)


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario file. A bare name is looked up in ``scenarios/``."""
    path = resolve_path(path)
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except FileNotFoundError:
        raise ScenarioError(path, "file", "does not exist (see `exo-cosim list`)") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(path, "TOML", str(e)) from None
    return parse(raw, path)


def resolve_path(path: str | Path) -> Path:
    path = Path(path)
    if not path.exists() and not path.is_absolute() and len(path.parts) == 1:
        candidate = SCENARIO_DIR / (path.name if path.suffix else path.name + ".toml")
        if candidate.exists():
            return candidate
    return path


def list_scenarios() -> list[Path]:
    return sorted(p for p in SCENARIO_DIR.glob("*.toml") if p.name != SUBJECTS_FILE.name)


# ------------------------------------------------------------------ validation helpers
def _table(src, raw, key, required=True) -> dict:
    value = raw.get(key)
    if value is None:
        if required:
            raise ScenarioError(src, key, "missing table")
        return {}
    if not isinstance(value, dict):
        raise ScenarioError(src, key, f"must be a table, got {type(value).__name__}")
    return value


def _no_unknown(src, table: dict, allowed, where: str):
    for key in table:
        if key not in allowed:
            raise ScenarioError(src, f"{where}.{key}" if where else key,
                                f"unknown key (allowed: {', '.join(allowed)})")


def _number(src, table, key, where, *, default=None, positive=False):
    value = table.get(key, default)
    name = f"{where}.{key}"
    if value is None:
        raise ScenarioError(src, name, "missing")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(src, name, f"must be a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        raise ScenarioError(src, name, f"must be finite, got {value}")
    if positive and not value > 0:
        raise ScenarioError(src, name, f"must be > 0, got {value}")
    return float(value)


def _string(src, table, key, where, *, default=None, choices=None):
    value = table.get(key, default)
    name = f"{where}.{key}"
    if value is None:
        raise ScenarioError(src, name, "missing")
    if not isinstance(value, str):
        raise ScenarioError(src, name, f"must be a string, got {type(value).__name__} {value!r}")
    if choices and value not in choices:
        raise ScenarioError(src, name, f"{value!r} is not one of {', '.join(choices)}")
    return value


def _port_ref(src, text, name) -> str:
    if not isinstance(text, str) or text.count(".") != 1 or not all(text.split(".")):
        raise ScenarioError(src, name, f"{text!r} is not 'instance.port'")
    return text


def _fmu_path(src: Path, text: str, name: str) -> Path:
    path = Path(text)
    if path.suffix != ".fmu":
        path = FMU_DIR / f"{text}.fmu"
    elif not path.is_absolute():
        path = (src.parent / path).resolve()
    if not path.is_file():
        hint = "build them with `make fmus`" if path.parent == FMU_DIR else "check the path"
        raise ScenarioError(src, name, f"FMU {path} does not exist ({hint})")
    return path


def _parameters(src, table, where) -> dict:
    params = {}
    for key, value in table.items():
        name = f"{where}.{key}"
        values = value if isinstance(value, list) else [value]
        if not values:
            raise ScenarioError(src, name, "empty list")
        for v in values:
            if not isinstance(v, (bool, int, float, str)):
                raise ScenarioError(src, name, f"must be a number, boolean, string or a list of them, got {v!r}")
            if isinstance(v, float) and not math.isfinite(v):
                raise ScenarioError(src, name, f"must be finite, got {v}")
        params[key] = value
    return params


def parse(raw: dict, source: str | Path = "<scenario>") -> Scenario:
    """Validate a parsed scenario table (see the module docstring for the schema)."""
    src = Path(source)
    _no_unknown(src, raw, ("scenario", "subjects", "instances", "wiring", "arms", "metrics", "record"), "")
    head = _table(src, raw, "scenario")
    _no_unknown(src, head, ("name", "description", "stop_time", "step_size", "algorithm", "notes"), "scenario")
    name = _string(src, head, "name", "scenario")
    description = _string(src, head, "description", "scenario", default="")
    _string(src, head, "notes", "scenario", default="")
    stop_time = _number(src, head, "stop_time", "scenario", positive=True)
    step_size = _number(src, head, "step_size", "scenario", default=1e-3, positive=True)
    steps = round(stop_time / step_size)
    if abs(steps * step_size - stop_time) > 1e-9 * stop_time:
        raise ScenarioError(src, "scenario.stop_time", f"{stop_time} s is not a whole number of {step_size} s steps")
    algorithm = _string(src, head, "algorithm", "scenario", default="gauss-seidel", choices=ALGORITHMS)

    instances = {}
    inst_table = _table(src, raw, "instances")
    if not inst_table:
        raise ScenarioError(src, "instances", "no instances")
    for iname, spec in inst_table.items():
        where = f"instances.{iname}"
        if not isinstance(spec, dict):
            raise ScenarioError(src, where, "must be a table")
        _no_unknown(src, spec, ("fmu", "backend", "parameters", "open_inputs", "can"), where)
        backend = _string(src, spec, "backend", where, default="fmu", choices=BACKENDS)
        options = spec.get("can")
        if backend == "can" and not isinstance(options, dict):
            raise ScenarioError(src, f"{where}.can", "backend = \"can\" needs a can table (bus, drives, force "
                                "sensor; see hw_bridge/config.py)" if options is None else "must be a table")
        if options is not None and backend != "can":
            raise ScenarioError(src, f"{where}.can", "only an instance with backend = \"can\" takes a can table")
        fmu = _fmu_path(src, _string(src, spec, "fmu", where), f"{where}.fmu")
        params = _parameters(src, _table(src, spec, "parameters", required=False), f"{where}.parameters")
        open_inputs = spec.get("open_inputs", [])
        if not (isinstance(open_inputs, list) and all(isinstance(p, str) for p in open_inputs)):
            raise ScenarioError(src, f"{where}.open_inputs", "must be a list of input port names")
        instances[iname] = Instance(iname, fmu, backend, params, list(open_inputs), dict(options or {}))

    connections = []
    wiring = _table(src, raw, "wiring", required=False)
    _no_unknown(src, wiring, ("connections",), "wiring")
    conn_list = wiring.get("connections", [])
    if not isinstance(conn_list, list):
        raise ScenarioError(src, "wiring.connections", "must be a list of [\"src.port\", \"dst.port\"] pairs")
    for i, pair in enumerate(conn_list):
        where = f"wiring.connections[{i}]"
        if not (isinstance(pair, list) and len(pair) == 2):
            raise ScenarioError(src, where, f"must be a pair [\"src.port\", \"dst.port\"], got {pair!r}")
        a, b = (_port_ref(src, p, where) for p in pair)
        for ref in (a, b):
            if ref.split(".")[0] not in instances:
                raise ScenarioError(src, where, f"unknown instance {ref.split('.')[0]!r} in {ref!r}")
        connections.append((a, b))

    arms = {}
    for role, spec in _table(src, raw, "arms", required=False).items():
        where = f"arms.{role}"
        if not isinstance(spec, dict):
            raise ScenarioError(src, where, "must be a table")
        _no_unknown(src, spec, ARM_KEYS, where)
        for key in ("arm", "controller"):
            if key not in spec:
                raise ScenarioError(src, f"{where}.{key}", "missing")
        for key, inst in spec.items():
            if _string(src, spec, key, where) not in instances:
                raise ScenarioError(src, f"{where}.{key}", f"unknown instance {inst!r}")
        arms[role] = dict(spec)

    metrics = _table(src, raw, "metrics", required=False)
    _no_unknown(src, metrics, ("target",), "metrics")
    target = _port_ref(src, metrics["target"], "metrics.target") if "target" in metrics else None
    if target and target.split(".")[0] not in instances:
        raise ScenarioError(src, "metrics.target", f"unknown instance in {target!r}")

    rec = _table(src, raw, "record", required=False)
    _no_unknown(src, rec, ("signals",), "record")
    signals = rec.get("signals", [])
    if not isinstance(signals, list):
        raise ScenarioError(src, "record.signals", "must be a list of 'instance.port'")
    record = [_port_ref(src, s, f"record.signals[{i}]") for i, s in enumerate(signals)]

    subjects = None
    if "subjects" in raw:
        sub = _table(src, raw, "subjects")
        where = "subjects"
        _no_unknown(src, sub, ("group", "roles", "humans", "calibration", "calibration_time"), where)
        group = sub.get("group")
        if isinstance(group, bool) or not isinstance(group, int) or not 1 <= group <= 3:
            raise ScenarioError(src, "subjects.group", f"must be 1, 2 or 3, got {group!r}")
        roles = _string(src, sub, "roles", where, default="none", choices=ROLE_MODES)
        humans = sub.get("humans")
        if not (isinstance(humans, list) and len(humans) == 2 and all(h in instances for h in humans)):
            raise ScenarioError(src, "subjects.humans", f"must name two human_hand instances, got {humans!r}")
        calibration = None
        if roles == "auto":
            calibration = resolve_path(src.parent / _string(src, sub, "calibration", where))
            if not calibration.is_file():
                raise ScenarioError(src, "subjects.calibration", f"{calibration} does not exist")
        ctime = _number(src, sub, "calibration_time", where, positive=True) if "calibration_time" in sub else None
        subjects = Subjects(group, roles, list(humans), calibration, ctime)

    return Scenario(src, name, description, stop_time, step_size, algorithm, instances, connections,
                    arms, target, record, subjects, raw=copy.deepcopy(raw))


def load_subjects(path: Path = SUBJECTS_FILE) -> dict[str, dict]:
    """The subject profiles: name -> {group, fim, ..., human_hand: {parameters}}."""
    with open(path, "rb") as f:
        table = tomllib.load(f)
    return table["subjects"]


def group_pair(group: int, subjects: dict | None = None) -> list[str]:
    """The two subjects of a group, in file order."""
    subjects = subjects or load_subjects()
    pair = [name for name, s in subjects.items() if s["group"] == group]
    if len(pair) != 2:
        raise ScenarioError(SUBJECTS_FILE, f"group {group}", f"needs exactly two subjects, found {pair}")
    return pair
