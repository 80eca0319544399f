"""Paper B's conventional baseline (Sec. VI: impedance control with M_d = diag(0, 0),
B_d = diag(7, 6), K_d = diag(0.1, 0.1)) on the board plane, with the same force loop as
the proposed law, written from the paper's description:

    F = -B_d (X1' - X1d') - K_d (X1 - X1d),  X1' = J1 qd1        (the rendered impedance)
    tau = A (A^T A)^-1 J1^T F + Jn^T (lambda_d - K_f (lambda - lambda_d))   ((32), bimanual_law's sign)

with A and J1 = Jt A from the partition of Sec. IV (bimanual_law.partition_A)."""
import numpy as np

from paper_reference.bimanual_law import partition_A


def conventional_tau(qd, X1, X1d, X1d_dot, Jh, Jt, lam, B_d, K_d, Kf, lambda_d, idx1=(1, 2), idx2=(0, 3, 4)):
    A = partition_A(Jh, idx1, idx2)
    J1 = Jt @ A
    F = -np.asarray(B_d) * (J1 @ np.asarray(qd)[list(idx1)] - X1d_dot) - np.asarray(K_d) * (X1 - X1d)
    tau_f = lambda_d - Kf * (lam - lambda_d)
    return A @ np.linalg.solve(A.T @ A, J1.T @ F) + np.asarray(Jh)[0] * tau_f
