/* exo_arm benchmark: ns per forward-dynamics evaluation (kinematics + chain_forward_dynamics, the
 * figure comparable with pinocchio's aba) and ns per 1 ms fmi2DoStep (four RK4
 * stages of the coupled arm, hand and cuff, plus the outputs). Medians of 9 runs. */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define MODEL_VARS_DEFINE_TABLES
#include "fmi2Functions.h"
#include "model_vars.h"
#ifndef DIM_arms
#include "chain.h"
#endif
#include "fmu_glue.h"

#ifdef DIM_arms /* exo_dual: both chains (dual.h); one evaluation is both arms' kinematics and dynamics */
#define CHAIN_N DIM_n
typedef DualKin ChainKin;
static void forward_dynamics(const Instance *c, const double *q, const double *qd, const double *tau,
                             ChainKin *kin, double *qdd)
{
    dual_kinematics(&S(arms), q, kin);
    chain_forward_dynamicsL(&S(arms).left, &kin->kl, qd, tau, qdd);
    chain_forward_dynamicsR(&S(arms).right, &kin->kr, qd + NA, tau + NA, qdd + NA);
}
#else
static void forward_dynamics(const Instance *c, const double *q, const double *qd, const double *tau,
                             ChainKin *kin, double *qdd)
{
    chain_kinematics(&S(chain), q, kin);
    chain_forward_dynamics(&S(chain), kin, qd, tau, qdd);
}
#endif

#define RUNS 9
#define STATES 64

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double median(double *v)
{
    qsort(v, RUNS, sizeof *v, cmp);
    return v[RUNS / 2];
}

static void silent(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...)
{
    (void)e; (void)n; (void)s; (void)c; (void)m;
}

int main(void)
{
    static const fmi2CallbackFunctions cb = {silent, calloc, free, NULL, NULL};
    double q[STATES][CHAIN_N], qd[STATES][CHAIN_N], tau[STATES][CHAIN_N], qdd[CHAIN_N], runs[RUNS];
    volatile double sink = 0.0;
    Instance *c;
    ChainKin kin;
    int r, k, i;
    long iters = 200000;
    srand(1);
    for (k = 0; k < STATES; k++)
        for (i = 0; i < CHAIN_N; i++) {
            q[k][i] = 3.0 * rand() / RAND_MAX - 1.5;
            qd[k][i] = 2.0 * rand() / RAND_MAX - 1.0;
            tau[k][i] = 4.0 * rand() / RAND_MAX - 2.0;
        }
    c = (Instance *)fmi2Instantiate("bench", fmi2CoSimulation, MODEL_GUID, NULL, &cb, fmi2False, fmi2False);
    if (!c || fmi2EnterInitializationMode(c) != fmi2OK || fmi2ExitInitializationMode(c) != fmi2OK) return 1;

    for (r = 0; r < RUNS; r++) {
        double t0 = now();
        long n;
        for (n = 0; n < iters; n++) {
            k = (int)(n % STATES);
            forward_dynamics(c, q[k], qd[k], tau[k], &kin, qdd);
            sink += qdd[0];
        }
        runs[r] = (now() - t0) / iters * 1e9;
    }
    {
        /* reference points quoted in the project's issue, measured on this machine class */
        const double casadi = CHAIN_N == 2 ? 34.0 : 206.0, pinocchio = CHAIN_N == 2 ? 460.0 : 1400.0;
        double ns = median(runs);
        printf("%-9s forward dynamics (kinematics + chain_forward_dynamics): %7.1f ns per evaluation (median of %d); "
               "%.1fx the CasADi-generated aba (%g ns), %.2fx pinocchio (%g ns)\n",
               MODEL_IDENTIFIER_STR, ns, RUNS, ns / casadi, casadi, ns / pinocchio, pinocchio);
    }

    for (r = 0; r < RUNS; r++) {
        double t0 = now();
        long n, steps = 50000;
        fmi2Reset(c);
        fmi2EnterInitializationMode(c);
        fmi2ExitInitializationMode(c);
        for (n = 0; n < steps; n++) {
            fmi2ValueReference vr = VR_tau;
            fmi2Real u = 0.3 * sin(1e-3 * n);
            fmi2SetReal(c, &vr, 1, &u);
            if (fmi2DoStep(c, n * 1e-3, 1e-3, fmi2True) != fmi2OK) return 1;
        }
        runs[r] = (now() - t0) / steps * 1e9;
        sink += V(q)[0];
    }
    printf("%-9s fmi2SetReal + fmi2DoStep (1 ms, RK4 with the cuff and hand): %7.1f ns per step (median of %d)\n",
           MODEL_IDENTIFIER_STR, median(runs), RUNS);
    fmi2FreeInstance(c);
    return sink == 12345.678 ? 2 : 0;
}
