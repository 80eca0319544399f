"""docs/scenario.schema.json, the scenario file's JSON Schema for editors: it is what the
engine's fields write now (``scenario.file_schema``, from the same ``Field``s that
``scenario.parse`` reads), every shipped scenario passes it, and what it can say it says
as the loader does: a file the schema refuses the loader refuses too, field for field.
Some checks only the loader can make, and the schema lets those files pass. And
docs/scenarios.md's scenario passes it, and its typos give the lines it shows."""
from __future__ import annotations

import copy
import json
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest

from orchestrator.cli import main
from orchestrator.cosim import ScenarioError, load, parse
from orchestrator.cosim.scenario import file_schema_json

ROOT = Path(__file__).resolve().parents[1]
TRACKED = ROOT / "docs" / "scenario.schema.json"
SCENARIOS = sorted(p for p in (ROOT / "scenarios").rglob("*.toml") if "scenario" in tomllib.loads(p.read_text()))


@pytest.fixture(scope="module")
def validator():
    schema = json.loads(TRACKED.read_text())
    jsonschema.Draft7Validator.check_schema(schema)
    return jsonschema.Draft7Validator(schema)


def raw(name: str) -> dict:
    return tomllib.loads((ROOT / "scenarios" / f"{name}.toml").read_text())


def written_by_the_engine(*args: str) -> str:
    """What `exo-cosim schema` writes in a process of its own, as `make scenario-schema`
    runs it: the schema lists the backends and extensions registered in the process, and
    this test process holds the test files' own (test_engine registers two backends)."""
    proc = subprocess.run([sys.executable, "-m", "orchestrator", "schema", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_the_tracked_schema_is_what_the_engine_writes_now():
    assert TRACKED.read_text() == written_by_the_engine(), \
        "docs/scenario.schema.json is stale: run `make scenario-schema` and commit it"


def test_the_command_writes_the_same_file(tmp_path, capsys):
    written_by_the_engine(str(tmp_path / "s.json"))
    assert (tmp_path / "s.json").read_text() == TRACKED.read_text()
    # in-process, the command prints what the function returns (whatever is registered)
    assert main(["schema"]) == 0 and json.loads(capsys.readouterr().out) == json.loads(file_schema_json())


def test_there_are_shipped_scenarios_to_check():
    names = {p.relative_to(ROOT / "scenarios").as_posix() for p in SCENARIOS}
    assert {"EX1.toml", "EX4.toml", "EX2_hil.toml", "paperB/proposed.toml"} <= names, names


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.relative_to(ROOT / "scenarios").as_posix())
def test_every_shipped_scenario_passes_the_schema(validator, path):
    errors = [f"{'.'.join(map(str, e.absolute_path))}: {e.message}" for e in validator.iter_errors(
        tomllib.loads(path.read_text()))]
    assert not errors, errors


def test_the_defaults_the_schema_states_are_the_loaders(validator):
    """A scenario without step_size, algorithm or backend gets the schema's defaults."""
    props = validator.schema["properties"]
    head, instance = props["scenario"]["properties"], props["instances"]["additionalProperties"]["properties"]
    minimal = {"scenario": {"name": "m", "stop_time": 1.0}, "instances": {"t": {"fmu": "target"}}}
    assert not list(validator.iter_errors(minimal))
    scenario = parse(minimal, ROOT / "scenarios" / "m.toml")
    assert (scenario.step_size, scenario.algorithm, scenario.instances["t"].backend) == \
        (head["step_size"]["default"], head["algorithm"]["default"], instance["backend"]["default"])


def edit(base: str, path: tuple, value) -> dict:
    """The scenario `base` with the key at `path` set to `value` (deleted if value is DELETE)."""
    out = copy.deepcopy(raw(base))
    node = out
    for key in path[:-1]:
        node = node.setdefault(key, {})
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


DELETE = object()
# (scenario, key path, value, the loader's field and message): refused by both
REFUSED = [
    ("EX2", ("scenari",), {"name": "x"}, r"scenari: unknown key"),
    ("EX2", ("scenario", "stop_time"), 0.0, r"scenario\.stop_time: must be > 0"),
    ("EX2", ("scenario", "stop_time"), DELETE, r"scenario\.stop_time: missing"),
    ("EX2", ("scenario", "step_size"), "1 ms", r"scenario\.step_size: must be a number"),
    ("EX2", ("scenario", "algorithm"), "jakobi", r"scenario\.algorithm: 'jakobi' is not one of"),
    ("EX2", ("scenario", "stop_tme"), 1.0, r"scenario\.stop_tme: unknown key"),
    ("EX2", ("scenario",), DELETE, r"scenario: missing table"),
    ("EX2", ("instances",), {}, r"instances: no instances"),
    ("EX2", ("instances", "arm.c"), {"fmu": "exo_arm"}, r"instances\.arm\.c: 'arm\.c' cannot name an instance"),
    ("EX2", ("instances", "arm_a", "parameter"), {"r": 1}, r"instances\.arm_a\.parameter: unknown key"),
    ("EX2", ("instances", "arm_a", "fmu"), DELETE, r"instances\.arm_a\.fmu: missing"),
    ("EX2", ("instances", "arm_a", "backend"), "nosuch", r"instances\.arm_a\.backend: 'nosuch' is not a backend"),
    ("EX2", ("instances", "arm_a", "parameters", "joint.q0"), [], r"parameters\.joint\.q0: empty list"),
    ("EX2", ("instances", "ctrl_a", "parameters", "r"), {"v": 1}, r"parameters\.r: must be a number, boolean"),
    ("EX2", ("instances", "human_a", "open_inputs"), "t", r"human_a\.open_inputs: must be a list of strings"),
    ("EX2", ("wiring", "connections"), [["target.t", "ctrl_a.x_ref", "x"]], r"connections\[0\]: must be a pair"),
    ("EX2", ("wiring", "connection"), [], r"wiring\.connection: unknown key"),
    ("EX2", ("record", "signals"), "arm_a.x", r"record\.signals: must be a list of strings"),
    ("EX2", ("record", "interval"), -0.01, r"record\.interval: must be > 0"),
    ("EX2", ("subjects", "group"), 4, r"subjects\.group: must be an integer in \[1, 3\]"),
    ("EX2", ("subjects", "roles"), "random", r"subjects\.roles: 'random' is not one of"),
    ("EX2", ("arms", "a", "controller"), DELETE, r"arms\.a\.controller: missing"),
    ("EX2", ("arms", "a", "hand"), "human_a", r"arms\.a\.hand: unknown key"),
    ("EX2", ("metrics", "targets"), "target.t", r"metrics\.targets: unknown key"),
    ("paperB/proposed", ("paper_b", "subject"), 3, r"paper_b\.subject: must be a string"),
    ("paperB/proposed", ("paper_b",), {}, r"paper_b\.subject: missing"),
]


@pytest.mark.parametrize("base, path, value, message", REFUSED, ids=[".".join(c[1]) for c in REFUSED])
def test_what_the_schema_refuses_the_loader_refuses(validator, base, path, value, message):
    scenario = edit(base, path, value)
    assert list(validator.iter_errors(scenario)), f"the schema passes {'.'.join(path)} = {value!r}"
    with pytest.raises(ScenarioError, match=message):
        parse(scenario, ROOT / "scenarios" / f"{base}.toml")


# What only the loader (or the run) can check: references across the file (an instance a
# connection, a signal, an arm or the subjects name; the backend whose options table an
# instance has), the world outside it (the FMU file, its ports and their bounds, the
# subjects file), arithmetic across fields (a whole number of steps), finiteness (TOML
# writes inf and nan, JSON Schema has no word for them), and conditions on another field's
# value (roles = "auto" needs a calibration). The schema lets these pass.
ONLY_THE_LOADER = [
    ("EX2", ("wiring", "connections"), [["target.t", "ctrl_x.x_ref"]], r"unknown instance 'ctrl_x'"),
    ("EX2", ("record", "signals"), ["arm_a"], r"record\.signals\[0\]: 'arm_a' is not 'instance\.port'"),
    ("EX2", ("instances", "arm_a", "fmu"), "exo_arm_nosuch", r"instances\.arm_a\.fmu: FMU .* does not exist"),
    ("EX2", ("scenario", "stop_time"), 1.0005, r"scenario\.stop_time: 1\.0005 s is not a whole number"),
    ("EX2", ("record", "interval"), 0.0015, r"record\.interval: 0\.0015 s is not a whole number"),
    ("EX2", ("scenario", "step_size"), float("inf"), r"scenario\.step_size: must be finite"),
    ("EX2", ("subjects", "roles"), "auto", r"subjects\.calibration: missing"),
    ("EX2", ("arms", "a", "human"), "human_x", r"arms\.a\.human: unknown instance 'human_x'"),
    ("EX2", ("instances", "arm_b", "can"), {"interface": "virtual"}, r"only an instance with backend = 'can'"),
    ("paperB/proposed", ("paper_b", "subject"), "subject9", r"'subject9' is not in subjects_paperB\.toml"),
]


@pytest.mark.parametrize("base, path, value, message", ONLY_THE_LOADER, ids=[".".join(c[1]) for c in ONLY_THE_LOADER])
def test_what_only_the_loader_checks(validator, base, path, value, message):
    scenario = edit(base, path, value)
    assert not list(validator.iter_errors(scenario))
    with pytest.raises(ScenarioError, match=message):
        parse(scenario, ROOT / "scenarios" / f"{base}.toml")


def test_instance_names_follow_the_loaders_rule(validator):
    """The schema's pattern for instance names is the loader's (portnames.INSTANCE_NAME)."""
    pattern = validator.schema["properties"]["instances"]["propertyNames"]["pattern"]
    for name in ("arm_a", "Arm-2", "x y", "arm.a", "arm[1]", "arm'", ""):
        scenario = edit("EX2", ("instances", name), {"fmu": "target"})
        by_schema = not list(validator.iter_errors(scenario))
        try:
            parse(scenario, ROOT / "scenarios" / "EX2.toml")
            by_loader = True
        except ScenarioError as e:
            assert "cannot name an instance" in str(e), e
            by_loader = False
        assert by_schema == by_loader == bool(re.search(pattern, name)), name


# ---------------------------------------------------------------------- docs/scenarios.md
GUIDE = ROOT / "docs" / "scenarios.md"
TEST_FMUS = ROOT / "build" / "testfmus"


def guide_scenario(folder: Path) -> Path:
    """The guide's byo.toml, written to `folder` with its FMU path made absolute."""
    blocks = re.findall(r"```toml\n(.*?)```", GUIDE.read_text(), re.S)
    assert len(blocks) == 1, "the guide writes one scenario file"
    fmu = TEST_FMUS / "modelica_filter.fmu"
    if not fmu.is_file():
        pytest.fail(f"{fmu} is missing: run `make testfmus` first")
    assert blocks[0].count('"build/testfmus/modelica_filter.fmu"') == 1
    path = folder / "byo.toml"
    path.write_text(blocks[0].replace('"build/testfmus/modelica_filter.fmu"', f'"{fmu}"'))
    return path


def guide_errors() -> list[tuple[list[str], str]]:
    """The guide's commands on byo.toml that it shows failing, with the line they print."""
    lines = GUIDE.read_text().splitlines()
    return [(shlex.split(cmd.removeprefix("$ exo-cosim ")), out) for cmd, out in zip(lines, lines[1:])
            if cmd.startswith("$ exo-cosim run byo.toml") and out.startswith("exo-cosim: error:")]


def test_the_guides_scenario_passes_the_schema_and_loads(validator, tmp_path):
    path = guide_scenario(tmp_path)
    assert not list(validator.iter_errors(tomllib.loads(path.read_text())))
    scenario = load(path)
    assert scenario.instances["filt"].parameters["lowpass.T"] == 0.02
    assert [str(r) for r in scenario.record][-1] == "filt.monitor.'u.norm'"


def test_the_guides_typos_give_the_lines_it_shows(tmp_path, monkeypatch, capsys):
    cases = guide_errors()
    assert len(cases) == 3, cases  # --record, --set on a parameter, --set on an instance
    guide_scenario(tmp_path)
    monkeypatch.chdir(tmp_path)  # the guide runs `byo.toml` from where it is
    for args, line in cases:
        assert main(args) == 2, args
        assert capsys.readouterr().err.strip() == line
