"""Paper B's bimanual tan-BLF adaptive robust controller with force control, eqs. (23)-(33),
read from the paper alone (the second reading; see the package docstring).

Z. Li, B. Huang, A. Ajoudani, C. Yang, C.-Y. Su, A. Bicchi, "Asymmetric Bimanual Control of
Dual-Arm Exoskeletons for Human-Cooperative Manipulations," IEEE Trans. Robot., vol. 34,
no. 1, pp. 264-271, 2018.

Ports as the blf_dual FMU's (docs/ports.md): inputs qd (5), x_ref = X_1d, xd_ref, x_task =
X_1, lambda, constraint_jacobian = dh/dq (3 x 5), task_jacobian = dX_1/dq (2 x 5),
constraint = h (3); outputs tau, c_hat, barrier_margin, saturated, violation, e1, e2,
tau_f, safe_mode.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# the partition of q = [q_1; q_2] (Sec. IV): q_1 are the joints e2's ports depend on
# (docs/ports.md: e2[1] on qd[2], e2[2] on qd[3]), q_2 = Omega(q_1) the other three
INDEPENDENT = [1, 2]
DEPENDENT = [0, 3, 4]

SAFE_E1, SAFE_E2, SAFE_PARTITION, SAFE_J1 = 1, 2, 3, 4


@dataclass
class ControllerParameters:
    """The law's gains, with the names and defaults (paper B's Sec. VI values) of the FMU's parameters."""
    K1: np.ndarray = field(default_factory=lambda: np.array([27.45, 25.8]))
    K2: np.ndarray = field(default_factory=lambda: np.array([8.01, 6.4]))
    epsilon: float = 0.03
    rho: float = 2.0
    lambda_max: float = 3.5336
    lambda_min: float = 0.08
    Gamma: np.ndarray = field(default_factory=lambda: np.full(4, 0.15))
    sigma_a: float = 2.0
    omega_a: float = 5.0
    K_f: float = 5.0
    lambda_d: float = -2.0
    K_h: np.ndarray = field(default_factory=lambda: np.array([100.0, 100.0]))
    D_h: np.ndarray = field(default_factory=lambda: np.array([2.0, 2.0]))
    tau_max: np.ndarray = field(default_factory=lambda: np.array([40.0, 40.0, 25.0, 25.0, 8.0]))
    safe_damping: np.ndarray = field(default_factory=lambda: np.full(5, 2.0))
    solver_step: float = 0.001


@dataclass
class ControllerState:
    c_hat: np.ndarray = field(default_factory=lambda: np.zeros(4))   # Sec. VI: c^_i(0) = 0
    vartheta_prev: np.ndarray | None = None                          # vartheta_1 at the previous sample
    latched: int = 0                                                 # safe mode, once a sample latched it


@dataclass
class Inputs:
    qd: np.ndarray
    x_ref: np.ndarray
    xd_ref: np.ndarray
    x_task: np.ndarray
    lam: float
    Jh: np.ndarray      # dh/dq, 3 x 5
    Jt: np.ndarray      # dX_1/dq, 2 x 5
    h: np.ndarray

    @classmethod
    def from_ports(cls, v: dict[str, float]) -> "Inputs":
        values = np.array([v[name] for name in INPUT_PORTS])
        return cls(values[0:5], values[5:7], values[7:9], values[9:11], float(values[11]),
                   values[12:27].reshape(3, 5), values[27:37].reshape(2, 5), values[37:40])


# the input ports in the order Inputs.from_ports slices them
INPUT_PORTS = ([f"qd[{i}]" for i in range(1, 6)] + ["x_ref[1]", "x_ref[2]", "xd_ref[1]", "xd_ref[2]",
                                                     "x_task[1]", "x_task[2]", "lambda"]
               + [f"constraint_jacobian[{r},{c}]" for r in range(1, 4) for c in range(1, 6)]
               + [f"task_jacobian[{r},{c}]" for r in range(1, 3) for c in range(1, 6)]
               + [f"constraint[{r}]" for r in range(1, 4)])


def partition_matrix(Jh: np.ndarray) -> np.ndarray | None:
    """A(q_1) of Sec. IV, q' = A q_1': rows of q_1 the identity, rows of q_2 dOmega/dq_1.

    READING: Sec. IV, dOmega/dq_1: by the implicit function theorem the paper invokes,
    dOmega/dq_1 = -(dh/dq_2)^-1 dh/dq_1, because h(q_1, Omega(q_1)) = 0 for every q_1 gives
    dh/dq_1 + dh/dq_2 dOmega/dq_1 = 0 (so J_R A = 0, as the paper states). None when
    dh/dq_2 is singular."""
    Jh2 = Jh[:, DEPENDENT]
    singular_values = np.linalg.svd(Jh2, compute_uv=False)
    if singular_values[-1] <= 1e-12 * singular_values[0]:
        return None
    A = np.zeros((Jh.shape[1], len(INDEPENDENT)))
    A[INDEPENDENT, :] = np.eye(len(INDEPENDENT))
    A[DEPENDENT, :] = -np.linalg.solve(Jh2, Jh[:, INDEPENDENT])
    return A


def force_command(p: ControllerParameters, lam: float) -> float:
    """tau_f = lambda_d - K_f e_lambda, e_lambda = lambda - lambda_d, eq. (32)."""
    return p.lambda_d - p.K_f * (lam - p.lambda_d)


def barrier_cos2(err: np.ndarray, bound: float, scale: float = 1.0) -> float:
    """cos^2(pi scale e^T e / (2 bound^2)), the tan-BLF's factor of (23), (25), (28), beta_1,2."""
    return float(np.cos(np.pi * scale * (err @ err) / (2.0 * bound ** 2)) ** 2)


def time_decay(a: float, t: float) -> float:
    """READING: Definition 5.1: omega_i(t) = omega_a / (t + 1)^2 and sigma_i(t) = sigma_a / (t + 1)^2,
    the same for every i, with t the controller's time since its start, because Sec. VI
    gives omega_j = 5/(t + 1)^2 and sigma_i = 2/(t + 1)^2 for all i."""
    return a / (t + 1.0) ** 2


@dataclass
class TrackingTerms:
    """The errors, defined wherever the partition is, even where the law is not."""
    e2: np.ndarray
    tau_f: float


@dataclass
class LawTerms:
    """Every term of the law at one sample, so a test can compare them one by one."""
    A: np.ndarray
    J1: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    vartheta: np.ndarray
    vartheta_dot: np.ndarray
    Phi: np.ndarray
    beta1: float
    beta2: float
    omega: float
    sigma: float
    T_a: np.ndarray
    T_b: np.ndarray
    tau_m: np.ndarray
    tau_f: float
    tau_hold: np.ndarray
    c_hat_dot: np.ndarray


def law(p: ControllerParameters, s: ControllerState, t: float,
        u: Inputs) -> tuple[LawTerms | TrackingTerms | None, int]:
    """Eqs. (23), (27)-(29), (32) and the adaptive law at one sample. Where the law is
    undefined, why (the codes of the FMU's port safe_mode) with the errors, or None where
    the partition or J_1 is singular."""
    e1 = u.x_task - u.x_ref
    A = partition_matrix(u.Jh)
    if A is None:
        return None, SAFE_PARTITION
    # READING: Sec. IV, X_1' = J_1 q_1': J_1 = (dX_1/dq) A, the task Jacobian along the
    # constraint manifold, because on the manifold q' = A q_1' and X_1 depends on q_2 too
    # (the paper's block-diagonal "J_R = diag[J_1, J_2]" holds only if it does not).
    J1 = u.Jt @ A
    if np.linalg.svd(J1, compute_uv=False)[-1] < 1e-9:
        return None, SAFE_J1
    c_e1 = barrier_cos2(e1, p.epsilon)
    # (23); READING: eq. (23): J_1^+ is the Moore-Penrose pseudo-inverse (here J_1 is square,
    # so its inverse), because the paper states J_1 J_1^+ = I.
    vartheta = np.linalg.lstsq(J1, -c_e1 * p.K1 * e1 + u.xd_ref, rcond=None)[0]
    e2 = u.qd[INDEPENDENT] - vartheta
    tau_f = force_command(p, u.lam)
    if np.linalg.norm(e1) >= p.epsilon:
        return TrackingTerms(e2, tau_f), SAFE_E1
    # READING: eq. (28)'s beta_1 divides T_b of (29): the law is defined while
    # pi lambda_max |e2|^2 / (2 rho^2) < pi/2, i.e. |e2| < rho / sqrt(lambda_max), because
    # beta_1 = 0 there.
    if np.linalg.norm(e2) >= p.rho / np.sqrt(p.lambda_max):
        return TrackingTerms(e2, tau_f), SAFE_E2
    # READING: beta_1, beta_2 (Sec. V): lambda_max and lambda_min are the constants of
    # Sec. VI (3.5336, 0.08), not eigenvalues recomputed from a model, because the law is
    # built to need no model of H.
    beta1 = barrier_cos2(e2, p.rho, p.lambda_max)
    beta2 = barrier_cos2(e2, p.rho, p.lambda_min)
    # READING: eq. (29)'s Phi_1 = |dvartheta_1/dt|: the backward difference of vartheta_1
    # over the sample (0 at the first sample), because d vartheta_1/dt needs J_1' and
    # X_1d'' that no port carries.
    h = p.solver_step
    vartheta_dot = np.zeros(2) if s.vartheta_prev is None else (vartheta - s.vartheta_prev) / h
    # READING: eq. (29): Phi = [|vartheta_1'|, |q'| |vartheta_1|, 1, 1] has 4 entries (the
    # "R^6" is a misprint: c_1..c_4 of Property 5.1 are four) and |q'| is the full joint
    # rate of all n = 5 joints, because Property 5.1 bounds C vartheta_1 by |q'|, q in R^n.
    Phi = np.array([np.linalg.norm(vartheta_dot), np.linalg.norm(u.qd) * np.linalg.norm(vartheta), 1.0, 1.0])
    omega, sigma = time_decay(p.omega_a, t), time_decay(p.sigma_a, t)
    n_e2 = float(np.linalg.norm(e2))
    # (28)
    T_a = -beta1 * (J1.T @ e1) / c_e1 - beta2 * p.K2 * e2
    # (29)
    denom = Phi * n_e2 + beta1 * omega
    T_b = -(beta2 / beta1) * float(np.sum(np.abs(s.c_hat) * Phi ** 2 / denom)) * e2
    # the adaptive law under (29): c^_i' = -Gamma_i (sigma_i c^_i - Phi_i^2 |e2|^2 / (beta_1 (Phi_i |e2| + beta_1 omega_i)))
    c_hat_dot = -p.Gamma * (sigma * s.c_hat - Phi ** 2 * n_e2 ** 2 / (beta1 * denom))
    # READING: Sec. V, tau_m = A^{+T} T: with the paper's A^+ = A (A^T A)^-1 (n x n-l),
    # A^{+T} T does not conform; tau_m = A (A^T A)^-1 T (the transpose of the usual
    # pseudo-inverse (A^T A)^-1 A^T), because that is the one torque in the range of A with
    # A^T tau_m = T, what (22) needs ("A^+ is the left inverse of A^T").
    tau_m = A @ np.linalg.solve(A.T @ A, T_a + T_b)
    # READING: eqs. (30)-(33): only the normal force (h_1, the tip height) is measured, so the
    # force loop acts through J_R's first row alone: tau = tau_m + (dh_1/dq)^T tau_f, because
    # the port lambda is one number; and with this sign a pen at rest has lambda = tau_f + ...,
    # which is (33); the minus before tau_f in (31) contradicts (33) and is read as a misprint.
    # READING: not in the paper (the FMU's parameters K_h, D_h, variables.toml): the other two
    # constraints, the pen's tilt h_2, h_3, which a rigid pen mount would hold, are held by
    # -(dh_t/dq)^T (K_h h_t + D_h (dh_t/dq) q'), restoring, because exo_dual has no such mount;
    # it is invisible to (22) as A^T (dh/dq)^T = 0.
    Jtilt = u.Jh[1:, :]
    tau_hold = -Jtilt.T @ (p.K_h * u.h[1:] + p.D_h * (Jtilt @ u.qd))
    return LawTerms(A, J1, e1, e2, vartheta, vartheta_dot, Phi, beta1, beta2, omega, sigma, T_a, T_b, tau_m,
                    tau_f, tau_hold, c_hat_dot), 0


def outputs(p: ControllerParameters, s: ControllerState, u: Inputs, evaluated) -> dict[str, np.ndarray | float]:
    """The FMU's outputs at one sample (port name -> value), from the law `evaluated` there."""
    terms, why = evaluated
    why = s.latched or why
    e1 = u.x_task - u.x_ref
    # e2 has no value without a partition (q_1, vartheta_1 need A and J_1); tau_f always has
    e2, tau_f = (np.full(2, np.nan), force_command(p, u.lam)) if terms is None else (terms.e2, terms.tau_f)
    if why or not isinstance(terms, LawTerms):
        # READING: (not in the paper) where the law is undefined, the FMU's safe mode:
        # tau = -safe_damping q' (variables.toml, safe_damping)
        tau_raw = -p.safe_damping * u.qd
    else:
        tau_raw = terms.tau_m + u.Jh[0] * terms.tau_f + terms.tau_hold
    tau = np.clip(tau_raw, -p.tau_max, p.tau_max)
    return {"tau": tau, "c_hat": s.c_hat.copy(), "barrier_margin": 1.0 - np.linalg.norm(e1) / p.epsilon,
            "saturated": float(np.any(tau != tau_raw)), "violation": float(why != 0), "e1": e1, "e2": e2,
            "tau_f": tau_f, "safe_mode": float(why)}


def advance(p: ControllerParameters, s: ControllerState, evaluated) -> ControllerState:
    """One sample from t to t + solver_step, the inputs held.

    READING: the adaptive law under (29) is integrated by forward Euler at the sample
    period, from the rates at the sample, because that is the sampled form of the
    continuous law; c^ then feeds the next sample's (29). `evaluated`: the law at the sample."""
    terms, why = evaluated
    if s.latched or why or not isinstance(terms, LawTerms):
        return ControllerState(s.c_hat.copy(), s.vartheta_prev, s.latched or why)
    return ControllerState(s.c_hat + p.solver_step * terms.c_hat_dot, terms.vartheta.copy(), 0)
