"""Properties the exo_arm equations have by construction, checked on the FMU."""
import numpy as np
import pytest

from conftest import fmu_path
from orchestrator.cosim import FmuComponent

STEP = 1e-3


def arm(name="exo_arm", **params):
    fmu = FmuComponent(fmu_path(name), "arm")
    fmu.set_parameters(params)
    fmu.initialize(0.0)
    return fmu


def test_sensor_reads_the_muscle_force_at_rest():
    """The documented convention: f_sensor is the hand's force on the end effector,
    so with the arm held still the sensor reads +u (a flipped sign reads -u)."""
    fmu = arm()
    u = np.array([4.0, -2.5])
    q_h, qd_h = fmu.resolve(["q[1]", "q[2]"]), fmu.resolve(["qd[1]", "qd[2]"])
    f_h, tau_h = fmu.resolve(["f_sensor[1]", "f_sensor[2]"]), fmu.resolve(["tau[1]", "tau[2]"])
    q0 = fmu.get_outputs(q_h)
    fmu.set_inputs(fmu.resolve(["u[1]", "u[2]"]), u)
    for k in range(4000):  # a stiff joint PD holds the arm at q0
        q, qd = fmu.get_outputs(q_h), fmu.get_outputs(qd_h)
        fmu.set_inputs(tau_h, 300.0 * (q0 - q) - 10.0 * qd)
        fmu.step(k * STEP, STEP)
    np.testing.assert_allclose(fmu.get_outputs(f_h), u, atol=1e-6)
    fmu.terminate()


def test_torque_is_saturated_at_its_limit():
    fmu = arm(**{"tau[1]": 1000.0, "tau[2]": -1000.0})
    limits = fmu.get(["joint[1].tau_max", "joint[2].tau_max"])
    fmu.step(0.0, STEP)
    np.testing.assert_array_equal(fmu.get(["tau_applied[1]", "tau_applied[2]"]), [limits[0], -limits[1]])
    fmu.terminate()


def test_end_stop_holds_a_joint_pushed_into_it():
    """A constant torque into the elbow's upper stop settles at q_max + tau / k."""
    fmu = arm(**{"tau[2]": 4.0, "joint[1].q0": 0.0, "joint[2].q0": 2.5, "joint[2].coulomb": 0.0,
                 "joint[1].coulomb": 0.0})
    for k in range(5000):
        fmu.step(k * STEP, STEP)
    q_max, k_lim = fmu.get(["joint[2].q_max", "limit_stiffness"])
    q2, qd2 = fmu.get(["q[2]", "qd[2]"])
    assert abs(qd2) < 1e-6
    # the elbow torque also holds the shoulder, which the stop does not see
    assert q2 == pytest.approx(q_max + 4.0 / k_lim, rel=0.05)
    fmu.terminate()


@pytest.mark.parametrize("name", ["exo_arm", "exo_arm5"])
def test_acceleration_outputs_match_finite_differences(name):
    """xdd = J qdd + Jdot qd and qdd are consistent with the velocities they integrate."""
    fmu = arm(name, **{"tau[1]": 0.7, "u[1]": 1.0})
    n = 2 if name == "exo_arm" else 5
    m = 2 if name == "exo_arm" else 3
    qd_h, qdd_h = fmu.resolve([f"qd[{i + 1}]" for i in range(n)]), fmu.resolve([f"qdd[{i + 1}]" for i in range(n)])
    xd_h, xdd_h = fmu.resolve([f"xd[{k + 1}]" for k in range(m)]), fmu.resolve([f"xdd[{k + 1}]" for k in range(m)])
    for k in range(200):
        fmu.step(k * STEP, STEP)
    h = 1e-3
    qd0, qdd0, xd0, xdd0 = (fmu.get_outputs(x) for x in (qd_h, qdd_h, xd_h, xdd_h))
    fmu.step(200 * STEP, h)
    qd1, qdd1, xd1, xdd1 = (fmu.get_outputs(x) for x in (qd_h, qdd_h, xd_h, xdd_h))
    # trapezoidal rule: the velocity change is the mean acceleration times h, to O(h^3)
    np.testing.assert_allclose((qd1 - qd0) / h, 0.5 * (qdd0 + qdd1), atol=2e-3 * np.max(np.abs(qdd0)) + 1e-6)
    np.testing.assert_allclose((xd1 - xd0) / h, 0.5 * (xdd0 + xdd1), atol=2e-3 * np.max(np.abs(xdd0)) + 1e-6)
    fmu.terminate()


def test_outputs_follow_new_inputs_without_a_step():
    """qdd depends directly on tau (declared in the ModelStructure): reading it after
    setting tau, before any doStep, reflects the new torque."""
    fmu = arm()
    before = fmu.get(["qdd[1]"])[0]
    fmu.set_parameters({"tau[1]": 5.0})
    after = fmu.get(["qdd[1]"])[0]
    assert after > before + 1.0
    fmu.terminate()
