#include "arm_checks.h"

#include <math.h>

int arm_inertia_physical(const double I[6])
{
    double ixx = I[0], ixy = I[1], ixz = I[2], iyy = I[3], iyz = I[4], izz = I[5];
    double det = ixx * (iyy * izz - iyz * iyz) - ixy * (ixy * izz - iyz * ixz) + ixz * (ixy * iyz - iyy * ixz);
    return ixx >= 0 && iyy >= 0 && izz >= 0 && ixx * iyy - ixy * ixy >= 0 && det >= -1e-18 && ixx + iyy >= izz &&
           iyy + izz >= ixx && izz + ixx >= iyy;
}

fmi2Status arm_validate(Instance *c)
{
    fmi2Status st = fmi2OK;
    double omega;
    int i;
    st = fmu_worst(st, fmu_require(c, V(friction_velocity) > 0.0, VR_friction_velocity, "must be > 0"));
    st = fmu_worst(st, fmu_require(c, V(hand_mass) > 0.0, VR_hand_mass, "must be > 0"));
    st = fmu_worst(st, fmu_require(c, V(cuff_stiffness) > 0.0, VR_cuff_stiffness, "must be > 0"));
    st = fmu_worst(st, fmu_require(c, V(sensor_lag) == 0.0 || V(sensor_lag) >= 0.5 * V(solver_step), VR_sensor_lag,
                                   "must be 0 (no lag) or at least half of solver_step, or RK4 is unstable"));
    for (i = 0; i < DIM_n; i++) {
        st = fmu_worst(st, fmu_require(c, V(joint_q_min)[i] < V(joint_q_max)[i], VR_joint_q_min + i,
                                       "must be less than the matching joint[i].q_max"));
        st = fmu_worst(st, fmu_require(c, V(joint_q0)[i] >= V(joint_q_min)[i] && V(joint_q0)[i] <= V(joint_q_max)[i],
                                       VR_joint_q0 + i, "the initial angle lies outside [q_min, q_max]"));
        st = fmu_worst(st, fmu_require(c, arm_inertia_physical(V(link_inertia)[i]), VR_link_inertia + 6 * i,
                                       "the link inertia is not physical (not positive semidefinite, or it violates "
                                       "the triangle inequality)"));
    }
    /* The hand on the cuff is the stiffest mode; RK4 needs omega h well inside its
     * stability limit (2.8) to stay accurate. */
    omega = sqrt(V(cuff_stiffness) / V(hand_mass));
    if (st <= fmi2Warning && omega * V(solver_step) > 0.5) {
        LOG_ERROR(c, "parameter %s: %g N/m on a %g kg hand oscillates at %g rad/s; solver_step = %g s is too "
                     "coarse for RK4 (need solver_step <= %g s)", fmu_var_name(VR_cuff_stiffness),
                  V(cuff_stiffness), V(hand_mass), omega, V(solver_step), 0.5 / omega);
        st = fmi2Error;
    }
    return st;
}
