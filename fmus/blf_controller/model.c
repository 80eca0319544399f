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
 * alphad = xdd_r - beta d2P/dz2 zd, analytically. f_e is +f_sensor (eq. (14)). */
#include <math.h>
#include <string.h>

#include "fmu_glue.h"

#define K DIM_k
#define SINGULAR_DET 1e-6

typedef struct {
    double x[2], xd[2], J[2][2], Jinv[2][2], Jdot[2][2];
    double z[2], zd[2], P, dP[2], d2P[2][2], V1, margin;
    double alpha[2], alphad[2], v[2], g[2];
    double Yd[2][K], f[2], tau[2];
    int region, violation, saturated;
} Control;

static void kinematics(const Instance *c, Control *o)
{
    const double *q = V(q), *qd = V(qd), l1 = V(model_l)[0], l2 = V(model_l)[1];
    double c1 = cos(q[0]), s1 = sin(q[0]), c12 = cos(q[0] + q[1]), s12 = sin(q[0] + q[1]);
    double w12 = qd[0] + qd[1], det;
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

/* Y_q of the planar 2R model (see the header comment) at (q, qd, qd_r, qdd_r). */
static void joint_regressor(const Instance *c, const double qdr[2], const double qddr[2], double Y[2][K])
{
    const double *q = V(q), *qd = V(qd), gx = V(gravity)[0], gy = V(gravity)[1];
    double c2 = cos(q[1]), s2 = sin(q[1]), s1 = sin(q[0]), c1 = cos(q[0]);
    double s12 = sin(q[0] + q[1]), c12 = cos(q[0] + q[1]);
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

static void compute(const Instance *c, Control *o)
{
    double zz, fz, qdr[2], qddr[2], tmp[2], Yq[2][K], kd = S(k_d);
    int i, j, N = V(N);
    kinematics(c, o);
    for (i = 0; i < 2; i++) {
        o->z[i] = o->x[i] - V(x_ref)[i];
        o->zd[i] = o->xd[i] - V(xd_ref)[i];
    }
    zz = o->z[0] * o->z[0] + o->z[1] * o->z[1];
    fz = zz - V(r) * V(r);
    o->region = fz > 0.0;
    o->violation = sqrt(zz) >= V(r_safe);
    o->margin = V(r_safe) - sqrt(zz);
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
        double b = V(mode) == 0 ? V(beta) : 0.0; /* the baselines track the reference itself */
        o->alpha[i] = V(xd_ref)[i] - b * o->dP[i];
        o->alphad[i] = V(xdd_ref)[i] - b * (o->d2P[i][0] * o->zd[0] + o->d2P[i][1] * o->zd[1]);
        o->v[i] = o->xd[i] - o->alpha[i];
        o->g[i] = o->violation ? 0.0 : -o->P * o->dP[i] / (kd * kd - o->P * o->P);
    }
    /* joint-space reference motion for the regressor */
    for (i = 0; i < 2; i++) qdr[i] = o->Jinv[i][0] * o->alpha[0] + o->Jinv[i][1] * o->alpha[1];
    for (i = 0; i < 2; i++) tmp[i] = o->alphad[i] - (o->Jdot[i][0] * qdr[0] + o->Jdot[i][1] * qdr[1]);
    for (i = 0; i < 2; i++) qddr[i] = o->Jinv[i][0] * tmp[0] + o->Jinv[i][1] * tmp[1];
    joint_regressor(c, qdr, qddr, Yq);
    for (i = 0; i < 2; i++) /* Y_d = J^-T Y_q */
        for (j = 0; j < K; j++) o->Yd[i][j] = o->Jinv[0][i] * Yq[0][j] + o->Jinv[1][i] * Yq[1][j];
    for (i = 0; i < 2; i++) {
        double model = 0.0;
        for (j = 0; j < K; j++) model += o->Yd[i][j] * S(theta)[j];
        if (V(mode) == 0 && o->violation) { /* bounded restoring force toward the reference */
            double nz = sqrt(zz);
            o->f[i] = -V(restore_force) * o->z[i] / nz - V(K_s)[i] * o->zd[i];
        } else if (V(mode) == 0) {
            o->f[i] = o->g[i] - V(K_s)[i] * o->v[i] + model - (o->region ? 1.0 : 0.0) * V(f_sensor)[i];
        } else if (V(mode) == 1) {
            o->f[i] = model - V(B_d)[i] * o->zd[i] - V(K_d)[i] * o->z[i];
        } else {
            o->f[i] = -V(K_p)[i] * o->z[i] - V(K_v)[i] * o->zd[i];
        }
    }
    o->saturated = 0;
    for (i = 0; i < 2; i++) {
        double t = o->J[0][i] * o->f[0] + o->J[1][i] * o->f[1];
        if (!isfinite(t) || fabs(t) > V(tau_max)[i]) {
            o->saturated = 1;
            t = !isfinite(t) ? 0.0 : (t > 0.0 ? V(tau_max)[i] : -V(tau_max)[i]);
        }
        o->tau[i] = t;
    }
}

fmi2Status model_validate(Instance *c)
{
    fmi2Status st = fmi2OK;
    st = fmu_worst(st, fmu_require(c, V(r_safe) > V(r), VR_r_safe, "must exceed the human-region radius r, "
                                   "or the barrier k_d = K_i (r_safe^2 - r^2)^N cannot act"));
    st = fmu_worst(st, fmu_require(c, V(K_i) > 0.0, VR_K_i, "must be > 0, or k_d <= 0 and the barrier cannot act"));
    st = fmu_worst(st, fmu_require(c, V(N) % 2 == 0, VR_N, "must be even (eq. (17))"));
    st = fmu_worst(st, fmu_require(c, V(model_l)[0] > 0.0 && V(model_l)[1] > 0.0, VR_model_l, "must be > 0"));
    if (st <= fmi2Warning) {
        double kd = V(K_i) * pow(V(r_safe) * V(r_safe) - V(r) * V(r), V(N));
        st = fmu_worst(st, fmu_require(c, kd > 0.0 && isfinite(kd), VR_K_i,
                                       "gives a barrier k_d that is not a positive finite number"));
    }
    return st;
}

fmi2Status model_initialize(Instance *c)
{
    memcpy(S(theta), V(theta0), sizeof S(theta));
    S(k_d) = V(K_i) * pow(V(r_safe) * V(r_safe) - V(r) * V(r), V(N));
    return fmi2OK;
}

fmi2Status model_substep(Instance *c, double t, double h)
{
    Control o;
    double next[K];
    int j;
    if (V(mode) != 0 || V(gamma) == 0.0) return fmi2OK;
    compute(c, &o);
    if (o.violation) return fmi2OK; /* no adaptation while restoring */
    for (j = 0; j < K; j++) { /* eq. (24), forward Euler over the sample */
        next[j] = S(theta)[j] - V(gamma) * h * (o.Yd[0][j] * o.v[0] + o.Yd[1][j] * o.v[1]);
        if (!isfinite(next[j])) {
            LOG_WARNING(c, "fmi2DoStep: the parameter estimate became non-finite at t = %g; step discarded", t);
            return fmi2Discard;
        }
    }
    memcpy(S(theta), next, sizeof next);
    return fmi2OK;
}

void model_end_step(Instance *c) { (void)c; }

void model_update_outputs(Instance *c)
{
    Control o;
    int i;
    compute(c, &o);
    for (i = 0; i < 2; i++) {
        V(tau)[i] = o.tau[i];
        V(z)[i] = o.z[i];
    }
    V(P) = o.P;
    V(V1) = o.V1;
    V(region) = o.region;
    V(barrier_margin) = o.margin;
    V(saturated) = o.saturated;
    V(violation) = o.violation;
    memcpy(V(theta_hat), S(theta), sizeof S(theta));
}
