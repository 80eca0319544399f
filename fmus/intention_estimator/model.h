/* intention_estimator: internal state of one instance. Plain data only. */
#ifndef MODEL_H
#define MODEL_H

#include "model_vars.h"

typedef struct {
    double th[DIM_m];     /* t^ (goal integration) or X^_r (adaptive) */
    double vel_lp[DIM_m]; /* low-passed td_hat, the derivative filter's state */
    double K[DIM_m], B[DIM_m], Xi[DIM_m];
} ModelState;

#endif
