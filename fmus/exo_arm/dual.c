/* exo_dual: paper B's plant, both arms of one wearer with the board, the pen and their
 * contact in one integrator (docs/physics.md: a stiff coupling stays inside one FMU).
 * Empty in the other variants (their hooks are in model.c).
 *
 * Per arm k (left: joints 1..nA, pen; right: nA+1..n, board), as exo_arm:
 *     M_k(q_k) qdd_k + C_k qd_k + G_k = sat(tau_k) - tau_f + tau_stop + J_k^T f_cuff,k + tau_contact,k
 *     m_h xdd_hand,k = u_k - f_cuff,k + m_h g,   f_cuff,k = K_c (x_hand,k - x_k) + B_c (xd_hand,k - xd_k)
 * paper B eq. (20) without its constraint: the contact is physics, not assumed. Pen and
 * board meet at the pen tip p; in board coordinates x_co = R_b^T (p - p_b) (paper B's
 * chi_co), d = -x_co,z the penetration. While the tip is on the board's top face
 * (0 < d < thickness, |x_co,xy| <= radius):
 *     F_n = max(0, k d - c xd_co,z)                       (pushes only)
 *     F_t = -mu F_n v / sqrt(|v|^2 + v_eps^2),  v = xd_co,xy (regularized Coulomb)
 * f = R_b [F_t; F_n] acts on the pen at p and -f on the board at the same point:
 *     tau_contact,L = J_p,L^T f,  tau_contact,R = -J_p,R^T f.
 * Paper B's lambda is the normal force on the board: lambda_n = -F_n. */
#include "model_vars.h"
#ifdef DIM_arms
#include <math.h>
#include <string.h>

#include "fmu_glue.h"
#include "arm_checks.h"
#include "joints.h"
#include "rk4.h"

#if NX > RK4_MAX_STATE
#error "the state is larger than rk4.c's scratch arrays"
#endif
#include "mat3.h"
#include "relkin.h"

#define N DIM_n
#define M DIM_m

typedef struct {
    DualKin k;
    double xd[M];          /* both cuff points' velocities */
    double f_cuff[M];      /* each hand on its end effector */
    double tau_applied[N];
    double qdd[N];
    double xdd_hand[M];
    double xd_co[3];       /* tip velocity relative to the board, board frame */
    double f_pen[3];       /* contact force on the pen, world */
    double fn, ft[2];      /* normal and friction force on the pen, board frame */
    double depth;
    int touching;
} Eval;

/* Linear Jacobians (3 x nA, 3 x nB) of the spatial point p taken on the pen's body
 * (left last link) and on the board's (right last link). */
static void point_jacobians(const DualKin *k, const double p[3], double JL[3 * NA], double JR[3 * NB])
{
    double zl[NA][3], ol[NA][3], zr[NB][3], orr[NB][3], J6l[6 * NA], J6r[6 * NB];
    dual_axes_left(&k->kl, zl, ol);
    dual_axes_right(&k->kr, zr, orr);
    relkin_frame_jacobian(NA, (const double(*)[3])zl, (const double(*)[3])ol, p, J6l);
    relkin_frame_jacobian(NB, (const double(*)[3])zr, (const double(*)[3])orr, p, J6r);
    memcpy(JL, J6l, 3 * NA * sizeof(double));
    memcpy(JR, J6r, 3 * NB * sizeof(double));
}

static void evaluate(const Instance *c, const double x[NX], Eval *e)
{
    const double *q = x + IX_Q, *qd = x + IX_QD, *xh = x + IX_XH, *xdh = x + IX_XDH;
    double tau[N], JpL[3 * NA], JpR[3 * NB], v_pen[3], v_board[3], dv[3], rho;
    int i, k, r;
    dual_kinematics(&S(arms), q, &e->k);
    /* cuffs: each chain's end-effector point is its cuff */
    for (r = 0; r < 3; r++) {
        e->xd[r] = e->xd[3 + r] = 0.0;
        for (i = 0; i < NA; i++) e->xd[r] += e->k.kl.J[r][i] * qd[i];
        for (i = 0; i < NB; i++) e->xd[3 + r] += e->k.kr.J[r][i] * qd[NA + i];
        e->f_cuff[r] = V(cuff_stiffness) * (xh[r] - e->k.kl.pe[r]) + V(cuff_damping) * (xdh[r] - e->xd[r]);
        e->f_cuff[3 + r] =
            V(cuff_stiffness) * (xh[3 + r] - e->k.kr.pe[r]) + V(cuff_damping) * (xdh[3 + r] - e->xd[3 + r]);
    }
    /* the contact, at the pen tip */
    point_jacobians(&e->k, e->k.pen_p, JpL, JpR);
    for (r = 0; r < 3; r++) {
        v_pen[r] = v_board[r] = 0.0;
        for (i = 0; i < NA; i++) v_pen[r] += JpL[r * NA + i] * qd[i];
        for (i = 0; i < NB; i++) v_board[r] += JpR[r * NB + i] * qd[NA + i];
        dv[r] = v_pen[r] - v_board[r];
    }
    mat_t_vec(e->k.board_R, dv, e->xd_co);
    e->depth = -e->k.x_co[2];
    rho = hypot(e->k.x_co[0], e->k.x_co[1]);
    e->touching = e->depth > 0.0 && e->depth < V(board_thickness) && rho <= V(board_radius);
    e->fn = e->touching ? fmax(0.0, V(contact_stiffness) * e->depth - V(contact_damping) * e->xd_co[2]) : 0.0;
    {
        double v2 = e->xd_co[0] * e->xd_co[0] + e->xd_co[1] * e->xd_co[1], fb[3];
        double s = V(contact_friction) * e->fn / sqrt(v2 + V(contact_friction_velocity) * V(contact_friction_velocity));
        e->ft[0] = -s * e->xd_co[0];
        e->ft[1] = -s * e->xd_co[1];
        fb[0] = e->ft[0];
        fb[1] = e->ft[1];
        fb[2] = e->fn;
        mat_vec(e->k.board_R, fb, e->f_pen);
    }
    for (i = 0; i < N; i++) {
        e->tau_applied[i] = saturate(V(tau)[i], V(joint_tau_max)[i]);
        tau[i] = e->tau_applied[i] - V(joint_viscous)[i] * qd[i] -
                 V(joint_coulomb)[i] * tanh(qd[i] / V(friction_velocity)) + stop_torque(c, i, q[i], qd[i]);
    }
    for (i = 0; i < NA; i++)
        for (r = 0; r < 3; r++) tau[i] += e->k.kl.J[r][i] * e->f_cuff[r] + JpL[r * NA + i] * e->f_pen[r];
    for (i = 0; i < NB; i++)
        for (r = 0; r < 3; r++) tau[NA + i] += e->k.kr.J[r][i] * e->f_cuff[3 + r] - JpR[r * NB + i] * e->f_pen[r];
    chain_forward_dynamicsL(&S(arms).left, &e->k.kl, qd, tau, e->qdd);
    chain_forward_dynamicsR(&S(arms).right, &e->k.kr, qd + NA, tau + NA, e->qdd + NA);
    for (k = 0; k < M; k++) e->xdd_hand[k] = (V(u)[k] - e->f_cuff[k]) / V(hand_mass) + V(gravity)[k % 3];
}

static void derivative(const Instance *c, const double x[NX], double dx[NX])
{
    Eval e;
    int k;
    evaluate(c, x, &e);
    memcpy(dx + IX_Q, x + IX_QD, N * sizeof(double));
    memcpy(dx + IX_QD, e.qdd, N * sizeof(double));
    memcpy(dx + IX_XH, x + IX_XDH, M * sizeof(double));
    memcpy(dx + IX_XDH, e.xdd_hand, M * sizeof(double));
    for (k = 0; k < M; k++)
        dx[IX_FLAG + k] = V(sensor_lag) > 0.0 ? (e.f_cuff[k] - x[IX_FLAG + k]) / V(sensor_lag) : 0.0;
}

/* ------------------------------------------------------------------ hooks */
fmi2Status model_validate(Instance *c)
{
    fmi2Status st = arm_validate(c);
    st = fmu_worst(st, fmu_require(c, arm_inertia_physical(V(board_inertia)), VR_board_inertia,
                                   "the board inertia is not physical (not positive semidefinite, or it violates the "
                                   "triangle inequality)"));
    st = fmu_worst(st, fmu_require(c, V(board_radius) > 0.0, VR_board_radius, "must be > 0"));
    st = fmu_worst(st, fmu_require(c, V(board_thickness) > 0.0, VR_board_thickness, "must be > 0"));
    st = fmu_worst(st, fmu_require(c, V(contact_stiffness) > 0.0, VR_contact_stiffness, "must be > 0"));
    st = fmu_worst(st, fmu_require(c, V(contact_friction_velocity) > 0.0, VR_contact_friction_velocity, "must be > 0"));
    st = fmu_worst(st, fmu_require(c, hypot(V(path_centre)[0], V(path_centre)[1]) + V(path_radius) <= V(board_radius),
                                   VR_path_radius, "the drawn circle (path_centre, path_radius) must lie on the board"));
    return st;
}

/* M^-1 of one chain at q (qd = 0), column by column: qdd for a unit torque less gravity's. */
#define INVERSE_MASS(name, ChainT, KinT, fd, n)                                               \
    static void name(const ChainT *ch, const KinT *k, double Minv[n][n])                     \
    {                                                                                         \
        double zero[n], unit[n], bias[n], col[n];                                            \
        int i, j;                                                                             \
        memset(zero, 0, sizeof zero);                                                        \
        fd(ch, k, zero, zero, bias);                                                          \
        for (j = 0; j < n; j++) {                                                             \
            memset(unit, 0, sizeof unit);                                                     \
            unit[j] = 1.0;                                                                    \
            fd(ch, k, zero, unit, col);                                                       \
            for (i = 0; i < n; i++) Minv[i][j] = col[i] - bias[i];                            \
        }                                                                                     \
    }
INVERSE_MASS(inverse_mass_left, ChainL, ChainKinL, chain_forward_dynamicsL, NA)
INVERSE_MASS(inverse_mass_right, ChainR, ChainKinR, chain_forward_dynamicsR, NB)

/* As exo_arm: each joint's friction decay rate on its effective inertia 1 / (M^-1)_ii at
 * q0 times the step must stay below 0.5. And the contact: the pen's and the board's
 * effective masses along the board normal at q0, m = 1 / (n^T J M^-1 J^T n), make a
 * spring of contact_stiffness oscillate at omega = sqrt(k (1/m_L + 1/m_R)); RK4 needs
 * omega h <= 0.5 (as the cuff), and the damping's rate c (1/m_L + 1/m_R) h <= 0.5. */
static fmi2Status check_stiffness(Instance *c)
{
    DualKin k;
    double ML[NA][NA], MR[NB][NB], JpL[3 * NA], JpR[3 * NB], n[3], jn_l[NA], jn_r[NB], inv_l = 0.0, inv_r = 0.0;
    double omega, rate, h = V(solver_step);
    fmi2Status st = fmi2OK;
    int i, j;
    dual_kinematics(&S(arms), V(joint_q0), &k);
    inverse_mass_left(&S(arms).left, &k.kl, ML);
    inverse_mass_right(&S(arms).right, &k.kr, MR);
    for (i = 0; i < N; i++) {
        double minv = i < NA ? ML[i][i] : MR[i - NA][i - NA];
        double fr = (V(joint_coulomb)[i] / V(friction_velocity) + V(joint_viscous)[i]) * minv;
        if (fr * h > 0.5) {
            LOG_ERROR(c, "parameter %s: friction of %g N.m (smoothed over %g rad/s) plus %g N.m.s/rad on an "
                         "effective inertia of %g kg.m2 decays at %g 1/s; too stiff for solver_step = %g s "
                         "(lower the friction, raise friction_velocity, or lower solver_step)",
                      fmu_var_name(VR_joint_coulomb + i), V(joint_coulomb)[i], V(friction_velocity),
                      V(joint_viscous)[i], 1.0 / minv, fr, h);
            st = fmi2Error;
        }
    }
    point_jacobians(&k, k.pen_p, JpL, JpR);
    n[0] = k.board_R[2];
    n[1] = k.board_R[5];
    n[2] = k.board_R[8];
    for (i = 0; i < NA; i++) jn_l[i] = JpL[i] * n[0] + JpL[NA + i] * n[1] + JpL[2 * NA + i] * n[2];
    for (i = 0; i < NB; i++) jn_r[i] = JpR[i] * n[0] + JpR[NB + i] * n[1] + JpR[2 * NB + i] * n[2];
    for (i = 0; i < NA; i++)
        for (j = 0; j < NA; j++) inv_l += jn_l[i] * ML[i][j] * jn_l[j];
    for (i = 0; i < NB; i++)
        for (j = 0; j < NB; j++) inv_r += jn_r[i] * MR[i][j] * jn_r[j];
    omega = sqrt(V(contact_stiffness) * (inv_l + inv_r));
    if (omega * h > 0.5) {
        LOG_ERROR(c, "parameter %s: %g N/m between the pen (effective mass %g kg along the board normal at q0) "
                     "and the board (%g kg) oscillates at %g rad/s; solver_step = %g s is too coarse for RK4 "
                     "(need contact_stiffness <= %g N/m, or solver_step <= %g s)",
                  fmu_var_name(VR_contact_stiffness), V(contact_stiffness), 1.0 / inv_l, 1.0 / inv_r, omega, h,
                  0.25 / (h * h * (inv_l + inv_r)), 0.5 / omega);
        st = fmi2Error;
    }
    rate = V(contact_damping) * (inv_l + inv_r);
    if (rate * h > 0.5) {
        LOG_ERROR(c, "parameter %s: %g N.s/m between the pen (%g kg) and the board (%g kg) decays at %g 1/s; "
                     "too stiff for solver_step = %g s (need contact_damping <= %g N.s/m)",
                  fmu_var_name(VR_contact_damping), V(contact_damping), 1.0 / inv_l, 1.0 / inv_r, rate, h,
                  0.5 / (h * (inv_l + inv_r)));
        st = fmi2Error;
    }
    return st;
}

static void draw_noise(Instance *c)
{
    int k;
    for (k = 0; k < M; k++) S(f_noise)[k] = V(sensor_noise) > 0.0 ? V(sensor_noise) * rng_gauss(&S(rng)) : 0.0;
    for (k = 0; k < 6; k++) S(board_noise)[k] = V(sensor_noise) > 0.0 ? V(sensor_noise) * rng_gauss(&S(rng)) : 0.0;
}

static int setup_arms(Instance *c, DualArms *d)
{
    return dual_setup(d, (const double(*)[3])V(joint_origin_xyz), (const double(*)[3])V(joint_origin_rpy),
                      (const double(*)[3])V(joint_axis), V(link_mass), (const double(*)[3])V(link_com),
                      (const double(*)[6])V(link_inertia), (const double(*)[3])V(arm_cuff_offset), V(pen_xyz),
                      V(pen_rpy), V(board_xyz), V(board_rpy), V(board_mass), V(board_com), V(board_inertia),
                      V(gravity));
}

fmi2Status model_initialize(Instance *c)
{
    Eval e;
    int bad, k, i;
    bad = setup_arms(c, &S(arms));
    if (bad) return fmu_require(c, 0, VR_joint_axis + 3 * (bad - 1), "the joint axis has zero length");
    if (check_stiffness(c) > fmi2Warning) return fmi2Error;
    memset(S(x), 0, sizeof S(x));
    memcpy(S(x) + IX_Q, V(joint_q0), N * sizeof(double));
    memcpy(S(x) + IX_QD, V(joint_qd0), N * sizeof(double));
    /* each hand on its cuff (plus any offset), moving with it */
    dual_kinematics(&S(arms), S(x) + IX_Q, &e.k);
    for (k = 0; k < 3; k++) {
        S(x)[IX_XH + k] = e.k.kl.pe[k] + V(hand_offset0)[k];
        S(x)[IX_XH + 3 + k] = e.k.kr.pe[k] + V(hand_offset0)[3 + k];
        S(x)[IX_XDH + k] = S(x)[IX_XDH + 3 + k] = 0.0;
        for (i = 0; i < NA; i++) S(x)[IX_XDH + k] += e.k.kl.J[k][i] * V(joint_qd0)[i];
        for (i = 0; i < NB; i++) S(x)[IX_XDH + 3 + k] += e.k.kr.J[k][i] * V(joint_qd0)[NA + i];
    }
    evaluate(c, S(x), &e);
    memcpy(S(x) + IX_FLAG, e.f_cuff, M * sizeof(double));
    rng_seed(&S(rng), (uint64_t)(int64_t)V(sensor_seed));
    draw_noise(c);
    return fmi2OK;
}

fmi2Status model_substep(Instance *c, double t, double h)
{
    (void)t; /* fmu_time(c) is t: the discard message takes it from there */
    return rk4_substep(c, h, S(x), NX, derivative);
}

void model_end_step(Instance *c) { draw_noise(c); }

/* The right arm's force sensor between its last link and the board: the wrench the
 * board exerts on the arm, about the board frame's origin, in board coordinates, with
 * the board's weight compensated (as a sensor's tool compensation does):
 *     F = f_b - m a_c,   T = (p - p_b) x f_b - (c - p_b) x m a_c - (I al + w x I w),
 * f_b = -f the contact force on the board at the tip p, a_c, al, w the board's centre
 * of mass acceleration, angular acceleration and velocity. */
static void board_sensor(const Instance *c, const Eval *e, const double *qd, double F[3], double T[3])
{
    const DualArms *d = &S(arms);
    const double *Rw = e->k.kr.Rw[NB - 1];
    double cw[3], z[NB][3], o[NB][3], J6[6 * NB], J6d[6 * NB], acc[6], w[3], Iw[9], tmp[9], Iwv[3], Ial[3];
    double fb[3], r_p[3], r_c[3], t1[3], t2[3], t3[3], ma[3], Fw[3], Tw[3];
    int i, r, s;
    mat_vec(Rw, d->board_c, cw);
    for (r = 0; r < 3; r++) cw[r] += e->k.kr.ow[NB - 1][r];
    dual_axes_right(&e->k.kr, z, o);
    relkin_frame_jacobian(NB, (const double(*)[3])z, (const double(*)[3])o, cw, J6);
    relkin_frame_jacobian_dot(NB, (const double(*)[3])z, (const double(*)[3])o, cw, qd + NA, J6d);
    for (r = 0; r < 6; r++) {
        acc[r] = 0.0;
        for (i = 0; i < NB; i++) acc[r] += J6[r * NB + i] * e->qdd[NA + i] + J6d[r * NB + i] * qd[NA + i];
    }
    for (r = 0; r < 3; r++) {
        w[r] = 0.0;
        for (i = 0; i < NB; i++) w[r] += J6[(3 + r) * NB + i] * qd[NA + i];
    }
    /* the board's inertia in the world: Rw I Rw^T */
    for (r = 0; r < 3; r++)
        for (s = 0; s < 3; s++)
            tmp[r * 3 + s] = Rw[r * 3] * d->board_I[s] + Rw[r * 3 + 1] * d->board_I[3 + s] + Rw[r * 3 + 2] * d->board_I[6 + s];
    for (r = 0; r < 3; r++)
        for (s = 0; s < 3; s++) Iw[r * 3 + s] = tmp[r * 3] * Rw[s * 3] + tmp[r * 3 + 1] * Rw[s * 3 + 1] + tmp[r * 3 + 2] * Rw[s * 3 + 2];
    mat_vec(Iw, w, Iwv);
    mat_vec(Iw, acc + 3, Ial);
    cross(w, Iwv, t3);
    for (r = 0; r < 3; r++) {
        fb[r] = -e->f_pen[r];
        ma[r] = d->board_m * acc[r];
        Fw[r] = fb[r] - ma[r];
        r_p[r] = e->k.pen_p[r] - e->k.board_p[r];
        r_c[r] = cw[r] - e->k.board_p[r];
    }
    cross(r_p, fb, t1);
    cross(r_c, ma, t2);
    for (r = 0; r < 3; r++) Tw[r] = t1[r] - t2[r] - Ial[r] - t3[r];
    mat_t_vec(e->k.board_R, Fw, F);
    mat_t_vec(e->k.board_R, Tw, T);
}

void model_update_outputs(Instance *c)
{
    Eval e;
    double jdl[3], jdr[3], F[3], T[3];
    const double *qd = S(x) + IX_QD;
    int i, k;
    evaluate(c, S(x), &e);
    chain_jdot_qdotL(&S(arms).left, &e.k.kl, qd, jdl);
    chain_jdot_qdotR(&S(arms).right, &e.k.kr, qd + NA, jdr);
    for (i = 0; i < N; i++) {
        V(q)[i] = S(x)[IX_Q + i];
        V(qd)[i] = qd[i];
        V(qdd)[i] = e.qdd[i];
        V(tau_applied)[i] = e.tau_applied[i];
    }
    for (k = 0; k < 3; k++) {
        V(x)[k] = e.k.kl.pe[k];
        V(x)[3 + k] = e.k.kr.pe[k];
        V(xdd)[k] = jdl[k];
        V(xdd)[3 + k] = jdr[k];
        for (i = 0; i < NA; i++) V(xdd)[k] += e.k.kl.J[k][i] * e.qdd[i];
        for (i = 0; i < NB; i++) V(xdd)[3 + k] += e.k.kr.J[k][i] * e.qdd[NA + i];
        V(x_co)[k] = e.k.x_co[k];
        V(xd_co)[k] = e.xd_co[k];
    }
    for (k = 0; k < M; k++) {
        V(xd)[k] = e.xd[k];
        V(x_hand)[k] = S(x)[IX_XH + k];
        V(xd_hand)[k] = S(x)[IX_XDH + k];
        V(f_sensor)[k] = (V(sensor_lag) > 0.0 ? S(x)[IX_FLAG + k] : e.f_cuff[k]) + V(sensor_bias)[k] + S(f_noise)[k];
    }
    V(lambda_n) = -e.fn;
    V(f_tangential)[0] = -e.ft[0];
    V(f_tangential)[1] = -e.ft[1];
    V(contact) = e.touching ? 1.0 : 0.0;
    V(penetration) = e.touching ? e.depth : 0.0;
    V(path_error) = hypot(e.k.x_co[0] - V(path_centre)[0], e.k.x_co[1] - V(path_centre)[1]) - V(path_radius);
    board_sensor(c, &e, qd, F, T);
    for (k = 0; k < 3; k++) {
        V(board_force)[k] = F[k] + S(board_noise)[k];
        V(board_torque)[k] = T[k] + S(board_noise)[3 + k];
    }
    /* the kinematics a bimanual controller needs (blf_dual): dh/dq of the drawing
     * constraint, and J_R's rows of the tip on the board plane */
    {
        double JR[6 * N], fb[3];
        dual_relative_jacobian(&e.k, JR);
        relkin_constraint(N, e.k.x_co, e.k.a_co, JR, V(constraint), &V(constraint_jacobian)[0][0]);
        memcpy(V(task_jacobian), JR, 2 * N * sizeof JR[0]);
        /* the left cuff's sensor reading in board coordinates: F_m on the board plane */
        mat_t_vec(e.k.board_R, V(f_sensor), fb);
        V(f_sensor_board)[0] = fb[0];
        V(f_sensor_board)[1] = fb[1];
    }
}

#if MODEL_FMU_STATE
/* A restored state: finite, and past initialization a generator that can go on. */
fmi2Status model_validate_state(Instance *c, int initialized)
{
    fmi2Status st = fmu_state_finite(c, S(x), NX, "x");
    st = fmu_worst(st, fmu_state_finite(c, S(f_noise), M, "f_noise"));
    st = fmu_worst(st, fmu_state_finite(c, S(board_noise), 6, "board_noise"));
    if (!initialized || st > fmi2Warning) return st;
    return FMU_STATE_RNG(c, S(rng), "rng");
}

/* Both chains, the pen and the board (SI quantities of order one: differences below
 * 1e-12 are rounding). */
#define DERIVED_CHAIN(arm)                                                                                      \
    FMU_DERIVED_INT(arms.arm.planar), FMU_DERIVED_REAL(arms.arm.I6, 1.0), FMU_DERIVED_REAL(arms.arm.phi, 1.0),  \
        FMU_DERIVED_REAL(arms.arm.R_tree, 1.0), FMU_DERIVED_REAL(arms.arm.p_tree, 1.0),                         \
        FMU_DERIVED_INT(arms.arm.tree_identity), FMU_DERIVED_REAL(arms.arm.mass, 1.0),                          \
        FMU_DERIVED_REAL(arms.arm.mc, 1.0), FMU_DERIVED_REAL(arms.arm.Io, 1.0), FMU_DERIVED_REAL(arms.arm.ee, 1.0), \
        FMU_DERIVED_REAL(arms.arm.gravity, 1.0)
static const FmuDerivedField DERIVED[] = {
    DERIVED_CHAIN(left), DERIVED_CHAIN(right),
    FMU_DERIVED_REAL(arms.pen_p, 1.0), FMU_DERIVED_REAL(arms.pen_R, 1.0), FMU_DERIVED_REAL(arms.board_p, 1.0),
    FMU_DERIVED_REAL(arms.board_R, 1.0), FMU_DERIVED_REAL(arms.board_c, 1.0), FMU_DERIVED_REAL(arms.board_I, 1.0),
    FMU_DERIVED_REAL(arms.board_m, 1.0)};

fmi2Status model_derive_state(Instance *c, const FmuDerivedField **fields, size_t *n)
{
    *fields = DERIVED;
    *n = sizeof DERIVED / sizeof DERIVED[0];
    return fmu_state_require(c, setup_arms(c, &S(arms)) == 0, "arms", "cannot be built from the joint axes");
}
#endif
#endif
