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

/* One evaluation of the coupled dynamics at a state (model.c). */
typedef struct {
    ChainKin kin;
    double xd[DIM_m];          /* end-effector velocity */
    double f_cuff[DIM_m];      /* hand on end effector */
    double viscous[DIM_n], coulomb[DIM_n], stop[DIM_n]; /* the joints' passive torques */
    double tau_applied[DIM_n];
    double qdd[DIM_n];
    double xdd_hand[DIM_m];
} Eval;

/* The evaluation the outputs were last computed from, for the next sub-step's first
 * stage when nothing but the inputs has changed since (fmu_generation). */
#define MODEL_SCRATCH 1
typedef struct {
    Eval at_state;
    uint64_t generation;
    int valid;               /* made at the current state; a sub-step clears it */
    int reuse;               /* during a sub-step: its first stage takes at_state's passive part */
} ModelScratch;
#endif

#endif
