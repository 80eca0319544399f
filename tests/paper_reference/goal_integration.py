"""Paper A's interpersonal goal integration, eqs. (7)-(9), written from the paper and the
intention_estimator's documented ports (mode 0).

Eq. (8), B_e (xdot_m - that') + K_e (x_m - that) = f_e, is a first-order ODE in that:

    that' = xdot_m + (K_e (x_m - that) - f_e) / B_e

Its inputs are held over a sample (zero-order hold), so it is linear with constant
forcing, and one sample of length h is exact:

    that(h) = t_inf + (that(0) - t_inf) exp(-K_e h / B_e),  t_inf = x_m + (B_e xdot_m - f_e) / K_e

Choices the paper does not make, named here (``fmus/intention_estimator/doc.html``):
- ``F_E_IS_MINUS_F_SENSOR``: the f_e of (8) is the force that displaces the master's hand
  from its goal, -f_sensor in exo_arm's convention.
- the estimate starts at the master's initial position, that(0) = x_m(0), the input
  at initialization;
- ``tdd_hat`` is a first-order derivative filter on td_hat with time constant T,
  tdd = (td - zf)/T, zf' = (td - zf)/T, starting at rest: zf(0) = td at the inputs of
  initialization. The paper has no acceleration of that. Here the filter is integrated
  exactly with td held over the sample.
- ``f_hat`` is (8)'s left-hand side in f_sensor's convention,
  -(B_e (xdot_m - that') + K_e (x_m - that)), which equals f_sensor by construction.
"""
from __future__ import annotations

import numpy as np

from .region_blf import vec


class GoalIntegration:
    def __init__(self, p: dict, x0, xd0=(0.0, 0.0), f0=(0.0, 0.0)):
        self.K, self.B = vec(p, "K_e", 2), vec(p, "B_e", 2)
        self.T = float(p["accel_filter_time"])
        self.t_hat = np.array(x0, dtype=float)
        self.zf = self.rate(x0, xd0, f0)  # the filter starts at rest

    def f_e(self, f_sensor):
        return -np.asarray(f_sensor, float)  # F_E_IS_MINUS_F_SENSOR

    def rate(self, x, xd, f_sensor):
        return np.asarray(xd, float) + (self.K * (np.asarray(x, float) - self.t_hat) - self.f_e(f_sensor)) / self.B

    def outputs(self, x, xd, f_sensor):
        td = self.rate(x, xd, f_sensor)
        x, xd = np.asarray(x, float), np.asarray(xd, float)
        f_hat = -(self.B * (xd - td) + self.K * (x - self.t_hat))
        return {"t_hat": self.t_hat.copy(), "td_hat": td, "tdd_hat": (td - self.zf) / self.T,
                "K_hat": self.K.copy(), "B_hat": self.B.copy(), "Xi_hat": np.zeros(2), "f_hat": f_hat}

    def step(self, x, xd, f_sensor, h: float) -> None:
        td = self.rate(x, xd, f_sensor)
        t_inf = np.asarray(x, float) + (self.B * np.asarray(xd, float) - self.f_e(f_sensor)) / self.K
        self.t_hat = t_inf + (self.t_hat - t_inf) * np.exp(-self.K * h / self.B)
        self.zf = td + (self.zf - td) * np.exp(-h / self.T)
