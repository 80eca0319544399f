"""Sweeps within bounds, without a cluster: a matrix above the limit, or an axis above
its own, is refused from the file's counts before anything is expanded, and fast; a
figure's metric is checked by --check against the metrics the runs will record; and
--resume trusts a table only after checking it whole, before any cluster starts. Each
refusal: exit 2, one line naming the file, the field and the reason, no traceback."""
from __future__ import annotations

import json
import math
import os
import struct
import textwrap
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from orchestrator import experiments
from orchestrator.cli import main
from orchestrator.cosim import ScenarioError, load
from orchestrator.sweep import run as sweep_run, spec as sweep_spec, table
from orchestrator.sweep.run import label_types, row_of
from orchestrator.sweep.plan import expand
from orchestrator.sweep.spec import MAX_AXIS_VALUES, MAX_RUNS, load_spec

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


# ---------------------------------------------------------------------- --resume
@pytest.fixture
def done(tmp_path, monkeypatch):
    """A sweep of two runs whose table says both are done (no cluster may start)."""
    def no_cluster(*a, **kw):
        raise AssertionError("a cluster was started")
    monkeypatch.setattr(sweep_run, "Cluster", no_cluster)
    path = write(tmp_path, SMALL)
    spec = load_spec(path)
    plan = expand(spec)
    out = tmp_path / "out"
    results = table.ResultsTable(out, spec.label_names, label_types(spec))
    for i, r in enumerate(plan.runs):
        results.add(row_of(r, {"status": "ok", "error": None, "seed": "{}", "duration": 0.1, "worker": "w",
                               "finished": "2025-01-01T00:00:00.000+00:00",
                               "metrics": {"mean": {"L2_e": 0.001 * (i + 1)}, "arms": {"a": {"L2_e": 0.002}}}}, spec))
    out.mkdir()
    results.write()
    results.write_metadata({"sweep": spec.name, "labels": spec.label_names})
    return path, out, plan


def resume(path: Path, out: Path) -> list[str]:
    return ["sweep", str(path), "--resume", "--out", str(out), "--no-progress"]


def test_a_whole_table_is_resumed(capsys, done):
    path, out, _ = done
    assert main(resume(path, out)) == 0
    assert "resume: 2 of 2 runs already done" in capsys.readouterr().out


def _truncate(p: Path):
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _flip(p: Path):
    data = bytearray(p.read_bytes())
    for i in range(8, len(data) // 2, 97):  # through the data pages (their CRCs), not the footer
        data[i] ^= 0x10
    p.write_bytes(bytes(data))


def _symlink(p: Path):
    real = p.with_name("real.parquet")
    os.replace(p, real)
    os.symlink(real.name, p)


def _folder(p: Path):
    p.unlink()
    p.mkdir()


@pytest.mark.parametrize("damage, reason", [
    (_truncate, "not a readable Parquet table"),
    (lambda p: p.write_bytes(b""), "is empty (0 bytes)"),
    (lambda p: p.write_bytes(os.urandom(4096)), "not a readable Parquet table"),
    (_flip, "not a readable Parquet table"),
    (_symlink, "is a symbolic link"),
], ids=["truncated", "empty", "random", "bit-flipped", "symlink"])
def test_a_damaged_table_is_one_line_before_any_cluster(capsys, done, damage, reason):
    path, out, _ = done
    damage(out / table.TABLE)
    line = error_line(capsys, resume(path, out))
    assert f"{out / table.TABLE}: file: {reason}" in line and "run without --resume" in line, line


def test_a_folder_in_place_of_the_table_is_refused_before_any_run_even_without_resume(capsys, done):
    """On main it failed only when the table was first written, after all the runs."""
    path, out, _ = done
    _folder(out / table.TABLE)
    line = error_line(capsys, ["sweep", str(path), "--out", str(out), "--no-progress"])
    assert f"{out / table.TABLE}: is a folder; the sweep writes its table there" in line
    assert f"{out / table.TABLE}: is a folder" in error_line(capsys, resume(path, out))


def _rewrite(out: Path, change):
    """The table read back, `change`d row by row (or whole), and written again."""
    data = pq.read_table(out / table.TABLE)
    rows = data.to_pylist()
    change(rows)
    pq.write_table(pa.Table.from_pylist(rows, schema=data.schema), out / table.TABLE)


@pytest.mark.parametrize("change, field, reason", [
    (lambda rows: rows[1].update({"mean.L2_e": math.nan}), "mean.L2_e", "run 1 is marked ok, but its value is nan"),
    (lambda rows: rows[0].update({"arms.a.L2_e": math.inf}), "arms.a.L2_e", "run 0 is marked ok, but its value is inf"),
    (lambda rows: rows[0].update({"duration": math.nan}), "duration", "run 0 is marked ok, but its duration is nan"),
    (lambda rows: rows[0].update({"status": "fine"}), "status", "'fine' is not one of ok, error"),
    (lambda rows: rows[1].update({"key": rows[0]["key"]}), "key", "is there twice"),
    (lambda rows: rows[0].update({"key": "x" * 24}), "key", "is not a run key"),
    (lambda rows: rows[0].update({"run": 1}), "run", "that run of the matrix has 0: the table was changed"),
    (lambda rows: rows[0].update({"r": 0.5}), "r", "has 0.5, but that run of the matrix has 0.02"),
], ids=["nan", "inf", "duration", "status", "duplicate-key", "bad-key", "run-index", "label"])
def test_a_forged_row_is_refused_naming_the_column(capsys, done, change, field, reason):
    path, out, _ = done
    _rewrite(out, change)
    line = error_line(capsys, resume(path, out))
    assert f"{out / table.TABLE}: {field}: " in line and reason in line, line


def test_a_row_of_another_revision_is_dropped_and_counted(capsys, done):
    path, out, _ = done
    _rewrite(out, lambda rows: rows[1].update({"key": "0" * 24}))
    with pytest.raises(AssertionError, match="a cluster was started"):  # run 1 is to do again
        main(resume(path, out))
    assert "resume: 1 of 2 runs already done; 1 rows of another matrix or revision dropped" in capsys.readouterr().out


def _reader(path: Path, out: Path) -> table.ResultsTable:
    spec = load_spec(path)
    return table.ResultsTable(out, spec.label_names, label_types(spec))


def test_a_table_of_as_many_rows_as_the_limit_is_read_and_one_row_more_is_refused(done, tmp_path):
    path, out, _ = done
    assert len(_reader(path, out).read_previous("small", max_rows=2)) == 2
    with pytest.raises(ScenarioError, match="file: has 2 rows, more than a sweep's 1 runs"):
        _reader(path, out).read_previous("small", max_rows=1)
    with pytest.raises(TypeError, match="positional"):  # a bare number could be mistaken for a run count
        _reader(path, out).read_previous("small", 2)
    assert _reader(path, tmp_path / "no_sweep_yet").read_previous("small", max_rows=2) == []


def test_loaded_rows_keep_their_labels_and_metrics_and_only_a_drop_makes_the_table_due(done):
    """The fixture's run i has mean.L2_e = 0.001 (i + 1); a resume that kept every row has
    nothing to write, one that dropped a row (even one) must write the table without it."""
    path, out, plan = done
    spec = load_spec(path)
    expected = {r.key: sweep_run.expected_row(r, spec) for r in plan.runs}
    reader = _reader(path, out)
    assert reader.load(reader.read_previous("small", max_rows=2), expected) == (2, 0)
    for i, r in enumerate(plan.runs):
        row = reader.rows[r.key]
        assert row["mean.L2_e"] == pytest.approx(0.001 * (i + 1), rel=1e-15) and row["arms.a.L2_e"] == 0.002
        assert row["r"] == r.labels["r"] and set(table.TAIL) <= set(row) and row["error"] is None
    assert not reader.write_if_due()
    _rewrite(out, lambda rows: rows[0].update({"key": "0" * 24}))  # the first: the rows after it are still read
    reader = _reader(path, out)
    assert reader.load(reader.read_previous("small", max_rows=2), expected) == (1, 1)
    assert set(reader.rows) == {plan.runs[1].key} and reader.write_if_due()


def test_a_bit_flipped_in_a_metrics_value_is_caught_by_the_page_checksum(done):
    """The flip leaves a valid float (0.001 one ulp off): only the data page's CRC tells."""
    path, out, _ = done
    data = bytearray((out / table.TABLE).read_bytes())
    value = struct.pack("<d", 0.001)  # run 0's mean.L2_e, as the table stores it (and its statistics)
    at = [i for i in range(len(data)) if data[i:i + 8] == value]
    assert at, "the value is not stored as a plain float64"
    for i in at:
        data[i] ^= 0x01
    (out / table.TABLE).write_bytes(bytes(data))
    with pytest.raises(ScenarioError, match="file: not a readable Parquet table"):
        _reader(path, out).read_previous("small", max_rows=2)


@pytest.mark.parametrize("folder, reason", [("a_file", "Not a directory (ENOTDIR)"),
                                            ("nul\0byte", "contains a NUL character")], ids=["under-a-file", "nul"])
def test_a_table_path_the_os_refuses_to_look_up_is_a_scenario_error_naming_the_file(tmp_path, folder, reason):
    (tmp_path / "a_file").write_text("not a folder")
    results = table.ResultsTable(tmp_path / folder, ["r"], {"r": "float"})
    with pytest.raises(ScenarioError) as refused:
        results.read_previous("small", max_rows=2)
    assert str(refused.value).endswith(f"/{table.TABLE}: file: {reason}; move it away, or run without --resume")


@pytest.mark.parametrize("meta, reason", [
    (None, "has no sweep.json beside it"),
    ("{not json", "its sweep.json cannot be read"),
    ({"sweep": "another", "labels": ["r"]}, "belongs to the sweep 'another' (sweep.json), not to 'small'"),
    ({"sweep": "small", "labels": ["q"]}, "was written for the axes and draws ['q']"),
], ids=["missing", "unreadable", "other-sweep", "other-axes"])
def test_a_table_of_another_sweep_is_refused(capsys, done, meta, reason):
    path, out, _ = done
    if meta is None:
        (out / table.METADATA).unlink()
    else:
        (out / table.METADATA).write_text(meta if isinstance(meta, str) else json.dumps(meta))
    line = error_line(capsys, resume(path, out))
    assert f"{out / table.TABLE}: file: {reason}" in line, line


def test_a_column_of_the_wrong_type_is_refused(capsys, done):
    path, out, _ = done
    data = pq.read_table(out / table.TABLE)
    i = data.schema.get_field_index("run")
    pq.write_table(data.set_column(i, "run", pa.array([str(x) for x in data["run"].to_pylist()])), out / table.TABLE)
    line = error_line(capsys, resume(path, out))
    assert f"{out / table.TABLE}: run: is string, this sweep writes int64" in line


def test_a_non_finite_metric_is_written_as_an_empty_cell():
    assert table.flatten({"mean": {"a": math.nan, "b": math.inf, "c": 1.5, "d": None}}) == {
        "mean.a": None, "mean.b": None, "mean.c": 1.5, "mean.d": None}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.one_of(st.none(), st.integers(0, 4000)), flips=st.lists(st.tuples(st.integers(0, 4000),
                                                                                st.integers(1, 255)), max_size=4))
def test_any_damage_to_the_table_is_exit_0_or_one_line(capsys, done, cut, flips):
    """Truncated or bit-flipped anywhere: resumed (the damage missed what is read, and
    every row is as written) or refused in one line, and never a cluster."""
    path, out, _ = done
    table_path = out / table.TABLE
    original = table_path.read_bytes()
    data = bytearray(original)
    for at, bits in flips:
        if at < len(data):
            data[at] ^= bits
    if cut is not None:
        data = data[:cut]
    table_path.write_bytes(bytes(data))
    try:
        code = main(resume(path, out))
        err = [line for line in capsys.readouterr().err.strip().splitlines()
               if "UserWarning" not in line and "commands = sorted" not in line]
        assert (code == 0 and not err) or (code == 2 and len(err) == 1 and err[0].startswith("exo-cosim: error:")), err
    finally:
        table_path.write_bytes(original)
