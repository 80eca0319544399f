/* A hand-written FMI 2.0 co-simulation FMU, named as a Modelica tool names its
 * variables, for the tests: FMUs that this project's generator (fmus/common/fmugen) did
 * not make. Nothing here comes from fmus/common.
 *
 * A cascade of `lowpass.stages` first-order low-passes with time constant `lowpass.T`
 * and gain `lowpass.k`, on a 2-vector, each stage discretized exactly over a step h:
 *     s <- s + a (in - s),  a = 1 - exp(-h / T)
 * then y = k s_last (or y = k u with `lowpass.bypass`). The outputs are the state after
 * the step (no direct feedthrough), except `monitor.'u.norm'`, |u| now. The String
 * parameter `label` is only stored. modelDescription.xml beside this file declares
 * every variable; the value references are the enums below. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

enum { U1, U2, T, K, Y1, Y2, Y_NORM, R0_1, R0_2, R0_3, U_NORM, N_REAL };
enum { STAGES, N_INTEGER };
enum { BYPASS, N_BOOLEAN };
enum { LABEL, N_STRING };
#define MAX_STAGES 4
#define LABEL_SIZE 64

typedef struct {
    fmi2Real real[N_REAL];
    fmi2Integer integer[N_INTEGER];
    fmi2Boolean boolean[N_BOOLEAN];
    char label[LABEL_SIZE];
    fmi2Real stage[MAX_STAGES][2];
    fmi2CallbackFunctions callbacks;
    fmi2String name;
} Filter;

static void complain(Filter *f, const char *message) {
    if (f->callbacks.logger)
        f->callbacks.logger(f->callbacks.componentEnvironment, f->name, fmi2Error, "logStatusError", message);
}

static void defaults(Filter *f) {
    memset(f->real, 0, sizeof f->real);
    memset(f->stage, 0, sizeof f->stage);
    f->real[T] = 0.05;
    f->real[K] = 1.0;
    f->integer[STAGES] = 1;
    f->boolean[BYPASS] = fmi2False;
    strcpy(f->label, "filter");
}

static void outputs(Filter *f) {
    const fmi2Real *last = f->stage[f->integer[STAGES] - 1];
    fmi2Real y1 = f->boolean[BYPASS] ? f->real[U1] : last[0];
    fmi2Real y2 = f->boolean[BYPASS] ? f->real[U2] : last[1];
    f->real[Y1] = f->real[K] * y1;
    f->real[Y2] = f->real[K] * y2;
    f->real[Y_NORM] = hypot(f->real[Y1], f->real[Y2]);
    f->real[R0_1] = f->real[Y1];
    f->real[R0_2] = f->real[Y2];
    f->real[R0_3] = 0.0;
    f->real[U_NORM] = hypot(f->real[U1], f->real[U2]);
}

static int valid(Filter *f) {
    if (!(f->real[T] > 0)) {
        complain(f, "lowpass.T must be > 0");
        return 0;
    }
    if (f->integer[STAGES] < 1 || f->integer[STAGES] > MAX_STAGES) {
        complain(f, "lowpass.stages must be in 1..4");
        return 0;
    }
    return 1;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    (void)c; (void)on; (void)n; (void)categories;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *callbacks, fmi2Boolean visible, fmi2Boolean logging) {
    (void)resources; (void)visible; (void)logging;
    if (type != fmi2CoSimulation || strcmp(guid, "{6a3c1f0e-2b7d-4e39-9d51-3f0c8e2a7b14}") != 0)
        return NULL;
    Filter *f = calloc(1, sizeof *f);
    if (!f) return NULL;
    f->callbacks = *callbacks;
    f->name = name;
    defaults(f);
    outputs(f);
    return f;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)c; (void)tolerance_defined; (void)tolerance; (void)start; (void)stop_defined; (void)stop;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Filter *f = c;
    if (!valid(f)) return fmi2Error;
    outputs(f);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    defaults(c);
    outputs(c);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Filter *f = c;
    outputs(f);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_REAL) return fmi2Error;
        value[i] = f->real[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    Filter *f = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_INTEGER) return fmi2Error;
        value[i] = f->integer[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    Filter *f = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_BOOLEAN) return fmi2Error;
        value[i] = f->boolean[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    Filter *f = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_STRING) return fmi2Error;
        value[i] = f->label;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Filter *f = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] > K) {  /* the inputs and parameters come first; outputs are not set */
            complain(f, "only u[1], u[2], lowpass.T and lowpass.k take a Real value");
            return fmi2Error;
        }
        f->real[vr[i]] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    Filter *f = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_INTEGER) return fmi2Error;
        f->integer[vr[i]] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    Filter *f = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_BOOLEAN) return fmi2Error;
        f->boolean[vr[i]] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    Filter *f = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_STRING || strlen(value[i]) >= LABEL_SIZE) return fmi2Error;
        strcpy(f->label, value[i]);
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real time, fmi2Real h, fmi2Boolean no_prior_state) {
    Filter *f = c;
    (void)time; (void)no_prior_state;
    fmi2Real a = 1.0 - exp(-h / f->real[T]);
    fmi2Real in[2] = {f->real[U1], f->real[U2]};
    for (int s = 0; s < f->integer[STAGES]; s++) {
        for (int i = 0; i < 2; i++) {
            f->stage[s][i] += a * (in[i] - f->stage[s][i]);
            in[i] = f->stage[s][i];
        }
    }
    outputs(f);
    return fmi2OK;
}

/* what a co-simulation FMU without state snapshots, directional derivatives or
 * asynchronous steps answers */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s; (void)n;
    return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)c; (void)s; (void)b; (void)n;
    return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)c; (void)b; (void)n; (void)s;
    return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)value;
    return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)value;
    return fmi2Error;
}
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)c; (void)k; (void)v;
    return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    (void)c; (void)k; (void)v;
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)c; (void)k; (void)v;
    return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    (void)c; (void)k; (void)v;
    return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)c; (void)k; (void)v;
    return fmi2Discard;
}
