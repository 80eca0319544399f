"""The exo_arm FMU's trajectory against a monolithic DOP853 solve of the same
equations with pinocchio's ABA (the FMU's default RK4 step, 1 ms): 10 s clear of the
end stops, and 1.5 s of saturated commands through the stops with a force-sensor lag."""
import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from conftest import fmu_path
from orchestrator.cosim import FmuComponent
from reference_arm import ReferenceArm, solve_with_events

STEP = 1e-3
T_END = 10.0
# measured over 10 s: joints 2.87e-7 rad (2-DOF) and 1.76e-7 rad (5-DOF); hand 8.5e-8 m and
# 1.4e-8 m. Each bound is about 2.8x its measurement.
TOL_RAD = {"exo_arm": 8e-7, "exo_arm5": 5e-7}
TOL_HAND = {"exo_arm": 2.5e-7, "exo_arm5": 4e-8}
CONTACT_TOL_RAD = 3e-3  # measured 1.19e-3 rad (RK4 is first-order in contact), 2.5x
CONTACT_TOL_N = 2.5  # measured 0.97 N (of 137 N of lag effect), 2.6x


def muscle_force(ref, t):
    """A smooth muscle-force profile, held over each step like any sampled input. The
    wearer holds up the weight of their own hand, as a real wearer does; the arm then
    stays clear of its end stops, whose contact is not smooth."""
    f = np.array([3.0 * np.sin(2 * np.pi * 0.7 * t), 2.0 * np.cos(2 * np.pi * 0.45 * t), 1.0 * np.sin(3.0 * t)])
    return f[:ref.m] - ref.p["hand_mass"] * ref.p["gravity"][:ref.m]


def pd_gains(ref, omega=25.0, zeta=0.7):
    """Per-joint PD gains for a closed-loop bandwidth omega on each joint's own inertia.
    (Equal gains would make the 1 kHz sampled loop ring on the light wrist joints.)"""
    inertia = np.diag(pin.crba(ref.model, ref.data, ref.p["joint.q0"]))
    return inertia * omega**2, inertia * 2 * zeta * omega


def torque(ref, gains, t, q, qd):
    """A joint PD law around a slow sinusoid plus gravity compensation, sampled at 1 kHz:
    it keeps the arm moving through its workspace and clear of its end stops."""
    q_ref = ref.p["joint.q0"] + 0.25 * np.sin(2 * np.pi * 0.3 * t + np.arange(ref.n))
    g = pin.computeGeneralizedGravity(ref.model, ref.data, q)
    return g + gains[0] * (q_ref - q) - gains[1] * qd


@pytest.mark.parametrize("variant", ["exo_arm", "exo_arm5"])
def test_fmu_matches_monolithic_dop853(variant):
    ref = ReferenceArm(variant)
    n, m = ref.n, ref.m
    steps = int(round(T_END / STEP))
    fmu = FmuComponent(fmu_path(variant), "arm")
    fmu.initialize(0.0)
    tau_h = fmu.resolve([f"tau[{i + 1}]" for i in range(n)])
    u_h = fmu.resolve([f"u[{k + 1}]" for k in range(m)])
    out_h = fmu.resolve([f"q[{i + 1}]" for i in range(n)] + [f"qd[{i + 1}]" for i in range(n)] +
                        [f"x_hand[{k + 1}]" for k in range(m)])
    s = ref.initial_state()
    gains = pd_gains(ref)
    worst_q = worst_hand = 0.0
    margin = np.inf  # closest approach to an end stop, rad
    y = fmu.get_outputs(out_h)
    for k in range(steps):
        t = k * STEP
        # each side is driven by the same law evaluated on its own state
        tau_f, tau_r = torque(ref, gains, t, y[:n], y[n:2 * n]), torque(ref, gains, t, s[:n], s[n:2 * n])
        u = muscle_force(ref, t)
        fmu.set_inputs(tau_h, tau_f)
        fmu.set_inputs(u_h, u)
        fmu.step(t, STEP)
        sol = solve_ivp(lambda _t, z: ref.rhs(z, tau_r, u), (t, t + STEP), s, method="DOP853",
                        rtol=1e-10, atol=1e-12)
        s = sol.y[:, -1]
        y = fmu.get_outputs(out_h)
        worst_q = max(worst_q, np.max(np.abs(y[:n] - s[:n])))
        margin = min(margin, np.min(s[:n] - ref.p["joint.q_min"]), np.min(ref.p["joint.q_max"] - s[:n]))
        worst_hand = max(worst_hand, np.max(np.abs(y[2 * n:] - s[2 * n:2 * n + m])))
    fmu.terminate()
    print(f"{variant}: max |q_fmu - q_ref| = {worst_q:.3e} rad, max |x_hand| error = {worst_hand:.3e} m, "
          f"closest to an end stop {margin:.3f} rad")
    assert margin > 0, "the test trajectory touched an end stop; it is meant to measure smooth integration"
    assert worst_q <= TOL_RAD[variant], f"{variant}: joint-angle error {worst_q:.3e} rad exceeds {TOL_RAD[variant]} rad"
    assert worst_hand <= TOL_HAND[variant], f"{variant}: hand-position error {worst_hand:.3e} m"


# ---------------------------------------------------------------- through the stops, saturated, with a sensor lag
def contact_torque(ref, t):
    """Commands well beyond each joint's tau_max (so saturated), alternating in sign every
    0.5 s: each joint is driven into its upper stop, then its lower one, then let go."""
    sign = 1.0 if t < 0.5 else (-1.0 if t < 1.0 else 0.0)
    return sign * 1.5 * ref.p["joint.tau_max"]


@pytest.mark.parametrize("variant", ["exo_arm"])
def test_fmu_matches_dop853_through_end_stops_saturation_and_sensor_lag(variant):
    """The same comparison where the smooth one stays away: saturated commands with the
    default friction drive both joints into their stops (contact makes RK4 first-order
    accurate), and the force sensor has a 5 ms lag. The reference stops DOP853 at every
    switch of the stop torque's formula."""
    lag = 0.005
    ref = ReferenceArm(variant, {"sensor_lag": lag})
    n, m = ref.n, ref.m
    fmu = FmuComponent(fmu_path(variant), "arm")
    fmu.set_parameters({"sensor_lag": lag})
    fmu.initialize(0.0)
    tau_h = fmu.resolve([f"tau[{i + 1}]" for i in range(n)])
    u_h = fmu.resolve([f"u[{k + 1}]" for k in range(m)])
    out_h = fmu.resolve([f"q[{i + 1}]" for i in range(n)] + [f"f_sensor[{k + 1}]" for k in range(m)] +
                        [f"tau_applied[{i + 1}]" for i in range(n)])
    s = ref.initial_state()
    events = ref.stop_events()  # DOP853 restarts at every switch of the stop torque's formula
    worst_q = worst_f = 0.0
    deepest = np.zeros(n)  # deepest penetration of each joint's stops, rad
    lagged = 0.0  # how far the lagged reading is from the raw cuff force
    steps = int(round(1.5 / STEP))
    for k in range(steps):
        t = k * STEP
        tau, u = contact_torque(ref, t), muscle_force(ref, t)
        fmu.set_inputs(tau_h, tau)
        fmu.set_inputs(u_h, u)
        np.testing.assert_array_equal(fmu.get_outputs(out_h)[n + m:], np.clip(tau, -ref.p["joint.tau_max"],
                                                                               ref.p["joint.tau_max"]))
        fmu.step(t, STEP)
        s = solve_with_events(ref, s, t, t + STEP, tau, u, events)
        y = fmu.get_outputs(out_h)
        worst_q = max(worst_q, np.max(np.abs(y[:n] - s[:n])))
        worst_f = max(worst_f, np.max(np.abs(y[n:n + m] - ref.sensor(s))))
        lagged = max(lagged, np.max(np.abs(ref.sensor(s) - ref.cuff_force(s))))
        deepest = np.maximum(deepest, np.maximum(ref.p["joint.q_min"] - s[:n], s[:n] - ref.p["joint.q_max"]))
    fmu.terminate()
    print(f"{variant} through the stops: max |q_fmu - q_ref| = {worst_q:.3e} rad, max |f_sensor| error "
          f"{worst_f:.3e} N, deepest penetration {deepest} rad, lag effect {lagged:.3f} N")
    assert np.all(deepest > 0.05), "every joint must have been driven into a stop"
    assert lagged > 1.0, "the sensor lag must have had something to filter"
    assert worst_q <= CONTACT_TOL_RAD, f"{variant}: joint-angle error {worst_q:.3e} rad"
    assert worst_f <= CONTACT_TOL_N, f"{variant}: sensor error {worst_f:.3e} N"
