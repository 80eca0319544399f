"""Paper A's region-based BLF controller, eqs. (16)-(29) with the adaptation (24),
written from the paper and the blf_controller's documented ports and parameters.

Per sample, with x and xdot from the controller's own kinematics (its `model_l`):

    z = x - x_r                                               (Sec. IV-A)
    f(z) = |z|^2 - r^2                                        (16)
    P = K_i max(0, f)^N,  dP/dz = 2 N K_i max(0, f)^(N-1) z   (17)
    V1 = 1/2 ln(k_d^2 / (k_d^2 - P^2))                        (18)
    alpha = xdot_r - beta dP/dz,  v = xdot - alpha            (20)
    g = -P dP/dz / (k_d^2 - P^2)                              (28)
    f = g - K_s v + Y_d theta^ - omega f_e                    (28); (29) inside the region
    theta^' = -gamma Y_d^T v                                  (24)
    tau = J^T f                                               (14): f = J^-T tau

Choices the paper does not make, each named here (``fmus/blf_controller/doc.html``):
- ``KD_AT_SAFE_RADIUS``: k_d = K_i (r_safe^2 - r^2)^N, the barrier at the safe radius
  (the printed k_c, k_d cannot act; docs/papers.md, "Pitfalls").
- ``F_E_IS_PLUS_F_SENSOR``: the paper's f_e of (14), (28) is +f_sensor.
- omega = 0 for f(z) <= 0 (on the circle too), 1 outside.
- alpha_dot = xdd_r - beta (d2P/dz2) zdot, with zdot = xdot - xdot_r: the analytic
  derivative of (20)'s alpha (the paper needs alpha_dot in (22) and does not say how).
- The adaptation (24) by forward Euler over the sample, with the inputs of the sample.
- A torque clamp at tau_max (`saturated`), a bounded restoring force
  -restore_force z/|z| - K_s zdot with no adaptation for |z| >= r_safe (`violation`),
  a floored V1 denominator, and J^-1 taken as if |det J| were 1e-6 near a singularity:
  these safety choices are checked by their own tests, not by the law's comparison.
"""
from __future__ import annotations

import numpy as np

from .planar_arm import PlanarArm


def vec(p: dict, name: str, size: int) -> np.ndarray:
    return np.array([float(p[f"{name}[{i + 1}]"]) for i in range(size)])


class RegionBLF:
    def __init__(self, p: dict):
        self.p = p
        self.arm = PlanarArm(vec(p, "model_l", 2), vec(p, "theta0", 8), vec(p, "gravity", 2))
        self.theta = vec(p, "theta0", 8)
        self.K_s = vec(p, "K_s", 2)
        self.tau_max = vec(p, "tau_max", 2)
        self.r, self.r_safe = float(p["r"]), float(p["r_safe"])
        self.K_i, self.N = float(p["K_i"]), int(p["N"])
        self.beta, self.gamma = float(p["beta"]), float(p["gamma"])
        self.restore = float(p["restore_force"])
        self.k_d = self.K_i * (self.r_safe ** 2 - self.r ** 2) ** self.N  # KD_AT_SAFE_RADIUS

    # ------------------------------------------------------------ (16)-(17)
    def potential(self, z):
        f = z @ z - self.r ** 2
        fp = max(0.0, f)
        P = self.K_i * fp ** self.N
        dP = 2 * self.N * self.K_i * fp ** (self.N - 1) * z
        if fp > 0:
            d2P = self.K_i * self.N * (2 * fp ** (self.N - 1) * np.eye(2)
                                       + 4 * (self.N - 1) * fp ** (self.N - 2) * np.outer(z, z))
        else:
            d2P = np.zeros((2, 2))
        return f, P, dP, d2P

    def law(self, q, qd, f_sensor, x_ref, xd_ref, xdd_ref, theta=None):
        """Everything the controller outputs for one sample, and the adaptation rate."""
        theta = self.theta if theta is None else theta
        q, qd = np.asarray(q, float), np.asarray(qd, float)
        J = self.arm.jacobian(q)
        x, xd = self.arm.fk(q), J @ qd
        z, zd = x - x_ref, xd - xd_ref
        f, P, dP, d2P = self.potential(z)
        V1 = 0.5 * np.log(self.k_d ** 2 / (self.k_d ** 2 - P ** 2)) if P < self.k_d else np.inf
        inside = f <= 0.0
        violation = np.linalg.norm(z) >= self.r_safe
        alpha = xd_ref - self.beta * dP
        alpha_dot = xdd_ref - self.beta * d2P @ zd
        v = xd - alpha
        Y = self.arm.task_regressor(q, qd, alpha, alpha_dot)
        g = -P * dP / (self.k_d ** 2 - P ** 2)
        omega = 0.0 if inside else 1.0
        f_e = np.asarray(f_sensor, float)  # F_E_IS_PLUS_F_SENSOR
        if violation:
            force = -self.restore * z / np.linalg.norm(z) - self.K_s * zd
            theta_dot = np.zeros(8)
        else:
            force = g - self.K_s * v + Y @ theta - omega * f_e
            theta_dot = -self.gamma * Y.T @ v
        tau_cmd = J.T @ force
        tau = np.clip(tau_cmd, -self.tau_max, self.tau_max)
        return {"tau": tau, "tau_cmd": tau_cmd, "z": z, "P": P, "V1": V1, "region": 0.0 if inside else 1.0,
                "barrier_margin": self.r_safe - np.linalg.norm(z),
                "saturated": float(np.any(np.abs(tau_cmd) > self.tau_max)), "violation": float(violation),
                "theta_dot": theta_dot, "force": force, "v": v, "alpha": alpha, "Y": Y, "g": g}

    def step(self, inputs, h: float) -> None:
        self.theta = self.theta + h * self.law(*inputs)["theta_dot"]
