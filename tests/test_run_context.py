"""A run's context (``RunContext``) reaches every extension's hooks: paper A's regime and
variant configure the scenario and prepare the subjects, no caller prepares a run
around the hooks, and a sweep's preview of a run says what only the run makes."""
from __future__ import annotations

from orchestrator import experiments
from orchestrator.cosim import RunContext, configure, load, prepare, preview
from orchestrator.experiments.regimes import named, paper_regime


def test_the_regime_reaches_prepare_by_name_or_as_a_regime():
    scenario = load("EX2")
    assert "regime" not in prepare(scenario).metadata  # exo-cosim run: no context, as before
    by_name = prepare(scenario, context=RunContext({"regime": "paper"}))
    by_value = prepare(scenario, context=RunContext({"regime": paper_regime()}))
    assert by_name.metadata["regime"] == by_value.metadata["regime"] == "paper"
    assert by_name.parameters == by_value.parameters == prepare(scenario).parameters
    assert named("paper") is named("paper")  # read once per process


def test_configure_applies_the_regime_through_the_extension():
    scenario = load("EX2")
    assert configure(scenario).raw == scenario.raw
    assert configure(scenario, RunContext({"regime": "paper"})).raw == paper_regime().apply(scenario).raw


def test_a_preview_is_the_preparation_or_says_what_only_the_run_makes():
    fixed = load("EX2")
    assert preview(fixed).pending == "" and preview(fixed).parameters == prepare(fixed).parameters
    auto = load("EX3")
    assert 'roles = "auto"' in preview(auto).pending


def test_an_experiment_run_is_prepared_by_every_extension():
    """experiments.run prepared only paper A's subjects before: paper B's were skipped."""
    scenario = load("paperB/proposed").with_overrides({"scenario.stop_time": 0.05})
    result = experiments.run(scenario, progress=False)
    assert result.metadata["paper_b_subject"]["name"] == scenario.extensions["paper_b"].name
