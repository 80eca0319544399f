"""Shared set-up for the hw_bridge tests: the EX2_hil scenario shortened, its hardware
plan, and a bridge + simulated exoskeleton pair on one python-can virtual channel."""
from __future__ import annotations

import itertools
import time

import can

from hw_bridge import hil
from hw_bridge.bridge import CanArm
from hw_bridge.rt import Pacer
from hw_bridge.sim import FaultPlan, SimExoskeleton
from orchestrator.experiments import subject_parameters
from orchestrator.scenario import load

_channels = itertools.count()


def hil_scenario(stop_time: float = 0.5, **overrides):
    """EX2 with arm_a on its own fresh virtual channel (tests never share a bus)."""
    values = {"scenario.stop_time": stop_time, "instances.arm_a.can.channel": f"test-bus-{next(_channels)}"}
    values.update(overrides)
    return load("EX2_hil").with_overrides(values)


def hardware(scenario):
    _, _, extra = subject_parameters(scenario, progress=False)
    _, arms = hil.plan(scenario, extra)
    return arms[0]


def bridge_and_device(scenario, faults: FaultPlan | None = None):
    """A started simulated exoskeleton and an uninitialized bridge on one virtual bus."""
    hw = hardware(scenario)
    device = SimExoskeleton(hw.config, hw.physics, faults).start()
    arm = CanArm(hw.name, hw.config, step_size=scenario.step_size,
                 pacer=Pacer(scenario.step_size, paced=False))
    return arm, device, hw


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
