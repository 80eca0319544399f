"""The master against a reference written from docs/time-and-stepping.md, not from
orchestrator/cosim/master.py or native/stepper.c.

The reference drives the very same FMU instances through the component interface
(set_inputs, step, get_outputs), in the documented way:

- initialization: every component enters initialization mode; inputs and outputs are
  propagated **twice** through the order (each component's inputs set from the latest
  outputs of its sources, then its outputs read; an output not read yet counts as 0, a
  choice the document leaves open); every component leaves initialization mode, and its
  outputs are read again;
- Gauss-Seidel: at t_k = k h, in the derived order, each component's inputs are set from
  its sources' latest outputs, it steps, and its outputs are read;
- Jacobi: every component's inputs are set from the outputs at t_k, then all step, then
  all outputs are read.

The master's C loop and its Python loop must give the same numbers to the bit, in both
algorithms, on EX3 (a broken feedthrough cycle) and EX4 (the estimator). The scenario
runs 0.3 s; what is compared is every connected output at every step."""
import numpy as np
import pytest

from orchestrator.cosim import graph, load, master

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


def reference_run(sc, passes=2):
    """The documented algorithm on a freshly built system: (labels, rows of every
    connected output, one row per communication point). `passes`: the initial
    propagation's passes (the documented number is 2)."""
    system = graph.build(sc, {})
    try:
        order, comps, h = system.order, system.components, sc.step_size
        steps = int(round(sc.stop_time / h))
        jacobi = sc.algorithm == "jacobi"
        inputs = {n: [(i, (s, o)) for s, o, d, i in system.connections if d == n] for n in order}
        outputs = {n: sorted({o for s, o, _, _ in system.connections if s == n}) for n in order}
        in_h = {n: comps[n].resolve([i for i, _ in inputs[n]]) for n in order}
        out_h = {n: comps[n].resolve(outputs[n]) for n in order}
        value: dict[tuple[str, str], float] = {(s, o): 0.0 for s, o, _, _ in system.connections}

        def set_inputs(n):
            if inputs[n]:
                comps[n].set_inputs(in_h[n], np.array([value[src] for _, src in inputs[n]]))

        def get_outputs(n):
            if outputs[n]:
                value.update(zip([(n, o) for o in outputs[n]], comps[n].get_outputs(out_h[n])))

        for n in order:
            comps[n].enter_initialization(0.0, sc.stop_time)
        for _ in range(passes):
            for n in order:
                set_inputs(n)
                get_outputs(n)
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


def master_run(sc, engine):
    system = graph.build(sc, {})
    try:
        trace = master.run(system, connected_outputs(system), progress=False, engine=engine)
        return trace
    finally:
        system.terminate()


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("name", ["EX3", "EX4"])
def test_both_loops_are_the_documented_algorithm(name, algorithm):
    sc = scenario(name, algorithm)
    labels, expected = reference_run(sc)
    for engine in ("native", "python"):
        trace = master_run(sc, engine)
        assert trace.engine == engine and trace.algorithm == algorithm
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


def test_initial_values_are_propagated_twice():
    """Inside initialization mode, two passes through the order: in EX3 the follower's
    controller reads the master arm's xdd, which depends directly on the master
    controller's torque, later in the order, so one pass leaves the t = 0 row different
    from two (and the comparisons above, which include that row, tell them apart)."""
    sc = scenario("EX3", "gauss-seidel", seconds=0.01)
    labels, once = reference_run(sc, passes=1)
    _, twice = reference_run(sc)
    differs = [labels[j] for j, (a, b) in enumerate(zip(once[0], twice[0])) if a != b]
    assert "arm_m.xdd[1]" in differs, "EX3 no longer shows why two passes are needed"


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
