"""Independent reference of the adaptive BLF motion controller + force controller of
Li et al. 2018, "Asymmetric Bimanual Control of Dual-Arm Exoskeletons for
Human-Cooperative Manipulations", Sec. IV (eqs. 20-22) and Sec. V (eqs. 23, 27-33).
Written from the paper text only. numpy only.

Conventions (things the paper leaves open or prints inconsistently)
--------------------------------------------------------------------
1. Partition (Sec. IV, text before (21)).  q = [q1; q2], with q1 (n-l independent
   coordinates) = q[idx1] = drawing-arm shoulder flexion and elbow, q2 = q[idx2].
   By the implicit function theorem, h(q1, Omega(q1)) = 0 gives
   dh/dq1 + dh/dq2 dOmega/dq1 = 0, so dOmega/dq1 = -(dh/dq2)^-1 dh/dq1 and
   qdot = A qdot1 with A rows idx1 = I and rows idx2 = dOmega/dq1; then J_R A = 0.
   The task map is Xdot1 = Jt qdot = Jt A qdot1, so J1 = Jt A (2x2 here, n-l = 2);
   the paper's "J_R = diag[J1, J2]" is garbled and not used.  J1 is square, so the
   pseudo-inverse J1^+ in (23) is the plain inverse.
2. d(vartheta_1)/dt, needed only in Phi_1 = ||dvartheta_1/dt|| (Property 5.1, (29)),
   is not specified as a signal; we use a causal backward difference
   (vartheta_1(t) - vartheta_1(t-h))/h, set to zero at the first sample.
3. The adaptive law (after (29)) is continuous-time; we integrate it by explicit
   Euler.  The torque at sample k uses c_hat_k; afterwards
   c_hat_{k+1} = c_hat_k + h * c_hat_dot_k, with c_hat_dot_k from this sample's
   e2, Phi, beta1, omega_i(t), sigma_i(t).  omega_i = omega0/(t+1)^2 and
   sigma_i = sigma0/(t+1)^2 (Definition 5.1 example; Sec. VI uses 5/(t+1)^2, 2/(t+1)^2).
4. Motion torque.  The paper writes tau_m = A^{+T} T with A^+ = A (A^T A)^{-1}.
   A^+ is n x (n-l), so A^{+T} T is not even defined; the product that yields an
   n-vector with A^T tau_m = T (needed so that (22) sees the designed T) is
   tau_m = A^+ T = A (A^T A)^{-1} T.  That is what we use.
5. Force control (30)-(33).  From (20) with the constraint J_R qddot + Jdot_R qdot = 0
   one gets lambda = Z[N - tau] with N = (CA + H Adot) qdot1 + M_g + tau_d and
   Z = (J_R H^-1 J_R^T)^-1 J_R H^-1 (using J_R Adot = -Jdot_R A), i.e. (30).
   Since Z J_R^T = I, tau = tau_m + J_R^T tau_f (as printed) gives
   lambda = W - tau_f, W = Z[N - tau_m]  (this is (31) minus its stray tau_h), and
   with (32) this gives (1 - K_f) e_lambda = W - 2 lambda_d, NOT (33).  Moreover its
   fixed point is wrong: at e_lambda = 0, (32) gives tau_f = lambda_d, so lambda
   would be W - lambda_d, not lambda_d.
   (33), (K_f + 1) e_lambda = W, follows exactly when lambda = W + tau_f, i.e. when
   tau = tau_m - J_R^T tau_f.  Then the static balance is: the force-control torque
   -J_R^T tau_f is held by the constraint reaction J_R^T lambda, so lambda = tau_f.
   Plant mapping: the normal constraint row is Jn = Jh[0] (d(pen-tip height)/dq); the
   board pushes the pen out with F_n >= 0, the generalized contact force is
   Jn^T F_n, and the measured lam = -F_n (negative while pressing, like
   lambda_d = -2 N).  Matching Jn^T F_n = J_R^T lam gives J_R(normal row) = -Jn, so
   tau = tau_m - J_R^T tau_f = tau_m + Jn^T tau_f,
   tau_f = lambda_d - K_f (lam - lambda_d)                               (32).
   Check: tau_f = -2 gives Jn^T(-2), a push that lowers the pen tip -> presses the
   board with 2 N -> F_n = 2, lam = -2 = lambda_d.  (The result is the same if one
   keeps J_R = +Jn and flips the sign of lambda and lambda_d instead.)  Because
   A^T Jn^T = 0 (Jh A = 0) the force term does not disturb A^T tau = T.
6. Phi = [||dvartheta_1/dt||, ||qdot|| ||vartheta_1||, 1, 1] (4 entries; the paper's
   "in R^6" is a typo), with qdot all n = 5 joint rates as in Property 5.1.
Other typos ignored: the appendix writes eps instead of rho inside beta_1/2 and
e2 = qdot1 - dvartheta_1; we use Sec. V: e2 = qdot1 - vartheta_1 and rho in beta_1/2.
"""
import numpy as np


def _mat(K, m):
    K = np.asarray(K, float)
    return np.diag(K) if K.ndim == 1 else (K * np.eye(m) if K.ndim == 0 else K)


def partition_A(Jh, idx1, idx2):
    """Sec. IV: qdot = A(q1) qdot1, A rows idx1 = I, rows idx2 = -(dh/dq2)^-1 dh/dq1."""
    Jh = np.asarray(Jh, float)
    idx1, idx2 = list(idx1), list(idx2)
    n = Jh.shape[1]
    A = np.zeros((n, len(idx1)))
    A[idx1, :] = np.eye(len(idx1))
    A[idx2, :] = -np.linalg.solve(Jh[:, idx2], Jh[:, idx1])   # dOmega/dq1
    return A


class BimanualReference:
    def __init__(self, K1, K2, eps, rho, lam_max, lam_min, Gamma, Kf, lambda_d,
                 omega0, sigma0, idx1=(1, 2), idx2=(0, 3, 4)):
        self.idx1, self.idx2 = list(idx1), list(idx2)
        m = len(self.idx1)
        self.K1, self.K2 = _mat(K1, m), _mat(K2, m)
        self.eps, self.rho = float(eps), float(rho)
        self.lam_max, self.lam_min = float(lam_max), float(lam_min)
        self.Gamma = np.broadcast_to(np.asarray(Gamma, float), (4,)).copy()
        self.Kf, self.lambda_d = float(Kf), float(lambda_d)
        self.omega0, self.sigma0 = float(omega0), float(sigma0)
        self.c_hat = np.zeros(4)          # c_hat_i(0) = 0 (Sec. VI)
        self.theta_prev = None

    def step(self, t, h, q, qd, X1, X1d, X1d_dot, Jh, Jt, lam):
        qd = np.asarray(qd, float)
        Jh, Jt = np.asarray(Jh, float), np.asarray(Jt, float)
        A = partition_A(Jh, self.idx1, self.idx2)               # Sec. IV
        J1 = Jt @ A                                              # Xdot1 = J1 qdot1
        qd1 = qd[self.idx1]

        # (23) virtual input, e1 = X1 - X1d
        e1 = np.asarray(X1, float) - np.asarray(X1d, float)
        c1 = np.cos(np.pi * (e1 @ e1) / (2 * self.eps ** 2)) ** 2
        theta1 = np.linalg.solve(J1, -c1 * self.K1 @ e1 + np.asarray(X1d_dot, float))
        e2 = qd1 - theta1                                        # Sec. V
        # convention 2: backward difference
        dtheta1 = np.zeros_like(theta1) if self.theta_prev is None else (theta1 - self.theta_prev) / h

        # beta_1, beta_2 (Sec. V), Phi (convention 6), omega/sigma (Def. 5.1)
        s = e2 @ e2
        beta1 = np.cos(np.pi * self.lam_max * s / (2 * self.rho ** 2)) ** 2
        beta2 = np.cos(np.pi * self.lam_min * s / (2 * self.rho ** 2)) ** 2
        Phi = np.array([np.linalg.norm(dtheta1), np.linalg.norm(qd) * np.linalg.norm(theta1), 1.0, 1.0])
        omega = np.full(4, self.omega0 / (t + 1) ** 2)
        sigma = np.full(4, self.sigma0 / (t + 1) ** 2)
        ne2 = np.linalg.norm(e2)
        den = Phi * ne2 + beta1 * omega                          # Phi_i||e2|| + beta1 omega_i

        # (28), (29), (27)
        Ta = -beta1 * (J1.T @ e1) / c1 - beta2 * (self.K2 @ e2)
        Tb = -(beta2 / beta1) * np.sum(np.abs(self.c_hat) * Phi ** 2 / den) * e2
        T = Ta + Tb

        # convention 4: tau_m = A (A^T A)^-1 T, so A^T tau_m = T
        tau_m = A @ np.linalg.solve(A.T @ A, T)
        # (32) and convention 5: tau = tau_m + Jn^T tau_f, Jn = Jh[0] (= -J_R normal row)
        tau_f = self.lambda_d - self.Kf * (float(lam) - self.lambda_d)
        tau = tau_m + Jh[0] * tau_f

        # adaptive law (after (29)), explicit Euler (convention 3)
        c_dot = -self.Gamma * (sigma * self.c_hat - Phi ** 2 * ne2 ** 2 / (beta1 * den))
        self.c_hat = self.c_hat + h * c_dot
        self.theta_prev = theta1

        return dict(tau=tau, tau_m=tau_m, tau_f=tau_f, e1=e1, e2=e2, theta1=theta1,
                    dtheta1=dtheta1, T=T, Ta=Ta, Tb=Tb, beta1=beta1, beta2=beta2,
                    Phi=Phi, c_hat=self.c_hat.copy(), c_hat_dot=c_dot, A=A, J1=J1)
