"""exo_dual's trajectory against a monolithic DOP853 solve of the same equations on
pinocchio (tests/reference_dual.py): both arms, both hands, the pen-board contact in one
ODE, the controller's torque sampled and held like any FMU input.

- Free fall onto the board, 10 s: the pen starts 10 mm above the board; the left arm's
  torque cancels its own weight only, so the weight of the hand on its cuff brings the
  pen down; it lands, bounces on the penalty contact and settles pressing. The right arm
  holds the board by a joint PD law. The contact's onset and the clip of its normal force
  make the right-hand side non-smooth, so DOP853 is restarted at each switch (events)
  while the FMU's RK4 steps straight through (first-order accurate there).
- Held contact, 5 s: a joint PD law presses the pen 1 cm into the board and slides it
  along a slow sinusoid on the left arm's joints, with Coulomb friction: smooth while the
  contact holds, so RK4 is fourth-order.
The controller samples every 10 ms (ten of the FMU's 1 ms RK4 steps per communication
step): the comparison is as strict as at 1 kHz, and the reference restarts 10x less."""
import numpy as np
import pinocchio as pin
import pytest

from conftest import fmu_path
from orchestrator.cosim import FmuComponent
from reference_arm import solve_with_events
from reference_dual import ReferenceDual

STEP = 0.01
# exo_arm's bounds (test_trajectory_monolithic.py): smooth, 5e-7 rad (its 5-DOF arm's) and
# 2.5e-7 m for the hand (its 2-DOF arm's); with a non-smooth right-hand side (its end
# stops), 3e-3 rad. Measured here: held contact 1.9e-7 rad and 5.5e-8 m (the same without
# friction: the stiffest term is the contact's own mode, omega h = 0.3 at the default
# stiffness, which each step of the held torque excites), free fall 3.2e-5 rad.
TOL_SMOOTH_RAD = 5e-7
TOL_SMOOTH_HAND = 2.5e-7
TOL_IMPACT_RAD = 3e-3


def pd_gains(ref, omega=20.0, zeta=0.8):
    """Per-joint gains for a closed-loop bandwidth omega on each joint's own inertia at q0."""
    a, q0 = ref.arms, ref.p["joint.q0"]
    inertia = np.concatenate([np.diag(pin.crba(a.L, a.dL, q0[:ref.nA])), np.diag(pin.crba(a.R, a.dR, q0[ref.nA:]))])
    return inertia * omega**2, inertia * 2 * zeta * omega


def gravity(ref, q):
    a = ref.arms
    return np.concatenate([pin.computeGeneralizedGravity(a.L, a.dL, q[:ref.nA]),
                           pin.computeGeneralizedGravity(a.R, a.dR, q[ref.nA:])])


def pen_height_q0(ref, height):
    """q0 with the left elbow turned so that the pen tip is `height` above the board plane."""
    q = ref.p["joint.q0"].copy()
    for _ in range(50):
        z = ref.arms.relative(q)[0][2] - height
        if abs(z) < 1e-14:
            return q
        dq = 1e-7
        qp = q.copy()
        qp[2] += dq
        q[2] -= z / ((ref.arms.relative(qp)[0][2] - height - z) / dq)
    raise RuntimeError("no elbow angle puts the pen there")


def contact_events(ref):
    """Where the contact's formula switches: the tip crossing the board's face, and the
    normal force's clip max(0, k d - c d') while in contact."""
    n, p = ref.n, ref.p

    def depth(t, s):
        return -ref.contact(s[:n], s[n:2 * n])[0][2]

    def clip(t, s):
        x_co, xd_co, _, _, _ = ref.contact(s[:n], s[n:2 * n])
        return p["contact_stiffness"] * -x_co[2] - p["contact_damping"] * xd_co[2] if x_co[2] < 0 else 1.0

    for e in (depth, clip):
        e.terminal = True
    return [depth, clip]


def run(overrides, law, t_end, events):
    """FMU and reference side by side; each driven by `law` on its own state."""
    ref = ReferenceDual(overrides)
    n = ref.n
    fmu = FmuComponent(fmu_path("exo_dual"), "dual")
    fmu.set_parameters({f"joint[{i + 1}].q0": float(v) for i, v in enumerate(ref.p["joint.q0"])})
    fmu.initialize(0.0)
    tau_h = fmu.resolve([f"tau[{i + 1}]" for i in range(n)])
    u_h = fmu.resolve([f"u[{k + 1}]" for k in range(6)])
    out_h = fmu.resolve([f"q[{i + 1}]" for i in range(n)] + [f"qd[{i + 1}]" for i in range(n)] +
                        [f"x_hand[{k + 1}]" for k in range(6)] + ["lambda_n", "contact"])
    s = ref.initial_state()
    y = fmu.get_outputs(out_h)
    np.testing.assert_allclose(y[:n], s[:n], rtol=0, atol=1e-15)
    np.testing.assert_allclose(y[2 * n:2 * n + 6], s[2 * n:2 * n + 6], rtol=0, atol=1e-15)
    worst_q = worst_hand = worst_lambda = 0.0
    lam, touching, margin = [], [], np.inf
    for k in range(int(round(t_end / STEP))):
        t = k * STEP
        tau_f, tau_r = law(ref, t, y[:n], y[n:2 * n]), law(ref, t, s[:n], s[n:2 * n])
        u = np.zeros(6)
        fmu.set_inputs(tau_h, tau_f)
        fmu.set_inputs(u_h, u)
        fmu.step(t, STEP)
        s = solve_with_events(ref, s, t, t + STEP, tau_r, u, events)
        y = fmu.get_outputs(out_h)
        fn_ref = ref.contact(s[:n], s[n:2 * n])[4][0]
        worst_q = max(worst_q, np.max(np.abs(y[:n] - s[:n])))
        worst_hand = max(worst_hand, np.max(np.abs(y[2 * n:2 * n + 6] - s[2 * n:2 * n + 6])))
        worst_lambda = max(worst_lambda, abs(y[2 * n + 6] + fn_ref))
        margin = min(margin, np.min(s[:n] - ref.p["joint.q_min"]), np.min(ref.p["joint.q_max"] - s[:n]))
        lam.append(-fn_ref)
        touching.append(y[2 * n + 7])
    fmu.terminate()
    return worst_q, worst_hand, worst_lambda, np.array(lam), np.array(touching), margin


def free_fall_law(ref, t, q, qd, gains=None):
    """Left: its own weight cancelled (not the hand's); right: hold the board at q0."""
    g = gravity(ref, q)
    kp, kd = free_fall_law.gains
    tau = g + kp * (ref.p["joint.q0"] - q) - kd * qd
    tau[:ref.nA] = g[:ref.nA]
    return tau


def test_free_fall_onto_the_board():
    ref = ReferenceDual()
    q_start = pen_height_q0(ref, 0.010)
    free_fall_law.gains = pd_gains(ref, omega=40.0)
    worst_q, worst_hand, worst_lambda, lam, touching, margin = run(
        {"joint.q0": q_start}, free_fall_law, 10.0, contact_events(ReferenceDual({"joint.q0": q_start})))
    landed = np.argmax(touching > 0)
    print(f"free fall: max |q_fmu - q_ref| = {worst_q:.3e} rad, hand {worst_hand:.3e} m, lambda {worst_lambda:.3e} N; "
          f"landed at {landed * STEP:.2f} s, lambda at 10 s {lam[-1]:.3f} N, min lambda {lam.min():.2f} N, "
          f"closest to a stop {margin:.3f} rad")
    assert touching[0] == 0 and touching[-100:].all(), "the pen must start above the board and end on it"
    assert lam[-1] < -1.0, "the pen must end pressing on the board"
    assert margin > 0, "the trajectory touched an end stop"
    assert worst_q <= TOL_IMPACT_RAD, f"joint error {worst_q:.3e} rad"


def left_ik(ref, target, q):
    """The left arm's joints that put the pen tip at a world point (Newton from q)."""
    a = ref.arms
    q = q.copy()
    for _ in range(50):
        pin.framesForwardKinematics(a.L, a.dL, q)
        err = target - a.dL.oMf[a.pen].translation
        if np.max(np.abs(err)) < 1e-13:
            return q
        J = pin.computeFrameJacobian(a.L, a.dL, q, a.pen, pin.LOCAL_WORLD_ALIGNED)[:3]
        q = q + np.linalg.solve(J, err)
    raise RuntimeError("left-arm inverse kinematics did not converge")


def held_contact_law(ref, t, q, qd):
    """Both arms on a sampled joint PD law with gravity compensation: the right arm holds
    the board at q0; the left arm's reference is the inverse kinematics of a tip 1 cm
    below the board's face, sliding over it (20 mm each way, 0.25 and 0.2 Hz)."""
    kp, kd = held_contact_law.gains
    k = int(round(t / STEP))
    return gravity(ref, q) + kp * (held_contact_law.q_ref[k] - q) - kd * qd


def held_contact_reference(ref, t_end):
    q0 = ref.p["joint.q0"]
    pen, board = ref.arms.placements(q0)
    start = board.rotation.T @ (pen.translation - board.translation)
    refs, q = [], q0[:ref.nA]
    for k in range(int(round(t_end / STEP)) + 1):
        t = k * STEP
        x = start + np.array([0.02 * np.sin(2 * np.pi * 0.25 * t), 0.02 * (1 - np.cos(2 * np.pi * 0.2 * t)), -0.010])
        q = left_ik(ref, board.act(x), q)
        refs.append(np.concatenate([q, q0[ref.nA:]]))
    return np.array(refs)


def test_held_contact_sliding_with_friction():
    ref = ReferenceDual()
    held_contact_law.q_ref = held_contact_reference(ref, 5.0)
    kp, kd = pd_gains(ref, omega=20.0)
    kp40, kd40 = pd_gains(ref, omega=40.0)
    kp[ref.nA:], kd[ref.nA:] = kp40[ref.nA:], kd40[ref.nA:]
    held_contact_law.gains = kp, kd
    worst_q, worst_hand, worst_lambda, lam, touching, margin = run({}, held_contact_law, 5.0, contact_events(ref))
    print(f"held contact: max |q_fmu - q_ref| = {worst_q:.3e} rad, hand {worst_hand:.3e} m, lambda {worst_lambda:.3e} N; "
          f"lambda {lam.min():.2f} .. {lam.max():.2f} N, closest to a stop {margin:.3f} rad")
    assert touching.all(), "the pen must stay on the board"
    assert lam.max() < -0.5, "and press on it"
    assert margin > 0, "the trajectory touched an end stop"
    assert worst_q <= TOL_SMOOTH_RAD, f"joint error {worst_q:.3e} rad"
    assert worst_hand <= TOL_SMOOTH_HAND, f"hand error {worst_hand:.3e} m"
