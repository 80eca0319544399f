"""The control and estimation FMUs against references written from the papers
(``tests/paper_reference``), not from the C sources: region BLF paper A (16)-(29), tan-BLF
paper B (23)-(29), goal integration paper A (7)-(9), adaptive impedance paper B (12)-(19).

Each FMU runs under fmpy on random states and inputs (its adaptive states evolve under
the random inputs, the reference's alongside), and every output is compared. The choices
the FMUs' documentation makes where the papers do not (floors, fallbacks, J^-1 for J^+,
the barrier's k_d, the sign of f_e, the filters) are named in the reference modules; the
ones that the random cases do not reach have their own tests here.

The comparisons are of the same arithmetic done twice, so the bound is at rounding level,
1e-12 relative to each output's scale over the run: measured 1.1e-15 (region BLF),
2.5e-14 (tan-BLF), 3.1e-15 (goal integration), 0 (adaptive impedance). A misread equation
is off by 1e-3 or more of that scale."""
import numpy as np
import pinocchio as pin
import pytest
from fmpy import read_model_description

from conftest import fmu_path, urdf_path
from orchestrator.cosim import FmuComponent
from paper_reference.adaptive_impedance import AdaptiveImpedance
from paper_reference.goal_integration import GoalIntegration
from paper_reference.planar_arm import PlanarArm
from paper_reference.region_blf import RegionBLF, vec
from paper_reference.tan_blf import TanBLF

STEP = 1e-3
ROUNDING = 1e-12  # relative to an output's scale; measured values in the module docstring
CTRL_IN = [f"{b}[{i}]" for b in ("q", "qd", "f_sensor", "x_ref", "xd_ref", "xdd_ref") for i in (1, 2)]
EST_IN = [f"{b}[{i}]" for b in ("x", "xd", "f_sensor") for i in (1, 2)]


def starts(name: str) -> dict:
    """The FMU's documented start values (its modelDescription), by variable name."""
    out = {}
    for v in read_model_description(str(fmu_path(name))).modelVariables:
        if v.start is not None and v.type in ("Real", "Integer", "Boolean"):
            out[v.name] = float(v.start) if v.type == "Real" else int(v.start == "true" if v.type == "Boolean"
                                                                          else v.start)
    return out


def instance(name: str, params: dict, start_time=0.0, inputs: dict | None = None):
    fmu = FmuComponent(fmu_path(name), name)
    fmu.set_parameters(params)
    fmu.enter_initialization(start_time)
    if inputs:
        fmu.set_inputs(fmu.resolve(list(inputs)), list(inputs.values()))
    fmu.exit_initialization()
    return fmu


class Worst:
    """The largest difference of each output over a run, relative to its scale."""

    def __init__(self):
        self.diff, self.scale = {}, {}

    def add(self, name, fmu_value, ref_value):
        a, b = np.atleast_1d(fmu_value).astype(float), np.atleast_1d(ref_value).astype(float)
        self.diff[name] = max(self.diff.get(name, 0.0), float(np.max(np.abs(a - b))))
        self.scale[name] = max(self.scale.get(name, 0.0), float(np.max(np.abs(b))))

    def relative(self) -> dict:
        return {k: self.diff[k] / max(self.scale[k], 1e-300) if self.scale[k] > 0 else self.diff[k] for k in self.diff}

    def check(self, label: str, bound=ROUNDING):
        rel = self.relative()
        print(label, {k: f"{v:.1e}" for k, v in rel.items()})
        bad = {k: v for k, v in rel.items() if v > bound}
        assert not bad, f"{label}: the FMU disagrees with the paper's equations: {bad}"


# ------------------------------------------------------------------ the reference's own model
def test_the_references_planar_model_is_pinocchios_arm():
    """The Lagrange derivation in planar_arm.py, with the URDF's base parameters (the
    controller's defaults), is the exo_arm URDF's M qdd + C qd + G; its column-wise
    regressor is the same dynamics; and the task-space regressor built literally from
    Mx, Cx, Gx of A(14) equals J^-T Y_q(J^-1 alpha, J^-1 (alphad - Jdot J^-1 alpha))."""
    p = starts("blf_controller")
    gravity = np.array([1.3, -2.1])
    arm = PlanarArm(vec(p, "model_l", 2), vec(p, "theta0", 8), gravity)
    model = pin.buildModelFromUrdf(str(urdf_path("exo_arm")))
    model.gravity.linear = np.array([*gravity, 0.0])
    data = model.createData()
    frame = model.getFrameId("cuff", pin.BODY)
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(200):
        q, qd, a = rng.uniform(-3, 3, 2), rng.normal(0, 2, 2), rng.normal(0, 2, 2)
        ref = pin.rnea(model, data, q, qd, a)
        worst = max(worst, np.max(np.abs(arm.joint_dynamics(q, qd, qd, a) - ref)) / np.max(np.abs(ref)))
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        np.testing.assert_allclose(arm.fk(q), data.oMf[frame].translation[:2], atol=1e-15)
        if abs(np.sin(q[1])) < 0.2:
            continue
        J, Jd = arm.jacobian(q), arm.jdot(q, qd)
        alpha, alphad = rng.normal(0, 0.2, 2), rng.normal(0, 1, 2)
        qrd = np.linalg.solve(J, alpha)
        qrdd = np.linalg.solve(J, alphad - Jd @ qrd)
        th = rng.normal(0, 1, 8)
        np.testing.assert_allclose(arm.joint_regressor(q, qd, qrd, qrdd) @ th, arm.joint_dynamics(q, qd, qrd, qrdd, th),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(arm.task_regressor_literal(q, qd, alpha, alphad),
                                   arm.task_regressor(q, qd, alpha, alphad), rtol=1e-9, atol=1e-12)
    print(f"reference planar dynamics against pinocchio: worst relative error {worst:.1e}")
    assert worst < 1e-13  # measured 2.9e-15


# ------------------------------------------------------------------ region BLF, paper A (16)-(29)
def random_ctrl_inputs(rng, arm, radius, z_scale, qd_scale=1.0):
    q = np.array([rng.uniform(-1.0, 1.5), rng.uniform(0.4, 2.4)])
    d = rng.normal(size=2)
    z = d / np.linalg.norm(d) * rng.uniform(*radius) * z_scale
    return (q, rng.normal(0, qd_scale, 2), rng.normal(0, 8, 2), arm.fk(q) - z, rng.normal(0, 0.3, 2),
            rng.normal(0, 2, 2))


def test_region_blf_is_paper_a_eqs_16_to_29():
    """Random model parameters, gravity, gains and states; |z| spread over the human
    region, the robot region and beyond the barrier; theta^ adapting under (24). The
    torque limit is raised so that the law, not the clamp, is compared (the clamp has
    its own test below)."""
    rng = np.random.default_rng(20)
    p = starts("blf_controller")
    theta0 = vec(p, "theta0", 8) * rng.uniform(0.5, 1.5, 8) + rng.normal(0, 0.05, 8)
    changed = {"gamma": 0.5, "gravity[1]": 0.7, "gravity[2]": -1.1, "K_s[1]": 50.0, "K_s[2]": 75.0, "beta": 0.3,
               "model_l[1]": 0.31, "model_l[2]": 0.29, "tau_max[1]": 1e4, "tau_max[2]": 1e4,
               **{f"theta0[{i + 1}]": v for i, v in enumerate(theta0)}}
    p.update(changed)
    fmu = instance("blf_controller", changed)
    ref = RegionBLF(p)
    out = ["tau[1]", "tau[2]", "z[1]", "z[2]", "P", "V1", "region", "barrier_margin", "saturated", "violation"] + \
        [f"theta_hat[{i}]" for i in range(1, 9)]
    in_h, out_h = fmu.resolve(CTRL_IN), fmu.resolve(out)
    worst, seen = Worst(), {"human region": 0, "robot region": 0, "violation": 0}
    for k in range(600):
        band = [(0.0, 1.0), (1.0, 2.0), (2.0, 2.4)][k % 3]  # in units of r = 0.04 m: inside, robot, past r_safe
        u = random_ctrl_inputs(rng, ref.arm, band, ref.r)
        fmu.set_inputs(in_h, np.concatenate(u))
        y = fmu.get_outputs(out_h)
        o = ref.law(*u)
        seen["human region"] += o["region"] == 0.0
        seen["robot region"] += o["region"] == 1.0 and not o["violation"]
        seen["violation"] += o["violation"] == 1.0
        worst.add("tau", y[0:2], o["tau"])
        worst.add("z", y[2:4], o["z"])
        worst.add("barrier_margin", y[7], o["barrier_margin"])
        worst.add("theta_hat", y[10:18], ref.theta)
        assert (y[6], y[8], y[9]) == (o["region"], o["saturated"], o["violation"]), k
        if not o["violation"]:  # past the barrier V1 is floored (a documented choice, tested below)
            worst.add("P", y[4], o["P"])
            worst.add("V1", y[5], o["V1"])
        fmu.step(k * STEP, STEP)
        ref.step(u, STEP)
    fmu.terminate()
    print("cases:", seen)
    assert min(seen.values()) >= 30, f"the random cases must reach every branch of the law: {seen}"
    assert np.max(np.abs(ref.theta - theta0)) > 1e-3  # (24) moved theta^
    worst.check("region BLF vs paper A")


def test_region_blf_choices_the_paper_does_not_make():
    """Each documented choice on its own: (a) k_d puts the barrier at r_safe (V1 grows
    without bound as |z| -> r_safe); (b) past it V1 stays finite, violation reads 1 and the
    force is -restore_force z/|z| - K_s zdot; (c) near a singular Jacobian J^-1 is taken
    as if |det J| were 1e-6, keeping det's sign; (d) the torque is clamped to tau_max."""
    p = starts("blf_controller")
    # in-plane gravity: the only term of the law that is odd in J^-1 (see (c))
    changed = {"tau_max[1]": 1e9, "tau_max[2]": 1e9, "gamma": 0.0, "gravity[1]": 0.7, "gravity[2]": -1.1}
    p.update(changed)
    fmu = instance("blf_controller", changed)
    ref = RegionBLF(p)
    in_h = fmu.resolve(CTRL_IN)
    get = lambda names: fmu.get(names)  # noqa: E731
    q = np.array([0.5, 1.2])
    x = ref.arm.fk(q)
    # (a), (b)
    V1 = []
    for frac in (0.9, 0.99, 0.999, 0.9999, 1.0, 1.5):
        z = np.array([0.6, 0.8]) * frac * ref.r_safe
        u = (q, np.array([0.3, -0.2]), np.zeros(2), x - z, np.zeros(2), np.zeros(2))
        fmu.set_inputs(in_h, np.concatenate(u))
        V1.append(get(["V1"])[0])
        if frac < 1.0:
            assert V1[-1] == pytest.approx(ref.law(*u)["V1"], rel=1e-9)
        if frac >= 1.0:
            assert get(["violation"])[0] == 1.0
            J = ref.arm.jacobian(q)
            force = -ref.restore * z / np.linalg.norm(z) - ref.K_s * (J @ u[1])
            np.testing.assert_allclose(get(["tau[1]", "tau[2]"]), J.T @ force, rtol=1e-12)
    # V1 = -1/2 ln(1 - (P/k_d)^2) grows by about ln(10)/2 per decade closer to r_safe
    assert np.all(np.diff(V1[:4]) > 0.7) and V1[3] > 3.0 and np.all(np.isfinite(V1)) and V1[4] >= V1[3]
    # (c): the stretched arm, q2 -> 0 from either side
    for q2 in (1e-9, -1e-9):
        qs = np.array([0.3, q2])
        u = (qs, np.array([0.1, 0.2]), np.zeros(2), ref.arm.fk(qs) - np.array([0.05, 0.02]), np.array([0.01, 0.0]),
             np.zeros(2))
        fmu.set_inputs(in_h, np.concatenate(u))
        tau = get(["tau[1]", "tau[2]"])
        J = ref.arm.jacobian(qs)
        det = np.linalg.det(J)
        floored = np.array([[J[1, 1], -J[0, 1]], [-J[1, 0], J[0, 0]]]) / np.copysign(1e-6, det)
        assert abs(det) < 1e-6 and np.all(np.isfinite(tau))
        with_floor = floored_law(ref, u, floored)
        # J^-1's entries are about 1e5 times the usual, and tau = J^T f cancels them: rounding
        # is amplified (measured 1.6e-6); a floor that lost det's sign is off by far more
        np.testing.assert_allclose(tau, with_floor, rtol=1e-5)
        if det < 0:  # M qdd_r + C qd_r is even in J^-1, G is odd: a floor that loses the sign shows
            lost_sign = floored_law(ref, u, -floored)
            assert np.max(np.abs(lost_sign - with_floor)) > 0.01 * np.max(np.abs(with_floor))
    fmu.terminate()
    # (d)
    fmu = instance("blf_controller", {})
    ref = RegionBLF(starts("blf_controller"))
    u = (q, np.array([6.0, -6.0]), np.zeros(2), x - np.array([0.05, 0.03]), np.zeros(2), np.zeros(2))
    fmu.set_inputs(fmu.resolve(CTRL_IN), np.concatenate(u))
    o = ref.law(*u)
    assert o["saturated"] == 1.0 and fmu.get(["saturated"])[0] == 1.0
    np.testing.assert_array_equal(fmu.get(["tau[1]", "tau[2]"]), o["tau"])
    assert np.any(np.abs(o["tau"]) == ref.tau_max)
    fmu.terminate()


def floored_law(ref: RegionBLF, u, Jinv):
    """The region-BLF torque with a given J^-1 (the documented singular floor)."""
    q, qd, fs, xr, xdr, xddr = u
    arm = ref.arm
    J, Jd = arm.jacobian(q), arm.jdot(q, qd)
    z, zd = arm.fk(q) - xr, J @ qd - xdr
    f, P, dP, d2P = ref.potential(z)
    alpha, alphad = xdr - ref.beta * dP, xddr - ref.beta * d2P @ zd
    qrd = Jinv @ alpha
    qrdd = Jinv @ (alphad - Jd @ qrd)
    Y = Jinv.T @ arm.joint_regressor(q, qd, qrd, qrdd)
    g = -P * dP / (ref.k_d ** 2 - P ** 2)
    force = g - ref.K_s * (J @ qd - alpha) + Y @ ref.theta - (0.0 if f <= 0 else 1.0) * fs
    return J.T @ force


# ------------------------------------------------------------------ tan-BLF, paper B (23)-(29)
TAN_CASES = {"model eigenvalues": {}, "paper B's constants": {"lambda_max": 3.5336, "lambda_min": 0.08}}


@pytest.mark.parametrize("case", sorted(TAN_CASES))
def test_tan_blf_is_paper_b_eqs_23_to_29(case):
    """Started at a random time (sigma_i, omega_i of Definition 5.1 depend on t), random
    model parameters and states with |e1| spread up to and past epsilon, c^ adapting."""
    extra = TAN_CASES[case]
    p = starts("blf_controller")
    if any(k not in p for k in extra):
        pytest.skip(f"this build of blf_controller has no {', '.join(extra)} parameters")
    rng = np.random.default_rng(30 + len(extra))
    theta0 = vec(p, "theta0", 8) * rng.uniform(0.7, 1.3, 8)
    changed = {"mode": 3, "Gamma[1]": 0.4, "Gamma[3]": 0.05, "K1[1]": 20.0, "K2[2]": 5.0, "sigma_a": 1.5,
               **extra, **{f"theta0[{i + 1}]": v for i, v in enumerate(theta0)}}
    p.update(changed)
    t0 = 0.37
    fmu = instance("blf_controller", changed, start_time=t0)
    ref = TanBLF(p)
    out = ["tau[1]", "tau[2]", "z[1]", "z[2]", "V1", "region", "barrier_margin", "saturated", "violation"] + \
        [f"c_hat[{i}]" for i in range(1, 5)]
    in_h, out_h = fmu.resolve(CTRL_IN), fmu.resolve(out)
    worst, seen = Worst(), {"inside": 0, "violation": 0, "saturated": 0}
    for k in range(500):
        t = t0 + k * STEP
        q = np.array([rng.uniform(-1.0, 1.5), rng.uniform(0.4, 2.4)])
        d = rng.normal(size=2)
        e1 = d / np.linalg.norm(d) * ref.eps * (rng.uniform(0, 0.9) if k % 10 else rng.uniform(1.0, 1.3))
        xdr = rng.normal(0, 0.2, 2)
        c = np.cos(np.pi * (e1 @ e1) / (2 * ref.eps ** 2)) ** 2
        vartheta1 = np.linalg.solve(ref.arm.jacobian(q), -c * ref.K1 * e1 + xdr)  # (23): e2 = qd - vartheta1
        qd = vartheta1 + rng.normal(0, 0.25, 2)
        u = (q, qd, rng.normal(0, 8, 2), ref.arm.fk(q) - e1, xdr, rng.normal(0, 1, 2))
        fmu.set_inputs(in_h, np.concatenate(u))
        y = fmu.get_outputs(out_h)
        o = ref.law(*u, t)
        seen["inside"] += o["violation"] == 0.0
        seen["violation"] += o["violation"] == 1.0
        seen["saturated"] += o["saturated"] == 1.0
        assert (y[5], y[7], y[8]) == (1.0, o["saturated"], o["violation"]), k
        worst.add("tau", y[0:2], o["tau"])
        worst.add("z", y[2:4], o["z"])
        worst.add("barrier_margin", y[6], o["barrier_margin"])
        worst.add("c_hat", y[9:13], ref.c_hat)
        if not o["violation"]:
            worst.add("V1", y[4], o["V1"])
        fmu.step(t, STEP)
        ref.step(u, t, STEP)
    fmu.terminate()
    print("cases:", seen, "c_hat", ref.c_hat)
    assert seen["inside"] >= 300 and seen["violation"] >= 30 and 10 <= seen["saturated"] <= 100, seen
    assert np.all(ref.c_hat > 0.0)  # the c^ law ran
    worst.check(f"tan-BLF ({case}) vs paper B")


# ------------------------------------------------------------------ goal integration, paper A (7)-(9)
def master_motion(rng, steps, x0):
    """A random, smooth master hand and sensor (arbitrary inputs: the law is checked, not a limb)."""
    x, xd = np.array(x0, float), np.zeros(2)
    for k in range(steps):
        xd = 0.98 * xd + rng.normal(0, 0.02, 2)
        x = x + STEP * xd
        yield k * STEP, x.copy(), xd.copy(), 3 * np.sin(np.array([1.3, 2.1]) * k * STEP) + rng.normal(0, 0.5, 2)


def test_goal_integration_is_paper_a_eq_8():
    rng = np.random.default_rng(40)
    p = starts("intention_estimator")
    changed = {"K_e[1]": 210.0, "K_e[2]": 350.0, "B_e[1]": 30.0, "B_e[2]": 61.0, "accel_filter_time": 0.015}
    p.update(changed)
    x0, xd0, f0 = np.array([0.15, 0.4]), np.array([0.01, -0.02]), np.array([1.0, -2.0])
    fmu = instance("intention_estimator", changed,
                   inputs=dict(zip(EST_IN, np.concatenate([x0, xd0, f0]))))
    ref = GoalIntegration(p, x0, xd0, f0)
    names = ["t_hat", "td_hat", "tdd_hat", "K_hat", "B_hat", "Xi_hat", "f_hat"]
    in_h, out_h = fmu.resolve(EST_IN), fmu.resolve([f"{n}[{i}]" for n in names for i in (1, 2)])
    worst = Worst()
    for t, x, xd, fs in master_motion(rng, 2000, x0):
        fmu.set_inputs(in_h, np.concatenate([x, xd, fs]))
        y = fmu.get_outputs(out_h).reshape(-1, 2)
        o = ref.outputs(x, xd, fs)
        for n, row in zip(names, y):
            worst.add(n, row, o[n])
        fmu.step(t, STEP)
        ref.step(x, xd, fs, STEP)
    fmu.terminate()
    assert np.max(np.abs(ref.t_hat - x)) > 5e-3  # the estimate left the hand
    worst.check("goal integration vs paper A")


# ------------------------------------------------------------------ adaptive impedance, paper B (12)-(19)
@pytest.mark.parametrize("gains", ["paper B's", "scaled, hitting the projection"])
def test_adaptive_impedance_is_paper_b_eqs_12_to_19(gains):
    rng = np.random.default_rng(50)
    p = starts("intention_estimator")
    changed = {"mode": 1, "fd_a[1]": 0.3, "fd_a[2]": -0.2, "fd_b[2]": 0.05, "K_e[1]": 200.0, "B_e[2]": 30.0}
    if gains != "paper B's":
        changed.update({"gamma_K": 4000.0, "gamma_B": 3000.0, "gamma_e": 5.0, "alpha": 20.0, "K_max": 600.0,
                        "B_min": 20.0})
    p.update(changed)
    x0 = np.array([0.15, 0.4])
    fmu = instance("intention_estimator", changed, inputs=dict(zip(EST_IN, [*x0, 0.0, 0.0, 1.0, -2.0])))
    ref = AdaptiveImpedance(p, x0)  # XR0_IS_X0
    names = ["t_hat", "td_hat", "K_hat", "B_hat", "Xi_hat", "f_hat"]
    in_h, out_h = fmu.resolve(EST_IN), fmu.resolve([f"{n}[{i}]" for n in names for i in (1, 2)])
    worst, at_bound = Worst(), 0
    for t, x, xd, fs in master_motion(rng, 3000, x0):
        fmu.set_inputs(in_h, np.concatenate([x, xd, fs]))
        y = fmu.get_outputs(out_h).reshape(-1, 2)
        o = ref.outputs(x, xd, fs, t)
        for n, row in zip(names, y):
            worst.add(n, row, o[n])
        fmu.step(t, STEP)
        ref.step(x, xd, fs, STEP)
        at_bound += int(np.any(ref.K == ref.K_lim[1]) or np.any(ref.B == ref.B_lim[0]))
    fmu.terminate()
    print(f"{gains}: K^ {ref.K}, B^ {ref.B}, Xi^ {ref.Xi}, steps at a projection bound {at_bound}")
    assert np.all(np.abs(ref.Xi) > 0)
    if gains != "paper B's":
        assert at_bound > 100  # the projection onto [K_min, K_max], [B_min, B_max] was exercised
    worst.check(f"adaptive impedance ({gains}) vs paper B")
