"""Paper A's regime: the calibration on EX1 reproduces from the files, lands within 10 %
of Table IV per group, the regime and its variants set what they say, the file's header
is what the tool writes, and the report prints the numbers of the run's files, says
which rows are calibrated, and has no fixed prose under a verdict."""
from __future__ import annotations

import copy
import importlib.util
import json
import math
import re
import tomllib

import numpy as np
import pytest

from conftest import ROOT
from orchestrator.cosim import load, start_values
from orchestrator.experiments import Variant
from orchestrator.experiments.regimes import NOMINAL, all_regimes, paper_regime
from orchestrator.experiments.report import PAPER_TABLE_IV, findings, format_findings
from orchestrator.experiments.reproduce import VARIANTS, reproduce

EXPERIMENTS = ("EX1", "EX2", "EX3", "EX4")
# the paper's numbers read here from the data file itself, not through the report module
PAPER_A = tomllib.loads((ROOT / "orchestrator" / "experiments" / "data" / "paper_a.toml").read_text())


def _tool():
    spec = importlib.util.spec_from_file_location("calibrate", ROOT / "tools" / "calibrate_paper_regime.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_calibration_reproduces_the_regime_file_and_lands_on_table_iv():
    tool, regime = _tool(), paper_regime()
    value, errors, history = tool.calibrate(regime, log=lambda *_: None)
    knob = regime.calibration["knob"]
    assert regime.fmu_parameters[knob["fmu"]][knob["parameter"]] == [value, value]
    assert value == regime.calibration["result"]["value"]
    for g, e in errors.items():
        assert e == regime.calibration["result"][f"EX1_{g}"]  # bit for bit: the file is what the tool gives
        assert abs(e / PAPER_TABLE_IV[g]["EX1"] - 1) <= tool.TOLERANCE, g
    assert len(history) == regime.calibration["iterations"]


def test_the_paper_regime_sets_its_choices_per_group_and_variants_flip_them():
    regime = paper_regime()
    sc = load("EX3").with_overrides({"subjects.group": 2})
    params = regime.parameters(sc, None)
    assert params["target"]["seed"] == regime.seed_base + 2 and params["target"]["f_max"] == 1.0
    assert params["blf_controller"]["theta0"] == [0.0] * 8
    flipped = regime.parameters(sc, Variant("f", "", flip_target_seeds=True, flip_theta0=True))
    assert "seed" not in flipped["target"] and "theta0" not in flipped["blf_controller"]
    fast = regime.parameters(sc, Variant("x2", "", fmu_scale={"target": {"f_min": 2.0, "f_max": 2.0}}))
    assert fast["target"]["f_min"] == 0.4 and fast["target"]["f_max"] == 2.0
    nominal_fast = NOMINAL.parameters(sc, Variant("x2", "", fmu_scale={"target": {"f_max": 2.0}}))
    assert nominal_fast == {"target": {"f_max": 0.5}}  # the FMU's default 0.25 Hz, doubled
    applied = regime.apply(sc)
    for name, inst in applied.instances.items():
        if inst.fmu.stem == "blf_controller":
            assert inst.parameters["K_s"] == regime.fmu_parameters["blf_controller"]["K_s"]
            assert inst.parameters["r"] == sc.instances[name].parameters["r"]  # the scenario's own stay


def test_every_variant_of_the_data_file_is_well_formed():
    names = [v.name for v in VARIANTS]
    assert names[0] == "baseline" and len(set(names)) == len(names)
    for v in VARIANTS[1:]:
        assert v.fmu_parameters or v.profile_map or v.fmu_scale or v.flip_target_seeds or v.flip_theta0, v.name


def test_the_regime_files_header_is_what_the_tool_writes_from_its_recorded_result():
    tool, regime = _tool(), paper_regime()
    result = regime.calibration["result"]
    errors = {k.removeprefix("EX1_"): v for k, v in result.items() if k.startswith("EX1_")}
    text = regime.source.read_text()
    assert tool.render(regime, result["value"], errors, *tool.recorded(regime)) == text
    # the reach margin it states, from the target it sets: its box's farthest corner
    fmu = load("EX1").instances["target"].fmu
    corner = np.array(start_values(fmu, "centre")) + regime.fmu_parameters["target"]["amplitude"]
    assert f"{np.hypot(*corner):.3f} m from the shoulder, {0.60 - np.hypot(*corner):.3f} m inside" in text
    assert "r_safe" not in text.split("[regime]")[0].replace("r, r_safe, the subjects): not set here", "")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    tables = reproduce(out, progress=False, variants=VARIANTS[:1])
    return out, tables


def _group_mean(table, ex, key="L2_e"):
    return sum(table[ex][g][key] for g in table[ex]) / len(table[ex])


def test_reproduce_writes_both_regimes_and_says_whether_the_mechanism_acts(reproduced):
    out, _ = reproduced
    nominal = json.loads((out / "metrics.json").read_text())
    paper = json.loads((out / "paper_regime" / "metrics.json").read_text())
    assert list(nominal) == list(paper) == ["EX1", "EX2", "EX3", "EX4"]
    assert (out / "paper_regime" / "runs" / "EX4" / "figure.png").is_file()
    report = (out / "report.md").read_text()
    engaged = {f"{ex} {g}": paper[ex][g]["fraction_in_robot_region"] > 0.01 and paper[ex][g]["region_switches"] > 0
               for ex in ("EX2", "EX3", "EX4") for g in paper[ex]}
    verdict = "**exercised**" if any(engaged.values()) else "**not exercised**"
    section = report.split("## Is paper A's region mechanism exercised?")[1].split("Barrier violations")[0]
    nominal_part, paper_part = section.split("### paper regime")
    assert f"in this regime: {verdict}: {sum(engaged.values())} of 9 runs engage it" in paper_part
    assert "in this regime: **not exercised**: 0 of 9 runs" in nominal_part  # nominal: errors of millimetres
    for run, yes in engaged.items():  # the per-run column
        assert re.search(rf"^\| {run} \|.*\| {'yes' if yes else 'no'} \|$", paper_part, re.M), run


def test_the_report_prints_the_run_files_numbers_with_their_ratio_and_role(reproduced):
    out, _ = reproduced
    report = (out / "report.md").read_text()
    regime = paper_regime()
    iv = PAPER_A["table_iv"]
    for name, folder in (("nominal", out), ("paper", out / "paper_regime")):
        table = json.loads((folder / "metrics.json").read_text())
        part = report.split(f"### {name} regime")[1].split("###")[0]  # its Table III
        for ex in EXPERIMENTS:
            ours = _group_mean(table, ex)
            paper_mean = sum(iv[g][ex] for g in iv) / len(iv)
            role = "predicted"
            if name == "paper" and ex == "EX1":  # the regime file fits K_s on EX1's mean over groups
                role = (f"calibrated: K_s = {regime.calibration['result']['value']:g} fitted to paper A's EX1 mean "
                        f"over groups ({paper_mean * 1e3:.2f} mm), matches by construction")
            row = f"| {ex} | {role} | {ours * 1e3:.3f} | {paper_mean * 1e3:.2f} | {ours / paper_mean:.2f} |"
            assert row in part, row
        table_iv = report.split("## Table IV")[1].split(f"### {name} regime")[1].split("###")[0]
        for g in iv:
            cells = " | ".join(f"{table[ex][g]['L2_e'] * 1e3:.3f} / {iv[g][ex] * 1e3:.2f} | "
                               f"{table[ex][g]['L2_e'] / iv[g][ex]:.2f}" for ex in EXPERIMENTS)
            assert f"| {g} | {cells} |" in table_iv
        assert ("(EX1: the mean over the groups calibrated, each group predicted" if name == "paper"
                else "(Every number predicted.)") in table_iv
        # the K_s each run recorded is the one its controllers had: the regime's, else the FMU's default
        expected = (regime.fmu_parameters["blf_controller"]["K_s"] if name == "paper"
                    else start_values(load("EX1").instances["ctrl_a"].fmu, "K_s"))
        assert all(table[ex][g]["K_s"] == expected for ex in table for g in table[ex])
        meta = json.loads((folder / "runs" / "EX1" / "metadata.json").read_text())
        assert meta["parameters"]["ctrl_a"].get("K_s", expected) == expected
    total = sum(run["barrier_violations"] for folder in (out, out / "paper_regime")
                for groups in json.loads((folder / "metrics.json").read_text()).values() for run in groups.values())
    assert f"Barrier violations over every run of every variant and regime: {total} samples" in report
    # paper A's Table III is its Table IV's group 1 row (the data say so): the report names the row
    assert all(PAPER_A["table_iii"][ex]["error"] == iv["group1"][ex] for ex in EXPERIMENTS)
    assert "are its Table IV's group1 row, not the mean of Table IV over the groups" in report


def _with_variants(base: dict, scale: float) -> dict:
    """Every variant of the data file as a copy of a run's baseline table, with the K_s and r
    it sets; its errors and torques scaled by a factor of its own times a power of `scale`
    that differs per experiment (1: the baseline as run), its time outside the human region
    by the same factor."""
    tables = {}
    for i, v in enumerate(VARIANTS):
        t = copy.deepcopy(base)
        sets = v.fmu_parameters.get("blf_controller", {})
        for n, ex in enumerate(t):
            factor = (1.0 + 0.37 * i) / (1.0 + 0.11 * i * i) * scale ** (n + (i > 0))
            for g, run in t[ex].items():
                for key in ("L2_e", "L2_e_ref", "L2_tau"):
                    run[key] *= factor
                for arm in run["arms"].values():
                    for key in ("L2_e", "L2_e_ref"):
                        arm[key] *= factor
                outside = min(1.0, (1.0 - run["fraction_in_human_region"]) * factor)
                run["fraction_in_human_region"], run["fraction_in_robot_region"] = 1.0 - outside, outside
                if "K_s" in sets:
                    run["K_s"] = sets["K_s"]
                if "r" in sets and ex != "EX1":
                    run["r"] = [sets["r"]] * 2 if isinstance(run["r"], list) else sets["r"]
        tables[v.name] = t
    return tables


def test_the_k_s_check_names_its_variants_by_the_k_s_of_their_runs(reproduced):
    _, tables = reproduced
    for name, regime_tables in tables.items():
        items = findings(_with_variants(regime_tables["baseline"], 1.0))
        k_s = next(f for f in items if f.name == "K_s orders the errors")
        runs = _with_variants(regime_tables["baseline"], 1.0)
        values = {v: runs[v]["EX1"]["group1"]["K_s"][0] for v in ("baseline", "K_s=15", "K_s=240")}
        order = sorted(values, key=values.get)
        stated = " / ".join(f"{values[v]:g}" + (" (baseline)" if v == "baseline" else "") for v in order)
        assert f"for K_s = {stated} N.s/m" in k_s.figures, (name, k_s.figures)
        e = {v: {ex: _group_mean(runs[v], ex) for ex in EXPERIMENTS} for v in order}
        assert k_s.holds == all(e[a][ex] > e[b][ex] for a, b in zip(order, order[1:]) for ex in EXPERIMENTS)
    assert "4.312 (baseline) / 15 / 240" in next(
        f for f in findings(_with_variants(tables["paper"]["baseline"], 1.0)) if f.name == "K_s orders the errors"
    ).figures  # the paper regime's K_s lies below both variants'


def test_no_fixed_prose_under_a_verdict(reproduced):
    # two runs whose numbers differ print a different explanation under every finding
    _, tables = reproduced
    base = tables["paper"]["baseline"]
    one, other = findings(_with_variants(base, 1.0)), findings(_with_variants(base, 3.1))
    assert [f.name for f in one] == [f.name for f in other]
    for a, b in zip(one, other):
        assert a.holds is not None and a.figures != b.figures, a.name
    text = format_findings(one)
    assert "Why:" not in text and "because" not in text
    # every number a finding prints comes from the tables: none survives a change of all of them
    for line_a, line_b in zip(text.splitlines(), format_findings(other).splitlines()):
        assert line_a != line_b


def test_the_variants_set_what_their_names_say():
    # a variant named by a value sets that value (the report's checks order them by it)
    for v in VARIANTS:
        m = re.fullmatch(r"(K_s|r)=([\d.]+)", v.name)
        if m:
            value = v.fmu_parameters["blf_controller"][m.group(1)]
            assert (value[0] if isinstance(value, list) else value) == float(m.group(2)), v.name
