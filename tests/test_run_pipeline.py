"""The one run pipeline (orchestrator/cosim/execution.py): what reaches a run's files from
the observers and the extensions, how the extensions' preparations merge, when a run
draws its figures, which scenarios `run` refuses, and the disk check's arithmetic."""
from __future__ import annotations

import csv
import json
import math
import re
import shutil

import pytest

from orchestrator.cosim import CosimError, Observer, ScenarioError, load, run_scenario
from orchestrator.cosim.execution import _merged, figures_for, prepare, require_simulation, save
from orchestrator.cosim.extensions import Preparation

SHORT = {"scenario.stop_time": 0.05}  # 50 steps of 1 ms


class StepCounter(Observer):
    """Counts the steps it saw and reports them in metadata.json and in a file of its own."""

    every_step = True

    def __init__(self):
        self.steps = 0

    def step_complete(self, step, time):
        self.steps += 1

    def metadata(self):
        return {"counted_steps": self.steps}

    def files(self):
        return {"counted.json": {"steps": self.steps}}


class RefuseToStart(Observer):
    """Fails a run that gets as far as its start: the check under test should have refused it."""

    def initialized(self, execution):
        raise AssertionError("the run started")


def test_observers_metadata_and_files_and_the_extensions_metrics_reach_the_results(tmp_path):
    scenario = load("EX2").with_overrides({**SHORT, "record.interval": 0.002})
    counter = StepCounter()
    result = run_scenario(scenario, out_dir=tmp_path / "r", progress=False, observers=[counter])
    meta = json.loads((tmp_path / "r" / "metadata.json").read_text())
    assert counter.steps == 50 and meta["counted_steps"] == 50 and meta["record_interval"] == 0.002
    assert (tmp_path / "r" / "figure.png").read_bytes().startswith(b"\x89PNG")  # paper A's extension saved it
    assert json.loads((tmp_path / "r" / "counted.json").read_text()) == {"steps": 50}
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert set(metrics["arms"]) == {"a", "b"} and metrics == json.loads(json.dumps(result.metrics))
    # the long parts stay out of the result's repr (it is printed in errors and the REPL)
    assert "git_revision" not in repr(result) and "counted.json" not in repr(result)


def test_saving_a_result_writes_the_results_file_the_run_streamed(tmp_path):
    scenario = load("EX2").with_overrides(SHORT)
    result = run_scenario(scenario, out_dir=tmp_path / "streamed", progress=False)
    save(result, tmp_path / "saved")
    streamed, saved = ((tmp_path / run / "results.csv").read_bytes() for run in ("streamed", "saved"))
    assert saved == streamed and saved.startswith(b"time,")


def test_preparations_merge_per_instance_with_the_later_extension_winning():
    first = Preparation({"arm": {"k": 1, "d": 2}, "ctrl": {"r": 0.1}}, {"subject": "a", "group": 1}, "")
    second = Preparation({"arm": {"k": 3}, "human": {"passive": True}}, {"group": 2}, "roles are drawn")
    third = Preparation({}, {}, "the seed is drawn")
    merged = _merged([first, second, third])
    assert merged.parameters == {"arm": {"k": 3, "d": 2}, "ctrl": {"r": 0.1}, "human": {"passive": True}}
    assert merged.metadata == {"subject": "a", "group": 2}
    assert merged.pending == "roles are drawn; the seed is drawn"
    assert _merged([]).parameters == {} and _merged([]).pending == ""


def test_a_run_draws_its_figures_up_to_100_000_steps_unless_told():
    """docs/time-and-stepping.md: a run of more than 100 000 steps draws the figure only when asked."""
    ex2 = load("EX2")
    at = {steps: ex2.with_overrides({"scenario.stop_time": steps * ex2.step_size}) for steps in (1, 100_000, 100_001)}
    assert figures_for(at[1]) and figures_for(at[100_000]) and not figures_for(at[100_001])
    assert figures_for(at[100_001], True) and not figures_for(at[1], False) and not figures_for(at[100_000], False)


def test_run_refuses_a_scenario_that_drives_hardware_and_names_its_command():
    require_simulation(load("EX2"))  # simulated backends only
    with pytest.raises(ScenarioError, match=r"instances\.\w+\.backend: 'can' drives hardware; "
                                            r"run this scenario with `exo-cosim hil`"):
        require_simulation(load("EX2_hil"))


@pytest.mark.parametrize("record_format, results_file, bytes_per_value", [
    ("csv", "results.csv", 24),          # "%.17g" and a comma
    ("parquet", "results.parquet", 10),  # a float64, grown by Snappy's worst case of a sixth
])
def test_the_disk_check_counts_every_recorded_row_and_column(tmp_path, record_format, results_file, bytes_per_value):
    """A run whose results file would take 1.2 times the free disk and half a GiB more
    (so that the message's GiB have a fraction) is refused, and the message's size is the
    recorded rows x (time + signals) x the format's bytes per value."""
    interval = 0.002
    scenario = load("EX2").with_overrides({**SHORT, "record.interval": interval})
    run_scenario(scenario, out_dir=tmp_path / "short", progress=False)
    with open(tmp_path / "short" / "results.csv", newline="") as f:
        columns = len(next(csv.reader(f)))
    free_before = shutil.disk_usage(tmp_path).free
    need = (math.ceil(1.2 * free_before / 2**30) + 0.5) * 2**30  # between the check's 0.9 x free and a careless 1.9
    intervals = int(need / (columns * bytes_per_value))  # rows - 1
    long = scenario.with_overrides({"scenario.stop_time": intervals * interval, "record.format": record_format})
    with pytest.raises(CosimError, match=f"{results_file} would take up to") as refused:
        run_scenario(long, out_dir=tmp_path / "r", progress=False, observers=[RefuseToStart()])
    free_after = shutil.disk_usage(tmp_path).free
    message = str(refused.value)
    rows = intervals + 1
    assert f" {rows * columns * bytes_per_value / 2**30:.1f} GiB ({rows} rows x {columns} columns), more than" in message
    said_free = float(re.search(r"the ([\d.]+) GiB free at (.*)$", message).group(1))
    # the check read the free space between the two readings here (other processes write to
    # this disk meanwhile), and prints it to 0.1 GiB
    assert abs(said_free - free_before / 2**30) <= 0.05 + abs(free_after - free_before) / 2**30 + 1e-9
    assert message.endswith(f"GiB free at {tmp_path}") and not (tmp_path / "r").exists()


def test_the_extensions_check_the_built_system_before_the_run_starts(tmp_path):
    """Paper A's metrics compare the target with each arm's end effector: a one-element
    target is refused once the FMUs are loaded, before a step."""
    scenario = load("EX2").with_overrides({**SHORT, "metrics.target": "target.t[1]"})
    with pytest.raises(ScenarioError, match=r"metrics\.target: target\.t\[1\] has 1 element\(s\) but arms\.a's"):
        run_scenario(scenario, out_dir=tmp_path / "r", progress=False, observers=[RefuseToStart()])
    assert not (tmp_path / "r").exists()


def test_a_run_shows_its_progress_by_default_under_the_scenarios_name_or_its_label(capsys):
    scenario = load("EX2").with_overrides(SHORT)
    run_scenario(scenario)
    assert "EX2" in capsys.readouterr().err
    run_scenario(scenario, label="second arm")
    assert "second arm" in capsys.readouterr().err
    run_scenario(scenario, progress=False)
    assert capsys.readouterr().err == ""


def test_preparing_a_run_shows_the_calibration_runs_progress_only_when_asked(capsys):
    """EX3's roles are "auto": its preparation runs the calibration scenario (EX2)."""
    scenario = load("EX3").with_overrides({"subjects.calibration_time": 0.05})
    prepare(scenario)
    assert capsys.readouterr().err == ""
    prepare(scenario, progress=True)
    assert "EX2" in capsys.readouterr().err


def test_the_runs_options_are_keyword_only():
    """A bare True or a path in second place could be any of them."""
    scenario = load("EX2").with_overrides(SHORT)
    with pytest.raises(TypeError, match="positional"):
        prepare(scenario, True)
    with pytest.raises(TypeError, match="positional"):
        run_scenario(scenario, None)
