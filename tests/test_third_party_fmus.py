"""Names from the model description, with FMUs this project did not generate: a
hand-written C FMU with Modelica-style names (tests/fmus/modelica_filter: `lowpass.T`,
`lowpass.y_norm`, `body.frame_a.r_0[1]`, the quoted `monitor.'u.norm'`; Real, Integer,
Boolean and String parameters) and a pythonfmu export (tests/fmus/assist_gain:
`assist.k`, `hand.u[1]`), both built by `make testfmus`. They sit between the human and
the arm of an EX2 (human_a.u -> gain -> filt -> arm_a.u), and every place a reference is
written takes their names: the scenario's parameters, wiring and [record], `--set`, a
sweep's axes. The filter's output is checked against the filter computed here from the
recorded input, to the bit; a near miss is one line that names the declared name."""
from __future__ import annotations

import csv
import json
import math
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.cosim import check_scenario, field_path, load, port_name, resolve, split_port_ref
from orchestrator.sweep import table
from orchestrator.sweep.run import run_sweep

ROOT = Path(__file__).resolve().parents[1]
TEST_FMUS = ROOT / "build" / "testfmus"
H = 0.001

RECORD = ["filt.lowpass.y", "filt.lowpass.y_norm", "filt.body.frame_a.r_0", "filt.monitor.'u.norm'", "filt.u",
          "gain.hand.y", "human_a.u"]


@pytest.fixture(scope="module")
def fmus():
    paths = {name: TEST_FMUS / f"{name}.fmu" for name in ("modelica_filter", "assist_gain")}
    for path in paths.values():
        if not path.is_file():
            pytest.fail(f"{path} is missing: run `make testfmus` first")
    return paths


def write_scenario(folder: Path, fmus: dict, *, stop_time: float = 0.5, algorithm: str = "jacobi",
                   record=RECORD) -> Path:
    """EX2 with the assistance gain and the filter between human_a and arm_a."""
    text = (ROOT / "scenarios" / "EX2.toml").read_text()
    edits = {
        '["ctrl_a.tau", "arm_a.tau"], ["human_a.u", "arm_a.u"],':
            '["ctrl_a.tau", "arm_a.tau"],\n  ["human_a.u", "gain.hand.u"], ["gain.hand.y", "filt.u"], '
            '["filt.lowpass.y", "arm_a.u"],',
        "[instances.arm_b]": textwrap.dedent(f"""\
            [instances.gain]
            fmu = "{fmus['assist_gain']}"
            parameters = {{ "assist.k" = 0.5, "assist.on" = true }}

            [instances.filt]
            fmu = "{fmus['modelica_filter']}"
            parameters = {{ "lowpass.T" = 0.02, "lowpass.stages" = 2, label = "hand filter", "lowpass.bypass" = false }}

            [record]
            signals = [{", ".join(f'"{r}"' for r in record)}]

            [instances.arm_b]"""),
        "stop_time = 20.0": f"stop_time = {stop_time}",
        'algorithm = "gauss-seidel"': f'algorithm = "{algorithm}"',
    }
    for old, new in edits.items():
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = folder / "byo.toml"
    path.write_text(text)
    return path


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    data = np.array(rows[1:], dtype=float)
    return {name: data[:, i] for i, name in enumerate(rows[0])}


def reference_filter(u: np.ndarray, T: float, stages: int, k: float) -> np.ndarray:
    """The cascade of filter.c, here in Python: each step's input is row i's value
    (Jacobi), the output after the step is row i + 1's; the state starts at zero."""
    a = 1.0 - math.exp(-H / T)
    state = np.zeros((stages, u.shape[1]))
    y = np.zeros_like(u)
    for i in range(len(u) - 1):
        x = u[i].copy()
        for s in range(stages):
            state[s] += a * (x - state[s])
            x = state[s].copy()
        y[i + 1] = k * x
    return y


def run(args, capsys) -> tuple[int, str]:
    code = main(args)
    return code, capsys.readouterr().err


# ---------------------------------------------------------------------- the names, parsed
@pytest.mark.parametrize("ref, instance, port, base, index", [
    ("filt.lowpass.T", "filt", "lowpass.T", "lowpass.T", ()),
    ("filt.lowpass.y_norm", "filt", "lowpass.y_norm", "lowpass.y_norm", ()),
    ("filt.body.frame_a.r_0[1]", "filt", "body.frame_a.r_0[1]", "body.frame_a.r_0", (1,)),
    ("filt.monitor.'u.norm'", "filt", "monitor.'u.norm'", "monitor.'u.norm'", ()),
    ("filt.a.'b[1].c'[2]", "filt", "a.'b[1].c'[2]", "a.'b[1].c'", (2,)),
    ("arm.joint[1].q0", "arm", "joint[1].q0", "joint.q0", (1,)),
])
def test_a_reference_splits_off_the_instance_only(ref, instance, port, base, index):
    assert split_port_ref(ref) == (instance, port)
    assert (port_name(port).base, port_name(port).index) == (base, index)


@pytest.mark.parametrize("name", ["monitor.'u.norm", "monitor.'", "''", "a'b", "'a'b"])
def test_a_broken_quoted_name_is_refused(name):
    with pytest.raises(ValueError, match="is not a port name"):
        port_name(name)


def test_a_field_path_keeps_a_parameter_name_whole():
    assert field_path("instances.arm_a.parameters.joint[1].q0") == ("instances", "arm_a", "parameters",
                                                                   "joint[1].q0")
    assert field_path("instances.filt.parameters.lowpass.T") == ("instances", "filt", "parameters", "lowpass.T")
    assert field_path("instances.filt.parameters.r") == ("instances", "filt", "parameters", "r")
    assert field_path("scenario.stop_time") == ("scenario", "stop_time")


def test_names_resolve_exactly_against_the_model_description(fmus):
    from orchestrator.cosim import declared_ports
    ports = declared_ports(fmus["modelica_filter"])
    assert resolve(ports, "lowpass.T") == ["lowpass.T"]
    assert resolve(ports, "body.frame_a.r_0") == [f"body.frame_a.r_0[{i}]" for i in (1, 2, 3)]
    assert resolve(ports, "lowpass.y") == ["lowpass.y[1]", "lowpass.y[2]"]
    assert resolve(ports, "monitor.'u.norm'") == ["monitor.'u.norm'"]
    with pytest.raises(ValueError, match=r"no port 'lowpass\.y_nrom' \(did you mean 'lowpass\.y_norm'"):
        resolve(ports, "lowpass.y_nrom")
    with pytest.raises(ValueError, match=r"no port 'body\.frame_a\.r0' \(did you mean 'body\.frame_a\.r_0"):
        resolve(ports, "body.frame_a.r0")
    assert resolve(declared_ports(fmus["assist_gain"]), "hand.u") == ["hand.u[1]", "hand.u[2]"]


# ---------------------------------------------------------------------- a run
def test_a_scenario_with_third_party_fmus_runs_records_their_names_and_filters_to_the_bit(tmp_path, fmus, capsys):
    path = write_scenario(tmp_path, fmus)
    code, err = run(["run", str(path), "--out", str(tmp_path / "out"), "--no-progress",
                     "--set", "instances.filt.parameters.lowpass.k=1.5",
                     "--set", "instances.filt.parameters.lowpass.stages=3"], capsys)
    assert code == 0, err
    trace = read_csv(tmp_path / "out" / "results.csv")
    for column in ["filt.lowpass.y[1]", "filt.lowpass.y[2]", "filt.lowpass.y_norm", "filt.body.frame_a.r_0[1]",
                   "filt.body.frame_a.r_0[3]", "filt.monitor.'u.norm'", "filt.u[1]", "gain.hand.y[2]"]:
        assert column in trace
    human = np.column_stack([trace["human_a.u[1]"], trace["human_a.u[2]"]])
    gained = np.column_stack([trace["gain.hand.y[1]"], trace["gain.hand.y[2]"]])
    into_filter = np.column_stack([trace["filt.u[1]"], trace["filt.u[2]"]])
    y = np.column_stack([trace["filt.lowpass.y[1]"], trace["filt.lowpass.y[2]"]])
    assert np.abs(human).max() > 0.1  # the human pushes: the chain carries a signal
    # the pythonfmu gain: its output after a step is 0.5 times its input at the step's start
    np.testing.assert_array_equal(gained[1:], 0.5 * human[:-1])
    np.testing.assert_array_equal(into_filter, gained)  # a recorded input is the output that drives it
    # the C filter with the TOML's T and the --set k and stages, against this file's cascade
    np.testing.assert_array_equal(y, reference_filter(into_filter, T=0.02, stages=3, k=1.5))
    np.testing.assert_array_equal(trace["filt.lowpass.y_norm"], np.hypot(y[:, 0], y[:, 1]))
    np.testing.assert_array_equal(trace["filt.body.frame_a.r_0[1]"], y[:, 0])
    # |u| of the input the filter held during the step (row i's under Jacobi)
    np.testing.assert_array_equal(trace["filt.monitor.'u.norm'"][1:], np.hypot(*into_filter[:-1].T))


def test_boolean_integer_and_string_parameters_are_set_by_name(tmp_path, fmus, capsys):
    path = write_scenario(tmp_path, fmus, stop_time=0.1)
    code, err = run(["run", str(path), "--out", str(tmp_path / "out"), "--no-progress",
                     "--set", "instances.filt.parameters.lowpass.bypass=true",
                     "--set", "instances.gain.parameters.assist.on=false",
                     "--set", 'instances.filt.parameters.label="from the command line"'], capsys)
    assert code == 0, err
    trace = read_csv(tmp_path / "out" / "results.csv")
    # bypass: y = k u (k = 1) of the input held over the step, unfiltered; assist.on = false:
    # the gain passes u on
    np.testing.assert_array_equal(trace["filt.lowpass.y[1]"][1:], trace["filt.u[1]"][:-1])
    np.testing.assert_array_equal(trace["gain.hand.y[1]"][1:], trace["human_a.u[1]"][:-1])
    params = json.loads((tmp_path / "out" / "metadata.json").read_text())["parameters"]
    assert params["filt"]["label"] == "from the command line" and params["gain"]["assist.on"] is False


def test_this_projects_record_array_element_is_set_from_the_command_line(tmp_path, capsys):
    """`joint[1].q0` answered `must be a number ... got {'q0': 0.5}`: --set split it at
    every dot."""
    code, err = run(["run", "EX2", "--out", str(tmp_path / "out"), "--no-progress",
                     "--set", "scenario.stop_time=0.01", "--set", "instances.arm_a.parameters.joint[1].q0=0.5"],
                    capsys)
    assert code == 0, err
    params = json.loads((tmp_path / "out" / "metadata.json").read_text())["parameters"]["arm_a"]
    assert params["joint[1].q0"] == 0.5 and params["joint[2].q0"] == 1.56130958  # the TOML's second joint


# ---------------------------------------------------------------------- near misses, one line each
@pytest.mark.parametrize("args, expected", [
    (["--set", "instances.filt.parameters.lowpass.TT=0.1"],
     r"instances\.filt\.parameters\.lowpass\.TT: filt has no parameter 'lowpass\.TT' \(did you mean 'lowpass\.T'"),
    (["--set", "instances.fitl.parameters.lowpass.T=0.1"],
     r"instances\.fitl\.parameters\.lowpass\.T: no instance 'fitl' \(did you mean 'filt'\?"),
    (["--set", "instances.filt.parameters.lowpass.stages=5"],
     r"lowpass\.stages = 5 is above its maximum 4"),
    (["--set", "instances.filt.parameters.lowpass.bypass=1"],
     r"lowpass\.bypass is Boolean, got int 1"),
    (["--set", "instances.gain.parameters.assist.k=true"],
     r"assist\.k is Real, got bool True"),
])
def test_a_wrong_name_or_value_is_one_line_with_the_near_miss(tmp_path, fmus, capsys, args, expected):
    path = write_scenario(tmp_path, fmus, stop_time=0.01)
    code, err = run(["run", str(path), "--out", str(tmp_path / "out"), "--no-progress", *args], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert err.startswith(f"exo-cosim: error: {path}: ")
    assert re.search(expected, err), err


@pytest.mark.parametrize("record, expected", [
    ("filt.lowpass.y_nrom", r"filt has no port 'lowpass\.y_nrom' \(did you mean 'lowpass\.y_norm'"),
    ("filt.body.frame_a.r_0[4]", r"filt has no port 'body\.frame_a\.r_0\[4\]' \(did you mean 'body\.frame_a\.r_0"),
    ("filt.monitor.u.norm", r"no port 'monitor\.u\.norm' \(did you mean \"monitor\.'u\.norm'\""),
])
def test_a_record_near_miss_names_the_declared_name(tmp_path, fmus, capsys, record, expected):
    path = write_scenario(tmp_path, fmus, stop_time=0.01, record=[record])
    code, err = run(["run", str(path), "--out", str(tmp_path / "out"), "--no-progress"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert re.search(expected, err), err


def test_a_wiring_near_miss_names_the_declared_output(tmp_path, fmus):
    path = write_scenario(tmp_path, fmus, stop_time=0.01)
    path.write_text(path.read_text().replace('["filt.lowpass.y", "arm_a.u"]', '["filt.lowpass.yy", "arm_a.u"]'))
    with pytest.raises(Exception, match=r"wiring\.connections\[\d+\]: filt \(modelica_filter\.fmu\) has no port "
                                        r"'lowpass\.yy' \(did you mean 'lowpass\.y'"):
        check_scenario(load(path))


def test_an_instance_name_with_a_dot_is_refused_where_it_is_declared(tmp_path, fmus):
    path = write_scenario(tmp_path, fmus, stop_time=0.01)
    path.write_text(path.read_text().replace("[instances.gain]", '[instances."as.sist"]'))
    with pytest.raises(Exception, match=r"instances\.as\.sist: 'as\.sist' cannot name an instance"):
        load(path)


# ---------------------------------------------------------------------- a sweep over their names
def test_a_sweep_sets_dotted_and_indexed_names_and_its_runs_filter_with_them(tmp_path, fmus):
    scenario = write_scenario(tmp_path, fmus, stop_time=0.2)
    spec = tmp_path / "sweep.toml"
    spec.write_text(textwrap.dedent(f"""\
        [sweep]
        name = "byo"
        scenario = "{scenario}"
        record = [0, 1]

        [[axes]]
        name = "case"
        values = [0, 1]
        [axes.zip]
        "instances.filt.parameters.lowpass.T" = [0.01, 0.05]
        "instances.arm_a.parameters.joint[1].q0" = [0.45, 0.5]
        """))
    outcome = run_sweep(spec, out=tmp_path / "out", workers=1, progress=False, timeout=120, echo=lambda *_: None)
    rows = table.read(tmp_path / "out")
    assert [r["status"] for r in rows] == ["ok", "ok"], [r["error"] for r in rows]
    for i, (T, q0) in enumerate([(0.01, 0.45), (0.05, 0.5)]):
        raw = outcome.plan.runs[i].raw["instances"]
        assert raw["filt"]["parameters"]["lowpass.T"] == T and raw["arm_a"]["parameters"]["joint[1].q0"] == q0
        trace = read_csv(tmp_path / "out" / "runs" / f"{i:05d}" / "results.csv")
        u = np.column_stack([trace["filt.u[1]"], trace["filt.u[2]"]])
        y = np.column_stack([trace["filt.lowpass.y[1]"], trace["filt.lowpass.y[2]"]])
        np.testing.assert_array_equal(y, reference_filter(u, T=T, stages=2, k=1.0))


# ---------------------------------------------------------------------- exported with them
def test_their_scenario_exported_as_ssp_and_as_one_fmu_runs_to_the_bit(tmp_path, fmus, capsys, monkeypatch):
    from fmpy import simulate_fmu
    monkeypatch.setenv("EXO_COSIM_SSP_CACHE", str(tmp_path / "ssp-cache"))
    path = write_scenario(tmp_path, fmus, stop_time=0.3, algorithm="gauss-seidel")
    for args in (["export-ssp", str(path), str(tmp_path / "byo.ssp")], ["export-fmu", str(path), str(tmp_path / "byo.fmu")],
                 ["run", str(path), "--out", str(tmp_path / "toml"), "--no-progress"],
                 ["run", str(tmp_path / "byo.ssp"), "--out", str(tmp_path / "ssp"), "--no-progress"]):
        code, err = run(args, capsys)
        assert code == 0, (args, err)
    toml, ssp = read_csv(tmp_path / "toml" / "results.csv"), read_csv(tmp_path / "ssp" / "results.csv")
    theirs = simulate_fmu(str(tmp_path / "byo.fmu"), stop_time=0.3, step_size=H, output_interval=H,
                          output=[c for c in toml if c.startswith("filt.lowpass.y")])
    for column in ["filt.lowpass.y[1]", "filt.lowpass.y[2]", "filt.lowpass.y_norm", "filt.monitor.'u.norm'",
                   "gain.hand.y[1]", "filt.body.frame_a.r_0[2]"]:
        np.testing.assert_array_equal(ssp[column], toml[column], err_msg=column)
    for column in ["filt.lowpass.y[1]", "filt.lowpass.y[2]", "filt.lowpass.y_norm"]:
        np.testing.assert_array_equal(theirs[column], toml[column], err_msg=column)
    assert np.ptp(toml["filt.lowpass.y[1]"]) > 0.01


# ---------------------------------------------------------------------- one FMU alone
def test_simulate_expands_a_vector_input_and_records_named_outputs(tmp_path, fmus, capsys):
    """`simulate --input u=3` did not expand a vector port as scenarios do."""
    code, err = run(["simulate", str(fmus["modelica_filter"]), "--input", "u=3", "--record", "lowpass.y",
                     "monitor.'u.norm'", "--stop-time", "0.2", "--out", str(tmp_path / "sim"), "--no-progress"],
                    capsys)
    assert code == 0, err
    trace = read_csv(tmp_path / "sim" / "results.csv")
    assert list(trace) == ["time", "lowpass.y[1]", "lowpass.y[2]", "monitor.'u.norm'"]
    held = np.full((len(trace["time"]), 2), 3.0)  # the profile, held over each step
    y = reference_filter(held, T=0.05, stages=1, k=1.0)  # the FMU's defaults
    np.testing.assert_array_equal(np.column_stack([trace["lowpass.y[1]"], trace["lowpass.y[2]"]]), y)
    np.testing.assert_array_equal(trace["monitor.'u.norm'"][1:], np.hypot(3.0, 3.0))


@pytest.mark.parametrize("args, expected", [
    (["--input", "uu=3"], "--input uu: modelica_filter.fmu has no port 'uu' (did you mean 'u'?)"),
    (["--record", "lowpass.y_nrm"], "--record lowpass.y_nrm: modelica_filter.fmu has no port 'lowpass.y_nrm' "
                                    "(did you mean 'lowpass.y_norm'"),
    (["--record", "u"], "--record u: u[1] is not an output (its causality is input)"),
])
def test_simulate_names_the_near_miss(tmp_path, fmus, capsys, args, expected):
    code, err = run(["simulate", str(fmus["modelica_filter"]), *args, "--stop-time", "0.01",
                     "--out", str(tmp_path / "sim"), "--no-progress"], capsys)
    assert code == 2 and expected in err, err


def _describe(path, capsys) -> dict[str, list[str]]:
    """describe dropped Boolean and String start values and showed bounds the FMU does
    not declare ([-inf, inf]), with no type, variability or description."""
    assert main(["describe", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()[2:]
    return {line.split()[3]: line.split() for line in lines}


def test_describe_lists_types_bounds_and_starts_of_every_kind(fmus, capsys):
    rows = _describe(fmus["modelica_filter"], capsys)
    assert len(rows) == 14
    assert rows["lowpass.bypass"][:5] == ["parameter", "fixed", "Boolean", "lowpass.bypass", "start"]
    assert rows["lowpass.bypass"][5] == "false"
    assert rows["label"][2] == "String" and "'filter'" in rows["label"]
    assert rows["lowpass.stages"][2:6] == ["Integer", "lowpass.stages", "[1,", "4]"]
    assert rows["lowpass.T"][2:7] == ["Real", "lowpass.T", "s", "[1e-6,", "]"]
    assert not any("inf" in " ".join(r) for r in rows.values())  # no bounds it does not declare
    assert rows["monitor.'u.norm'"][-2:] == ["|u|", "now"]  # its description
    # this project's own: human_hand's Boolean and target's String start values were dropped
    assert _describe(ROOT / "build" / "fmus" / "human_hand.fmu", capsys)["prediction"][4:6] == ["start", "true"]
    assert "'target_table.csv'" in _describe(ROOT / "build" / "fmus" / "target.fmu", capsys)["table_file"]
