"""Paper B's adaptive limb-impedance intention estimator, eqs. (12)-(19), read from the
paper alone (the second reading; see the package docstring).

Z. Li, B. Huang, A. Ajoudani, C. Yang, C.-Y. Su, A. Bicchi, "Asymmetric Bimanual Control of
Dual-Arm Exoskeletons for Human-Cooperative Manipulations," IEEE Trans. Robot., vol. 34,
no. 1, pp. 264-271, 2018.

Ports as the intention_estimator FMU's (docs/ports.md): inputs x = X_m, xd = dX_m/dt and
f_sensor (the hand's force on the end effector); outputs t_hat = X_r of (16), td_hat,
tdd_hat, K_hat, B_hat, Xi_hat and f_hat (the predicted f_sensor). Every element i of the
two task axes is estimated on its own: (12)-(19) are written per element.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class EstimatorParameters:
    """The estimator's gains, with the names and defaults of the FMU's parameters."""
    K_e: np.ndarray = field(default_factory=lambda: np.array([288.0, 288.0]))  # K^_e(0), N/m
    B_e: np.ndarray = field(default_factory=lambda: np.array([48.0, 48.0]))    # B^_e(0), N.s/m
    gamma_K: float = 0.1
    gamma_B: float = 0.1
    gamma_e: float = 0.01
    alpha: float = 0.01
    K_min: float = 10.0
    K_max: float = 5000.0
    B_min: float = 1.0
    B_max: float = 500.0
    fd_a: np.ndarray = field(default_factory=lambda: np.zeros(2))
    fd_b: np.ndarray = field(default_factory=lambda: np.zeros(2))
    accel_filter_time: float = 0.02
    solver_step: float = 0.001


@dataclass
class EstimatorState:
    X_hat: np.ndarray       # X^_r = X^_e, the estimated intended location
    K_hat: np.ndarray
    B_hat: np.ndarray
    Xi_hat: np.ndarray
    td_prev: np.ndarray     # td_hat at the previous sample, for tdd_hat's derivative
    tdd_hat: np.ndarray


@dataclass
class EstimatorRates:
    """What (12)-(19) give at one sample, from the state and the inputs."""
    residual: np.ndarray    # F^_m - F_m
    F_hat: np.ndarray       # F^_m of (19)
    X_hat_dot: np.ndarray   # (14)
    K_hat_dot: np.ndarray   # (13)
    B_hat_dot: np.ndarray   # (12)
    Xi_hat_dot: np.ndarray  # (15)
    X_r: np.ndarray         # (16)
    X_r_dot: np.ndarray


def desired_force(p: EstimatorParameters, t: float) -> np.ndarray:
    """F_d = fd_a + fd_b t: paper B's constant F_d of Sec. VI, and Fig. 10's time-varying one."""
    return p.fd_a + p.fd_b * t


def measured_force(f_sensor: np.ndarray) -> np.ndarray:
    """READING: eq. (6): F_m is the force that displaces the limb from its goal, the robot's
    force on the hand, so F_m = -f_sensor, because docs/ports.md defines f_sensor as the
    hand's force on the end effector."""
    return -np.asarray(f_sensor, dtype=float)


def initial_state(p: EstimatorParameters, x: np.ndarray) -> EstimatorState:
    """READING: eqs. (14), (17), (18): the paper gives K^_e(0), B^_e(0) and X^_r(0) no values;
    K^(0), B^(0) are the parameters K_e, B_e, X^_r(0) = X_m(0) (the limb's goal taken where
    the hand starts) and Xi^(0) = 0, because at the start nothing is known of the intention
    but where the hand is."""
    x = np.asarray(x, dtype=float)
    return EstimatorState(X_hat=x.copy(), K_hat=np.array(p.K_e, dtype=float), B_hat=np.array(p.B_e, dtype=float),
                          Xi_hat=np.zeros_like(x), td_prev=np.zeros_like(x), tdd_hat=np.zeros_like(x))


def rates(p: EstimatorParameters, s: EstimatorState, t: float, x, xd, f_sensor) -> EstimatorRates:
    """Eqs. (12)-(16) and (19) at one sample."""
    x, xd = np.asarray(x, dtype=float), np.asarray(xd, dtype=float)
    F = measured_force(f_sensor)
    K, B = s.K_hat, s.B_hat
    # READING: eqs. (14) and (19): X^_e of (19) is the state X^_r of (14), because (14) is the
    # only law given for an estimated location and (8) and (16) are the same X_r only if
    # X^_e = X^_r.
    # READING: eq. (14): the "X_i" of (12)-(13) and the X_mi of (14) are the measured X_m,
    # in the coordinates the estimator is given (the board plane), because the paper names
    # no other position.
    gain = (p.gamma_e + (p.gamma_K * x + p.gamma_B * xd) * s.X_hat) / (K + B)
    # READING: eqs. (14) and (19) together: (19) holds dX^_e/dt, which (14) makes a function
    # of F^_m - F_m; the pair is solved exactly at each sample,
    #   r = F^_m - F_m = (K^ (X_m - X^_e) + B^ X_m' + Xi^ - F_m) / (1 + B^ g),  X^_e' = g r,
    # because the continuous-time equations state both at the same instant (no sample delay).
    # READING: eq. (19): its Xi_i (unhatted) is the estimate Xi^_i of (15), because Xi is
    # unknown and (15) estimates it for this use.
    residual = (K * (x - s.X_hat) + B * xd + s.Xi_hat - F) / (1.0 + B * gain)
    X_hat_dot = gain * residual
    F_hat = F + residual
    K_hat_dot = -p.gamma_K * x * residual                            # (13)
    B_hat_dot = -p.gamma_B * xd * residual                           # (12)
    # READING: eq. (15): F~_m = F^_m - F_m (the definition under (11)) and sgn of a scalar
    # is its sign with sgn(0) = 0 (the definition under (5)).
    Xi_hat_dot = p.alpha * residual * np.sign(xd - X_hat_dot)
    Fd = desired_force(p, t)
    X_r = s.X_hat + Fd / K                                           # (16)
    # READING: eq. (16): the intention's velocity (the controller's dX_1d/dt) is the time
    # derivative of (16), dX^_r/dt + dF_d/dt / K^ - F_d dK^/dt / K^2, because (16) is the
    # trajectory the controller tracks and K^ and F_d change in time.
    X_r_dot = X_hat_dot + p.fd_b / K - Fd * K_hat_dot / K ** 2
    return EstimatorRates(residual, F_hat, X_hat_dot, K_hat_dot, B_hat_dot, Xi_hat_dot, X_r, X_r_dot)


def outputs(p: EstimatorParameters, s: EstimatorState, r: EstimatorRates) -> dict[str, np.ndarray]:
    """The FMU's outputs at one sample (port name -> values), from the `rates` there."""
    return {"t_hat": r.X_r, "td_hat": r.X_r_dot, "tdd_hat": _filtered_acceleration(p, s, r.X_r_dot),
            "K_hat": s.K_hat.copy(), "B_hat": s.B_hat.copy(), "Xi_hat": s.Xi_hat.copy(),
            # f_hat in f_sensor's convention: F^_m of (19), sign flipped (the FMU's port)
            "f_hat": -r.F_hat}


def _filtered_acceleration(p: EstimatorParameters, s: EstimatorState, td_now: np.ndarray) -> np.ndarray:
    """tdd_hat, not in the paper: the port's first-order derivative filter of td_hat.
    READING: (not an equation of the paper) the filter T y' + y = d(td_hat)/dt by backward
    Euler over the sample, because it is stable for any T >= 0."""
    T, h = p.accel_filter_time, p.solver_step
    return (T * s.tdd_hat + (td_now - s.td_prev)) / (T + h)


def advance(p: EstimatorParameters, s: EstimatorState, r: EstimatorRates) -> EstimatorState:
    """One sample of the estimator, from t to t + solver_step, the inputs held.

    READING: eqs. (12)-(15): integrated by forward Euler at the sample period, all four
    rates taken at the same sample, because the paper gives the laws in continuous time
    and an explicit update is what a sampled estimator does with them.
    READING: eqs. (13), (12): K^ and B^ are kept in [K_min, K_max] and [B_min, B_max]
    (the FMU's declared parameters), because (16) divides by K^; the paper itself names
    no projection. `r`: the rates at the sample."""
    h = p.solver_step
    return EstimatorState(
        X_hat=s.X_hat + h * r.X_hat_dot,
        K_hat=np.clip(s.K_hat + h * r.K_hat_dot, p.K_min, p.K_max),
        B_hat=np.clip(s.B_hat + h * r.B_hat_dot, p.B_min, p.B_max),
        Xi_hat=s.Xi_hat + h * r.Xi_hat_dot,
        td_prev=r.X_r_dot, tdd_hat=_filtered_acceleration(p, s, r.X_r_dot))
