/* The arm dynamics of fmus/exo_arm/chain.c as a plain C library, so the tests can
 * compare them with pinocchio through ctypes. CHAIN_N comes from the variant's
 * generated header. */
#include <string.h>

#include "chain.h"

#define N CHAIN_N

int tl_dof(void) { return N; }
size_t tl_chain_size(void) { return sizeof(Chain); }

int tl_setup(Chain *ch, const double *xyz, const double *rpy, const double *axis, const double *mass,
             const double *com, const double *inertia, const double *ee, const double *gravity)
{
    return chain_setup(ch, (const double(*)[3])xyz, (const double(*)[3])rpy, (const double(*)[3])axis, mass,
                       (const double(*)[3])com, (const double(*)[6])inertia, ee, gravity);
}

int tl_planar(const Chain *ch) { return ch->planar; }

/* Everything at one state. f_ee is a world-frame force at the end-effector point;
 * qdd is the forward dynamics with tau + J^T f_ee (the FMU's dispatching routine),
 * qdd_spatial the same by the spatial ABA whatever the chain. */
void tl_eval(const Chain *ch, const double *q, const double *qd, const double *tau, const double *f_ee,
             double *Mq, double *nle, double *qdd, double *qdd_spatial, double *J, double *jdqd, double *pe)
{
    ChainKin k;
    double zero[N], t[N];
    int i, r;
    memset(zero, 0, sizeof zero);
    chain_kinematics(ch, q, &k);
    chain_crba(ch, &k, Mq);
    chain_rnea(ch, &k, qd, zero, nle);
    for (i = 0; i < N; i++) {
        t[i] = tau[i];
        for (r = 0; r < 3; r++) t[i] += k.J[r][i] * f_ee[r];
    }
    chain_forward_dynamics(ch, &k, qd, t, qdd);
    chain_aba(ch, &k, qd, t, qdd_spatial);
    for (r = 0; r < 3; r++)
        for (i = 0; i < N; i++) J[r * N + i] = k.J[r][i];
    chain_jdot_qdot(ch, &k, qd, jdqd);
    memcpy(pe, k.pe, sizeof k.pe);
}
