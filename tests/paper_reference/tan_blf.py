"""Paper B's tan-type BLF adaptive robust controller, eqs. (23), (27)-(29), Definition 5.1
and the c^ update law below (29), for a single square arm (A = I, so the T of (22) is
the joint torque), written from the paper and the blf_controller's documented ports.

    e1 = X - X_d,  c = cos^2(pi e1'e1 / (2 eps^2))
    vartheta1 = J^+ (-c K1 e1 + Xdot_d)                                   (23)
    e2 = qdot - vartheta1
    beta1 = cos^2(pi lam_max e2'e2 / (2 rho^2)),  beta2 = same with lam_min
    T_a = -beta1 J^T e1 / c - beta2 K2 e2                                 (28)
    T_b = -(beta2/beta1) sum_i |c^_i| Phi_i^2 e2 / (Phi_i |e2| + beta1 omega_i)   (29)
    Phi = [|vartheta1'|, |qdot| |vartheta1|, 1, 1]
    c^_i' = -Gamma_i (sigma_i c^_i - Phi_i^2 |e2|^2 / (beta1 (Phi_i |e2| + beta1 omega_i)))
    sigma_i = sigma_a / (t + 1)^2,  omega_i = omega_a / (t + 1)^2          (Def. 5.1)

Choices the paper does not make, named here (``fmus/blf_controller/doc.html``):
- ``J_PLUS_IS_J_INV``: J^+ = J^-1 for the square 2-DOF arm (J J^+ = I either way).
- lam_max, lam_min: paper B prints constants (3.5336, 0.08); the FMU takes them when its
  parameters `lambda_max`, `lambda_min` are > 0, and otherwise (``LAMBDA_FROM_MODEL``)
  the eigenvalues of the controller model's inertia M(q) at the current q.
- vartheta1' analytic: J^-1 (w' - Jdot vartheta1), w = -c K1 e1 + Xdot_d, with
  e1' = J qdot - Xdot_d and the measured qdot in Jdot.
- c^ by forward Euler over the sample, sigma and omega at the sample's start time.
- The same clamp and restoring force as the region BLF past |e1| >= eps or
  lam_max e2'e2 >= rho^2 (where the law is undefined), checked separately.
"""
from __future__ import annotations

import numpy as np

from .planar_arm import PlanarArm
from .region_blf import vec


class TanBLF:
    def __init__(self, p: dict):
        self.p = p
        self.arm = PlanarArm(vec(p, "model_l", 2), vec(p, "theta0", 8), vec(p, "gravity", 2))
        self.K1, self.K2 = vec(p, "K1", 2), vec(p, "K2", 2)
        self.Gamma = vec(p, "Gamma", 4)
        self.eps, self.rho = float(p["epsilon"]), float(p["rho"])
        self.sigma_a, self.omega_a = float(p["sigma_a"]), float(p["omega_a"])
        self.K_s, self.tau_max = vec(p, "K_s", 2), vec(p, "tau_max", 2)
        self.restore = float(p["restore_force"])
        self.lam_const = (float(p.get("lambda_min", 0.0)), float(p.get("lambda_max", 0.0)))
        self.c_hat = np.zeros(4)

    def law(self, q, qd, f_sensor, x_ref, xd_ref, xdd_ref, t: float, c_hat=None):
        c_hat = self.c_hat if c_hat is None else c_hat
        q, qd = np.asarray(q, float), np.asarray(qd, float)
        arm = self.arm
        J, Jd = arm.jacobian(q), arm.jdot(q, qd)
        Ji = np.linalg.inv(J)  # J_PLUS_IS_J_INV
        x, xd = arm.fk(q), J @ qd
        e1, e1d = x - x_ref, xd - xd_ref
        s = e1 @ e1 / (2 * self.eps ** 2)
        c = np.cos(np.pi * s) ** 2
        c_dot = -np.pi * np.sin(2 * np.pi * s) * (e1 @ e1d) / self.eps ** 2
        w = -c * self.K1 * e1 + xd_ref
        w_dot = -c_dot * self.K1 * e1 - c * self.K1 * e1d + xdd_ref
        th1 = Ji @ w
        th1_dot = Ji @ (w_dot - Jd @ th1)
        e2 = qd - th1
        lam = np.linalg.eigvalsh(arm.mass(q, arm.theta))  # LAMBDA_FROM_MODEL
        lam_min = self.lam_const[0] if self.lam_const[0] > 0 else lam[0]
        lam_max = self.lam_const[1] if self.lam_const[1] > 0 else lam[-1]
        b1 = np.cos(np.pi * lam_max * (e2 @ e2) / (2 * self.rho ** 2)) ** 2
        b2 = np.cos(np.pi * lam_min * (e2 @ e2) / (2 * self.rho ** 2)) ** 2
        Phi = np.array([np.linalg.norm(th1_dot), np.linalg.norm(qd) * np.linalg.norm(th1), 1.0, 1.0])
        omega = self.omega_a / (t + 1) ** 2
        sigma = self.sigma_a / (t + 1) ** 2
        n2 = np.linalg.norm(e2)
        violation = np.linalg.norm(e1) >= self.eps or lam_max * (e2 @ e2) >= self.rho ** 2
        if violation:
            force = -self.restore * e1 / np.linalg.norm(e1) - self.K_s * e1d if np.linalg.norm(e1) > 0 \
                else -self.K_s * e1d
            tau_cmd = J.T @ force
            c_dot_hat = np.zeros(4)
        else:
            T_a = -b1 * J.T @ e1 / c - b2 * self.K2 * e2
            T_b = -(b2 / b1) * sum(abs(c_hat[i]) * Phi[i] ** 2 * e2 / (Phi[i] * n2 + b1 * omega) for i in range(4))
            tau_cmd = T_a + T_b
            c_dot_hat = -self.Gamma * (sigma * c_hat - Phi ** 2 * n2 ** 2 / (b1 * (Phi * n2 + b1 * omega)))
        tau = np.clip(tau_cmd, -self.tau_max, self.tau_max)
        # V1: the FMU reports eps^2/pi tan(pi s), whose gradient in e1 is (28)'s e1 / c; paper B's
        # appendix writes eps^2/2 tan^2(pi s) (``V1_PAPER``), whose gradient is not (28)'s term
        return {"tau": tau, "tau_cmd": tau_cmd, "z": e1, "V1": self.eps ** 2 / np.pi * np.tan(np.pi * s),
                "V1_PAPER": self.eps ** 2 / 2 * np.tan(np.pi * s) ** 2,
                "barrier_margin": self.eps - np.linalg.norm(e1), "region": 1.0, "violation": float(violation),
                "saturated": float(np.any(np.abs(tau_cmd) > self.tau_max)), "c_hat_dot": c_dot_hat,
                "e2": e2, "beta1": b1, "beta2": b2, "Phi": Phi}

    def step(self, inputs, t: float, h: float) -> None:
        self.c_hat = self.c_hat + h * self.law(*inputs, t)["c_hat_dot"]
