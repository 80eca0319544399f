/* exo_dual: both arms, the pen and the board (dual.h). Set-up and kinematics, shared by
 * the FMU (dual.c) and the tests' ctypes library. Empty in the other variants. */
#include "model_vars.h"
#ifdef DIM_arms
#include <math.h>
#include <string.h>

#include "dual.h"
#include "mat3.h"
#include "relkin.h"

static void sym3(const double v[6], double I[9])
{
    I[0] = v[0]; I[1] = v[1]; I[2] = v[2];
    I[3] = v[1]; I[4] = v[3]; I[5] = v[4];
    I[6] = v[2]; I[7] = v[4]; I[8] = v[5];
}

/* Each chain turns its body frames so that the joint axis is z (chain.c); a frame given
 * in the URDF link frame is stored in the turned frame: v_turned = T v_urdf with T the
 * transpose of that turn. chain_setup applies T to the end-effector offset, so T's
 * columns are the offsets it stores for the unit vectors. */
#define TURN_OF(setup, ChainT)                                                                          \
    static void turn_##ChainT(const double xyz[][3], const double rpy[][3], const double axis[][3],    \
                              const double mass[], const double com[][3], const double inertia[][6],   \
                              const double gravity[3], double T[9])                                    \
    {                                                                                                   \
        ChainT tmp;                                                                                     \
        int k, r;                                                                                       \
        for (k = 0; k < 3; k++) {                                                                       \
            double e[3] = {0.0, 0.0, 0.0};                                                              \
            e[k] = 1.0;                                                                                 \
            setup(&tmp, xyz, rpy, axis, mass, com, inertia, e, gravity);                                \
            for (r = 0; r < 3; r++) T[r * 3 + k] = tmp.ee[r];                                           \
        }                                                                                               \
    }
TURN_OF(chain_setupL, ChainL)
TURN_OF(chain_setupR, ChainR)

int dual_setup(DualArms *d, const double xyz[DIM_n][3], const double rpy[DIM_n][3], const double axis[DIM_n][3],
               const double mass[DIM_n], const double com[DIM_n][3], const double inertia[DIM_n][6],
               const double cuff[2][3], const double pen_xyz[3], const double pen_rpy[3], const double board_xyz[3],
               const double board_rpy[3], double board_mass, const double board_com[3],
               const double board_inertia[6], const double gravity[3])
{
    double mR[NB], comR[NB][3], inR[NB][6], Rb[9], Rp[9], T[9], Tt[9], c_link[3], Ib[9], tmp[9];
    int bad, k, r, last = NB - 1;
    /* the board merged into the right arm's last link (URDF link frame) */
    memcpy(mR, mass + NA, sizeof mR);
    memcpy(comR, com + NA, sizeof comR);
    memcpy(inR, inertia + NA, sizeof inR);
    rpy_matrix(board_rpy, Rb);
    mat_vec(Rb, board_com, c_link);
    for (k = 0; k < 3; k++) c_link[k] += board_xyz[k];
    sym3(board_inertia, Ib);
    mat_mul(Rb, Ib, tmp);
    transpose(Rb, T);
    mat_mul(tmp, T, Ib); /* the board's inertia about its COM, link axes */
    {
        double m1 = mR[last], m = m1 + board_mass, c[3], I1[9], Itot[9];
        for (k = 0; k < 3; k++) c[k] = m > 0.0 ? (m1 * comR[last][k] + board_mass * c_link[k]) / m : comR[last][k];
        sym3(inR[last], I1);
        for (r = 0; r < 9; r++) Itot[r] = I1[r] + Ib[r];
        for (k = 0; k < 2; k++) { /* parallel axes to the composite COM */
            const double mk = k == 0 ? m1 : board_mass, *ck = k == 0 ? comR[last] : c_link;
            double dv[3] = {ck[0] - c[0], ck[1] - c[1], ck[2] - c[2]}, dd = dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2];
            for (r = 0; r < 9; r++) Itot[r] += mk * ((r % 4 == 0 ? dd : 0.0) - dv[r / 3] * dv[r % 3]);
        }
        mR[last] = m;
        memcpy(comR[last], c, sizeof c);
        inR[last][0] = Itot[0]; inR[last][1] = Itot[1]; inR[last][2] = Itot[2];
        inR[last][3] = Itot[4]; inR[last][4] = Itot[5]; inR[last][5] = Itot[8];
    }
    bad = chain_setupL(&d->left, xyz, rpy, axis, mass, com, inertia, cuff[0], gravity);
    if (bad) return bad;
    bad = chain_setupR(&d->right, xyz + NA, rpy + NA, axis + NA, mR, (const double(*)[3])comR,
                       (const double(*)[6])inR, cuff[1], gravity);
    if (bad) return NA + bad;
    /* the pen frame in the left arm's turned last frame */
    turn_ChainL(xyz, rpy, axis, mass, com, inertia, gravity, T);
    mat_vec(T, pen_xyz, d->pen_p);
    rpy_matrix(pen_rpy, Rp);
    mat_mul(T, Rp, d->pen_R);
    /* the board frame, COM and inertia in the right arm's turned last frame */
    turn_ChainR(xyz + NA, rpy + NA, axis + NA, mR, (const double(*)[3])comR, (const double(*)[6])inR, gravity, T);
    mat_vec(T, board_xyz, d->board_p);
    mat_mul(T, Rb, d->board_R);
    mat_vec(T, c_link, d->board_c);
    mat_mul(T, Ib, tmp);
    transpose(T, Tt);
    mat_mul(tmp, Tt, d->board_I);
    d->board_m = board_mass;
    return 0;
}

void dual_axes_left(const ChainKinL *k, double z[NA][3], double o[NA][3])
{
    int i, r;
    for (i = 0; i < NA; i++)
        for (r = 0; r < 3; r++) {
            z[i][r] = k->Rw[i][r * 3 + 2];
            o[i][r] = k->ow[i][r];
        }
}

void dual_axes_right(const ChainKinR *k, double z[NB][3], double o[NB][3])
{
    int i, r;
    for (i = 0; i < NB; i++)
        for (r = 0; r < 3; r++) {
            z[i][r] = k->Rw[i][r * 3 + 2];
            o[i][r] = k->ow[i][r];
        }
}

void dual_kinematics(const DualArms *d, const double q[DIM_n], DualKin *k)
{
    double zl[NA][3], ol[NA][3], zr[NB][3], orr[NB][3], dp[3], Rbt[9], a[3];
    int r;
    chain_kinematicsL(&d->left, q, &k->kl);
    chain_kinematicsR(&d->right, q + NA, &k->kr);
    mat_vec(k->kl.Rw[NA - 1], d->pen_p, k->pen_p);
    mat_vec(k->kr.Rw[NB - 1], d->board_p, k->board_p);
    for (r = 0; r < 3; r++) {
        k->pen_p[r] += k->kl.ow[NA - 1][r];
        k->board_p[r] += k->kr.ow[NB - 1][r];
    }
    mat_mul(k->kl.Rw[NA - 1], d->pen_R, k->pen_R);
    mat_mul(k->kr.Rw[NB - 1], d->board_R, k->board_R);
    dual_axes_left(&k->kl, zl, ol);
    dual_axes_right(&k->kr, zr, orr);
    relkin_frame_jacobian(NA, (const double(*)[3])zl, (const double(*)[3])ol, k->pen_p, k->JA);
    relkin_frame_jacobian(NB, (const double(*)[3])zr, (const double(*)[3])orr, k->board_p, k->JB);
    for (r = 0; r < 3; r++) dp[r] = k->pen_p[r] - k->board_p[r];
    transpose(k->board_R, Rbt);
    mat_vec(Rbt, dp, k->x_co);
    a[0] = k->pen_R[2];
    a[1] = k->pen_R[5];
    a[2] = k->pen_R[8];
    mat_vec(Rbt, a, k->a_co);
}

void dual_jacobian_dot(const DualArms *d, const DualKin *k, const double qd[DIM_n], double JAd[6 * NA],
                       double JBd[6 * NB])
{
    double zl[NA][3], ol[NA][3], zr[NB][3], orr[NB][3];
    (void)d;
    dual_axes_left(&k->kl, zl, ol);
    dual_axes_right(&k->kr, zr, orr);
    relkin_frame_jacobian_dot(NA, (const double(*)[3])zl, (const double(*)[3])ol, k->pen_p, qd, JAd);
    relkin_frame_jacobian_dot(NB, (const double(*)[3])zr, (const double(*)[3])orr, k->board_p, qd + NA, JBd);
}

void dual_relative_jacobian(const DualKin *k, double JR[6 * DIM_n])
{
    relkin_jacobian(NA, NB, k->board_R, k->x_co, k->JA, k->JB, JR);
}

void dual_constraint(void *ctx, const double *q, double *h, double *Jh)
{
    DualKin k;
    double JR[6 * DIM_n];
    dual_kinematics((const DualArms *)ctx, q, &k);
    dual_relative_jacobian(&k, JR);
    relkin_constraint(DIM_n, k.x_co, k.a_co, JR, h, Jh);
}
#endif
