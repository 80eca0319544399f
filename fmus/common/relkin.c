/* Relative kinematics, paper B eqs. (1)-(2) and Sec. IV's partition (relkin.h). */
#include <math.h>
#include <string.h>

#include "mat3.h"
#include "relkin.h"

void relkin_RA(const double Ro[9], double RA[36])
{
    int r, k;
    memset(RA, 0, 36 * sizeof *RA);
    for (r = 0; r < 3; r++)
        for (k = 0; k < 3; k++) RA[r * 6 + k] = RA[(r + 3) * 6 + k + 3] = Ro[r * 3 + k];
}

/* [I, -S(Ro t); 0, I] */
static void shift_matrix(const double Ro[9], const double t[3], double P[36])
{
    double w[3], S[9];
    int r, k;
    for (r = 0; r < 3; r++) w[r] = Ro[r * 3] * t[0] + Ro[r * 3 + 1] * t[1] + Ro[r * 3 + 2] * t[2];
    skew(w, S);
    memset(P, 0, 36 * sizeof *P);
    for (r = 0; r < 6; r++) P[r * 6 + r] = 1.0;
    for (r = 0; r < 3; r++)
        for (k = 0; k < 3; k++) P[r * 6 + 3 + k] = -S[r * 3 + k];
}

void relkin_P(const double Ro[9], const double chi_co[3], double P[36]) { shift_matrix(Ro, chi_co, P); }
void relkin_Q(const double Ro[9], const double chi_ho[3], double Q[36]) { shift_matrix(Ro, chi_ho, Q); }

/* out (6 x n) = diag(Ro^T, Ro^T) in (6 x n) */
static void rotate_rows(int n, const double Ro[9], const double *in, double *out, double sign)
{
    int b, r, j;
    for (b = 0; b < 2; b++)
        for (r = 0; r < 3; r++)
            for (j = 0; j < n; j++)
                out[(3 * b + r) * n + j] = sign * (Ro[r] * in[(3 * b) * n + j] + Ro[3 + r] * in[(3 * b + 1) * n + j] +
                                                   Ro[6 + r] * in[(3 * b + 2) * n + j]);
}

/* out (6 x n) = P in, P = [I, -S(w); 0, I] with w = Ro chi_co: the linear rows gain w x (angular) */
static void shift_rows(int n, const double w[3], const double *in, double *out)
{
    int j;
    memcpy(out, in, 6 * (size_t)n * sizeof *out);
    for (j = 0; j < n; j++) {
        double a[3] = {in[3 * n + j], in[4 * n + j], in[5 * n + j]}, c[3];
        cross(w, a, c);
        out[j] -= c[0];
        out[n + j] -= c[1];
        out[2 * n + j] -= c[2];
    }
}

static void world_offset(const double Ro[9], const double chi_co[3], double w[3])
{
    int r;
    for (r = 0; r < 3; r++) w[r] = Ro[r * 3] * chi_co[0] + Ro[r * 3 + 1] * chi_co[1] + Ro[r * 3 + 2] * chi_co[2];
}

/* place a 6 x nX block into the 6 x (nA + nB) matrix at column c0 */
static void put_block(int n, int c0, int nx, const double *blk, double *M)
{
    int r, j;
    for (r = 0; r < 6; r++)
        for (j = 0; j < nx; j++) M[r * n + c0 + j] = blk[r * nx + j];
}

void relkin_jacobian(int nA, int nB, const double Ro[9], const double chi_co[3], const double *JA,
                     const double *JB, double *JR)
{
    double w[3], tA[6 * RELKIN_MAX_N], tB[6 * RELKIN_MAX_N], pB[6 * RELKIN_MAX_N];
    world_offset(Ro, chi_co, w);
    rotate_rows(nA, Ro, JA, tA, 1.0);          /* R_A^-1 J_A */
    shift_rows(nB, w, JB, pB);                 /* P J_B */
    rotate_rows(nB, Ro, pB, tB, -1.0);         /* -R_A^-1 P J_B */
    put_block(nA + nB, 0, nA, tA, JR);
    put_block(nA + nB, nA, nB, tB, JR);
}

void relkin_jacobian_dot(int nA, int nB, const double Ro[9], const double chi_co[3], const double wo[3],
                         const double dp[3], const double *JA, const double *JB, const double *JAd,
                         const double *JBd, double *JRd)
{
    /* d/dt [R^T J_A] = R^T (J_A' - S(wo) J_A) (per 3-row block), d(R^T)/dt = -R^T S(wo);
     * d/dt [-R^T P J_B] = -R^T (P J_B' + P' J_B - S(wo) P J_B), P' = [0, -S(dp); 0, 0],
     * dp = d/dt (Ro chi_co) = d/dt (chi_c - chi_o). */
    int n = nA + nB, b, r, j;
    double w[3], a[6 * RELKIN_MAX_N], pb[6 * RELKIN_MAX_N], pbd[6 * RELKIN_MAX_N], t[6 * RELKIN_MAX_N];
    world_offset(Ro, chi_co, w);
    /* arm A: a = J_A' - S(wo) J_A (per block) */
    for (b = 0; b < 2; b++)
        for (j = 0; j < nA; j++) {
            double col[3] = {JA[(3 * b) * nA + j], JA[(3 * b + 1) * nA + j], JA[(3 * b + 2) * nA + j]}, c[3];
            cross(wo, col, c);
            for (r = 0; r < 3; r++) a[(3 * b + r) * nA + j] = JAd[(3 * b + r) * nA + j] - c[r];
        }
    rotate_rows(nA, Ro, a, t, 1.0);
    put_block(n, 0, nA, t, JRd);
    /* arm B */
    shift_rows(nB, w, JB, pb);
    shift_rows(nB, w, JBd, pbd);
    for (j = 0; j < nB; j++) {
        double ang[3] = {JB[3 * nB + j], JB[4 * nB + j], JB[5 * nB + j]}, c[3];
        cross(dp, ang, c); /* P' J_B: linear rows -dp x ang */
        for (r = 0; r < 3; r++) pbd[r * nB + j] -= c[r];
    }
    for (b = 0; b < 2; b++)
        for (j = 0; j < nB; j++) {
            double col[3] = {pb[(3 * b) * nB + j], pb[(3 * b + 1) * nB + j], pb[(3 * b + 2) * nB + j]}, c[3];
            cross(wo, col, c);
            for (r = 0; r < 3; r++) a[(3 * b + r) * nB + j] = pbd[(3 * b + r) * nB + j] - c[r];
        }
    rotate_rows(nB, Ro, a, t, -1.0);
    put_block(n, nA, nB, t, JRd);
}

void relkin_frame_jacobian(int n, const double (*z)[3], const double (*o)[3], const double p[3], double *J)
{
    int i, r;
    for (i = 0; i < n; i++) {
        double d[3] = {p[0] - o[i][0], p[1] - o[i][1], p[2] - o[i][2]}, c[3];
        cross(z[i], d, c);
        for (r = 0; r < 3; r++) {
            J[r * n + i] = c[r];
            J[(r + 3) * n + i] = z[i][r];
        }
    }
}

void relkin_frame_jacobian_dot(int n, const double (*z)[3], const double (*o)[3], const double p[3],
                               const double *qd, double *Jd)
{
    /* column i: [z_i' x (p - o_i) + z_i x (p' - o_i'); z_i'], z_i' = w_i x z_i with w_i
     * the angular velocity of body i, o_i' the velocity of its origin, p' of the point */
    double w[3] = {0.0, 0.0, 0.0}, pd[3] = {0.0, 0.0, 0.0}, od[3];
    int i, j, r;
    for (j = 0; j < n; j++) {
        double d[3] = {p[0] - o[j][0], p[1] - o[j][1], p[2] - o[j][2]}, c[3];
        cross(z[j], d, c);
        for (r = 0; r < 3; r++) pd[r] += c[r] * qd[j];
    }
    for (i = 0; i < n; i++) {
        double zd[3], d[3], c1[3], c2[3], v[3];
        for (r = 0; r < 3; r++) {
            w[r] += z[i][r] * qd[i];
            od[r] = 0.0;
        }
        for (j = 0; j < i; j++) {
            double e[3] = {o[i][0] - o[j][0], o[i][1] - o[j][1], o[i][2] - o[j][2]}, c[3];
            cross(z[j], e, c);
            for (r = 0; r < 3; r++) od[r] += c[r] * qd[j];
        }
        cross(w, z[i], zd);
        for (r = 0; r < 3; r++) {
            d[r] = p[r] - o[i][r];
            v[r] = pd[r] - od[r];
        }
        cross(zd, d, c1);
        cross(z[i], v, c2);
        for (r = 0; r < 3; r++) {
            Jd[r * n + i] = c1[r] + c2[r];
            Jd[(r + 3) * n + i] = zd[r];
        }
    }
}

void relkin_constraint(int n, const double chi_co[3], const double a[3], const double *JR, double h[3],
                       double *Jh)
{
    int j;
    h[0] = chi_co[2];
    h[1] = a[0];
    h[2] = a[1];
    for (j = 0; j < n; j++) {
        double wx = JR[3 * n + j], wy = JR[4 * n + j], wz = JR[5 * n + j];
        Jh[j] = JR[2 * n + j];
        Jh[n + j] = wy * a[2] - wz * a[1];
        Jh[2 * n + j] = wz * a[0] - wx * a[2];
    }
}

int relkin_solve(int l, double *M, double *b, int nrhs)
{
    int i, j, k, r;
    for (k = 0; k < l; k++) {
        int p = k;
        double big = fabs(M[k * l + k]);
        for (i = k + 1; i < l; i++)
            if (fabs(M[i * l + k]) > big) {
                big = fabs(M[i * l + k]);
                p = i;
            }
        if (!(big > 1e-300)) return -1;
        if (p != k) {
            for (j = 0; j < l; j++) {
                double t = M[k * l + j];
                M[k * l + j] = M[p * l + j];
                M[p * l + j] = t;
            }
            for (r = 0; r < nrhs; r++) {
                double t = b[k * nrhs + r];
                b[k * nrhs + r] = b[p * nrhs + r];
                b[p * nrhs + r] = t;
            }
        }
        for (i = k + 1; i < l; i++) {
            double f = M[i * l + k] / M[k * l + k];
            for (j = k; j < l; j++) M[i * l + j] -= f * M[k * l + j];
            for (r = 0; r < nrhs; r++) b[i * nrhs + r] -= f * b[k * nrhs + r];
        }
    }
    for (k = l - 1; k >= 0; k--)
        for (r = 0; r < nrhs; r++) {
            double s = b[k * nrhs + r];
            for (j = k + 1; j < l; j++) s -= M[k * l + j] * b[j * nrhs + r];
            b[k * nrhs + r] = s / M[k * l + k];
        }
    return 0;
}

int relkin_solve_omega(int n, int l, const int *idx1, const int *idx2, RelkinEval eval, void *ctx, double *q,
                       double tol, int max_iter)
{
    double h[RELKIN_MAX_L], Jh[RELKIN_MAX_L * RELKIN_MAX_N], M2[RELKIN_MAX_L * RELKIN_MAX_L];
    int it, i, k;
    (void)idx1;
    for (it = 0; it <= max_iter; it++) {
        double norm = 0.0;
        eval(ctx, q, h, Jh);
        for (i = 0; i < l; i++) norm = fmax(norm, fabs(h[i]));
        if (norm <= tol) return it;
        if (it == max_iter) break;
        for (i = 0; i < l; i++)
            for (k = 0; k < l; k++) M2[i * l + k] = Jh[i * n + idx2[k]];
        if (relkin_solve(l, M2, h, 1) != 0) return -1;
        for (k = 0; k < l; k++) q[idx2[k]] -= h[k];
    }
    return -1;
}

int relkin_partition_A(int n, int l, const int *idx1, const int *idx2, const double *Jh, double *A)
{
    int m = n - l, i, k;
    double M2[RELKIN_MAX_L * RELKIN_MAX_L], B[RELKIN_MAX_L * RELKIN_MAX_N];
    for (i = 0; i < l; i++) {
        for (k = 0; k < l; k++) M2[i * l + k] = Jh[i * n + idx2[k]];
        for (k = 0; k < m; k++) B[i * m + k] = -Jh[i * n + idx1[k]];
    }
    if (relkin_solve(l, M2, B, m) != 0) return -1;
    memset(A, 0, (size_t)n * (size_t)m * sizeof *A);
    for (k = 0; k < m; k++) A[idx1[k] * m + k] = 1.0;
    for (i = 0; i < l; i++)
        for (k = 0; k < m; k++) A[idx2[i] * m + k] = B[i * m + k];
    return 0;
}
