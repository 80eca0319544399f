"""Output control: which signals a run records (`--record`, `[record] signals`) and how
often (`--output-interval`, `[record] interval`), and output files that respect the
umask (they were 0600 whatever it was: mkstemp's mode in the atomic writer).

A decimated trace is the full-rate trace's every n-th row, to the bit, in the native
loop and in the Python loop alike; its buffer holds only the recorded rows."""
from __future__ import annotations

import csv
import json
import os
import re
import stat
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.cosim import Observer, graph, load, master, record_list, run_scenario, write_csv
from orchestrator.cosim.execution import FIGURE_STEPS, figures_for, prepare


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def cli(capsys, *args) -> tuple[int, str]:
    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


def test_an_output_interval_keeps_every_nth_row_to_the_bit(tmp_path, capsys):
    stop = ("--set", "scenario.stop_time=1.5", "--no-progress")
    assert cli(capsys, "run", "EX4", "--out", tmp_path / "full", *stop)[0] == 0
    assert cli(capsys, "run", "EX4", "--out", tmp_path / "thin", "--output-interval", "0.01", *stop)[0] == 0
    header, full = read_csv(tmp_path / "full" / "results.csv")
    thin_header, thin = read_csv(tmp_path / "thin" / "results.csv")
    assert thin_header == header and thin.shape == (151, full.shape[1])
    np.testing.assert_array_equal(thin, full[::10])
    meta = json.loads((tmp_path / "thin" / "metadata.json").read_text())
    assert meta["steps"] == 1500 and meta["record_interval"] == 0.01 and meta["step_size"] == 0.001


def test_a_run_of_more_than_figure_steps_draws_its_figure_only_when_asked(tmp_path, capsys):
    ex1 = load("EX1")
    assert figures_for(ex1.with_overrides({"scenario.stop_time": FIGURE_STEPS * ex1.step_size}))
    assert not figures_for(ex1.with_overrides({"scenario.stop_time": (FIGURE_STEPS + 1) * ex1.step_size}))
    steps = FIGURE_STEPS + 100
    long = ("run", "EX1", "--no-progress", "--set", f"scenario.stop_time={steps * ex1.step_size}",
            "--output-interval", "0.1")
    assert main([*long, "--out", str(tmp_path / "default")]) == 0
    assert f"no figures: {steps} steps is more than {FIGURE_STEPS}; `--figures` draws them" in capsys.readouterr().out
    assert main([*long, "--out", str(tmp_path / "asked"), "--figures"]) == 0
    assert "no figures" not in capsys.readouterr().out
    default, asked = ({p.name: p.read_bytes() for p in (tmp_path / run).iterdir()} for run in ("default", "asked"))
    assert set(asked) - set(default) == {"figure.png"} and asked["figure.png"].startswith(b"\x89PNG")
    assert all(default[name] == asked[name] for name in ("results.csv", "metrics.json"))


@pytest.mark.parametrize("stride", [3, 7, 500, 501])
def test_the_python_loop_and_the_native_loop_thin_alike(stride):
    """Strides that do and do not divide the native loop's chunk (500 steps)."""
    steps = stride * -(-1200 // stride)  # over two chunks, a whole number of intervals
    scenario = load("EX2").with_overrides({"scenario.stop_time": steps / 1000, "record.interval": stride / 1000})
    traces = {}
    for engine in ("native", "python"):
        system = graph.build(scenario, prepare(scenario).parameters)
        try:
            traces[engine] = master.run(system, record_list(scenario), engine=engine)
        finally:
            system.terminate()
    full_scenario = scenario.with_overrides({"record.interval": 0.001})
    system = graph.build(full_scenario, prepare(full_scenario).parameters)
    try:
        full = master.run(system, record_list(full_scenario))
    finally:
        system.terminate()
    for engine, trace in traces.items():
        assert trace.stride == stride and trace.steps == scenario.steps
        np.testing.assert_array_equal(trace.data, full.data[::stride], err_msg=engine)
        np.testing.assert_array_equal(trace.time, full.time[::stride], err_msg=engine)


@pytest.mark.parametrize("interval, expected", [
    (0.0015, r"record\.interval: 0\.0015 s is not a whole number of 0\.001 s steps"),
    (0.3, r"record\.interval: the stop time 1\.0 s is not a whole number of 0\.3 s intervals"),
])
def test_an_interval_that_is_no_whole_number_of_steps_is_one_line(tmp_path, capsys, interval, expected):
    code, err = cli(capsys, "run", "EX1", "--set", "scenario.stop_time=1.0", "--output-interval", interval,
                    "--out", tmp_path / "out", "--no-progress")
    assert code == 2 and re.search(expected, err), err


def test_record_names_the_signals_besides_what_the_extensions_need(tmp_path, capsys):
    code, err = cli(capsys, "run", "EX1", "--set", "scenario.stop_time=0.1", "--record", "human_a.u", "arm_a.tau",
                    "--out", tmp_path / "out", "--no-progress")
    assert code == 0, err
    header, _ = read_csv(tmp_path / "out" / "results.csv")
    assert {"human_a.u[1]", "human_a.u[2]", "arm_a.tau[1]"} <= set(header)
    code, err = cli(capsys, "run", "EX1", "--set", "scenario.stop_time=0.1", "--record", "arm_a.tauu",
                    "--out", tmp_path / "bad", "--no-progress")
    assert code == 2 and "arm_a has no port 'tauu' (did you mean 'tau'" in err, err


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_output_files_respect_the_umask(tmp_path, capsys, mask):
    old = os.umask(mask)
    try:
        code, err = cli(capsys, "run", "EX1", "--set", "scenario.stop_time=0.01", "--out", tmp_path / "out",
                        "--no-progress")
        assert code == 0, err
        assert cli(capsys, "export-ssp", "EX1", tmp_path / "EX1.ssp")[0] == 0
    finally:
        os.umask(old)
    folder = tmp_path / "out"
    assert stat.S_IMODE(folder.stat().st_mode) == 0o777 & ~mask
    files = [*folder.iterdir(), tmp_path / "EX1.ssp"]
    assert len(files) >= 4
    for f in files:
        assert stat.S_IMODE(f.stat().st_mode) == 0o666 & ~mask, f


# ---------------------------------------------------------------------- results.csv streamed during the run
class _Watcher(Observer):
    """Reads the size of the results.csv in the run's partial folder after each chunk."""

    def __init__(self, out: Path):
        self.out, self.sizes = out, []

    def step_complete(self, step, time):
        files = list(self.out.parent.glob(f".{self.out.name}.partial-*/results.csv"))
        self.sizes.append(files[0].stat().st_size if files else None)


@pytest.mark.parametrize("engine, interval", [("native", None), ("native", 0.002), ("python", 0.003)])
def test_results_csv_is_written_during_the_run_with_the_bytes_of_the_finished_trace(tmp_path, engine, interval):
    """Over 1024 recorded rows in every case (the recorder hands rows over 1024 at a time),
    with strides that do and do not divide the native loop's 500-step chunk."""
    scenario = load("EX4").with_overrides({"scenario.stop_time": 4.2, **({"record.interval": interval}
                                                                        if interval else {})})
    out = tmp_path / "out"
    watcher = _Watcher(out)
    result = run_scenario(scenario, out_dir=out, progress=False, engine=engine, observers=[watcher])
    streamed = (out / "results.csv").read_bytes()
    write_csv(tmp_path / "reference.csv", ["time"] + result.trace.columns,
              np.column_stack([result.trace.time, result.trace.data]))
    assert streamed == (tmp_path / "reference.csv").read_bytes()
    header = len(streamed.split(b"\n", 1)[0]) + 1
    during = [s for s in watcher.sizes[:-1] if s is not None]
    assert during and max(during) > header, watcher.sizes[:5]  # rows on disk before the run ended
    assert not list(tmp_path.glob(".out.partial-*"))


def test_a_run_that_fails_leaves_no_partial_results_and_the_old_ones_whole(tmp_path):
    out = tmp_path / "out"
    scenario = load("EX1").with_overrides({"scenario.stop_time": 0.5})
    run_scenario(scenario, out_dir=out, progress=False)
    before = (out / "results.csv").read_bytes()

    class Fails(Observer):
        def step_complete(self, step, time):
            if step >= 200:
                raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        run_scenario(scenario.with_overrides({"scenario.stop_time": 3.0}), out_dir=out, progress=False,
                     observers=[Fails()])
    assert (out / "results.csv").read_bytes() == before
    assert not list(tmp_path.glob(".out.partial-*"))
