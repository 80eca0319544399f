"""A rigid model of paper B's drawing task: the constrained dynamics (20) with the constraint
held exactly, so that a closed loop differs only by its controller and estimator.

Five joints with a constant inertia H, linear kinematics (the tip's board-plane position
X_1 = X_1(0) + J_t (q - q0) and the constraint h = J_h (q - q0), h_1 the tip height, h_2,3
the pen's tilt), and a bilateral constraint: H q'' = tau + J_t^T f_s - D q' + J_h^T mu with
mu chosen so that J_h q'' = 0. The human is paper B's limb model (6) on X_1, its goal X_e
running a circle: f_s = -(K (X_1 - X_e) + B (X_1' - X_e')), the hand's force on the pen.
The normal force lambda = -mu_1 is read through a force sensor with a first-order lag
(a rigid contact and an unlagged sample make the sampled loop lambda_{k+1} =
-K_f lambda_k + ... of (32) unstable for K_f = 5 > 1; a 5 ms sensor lag keeps it stable).
Same output ports as exo_dual's that the scenarios wire.
"""
from __future__ import annotations

import numpy as np

from orchestrator.cosim import Component, PortInfo

N_JOINTS = 5


def _vector(base: str, k: int) -> list[str]:
    return [f"{base}[{i + 1}]" for i in range(k)]


def _matrix(base: str, rows: int, cols: int) -> list[str]:
    return [f"{base}[{r + 1},{c + 1}]" for r in range(rows) for c in range(cols)]


class RigidDrawingModel(Component):
    def __init__(self, name: str, seed: int = 11, step: float = 1e-3, sensor_lag: float = 0.005,
                 limb_stiffness: float = 300.0, limb_damping: float = 12.0,
                 circle_radius: float = 0.03, lap_time: float = 10.0):
        self.name = name
        rng = np.random.default_rng(seed)
        while True:  # kinematics with a well-conditioned partition and J_1 (as blf_dual needs)
            self.Jh, self.Jt = rng.normal(0, 1, (3, N_JOINTS)), rng.normal(0, 0.3, (2, N_JOINTS))
            Jh2 = self.Jh[:, [0, 3, 4]]
            dOmega = -np.linalg.solve(Jh2, self.Jh[:, [1, 2]])
            A = np.zeros((N_JOINTS, 2))
            A[[1, 2]] = np.eye(2)
            A[[0, 3, 4]] = dOmega
            if np.linalg.cond(Jh2) < 20 and np.linalg.svd(self.Jt @ A, compute_uv=False)[-1] > 0.2:
                break
        Q, _ = np.linalg.qr(rng.normal(0, 1, (N_JOINTS, N_JOINTS)))
        self.H = Q @ np.diag(np.linspace(0.05, 0.5, N_JOINTS)) @ Q.T
        self.D = 0.05 * np.eye(N_JOINTS)
        self.X0 = np.array([0.02, -0.03])
        self.h_step, self.lag = step, sensor_lag
        self.K, self.B, self.radius, self.rate = limb_stiffness, limb_damping, circle_radius, 2 * np.pi / lap_time
        self.tau = np.zeros(N_JOINTS)
        outs = (_vector("qd", 5) + _vector("x_co", 3) + _vector("xd_co", 3) + ["lambda_n"] + _vector("constraint", 3)
                + _matrix("constraint_jacobian", 3, 5) + _matrix("task_jacobian", 2, 5) + _vector("f_sensor_board", 2))
        self._ports = {p: PortInfo(p, "input", "N.m", None, None, 0.0) for p in _vector("tau", 5)}
        self._ports.update({p: PortInfo(p, "output", None, None, None, None) for p in outs})
        self.dq = np.zeros(N_JOINTS)     # q - q0
        self.qd = np.zeros(N_JOINTS)
        self.lam = 0.0
        self.time = 0.0

    def goal(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """X_e(t), X_e'(t): a circle through X_1(0), started there."""
        a = self.rate * t
        X = self.X0 + self.radius * np.array([np.cos(a) - 1.0, np.sin(a)])
        return X, self.radius * self.rate * np.array([-np.sin(a), np.cos(a)])

    def hand_force(self) -> np.ndarray:
        Xe, Xed = self.goal(self.time)
        X1, X1d = self.X0 + self.Jt @ self.dq, self.Jt @ self.qd
        return -(self.K * (X1 - Xe) + self.B * (X1d - Xed))

    def ports(self):
        return dict(self._ports)

    def resolve(self, names):
        return list(names)

    def set_parameters(self, values):
        assert not values, values

    def initialize(self, start_time, stop_time=None):
        self.time = start_time

    def set_inputs(self, handle, values):
        for name, value in zip(handle, values):
            self.tau[int(name[4]) - 1] = value

    def _outputs(self) -> dict[str, float]:
        h = self.Jh @ self.dq
        values = np.concatenate([self.qd, self.X0 + self.Jt @ self.dq, [h[0]], self.Jt @ self.qd, [self.Jh[0] @ self.qd],
                                 [self.lam], h, self.Jh.ravel(), self.Jt.ravel(), self.hand_force()])
        names = [p for p, info in self._ports.items() if info.causality == "output"]
        return dict(zip(names, values))

    def get_outputs(self, handle):
        out = self._outputs()
        return np.array([out[p] for p in handle])

    def step(self, time, step_size):
        for _ in range(int(round(step_size / self.h_step))):
            generalized = self.tau + self.Jt.T @ self.hand_force() - self.D @ self.qd
            Hinv_Jh = np.linalg.solve(self.H, self.Jh.T)
            mu = -np.linalg.solve(self.Jh @ Hinv_Jh, self.Jh @ np.linalg.solve(self.H, generalized))
            qdd = np.linalg.solve(self.H, generalized + self.Jh.T @ mu)
            self.qd = self.qd + self.h_step * qdd          # semi-implicit Euler: J_h q' = 0 and J_h (q - q0) = 0 stay
            self.dq = self.dq + self.h_step * self.qd
            # lambda = -F_n, F_n = mu_1 the board's push on the tip along its normal; sensed with a lag
            self.lam += (1.0 - np.exp(-self.h_step / self.lag)) * (-mu[0] - self.lam)
            self.time += self.h_step

    def terminate(self):
        pass
