"""The restructuring changes no result: reproduce's metrics.json, bit for bit.

The fixture is the metrics.json that ``exo-cosim reproduce`` wrote before the engine
and the papers' experiments were separated (git 66ec36f), with the K_s, r and r_safe each
run's controllers had added later (every other number unchanged, checked bit for bit
when they were added). A change that moves code
must leave every number of every run identical; a change that means to alter results
replaces the fixture in the same commit and says why."""
from __future__ import annotations

from pathlib import Path

from orchestrator.cli import main

FIXTURE = Path(__file__).parent / "fixtures" / "reproduce_metrics.json"


def test_reproduce_metrics_are_bit_identical_to_the_fixture(tmp_path):
    assert main(["reproduce", "--baseline-only", "--no-progress", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "metrics.json").read_bytes() == FIXTURE.read_bytes()
