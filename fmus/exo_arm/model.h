/* exo_arm: internal state of one instance. Plain data only (see fmu_glue.h). */
#ifndef MODEL_H
#define MODEL_H

#include "model_vars.h"
#ifdef DIM_arms
#include "dual.h" /* exo_dual: two arms, the board and the pen (dual.c) */
#else
#include "chain.h"
#include "rng.h"

#include "arm_state.h" /* q, qd, x_hand, xd_hand, lagged sensor force */

typedef struct {
    Chain chain;             /* derived from the parameters at initialization */
    double x[NX];
    double f_noise[DIM_m];   /* this communication step's sensor-noise sample */
    Rng rng;
} ModelState;
#endif

#endif
