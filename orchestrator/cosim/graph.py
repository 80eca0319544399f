"""From a scenario to a wired system: components loaded, every connection and parameter
checked against the components' declared ports, and the Gauss-Seidel order derived.

Everything is checked before the first step, and each error names the scenario field.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .backends import get_backend
from .component import Component, PortInfo
from .errors import ScenarioError
from .extensions import active_extensions
from .fmu import declared_ports
from .portnames import expand, near_misses, resolve
from .scenario import PortRef, Scenario

INT32 = (-2**31, 2**31 - 1)  # fmi2Integer is a C int


def _flatten(value) -> list:
    if isinstance(value, list):
        return [x for v in value for x in _flatten(v)]
    return [value]


@dataclass
class System:
    """Wired components: what the master steps."""
    scenario: Scenario
    components: dict[str, Component]
    connections: list[tuple[str, str, str, str]]  # scalar (src, out, dst, in)
    parameters: dict[str, dict[str, object]]       # instance -> scalar name -> value
    order: list[str]
    order_note: str
    ports: dict[str, dict[str, PortInfo]] = field(repr=False, default_factory=dict)

    def source_of(self, instance: str, port: str) -> tuple[str, str] | None:
        """The (instance, output) that drives an input, or None."""
        for s, o, d, i in self.connections:
            if d == instance and i == port:
                return s, o
        return None

    def signal(self, ref: PortRef | str) -> list[tuple[str, tuple[str, str]]]:
        """The scalars behind 'instance.port' as (label, (instance, output)); an input
        keeps its own label and resolves to the output that drives it."""
        if not isinstance(ref, PortRef):
            ref = PortRef.parse(ref, self.scenario.source, "record")
        inst, port = ref.instance, ref.port
        if inst not in self.ports:
            raise ScenarioError(self.scenario.source, str(ref), f"no instance {inst!r}")
        try:
            names = resolve(self.ports[inst], port, ("output", "input"))
        except ValueError as e:
            raise ScenarioError(self.scenario.source, ref, f"{inst} has {e}") from None
        out = []
        for n in names:
            info = self.ports[inst][n]
            if info.causality == "output":
                out.append((f"{inst}.{n}", (inst, n)))
            elif info.causality == "input" and (src := self.source_of(inst, n)):
                out.append((f"{inst}.{n}", src))
            else:
                raise ScenarioError(self.scenario.source, ref, f"{inst}.{n} is an unconnected {info.causality}; "
                                    "record outputs or connected inputs")
        return out

    def terminate(self) -> None:
        for c in self.components.values():
            c.terminate()


def build(scenario: Scenario, extra_parameters: dict[str, dict] | None = None,
          components: dict[str, Component] | None = None) -> System:
    """Load the scenario's components and check the wiring. `extra_parameters` (instance ->
    parameters, e.g. an extension's preparation) are applied first; the scenario's own parameters win.
    `components` gives ready components for some instances (test doubles) instead of
    loading them; the system owns and terminates them like the rest."""
    given = dict(components or {})
    components = {}
    try:
        for name, inst in scenario.instances.items():
            components[name] = given.pop(name) if name in given else _component(scenario, name, inst)
        if given:
            raise ScenarioError(scenario.source, "instances", f"components given for unknown instances {sorted(given)}")
        system = _wire(scenario, components, extra_parameters or {})
        for name, params in system.parameters.items():
            components[name].set_parameters(params)
        return system
    except BaseException:
        for c in components.values():
            c.terminate()
        raise


def declared(scenario: Scenario, extra_parameters: dict[str, dict] | None = None) -> System:
    """The scenario wired as ``build`` wires it (with `extra_parameters` as it applies
    them), with each FMU instance on its model description's ports
    (``fmu.declared_ports``): nothing is extracted, instantiated or stepped; an instance
    of another backend is made by its backend, as a run makes it. The caller terminates
    the system. Raises the ``ScenarioError`` that the run would raise."""
    stand_ins = {name: _Declared(name, declared_ports(inst.fmu), inst.fmu.name)
                 for name, inst in scenario.instances.items() if inst.backend == "fmu"}
    return build(scenario, extra_parameters, stand_ins)


def check_scenario(scenario: Scenario, extra_parameters: dict[str, dict] | None = None) -> None:
    """The checks a run makes before its first step, without running: the wiring and
    the parameters (with `extra_parameters`, e.g. an extension's preparation) against
    the components' declared ports (``declared``), then each active extension's
    ``check`` on the wired system. Raises the ``ScenarioError`` that the run would raise."""
    system = declared(scenario, extra_parameters)
    try:
        for ext in active_extensions(scenario):
            ext.check(scenario, system)
    finally:
        system.terminate()


class _Declared(Component):
    """An FMU's declared ports, without an instance: what ``check_scenario`` wires."""

    def __init__(self, name: str, ports, what: str):
        self.name, self._ports, self._what = name, ports, what

    def ports(self):
        return self._ports

    def describe(self):
        return self._what

    def resolve(self, names):
        return list(names)

    def set_parameters(self, values):
        pass

    def initialize(self, start_time=0.0, stop_time=None):
        raise RuntimeError("a declared-ports stand-in does not run")

    set_inputs = get_outputs = step = initialize

    def terminate(self):
        pass


def _component(scenario: Scenario, name: str, inst) -> Component:
    return get_backend(inst.backend).create(inst, scenario)


def _wire(scenario: Scenario, components: dict[str, Component], extra: dict[str, dict]) -> System:
    src = scenario.source
    ports = {name: c.ports() for name, c in components.items()}

    connections = []
    driven: dict[tuple[str, str], str] = {}
    for i, (a, b) in enumerate(scenario.connections):
        where = f"wiring.connections[{i}]"
        (si, sp), (di, dp) = (a.instance, a.port), (b.instance, b.port)
        s_names, d_names = expand(ports[si], sp), expand(ports[di], dp)
        for inst, port, names, kind in ((si, sp, s_names, "output"), (di, dp, d_names, "input")):
            if not names:
                hint = components[inst].missing_port_hint(port)
                raise ScenarioError(src, where, f"{inst} ({components[inst].describe()}) has no port {port!r}"
                                    + (f": {hint}" if hint else near_misses(ports[inst], port, (kind,))))
        s_caus = {ports[si][n].causality for n in s_names}
        d_caus = {ports[di][n].causality for n in d_names}
        if s_caus != {"output"}:
            raise ScenarioError(src, where, f"{a} is a {'/'.join(sorted(s_caus))}; a connection starts at an output")
        if d_caus != {"input"}:
            raise ScenarioError(src, where, f"{b} is a{'n' if d_caus == {'output'} else ''} "
                                f"{'/'.join(sorted(d_caus))}; a connection ends at an input")
        if len(s_names) != len(d_names):
            raise ScenarioError(src, where, f"{a} has {len(s_names)} elements but {b} has {len(d_names)}")
        for s_name, d_name in zip(s_names, d_names):
            s_type, d_type = ports[si][s_name].type, ports[di][d_name].type
            if s_type != d_type or s_type != "Real":
                raise ScenarioError(src, where, f"type mismatch: {si}.{s_name} is {s_type}, {di}.{d_name} is {d_type}"
                                    " (connections carry Real signals)")
            if (di, d_name) in driven:
                raise ScenarioError(src, where, f"{di}.{d_name} is already driven by {driven[(di, d_name)]}")
            driven[(di, d_name)] = f"{si}.{s_name}"
            connections.append((si, s_name, di, d_name))

    for name, inst in scenario.instances.items():
        open_inputs = set()
        for port in inst.open_inputs:
            names = expand(ports[name], port)
            if not names or any(ports[name][n].causality != "input" for n in names):
                raise ScenarioError(src, f"instances.{name}.open_inputs", f"{port!r} is not an input of {name}"
                                    + near_misses(ports[name], port, ("input",)))
            open_inputs.update(names)
        for port, info in ports[name].items():
            if info.causality == "input" and (name, port) not in driven and port not in open_inputs:
                raise ScenarioError(src, f"instances.{name}", f"input {port} is not connected; connect it or list it "
                                    "in open_inputs to hold it at its start value")

    parameters = {}
    for name, inst in scenario.instances.items():
        merged = {**extra.get(name, {}), **inst.parameters}
        parameters[name] = _scalar_parameters(src, name, ports[name], merged, set(inst.parameters))

    order, note = derive_order(scenario, ports, connections)
    return System(scenario, components, connections, parameters, order, note, ports)


def _scalar_parameters(src, instance: str, ports: dict[str, PortInfo], params: dict, own: set) -> dict:
    out = {}
    for key, value in params.items():
        where = f"instances.{instance}.parameters.{key}" if key in own else f"prepared parameters for {instance}: {key}"
        try:
            names = resolve(ports, key, ("parameter", "input"), "parameter")
        except ValueError as e:
            raise ScenarioError(src, where, f"{instance} has {e}") from None
        values = _flatten(value)
        if len(values) != len(names):
            raise ScenarioError(src, where, f"{key} has {len(names)} elements; got {len(values)} value(s)")
        for n, v in zip(names, values):
            info = ports[n]
            if info.causality not in ("parameter", "input"):
                raise ScenarioError(src, where, f"{n} is an {info.causality}; only parameters and inputs take values")
            _check_value(src, where, n, info, v)
            out[n] = v
    return out


def _check_value(src, where, name, info: PortInfo, v):
    expected = {"Real": (int, float), "Integer": (int,), "Boolean": (bool,), "String": (str,)}[info.type]
    if isinstance(v, bool) != (info.type == "Boolean") or not isinstance(v, expected):
        raise ScenarioError(src, where, f"{name} is {info.type}, got {type(v).__name__} {v!r}")
    if info.type == "Integer" and not INT32[0] <= v <= INT32[1]:
        raise ScenarioError(src, where, f"{name} = {v} is outside the FMI Integer range [{INT32[0]}, {INT32[1]}]")
    if info.type in ("Real", "Integer"):
        if info.min is not None and v < info.min:
            raise ScenarioError(src, where, f"{name} = {v} is below its minimum {info.min:g}")
        if info.max is not None and v > info.max:
            raise ScenarioError(src, where, f"{name} = {v} is above its maximum {info.max:g}")


def derive_order(scenario: Scenario, ports, connections) -> tuple[list[str], str]:
    """Gauss-Seidel order: a component comes after every component that feeds one of its
    direct-feedthrough inputs (inputs that a connected output depends on), so that
    those outputs are computed from fresh inputs. Ties
    keep the scenario's order. A cycle of feedthrough dependencies between components
    (not necessarily an algebraic loop, e.g. an arm whose xdd depends on the torque of a
    controller that reads the arm's q) is broken before sorting, by dropping the
    dependencies of its earliest-declared component, and the note says so. Breaking it
    first keeps the order of the rest as it would be without the cycle."""
    names = list(scenario.instances)
    consumed = {(s, o) for s, o, _, _ in connections}
    feedthrough_inputs = {n: {d for p, info in ports[n].items() if (n, p) in consumed for d in info.depends_on}
                          for n in names}
    after: dict[str, set[str]] = {n: set() for n in names}
    for s, _, d, i in connections:
        if s != d and i in feedthrough_inputs[d]:
            after[d].add(s)
    notes = []
    while True:  # drop the edges that close cycles, then sort what is left
        order, stuck = _kahn(names, after)
        if stuck is None:
            return order, "; ".join(notes)
        notes.append(f"feedthrough cycle through {', '.join(sorted(after[stuck]))} broken at {stuck}")
        after[stuck] = set()


def _kahn(names: list[str], after: dict[str, set[str]]) -> tuple[list[str], str | None]:
    """Topological order with ties in declaration order, or the earliest-declared node
    that lies on a cycle (a node merely waiting behind a cycle keeps its dependencies)."""
    order, remaining = [], list(names)
    while remaining:
        ready = [n for n in remaining if not (after[n] & set(remaining))]
        if not ready:
            left = set(remaining)
            return order, next(n for n in remaining if _on_cycle(n, after, left))
        order.append(ready[0])
        remaining.remove(ready[0])
    return order, None


def _on_cycle(node: str, after: dict[str, set[str]], among: set[str]) -> bool:
    """Whether `node` reaches itself through the dependencies among `among`."""
    seen, stack = set(), [d for d in after[node] if d in among]
    while stack:
        n = stack.pop()
        if n == node:
            return True
        if n not in seen:
            seen.add(n)
            stack += [d for d in after[n] if d in among]
    return False
