/* Rigid-body dynamics of a serial chain of revolute joints, by Featherstone's
 * spatial algorithms (ABA, RNEA, CRBA) over a kinematic and inertial table.
 *
 * The table follows URDF: joint i is placed in its parent link's frame by
 * origin_xyz / origin_rpy and turns about `axis` (in the joint frame). At set-up
 * every body frame is rotated so that its joint axis is the local z axis; the
 * per-call work then needs only a rotation about z per joint.
 *
 * CHAIN_N, the number of joints, is a compile-time constant taken from the
 * variant's generated header, so that the loops unroll; one source builds every
 * variant. */
#ifndef CHAIN_H
#define CHAIN_H

#include "model_vars.h"
#define CHAIN_N DIM_n

typedef struct {
    int planar;                /* every joint axis is the world z: planar algorithms apply */
    double I6[CHAIN_N][36];    /* spatial inertia about the body origin, body frame */
    double phi[CHAIN_N];       /* planar chains: fixed rotation of each joint frame about z */
    double R_tree[CHAIN_N][9]; /* rotated joint frame in rotated parent frame, row-major */
    double p_tree[CHAIN_N][3]; /* joint origin in the rotated parent frame */
    int tree_identity[CHAIN_N];
    double mass[CHAIN_N];
    double mc[CHAIN_N][3];     /* mass times centre of mass, body frame */
    double Io[CHAIN_N][9];     /* rotational inertia about the body origin, body frame */
    double ee[3];              /* end-effector point in the last body frame */
    double gravity[3];         /* world frame */
} Chain;

typedef struct {
    double cs[CHAIN_N][2]; /* planar chains: cos and sin of each joint's relative rotation */
    double E[CHAIN_N][9];  /* coordinate rotation parent -> body (transpose of the body orientation) */
    double Rw[CHAIN_N][9]; /* body orientation in the world, row-major */
    double ow[CHAIN_N][3]; /* body origin in the world */
    double pe[3];          /* end-effector point in the world */
    double J[3][CHAIN_N];  /* linear Jacobian of pe in world coordinates */
} ChainKin;

/* Build the chain from URDF-style values. inertia[i] = {ixx, ixy, ixz, iyy, iyz, izz}
 * about the centre of mass in link i's frame. Returns 0, or 1 + the index of a
 * joint whose axis has zero length. */
int chain_setup(Chain *ch, const double origin_xyz[CHAIN_N][3], const double origin_rpy[CHAIN_N][3],
                const double axis[CHAIN_N][3], const double mass[CHAIN_N], const double com[CHAIN_N][3],
                const double inertia[CHAIN_N][6], const double ee_offset[3], const double gravity[3]);

/* Positions, orientations and the end-effector Jacobian at q. */
void chain_kinematics(const Chain *ch, const double q[CHAIN_N], ChainKin *k);

/* J(q) qdot-dot term: the end-effector acceleration when qdd = 0, world frame. */
void chain_jdot_qdot(const Chain *ch, const ChainKin *k, const double qd[CHAIN_N], double out[3]);

/* Forward dynamics: qdd from tau, with gravity, by the fastest routine for the
 * chain: planar chains use the planar articulated-body algorithm (3-D spatial
 * vectors, Featherstone 2008, sec. 2.15); others solve M qdd = tau - (C qd + G)
 * with the rigid-composite CRBA, RNEA and Cholesky (faster than the spatial ABA
 * up to about 8 joints). */
void chain_forward_dynamics(const Chain *ch, const ChainKin *k, const double qd[CHAIN_N],
                            const double tau[CHAIN_N], double qdd[CHAIN_N]);

/* Forward dynamics by the spatial articulated-body algorithm, for any chain; kept
 * as an independent cross-check of chain_forward_dynamics. */
void chain_aba(const Chain *ch, const ChainKin *k, const double qd[CHAIN_N], const double tau[CHAIN_N],
               double qdd[CHAIN_N]);

/* Inverse dynamics (recursive Newton-Euler): tau = M qdd + C qd + G. */
void chain_rnea(const Chain *ch, const ChainKin *k, const double qd[CHAIN_N], const double qdd[CHAIN_N],
                double tau[CHAIN_N]);

/* Joint-space inertia matrix (composite-rigid-body algorithm), row-major. */
void chain_crba(const Chain *ch, const ChainKin *k, double M[CHAIN_N * CHAIN_N]);

#endif
