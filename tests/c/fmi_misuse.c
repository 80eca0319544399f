/* Bad use of an FMU through its FMI 2.0 API, built with AddressSanitizer and
 * UndefinedBehaviorSanitizer around the FMU's own sources.
 *
 * Generic over the FMU: it finds variables by name in the generated table.
 * Usage: <fmu>_misuse [NAME=VALUE[,NAME=VALUE...][@EXPECTED] ...]
 *   each argument is a bad parameter set that must be rejected, at the setter
 *   or at initialization, with an error message naming EXPECTED (default: the
 *   first NAME).
 * Prints one "ok"/"not ok" line per check, then "N passed, N failed". */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MODEL_VARS_DEFINE_TABLES
#include "fmi2Functions.h"
#include "model_vars.h"
#include "fmu_glue.h" /* InstanceCore and ModelState, to tamper with states */

#include "misuse_checks.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env; (void)name; (void)status; (void)category;
    collect_log(message);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};


static fmi2ValueReference find_vr(const char *name)
{
    fmi2ValueReference vr;
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++)
        if (strcmp(MODEL_VARIABLES[vr].name, name) == 0) return vr;
    fprintf(stderr, "no variable %s\n", name);
    exit(2);
}

static fmi2Component instantiate(void)
{
    log_text[0] = '\0';
    return fmi2Instantiate("misuse", fmi2CoSimulation, MODEL_GUID, NULL, &callbacks, fmi2False, fmi2False);
}

static fmi2Component initialized(void)
{
    fmi2Component c = instantiate();
    if (!c || fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK ||
        fmi2EnterInitializationMode(c) != fmi2OK || fmi2ExitInitializationMode(c) != fmi2OK) {
        fprintf(stderr, "default initialization failed:\n%s", log_text);
        exit(2);
    }
    return c;
}

/* Whatever went wrong, every readable real output is finite. */
static int outputs_finite(fmi2Component c)
{
    fmi2ValueReference vr;
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
        fmi2Real x;
        if (MODEL_VARIABLES[vr].type != VT_REAL || MODEL_VARIABLES[vr].causality != CAUS_OUTPUT) continue;
        if (fmi2GetReal(c, &vr, 1, &x) != fmi2OK || !isfinite(x)) return 0;
    }
    return 1;
}

static void test_instantiate_rejects_bad_callbacks(void)
{
    fmi2CallbackFunctions no_alloc = {logger, NULL, free, NULL, NULL};
    fmi2CallbackFunctions no_logger = {NULL, calloc, free, NULL, NULL};
    log_text[0] = '\0';
    check(fmi2Instantiate("x", fmi2CoSimulation, MODEL_GUID, NULL, NULL, 0, 0) == NULL, "NULL callbacks");
    check(fmi2Instantiate("x", fmi2CoSimulation, MODEL_GUID, NULL, &no_logger, 0, 0) == NULL, "NULL logger");
    check(fmi2Instantiate("x", fmi2CoSimulation, MODEL_GUID, NULL, &no_alloc, 0, 0) == NULL &&
          logged("allocateMemory"), "NULL allocateMemory is named");
    log_text[0] = '\0';
    check(fmi2Instantiate("x", fmi2CoSimulation, "{wrong}", NULL, &callbacks, 0, 0) == NULL && logged("GUID"),
          "wrong GUID is rejected");
    check(fmi2Instantiate("x", fmi2ModelExchange, MODEL_GUID, NULL, &callbacks, 0, 0) == NULL,
          "model exchange is rejected");
    check(fmi2Instantiate(NULL, fmi2CoSimulation, MODEL_GUID, NULL, &callbacks, 0, 0) == NULL,
          "missing instance name is rejected");
}

static void test_null_instance(void)
{
    fmi2ValueReference vr = 0;
    fmi2Real x;
    check(fmi2DoStep(NULL, 0.0, 1e-3, fmi2True) == fmi2Error && fmi2GetReal(NULL, &vr, 1, &x) == fmi2Error &&
          fmi2Reset(NULL) == fmi2Error, "NULL instance gives fmi2Error");
    fmi2FreeInstance(NULL);
}

static void test_illegal_sequences(void)
{
    fmi2Component c = instantiate();
    check(fmi2DoStep(c, 0.0, 1e-3, fmi2True) == fmi2Error && logged("fmi2DoStep is not allowed in state"),
          "doStep before initialization");
    fmi2FreeInstance(c);

    c = instantiate();
    check(fmi2ExitInitializationMode(c) == fmi2Error && logged("not allowed"), "exit init without enter");
    fmi2FreeInstance(c);

    c = instantiate();
    fmi2EnterInitializationMode(c);
    check(fmi2EnterInitializationMode(c) == fmi2Error, "enter init twice");
    fmi2FreeInstance(c);

    c = initialized();
    check(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == fmi2Error, "setupExperiment after initialization");
    fmi2FreeInstance(c);

    c = initialized();
    fmi2Terminate(c);
    log_text[0] = '\0';
    check(fmi2DoStep(c, 0.0, 1e-3, fmi2True) == fmi2Error && logged("terminated"), "doStep after terminate");
    check(fmi2Reset(c) == fmi2OK && fmi2EnterInitializationMode(c) == fmi2OK &&
          fmi2ExitInitializationMode(c) == fmi2OK && fmi2DoStep(c, 0.0, 1e-3, fmi2True) == fmi2OK,
          "reset after an error makes the instance usable again");
    fmi2FreeInstance(c);

    c = initialized();
    check(fmi2CancelStep(c) == fmi2Error, "cancelStep without an asynchronous step");
    fmi2FreeInstance(c);

    c = instantiate();
    {
        const char *cats[] = {"noSuchCategory"};
        check(fmi2SetDebugLogging(c, fmi2True, 1, cats) == fmi2Error && logged("noSuchCategory"),
              "unknown log category is named");
    }
    fmi2FreeInstance(c);
}

static void test_value_references(void)
{
    fmi2Component c = initialized();
    fmi2ValueReference bad = MODEL_NUM_SCALARS + 7, real_vr = 0;
    fmi2Real x = 0.0;
    fmi2Integer i = 0;
    fmi2String s = NULL;
    char expect[64];
    snprintf(expect, sizeof expect, "unknown value reference %u", (unsigned)bad);
    check(fmi2GetReal(c, &bad, 1, &x) == fmi2Error && logged(expect), "getReal of an unknown value reference");
    fmi2FreeInstance(c);
    c = initialized();
    check(fmi2SetReal(c, &bad, 1, &x) == fmi2Error && logged(expect), "setReal of an unknown value reference");
    fmi2FreeInstance(c);
    c = initialized();
    check(fmi2GetInteger(c, &real_vr, 1, &i) == fmi2Error && logged("has another type"),
          "getInteger of a Real variable");
    fmi2FreeInstance(c);
    c = initialized();
    check(fmi2GetString(c, &real_vr, 1, &s) == fmi2Error, "getString when there are no strings");
    check(outputs_finite(c), "outputs stay readable and finite in the error state");
    fmi2FreeInstance(c);
    c = initialized();
    check(fmi2GetReal(c, NULL, 1, &x) == fmi2Error, "NULL value-reference array");
    fmi2FreeInstance(c);
}

static void test_causality(void)
{
    fmi2ValueReference vr;
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
        const VariableInfo *vi = &MODEL_VARIABLES[vr];
        fmi2Component c;
        fmi2Real x = 0.0;
        if (vi->type != VT_REAL) continue;
        if (vi->causality == CAUS_OUTPUT) {
            c = initialized();
            check(fmi2SetReal(c, &vr, 1, &x) == fmi2Error && logged(vi->name) && logged("is an output"),
                  "setting output %s is refused", vi->name);
            fmi2FreeInstance(c);
            return; /* one output is enough: the rule is generic */
        }
    }
}

static void test_fixed_parameter_after_init(void)
{
    fmi2ValueReference vr;
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
        const VariableInfo *vi = &MODEL_VARIABLES[vr];
        if (vi->type == VT_REAL && vi->causality == CAUS_PARAMETER && vi->variability == VAR_FIXED) {
            fmi2Component c = initialized();
            fmi2Real x;
            fmi2GetReal(c, &vr, 1, &x);
            check(fmi2SetReal(c, &vr, 1, &x) == fmi2Error && logged(vi->name) && logged("fixed parameter"),
                  "fixed parameter %s cannot change after initialization", vi->name);
            fmi2FreeInstance(c);
            return;
        }
    }
}

/* Every bounded parameter (issue 24: an unbounded sensor_bias let the fuzzer drive
 * f_sensor to 4e175): its bounds are taken by the setter, the next value beyond each is
 * refused with fmi2Error naming it and its bounds, and the instance keeps its value. */
static int set_one(fmi2Component c, fmi2ValueReference vr, double x)
{
    fmi2Integer i = (fmi2Integer)x;
    return MODEL_VARIABLES[vr].type == VT_REAL ? fmi2SetReal(c, &vr, 1, &x) : fmi2SetInteger(c, &vr, 1, &i);
}

static double get_one(fmi2Component c, fmi2ValueReference vr)
{
    fmi2Real x = NAN;
    fmi2Integer i = 0;
    if (MODEL_VARIABLES[vr].type == VT_REAL) return fmi2GetReal(c, &vr, 1, &x) == fmi2OK ? x : NAN;
    return fmi2GetInteger(c, &vr, 1, &i) == fmi2OK ? (double)i : NAN;
}

static void test_parameter_bounds(void)
{
    fmi2ValueReference vr;
    int taken = 1, refused = 1, count = 0;
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
        const VariableInfo *vi = &MODEL_VARIABLES[vr];
        int k;
        if (vi->causality != CAUS_PARAMETER || (vi->type != VT_REAL && vi->type != VT_INTEGER) ||
            !isfinite(vi->min) || !isfinite(vi->max))
            continue;
        count++;
        for (k = 0; k < 2; k++) {
            fmi2Component c = instantiate();
            double bound = k ? vi->max : vi->min;
            double beyond = vi->type == VT_REAL ? nextafter(bound, k ? INFINITY : -INFINITY) : bound + (k ? 1.0 : -1.0);
            char expect[200];
            if (set_one(c, vr, bound) != fmi2OK) {
                taken = 0;
                printf("# %s = %.17g, its bound, is refused:\n%s", vi->name, bound, log_text);
            }
            snprintf(expect, sizeof expect, "%s = ", vi->name);
            log_text[0] = '\0';
            /* refused, and the value set before kept (readable in the error state) */
            if (!(set_one(c, vr, beyond) == fmi2Error && logged(expect) && logged("is outside its bounds") &&
                  get_one(c, vr) == bound)) {
                refused = 0;
                printf("# %s = %.17g, %s its bounds, is not refused naming it, or not kept out\n", vi->name,
                       beyond, k ? "above" : "below");
            }
            fmi2FreeInstance(c);
        }
    }
    check(count > 0 && taken, "the bounded parameters take the values of their bounds (%d parameters)", count);
    check(count > 0 && refused, "the bounded parameters refuse the next value beyond each bound, naming it, and keep "
          "the value they had (%d parameters)", count);
}

static void test_non_finite_inputs(void)
{
    const double bad[] = {NAN, INFINITY, -INFINITY};
    fmi2ValueReference vr;
    int k;
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
        const VariableInfo *vi = &MODEL_VARIABLES[vr];
        if (vi->type != VT_REAL || vi->causality != CAUS_INPUT) continue;
        for (k = 0; k < 3; k++) {
            fmi2Component c = initialized();
            fmi2Real before, after;
            fmi2DoStep(c, 0.0, 1e-3, fmi2True);
            fmi2GetReal(c, &vr, 1, &before);
            check(fmi2SetReal(c, &vr, 1, &bad[k]) == (MODEL_NONFINITE_INPUT_DISCARD ? fmi2Discard : fmi2Error) &&
                      logged(vi->name) && logged("not finite"),
                  "input %s = %g is rejected and named", vi->name, bad[k]);
            if (MODEL_NONFINITE_INPUT_DISCARD)
                check(fmi2DoStep(c, 1e-3, 1e-3, fmi2True) == fmi2OK && outputs_finite(c),
                      "after a discarded %s the run goes on with the last value", vi->name);
            check(fmi2GetReal(c, &vr, 1, &after) == fmi2OK && after == before && outputs_finite(c),
                  "input %s keeps its last value and the outputs stay finite", vi->name);
            fmi2FreeInstance(c);
        }
    }
}

static void test_step_sizes(void)
{
    const char *step_name = MODEL_VARIABLES[MODEL_INTERNAL_STEP_VR].name;
    fmi2Component c = initialized();
    check(fmi2DoStep(c, 0.5, 1e-3, fmi2True) == fmi2Error && logged("does not continue"),
          "doStep that skips ahead of the last communication point");
    fmi2FreeInstance(c);
    c = initialized();
    check(fmi2DoStep(c, 0.0, 1.5e-3, fmi2True) == fmi2OK && fmi2DoStep(c, 1.5e-3, 1e-13, fmi2True) == fmi2OK &&
              fmi2DoStep(c, 1.5e-3, 0.5e-3, fmi2True) == fmi2OK && outputs_finite(c),
          "steps of 1.5 and 0.5 %s and a sliver are taken (canHandleVariableCommunicationStepSize)", step_name);
    fmi2FreeInstance(c);
    c = initialized();
    check(fmi2DoStep(c, 0.0, 0.0, fmi2True) == fmi2Error && fmi2Reset(c) == fmi2OK, "zero communication step");
    fmi2FreeInstance(c);
    c = initialized();
    check(fmi2DoStep(c, 0.0, -1e-3, fmi2True) == fmi2Error, "negative communication step");
    fmi2FreeInstance(c);
    c = initialized();
    {
        int k, ok = 1;
        for (k = 0; k < 100 && ok; k++) ok = fmi2DoStep(c, k * 1e-3, 1e-3, fmi2True) == fmi2OK;
        check(ok && outputs_finite(c), "100 regular steps succeed with finite outputs");
    }
    fmi2FreeInstance(c);
}

static void test_states(void)
{
    fmi2Component c = initialized();
    fmi2FMUstate st = NULL;
    fmi2Byte junk[64];
    memset(junk, 0x5a, sizeof junk);
    check(fmi2DeSerializeFMUstate(c, junk, sizeof junk, &st) == fmi2Error && st == NULL,
          "deserializing foreign bytes is refused");
    fmi2FreeInstance(c);
    c = initialized();
    check(fmi2SetFMUstate(c, NULL) == fmi2Error, "setting a NULL state");
    fmi2FreeInstance(c);
}

/* ------------------------------------------------------------------ hardening (issue 18) */
#if MODEL_FMU_STATE
/* Serialized states: the glue's snapshot is a header, then the InstanceCore of fmu_glue.h. */
typedef struct {
    fmi2Byte *bytes;
    size_t size;
} Blob;

static Blob blob_of(fmi2Component c)
{
    fmi2FMUstate st = NULL;
    Blob b = {NULL, 0};
    if (fmi2GetFMUstate(c, &st) != fmi2OK || fmi2SerializedFMUstateSize(c, st, &b.size) != fmi2OK) {
        fprintf(stderr, "cannot take a state:\n%s", log_text);
        exit(2);
    }
    b.bytes = (fmi2Byte *)malloc(b.size);
    if (!b.bytes || fmi2SerializeFMUstate(c, st, b.bytes, b.size) != fmi2OK) exit(2);
    fmi2FreeFMUstate(c, &st);
    return b;
}

static InstanceCore *core_of(Blob b) { return (InstanceCore *)(b.bytes + (b.size - sizeof(InstanceCore))); }

/* A blob with one change: edit() works on an aligned copy of its core. */
static Blob tampered(Blob b, void (*edit)(InstanceCore *, const void *), const void *arg)
{
    Blob t = {(fmi2Byte *)malloc(b.size), b.size};
    InstanceCore *core = (InstanceCore *)malloc(sizeof *core);
    if (!t.bytes || !core) exit(2);
    memcpy(t.bytes, b.bytes, b.size);
    memcpy(core, core_of(b), sizeof *core);
    edit(core, arg);
    memcpy(core_of(t), core, sizeof *core);
    free(core);
    return t;
}

/* The tampered blob is refused by fmi2DeSerializeFMUstate, and the same bytes as a
 * state in memory by fmi2SetFMUstate, each naming `needle`; no step follows. */
static void expect_refused(Blob good, Blob bad, const char *what, const char *needle)
{
    fmi2Component c = initialized();
    fmi2FMUstate st = NULL;
    check(fmi2DeSerializeFMUstate(c, bad.bytes, bad.size, &st) == fmi2Error && st == NULL && logged(needle) &&
              logged("restored state"),
          "deserializing a state with %s is refused, naming %s", what, needle);
    check(fmi2DoStep(c, 0.0, 1e-3, fmi2True) == fmi2Error, "no step after the refused state with %s", what);
    fmi2FreeInstance(c);
    c = initialized();
    if (fmi2DeSerializeFMUstate(c, good.bytes, good.size, &st) != fmi2OK) {
        check(0, "the untampered state deserializes (for %s)", what);
    } else {
        /* the in-memory state is the serialized bytes (fmu_glue.c, Snapshot) */
        memcpy(st, bad.bytes, bad.size);
        log_text[0] = '\0';
        check(fmi2SetFMUstate(c, st) == fmi2Error && logged(needle) && outputs_finite(c),
              "setting a state with %s is refused, naming %s", what, needle);
        fmi2FreeFMUstate(c, &st);
    }
    fmi2FreeInstance(c);
    free(bad.bytes);
}

static void set_state_field(InstanceCore *k, const void *arg) { memcpy(&k->state, arg, sizeof k->state); }
static void set_h(InstanceCore *k, const void *arg) { k->h_internal = *(const double *)arg; }
static void set_offset(InstanceCore *k, const void *arg) { k->offset = *(const double *)arg; }
static void set_t_start(InstanceCore *k, const void *arg) { k->t_start = *(const double *)arg; }
static void set_ticks(InstanceCore *k, const void *arg) { k->ticks = *(const uint64_t *)arg; }
static void set_dirty(InstanceCore *k, const void *arg) { k->outputs_dirty = *(const int *)arg; }

typedef struct {
    fmi2ValueReference vr;
    double x;
} VarEdit;

static void set_var(InstanceCore *k, const void *arg)
{
    const VarEdit *e = (const VarEdit *)arg;
    char *p = (char *)&k->v + MODEL_VARIABLES[e->vr].offset;
    if (MODEL_VARIABLES[e->vr].type == VT_REAL) {
        memcpy(p, &e->x, sizeof e->x);
    } else if (MODEL_VARIABLES[e->vr].type == VT_STRING) {
        memset(p, 'A', FMU_STRING_CAPACITY); /* no terminator */
    } else {
        int i = (int)e->x;
        memcpy(p, &i, sizeof i);
    }
}

static Blob running_blob(fmi2Component c, int steps)
{
    int k;
    for (k = 0; k < steps; k++)
        if (fmi2DoStep(c, k * 1e-3, 1e-3, fmi2True) != fmi2OK) {
            fprintf(stderr, "step %d failed:\n%s", k, log_text);
            exit(2);
        }
    return blob_of(c);
}

/* Every field of the glue, and every variable, against a tampered value. */
static void test_tampered_states(void)
{
    fmi2Component c = initialized(), fresh;
    Blob run = running_blob(c, 3), pre;
    const double h = MODEL_VARIABLES[MODEL_INTERNAL_STEP_VR].type == VT_REAL ? core_of(run)->h_internal : 1e-3;
    const unsigned bad_states[] = {0, 3, ST_FATAL, 1u << 9};
    const double bad_h[] = {NAN, 0.0, 1e-12, -1e-3, INFINITY};
    const double bad_offset[] = {NAN, INFINITY, MODEL_SAMPLED ? 0.5e-3 : -0.5e-3, MODEL_SAMPLED ? -2e-3 : 2e-3};
    const uint64_t big_ticks = 1ull << 63;
    const double inf = INFINITY, h2 = 2.0 * h;
    const int two = 2;
    unsigned instantiated = ST_INSTANTIATED, init_mode = ST_INIT_MODE, complete = ST_STEP_COMPLETE;
    fmi2ValueReference vr;
    size_t k;
    char what[160];
    fmi2FreeInstance(c);

    /* the untampered state continues bit for bit */
    {
        fmi2Component a = initialized(), b = instantiate();
        fmi2FMUstate st = NULL;
        int same = 1;
        free(running_blob(a, 3).bytes);
        check(fmi2DeSerializeFMUstate(b, run.bytes, run.size, &st) == fmi2OK && fmi2SetFMUstate(b, st) == fmi2OK &&
                  fmi2DoStep(a, 3e-3, 1e-3, fmi2True) == fmi2OK && fmi2DoStep(b, 3e-3, 1e-3, fmi2True) == fmi2OK,
              "an untampered state restores into an instantiated instance and steps");
        for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
            fmi2Real x, y;
            if (MODEL_VARIABLES[vr].type != VT_REAL) continue;
            same = same && fmi2GetReal(a, &vr, 1, &x) == fmi2OK && fmi2GetReal(b, &vr, 1, &y) == fmi2OK &&
                   memcmp(&x, &y, sizeof x) == 0;
        }
        check(same, "the restored instance continues bit for bit");
        fmi2FreeFMUstate(b, &st);
        fmi2FreeInstance(a);
        fmi2FreeInstance(b);
    }
    for (k = 0; k < sizeof bad_states / sizeof bad_states[0]; k++) {
        snprintf(what, sizeof what, "machine state %u", bad_states[k]);
        expect_refused(run, tampered(run, set_state_field, &bad_states[k]), what, "state");
    }
    expect_refused(run, tampered(run, set_state_field, &instantiated), "'instantiated' after three steps", "state");
    expect_refused(run, tampered(run, set_state_field, &init_mode), "'initialization mode' after three steps",
                   "state");
    fresh = instantiate();
    pre = blob_of(fresh);
    fmi2FreeInstance(fresh);
    expect_refused(pre, tampered(pre, set_state_field, &complete), "'step complete' before initialization",
                   "h_internal");
    free(pre.bytes);
    for (k = 0; k < sizeof bad_h / sizeof bad_h[0]; k++) {
        snprintf(what, sizeof what, "h_internal = %g", bad_h[k]);
        expect_refused(run, tampered(run, set_h, &bad_h[k]), what, "h_internal");
    }
    expect_refused(run, tampered(run, set_h, &h2), "h_internal unlike the internal step parameter", "h_internal");
    for (k = 0; k < sizeof bad_offset / sizeof bad_offset[0]; k++) {
        snprintf(what, sizeof what, "offset = %g", bad_offset[k]);
        expect_refused(run, tampered(run, set_offset, &bad_offset[k]), what, "offset");
    }
    expect_refused(run, tampered(run, set_ticks, &big_ticks), "ticks = 2^63", "ticks");
    expect_refused(run, tampered(run, set_t_start, &inf), "t_start = inf", "t_start");
    expect_refused(run, tampered(run, set_dirty, &two), "outputs_dirty = 2", "outputs_dirty");
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
        const VariableInfo *vi = &MODEL_VARIABLES[vr];
        VarEdit e;
        e.vr = vr;
        if (vi->type == VT_STRING) {
            e.x = 0.0;
            expect_refused(run, tampered(run, set_var, &e), "an unterminated string", vi->name);
            continue;
        }
        if (vi->type == VT_BOOLEAN) {
            e.x = 2.0;
            snprintf(what, sizeof what, "Boolean %s = 2", vi->name);
            expect_refused(run, tampered(run, set_var, &e), what, vi->name);
            continue;
        }
        if (vi->type == VT_REAL && (vr % 7 == 0 || vi->causality == CAUS_OUTPUT)) { /* a sample: it is generic */
            e.x = NAN;
            snprintf(what, sizeof what, "%s = nan", vi->name);
            expect_refused(run, tampered(run, set_var, &e), what, vi->name);
        }
        if (vi->causality != CAUS_PARAMETER && vi->causality != CAUS_INPUT) continue;
        if (isfinite(vi->min) && vi->min > -1e9) {
            e.x = vi->min - (vi->type == VT_REAL ? fmax(1.0, fabs(vi->min)) : 1.0);
            snprintf(what, sizeof what, "%s = %g below its minimum", vi->name, e.x);
            expect_refused(run, tampered(run, set_var, &e), what, vi->name);
        }
        if (isfinite(vi->max) && vi->max < 1e9) {
            e.x = vi->max + (vi->type == VT_REAL ? fmax(1.0, fabs(vi->max)) : 1.0);
            snprintf(what, sizeof what, "%s = %g above its maximum", vi->name, e.x);
            expect_refused(run, tampered(run, set_var, &e), what, vi->name);
        }
    }
    free(run.bytes);
    /* a state taken in initialization mode, tampered there, refused before exit */
    {
        fmi2Component im = instantiate();
        Blob b;
        fmi2EnterInitializationMode(im);
        b = blob_of(im);
        fmi2FreeInstance(im);
        for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
            const VariableInfo *vi = &MODEL_VARIABLES[vr];
            VarEdit e;
            if (vi->type != VT_INTEGER || vi->causality != CAUS_PARAMETER || !isfinite(vi->max)) continue;
            e.vr = vr;
            e.x = vi->max + 1.0;
            snprintf(what, sizeof what, "%s = %g in initialization mode", vi->name, e.x);
            expect_refused(b, tampered(b, set_var, &e), what, vi->name);
            e.x = 1 << 30;
            snprintf(what, sizeof what, "%s = 2^30 in initialization mode", vi->name);
            expect_refused(b, tampered(b, set_var, &e), what, vi->name);
        }
        free(b.bytes);
    }
}

/* ---- a forged 'initialized' state (issue 24, item 8) */
/* A state taken while instantiated, relabelled as initialized as a forger would: machine
 * state `label` and the run's internal step (without one check_core refuses it for its
 * h_internal); live_rng(), if given, also makes its generators ones that can go on (from
 * the run's), so that only what initialization derives from the parameters is wrong. */
typedef struct {
    unsigned label;
    const InstanceCore *run;
    void (*live_rng)(InstanceCore *, const InstanceCore *);
} Forgery;

static void forge(InstanceCore *k, const void *arg)
{
    const Forgery *f = (const Forgery *)arg;
    memcpy(&k->state, &f->label, sizeof k->state);
    k->h_internal = f->run->h_internal;
    if (f->live_rng) f->live_rng(k, f->run);
}

static Blob forged(Blob run, unsigned label, void (*live_rng)(InstanceCore *, const InstanceCore *))
{
    fmi2Component fresh = instantiate();
    Blob pre = blob_of(fresh), bad;
    InstanceCore *at_run = (InstanceCore *)malloc(sizeof *at_run);
    Forgery f;
    if (!at_run) exit(2);
    memcpy(at_run, core_of(run), sizeof *at_run);
    f.label = label;
    f.run = at_run;
    f.live_rng = live_rng;
    fmi2FreeInstance(fresh);
    bad = tampered(pre, forge, &f);
    free(at_run);
    free(pre.bytes);
    return bad;
}

/* Refused on an instance three steps into a run, which keeps everything but its machine
 * state (fmi2Error puts it into the error state, as FMI 2.0 says): the same core, the same
 * outputs, and the state taken before goes on bit for bit. */
static void expect_forgery_refused(Blob run, Blob bad, const char *what, const char *needle)
{
    fmi2Component c = initialized(), twin = initialized();
    Blob before = running_blob(c, 3), after;
    fmi2FMUstate st = NULL, good = NULL;
    fmi2ValueReference vr;
    int same = 1;
    free(running_blob(twin, 3).bytes);
    check(fmi2DeSerializeFMUstate(c, bad.bytes, bad.size, &st) == fmi2Error && st == NULL && logged(needle) &&
              logged("restored state"),
          "deserializing a state with %s is refused, naming %s", what, needle);
    after = blob_of(c);
    core_of(after)->state = core_of(before)->state;
    check(after.size == before.size && memcmp(after.bytes, before.bytes, after.size) == 0 && outputs_finite(c),
          "after the refused state with %s the instance keeps its core", what);
    check(fmi2DeSerializeFMUstate(c, before.bytes, before.size, &good) == fmi2OK && fmi2SetFMUstate(c, good) == fmi2OK &&
              fmi2DoStep(c, 3e-3, 1e-3, fmi2True) == fmi2OK && fmi2DoStep(twin, 3e-3, 1e-3, fmi2True) == fmi2OK,
          "after the refused state with %s the state taken before is restored and steps", what);
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
        fmi2Real x, y;
        if (MODEL_VARIABLES[vr].type != VT_REAL) continue;
        same = same && fmi2GetReal(c, &vr, 1, &x) == fmi2OK && fmi2GetReal(twin, &vr, 1, &y) == fmi2OK &&
               memcmp(&x, &y, sizeof x) == 0;
    }
    check(same, "after the refused state with %s the run goes on bit for bit", what);
    /* in memory (fmi2SetFMUstate), with the forged bytes written over a good state */
    log_text[0] = '\0';
    memcpy(good, bad.bytes, bad.size);
    check(fmi2SetFMUstate(c, good) == fmi2Error && logged(needle) && logged("restored state"),
          "setting a state with %s is refused, naming %s", what, needle);
    fmi2FreeFMUstate(c, &good);
    fmi2FreeInstance(c);
    fmi2FreeInstance(twin);
    free(before.bytes);
    free(after.bytes);
    free(bad.bytes);
    (void)run;
}

static void test_forged_initialized_state(void)
{
    static const unsigned labels[] = {ST_STEP_COMPLETE, ST_STEP_FAILED, ST_TERMINATED};
    static const char *const names[] = {"step complete", "step failed", "terminated"};
    fmi2Component c = initialized();
    Blob run = running_blob(c, 3);
    size_t k;
    char what[160];
    fmi2FreeInstance(c);
    for (k = 0; k < 3; k++) {
        snprintf(what, sizeof what, "a state taken while instantiated and relabelled '%s'", names[k]);
        expect_forgery_refused(run, forged(run, labels[k], NULL), what, "the state is refused");
    }
    free(run.bytes);
}

/* ---- each FMU's own state (ModelState), by the examples of issue 18 */
#if defined(MODEL_FOLDER_target)
static char table_csv[64];

static void write_table(void)
{
    int fd;
    FILE *f;
    snprintf(table_csv, sizeof table_csv, "/tmp/misuse_table_XXXXXX");
    fd = mkstemp(table_csv);
    if (fd < 0 || !(f = fdopen(fd, "w"))) exit(2);
    fprintf(f, "time,x,y\n0,0.1,0.4\n0.5,0.12,0.41\n1,0.13,0.4\n2,0.1,0.38\n");
    fclose(f);
}

static void set_rows(InstanceCore *k, const void *arg) { k->s.rows = *(const int *)arg; }
static void flat_time(InstanceCore *k, const void *arg) { (void)arg; k->s.time[2] = k->s.time[1]; }
static void nan_freq(InstanceCore *k, const void *arg) { (void)arg; k->s.freq[1][0] = NAN; }
static void other_phase(InstanceCore *k, const void *arg) { (void)arg; k->s.phase[0][2] += 0.5; }
static void other_second(InstanceCore *k, const void *arg) { (void)arg; k->s.second[1][1] += 0.01; }
static void stray_rows(InstanceCore *k, const void *arg) { (void)arg; k->s.rows = 3; k->s.time[1] = 1.0; k->s.time[2] = 2.0; }

static void test_model_state(void)
{
    fmi2Component c = instantiate();
    fmi2ValueReference vr_kind = find_vr("kind"), vr_file = find_vr("table_file");
    fmi2Integer two = 2;
    fmi2String file = table_csv;
    const int zero = 0, huge = 5000, negative = -1, one = 1;
    Blob b;
    write_table();
    if (fmi2SetInteger(c, &vr_kind, 1, &two) != fmi2OK || fmi2SetString(c, &vr_file, 1, &file) != fmi2OK ||
        fmi2EnterInitializationMode(c) != fmi2OK || fmi2ExitInitializationMode(c) != fmi2OK) {
        fprintf(stderr, "the table target did not initialize:\n%s", log_text);
        exit(2);
    }
    b = running_blob(c, 3);
    fmi2FreeInstance(c);
    expect_refused(b, tampered(b, set_rows, &zero), "rows = 0 in a table", "rows");
    expect_refused(b, tampered(b, set_rows, &one), "rows = 1 in a table", "rows");
    expect_refused(b, tampered(b, set_rows, &huge), "rows = 5000", "rows");
    expect_refused(b, tampered(b, set_rows, &negative), "rows = -1", "rows");
    expect_refused(b, tampered(b, flat_time, NULL), "a table whose time does not increase", "time");
    expect_refused(b, tampered(b, other_second, NULL), "a spline unlike the table's rows", "restored state: second (");
    free(b.bytes);
    c = initialized();
    b = running_blob(c, 3);
    fmi2FreeInstance(c);
    expect_refused(b, tampered(b, nan_freq, NULL), "a NaN frequency", "freq");
    expect_refused(b, tampered(b, stray_rows, NULL), "table rows in a multi-sine", "restored state: rows =");
    expect_forgery_refused(b, forged(b, ST_STEP_COMPLETE, NULL), "a forged initialized state (no sines)", "restored state: freq (");
    expect_refused(b, tampered(b, other_phase, NULL), "a phase unlike the seed's", "restored state: phase (");
    free(b.bytes);
    remove(table_csv);
}
#elif defined(MODEL_FOLDER_human_hand)
static void set_next(InstanceCore *k, const void *arg) { k->s.next = *(const uint64_t *)arg; }
static void set_delay(InstanceCore *k, const void *arg) { k->s.delay_samples = *(const int *)arg; }
static void nan_seen(InstanceCore *k, const void *arg) { (void)arg; k->s.seen[77].td[1] = NAN; }
static void bad_decay(InstanceCore *k, const void *arg) { (void)arg; k->s.decay = 2.0; }
static void zero_rng(InstanceCore *k, const void *arg) { (void)arg; memset(k->s.rng.s, 0, sizeof k->s.rng.s); }
static void other_decay(InstanceCore *k, const void *arg) { (void)arg; k->s.decay *= 0.5; }
static void other_tremor(InstanceCore *k, const void *arg) { (void)arg; k->s.tremor_phase[1] += 0.1; }
static void live_rng(InstanceCore *k, const InstanceCore *run) { k->s.rng = run->s.rng; }

static void test_model_state(void)
{
    fmi2Component c = initialized();
    Blob b = running_blob(c, 3);
    const uint64_t far = 1ull << 63;
    const int beyond = DELAY_CAPACITY, other = 3, negative = -1;
    fmi2FreeInstance(c);
    expect_refused(b, tampered(b, set_next, &far), "next = 2^63", "next");
    expect_refused(b, tampered(b, set_delay, &beyond), "delay_samples = the buffer size", "delay_samples");
    expect_refused(b, tampered(b, set_delay, &negative), "delay_samples = -1", "delay_samples");
    expect_refused(b, tampered(b, set_delay, &other), "delay_samples unlike visual_delay", "delay_samples");
    expect_refused(b, tampered(b, nan_seen, NULL), "a NaN seen sample", "seen.td");
    expect_refused(b, tampered(b, bad_decay, NULL), "decay = 2", "decay");
    expect_refused(b, tampered(b, zero_rng, NULL), "an all-zero generator", "rng");
    expect_refused(b, tampered(b, other_decay, NULL), "decay unlike exp(-K_a solver_step)", "restored state: decay =");
    expect_refused(b, tampered(b, other_tremor, NULL), "a tremor phase unlike the seed's", "restored state: tremor_phase (");
    expect_forgery_refused(b, forged(b, ST_STEP_COMPLETE, NULL), "a forged initialized state", "restored state: rng is all zero");
    expect_forgery_refused(b, forged(b, ST_STEP_COMPLETE, live_rng), "a forged initialized state with a live generator",
                           "restored state: delay_samples =");
    free(b.bytes);
}
#elif defined(MODEL_FOLDER_exo_arm) && defined(DIM_arms) /* exo_dual: two chains, pen and board */
static void heavy_link(InstanceCore *k, const void *arg) { (void)arg; k->s.arms.left.mass[0] *= 2.0; }
static void negative_inertia(InstanceCore *k, const void *arg) { (void)arg; k->s.arms.right.Io[1][0] = -1.0; }
static void moved_board(InstanceCore *k, const void *arg) { (void)arg; k->s.arms.board_p[2] += 0.01; }
static void nan_x(InstanceCore *k, const void *arg) { (void)arg; k->s.x[IX_QD] = NAN; }
static void nan_board_noise(InstanceCore *k, const void *arg) { (void)arg; k->s.board_noise[2] = NAN; }
static void live_rng(InstanceCore *k, const InstanceCore *run) { k->s.rng = run->s.rng; }

static void test_model_state(void)
{
    fmi2Component c = initialized();
    Blob b = running_blob(c, 3);
    fmi2FreeInstance(c);
    expect_refused(b, tampered(b, heavy_link, NULL), "a left chain mass unlike the link's", "arms");
    expect_refused(b, tampered(b, negative_inertia, NULL), "a negative right chain inertia", "arms");
    expect_refused(b, tampered(b, moved_board, NULL), "a board frame unlike the parameters", "arms");
    expect_refused(b, tampered(b, nan_x, NULL), "a NaN joint velocity", "x");
    expect_refused(b, tampered(b, nan_board_noise, NULL), "a NaN board-sensor noise sample", "board_noise");
    expect_forgery_refused(b, forged(b, ST_STEP_COMPLETE, NULL), "a forged initialized state", "restored state: rng is all zero");
    expect_forgery_refused(b, forged(b, ST_STEP_COMPLETE, live_rng), "a forged initialized state with a live generator",
                           "restored state: arms.left.");
    free(b.bytes);
}
#elif defined(MODEL_FOLDER_exo_arm)
static void heavy_link(InstanceCore *k, const void *arg) { (void)arg; k->s.chain.mass[0] *= 2.0; }
static void negative_inertia(InstanceCore *k, const void *arg) { (void)arg; k->s.chain.Io[1][0] = -1.0; }
static void nan_x(InstanceCore *k, const void *arg) { (void)arg; k->s.x[IX_QD] = NAN; }
static void live_rng(InstanceCore *k, const InstanceCore *run) { k->s.rng = run->s.rng; }

static void test_model_state(void)
{
    fmi2Component c = initialized();
    Blob b = running_blob(c, 3);
    fmi2FreeInstance(c);
    expect_refused(b, tampered(b, heavy_link, NULL), "a chain mass unlike the link's", "chain");
    expect_refused(b, tampered(b, negative_inertia, NULL), "a negative chain inertia", "chain");
    expect_refused(b, tampered(b, nan_x, NULL), "a NaN joint velocity", "x");
    expect_forgery_refused(b, forged(b, ST_STEP_COMPLETE, NULL), "a forged initialized state", "restored state: rng is all zero");
    expect_forgery_refused(b, forged(b, ST_STEP_COMPLETE, live_rng), "a forged initialized state with a live generator",
                           "restored state: chain.");
    free(b.bytes);
}
#elif defined(MODEL_FOLDER_blf_controller) && defined(DIM_l) /* blf_dual */
static void bad_reason(InstanceCore *k, const void *arg) { (void)arg; k->s.safe = 7; }
static void nan_c_hat(InstanceCore *k, const void *arg) { (void)arg; k->s.law.c_hat[2] = NAN; }
static void inf_theta_prev(InstanceCore *k, const void *arg) { (void)arg; k->s.law.theta_prev[1] = INFINITY; }
static void other_eps(InstanceCore *k, const void *arg) { (void)arg; k->s.p.eps *= 2.0; }

static void test_model_state(void)
{
    fmi2Component c = initialized();
    Blob b = running_blob(c, 3);
    fmi2FreeInstance(c);
    expect_refused(b, tampered(b, bad_reason, NULL), "a safe-mode reason that is none", "safe");
    expect_refused(b, tampered(b, nan_c_hat, NULL), "a NaN c_hat", "law.c_hat");
    expect_refused(b, tampered(b, inf_theta_prev, NULL), "an infinite vartheta_1", "law.theta_prev");
    expect_refused(b, tampered(b, other_eps, NULL), "the law's epsilon unlike the parameter's", "restored state: p.eps =");
    expect_forgery_refused(b, forged(b, ST_STEP_COMPLETE, NULL), "a forged initialized state", "restored state: p.K1 (");
    free(b.bytes);
}
#elif defined(MODEL_FOLDER_blf_controller)
static void zero_kd(InstanceCore *k, const void *arg) { (void)arg; k->s.k_d = 0.0; }
static void nan_theta(InstanceCore *k, const void *arg) { (void)arg; k->s.theta[3] = NAN; }
static void inf_c_hat(InstanceCore *k, const void *arg) { (void)arg; k->s.c_hat[0] = INFINITY; }

static void test_model_state(void)
{
    fmi2Component c = initialized();
    Blob b = running_blob(c, 3);
    fmi2FreeInstance(c);
    expect_refused(b, tampered(b, zero_kd, NULL), "k_d = 0", "k_d");
    expect_refused(b, tampered(b, nan_theta, NULL), "a NaN estimate", "theta");
    expect_refused(b, tampered(b, inf_c_hat, NULL), "an infinite c_hat", "c_hat");
    expect_forgery_refused(b, forged(b, ST_STEP_COMPLETE, NULL), "a forged initialized state", "restored state: k_d =");
    free(b.bytes);
}
#elif defined(MODEL_FOLDER_intention_estimator)
static void zero_K(InstanceCore *k, const void *arg) { (void)arg; k->s.K[0] = 0.0; }
static void nan_Xi(InstanceCore *k, const void *arg) { (void)arg; k->s.Xi[1] = NAN; }
static void other_B(InstanceCore *k, const void *arg) { (void)arg; k->s.B[1] += 1.0; }
static void some_Xi(InstanceCore *k, const void *arg) { (void)arg; k->s.Xi[0] = 0.5; }

static void test_model_state(void)
{
    fmi2Component c = instantiate();
    fmi2ValueReference vr_mode = find_vr("mode");
    fmi2Integer adaptive = MODE_ADAPTIVE_IMPEDANCE;
    Blob b;
    if (fmi2SetInteger(c, &vr_mode, 1, &adaptive) != fmi2OK || fmi2EnterInitializationMode(c) != fmi2OK ||
        fmi2ExitInitializationMode(c) != fmi2OK)
        exit(2);
    b = running_blob(c, 3);
    fmi2FreeInstance(c);
    expect_refused(b, tampered(b, zero_K, NULL), "K^ = 0 in adaptive_impedance", "K");
    expect_refused(b, tampered(b, nan_Xi, NULL), "a NaN Xi^", "Xi");
    free(b.bytes);
    c = initialized(); /* goal integration: K^, B^ and Xi^ stay what initialization set */
    b = running_blob(c, 3);
    fmi2FreeInstance(c);
    expect_refused(b, tampered(b, other_B, NULL), "B^ unlike B_e in goal integration", "restored state: B (");
    expect_refused(b, tampered(b, some_Xi, NULL), "Xi^ other than 0 in goal integration", "restored state: Xi (");
    expect_forgery_refused(b, forged(b, ST_STEP_COMPLETE, NULL), "a forged initialized state", "restored state: K (");
    free(b.bytes);
}
#else
static void test_model_state(void) {}
#endif
#endif /* MODEL_FMU_STATE */

static fmi2Component started_at(double t0, fmi2Status *st);

/* Bounded work: a doStep of more than FMU_MAX_SUBSTEPS internal steps, an internal
 * step below FMU_MIN_INTERNAL_STEP. */
static void test_limits(void)
{
    const double huge[] = {1e7, 1e300, DBL_MAX};
    const VariableInfo *step = &MODEL_VARIABLES[MODEL_INTERNAL_STEP_VR];
    fmi2ValueReference vr = MODEL_INTERNAL_STEP_VR;
    fmi2Real h;
    size_t k;
    for (k = 0; k < sizeof huge / sizeof huge[0]; k++) {
        fmi2Component c = initialized();
        check(fmi2DoStep(c, 0.0, huge[k], fmi2True) == fmi2Error && logged("at most 1000000") && outputs_finite(c),
              "a step of %g s is refused (more than %d internal steps)", huge[k], FMU_MAX_SUBSTEPS);
        fmi2FreeInstance(c);
    }
    {
        fmi2Component c = initialized();
        fmi2GetReal(c, &vr, 1, &h);
        check(fmi2DoStep(c, 0.0, (FMU_MAX_SUBSTEPS + 10.0) * h, fmi2True) == fmi2Error && logged("split the step"),
              "a step of FMU_MAX_SUBSTEPS + 10 internal steps is refused");
        fmi2FreeInstance(c);
    }
    {
        /* found by the fuzzer: at t = -1e300 a step of 1000 s returned fmi2OK and moved nothing.
           Such start times are refused now; at 2^42 s a time step of 1 ms still ticks, one of
           3e-6 of it does not */
        fmi2Status st;
        fmi2Component c = started_at(-1e300, &st);
        check(st == fmi2Error && logged("the start time -1e+300 is too large"),
              "a start time at which the clock cannot tick is refused");
        fmi2FreeInstance(c);
        c = started_at(4398046511104.0, &st);
        fmi2GetReal(c, &vr, 1, &h);
        check(st == fmi2OK && fmi2DoStep(c, 4398046511104.0, 3e-6 * h, fmi2True) == fmi2Error &&
                  logged("does not advance"),
              "a step that does not advance the time in double precision is refused");
        fmi2FreeInstance(c);
    }
#if MODEL_FMU_STATE
    {
        /* found by the fuzzer: steps from a restored count near 2^53 went past it, and the FMU then
           refused its own state */
        fmi2Component c = initialized();
        Blob b = running_blob(c, 1);
        const uint64_t near = (1ull << 53) - 8;
        Blob t = tampered(b, set_ticks, &near);
        fmi2FMUstate st = NULL;
        fmi2GetReal(c, &vr, 1, &h);
        check(fmi2DeSerializeFMUstate(c, t.bytes, t.size, &st) == fmi2OK && fmi2SetFMUstate(c, st) == fmi2OK,
              "a state 8 internal steps short of 2^53 is taken");
        check(fmi2DoStep(c, 0.0 + (double)near * h, 20.0 * h, fmi2True) == fmi2Error && logged("passes 2^53"),
              "a step past 2^53 internal steps is refused");
        fmi2FreeFMUstate(c, &st);
        fmi2FreeInstance(c);
        free(b.bytes);
        free(t.bytes);
    }
#endif
    if (step->type == VT_REAL && step->min < FMU_MIN_INTERNAL_STEP) {
        const double small[] = {1e-12, 0.5 * FMU_MIN_INTERNAL_STEP};
        for (k = 0; k < 2; k++) {
            fmi2Component c = instantiate();
            fmi2Status st = fmi2SetReal(c, &vr, 1, &small[k]);
            if (st == fmi2OK) st = fmi2EnterInitializationMode(c);
            if (st == fmi2OK) st = fmi2ExitInitializationMode(c);
            check(st == fmi2Error && logged(step->name) && logged("at least 1e-06"),
                  "%s = %g is refused at initialization, naming it and the limit", step->name, small[k]);
            fmi2FreeInstance(c);
        }
    }
}

/* fmi2OK only with finite outputs: at extreme start times and with huge inputs, a call
 * either returns OK with finite outputs, or Discard / Error naming an output. */
static fmi2Component started_at(double t0, fmi2Status *st)
{
    fmi2Component c = instantiate();
    *st = fmi2SetupExperiment(c, fmi2False, 0.0, t0, fmi2False, 0.0);
    if (*st == fmi2OK) *st = fmi2EnterInitializationMode(c);
    if (*st == fmi2OK) *st = fmi2ExitInitializationMode(c);
    return c;
}

static void test_finite_outputs(void)
{
    const double starts[] = {-1.0, -1e6, 1e12, 1e307, -1e307};
    const double big[] = {1e300, -1e300, 1e150, 1e308};
    fmi2ValueReference vr;
    size_t k, j;
    for (k = 0; k < sizeof starts / sizeof starts[0]; k++) {
        fmi2Status st;
        fmi2Component c = started_at(starts[k], &st);
        int n, ok = st == fmi2OK;
        for (n = 0; n < 20 && st == fmi2OK; n++) st = fmi2DoStep(c, starts[k] + n * 1e-3, 1e-3, fmi2True);
        check(st == fmi2OK ? outputs_finite(c) : log_text[0] != '\0',
              "started at t = %g: OK with finite outputs, or refused with a message", starts[k]);
        if (starts[k] == -1.0) check(ok && st == fmi2OK, "a run from t = -1 s steps");
        fmi2FreeInstance(c);
    }
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
        const VariableInfo *vi = &MODEL_VARIABLES[vr];
        if (vi->type != VT_REAL || vi->causality != CAUS_INPUT) continue;
        for (j = 0; j < sizeof big / sizeof big[0]; j++) {
            fmi2Component c = initialized();
            fmi2Status st = fmi2SetReal(c, &vr, 1, &big[j]), got = fmi2OK;
            fmi2ValueReference out;
            int all_finite = 1, n;
            for (n = 0; n < 5 && st == fmi2OK; n++) st = fmi2DoStep(c, n * 1e-3, 1e-3, fmi2True);
            for (out = 0; out < MODEL_NUM_SCALARS; out++) {
                fmi2Real x;
                if (MODEL_VARIABLES[out].type != VT_REAL || MODEL_VARIABLES[out].causality != CAUS_OUTPUT) continue;
                got = fmu_worst(got, fmi2GetReal(c, &out, 1, &x));
                all_finite = all_finite && isfinite(x);
            }
            check(st == fmi2OK ? got > fmi2Warning || all_finite : logged("finite"),
                  "input %s = %g: OK with finite outputs, or Discard/Error naming what is not finite", vi->name,
                  big[j]);
            check(all_finite || got > fmi2Warning, "input %s = %g: no non-finite output is read with fmi2OK",
                  vi->name, big[j]);
#if MODEL_FMU_STATE
            {
                /* found by the fuzzer: human_hand kept a NaN command after the discarded step, and
                   then refused its own state */
                fmi2FMUstate own = NULL, back = NULL;
                size_t size = 0;
                fmi2Byte *bytes = NULL;
                int taken = fmi2GetFMUstate(c, &own) == fmi2OK && fmi2SerializedFMUstateSize(c, own, &size) == fmi2OK &&
                            (bytes = (fmi2Byte *)malloc(size)) != NULL &&
                            fmi2SerializeFMUstate(c, own, bytes, size) == fmi2OK &&
                            fmi2DeSerializeFMUstate(c, bytes, size, &back) == fmi2OK && fmi2SetFMUstate(c, back) == fmi2OK;
                check(taken, "input %s = %g: the FMU takes its own state back after the step", vi->name, big[j]);
                free(bytes);
                fmi2FreeFMUstate(c, &own);
                fmi2FreeFMUstate(c, &back);
            }
#endif
            fmi2FreeInstance(c);
        }
    }
#if defined(MODEL_FOLDER_target)
    {
        fmi2Status st;
        fmi2Component c = started_at(-5.0, &st);
        fmi2ValueReference vt = find_vr("t[1]");
        fmi2Real x = NAN;
        check(st == fmi2OK && fmi2DoStep(c, -5.0, 1e-3, fmi2True) == fmi2OK && fmi2GetReal(c, &vt, 1, &x) == fmi2OK &&
                  isfinite(x),
              "target from t = -5 with fade_in = 0: OK and finite (no division by fade_in)");
        fmi2FreeInstance(c);
    }
#elif defined(MODEL_FOLDER_human_hand)
    {
        /* the tremor term was sin(inf) = NaN even at zero amplitude; such start times are refused
           now, as are all at which the clock cannot tick, and the term is skipped at zero amplitude */
        fmi2Status st;
        fmi2Component c = started_at(1e307, &st);
        check(st == fmi2Error && logged("the start time 1e+307 is too large"),
              "human_hand from t = 1e307: refused at initialization, naming the start time");
        fmi2FreeInstance(c);
        c = started_at(1e12, &st);
        {
            fmi2ValueReference vu = find_vr("u[1]");
            fmi2Real x = NAN;
            check(st == fmi2OK && fmi2DoStep(c, 1e12, 1e-3, fmi2True) <= fmi2Warning &&
                      fmi2GetReal(c, &vu, 1, &x) == fmi2OK && isfinite(x),
                  "human_hand from t = 1e12 without tremor: OK and u finite");
        }
        fmi2FreeInstance(c);
    }
#elif defined(MODEL_FOLDER_blf_controller) && defined(DIM_l)
    {
        fmi2Component c = initialized();
        fmi2ValueReference vx = find_vr("x_ref[1]"), vs = find_vr("safe_mode");
        fmi2Real big1 = 1e300, safe = 0.0;
        fmi2SetReal(c, &vx, 1, &big1);
        check(fmi2DoStep(c, 0.0, 1e-3, fmi2True) <= fmi2Warning && fmi2GetReal(c, &vs, 1, &safe) == fmi2OK &&
                  safe > 0.0 && outputs_finite(c),
              "blf_dual with x_ref[1] = 1e300: the law stops in its safe mode, outputs finite");
        fmi2FreeInstance(c);
    }
#elif defined(MODEL_FOLDER_blf_controller)
    {
        fmi2Component c = initialized();
        fmi2ValueReference vx = find_vr("x_ref[1]");
        fmi2Real big1 = 1e300;
        fmi2SetReal(c, &vx, 1, &big1);
        check(fmi2DoStep(c, 0.0, 1e-3, fmi2True) == fmi2Discard && logged("is not finite") && outputs_finite(c),
              "blf_controller with x_ref[1] = 1e300: the step is discarded, naming the output, outputs finite");
        fmi2FreeInstance(c);
    }
#endif
}

/* Set NAME=VALUE; returns the status of the setter. */
static fmi2Status set_named(fmi2Component c, const char *assignment, size_t len)
{
    char name[256];
    const char *eq = memchr(assignment, '=', len);
    fmi2ValueReference vr;
    double value;
    if (!eq || (size_t)(eq - assignment) >= sizeof name) {
        fprintf(stderr, "bad argument %.*s\n", (int)len, assignment);
        exit(2);
    }
    memcpy(name, assignment, (size_t)(eq - assignment));
    name[eq - assignment] = '\0';
    vr = find_vr(name);
    if (MODEL_VARIABLES[vr].type == VT_STRING) {
        char text[1024];
        fmi2String str = text;
        snprintf(text, sizeof text, "%.*s", (int)(len - (size_t)(eq + 1 - assignment)), eq + 1);
        return fmi2SetString(c, &vr, 1, &str);
    }
    value = strtod(eq + 1, NULL);
    if (MODEL_VARIABLES[vr].type == VT_REAL) return fmi2SetReal(c, &vr, 1, &value);
    {
        fmi2Integer i = (fmi2Integer)value;
        return fmi2SetInteger(c, &vr, 1, &i);
    }
}

/* NAME=VALUE[,NAME=VALUE...][@EXPECTED]: a bad parameter set is refused, at the
 * setter or at initialization, with a message naming EXPECTED (default: the
 * first NAME). */
static void test_bad_parameter(const char *arg)
{
    char expect[256];
    const char *at = strchr(arg, '@'), *end = at ? at : arg + strlen(arg), *p = arg;
    fmi2Component c = instantiate();
    fmi2Status st = fmi2OK;
    if (at) snprintf(expect, sizeof expect, "%s", at + 1);
    else snprintf(expect, sizeof expect, "%.*s", (int)strcspn(arg, "="), arg);
    while (p < end && st == fmi2OK) {
        const char *comma = memchr(p, ',', (size_t)(end - p));
        size_t len = comma ? (size_t)(comma - p) : (size_t)(end - p);
        st = set_named(c, p, len);
        p += len + 1;
    }
    if (st == fmi2OK) {
        st = fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0);
        if (st == fmi2OK) st = fmi2EnterInitializationMode(c);
        if (st == fmi2OK) st = fmi2ExitInitializationMode(c);
    }
    check(st == fmi2Error && logged(expect), "bad parameter %s is refused, naming %s", arg, expect);
    check(fmi2DoStep(c, 0.0, 1e-3, fmi2True) == fmi2Error, "no step after the refused parameter %s", arg);
    fmi2FreeInstance(c);
}

int main(int argc, char **argv)
{
    int k;
    test_instantiate_rejects_bad_callbacks();
    test_null_instance();
    test_illegal_sequences();
    test_value_references();
    test_causality();
    test_fixed_parameter_after_init();
    test_parameter_bounds();
    test_non_finite_inputs();
    test_step_sizes();
    test_states();
#if MODEL_FMU_STATE
    test_tampered_states();
    test_forged_initialized_state();
    test_model_state();
#endif
    test_limits();
    test_finite_outputs();
    for (k = 1; k < argc; k++) test_bad_parameter(argv[k]);
    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
