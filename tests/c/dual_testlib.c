/* exo_dual's arms (fmus/exo_arm/dual_arms.c, both chain instantiations) and the relative
 * kinematics (relkin.c) as a plain C library for the tests, through ctypes. Compiled
 * against exo_dual's generated header by tests/reference_dual.py. Matrices row-major. */
#include <string.h>

#include "dual.h"
#include "relkin.h"

int tl_dims(int *nA, int *nB)
{
    *nA = NA;
    *nB = NB;
    return DIM_n;
}

size_t tl_size(void) { return sizeof(DualArms); }

int tl_setup(DualArms *d, const double *xyz, const double *rpy, const double *axis, const double *mass,
             const double *com, const double *inertia, const double *cuff, const double *pen_xyz,
             const double *pen_rpy, const double *board_xyz, const double *board_rpy, double board_mass,
             const double *board_com, const double *board_inertia, const double *gravity)
{
    return dual_setup(d, (const double(*)[3])xyz, (const double(*)[3])rpy, (const double(*)[3])axis, mass,
                      (const double(*)[3])com, (const double(*)[6])inertia, (const double(*)[3])cuff, pen_xyz,
                      pen_rpy, board_xyz, board_rpy, board_mass, board_com, board_inertia, gravity);
}

/* Per arm at (q, qd): M, C qd + G (RNEA with qdd = 0), the cuff point and its Jacobian. */
void tl_arms(const DualArms *d, const double *q, const double *qd, double *ML, double *nleL, double *cuffL,
             double *JcL, double *MR, double *nleR, double *cuffR, double *JcR)
{
    DualKin k;
    double zero[DIM_n];
    int r, i;
    memset(zero, 0, sizeof zero);
    dual_kinematics(d, q, &k);
    chain_crbaL(&d->left, &k.kl, ML);
    chain_rneaL(&d->left, &k.kl, qd, zero, nleL);
    chain_crbaR(&d->right, &k.kr, MR);
    chain_rneaR(&d->right, &k.kr, qd + NA, zero, nleR);
    for (r = 0; r < 3; r++) {
        cuffL[r] = k.kl.pe[r];
        cuffR[r] = k.kr.pe[r];
        for (i = 0; i < NA; i++) JcL[r * NA + i] = k.kl.J[r][i];
        for (i = 0; i < NB; i++) JcR[r * NB + i] = k.kr.J[r][i];
    }
}

/* The pen and board frames (world), their frame Jacobians and rates, paper B's
 * relative quantities and the drawing constraint. */
void tl_frames(const DualArms *d, const double *q, const double *qd, double *pen_p, double *pen_R, double *board_p,
               double *board_R, double *JA, double *JB, double *JAd, double *JBd, double *JR, double *JRd,
               double *x_co, double *a_co, double *h, double *Jh)
{
    DualKin k;
    double wo[3] = {0.0, 0.0, 0.0}, dp[3] = {0.0, 0.0, 0.0};
    int r, i;
    dual_kinematics(d, q, &k);
    dual_jacobian_dot(d, &k, qd, JAd, JBd);
    memcpy(pen_p, k.pen_p, sizeof k.pen_p);
    memcpy(pen_R, k.pen_R, sizeof k.pen_R);
    memcpy(board_p, k.board_p, sizeof k.board_p);
    memcpy(board_R, k.board_R, sizeof k.board_R);
    memcpy(JA, k.JA, sizeof k.JA);
    memcpy(JB, k.JB, sizeof k.JB);
    memcpy(x_co, k.x_co, sizeof k.x_co);
    memcpy(a_co, k.a_co, sizeof k.a_co);
    dual_relative_jacobian(&k, JR);
    for (r = 0; r < 3; r++) {
        for (i = 0; i < NB; i++) wo[r] += k.JB[(3 + r) * NB + i] * qd[NA + i];
        for (i = 0; i < NA; i++) dp[r] += k.JA[r * NA + i] * qd[i];
        for (i = 0; i < NB; i++) dp[r] -= k.JB[r * NB + i] * qd[NA + i];
    }
    relkin_jacobian_dot(NA, NB, k.board_R, k.x_co, wo, dp, k.JA, k.JB, JAd, JBd, JRd);
    relkin_constraint(DIM_n, k.x_co, k.a_co, JR, h, Jh);
}

/* Sec. IV: q2 = Omega(q1) by Newton (q in, out), and A(q1). */
int tl_omega(const DualArms *d, double *q, const int *idx1, const int *idx2, double tol, int max_iter)
{
    return relkin_solve_omega(DIM_n, 3, idx1, idx2, dual_constraint, (void *)d, q, tol, max_iter);
}

int tl_partition_A(const DualArms *d, const double *q, const int *idx1, const int *idx2, double *A)
{
    double h[3], Jh[3 * DIM_n];
    dual_constraint((void *)d, q, h, Jh);
    return relkin_partition_A(DIM_n, 3, idx1, idx2, Jh, A);
}
