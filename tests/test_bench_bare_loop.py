"""The machine's floor for the 1 kHz HIL cycle (bench/bare_loop.c, built by the Makefile
into build/bench/bare_loop): one 2 s run, its JSON's fields, its rate, and every figure it
prints recounted from its own per-cycle trace (--json --trace) by hw_bridge's Pacer rule
and numpy's percentiles."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import BUILD
from hw_bridge.runtime.rt import BRIDGE_PRIORITY, Pacer

BARE_LOOP = BUILD / "bench" / "bare_loop"
SECONDS = 2
PERIOD_NS = 1_000_000
FIELDS = {"seconds", "period_ms", "late_fraction_of_period", "scheduling", "memory", "cycles", "rate_hz",
          "jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms", "late_cycles", "cpu_p50_us", "cpu_p99_us",
          "late_cycle_indices", "trace"}


@pytest.fixture(scope="module")
def run() -> dict:
    if not BARE_LOOP.exists():
        pytest.fail(f"{BARE_LOOP} is missing: run `make build/bench/bare_loop` first")
    out = subprocess.run([str(BARE_LOOP), str(SECONDS), "--json", "--trace"], capture_output=True, text=True,
                         check=True, timeout=60)
    return json.loads(out.stdout)


def test_fields_and_settings(run):
    assert set(run) == FIELDS
    assert run["cycles"] == SECONDS * 1000 == len(run["trace"]["wake_ns"]) == len(run["trace"]["cpu_ns"])
    assert run["period_ms"] == 1 and run["late_fraction_of_period"] == Pacer(period=1e-3).deadline
    # SCHED_FIFO at the bridge's priority exactly when this machine lets a process have it
    assert run["scheduling"].startswith(f"SCHED_FIFO priority {BRIDGE_PRIORITY}") == permitted(
        f"os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({BRIDGE_PRIORITY}))")
    # and its memory locked exactly when a process here may lock all of it (MCL_CURRENT | MCL_FUTURE)
    assert (run["memory"] == "locked") == permitted(
        "import ctypes; assert ctypes.CDLL(None, use_errno=True).mlockall(1 | 2) == 0")


def permitted(statement: str) -> bool:
    """Whether `statement` succeeds in a fresh Python process (a probe of this machine's limits)."""
    return subprocess.run([sys.executable, "-c", f"import os; {statement}"], capture_output=True).returncode == 0


def test_rate_near_1_khz(run):
    # Above: the loop never wakes before a target and t0 only moves later, so n wake-ups span at
    # least n - 2 periods: rate <= 1000 (n-1)/(n-2) Hz. Below: 12 runs of 2 s at load 2.7 on this
    # 2-core machine gave 992.2-1000.0 Hz (lost slots are skipped); 950 Hz allows six times the
    # worst deficit seen.
    n = run["cycles"]
    assert 950 <= run["rate_hz"] <= 1000 * (n - 1) / (n - 2)


def recount_late(wake_ns: np.ndarray, t0_ns: int) -> list[int]:
    """The late cycles by rt.Pacer.wait's rule, from the wake-up times: late when a cycle
    starts more than 0.8 period past t0 + k period; more than a period late moves t0 so
    that the lost slots are skipped. Also checks that no cycle woke before its target."""
    late = []
    for k, wake in enumerate(wake_ns.tolist()):
        target = t0_ns + k * PERIOD_NS
        assert wake >= target, f"cycle {k} woke {target - wake} ns before its target"
        if wake - target > 0.8 * PERIOD_NS:
            late.append(k)
            if wake - target > PERIOD_NS:
                t0_ns = wake - k * PERIOD_NS
    return late


def test_figures_recount_from_its_trace(run):
    wake = np.asarray(run["trace"]["wake_ns"], dtype=np.int64)
    late = recount_late(wake, run["trace"]["t0_ns"])
    assert run["late_cycles"] == len(late) and run["late_cycle_indices"] == late
    periods = np.diff(wake)
    jitter = np.abs(periods - PERIOD_NS) * 1e-6
    assert run["rate_hz"] == pytest.approx(1e9 / periods.mean(), abs=1e-5)
    for q in (50, 99):
        assert run[f"jitter_p{q}_ms"] == pytest.approx(np.percentile(jitter, q), abs=1e-6)
        assert run[f"cpu_p{q}_us"] == pytest.approx(np.percentile(np.diff(run["trace"]["cpu_ns"]) * 1e-3, q),
                                                    abs=1e-4)
    assert run["jitter_max_ms"] == pytest.approx(jitter.max(), abs=1e-6)
    assert np.all(np.diff(run["trace"]["cpu_ns"]) > 0)  # the thread's CPU clock, advancing every cycle
