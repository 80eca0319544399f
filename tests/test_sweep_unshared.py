"""A sweep on a cluster whose worker does not see the client's files. The scheduler and
one worker are ``dask`` processes on 127.0.0.1 (``dask_support``); the worker runs in a
private mount namespace (``unshare --mount --map-root-user``) where empty tmpfs mounts
hide the folder that holds the scenario, the sweep file and two third-party FMUs (the
Modelica-style filter and the pythonfmu gain of ``make testfmus``, one named by an
absolute path, one by a path relative to the scenario), the build folder (the project's
FMUs and native library) and the scenario folder. The worker still imports the project
from its source tree and its virtual environment, which stay visible.

Main collected only the build folder's FMUs, so every run failed there with
``FMU .../modelica_filter.fmu does not exist``. Now the FMUs named by path are shipped as
bytes with their hash, the sweep's rows equal a local cluster's to the bit, and a sweep
whose runs all fail there exits with its first run's error, in one line, exit 2."""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import BUILD, ROOT
from dask_support import Processes
from orchestrator.cli import main
from orchestrator.cosim.paths import FMU_DIR_ENV
from orchestrator.sweep import table
from orchestrator.sweep.engine import Cluster
from orchestrator.sweep.run import run_sweep
from test_third_party_fmus import TEST_FMUS, read_csv, reference_filter, write_scenario

TIMEOUT = 120
# run by `unshare` in the new mount namespace: an empty tmpfs over each folder before the
# `--`, then exec the command after it (the Popen's PID is the worker's)
HIDE = 'while [ "$1" != -- ]; do mount -t tmpfs -o size=1m exo-cosim-hidden "$1" || exit 97; shift; done; ' \
       'shift; exec "$@"'


def unshare_refusal(folder: Path) -> str | None:
    """Why a private mount namespace cannot hide `folder` here, or None if it can."""
    if shutil.which("unshare") is None:
        return "there is no `unshare` (util-linux)"
    (folder / "probe").write_text("seen")
    proc = subprocess.run(["unshare", "--mount", "--map-root-user", "sh", "-c", HIDE, "sh",
                           str(folder), "--", "sh", "-c", 'test ! -e "$1"', "sh", str(folder / "probe")],
                          capture_output=True, text=True, timeout=30)
    (folder / "probe").unlink()
    if proc.returncode != 0:
        return f"`unshare --mount --map-root-user` cannot hide a folder here: {proc.stderr.strip() or proc.returncode}"
    return None


@pytest.fixture(scope="module")
def hidden_cluster(tmp_path_factory):
    """(the processes, the scheduler's address, the client's folder the worker cannot see)."""
    for name in ("modelica_filter", "assist_gain"):
        if not (TEST_FMUS / f"{name}.fmu").is_file():
            pytest.fail(f"{TEST_FMUS / name}.fmu is missing: run `make testfmus` first")
    root = tmp_path_factory.mktemp("unshared")
    client = root / "client"
    client.mkdir()
    refusal = unshare_refusal(client)
    if refusal:
        pytest.skip(f"{refusal}; this test needs a worker that cannot see the client's files")
    fmus = {name: Path(shutil.copy(TEST_FMUS / f"{name}.fmu", client)) for name in ("modelica_filter", "assist_gain")}
    scenario = write_scenario(client, fmus)
    text = scenario.read_text()  # the filter by a path relative to the scenario, the gain by its absolute path
    scenario.write_text(text.replace(f'fmu = "{fmus["modelica_filter"]}"', 'fmu = "modelica_filter.fmu"'))
    assert 'fmu = "modelica_filter.fmu"' in scenario.read_text() and str(fmus["assist_gain"]) in scenario.read_text()
    procs = Processes(root / "dask")
    procs.root.mkdir()
    hidden = [str(client), *dict.fromkeys(map(str, [BUILD, ROOT / "build", ROOT / "scenarios"]))]
    try:
        address = procs.scheduler()
        procs.worker("hidden", prefix=["unshare", "--mount", "--map-root-user", "sh", "-c", HIDE, "sh", *hidden, "--"])
        procs.wait_for_workers(1)
        yield procs, address, client
    finally:
        procs.end()


def sweep_file(client: Path, name: str, axis: str, path: str, values: list, *, scenario: Path | None = None,
               extra: str = "") -> Path:
    """A sweep of the scenario (default: byo.toml) over one axis, `extra` lines after [sweep]'s."""
    file = client / f"{name}.toml"
    file.write_text(f'[sweep]\nname = "{name}"\nscenario = "{scenario or client / "byo.toml"}"\n{extra}\n'
                    f'[[axes]]\nname = "{axis}"\npath = "{path}"\nvalues = {values}\n')
    return file


LOWPASS_T = "instances.filt.parameters.lowpass.T"
QUIET = dict(progress=False, timeout=TIMEOUT, echo=lambda *_: None)


def test_the_worker_cannot_see_the_clients_fmus_scenario_build_or_scenario_folders(hidden_cluster):
    procs, address, client = hidden_cluster
    paths = [str(client / "byo.toml"), str(client / "modelica_filter.fmu"), str(client / "assist_gain.fmu"),
             str(BUILD / "fmus" / "human_hand.fmu"), str(BUILD / "lib" / "libstepper.so"),
             str(ROOT / "scenarios" / "EX2.toml")]
    assert all(os.path.exists(p) for p in paths)  # here they are
    from distributed import Client
    with Client(address, timeout=30) as dask_client:
        seen = dask_client.run(lambda: {p: os.path.exists(p) for p in paths})
    assert len(seen) == 1 and not any(next(iter(seen.values())).values()), seen


def test_a_sweep_of_fmus_named_by_path_runs_there_as_on_a_local_cluster_to_the_bit(hidden_cluster, tmp_path):
    procs, address, client = hidden_cluster
    spec = sweep_file(client, "by_path", "T", LOWPASS_T, [0.01, 0.04, 0.1], extra="record = [1]")
    remote = run_sweep(spec, out=tmp_path / "remote", scheduler=address, **QUIET)
    local = run_sweep(spec, out=tmp_path / "local", workers=1, **QUIET)
    rows, reference = table.read(remote.folder), table.read(local.folder)
    assert [r["status"] for r in rows] == ["ok"] * 3, [r["error"] for r in rows]
    assert [r["status"] for r in reference] == ["ok"] * 3, [r["error"] for r in reference]
    metrics = [k for k in reference[0] if k.startswith(("mean.", "arms."))]
    assert metrics, sorted(reference[0])
    for row, ref in zip(rows, reference):
        assert row["key"] == ref["key"] and all(row[k] == ref[k] for k in metrics), (row, ref)
    assert len({r["mean.L2_e"] for r in rows}) == 3  # the filter's time constant reaches the arm
    trace = "runs/00001/results.csv"
    assert (remote.folder / trace).read_bytes() == (local.folder / trace).read_bytes()
    workers = procs.wait_for_workers(1)
    assert {r["worker"] for r in rows} == {workers["hidden"]}
    # the FMUs named by path sit in the worker's cache by GUID and hash, as those named by name
    blobs = {p.name: p for p in (procs.root / "cache-hidden" / "fmus").glob("*/*/*.fmu")}
    for name in ("modelica_filter.fmu", "assist_gain.fmu", "human_hand.fmu"):
        digest = hashlib.sha256((client / name if name != "human_hand.fmu" else BUILD / "fmus" / name).read_bytes())
        assert blobs[name].parent.name == digest.hexdigest()[:16], blobs


def test_a_sweep_whose_runs_all_fail_there_exits_with_the_first_runs_error(hidden_cluster, tmp_path, capsys):
    procs, address, client = hidden_cluster
    # a visual delay longer than the human's 1023-sample buffer at this solver step: only
    # the FMU refuses it, when it initializes on the worker
    spec = sweep_file(client, "all_fail", "delay", "instances.human_a.parameters.visual_delay", [0.5, 0.6],
                      extra='[set]\n"instances.human_a.parameters.solver_step" = 0.0001')
    code = main(["sweep", str(spec), "--scheduler", address, "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert f"{spec}: every one of the 2 runs failed; run 0: " in err, err
    assert "0.5 s is 5000 samples" in err and "6000 samples" not in err, err
    rows = table.read(tmp_path / "out")
    assert [r["status"] for r in rows] == ["error", "error"] and "6000 samples" in rows[1]["error"], rows


def test_a_sweep_on_a_callers_cluster_ships_the_fmus_it_names_to_it_too(hidden_cluster, tmp_path):
    """The cluster was entered (and its workers set up) before the sweep's FMUs were known."""
    procs, address, client = hidden_cluster
    spec = sweep_file(client, "callers", "T", LOWPASS_T, [0.02, 0.05])
    with Cluster(scheduler=address) as cluster:
        outcome = run_sweep(spec, out=tmp_path / "out", cluster=cluster, **QUIET)
        assert cluster.bundle_bytes > sum((client / f).stat().st_size for f in ("modelica_filter.fmu", "assist_gain.fmu"))
    rows = table.read(outcome.folder)
    assert [r["status"] for r in rows] == ["ok", "ok"], [r["error"] for r in rows]


ALONE = """\
[scenario]
name = "alone"
stop_time = 0.2
algorithm = "jacobi"

[instances.gain]
fmu = "assist_gain.fmu"
open_inputs = ["hand.u"]
parameters = {{ "assist.k" = 0.5, "hand.u" = [1.0, 2.0] }}

[instances.filt]
fmu = "{filter}"
parameters = {{ "lowpass.stages" = 2 }}

[wiring]
connections = [["gain.hand.y", "filt.u"]]

[record]
signals = ["filt.u", "filt.lowpass.y"]
"""


def test_a_client_without_an_fmu_folder_ships_the_fmus_its_scenario_names_by_path(hidden_cluster, tmp_path,
                                                                                   monkeypatch):
    """Main collected the FMU folder whatever the scenarios named: a client without one
    (a user with FMUs of their own, no build of this project's) could not start a remote
    sweep at all."""
    procs, address, client = hidden_cluster
    monkeypatch.setenv(FMU_DIR_ENV, str(tmp_path / "no-fmus"))
    (client / "alone.toml").write_text(ALONE.format(filter=client / "modelica_filter.fmu"))
    spec = sweep_file(client, "alone_sweep", "T", LOWPASS_T, [0.01, 0.05], scenario=client / "alone.toml",
                      extra="record = true")
    outcome = run_sweep(spec, out=tmp_path / "out", scheduler=address, **QUIET)
    rows = table.read(outcome.folder)
    assert [r["status"] for r in rows] == ["ok", "ok"], [r["error"] for r in rows]
    for i, T in enumerate([0.01, 0.05]):
        trace = read_csv(outcome.folder / "runs" / f"{i:05d}" / "results.csv")
        u = np.column_stack([trace["filt.u[1]"], trace["filt.u[2]"]])
        y = np.column_stack([trace["filt.lowpass.y[1]"], trace["filt.lowpass.y[2]"]])
        assert np.all(u == [0.5, 1.0])  # the gain's output: assist.k times its held input
        np.testing.assert_array_equal(y, reference_filter(u, T=T, stages=2, k=1.0))


def test_a_sweep_of_an_ssp_ships_its_components_extracted_on_the_client(hidden_cluster, tmp_path, monkeypatch):
    """An SSP's FMUs are extracted into the client's SSP cache and named by that path; its
    runs there record what they record on a local cluster, to the bit."""
    procs, address, client = hidden_cluster
    monkeypatch.setenv("EXO_COSIM_SSP_CACHE", str(client / "ssp-cache"))  # hidden from the worker too
    assert main(["export-ssp", str(client / "byo.toml"), str(client / "byo.ssp")]) == 0
    spec = sweep_file(client, "ssp", "T", LOWPASS_T, [0.01, 0.04], scenario=client / "byo.ssp", extra="record = true")
    runs = {"remote": run_sweep(spec, out=tmp_path / "remote", scheduler=address, **QUIET),
            "local": run_sweep(spec, out=tmp_path / "local", workers=1, **QUIET)}
    for outcome in runs.values():
        rows = table.read(outcome.folder)
        assert [r["status"] for r in rows] == ["ok", "ok"], [r["error"] for r in rows]
    assert runs["remote"].plan.runs[0].fmus["filt"][0].is_relative_to(client / "ssp-cache")
    for i in range(2):
        remote, local = ((runs[kind].folder / "runs" / f"{i:05d}" / "results.csv").read_bytes() for kind in runs)
        assert remote == local and b"filt.lowpass.y[1]" in remote
