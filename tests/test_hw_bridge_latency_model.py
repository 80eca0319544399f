"""The bridge is exactly one cycle of latency plus the wire's quantization.

Reference: EX2 with arm_a as its FMU, and two test doubles in the loop that do what the
bus does: ``Actuation`` (per-mille torque, applied one cycle late, as a CiA 402 drive
applies an RPDO at the next SYNC) and ``Sensing`` (encoder counts for q and qd, DBC
counts for the force). The simulated exoskeleton's physics, logged per SYNC, must follow
the reference arm bit for bit: the bridge, canopen, the drives' state machine and PDO
engine add nothing else. Without the latency the reference is 5e-5 rad away."""
from __future__ import annotations

import numpy as np
import pytest

from hil_support import hardware, hil_scenario
from hw_bridge import hil
from hw_bridge.protocol.scaling import ForceScaling
from orchestrator.cosim import Component, PortInfo, ScenarioError, build, load, prepare, run

STEPS = 2000


class _Double(Component):
    """A Python component with real ports; `inputs` feed `outputs` directly (for the order)."""

    def __init__(self, name, inputs, outputs):
        self.name = name
        self._in = {p: 0.0 for p in inputs}
        self._out = {p: 0.0 for p in outputs}
        self._ports = {p: PortInfo(p, "input", None, None, None, 0.0) for p in inputs}
        self._ports.update({p: PortInfo(p, "output", None, None, None, None, "Real", tuple(inputs)) for p in outputs})

    def ports(self):
        return dict(self._ports)

    def resolve(self, names):
        return list(names)

    def set_parameters(self, values):
        assert not values

    def initialize(self, start_time, stop_time=None):
        self.update()

    def set_inputs(self, handle, values):
        self._in.update(zip(handle, values))
        if getattr(self, "initializing", True):
            self.update()

    def get_outputs(self, handle):
        return np.array([self._out[p] for p in handle])

    def step(self, time, step_size):
        self.initializing = False
        self.update(stepping=True)

    def terminate(self):
        pass


class Actuation(_Double):
    """tau_cmd -> per-mille of the rated joint torque -> applied over the next step."""

    def __init__(self, name, rated_mNm, gear, latency=True):
        super().__init__(name, ["tau_cmd[1]", "tau_cmd[2]"], ["tau[1]", "tau[2]"])
        self.rated_joint = [r / 1000 * g for r, g in zip(rated_mNm, gear)]
        self.rated_mNm, self.gear, self.held, self.latency = rated_mNm, gear, [0, 0], latency

    def update(self, stepping=False):
        if not stepping:
            return
        command = [round(self._in[f"tau_cmd[{i + 1}]"] / self.rated_joint[i] * 1000.0) for i in range(2)]
        if not self.latency:
            self.held = command
        # what the drives apply over this step: the command of the step before
        self._out.update({f"tau[{i + 1}]": p * self.rated_mNm[i] / 1e6 * self.gear[i] for i, p in enumerate(self.held)})
        self.held = command


class Sensing(_Double):
    """q, qd to encoder counts and back; the force through the sensor's DBC."""

    def __init__(self, name, counts_per_rad, force: ForceScaling):
        ins = [f"{p}_in[{i}]" for p in ("q", "qd", "f") for i in (1, 2)]
        super().__init__(name, ins, [p.replace("_in", "") for p in ins])
        self.counts, self.force = counts_per_rad, force

    def update(self, stepping=False):
        for i in (1, 2):
            c = self.counts[i - 1]
            self._out[f"q[{i}]"] = round(self._in[f"q_in[{i}]"] * c) / c
            self._out[f"qd[{i}]"] = round(self._in[f"qd_in[{i}]"] * c) / c
        f, _, _ = self.force.decode(self.force.encode([self._in["f_in[1]"], self._in["f_in[2]"]], 0))
        self._out["f[1]"], self._out["f[2]"] = f


def _reference(hw, latency=True):
    base = load("EX2")
    raw = base.raw
    conns = [c for c in raw["wiring"]["connections"]
             if c not in (["ctrl_a.tau", "arm_a.tau"], ["arm_a.q", "ctrl_a.q"], ["arm_a.qd", "ctrl_a.qd"],
                          ["arm_a.f_sensor", "ctrl_a.f_sensor"])]
    conns += [["ctrl_a.tau", "act.tau_cmd"], ["act.tau", "arm_a.tau"], ["arm_a.q", "sense.q_in"],
              ["arm_a.qd", "sense.qd_in"], ["arm_a.f_sensor", "sense.f_in"], ["sense.q", "ctrl_a.q"],
              ["sense.qd", "ctrl_a.qd"], ["sense.f", "ctrl_a.f_sensor"]]
    # the doubles' `fmu` only satisfies the schema: graph.build takes the components given
    scenario = base.with_overrides({"wiring.connections": conns, "instances.act": {"fmu": "target"},
                                    "instances.sense": {"fmu": "target"}, "scenario.stop_time": STEPS * 1e-3})
    extra = prepare(scenario).parameters
    cfg = hw.config
    doubles = {"act": Actuation("act", [round(t * 1000) for t in cfg.rated_torque], cfg.gear_ratio, latency),
               "sense": Sensing("sense", list(cfg.counts_per_rad), ForceScaling(cfg.sensor))}
    system = build(scenario, extra, components=doubles)
    try:
        return run(system, ["arm_a.q"], progress=False, engine="python")["arm_a.q"], system.order
    finally:
        system.terminate()


def test_hil_physics_equals_the_fmu_arm_with_one_cycle_of_latency_and_the_wire_quantization():
    scenario = hil_scenario(STEPS * 1e-3)
    hw = hardware(scenario)
    result = hil.run(scenario, simulate=True, paced=False, progress=False)
    assert result.metadata["hil"]["bridges"]["arm_a"]["tripped"] is None
    rows = [r for r in result.files["device_log.json"]["arm_a"] if r["cycle"] is not None and r["cycle"] < STEPS]
    physics = np.array([r["q"] for r in rows])      # after cycle c: the arm after c + 1 steps
    reference, order = _reference(hw)
    assert order.index("act") > order.index("ctrl_a") and order.index("sense") > order.index("arm_a")
    deviation = np.abs(physics - reference[1:STEPS + 1]).max()
    assert deviation == 0.0, f"{deviation:.3g} rad"  # the same floating-point operations, in the same order
    without_latency, _ = _reference(hw, latency=False)
    assert np.abs(physics - without_latency[1:STEPS + 1]).max() > 1e-6  # the latency is really there
    assert np.abs(physics[-1] - physics[0]).max() > 1e-3  # and the arm moved


def test_components_for_unknown_instances_are_refused():
    with pytest.raises(ScenarioError, match=r"components given for unknown instances \['nobody'\]"):
        build(load("EX2"), components={"nobody": Actuation("nobody", [128, 128], [100, 100])})
