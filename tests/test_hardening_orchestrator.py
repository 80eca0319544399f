"""The orchestrator under hostile or careless input: FMU archives, parameters out of
their FMI type, shapes and types checked at load, bounded memory and disk, whole result
sets, and SIGTERM. The CLI's contract: exit 0, or one line naming the file and field with
exit 2 (130/143 after SIGINT/SIGTERM), never a traceback."""
from __future__ import annotations

import copy
import glob
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from lxml import etree

from conftest import ROOT, fmu_path
from orchestrator.cli import main
from orchestrator.cosim import CosimError, FmuComponent, ScenarioError, build, load, observers, run
from orchestrator.cosim import archive
from orchestrator.cosim.archive import EXTRACTIONS, ArchiveError


def one_line_error(capsys, args, exit_code=2) -> str:
    assert main(args) == exit_code
    err = capsys.readouterr().err.strip().splitlines()
    err = [line for line in err if "UserWarning" not in line and "commands = sorted" not in line]
    assert len(err) == 1 and err[0].startswith("exo-cosim: error:"), err
    return err[0]


def rebuilt(src: Path, dst: Path, *, rename=None, add=None, replace=None) -> Path:
    """A copy of the FMU at `src` with members renamed, added or their text replaced."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            name = (rename or {}).get(info.filename, info.filename)
            if replace and info.filename in replace:
                data = replace[info.filename](data)
            zout.writestr(name, data)
        for name, data in (add or {}).items():
            zout.writestr(name, data)
    return dst


# ---------------------------------------------------------------------- archives
def test_a_file_that_is_no_zip_is_one_line(capsys, tmp_path):
    bad = tmp_path / "bad.fmu"
    bad.write_text("not a zip")
    assert f"{bad}: not an FMU (not a zip archive)" in one_line_error(capsys, ["describe", str(bad)])


def test_a_member_outside_the_folder_is_refused_before_extraction(capsys, tmp_path):
    bad = rebuilt(fmu_path("target"), tmp_path / "slip.fmu", add={"/etc/evil": b"x", "../up": b"y"})
    assert "would be extracted outside the FMU's folder" in one_line_error(capsys, ["describe", str(bad)])


def test_malformed_xml_is_one_line(capsys, tmp_path):
    bad = rebuilt(fmu_path("target"), tmp_path / "xml.fmu",
                  replace={"modelDescription.xml": lambda d: d[: len(d) // 2]})
    line = one_line_error(capsys, ["describe", str(bad)])
    # lxml's own message, with its line and column, read here from lxml directly (which names
    # its source "<string>" where fmpy's parse names the member)
    with zipfile.ZipFile(bad) as z, pytest.raises(etree.XMLSyntaxError) as parsed:
        etree.fromstring(z.read("modelDescription.xml"))
    message = str(parsed.value).split(" (<string>")[0]
    assert f"{bad}: modelDescription.xml: {message} (modelDescription.xml, line" in line, (line, message)


def test_an_xml_error_whose_position_is_on_a_line_of_its_own_keeps_it(capsys, tmp_path):
    """lxml's message of a NUL character has its line and column on a second line: the
    one line joins them (it kept the first alone, without the position)."""
    bad = rebuilt(fmu_path("target"), tmp_path / "nul.fmu",
                  replace={"modelDescription.xml": lambda d: d.replace(b"<ModelVariables>", b"<ModelVariables>\x00", 1)})
    line = one_line_error(capsys, ["describe", str(bad)])
    assert re.search(r"nul\.fmu: modelDescription\.xml: Invalid character: .* out of allowed range, line \d+, "
                     r"column \d+ \(modelDescription\.xml, line \d+\)", line), line


def test_a_model_description_the_schema_refuses_names_its_first_error_and_counts_the_rest(capsys, tmp_path):
    """Well-formed XML that fmpy's FMI 2.0 schema refuses in three places: the line names the
    first (its element, attribute and why), not the heading above them, and counts the others."""
    def invalid(data: bytes) -> bytes:
        text = data.decode().replace('fmiVersion="2.0"', 'fmiVersion="2.0" bogus="1"', 1)
        return re.sub(r'causality="\w+"', 'causality="sideways"', text, count=2).encode()
    bad = rebuilt(fmu_path("target"), tmp_path / "schema.fmu", replace={"modelDescription.xml": invalid})
    line = one_line_error(capsys, ["describe", str(bad)])
    assert line.endswith(f"{bad}: modelDescription.xml: not valid against the FMI schema: ERROR (line 2, column 0): "
                         "Element 'fmiModelDescription', attribute 'bogus': The attribute 'bogus' is not allowed. "
                         "(and 2 more)"), line


def private_tmp(monkeypatch, tmp_path) -> None:
    """Extractions go to a temporary folder of this test's own: in the shared /tmp, a run in
    another process that extracts an FMU meanwhile would look like a folder left behind."""
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))


def test_an_archive_that_expands_past_the_limit_is_refused_from_its_headers(monkeypatch, tmp_path):
    bomb = rebuilt(fmu_path("target"), tmp_path / "bomb.fmu", add={"resources/zeros": bytes(4 << 20)})
    assert bomb.stat().st_size < 1 << 20  # deflated, the 4 MiB of zeros take a few kB
    monkeypatch.setattr(archive, "MAX_UNCOMPRESSED", 2 << 20)
    private_tmp(monkeypatch, tmp_path)
    before = set(glob.glob(os.path.join(tempfile.gettempdir(), "exo_cosim_fmu_*")))
    import zipfile
    with zipfile.ZipFile(bomb) as z:  # the FMU's own members count too (its linux64 and win64 binaries)
        total = sum(info.file_size for info in z.infolist()) / 2**20
    assert 4 <= total < 6
    with pytest.raises(ArchiveError, match=rf"expands to {total:.0f} MiB, above the limit of 2 MiB"):
        FmuComponent(bomb, "bomb")
    assert set(glob.glob(os.path.join(tempfile.gettempdir(), "exo_cosim_fmu_*"))) == before


@pytest.mark.parametrize("rename, has", [
    (lambda n: None if n.startswith("binaries/") else n, "it has no binaries/ folder"),
    (lambda n: n.replace("linux64", "win64"), "it has binaries for win64 only"),
    (lambda n: n.replace("target.so", "other.so"), "binaries/linux64/ holds other.so"),
], ids=["none", "other-platform", "other-name"])
def test_an_fmu_without_this_platforms_binary_is_one_line_naming_the_folders(capsys, monkeypatch, tmp_path, rename,
                                                                            has):
    """fmpy's "Cannot find shared library" was a traceback, after the extraction."""
    extractions = own_tmp(monkeypatch, tmp_path)
    bad = tmp_path / "nobin.fmu"
    with zipfile.ZipFile(fmu_path("target")) as zin, zipfile.ZipFile(bad, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if rename(info.filename) is not None:
                zout.writestr(rename(info.filename), zin.read(info))
    msg = one_line_error(capsys, ["describe", str(bad)])
    assert f"{bad}: no binary for this platform (linux64): expected binaries/linux64/target.so; {has}" in msg
    assert "`fmpy compile` builds one" in msg  # our FMUs carry their sources
    msg = one_line_error(capsys, ["run", "EX1", "--no-progress", "--out", str(tmp_path / "r"),
                                  "--set", f"instances.target.fmu={bad}"])
    assert "EX1.toml: " in msg and "no binary for this platform" in msg
    assert not list(extractions.iterdir())  # nothing extracted, or all of it removed


def own_tmp(monkeypatch, tmp_path) -> Path:
    """A temporary folder of this test's own for the extractions (the machine's /tmp is
    shared with other processes that extract FMUs)."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def _understated(src: Path, dst: Path, member: str, size: int) -> Path:
    """A copy of `src` whose `member`'s headers (local and central) say it is `size`
    bytes uncompressed, fewer than it is."""
    data = bytearray(src.read_bytes())
    with zipfile.ZipFile(src) as z:
        info = z.getinfo(member)
    data[info.header_offset + 22:info.header_offset + 26] = size.to_bytes(4, "little")     # local header
    name, at = member.encode(), 0
    while True:  # its central directory entry
        at = data.index(b"PK\x01\x02", at)
        n = int.from_bytes(data[at + 28:at + 30], "little")
        if data[at + 46:at + 46 + n] == name:
            break
        at += 4
    data[at + 24:at + 28] = size.to_bytes(4, "little")
    dst.write_bytes(bytes(data))
    return dst


def test_a_member_whose_header_understates_its_size_is_an_archive_error_and_stays_bounded(capsys, monkeypatch,
                                                                                          tmp_path):
    """"Bad CRC-32" was a zipfile.BadZipFile traceback. The member is read to the size its
    header gives and no further (4 MiB of zeros whose header says 1 kB: 1 kB written)."""
    big = rebuilt(fmu_path("target"), tmp_path / "big.fmu", add={"resources/zeros": bytes(4 << 20)})
    bad = _understated(big, tmp_path / "crc.fmu", "resources/zeros", 1000)
    written = []
    real_rmtree = archive.shutil.rmtree

    def measured(folder, *a, **kw):  # the extraction folder's size, as it is removed
        written.append(sum(p.stat().st_size for p in Path(folder).rglob("*") if p.is_file()))
        return real_rmtree(folder, *a, **kw)
    monkeypatch.setattr(archive.shutil, "rmtree", measured)
    extractions = own_tmp(monkeypatch, tmp_path)
    msg = one_line_error(capsys, ["describe", str(bad)])
    assert f"{bad}: member 'resources/zeros' is corrupt: Bad CRC-32 for file 'resources/zeros'" in msg
    assert written and written[0] < 1 << 20  # the target FMU's files and 1000 of the 4 MiB
    assert not list(extractions.iterdir())


def test_corrupt_deflate_data_is_an_archive_error(capsys, tmp_path):
    bad = rebuilt(fmu_path("target"), tmp_path / "zlib.fmu", add={"resources/noise": os.urandom(1 << 16)})
    data = bytearray(bad.read_bytes())
    with zipfile.ZipFile(bad) as z:
        info = z.getinfo("binaries/linux64/target.so")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    data[start:start + 64] = bytes(range(64))  # the deflate stream's first bytes, garbage
    bad.write_bytes(bytes(data))
    msg = one_line_error(capsys, ["describe", str(bad)])
    assert f"{bad}: member 'binaries/linux64/target.so' is corrupt:" in msg


def test_a_model_identifier_that_is_not_a_c_identifier_is_refused(capsys, tmp_path):
    """It names the binary's file: '../../x' would load a library from outside the FMU."""
    bad = rebuilt(fmu_path("target"), tmp_path / "mid.fmu", replace={
        "modelDescription.xml": lambda d: d.replace(b'modelIdentifier="target"', b'modelIdentifier="../../x"')})
    msg = one_line_error(capsys, ["describe", str(bad)])
    assert "the model identifier '../../x' is not a C identifier" in msg


def test_instances_of_one_fmu_share_one_extraction_removed_with_the_last(tmp_path):
    own = tmp_path / "exo_arm.fmu"  # a copy no other test holds open
    shutil.copyfile(fmu_path("exo_arm"), own)
    before = set(EXTRACTIONS.folders())
    a = FmuComponent(own, "a")
    b = FmuComponent(own, "b")
    shared = set(EXTRACTIONS.folders()) - before
    assert len(shared) == 1
    a.terminate()
    assert os.path.isdir(next(iter(shared)))
    b.terminate()
    assert not os.path.exists(next(iter(shared))) and set(EXTRACTIONS.folders()) == before


def test_an_fmu_that_fails_to_instantiate_leaves_no_folder(monkeypatch, tmp_path):
    src = fmu_path("target")
    wrong = rebuilt(src, tmp_path / "guid.fmu", replace={
        "modelDescription.xml": lambda d: d.replace(b'guid="{', b'guid="{0', 1)})
    private_tmp(monkeypatch, tmp_path)
    before = set(glob.glob(os.path.join(tempfile.gettempdir(), "exo_cosim_fmu_*")))
    with pytest.raises(CosimError, match="fmi2Instantiate"):
        FmuComponent(wrong, "wrong")
    assert set(glob.glob(os.path.join(tempfile.gettempdir(), "exo_cosim_fmu_*"))) == before


# ---------------------------------------------------------------------- messages and values
def test_each_instance_hears_its_own_fmus_messages(capsys, tmp_path):
    """fmpy's native logger proxy is global: the messages went to the last instance made."""
    msg = one_line_error(capsys, ["run", "EX2", "--no-progress", "--out", str(tmp_path / "r"),
                                  "--set", "instances.arm_a.parameters.hand_mass=0"])
    assert msg.startswith(f"exo-cosim: error: {ROOT / 'scenarios' / 'EX2.toml'}: arm_a:")  # the file, then who
    err = capsys.readouterr().err
    system_error = None
    try:
        build(load("EX2").with_overrides({"instances.arm_a.parameters.hand_mass": 0.0}))
    except CosimError as e:
        system_error = str(e)
    if system_error is None:  # refused only once the values are used: run it
        with pytest.raises(CosimError) as e:
            run(build(load("EX2").with_overrides({"instances.arm_a.parameters.hand_mass": 0.0,
                                                  "scenario.stop_time": 0.01})), ["arm_a.x"])
        system_error = str(e.value)
    assert system_error.startswith("arm_a:") and "parameter hand_mass: must be > 0" in system_error, system_error
    assert "hand_mass" in msg and "\n" not in msg


@pytest.mark.parametrize("field, value, message", [
    ("instances.target.parameters.seed", "4294967297", r"instances\.target\.parameters\.seed: seed = 4294967297 is "
                                                      r"outside the FMI Integer range"),
    ("metrics.target", '"target.t[1]"', r"metrics\.target: target\.t\[1\] has 1 element\(s\) but arms\.a's arm_a\.x "
                                         r"has 2"),
    ("subjects.humans", '[["human_a"], "human_b"]', r"subjects\.humans: must name two human_hand instances"),
])
def test_values_of_the_wrong_type_or_shape_are_refused_at_load(capsys, tmp_path, field, value, message):
    import re
    msg = one_line_error(capsys, ["run", "EX2", "--no-progress", "--out", str(tmp_path / "r"),
                                  "--set", f"{field}={value}"])
    assert re.search(message, msg), msg
    assert not (tmp_path / "r").exists()


def test_a_bad_calibration_time_is_reported_against_the_scenario_that_sets_it(capsys, tmp_path):
    msg = one_line_error(capsys, ["run", "EX4", "--no-progress", "--out", str(tmp_path / "r"),
                                  "--set", "subjects.calibration_time=0.0005"])
    assert "EX4.toml: subjects.calibration_time: 0.0005 s is not a whole number" in msg


# ---------------------------------------------------------------------- memory and disk
def test_a_run_too_long_for_the_disk_is_refused_before_it_starts(capsys, tmp_path):
    t0 = time.monotonic()
    msg = one_line_error(capsys, ["run", "EX2", "--no-progress", "--out", str(tmp_path / "r"),
                                  "--set", "scenario.stop_time=1e6"])
    assert "scenario.stop_time: results.csv would take up to" in msg and time.monotonic() - t0 < 30
    with pytest.raises(CosimError, match=r"more than the .* GiB free"):
        observers.trace_buffer(10**12, 26)


def test_a_trace_past_the_memory_limit_goes_to_disk_with_the_same_numbers(monkeypatch):
    sc = load("EX1").with_overrides({"scenario.stop_time": 1.0})
    in_memory = run(build(sc), ["arm_a.x", "ctrl_a.tau"])
    monkeypatch.setattr(observers, "MEMORY_LIMIT", 1000)
    spilled = run(build(sc), ["arm_a.x", "ctrl_a.tau"])
    assert isinstance(spilled.data, np.memmap) and np.array_equal(spilled.data, in_memory.data)


# ---------------------------------------------------------------------- whole result sets
def test_a_run_replaces_its_folder_whole_and_a_failing_one_leaves_it_alone(monkeypatch, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "stale.txt").write_text("an older run's file")
    assert main(["run", "EX1", "--no-progress", "--out", str(out), "--set", "scenario.stop_time=0.2"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["figure.png", "metadata.json", "metrics.json", "results.csv"]
    published = {p.name: p.read_bytes() for p in out.iterdir()}
    from orchestrator.experiments import extension

    def broken(self, result, out_dir):
        raise OSError("disk full (planted)")
    monkeypatch.setattr(extension.PaperExperiments, "save", broken)
    with pytest.raises(OSError, match="planted"):
        main(["run", "EX1", "--no-progress", "--out", str(out), "--set", "scenario.stop_time=0.3"])
    assert {p.name: p.read_bytes() for p in out.iterdir()} == published
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no partial folder left


@pytest.mark.parametrize("sig, code, name", [(signal.SIGTERM, 143, "SIGTERM"), (signal.SIGINT, 130, "SIGINT")])
def test_a_signal_ends_the_run_with_one_line_and_publishes_nothing(tmp_path, sig, code, name):
    out = tmp_path / "run"
    env = dict(os.environ, TMPDIR=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator", "run", "EX2", "--no-progress", "--out", str(out),
                             "--set", "scenario.stop_time=2000"], cwd=ROOT, env=env, stderr=subprocess.PIPE,
                            text=True)
    time.sleep(4.0)  # past loading, inside the run
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    lines = [line for line in err.strip().splitlines() if "Warning" not in line and "commands = sorted" not in line]
    assert proc.returncode == code and lines == [f"exo-cosim: interrupted by {name}; nothing partial was published"]
    assert not out.exists() and not list(tmp_path.glob(".run.partial-*"))
    assert not list(tmp_path.glob("exo_cosim_fmu_*"))  # every extraction removed


# ---------------------------------------------------------------------- the contract, by property
EX2 = load("EX2")
NASTY = st.one_of(st.none(), st.booleans(), st.integers(-2**40, 2**40), st.floats(allow_nan=True),
                  st.text(max_size=8), st.lists(st.integers(), max_size=3), st.dictionaries(st.text(max_size=3),
                                                                                            st.integers(), max_size=2))


def _paths(node, prefix=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))


PATHS = sorted(set(_paths(EX2.raw)), key=str)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutations=st.lists(st.tuples(st.sampled_from(PATHS), st.one_of(NASTY, st.just("<delete>"))), min_size=1,
                          max_size=3))
def test_mutated_scenarios_get_exit_0_or_one_line_with_exit_2(mutations, tmp_path_factory, capsys):
    raw = copy.deepcopy(EX2.raw)
    raw["scenario"]["stop_time"] = 0.02
    for path, value in mutations:
        node = raw
        for key in path[:-1]:
            node = node.get(key) if isinstance(node, dict) else None
            if not isinstance(node, dict):
                break
        else:
            if value == "<delete>":
                node.pop(path[-1], None)
            else:
                node[path[-1]] = value
    if isinstance(raw.get("scenario"), dict) and isinstance(raw["scenario"].get("stop_time"), (int, float)) \
            and not isinstance(raw["scenario"]["stop_time"], bool) and raw["scenario"]["stop_time"] > 0.05:
        raw["scenario"]["stop_time"] = 0.05  # keep each case short; long runs have their own test
    folder = tmp_path_factory.mktemp("case")
    scenario_file = folder / "mutant.toml"
    scenario_file.write_text(_to_toml(raw))
    code = main(["run", str(scenario_file), "--no-progress", "--out", str(folder / "out")])
    err = [line for line in capsys.readouterr().err.strip().splitlines()
           if "UserWarning" not in line and "commands = sorted" not in line]
    assert code in (0, 2), (mutations, err)
    if code == 2:
        assert len(err) >= 1 and err[0].startswith("exo-cosim: error:") and "Traceback" not in "\n".join(err)


def _to_toml(raw) -> str:
    """A minimal TOML writer for the mutated tables (inline tables, JSON-like values)."""
    import json
    import math

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        if isinstance(v, int):
            return str(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v if x is not None) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items() if x is not None) + " }"
        return '""'

    lines = [f"{json.dumps(k)} = {value(v)}" for k, v in raw.items() if v is not None]
    return "\n".join(lines) + "\n"


def test_xml_entity_expansion_in_a_model_description_is_contained(tmp_path):
    """A billion-laughs entity in modelDescription.xml (internal entities are legal in
    attributes; external ones are not even well-formed there) must neither hang nor
    expand: libxml2's amplification limit refuses it, and we say so in one line."""
    levels = "".join(f'<!ENTITY e{i} "{f"&e{i - 1};" * 10}">' for i in range(1, 10))
    doctype = f'<!DOCTYPE fmiModelDescription [<!ENTITY e0 "lol">{levels}]>\n'.encode()

    def inject(data: bytes) -> bytes:
        head, sep, rest = data.partition(b"?>")
        return head + sep + b"\n" + doctype + rest.replace(b'description="', b'description="&e9;', 1)

    bad = rebuilt(fmu_path("target"), tmp_path / "laughs.fmu", replace={"modelDescription.xml": inject})
    t0 = time.monotonic()
    with pytest.raises(ArchiveError, match=r"laughs\.fmu: modelDescription\.xml:"):
        FmuComponent(bad, "laughs")
    assert time.monotonic() - t0 < 10
