/* blf_controller: internal state of one instance. Plain data only. The variant with
 * the dimension "l" (blf_dual, paper B's bimanual law) has its own state. */
#ifndef MODEL_H
#define MODEL_H

#include "model_vars.h"

#ifdef DIM_l
#include "bimanual.h"

typedef struct {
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
#endif

#endif
