"""SSP import: `exo-cosim run SYSTEM.ssp` (it answered with a TOML decoding error, even
for the project's own export). The export of each shipped experiment, imported, runs
to the bit like its TOML file; an SSP edited as another tool would edit it (a component
renamed, a binding changed, a component's values moved to an .ssv file) runs and gives
what the edit means: the TOML run with the same edit, to the bit, and libcosim's run of
the same file under Jacobi. A malformed SSP is one line naming the SSD's element,
exit 2."""
from __future__ import annotations

import csv
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from lxml import etree

from orchestrator.cli import main
from orchestrator.cosim import load
from orchestrator.cosim.errors import ScenarioError

SSD = "SystemStructure.ssd"
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
SECONDS = 2.0


@pytest.fixture(autouse=True)
def ssp_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("EXO_COSIM_SSP_CACHE", str(tmp_path / "ssp-cache"))


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    data = np.array(rows[1:], dtype=float)
    return {name: data[:, i] for i, name in enumerate(rows[0])}


def cli(capsys, *args) -> tuple[int, str]:
    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


def rewrite(ssp: Path, out: Path, edit, extra: dict[str, bytes] | None = None) -> Path:
    """`ssp` with its SSD edited by `edit(root)` (lxml) and `extra` members added, as
    another tool would write it."""
    with zipfile.ZipFile(ssp) as z:
        members = {n: z.read(n) for n in z.namelist()}
    root = etree.fromstring(members[SSD])
    edit(root)
    members[SSD] = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
    members.update(extra or {})
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return out


def input_sources(ssp: Path) -> dict[str, str]:
    """endElement.endConnector -> startElement.startConnector of every connection."""
    with zipfile.ZipFile(ssp) as z:
        root = etree.fromstring(z.read(SSD))
    return {f"{c.get('endElement')}.{c.get('endConnector')}": f"{c.get('startElement')}.{c.get('startConnector')}"
            for c in root.iterfind(".//ssd:Connection", NS)}


def assert_same_trace(toml: dict, ssp: dict, sources: dict, renamed: dict | None = None):
    """Every column of the TOML run, in the SSP run (which records every output): an
    output as itself, a recorded input as the output that drives it."""
    renamed = renamed or {}

    def in_ssp(column: str) -> str:
        instance, _, port = column.partition(".")
        column = f"{renamed.get(instance, instance)}.{port}"
        return column if column in ssp else sources[column]

    assert len(toml) > 10
    for column, values in toml.items():
        np.testing.assert_array_equal(ssp[in_ssp(column) if column != "time" else column], values, err_msg=column)


@pytest.mark.parametrize("name", ["EX1", "EX2", "EX3", "EX4", "paperB/proposed"])
def test_the_export_imported_runs_to_the_bit_like_the_toml(tmp_path, capsys, name):
    stop = ["--set", f"scenario.stop_time={SECONDS}"]
    ssp = tmp_path / "system.ssp"
    assert cli(capsys, "export-ssp", name, ssp, *stop) == (0, "")
    code, err = cli(capsys, "run", name, "--out", tmp_path / "toml", "--no-progress", *stop)
    assert code == 0, err
    code, err = cli(capsys, "run", ssp, "--out", tmp_path / "ssp", "--no-progress")
    assert code == 0, err
    toml, imported = read_csv(tmp_path / "toml" / "results.csv"), read_csv(tmp_path / "ssp" / "results.csv")
    assert len(imported["time"]) == round(SECONDS / 1e-3) + 1
    assert_same_trace(toml, imported, input_sources(ssp))


def test_a_jacobi_scenario_comes_back_jacobi(tmp_path, capsys):
    """The SSD had no place for the master's algorithm: a Jacobi scenario, exported and
    imported, ran Gauss-Seidel."""
    stop = ["--set", f"scenario.stop_time={SECONDS}"]
    jacobi = ["--set", 'scenario.algorithm="jacobi"']
    ssp = tmp_path / "system.ssp"
    assert cli(capsys, "export-ssp", "EX1", ssp, *stop, *jacobi) == (0, "")
    assert load(ssp).algorithm == "jacobi"
    for out, args in (("ssp", [ssp]), ("jacobi", ["EX1", *stop, *jacobi]), ("gauss-seidel", ["EX1", *stop])):
        code, err = cli(capsys, "run", *args, "--out", tmp_path / out, "--no-progress")
        assert code == 0, err
    imported, toml, other = (read_csv(tmp_path / out / "results.csv") for out in ("ssp", "jacobi", "gauss-seidel"))
    assert_same_trace(toml, imported, input_sources(ssp))
    assert not np.array_equal(other["arm_a.x[1]"], imported["arm_a.x[1]"])  # the algorithm matters


@pytest.mark.parametrize("attribute, value, element, reason", [
    ("algorithm", "runge-kutta", "DefaultExperiment: Annotation 'exo-cosim': exo:Master algorithm",
     "'runge-kutta'"),
    ("stopTime", "1.0005", "DefaultExperiment stopTime", "1.0005 s is not a whole number of 0.001 s steps"),
    ("baseStepSize", "-0.001", "DefaultExperiment: osp:FixedStepAlgorithm baseStepSize (or the System's "
                               "oms:FixedStepMaster stepSize)", "must be > 0, got -0.001"),
])
def test_a_head_value_the_scenario_refuses_is_named_at_its_ssd_element(tmp_path, capsys, attribute, value,
                                                                       element, reason):
    """The SSD's stop time, step and master algorithm become the scenario's head; a value
    the scenario refuses is named where the SSD holds it, not by the scenario.* field of a
    TOML file, which the SSP does not have."""
    ssp = tmp_path / "system.ssp"
    assert cli(capsys, "export-ssp", "EX1", ssp, "--set", f"scenario.stop_time={SECONDS}") == (0, "")

    def edit(root):
        [holder] = [e for e in root.iter() if e.get(attribute) is not None]
        holder.set(attribute, value)

    bad = rewrite(ssp, tmp_path / "bad.ssp", edit)
    with pytest.raises(ScenarioError) as e:
        load(bad)
    message = str(e.value)
    assert message.startswith(f"{bad}: SystemStructure.ssd: {element}: "), message
    assert reason in message and "scenario." not in message, message


def test_the_imported_scenario_is_the_ssds_system(tmp_path, capsys):
    ssp = tmp_path / "EX4.ssp"
    assert cli(capsys, "export-ssp", "EX4", ssp) == (0, "")
    scenario, original = load(ssp), load("EX4")
    assert list(scenario.instances) == list(original.instances)
    assert (scenario.name, scenario.stop_time, scenario.step_size, scenario.algorithm) == \
        ("EX4", 20.0, 0.001, "gauss-seidel")
    assert scenario.instances["ctrl_m"].parameters["r"] == 0.04
    assert {i.fmu.name for i in scenario.instances.values()} == {i.fmu.name for i in original.instances.values()}
    assert {(str(a), str(b)) for a, b in scenario.connections} >= {("arm_m.x[1]", "estimator.x[1]")}
    assert "arm_m.x[1]" in {str(r) for r in scenario.record}


# ---------------------------------------------------------------------- edited as another tool would
def edited(ex4: Path, out: Path) -> Path:
    """ctrl_f renamed follower; the target's fade_in bound to 1 s; arm_f's values moved to an .ssv."""
    ssv = {}

    def edit(root):
        for c in root.iterfind(".//ssd:Component", NS):
            if c.get("name") == "ctrl_f":
                c.set("name", "follower")
            if c.get("name") == "target":
                [fade_in] = [p for p in c.iterfind(".//ssv:Parameter", NS) if p.get("name") == "fade_in"]
                fade_in[0].set("value", "1.0")
            if c.get("name") == "arm_f":
                binding = c.find("ssd:ParameterBindings/ssd:ParameterBinding", NS)
                values = binding.find("ssd:ParameterValues", NS)
                [parameter_set] = values
                binding.remove(values)
                binding.set("source", "resources/arm_f.ssv")
                ssv["resources/arm_f.ssv"] = etree.tostring(parameter_set, xml_declaration=True, encoding="UTF-8")
        for c in root.iterfind(".//ssd:Connection", NS):
            for end in ("startElement", "endElement"):
                if c.get(end) == "ctrl_f":
                    c.set(end, "follower")

    return rewrite(ex4, out, edit, ssv)  # edit fills ssv before the members are written


@pytest.fixture(scope="module")
def ex4_ssp(tmp_path_factory):
    ssp = tmp_path_factory.mktemp("ex4") / "EX4.ssp"
    assert main(["export-ssp", "EX4", str(ssp), "--set", f"scenario.stop_time={SECONDS}"]) == 0
    return ssp


def test_an_edited_ssp_runs_what_the_edit_means(tmp_path, capsys, ex4_ssp):
    ssp = edited(ex4_ssp, tmp_path / "edited.ssp")
    with zipfile.ZipFile(ssp) as z:
        assert "resources/arm_f.ssv" in z.namelist()
    code, err = cli(capsys, "run", ssp, "--out", tmp_path / "ssp", "--no-progress")
    assert code == 0, err
    code, err = cli(capsys, "run", "EX4", "--out", tmp_path / "toml", "--no-progress",
                    "--set", f"scenario.stop_time={SECONDS}", "--set", "instances.target.parameters.fade_in=1.0")
    assert code == 0, err
    toml, imported = read_csv(tmp_path / "toml" / "results.csv"), read_csv(tmp_path / "ssp" / "results.csv")
    assert "follower.tau[1]" in imported and "ctrl_f.tau[1]" not in imported
    assert_same_trace(toml, imported, input_sources(ssp), renamed={"ctrl_f": "follower"})
    code, _ = cli(capsys, "run", ex4_ssp, "--out", tmp_path / "plain", "--no-progress")
    plain = read_csv(tmp_path / "plain" / "results.csv")
    assert code == 0 and not np.array_equal(plain["ctrl_m.tau[1]"], imported["ctrl_m.tau[1]"])  # the edit mattered


def test_libcosim_runs_the_edited_ssp_as_the_import_does_under_jacobi(tmp_path, capsys, ex4_ssp):
    ssp = edited(ex4_ssp, tmp_path / "edited.ssp")
    code, err = cli(capsys, "run", ssp, "--out", tmp_path / "ours", "--no-progress",
                    "--set", 'scenario.algorithm="jacobi"')
    assert code == 0, err
    ours = read_csv(tmp_path / "ours" / "results.csv")
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(str(ssp), step_size=1_000_000)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    columns = {"arm_f": ("x[1]", "x[2]"), "follower": ("tau[1]", "tau[2]"), "ctrl_m": ("tau[1]", "tau[2]")}
    index = {name: execution.slave_index_from_instance_name(name) for name in columns}
    refs = {name: [next(v.reference for v in execution.slave_variables(index[name]) if v.name.decode() == port)
                   for port in ports] for name, ports in columns.items()}
    theirs = {name: [] for name in columns}
    for _ in range(round(SECONDS * 1000)):
        execution.step()
        for name in columns:
            theirs[name].append(observer.last_real_values(index[name], refs[name]))
    for name, ports in columns.items():
        mine = np.column_stack([ours[f"{name}.{p}"][1:] for p in ports])
        difference = np.max(np.abs(np.array(theirs[name]) - mine))
        print(f"{name}: libcosim vs the imported SSP under Jacobi, max |difference| {difference:.1e}")
        np.testing.assert_array_equal(np.array(theirs[name]), mine, err_msg=name)


# ---------------------------------------------------------------------- malformed, one line each
def _component(root, name):
    return next(c for c in root.iterfind(".//ssd:Component", NS) if c.get("name") == name)


def _set(element, **attributes):
    for k, v in attributes.items():
        element.set(k, v)


MALFORMED = {
    "missing FMU": (lambda r: _set(_component(r, "arm_m"), source="resources/nowhere.fmu"),
                    r"SystemStructure\.ssd: Component 'arm_m': source 'resources/nowhere\.fmu' is neither a member "
                    r"of the archive nor a file beside it"),
    "unknown connector": (lambda r: _set(next(r.iterfind(".//ssd:Connection", NS)), endConnector="x_reff[1]"),
                          r"SystemStructure\.ssd: Connection 1 \(target\.t\[1\] -> ctrl_m\.x_reff\[1\]\): endConnector "
                          r"'x_reff\[1\]' is not a connector of component 'ctrl_m' \(did you mean 'x_ref\[1\]'"),
    "unknown component": (lambda r: _set(next(r.iterfind(".//ssd:Connection", NS)), startElement="tagret"),
                          r"Connection 1 \(tagret\.t\[1\] -> ctrl_m\.x_ref\[1\]\): startElement 'tagret' is not a "
                          r"component"),
    "binding to a missing parameter": (
        lambda r: _set(next(p for p in _component(r, "ctrl_m").iterfind(".//ssv:Parameter", NS)
                            if p.get("name") == "r"), name="rr"),
        r"SystemStructure\.ssd: Component 'ctrl_m': ParameterBinding 1: Parameter 'rr': blf_controller\.fmu has no "
        r"variable 'rr' \(did you mean 'r'"),
    "a binding of the wrong type": (
        lambda r: next(p for p in _component(r, "target").iterfind(".//ssv:Parameter", NS)
                       if p.get("name") == "seed")[0].set("value", "1.5"),
        r"Component 'target': ParameterBinding 1: Parameter 'seed': '1\.5' is not a Integer"),
    "a connector the FMU lacks": (
        lambda r: _set(_component(r, "arm_m").find("ssd:Connectors/ssd:Connector", NS), name="qq[1]"),
        r"Component 'arm_m': Connector 'qq\[1\]': exo_arm\.fmu has no variable 'qq\[1\]' \(did you mean 'q\[1\]'"),
    "not schema-valid": (lambda r: _set(next(r.iterfind(".//ssd:Connection", NS)), bogus="1"),
                         r"SystemStructure\.ssd: not valid SSP 1\.0: .*bogus"),
}


def on_ssp(command: str, ssp: Path, out: Path) -> tuple[list, str]:
    """The arguments of `command` on the SSP `ssp` (writing to `out`, if it writes), and
    how its error line starts: with the SSP, or for a sweep with the sweep file's field
    that names it."""
    if command == "sweep":
        spec = out.parent / "sweep.toml"
        spec.write_text(f'[sweep]\nname = "bad"\nscenario = "{ssp}"\n\n[[axes]]\nname = "fade"\nvalues = [1.0, 2.0]\n'
                        'path = "instances.target.parameters.fade_in"\n')
        return ["sweep", spec, "--out", out, "--workers", "1", "--no-progress"], \
            f"exo-cosim: error: {spec}: sweep.scenario: {ssp}: "
    args = {"run": ["run", ssp, "--out", out, "--no-progress"], "describe": ["describe", ssp],
            "export-fmu": ["export-fmu", ssp, out]}[command]
    return args, f"exo-cosim: error: {ssp}: "


COMMANDS = ["run", "describe", "export-fmu", "sweep"]  # every command that takes a scenario, on an SSP


def nothing_written(command: str, out: Path) -> bool:
    """A run's folder or an export's file does not exist; a sweep's folder, made and
    probed before any work (it is resumed, not replaced), is empty."""
    return not out.exists() or (command == "sweep" and not any(out.iterdir()))


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", list(MALFORMED))
def test_a_malformed_ssp_is_one_line_naming_the_element(tmp_path, capsys, ex4_ssp, case, command):
    edit, expected = MALFORMED[case]
    ssp = rewrite(ex4_ssp, tmp_path / "bad.ssp", edit)
    args, start = on_ssp(command, ssp, tmp_path / "out")
    code, err = cli(capsys, *args)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith(start), err
    assert re.search(expected, err), err
    assert nothing_written(command, tmp_path / "out")


def test_an_xml_error_whose_position_lxml_puts_on_a_line_of_its_own_keeps_it(tmp_path, capsys, ex4_ssp):
    """A NUL character: lxml's message ends its first line after "out of allowed range"
    and gives the line and column on the next; the one line keeps both."""
    with zipfile.ZipFile(ex4_ssp) as z:
        members = {n: z.read(n) for n in z.namelist()}
    members[SSD] = members[SSD].replace(b"<ssd:Elements>", b"<ssd:Elements>\x00", 1)
    broken = tmp_path / "nul.ssp"
    with zipfile.ZipFile(broken, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    code, err = cli(capsys, "describe", broken)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert re.search(r"SystemStructure\.ssd: malformed XML: Invalid character: .* out of allowed range, "
                     r"line \d+, column \d+", err), err


@pytest.mark.parametrize("command", COMMANDS)
def test_bad_xml_and_a_non_zip_are_one_line(tmp_path, capsys, ex4_ssp, command):
    with zipfile.ZipFile(ex4_ssp) as z:
        members = {n: z.read(n) for n in z.namelist()}
    members[SSD] = members[SSD].replace(b"</ssd:Elements>", b"</ssd:Element>")
    broken = tmp_path / "broken.ssp"
    with zipfile.ZipFile(broken, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    args, start = on_ssp(command, broken, tmp_path / "out")
    code, err = cli(capsys, *args)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert err.startswith(start) and re.search(r"SystemStructure\.ssd: malformed XML: .*line \d+", err), err
    not_zip = tmp_path / "text.ssp"
    not_zip.write_text("[scenario]\n")
    args, start = on_ssp(command, not_zip, tmp_path / "out")
    code, err = cli(capsys, *args)
    assert (code, err) == (2, f"{start}file: not an SSP archive (not a zip file)\n")
    no_ssd = tmp_path / "empty.ssp"
    with zipfile.ZipFile(no_ssd, "w") as z:
        z.writestr("resources/x.txt", "")
    args, start = on_ssp(command, no_ssd, tmp_path / "out")
    code, err = cli(capsys, *args)
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.startswith(start), err
    assert "SystemStructure.ssd: not in the archive" in err
    absent = tmp_path / "absent.ssp"
    args, start = on_ssp(command, absent, tmp_path / "out")
    code, err = cli(capsys, *args)
    if command == "sweep":  # the sweep file's check of its scenario's path
        assert (code, err) == (2, f"exo-cosim: error: {args[1]}: sweep.scenario: scenario '{absent}' not found (a "
                               "file relative to the sweep file, or a name in the scenario folder; see `exo-cosim "
                               "list`)\n")
    else:
        assert (code, err) == (2, f"{start}file: does not exist (an SSP archive)\n")
    assert nothing_written(command, tmp_path / "out")


def test_an_fmu_is_extracted_once_per_archive_content(tmp_path, ex4_ssp):
    first = load(ex4_ssp).instances["arm_m"].fmu
    stamp = first.stat().st_mtime_ns
    again = load(ex4_ssp).instances["arm_m"].fmu
    assert again == first and again.stat().st_mtime_ns == stamp
    assert str(first).startswith(str(tmp_path / "ssp-cache"))
    with zipfile.ZipFile(ex4_ssp) as z:
        assert first.read_bytes() == z.read("resources/exo_arm.fmu")


def test_a_sweep_runs_an_ssp_and_sets_its_bindings(tmp_path, capsys, ex4_ssp):
    from orchestrator.sweep import table
    from orchestrator.sweep.run import run_sweep
    spec = tmp_path / "sweep.toml"
    spec.write_text(f'[sweep]\nname = "ssp"\nscenario = "{ex4_ssp}"\nrecord = [0, 1]\n\n[set]\n'
                    '"scenario.stop_time" = 0.5\n\n[[axes]]\nname = "fade"\nvalues = [1.0, 2.0]\n'
                    'path = "instances.target.parameters.fade_in"\n')
    run_sweep(spec, out=tmp_path / "out", workers=1, progress=False, timeout=120, echo=lambda *_: None)
    assert [r["status"] for r in table.read(tmp_path / "out")] == ["ok", "ok"]
    for i, fade_in in enumerate([1.0, 2.0]):
        code, err = cli(capsys, "run", ex4_ssp, "--out", tmp_path / f"run{i}", "--no-progress",
                        "--set", "scenario.stop_time=0.5", "--set", f"instances.target.parameters.fade_in={fade_in}")
        assert code == 0, err
        swept = read_csv(tmp_path / "out" / "runs" / f"{i:05d}" / "results.csv")
        alone = read_csv(tmp_path / f"run{i}" / "results.csv")
        assert swept.keys() == alone.keys()
        for column in swept:
            np.testing.assert_array_equal(swept[column], alone[column], err_msg=column)
    first, second = (read_csv(tmp_path / f"run{i}" / "results.csv")["target.t[1]"] for i in (0, 1))
    assert not np.array_equal(first, second)


# ---------------------------------------------------------------------- the other commands on an SSP
def stdout(capsys, *args) -> str:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert code == 0, err
    return out


@pytest.mark.parametrize("name", ["EX4", "paperB/proposed"])
def test_describe_lists_an_exported_ssp_as_its_toml(tmp_path, capsys, name):
    ssp = tmp_path / "system.ssp"
    assert cli(capsys, "export-ssp", name, ssp) == (0, "")
    toml, imported = stdout(capsys, "describe", name), stdout(capsys, "describe", ssp)
    assert imported == toml
    with zipfile.ZipFile(ssp) as z:
        root = etree.fromstring(z.read(SSD))
    lines = toml.splitlines()
    for c in root.iterfind(".//ssd:Component", NS):  # each component with its FMU's variables, as describe FMU lists them
        fmu = Path(c.get("source")).name
        [head] = [i for i, line in enumerate(lines) if line.startswith(f"{c.get('name')}: {fmu} (")]
        alone = stdout(capsys, "describe", load(name).instances[c.get("name")].fmu).splitlines()[2:]
        assert lines[head + 1:head + 1 + len(alone)] == alone
    connections = [f"  {c.get('startElement')}.{c.get('startConnector')} -> {c.get('endElement')}.{c.get('endConnector')}"
                   for c in root.iterfind(".//ssd:Connection", NS)]
    assert lines[lines.index(f"connections ({len(connections)}):") + 1:] == connections


def test_export_fmu_of_an_ssp_runs_to_the_bit_like_export_fmu_of_its_toml(tmp_path, capsys, ex4_ssp):
    from fmpy import read_model_description, simulate_fmu
    from_toml, from_ssp = tmp_path / "toml.fmu", tmp_path / "ssp.fmu"
    assert cli(capsys, "export-fmu", "EX4", from_toml) == (0, "")
    outputs = [v.name for v in read_model_description(str(from_toml)).modelVariables if v.causality == "output"]
    assert cli(capsys, "export-fmu", ex4_ssp, from_ssp, *[a for o in outputs for a in ("--output", o)]) == (0, "")
    assert [v.name for v in read_model_description(str(from_ssp)).modelVariables if v.causality == "output"] == outputs
    toml, imported = (simulate_fmu(str(fmu), stop_time=SECONDS, step_size=1e-3, output_interval=1e-3, output=outputs)
                      for fmu in (from_toml, from_ssp))
    assert len(toml) == round(SECONDS / 1e-3) + 1 and len(outputs) > 10
    for column in ("time", *outputs):
        np.testing.assert_array_equal(imported[column], toml[column], err_msg=column)
    assert np.ptp(toml["arm_m.x[1]"]) > 1e-3  # the arms moved


def test_a_sweep_of_an_ssp_gives_the_toml_sweeps_runs(tmp_path, ex4_ssp):
    from orchestrator.sweep import table
    from orchestrator.sweep.run import run_sweep
    traces = {}
    for kind, scenario in (("toml", "EX4"), ("ssp", ex4_ssp)):
        spec = tmp_path / f"{kind}.toml"
        spec.write_text(f'[sweep]\nname = "{kind}"\nscenario = "{scenario}"\nrecord = [0, 1]\n\n[set]\n'
                        '"scenario.stop_time" = 0.5\n\n[[axes]]\nname = "fade"\nvalues = [1.0, 2.0]\n'
                        'path = "instances.target.parameters.fade_in"\n')
        run_sweep(spec, out=tmp_path / kind, workers=1, progress=False, timeout=300, echo=lambda *_: None)
        rows = table.read(tmp_path / kind)
        assert [(r["status"], r["fade"]) for r in rows] == [("ok", 1.0), ("ok", 2.0)], rows
        traces[kind] = [read_csv(tmp_path / kind / "runs" / f"{i:05d}" / "results.csv") for i in (0, 1)]
    for toml, imported in zip(traces["toml"], traces["ssp"]):
        assert len(toml["time"]) == 501
        assert_same_trace(toml, imported, input_sources(ex4_ssp))
    assert not np.array_equal(traces["ssp"][0]["target.t[1]"], traces["ssp"][1]["target.t[1]"])  # the axis mattered

