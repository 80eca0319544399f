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
    np.testing.assert_allclose(fmu.get_outputs(f_h), u, atol=9e-10)  # measured 3.0e-10 N after 4 s; 3x
    fmu.terminate()


def test_torque_is_saturated_at_its_limit():
    fmu = arm(**{"tau[1]": 1000.0, "tau[2]": -1000.0})
    limits = fmu.get(["joint[1].tau_max", "joint[2].tau_max"])
    fmu.step(0.0, STEP)
    np.testing.assert_array_equal(fmu.get(["tau_applied[1]", "tau_applied[2]"]), [limits[0], -limits[1]])
    fmu.terminate()


@pytest.mark.parametrize("side, q0, torque", [("upper", 2.5, 4.0), ("lower", 0.1, -4.0)])
def test_end_stop_holds_a_joint_pushed_into_it(side, q0, torque):
    """A constant elbow torque into a stop settles where the stop's spring carries it: the
    static penetration is |tau| / k_stop (0.02 rad here; the stop's damping and the joint's
    friction do not act at rest, and the elbow torque's reaction on the shoulder is an
    internal torque between the links). Measured after 5 s: within 5.6e-9 rad (upper) and
    1.5e-8 rad (lower) of it, the decaying transient, with the elbow still to 4e-10 rad/s.
    The bounds are 2.6x and 3x those."""
    fmu = arm(**{"tau[2]": torque, "joint[1].q0": 0.0, "joint[2].q0": q0, "joint[2].coulomb": 0.0,
                 "joint[1].coulomb": 0.0})
    for k in range(5000):
        fmu.step(k * STEP, STEP)
    q_min, q_max, k_lim = fmu.get(["joint[2].q_min", "joint[2].q_max", "limit_stiffness"])
    q2, qd2 = fmu.get(["q[2]", "qd[2]"])
    penetration = q2 - q_max if side == "upper" else q_min - q2
    print(f"{side} stop: penetration {penetration:.9f} rad, |tau|/k = {abs(torque) / k_lim:.9f} rad, qd {qd2:.1e}")
    assert abs(qd2) < 1.2e-9
    assert abs(penetration - abs(torque) / k_lim) < 4e-8
    fmu.terminate()


def test_friction_acts_after_the_motor_torque_is_clamped():
    """The documented order, sat(tau) - tau_friction: a command far beyond tau_max on a
    moving joint accelerates it by M^-1 (tau_max - viscous qd - coulomb tanh(qd / v)),
    not by M^-1 sat(tau - friction) = M^-1 tau_max. Checked on qdd at t = 0 (the hand
    moves with the cuff, so the cuff force is zero) against pinocchio's ABA."""
    from reference_arm import ReferenceArm

    qd0 = np.array([4.0, -3.0])  # friction: about 0.18 and 0.16 N.m
    ref = ReferenceArm("exo_arm", {"joint.qd0": qd0})
    tau_cmd = 3.0 * ref.p["joint.tau_max"] * np.array([1.0, -1.0])
    fmu = arm(**{"joint[1].qd0": qd0[0], "joint[2].qd0": qd0[1], "tau[1]": tau_cmd[0], "tau[2]": tau_cmd[1]})
    qdd = fmu.get(["qdd[1]", "qdd[2]"])
    expected = ref.rhs(ref.initial_state(), tau_cmd, np.zeros(2))[2:4]
    fmu.terminate()
    np.testing.assert_allclose(qdd, expected, rtol=1e-12)  # measured: equal to rounding (4e-16)
    # the friction's share of the acceleration is far above that bound
    ref.p["joint.viscous"], ref.p["joint.coulomb"] = np.zeros(2), np.zeros(2)
    friction_free = ref.rhs(ref.initial_state(), tau_cmd, np.zeros(2))[2:4]
    assert np.max(np.abs(friction_free - expected)) > 1e-3 * np.max(np.abs(expected))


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
    # trapezoidal rule: the velocity change is the mean acceleration times h, to O(h^3).
    # Measured, relative to the largest acceleration: 2.2e-7 (qd) and 6.9e-7 (xd) on the 2-DOF
    # arm, 3.7e-5 and 4.7e-5 on the 5-DOF arm; the bounds are 3x the larger of each pair
    bound = {"exo_arm": 2e-6, "exo_arm5": 1.4e-4}[name]
    np.testing.assert_allclose((qd1 - qd0) / h, 0.5 * (qdd0 + qdd1), atol=bound * np.max(np.abs(qdd0)))
    np.testing.assert_allclose((xd1 - xd0) / h, 0.5 * (xdd0 + xdd1), atol=bound * np.max(np.abs(xdd0)))
    fmu.terminate()


def test_outputs_follow_new_inputs_without_a_step():
    """qdd depends directly on tau (declared in the ModelStructure): reading it after
    setting tau, before any doStep, reflects the new torque, by M^-1 (5 N.m, 0): 14.1 rad/s2
    on the shoulder at the default pose (pinocchio's M, to rounding)."""
    import pinocchio as pin

    from reference_arm import ReferenceArm

    fmu = arm()
    before = fmu.get(["qdd[1]", "qdd[2]"])
    fmu.set_parameters({"tau[1]": 5.0})
    after = fmu.get(["qdd[1]", "qdd[2]"])
    fmu.terminate()
    ref = ReferenceArm("exo_arm")
    M = pin.crba(ref.model, ref.data, ref.p["joint.q0"])
    M = np.triu(M) + np.triu(M, 1).T
    np.testing.assert_allclose(after - before, np.linalg.solve(M, [5.0, 0.0]), rtol=1e-12)
