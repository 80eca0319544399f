/* One classical Runge-Kutta step of a model's state, shared by the single arm (model.c)
 * and the two arms (dual.c). */
#ifndef RK4_H
#define RK4_H

#include "fmu_glue.h"

#define RK4_MAX_STATE 64

typedef void (*Rk4Derivative)(const Instance *c, const double *x, double *dx);

/* x <- x + h (k1 + 2 k2 + 2 k3 + k4) / 6 for the nx states, or fmi2Discard with x untouched
 * (fmu_discard_nonfinite names the state) if the step would leave a non-finite state. */
fmi2Status rk4_substep(Instance *c, double h, double *x, int nx, Rk4Derivative f);

#endif
