/* Paper B's bimanual law, B(23), (27)-(29) and (30)-(33); the readings are in bimanual.h. */
#include "bimanual.h"

#include <math.h>
#include <string.h>

#include "relkin.h"

#define PI 3.14159265358979323846

/* q1: the drawing arm's shoulder flexion and elbow; q2 the rest (bimanual.h) */
static const int IDX1[BIM_N1] = {1, 2};
static const int IDX2[BIM_L] = {0, 3, 4};

static double norm2(const double *v, int n)
{
    double s = 0.0;
    int i;
    for (i = 0; i < n; i++) s += v[i] * v[i];
    return sqrt(s);
}

static double cos2(double x)
{
    double c = cos(x);
    return c * c;
}

void bimanual_reset(BimanualState *s)
{
    memset(s, 0, sizeof *s);
}

double bimanual_e2_bound(const BimanualParams *p)
{
    return p->rho / sqrt(fmax(p->lambda_max, 1.0));
}

/* The partition of Sec. IV: A(q1) = dq/dq1 from dh/dq, and J1 = dX1/dq1 = Jt A. */
static int partition(const BimanualInputs *in, double A[BIM_N * BIM_N1], double J1[BIM_N1 * BIM_N1])
{
    int i, j, k;
    if (relkin_partition_A(BIM_N, BIM_L, IDX1, IDX2, in->Jh, A) != 0) return BIM_SINGULAR_PARTITION;
    for (i = 0; i < BIM_N1; i++)
        for (j = 0; j < BIM_N1; j++) {
            double v = 0.0;
            for (k = 0; k < BIM_N; k++) v += in->Jt[i * BIM_N + k] * A[k * BIM_N1 + j];
            J1[i * BIM_N1 + j] = v;
        }
    return BIM_OK;
}

/* tau = A (A^T A)^-1 T + Jn^T tau_f, tau_f of (32) (bimanual.h: the readings). */
static int map_back(const BimanualParams *p, const BimanualInputs *in, const double A[BIM_N * BIM_N1],
                    BimanualOut *out)
{
    double ata[BIM_N1 * BIM_N1], y[BIM_N1];
    int i, j, k;
    for (i = 0; i < BIM_N1; i++)
        for (j = 0; j < BIM_N1; j++) {
            double v = 0.0;
            for (k = 0; k < BIM_N; k++) v += A[k * BIM_N1 + i] * A[k * BIM_N1 + j];
            ata[i * BIM_N1 + j] = v;
        }
    memcpy(y, out->T, sizeof y);
    if (relkin_solve(BIM_N1, ata, y, 1) != 0) return BIM_SINGULAR_PARTITION;
    for (k = 0; k < BIM_N; k++) {
        double v = 0.0;
        for (j = 0; j < BIM_N1; j++) v += A[k * BIM_N1 + j] * y[j];
        out->tau_m[k] = v;
    }
    out->tau_f = p->lambda_d - p->Kf * (in->lambda - p->lambda_d);
    for (k = 0; k < BIM_N; k++) out->tau[k] = out->tau_m[k] + in->Jh[k] * out->tau_f;
    return BIM_OK;
}

int bimanual_law(const BimanualParams *p, BimanualState *s, const BimanualInputs *in, double h, BimanualOut *out)
{
    double A[BIM_N * BIM_N1], J1[BIM_N1 * BIM_N1], ata[BIM_N1 * BIM_N1], rhs[BIM_N1];
    double theta_dot[BIM_N1], omega, sigma, ne1, ne2, ntheta, nqd, tp1 = in->t + 1.0;
    int i, k, why;

    for (i = 0; i < BIM_N1; i++) out->e1[i] = in->X1[i] - in->X1d[i];
    ne1 = norm2(out->e1, BIM_N1);
    if ((why = partition(in, A, J1)) != BIM_OK) return why;
    if (!(ne1 < p->eps)) return BIM_E1_OUTSIDE;
    out->cos1 = cos2(PI * ne1 * ne1 / (2.0 * p->eps * p->eps));

    /* (23): vartheta_1 = J1^+ (-cos^2(pi e1.e1 / 2 eps^2) K1 e1 + X1d') */
    for (i = 0; i < BIM_N1; i++) rhs[i] = -out->cos1 * p->K1[i] * out->e1[i] + in->X1d_dot[i];
    memcpy(ata, J1, sizeof ata);
    if (relkin_solve(BIM_N1, ata, rhs, 1) != 0) return BIM_SINGULAR_J1;
    memcpy(out->theta, rhs, sizeof out->theta);

    for (i = 0; i < BIM_N1; i++) out->e2[i] = in->qd[IDX1[i]] - out->theta[i];
    ne2 = norm2(out->e2, BIM_N1);
    if (!(ne2 < bimanual_e2_bound(p))) return BIM_E2_OUTSIDE;

    for (i = 0; i < BIM_N1; i++) theta_dot[i] = s->have_prev && h > 0.0 ? (out->theta[i] - s->theta_prev[i]) / h : 0.0;
    ntheta = norm2(out->theta, BIM_N1);
    nqd = norm2(in->qd, BIM_N);
    out->Phi[0] = norm2(theta_dot, BIM_N1);
    out->Phi[1] = nqd * ntheta;
    out->Phi[2] = 1.0;
    out->Phi[3] = 1.0;

    out->beta1 = cos2(PI * p->lambda_max * ne2 * ne2 / (2.0 * p->rho * p->rho));
    out->beta2 = cos2(PI * p->lambda_min * ne2 * ne2 / (2.0 * p->rho * p->rho));
    omega = p->omega0 / (tp1 * tp1);
    sigma = p->sigma0 / (tp1 * tp1);

    /* (28): T_a = -beta_1 J1^T e1 / cos^2(..) - beta_2 K2 e2 */
    for (i = 0; i < BIM_N1; i++) {
        double jte = 0.0;
        for (k = 0; k < BIM_N1; k++) jte += J1[k * BIM_N1 + i] * out->e1[k];
        out->Ta[i] = -out->beta1 * jte / out->cos1 - out->beta2 * p->K2[i] * out->e2[i];
    }
    /* (29): T_b = -(beta_2 / beta_1) sum_i |c_i| Phi_i^2 e2 / (Phi_i |e2| + beta_1 omega_i) */
    {
        double gain = 0.0;
        for (k = 0; k < BIM_NC; k++)
            gain += fabs(s->c_hat[k]) * out->Phi[k] * out->Phi[k] / (out->Phi[k] * ne2 + out->beta1 * omega);
        for (i = 0; i < BIM_N1; i++) out->Tb[i] = -(out->beta2 / out->beta1) * gain * out->e2[i];
    }
    for (i = 0; i < BIM_N1; i++) out->T[i] = out->Ta[i] + out->Tb[i];

    /* tau_m = A (A^T A)^-1 T, so that A^T tau_m = T; (32) on the normal (bimanual.h) */
    if ((why = map_back(p, in, A, out)) != BIM_OK) return why;

    out->e1_margin = 1.0 - ne1 / p->eps;

    /* the state advances: c_hat' = -Gamma_i (sigma_i c_i - Phi_i^2 |e2|^2 / (beta_1 (Phi_i |e2| + beta_1 omega_i))) */
    for (k = 0; k < BIM_NC; k++) {
        double den = out->beta1 * (out->Phi[k] * ne2 + out->beta1 * omega);
        double rate = -p->Gamma[k] * (sigma * s->c_hat[k] - out->Phi[k] * out->Phi[k] * ne2 * ne2 / den);
        s->c_hat[k] += h * rate;
    }
    memcpy(s->theta_prev, out->theta, sizeof s->theta_prev);
    s->have_prev = 1;
    return BIM_OK;
}

int bimanual_impedance(const BimanualParams *p, const double B_d[BIM_N1], const double K_d[BIM_N1],
                       const BimanualInputs *in, BimanualOut *out)
{
    double A[BIM_N * BIM_N1], J1[BIM_N1 * BIM_N1], F[BIM_N1];
    int i, k, why;
    for (i = 0; i < BIM_N1; i++) out->e1[i] = in->X1[i] - in->X1d[i];
    if ((why = partition(in, A, J1)) != BIM_OK) return why;
    /* F = -B_d (X1' - X1d') - K_d e1, X1' = J1 qd1: the robot a damper and a spring about X1d */
    for (i = 0; i < BIM_N1; i++) {
        double x1d = 0.0;
        for (k = 0; k < BIM_N1; k++) x1d += J1[i * BIM_N1 + k] * in->qd[IDX1[k]];
        F[i] = -B_d[i] * (x1d - in->X1d_dot[i]) - K_d[i] * out->e1[i];
    }
    for (i = 0; i < BIM_N1; i++) { /* T = J1^T F */
        out->T[i] = 0.0;
        for (k = 0; k < BIM_N1; k++) out->T[i] += J1[k * BIM_N1 + i] * F[k];
        out->e2[i] = 0.0;
    }
    why = map_back(p, in, A, out);
    out->e1_margin = 1.0 - norm2(out->e1, BIM_N1) / p->eps;
    return why;
}
