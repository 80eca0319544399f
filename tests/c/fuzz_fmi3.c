/* libFuzzer harness for the FMI 3.0 entry points (fmus/common/fmi3/fmi3_glue.c over the
 * FMI 2.0 glue): random FMI 3.0 call sequences on one FMU under AddressSanitizer and
 * UndefinedBehaviorSanitizer (`make fuzz`, `make fuzz-smoke`; build/fuzz/<variant>_fmi3_fuzz).
 * tests/c/fuzz_fmi.c fuzzes the glue through FMI 2.0 with finer values and state
 * mutations; this one fuzzes what the FMI 3.0 layer adds: lists of array references
 * (FMI 3.0 ones, an element's FMI 2.0 one, time, unknown ones) with nValues right or
 * off, the modes and interfaces not provided, fmi3DoStep's outputs, and serialized
 * states with a byte changed.
 *
 * The input is a program: one byte per operation, then the bytes of its arguments.
 * Besides the sanitizers' findings, the harness aborts when
 *   - a call returns fmi3OK or fmi3Warning and a Float64 output then reads non-finite;
 *   - a call returns fmi3Error or fmi3Discard without a message to the logger;
 *   - a state the FMU itself made is refused by fmi3SetFMUState;
 *   - fmi3DoStep reports an event, a termination or an early return. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#define MODEL_VARS_DEFINE_TABLES
#define MODEL_VARS_DEFINE_FMI3_TABLE
#include "fmu_glue.h"
#include "fuzz_input.h"

#define MAX_OPS 64
#define MAX_REFS 4

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static int messages;

static void log_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env; (void)status; (void)category; (void)message;
    messages++;
}

static void require(int ok, const char *what)
{
    if (ok) return;
    fprintf(stderr, "fuzz_fmi3: %s\n", what);
    abort();
}

static void explained(fmi3Status st, int before, const char *fn)
{
    if (st == fmi3Error || st == fmi3Discard) require(messages > before, fn);
}

/* A value from a pool of telling ones, or raw bits. */
static double value(Input *in)
{
    static const double pool[] = {0.0, 1.0, -1.0, 1e-3, 0.5, 1e-200, 1e300, -1e300, 2.5e-4, 100.0};
    unsigned k = byte(in);
    if (k < 200) return pool[k % (sizeof pool / sizeof pool[0])] * (1.0 + (double)(k / 10) * 1e-3);
    if (k < 230) return k & 1 ? NAN : INFINITY;
    {
        uint64_t bits = 0;
        double x;
        unsigned j;
        for (j = 0; j < 8; j++) bits = bits << 8 | byte(in);
        memcpy(&x, &bits, sizeof x);
        return x;
    }
}

/* The FMI 3.0 variables, by value reference. */
static unsigned vars[MODEL_NUM_SCALARS + 1], n_vars;

static unsigned reference(Input *in)
{
    unsigned k = byte(in);
    if (k < 200 && n_vars) return vars[k % n_vars];
    if (k < 220) return MODEL_FMI3_TIME_VR;
    return k < 240 ? (unsigned)(k % (MODEL_NUM_SCALARS ? MODEL_NUM_SCALARS : 1)) : 1000000u + k;
}

static size_t count_of(unsigned vr)
{
    if (vr == MODEL_FMI3_TIME_VR) return 1;
    return vr < MODEL_NUM_SCALARS ? MODEL_FMI3_COUNT[vr] : 1;
}

static void outputs_finite(fmi3Instance c)
{
    unsigned k;
    double y[MODEL_NUM_SCALARS + 1];
    for (k = 0; k < n_vars; k++) {
        const VariableInfo *vi = &MODEL_VARIABLES[vars[k]];
        size_t j, n = MODEL_FMI3_COUNT[vars[k]];
        int before = messages;
        fmi3Status st;
        if (vi->causality != CAUS_OUTPUT || vi->type != VT_REAL) continue;
        st = fmi3GetFloat64(c, &vars[k], 1, y, n);
        explained(st, before, "fmi3GetFloat64 of an output refused without a message");
        if (st > fmi3Warning) return;
        for (j = 0; j < n; j++) require(isfinite(y[j]), "an output is not finite after a call that succeeded");
    }
}

static void run(Input *in)
{
    fmi3Instance c = NULL;
    fmi3FMUState state = NULL;
    int op;
    for (op = 0; op < MAX_OPS && in->n; op++) {
        unsigned vr[MAX_REFS], k, n_refs = 1 + byte(in) % MAX_REFS;
        double values[MAX_REFS * (MODEL_NUM_SCALARS + 1)];
        size_t n_values = 0;
        int before = messages;
        fmi3Status st = fmi3OK;
        unsigned what = byte(in) % 12;
        if (!c && what != 0) continue;
        for (k = 0; k < n_refs; k++) {
            vr[k] = reference(in);
            n_values += count_of(vr[k]);
        }
        if (byte(in) < 16) n_values += 1; /* nValues off by one */
        for (k = 0; k < n_values && k < sizeof values / sizeof values[0]; k++) values[k] = value(in);
        if (n_values > sizeof values / sizeof values[0]) n_values = sizeof values / sizeof values[0];
        switch (what) {
        case 0:
            if (c) continue;
            c = fmi3InstantiateCoSimulation("fuzz", MODEL_GUID, NULL, fmi3False, fmi3False, fmi3False, fmi3False, NULL,
                                            0, NULL, log_message, NULL);
            require(c != NULL, "instantiation failed");
            continue;
        case 1:
            st = fmi3EnterInitializationMode(c, fmi3False, 0.0, byte(in) < 128 ? 0.0 : value(in), fmi3False, 0.0);
            break;
        case 2:
            st = fmi3ExitInitializationMode(c);
            break;
        case 3:
            st = fmi3SetFloat64(c, vr, n_refs, values, n_values);
            break;
        case 4:
            st = fmi3GetFloat64(c, vr, n_refs, values, n_values);
            if (st <= fmi3Warning) outputs_finite(c);
            break;
        case 5: {
            fmi3Boolean event = fmi3True, terminate = fmi3True, early = fmi3True;
            double h = byte(in) < 200 ? 1e-3 * (1 + byte(in) % 7) / (1 + byte(in) % 3) : value(in), last;
            /* from where the instance is (read without an FMI call, which could change its state) */
            st = fmi3DoStep(c, fmu_time((const Instance *)c), h, fmi3True, &event, &terminate, &early, &last);
            require(!event && !terminate && !early, "fmi3DoStep reports an event, termination or early return");
            if (st <= fmi3Warning) outputs_finite(c);
            break;
        }
        case 6:
            st = fmi3GetFMUState(c, &state);
            break;
        case 7:
            if (!state) continue;
            st = fmi3SetFMUState(c, state);
            require(st == fmi3OK || !MODEL_FMU_STATE, "a state the FMU made is refused");
            break;
        case 8: {
            size_t size = 0;
            fmi3FMUState copy = NULL;
            fmi3Byte *bytes;
            if (!state || fmi3SerializedFMUStateSize(c, state, &size) != fmi3OK) continue;
            bytes = (fmi3Byte *)malloc(size);
            if (!bytes) continue;
            if (fmi3SerializeFMUState(c, state, bytes, size) == fmi3OK) {
                if (byte(in) < 128) bytes[(byte(in) << 8 | byte(in)) % size] ^= (fmi3Byte)(1u << (byte(in) % 8));
                st = fmi3DeserializeFMUState(c, bytes, size, &copy);
                if (st == fmi3OK) st = fmi3SetFMUState(c, copy);
                if (copy) fmi3FreeFMUState(c, &copy);
            }
            free(bytes);
            break;
        }
        case 9:
            st = byte(in) & 1 ? fmi3Terminate(c) : fmi3Reset(c);
            break;
        case 10:
            switch (byte(in) % 4) {
            case 0: st = fmi3EnterEventMode(c); break;
            case 1: st = fmi3EnterStepMode(c); break;
            case 2: st = fmi3SetTime(c, values[0]); break;
            default: st = fmi3EnterConfigurationMode(c); break;
            }
            require(st == fmi3Error, "a function not provided did not refuse");
            break;
        default:
            if (state) fmi3FreeFMUState(c, &state);
            fmi3FreeInstance(c);
            c = NULL;
            continue;
        }
        explained(st, before, "a call refused without a message");
    }
    if (c) {
        if (state) fmi3FreeFMUState(c, &state);
        fmi3FreeInstance(c);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    Input in = {data, size};
    unsigned vr;
    n_vars = 0;
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++)
        if (MODEL_FMI3_COUNT[vr]) vars[n_vars++] = vr;
    messages = 0;
    run(&in);
    return 0;
}
