"""The one driver of a matrix of runs (``sweep.engine.Cluster.runs``), without Dask: it
yields each item's result as its task finishes, a lost task's exception to the caller
or raised, and a cluster entered again is the caller's, left up."""
from __future__ import annotations

import pytest

from orchestrator.sweep.engine import Cluster


def fake(outcomes):
    cluster = Cluster(workers=1)
    cluster.map = lambda fn, items, **kw: iter(enumerate(outcomes))
    return cluster


def test_runs_yield_results_and_lost_tasks():
    lost = RuntimeError("KilledWorker")
    assert list(fake([1, lost, 3]).runs(None, [0, 1, 2], desc="t", progress=False)) == [(0, 1), (1, lost), (2, 3)]


def test_runs_raise_a_lost_task_when_every_run_is_needed():
    seen = []
    with pytest.raises(RuntimeError, match="KilledWorker"):
        for i, r in fake([1, RuntimeError("KilledWorker"), 3]).runs(None, [0, 1, 2], desc="t", progress=False,
                                                                    errors="raise"):
            seen.append(i)
    assert seen == [0]


def test_a_status_is_asked_after_each_item():
    calls = []
    list(fake([1, 2]).runs(None, [0, 1], desc="t", progress=False, status=lambda: calls.append(1) or {}))
    assert calls == [1, 1]


def test_a_cluster_entered_again_stays_up_for_its_caller():
    cluster = Cluster(workers=1)
    cluster._depth, cluster.client = 1, "the caller's client"   # as if entered by the caller
    with cluster or Cluster(workers=1) as inner:
        assert inner is cluster
    assert cluster._depth == 1 and cluster.client == "the caller's client"
