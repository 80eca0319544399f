"""Paths the user names, under every command: a name longer than the file system allows,
an --out under a file, a loop, a folder where a file belongs, a FIFO, a NUL. The CLI's
contract: exit 2 with one line that names what the path is for, the path and the
reason, before any work (a run that would take minutes is refused at once), never a
traceback. Also: a killed run's partial folder is removed by the next, an error after
the scenario loaded names the scenario file, and control characters in echoed names
are escaped."""
from __future__ import annotations

import errno
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import ROOT, fmu_path
from orchestrator.cli import main
from orchestrator.cosim import userpaths

LONG = "n" * 300                      # above NAME_MAX (255) on every Linux file system
QUICK = ["--set", "scenario.stop_time=0.05"]
SLOW = ["--set", "scenario.stop_time=2000"]   # minutes of work, if anything ran
SWEEP = """
[sweep]
name = "paths"
scenario = "EX1"
[set]
"scenario.stop_time" = 0.05
[[axes]]
name = "r"
path = "instances.ctrl_a.parameters.r"
values = [0.02, 0.03]
"""


# every command that writes, each with a long job if anything ran (OUT: the output path)
WRITING_COMMANDS = [
    ["run", "EX1", *SLOW, "--no-progress", "--out", "OUT"],
    ["simulate", "FMU", "--stop-time", "2000", "--no-progress", "--out", "OUT"],
    ["reproduce", "--no-progress", "--out", "OUT"],
    ["sweep", "SWEEP", "--no-progress", "--out", "OUT"],
    ["hil", "EX2_hil", "--arm", "--simulate", *SLOW, "--no-progress", "--out", "OUT"],
    ["export-ssp", "EX1", "OUT.ssp"],
    ["export-fmu", "EX1", "OUT.fmu"],
]
WRITING_IDS = ["run", "simulate", "reproduce", "sweep", "hil", "export-ssp", "export-fmu"]


def error_line(capsys, args, exit_code=2) -> str:
    """main(args) exits with `exit_code` and writes exactly one line, the error."""
    assert main(args) == exit_code
    err = [line for line in capsys.readouterr().err.strip().splitlines()
           if "UserWarning" not in line and "commands = sorted" not in line]
    assert len(err) == 1 and err[0].startswith("exo-cosim: error: "), err
    return err[0]


def sweep_file(folder: Path, text: str = SWEEP) -> Path:
    path = folder / "paths.toml"
    path.write_text(textwrap.dedent(text))
    return path


# ---------------------------------------------------------------------- item 5: names too long
@pytest.mark.parametrize("args", [
    ["run", LONG],
    ["run", "EX1", "--set", f"instances.arm_a.fmu={LONG}"],
    ["run", "EX1", "--set", f"instances.arm_a.fmu={LONG}.fmu"],
    ["describe", f"{LONG}.fmu"],
    ["simulate", f"{LONG}.fmu"],
    ["sweep", f"{LONG}.toml", "--check"],
    ["hil", LONG],
    ["export-ssp", LONG, "x.ssp"],
    ["export-fmu", LONG, "x.fmu"],
], ids=["run", "run-fmu-name", "run-fmu-path", "describe", "simulate", "sweep", "hil", "export-ssp", "export-fmu"])
def test_an_input_name_too_long_is_one_line_naming_it_and_the_reason(capsys, tmp_path, args):
    args = [str(tmp_path / a) if a in ("x.ssp", "x.fmu") else a for a in args]
    line = error_line(capsys, args)
    assert "File name too long (ENAMETOOLONG)" in line and LONG in line, line


@pytest.mark.parametrize("args", WRITING_COMMANDS, ids=WRITING_IDS)
def test_an_output_name_too_long_is_refused_before_any_work(capsys, tmp_path, args):
    out = tmp_path / LONG
    args = [str(out) + a[3:] if a.startswith("OUT") else str(fmu_path("exo_arm")) if a == "FMU" else
            str(sweep_file(tmp_path)) if a == "SWEEP" else a for a in args]
    t0 = time.monotonic()
    line = error_line(capsys, args)
    assert time.monotonic() - t0 < 20  # nothing ran: a run of 2000 s takes minutes
    assert "NAME_MAX" in line and re.search(r"is 30\d bytes", line) and str(tmp_path) in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) in ([], ["paths.toml"])  # no folder, no probe left


def test_an_out_name_that_fits_but_whose_partial_folder_does_not_is_refused(capsys, tmp_path):
    name = "p" * 240  # 240 bytes fit NAME_MAX; ".NAME.partial-PID@HOST-XXXXXXXX" beside it does not
    line = error_line(capsys, ["run", "EX1", *QUICK, "--no-progress", "--out", str(tmp_path / name)])
    assert "240 bytes; the partial folder written beside it adds" in line and "NAME_MAX" in line


# ---------------------------------------------------------------------- item 5: outputs the OS refuses
@pytest.mark.parametrize("args", WRITING_COMMANDS, ids=WRITING_IDS)
def test_an_out_under_a_file_is_refused_before_any_work(capsys, tmp_path, args):
    """``--out /dev/null/x`` ran the whole simulation, then failed with FileExistsError."""
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    out = blocker / "x"
    args = [str(out) + a[3:] if a.startswith("OUT") else str(fmu_path("exo_arm")) if a == "FMU" else
            str(sweep_file(tmp_path)) if a == "SWEEP" else a for a in args]
    t0 = time.monotonic()
    line = error_line(capsys, args)
    assert time.monotonic() - t0 < 20
    assert f"{out}" in line and f"{blocker} is not a folder" in line, line


def test_dev_null_as_the_parent_of_out_is_one_line(capsys):
    line = error_line(capsys, ["run", "EX1", *SLOW, "--no-progress", "--out", "/dev/null/x"])
    assert line.endswith("--out /dev/null/x: /dev/null is not a folder"), line


def test_an_out_that_is_a_file_is_refused_not_replaced(capsys, tmp_path):
    out = tmp_path / "taken"
    out.write_text("a file")
    line = error_line(capsys, ["run", "EX1", *QUICK, "--no-progress", "--out", str(out)])
    assert f"--out {out}: exists and is not a folder" in line and out.read_text() == "a file"


@pytest.mark.parametrize("out", [".", "..", "/"])
def test_an_out_without_a_folder_name_is_refused(capsys, tmp_path, monkeypatch, out):
    """A results folder is replaced whole: --out . would replace the working directory."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "keep.txt").write_text("mine")
    line = error_line(capsys, ["run", "EX1", *QUICK, "--no-progress", "--out", out])
    assert "must end in a folder's name" in line and (tmp_path / "keep.txt").read_text() == "mine"


def test_an_export_onto_a_folder_is_refused(capsys, tmp_path):
    line = error_line(capsys, ["export-ssp", "EX1", str(tmp_path)])
    assert f"SSP archive {tmp_path}: is a folder" in line


@pytest.mark.parametrize("name", ["", "..", "../escape", "/etc"])
def test_a_scenario_name_that_cannot_name_its_results_folder_is_refused(capsys, tmp_path, monkeypatch, name):
    """Without --out, results/<scenario name> is replaced whole: "" would be results/,
    "/etc" the root's etc."""
    scenario = tmp_path / "named.toml"
    scenario.write_text((ROOT / "scenarios" / "EX1.toml").read_text().replace('name = "EX1"', f'name = "{name}"', 1))
    monkeypatch.chdir(tmp_path)
    line = error_line(capsys, ["run", str(scenario), *QUICK, "--no-progress"])
    assert "scenario.name" in line and "give --out" in line
    assert not (tmp_path / "results").exists()


# ---------------------------------------------------------------------- item 5: inputs the OS refuses
def _loop(tmp: Path) -> Path:
    link = tmp / "loop.toml"
    os.symlink(link.name, link)
    return link


def _fifo(tmp: Path) -> Path:
    fifo = tmp / "fifo.toml"
    os.mkfifo(fifo)
    return fifo


def _under_a_file(tmp: Path) -> Path:
    (tmp / "plain").write_text("")
    return tmp / "plain" / "EX1.toml"


@pytest.mark.parametrize("make, message", [
    (_loop, "Too many levels of symbolic links (ELOOP)"),
    (lambda tmp: tmp, "is a folder, not a TOML file"),
    (_fifo, "is not a regular file"),  # reading it would block for ever
    (_under_a_file, "is not a folder"),
], ids=["ELOOP", "EISDIR", "FIFO", "ENOTDIR"])
@pytest.mark.parametrize("command", ["run", "sweep", "export-ssp", "hil"])
def test_an_input_file_the_os_refuses_is_one_line(capsys, tmp_path, make, message, command):
    path = make(tmp_path)
    args = [command, str(path)] + (["--check"] if command == "sweep" else [str(tmp_path / "x.ssp")]
                                   if command == "export-ssp" else [])
    line = error_line(capsys, args)
    assert str(path) in line and message in line, line


@pytest.mark.parametrize("make, message", [
    (_loop, "(ELOOP)"), (lambda tmp: tmp, "is a folder, not a file"), (_fifo, "is not a regular file")],
    ids=["ELOOP", "EISDIR", "FIFO"])
@pytest.mark.parametrize("command", ["describe", "simulate"])
def test_an_fmu_path_the_os_refuses_is_one_line(capsys, tmp_path, make, message, command):
    path = make(tmp_path)
    line = error_line(capsys, [command, str(path)] + (["--out", str(tmp_path / "o")] if command == "simulate" else []))
    assert f"FMU {path}: " in line and message in line, line


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads and writes regardless of permissions")
def test_a_folder_without_permission_is_one_line(capsys, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    line = error_line(capsys, ["run", "EX1", *SLOW, "--no-progress", "--out", str(locked / "r")])
    assert "Permission denied (EACCES)" in line


def test_a_nul_in_a_scenario_path_is_one_line(capsys, tmp_path):
    line = error_line(capsys, ["run", "EX1", "--set", 'instances.arm_a.fmu="a\\u0000b.fmu"'])
    assert "instances.arm_a.fmu" in line and "contains a NUL character" in line and "\\x00" in line


def test_an_os_error_deep_in_a_command_is_still_one_line(capsys, tmp_path, monkeypatch):
    """The CLI's net: an OSError with an errno that no command caught (a full disk while
    results.csv is written, in the thread that writes it during the run) is the path and
    the reason."""
    from orchestrator.cosim import recorder

    class FullDisk:
        def __init__(self, file):
            self.file = file

        def write(self, text):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # as write(2) reports it: no file name

        def close(self):
            self.file.close()

    start = recorder.CsvStream.start

    def start_on_a_full_disk(self, *a):
        start(self, *a)
        self._file = FullDisk(self._file)
    monkeypatch.setattr(recorder.CsvStream, "start", start_on_a_full_disk)
    line = error_line(capsys, ["run", "EX1", *QUICK, "--no-progress", "--out", str(tmp_path / "r")])
    assert re.search(r"/\.r\.partial-[^/]+/results\.csv: No space left on device \(ENOSPC\)$", line), line
    assert not (tmp_path / "r").exists() and not list(tmp_path.iterdir())


def test_through_the_real_process_no_traceback_reaches_the_user(tmp_path):
    for args in (["run", LONG], ["run", "EX1", *SLOW, "--out", "/dev/null/x"], ["describe", f"{LONG}.fmu"]):
        proc = subprocess.run([sys.executable, "-m", "orchestrator", *args], cwd=ROOT, capture_output=True, text=True,
                              timeout=120)
        lines = [line for line in proc.stderr.strip().splitlines() if "Warning" not in line
                 and "commands = sorted" not in line]
        assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr


# ---------------------------------------------------------------------- minor: stale partial folders
def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_partial_folders_of_dead_processes_are_removed_by_the_next_run(tmp_path):
    out = tmp_path / "r"
    dead = tmp_path / f".r.partial-{_dead_pid()}@{userpaths.HOST}-abcd1234"
    alive = tmp_path / f".r.partial-{os.getppid()}@{userpaths.HOST}-abcd1234"   # pytest's parent lives
    elsewhere = tmp_path / f".r.partial-{_dead_pid()}@000000-abcd1234"          # another machine's
    unknown = tmp_path / ".r.partial-k3j4h5g6"                                     # the old naming: no PID
    other = tmp_path / f".s.partial-{_dead_pid()}@{userpaths.HOST}-abcd1234"     # another folder's
    for folder in (dead, alive, elsewhere, unknown, other):
        folder.mkdir()
        (folder / "results.csv").write_text("half")
    assert main(["run", "EX1", *QUICK, "--no-progress", "--out", str(out)]) == 0
    assert not dead.exists() and alive.exists() and elsewhere.exists() and unknown.exists() and other.exists()
    assert (out / "results.csv").is_file()


@pytest.mark.timing_sensitive  # catches the run between its first results and its end, against a wall-clock deadline
def test_a_run_killed_while_it_publishes_leaves_a_partial_folder_the_next_run_removes(tmp_path):
    """SIGKILL runs no cleanup: the folder the run was filling stays, named with its PID."""
    out = tmp_path / "r"
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator", "run", "EX1", "--no-progress", "--out", str(out),
                             "--set", "scenario.stop_time=120"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    try:
        while not any(any(p.iterdir()) for p in tmp_path.glob(".r.partial-*")):  # its results being written
            assert proc.poll() is None and time.monotonic() < deadline, "the run ended before it was caught"
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    left = list(tmp_path.glob(".r.partial-*"))
    assert [p.name.startswith(f".r.partial-{proc.pid}@{userpaths.HOST}-") for p in left] == [True]
    assert main(["run", "EX1", *QUICK, "--no-progress", "--out", str(out)]) == 0
    assert not list(tmp_path.glob(".r.partial-*")) and (out / "results.csv").is_file()


# ---------------------------------------------------------------------- minor: the scenario file is named
@pytest.mark.parametrize("overrides, says", [
    (["instances.arm_a.parameters.hand_mass=0"], "arm_a: fmi2GetReal at t = 0 s"),
    # within the declared bounds, but 5000 samples: more than the FMU's delay line holds
    (["instances.human_a.parameters.visual_delay=0.5", "instances.human_a.parameters.solver_step=0.0001"], "human_a:"),
], ids=["component", "component-limit"])
def test_an_error_after_the_scenario_loaded_names_the_scenario_file(capsys, tmp_path, overrides, says):
    sets = [a for o in overrides for a in ("--set", o)]
    line = error_line(capsys, ["run", "EX1", "--no-progress", *QUICK, "--out", str(tmp_path / "r"), *sets])
    assert line.startswith(f"exo-cosim: error: {ROOT / 'scenarios' / 'EX1.toml'}: ") and says in line, line


def test_an_archive_error_names_the_scenario_file_and_the_fmu(capsys, tmp_path):
    bad = tmp_path / "bad.fmu"
    bad.write_text("not a zip")
    line = error_line(capsys, ["export-ssp", "EX1", str(tmp_path / "x.ssp"), "--set", f"instances.arm_a.fmu={bad}"])
    assert line.startswith(f"exo-cosim: error: {ROOT / 'scenarios' / 'EX1.toml'}: ") and f"{bad}: not an FMU" in line


# ---------------------------------------------------------------------- minor: control characters escaped
@pytest.mark.parametrize("args, shown", [
    (["run", "bad\nname\x1b[31m.toml"], "bad\\nname\\x1b[31m.toml"),
    (["run", "EX1", "--set", "instances.arm\n_a.parameters.r=1"], "arm\\n_a"),
    (["run", "EX1", "--set", "instances.arm_a.parameters.r\x07=1"], "r\\x07"),
    (["describe", "x\u202e.fmu"], "x\\u202e.fmu"),
    (["run", os.fsdecode(b"bad\xff.toml")], "bad\\xff.toml"),
], ids=["file-name", "instance", "key", "bidi", "not-utf8"])
def test_control_characters_in_echoed_names_are_escaped(capsys, args, shown):
    line = error_line(capsys, args)
    assert shown in line and line.isprintable(), line


def test_control_characters_in_a_scenario_table_stay_on_one_line(capsys, tmp_path):
    scenario = tmp_path / "ctl.toml"
    scenario.write_text('[scenario]\nname = "ctl"\nstop_time = 0.01\n[instances."arm\\u001b[2J_a"]\nfmu = "none"\n')
    line = error_line(capsys, ["run", str(scenario), "--no-progress"])
    assert "arm\\x1b[2J_a" in line and line.isprintable()


def test_a_sweep_name_with_control_characters_is_escaped(capsys, tmp_path):
    path = sweep_file(tmp_path, SWEEP.replace('name = "r"', 'name = "r\\u000d"'))
    line = error_line(capsys, ["sweep", str(path), "--check"])
    assert "'r\\r'" in line and line.isprintable()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.text(st.characters(exclude_characters="/\x00", exclude_categories=("Cs",)), min_size=1, max_size=40))
def test_any_file_name_gives_exit_2_and_one_printable_line(name, tmp_path_factory, capsys):
    folder = tmp_path_factory.mktemp("names")
    path = folder / f"{name}.toml"
    try:
        path.write_text("[scenario\n")  # bad TOML: the error names the file
    except OSError:  # "." or ".." and the like
        return
    line = error_line(capsys, ["run", str(path)])
    assert line.isprintable() and "TOML" in line
