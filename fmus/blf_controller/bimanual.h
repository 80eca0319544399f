/* Paper B's bimanual law: the tan-type BLF adaptive robust motion control on the
 * constrained reduced dynamics, B(23) and B(27)-(29), with the force control B(30)-(33).
 * Plain arrays and no FMI (the FMU hooks are in bimanual_fmu.c); compiled into blf_dual's
 * binary and, unused, into blf_controller's (one folder, one source list).
 *
 * The task of paper B Sec. VI on exo_dual: n = 5 joints (left 3, right 2), l = 3
 * constraints h(q) = [pen tip height above the board; pen axis x, y in board coordinates]
 * (relkin_constraint), so n - l = 2 independent coordinates q1 = (left shoulder flexion,
 * left elbow): joints 2 and 3, the drawing arm's "shoulder" and "elbow" of Table II. X1 is
 * the pen tip on the board plane (board x, y).
 *
 * Readings of what paper B leaves open or prints inconsistently (docs/paperB-control.md):
 *  - J1 = Jt A is square (2 x 2), so J1^+ of (23) is its inverse.
 *  - d(vartheta_1)/dt, needed by Phi_1, is a backward difference over the sample period
 *    (zero at the first sample): the paper gives no model to differentiate.
 *  - c_hat is integrated by explicit Euler, after the torque of the sample is computed.
 *  - tau_m = A (A^T A)^-1 T: the printed A^{+T} T does not map R^(n-l) to R^n; this is
 *    the product with A^T tau_m = T.
 *  - the force term enters as tau = tau_m + Jn^T tau_f (Jn = dh_1/dq). With (21)'s
 *    +J_R^T lambda and the printed tau = tau_m + J_R^T tau_f, (31) gives lambda = W - tau_f,
 *    and (32) then yields (1 - K_f) e_lambda = W - 2 lambda_d, unstable for K_f = 5; (33)
 *    holds when lambda = W + tau_f. Here the contact pushes the pen out of the board with
 *    F_n and lambda = -F_n, so the generalized contact force is Jn^T F_n = -Jn^T lambda:
 *    J_R's normal row is -Jn, and tau_m - J_R^T tau_f = tau_m + Jn^T tau_f gives (33).
 *  - beta_1 = cos^2(pi lambda_max |e2|^2 / (2 rho^2)) reaches 0 at |e2| = rho / sqrt(lambda_max)
 *    (1.06 rad/s for the paper's values), inside Omega_2 = {|e2| < rho}: (29) divides by
 *    beta_1. The law is defined only below that bound, which the refusal uses. */
#ifndef BIMANUAL_H
#define BIMANUAL_H

#define BIM_N 5  /* joints */
#define BIM_L 3  /* constraints */
#define BIM_N1 (BIM_N - BIM_L)
#define BIM_NC 4 /* adaptive bounds c_1..c_4 of Property 5.1 */

typedef struct {
    double K1[BIM_N1], K2[BIM_N1];  /* diagonal gains of (23) and (28) */
    double eps, rho;                /* the constraints |e1| < eps, |e2| < rho */
    double lambda_max, lambda_min;  /* of beta_1, beta_2 */
    double Gamma[BIM_NC];           /* adaptation gains */
    double omega0, sigma0;          /* omega_i = omega0 / (t + 1)^2, sigma_i = sigma0 / (t + 1)^2 (Def. 5.1) */
    double Kf, lambda_d;            /* force control (32) */
} BimanualParams;

typedef struct {
    double c_hat[BIM_NC];
    double theta_prev[BIM_N1];      /* vartheta_1 of the previous sample */
    int have_prev;
} BimanualState;

typedef struct {
    double t;                       /* time of the sample, s (omega_i, sigma_i) */
    double qd[BIM_N];               /* measured joint rates (the law needs no angles: the kinematics come in) */
    double X1[BIM_N1], X1d[BIM_N1], X1d_dot[BIM_N1];
    double Jh[BIM_L * BIM_N];       /* dh/dq, row-major; row 0 the normal (the contact) */
    double Jt[BIM_N1 * BIM_N];      /* dX1/dq, row-major */
    double lambda;                  /* measured normal force, N (negative while pressing) */
} BimanualInputs;

typedef struct {
    double tau[BIM_N], tau_m[BIM_N], tau_f;
    double e1[BIM_N1], e2[BIM_N1], theta[BIM_N1];
    double T[BIM_N1], Ta[BIM_N1], Tb[BIM_N1];
    double beta1, beta2, cos1;      /* cos1 = cos^2(pi e1.e1 / (2 eps^2)) */
    double Phi[BIM_NC];
    double e1_margin;               /* 1 - |e1| / eps */
} BimanualOut;

/* Why a sample is refused (the law undefined or Theorem 5.1's precondition broken). */
enum { BIM_OK = 0, BIM_E1_OUTSIDE = 1, BIM_E2_OUTSIDE = 2, BIM_SINGULAR_PARTITION = 3, BIM_SINGULAR_J1 = 4 };

/* The largest |e2| at which beta_1 > 0: rho / sqrt(lambda_max), and at most rho. */
double bimanual_e2_bound(const BimanualParams *p);

/* One sample of period h: fills out (the torque first, with the state's c_hat) and then
 * advances the state (vartheta_1, c_hat). Returns BIM_OK, or why the law is undefined
 * here; then out->tau is untouched and the state does not advance. */
int bimanual_law(const BimanualParams *p, BimanualState *s, const BimanualInputs *in, double h, BimanualOut *out);

/* Paper B's conventional baseline (Sec. VI): impedance control with M_d = 0, the robot a
 * damper B_d and a spring K_d about X1d on the board plane, T = J1^T F with
 * F = -B_d (X1' - X1d') - K_d e1 (X1' = J1 qd1), mapped back and force-controlled as the
 * law is. It needs no barrier: undefined only where the partition is singular. */
int bimanual_impedance(const BimanualParams *p, const double B_d[BIM_N1], const double K_d[BIM_N1],
                       const BimanualInputs *in, BimanualOut *out);

/* The adaptive robust term's reference state: c_hat = 0, no previous sample. */
void bimanual_reset(BimanualState *s);

#endif
