/* The master's hot loop in C: the same fixed-step Gauss-Seidel / Jacobi algorithm as
 * orchestrator/master.py, driving FMUs through their own fmi2SetReal / fmi2DoStep /
 * fmi2GetReal entry points. Python sets it up once and calls it in chunks of steps;
 * per step it costs one C call per FMI call instead of one Python-level ctypes call.
 * Time is t = k * h for an integer step count k. */
#ifndef _POSIX_C_SOURCE
#define _POSIX_C_SOURCE 200809L /* clock_gettime under -std=c99, however it is compiled */
#endif
#include <stddef.h>
#include <time.h>

typedef int (*SetRealFn)(void *, const unsigned int *, size_t, const double *);
typedef int (*GetRealFn)(void *, const unsigned int *, size_t, double *);
typedef int (*DoStepFn)(void *, double, double, int);

typedef struct {
    void *instance;
    SetRealFn set_real;
    GetRealFn get_real;
    DoStepFn do_step;
    const unsigned int *in_vr;
    const long *in_index;   /* signals[in_index[i]] drives in_vr[i] */
    size_t n_in;
    double *in_buf;
    const unsigned int *out_vr;
    size_t n_out;
    double *out;            /* outputs land here: a slice of signals */
} Slot;

enum { CALL_SET = 0, CALL_STEP = 1, CALL_GET = 2 };
#define FMI_WARNING 1

typedef struct { int slot, call, status; long step; } Failure;

static int push(const Slot *s, const double *signals)
{
    size_t i;
    if (s->n_in == 0) return 0;
    for (i = 0; i < s->n_in; i++) s->in_buf[i] = signals[s->in_index[i]];
    return s->set_real(s->instance, s->in_vr, s->n_in, s->in_buf);
}

static int pull(const Slot *s)
{
    return s->n_out ? s->get_real(s->instance, s->out_vr, s->n_out, s->out) : 0;
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* One FMI call of slot j; with a profile, its wall time is added to busy[3 j + which]. */
#define CHECK(expr, which) do { double t0_ = busy ? now() : 0.0; int st_ = (expr); \
    if (busy) busy[3 * j + (which)] += now() - t0_; \
    if (st_ > FMI_WARNING) { \
    fail->slot = (int)j; fail->call = (which); fail->status = st_; fail->step = k; return st_; } } while (0)

/* One macro step from t = k h (k names the step in a failure). */
static int macro_step(const Slot *slots, int n_slots, double *signals, double t, long k, double h, int jacobi,
                      Failure *fail, double *busy)
{
    int j;
    if (jacobi) {
        for (j = 0; j < n_slots; j++) CHECK(push(&slots[j], signals), CALL_SET);
        for (j = 0; j < n_slots; j++) CHECK(slots[j].do_step(slots[j].instance, t, h, 1), CALL_STEP);
        for (j = 0; j < n_slots; j++) CHECK(pull(&slots[j]), CALL_GET);
    } else {
        for (j = 0; j < n_slots; j++) {
            CHECK(push(&slots[j], signals), CALL_SET);
            CHECK(slots[j].do_step(slots[j].instance, t, h, 1), CALL_STEP);
            CHECK(pull(&slots[j]), CALL_GET);
        }
    }
    return 0;
}

/* Steps k0 .. k0 + n_steps - 1; after each, copies signals[rec_index] into the next row
 * of rec. Returns 0, or the FMI status of the first failing call (described in fail).
 * busy is NULL, or 3 x n_slots seconds (set, step, get per slot) that the calls' wall
 * times are added to: a profile for `make bench`, at two clock reads per call. */
__attribute__((visibility("default")))
int stepper_run(const Slot *slots, int n_slots, double *signals, long k0, long n_steps, double h,
                int jacobi, const long *rec_index, int n_rec, double *rec, Failure *fail, double *busy)
{
    long k;
    int r;
    for (k = k0; k < k0 + n_steps; k++) {
        int status = macro_step(slots, n_slots, signals, (double)k * h, k, h, jacobi, fail, busy);
        if (status) return status;
        for (r = 0; r < n_rec; r++) rec[(k - k0) * n_rec + r] = signals[rec_index[r]];
    }
    return 0;
}
