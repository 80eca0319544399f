/* Relative kinematics of two arms, paper B Sec. II (eqs. (1)-(2)) and the partition of
 * Sec. IV, for the controller and the plant's tests. Plain arrays, no model: the caller
 * supplies each arm's frame Jacobians (world-aligned: linear velocity of the frame's
 * origin, then angular velocity, 6 x n, row-major) from its own kinematics.
 *
 * Paper B's names: manipulator I (arm A, n_A joints) carries the pen frame O_c,
 * manipulator II (arm B, n_B joints) the object frame O_o with rotation A_o (here Ro);
 * chi_co is the pen frame's origin in object coordinates, X_co = [chi_co; theta_co].
 *   (1)  Xd_co = R_A^-1 Xd_c - R_A^-1 P Xd_o,   (2)  Xd_h = Q Xd_o
 *   R_A = diag(A_o, A_o),  P = [I, -S(A_o chi_co); 0, I],  Q = [I, -S(A_o chi_ho); 0, I]
 *   J_R = [R_A^-1 J_A, -R_A^-1 P J_B]  (6 x (n_A + n_B)), so Xd_co = J_R qd.
 * The angular rows of Xd_co are theta_co's rate, A_o^T (w_c - w_o): the pen frame's
 * angular velocity relative to the object, in object coordinates. */
#ifndef RELKIN_H
#define RELKIN_H

#define RELKIN_MAX_N 12 /* joints of both arms together */
#define RELKIN_MAX_L 6  /* constraints */

/* R_A, P and Q of eqs. (1)-(2), 6 x 6 row-major */
void relkin_RA(const double Ro[9], double RA[36]);
void relkin_P(const double Ro[9], const double chi_co[3], double P[36]);
void relkin_Q(const double Ro[9], const double chi_ho[3], double Q[36]);

/* J_R from J_A (6 x nA, at the pen frame) and J_B (6 x nB, at the object frame). */
void relkin_jacobian(int nA, int nB, const double Ro[9], const double chi_co[3], const double *JA,
                     const double *JB, double *JR);
/* dJ_R/dt, given J_A, J_B, their rates, the object's angular velocity wo and
 * dp = d/dt (chi_c - chi_o), both in world coordinates. */
void relkin_jacobian_dot(int nA, int nB, const double Ro[9], const double chi_co[3], const double wo[3],
                         const double dp[3], const double *JA, const double *JB, const double *JAd,
                         const double *JBd, double *JRd);

/* A point's frame Jacobian (6 x n) on a chain of n revolute joints with world axes z[i]
 * through world points o[i]: column i = [z_i x (p - o_i); z_i]. */
void relkin_frame_jacobian(int n, const double (*z)[3], const double (*o)[3], const double p[3], double *J);
/* Its time derivative at joint rates qd, for a point p fixed in the last body. */
void relkin_frame_jacobian_dot(int n, const double (*z)[3], const double (*o)[3], const double p[3],
                               const double *qd, double *Jd);

/* The drawing task's constraint, Sec. IV's h(q) = 0 with l = 3: the pen tip on the
 * object's plane and the pen perpendicular to it,
 *   h = [chi_co,z; a_x; a_y],  a = the pen axis (pen frame z) in object coordinates,
 * and its Jacobian dh/dq (3 x n) from J_R: row 1 is J_R's row 3; a' = w_co x a gives
 * rows 2 and 3. On the manifold (a = e_z) they are J_R's rows 5 and -4. */
void relkin_constraint(int n, const double chi_co[3], const double a[3], const double *JR, double h[3],
                       double *Jh);

/* Sec. IV's partition q = [q1, q2], q2 = Omega(q1): idx1 (n - l entries) and idx2 (l)
 * are the joints of q1 and q2. eval(ctx, q, h, Jh) gives h(q) (l) and dh/dq (l x n).
 * Newton's method on q2 from the q2 in q, with q1 held; returns the iterations, or -1
 * if |h| did not fall below tol in max_iter or dh/dq2 is singular. */
typedef void (*RelkinEval)(void *ctx, const double *q, double *h, double *Jh);
int relkin_solve_omega(int n, int l, const int *idx1, const int *idx2, RelkinEval eval, void *ctx, double *q,
                       double tol, int max_iter);
/* A(q1) = dq/dq1 (n x (n - l)): rows idx1 the identity, rows idx2 -(dh/dq2)^-1 dh/dq1.
 * Returns 0, or -1 if dh/dq2 is singular. On the manifold, Jh A = 0. */
int relkin_partition_A(int n, int l, const int *idx1, const int *idx2, const double *Jh, double *A);

/* Solve the l x l system M x = b in place (partial pivoting); -1 if singular. */
int relkin_solve(int l, double *M, double *b, int nrhs);

#endif
