"""End to end across processes: EX2 for 10 s with arm_a as the CAN bridge and the
simulated exoskeleton in another process, on udp_multicast inside a private network
namespace that this test creates (never the default namespace), against the same
scenario with arm_a as the FMU.

Tolerance: 0.1 mm on arm_a's end effector over the whole run. The bridge adds one cycle
of latency (the torque of step k acts over step k + 1) and quantizes torque to
per-mille of the rated torque (12.8 mN.m at the joint) and position to encoder counts
(4.6 um at the hand); both are small against the controller's bandwidth. arm_b, which
stays an FMU, must be bit-identical: the bridge changes nothing outside its arm.

A real interface is used only when EXO_COSIM_CAN names one (e.g. "socketcan:can0")."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hil_support import private_network  # noqa: F401 (a fixture)
from hw_bridge import netns
from orchestrator.cosim import load, run_scenario

# paced real-time runs of the bridge against the simulated exoskeleton:
# under load a test here may fail without a bug (make mutation reruns such a kill)
pytestmark = pytest.mark.timing_sensitive

ROOT = Path(__file__).resolve().parent.parent
TOLERANCE = 1e-4  # m


def _columns(path, names):
    with open(path) as f:
        rows = list(csv.reader(f))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    return data[:, [header.index(n) for n in names]]


def _hil(out, interface, channel, extra_args=()):
    return [sys.executable, "-m", "orchestrator", "hil", "EX2_hil", "--simulate", "--arm", "--no-progress",
            "--out", str(out), "--set", f'instances.arm_a.can.interface="{interface}"',
            "--set", f'instances.arm_a.can.channel="{channel}"', "--set", "scenario.stop_time=10.0", *extra_args]


def test_ex2_with_the_bridge_across_processes_matches_the_fmu(tmp_path, private_network):
    out = tmp_path / "hil"
    proc = subprocess.run(netns.command(_hil(out, "udp_multicast", "239.74.163.2")), cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "SAFE STOP" not in proc.stdout
    reference = run_scenario(load("EX2").with_overrides({"scenario.stop_time": 10.0}), progress=False)
    hil_xa = _columns(out / "results.csv", ["arm_a.x[1]", "arm_a.x[2]"])
    hil_xb = _columns(out / "results.csv", ["arm_b.x[1]", "arm_b.x[2]"])
    assert hil_xa.shape == reference.trace["arm_a.x"].shape == (10001, 2)
    deviation = np.linalg.norm(hil_xa - reference.trace["arm_a.x"], axis=1)
    assert deviation.max() < TOLERANCE, f"max {deviation.max():.3g} m at step {deviation.argmax()}"
    assert deviation.max() > 0  # the bridge is really in the loop
    assert np.array_equal(hil_xb, reference.trace["arm_b.x"])
    meta = json.loads((out / "metadata.json").read_text())
    bridge = meta["hil"]["bridges"]["arm_a"]
    assert bridge["tripped"] is None and bridge["own_echoes_dropped"] > 10_000  # udp echoes every own frame
    assert meta["simulated"] and meta["git_revision"] and meta["fmus"]["arm_b"]["guid"]  # the pipeline's metadata
    device_log = json.loads((out / "device_log.json").read_text())["arm_a"]  # from the child process
    assert sum(row["cycle"] is not None for row in device_log) >= 10_000


def test_ctrl_c_to_the_process_group_stops_safely_against_the_device_in_its_child(tmp_path, private_network):
    # a terminal's Ctrl-C reaches its whole process group: the simulated exoskeleton's child
    # must keep answering (it has a session of its own) until the bridge's safe stop is done
    out = tmp_path / "hil"
    wide = [a for k in ("tpdo_missing_cycles", "sensor_missing_cycles", "stall_cycles")
            for a in ("--set", f"instances.arm_a.can.safety.{k}=100000")]
    cmd = netns.command(_hil(out, "udp_multicast", "239.74.163.4", ["--unpaced", *wide]))
    cmd = [a.replace("scenario.stop_time=10.0", "scenario.stop_time=60.0") for a in cmd]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        armed = proc.stdout.readline()
        assert armed.startswith("armed: arm_a"), armed + (proc.communicate(timeout=60)[1] if not armed else "")
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 3 and stderr.startswith("exo-cosim: interrupted by SIGINT"), stderr
    trip = next(e for e in json.loads((out / "events.json").read_text())["events"] if e["trip"])
    log = json.loads((out / "device_log.json").read_text())["arm_a"]  # written by the child when stopped
    # the device's cycles lag the bridge's by any SYNC it lost on udp_multicast (ridden through here)
    after = [row for row in log if row["cycle"] is not None and row["cycle"] >= trip["cycle"] + 2]
    assert len(after) >= 2 and all(row["tau"] == [0.0, 0.0] for row in after)
    assert log[-1]["states"] == ["SWITCH ON DISABLED"] * 2  # it answered until the stop was done


# ---------------------------------------------------------------------- --simulate: the device in its own process
WIDE = [a for k in ("tpdo_missing_cycles", "sensor_missing_cycles", "stall_cycles")
        for a in ("--set", f"instances.arm_a.can.safety.{k}=100000")]


def _documented(out, stop_time, *extra):
    """The documented command (docs/hardware.md), as it is: the scenario's virtual bus,
    which --simulate moves to udp_multicast in a private network namespace of its own."""
    return [sys.executable, "-m", "orchestrator", "hil", "EX2_hil", "--simulate", "--arm", "--no-progress",
            "--out", str(out), "--set", f"scenario.stop_time={stop_time}", *extra]


def _children(pid: int) -> list[int]:
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(c) for c in f.read().split()]


def _ended(pid: int) -> bool:
    """Gone, or a zombie that nothing reaps (its parent died)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] == "Z"
    except FileNotFoundError:
        return True


def _armed(cmd):
    """The command started in a session of its own, once its drives are armed: (process,
    its simulated exoskeleton's pid)."""
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    armed = proc.stdout.readline()
    assert armed.startswith("armed: arm_a"), armed + (proc.communicate(timeout=60)[1] if not armed else "")
    python = [c for c in _children(proc.pid) if "hw_bridge.sim.process" in open(f"/proc/{c}/cmdline").read()]
    assert len(python) == 1, _children(proc.pid)
    return proc, python[0]


ENTER = """
import subprocess, threading, time
from hw_bridge import netns
sleeper = threading.Thread(target=time.sleep, args=(0.5,))
sleeper.start()
try:
    netns.enter()
except OSError as e:
    print("refused:", e)
sleeper.join()
netns.enter()
print(sorted(line.split(":")[0].strip() for line in open("/proc/net/dev").readlines()[2:]))
print(subprocess.run(["ip", "route", "show", "table", "all"], capture_output=True, text=True).stdout)
"""


def test_this_process_enters_a_private_namespace_with_lo_alone_and_no_thread_left_behind(private_network):
    # netns.enter (hil --simulate): a thread started before it would stay in the default namespace
    proc = subprocess.run([sys.executable, "-c", ENTER], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[:2] == ["refused: 1 other threads are running; a private network namespace holds only the threads "
                         "started after it", "['lo']"]
    assert any(line.startswith("224.0.0.0/4 dev lo") for line in lines[2:]), proc.stdout  # netns.SETUP's route


def test_simulate_runs_the_device_in_its_own_process_over_udp(tmp_path, private_network):
    out = tmp_path / "hil"
    proc = subprocess.run(_documented(out, 1.0), cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    meta = json.loads((out / "metadata.json").read_text())
    bridge, device = meta["hil"]["bridges"]["arm_a"], meta["hil"]["simulated_exoskeletons"]["arm_a"]
    assert bridge["tripped"] is None and bridge["cycles"] == 1000
    assert bridge["own_echoes_dropped"] > 3000  # udp_multicast echoes the bridge's own frames; virtual never does
    assert isinstance(device["pid"], int)  # only a child process's report carries its pid
    assert sum(row["cycle"] is not None for row in json.loads((out / "device_log.json").read_text())["arm_a"]) >= 1000


@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_the_simulated_exoskeleton_ends_with_the_bridge(tmp_path, private_network, how):
    # SIGTERM: the bridge's safe stop, then it stops its child by PID; SIGKILL (a crash): the
    # kernel's PR_SET_PDEATHSIG sends the child SIGTERM
    proc, child = _armed(_documented(tmp_path / "hil", 60.0, "--unpaced", *WIDE))
    try:
        time.sleep(0.5)
        assert not _ended(child)
        os.kill(proc.pid, getattr(signal, how))
        proc.communicate(timeout=120)
        t_bridge = time.monotonic()
        while not _ended(child) and time.monotonic() - t_bridge < 10:
            time.sleep(0.01)
        assert _ended(child), f"the child {child} outlived the bridge by 10 s"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if not _ended(child):
            os.kill(child, signal.SIGKILL)
    assert proc.returncode == (3 if how == "SIGTERM" else -signal.SIGKILL)


def test_a_simulated_exoskeleton_that_dies_trips_its_arm_naming_it(tmp_path, private_network):
    out = tmp_path / "hil"
    proc, child = _armed(_documented(out, 60.0, "--unpaced", *WIDE))
    try:
        time.sleep(0.5)
        os.kill(child, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 3, stderr
    line = f"(simulator_exited: the simulated exoskeleton of arm_a (pid {child}) was killed by SIGKILL before it " \
           "was stopped: ready)"
    assert "arm_a: SAFE STOP at cycle " in stdout and line in stdout, stdout
    trips = [e for e in json.loads((out / "events.json").read_text())["events"] if e["trip"]]
    assert [e["kind"] for e in trips] == ["simulator_exited"] and trips[0]["cycle"] > 100  # it ran before


@pytest.mark.skipif(not os.environ.get("EXO_COSIM_CAN"), reason="set EXO_COSIM_CAN=interface:channel for hardware")
def test_real_interface_dry_run(tmp_path):
    interface, _, channel = os.environ["EXO_COSIM_CAN"].partition(":")
    proc = subprocess.run([sys.executable, "-m", "orchestrator", "hil", "EX2_hil",
                           "--set", f'instances.arm_a.can.interface="{interface}"',
                           "--set", f'instances.arm_a.can.channel="{channel}"'], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "drives are configured and disabled" in proc.stdout, proc.stderr
