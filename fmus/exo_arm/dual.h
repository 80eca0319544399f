/* exo_dual: paper B's two arms in one FMU. Only the variant whose variable table has
 * the dimension "arms" (DIM_arms) compiles this; model.h includes it instead of the
 * single arm's state.
 *
 * The generic chain is compiled twice (chain_left.c, chain_right.c): ChainL has the
 * left arm's DIM_nA joints (manipulator I, the pen), ChainR the right arm's DIM_nB
 * (manipulator II, the board). q = [q_L, q_R] (paper B's [q_A, q_B]). */
#ifndef DUAL_H
#define DUAL_H

#include "model_vars.h"

#ifdef DIM_arms
#include "rng.h"

/* the two chains' declarations: chain.h once per arm, its names suffixed (chain_names.h) */
#undef DIM_n
#define DIM_n DIM_nA
#define DUAL_SIDE L
#include "chain_names.h"
#include "chain.h"
#undef CHAIN_H
#undef DUAL_SIDE
#undef DIM_n
#define DIM_n DIM_nB
#define DUAL_SIDE R
#include "chain.h"
#undef DUAL_SIDE
#undef DIM_n
#define DIM_n (DIM_nA + DIM_nB)
#undef Chain
#undef ChainKin
#undef chain_setup
#undef chain_kinematics
#undef chain_jdot_qdot
#undef chain_forward_dynamics
#undef chain_aba
#undef chain_rnea
#undef chain_crba

#define NA DIM_nA
#define NB DIM_nB

/* Both arms with the pen and the board, derived from the parameters. Frames on a last
 * link are stored in that chain's own (axis-rotated) body frame. */
typedef struct {
    ChainL left;
    ChainR right;
    double pen_p[3], pen_R[9];     /* pen frame (origin at the tip, z up the pen), left last body */
    double board_p[3], board_R[9]; /* board frame (top face centre, z its normal), right last body */
    double board_c[3];             /* board centre of mass, right last body */
    double board_I[9];             /* board inertia about its centre of mass, right last body */
    double board_m;
} DualArms;

/* The kinematics of both arms at q, and the pen and board frames in the world. */
typedef struct {
    ChainKinL kl;
    ChainKinR kr;
    double pen_p[3], pen_R[9];     /* world; R row-major, columns the frame's axes */
    double board_p[3], board_R[9];
    double JA[6 * NA];             /* pen frame Jacobian, world-aligned, 6 x nA */
    double JB[6 * NB];             /* board frame Jacobian, 6 x nB */
    double x_co[3];                /* pen tip in board coordinates, R_b^T (p_pen - p_board) */
    double a_co[3];                /* pen axis in board coordinates */
} DualKin;

/* Set up both arms from the URDF-style tables (joints left first) and the frames. The
 * board's mass is merged into the right arm's last link. Returns 0, or 1 + the index of
 * a joint whose axis has zero length. */
int dual_setup(DualArms *d, const double xyz[DIM_n][3], const double rpy[DIM_n][3], const double axis[DIM_n][3],
               const double mass[DIM_n], const double com[DIM_n][3], const double inertia[DIM_n][6],
               const double cuff[2][3], const double pen_xyz[3], const double pen_rpy[3], const double board_xyz[3],
               const double board_rpy[3], double board_mass, const double board_com[3],
               const double board_inertia[6], const double gravity[3]);
void dual_kinematics(const DualArms *d, const double q[DIM_n], DualKin *k);
/* Jacobian rates of the pen and board frames (6 x nA, 6 x nB) at joint rates qd. */
void dual_jacobian_dot(const DualArms *d, const DualKin *k, const double qd[DIM_n], double JAd[6 * NA],
                       double JBd[6 * NB]);
/* The relative Jacobian J_R (6 x n) of paper B eq. (1) at this configuration. */
void dual_relative_jacobian(const DualKin *k, double JR[6 * DIM_n]);
/* The drawing constraint h(q) (relkin_constraint) and dh/dq: a RelkinEval, ctx a DualArms. */
void dual_constraint(void *ctx, const double *q, double *h, double *Jh);
/* The world-frame axes and origins of a chain's joints (for relkin's frame Jacobians). */
void dual_axes_left(const ChainKinL *k, double z[NA][3], double o[NA][3]);
void dual_axes_right(const ChainKinR *k, double z[NB][3], double o[NB][3]);

#include "arm_state.h" /* q, qd, both hands, both lagged cuff sensors */

typedef struct {
    DualArms arms;            /* derived from the parameters at initialization */
    double x[NX];
    double f_noise[DIM_m];    /* this communication step's cuff-sensor noise */
    double board_noise[6];    /* and the board sensor's (force, torque) */
    Rng rng;
} ModelState;
#endif

#endif
