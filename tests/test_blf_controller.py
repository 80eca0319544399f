"""The blf_controller FMU: its regressor against pinocchio, every mode against an
independent Python implementation, the region behaviour, and the barrier in closed
loop with the exo_arm FMU."""
import math

import numpy as np
import pinocchio as pin
import pytest

from conftest import fmu_path, urdf_chain, urdf_path, vector_params
from orchestrator.cosim import FmuComponent

STEP = 1e-3
IN = ["q[1]", "q[2]", "qd[1]", "qd[2]", "f_sensor[1]", "f_sensor[2]", "x_ref[1]", "x_ref[2]", "xd_ref[1]",
      "xd_ref[2]", "xdd_ref[1]", "xdd_ref[2]"]
OUT = ["tau[1]", "tau[2]", "z[1]", "z[2]", "P", "V1", "region", "barrier_margin", "saturated", "violation"] + \
      [f"theta_hat[{j}]" for j in range(1, 9)] + [f"c_hat[{j}]" for j in range(1, 5)]


def true_theta():
    """The planar base parameters of the 2-DOF URDF, computed here from its links."""
    joints, links, _ = urdf_chain.read_chain(urdf_path("exo_arm"))
    l1 = joints[1].origin_xyz[0]
    (m1, c1, i1), (m2, c2, i2) = [(l.mass, l.com, l.inertia) for l in links]
    izz1, izz2 = i1[5] + m1 * (c1[0] ** 2 + c1[1] ** 2), i2[5] + m2 * (c2[0] ** 2 + c2[1] ** 2)
    return np.array([izz1 + izz2 + m2 * l1 ** 2, m2 * l1 * c2[0], m2 * l1 * c2[1], izz2, m1 * c1[0] + m2 * l1,
                     m1 * c1[1], m2 * c2[0], m2 * c2[1]])


def controller(**params):
    fmu = FmuComponent(fmu_path("blf_controller"), "ctrl")
    fmu.set_parameters(vector_params(params))
    fmu.initialize(0.0)
    return fmu


def test_regressor_with_the_true_parameters_is_pinocchios_dynamics():
    """Inside the human region with K_s = 0, f = Y_d theta^ and tau = J^T Y_d theta^ =
    M qdd_r + C(q, qd) qd_r + G with qd_r = J^-1 xd_r, qdd_r = J^-1 (xdd_r - Jdot qd_r)."""
    model = pin.buildModelFromUrdf(str(urdf_path("exo_arm")))
    data = model.createData()
    frame = model.getFrameId("cuff", pin.BODY)
    rng = np.random.default_rng(44)
    gravity = np.array([1.7, -2.3])
    model.gravity.linear = np.array([gravity[0], gravity[1], 0.0])
    fmu = controller(K_s=[0.0, 0.0], gamma=0.0, **{"tau_max[1]": 1e9, "tau_max[2]": 1e9, "gravity[1]": gravity[0],
                                                      "gravity[2]": gravity[1]})
    np.testing.assert_allclose(fmu.get([f"theta_hat[{j}]" for j in range(1, 9)]), true_theta(), rtol=1e-15)
    in_h, tau_h = fmu.resolve(IN), fmu.resolve(["tau[1]", "tau[2]", "region"])
    worst = 0.0
    for _ in range(1000):
        q = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(0.3, 2.8)])
        qd = rng.normal(0, 1.5, 2)
        xd_r, xdd_r = rng.normal(0, 0.5, 2), rng.normal(0, 2.0, 2)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        x = data.oMf[frame].translation[:2]
        J = pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED)[:2]
        pin.computeJointJacobiansTimeVariation(model, data, q, qd)
        Jdot = pin.getFrameJacobianTimeVariation(model, data, frame, pin.LOCAL_WORLD_ALIGNED)[:2]
        qd_r = np.linalg.solve(J, xd_r)
        qdd_r = np.linalg.solve(J, xdd_r - Jdot @ qd_r)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(model, data, q, qd)
        G = pin.computeGeneralizedGravity(model, data, q)
        expected = M @ qdd_r + C @ qd_r + G
        x_ref = x + rng.uniform(-0.02, 0.02, 2)  # inside the 4 cm human region
        fmu.set_inputs(in_h, np.concatenate([q, qd, [0.0, 0.0], x_ref, xd_r, xdd_r]))
        tau, region = fmu.get_outputs(tau_h)[:2], fmu.get_outputs(tau_h)[2]
        assert region == 0.0
        worst = max(worst, np.max(np.abs(tau - expected)) / max(np.max(np.abs(expected)), 1e-12))
    fmu.terminate()
    print(f"regressor against pinocchio: worst relative error {worst:.2e}")
    assert worst < 1e-12  # rounding: measured 3.2e-14 (a wrong term is off by 1e-3 or more)


class Reference:
    """Paper A eqs. (16)-(28), the impedance and PD baselines, written out on their own."""

    def __init__(self, p):
        self.p = p
        self.theta = np.array(p["theta0"], float)
        self.c_hat = np.zeros(4)
        self.kd = p["K_i"] * (p["r_safe"] ** 2 - p["r"] ** 2) ** p["N"]

    def regressor(self, q, qd, qdr, qddr):
        g = self.p["gravity"]
        c2, s2, s1, c1 = math.cos(q[1]), math.sin(q[1]), math.sin(q[0]), math.cos(q[0])
        s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
        # M = [[t1 + 2(t2 c2 - t3 s2), t4 + t2 c2 - t3 s2], [., t4]], C from its Christoffel symbols
        h2, h3 = -s2, -c2  # d/dq2 of (t2 c2 - t3 s2), per parameter
        Y = np.zeros((2, 8))
        Y[0, 0] = qddr[0]
        Y[0, 1] = 2 * c2 * qddr[0] + c2 * qddr[1] + h2 * qd[1] * qdr[0] + h2 * (qd[0] + qd[1]) * qdr[1]
        Y[0, 2] = -2 * s2 * qddr[0] - s2 * qddr[1] + h3 * qd[1] * qdr[0] + h3 * (qd[0] + qd[1]) * qdr[1]
        Y[0, 3] = qddr[1]
        Y[1, 1] = c2 * qddr[0] - h2 * qd[0] * qdr[0]
        Y[1, 2] = -s2 * qddr[0] - h3 * qd[0] * qdr[0]
        Y[1, 3] = qddr[0] + qddr[1]
        Y[:, 4:] = [[g[0] * s1 - g[1] * c1, g[0] * c1 + g[1] * s1, g[0] * s12 - g[1] * c12, g[0] * c12 + g[1] * s12],
                    [0.0, 0.0, g[0] * s12 - g[1] * c12, g[0] * c12 + g[1] * s12]]
        return Y

    def tan_blf(self, q, qd, x, J, Jdot, z, zd, xdr, xddr, t):
        """Paper B eqs. (23)-(29) for a square arm; returns tau, V1, margin, violation, c^'."""
        p = self.p
        eps, rho = p["epsilon"], p["rho"]
        s = z @ z / (2 * eps**2)
        c = math.cos(math.pi * s) ** 2
        sdot = z @ zd / eps**2
        cdot = -math.pi * math.sin(2 * math.pi * s) * sdot
        K1 = np.array(p["K1"])
        w, wdot = -c * K1 * z + xdr, -cdot * K1 * z - c * K1 * zd + xddr
        th = np.linalg.solve(J, w)  # eq. (23) with J^+ = J^-1
        thd = np.linalg.solve(J, wdot - Jdot @ th)
        e2 = qd - th
        t1, t2, t3, t4 = self.theta[:4]
        c2, s2 = math.cos(q[1]), math.sin(q[1])
        H = np.array([[t1 + 2 * (t2 * c2 - t3 * s2), t4 + t2 * c2 - t3 * s2], [t4 + t2 * c2 - t3 * s2, t4]])
        lo, hi = np.linalg.eigvalsh(H)
        b1 = math.cos(math.pi * hi * (e2 @ e2) / (2 * rho**2)) ** 2
        b2 = math.cos(math.pi * lo * (e2 @ e2) / (2 * rho**2)) ** 2
        violation = s >= 0.5 or hi * (e2 @ e2) >= rho**2 or b1 < 1e-12
        V1 = eps**2 / math.pi * math.tan(math.pi * min(s, 0.5 - 1e-12))
        margin = eps - np.linalg.norm(z)
        if violation:
            f = -p["restore_force"] * z / max(np.linalg.norm(z), 1e-12) - np.array(p["K_s"]) * zd
            return J.T @ f, V1, margin, True, np.zeros(4)
        omega, sigma = p["omega_a"] / (t + 1) ** 2, p["sigma_a"] / (t + 1) ** 2
        phi = np.array([np.linalg.norm(thd), np.linalg.norm(qd) * np.linalg.norm(th), 1.0, 1.0])
        n2 = np.linalg.norm(e2)
        den = phi * n2 + b1 * omega
        Tb = -b2 / b1 * sum(abs(self.c_hat[i]) * phi[i] ** 2 * e2 / den[i] for i in range(4))  # eq. (29)
        Ta = -b1 * J.T @ z / c - b2 * np.array(p["K2"]) * e2  # eq. (28)
        c_rate = -np.array(p["Gamma"]) * (sigma * self.c_hat - phi**2 * (e2 @ e2) / (b1 * den))
        return Ta + Tb, V1, margin, False, c_rate

    def compute(self, u, t=0.0):
        p = self.p
        q, qd, fe, xr, xdr, xddr = u[0:2], u[2:4], u[4:6], u[6:8], u[8:10], u[10:12]
        l1, l2 = p["model_l"]
        x = np.array([l1 * math.cos(q[0]) + l2 * math.cos(q[0] + q[1]), l1 * math.sin(q[0]) + l2 * math.sin(q[0] + q[1])])
        J = np.array([[-l1 * math.sin(q[0]) - l2 * math.sin(q[0] + q[1]), -l2 * math.sin(q[0] + q[1])],
                      [l1 * math.cos(q[0]) + l2 * math.cos(q[0] + q[1]), l2 * math.cos(q[0] + q[1])]])
        w = qd[0] + qd[1]
        Jdot = np.array([[-l1 * math.cos(q[0]) * qd[0] - l2 * math.cos(q[0] + q[1]) * w, -l2 * math.cos(q[0] + q[1]) * w],
                         [-l1 * math.sin(q[0]) * qd[0] - l2 * math.sin(q[0] + q[1]) * w, -l2 * math.sin(q[0] + q[1]) * w]])
        xd = J @ qd
        z, zd = x - xr, xd - xdr
        if p["mode"] == 3:
            tau, V1, margin, violation, c_rate = self.tan_blf(q, qd, x, J, Jdot, z, zd, xdr, xddr, t)
            saturated = np.any(np.abs(tau) > p["tau_max"])
            tau = np.clip(tau, -np.array(p["tau_max"]), p["tau_max"])
            out = np.concatenate([tau, z, [0.0, V1, 1.0, margin, float(saturated), float(violation)], self.theta,
                                  self.c_hat])
            return out, dict(c_rate=c_rate), violation
        f = z @ z - p["r"] ** 2
        N, Ki = p["N"], p["K_i"]
        region = f > 0
        P = Ki * f**N if region else 0.0
        dP = Ki * N * f ** (N - 1) * 2 * z if region else np.zeros(2)
        d2P = (Ki * N * ((N - 1) * f ** (N - 2) * 4 * np.outer(z, z) + 2 * f ** (N - 1) * np.eye(2))
               if region else np.zeros((2, 2)))
        violation = np.linalg.norm(z) >= p["r_safe"]
        V1 = 0.5 * math.log(self.kd**2 / max(self.kd**2 - P**2, 1e-30 * self.kd**2))
        if p["mode"] == 1:  # target impedance M_d zdd + B_d zd + K_d z = f_e by computed torque
            alpha = xd
            alphad = xddr + (fe - np.array(p["B_d"]) * zd - np.array(p["K_d"]) * z) / np.array(p["M_d"])
        else:
            beta = p["beta"] if p["mode"] == 0 else 0.0
            alpha, alphad = xdr - beta * dP, xddr - beta * d2P @ zd
        v = xd - alpha
        g = np.zeros(2) if violation else -P * dP / (self.kd**2 - P**2)
        qdr = np.linalg.solve(J, alpha)
        qddr = np.linalg.solve(J, alphad - Jdot @ qdr)
        Yd = np.linalg.solve(J.T, self.regressor(q, qd, qdr, qddr))
        if p["mode"] == 0:
            if violation:
                fc = -p["restore_force"] * z / np.linalg.norm(z) - np.array(p["K_s"]) * zd
            else:
                fc = g - np.array(p["K_s"]) * v + Yd @ self.theta - (1.0 if region else 0.0) * fe  # eq. (28)
        elif p["mode"] == 1:
            fc = Yd @ self.theta - fe
        else:
            fc = -np.array(p["K_p"]) * z - np.array(p["K_v"]) * zd
        tau = J.T @ fc
        saturated = np.any(np.abs(tau) > p["tau_max"])
        tau = np.clip(tau, -np.array(p["tau_max"]), p["tau_max"])
        out = np.concatenate([tau, z, [P, V1, float(region), p["r_safe"] - np.linalg.norm(z), float(saturated),
                                       float(violation)], self.theta, self.c_hat])
        return out, dict(Yd=Yd, v=v), violation

    def step(self, u, t, h):
        _, rates, violation = self.compute(u, t)
        if violation:
            return
        if self.p["mode"] == 3:
            self.c_hat = self.c_hat + h * rates["c_rate"]
        elif self.p["mode"] == 0 and self.p["gamma"] != 0:
            Yd, v = rates["Yd"], rates["v"]
            self.theta = self.theta - self.p["gamma"] * h * Yd.T @ v  # eq. (24)


BASE = dict(mode=0, model_l=[0.32, 0.28], gravity=[0.0, 0.0], r=0.04, r_safe=0.08, K_i=1e8, N=4, beta=0.25,
            gamma=0.001, K_s=[60.0, 60.0], tau_max=[30.0, 20.0], restore_force=30.0, B_d=[7.0, 6.0],
            K_d=[0.1, 0.1], K_p=[400.0, 400.0], K_v=[40.0, 40.0], K1=[27.45, 25.8], K2=[8.01, 6.4], epsilon=0.03,
            rho=2.0, Gamma=[0.15] * 4, sigma_a=2.0, omega_a=5.0, M_d=[2.0, 2.0])


@pytest.mark.parametrize("mode", [0, 1, 2, 3])
def test_every_mode_matches_an_independent_implementation(mode):
    rng = np.random.default_rng(9 + mode)
    p = dict(BASE, mode=mode, theta0=list(true_theta() * rng.uniform(0.5, 1.5, 8)), gravity=[0.8, -1.1],
             gamma=5e-4)
    fmu, ref = controller(**vector_params(p)), Reference(p)
    in_h, out_h = fmu.resolve(IN), fmu.resolve(OUT)
    worst, kinds = 0.0, set()
    for k in range(600):
        q = np.array([rng.uniform(-1, 2), rng.uniform(0.4, 2.5)])
        l1, l2 = p["model_l"]
        x = np.array([l1 * math.cos(q[0]) + l2 * math.cos(q.sum()), l1 * math.sin(q[0]) + l2 * math.sin(q.sum())])
        radius = rng.choice([rng.uniform(0, 0.04), rng.uniform(0.04, 0.08), rng.uniform(0.08, 0.12)] if mode != 3
                            else [rng.uniform(0, 0.03), rng.uniform(0, 0.03), rng.uniform(0.03, 0.05)])
        angle = rng.uniform(0, 2 * np.pi)
        u = np.concatenate([q, rng.normal(0, 1 if mode != 3 else 0.4, 2), rng.normal(0, 5, 2),
                            x - radius * np.array([math.cos(angle), math.sin(angle)]), rng.normal(0, 0.3, 2),
                            rng.normal(0, 1, 2)])
        fmu.set_inputs(in_h, u)
        mine, (theirs, *_) = fmu.get_outputs(out_h), ref.compute(u, k * STEP)
        kinds.add((theirs[6], theirs[9]))
        worst = max(worst, np.max(np.abs(mine - theirs) / np.maximum(np.abs(theirs), 1.0)))
        fmu.step(k * STEP, STEP)
        ref.step(u, k * STEP, STEP)
    fmu.terminate()
    print(f"mode {mode}: worst relative difference {worst:.2e}; (region, violation) seen {sorted(kinds)}")
    assert worst < 1e-12  # rounding: measured 2.3e-14, 6.1e-15, 5.2e-15, 5.8e-14 in modes 0-3
    expected = {(1.0, 0.0), (1.0, 1.0)} if mode == 3 else {(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)}
    assert expected <= kinds  # inside, robot region, beyond the barrier


def test_inside_the_human_region_the_robot_applies_no_force():
    """v = 0 (xd = xd_r) and theta^ = 0: f = 0 exactly and region reads 0."""
    fmu = controller(**vector_params({"theta0": [0.0] * 8}))
    q = np.array([0.5, 1.2])
    fmu.set_inputs(fmu.resolve(["q[1]", "q[2]"]), q)
    x = fmu.get(["z[1]", "z[2]"])  # x_ref = 0, so z = x
    fmu.set_inputs(fmu.resolve(["x_ref[1]", "x_ref[2]", "f_sensor[1]"]), [x[0] + 0.01, x[1] - 0.02, 7.0])
    assert fmu.get(["region"])[0] == 0.0
    assert np.all(fmu.get(["tau[1]", "tau[2]"]) == 0.0)
    fmu.terminate()


def test_outside_g_points_back_toward_the_region():
    fmu = controller(K_s=[0.0, 0.0], **vector_params({"theta0": [0.0] * 8}))
    q = np.array([0.5, 1.2])
    fmu.set_inputs(fmu.resolve(["q[1]", "q[2]"]), q)
    x = fmu.get(["z[1]", "z[2]"])
    l1, l2 = 0.32, 0.28
    J = np.array([[-l1 * math.sin(q[0]) - l2 * math.sin(q.sum()), -l2 * math.sin(q.sum())],
                  [l1 * math.cos(q[0]) + l2 * math.cos(q.sum()), l2 * math.cos(q.sum())]])
    for angle in np.linspace(0, 2 * np.pi, 12, endpoint=False):
        offset = 0.06 * np.array([math.cos(angle), math.sin(angle)])
        fmu.set_inputs(fmu.resolve(["x_ref[1]", "x_ref[2]"]), x - offset)  # z = +offset
        tau, z = fmu.get(["tau[1]", "tau[2]"]), fmu.get(["z[1]", "z[2]"])
        g = np.linalg.solve(J.T, tau)  # with K_s = 0, theta^ = 0 and no human force, f = g
        assert fmu.get(["region"])[0] == 1.0
        # g = -P dP/dz / (k_d^2 - P^2) is antiparallel to z: measured to 1.1e-16 in the cosine
        assert g @ z < 0 and abs(g @ z) / (np.linalg.norm(g) * np.linalg.norm(z)) > 1 - 1e-13
    fmu.terminate()


# ---------------------------------------------------------------- closed loop with the arm
def closed_loop(seed, seconds=4.0, disturbance=15.0, ctrl_params=None, target_params=None, arm_params=None):
    """exo_arm + blf_controller (mode 0) + target; the wearer's hand pushes with a
    bounded, smoothly varying random force |u_k| <= disturbance. Returns |z| over time."""
    rng = np.random.default_rng(seed)
    arm = FmuComponent(fmu_path("exo_arm"), "arm")
    arm.set_parameters(arm_params or {})
    arm.initialize(0.0)
    x0 = arm.get(["x[1]", "x[2]"])
    tgt = FmuComponent(fmu_path("target"), "target")
    tgt.set_parameters({"seed": seed, "centre[1]": x0[0], "centre[2]": x0[1], "amplitude": 0.04,
                        **(target_params or {})})
    tgt.initialize(0.0)
    ctl = controller(**(ctrl_params or {}))
    t_out = tgt.resolve(["t[1]", "t[2]", "td[1]", "td[2]", "tdd[1]", "tdd[2]"])
    a_out = arm.resolve(["q[1]", "q[2]", "qd[1]", "qd[2]", "f_sensor[1]", "f_sensor[2]"])
    c_in, c_out = ctl.resolve(IN), ctl.resolve(["tau[1]", "tau[2]", "z[1]", "z[2]", "violation"])
    a_tau, a_u = arm.resolve(["tau[1]", "tau[2]"]), arm.resolve(["u[1]", "u[2]"])
    phase, freq = rng.uniform(0, 2 * np.pi, 2), rng.uniform(0.3, 2.0, 2)
    norms = []
    for k in range(int(round(seconds / STEP))):
        t = k * STEP
        ref, y = tgt.get_outputs(t_out), arm.get_outputs(a_out)
        ctl.set_inputs(c_in, np.concatenate([y, ref]))
        out = ctl.get_outputs(c_out)
        assert out[4] == 0.0, f"seed {seed}: barrier violated at t = {t}"
        norms.append(np.linalg.norm(out[2:4]))
        arm.set_inputs(a_tau, out[:2])
        arm.set_inputs(a_u, disturbance / np.sqrt(2) * np.sin(2 * np.pi * freq * t + phase))
        for fmu in (tgt, ctl, arm):
            fmu.step(t, STEP)
    for fmu in (arm, tgt, ctl):
        fmu.terminate()
    return np.array(norms)


def test_barrier_holds_over_50_random_seeds_and_targets():
    """The barrier at r_safe = 80 mm holds, and the disturbance is large enough that this
    says something: with 45 N (tuned up from 15 N, which reached only 52 mm), the runs
    reached at most 73.7 mm, 4 of the 50 beyond 60 mm and every one beyond r_safe / 2."""
    peaks = []
    for seed in range(50):
        norms = closed_loop(seed, disturbance=45.0)
        peaks.append(norms.max())
        assert norms.max() < 0.08, f"seed {seed}: |z| reached {norms.max():.4f} m"
    peaks = np.array(peaks)
    print(f"largest |z| over 50 runs with a 45 N human disturbance: {1e3 * peaks.max():.1f} mm (barrier 80 mm); "
          f"{np.sum(peaks > 0.06)} runs beyond 60 mm, median {1e3 * np.median(peaks):.1f} mm")
    assert np.all(peaks > 0.04) and np.sum(peaks > 0.06) >= 3 and peaks.max() > 0.07


@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_robust_to_a_ten_percent_model_error(scale):
    """Link lengths and dynamic parameters 10 % off. The region BLF leads only outside
    the human region, so with a passive hand "tracking" means: the arm is brought back
    to the human region's edge (|z| <= r + 1 cm after 2 s) and never crosses the barrier.
    (With the exact model and no disturbance it stays inside: 11.7 mm RMS.)"""
    params = vector_params({"model_l": [0.32 * scale, 0.28 * scale], "theta0": list(true_theta() * scale)})
    norms = closed_loop(3, seconds=6.0, disturbance=5.0, ctrl_params=params)
    print(f"model scaled by {scale}: |z| after 2 s at most {1e3 * norms[2000:].max():.1f} mm, "
          f"overall at most {1e3 * norms.max():.1f} mm")
    assert norms.max() < 0.08 and norms[2000:].max() <= 0.04 + 0.01


def test_v2_decreases_outside_the_human_region_in_the_nominal_case():
    """Exact model (no friction, no adaptation, a negligible hand on a soft cuff), no
    human force, a still reference 6 cm away: V2 = V1 + v^T M_x v / 2 of eq. (25)
    decreases until the arm enters the human region."""
    arm_params = {"hand_mass": 1e-3, "cuff_stiffness": 1.0, "cuff_damping": 0.01, "joint[1].viscous": 0.0,
                  "joint[2].viscous": 0.0, "joint[1].coulomb": 0.0, "joint[2].coulomb": 0.0}
    arm = FmuComponent(fmu_path("exo_arm"), "arm")
    arm.set_parameters(arm_params)
    arm.initialize(0.0)
    x_ref = arm.get(["x[1]", "x[2]"]) + np.array([0.06, 0.0])
    ctl = controller(gamma=0.0, **{"x_ref[1]": x_ref[0], "x_ref[2]": x_ref[1]})
    model = pin.buildModelFromUrdf(str(urdf_path("exo_arm")))
    data, frame = model.createData(), model.getFrameId("cuff", pin.BODY)
    a_out, c_in = arm.resolve(["q[1]", "q[2]", "qd[1]", "qd[2]"]), ctl.resolve(["q[1]", "q[2]", "qd[1]", "qd[2]"])
    c_out, a_tau = ctl.resolve(["tau[1]", "tau[2]", "z[1]", "z[2]", "P", "V1", "region"]), arm.resolve(["tau[1]", "tau[2]"])
    V2 = []
    for k in range(3000):
        y = arm.get_outputs(a_out)
        ctl.set_inputs(c_in, y)
        out = ctl.get_outputs(c_out)
        if out[6] == 0.0:
            break  # inside the human region: the robot no longer leads
        q, qd, z = y[:2], y[2:], out[2:4]
        J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)[:2]
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        Mx = np.linalg.inv(J @ np.linalg.solve(M, J.T))
        f = z @ z - 0.04**2
        dP = 1e8 * 4 * f**3 * 2 * z
        v = J @ qd + 0.25 * dP  # v = xd - alpha, alpha = xd_r - beta dP/dz with xd_r = 0
        V2.append(out[5] + 0.5 * v @ Mx @ v)
        arm.set_inputs(a_tau, out[:2])
        arm.step(k * STEP, STEP)
        ctl.step(k * STEP, STEP)
    arm.terminate(), ctl.terminate()
    V2 = np.array(V2)
    print(f"V2 from {V2[0]:.4g} to {V2[-1]:.4g} over {len(V2)} steps; largest rise {np.max(np.diff(V2)):.2e}")
    assert len(V2) > 100 and V2[-1] < 1e-6 * V2[0]  # measured 3.5e-7 of V2(0) after 3 s
    assert np.all(np.diff(V2) <= 1e-9 * V2[0])


def test_tan_blf_keeps_paper_bs_constraint_in_closed_loop():
    """Paper B's law on the 2-DOF arm: starting with |e1(0)| < epsilon and |e2(0)| < rho,
    tracking a 3 cm circle with a 10 N human disturbance, |e1| stays below epsilon = 3 cm
    and comes past epsilon / 2: measured 17.3 mm (tuned up from 5 N, which reached 7.6 mm).
    With paper B's gains in SI units the barrier term acts only within about 0.3 mm of
    epsilon: 12 N reaches 29.9 mm, and 14 N crosses it (the torque saturates a sample
    before)."""
    arm = FmuComponent(fmu_path("exo_arm"), "arm")
    arm.initialize(0.0)
    x0 = arm.get(["x[1]", "x[2]"])
    tgt = FmuComponent(fmu_path("target"), "target")
    tgt.set_parameters({"kind": 1, "radius": 0.03, "frequency": 0.1, "centre[1]": x0[0] - 0.03, "centre[2]": x0[1]})
    tgt.initialize(0.0)
    ctl = controller(mode=3)
    t_out = tgt.resolve(["t[1]", "t[2]", "td[1]", "td[2]", "tdd[1]", "tdd[2]"])
    a_out = arm.resolve(["q[1]", "q[2]", "qd[1]", "qd[2]", "f_sensor[1]", "f_sensor[2]"])
    c_in, c_out = ctl.resolve(IN), ctl.resolve(["tau[1]", "tau[2]", "z[1]", "z[2]", "violation", "c_hat[3]"])
    norms = []
    for k in range(8000):
        t = k * STEP
        ctl.set_inputs(c_in, np.concatenate([arm.get_outputs(a_out), tgt.get_outputs(t_out)]))
        out = ctl.get_outputs(c_out)
        assert out[4] == 0.0, f"constraint left at t = {t}"
        norms.append(np.linalg.norm(out[2:4]))
        arm.set_inputs(arm.resolve(["tau[1]", "tau[2]"]), out[:2])
        arm.set_inputs(arm.resolve(["u[1]", "u[2]"]), 10.0 / np.sqrt(2) * np.sin(2 * np.pi * np.array([0.7, 1.3]) * t))
        for fmu in (tgt, ctl, arm):
            fmu.step(t, STEP)
    c3 = ctl.get(["c_hat[3]"])[0]
    for fmu in (arm, tgt, ctl):
        fmu.terminate()
    norms = np.array(norms)
    print(f"tan-BLF: max |e1| {1e3 * norms.max():.2f} mm, RMS after 2 s {1e3 * np.sqrt(np.mean(norms[2000:]**2)):.2f} mm,"
          f" c^_3 = {c3:.4f}")
    assert 0.015 < norms.max() < 0.03 and c3 > 0.0


def test_impedance_mode_renders_the_target_impedance():
    """With the exact model, the arm under impedance control answers a steady human push
    f_e like the target impedance: it settles at z = f_e / K_d (here K_d = 200 N/m)."""
    arm = FmuComponent(fmu_path("exo_arm"), "arm")
    arm.set_parameters({"joint[1].coulomb": 0.0, "joint[2].coulomb": 0.0, "joint[1].viscous": 0.0,
                        "joint[2].viscous": 0.0})
    arm.initialize(0.0)
    x0 = arm.get(["x[1]", "x[2]"])
    ctl = controller(mode=1, K_d=[200.0, 200.0], B_d=[60.0, 60.0], **{"x_ref[1]": x0[0], "x_ref[2]": x0[1]})
    push = np.array([3.0, -2.0])
    a_out = arm.resolve(["q[1]", "q[2]", "qd[1]", "qd[2]", "f_sensor[1]", "f_sensor[2]"])
    c_in = ctl.resolve(["q[1]", "q[2]", "qd[1]", "qd[2]", "f_sensor[1]", "f_sensor[2]"])
    for k in range(6000):
        ctl.set_inputs(c_in, arm.get_outputs(a_out))
        arm.set_inputs(arm.resolve(["tau[1]", "tau[2]"]), ctl.get(["tau[1]", "tau[2]"]))
        arm.set_inputs(arm.resolve(["u[1]", "u[2]"]), push)
        arm.step(k * STEP, STEP)
        ctl.step(k * STEP, STEP)
    z = ctl.get(["z[1]", "z[2]"])
    f_meas = arm.get(["f_sensor[1]", "f_sensor[2]"])
    arm.terminate(), ctl.terminate()
    # measured after 6 s: the sensor reads the push to 8.5e-11 N, and z = f_e / K_d to 4.2e-12 m; 3x
    np.testing.assert_allclose(f_meas, push, atol=2.6e-10)  # at rest the sensor reads the push
    np.testing.assert_allclose(z, push / 200.0, atol=1.3e-11)
