/* target: internal state of one instance. Plain data only (see fmu_glue.h). */
#ifndef MODEL_H
#define MODEL_H

#include "model_vars.h"

#define MAX_SINES 16
#define MAX_TABLE_ROWS 1024

typedef struct {
    double freq[DIM_m][MAX_SINES];   /* rad/s */
    double phase[DIM_m][MAX_SINES];
    int rows;
    double time[MAX_TABLE_ROWS];
    double pos[DIM_m][MAX_TABLE_ROWS];
    double second[DIM_m][MAX_TABLE_ROWS]; /* natural cubic spline: second derivatives at the knots */
} ModelState;

#endif
