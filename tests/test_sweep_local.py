"""A sweep on a real Dask LocalCluster with two worker processes: its metrics are the
same, to the bit, as the same runs done one after another in this process through the
papers' own pipeline (fresh FMU instances, no pool); a run that fails inside the grid is
a row with its error while the others succeed, also when it shares its Dask task with
another run (two runs per task); the table, metadata, a recorded trace (results.csv or,
with [record] format, results.parquet) and the figures are written."""
from __future__ import annotations

import json
import textwrap

import numpy as np
import pyarrow.parquet as pq
import pytest

from orchestrator import experiments
from orchestrator.cosim import parse
from orchestrator.sweep import table
from orchestrator.sweep.run import run_sweep
from orchestrator.view.results import open_result

SPEC = """
[sweep]
name = "local"
description = "EX2 at 1 s, five cases, one with a delay the FMU refuses (5000 samples of 0.1 ms)"
scenario = "EX2"
record = [1]

[set]
"scenario.stop_time" = 1.0

[[axes]]
name = "case"
values = [0, 1, 2, 3, 4]
[axes.zip]
"instances.human_a.parameters.visual_delay" = [0.10, 0.12, 0.5, 0.14, 0.16]
"instances.human_a.parameters.solver_step" = [0.001, 0.001, 0.0001, 0.001, 0.001]
"instances.ctrl_*.parameters.r" = [0.02, 0.03, 0.04, 0.05, 0.06]

[[figures]]
metric = "mean.L2_e"
x = "case"
scale = 1000.0
"""


@pytest.mark.parametrize("runs_per_task", [None, 2], ids=["auto", "two-per-task"])
def test_a_local_sweep_matches_serial_runs_to_the_bit_and_records_the_failing_run(tmp_path, runs_per_task):
    path = tmp_path / "local.toml"
    path.write_text(textwrap.dedent(SPEC))
    outcome = run_sweep(path, out=tmp_path / "out", workers=2, progress=False, timeout=120, echo=lambda *_: None,
                        runs_per_task=runs_per_task)
    rows = table.read(tmp_path / "out")
    assert [r["run"] for r in rows] == [0, 1, 2, 3, 4] and outcome.failed == 1
    bad = rows[2]
    assert bad["status"] == "error" and "visual_delay" in bad["error"] and "1023 samples" in bad["error"]
    assert bad["mean.L2_e"] is None
    for row, run in zip(rows, outcome.plan.runs):
        assert row["key"] == run.key and row["case"] == run.labels["case"]
        assert row["worker"].startswith("tcp://127.0.0.1:") and row["duration"] > 0
        if row["status"] != "ok":
            continue
        serial = experiments.run(parse(run.raw, run.source), progress=False)  # this process, fresh instances
        flat = table.flatten(serial.metrics)
        assert flat and all(row[k] == v for k, v in flat.items()), [k for k, v in flat.items() if row[k] != v]
        assert json.loads(row["seed"]) == {f"{i}.{k}": v for i, p in serial.metadata["seeds"].items()
                                           for k, v in p.items()}
    schema = pq.read_schema(tmp_path / "out" / "runs.parquet")
    assert {"run", "key", "case", "seed", "status", "error", "duration", "worker", "mean.L2_e",
            "arms.a.L2_e"} <= set(schema.names)
    meta = table.read_metadata(tmp_path / "out")
    assert meta["spec"]["sweep"]["name"] == "local" and meta["git_revision"] and meta["runs"] == 5
    assert meta["fmus"]["human_hand"]["guid"] and len(meta["fmus"]["human_hand"]["sha256"]) == 64
    assert meta["cluster"]["workers"] == 2 and meta["status"] == {"ok": 4, "error": 1}
    assert meta["cluster"]["runs_per_task"] == (runs_per_task or 1)  # five runs: one task each
    recorded = tmp_path / "out" / "runs" / "00001"
    assert (recorded / "results.csv").is_file() and not (tmp_path / "out" / "runs" / "00000").exists()
    assert table.flatten(json.loads((recorded / "metrics.json").read_text())) == {
        k: rows[1][k] for k in table.flatten(json.loads((recorded / "metrics.json").read_text()))}
    assert [p.name for p in outcome.figures] == ["lines-mean_L2_e-vs_case.png"]
    assert (tmp_path / "out" / "lines-mean_L2_e-vs_case.png").stat().st_size > 1000


def test_a_sweep_whose_runs_all_fail_exits_with_the_first_runs_error(tmp_path, capsys):
    # issue 26: when every run failed, the sweep reported a figure's missing metric instead
    from conftest import ROOT
    from orchestrator.cli import main
    path = tmp_path / "all_fail.toml"
    path.write_text(textwrap.dedent(f"""
        [sweep]
        name = "all_fail"
        scenario = "{ROOT / 'scenarios' / 'EX2.toml'}"
        [set]
        "scenario.stop_time" = 0.05
        "instances.human_a.parameters.solver_step" = 0.0001
        [[axes]]
        name = "delay"
        values = [0.5, 0.45]
        [axes.zip]
        "instances.human_a.parameters.visual_delay" = [0.5, 0.45]
        """))
    out = tmp_path / "out"
    code = main(["sweep", str(path), "--out", str(out), "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"exo-cosim: error: {path}: every one of the 2 runs failed; run 0: ") and \
        "visual_delay" in err[0] and "samples" in err[0] and f"{out / 'runs.parquet'}" in err[0], err
    rows = table.read(out)
    assert [r["status"] for r in rows] == ["error", "error"] and rows[0]["error"] in err[0]


def test_a_sweep_of_parquet_runs_keeps_their_results_parquet_and_view_opens_them(tmp_path):
    path = tmp_path / "parquet.toml"
    path.write_text(textwrap.dedent("""
        [sweep]
        name = "parquet"
        scenario = "EX1"
        record = [1]

        [set]
        "scenario.stop_time" = 0.2
        "record.format" = "parquet"

        [[axes]]
        name = "r"
        path = "instances.ctrl_*.parameters.r"
        values = [0.0, 0.02]
        """))
    outcome = run_sweep(path, out=tmp_path / "out", workers=1, progress=False, timeout=120, echo=lambda *_: None)
    assert outcome.failed == 0
    kept = tmp_path / "out" / "runs" / "00001"
    assert sorted(p.name for p in kept.glob("results.*")) == ["results.parquet"]
    sweep = open_result(tmp_path / "out")
    assert list(sweep.kept) == [1]
    serial = experiments.run(parse(outcome.plan.runs[1].raw, outcome.plan.runs[1].source), progress=False)
    recorded = sweep.run(1).signals(["time", *serial.trace.columns])
    np.testing.assert_array_equal(recorded["time"], serial.trace.time)
    for k, name in enumerate(serial.trace.columns):
        np.testing.assert_array_equal(recorded[name], serial.trace.data[:, k], err_msg=name)
