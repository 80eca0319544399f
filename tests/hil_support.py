"""Shared set-up for the hw_bridge tests: the EX2_hil scenario shortened, its hardware
plan, and a bridge + simulated exoskeleton pair on one python-can virtual channel."""
from __future__ import annotations

import itertools
import time

import can

from hw_bridge import hil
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
