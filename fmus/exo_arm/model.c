/* exo_arm: one exoskeleton arm with its wearer's hand strapped on.
 *
 * The arm's rigid-body dynamics (paper A eq. (10), paper B eq. (20)), the hand
 * point mass of paper A eq. (3) and the cuff spring-damper between them are
 * integrated together by RK4: the cuff is far too stiff to be split across FMUs
 * (see docs/physics.md, "The measurement that set the rule").
 *
 * Sign convention, used everywhere: f_cuff = K_c (x_hand - x) + B_c (xd_hand - xd)
 * is the force of the hand ON the end effector, in the base frame. The arm feels
 * J^T f_cuff; the hand feels -f_cuff:
 *     M(q) qdd + C qd + G = sat(tau) - tau_friction + tau_stop + J^T f_cuff
 *     m_h xdd_hand = u - f_cuff + m_h g
 * So paper A's f_e in eq. (14) is +f_sensor, and in eq. (3) it is -f_sensor. */
#include <math.h>
#include <string.h>

#include "fmu_glue.h"
#include "arm_checks.h"
#include "joints.h"
#include "rk4.h"

#if NX > RK4_MAX_STATE
#error "the state is larger than rk4.c's scratch arrays"
#endif

#ifndef DIM_arms /* exo_arm and exo_arm5; exo_dual's hooks are in dual.c */
#define N DIM_n
#define M DIM_m

/* What the state alone gives: the kinematics, the cuff force and the joints' passive
 * torques (friction, end stops). */
static void passive(const Instance *c, const double x[NX], Eval *e)
{
    const double *q = x + IX_Q, *qd = x + IX_QD, *xh = x + IX_XH, *xdh = x + IX_XDH;
    int i, k;
    chain_kinematics(&S(chain), q, &e->kin);
    for (k = 0; k < M; k++) {
        e->xd[k] = 0.0;
        for (i = 0; i < N; i++) e->xd[k] += e->kin.J[k][i] * qd[i];
        e->f_cuff[k] = V(cuff_stiffness) * (xh[k] - e->kin.pe[k]) + V(cuff_damping) * (xdh[k] - e->xd[k]);
    }
    for (i = 0; i < N; i++) {
        e->viscous[i] = V(joint_viscous)[i] * qd[i];
        e->coulomb[i] = V(joint_coulomb)[i] * tanh(qd[i] / V(friction_velocity));
        e->stop[i] = stop_torque(c, i, q[i], qd[i]);
    }
}

/* The accelerations, from the passive part and the inputs tau and u. */
static void active(const Instance *c, const double x[NX], Eval *e)
{
    const double *qd = x + IX_QD;
    double tau[N];
    int i, k;
    for (i = 0; i < N; i++) {
        e->tau_applied[i] = saturate(V(tau)[i], V(joint_tau_max)[i]);
        tau[i] = e->tau_applied[i] - e->viscous[i] - e->coulomb[i] + e->stop[i];
        for (k = 0; k < M; k++) tau[i] += e->kin.J[k][i] * e->f_cuff[k];
    }
    chain_forward_dynamics(&S(chain), &e->kin, qd, tau, e->qdd);
    for (k = 0; k < M; k++) e->xdd_hand[k] = (V(u)[k] - e->f_cuff[k]) / V(hand_mass) + V(gravity)[k];
}

static void evaluate(const Instance *c, const double x[NX], Eval *e)
{
    passive(c, x, e);
    active(c, x, e);
}

/* The first RK4 stage is at the state the outputs were last computed at (the end of the
 * previous step), and only the inputs have changed since: its passive part is taken from
 * there (model_update_outputs, model_substep), not computed a second time. */
static void derivative(const Instance *c, const double x[NX], double dx[NX])
{
    Eval e;
    int k;
    if (x == c->core.s.x && c->scratch.reuse) {
        e = c->scratch.at_state;
        active(c, x, &e);
    } else {
        evaluate(c, x, &e);
    }
    memcpy(dx + IX_Q, x + IX_QD, N * sizeof(double));
    memcpy(dx + IX_QD, e.qdd, N * sizeof(double));
    memcpy(dx + IX_XH, x + IX_XDH, M * sizeof(double));
    memcpy(dx + IX_XDH, e.xdd_hand, M * sizeof(double));
    for (k = 0; k < M; k++)
        dx[IX_FLAG + k] = V(sensor_lag) > 0.0 ? (e.f_cuff[k] - x[IX_FLAG + k]) / V(sensor_lag) : 0.0;
}

/* ------------------------------------------------------------------ hooks */
/* Smoothed Coulomb friction and viscous friction act like a damper of slope
 * coulomb / friction_velocity + viscous on the joint's effective inertia
 * 1 / (M^-1)_ii. Explicit RK4 needs h times that rate well inside its stability
 * limit (2.8); beyond 0.5 the step is inaccurate, so such a set is rejected. */
static fmi2Status check_friction_stiffness(Instance *c)
{
    ChainKin kin;
    double zero[N], unit[N], bias[N], col[N];
    fmi2Status st = fmi2OK;
    int i;
    memset(zero, 0, sizeof zero);
    chain_kinematics(&S(chain), V(joint_q0), &kin);
    chain_forward_dynamics(&S(chain), &kin, zero, zero, bias);
    for (i = 0; i < N; i++) {
        double rate;
        memset(unit, 0, sizeof unit);
        unit[i] = 1.0;
        chain_forward_dynamics(&S(chain), &kin, zero, unit, col);
        rate = (V(joint_coulomb)[i] / V(friction_velocity) + V(joint_viscous)[i]) * (col[i] - bias[i]);
        if (rate * V(solver_step) > 0.5) {
            LOG_ERROR(c, "parameter %s: friction of %g N.m (smoothed over %g rad/s) plus %g N.m.s/rad on an "
                         "effective inertia of %g kg.m2 decays at %g 1/s; too stiff for solver_step = %g s "
                         "(lower the friction, raise friction_velocity, or lower solver_step)",
                      fmu_var_name(VR_joint_coulomb + i), V(joint_coulomb)[i], V(friction_velocity),
                      V(joint_viscous)[i], 1.0 / (col[i] - bias[i]), rate, V(solver_step));
            st = fmi2Error;
        }
    }
    return st;
}

fmi2Status model_validate(Instance *c) { return arm_validate(c); }

static void draw_noise(Instance *c)
{
    int k;
    for (k = 0; k < M; k++) S(f_noise)[k] = V(sensor_noise) > 0.0 ? V(sensor_noise) * rng_gauss(&S(rng)) : 0.0;
}

/* The chain, from the parameters: 0, or 1 + the index of a joint whose axis has zero length. */
static int setup_chain(Instance *c)
{
    return chain_setup(&S(chain), (const double(*)[3])V(joint_origin_xyz), (const double(*)[3])V(joint_origin_rpy),
                       (const double(*)[3])V(joint_axis), V(link_mass), (const double(*)[3])V(link_com),
                       (const double(*)[6])V(link_inertia), V(ee_offset), V(gravity));
}

fmi2Status model_initialize(Instance *c)
{
    Eval e;
    int bad, k;
    bad = setup_chain(c);
    if (bad) return fmu_require(c, 0, VR_joint_axis + 3 * (bad - 1), "the joint axis has zero length");
    if (check_friction_stiffness(c) > fmi2Warning) return fmi2Error;
    memset(S(x), 0, sizeof S(x));
    memcpy(S(x) + IX_Q, V(joint_q0), N * sizeof(double));
    memcpy(S(x) + IX_QD, V(joint_qd0), N * sizeof(double));
    /* place the hand on the cuff (plus any offset) and let it move with it */
    chain_kinematics(&S(chain), S(x) + IX_Q, &e.kin);
    for (k = 0; k < M; k++) {
        int i;
        S(x)[IX_XH + k] = e.kin.pe[k] + V(hand_offset0)[k];
        S(x)[IX_XDH + k] = 0.0;
        for (i = 0; i < N; i++) S(x)[IX_XDH + k] += e.kin.J[k][i] * V(joint_qd0)[i];
    }
    evaluate(c, S(x), &e);
    memcpy(S(x) + IX_FLAG, e.f_cuff, M * sizeof(double));
    rng_seed(&S(rng), (uint64_t)(int64_t)V(sensor_seed));
    draw_noise(c);
    return fmi2OK;
}

fmi2Status model_substep(Instance *c, double t, double h)
{
    fmi2Status st;
    (void)t; /* fmu_time(c) is t: the discard message takes it from there */
    c->scratch.reuse = c->scratch.valid && c->scratch.generation == fmu_generation(c);
    c->scratch.valid = 0; /* the state moves on */
    st = rk4_substep(c, h, S(x), NX, derivative);
    c->scratch.reuse = 0;
    return st;
}

void model_end_step(Instance *c) { draw_noise(c); }

void model_update_outputs(Instance *c)
{
    Eval *e = &c->scratch.at_state; /* kept for the next sub-step's first stage */
    double jdqd[3];
    int i, k;
    evaluate(c, S(x), e);
    c->scratch.generation = fmu_generation(c);
    c->scratch.valid = 1;
    chain_jdot_qdot(&S(chain), &e->kin, S(x) + IX_QD, jdqd);
    for (i = 0; i < N; i++) {
        V(q)[i] = S(x)[IX_Q + i];
        V(qd)[i] = S(x)[IX_QD + i];
        V(qdd)[i] = e->qdd[i];
        V(tau_applied)[i] = e->tau_applied[i];
    }
    for (k = 0; k < M; k++) {
        V(x)[k] = e->kin.pe[k];
        V(xd)[k] = e->xd[k];
        V(xdd)[k] = jdqd[k];
        for (i = 0; i < N; i++) V(xdd)[k] += e->kin.J[k][i] * e->qdd[i];
        V(x_hand)[k] = S(x)[IX_XH + k];
        V(xd_hand)[k] = S(x)[IX_XDH + k];
        V(f_sensor)[k] = (V(sensor_lag) > 0.0 ? S(x)[IX_FLAG + k] : e->f_cuff[k]) + V(sensor_bias)[k] + S(f_noise)[k];
    }
}

/* A restored state: finite, and past initialization a generator that can go on. */
fmi2Status model_validate_state(Instance *c, int initialized)
{
    fmi2Status st = fmu_state_finite(c, S(x), NX, "x");
    st = fmu_worst(st, fmu_state_finite(c, S(f_noise), M, "f_noise"));
    if (!initialized || st > fmi2Warning) return st;
    return FMU_STATE_RNG(c, S(rng), "rng");
}

/* The chain (SI quantities of order one: differences below 1e-12 are rounding). */
static const FmuDerivedField DERIVED[] = {
    FMU_DERIVED_INT(chain.planar), FMU_DERIVED_REAL(chain.I6, 1.0), FMU_DERIVED_REAL(chain.phi, 1.0),
    FMU_DERIVED_REAL(chain.R_tree, 1.0), FMU_DERIVED_REAL(chain.p_tree, 1.0), FMU_DERIVED_INT(chain.tree_identity),
    FMU_DERIVED_REAL(chain.mass, 1.0), FMU_DERIVED_REAL(chain.mc, 1.0), FMU_DERIVED_REAL(chain.Io, 1.0),
    FMU_DERIVED_REAL(chain.ee, 1.0), FMU_DERIVED_REAL(chain.gravity, 1.0)};

fmi2Status model_derive_state(Instance *c, const FmuDerivedField **fields, size_t *n)
{
    *fields = DERIVED;
    *n = sizeof DERIVED / sizeof DERIVED[0];
    return fmu_state_require(c, setup_chain(c) == 0, "chain", "cannot be built from the joint axes");
}
#endif /* !DIM_arms: hooks added to exo_arm's model go above this line */
