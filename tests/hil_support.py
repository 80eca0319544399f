"""Shared set-up for the hw_bridge tests: the EX2_hil scenario shortened, its hardware
plan, a bridge + simulated exoskeleton pair on one python-can virtual channel, and what
the simulated drives' histories say about an arming (``enabling``), and the private
network namespace that udp_multicast across processes needs (``private_network``)."""
from __future__ import annotations

import itertools
import os
import time

import can
import pytest

from hw_bridge import hil, netns
from hw_bridge.protocol.transport import open_bus
from hw_bridge.runtime.bridge import CanArm
from hw_bridge.runtime.rt import Pacer
from hw_bridge.sim.exoskeleton import SimExoskeleton
from hw_bridge.sim.faults import FaultPlan
from orchestrator.cosim import load, prepare

_channels = itertools.count()


def hil_scenario(stop_time: float = 0.5, **overrides):
    """EX2 with arm_a on its own fresh virtual channel (tests never share a bus)."""
    values = {"scenario.stop_time": stop_time, "instances.arm_a.can.channel": f"test-bus-{next(_channels)}"}
    values.update(overrides)
    return load("EX2_hil").with_overrides(values)


def hardware(scenario):
    """The plan's one hardware arm (arm_a)."""
    return hil.plan(scenario).arms[0]


def device(scenario, hw, faults: FaultPlan | None = None) -> SimExoskeleton:
    """A started simulated exoskeleton for `hw`, with its subject's profile."""
    prepared = prepare(scenario)
    params = {n: p for n, p in prepared.parameters.items() if n in hw.physics.instances}
    return SimExoskeleton(hw.config, hw.name, hw.physics, params, faults).start()


def bridge_and_device(scenario, faults: FaultPlan | None = None, wrap_bus=None):
    """A started simulated exoskeleton and an uninitialized bridge on one virtual bus;
    `wrap_bus(bus, pacer)` gives the bus the bridge uses instead (a faulty one)."""
    hw = hardware(scenario)
    dev = device(scenario, hw, faults)
    pacer = Pacer(scenario.step_size, paced=False)
    bus = wrap_bus(open_bus(hw.config), pacer) if wrap_bus else None
    arm = CanArm.for_instance(scenario.instances[hw.name], scenario, pacer=pacer, bus=bus)
    return arm, dev, hw


class Sniffer(can.Listener):
    """Every frame on a virtual channel, as a third node on the bus sees it."""

    def __init__(self, channel: str):
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.frames: list[can.Message] = []
        self.notifier = can.Notifier(self.bus, [self])

    def on_message_received(self, msg):
        self.frames.append(msg)

    def close(self):
        time.sleep(0.2)  # let the notifier thread take what is still queued
        self.notifier.stop()
        self.bus.shutdown()


def histories(drives) -> dict[int, list[dict]]:
    """node id -> the simulated drive's history, from `drives`: the ``SimDrive``s, or a
    device report's ``drives`` (node id as a string -> {"history": ...})."""
    if isinstance(drives, dict):
        return {int(n): d["history"] for n, d in drives.items()}
    return {d.id: list(d.history) for d in drives}


def enabling(drives) -> tuple[list[int], list[int]]:
    """(the drives in the order they entered OPERATION ENABLED, in the order they left
    it), from their histories (``histories``); a drive still enabled has not left."""
    entered, left = [], []
    for node, history in histories(drives).items():
        times = [h["t"] for h in history if h.get("state") == "OPERATION ENABLED"]
        if times:
            entered.append((times[0], node))
            after = [h["t"] for h in history if "state" in h and h["t"] > times[-1]]
            if after:
                left.append((after[0], node))
    return [n for _, n in sorted(entered)], [n for _, n in sorted(left)]


def watched_before_enabled(history: list[dict]) -> bool:
    """The drive's heartbeat consumer was watching (and not switched off since) when it
    entered OPERATION ENABLED; True for a drive never enabled."""
    watching = False
    for h in history:
        if h.get("event") == "heartbeat consumer watching":
            watching = True
        elif h.get("event") == "heartbeat consumer off":
            watching = False
        elif h.get("state") == "OPERATION ENABLED" and not watching:
            return False
    return True


@pytest.fixture(scope="module")
def private_network():
    """A private network namespace for the cross-process runs. Without one the test is
    skipped, with the reason in the summary (make test runs pytest -rs), except as root,
    where one can always be made: there (CI) its absence is a failure, not a skip."""
    why = netns.available()
    if why is None:
        return
    if os.geteuid() == 0:
        pytest.fail(f"running as root, yet no private network namespace can be made: {why}")
    pytest.skip(f"no private network namespace (not root): {why}")
