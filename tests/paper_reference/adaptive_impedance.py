"""Paper B's adaptive limb impedance and motion-intention estimate, eqs. (12)-(19),
written from the paper and the intention_estimator's documented ports (mode 1). Per
axis i, with e = F^_m - F_m:

    B^'  = -gamma_B xdot e                                            (12)
    K^'  = -gamma_K x e                                               (13)
    X^r' = e [gamma_e + (gamma_K x + gamma_B xdot) X^r] / (K^ + B^)   (14)
    Xi^' = alpha e sgn(xdot - X^r')                                   (15)
    F^_m = K^ (x - X^r) + B^ (xdot - X^r') + Xi^                      (19)
    X_r  = X^r + F_d / K^                                             (16)

(14) and (19) each need the other's value now: with q = [gamma_e + (gamma_K x +
gamma_B xdot) X^r] / (K^ + B^), (19) with X^r' = e q gives

    e (1 + B^ q) = K^ (x - X^r) + B^ xdot + Xi^ - F_m.

Choices the paper does not make, named here (``fmus/intention_estimator/doc.html``):
- ``F_M_IS_MINUS_F_SENSOR``: F_m = -f_sensor; f_hat is reported as -F^_m.
- (19)'s X^e is read as the state X^r of (14) (paper B's notation is loose there).
- the laws by forward Euler at the sample rate, then K^, B^ projected onto
  [K_min, K_max], [B_min, B_max];
- F_d = fd_a + fd_b t (B's Fig. 10), and td_hat = X^r' + fd_b / K^ - F_d K^' / K^^2;
- alpha of (15) is a parameter (the paper gives none); the denominator 1 + B^ q is
  kept away from zero (|.| >= 1e-6), which no random state here comes near.
- ``XR0_IS_X0``: X^r(0) = x_m(0), the input at initialization, so that X_r(0) =
  x_m(0) + F_d(0)/K^(0). The documentation does not say; measured on the FMU, and
  checked by its own test.
"""
from __future__ import annotations

import numpy as np

from .region_blf import vec


class AdaptiveImpedance:
    def __init__(self, p: dict, xr0):
        self.K, self.B = vec(p, "K_e", 2), vec(p, "B_e", 2)
        self.Xi = np.zeros(2)
        self.Xr = np.array(xr0, dtype=float)
        self.gK, self.gB, self.ge = float(p["gamma_K"]), float(p["gamma_B"]), float(p["gamma_e"])
        self.alpha = float(p["alpha"])
        self.K_lim = (float(p["K_min"]), float(p["K_max"]))
        self.B_lim = (float(p["B_min"]), float(p["B_max"]))
        self.fd_a, self.fd_b = vec(p, "fd_a", 2), vec(p, "fd_b", 2)

    def rates(self, x, xd, f_sensor):
        x, xd = np.asarray(x, float), np.asarray(xd, float)
        F = -np.asarray(f_sensor, float)  # F_M_IS_MINUS_F_SENSOR
        q = (self.ge + (self.gK * x + self.gB * xd) * self.Xr) / (self.K + self.B)
        e = (self.K * (x - self.Xr) + self.B * xd + self.Xi - F) / (1 + self.B * q)
        Xr_dot = e * q
        F_hat = self.K * (x - self.Xr) + self.B * (xd - Xr_dot) + self.Xi
        return {"e": e, "F": F, "F_hat": F_hat, "Xr_dot": Xr_dot, "B_dot": -self.gB * xd * e,
                "K_dot": -self.gK * x * e, "Xi_dot": self.alpha * e * np.sign(xd - Xr_dot)}

    def outputs(self, x, xd, f_sensor, t: float):
        r = self.rates(x, xd, f_sensor)
        Fd = self.fd_a + self.fd_b * t
        return {"t_hat": self.Xr + Fd / self.K,
                "td_hat": r["Xr_dot"] + self.fd_b / self.K - Fd * r["K_dot"] / self.K ** 2,
                "K_hat": self.K.copy(), "B_hat": self.B.copy(), "Xi_hat": self.Xi.copy(), "f_hat": -r["F_hat"],
                "e": r["e"]}

    def step(self, x, xd, f_sensor, h: float) -> None:
        r = self.rates(x, xd, f_sensor)
        self.K = np.clip(self.K + h * r["K_dot"], *self.K_lim)
        self.B = np.clip(self.B + h * r["B_dot"], *self.B_lim)
        self.Xr = self.Xr + h * r["Xr_dot"]
        self.Xi = self.Xi + h * r["Xi_dot"]
