/* The master's algorithm, its one copy in C: the initial propagation to a fixed point
 * and the fixed-step Gauss-Seidel / Jacobi macro step, driving FMUs through their own
 * fmi2SetReal / fmi2DoStep / fmi2GetReal entry points, or an FMI 3.0 FMU's
 * fmi3SetFloat64 / fmi3DoStep / fmi3GetFloat64 (per slot: a system may mix versions).
 * Its callers:
 * - orchestrator/cosim/master.py (through native/__init__.py, a ctypes library), for
 *   every system whose components are all FMUs: the native engine in chunks of steps,
 *   the Python loop (an observer needs every step) one step at a time, and the initial
 *   propagation of both;
 * - the scenario FMU (native/system/system_fmu.c includes this file).
 * master.py keeps a Python copy for a system with a component that is not an FMU (the
 * CAN bridge, a test double) and for a run without this library, which is optional: a
 * Python component called back from C could not be interrupted safely (a signal raised
 * as a ctypes callback is entered is swallowed: hil's safe stop on Ctrl-C). The copy is
 * held to this file bit for bit on every shipped scenario
 * (tests/test_paper_reference_master.py).
 * Per step it costs one C call per FMI call instead of one Python-level ctypes call.
 * Time is t = k * h for an integer step count k. One translation unit with no header of
 * its own: a sweep's worker builds it alone (orchestrator/sweep/worker.py). */
#ifndef _POSIX_C_SOURCE
#define _POSIX_C_SOURCE 200809L /* clock_gettime under -std=c99, however it is compiled */
#endif
#include <stdbool.h>
#include <stddef.h>
#include <string.h>
#include <time.h>

/* the library's entry points; the scenario FMU, which includes this file, exports none */
#ifndef STEPPER_API
#define STEPPER_API __attribute__((visibility("default")))
#endif

typedef int (*SetRealFn)(void *, const unsigned int *, size_t, const double *);
typedef int (*GetRealFn)(void *, const unsigned int *, size_t, double *);
typedef int (*DoStepFn)(void *, double, double, int);
/* FMI 3.0's: fmi3SetFloat64 / fmi3GetFloat64 take the values' count too; fmi3DoStep
 * reports eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime */
typedef int (*SetFloat64Fn)(void *, const unsigned int *, size_t, const double *, size_t);
typedef int (*GetFloat64Fn)(void *, const unsigned int *, size_t, double *, size_t);
typedef int (*DoStep3Fn)(void *, double, double, bool, bool *, bool *, bool *, double *);

/* One FMU. The fields up to `out` are all an FMI 2.0 slot has. An FMI 3.0 slot has
 * fmi3 = 1, the FMI 3.0 calls, and its variables as FMI 3.0 addresses them (an array is
 * read and written whole): n_in, in_index and out, n_out are its scalars as in FMI 2.0,
 * and its inputs are gathered into in_values at in_pos, its outputs read into
 * out_values and scattered from out_pos. A zeroed slot tail (fmi3 = 0) is FMI 2.0. */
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
    int fmi3;               /* 0: the FMI 2.0 calls above; 1: the FMI 3.0 ones below */
    SetFloat64Fn set_float64;
    GetFloat64Fn get_float64;
    DoStep3Fn do_step3;
    const unsigned int *in_vr3;   /* the input variables, each array once */
    size_t n_in_vr3;
    double *in_values;            /* their values end to end: n_in_values */
    size_t n_in_values;
    const long *in_pos;           /* scalar i drives in_values[in_pos[i]] */
    const unsigned int *out_vr3;  /* the output variables, each array once */
    size_t n_out_vr3;
    double *out_values;           /* their values end to end: n_out_values */
    size_t n_out_values;
    const long *out_pos;          /* out[i] = out_values[out_pos[i]] */
    /* A slot that is no FMU (the HIL core's arm, hw_bridge/core/armslot.c) may end the
     * run: once *stop_request is set, stepper_run returns STOP_REQUESTED after the step
     * that set it (that step done and recorded). NULL for an FMU. */
    const volatile int *stop_request;
} Slot;

enum { CALL_SET = 0, CALL_STEP = 1, CALL_GET = 2 };
#define FMI_WARNING 1
/* fmi3DoStep returned OK but its flags stop the run: reported as statuses of their own
 * (fmu.py's TERMINATE_REQUESTED, EARLY_RETURN). No event can be pending: the FMUs are
 * instantiated without event mode, so eventHandlingNeeded is not acted on. */
enum { STEP_TERMINATE_REQUESTED = 6, STEP_EARLY_RETURN = 7 };
/* stepper_run's return when a slot's stop_request ended the run; not a failure. */
enum { STOP_REQUESTED = 8 };

typedef struct { int slot, call, status; long step; } Failure;

static int push(const Slot *s, const double *signals)
{
    size_t i;
    if (s->n_in == 0) return 0;
    if (s->fmi3) {
        for (i = 0; i < s->n_in; i++) s->in_values[s->in_pos[i]] = signals[s->in_index[i]];
        return s->set_float64(s->instance, s->in_vr3, s->n_in_vr3, s->in_values, s->n_in_values);
    }
    for (i = 0; i < s->n_in; i++) s->in_buf[i] = signals[s->in_index[i]];
    return s->set_real(s->instance, s->in_vr, s->n_in, s->in_buf);
}

static int pull(const Slot *s)
{
    size_t i;
    int status;
    if (s->n_out == 0) return 0;
    if (!s->fmi3) return s->get_real(s->instance, s->out_vr, s->n_out, s->out);
    status = s->get_float64(s->instance, s->out_vr3, s->n_out_vr3, s->out_values, s->n_out_values);
    if (status > FMI_WARNING) return status;
    for (i = 0; i < s->n_out; i++) s->out[i] = s->out_values[s->out_pos[i]];
    return status;
}

static int step_slot(const Slot *s, double t, double h)
{
    bool event_needed = false, terminate = false, early = false;
    double last = t;
    int status;
    if (!s->fmi3) return s->do_step(s->instance, t, h, 1);
    status = s->do_step3(s->instance, t, h, true, &event_needed, &terminate, &early, &last);
    if (status > FMI_WARNING) return status;
    if (terminate) return STEP_TERMINATE_REQUESTED;
    return early ? STEP_EARLY_RETURN : status;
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
        for (j = 0; j < n_slots; j++) CHECK(step_slot(&slots[j], t, h), CALL_STEP);
        for (j = 0; j < n_slots; j++) CHECK(pull(&slots[j]), CALL_GET);
    } else {
        for (j = 0; j < n_slots; j++) {
            CHECK(push(&slots[j], signals), CALL_SET);
            CHECK(step_slot(&slots[j], t, h), CALL_STEP);
            CHECK(pull(&slots[j]), CALL_GET);
        }
    }
    return 0;
}

/* One Gauss-Seidel step in the order of `ops`: n_ops pairs (call, slot), each slot's
 * CALL_SET, CALL_STEP and CALL_GET once, its set before its step before its get. A
 * system with deferred slots (one that waits on something outside the process, the HIL
 * core's arm on its bus) has one: each such slot's step (its SYNC) begins as early as
 * no value changes by it, and its get (the wait for its answers) comes only when a later
 * slot reads it (master.py's gauss_seidel_schedule computes it; its Python copy runs the
 * same list). Without deferred slots the list is macro_step's own order. */
static int scheduled_step(const Slot *slots, double *signals, double t, long k, double h, const int *ops, int n_ops,
                          Failure *fail, double *busy)
{
    int op;
    for (op = 0; op < n_ops; op++) {
        int call = ops[2 * op], j = ops[2 * op + 1];
        const Slot *s = &slots[j];
        if (call == CALL_SET) CHECK(push(s, signals), CALL_SET);
        else if (call == CALL_STEP) CHECK(step_slot(s, t, h), CALL_STEP);
        else CHECK(pull(s), CALL_GET);
    }
    return 0;
}

static int stop_requested(const Slot *slots, int n_slots)
{
    int j;
    for (j = 0; j < n_slots; j++)
        if (slots[j].stop_request && *slots[j].stop_request) return 1;
    return 0;
}

/* ------------------------------------------------------------------ initialization */
/* One FMI call of slot j outside the steps: a failure names step 0. */
#define TRY(expr, which) do { int st_ = (expr); \
    if (st_ > FMI_WARNING) { fail->slot = j; fail->call = (which); fail->status = st_; fail->step = 0; return st_; } \
    } while (0)

/* One pass through the order without stepping: each slot's inputs set from the latest
 * outputs of its sources, then its outputs read. (Also the scenario FMU's update of its
 * outputs after new inputs between steps.) */
static int propagation_pass(const Slot *slots, int n_slots, double *signals, Failure *fail)
{
    int j;
    for (j = 0; j < n_slots; j++) {
        TRY(push(&slots[j], signals), CALL_SET);
        TRY(pull(&slots[j]), CALL_GET);
    }
    return 0;
}

/* Inside the components' initialization mode, so that initial inputs are seen as such:
 * passes through the order until a pass changes no signal (a fixed point), at least two,
 * at most one per slot more (max(2, n_slots + 1)); then every input is set once more, so
 * that it holds its source's latest output. "No change" is C's ==, element by element
 * over all n_signals: 0.0 equals -0.0, and a NaN never equals itself (our FMUs refuse
 * to output one). When the passes run out first, initialization goes on with the last
 * values, and *converged is 0: not an error, as it never was in master.py (a feedthrough
 * cycle that is an algebraic loop need not settle bit for bit). `before`: scratch of
 * n_signals. *passes: the passes made.
 * Returns 0, or the status of the first failing call (described in fail). */
STEPPER_API
int stepper_initialize(const Slot *slots, int n_slots, double *signals, long n_signals, double *before,
                       int *passes, int *converged, Failure *fail)
{
    int j, pass, limit = n_slots + 1 > 2 ? n_slots + 1 : 2, status;
    long i;
    *passes = *converged = 0;
    for (pass = 0; pass < limit && !*converged; pass++) {
        memcpy(before, signals, (size_t)n_signals * sizeof *signals);
        status = propagation_pass(slots, n_slots, signals, fail);
        if (status) return status;
        *passes = pass + 1;
        if (pass >= 1) {
            for (i = 0; i < n_signals && before[i] == signals[i]; i++) {}
            *converged = i == n_signals;
        }
    }
    for (j = 0; j < n_slots; j++) TRY(push(&slots[j], signals), CALL_SET);
    return 0;
}

/* After the components left initialization mode: every slot's outputs read, in order. */
STEPPER_API
int stepper_read_outputs(const Slot *slots, int n_slots, Failure *fail)
{
    int j;
    for (j = 0; j < n_slots; j++) TRY(pull(&slots[j]), CALL_GET);
    return 0;
}

/* ------------------------------------------------------------------ stepping */
/* Steps k0 .. k0 + n_steps - 1; after each, copies signals[rec_index] into the next row
 * of rec. Returns 0, or the FMI status of the first failing call (described in fail),
 * or STOP_REQUESTED once a slot asked to end the run (fail->step: the steps done, from
 * 0). busy is NULL, or 3 x n_slots seconds (set, step, get per slot) that the calls'
 * wall times are added to: a profile for `make bench`, at two clock reads per call.
 * ops: NULL, or the Gauss-Seidel step's schedule (scheduled_step; not with jacobi). */
STEPPER_API
int stepper_run(const Slot *slots, int n_slots, double *signals, long k0, long n_steps, double h,
                int jacobi, const long *rec_index, int n_rec, double *rec, Failure *fail, double *busy,
                const int *ops, int n_ops)
{
    long k;
    int r;
    for (k = k0; k < k0 + n_steps; k++) {
        int status = ops ? scheduled_step(slots, signals, (double)k * h, k, h, ops, n_ops, fail, busy)
                         : macro_step(slots, n_slots, signals, (double)k * h, k, h, jacobi, fail, busy);
        if (status) return status;
        for (r = 0; r < n_rec; r++) rec[(k - k0) * n_rec + r] = signals[rec_index[r]];
        if (stop_requested(slots, n_slots)) {
            fail->slot = -1;
            fail->step = k + 1;
            return STOP_REQUESTED;
        }
    }
    return 0;
}
