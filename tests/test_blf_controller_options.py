"""The blf_controller's paper-fidelity options (issue 13): paper B's impedance baseline
with M_d = 0 (a first-order admittance), paper B's constant lambda_max / lambda_min in
the tan-BLF law, and viscous joint friction in the region-BLF regressor. Each option
defaults to the behaviour before it existed, except M_d, whose default is paper B's 0."""
import math

import numpy as np
import pytest
from fmpy import read_model_description

from conftest import fmu_path, vector_params
from orchestrator.cosim import FmuComponent

STEP = 1e-3
IN = ["q[1]", "q[2]", "qd[1]", "qd[2]", "f_sensor[1]", "f_sensor[2]", "x_ref[1]", "x_ref[2]", "xd_ref[1]",
      "xd_ref[2]", "xdd_ref[1]", "xdd_ref[2]"]
NO_FRICTION = {"joint[1].coulomb": 0.0, "joint[2].coulomb": 0.0, "joint[1].viscous": 0.0, "joint[2].viscous": 0.0}
# a light hand, so that the force on the cuff is the force on the hand: 0.01 kg on the
# 5000 N/m cuff rings at 707 rad/s, which the arm's RK4 needs a 0.5 ms step for
LIGHT_HAND = {"hand_mass": 0.01, "cuff_damping": 10.0, "solver_step": 0.0005}


def controller(**params):
    fmu = FmuComponent(fmu_path("blf_controller"), "ctrl")
    fmu.set_parameters(vector_params(params))
    fmu.initialize(0.0)
    return fmu


def arm(**params):
    fmu = FmuComponent(fmu_path("exo_arm"), "arm")
    fmu.set_parameters(vector_params(params))
    fmu.initialize(0.0)
    return fmu


def test_defaults_are_todays_behaviour_and_paper_bs_impedance():
    """The new options are off by default; M_d's default is paper B's diag(0, 0)."""
    md = read_model_description(str(fmu_path("blf_controller")))
    start = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    assert {k: float(start[k]) for k in ("M_d[1]", "M_d[2]", "B_d[1]", "B_d[2]", "K_d[1]", "K_d[2]")} == \
        {"M_d[1]": 0.0, "M_d[2]": 0.0, "B_d[1]": 7.0, "B_d[2]": 6.0, "K_d[1]": 0.1, "K_d[2]": 0.1}
    assert float(start["lambda_max"]) == 0.0 and float(start["lambda_min"]) == 0.0  # computed from H(q)
    assert start["friction_regressor"] in (False, "false")  # no friction column
    ctl = controller()
    assert np.all(ctl.get(["theta_friction_hat[1]", "theta_friction_hat[2]"]) == 0.0)
    ctl.terminate()


# ---------------------------------------------------------------- 1. impedance with M_d = 0
def impedance_push(M_d, B_d, K_d, push, seconds, K_adm=50.0):
    """The exactly modelled arm (no friction, the controller's default model is the arm's)
    under impedance control, a constant force on a light hand; z(t) and the time."""
    plant = arm(**NO_FRICTION, **LIGHT_HAND)
    x0 = plant.get(["x[1]", "x[2]"])
    ctl = controller(mode=1, M_d=M_d, B_d=B_d, K_d=K_d, K_adm=[K_adm, K_adm],
                     **{"x_ref[1]": x0[0], "x_ref[2]": x0[1]})
    a_out = plant.resolve(["q[1]", "q[2]", "qd[1]", "qd[2]", "f_sensor[1]", "f_sensor[2]"])
    c_in, c_out = ctl.resolve(IN[:6]), ctl.resolve(["tau[1]", "tau[2]", "z[1]", "z[2]", "saturated"])
    a_tau, a_u = plant.resolve(["tau[1]", "tau[2]"]), plant.resolve(["u[1]", "u[2]"])
    n = int(round(seconds / STEP))
    z = np.empty((n + 1, 2))
    for k in range(n + 1):
        ctl.set_inputs(c_in, plant.get_outputs(a_out))
        out = ctl.get_outputs(c_out)
        assert out[4] == 0.0, "a torque saturated"
        z[k] = out[2:4]
        if k < n:
            plant.set_inputs(a_tau, out[:2])
            plant.set_inputs(a_u, push)
            plant.step(k * STEP, STEP)
            ctl.step(k * STEP, STEP)
    plant.terminate(), ctl.terminate()
    return np.arange(n + 1) * STEP, z


def second_order_step(m, b, k, force, t):
    """m z'' + b z' + k z = force from rest, overdamped (both cases here are)."""
    s1, s2 = np.roots([m, b, k]).real
    return force / k * (1.0 - (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s2 - s1))


# K_d, B_d, push, seconds; bounds on |z - closed form| in m: against the first-order law
# B_d z' + K_d z = F, and against the law rendered with the velocity loop,
# (B_d/K_adm) z'' + (B_d + K_d/K_adm) z' + K_d z = F. Measured (K_adm = 50 1/s):
#   time constants 1 s / 0.5 s: first order 1.877 / 1.793 mm (predicted by the apparent
#     mass B_d/K_adm: 1.847 / 1.749 mm), rendered 0.031 / 0.045 mm;
#   paper B's B_d = (7, 6), K_d = (0.1, 0.1): first order 1.222 / 1.084 mm (predicted
#     1.140 / 0.997 mm), rendered 0.081 / 0.087 mm.
ADMITTANCE_CASES = {
    "time constants 1 s and 0.5 s": ([20.0, 40.0], [20.0, 20.0], [2.0, -2.0], 4.0, 3.0e-3, 0.12e-3),
    "paper B's B_d and K_d": ([0.1, 0.1], [7.0, 6.0], [0.4, -0.3], 2.0, 2.5e-3, 0.25e-3),
}


@pytest.mark.parametrize("case", list(ADMITTANCE_CASES))
def test_m_d_zero_renders_the_first_order_admittance(case):
    """M_d = 0: z(t) follows (F/K_d)(1 - exp(-K_d t / B_d)) per axis. The velocity loop
    (gain K_adm) lags by 1/K_adm, an apparent mass B_d/K_adm; against the law it renders,
    the closed form is exact up to the light hand and the sampling."""
    K_d, B_d, push, seconds, bound_first, bound_rendered = ADMITTANCE_CASES[case]
    t, z = impedance_push([0.0, 0.0], B_d, K_d, push, seconds)
    worst_first, worst_rendered = [], []
    for i in range(2):
        first = push[i] / K_d[i] * (1.0 - np.exp(-K_d[i] * t / B_d[i]))
        rendered = second_order_step(B_d[i] / 50.0, B_d[i] + K_d[i] / 50.0, K_d[i], push[i], t)
        worst_first.append(np.abs(z[:, i] - first).max())
        worst_rendered.append(np.abs(z[:, i] - rendered).max())
    print(f"{case}: z reaches {1e3 * z[-1]} mm; |z - first order| at most {1e3 * np.array(worst_first)} mm, "
          f"|z - rendered law| at most {1e3 * np.array(worst_rendered)} mm")
    assert max(worst_first) < bound_first
    assert max(worst_rendered) < bound_rendered


def test_m_d_per_axis_mixes_the_second_and_first_order_laws():
    """M_d = (2, 0): axis 1 keeps today's M_d z'' + B_d z' + K_d z = F, axis 2 is the
    admittance. Measured: axis 1 0.057 mm from its closed form, axis 2 0.045 mm from its
    rendered law; bounds 0.15 mm and 0.12 mm."""
    K_d, B_d, push = [20.0, 40.0], [20.0, 20.0], [2.0, -2.0]
    t, z = impedance_push([2.0, 0.0], B_d, K_d, push, 4.0)
    axis1 = np.abs(z[:, 0] - second_order_step(2.0, B_d[0], K_d[0], push[0], t)).max()
    axis2 = np.abs(z[:, 1] - second_order_step(B_d[1] / 50.0, B_d[1] + K_d[1] / 50.0, K_d[1], push[1], t)).max()
    print(f"M_d = (2, 0): axis 1 {1e3 * axis1:.3f} mm from M_d z'' + B_d z' + K_d z = F, "
          f"axis 2 {1e3 * axis2:.3f} mm from the rendered admittance")
    assert axis1 < 0.15e-3 and axis2 < 0.12e-3


# ---------------------------------------------------------------- 2. tan-BLF lambda_max, lambda_min
def kinematics(q, l1, l2):
    s1, c1, s12, c12 = math.sin(q[0]), math.cos(q[0]), math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    x = np.array([l1 * c1 + l2 * c12, l1 * s1 + l2 * s12])
    J = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
    return x, J


def model_inertia_eigenvalues(theta, q2):
    t1, t2, t3, t4 = theta[:4]
    c2, s2 = math.cos(q2), math.sin(q2)
    H = np.array([[t1 + 2 * (t2 * c2 - t3 * s2), t4 + t2 * c2 - t3 * s2], [t4 + t2 * c2 - t3 * s2, t4]])
    return np.linalg.eigvalsh(H)


def betas_from_tau(ctl, q, qd, z):
    """beta_1 and beta_2 read back from tau, at c^ = 0 (the robust term vanishes) and a
    still reference: z = 0 gives tau = -beta_2 K_2 e2 with e2 = qd; K_2 = 0 (a second
    instance) gives tau = -beta_1 J^T z / c. Returns (beta_1, beta_2, e2.e2 of each)."""
    l1, l2 = ctl["beta1"].get(["model_l[1]", "model_l[2]"])
    x, J = kinematics(q, l1, l2)
    eps, rho, K1 = 0.03, 2.0, np.array([27.45, 25.8])
    K2 = ctl["beta2"].get(["K2[1]", "K2[2]"])
    tau2 = set_and_read(ctl["beta2"], q, qd, x)
    beta2 = -tau2 / (K2 * qd)
    assert abs(beta2[0] - beta2[1]) < 1e-12
    s = z @ z / (2 * eps**2)
    c = math.cos(math.pi * s) ** 2
    e2 = qd - np.linalg.solve(J, -c * K1 * z)  # eq. (23) with a still reference
    tau1 = set_and_read(ctl["beta1"], q, qd, x - z)
    jtz = J.T @ z
    beta1 = -(tau1 @ jtz) / (jtz @ jtz) * c
    assert np.allclose(tau1, -beta1 * jtz / c, rtol=1e-12, atol=0.0)
    return beta1, beta2[0], e2 @ e2, qd @ qd


def set_and_read(fmu, q, qd, x_ref):
    fmu.set_inputs(fmu.resolve(IN), np.concatenate([q, qd, [0.0, 0.0], x_ref, [0.0] * 4]))
    tau, violation = fmu.get(["tau[1]", "tau[2]"]), fmu.get(["violation"])[0]
    assert violation == 0.0
    return tau


def tan_blf_pair(theta_scale=1.0, **params):
    theta = np.array(controller().get([f"theta0[{j}]" for j in range(1, 9)]))
    base = dict(mode=3, tau_max=[1e6, 1e6], theta0=list(theta * theta_scale), **params)
    return {"beta1": controller(**base, K2=[0.0, 0.0]), "beta2": controller(**base)}, theta * theta_scale


@pytest.mark.parametrize("theta_scale", [1.0, 3.0])
def test_tan_blf_with_paper_bs_constants_ignores_the_model_inertia(theta_scale):
    """lambda_max = 3.5336, lambda_min = 0.08 (paper B): beta_1 and beta_2, read back from
    tau, are cos^2(pi lambda e2.e2 / (2 rho^2)) with the constants, at configurations and
    for models whose H(q) differ (its eigenvalues here span 0.043-0.565 kg m^2, or 3x
    that); without the constants they follow H(q). Agreement to 7e-14 (measured: 2.4e-14,
    rounding)."""
    ctl, theta = tan_blf_pair(theta_scale, lambda_max=3.5336, lambda_min=0.08)
    computed, _ = tan_blf_pair(theta_scale)
    rng = np.random.default_rng(13)
    worst, spans = 0.0, []
    for _ in range(20):
        q = np.array([rng.uniform(-0.5, 1.5), rng.uniform(1.0, 2.2)])
        qd = rng.uniform(0.3, 0.6, 2) * rng.choice([-1, 1], 2)
        z = rng.uniform(-0.002, 0.002, 2)
        lo, hi = model_inertia_eigenvalues(theta, q[1])
        spans += [lo, hi]
        for fmu, (l_min, l_max) in ((ctl, (0.08, 3.5336)), (computed, (lo, hi))):
            beta1, beta2, e2sq_1, e2sq_2 = betas_from_tau(fmu, q, qd, z)
            expect1 = math.cos(math.pi * l_max * e2sq_1 / 8.0) ** 2
            expect2 = math.cos(math.pi * l_min * e2sq_2 / 8.0) ** 2
            worst = max(worst, abs(beta1 - expect1), abs(beta2 - expect2))
        # the constants and H(q) give visibly different betas here
        assert abs(betas_from_tau(ctl, q, qd, z)[0] - betas_from_tau(computed, q, qd, z)[0]) > 1e-3
    for fmu in (*ctl.values(), *computed.values()):
        fmu.terminate()
    print(f"theta x {theta_scale}: H(q) eigenvalues in [{min(spans):.3f}, {max(spans):.3f}] kg m^2; "
          f"worst beta error {worst:.1e}")
    assert worst < 7e-14


def test_tan_blf_constant_lambda_max_sets_the_e2_constraint():
    """The e2 constraint lambda_max e2.e2 < rho^2 uses the constant: at e2.e2 = 1.2 (rad/s)^2
    it is violated with paper B's 3.5336 (4.24 > 4) and not with H(q)'s largest eigenvalue."""
    flags = []
    for params in ({"lambda_max": 3.5336, "lambda_min": 0.08}, {}):
        fmu = controller(mode=3, **params)
        q = np.array([0.5, 1.2])
        x, _ = kinematics(q, *fmu.get(["model_l[1]", "model_l[2]"]))
        fmu.set_inputs(fmu.resolve(IN), np.concatenate([q, [math.sqrt(0.6), -math.sqrt(0.6)], [0.0, 0.0], x,
                                                        [0.0] * 4]))
        flags.append(fmu.get(["violation"])[0])
        fmu.terminate()
    assert flags == [1.0, 0.0]


@pytest.mark.parametrize("bad", [{"lambda_max": 0.05, "lambda_min": 0.08}, {"M_d[1]": 0.0, "B_d[1]": 0.0},
                                 {"M_d[2]": 0.0, "K_adm[2]": 0.0}])
def test_inconsistent_option_parameters_are_refused(bad):
    fmu = FmuComponent(fmu_path("blf_controller"), "ctrl")
    fmu.set_parameters(bad)
    with pytest.raises(Exception, match=list(bad)[-1].split("[")[0]):
        fmu.initialize(0.0)


# ---------------------------------------------------------------- 3. viscous friction in the regressor
def friction_tracking(viscous, seconds=20.0, **ctrl):
    """Paper A's EX1 setting (r = 0: the robot leads everywhere) on the exactly modelled
    arm with viscous joint friction only and a passive hand, tracking a 5 cm circle at
    0.5 Hz blended in over 2 s. Returns |z| per sample and theta_friction_hat at 5, 10, 20 s."""
    plant = arm(**{**NO_FRICTION, "joint[1].viscous": viscous[0], "joint[2].viscous": viscous[1]})
    x0 = plant.get(["x[1]", "x[2]"])
    tgt = FmuComponent(fmu_path("target"), "target")
    tgt.set_parameters({"kind": 1, "radius": 0.05, "frequency": 0.5, "fade_in": 2.0, "centre[1]": x0[0],
                        "centre[2]": x0[1]})
    tgt.initialize(0.0)
    ctl = controller(r=0.0, **ctrl)
    t_out = tgt.resolve(["t[1]", "t[2]", "td[1]", "td[2]", "tdd[1]", "tdd[2]"])
    a_out = plant.resolve(["q[1]", "q[2]", "qd[1]", "qd[2]", "f_sensor[1]", "f_sensor[2]"])
    c_in = ctl.resolve(IN)
    c_out = ctl.resolve(["tau[1]", "tau[2]", "z[1]", "z[2]", "violation", "theta_friction_hat[1]",
                         "theta_friction_hat[2]"])
    a_tau = plant.resolve(["tau[1]", "tau[2]"])
    n = int(round(seconds / STEP))
    norms, estimates = np.empty(n), {}
    for k in range(n):
        t = k * STEP
        ctl.set_inputs(c_in, np.concatenate([plant.get_outputs(a_out), tgt.get_outputs(t_out)]))
        out = ctl.get_outputs(c_out)
        assert out[4] == 0.0, f"barrier violated at t = {t}"
        norms[k] = np.linalg.norm(out[2:4])
        if k in (5000, 10000, n - 1):
            estimates[round(t)] = out[5:7]
        plant.set_inputs(a_tau, out[:2])
        for fmu in (tgt, ctl, plant):
            fmu.step(t, STEP)
    for fmu in (plant, tgt, ctl):
        fmu.terminate()
    return norms, estimates


def test_friction_regressor_learns_the_viscous_coefficients_and_tracks_better():
    """With friction_regressor (default gamma_friction = 20) the estimate converges toward the
    arm's joint.viscous = (0.3, 0.2) N m s/rad, and tracking improves on the option off.
    Measured: estimates (0.210, 0.218) at 5 s, (0.275, 0.206) at 10 s, (0.2954, 0.2006) at
    20 s, i.e. 0.0046 N m s/rad off at worst (bound 0.012); RMS |z| 1.50 mm on, 14.71 mm
    off (bound 3 mm on, and off/on > 4 against the measured 9.8)."""
    viscous = np.array([0.3, 0.2])
    on, estimates = friction_tracking(viscous, friction_regressor=True)
    off, untouched = friction_tracking(viscous)
    rms_on, rms_off = np.sqrt(np.mean(on**2)), np.sqrt(np.mean(off**2))
    errors = {t: np.abs(est - viscous).max() for t, est in estimates.items()}
    print(f"theta_friction_hat: " + ", ".join(f"{est.round(4)} at {t} s" for t, est in estimates.items())
          + f"; RMS |z| {1e3 * rms_on:.2f} mm on, {1e3 * rms_off:.2f} mm off")
    assert all(np.all(est == 0.0) for est in untouched.values())  # off: no adaptation, theta_friction0
    assert errors[5] > errors[10] > errors[20] and errors[20] < 0.012
    assert rms_on < 3e-3 and rms_off > 4.0 * rms_on


def test_friction_regressor_off_ignores_its_parameters():
    """Option off (the default): theta_friction0 and gamma_friction change no output."""
    rng = np.random.default_rng(5)
    a = controller(gamma=5e-4, r=0.0)
    b = controller(gamma=5e-4, r=0.0, theta_friction0=[0.7, -0.4], gamma_friction=50.0)
    names = ["tau[1]", "tau[2]"] + [f"theta_hat[{j}]" for j in range(1, 9)]
    for k in range(300):
        q = np.array([rng.uniform(-1, 2), rng.uniform(0.4, 2.5)])
        u = np.concatenate([q, rng.normal(0, 1, 2), rng.normal(0, 5, 2), [0.3, 0.4], rng.normal(0, 0.3, 2),
                            rng.normal(0, 1, 2)])
        for fmu in (a, b):
            fmu.set_inputs(fmu.resolve(IN), u)
        assert np.array_equal(a.get(names), b.get(names))
        a.step(k * STEP, STEP), b.step(k * STEP, STEP)
    assert np.array_equal(b.get(["theta_friction_hat[1]", "theta_friction_hat[2]"]), [0.7, -0.4])
    a.terminate(), b.terminate()
