"""What the sweep learns from the papers' extensions instead of naming them: the regimes a
sweep file may give are the ones paper A's extension reads, the names an axis may not
take are the roots of the metrics the runs record, and the sweep's own sources name no
paper's regime, metric root or FMU."""
from __future__ import annotations

import ast
import textwrap
from pathlib import Path

import pytest

from orchestrator.cosim import CosimError, registered_extensions
from orchestrator.experiments import regimes
from orchestrator.experiments.extension import PaperExperiments
from orchestrator.sweep.plan import expand
from orchestrator.sweep.spec import load_spec

ROOT = Path(__file__).resolve().parent.parent
SWEEP = ROOT / "orchestrator" / "sweep"


def test_the_experiments_are_registered_with_their_hooks():
    assert any(isinstance(ext, PaperExperiments) for ext in registered_extensions())


def test_every_regime_the_extension_offers_loads_and_no_other_does():
    offered = PaperExperiments().context_values()["regime"]
    assert offered[0] == regimes.NOMINAL.name  # a sweep's default: the scenario files as they are
    for name in offered:
        assert regimes.named(name).name == name
    with pytest.raises(CosimError, match="no regime 'bogus'"):
        regimes.named("bogus")


def test_the_metric_roots_are_the_top_level_names_of_the_recorded_metrics(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent("""
        [sweep]
        scenario = ["EX2", "EX3"]
        [set]
        "scenario.stop_time" = 0.5
    """))
    metrics = expand(load_spec(path), revision="test").metrics
    assert metrics  # the stand-in trace told them
    assert {m.split(".")[0] for m in metrics} == set(PaperExperiments().metric_roots())


def _literals(path: Path) -> set[str]:
    return {n.value for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.Constant)
            and isinstance(n.value, str)}


# ("mean" is also the normal distribution's parameter, so only "arms" stands for the roots)
@pytest.mark.parametrize("name", ["nominal", "paper", "arms", "human_hand"])
def test_no_sweep_source_holds_a_papers_name(name):
    holders = [p.name for p in sorted(SWEEP.glob("*.py")) if name in _literals(p)]
    assert holders == [], f"{name!r} is a string of {holders}: it belongs to the experiments"


MAPPED = """
[sweep]
scenario = "EX2"
[set]
"scenario.stop_time" = 0.5
[[axes]]
name = "d"
values = [0, 7, 30]
"""


def _sweep(tmp_path, text: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent(text))
    return path


def test_a_named_map_sets_what_its_linear_entries_would(tmp_path):
    from orchestrator.experiments.experiment import paper_data
    lines = paper_data()["profile_maps"]["fim_deficit"]
    by_hand = MAPPED + "[axes.linear]\n" + "".join(
        f'"instances.human_*.parameters.{p}" = {{ base = {b!r}, slope = {s!r}'
        + (f', round = {lines["round"][p]!r} }}\n' if p in lines.get("round", {}) else " }\n")
        for p, (b, s) in lines["linear"].items())
    mapped = expand(load_spec(_sweep(tmp_path, MAPPED + 'map = { "instances.human_*" = "fim_deficit" }\n')),
                    revision="test")
    written = expand(load_spec(_sweep(tmp_path, by_hand)), revision="test")
    assert [r.raw for r in mapped.runs] == [r.raw for r in written.runs]
    assert [r.key for r in mapped.runs] == [r.key for r in written.runs]
    human = mapped.runs[1].raw["instances"]["human_b"]["parameters"]  # d = 7
    assert human["visual_delay"] == 0.145 and human["strength"] == pytest.approx(0.79, rel=1e-12)


@pytest.mark.parametrize("entry, field, message", [
    ('map = { "instances.human_*" = "no_such_map" }', 'axes[0].map.instances.human_*',
     "'no_such_map' is not a map of a registered extension (maps: fim_deficit)"),
    ('map = { "instances.human_a.parameters" = "fim_deficit" }', "axes[0].map.instances.human_a.parameters",
     "must name instances (instances.NAME, NAME may be a glob)"),
    ('map = { "instances.human_*" = "fim_deficit" }\nlinear = { "instances.human_*.parameters.strength" = [1.0, -0.01] }',
     "axes[0].path", "sets a path twice: instances.human_*.parameters.strength"),
])
def test_a_map_that_cannot_apply_is_an_error_of_its_field(tmp_path, entry, field, message):
    from orchestrator.cosim import ScenarioError
    with pytest.raises(ScenarioError) as e:
        load_spec(_sweep(tmp_path, MAPPED + entry + "\n"))
    assert e.value.field == field and message in e.value.reason
