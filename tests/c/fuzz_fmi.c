/* libFuzzer harness: random FMI 2.0 call sequences on one FMU, compiled with its own
 * sources under AddressSanitizer and UndefinedBehaviorSanitizer (`make fuzz`,
 * `make fuzz-smoke`; one binary per variant, build/fuzz/<variant>_fuzz).
 *
 * The input is a program: each operation is one byte (the FMI call) followed by the
 * bytes its arguments take (which instance, which variable, which value from a pool
 * of telling values: bounds and just past them, 0, 1e-200, 1e300, NaN, inf, the start
 * value, raw bits...). Two instances and three FMU states; serialized states are
 * mutated field by field (the glue's fields, a variable, a word of the ModelState, a
 * byte, the header) and fed to fmi2DeSerializeFMUstate and fmi2SetFMUstate.
 *
 * Besides the sanitizers' findings, the harness aborts (a finding) when
 *   - a call returns fmi2OK or fmi2Warning and a Real output then reads non-finite;
 *   - a call returns fmi2Error or fmi2Discard without a message to the logger;
 *   - a state the FMU itself made is refused by fmi2SetFMUstate or, serialized, by
 *     fmi2DeSerializeFMUstate;
 *   - a step of more than FMU_MAX_SUBSTEPS internal steps is taken;
 * and libFuzzer's -timeout catches a call that does not return.
 *
 * tests/fuzz/corpus/<variant>/ holds the reproducer of every finding (repro-*, named
 * after what it found) and a few long programs as seeds (seed-*); `make fuzz-smoke`
 * (part of `make test`) replays them all, then fuzzes briefly. Findings so far:
 *   repro-ticks-past-2p53: steps from a restored count near 2^53 went past it, and the
 *     FMU then refused its own state (fmi2DoStep now refuses such a step);
 *   repro-step-lost-at-t-1e300-*: at t = -1e300 a step of 1000 s returned fmi2OK and
 *     moved nothing (such start times are refused; a step that does not advance the
 *     time is refused);
 *   repro-nonfinite-command-kept-*: human_hand kept a NaN motor command after a step
 *     that was discarded for its non-finite output, and refused its own state (its
 *     sub-step now discards and leaves the state as it was). */
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#define MODEL_VARS_DEFINE_TABLES
#include "fmi2Functions.h"
#include "model_vars.h"
#include "fmu_glue.h"
#include "fuzz_input.h"

#define MAX_OPS 64
#define N_INST 2
#define N_STATES 3

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* ------------------------------------------------------------------ input */
static double raw_double(Input *in)
{
    uint64_t bits = raw64(in);
    double x;
    memcpy(&x, &bits, sizeof x);
    return x;
}

/* ------------------------------------------------------------------ environment */
static int messages; /* logged since the last reset of the counter */
static char last_message[1024];

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    va_list ap;
    (void)env;
    (void)status;
    if (!name || !category || !message) abort();
    va_start(ap, message);
    vsnprintf(last_message, sizeof last_message, message, ap); /* the message is a format string */
    va_end(ap);
    messages++;
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

/* FUZZ_FMI_STATS=1 in the environment: how often each call returned OK, and how often
 * a mutated state was taken, printed at exit (to see what the fuzzer reaches) */
static unsigned long calls_ok[24], calls_all[24], mutated_taken, mutated_tried, steps_after_taken;
static int taken_pending[2];

static void print_stats(void)
{
    int k;
    fprintf(stderr, "fuzz_fmi stats: mutated states taken %lu of %lu, OK steps after one %lu\n", mutated_taken,
            mutated_tried, steps_after_taken);
    for (k = 0; k < 24; k++) fprintf(stderr, "  op %2d: %lu OK of %lu\n", k, calls_ok[k], calls_all[k]);
}
static const fmi2CallbackFunctions no_free = {logger, calloc, NULL, NULL, NULL};

static char dir[64], resource_uri[128];
enum { F_TABLE, F_BLANKS, F_BIG, F_LONG, F_NUL, F_FIFO, F_DIR, F_SHORT, F_DESC, N_FILES };
static char files[N_FILES][128];
static ModelVariables start_values;

static void write_file(int k, const char *name, const char *text, long repeat)
{
    FILE *f;
    long i;
    snprintf(files[k], sizeof files[k], "%s/%s", dir, name);
    f = fopen(files[k], "wb");
    if (!f) abort();
    for (i = 0; i < repeat; i++) fputs(text, f);
    fclose(f);
}

static void cleanup(void)
{
    int k;
    for (k = 0; k < N_FILES; k++)
        if (k != F_DIR && files[k][0]) remove(files[k]);
    {
        char table[160];
        snprintf(table, sizeof table, "%s/resources/target_table.csv", dir);
        remove(table);
        snprintf(table, sizeof table, "%s/resources", dir);
        rmdir(table);
    }
    rmdir(files[F_DIR]);
    rmdir(dir);
}

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    char res[160];
    FILE *f;
    (void)argc;
    (void)argv;
    snprintf(dir, sizeof dir, "/tmp/fmi_fuzz_XXXXXX");
    if (!mkdtemp(dir)) abort();
    snprintf(res, sizeof res, "%s/resources", dir);
    mkdir(res, 0700);
    snprintf(resource_uri, sizeof resource_uri, "file://%s", res);
    snprintf(res, sizeof res, "%s/resources/target_table.csv", dir);
    f = fopen(res, "w");
    if (!f) abort();
    fputs("time,x,y\n0,0.15,0.4\n0.5,0.16,0.41\n1,0.15,0.42\n2,0.14,0.4\n", f);
    fclose(f);
    write_file(F_TABLE, "table.csv", "0,0.15,0.4\n1e-3,0.15,0.4\n2e-3,0.16,0.41\n0.1,0.1,0.3\n", 1);
    write_file(F_BLANKS, "blanks.csv", "\n", 20000);
    write_file(F_BIG, "big.csv", "# a comment line that makes the file big, far past the limit\n", 40000);
    write_file(F_LONG, "long.csv", "0000000000", 100);
    write_file(F_NUL, "nul.csv", "", 1);
    f = fopen(files[F_NUL], "wb");
    if (f) {
        static const char nul[] = "0,0.1,0.2\n\0\0\0\n1,0.2,0.3\n";
        fwrite(nul, 1, sizeof nul, f);
        fclose(f);
    }
    snprintf(files[F_FIFO], sizeof files[F_FIFO], "%s/fifo", dir);
    mkfifo(files[F_FIFO], 0600);
    snprintf(files[F_DIR], sizeof files[F_DIR], "%s/subdir", dir);
    mkdir(files[F_DIR], 0700);
    write_file(F_SHORT, "short.csv", "0,0.1,0.2\n", 1);
    write_file(F_DESC, "desc.csv", "0,0.1,0.2\n1,0.1,0.2\n0.5,0.1,0.2\n", 1);
    model_set_start_values(&start_values);
    atexit(cleanup);
    if (getenv("FUZZ_FMI_STATS")) atexit(print_stats);
    return 0;
}

/* ------------------------------------------------------------------ values */
static double start_of(const VariableInfo *vi)
{
    const char *p = (const char *)&start_values + vi->offset;
    double x;
    int i;
    if (vi->type == VT_REAL) {
        memcpy(&x, p, sizeof x);
        return x;
    }
    memcpy(&i, p, sizeof i);
    return i;
}

static double real_value(Input *in, const VariableInfo *vi)
{
    double s = vi ? start_of(vi) : 1e-3, lo = vi ? vi->min : -INFINITY, hi = vi ? vi->max : INFINITY;
    switch (pick(in, 26)) {
    case 0: return 0.0;
    case 1: return -0.0;
    case 2: return 1.0;
    case 3: return -1.0;
    case 4: return 0.5;
    case 5: return lo;
    case 6: return hi;
    case 7: return nextafter(lo, -INFINITY);
    case 8: return nextafter(hi, INFINITY);
    case 9: return 1e-200;
    case 10: return 1e-12;
    case 11: return 1e-6;
    case 12: return 1e300;
    case 13: return -1e300;
    case 14: return DBL_MAX;
    case 15: return DBL_MIN;
    case 16: return 5e-324;
    case 17: return NAN;
    case 18: return INFINITY;
    case 19: return -INFINITY;
    case 20: return s;
    case 21: return s * (1.0 + ((double)byte(in) - 128.0) / 64.0);
    case 22: return raw_double(in);
    case 23: return (double)byte(in) - 128.0;
    case 24: return 1e7;
    default: return s + ((double)byte(in) - 128.0) * 1e-3;
    }
}

static int int_value(Input *in, const VariableInfo *vi)
{
    double lo = vi->min, hi = vi->max;
    switch (pick(in, 12)) {
    case 0: return 0;
    case 1: return 1;
    case 2: return -1;
    case 3: return 2;
    case 4: return isfinite(lo) && lo > INT_MIN ? (int)lo : INT_MIN;
    case 5: return isfinite(hi) && hi < INT_MAX ? (int)hi : INT_MAX;
    case 6: return isfinite(lo) && lo > INT_MIN ? (int)lo - 1 : 7;
    case 7: return isfinite(hi) && hi < INT_MAX ? (int)hi + 1 : 8;
    case 8: return INT_MAX;
    case 9: return INT_MIN;
    case 10: return (int)start_of(vi);
    default: return (int)byte(in) - 128;
    }
}

static const char *string_value(Input *in, char *buf, size_t size)
{
    static const char *const fixed[] = {"target_table.csv", "", "/dev/zero", "/dev/null", "/nonexistent/x.csv",
                                        "relative/../x.csv", "%s%n%x%%", "/proc/self/mem", "/dev/urandom"};
    unsigned k = pick(in, 9 + N_FILES + 3);
    if (k < 9) return fixed[k];
    if (k < 9 + N_FILES) return files[k - 9];
    if (k == 9 + N_FILES) {
        memset(buf, 'a', FMU_STRING_CAPACITY - 1);
        buf[FMU_STRING_CAPACITY - 1] = '\0';
        return buf;
    }
    if (k == 10 + N_FILES) {
        memset(buf, 'b', size - 1);
        buf[size - 1] = '\0';
        return buf; /* longer than a String holds: refused */
    }
    {
        size_t n = pick(in, 32), i;
        for (i = 0; i < n && i + 1 < size; i++) buf[i] = (char)(byte(in) | 1);
        buf[i] = '\0';
        return buf;
    }
}

/* ------------------------------------------------------------------ the run */
typedef struct {
    fmi2Component c[N_INST];
    fmi2FMUstate st[N_STATES];
    fmi2Byte *buf;
    size_t buf_size;
} World;

static void require(int ok, const char *what)
{
    if (ok) return;
    fprintf(stderr, "fuzz_fmi: invariant broken: %s\n  last message: %s\n", what, last_message);
    abort();
}

/* After status: an error is always explained. */
static void explained(fmi2Status status, int before, const char *fn)
{
    if (status == fmi2Error || status == fmi2Fatal || status == fmi2Discard) {
        if (messages == before) fprintf(stderr, "fuzz_fmi: %s returned %d without a message\n", fn, (int)status);
        require(messages > before, "an error or discard without a message");
    }
}

/* Every Real output, read after a call that returned OK: finite. */
static void outputs_finite(fmi2Component c, const char *after)
{
    fmi2ValueReference vr;
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
        fmi2Real x;
        fmi2Status st;
        if (MODEL_VARIABLES[vr].type != VT_REAL || MODEL_VARIABLES[vr].causality != CAUS_OUTPUT) continue;
        st = fmi2GetReal(c, &vr, 1, &x);
        if (st != fmi2OK || !isfinite(x))
            fprintf(stderr, "fuzz_fmi: after %s, %s reads %g with status %d\n", after, MODEL_VARIABLES[vr].name, x,
                    (int)st);
        require(st == fmi2OK && isfinite(x), "fmi2OK with a non-finite (or unreadable) output");
    }
}

/* A state the FMU made is taken back, as an FMU state and serialized. */
static void own_state_accepted(fmi2Component c, fmi2FMUstate st)
{
    size_t n = 0;
    fmi2Byte *bytes;
    fmi2FMUstate back = NULL;
    require(fmi2SerializedFMUstateSize(c, st, &n) == fmi2OK && n > 0, "the size of an own state");
    bytes = (fmi2Byte *)malloc(n);
    require(bytes != NULL, "memory");
    require(fmi2SerializeFMUstate(c, st, bytes, n) == fmi2OK, "serializing an own state");
    require(fmi2DeSerializeFMUstate(c, bytes, n, &back) == fmi2OK, "deserializing an own state was refused");
    require(fmi2SetFMUstate(c, st) == fmi2OK, "setting an own state was refused");
    fmi2FreeFMUstate(c, &back);
    free(bytes);
}

static double fmu_step_of(fmi2Component c)
{
    fmi2ValueReference vr = MODEL_INTERNAL_STEP_VR;
    fmi2Real h = 1e-3;
    int before = messages;
    if (fmi2GetReal(c, &vr, 1, &h) != fmi2OK || !(h > 0.0)) h = 1e-3;
    messages = before;
    return h;
}

static void mutate_buffer(World *w, Input *in)
{
    InstanceCore core;
    size_t at = w->buf_size - sizeof core;
    memcpy(&core, w->buf + at, sizeof core);
    switch (pick(in, 6)) {
    case 0: { /* a glue field */
        static const unsigned states[] = {1, 2, 4, 8, 16, 32, 64, 0, 3, 128};
        unsigned s;
        switch (pick(in, 6)) {
        case 0:
            s = pick(in, 2) ? states[pick(in, 10)] : (unsigned)raw64(in);
            memcpy(&core.state, &s, sizeof s);
            break;
        case 1: core.t_start = real_value(in, NULL); break;
        case 2: {
            static const uint64_t ticks[] = {0, 1, 2, 1ull << 53, (1ull << 53) + 1, 1ull << 63, UINT64_MAX};
            core.ticks = pick(in, 2) ? ticks[pick(in, 7)] : raw64(in);
            break;
        }
        case 3: core.offset = pick(in, 2) ? real_value(in, NULL) : core.h_internal * ((double)byte(in) - 128) / 64; break;
        case 4: core.h_internal = real_value(in, &MODEL_VARIABLES[MODEL_INTERNAL_STEP_VR]); break;
        default: core.outputs_dirty = (int)byte(in) - 1; break;
        }
        break;
    }
    case 1: { /* a variable */
        const VariableInfo *vi = &MODEL_VARIABLES[pick(in, 255) % MODEL_NUM_SCALARS];
        char *p = (char *)&core.v + vi->offset;
        if (vi->type == VT_REAL) {
            double x = real_value(in, vi);
            memcpy(p, &x, sizeof x);
        } else if (vi->type == VT_STRING) {
            char text[FMU_STRING_CAPACITY + 64];
            const char *s = string_value(in, text, sizeof text);
            if (pick(in, 4) == 0) memset(p, 'x', FMU_STRING_CAPACITY);
            else snprintf(p, FMU_STRING_CAPACITY, "%s", s);
        } else {
            int i = vi->type == VT_BOOLEAN && pick(in, 2) ? (int)pick(in, 3) : int_value(in, vi);
            memcpy(p, &i, sizeof i);
        }
        break;
    }
    case 2: case 3: { /* a word of the ModelState */
        size_t size = sizeof core.s, off = (((size_t)byte(in) << 8) | byte(in)) % size;
        char *p = (char *)&core.s;
        if (pick(in, 2)) {
            double x = real_value(in, NULL);
            off &= ~(size_t)7;
            if (off + sizeof x <= size) memcpy(p + off, &x, sizeof x);
        } else {
            int i = pick(in, 2) ? (int)raw64(in) : (int)byte(in) - 8;
            off &= ~(size_t)3;
            if (off + sizeof i <= size) memcpy(p + off, &i, sizeof i);
        }
        break;
    }
    case 4: { /* a byte anywhere in the core */
        size_t off = (((size_t)byte(in) << 16) | ((size_t)byte(in) << 8) | byte(in)) % sizeof core;
        ((unsigned char *)&core)[off] ^= (unsigned char)(byte(in) | 1);
        break;
    }
    default: /* the header */
        w->buf[pick(in, (unsigned)at)] ^= (fmi2Byte)(byte(in) | 1);
        break;
    }
    memcpy(w->buf + at, &core, sizeof core);
}

static void run(World *w, Input *in)
{
    int op;
    for (op = 0; op < MAX_OPS && in->n > 0; op++) {
        unsigned code = byte(in) % 24, slot = pick(in, N_INST);
        fmi2Component c = w->c[slot];
        fmi2Status st = fmi2OK;
        int before = messages;
        const char *fn = "?";
        if (!c && code != 0) code = 0;
        switch (code) {
        case 0: /* instantiate */
            if (c) break;
            switch (pick(in, 8)) {
            case 0: w->c[slot] = fmi2Instantiate("fuzz", fmi2CoSimulation, "{bad}", NULL, &callbacks, 0, 0); break;
            case 1: w->c[slot] = fmi2Instantiate("fuzz", fmi2CoSimulation, MODEL_GUID, NULL, &no_free, 0, 0); break;
            case 2: w->c[slot] = fmi2Instantiate("fuzz", fmi2CoSimulation, MODEL_GUID, NULL, &callbacks, 0, 1); break;
            case 3: w->c[slot] = fmi2Instantiate("", fmi2CoSimulation, MODEL_GUID, NULL, &callbacks, 0, 0); break;
            default:
                w->c[slot] = fmi2Instantiate(slot ? "fuzz-b" : "fuzz-a", fmi2CoSimulation, MODEL_GUID, resource_uri,
                                             &callbacks, 0, (fmi2Boolean)pick(in, 2));
                if (w->c[slot] && pick(in, 2)) { /* and straight to a run, with the start values */
                    fn = "fmi2EnterInitializationMode";
                    st = fmi2EnterInitializationMode(w->c[slot]);
                    explained(st, before, fn);
                    fn = "fmi2ExitInitializationMode";
                    if (st == fmi2OK) st = fmi2ExitInitializationMode(w->c[slot]);
                    if (st <= fmi2Warning) outputs_finite(w->c[slot], fn);
                    explained(st, before, fn);
                }
            }
            continue;
        case 1:
            fmi2FreeInstance(c);
            w->c[slot] = NULL;
            continue;
        case 2:
            fn = "fmi2SetupExperiment";
            st = fmi2SetupExperiment(c, (fmi2Boolean)pick(in, 2), 1e-6, pick(in, 3) ? 0.0 : real_value(in, NULL),
                                     (fmi2Boolean)pick(in, 2), real_value(in, NULL));
            break;
        case 3:
            fn = "fmi2EnterInitializationMode";
            st = fmi2EnterInitializationMode(c);
            break;
        case 4:
            fn = "fmi2ExitInitializationMode";
            st = fmi2ExitInitializationMode(c);
            if (st <= fmi2Warning) outputs_finite(c, fn);
            break;
        case 5: case 6: { /* set Real, Integer or Boolean, one to three at once */
            fmi2ValueReference vr[3];
            fmi2Real x[3];
            fmi2Integer i[3];
            fmi2Boolean b[3];
            size_t n = 1 + pick(in, 3), k;
            unsigned kind = pick(in, 3);
            for (k = 0; k < n; k++) {
                const VariableInfo *vi;
                vr[k] = pick(in, 16) == 0 ? MODEL_NUM_SCALARS + byte(in) : pick(in, 255) % MODEL_NUM_SCALARS;
                vi = vr[k] < MODEL_NUM_SCALARS ? &MODEL_VARIABLES[vr[k]] : NULL;
                if (vi && vi->type == VT_INTEGER) kind = 1;
                if (vi && vi->type == VT_BOOLEAN) kind = 2;
                if (vi && vi->type == VT_REAL) kind = 0;
                x[k] = real_value(in, vi);
                i[k] = vi && vi->type != VT_STRING ? int_value(in, vi) : (int)byte(in);
                b[k] = (fmi2Boolean)pick(in, 3);
            }
            fn = "fmi2SetXxx";
            st = kind == 0 ? fmi2SetReal(c, vr, n, x) : kind == 1 ? fmi2SetInteger(c, vr, n, i) : fmi2SetBoolean(c, vr, n, b);
            break;
        }
        case 7: { /* set a String */
            fmi2ValueReference vr = pick(in, 255) % MODEL_NUM_SCALARS;
            char text[FMU_STRING_CAPACITY + 64];
            fmi2String s = pick(in, 16) ? string_value(in, text, sizeof text) : NULL;
            fn = "fmi2SetString";
            st = fmi2SetString(c, &vr, 1, &s);
            break;
        }
        case 8: case 9: { /* get every Real output */
            fn = "fmi2GetReal";
            {
                fmi2ValueReference vr;
                for (vr = 0; vr < MODEL_NUM_SCALARS && st <= fmi2Warning; vr++) {
                    fmi2Real x;
                    if (MODEL_VARIABLES[vr].type != VT_REAL || MODEL_VARIABLES[vr].causality != CAUS_OUTPUT) continue;
                    st = fmi2GetReal(c, &vr, 1, &x);
                    if (st <= fmi2Warning) require(isfinite(x), "fmi2GetReal returned OK with a non-finite output");
                }
            }
            break;
        }
        case 10: case 11: case 12: { /* step */
            double h = fmu_step_of(c), t = 0.0, step;
            int b2 = messages;
            if (fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &t) != fmi2OK) t = 0.0;
            messages = b2;
            switch (pick(in, 12)) {
            case 0: t += pick(in, 2) ? 1e-9 : -h; break;
            case 1: t = real_value(in, NULL); break;
            default: break;
            }
            switch (pick(in, 10)) {
            case 0: step = h * (1 + pick(in, 40)); break;
            case 1: step = h * byte(in) / 256.0; break;
            case 2: step = 1e-13; break;
            case 3: step = h * (1.0 + 1e-7); break;
            case 4: step = real_value(in, NULL); break;
            case 5: step = (FMU_MAX_SUBSTEPS + 2.0) * h; break;
            default: step = h; break;
            }
            if (step > 64.0 * h && step <= (FMU_MAX_SUBSTEPS + 1.0) * h) step = h; /* bounded work per input */
            fn = "fmi2DoStep";
            st = fmi2DoStep(c, t, step, fmi2True);
            if (step > (FMU_MAX_SUBSTEPS + 1.0) * h) require(st > fmi2Warning, "a step past FMU_MAX_SUBSTEPS was taken");
            if (st <= fmi2Warning) outputs_finite(c, fn);
            if (st <= fmi2Warning && step > 2e-6 * h) { /* fmi2OK moved the time */
                double after = t;
                b2 = messages;
                fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &after);
                messages = b2;
                if (!(after > t)) fprintf(stderr, "fuzz_fmi: a step of %g s from t = %.17g ends at %.17g\n", step, t, after);
                require(after > t, "fmi2DoStep returned OK without moving the time");
            }
            if (st == fmi2OK && taken_pending[slot]) steps_after_taken++;
            break;
        }
        case 13:
            fn = "fmi2Terminate";
            st = fmi2Terminate(c);
            break;
        case 14:
            fn = "fmi2Reset";
            st = fmi2Reset(c);
            break;
        case 15: { /* get a state */
            unsigned k = pick(in, N_STATES);
            fn = "fmi2GetFMUstate";
            st = fmi2GetFMUstate(c, &w->st[k]);
            if (st == fmi2OK) own_state_accepted(c, w->st[k]);
            break;
        }
        case 16: { /* set a state, maybe another instance's */
            unsigned k = pick(in, N_STATES);
            fn = "fmi2SetFMUstate";
            st = fmi2SetFMUstate(c, w->st[k]);
            break;
        }
        case 17: { /* serialize a state into the buffer */
            unsigned k = pick(in, N_STATES);
            size_t n = 0;
            if (!w->st[k]) continue;
            fn = "fmi2SerializeFMUstate";
            st = fmi2SerializedFMUstateSize(c, w->st[k], &n);
            if (st == fmi2OK) {
                free(w->buf);
                w->buf = (fmi2Byte *)malloc(n);
                w->buf_size = n;
                st = fmi2SerializeFMUstate(c, w->st[k], w->buf, n);
            }
            break;
        }
        case 18: case 19: { /* mutate the buffer, deserialize it (or write it into a state) */
            unsigned k = pick(in, N_STATES), m, count = 1 + pick(in, 3);
            if (!w->buf || pick(in, 4) == 0) { /* a fresh one from this instance */
                fmi2FMUstate now = NULL;
                size_t n = 0;
                int b2 = messages;
                if (fmi2GetFMUstate(c, &now) == fmi2OK && fmi2SerializedFMUstateSize(c, now, &n) == fmi2OK) {
                    free(w->buf);
                    w->buf = (fmi2Byte *)malloc(n);
                    w->buf_size = n;
                    require(w->buf && fmi2SerializeFMUstate(c, now, w->buf, n) == fmi2OK, "serializing a state");
                }
                free(now);
                messages = b2;
            }
            if (!w->buf || w->buf_size < sizeof(InstanceCore) + 16) continue;
            for (m = 0; m < count; m++) mutate_buffer(w, in);
            if (pick(in, 4) == 0 && w->st[k]) {
                memcpy(w->st[k], w->buf, w->buf_size); /* the in-memory state is the serialized bytes */
                fn = "fmi2SetFMUstate";
                st = fmi2SetFMUstate(c, w->st[k]);
            } else {
                fn = "fmi2DeSerializeFMUstate";
                st = fmi2DeSerializeFMUstate(c, w->buf, pick(in, 16) ? w->buf_size : w->buf_size - 1, &w->st[k]);
            }
            mutated_tried++;
            if (st == fmi2OK) mutated_taken++;
            explained(st, before, fn);
            if (st == fmi2OK && pick(in, 2)) { /* restore what was taken and run on from it */
                unsigned n = pick(in, 5);
                before = messages;
                fn = "fmi2SetFMUstate";
                st = fmi2SetFMUstate(c, w->st[k]);
                if (st == fmi2OK) taken_pending[slot] = 1;
                while (st == fmi2OK && n-- > 0) {
                    double t = 0.0, h = fmu_step_of(c);
                    int b2 = messages;
                    explained(st, before, fn);
                    if (fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &t) != fmi2OK) t = 0.0;
                    messages = b2;
                    before = messages;
                    fn = "fmi2DoStep";
                    st = fmi2DoStep(c, t, h * (1 + pick(in, 4)), fmi2True);
                    if (st <= fmi2Warning) outputs_finite(c, fn);
                    if (st == fmi2OK) steps_after_taken++;
                }
            }
            break;
        }
        case 20: {
            unsigned k = pick(in, N_STATES);
            fn = "fmi2FreeFMUstate";
            st = fmi2FreeFMUstate(c, &w->st[k]);
            break;
        }
        case 21: { /* the other getters */
            fmi2ValueReference vr = pick(in, 255) % (MODEL_NUM_SCALARS + 2);
            fmi2Integer i;
            fmi2Boolean b;
            fmi2String s;
            fmi2Real x;
            fmi2Status status;
            switch (pick(in, 7)) {
            case 0: fn = "fmi2GetInteger"; st = fmi2GetInteger(c, &vr, 1, &i); break;
            case 1: fn = "fmi2GetBoolean"; st = fmi2GetBoolean(c, &vr, 1, &b); break;
            case 2:
                fn = "fmi2GetString";
                st = fmi2GetString(c, &vr, 1, &s);
                if (st <= fmi2Warning) require(memchr(s, '\0', FMU_STRING_CAPACITY) != NULL, "an unterminated string");
                break;
            case 3: fn = "fmi2GetReal"; st = fmi2GetReal(c, &vr, 1, &x); break;
            case 4: fmi2GetStatus(c, fmi2DoStepStatus, &status); continue; /* Discard: nothing pending */
            case 5: fmi2GetRealStatus(c, (fmi2StatusKind)pick(in, 4), &x); continue;
            default: fmi2GetBooleanStatus(c, (fmi2StatusKind)pick(in, 4), &b); continue;
            }
            break;
        }
        case 22: { /* debug logging */
            const char *cats[] = {"logEvents", "logCalls", "logStatusError", "noSuchCategory"};
            size_t n = pick(in, 5);
            fn = "fmi2SetDebugLogging";
            st = fmi2SetDebugLogging(c, (fmi2Boolean)pick(in, 2), n > 4 ? 4 : n, cats);
            break;
        }
        default: { /* what is not provided */
            fmi2ValueReference vr = 0;
            fmi2Integer order = 1;
            fmi2Real x = 0.0, y = 0.0;
            switch (pick(in, 3)) {
            case 0: fn = "fmi2CancelStep"; st = fmi2CancelStep(c); break;
            case 1: fn = "fmi2SetRealInputDerivatives"; st = fmi2SetRealInputDerivatives(c, &vr, 1, &order, &x); break;
            default: fn = "fmi2GetDirectionalDerivative"; st = fmi2GetDirectionalDerivative(c, &vr, 1, &vr, 1, &x, &y);
            }
            break;
        }
        }
        explained(st, before, fn);
        calls_all[code]++;
        if (st == fmi2OK) calls_ok[code]++;
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    World w;
    Input in;
    int k;
    memset(&w, 0, sizeof w);
    in.p = data;
    in.n = size;
    messages = 0;
    taken_pending[0] = taken_pending[1] = 0;
    run(&w, &in);
    for (k = 0; k < N_STATES; k++) free(w.st[k]); /* allocated with the callbacks' calloc */
    for (k = 0; k < N_INST; k++) fmi2FreeInstance(w.c[k]);
    free(w.buf);
    return 0;
}
