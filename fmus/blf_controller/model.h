/* blf_controller: internal state of one instance. Plain data only. */
#ifndef MODEL_H
#define MODEL_H

#include "model_vars.h"

typedef struct {
    double theta[DIM_k]; /* adapted dynamic parameters, eq. (24) */
    double c_hat[4];     /* tan-BLF: adaptive robust bounds, paper B eq. (29) */
    double theta_f[2];   /* friction_regressor: the viscous coefficients' estimate */
    double k_d;          /* the barrier, K_i (r_safe^2 - r^2)^N */
} ModelState;

#endif
