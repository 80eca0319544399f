"""A whole scenario as one FMI 2.0 co-simulation FMU (``exo-cosim export-fmu``).

The FMU's binary is our master's algorithm (``native/stepper.c``, the very source the
orchestrator's loops run) over the scenario's FMUs, which ship unpacked in its
``resources/``; its FMI entry points are the glue of ``fmus/common`` (``native/system/``).
Its ports:

- parameters: ``step_size`` (the macro step) and every parameter the scenario (and its
  extensions' preparation) sets, as ``instance.name``, plus those named with
  ``parameters``;
- inputs: the scenario's open inputs, ``instance.port``;
- outputs: the scenario's recorded signals (what its extensions read and its
  ``[record]``), or the ``outputs`` given, ``instance.port``.

The inner order is the Gauss-Seidel order our master derives (or Jacobi), and
initialization is our master's (``stepper_initialize``): inside initialization mode,
inputs and outputs propagate through the order until a pass changes no signal (at least
two passes, at most one per inner FMU more).
Each output's dependencies are the inputs it reaches through the inner FMUs' declared
direct feedthroughs and the connections. The variables, the XML and the docs are
rendered by fmugen, like every FMU's; the wiring is a generated C header, and the
binary is compiled here, with the C compiler the FMUs are built with.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import fmpy

from . import graph
from .execution import prepare, record_list, require_simulation
from .errors import CosimError, ScenarioError
from .recorder import atomic_path
from .scenario import PortRef, Scenario

ROOT = Path(__file__).resolve().parents[2]
COMMON = ROOT / "fmus" / "common"
NATIVE = Path(__file__).resolve().parent / "native"
SYSTEM_SRC = NATIVE / "system"
CFLAGS = ["-std=c99", "-D_POSIX_C_SOURCE=200809L", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-O3", "-fPIC",
          "-shared", "-fvisibility=hidden"]
SOURCES = ["system_glue.c", "system_fmu.c"]  # compiled; the rest are included
C_TYPES = {"Real": "VT_REAL", "Integer": "VT_INTEGER", "Boolean": "VT_BOOLEAN"}


def _fmugen():
    if str(COMMON) not in sys.path:
        sys.path.insert(0, str(COMMON))
    import fmugen
    return fmugen


def fmi_headers() -> Path:
    return Path(fmpy.__file__).parent / "c-code"


@dataclass
class Wiring:
    """Everything the C side needs, in stepping order."""
    order: list[str]
    signals: list[tuple[str, str]]          # (instance, output) per signal slot, then top inputs
    inputs: dict[str, list[tuple[int, int]]]  # instance -> (inner vr, signal slot)
    outputs: dict[str, list[int]]           # instance -> inner vrs of its signal block


def _c_name(i: int, name: str) -> str:
    return name if re.fullmatch(r"[A-Za-z_]\w*", name) else f"v{i}_" + re.sub(r"\W", "_", name)


def build_model(scenario: Scenario, outputs: list[str] | None = None, parameters: list[str] | None = None):
    """The fmugen Model of the scenario FMU, its wiring and its system (terminated)."""
    fmugen = _fmugen()

    class SystemVariable(fmugen.Variable):
        """One scalar port of the system: structured names need their own C names."""
        index: int = 0

        @property
        def c_name(self) -> str:
            return _c_name(self.index, self.name)

    require_simulation(scenario)
    system = graph.build(scenario, prepare(scenario).parameters)
    try:
        ports = system.ports
        connected = {(d, i): (s, o) for s, o, d, i in system.connections}
        open_inputs = [(n, p) for n in system.order for p, info in ports[n].items()
                       if info.causality == "input" and (n, p) not in connected and info.type == "Real"]
        refs = outputs if outputs is not None else record_list(scenario)
        top_out = []
        for ref in refs:
            top_out += system.signal(PortRef.parse(ref, scenario.source, "--output") if isinstance(ref, str) else ref)
        top_out = list(dict.fromkeys(top_out))
        if not top_out:
            raise ScenarioError(scenario.source, "record", "the scenario FMU needs outputs: record signals, or "
                                "name them with --output")
        exposed = {(n, p): v for n, params in system.parameters.items() for p, v in params.items()
                   if ports[n][p].causality == "parameter" and ports[n][p].type in C_TYPES}
        for ref in parameters or []:
            parsed = PortRef.parse(ref, scenario.source, "--parameter")
            inst, name = parsed.instance, parsed.port
            names = graph.expand(ports.get(inst, {}), name)
            if not names or any(ports[inst][x].causality != "parameter" or ports[inst][x].type not in C_TYPES
                                for x in names):
                raise ScenarioError(scenario.source, "--parameter", f"{ref} is not a Real, Integer or Boolean "
                                    "parameter of an instance")
            for x in names:
                exposed.setdefault((inst, x), ports[inst][x].start)
        start_of = {(n, p): system.parameters[n].get(p, ports[n][p].start) for n, p in open_inputs}

        # signals: each instance's needed outputs as one block, in order; then the top inputs
        needed = {so for so in connected.values()} | {src for _, src in top_out}
        signals, wiring_out = [], {}
        for n in system.order:
            block = [p for p in ports[n] if (n, p) in needed]
            wiring_out[n] = block
            signals += [(n, p) for p in block]
        slot = {sp: k for k, sp in enumerate(signals)}
        for n, p in open_inputs:
            slot[("<input>", f"{n}.{p}")] = len(signals)
            signals.append(("<input>", f"{n}.{p}"))
        components = system.components
        vr_of = {n: {v.name: v.valueReference for v in components[n].model_description.modelVariables}
                 for n in system.order}
        wiring = Wiring(system.order, signals,
                        {n: [(vr_of[n][i], slot[connected[(n, i)]] if (n, i) in connected
                              else slot[("<input>", f"{n}.{i}")])
                             for i in ports[n] if (n, i) in connected or (n, i) in open_inputs] for n in system.order},
                        {n: [vr_of[n][p] for p in wiring_out[n]] for n in system.order})

        # which top inputs reach each top output, at communication points and in initialization
        def reach(initial: bool) -> dict[tuple[str, str], set[str]]:
            deps = {}
            for n in system.order:
                md = components[n].model_description
                unknowns = md.initialUnknowns if initial else md.outputs
                for u in unknowns:
                    deps[(n, u.variable.name)] = {(n, d.name) for d in (u.dependencies or [])}
            memo: dict = {}

            def sources(n, p):  # the top inputs behind an inner output
                if (n, p) in memo:
                    return memo[(n, p)]
                memo[(n, p)] = set()
                found = set()
                for dn, di in deps.get((n, p), ()):
                    if (dn, di) in connected:
                        found |= sources(*connected[(dn, di)])
                    elif (dn, di) in open_inputs:
                        found.add(f"{dn}.{di}")
                memo[(n, p)] = found
                return found
            return {src: sources(*src) for _, src in top_out}
        feed, initial_feed = reach(False), reach(True)

        variables, vr = [], 0

        def add(name, vtype, causality, info=None, start=None, feedthrough=(), initial=(), description=""):
            nonlocal vr
            v = SystemVariable(name=name, type=vtype, dims=[], causality=causality,
                               variability="fixed" if causality == "parameter" else
                               ("continuous" if vtype == "Real" else "discrete"),
                               unit=info.unit if info else None, start=[] if start is None else [start],
                               min=info.min if info else None, max=info.max if info else None,
                               description=description, feedthrough=sorted(feedthrough),
                               initial_feedthrough=sorted(initial), first_vr=vr)
            v.index = vr
            variables.append(v)
            vr += 1
            return v

        h = scenario.step_size
        add("step_size", "Real", "parameter", start=float(h), description="Macro step of the master, s")
        variables[0].unit, variables[0].min = "s", 0.0
        params = []
        for (n, p), value in exposed.items():
            info = ports[n][p]
            cast = {"Real": float, "Integer": int, "Boolean": lambda x: int(bool(x))}[info.type]
            v = add(f"{n}.{p}", info.type, "parameter", info, cast(value), description=f"{n}'s parameter {p}")
            params.append((v, system.order.index(n), vr_of[n][p]))
        top_in = []
        for n, p in open_inputs:
            v = add(f"{n}.{p}", "Real", "input", ports[n][p], float(start_of[(n, p)]),
                    description=f"{n}'s input {p}, open in the scenario")
            top_in.append((v, slot[("<input>", f"{n}.{p}")]))
        outs = []
        for label, src in top_out:
            info = ports[src[0]][src[1]]
            v = add(label, "Real", "output", info, feedthrough=feed[src], initial=initial_feed[src],
                    description=f"{src[0]}.{src[1]}")
            outs.append((v, slot[src]))
        guid_extra = repr((system.order, system.connections, scenario.algorithm,
                           [components[n].guid for n in system.order]))
        paths = {n: components[n].path for n in system.order}
        identifiers = {n: components[n].model_description.coSimulation.modelIdentifier for n in system.order}
        guids = {n: components[n].guid for n in system.order}
    finally:
        system.terminate()

    mid = re.sub(r"\W", "_", scenario.name) + "_scenario"
    doc = (f"<p>The scenario {scenario.name} ({scenario.description}) as one FMU: our master loop over "
           f"{len(wiring.order)} FMUs in the order {', '.join(wiring.order)} "
           f"({scenario.algorithm}), macro step {h!r} s.</p>")
    model = fmugen.Model(
        table_path=Path(scenario.source) if scenario.source else Path(f"{scenario.name}.toml"), fmu_dir=SYSTEM_SRC,
        name=mid, variant=mid, description=f"Scenario {scenario.name}: {scenario.description}", version="0.1.0",
        dims={}, sources=[], default_experiment={"startTime": 0.0, "stopTime": float(scenario.stop_time),
                                                  "stepSize": float(h)},
        variables=variables, internal_step="step_size", doc_fragment=doc, fmu_state=False,
        common_sources=False, guid_extra=guid_extra)
    inner = {"paths": paths, "identifiers": identifiers, "guids": guids}
    return model, wiring, {"params": params, "inputs": top_in, "outputs": outs, "jacobi": scenario.algorithm == "jacobi",
                           **inner}


def _c_array(ctype: str, name: str, values: list[str]) -> str:
    body = ", ".join(values) if values else "0"
    return f"static const {ctype} {name}[] = {{{body}}};\n"


def render_config(model, wiring: Wiring, ports: dict) -> str:
    """system_config.h: the wiring as C tables (see system_fmu.c)."""
    folders = {n: Path(ports["paths"][n]).stem for n in wiring.order}
    lines = ["/* Generated by orchestrator/cosim/fmu_export.py. Do not edit. */",
             "#ifndef SYSTEM_CONFIG_H", "#define SYSTEM_CONFIG_H", "#include <stddef.h>", '#include "model_vars.h"',
             "typedef struct { const char *name, *folder, *model_identifier, *guid; size_t in_first, n_in, "
             "out_first, n_out; } SysInner;",
             "typedef struct { size_t offset; long signal; } SysLink;",
             "typedef struct { size_t offset; int type; int inner; unsigned vr; unsigned system_vr; } SysParam;",
             f"#define SYS_N_INNER {len(wiring.order)}", f"#define SYS_N_SIGNALS {len(wiring.signals)}",
             f"#define SYS_JACOBI {int(ports['jacobi'])}"]
    inner, in_vr, in_index, out_vr = [], [], [], []
    out_first = 0
    for n in wiring.order:
        ins, outs = wiring.inputs[n], wiring.outputs[n]
        inner.append(f'{{"{n}", "{folders[n]}", "{ports["identifiers"][n]}", "{ports["guids"][n]}", '
                     f"{len(in_vr)}, {len(ins)}, {out_first}, {len(outs)}}}")
        in_vr += [str(v) for v, _ in ins]
        in_index += [str(s) for _, s in ins]
        out_vr += [str(v) for v in outs]
        out_first += len(outs)
    lines.append(f"#define SYS_N_IN {len(in_vr)}")
    lines.append(_c_array("SysInner", "SYS_INNER", inner).rstrip())
    lines.append(_c_array("unsigned", "SYS_IN_VR", in_vr).rstrip())
    lines.append(_c_array("long", "SYS_IN_INDEX", in_index).rstrip())
    lines.append(_c_array("unsigned", "SYS_OUT_VR", out_vr).rstrip())
    off = lambda v: f"offsetof(ModelVariables, {v.c_name})"  # noqa: E731
    lines.append(f"#define SYS_N_TOP_IN {len(ports['inputs'])}")
    lines.append(_c_array("SysLink", "SYS_TOP_IN", [f"{{{off(v)}, {s}}}" for v, s in ports["inputs"]]).rstrip())
    lines.append(f"#define SYS_N_TOP_OUT {len(ports['outputs'])}")
    lines.append(_c_array("SysLink", "SYS_TOP_OUT", [f"{{{off(v)}, {s}}}" for v, s in ports["outputs"]]).rstrip())
    lines.append(f"#define SYS_N_PARAMS {len(ports['params'])}")
    lines.append(_c_array("SysParam", "SYS_PARAMS", [f"{{{off(v)}, {C_TYPES[v.type]}, {j}, {vr}, {v.first_vr}}}"
                                                     for v, j, vr in ports["params"]]).rstrip())
    lines += ["#endif", ""]
    return "\n".join(lines)


def export(scenario: Scenario, out: Path, *, outputs: list[str] | None = None,
           parameters: list[str] | None = None, cc: str | None = None) -> Path:
    """Write `scenario` as one co-simulation FMU at `out` (atomically)."""
    fmugen = _fmugen()
    model, wiring, ports = build_model(scenario, outputs, parameters)
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="exo_cosim_fmu_") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        (src / "model_vars.h").write_text(fmugen.render_header(model))
        (src / "system_config.h").write_text(render_config(model, wiring, ports))
        for f in list(SYSTEM_SRC.iterdir()) + [NATIVE / "stepper.c"] + \
                [COMMON / n for n in ("fmu_glue.c", "fmu_glue.h", "fmu_types.h")]:
            if f.suffix in (".c", ".h"):
                shutil.copy(f, src / f.name)
        model.sources = list(SOURCES)
        model.fmu_dir = src
        binary = Path(tmp) / f"{model.variant}.so"
        cmd = [cc or os.environ.get("CC", "cc"), *CFLAGS, f"-I{src}", f"-I{fmi_headers()}", "-o", str(binary),
               *[str(src / s) for s in SOURCES], "-ldl", "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise CosimError(f"compiling the scenario FMU failed:\n{' '.join(cmd)}\n{proc.stderr[-4000:]}")
        with atomic_path(out) as target:
            with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("modelDescription.xml", fmugen.render_model_description(model))
                z.write(binary, f"binaries/linux64/{model.variant}.so")
                z.writestr("documentation/index.html", fmugen.render_documentation(model))
                for f in sorted(src.iterdir()):
                    z.write(f, f"sources/{f.name}")
                for path in dict.fromkeys(ports["paths"].values()):
                    with zipfile.ZipFile(path) as inner:
                        for item in inner.infolist():
                            if not item.is_dir():
                                z.writestr(f"resources/{Path(path).stem}/{item.filename}", inner.read(item))
    return out
