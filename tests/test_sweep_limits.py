"""Sweeps within bounds, without a cluster: a matrix above the limit, or an axis above
its own, is refused from the file's counts before anything is expanded, and fast; and a
figure's metric is checked by --check against the metrics the runs will record. Each
refusal: exit 2, one line naming the file, the field and the reason, no traceback."""
from __future__ import annotations

import textwrap
import time
from pathlib import Path

import pytest

from orchestrator import experiments
from orchestrator.cli import main
from orchestrator.cosim import load
from orchestrator.sweep import spec as sweep_spec, table
from orchestrator.sweep.spec import MAX_AXIS_VALUES, MAX_RUNS, expand, load_spec

FAST = 2.0  # s: every refusal below is measured at a few to a few hundred ms here, 10x under this
SMALL = """
[sweep]
name = "small"
scenario = "EX1"
[set]
"scenario.stop_time" = 0.05
[[axes]]
name = "r"
path = "instances.ctrl_a.parameters.r"
values = [0.02, 0.03]
"""


@pytest.fixture(scope="module", autouse=True)
def warm():
    """The first command of a process loads the plug-ins and the modules they import
    (~2 s here, for any command, refused or not): that is not the refusal's time."""
    from orchestrator.cli import build_parser
    import orchestrator.sweep.run  # noqa: F401
    build_parser()


def error_line(capsys, args) -> str:
    assert main(args) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines()
           if "UserWarning" not in line and "commands = sorted" not in line]
    assert len(err) == 1 and err[0].startswith("exo-cosim: error: ") and "Traceback" not in err[0], err
    return err[0]


def write(folder: Path, text: str, name: str = "sweep.toml") -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(text))
    return path


def values(n: int, start: float = 0.01, step: float = 1e-5) -> str:
    return ", ".join(f"{start + i * step:.6f}" for i in range(n))


def timed(capsys, args) -> tuple[str, float]:
    t0 = time.perf_counter()
    line = error_line(capsys, args)
    return line, time.perf_counter() - t0


# ---------------------------------------------------------------------- the matrix's size
def test_a_million_run_grid_is_refused_from_its_counts_in_well_under_two_seconds(capsys, tmp_path):
    """On main, --check expanded it at ~8.5 MB/s and had not finished after 60 s."""
    path = write(tmp_path, f"""
    [sweep]
    scenario = "EX2"
    [[axes]]
    name = "a"
    path = "instances.ctrl_a.parameters.r"
    values = [{values(1000)}]
    [[axes]]
    name = "b"
    path = "instances.ctrl_b.parameters.r"
    values = [{values(1000)}]
    """)
    line, took = timed(capsys, ["sweep", str(path), "--check"])
    assert took < FAST, took
    assert f"{path}: axes[0].values: the matrix would have 1,000,000 runs (1,000 values of a x 1,000 values of b), " \
           f"above the limit of {MAX_RUNS:,}" in line


@pytest.mark.parametrize("tail, field, shown", [
    ("[monte_carlo]\nsamples = 200\nseed = 1\n[monte_carlo.draws.s]\ndistribution = 'uniform'\nlo = 0.5\nhi = 1.0\n"
     "path = 'instances.human_a.parameters.strength'\n[replicates]\ncount = 200\n"
     "seeds = { 'instances.target.parameters.seed' = 1 }\n", "monte_carlo.samples",
     "40,000 runs (200 samples x 200 replicates)"),
    ("[replicates]\ncount = 30000\nseeds = { 'instances.target.parameters.seed' = 1 }\n", "replicates.count",
     f"must be an integer in [1, {MAX_RUNS}]"),
], ids=["samples-x-replicates", "replicates"])
def test_samples_and_replicates_count_in_the_limit(capsys, tmp_path, tail, field, shown):
    path = write(tmp_path, "[sweep]\nscenario = 'EX2'\n" + tail)
    line, took = timed(capsys, ["sweep", str(path), "--check"])
    assert took < FAST and f"{path}: {field}: " in line and shown in line, line


def test_two_scenarios_double_the_matrix(capsys, tmp_path):
    path = write(tmp_path, f"[sweep]\nscenario = ['EX1', 'EX2']\n[[axes]]\nname = 'a'\n"
                           f"path = 'instances.ctrl_a.parameters.r'\nvalues = [{values(MAX_AXIS_VALUES)}]\n"
                           f"[replicates]\ncount = 11\nseeds = {{ 'instances.target.parameters.seed' = 1 }}\n")
    line = error_line(capsys, ["sweep", str(path), "--check"])
    assert f"22,000 runs (2 scenarios x {MAX_AXIS_VALUES:,} values of a x 11 replicates)" in line


def test_a_matrix_at_the_limit_loads(tmp_path):
    path = write(tmp_path, f"[sweep]\nscenario = 'EX2'\n[[axes]]\nname = 'a'\npath = 'instances.ctrl_a.parameters.r'\n"
                           f"values = [{values(MAX_RUNS // 20)}]\n[replicates]\ncount = 20\n"
                           "seeds = { 'instances.target.parameters.seed' = 1 }\n")
    spec = load_spec(path)  # not expanded: that is 20,000 runs
    assert sweep_spec.matrix_size(spec.scenarios, spec.axes, spec.samples, spec.replicates) == MAX_RUNS


def test_an_axis_above_its_limit_is_refused_before_its_values_are_checked(capsys, tmp_path):
    path = write(tmp_path, f"[sweep]\nscenario = 'EX2'\n[[axes]]\nname = 'a'\npath = 'instances.ctrl_a.parameters.r'\n"
                           f"values = [{values(MAX_AXIS_VALUES + 1)}]\n")
    line, took = timed(capsys, ["sweep", str(path), "--check"])
    assert took < FAST and f"{path}: axes[0].values: {MAX_AXIS_VALUES + 1:,} values, above the limit of " \
                           f"{MAX_AXIS_VALUES:,} for one axis" in line


def test_a_200000_value_axis_is_refused_fast(capsys, tmp_path):
    """On main it hung. Its file (2.4 MB) is above the TOML limit: refused before parsing,
    which alone took 1 s."""
    path = write(tmp_path, f"[sweep]\nscenario = 'EX2'\n[[axes]]\nname = 'a'\npath = 'instances.ctrl_a.parameters.r'\n"
                           f"values = [{values(200_000, step=1e-7)}]\n")
    line, took = timed(capsys, ["sweep", str(path), "--check"])
    assert took < FAST and f"{path}: file: " in line and "above the limit of 1 MiB for a TOML file" in line


# ---------------------------------------------------------------------- figures against the metrics
def test_check_refuses_a_figure_metric_no_run_records(capsys, tmp_path):
    """On main, --check passed it and the sweep failed after all its runs."""
    path = write(tmp_path, SMALL + "[[figures]]\nmetric = 'mean.L2_ee'\nx = 'r'\n")
    line = error_line(capsys, ["sweep", str(path), "--check"])
    assert f"{path}: figures[0].metric: 'mean.L2_ee' is not a metric the runs record (did you mean mean.L2_e" in line


def test_check_passes_a_figure_metric_the_runs_record(capsys, tmp_path):
    path = write(tmp_path, SMALL + "[[figures]]\nmetric = 'arms.b.barrier_violations'\nx = 'r'\n")
    assert main(["sweep", str(path), "--check"]) == 0
    assert "2 runs, all valid (r; figure metrics checked)" in capsys.readouterr().out


@pytest.mark.parametrize("scenario", ["EX2", "paperB/proposed"])
def test_the_metrics_known_before_the_runs_are_those_a_run_records(tmp_path, scenario):
    """The stand-in evaluation gives the same columns as a real run (here 0.2 s)."""
    path = write(tmp_path, f"[sweep]\nscenario = '{scenario}'\n[set]\n'scenario.stop_time' = 0.2\n")
    plan = expand(load_spec(path))
    run = plan.runs[0]
    real = experiments.run(load(run.source).with_overrides({"scenario.stop_time": 0.2}), progress=False)
    assert plan.metrics is not None and set(plan.metrics) == set(table.flatten(real.metrics))
