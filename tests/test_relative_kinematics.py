"""Paper B's relative kinematics as the C module fmus/common/relkin.c computes them on
exo_dual's arms (through tests/c/dual_testlib.c), against pinocchio's frame placements
of the two URDFs: J_R of eq. (1) by central differences of the relative position and
rotation, its time derivative, R_A, P and Q of eqs. (1)-(2), and Sec. IV's partition
q = [q1, Omega(q1)] with A(q1) and J_R A = 0 on the constraint manifold."""
import ctypes

import numpy as np
import pinocchio as pin
import pytest

from reference_dual import DualLib, PinArms, _ptr, defaults

EPS = 1e-6
# central differences at 1e-6: truncation ~1e-12, rounding ~1e-10 (measured worst 9e-11 on
# J_R, 2e-10 on dJ_R/dt); the bound
TOL_FD = 1e-7
TOL_MANIFOLD = 1e-12  # |h| after Newton, and J_h A (rounding: measured ~1e-16)
# q1 = the left shoulder flexion and elbow (paper B Table II's "shoulder" and "elbow" joints); q2 = the left
# shoulder abduction, the right elbow and pronation: dh/dq2 has condition number 5.3 at q0 (with q2 = the
# left elbow and the right arm it is 68: both elbows tilt the pen about the same axis)
Q1, Q2 = [1, 2], [0, 3, 4]


@pytest.fixture(scope="module")
def arms():
    return DualLib(), PinArms()


def relative_pin(ref, q):
    """chi_co and the rotation of the pen frame relative to the board, A_o^T A_c."""
    return ref.relative(q)


def random_states(n, count, seed):
    rng = np.random.default_rng(seed)
    q0 = defaults()["joint.q0"]
    return [(q0 + rng.uniform(-0.6, 0.6, n), rng.normal(0.0, 1.0, n)) for _ in range(count)]


def test_relative_jacobian_against_finite_differences(arms):
    lib, ref = arms
    worst = worst_dot = 0.0
    for q, qd in random_states(lib.n, 100, 1):
        got = lib.frames(q, qd)
        # chi_co from the FMU's kinematics equals pinocchio's
        chi, R = relative_pin(ref, q)
        np.testing.assert_allclose(got["x_co"], chi, rtol=0, atol=1e-14)
        fd = np.zeros((6, lib.n))
        for j in range(lib.n):
            e = np.zeros(lib.n)
            e[j] = EPS
            (cp, Rp), (cm, Rm) = relative_pin(ref, q + e), relative_pin(ref, q - e)
            fd[:3, j] = (cp - cm) / (2 * EPS)
            fd[3:, j] = pin.log3(Rp @ Rm.T) / (2 * EPS)  # R_co' = S(w_co) R_co: w_co in board coordinates
        worst = max(worst, np.max(np.abs(got["JR"] - fd)))
        # dJ_R/dt along qd
        fd_dot = (lib.frames(q + EPS * qd, qd)["JR"] - lib.frames(q - EPS * qd, qd)["JR"]) / (2 * EPS)
        worst_dot = max(worst_dot, np.max(np.abs(got["JRd"] - fd_dot)))
    print(f"J_R against central differences of pinocchio's placements: {worst:.2e}; dJ_R/dt: {worst_dot:.2e}")
    assert worst <= TOL_FD
    assert worst_dot <= TOL_FD


def test_RA_P_Q_are_paper_b_eqs_1_and_2(arms):
    lib, ref = arms
    lib.lib.relkin_RA.argtypes = [ctypes.POINTER(ctypes.c_double)] * 2
    for q, qd in random_states(lib.n, 20, 2):
        f = lib.frames(q, qd)
        Ro, chi = np.ascontiguousarray(f["board_R"]), np.ascontiguousarray(f["x_co"])
        RA, P, Q = np.zeros((6, 6)), np.zeros((6, 6)), np.zeros((6, 6))
        lib.lib.relkin_RA(_ptr(Ro), _ptr(RA))
        lib.lib.relkin_P(_ptr(Ro), _ptr(chi), _ptr(P))
        # chi_ho: the right hand (its cuff point) in board coordinates
        hand = ref.dR.oMf[ref.cuffR].translation if ref.placements(q) else None
        chi_ho = np.ascontiguousarray(Ro.T @ (hand - f["board_p"]))
        lib.lib.relkin_Q(_ptr(Ro), _ptr(chi_ho), _ptr(Q))
        S = pin.skew(Ro @ chi)
        np.testing.assert_allclose(RA, np.block([[Ro, np.zeros((3, 3))], [np.zeros((3, 3)), Ro]]), atol=1e-15)
        np.testing.assert_allclose(P, np.block([[np.eye(3), -S], [np.zeros((3, 3)), np.eye(3)]]), atol=1e-15)
        # eq. (1): Xd_co = R_A^-1 Xd_c - R_A^-1 P Xd_o, with pinocchio's frame velocities
        nA = lib.nA
        pin.forwardKinematics(ref.L, ref.dL, q[:nA], qd[:nA])
        pin.forwardKinematics(ref.R, ref.dR, q[nA:], qd[nA:])
        vc = pin.getFrameVelocity(ref.L, ref.dL, ref.pen, pin.LOCAL_WORLD_ALIGNED).vector
        vo = pin.getFrameVelocity(ref.R, ref.dR, ref.board, pin.LOCAL_WORLD_ALIGNED).vector
        Xd_co = np.linalg.solve(RA, vc) - np.linalg.solve(RA, P @ vo)
        np.testing.assert_allclose(f["JR"] @ qd, Xd_co, rtol=0, atol=1e-13)
        # eq. (2): Xd_h = Q Xd_o for the hand, a point of the board's body
        pin.updateFramePlacements(ref.R, ref.dR)
        vh = pin.getFrameVelocity(ref.R, ref.dR, ref.cuffR, pin.LOCAL_WORLD_ALIGNED).vector
        np.testing.assert_allclose(Q @ vo, vh, rtol=0, atol=1e-13)


def test_partition_omega_and_A_on_the_constraint_manifold(arms):
    lib, ref = arms
    rng = np.random.default_rng(3)
    q_start = defaults()["joint.q0"]
    worst_h = worst_JA = worst_A = worst_sel = 0.0
    for _ in range(50):
        q = q_start.copy()
        q[Q1] += rng.uniform(-0.15, 0.15, 2)
        it, q = lib.omega(q, Q1, Q2)
        assert it >= 0, "Newton did not converge"
        f = lib.frames(q, np.zeros(lib.n))
        worst_h = max(worst_h, np.max(np.abs(f["h"])))
        A = lib.partition_A(q, Q1, Q2)
        np.testing.assert_array_equal(A[Q1], np.eye(2))
        worst_JA = max(worst_JA, np.max(np.abs(f["Jh"] @ A)))
        # on the manifold the constrained rows of J_R are rows 3, 5 and -4 (relkin.h)
        sel = np.vstack([f["JR"][2], f["JR"][4], -f["JR"][3]])
        worst_sel = max(worst_sel, np.max(np.abs(sel @ A)))
        # A = dq/dq1 against central differences of Omega
        fd = np.zeros((lib.n, 2))
        for j in range(2):
            qp, qm = q.copy(), q.copy()
            qp[Q1[j]] += EPS
            qm[Q1[j]] -= EPS
            fd[:, j] = (lib.omega(qp, Q1, Q2)[1] - lib.omega(qm, Q1, Q2)[1]) / (2 * EPS)
        worst_A = max(worst_A, np.max(np.abs(A - fd)))
        # the relative velocity J_R A qd1 has no normal and no tilting component: the
        # pen slides over the board, perpendicular to it
        assert np.linalg.norm(f["JR"][:2] @ A) > 0.05  # it does slide
    print(f"|h| after Newton {worst_h:.1e}; |J_h A| {worst_JA:.1e}; |S J_R A| {worst_sel:.1e}; "
          f"A against differences of Omega {worst_A:.1e}")
    assert worst_h <= TOL_MANIFOLD
    assert worst_JA <= TOL_MANIFOLD
    assert worst_sel <= TOL_MANIFOLD
    assert worst_A <= TOL_FD


def test_the_solver_pivots_past_a_zero_leading_entry(arms):
    """relkin_solve (partial pivoting, several right-hand sides) against numpy on systems
    whose diagonal holds zeros: the partition's dh/dq2 and J_1 are well conditioned but
    nothing keeps their leading entries away from zero (a joint that does not move the
    pen's height), where elimination without the largest pivot divides by it."""
    lib, _ = arms
    lib.lib.relkin_solve.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double),
                                     ctypes.c_int]
    rng = np.random.default_rng(4)
    worst = 0.0
    for l in (2, 3, 6):
        for _ in range(50):
            M = rng.normal(0, 1, (l, l))
            M[np.diag_indices(l)] = 0.0
            if np.linalg.cond(M) > 100:
                continue
            b = rng.normal(0, 1, (l, 2))
            Mc, x = M.copy(), b.copy()  # solved in place
            assert lib.lib.relkin_solve(l, _ptr(Mc), _ptr(x), 2) == 0, "refused a regular system as singular"
            worst = max(worst, np.max(np.abs(x - np.linalg.solve(M, b))))
    singular = np.ascontiguousarray(np.array([[1.0, 2.0], [2.0, 4.0]]))
    assert lib.lib.relkin_solve(2, _ptr(singular), _ptr(np.zeros(2)), 1) == -1
    print(f"relkin_solve against numpy: worst {worst:.1e}")
    assert worst < 1e-12  # condition number below 100: rounding is ~1e-14
