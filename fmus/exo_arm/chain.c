/* Spatial-vector rigid-body algorithms for a serial chain (Featherstone,
 * "Rigid Body Dynamics Algorithms", 2008, ch. 5-7). Spatial vectors are
 * [angular; linear]; matrices are row-major. */
#include <math.h>
#include <string.h>

#include "chain.h"
#include "mat3.h"

#define N CHAIN_N

/* E^T A E, the congruence that re-expresses a 3x3 tensor in the parent frame */
static void rotate_to_parent(const double E[9], const double A[9], double out[9])
{
    double AE[9];
    mat_mul(A, E, AE);
    mat_t_mul(E, AE, out);
}

/* A rotation whose third column is the unit axis a: body frames are turned by it
 * so that every joint turns about its local z. Identity when a is already z. */
static void axis_frame(const double a[3], double A[9])
{
    double t[3] = {0.0, 0.0, 0.0}, x[3], y[3], nx;
    if (a[0] == 0.0 && a[1] == 0.0 && a[2] > 0.0) {
        static const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
        memcpy(A, I, sizeof I);
        return;
    }
    if (fabs(a[2]) < 0.9) t[2] = 1.0;
    else t[0] = 1.0;
    cross(t, a, x);
    nx = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    x[0] /= nx; x[1] /= nx; x[2] /= nx;
    cross(a, x, y);
    A[0] = x[0]; A[1] = y[0]; A[2] = a[0];
    A[3] = x[1]; A[4] = y[1]; A[5] = a[1];
    A[6] = x[2]; A[7] = y[2]; A[8] = a[2];
}

static void rigid_inertia(const Chain *ch, int i, double I[36]);

int chain_setup(Chain *ch, const double origin_xyz[N][3], const double origin_rpy[N][3],
                const double axis[N][3], const double mass[N], const double com[N][3],
                const double inertia[N][6], const double ee_offset[3], const double gravity[3])
{
    double A_parent[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    int i, k;
    for (i = 0; i < N; i++) {
        double a[3], na, A[9], Rrpy[9], tmp[9], c[3], Ic[9], cc;
        na = sqrt(axis[i][0] * axis[i][0] + axis[i][1] * axis[i][1] + axis[i][2] * axis[i][2]);
        if (!(na > 1e-12)) return 1 + i;
        for (k = 0; k < 3; k++) a[k] = axis[i][k] / na;
        axis_frame(a, A);
        rpy_matrix(origin_rpy[i], Rrpy);
        mat_mul(Rrpy, A, tmp);
        mat_t_mul(A_parent, tmp, ch->R_tree[i]);
        mat_t_vec(A_parent, origin_xyz[i], ch->p_tree[i]);
        ch->tree_identity[i] = 1;
        for (k = 0; k < 9; k++)
            if (fabs(ch->R_tree[i][k] - ((k % 4) == 0 ? 1.0 : 0.0)) > 0.0) ch->tree_identity[i] = 0;
        /* inertia in the rotated body frame, moved to the body origin */
        mat_t_vec(A, com[i], c);
        Ic[0] = inertia[i][0]; Ic[1] = inertia[i][1]; Ic[2] = inertia[i][2];
        Ic[3] = inertia[i][1]; Ic[4] = inertia[i][3]; Ic[5] = inertia[i][4];
        Ic[6] = inertia[i][2]; Ic[7] = inertia[i][4]; Ic[8] = inertia[i][5];
        mat_mul(Ic, A, tmp);
        mat_t_mul(A, tmp, Ic);
        cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
        ch->mass[i] = mass[i];
        for (k = 0; k < 3; k++) ch->mc[i][k] = mass[i] * c[k];
        for (k = 0; k < 9; k++)
            ch->Io[i][k] = Ic[k] + mass[i] * (((k % 4) == 0 ? cc : 0.0) - c[k / 3] * c[k % 3]);
        memcpy(A_parent, A, sizeof A);
    }
    mat_t_vec(A_parent, ee_offset, ch->ee);
    for (k = 0; k < 3; k++) ch->gravity[k] = gravity[k];
    ch->planar = 1;
    for (i = 0; i < N; i++) {
        const double *R = ch->R_tree[i];
        rigid_inertia(ch, i, ch->I6[i]);
        /* a rotation about z keeps z: third row and column are (0, 0, 1) */
        if (!(R[2] == 0.0 && R[5] == 0.0 && R[6] == 0.0 && R[7] == 0.0 && R[8] == 1.0)) ch->planar = 0;
        ch->phi[i] = atan2(R[3], R[0]);
    }
    return 0;
}

/* Planar chains: world orientations by angle addition, no 3x3 products. */
static void planar_kinematics(const Chain *ch, const double q[N], ChainKin *k)
{
    double cw = 1.0, sw = 0.0; /* world orientation of the parent */
    int i;
    for (i = 0; i < N; i++) {
        double c = cos(q[i] + ch->phi[i]), s = sin(q[i] + ch->phi[i]), t;
        const double *p = ch->p_tree[i];
        k->cs[i][0] = c;
        k->cs[i][1] = s;
        if (i == 0) {
            k->ow[0][0] = p[0];
            k->ow[0][1] = p[1];
            k->ow[0][2] = p[2];
        } else {
            k->ow[i][0] = k->ow[i - 1][0] + cw * p[0] - sw * p[1];
            k->ow[i][1] = k->ow[i - 1][1] + sw * p[0] + cw * p[1];
            k->ow[i][2] = k->ow[i - 1][2] + p[2];
        }
        t = cw * c - sw * s;
        sw = sw * c + cw * s;
        cw = t;
        memset(k->Rw[i], 0, sizeof k->Rw[i]);
        k->Rw[i][0] = cw; k->Rw[i][1] = -sw;
        k->Rw[i][3] = sw; k->Rw[i][4] = cw;
        k->Rw[i][8] = 1.0;
        memset(k->E[i], 0, sizeof k->E[i]);
        k->E[i][0] = c;  k->E[i][1] = s;
        k->E[i][3] = -s; k->E[i][4] = c;
        k->E[i][8] = 1.0;
    }
    k->pe[0] = k->ow[N - 1][0] + cw * ch->ee[0] - sw * ch->ee[1];
    k->pe[1] = k->ow[N - 1][1] + sw * ch->ee[0] + cw * ch->ee[1];
    k->pe[2] = k->ow[N - 1][2] + ch->ee[2];
    for (i = 0; i < N; i++) { /* z x (pe - o_i) */
        k->J[0][i] = -(k->pe[1] - k->ow[i][1]);
        k->J[1][i] = k->pe[0] - k->ow[i][0];
        k->J[2][i] = 0.0;
    }
}

void chain_kinematics(const Chain *ch, const double q[N], ChainKin *k)
{
    int i, r;
    if (ch->planar) {
        planar_kinematics(ch, q, k);
        return;
    }
    for (i = 0; i < N; i++) {
        double cq = cos(q[i]), sq = sin(q[i]), R[9];
        const double *T = ch->R_tree[i];
        /* R = R_tree Rz(q): only the first two columns mix */
        if (ch->tree_identity[i]) {
            R[0] = cq;  R[1] = -sq; R[2] = 0.0;
            R[3] = sq;  R[4] = cq;  R[5] = 0.0;
            R[6] = 0.0; R[7] = 0.0; R[8] = 1.0;
        } else {
            for (r = 0; r < 3; r++) {
                R[r * 3] = T[r * 3] * cq + T[r * 3 + 1] * sq;
                R[r * 3 + 1] = T[r * 3 + 1] * cq - T[r * 3] * sq;
                R[r * 3 + 2] = T[r * 3 + 2];
            }
        }
        for (r = 0; r < 3; r++) { /* E = R^T */
            k->E[i][r * 3] = R[r];
            k->E[i][r * 3 + 1] = R[3 + r];
            k->E[i][r * 3 + 2] = R[6 + r];
        }
        if (i == 0) {
            memcpy(k->Rw[0], R, sizeof R);
            memcpy(k->ow[0], ch->p_tree[0], sizeof k->ow[0]);
        } else {
            double d[3];
            mat_mul(k->Rw[i - 1], R, k->Rw[i]);
            mat_vec(k->Rw[i - 1], ch->p_tree[i], d);
            for (r = 0; r < 3; r++) k->ow[i][r] = k->ow[i - 1][r] + d[r];
        }
    }
    {
        double d[3];
        mat_vec(k->Rw[N - 1], ch->ee, d);
        for (r = 0; r < 3; r++) k->pe[r] = k->ow[N - 1][r] + d[r];
    }
    for (i = 0; i < N; i++) {
        const double z[3] = {k->Rw[i][2], k->Rw[i][5], k->Rw[i][8]};
        double d[3] = {k->pe[0] - k->ow[i][0], k->pe[1] - k->ow[i][1], k->pe[2] - k->ow[i][2]}, col[3];
        cross(z, d, col);
        for (r = 0; r < 3; r++) k->J[r][i] = col[r];
    }
}

void chain_jdot_qdot(const Chain *ch, const ChainKin *k, const double qd[N], double out[3])
{
    /* world-frame recursion with qdd = 0: the origin of body i moves with the
     * angular velocity and acceleration of its parent */
    double w[3] = {0, 0, 0}, al[3] = {0, 0, 0}, a[3] = {0, 0, 0}, o[3] = {0, 0, 0};
    double d[3], t1[3], t2[3];
    int i, r;
    (void)ch;
    for (i = 0; i < N; i++) {
        const double z[3] = {k->Rw[i][2] * qd[i], k->Rw[i][5] * qd[i], k->Rw[i][8] * qd[i]};
        for (r = 0; r < 3; r++) d[r] = k->ow[i][r] - o[r];
        cross(al, d, t1);
        cross(w, d, t2);
        cross(w, t2, t2);
        for (r = 0; r < 3; r++) a[r] += t1[r] + t2[r];
        cross(w, z, t1);
        for (r = 0; r < 3; r++) {
            al[r] += t1[r];
            w[r] += z[r];
            o[r] = k->ow[i][r];
        }
    }
    for (r = 0; r < 3; r++) d[r] = k->pe[r] - o[r];
    cross(al, d, t1);
    cross(w, d, t2);
    cross(w, t2, t2);
    for (r = 0; r < 3; r++) out[r] = a[r] + t1[r] + t2[r];
}

/* ------------------------------------------------------------------ spatial helpers */
/* motion transform parent -> body: w' = E w, v' = E (v - r x w) */
static void xform_motion(const double E[9], const double r[3], const double m[6], double out[6])
{
    double t[3];
    cross(r, m, t);
    t[0] = m[3] - t[0];
    t[1] = m[4] - t[1];
    t[2] = m[5] - t[2];
    mat_vec(E, m, out);
    mat_vec(E, t, out + 3);
}

/* force transform body -> parent (X^T): f = E^T f', n = E^T n' + r x f */
static void xform_force_to_parent(const double E[9], const double r[3], const double f[6], double out[6])
{
    double n[3], fl[3], t[3];
    mat_t_vec(E, f, n);
    mat_t_vec(E, f + 3, fl);
    cross(r, fl, t);
    out[0] = n[0] + t[0];
    out[1] = n[1] + t[1];
    out[2] = n[2] + t[2];
    out[3] = fl[0];
    out[4] = fl[1];
    out[5] = fl[2];
}

/* v x* f, the spatial force cross product */
static void cross_force(const double v[6], const double f[6], double out[6])
{
    double a[3], b[3], c[3];
    cross(v, f, a);
    cross(v + 3, f + 3, b);
    cross(v, f + 3, c);
    out[0] = a[0] + b[0];
    out[1] = a[1] + b[1];
    out[2] = a[2] + b[2];
    out[3] = c[0];
    out[4] = c[1];
    out[5] = c[2];
}

/* v x (S qd) with S = z: the velocity-product acceleration of a revolute joint */
static void joint_bias(const double v[6], double qd, double c[6])
{
    c[0] = qd * v[1];
    c[1] = -qd * v[0];
    c[2] = 0.0;
    c[3] = qd * v[4];
    c[4] = -qd * v[3];
    c[5] = 0.0;
}

/* rigid-body spatial inertia times a motion vector */
static void inertia_mul(const Chain *ch, int i, const double v[6], double out[6])
{
    double t[3], n[3];
    mat_vec(ch->Io[i], v, n);
    cross(ch->mc[i], v + 3, t);
    out[0] = n[0] + t[0];
    out[1] = n[1] + t[1];
    out[2] = n[2] + t[2];
    cross(ch->mc[i], v, t);
    out[3] = ch->mass[i] * v[3] - t[0];
    out[4] = ch->mass[i] * v[4] - t[1];
    out[5] = ch->mass[i] * v[5] - t[2];
}

static void rigid_inertia(const Chain *ch, int i, double I[36])
{
    double cx[9];
    int r, k;
    skew(ch->mc[i], cx);
    for (r = 0; r < 3; r++)
        for (k = 0; k < 3; k++) {
            I[r * 6 + k] = ch->Io[i][r * 3 + k];
            I[r * 6 + 3 + k] = cx[r * 3 + k];
            I[(3 + r) * 6 + k] = cx[k * 3 + r];
            I[(3 + r) * 6 + 3 + k] = r == k ? ch->mass[i] : 0.0;
        }
}

/* parent += X^T I X for a symmetric 6x6 inertia I given in the body frame */
static void add_inertia_to_parent(const double E[9], const double r[3], const double I[36], double parent[36])
{
    double A[9], B[9], C[9], At[9], Bt[9], Ct[9], rx[9], P[9], rC[9], rCr[9];
    int a, b;
    for (a = 0; a < 3; a++)
        for (b = 0; b < 3; b++) {
            A[a * 3 + b] = I[a * 6 + b];
            B[a * 3 + b] = I[a * 6 + 3 + b];
            C[a * 3 + b] = I[(3 + a) * 6 + 3 + b];
        }
    rotate_to_parent(E, A, At);
    rotate_to_parent(E, B, Bt);
    rotate_to_parent(E, C, Ct);
    skew(r, rx);
    mat_mul(Bt, rx, P);
    mat_mul(rx, Ct, rC);
    mat_mul(rC, rx, rCr);
    for (a = 0; a < 3; a++)
        for (b = 0; b < 3; b++) {
            double b12 = Bt[a * 3 + b] + rC[a * 3 + b];
            parent[a * 6 + b] += At[a * 3 + b] - P[b * 3 + a] - P[a * 3 + b] - rCr[a * 3 + b];
            parent[a * 6 + 3 + b] += b12;
            parent[(3 + b) * 6 + a] += b12;
            parent[(3 + a) * 6 + 3 + b] += Ct[a * 3 + b];
        }
}

static void velocities(const ChainKin *k, const Chain *ch, const double qd[N], double v[N][6], double c[N][6])
{
    int i;
    for (i = 0; i < N; i++) {
        if (i == 0) memset(v[0], 0, sizeof v[0]);
        else xform_motion(k->E[i], ch->p_tree[i], v[i - 1], v[i]);
        v[i][2] += qd[i];
        joint_bias(v[i], qd[i], c[i]);
    }
}

static void base_acceleration(const Chain *ch, double a0[6])
{
    /* a fictitious upward acceleration of the base stands for gravity */
    a0[0] = a0[1] = a0[2] = 0.0;
    a0[3] = -ch->gravity[0];
    a0[4] = -ch->gravity[1];
    a0[5] = -ch->gravity[2];
}

void chain_aba(const Chain *ch, const ChainKin *k, const double qd[N], const double tau[N], double qdd[N])
{
    double v[N][6], c[N][6], IA[N][36], pA[N][6], U[N][6], D[N], u[N], a[6], a0[6], h[6];
    int i, r, s;
    velocities(k, ch, qd, v, c);
    for (i = 0; i < N; i++) {
        memcpy(IA[i], ch->I6[i], sizeof IA[i]);
        inertia_mul(ch, i, v[i], h);
        cross_force(v[i], h, pA[i]);
    }
    for (i = N - 1; i >= 0; i--) {
        for (r = 0; r < 6; r++) U[i][r] = IA[i][r * 6 + 2];
        D[i] = U[i][2];
        u[i] = tau[i] - pA[i][2];
        if (i > 0) {
            double Ia[36], pa[6], Iac[6], tmp[6];
            for (r = 0; r < 6; r++)
                for (s = 0; s < 6; s++) Ia[r * 6 + s] = IA[i][r * 6 + s] - U[i][r] * U[i][s] / D[i];
            for (r = 0; r < 6; r++) {
                Iac[r] = 0.0;
                for (s = 0; s < 6; s++) Iac[r] += Ia[r * 6 + s] * c[i][s];
                pa[r] = pA[i][r] + Iac[r] + U[i][r] * u[i] / D[i];
            }
            add_inertia_to_parent(k->E[i], ch->p_tree[i], Ia, IA[i - 1]);
            xform_force_to_parent(k->E[i], ch->p_tree[i], pa, tmp);
            for (r = 0; r < 6; r++) pA[i - 1][r] += tmp[r];
        }
    }
    base_acceleration(ch, a0);
    for (i = 0; i < N; i++) {
        double ap[6], dot = 0.0;
        xform_motion(k->E[i], ch->p_tree[i], i == 0 ? a0 : a, ap);
        for (r = 0; r < 6; r++) {
            ap[r] += c[i][r];
            dot += U[i][r] * ap[r];
        }
        qdd[i] = (u[i] - dot) / D[i];
        ap[2] += qdd[i];
        memcpy(a, ap, sizeof a);
    }
}

void chain_rnea(const Chain *ch, const ChainKin *k, const double qd[N], const double qdd[N], double tau[N])
{
    double v[N][6], c[N][6], f[N][6], a[6], a0[6], h[6], fa[6], tmp[6];
    int i, r;
    velocities(k, ch, qd, v, c);
    base_acceleration(ch, a0);
    for (i = 0; i < N; i++) {
        double ai[6];
        xform_motion(k->E[i], ch->p_tree[i], i == 0 ? a0 : a, ai);
        for (r = 0; r < 6; r++) ai[r] += c[i][r];
        ai[2] += qdd[i];
        inertia_mul(ch, i, ai, fa);
        inertia_mul(ch, i, v[i], h);
        cross_force(v[i], h, tmp);
        for (r = 0; r < 6; r++) f[i][r] = fa[r] + tmp[r];
        memcpy(a, ai, sizeof a);
    }
    for (i = N - 1; i >= 0; i--) {
        tau[i] = f[i][2];
        if (i > 0) {
            xform_force_to_parent(k->E[i], ch->p_tree[i], f[i], tmp);
            for (r = 0; r < 6; r++) f[i - 1][r] += tmp[r];
        }
    }
}

/* A composite of rigid bodies is a rigid body: mass, first moment h and rotational
 * inertia I about the body origin. Moving it to the parent frame costs a rotation
 * and a parallel-axis shift, far less than a general 6x6 congruence:
 *   h' = R h + m r,  I' = R I R^T + m (|r|^2 1 - r r^T) - (h_R r^T + r h_R^T - 2 (r . h_R) 1). */
typedef struct {
    double m, h[3], I[9];
} RigidBody;

static void add_rigid_to_parent(const double E[9], const double r[3], const RigidBody *b, RigidBody *parent)
{
    double hR[3], IR[9], rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2], rh;
    int a, c;
    mat_t_vec(E, b->h, hR);
    rotate_to_parent(E, b->I, IR);
    rh = r[0] * hR[0] + r[1] * hR[1] + r[2] * hR[2];
    parent->m += b->m;
    for (a = 0; a < 3; a++) {
        parent->h[a] += hR[a] + b->m * r[a];
        for (c = 0; c < 3; c++)
            parent->I[a * 3 + c] += IR[a * 3 + c] + b->m * ((a == c ? rr : 0.0) - r[a] * r[c]) -
                                    (hR[a] * r[c] + r[a] * hR[c] - (a == c ? 2.0 * rh : 0.0));
    }
}

void chain_crba(const Chain *ch, const ChainKin *k, double M[N * N])
{
    RigidBody Ic[N];
    double F[6], tmp[6];
    int i, j;
    for (i = 0; i < N; i++) {
        Ic[i].m = ch->mass[i];
        memcpy(Ic[i].h, ch->mc[i], sizeof Ic[i].h);
        memcpy(Ic[i].I, ch->Io[i], sizeof Ic[i].I);
    }
    for (i = N - 1; i > 0; i--) add_rigid_to_parent(k->E[i], ch->p_tree[i], &Ic[i], &Ic[i - 1]);
    for (i = 0; i < N; i++) {
        /* F = Ic S for S = [z; 0]: [I z; -(h x z)] */
        F[0] = Ic[i].I[2];
        F[1] = Ic[i].I[5];
        F[2] = Ic[i].I[8];
        F[3] = -Ic[i].h[1];
        F[4] = Ic[i].h[0];
        F[5] = 0.0;
        M[i * N + i] = F[2];
        for (j = i; j > 0; j--) {
            xform_force_to_parent(k->E[j], ch->p_tree[j], F, tmp);
            memcpy(F, tmp, sizeof F);
            M[i * N + (j - 1)] = M[(j - 1) * N + i] = F[2];
        }
    }
}

/* Forward dynamics as M qdd = tau - (C qd + G): CRBA, RNEA and a Cholesky solve. */
static void crba_forward_dynamics(const Chain *ch, const ChainKin *k, const double qd[N], const double tau[N],
                                  double qdd[N])
{
    double L[N * N], b[N], zero[N];
    int i, j, l;
    memset(zero, 0, sizeof zero);
    chain_crba(ch, k, L);
    chain_rnea(ch, k, qd, zero, b);
    for (i = 0; i < N; i++) b[i] = tau[i] - b[i];
    for (j = 0; j < N; j++) { /* M = L L^T, in place (lower triangle) */
        double d = L[j * N + j];
        for (l = 0; l < j; l++) d -= L[j * N + l] * L[j * N + l];
        d = sqrt(d);
        L[j * N + j] = d;
        for (i = j + 1; i < N; i++) {
            double s = L[i * N + j];
            for (l = 0; l < j; l++) s -= L[i * N + l] * L[j * N + l];
            L[i * N + j] = s / d;
        }
    }
    for (i = 0; i < N; i++) {
        double s = b[i];
        for (l = 0; l < i; l++) s -= L[i * N + l] * b[l];
        b[i] = s / L[i * N + i];
    }
    for (i = N - 1; i >= 0; i--) {
        double s = b[i];
        for (l = i + 1; l < N; l++) s -= L[l * N + i] * b[l];
        qdd[i] = b[i] = s / L[i * N + i];
    }
}

/* ------------------------------------------------------------------ planar ABA */
/* Planar spatial vectors are [omega_z; v_x; v_y] and [n_z; f_x; f_y]. Body i is
 * rotated by theta_i (cos c, sin s) about z and placed at r = p_tree[i] in its
 * parent; its motion transform is
 *   X = [[1, 0, 0], [s rx - c ry, c, s], [c rx + s ry, -s, c]]. */
static void planar_xform(const double cs[2], const double r[3], double X[9])
{
    double c = cs[0], s = cs[1];
    X[0] = 1.0;               X[1] = 0.0; X[2] = 0.0;
    X[3] = s * r[0] - c * r[1]; X[4] = c;   X[5] = s;
    X[6] = c * r[0] + s * r[1]; X[7] = -s;  X[8] = c;
}

void chain_forward_dynamics(const Chain *ch, const ChainKin *k, const double qd[N], const double tau[N],
                            double qdd[N])
{
    double X[N][9], v[N][3], c[N][3], IA[N][9], pA[N][3], U[N][3], D[N], u[N], a[3], a0[3];
    int i, r, s;
    if (!ch->planar) {
        crba_forward_dynamics(ch, k, qd, tau, qdd);
        return;
    }
    for (i = 0; i < N; i++) {
        const double m = ch->mass[i], hx = ch->mc[i][0], hy = ch->mc[i][1], Izz = ch->Io[i][8];
        double h1, h2; /* linear part of I v; the angular part drops out of v x* (I v) */
        planar_xform(k->cs[i], ch->p_tree[i], X[i]);
        if (i == 0) v[0][0] = v[0][1] = v[0][2] = 0.0;
        else mat_vec(X[i], v[i - 1], v[i]);
        v[i][0] += qd[i];
        c[i][0] = 0.0;
        c[i][1] = qd[i] * v[i][2];
        c[i][2] = -qd[i] * v[i][1];
        IA[i][0] = Izz; IA[i][1] = -hy; IA[i][2] = hx;
        IA[i][3] = -hy; IA[i][4] = m;   IA[i][5] = 0.0;
        IA[i][6] = hx;  IA[i][7] = 0.0; IA[i][8] = m;
        h1 = -hy * v[i][0] + m * v[i][1];
        h2 = hx * v[i][0] + m * v[i][2];
        /* v x* (I v) */
        pA[i][0] = v[i][1] * h2 - v[i][2] * h1;
        pA[i][1] = -v[i][0] * h2;
        pA[i][2] = v[i][0] * h1;
    }
    for (i = N - 1; i >= 0; i--) {
        U[i][0] = IA[i][0];
        U[i][1] = IA[i][3];
        U[i][2] = IA[i][6];
        D[i] = U[i][0];
        u[i] = tau[i] - pA[i][0];
        if (i > 0) {
            double Ia[9], pa[3], XtI[9], T[9], f[3];
            for (r = 0; r < 3; r++)
                for (s = 0; s < 3; s++) Ia[r * 3 + s] = IA[i][r * 3 + s] - U[i][r] * U[i][s] / D[i];
            mat_vec(Ia, c[i], pa);
            for (r = 0; r < 3; r++) pa[r] += pA[i][r] + U[i][r] * u[i] / D[i];
            mat_t_mul(X[i], Ia, XtI);
            mat_mul(XtI, X[i], T);
            for (r = 0; r < 9; r++) IA[i - 1][r] += T[r];
            mat_t_vec(X[i], pa, f);
            for (r = 0; r < 3; r++) pA[i - 1][r] += f[r];
        }
    }
    a0[0] = 0.0;
    a0[1] = -ch->gravity[0];
    a0[2] = -ch->gravity[1];
    for (i = 0; i < N; i++) {
        double ap[3];
        mat_vec(X[i], i == 0 ? a0 : a, ap);
        for (r = 0; r < 3; r++) ap[r] += c[i][r];
        qdd[i] = (u[i] - (U[i][0] * ap[0] + U[i][1] * ap[1] + U[i][2] * ap[2])) / D[i];
        ap[0] += qdd[i];
        memcpy(a, ap, sizeof a);
    }
}
