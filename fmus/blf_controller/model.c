/* blf_controller: region-based barrier Lyapunov control of a planar 2R exoskeleton
 * arm (paper A, eqs. (16)-(29)), with impedance and PD baselines.
 *
 * The controller carries its own model of the arm: link lengths model_l and the
 * planar base parameters theta, so that
 *   M(q) qdd_r + C(q, qd) qd_r + G(q) = Y_q(q, qd, qd_r, qdd_r) theta
 * with theta = [Izz1o + Izz2o + m2 l1^2, m2 l1 cx2, m2 l1 cy2, Izz2o,
 *               m1 cx1 + m2 l1, m1 cy1, m2 cx2, m2 cy2]
 * (Izz_o about the joint axis, c the centre of mass in the link frame) and C the
 * Christoffel matrix, which for two joints is the only one linear in qd with
 * Mdot - 2C skew. In task space, eqs. (22)-(23),
 *   Y_d theta = M_x alphad + C_x alpha + G_x = J^-T Y_q(q, qd, J^-1 alpha, J^-1 (alphad - Jdot J^-1 alpha)) theta.
 *
 * Region BLF, per sample:
 *   z = x - x_r, f = |z|^2 - r^2 (16), P = K_i max(0, f)^N (17),
 *   V1 = 1/2 ln(k_d^2 / (k_d^2 - P^2)) (18), k_d = K_i (r_safe^2 - r^2)^N,
 *   alpha = xd_r - beta dP/dz, v = xd - alpha, g = -P dP/dz / (k_d^2 - P^2),
 *   f = g - K_s v + Y_d theta^ - w f_e (28), w = 0 inside the human region, 1 outside,
 *   theta^' = -gamma Y_d^T v (24), tau = J^T f.
 * alphad = xdd_r - beta d2P/dz2 zd, analytically. f_e is +f_sensor (eq. (14)).
 *
 * Viscous joint friction in the regressor (friction_regressor, default false): the
 * plant's joint friction is not in eqs. (14)-(15), so theta cannot hold it. The option
 * appends one column per joint, Y_q[i][K + i] = qd_r,i, with its own estimate
 * theta_f^ (output theta_friction_hat), adapted like eq. (24):
 *   theta_f^' = -gamma_friction Y_df^T v, Y_df = J^-T diag(qd_r).
 *
 * Impedance (mode 1), per axis: M_d > 0 renders M_d zdd + B_d zd + K_d z = f_e by
 * computed torque, a_d = xdd_r + (f_e - B_d zd - K_d z) / M_d. M_d = 0 (paper B's
 * value) renders the first-order admittance B_d zd + K_d z = f_e: its velocity
 * reference zd_c = (f_e - K_d z) / B_d is tracked with gain K_adm,
 *   a_d = xdd_r + zd_c' + K_adm (zd_c - zd), zd_c' = -K_d zd / B_d (f_e' is neglected),
 * which with an exact model gives (B_d/K_adm) zdd + (B_d + K_d/K_adm) zd + K_d z = f_e.
 *
 * tan-BLF adaptive robust control (paper B eqs. (23)-(29)), for this square arm
 * (J^+ = J^-1, A = I): e1 = x - x_d, s = e1.e1 / (2 eps^2), c = cos^2(pi s),
 *   vartheta = J^-1 (-c K1 e1 + xd_d) (23), e2 = qd - vartheta,
 *   beta1,2 = cos^2(pi lambda_max,min e2.e2 / (2 rho^2)), lambda_max,min the constants
 *   lambda_max, lambda_min when > 0 (paper B's 3.5336, 0.08), else the eigenvalues of H(q),
 *   tau = -beta1 J^T e1 / c - beta2 K2 e2 (28)
 *         - beta2/beta1 sum_i |c^_i| Phi_i^2 e2 / (Phi_i |e2| + beta1 omega_i) (29),
 *   Phi = [|vartheta'|, |qd| |vartheta|, 1, 1],
 *   c^_i' = -Gamma_i (sigma_i c^_i - Phi_i^2 |e2|^2 / (beta1 (Phi_i |e2| + beta1 omega_i))),
 * with sigma_i = sigma_a / (t+1)^2, omega_i = omega_a / (t+1)^2 (Definition 5.1), H the
 * controller model's inertia matrix, and vartheta' analytic. V1 reports the tan-type
 * barrier eps^2/pi tan(pi s). */
#include "model_vars.h"
#ifndef DIM_l /* blf_dual's hooks are in bimanual_fmu.c */
#include <float.h>
#include <math.h>
#include <string.h>

#include "fmu_glue.h"

#define K DIM_k
#define SINGULAR_DET 1e-6

static const double M_PI_VALUE = 3.14159265358979323846264338327950288;


static void kinematics(const Instance *c, Control *o)
{
    const double *q = V(q), *qd = V(qd), l1 = V(model_l)[0], l2 = V(model_l)[1];
    double c1, s1, c12, s12, w12 = qd[0] + qd[1], det;
    o->cs1[0] = c1 = cos(q[0]);
    o->cs1[1] = s1 = sin(q[0]);
    o->cs12[0] = c12 = cos(q[0] + q[1]);
    o->cs12[1] = s12 = sin(q[0] + q[1]);
    o->cs2[0] = cos(q[1]);
    o->cs2[1] = sin(q[1]);
    o->x[0] = l1 * c1 + l2 * c12;
    o->x[1] = l1 * s1 + l2 * s12;
    o->J[0][0] = -l1 * s1 - l2 * s12; o->J[0][1] = -l2 * s12;
    o->J[1][0] = l1 * c1 + l2 * c12;  o->J[1][1] = l2 * c12;
    o->Jdot[0][0] = -l1 * c1 * qd[0] - l2 * c12 * w12; o->Jdot[0][1] = -l2 * c12 * w12;
    o->Jdot[1][0] = -l1 * s1 * qd[0] - l2 * s12 * w12; o->Jdot[1][1] = -l2 * s12 * w12;
    o->xd[0] = o->J[0][0] * qd[0] + o->J[0][1] * qd[1];
    o->xd[1] = o->J[1][0] * qd[0] + o->J[1][1] * qd[1];
    /* near the stretched or folded arm, invert as if |det| were SINGULAR_DET: finite, bounded */
    det = o->J[0][0] * o->J[1][1] - o->J[0][1] * o->J[1][0];
    if (fabs(det) < SINGULAR_DET) det = det < 0.0 ? -SINGULAR_DET : SINGULAR_DET;
    o->Jinv[0][0] = o->J[1][1] / det;  o->Jinv[0][1] = -o->J[0][1] / det;
    o->Jinv[1][0] = -o->J[1][0] / det; o->Jinv[1][1] = o->J[0][0] / det;
}

/* Y_q of the planar 2R model (see the header comment) at (q, qd, qd_r, qdd_r), with the
 * angles' cos and sin that kinematics() took. */
static void joint_regressor(const Instance *c, const Control *o, const double qdr[2], const double qddr[2],
                            double Y[2][K])
{
    const double *qd = V(qd), gx = V(gravity)[0], gy = V(gravity)[1];
    double c1 = o->cs1[0], s1 = o->cs1[1], c2 = o->cs2[0], s2 = o->cs2[1], c12 = o->cs12[0], s12 = o->cs12[1];
    memset(Y, 0, 2 * K * sizeof(double));
    Y[0][0] = qddr[0];
    Y[0][1] = 2.0 * c2 * qddr[0] + c2 * qddr[1] - s2 * qd[1] * qdr[0] - s2 * (qd[0] + qd[1]) * qdr[1];
    Y[0][2] = -2.0 * s2 * qddr[0] - s2 * qddr[1] - c2 * qd[1] * qdr[0] - c2 * (qd[0] + qd[1]) * qdr[1];
    Y[0][3] = qddr[1];
    Y[1][1] = c2 * qddr[0] + s2 * qd[0] * qdr[0];
    Y[1][2] = -s2 * qddr[0] + c2 * qd[0] * qdr[0];
    Y[1][3] = qddr[0] + qddr[1];
    /* gravity: G = dU/dq with U = -g . (R1 h1 + R12 h2), h1 = (theta5, theta6), h2 = (theta7, theta8) */
    Y[0][4] = gx * s1 - gy * c1;
    Y[0][5] = gx * c1 + gy * s1;
    Y[0][6] = Y[1][6] = gx * s12 - gy * c12;
    Y[0][7] = Y[1][7] = gx * c12 + gy * s12;
}

/* Clamp to tau_max; a non-finite command (possible only past the constraints) becomes 0. */
static void saturate(const Instance *c, Control *o)
{
    int i;
    o->saturated = 0;
    for (i = 0; i < 2; i++) {
        double t = o->tau_raw[i];
        if (!isfinite(t) || fabs(t) > V(tau_max)[i]) {
            o->saturated = 1;
            t = !isfinite(t) ? 0.0 : (t > 0.0 ? V(tau_max)[i] : -V(tau_max)[i]);
        }
        o->tau[i] = t;
    }
}

/* The controller model's joint-space inertia H(q) = M(q) from theta^ (see joint_regressor). */
static void model_inertia_eigenvalues(const Instance *c, const Control *o, double *lo, double *hi)
{
    double c2 = o->cs2[0], s2 = o->cs2[1];
    const double *th = c->core.s.theta;
    double m11 = th[0] + 2.0 * (th[1] * c2 - th[2] * s2), m12 = th[3] + th[1] * c2 - th[2] * s2, m22 = th[3];
    double mean = 0.5 * (m11 + m22), rad = sqrt(0.25 * (m11 - m22) * (m11 - m22) + m12 * m12);
    *lo = mean - rad;
    *hi = mean + rad;
}

static void tan_blf(const Instance *c, Control *o, double t)
{
    const double *qd = V(qd), eps = V(epsilon), rho = V(rho);
    double s, cs, sdot, csdot, w[2], wdot[2], th[2], thd[2], tmp[2], e2[2], e2n, e2sq, lo, hi;
    double b1, b2, phi[4], omega = V(omega_a) / ((t + 1.0) * (t + 1.0)), sigma = V(sigma_a) / ((t + 1.0) * (t + 1.0));
    double nth, nthd, nqd, sum_b[2] = {0.0, 0.0}, e1n;
    int i;
    s = (o->z[0] * o->z[0] + o->z[1] * o->z[1]) / (2.0 * eps * eps);
    e1n = sqrt(2.0 * s) * eps;
    cs = cos(M_PI_VALUE * s) * cos(M_PI_VALUE * s);
    sdot = (o->z[0] * o->zd[0] + o->z[1] * o->zd[1]) / (eps * eps);
    csdot = -M_PI_VALUE * sin(2.0 * M_PI_VALUE * s) * sdot;
    for (i = 0; i < 2; i++) {
        w[i] = -cs * V(K1)[i] * o->z[i] + V(xd_ref)[i];
        wdot[i] = -csdot * V(K1)[i] * o->z[i] - cs * V(K1)[i] * o->zd[i] + V(xdd_ref)[i];
    }
    for (i = 0; i < 2; i++) th[i] = o->Jinv[i][0] * w[0] + o->Jinv[i][1] * w[1]; /* eq. (23) */
    for (i = 0; i < 2; i++) tmp[i] = wdot[i] - (o->Jdot[i][0] * th[0] + o->Jdot[i][1] * th[1]);
    for (i = 0; i < 2; i++) thd[i] = o->Jinv[i][0] * tmp[0] + o->Jinv[i][1] * tmp[1];
    for (i = 0; i < 2; i++) e2[i] = qd[i] - th[i];
    e2sq = e2[0] * e2[0] + e2[1] * e2[1];
    e2n = sqrt(e2sq);
    model_inertia_eigenvalues(c, o, &lo, &hi);
    if (V(lambda_max) > 0.0) hi = V(lambda_max); /* paper B's printed constants, when given */
    if (V(lambda_min) > 0.0) lo = V(lambda_min);
    b1 = cos(M_PI_VALUE * hi * e2sq / (2.0 * rho * rho));
    b2 = cos(M_PI_VALUE * lo * e2sq / (2.0 * rho * rho));
    b1 *= b1;
    b2 *= b2;
    o->P = 0.0;
    o->region = 1; /* the robot leads everywhere in MODE_TAN_BLF */
    o->margin = eps - e1n;
    o->violation = s >= 0.5 || hi * e2sq >= rho * rho || b1 < 1e-12;
    o->V1 = eps * eps / M_PI_VALUE * tan(M_PI_VALUE * fmin(s, 0.5 - 1e-12));
    nth = sqrt(th[0] * th[0] + th[1] * th[1]);
    nthd = sqrt(thd[0] * thd[0] + thd[1] * thd[1]);
    nqd = sqrt(qd[0] * qd[0] + qd[1] * qd[1]);
    phi[0] = nthd;
    phi[1] = nqd * nth;
    phi[2] = phi[3] = 1.0;
    memset(o->c_rate, 0, sizeof o->c_rate);
    if (o->violation) { /* the law is undefined past the constraints: restore, boundedly */
        double f[2];
        for (i = 0; i < 2; i++) f[i] = -V(restore_force) * o->z[i] / fmax(e1n, 1e-12) - V(K_s)[i] * o->zd[i];
        for (i = 0; i < 2; i++) o->tau_raw[i] = o->J[0][i] * f[0] + o->J[1][i] * f[1];
        return;
    }
    for (i = 0; i < 4; i++) {
        double den = phi[i] * e2n + b1 * omega;
        double ci = c->core.s.c_hat[i];
        sum_b[0] += fabs(ci) * phi[i] * phi[i] * e2[0] / den;
        sum_b[1] += fabs(ci) * phi[i] * phi[i] * e2[1] / den;
        o->c_rate[i] = -V(Gamma)[i] * (sigma * ci - phi[i] * phi[i] * e2sq / (b1 * den));
    }
    for (i = 0; i < 2; i++) {
        double jt = o->J[0][i] * o->z[0] + o->J[1][i] * o->z[1];
        o->tau_raw[i] = -b1 * jt / cs - b2 * V(K2)[i] * e2[i] - b2 / b1 * sum_b[i]; /* eqs. (27)-(29) */
    }
}

/* The arm's motion and its error to the reference. */
static void tracking(const Instance *c, Control *o)
{
    int i;
    kinematics(c, o);
    for (i = 0; i < 2; i++) {
        o->z[i] = o->x[i] - V(x_ref)[i];
        o->zd[i] = o->xd[i] - V(xd_ref)[i];
    }
}

/* Modes 0-2: the regions, the barrier, the reference motion and the regressor at this
 * sample (eqs. (16)-(23)): everything but the estimates' share of the command, so that a
 * sub-step's evaluation serves the outputs that follow it (see model_update_outputs). */
static void motion(const Instance *c, Control *o)
{
    double zz, fz, qdr[2], qddr[2], tmp[2], Yq[2][K], kd = S(k_d);
    int i, j, N = V(N);
    tracking(c, o);
    zz = o->z[0] * o->z[0] + o->z[1] * o->z[1];
    fz = zz - V(r) * V(r);
    o->norm_z = sqrt(zz);
    o->region = fz > 0.0;
    o->violation = o->norm_z >= V(r_safe);
    o->margin = V(r_safe) - o->norm_z;
    memset(o->dP, 0, sizeof o->dP);
    memset(o->d2P, 0, sizeof o->d2P);
    o->P = 0.0;
    if (o->region) { /* eq. (17) and its derivatives */
        double fN1 = pow(fz, N - 1), fN2 = pow(fz, N - 2);
        o->P = V(K_i) * fN1 * fz;
        for (i = 0; i < 2; i++) {
            o->dP[i] = V(K_i) * N * fN1 * 2.0 * o->z[i];
            for (j = 0; j < 2; j++)
                o->d2P[i][j] = V(K_i) * N * ((N - 1) * fN2 * 4.0 * o->z[i] * o->z[j] + (i == j ? 2.0 * fN1 : 0.0));
        }
    }
    /* V1 stays finite past the barrier: the denominator is floored */
    o->V1 = 0.5 * log(kd * kd / fmax(kd * kd - o->P * o->P, 1e-30 * kd * kd));
    for (i = 0; i < 2; i++) {
        if (V(mode) == MODE_IMPEDANCE && V(M_d)[i] > 0.0) { /* M_d zdd + B_d zd + K_d z = f_e, by computed torque */
            o->alpha[i] = o->xd[i];
            o->alphad[i] = V(xdd_ref)[i] + (V(f_sensor)[i] - V(B_d)[i] * o->zd[i] - V(K_d)[i] * o->z[i]) / V(M_d)[i];
        } else if (V(mode) == MODE_IMPEDANCE) { /* M_d = 0: the admittance B_d zd + K_d z = f_e */
            double zdc = (V(f_sensor)[i] - V(K_d)[i] * o->z[i]) / V(B_d)[i]; /* velocity reference of z */
            o->alpha[i] = o->xd[i];
            o->alphad[i] = V(xdd_ref)[i] - V(K_d)[i] * o->zd[i] / V(B_d)[i] + V(K_adm)[i] * (zdc - o->zd[i]);
        } else {
            double b = V(mode) == MODE_REGION_BLF ? V(beta) : 0.0;
            o->alpha[i] = V(xd_ref)[i] - b * o->dP[i];
            o->alphad[i] = V(xdd_ref)[i] - b * (o->d2P[i][0] * o->zd[0] + o->d2P[i][1] * o->zd[1]);
        }
        o->v[i] = o->xd[i] - o->alpha[i];
        o->g[i] = o->violation ? 0.0 : -o->P * o->dP[i] / (kd * kd - o->P * o->P);
    }
    /* joint-space reference motion for the regressor */
    for (i = 0; i < 2; i++) qdr[i] = o->Jinv[i][0] * o->alpha[0] + o->Jinv[i][1] * o->alpha[1];
    for (i = 0; i < 2; i++) tmp[i] = o->alphad[i] - (o->Jdot[i][0] * qdr[0] + o->Jdot[i][1] * qdr[1]);
    for (i = 0; i < 2; i++) qddr[i] = o->Jinv[i][0] * tmp[0] + o->Jinv[i][1] * tmp[1];
    joint_regressor(c, o, qdr, qddr, Yq);
    for (i = 0; i < 2; i++) /* Y_d = J^-T Y_q */
        for (j = 0; j < K; j++) o->Yd[i][j] = o->Jinv[0][i] * Yq[0][j] + o->Jinv[1][i] * Yq[1][j];
    for (i = 0; i < 2; i++) /* the viscous columns: Y_q[j][K + j] = qd_r,j */
        for (j = 0; j < 2; j++) o->Ydf[i][j] = o->Jinv[j][i] * qdr[j];
}

/* Modes 0-2: the command from the motion and the current estimates (eq. (28)). */
static void command(const Instance *c, Control *o)
{
    int i, j;
    for (i = 0; i < 2; i++) {
        double model = 0.0;
        for (j = 0; j < K; j++) model += o->Yd[i][j] * S(theta)[j];
        if (V(friction_regressor))
            model += o->Ydf[i][0] * S(theta_f)[0] + o->Ydf[i][1] * S(theta_f)[1];
        if (V(mode) == MODE_REGION_BLF && o->violation) { /* bounded restoring force toward the reference */
            o->f[i] = -V(restore_force) * o->z[i] / o->norm_z - V(K_s)[i] * o->zd[i];
        } else if (V(mode) == MODE_REGION_BLF) {
            o->f[i] = o->g[i] - V(K_s)[i] * o->v[i] + model - (o->region ? 1.0 : 0.0) * V(f_sensor)[i];
        } else if (V(mode) == MODE_IMPEDANCE) {
            o->f[i] = model - V(f_sensor)[i]; /* M_x a_d + C_x xd + G_x - f_e */
        } else { /* MODE_PD */
            o->f[i] = -V(K_p)[i] * o->z[i] - V(K_v)[i] * o->zd[i];
        }
    }
    for (i = 0; i < 2; i++) o->tau_raw[i] = o->J[0][i] * o->f[0] + o->J[1][i] * o->f[1];
    saturate(c, o);
}

static void compute(const Instance *c, Control *o, double t)
{
    if (V(mode) == MODE_TAN_BLF) {
        tracking(c, o);
        tan_blf(c, o, t);
        saturate(c, o);
        return;
    }
    motion(c, o);
    command(c, o);
}

/* The barrier constant k_d = K_i (r_safe^2 - r^2)^N, derived at initialization. */
static double barrier(const Instance *c) { return V(K_i) * pow(V(r_safe) * V(r_safe) - V(r) * V(r), V(N)); }

fmi2Status model_validate(Instance *c)
{
    fmi2Status st = fmi2OK;
    st = fmu_worst(st, fmu_require(c, V(mode) != MODE_BIMANUAL, VR_mode, "4 (bimanual) is the mode of the blf_dual "
                                   "FMU, for exo_dual; this FMU controls one planar arm"));
    st = fmu_worst(st, fmu_require(c, V(r_safe) > V(r), VR_r_safe, "must exceed the human-region radius r, "
                                   "or the barrier k_d = K_i (r_safe^2 - r^2)^N cannot act"));
    st = fmu_worst(st, fmu_require(c, V(K_i) > 0.0, VR_K_i, "must be > 0, or k_d <= 0 and the barrier cannot act"));
    st = fmu_worst(st, fmu_require(c, V(N) % 2 == 0, VR_N, "must be even (eq. (17))"));
    st = fmu_worst(st, fmu_require(c, V(model_l)[0] > 0.0 && V(model_l)[1] > 0.0, VR_model_l, "must be > 0"));
    st = fmu_worst(st, fmu_require(c, V(epsilon) > 0.0, VR_epsilon, "must be > 0"));
    st = fmu_worst(st, fmu_require(c, (V(M_d)[0] > 0.0 || V(B_d)[0] > 0.0) && (V(M_d)[1] > 0.0 || V(B_d)[1] > 0.0),
                                   VR_B_d, "must be > 0 on an axis where M_d = 0 (the admittance divides by it)"));
    st = fmu_worst(st, fmu_require(c, (V(M_d)[0] > 0.0 || V(K_adm)[0] > 0.0) && (V(M_d)[1] > 0.0 || V(K_adm)[1] > 0.0),
                                   VR_K_adm, "must be > 0 on an axis where M_d = 0, or the admittance's velocity "
                                             "reference is not tracked"));
    st = fmu_worst(st, fmu_require(c, !(V(lambda_max) > 0.0 && V(lambda_min) > V(lambda_max)), VR_lambda_min,
                                   "must not exceed lambda_max (beta_1 <= beta_2)"));
    st = fmu_worst(st, fmu_require(c, V(rho) > 0.0, VR_rho, "must be > 0"));
    st = fmu_worst(st, fmu_require(c, V(omega_a) > 0.0, VR_omega_a, "must be > 0 (eq. (29) divides by it)"));
    if (st <= fmi2Warning) {
        double kd = barrier(c);
        /* V1 takes the logarithm of k_d^2 over max(k_d^2 - P^2, 1e-30 k_d^2): both must be normal */
        st = fmu_worst(st, fmu_require(c, kd > 0.0 && isfinite(kd * kd) && 1e-30 * (kd * kd) >= DBL_MIN, VR_K_i,
                                       "gives a barrier k_d = K_i (r_safe^2 - r^2)^N outside [1.5e-139, 1.3e154], "
                                       "whose square underflows or overflows"));
    }
    return st;
}

fmi2Status model_initialize(Instance *c)
{
    memcpy(S(theta), V(theta0), sizeof S(theta));
    memcpy(S(theta_f), V(theta_friction0), sizeof S(theta_f));
    memset(S(c_hat), 0, sizeof S(c_hat)); /* zero after fmi2Reset too: a restored state cannot leave others */
    S(k_d) = barrier(c);
    return fmi2OK;
}

fmi2Status model_substep(Instance *c, double t, double h)
{
    Control o, *m;
    double next[K], next_f[2];
    int j, friction = V(friction_regressor) && V(gamma_friction) != 0.0;
    c->scratch.ready = 0;
    if (V(mode) == MODE_TAN_BLF) {
        double c_next[4];
        compute(c, &o, t);
        if (o.violation) return fmi2OK; /* no adaptation while restoring */
        for (j = 0; j < 4; j++) {
            c_next[j] = S(c_hat)[j] + h * o.c_rate[j];
            if (!isfinite(c_next[j])) return fmu_discard_nonfinite(c, "the adaptive bound c_hat", c_next[j]);
        }
        memcpy(S(c_hat), c_next, sizeof c_next);
        return fmi2OK;
    }
    if (V(mode) != MODE_REGION_BLF || (V(gamma) == 0.0 && !friction)) return fmi2OK;
    m = &c->scratch.motion;
    motion(c, m);
    c->scratch.ready = 1;
    if (m->violation) return fmi2OK; /* no adaptation while restoring */
    for (j = 0; j < K; j++) { /* eq. (24), forward Euler over the sample */
        next[j] = V(gamma) == 0.0 ? S(theta)[j]
                                  : S(theta)[j] - V(gamma) * h * (m->Yd[0][j] * m->v[0] + m->Yd[1][j] * m->v[1]);
        if (!isfinite(next[j])) return fmu_discard_nonfinite(c, "the parameter estimate theta_hat", next[j]);
    }
    for (j = 0; j < 2; j++) { /* the friction columns, adapted alike */
        next_f[j] = !friction ? S(theta_f)[j]
                              : S(theta_f)[j] - V(gamma_friction) * h * (m->Ydf[0][j] * m->v[0] + m->Ydf[1][j] * m->v[1]);
        if (!isfinite(next_f[j])) return fmu_discard_nonfinite(c, "the friction estimate theta_friction_hat", next_f[j]);
    }
    memcpy(S(theta), next, sizeof next);
    memcpy(S(theta_f), next_f, sizeof next_f);
    return fmi2OK;
}

void model_end_step(Instance *c) { (void)c; }

/* After a fmi2DoStep's sub-steps, the motion the last one evaluated (the same inputs and
 * parameters; the motion does not depend on time or on the estimates) is taken as it is,
 * and only the command is computed again, with the estimates that sub-step adapted: the
 * law was evaluated twice a step. */
void model_update_outputs(Instance *c)
{
    Control fresh, *o = &fresh;
    int i;
    if (fmu_after_substeps(c) && c->scratch.ready) {
        o = &c->scratch.motion;
        command(c, o);
    } else {
        compute(c, o, fmu_time(c));
    }
    c->scratch.ready = 0;
    for (i = 0; i < 2; i++) {
        V(tau)[i] = o->tau[i];
        V(z)[i] = o->z[i];
    }
    V(P) = o->P;
    V(V1) = o->V1;
    V(region) = o->region;
    V(barrier_margin) = o->margin;
    V(saturated) = o->saturated;
    V(violation) = o->violation;
    memcpy(V(theta_hat), S(theta), sizeof S(theta));
    memcpy(V(c_hat), S(c_hat), sizeof S(c_hat));
    memcpy(V(theta_friction_hat), S(theta_f), sizeof S(theta_f));
}

/* A restored state: finite estimates (that k_d is the parameters' barrier is
 * model_derive_state's). */
fmi2Status model_validate_state(Instance *c, int initialized)
{
    fmi2Status st = fmu_state_finite(c, S(theta), K, "theta");
    (void)initialized;
    st = fmu_worst(st, fmu_state_finite(c, S(c_hat), 4, "c_hat"));
    st = fmu_worst(st, fmu_state_finite(c, S(theta_f), 2, "theta_f"));
    return fmu_worst(st, fmu_state_finite(c, &S(k_d), 1, "k_d"));
}

/* The barrier K_i (r_safe^2 - r^2)^N: relative only, it may be as small as 1.5e-139. */
static const FmuDerivedField DERIVED[] = {FMU_DERIVED_REAL(k_d, 0.0)};

fmi2Status model_derive_state(Instance *c, const FmuDerivedField **fields, size_t *n)
{
    *fields = DERIVED;
    *n = 1;
    S(k_d) = barrier(c);
    return fmi2OK;
}
#endif
