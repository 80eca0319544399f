/* blf_controller: internal state of one instance. Plain data only. The variant with
 * the dimension "l" (blf_dual, paper B's bimanual law) has its own state. */
#ifndef MODEL_H
#define MODEL_H

#include "model_vars.h"

#ifdef DIM_l
#include "bimanual.h"

typedef struct {
    BimanualParams p;    /* the law's constants, taken from the parameters at initialization */
    BimanualState law;   /* c_hat and the previous sample's vartheta_1 */
    int safe;            /* 0 while the law runs, else the latched BIM_* reason */
} ModelState;
#else
typedef struct {
    double theta[DIM_k]; /* adapted dynamic parameters, eq. (24) */
    double c_hat[4];     /* tan-BLF: adaptive robust bounds, paper B eq. (29) */
    double theta_f[2];   /* friction_regressor: the viscous coefficients' estimate */
    double k_d;          /* the barrier, K_i (r_safe^2 - r^2)^N */
} ModelState;

/* One evaluation of the law (model.c): the motion part, then the command. */
typedef struct {
    double cs1[2], cs2[2], cs12[2]; /* cos and sin of q1, q2 and q1 + q2, once per evaluation */
    double x[2], xd[2], J[2][2], Jinv[2][2], Jdot[2][2];
    double z[2], zd[2], norm_z, P, dP[2], d2P[2][2], V1, margin;
    double alpha[2], alphad[2], v[2], g[2];
    double Yd[2][DIM_k], f[2], tau_raw[2], tau[2];
    double Ydf[2][2]; /* friction_regressor: J^-T diag(qd_r), the viscous columns */
    double c_rate[4]; /* tan-BLF: c^_i' */
    int region, violation, saturated;
} Control;

/* A sub-step's evaluation of the motion, for the outputs computed right after it
 * (fmu_after_substeps); ready only when the last sub-step made it. */
#define MODEL_SCRATCH 1
typedef struct {
    Control motion;
    int ready;
} ModelScratch;
#endif

#endif
