/* The joint torques every variant applies the same way (model.c, dual.c): the motor's
 * clamp and the end stops. Needs fmu_glue.h (V) and the variable table's joint_q_min,
 * joint_q_max, limit_stiffness and limit_damping. */
#ifndef JOINTS_H
#define JOINTS_H

#include <math.h>

#include "fmu_glue.h"

static inline double saturate(double x, double limit) { return x > limit ? limit : (x < -limit ? -limit : x); }

/* end stops: a stiff spring-damper that only pushes out of the stop */
static inline double stop_torque(const Instance *c, int i, double q, double qd)
{
    double k = V(limit_stiffness), d = V(limit_damping);
    if (q < V(joint_q_min)[i]) return fmax(0.0, k * (V(joint_q_min)[i] - q) - d * qd);
    if (q > V(joint_q_max)[i]) return fmin(0.0, -k * (q - V(joint_q_max)[i]) - d * qd);
    return 0.0;
}

#endif
