"""A planar 2R arm in the eight base parameters the blf_controller documents
(``fmus/blf_controller/doc.html``, "The regressor"), derived here by Lagrange:

    theta = [Izz1o + Izz2o + m2 l1^2, m2 l1 cx2, m2 l1 cy2, Izz2o,
             m1 cx1 + m2 l1, m1 cy1, m2 cx2, m2 cy2]

Link i turns about z at joint i; its centre of mass is (cxi, cyi) in its own frame and
Izzio its z inertia about its joint axis. With c2 = cos q2, s2 = sin q2:

    M11 = th1 + 2 (th2 c2 - th3 s2),  M12 = th4 + th2 c2 - th3 s2,  M22 = th4
    C   = [[-h qd2, -h (qd1 + qd2)], [h qd1, 0]],  h = th2 s2 + th3 c2   (Christoffel)
    U   = -g . (R(q1) [th5, th6] + R(q1 + q2) [th7, th8]),  G = dU/dq

with g the in-plane gravity acceleration. Paper A eq. (14)'s task-space terms follow
from J: Mx = J^-T M J^-1, Cx = J^-T (C - M J^-1 Jdot) J^-1, Gx = J^-T G. The regressor
of eqs. (15), (22)-(23) is linear in theta, so its columns are the dynamics evaluated on
unit parameter vectors."""
from __future__ import annotations

import numpy as np


def _rot(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


_S = np.array([[0.0, -1.0], [1.0, 0.0]])  # d/dphi R(phi) = R(phi) S


class PlanarArm:
    def __init__(self, lengths, theta, gravity=(0.0, 0.0)):
        self.l1, self.l2 = (float(v) for v in lengths)
        self.theta = np.asarray(theta, dtype=float)
        self.g = np.asarray(gravity, dtype=float)

    # ------------------------------------------------------------ kinematics, paper A (12)-(13)
    def fk(self, q) -> np.ndarray:
        q1, q12 = q[0], q[0] + q[1]
        return np.array([self.l1 * np.cos(q1) + self.l2 * np.cos(q12), self.l1 * np.sin(q1) + self.l2 * np.sin(q12)])

    def jacobian(self, q) -> np.ndarray:
        q1, q12 = q[0], q[0] + q[1]
        return np.array([[-self.l1 * np.sin(q1) - self.l2 * np.sin(q12), -self.l2 * np.sin(q12)],
                         [self.l1 * np.cos(q1) + self.l2 * np.cos(q12), self.l2 * np.cos(q12)]])

    def jdot(self, q, qd) -> np.ndarray:
        q1, q12, w1, w12 = q[0], q[0] + q[1], qd[0], qd[0] + qd[1]
        return np.array([[-self.l1 * np.cos(q1) * w1 - self.l2 * np.cos(q12) * w12, -self.l2 * np.cos(q12) * w12],
                         [-self.l1 * np.sin(q1) * w1 - self.l2 * np.sin(q12) * w12, -self.l2 * np.sin(q12) * w12]])

    # ------------------------------------------------------------ dynamics, paper A (10)
    @staticmethod
    def mass(q, th) -> np.ndarray:
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        m12 = th[3] + th[1] * c2 - th[2] * s2
        return np.array([[th[0] + 2 * (th[1] * c2 - th[2] * s2), m12], [m12, th[3]]])

    @staticmethod
    def coriolis(q, qd, th) -> np.ndarray:
        h = th[1] * np.sin(q[1]) + th[2] * np.cos(q[1])
        return np.array([[-h * qd[1], -h * (qd[0] + qd[1])], [h * qd[0], 0.0]])

    def gravity_torque(self, q, th) -> np.ndarray:
        a, b = np.array([th[4], th[5]]), np.array([th[6], th[7]])
        ra, rb = _rot(q[0]) @ _S @ a, _rot(q[0] + q[1]) @ _S @ b
        return np.array([-self.g @ (ra + rb), -self.g @ rb])

    def joint_dynamics(self, q, qd, qrd, qrdd, th=None) -> np.ndarray:
        """M(q) qrdd + C(q, qd) qrd + G(q), linear in th."""
        th = self.theta if th is None else th
        return self.mass(q, th) @ qrdd + self.coriolis(q, qd, th) @ qrd + self.gravity_torque(q, th)

    def joint_regressor(self, q, qd, qrd, qrdd) -> np.ndarray:
        """Y_q with Y_q th = M qrdd + C qrd + G (2 x 8): the same formulas on each unit
        parameter vector, written out column by column (the dynamics are linear in th)."""
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        a, b = qrdd
        Y = np.zeros((2, 8))
        Y[:, 0] = [a, 0.0]                                   # M from th1
        Y[:, 1] = [2 * c2 * a + c2 * b, c2 * a]              # M from th2 ...
        Y[:, 2] = [-2 * s2 * a - s2 * b, -s2 * a]            # ... and th3
        Y[:, 3] = [b, a + b]                                 # M from th4
        for col, h in ((1, s2), (2, c2)):                    # C with h = th2 s2 + th3 c2
            Y[:, col] += [-h * qd[1] * qrd[0] - h * (qd[0] + qd[1]) * qrd[1], h * qd[0] * qrd[0]]
        for col in range(4, 8):
            e = np.zeros(8)
            e[col] = 1.0
            Y[:, col] = self.gravity_torque(q, e)
        return Y

    def task_regressor(self, q, qd, alpha, alpha_dot) -> np.ndarray:
        """Y_d of paper A eqs. (22)-(23), Y_d th = Mx alpha_dot + Cx alpha + Gx. With
        Mx, Cx, Gx of eq. (14) this is J^-T Y_q(qd_r, qdd_r), qd_r = J^-1 alpha,
        qdd_r = J^-1 (alpha_dot - Jdot qd_r); ``task_regressor_literal`` builds it from
        Mx, Cx, Gx themselves, and a test checks that the two agree."""
        Ji = np.linalg.inv(self.jacobian(q))
        qrd = Ji @ alpha
        qrdd = Ji @ (alpha_dot - self.jdot(q, qd) @ qrd)
        return Ji.T @ self.joint_regressor(q, qd, qrd, qrdd)

    def task_regressor_literal(self, q, qd, alpha, alpha_dot) -> np.ndarray:
        """Y_d computed literally from Mx, Cx, Gx of eq. (14) (with J^-1: the arm is square)."""
        J = self.jacobian(q)
        Ji = np.linalg.inv(J)
        Jd = self.jdot(q, qd)
        cols = []
        for e in np.eye(8):
            M, C, G = self.mass(q, e), self.coriolis(q, qd, e), self.gravity_torque(q, e)
            Mx = Ji.T @ M @ Ji
            Cx = Ji.T @ (C - M @ Ji @ Jd) @ Ji
            Gx = Ji.T @ G
            cols.append(Mx @ alpha_dot + Cx @ alpha + Gx)
        return np.column_stack(cols)
