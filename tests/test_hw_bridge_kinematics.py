"""The bridge's kinematics helper against the arm FMU's own C: the x and xd that
hw_bridge/runtime/kinematics.py computes from the measured q and qd are, bit for bit,
the ones the exo_arm FMU outputs at the same state (fmus/exo_arm/chain.c is the one
source; the helper writes out its planar two-joint case, see its module doc)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import fmu_path
from hw_bridge.runtime import kinematics
from orchestrator.cosim import FmuComponent

STATES = 40  # random arms and states; 200 of them all gave identical numbers when the test was written


def fmu_kinematics(parameters: dict[str, float]) -> np.ndarray:
    """x and xd of the exo_arm FMU initialized with `parameters` (its state is q0, qd0)."""
    fmu = FmuComponent(fmu_path("exo_arm"), "arm")
    try:
        fmu.set_parameters(parameters)
        fmu.initialize(0.0, 1.0)
        return np.array(fmu.get(["x[1]", "x[2]", "xd[1]", "xd[2]"]))
    finally:
        fmu.terminate()


def fmu_parameters() -> dict[str, float]:
    fmu = FmuComponent(fmu_path("exo_arm"), "arm")
    try:
        return {p.name: p.start for p in fmu.ports().values() if p.causality == "parameter"}
    finally:
        fmu.terminate()


def test_the_helper_gives_the_arm_fmus_x_and_xd_bit_for_bit():
    defaults = fmu_parameters()
    rng = np.random.default_rng(25)
    for _ in range(STATES):
        q, qd = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5.0, 5.0, 2)
        overrides = {
            "joint[2].origin_xyz[1]": rng.uniform(0.05, 1.0), "ee_offset[1]": rng.uniform(0.05, 1.0),
            # what the helper accepts besides the link lengths: offsets along z, axes along +z of any
            # length the FMU takes (it normalizes them)
            "joint[1].origin_xyz[3]": rng.uniform(-0.2, 0.2), "joint[2].origin_xyz[3]": rng.uniform(-0.2, 0.2),
            "ee_offset[3]": rng.uniform(-0.2, 0.2), "joint[1].axis[3]": rng.uniform(0.2, 1.0),
            "joint[2].axis[3]": rng.uniform(0.2, 1.0),
            **{f"joint[{j + 1}].{p}": v for j in range(2)
               for p, v in (("q0", q[j]), ("qd0", qd[j]), ("q_min", -4.0), ("q_max", 4.0))}}
        expected = fmu_kinematics(overrides)
        helper = kinematics.planar_fk(q, qd, kinematics.link_lengths({**defaults, **overrides}))
        assert np.array_equal(helper, expected), (overrides, helper, expected, helper - expected)


@pytest.mark.parametrize("name, value", [("joint[1].origin_xyz[2]", 0.05), ("joint[2].origin_rpy[1]", 0.1),
                                         ("joint[2].axis[1]", 0.2), ("ee_offset[2]", 0.03)])
def test_a_geometry_off_the_planar_two_link_arm_moves_the_fmus_end_effector_and_the_helper_refuses_it(name, value):
    """Each parameter the helper refuses matters to the FMU's x: the refusal is needed,
    not a restriction the arm's kinematics would not notice."""
    defaults = fmu_parameters()
    state = {"joint[1].q0": 0.4, "joint[2].q0": 0.9, "joint[1].qd0": 0.3, "joint[2].qd0": -0.2}
    planar = fmu_kinematics(state)
    assert np.array_equal(kinematics.planar_fk([0.4, 0.9], [0.3, -0.2], kinematics.link_lengths(defaults)), planar)
    assert not np.allclose(fmu_kinematics({**state, name: value})[:2], planar[:2], rtol=0, atol=1e-4)
    with pytest.raises(ValueError, match=name.replace("[", r"\[").replace("]", r"\]")):
        kinematics.link_lengths({**defaults, name: value})
