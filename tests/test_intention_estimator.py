"""The intention_estimator FMU: both modes against an independent Python implementation,
goal integration on synthetic data (convergence, the bias of mis-set impedances), the
sign convention shared with exo_arm and human_hand, and the adaptive mode's force
estimate on a synthetic limb."""
import math
import re

import numpy as np
import pytest

from conftest import fmu_path, vector_params
from orchestrator.cosim import ComponentError
from orchestrator.cosim import FmuComponent

STEP = 1e-3
IN = ["x[1]", "x[2]", "xd[1]", "xd[2]", "f_sensor[1]", "f_sensor[2]"]
OUT = ["t_hat[1]", "t_hat[2]", "td_hat[1]", "td_hat[2]", "tdd_hat[1]", "tdd_hat[2]", "K_hat[1]", "K_hat[2]",
       "B_hat[1]", "B_hat[2]", "Xi_hat[1]", "Xi_hat[2]", "f_hat[1]", "f_hat[2]"]


class ReferenceEstimator:
    """Paper A eq. (8) and paper B eqs. (12)-(19), per axis, written out on their own.
    F = -f_sensor (the papers' force displaces the limb from its goal)."""

    def __init__(self, p, x0):
        self.p = p
        self.th = np.array(x0, dtype=float)
        self.K, self.B, self.Xi = np.array(p["K_e"], float), np.array(p["B_e"], float), np.zeros(2)
        # the derivative filter starts at rest, at the inputs given before initialization
        self.lp = self._eval(self.th, np.zeros(2), np.zeros(2), 0.0)["td_hat"].copy()

    def _eval(self, x, xd, f, t):
        p = self.p
        F = -f
        if p["mode"] == 0:
            K, B = np.array(p["K_e"]), np.array(p["B_e"])
            td = xd + (K * (x - self.th) - F) / B  # eq. (8) solved for the rate
            return dict(t_hat=self.th.copy(), td_hat=td, e=np.zeros(2), q=np.zeros(2), K=K, B=B,
                        f_hat=-(B * (xd - td) + K * (x - self.th)))
        K, B, Xr = self.K, self.B, self.th
        q = (p["gamma_e"] + (p["gamma_K"] * x + p["gamma_B"] * xd) * Xr) / (K + B)  # eq. (14)
        den = 1 + B * q
        den = np.where(np.abs(den) < 1e-6, np.where(den < 0, -1e-6, 1e-6), den)
        e = (K * (x - Xr) + B * xd + self.Xi - F) / den  # eqs. (14) and (19) together
        rate = q * e
        Fd = np.array(p["fd_a"]) + np.array(p["fd_b"]) * t
        Kdot = -p["gamma_K"] * x * e
        return dict(t_hat=Xr + Fd / K, td_hat=rate + np.array(p["fd_b"]) / K - Fd * Kdot / K**2, e=e, q=q, K=K, B=B,
                    f_hat=-(K * (x - Xr) + B * (xd - rate) + self.Xi))

    def outputs(self, x, xd, f, t):
        a = self._eval(x, xd, f, t)
        T = self.p["accel_filter_time"]
        return np.concatenate([a["t_hat"], a["td_hat"], (a["td_hat"] - self.lp) / T, a["K"], a["B"], self.Xi,
                               a["f_hat"]])

    def step(self, x, xd, f, t, h):
        p = self.p
        a = self._eval(x, xd, f, t)
        if p["mode"] == 0:
            K, B = np.array(p["K_e"]), np.array(p["B_e"])
            rate, b = K / B, xd + (K * x + f) / B
            self.th = b / rate + (self.th - b / rate) * np.exp(-rate * h)
        else:
            e, xr_rate = a["e"], a["q"] * a["e"]
            B_new = np.clip(self.B - p["gamma_B"] * xd * e * h, p["B_min"], p["B_max"])  # eq. (12)
            K_new = np.clip(self.K - p["gamma_K"] * x * e * h, p["K_min"], p["K_max"])  # eq. (13)
            self.th = self.th + xr_rate * h
            self.Xi = self.Xi + p["alpha"] * e * np.sign(xd - xr_rate) * h  # eq. (15)
            self.B, self.K = B_new, K_new
        lp = math.exp(-h / p["accel_filter_time"])
        self.lp = a["td_hat"] + (self.lp - a["td_hat"]) * lp


DEFAULTS = dict(mode=0, K_e=[288.0, 288.0], B_e=[48.0, 48.0], accel_filter_time=0.02, gamma_K=0.1, gamma_B=0.1,
                gamma_e=0.01, alpha=0.01, K_min=10.0, K_max=5000.0, B_min=1.0, B_max=500.0, fd_a=[0.0, 0.0],
                fd_b=[0.0, 0.0])


def estimator(p, x0):
    fmu = FmuComponent(fmu_path("intention_estimator"), "estimator")
    fmu.set_parameters({**vector_params(p), "x[1]": x0[0], "x[2]": x0[1]})
    fmu.initialize(0.0)
    return fmu


@pytest.mark.parametrize("mode", [0, 1])
def test_fmu_matches_an_independent_implementation(mode):
    rng = np.random.default_rng(100 + mode)
    worst = 0.0
    for trial in range(5):
        p = dict(DEFAULTS, mode=mode, K_e=list(rng.uniform(100, 600, 2)), B_e=list(rng.uniform(10, 80, 2)),
                 gamma_K=rng.uniform(0, 50), gamma_B=rng.uniform(0, 50), gamma_e=rng.uniform(0, 1),
                 alpha=rng.uniform(0, 5), fd_a=list(rng.normal(0, 2, 2)), fd_b=list(rng.normal(0, 0.5, 2)))
        x0 = rng.uniform(0.1, 0.4, 2)
        fmu, ref = estimator(p, x0), ReferenceEstimator(p, x0)
        in_h, out_h = fmu.resolve(IN), fmu.resolve(OUT)
        x, xd = x0.copy(), np.zeros(2)
        for k in range(500):  # 500 random inputs and the states they lead to
            t = k * STEP
            xd = 0.9 * xd + rng.normal(0, 0.05, 2)
            x = x + xd * STEP
            f = rng.normal(0, 5, 2)
            fmu.set_inputs(in_h, np.concatenate([x, xd, f]))
            mine, theirs = fmu.get_outputs(out_h), ref.outputs(x, xd, f, t)
            worst = max(worst, np.max(np.abs(mine - theirs) / np.maximum(np.abs(theirs), 1.0)))
            fmu.step(t, STEP)
            ref.step(x, xd, f, t, STEP)
        fmu.terminate()
    print(f"mode {mode}: worst relative difference {worst:.2e}")
    assert worst <= 1e-12  # rounding: measured 2.4e-14 (mode 0) and 0 (mode 1)


def goal_integration_run(K_true, B_true, K_set, B_set, target, hand, seconds):
    """The hand is pulled toward a known target by a spring-damper of known K, B; the
    sensor reads that pull (the hand's force on the end effector)."""
    p = dict(DEFAULTS, K_e=[K_set] * 2, B_e=[B_set] * 2)
    x0 = hand(0.0)[0]
    fmu = estimator(p, x0)
    in_h, out_h = fmu.resolve(IN), fmu.resolve(["t_hat[1]", "t_hat[2]"])
    errors = []
    for k in range(int(round(seconds / STEP))):
        t = k * STEP
        (x, xd), (g, gd) = hand(t), target(t)
        f_sensor = K_true * (g - x) + B_true * (gd - xd)
        fmu.set_inputs(in_h, np.concatenate([x, xd, f_sensor]))
        fmu.step(t, STEP)
        errors.append(fmu.get_outputs(out_h) - target(t + STEP)[0])
    fmu.terminate()
    return np.array(errors)


def moving_target(t):
    w = 2 * np.pi * 0.2
    return (np.array([0.15 + 0.05 * np.sin(w * t), 0.4 + 0.05 * np.cos(w * t)]),
            np.array([0.05 * w * np.cos(w * t), -0.05 * w * np.sin(w * t)]))


def lagging_hand(t):
    g, gd = moving_target(t - 0.15)
    return g + 0.01, gd


def test_goal_integration_converges_to_the_true_target():
    err = goal_integration_run(288.0, 48.0, 288.0, 48.0, moving_target, lagging_hand, 6.0)
    # t^ - t obeys e' = -(K/B) e (time constant 0.17 s); what remains is the half-step
    # lag of held inputs, |td| h / 2 = 3e-5 m: measured 3.14e-5 m, bound 2.9x
    late = np.max(np.abs(err[2000:]))
    print(f"goal integration, matched impedance: max error after 2 s {late:.2e} m")
    assert late < 9e-5
    assert np.max(np.abs(err[:50])) > 3e-3  # it did have something to converge from (measured 9.1e-3 m)


def test_mis_set_impedance_gives_the_predicted_bias():
    """Static hand at x, target at g: the estimate settles at x + (K/K_set) (g - x),
    whatever B_set is, so the bias is (x - g)(1 - K/K_set)."""
    g, x = np.array([0.2, 0.35]), np.array([0.17, 0.37])
    for K_set, B_set in ((200.0, 30.0), (450.0, 80.0)):
        err = goal_integration_run(288.0, 48.0, K_set, B_set, lambda t: (g, np.zeros(2)),
                                   lambda t: (x, np.zeros(2)), 5.0)
        np.testing.assert_allclose(err[-1], (x - g) * (1 - 288.0 / K_set), atol=1e-13)  # rounding: 1.2e-14


def test_sign_convention_agrees_with_exo_arm_and_human_hand():
    """A wearer holds the arm's cuff toward a target 2 cm away while the arm is held
    still. Through the real FMUs, the estimator (K_e equal to the human's static
    stiffness) recovers the human's target, not its mirror image."""
    arm = FmuComponent(fmu_path("exo_arm"), "arm")
    arm.initialize(0.0)
    x0 = arm.get(["x[1]", "x[2]"])
    goal = x0 + np.array([0.02, -0.01])
    hum = FmuComponent(fmu_path("human_hand"), "human")
    hum.set_parameters({"t[1]": goal[0], "t[2]": goal[1], "x_hand[1]": x0[0], "x_hand[2]": x0[1]})
    hum.initialize(0.0)
    K_human = hum.get(["design_mass"])[0] * hum.get(["K_p"])[0] / hum.get(["K_a"])[0]  # static stiffness
    est = estimator(dict(DEFAULTS, K_e=[K_human] * 2), x0)
    q_h, qd_h = arm.resolve(["q[1]", "q[2]"]), arm.resolve(["qd[1]", "qd[2]"])
    q0 = arm.get_outputs(q_h)
    a_out = arm.resolve(["x_hand[1]", "x_hand[2]", "xd_hand[1]", "xd_hand[2]", "x[1]", "x[2]", "xd[1]", "xd[2]",
                         "f_sensor[1]", "f_sensor[2]"])
    h_in = hum.resolve(["x_hand[1]", "x_hand[2]", "xd_hand[1]", "xd_hand[2]"])
    for k in range(5000):
        t = k * STEP
        y = arm.get_outputs(a_out)
        hum.set_inputs(h_in, y[:4])
        est.set_inputs(est.resolve(IN), y[4:])
        arm.set_inputs(arm.resolve(["u[1]", "u[2]"]), hum.get(["u[1]", "u[2]"]))
        q, qd = arm.get_outputs(q_h), arm.get_outputs(qd_h)
        arm.set_inputs(arm.resolve(["tau[1]", "tau[2]"]), 2000.0 * (q0 - q) - 40.0 * qd)
        for fmu in (hum, arm, est):
            fmu.step(t, STEP)
    t_hat = est.get(["t_hat[1]", "t_hat[2]"])
    x_end, x_hand = arm.get(["x[1]", "x[2]"]), arm.get(["x_hand[1]", "x_hand[2]"])
    for fmu in (arm, hum, est):
        fmu.terminate()
    assert np.linalg.norm(x_end - x0) < 1e-3  # the arm was held
    # at rest f_sensor = K_human (goal - x_hand) and t^ = x + f_sensor / K_e: the estimate
    # is the human's goal, shifted by the cuff's stretch x - x_hand (about 1 mm here);
    # a flipped sign would put it 4 cm away, on the other side of the arm
    np.testing.assert_allclose(t_hat, goal + (x_end - x_hand), atol=1e-13)  # rounding: measured 3.7e-15 m
    assert np.linalg.norm(t_hat - goal) < 2e-3  # measured 1.17 mm, the cuff's stretch


@pytest.mark.parametrize("gains, bound", [
    # paper B's gains: in SI task-space units they adapt slowly (measured D 6.94 -> 2.41 N)
    (dict(gamma_K=0.1, gamma_B=0.1, gamma_e=0.01, alpha=0.01), 2.6),
    # gains scaled for metres and newtons (measured D 0.121 -> 0.036 N)
    (dict(gamma_K=2000.0, gamma_B=2000.0, gamma_e=5.0, alpha=20.0), 0.045),
])
def test_adaptive_mode_learns_the_limb_force(gains, bound):
    """Synthetic limb, paper B eq. (6): F_m = B_e (xd_m - xd_e) + K (x_m - x_e) + Xi, resting
    2 cm away from where the estimator starts, with a slowly varying stiffness term
    Xi = dK(t) (x_m - x_e). The mean force-estimation error D (paper B, Sec. VI) falls
    and ends below the stated bound."""
    K, B = 300.0, 25.0
    p = dict(DEFAULTS, mode=1, K_e=[150.0, 150.0], B_e=[10.0, 10.0], **gains)
    x_m = lambda t: np.array([0.2 + 0.03 * np.sin(2.1 * t), 0.35 + 0.03 * np.sin(1.3 * t + 1)])
    xd_m = lambda t: np.array([0.063 * np.cos(2.1 * t), 0.039 * np.cos(1.3 * t + 1)])
    x_e = lambda t: np.array([0.18 + 0.01 * np.sin(0.3 * t), 0.36])
    xd_e = lambda t: np.array([0.003 * np.cos(0.3 * t), 0.0])
    fmu = estimator(p, x_m(0.0))
    in_h, f_h = fmu.resolve(IN), fmu.resolve(["f_hat[1]", "f_hat[2]"])
    errors = []
    for k in range(30000):
        t = k * STEP
        dK = 30.0 * np.sin(0.2 * t)
        F_m = B * (xd_m(t) - xd_e(t)) + (K + dK) * (x_m(t) - x_e(t))
        fmu.set_inputs(in_h, np.concatenate([x_m(t), xd_m(t), -F_m]))
        errors.append(np.abs(fmu.get_outputs(f_h) + F_m).mean())  # f_hat predicts f_sensor = -F_m
        fmu.step(t, STEP)
    fmu.terminate()
    errors = np.array(errors)
    D_first, D_last = errors[:500].mean(), errors[-5000:].mean()
    print(f"D over the first 0.5 s {D_first:.3f} N, over the last 5 s {D_last:.3f} N")
    assert D_last < bound and D_last < 0.5 * D_first


def test_non_finite_input_is_discarded_and_the_estimate_held():
    """After the refused input the run goes on with the last good one: exactly as a twin
    instance that never saw the NaN (the estimate moves 5.6e-5 m in that step)."""
    fmu, twin = estimator(DEFAULTS, [0.2, 0.3]), estimator(DEFAULTS, [0.2, 0.3])
    in_h, out_h = fmu.resolve(IN), fmu.resolve(OUT)
    for f in (fmu, twin):
        f.set_inputs(in_h, [0.21, 0.3, 0.0, 0.0, 2.0, 0.0])
        for k in range(100):
            f.step(k * STEP, STEP)
    np.testing.assert_array_equal(fmu.get_outputs(out_h), twin.get_outputs(out_h))
    with pytest.raises(ComponentError, match="Discard"):
        fmu.set_inputs(fmu.resolve(["f_sensor[1]"]), [math.nan])
    for f in (fmu, twin):
        f.step(100 * STEP, STEP)
    after = fmu.get_outputs(out_h)
    assert np.all(np.isfinite(after))
    np.testing.assert_array_equal(after, twin.get_outputs(out_h))
    fmu.terminate(), twin.terminate()


@pytest.mark.parametrize("name", ["paperB/proposed", "paperB/conventional"])
def test_the_paper_b_headers_time_constant_is_the_measured_step_response(name):
    """The scenario's header states X^_r's time constant with its gamma_e: a 1 N force step on
    the FMU alone, held inputs, gives it as the time to 63 % of the move, and the rate the
    header states, gamma_e K^ / (K^ + B^ + gamma_e B^), agrees with the measurement."""
    from orchestrator.cosim import load, start_values
    scenario = load(name)
    inst = next(i for i in scenario.instances.values() if i.fmu.stem == "intention_estimator")
    header = scenario.source.read_text()
    stated = float(re.search(r"a time constant of ([\d.]+) s", header).group(1))
    gamma_e = inst.parameters["gamma_e"]
    K, B = start_values(inst.fmu, "K_e")[0], start_values(inst.fmu, "B_e")[0]
    assert "K_e" not in inst.parameters and "B_e" not in inst.parameters  # the header's "the FMU's defaults"
    p = dict(DEFAULTS, mode=1, K_e=[K, K], B_e=[B, B], gamma_e=gamma_e)
    x0 = np.array([0.4, 0.06])
    fmu = estimator(p, x0)
    in_h, out_h = fmu.resolve(IN), fmu.resolve(["t_hat[1]"])
    t_step, t_hat = 0.2, []
    for k in range(2000):
        t = k * STEP
        fmu.set_inputs(in_h, np.concatenate([x0, [0.0, 0.0], [-1.0 if t >= t_step else 0.0, 0.0]]))
        fmu.step(t, STEP)
        t_hat.append(fmu.get_outputs(out_h)[0])
    fmu.terminate()
    t_hat = np.array(t_hat)
    moved = (t_hat - x0[0]) / (t_hat[-1] - x0[0])
    measured = (np.argmax(moved >= 1 - math.exp(-1)) + 1) * STEP - t_step  # sample k holds the state at (k+1) STEP
    rate = gamma_e * K / (K + B + gamma_e * B)
    print(f"{name}: measured {measured:.4f} s, 1/rate {1 / rate:.4f} s, header {stated} s")
    assert abs(measured - stated) <= 1.5 * STEP  # the header rounds to the sample
    assert measured == pytest.approx(1 / rate, abs=1.5 * STEP)
    assert abs(t_hat[-1] - (x0[0] - 1.0 / K)) < 0.01 / K  # it settles on x - F / K^
