#include "rk4.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

fmi2Status rk4_substep(Instance *c, double h, double *x, int nx, Rk4Derivative f)
{
    double k1[RK4_MAX_STATE], k2[RK4_MAX_STATE], k3[RK4_MAX_STATE], k4[RK4_MAX_STATE];
    double tmp[RK4_MAX_STATE], next[RK4_MAX_STATE];
    int j;
    f(c, x, k1);
    for (j = 0; j < nx; j++) tmp[j] = x[j] + 0.5 * h * k1[j];
    f(c, tmp, k2);
    for (j = 0; j < nx; j++) tmp[j] = x[j] + 0.5 * h * k2[j];
    f(c, tmp, k3);
    for (j = 0; j < nx; j++) tmp[j] = x[j] + h * k3[j];
    f(c, tmp, k4);
    for (j = 0; j < nx; j++) {
        next[j] = x[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        if (!isfinite(next[j])) {
            char what[32];
            snprintf(what, sizeof what, "state x[%d]", j + 1);
            return fmu_discard_nonfinite(c, what, next[j]);
        }
    }
    memcpy(x, next, (size_t)nx * sizeof *x);
    return fmi2OK;
}
