"""Paper A's regime: the calibration on EX1 reproduces from the files, lands within 10 %
of Table IV per group, and the regime and its variants set what they say."""
from __future__ import annotations

import importlib.util
import json

import pytest

from conftest import ROOT
from orchestrator.cosim import load
from orchestrator.experiments import Variant
from orchestrator.experiments.regimes import NOMINAL, paper_regime
from orchestrator.experiments.report import PAPER_TABLE_IV
from orchestrator.experiments.reproduce import VARIANTS, reproduce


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


def test_reproduce_writes_both_regimes_and_says_whether_the_mechanism_acts(tmp_path):
    reproduce(tmp_path, progress=False, variants=VARIANTS[:1])
    nominal = json.loads((tmp_path / "metrics.json").read_text())
    paper = json.loads((tmp_path / "paper_regime" / "metrics.json").read_text())
    assert list(nominal) == list(paper) == ["EX1", "EX2", "EX3", "EX4"]
    assert (tmp_path / "paper_regime" / "runs" / "EX4" / "figure.png").is_file()
    report = (tmp_path / "report.md").read_text()
    engaged = any(paper[ex][g]["fraction_in_robot_region"] > 0.01 and paper[ex][g]["region_switches"] > 0
                  for ex in ("EX2", "EX3", "EX4") for g in paper[ex])
    verdict = "**exercised**" if engaged else "**not exercised**"
    section = report.split("## Is paper A's region mechanism exercised?")[1].split("Barrier violations")[0]
    nominal_part, paper_part = section.split("### paper regime")
    assert f"in this regime: {verdict}" in paper_part
    assert "in this regime: **not exercised**" in nominal_part  # nominal: errors of millimetres
