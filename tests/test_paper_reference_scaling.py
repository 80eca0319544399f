"""The bridge's units on the wire against the numbers docs/hardware.md states, written
out here: encoders of 2048 lines per motor revolution, x4 quadrature, through the joint's
gear ratio; 0x6071 / 0x6077 in per-mille of the motor's rated torque 0x6076, times the
gear ratio at the joint (EX2_hil: 0.128 N.m rated, 100:1, so one per-mille is 12.8 mN.m
at the joint), rounded to the nearest step; the force sensor's int16 counts x 200 N /
16384 (its DBC). The bridge is being reorganized: the module is imported from where it
is now (hw_bridge/protocol/) or was (hw_bridge/)."""
import importlib
import math

import numpy as np
import pytest


def _module(*names):
    for name in names:
        try:
            return importlib.import_module(name)
        except ModuleNotFoundError:
            continue
    pytest.skip(f"none of {names} exists")


scaling = _module("hw_bridge.protocol.scaling", "hw_bridge.scaling")
config = _module("hw_bridge.protocol.config", "hw_bridge.config")


def bus(**kw):
    values = dict(interface="virtual", channel="units", node_ids=(1, 2), gear_ratio=(100.0, 50.0),
                  rated_torque=(0.128, 0.2), max_torque=(30.0, 20.0))
    values.update(kw)
    return config.BusConfig(**values)


def test_encoder_counts_are_lines_times_four_through_the_gear():
    js = scaling.JointScaling(bus())
    for joint, gear in enumerate((100.0, 50.0)):
        per_rad = 2048 * 4 * gear / (2 * math.pi)
        for counts in (1, 4096, -123457, 2048 * 4 * int(gear)):  # the last: one joint revolution
            assert js.rad(joint, counts) == pytest.approx(counts / per_rad, rel=1e-15)
        assert js.rad(joint, 2048 * 4 * int(gear)) == pytest.approx(2 * math.pi, rel=1e-15)
        assert js.counts(joint, 0.5) == round(0.5 * per_rad)


def test_torque_is_per_mille_of_the_rated_motor_torque_times_the_gear():
    js = scaling.JointScaling(bus())
    assert js.torque(0, 1) == pytest.approx(0.0128, rel=1e-12)  # 12.8 mN.m at the joint (docs/hardware.md)
    assert js.torque(1, 1000) == pytest.approx(0.2 * 50.0, rel=1e-12)  # 1000 per-mille: the rated torque
    for tau in np.random.default_rng(3).uniform(-9.9, 9.9, 60):  # (no ties at half a step)
        for joint, step in enumerate((0.0128, 0.01)):
            p = js.permille(joint, tau)
            assert p == round(tau / step)  # the nearest step, not a truncation
            assert abs(js.torque(joint, p) - tau) <= step / 2 + 1e-12


def test_force_counts_are_200_newtons_per_16384():
    fs = scaling.ForceScaling(config.SensorConfig())
    scale = 200.0 / 16384
    for f in ([12.5, -3.25], [0.0061, 199.9], [-150.0, 0.0]):
        force, _, status = fs.decode(fs.encode(f, counter=3))
        assert status == 0
        np.testing.assert_allclose(force, np.round(np.array(f) / scale) * scale, atol=1e-12)
