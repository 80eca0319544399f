/* human_hand: internal state of one instance. Plain data only (see fmu_glue.h). */
#ifndef MODEL_H
#define MODEL_H

#include <stdint.h>

#include "model_vars.h"
#include "rng.h"

/* The visual-delay ring buffer holds this many samples: delays up to CAP - 1 steps. */
#define DELAY_CAPACITY 1024

typedef struct {
    double t[DIM_m], td[DIM_m], tdd[DIM_m];
} TargetSample;

typedef struct {
    TargetSample seen[DELAY_CAPACITY]; /* sample j = the target at t_j as seen, noise included */
    uint64_t next;                     /* index of the next sample to record */
    int delay_samples;
    double u_cmd[DIM_m];               /* muscle-force command, the integrated motor state */
    double motor_noise[DIM_m];         /* this communication point's standard-normal samples */
    double tremor_phase[DIM_m];
    double decay;                      /* exp(-K_a h), the activation's step response */
    double path_phase;                 /* limb impedance: X_e's angle on its circle */
    double dk_freq[DIM_m][3];          /* limb impedance: Delta K(t)'s seeded sinusoids, Hz */
    double dk_phase[DIM_m][3];
    Rng rng;
} ModelState;

#endif
