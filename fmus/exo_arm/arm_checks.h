/* The parameter checks every exo_arm variant shares (model.c, dual.c add their own). */
#ifndef ARM_CHECKS_H
#define ARM_CHECKS_H

#include "fmu_glue.h"

/* A rigid body's inertia [ixx, ixy, ixz, iyy, iyz, izz]: positive semidefinite, and its
 * principal moments obey the triangle inequality. */
int arm_inertia_physical(const double I[6]);

/* The friction smoothing, the hand and cuff, the sensor lag, each joint's limits, start
 * angle and link inertia, and the cuff's mode against RK4 at solver_step. */
fmi2Status arm_validate(Instance *c);

#endif
