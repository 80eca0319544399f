"""The master against a reference written from docs/time-and-stepping.md, not from
orchestrator/cosim/master.py or native/stepper.c.

The reference drives the very same FMU instances through the component interface
(set_inputs, step, get_outputs), in the documented way:

- initialization: every component enters initialization mode; inputs and outputs are
  propagated through the order (each component's inputs set from the latest outputs of
  its sources, then its outputs read; an output not read yet counts as 0, a choice the
  document leaves open) until a pass changes no output, at least twice and at most once
  per component more; every input is set once more; every component leaves
  initialization mode, and its outputs are read again;
- Gauss-Seidel: at t_k = k h, in the derived order, each component's inputs are set from
  its sources' latest outputs, it steps, and its outputs are read;
- Jacobi: every component's inputs are set from the outputs at t_k, then all step, then
  all outputs are read.

The master's C algorithm (native/stepper.c) in chunks of steps (the native engine) and
one step at a time (the Python loop), and the master's Python copy of it (what steps a
system with a component that is not an FMU, and any run without the native library),
must give the same numbers to the bit, in both algorithms, on EX3 (a broken feedthrough
cycle) and EX4 (the estimator); and the same among themselves on every shipped
scenario. The scenario runs 0.3 s; what is compared is every connected output at every
step."""
import numpy as np
import pytest

from orchestrator.cosim import graph, load, master, native, paths
from orchestrator.cosim.errors import CosimError
from orchestrator.cosim.execution import prepare, record_list, require_simulation

SECONDS = 0.3


def scenario(name, algorithm, seconds=SECONDS):
    """A short run; the humans tremble, so that their force is not zero at t = 0, and the
    master arm starts 5 cm off the target, in its robot region, so that its controller's
    torque at t = 0 is not zero either (what the initial propagation has to carry)."""
    sc = load(name)
    humans = [n for n, inst in sc.instances.items() if "human_hand" in str(inst.fmu)]
    return sc.with_overrides({"scenario.stop_time": seconds, "scenario.algorithm": algorithm,
                              ("instances", "arm_m", "parameters", "joint.q0"): [0.49731232 + 0.12, 1.56130958],
                              **{f"instances.{h}.parameters.tremor_amplitude": 0.5 for h in humans}})


def connected_outputs(system):
    return sorted({f"{s}.{o}" for s, o, _, _ in system.connections})


def reference_run(sc, passes=None, also=()):
    """The documented algorithm on a freshly built system: (labels, rows of every
    connected output and of the outputs `also` names, one row per communication point).
    `passes`: None, the documented fixed point; or that many passes and no more, without
    setting the inputs once more (the masters before issue 25: the scenario FMU made 2)."""
    system = graph.build(sc, {})
    try:
        order, comps, h = system.order, system.components, sc.step_size
        steps = int(round(sc.stop_time / h))
        jacobi = sc.algorithm == "jacobi"
        inputs = {n: [(i, (s, o)) for s, o, d, i in system.connections if d == n] for n in order}
        outputs = {n: sorted({o for s, o, _, _ in system.connections if s == n} |
                             {ref.split(".", 1)[1] for ref in also if ref.split(".", 1)[0] == n}) for n in order}
        in_h = {n: comps[n].resolve([i for i, _ in inputs[n]]) for n in order}
        out_h = {n: comps[n].resolve(outputs[n]) for n in order}
        value: dict[tuple[str, str], float] = {(n, o): 0.0 for n in order for o in outputs[n]}

        def set_inputs(n):
            if inputs[n]:
                comps[n].set_inputs(in_h[n], np.array([value[src] for _, src in inputs[n]]))

        def get_outputs(n):
            if outputs[n]:
                value.update(zip([(n, o) for o in outputs[n]], comps[n].get_outputs(out_h[n])))

        for n in order:
            comps[n].enter_initialization(0.0, sc.stop_time)
        for k in range(max(2, len(order) + 1) if passes is None else passes):
            before = dict(value)
            for n in order:
                set_inputs(n)
                get_outputs(n)
            if passes is None and k >= 1 and before == value:
                break
        for n in order if passes is None else ():
            set_inputs(n)
        for n in order:
            comps[n].exit_initialization()
        for n in order:
            get_outputs(n)
        expanded = sorted(value)
        rows = [[value[k] for k in expanded]]
        for k in range(steps):
            t = k * h
            if jacobi:
                for n in order:
                    set_inputs(n)
                for n in order:
                    comps[n].step(t, h)
                for n in order:
                    get_outputs(n)
            else:
                for n in order:
                    set_inputs(n)
                    comps[n].step(t, h)
                    get_outputs(n)
            rows.append([value[k] for k in expanded])
        return [f"{s}.{o}" for s, o in expanded], np.array(rows)
    finally:
        system.terminate()


ENGINES = ("native", "python", "python copy")


def master_run(sc, engine, parameters=None, record=None):
    """A run of the master; engine "python copy": the Python loop as if the native library
    were not built, so that the master's Python copy of stepper.c steps it."""
    system = graph.build(sc, parameters or {})
    try:
        with pytest.MonkeyPatch.context() as m:
            if engine == "python copy":
                m.setattr(native, "available", lambda: False)
            return master.run(system, record or connected_outputs(system), progress=False, engine=engine.split()[0])
    finally:
        system.terminate()


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("name", ["EX3", "EX4"])
def test_every_loop_is_the_documented_algorithm(name, algorithm):
    sc = scenario(name, algorithm)
    labels, expected = reference_run(sc)
    for engine in ENGINES:
        trace = master_run(sc, engine)
        assert trace.engine == engine.split()[0] and trace.algorithm == algorithm
        got = np.column_stack([trace[label] for label in labels])
        assert got.shape == expected.shape
        bad = np.argwhere(got != expected)
        assert bad.size == 0, (f"{name} {algorithm} {engine}: first difference at step {bad[0][0]}, "
                               f"{labels[bad[0][1]]}: {got[tuple(bad[0])]!r} != {expected[tuple(bad[0])]!r}")
    # and the run is not trivial: the arms moved and the algorithms differ
    assert np.max(np.abs(expected[-1] - expected[0])) > 1e-3


def test_gauss_seidel_and_jacobi_differ_where_the_order_matters():
    """A master that ignored the algorithm (or the order) would pass the comparisons above
    only if the two references were the same; they are not."""
    _, gs = reference_run(scenario("EX3", "gauss-seidel"))
    _, jac = reference_run(scenario("EX3", "jacobi"))
    assert np.max(np.abs(gs[1:] - jac[1:])) > 0


def test_one_pass_is_not_enough():
    """In EX3 the follower's controller reads the master arm's xdd, which depends
    directly on the master controller's torque, later in the order, so one pass leaves
    the t = 0 row different from the fixed point (and the comparisons above, which
    include that row, tell them apart)."""
    sc = scenario("EX3", "gauss-seidel", seconds=0.01)
    labels, once = reference_run(sc, passes=1)
    _, fixed = reference_run(sc)
    differs = [labels[j] for j, (a, b) in enumerate(zip(once[0], fixed[0])) if a != b]
    assert "arm_m.xdd[1]" in differs, "EX3 no longer shows why one pass is not enough"


ARM_F = ("arm_f.qdd[1]", "arm_f.qdd[2]", "arm_f.xdd[1]", "arm_f.xdd[2]", "arm_f.tau_applied[1]", "arm_f.tau_applied[2]")


def test_nor_are_two_ex3_without_fade_in_takes_three():
    """Issue 25: EX3 with the target on from t = 0 starts the master arm off its target;
    arm_f's accelerations and applied torque depend directly on its torque, which ctrl_f
    computes from arm_m's xdd, which depends on ctrl_m's torque, later in the order. Two
    passes (what the scenario FMU made) leave them at their first values (0); the third
    is the fixed point, and every loop of the master makes it."""
    sc = load("EX3").with_overrides({"scenario.stop_time": 0.01, "instances.target.parameters.fade_in": 0.0})
    labels, twice = reference_run(sc, passes=2, also=ARM_F)
    _, fixed = reference_run(sc, also=ARM_F)
    row = dict(zip(labels, fixed[0]))
    assert all(twice[0][labels.index(a)] == 0 != row[a] for a in ARM_F)
    system = graph.build(sc, {})
    try:
        loop = master._initialize(system, set(), sc.stop_time)[3]
        assert (loop.passes, loop.converged) == (3, True)
    finally:
        system.terminate()
    for engine in ENGINES:
        trace = master_run(sc, engine, record=labels)
        got = {label: trace[label][0] for label in labels}
        assert got == row, engine


def shipped_scenarios():
    folder = paths.scenario_dir()
    return sorted(str(p.relative_to(folder)) for p in [*folder.glob("*.toml"), *folder.glob("*/*.toml")]
                  if "[scenario]" in p.read_text())


@pytest.mark.parametrize("name", shipped_scenarios())
def test_the_python_copy_is_the_c_algorithm_on_every_shipped_scenario(name):
    """The master's Python copy of stepper.c against the C, and the C in chunks against
    the C one step at a time: every connected and every recorded signal at every step
    of 0.3 s, bit for bit (the copy steps the FMUs through the component interface, as
    it steps the CAN bridge)."""
    sc = load(paths.scenario_dir() / name)
    try:
        require_simulation(sc)
    except CosimError:
        pytest.skip(f"{name} drives hardware")
    sc = sc.with_overrides({"scenario.stop_time": SECONDS})
    parameters = prepare(sc).parameters
    system = graph.build(sc, parameters)
    try:
        record = sorted(set(connected_outputs(system)) | set(record_list(sc)))
    finally:
        system.terminate()
    traces = {engine: master_run(sc, engine, parameters, record) for engine in ENGINES}
    bits = {engine: np.ascontiguousarray(t.data).view(np.uint64) for engine, t in traces.items()}
    assert traces["native"].engine == "native" and traces["python copy"].engine == "python"
    for engine in ENGINES[1:]:
        bad = np.argwhere(bits[engine] != bits["native"])
        assert bad.size == 0, (f"{name}: {engine} against native, first difference at step {bad[0][0]}, "
                               f"{traces['native'].columns[bad[0][1]]}")
    assert np.ptp(traces["native"].data, axis=0).max() > 0


def test_after_initialization_every_input_equals_its_sources_output():
    """Found by this file: two fixed passes left arm_f's tau at ctrl_f's first-pass torque
    on EX3 (computed with xdd_ref = 0), so arm_f's feedthrough outputs at t = 0 disagreed
    with ctrl_f's recorded torque. The master now propagates to a fixed point."""
    sc = scenario("EX3", "gauss-seidel", seconds=0.01)
    system = graph.build(sc, {})
    try:
        values = master.initial_inputs(system)
        comps = system.components
        stale = {f"{d}.{i}": (comps[d].get_outputs(comps[d].resolve([i]))[0], v) for (d, i), v in values.items()
                 if comps[d].get_outputs(comps[d].resolve([i]))[0] != v}  # fmi2GetReal on the input itself
    finally:
        system.terminate()
    assert not stale, f"inputs (set, source's output) at t = 0: {stale}"
