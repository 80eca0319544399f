"""The remote path for real: a Dask scheduler and two workers started as separate
processes by the ``dask`` command line on 127.0.0.1, whose environment points the FMU,
scenario and native-library folders at nothing, and whose working folder is empty, so
that they can only run what the client ships them. The CLI connects by ``--scheduler``.
Then a worker is killed mid-sweep (by its PID) and the sweep still does every run
exactly once; and the CLI itself is killed mid-sweep, and ``--resume`` completes the
table without redoing what was finished."""
from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from conftest import BUILD, ROOT
from dask_support import Processes
from orchestrator import experiments
from orchestrator.cosim import parse
from orchestrator.cosim.paths import FMU_DIR_ENV, LIB_DIR_ENV, SCENARIO_DIR_ENV
from orchestrator.sweep import table
from orchestrator.sweep.plan import expand
from orchestrator.sweep.spec import load_spec

TIMEOUT = 120


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    procs = Processes(tmp_path_factory.mktemp("dask"))
    try:
        address = procs.scheduler()
        procs.worker("w0")
        procs.worker("w1")
        procs.wait_for_workers(2)
        yield procs, address
    finally:
        procs.end()


def sweep_file(folder: Path, name: str, text: str) -> Path:
    path = folder / f"{name}.toml"
    path.write_text(textwrap.dedent(text))
    return path


def cli(*args, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "orchestrator", "sweep", *map(str, args), "--no-progress"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)


def rows_in(folder: Path) -> list[dict]:
    try:
        return table.read(folder)
    except (FileNotFoundError, OSError):
        return []


def wait_rows(folder: Path, proc: subprocess.Popen, at_least: int) -> list[dict]:
    deadline = time.monotonic() + TIMEOUT
    while True:
        rows = rows_in(folder)
        if len(rows) >= at_least:
            return rows
        assert proc.poll() is None, proc.stdout.read()
        assert time.monotonic() < deadline, "the sweep wrote no rows in time"
        time.sleep(0.05)


LONG = """
[sweep]
name = "{name}"
scenario = "EX2"
[set]
"scenario.stop_time" = 20.0
[replicates]
count = 40
seeds = {{ "instances.target.parameters.seed" = 1 }}
"""


def test_the_cli_runs_a_sweep_on_an_existing_cluster_whose_workers_get_the_files_shipped(dask_cluster, tmp_path):
    procs, address = dask_cluster
    path = sweep_file(tmp_path, "remote", """
        [sweep]
        scenario = "EX2"
        [set]
        "scenario.stop_time" = 1.0
        [[axes]]
        name = "r"
        path = "instances.ctrl_*.parameters.r"
        values = [0.01, 0.02, 0.03, 0.04]
    """)
    proc = cli(path, "--scheduler", address, "--out", tmp_path / "out")
    output = proc.communicate(timeout=TIMEOUT)[0]
    assert proc.returncode == 0, output
    assert f"on {address} with 2 workers" in output and "4 runs done (0 failed)" in output
    rows = table.read(tmp_path / "out")
    workers = procs.wait_for_workers(2)
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    assert {r["worker"] for r in rows} <= set(workers.values())
    for row, run in zip(rows, expand(load_spec(path)).runs):  # the same numbers as here, serially
        flat = table.flatten(experiments.run(parse(run.raw, run.source), progress=False).metrics)
        assert all(row[k] == v for k, v in flat.items())
    # each worker holds the FMUs by GUID and hash, and its search paths point there
    meta = table.read_metadata(tmp_path / "out")
    assert meta["cluster"]["shipped_bytes"] > 100_000 and not meta["cluster"]["local"]
    for name in ("w0", "w1"):
        cache = procs.root / f"cache-{name}"
        info = meta["fmus"]["human_hand"]
        blob = cache / "fmus" / "".join(c if c.isalnum() or c in "-_" else "_" for c in info["guid"]) / \
            info["sha256"][:16] / "human_hand.fmu"
        assert hashlib.sha256(blob.read_bytes()).hexdigest() == info["sha256"]
        assert (BUILD / "fmus" / "human_hand.fmu").read_bytes() == blob.read_bytes()
        assert list((cache / "lib").glob("*/libstepper.so"))
    from distributed import Client
    with Client(address, timeout=30) as client:
        env = client.run(lambda: {k: os.environ.get(k) for k in (FMU_DIR_ENV, LIB_DIR_ENV, SCENARIO_DIR_ENV)})
    for worker_env in env.values():
        assert all(str(procs.root / "cache-") in v for v in worker_env.values()), worker_env


def test_a_worker_killed_mid_sweep_leaves_every_run_done_exactly_once(dask_cluster, tmp_path):
    procs, address = dask_cluster
    path = sweep_file(tmp_path, "kill_worker", LONG.format(name="kill_worker"))
    out = tmp_path / "out"
    proc = cli(path, "--scheduler", address, "--out", out)
    try:
        before = wait_rows(out, proc, 1)
        victim = procs.workers["w1"]
        os.kill(victim.pid, signal.SIGKILL)
        killed_at = time.time()
        victim.wait(timeout=30)
        output = proc.communicate(timeout=TIMEOUT)[0]
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, output
    assert len(before) < 40, "the sweep ended before the kill"
    rows = table.read(out)
    assert len(rows) == 40 and len({r["key"] for r in rows}) == 40 and sorted(r["run"] for r in rows) == list(range(40))
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows if r["error"]]
    survivor = procs.wait_for_workers(1)["w0"]
    from datetime import datetime
    late = [r for r in rows if datetime.fromisoformat(r["finished"]).timestamp() > killed_at + 0.5]
    assert late and all(r["worker"] == survivor for r in late)
    procs.worker("w2")  # a worker joining later gets the files too (the next test uses it)
    procs.wait_for_workers(2)


def test_resume_after_the_sweep_is_killed_completes_the_table_without_redoing_runs(dask_cluster, tmp_path):
    procs, address = dask_cluster
    path = sweep_file(tmp_path, "resume", LONG.format(name="resume"))
    out = tmp_path / "out"
    proc = cli(path, "--scheduler", address, "--out", out)
    try:
        wait_rows(out, proc, 1)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
    before = table.read(out)  # the table a killed sweep leaves is complete and readable
    assert 1 <= len(before) < 40 and pq.read_metadata(out / "runs.parquet").num_rows == len(before)
    again = cli(path, "--scheduler", address, "--out", out, "--resume")
    output = again.communicate(timeout=TIMEOUT)[0]
    assert again.returncode == 0, output
    assert f"resume: {len(before)} of 40 runs already done" in output
    assert f"{40 - len(before)} runs to do" in output and f"{len(before)} kept from before" in output
    rows = table.read(out)
    assert sorted(r["run"] for r in rows) == list(range(40)) and all(r["status"] == "ok" for r in rows)
    by_key = {r["key"]: r for r in rows}
    for old in before:  # not run again: the same row, to its finishing time and worker
        assert by_key[old["key"]] == old
