"""The orchestrator's topologies, scenario validation, master, metrics, roles and reports."""
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ROOT
from orchestrator import experiments
from orchestrator.cli import main
from orchestrator.cosim import FmuComponent, ScenarioError, graph, load, master, parse
from orchestrator.experiments import metrics
from orchestrator.experiments.regimes import NOMINAL
from orchestrator.experiments.reproduce import EXPERIMENTS, VARIANTS, reproduce
from orchestrator.experiments.subjects import assign_roles

EX2_TEXT = (ROOT / "scenarios" / "EX2.toml").read_text()


def short(name, seconds=3.0, overrides=None, **more):
    return load(name).with_overrides({"scenario.stop_time": seconds, **(overrides or {}), **more})


# ------------------------------------------------------------------ scenario files
def write(tmp_path, text, name="bad.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


MALFORMED = {
    "bad TOML": (EX2_TEXT.replace('name = "EX2"', 'name = "EX2'), "TOML"),
    "wrong type": (EX2_TEXT.replace("stop_time = 20.0", 'stop_time = "long"'), "scenario.stop_time"),
    "unknown key": (EX2_TEXT.replace('algorithm = "gauss-seidel"', 'algorithm = "gauss-seidel"\nsolver = "x"'),
                    "scenario.solver"),
    "missing FMU": (EX2_TEXT.replace('fmu = "target"', 'fmu = "no_such_fmu"'), "instances.target.fmu"),
    "zero stop time": (EX2_TEXT.replace("stop_time = 20.0", "stop_time = 0.0"), "scenario.stop_time"),
    "negative stop time": (EX2_TEXT.replace("stop_time = 20.0", "stop_time = -1.0"), "scenario.stop_time"),
    "bad algorithm": (EX2_TEXT.replace('"gauss-seidel"', '"runge"'), "scenario.algorithm"),
    "unknown instance": (EX2_TEXT.replace('["target.t", "ctrl_a.x_ref"]', '["targt.t", "ctrl_a.x_ref"]'),
                         "wiring.connections[0]"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_scenarios_get_one_line_naming_file_and_field_and_exit_2(tmp_path, capsys, case):
    text, field = MALFORMED[case]
    path = write(tmp_path, text)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and field in err, err
    assert not (tmp_path / "out").exists()


def test_a_missing_fmu_says_how_to_build_it(tmp_path):
    with pytest.raises(ScenarioError, match="make fmus"):
        load(write(tmp_path, EX2_TEXT.replace('fmu = "target"', 'fmu = "no_such_fmu"')))


WIRING = {
    "unknown port": (('["target.t", "ctrl_a.x_ref"]', '["target.q", "ctrl_a.x_ref"]'), "has no port 'q'"),
    "output to output": (('["ctrl_a.tau", "arm_a.tau"]', '["ctrl_a.tau", "arm_a.q"]'), "ends at an input"),
    "input as source": (('["human_a.u", "arm_a.u"]', '["human_a.t", "arm_a.u"]'), "starts at an output"),
    "size mismatch": (('["human_a.u", "arm_a.u"]', '["ctrl_a.P", "arm_a.u"]'), "ctrl_a.P has 1 elements but arm_a.u has 2"),
    "parameter as source": (('["human_a.u", "arm_a.u"]', '["human_a.seed", "arm_a.u"]'), "starts at an output"),
    "driven twice": (('["human_a.u", "arm_a.u"]', '["human_a.u", "arm_a.u"], ["human_b.u", "arm_a.u"]'),
                     "already driven"),
    "unconnected input": (('["human_a.u", "arm_a.u"],', ''), "input u[1] is not connected"),
    "parameter out of bounds": (('parameters = { mode = 0, r = 0.04, r_safe = 0.08 }',
                                 'parameters = { mode = 7, r = 0.04, r_safe = 0.08 }'), "above its maximum"),
    "unknown parameter": (('parameters = { seed = 1, fade_in = 2.0 }', 'parameters = { seeed = 1 }'),
                          "no parameter 'seeed'"),
    "wrong parameter type": (('parameters = { seed = 1, fade_in = 2.0 }', 'parameters = { seed = 1.5 }'),
                             "is Integer"),
    "vector length": (('"joint.q0" = [0.49731232, 1.56130958] }\n\n[instances.ctrl_a]',
                       '"joint.q0" = [0.5] }\n\n[instances.ctrl_a]'), "has 2 elements"),
}


@pytest.mark.parametrize("case", sorted(WIRING))
def test_wiring_errors_are_found_before_anything_runs(tmp_path, case):
    (old, new), message = WIRING[case]
    assert old in EX2_TEXT
    text = EX2_TEXT.replace(old, new, 1)
    sc = load(write(tmp_path, text))
    with pytest.raises(ScenarioError) as err:
        graph.build(sc)
    assert str(sc.source) in str(err.value)
    assert message in str(err.value)


def test_duplicate_instance_names_are_a_toml_error(tmp_path):
    text = EX2_TEXT.replace('[instances.arm_b]', '[instances.arm_a]')
    with pytest.raises(ScenarioError, match="TOML"):
        load(write(tmp_path, text))


def test_parse_rejects_unknown_top_level_tables():
    with pytest.raises(ScenarioError, match="extras: unknown key"):
        parse({"scenario": {"name": "x", "stop_time": 1.0}, "instances": {}, "extras": {}}, "x.toml")


# ------------------------------------------------------------------ wiring and order
def test_ex4_wiring_and_graph_derived_order():
    system = graph.build(short("EX4"))
    try:
        assert system.source_of("ctrl_f", "x_ref[2]") == ("estimator", "t_hat[2]")
        assert system.source_of("ctrl_f", "xdd_ref[1]") == ("estimator", "tdd_hat[1]")
        assert system.source_of("estimator", "f_sensor[1]") == ("arm_m", "f_sensor[1]")
        assert system.source_of("arm_f", "u[2]") == ("human_f", "u[2]")
        order = system.order
        # every component comes after the sources of its direct-feedthrough inputs
        assert order.index("arm_m") < order.index("ctrl_m")
        assert order.index("arm_m") < order.index("estimator") < order.index("ctrl_f")
        assert order.index("arm_f") < order.index("ctrl_f")
        assert system.order_note == ""
    finally:
        system.terminate()


def test_ex3_records_the_broken_feedthrough_cycle():
    system = graph.build(short("EX3"))
    try:
        assert "broken at arm_m" in system.order_note
        assert system.order.index("arm_m") < system.order.index("ctrl_m")
    finally:
        system.terminate()


# ------------------------------------------------------------------ master
def test_time_is_an_integer_count_and_the_step_and_order_are_recorded():
    result = experiments.run(short("EX2", 2.0, **{"scenario.step_size": 0.002}), progress=False)
    np.testing.assert_array_equal(result.trace.time, np.arange(1001) * 0.002)
    assert result.trace.time[-1] == 2.0
    assert result.metadata["step_size"] == 0.002 and result.metadata["steps"] == 1000
    assert result.metadata["order"] == result.trace.order and result.metadata["algorithm"] == "gauss-seidel"
    assert all(v["guid"].startswith("{") for v in result.metadata["fmus"].values())
    assert result.metadata["seeds"]["target"] == {"seed": 1}


def test_native_and_python_loops_give_identical_results():
    sc = short("EX4", 1.0)
    traces = []
    for engine in ("native", "python"):
        system = graph.build(sc, {})
        try:
            traces.append(master.run(system, experiments.record_list(sc), progress=False, engine=engine))
        finally:
            system.terminate()
    assert traces[0].engine == "native" and traces[1].engine == "python"
    np.testing.assert_array_equal(traces[0].data, traces[1].data)


def test_jacobi_is_an_option_and_differs_from_gauss_seidel_by_little():
    gs = experiments.run(short("EX2", 3.0), progress=False)
    jac = experiments.run(short("EX2", 3.0, **{"scenario.algorithm": "jacobi"}), progress=False)
    assert jac.metadata["algorithm"] == "jacobi"
    diff = np.max(np.abs(gs.trace["arm_a.x"] - jac.trace["arm_a.x"]))
    assert 0 < diff < 1e-4


def test_a_failing_component_names_instance_call_and_time():
    # an arm with a cuff too stiff for its step is refused at initialization (5e6 N/m on the
    # 1.5 kg hand: 1826 rad/s against RK4's 500 at 1 ms; within the parameter's bounds, so that
    # the FMU, not the scenario's check of the declared bounds, refuses it)
    sc = short("EX2", 1.0, {("instances", "arm_b", "parameters", "cuff_stiffness"): 5e6})
    with pytest.raises(Exception) as err:
        experiments.run(sc, progress=False)
    assert "arm_b" in str(err.value) and "fmi2" in str(err.value)


# ------------------------------------------------------------------ results on disk
def test_results_are_written_with_metadata(tmp_path):
    out = tmp_path / "ex2"
    assert main(["run", "EX2", "--out", str(out), "--no-progress", "--set", "scenario.stop_time=1.0"]) == 0
    meta = json.loads((out / "metadata.json").read_text())
    rows = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    assert rows.shape[0] == 1001 and meta["scenario"] == "EX2" and meta["git_revision"]
    assert set(json.loads((out / "metrics.json").read_text())["arms"]) == {"a", "b"}
    assert (out / "figure.png").stat().st_size > 10_000


def test_a_run_killed_midway_leaves_no_partial_results_and_keeps_old_ones(tmp_path):
    out = tmp_path / "killed"
    assert main(["run", "EX2", "--out", str(out), "--no-progress", "--set", "scenario.stop_time=0.5"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator", "run", "EX2", "--out", str(out), "--no-progress",
                             "--set", "scenario.stop_time=3000"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    time.sleep(4.0)
    assert proc.poll() is None, "the long run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert after == before  # no partial file, no temporary left, the old results intact


# ------------------------------------------------------------------ metrics
def test_metrics_match_hand_computed_values_on_synthetic_signals():
    t = np.arange(0, 10.0 + 1e-12, 1e-3)
    A, w = 0.02, 2 * math.pi * 0.5  # five whole periods
    e = np.column_stack([A * np.sin(w * t), A * np.cos(w * t)])  # |e| = A everywhere
    assert metrics.l2(t, e) == pytest.approx(A, rel=1e-12)
    assert metrics.l2(t, e[:, 0]) == pytest.approx(A / math.sqrt(2), rel=1e-6)
    ramp = np.column_stack([t, 0 * t])
    assert metrics.final_error(t, ramp) == pytest.approx(10.0)
    assert metrics.l2(t, ramp) == pytest.approx(math.sqrt(100 / 3), rel=1e-6)
    tau = np.column_stack([3 * np.ones_like(t), 4 * np.ones_like(t)])
    tau[5000] = [6, 8]
    region = (t >= 4.0).astype(float)  # 0 = human region for the first 4 s
    violation = np.zeros_like(t)
    violation[[10, 20, 30]] = 1
    target = np.zeros_like(e)
    f = np.column_stack([np.ones_like(t), np.zeros_like(t)])
    margin = 0.08 - np.linalg.norm(e, axis=1)
    margin[7000] = -0.001
    m = metrics.arm_metrics(t, e, target, e * 0.5, tau, f, region, violation, f_hat=f + [0.3, 0.4], z=e,
                            barrier_margin=margin)
    assert m["L2_e"] == pytest.approx(A) and m["L2_e_ref"] == pytest.approx(A / 2)
    # one trapezoid sample at |tau| = 10 adds (100 - 25) h to the integral of |tau|^2 = 25
    assert m["U_m"] == 10.0 and m["L2_tau"] == pytest.approx(math.sqrt(25 + 75 * 1e-3 / 10), rel=1e-12)
    assert m["e_F"] == pytest.approx(A)
    assert m["time_in_human_region"] == pytest.approx(4.0) and m["barrier_violations"] == 3
    assert m["rms_force"] == pytest.approx(1.0) and m["D"] == pytest.approx(0.5)  # |(0.3, 0.4)|
    assert m["fraction_in_robot_region"] == pytest.approx(6001 / 10001) and m["region_switches"] == 1
    assert m["fraction_past_r_safe"] == pytest.approx(1 / 10001) and m["min_barrier_margin"] == -0.001
    assert m["barrier_used"] == pytest.approx(A / 0.08)  # the median recovers r_safe past the outlier
    avg = metrics.average({"a": m, "b": {**m, "L2_e": 3 * A, "barrier_violations": 1}})
    assert avg["L2_e"] == pytest.approx(2 * A) and avg["barrier_violations"] == 4 and avg["region_switches"] == 2


def test_the_force_estimation_metric_is_paper_bs_d():
    """Paper B, Table I: D = (1/N) sum sqrt((F_m1 - F^_m1)^2 + (F_m2 - F^_m2)^2); zero
    when the estimate equals the measurement."""
    t = np.arange(0, 1.0 + 1e-12, 1e-3)
    f = np.column_stack([np.sin(t), np.cos(3 * t)])
    zeros = np.zeros((t.size, 2))
    args = (t, zeros, zeros, zeros, zeros, f, np.zeros_like(t), np.zeros_like(t))
    assert metrics.arm_metrics(*args, f_hat=f)["D"] == 0.0
    f_hat = f + np.column_stack([t, 2 * t])  # the error grows linearly: |e| = sqrt(5) t
    expected = sum(math.sqrt((f[k, 0] - f_hat[k, 0]) ** 2 + (f[k, 1] - f_hat[k, 1]) ** 2) for k in range(t.size))
    assert metrics.arm_metrics(*args, f_hat=f_hat)["D"] == pytest.approx(expected / t.size, rel=1e-12)
    assert expected / t.size == pytest.approx(math.sqrt(5) / 2, rel=1e-12)


def test_role_assignment_rule():
    assert assign_roles({"s1": 0.02, "s2": 0.01}) == ("s2", "s1")
    assert assign_roles({"s1": 0.01, "s2": 0.02}) == ("s1", "s2")
    assert assign_roles({"s1": 0.01, "s2": 0.01}) == ("s1", "s2")
    with pytest.raises(ValueError):
        assign_roles({"s1": 0.01})


# ------------------------------------------------------------------ what the models must do
@pytest.fixture(scope="module")
def group2_runs():
    """EX2, EX3 and EX4 of group 2 (auto roles), 8 s."""
    return {ex: experiments.run(load(ex).with_overrides({"scenario.stop_time": 8.0, "subjects.group": 2,
                                                          "subjects.calibration_time": 8.0}), progress=False)
            for ex in ("EX2", "EX3", "EX4")}


def test_auto_roles_pick_the_subject_with_the_lower_solo_error(group2_runs):
    ex2 = group2_runs["EX2"]
    subjects = experiments.subjects_of(ex2)
    solo = {subjects[arm["human"]]: ex2.metrics["arms"][role]["L2_e"]
            for role, arm in experiments.tables_of(ex2.scenario).arms.items()}
    better = min(solo, key=solo.get)
    for ex in ("EX3", "EX4"):
        cal = group2_runs[ex].metadata["calibration"]
        assert cal["master"] == better and experiments.subjects_of(group2_runs[ex])["human_m"] == better
        assert cal["L2_e_alone"] == pytest.approx(solo)


def test_the_masters_arm_does_not_depend_on_the_follower(group2_runs):
    ex2 = group2_runs["EX2"]
    master_subject = experiments.subjects_of(group2_runs["EX3"])["human_m"]
    solo_arm = next(a["arm"] for a in experiments.tables_of(ex2.scenario).arms.values()
                    if experiments.subjects_of(ex2)[a["human"]] == master_subject)
    for ex in ("EX3", "EX4"):
        np.testing.assert_array_equal(group2_runs[ex].trace["arm_m.x"], ex2.trace[f"{solo_arm}.x"])
    # while the followers differ between the two models
    assert np.max(np.abs(group2_runs["EX3"].trace["arm_f.x"] - group2_runs["EX4"].trace["arm_f.x"])) > 1e-5


def test_ex1_with_the_exact_model_tracks_the_target_closely():
    """No friction (the controller's model is then the arm's, up to the hand it carries
    through the stiff cuff), no noise, no adaptation: L2[e] within 1e-5 m."""
    overrides = {("instances", a, "parameters", k): [0.0, 0.0] for a in ("arm_a", "arm_b")
                 for k in ("joint.viscous", "joint.coulomb")}
    overrides.update({f"instances.{c}.parameters.gamma": 0.0 for c in ("ctrl_a", "ctrl_b")})
    result = experiments.run(short("EX1", 10.0, overrides), progress=False)
    for arm in result.metrics["arms"].values():
        assert arm["L2_e"] < 1e-5
    default = experiments.run(short("EX1", 10.0), progress=False)
    assert default.metrics["mean"]["L2_e"] > 10 * result.metrics["mean"]["L2_e"]


def test_with_r_zero_the_arm_never_is_in_the_human_region():
    result = experiments.run(short("EX1", 5.0), progress=False)
    for arm in result.metrics["arms"].values():
        assert arm["time_in_human_region"] == 0.0
    assert np.all(result.trace["ctrl_a.region"] == 1.0)


def test_the_barrier_holds_in_every_run(group2_runs):
    hard = VARIANTS[[v.name for v in VARIANTS].index("friction high")]
    runs = list(group2_runs.values()) + [experiments.run(short("EX1", 8.0), progress=False, variant=hard)]
    for result in runs:
        for role, arm in experiments.tables_of(result.scenario).arms.items():
            margin = result.trace[f"{arm['controller']}.barrier_margin"]
            assert np.all(margin > 0), (result.scenario.name, role)
            assert result.metrics["arms"][role]["barrier_violations"] == 0


def test_ex4_estimate_converges_without_noise_under_the_sign_convention():
    quiet = {f"instances.human_m.parameters.{k}": 0.0 for k in ("visual_noise", "motor_noise", "tremor_amplitude")}
    sc = short("EX4", 12.0, **quiet, **{"subjects.roles": "fixed", "record.signals": ["human_m.intention"]})
    # the estimator's stiffness and damping are those of the master's hand: strength 1
    sc = sc.with_overrides({"instances.human_m.parameters.strength": 1.0})
    result = experiments.run(sc, progress=False)
    err = np.linalg.norm(result.trace["estimator.t_hat"] - result.trace["human_m.intention"], axis=1)
    t = result.trace.time
    late = err[t > 6.0]
    assert np.max(late) < 2e-3 and np.mean(late) < 0.5 * np.mean(err[(t > 0.5) & (t < 3.0)]) + 1e-4


# ------------------------------------------------------------------ reproduce
def test_reproduce_writes_metrics_json_of_the_documented_shape_and_a_report(tmp_path):
    reproduce(tmp_path, progress=False, variants=VARIANTS[:1], regimes=[NOMINAL])
    table = json.loads((tmp_path / "metrics.json").read_text())
    assert list(table) == list(EXPERIMENTS)
    for ex, groups in table.items():
        assert list(groups) == ["group1", "group2", "group3"]
        for g in groups.values():
            for key in ("L2_e", "L2_e_ref", "L2_tau", "e_F", "U_m", "time_in_human_region", "barrier_violations",
                        "rms_force"):
                assert isinstance(g[key], (int, float)) and math.isfinite(g[key])
            assert set(g["arms"]) == ({"a", "b"} if ex in ("EX1", "EX2") else {"master", "follower"})
            mean = np.mean([a["L2_e"] for a in g["arms"].values()])
            assert g["L2_e"] == pytest.approx(mean)
    assert "D" in table["EX4"]["group1"]["arms"]["master"]
    report = (tmp_path / "report.md").read_text()
    assert "Table III" in report and "0.03036" not in report and "30.36" in report
    for ex in EXPERIMENTS:
        assert (tmp_path / "runs" / ex / "figure.png").is_file()


@pytest.mark.parametrize("name", ["EX1", "EX2", "EX3", "EX4"])
def test_every_arm_starts_with_its_end_effector_on_the_target_centre(name):
    """The scenario headers say joint.q0 is the elbow-up inverse kinematics of the
    target's centre: check it with the arm FMU's own kinematics."""
    sc = load(name)
    with FmuComponent(sc.instances["target"].fmu, "target") as target:
        centre = [target.ports()[f"centre[{i}]"].start for i in (1, 2)]
    arms = [n for n, inst in sc.instances.items() if inst.fmu.stem == "exo_arm"]
    assert arms
    for arm in arms:
        fmu = FmuComponent(sc.instances[arm].fmu, arm)
        try:
            q0 = sc.instances[arm].parameters["joint.q0"]
            fmu.set_parameters({"joint[1].q0": q0[0], "joint[2].q0": q0[1]})
            fmu.initialize(0.0, 1.0)
            x = fmu.get(["x[1]", "x[2]"])
        finally:
            fmu.terminate()
        assert np.allclose(x, centre, atol=1e-7), (arm, x, centre)
