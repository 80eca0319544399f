"""``exo-cosim view`` without a browser: the decimation against a brute-force reference,
the reproduce tables against the report the experiments write, and bad input as one line
(tests/test_view_browser.py opens the pages in Chromium)."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.cosim import pyplot
from orchestrator.experiments.paper_b.report import markdown as paper_b_markdown
from orchestrator.experiments.report import PAPER_TABLE_IV, format_table_iii, format_table_iv
from orchestrator.view import decimate
from orchestrator.view.results import ResultError, open_result, read_reproduce



# ---------------------------------------------------------------------- decimation
def test_min_max_keeps_every_pixel_columns_extent_and_at_most_two_points_a_pixel():
    rng = np.random.default_rng(3)
    t = np.arange(600_001) * 1e-3
    y = np.cumsum(rng.normal(size=t.size))
    y[123_457] += 500.0   # one sample's spike, as a trip or a barrier hit
    y[400_001] -= 300.0
    td, yd = decimate.min_max(t, y, pixels=1000)
    assert len(td) <= 2 * 1000 + 2
    assert np.all(np.diff(td) > 0)            # in time order, each sample once
    assert yd.max() == y.max() and yd.min() == y.min()
    # every bucket of the full signal: its min and max are among the points kept inside it
    per = -(-t.size // 1000)   # samples per bucket (the module's buckets: the last ones hold the rest)
    for b in range(0, t.size // per, 37):
        part = slice(b * per, (b + 1) * per)
        inside = (td >= t[part][0]) & (td <= t[part][-1])
        assert yd[inside].max() == y[part].max() and yd[inside].min() == y[part].min()


def test_min_max_of_a_window_covers_it_and_sends_a_short_window_whole():
    t = np.arange(10_001) * 1e-3
    y = np.sin(t)
    td, yd = decimate.min_max(t, y, 2.0, 2.5, pixels=1000)
    assert td[0] <= 2.0 and td[-1] >= 2.5            # the line runs off both edges
    np.testing.assert_array_equal(td, t[1999:2502])  # 503 samples < 2 per pixel: all of them
    np.testing.assert_array_equal(yd, y[1999:2502])


# ---------------------------------------------------------------------- reproduce
def _table_a():
    rng = np.random.default_rng(1)
    return {ex: {g: {"L2_e": rng.uniform(1e-3, 5e-3), "L2_e_ref": rng.uniform(1e-3, 5e-3),
                     "L2_tau": rng.uniform(0.1, 1), "U_m": rng.uniform(0.1, 1)} for g in PAPER_TABLE_IV}
            for ex in ("EX1", "EX2", "EX3", "EX4")}


def test_reproduce_tables_put_ours_beside_the_papers_with_the_ratio(tmp_path):
    table = _table_a()
    t_b = {"table_i": {"subject1": 0.2, "subject3": 0.05},
           "table_ii": {"shoulder": {"proposed": {"L2_e": 0.03, "e_F": 0.02, "L2_U": 1.5, "U_m": 2.0}}},
           "fig_10": {"subject1": {"completion_time": 20.0, "F_d_mean": 0.5}}}
    (tmp_path / "paperB").mkdir()
    f, ax = pyplot().subplots()
    f.savefig(tmp_path / "paperB" / "fig8_lambda.png")
    report = ("# Paper A\n\n## Table III: average\n\n### nominal regime\n\n" + format_table_iii(table)
              + "\n\n## Table IV: per group\n\n" + format_table_iv(table) + "\n\n"
              + paper_b_markdown(t_b, {}, {}, ["fig8_lambda.png"], "paperB/"))
    (tmp_path / "report.md").write_text(report)
    rep = open_result(tmp_path)
    titles = [t.title for t in rep.tables]
    assert titles[:2] == ["Paper A / Table III: average / nominal regime", "Paper A / Table IV: per group"]
    iii = rep.tables[0]
    ex1 = iii.rows[0]
    col = iii.columns.index("L2[e] vs target (mm): ours / paper")
    mean = np.mean([table["EX1"][g]["L2_e"] for g in table["EX1"]])
    assert ex1[0] == "EX1"
    paper_mean = np.mean([PAPER_TABLE_IV[g]["EX1"] for g in PAPER_TABLE_IV])  # Table III is group 1's row
    assert ex1[col] == pytest.approx(mean / paper_mean, rel=2e-3)  # the report prints 3 digits
    iv = rep.tables[1]
    g2 = next(r for r in iv.rows if r[0] == "group2")
    col = iv.columns.index("EX3 (mm): ours / paper")
    assert g2[col] == pytest.approx(table["EX3"]["group2"]["L2_e"] / PAPER_TABLE_IV["group2"]["EX3"], rel=2e-3)
    table_i = next(t for t in rep.tables if t.title.startswith("Paper B") and "Table I:" in t.title)
    assert table_i.columns == ["subject", "row", "ours", "paper", "ours / paper"]
    s1 = next(r for r in table_i.rows if r[0] == "subject1")
    assert s1[1:] == ["predicted", pytest.approx(0.2), pytest.approx(0.1738), pytest.approx(0.2 / 0.1738, rel=1e-3)]
    table_ii = next(t for t in rep.tables if t.title.startswith("Paper B") and "Table II:" in t.title)
    assert table_ii.rows[0][table_ii.columns.index("L2(e): ours / paper")] == pytest.approx(0.03 / 0.0219,
                                                                                               rel=1e-3)
    assert [p.name for _, p in rep.figures] == ["fig8_lambda.png"]


def test_a_report_without_the_papers_tables_is_refused(tmp_path):
    (tmp_path / "report.md").write_text("# notes\n\n| a | b |\n|---|---|\n| 1 | 2 |\n")
    with pytest.raises(ResultError, match="not a reproduce report"):
        read_reproduce(tmp_path)


# ---------------------------------------------------------------------- bad input, one line
def bad_inputs(tmp_path: Path, run_folder: Path) -> dict[str, tuple[Path, str]]:
    """name -> (a path that is no result, what its message must say)."""
    empty = tmp_path / "not_a_result"
    empty.mkdir()
    (empty / "notes.txt").write_text("hello")
    sweep = tmp_path / "truncated_sweep"
    sweep.mkdir()
    import pyarrow as pa
    import pyarrow.parquet as pq
    pq.write_table(pa.table({"run": [0, 1], "status": ["ok", "ok"], "m": [1.0, 2.0]}), sweep / "runs.parquet")
    data = (sweep / "runs.parquet").read_bytes()
    (sweep / "runs.parquet").write_bytes(data[: len(data) // 2])
    short = tmp_path / "short_row"
    short.mkdir()
    lines = (run_folder / "results.csv").read_text().splitlines()
    lines[5] = lines[5].rsplit(",", 1)[0]    # a row with one column missing
    (short / "results.csv").write_text("\n".join(lines) + "\n")
    return {"not a result": (empty, "not a result: no results.csv"),
            "truncated parquet": (sweep, "runs.parquet: not a readable Parquet table"),
            "missing column": (short, "results.csv: a row has 32 fields, the header 33")}


@pytest.fixture(scope="module")
def long_run(tmp_path_factory) -> Path:
    """3 s of EX2: 3001 rows, more than the 2 x 1200 points a line sends undecimated."""
    out = tmp_path_factory.mktemp("view_run") / "EX2"
    assert main(["run", "EX2", "--set", "scenario.stop_time=3", "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def parquet_run(tmp_path_factory) -> Path:
    """`long_run` written as results.parquet (`--format parquet`)."""
    out = tmp_path_factory.mktemp("view_run") / "EX2_parquet"
    assert main(["run", "EX2", "--set", "scenario.stop_time=3", "--format", "parquet", "--out", str(out),
                 "--no-progress"]) == 0
    return out


def test_a_parquet_run_opens_as_its_csv_run_does(long_run, parquet_run, tmp_path):
    csv_run, run = open_result(long_run), open_result(parquet_run)
    assert (run.path.name, csv_run.path.name) == ("results.parquet", "results.csv")
    assert run.columns == csv_run.columns and run.summary() == csv_run.summary()
    signals = ["arm_a.x[1]", "ctrl_a.violation"]
    for name, values in run.signals(signals).items():
        np.testing.assert_array_equal(values, csv_run.signals(signals)[name], err_msg=name)
    doc, said = served_document([parquet_run], ["arm_a.x[1]"])
    [plot] = doc.get_model_by_name("plots").children
    [line] = [r for r in plot.renderers if r.name == "line:0:arm_a.x[1]"]
    assert said == [] and line.data_source.data["time"][-1] == pytest.approx(3.0)
    page = tmp_path / "page.html"
    assert main(["view", str(parquet_run), "--static", str(page)]) == 0 and "EX2_parquet" in page.read_text()


def test_a_truncated_results_parquet_is_one_line(parquet_run, tmp_path, capsys):
    run = tmp_path / "truncated"
    shutil.copytree(parquet_run, run)
    data = (run / "results.parquet").read_bytes()
    (run / "results.parquet").write_bytes(data[: len(data) // 2])
    capsys.readouterr()
    assert main(["view", str(run), "--static", str(tmp_path / "page.html")]) == 2
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith(f"exo-cosim: error: {run / 'results.parquet'}: not a readable Parquet file"), line


def test_bad_input_is_one_line_on_the_terminal_and_on_the_page(tmp_path, long_run, capsys):
    cases = bad_inputs(tmp_path, long_run)
    page = tmp_path / "page.html"
    capsys.readouterr()
    # in-process: an exception would fail the test with its traceback, so none escapes the command
    assert main(["view", *[str(p) for p, _ in cases.values()], str(long_run), "--static", str(page)]) == 2
    stderr = capsys.readouterr().err
    errors = [line for line in stderr.splitlines() if line.startswith("exo-cosim: error: ")]
    assert len(errors) == len(cases) and len(stderr.splitlines()) == len(cases), stderr
    html = page.read_text()
    for (path, why), line in zip(cases.values(), errors):
        assert line.startswith(f"exo-cosim: error: {path}") and why in line, line
        assert json.dumps(why)[1:-1] in html or why in html   # the page's error line (JSON-escaped in the doc)


# ---------------------------------------------------------------------- a run's page, in Python
def served_document(paths, signals):
    from bokeh.document import Document

    from orchestrator.view.page import build
    doc, said = Document(), []
    build(doc, [open_result(p) for p in paths], live=True, report=said.append, signals=signals)
    return doc, said


def test_a_zoom_sends_the_window_again_at_full_rate_and_the_whole_run_decimated(long_run):
    from bokeh.events import RangesUpdate
    doc, said = served_document([long_run], ["arm_a.x[1]"])
    [plot] = doc.get_model_by_name("plots").children
    [line] = [r for r in plot.renderers if r.name == "line:0:arm_a.x[1]"]
    whole = line.data_source.data
    assert 2 * 1000 < len(whole["time"]) <= 2 * decimate.PIXELS + 2     # decimated over the whole run
    assert whole["time"][0] == 0.0 and whole["time"][-1] == pytest.approx(3.0)
    plot._trigger_event(RangesUpdate(plot, x0=1.0, x1=1.5, y0=0, y1=1))
    part = line.data_source.data
    full = open_result(long_run).signals(["time", "arm_a.x[1]"])
    inside = (full["time"] >= 1.0 - 1.5e-3) & (full["time"] <= 1.5 + 1.5e-3)
    np.testing.assert_array_equal(part["time"], full["time"][inside])    # 503 samples: all of them
    np.testing.assert_array_equal(part["value"], full["arm_a.x[1]"][inside])
    assert said == []


def test_a_runs_events_are_marked_on_its_time_axis(long_run, tmp_path):
    run = tmp_path / "with_events"
    shutil.copytree(long_run, run)
    header = (run / "results.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(run / "results.csv", delimiter=",", skiprows=1)
    flag = header.index("ctrl_a.violation")
    data[:, flag] = (data[:, 0] > 1.9495) & (data[:, 0] < 2.0505)   # the barrier violated from t = 1.950 s
    np.savetxt(run / "results.csv", data, delimiter=",", header=",".join(header), comments="", fmt="%.17g")
    (run / "events.json").write_text(json.dumps({"events": [
        {"cycle": 1200, "time": 1.2, "kind": "heartbeat", "detail": "drive 2 silent", "trip": True, "arm": "arm_a"}]}))
    events = open_result(run).events()
    assert [(e.time, e.kind) for e in events] == [(1.2, "heartbeat (trip)"), (pytest.approx(1.95), "violation")]
    doc, _ = served_document([run], ["arm_a.x[1]"])
    [plot] = doc.get_model_by_name("plots").children
    from bokeh.models import Span
    spans = [m for m in plot.center if isinstance(m, Span)]
    assert sorted(s.location for s in spans) == [1.2, pytest.approx(1.95)]
    assert "heartbeat (trip) arm_a drive 2 silent" in doc.get_model_by_name("meta:with_events").text


def test_without_paths_view_shows_every_result_in_results_and_one_level_below(tmp_path, long_run):
    from orchestrator.view.results import found_under
    shutil.copytree(long_run, tmp_path / "EX2")
    shutil.copytree(long_run, tmp_path / "sweeps" / "s" / "runs" / "00000")   # a sweep's kept run is not listed
    (tmp_path / "sweeps" / "s" / "runs.parquet").write_bytes(b"")
    (tmp_path / "notes").mkdir()
    assert found_under(tmp_path) == [tmp_path / "EX2", tmp_path / "sweeps" / "s"]
    with pytest.raises(ResultError, match="holds no run, sweep or reproduce folder"):
        found_under(tmp_path / "notes")
