"""The exo_arm FMU's 10 s trajectory against a monolithic DOP853 solve of the same
equations with pinocchio's ABA (the FMU's default RK4 step, 1 ms)."""
import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from conftest import fmu_path
from orchestrator.cosim import FmuComponent
from reference_arm import ReferenceArm

STEP = 1e-3
T_END = 10.0
TOL_RAD = 1e-6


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
    assert worst_q <= TOL_RAD, f"{variant}: joint-angle error {worst_q:.3e} rad exceeds {TOL_RAD} rad"
    assert worst_hand <= TOL_RAD, f"{variant}: hand-position error {worst_hand:.3e} m"
