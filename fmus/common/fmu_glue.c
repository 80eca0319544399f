/* FMI 2.0 co-simulation entry points, written once for every FMU.
 * See fmu_glue.h for what an FMU folder supplies. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#define MODEL_VARS_DEFINE_TABLES
#include "fmu_glue.h"

#define ALL_STATES 0x7f
#define ANY_BUT_FATAL (ALL_STATES & ~ST_FATAL)
#define READABLE (ST_INIT_MODE | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED | ST_ERROR)
#define SNAPSHOT_MAGIC 0x45584f53u /* "EXOS" */
#define SNAPSHOT_VERSION 2u

typedef struct {
    uint32_t magic;
    uint32_t version;
    uint64_t size;
    char guid[40];
} SnapshotHeader;

/* An FMU state in memory, and its serialized bytes: the header, then the core. */
typedef struct {
    SnapshotHeader h;
    InstanceCore core;
} Snapshot;
typedef char snapshot_bytes_are_header_then_core[sizeof(Snapshot) == sizeof(SnapshotHeader) + sizeof(InstanceCore)
                                                     ? 1 : -1];

/* ------------------------------------------------------------------ logging */
fmi2Status fmu_worst(fmi2Status a, fmi2Status b) { return a > b ? a : b; }

static unsigned category_bit(const char *category)
{
    static const char *const names[] = {"logStatusError", "logStatusWarning", "logEvents", "logCalls"};
    unsigned k;
    for (k = 0; k < sizeof names / sizeof names[0]; k++)
        if (strcmp(category, names[k]) == 0) return 1u << k;
    return 0;
}

void fmu_log(Instance *c, fmi2Status status, const char *category, const char *fmt, ...)
{
    char msg[1024], escaped[2048];
    size_t i, j;
    va_list ap;
    /* errors and warnings are always reported; the rest only when asked for */
    if (status < fmi2Warning && !(c->logging_on && (c->log_mask & category_bit(category)))) return;
    if (!c->cb.logger) return;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    /* the logger treats the message as a format string */
    for (i = 0, j = 0; msg[i] && j + 2 < sizeof escaped; i++) {
        if (msg[i] == '%') escaped[j++] = '%';
        escaped[j++] = msg[i];
    }
    escaped[j] = '\0';
    c->cb.logger(c->cb.componentEnvironment, c->name, status, category, escaped);
}

const char *fmu_var_name(fmi2ValueReference vr)
{
    return vr < MODEL_NUM_SCALARS ? MODEL_VARIABLES[vr].name : "?";
}

fmi2Status fmu_require(Instance *c, int ok, fmi2ValueReference vr, const char *why)
{
    if (ok) return fmi2OK;
    LOG_ERROR(c, "parameter %s: %s", fmu_var_name(vr), why);
    return fmi2Error;
}

double fmu_time(const Instance *c)
{
    return c->core.t_start + (double)c->core.ticks * c->core.h_internal + c->core.offset;
}

/* ------------------------------------------------------------------ restored-state checks */
fmi2Status fmu_state_require(Instance *c, int ok, const char *field, const char *why)
{
    if (ok) return fmi2OK;
    LOG_ERROR(c, "%s: restored state: %s %s; the state is refused", c->checking ? c->checking : "fmi2SetFMUstate",
              field, why);
    return fmi2Error;
}

fmi2Status fmu_state_finite(Instance *c, const double *x, size_t n, const char *field)
{
    size_t k;
    for (k = 0; k < n; k++) {
        if (!isfinite(x[k])) {
            char why[96];
            snprintf(why, sizeof why, "element %lu is %g, not a finite number", (unsigned long)k, x[k]);
            return fmu_state_require(c, 0, field, why);
        }
    }
    return fmi2OK;
}

fmi2Status fmu_state_rng(Instance *c, const uint64_t s[4], double spare, int has_spare, const char *field)
{
    fmi2Status st = fmu_state_require(c, has_spare == 0 || has_spare == 1, field, "has a spare flag other than 0 or 1");
    st = fmu_worst(st, fmu_state_require(c, isfinite(spare), field, "has a non-finite spare normal sample"));
    return fmu_worst(st, fmu_state_require(c, (s[0] | s[1] | s[2] | s[3]) != 0, field,
                                           "is all zero, a state the generator never leaves"));
}

/* ------------------------------------------------------------------ guards */
static const char *state_name(FmuMachineState s)
{
    switch (s) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INIT_MODE: return "initialization mode";
    case ST_STEP_COMPLETE: return "step complete";
    case ST_STEP_FAILED: return "step failed";
    case ST_TERMINATED: return "terminated";
    case ST_ERROR: return "error";
    default: return "fatal";
    }
}

#define GRID_STATES (ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED) /* past initialization */
#define MAX_TICKS 9007199254740992.0 /* 2^53: internal steps are counted exactly below it */

/* Every call goes through this: NULL instance, illegal state. */
static int allowed(Instance *c, const char *fn, unsigned states)
{
    if (!c) return 0;
    if (c->logging_on && (c->log_mask & category_bit("logCalls")))
        fmu_log(c, fmi2OK, "logCalls", "%s", fn);
    if (c->core.state & states) return 1;
    LOG_ERROR(c, "%s is not allowed in state '%s'", fn, state_name(c->core.state));
    c->core.state = c->core.state == ST_FATAL ? ST_FATAL : ST_ERROR;
    return 0;
}

/* Statuses above Warning put the instance into the error state, as FMI 2.0 says. */
static fmi2Status finish(Instance *c, fmi2Status status)
{
    if (status == fmi2Error) c->core.state = ST_ERROR;
    else if (status == fmi2Fatal) c->core.state = ST_FATAL;
    return status;
}

fmi2Status fmu_refuse(Instance *c)
{
    if (c->core.state != ST_FATAL) c->core.state = ST_ERROR;
    return fmi2Error;
}

#define GUARD(fn, states)                                   \
    Instance *c = (Instance *)component;                    \
    if (!allowed(c, fn, states)) return fmi2Error

static int check_array_args(Instance *c, const char *fn, const void *vr, size_t nvr, const void *value)
{
    if (nvr > 0 && (!vr || !value)) {
        LOG_ERROR(c, "%s: NULL value-reference or value array", fn);
        return 0;
    }
    return 1;
}

/* ------------------------------------------------------------------ instance */
static void reset_core(Instance *c)
{
    c->generation++;
    memset(&c->core, 0, sizeof c->core);
    c->core.state = ST_INSTANTIATED;
    model_set_start_values(&c->core.v);
    c->core.outputs_dirty = 1;
}

static char *copy_string(const fmi2CallbackFunctions *cb, const char *s)
{
    char *p;
    if (!s) return NULL;
    p = (char *)cb->allocateMemory(strlen(s) + 1, 1);
    if (p) strcpy(p, s);
    return p;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Instance *c;
    const char *name = instanceName ? instanceName : "?";
    (void)visible;
    if (!functions || !functions->logger) return NULL; /* nobody to tell why */
    if (!functions->allocateMemory || !functions->freeMemory) {
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          "fmi2Instantiate: callback allocateMemory or freeMemory is NULL");
        return NULL;
    }
    if (!instanceName || !*instanceName) {
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          "fmi2Instantiate: instanceName is missing");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          "fmi2Instantiate: " MODEL_IDENTIFIER_STR " supports co-simulation only");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          "fmi2Instantiate: GUID does not match " MODEL_GUID
                          " (modelDescription.xml from another build?)");
        return NULL;
    }
    c = (Instance *)functions->allocateMemory(1, sizeof *c);
    if (!c) return NULL;
    memcpy((void *)&c->cb, functions, sizeof c->cb);
    c->name = copy_string(functions, instanceName);
    c->resource_location = copy_string(functions, fmuResourceLocation);
    c->logging_on = loggingOn;
    c->log_mask = loggingOn ? ~0u : 0u;
    reset_core(c);
    return c;
}

void fmi2FreeInstance(fmi2Component component)
{
    Instance *c = (Instance *)component;
    if (!c) return;
    c->cb.freeMemory(c->name);
    c->cb.freeMemory(c->resource_location);
    c->cb.freeMemory(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    size_t k;
    unsigned mask = 0;
    GUARD("fmi2SetDebugLogging", ANY_BUT_FATAL);
    if (nCategories > 0 && !categories) {
        LOG_ERROR(c, "fmi2SetDebugLogging: categories is NULL");
        return finish(c, fmi2Error);
    }
    for (k = 0; k < nCategories; k++) {
        unsigned bit = categories[k] ? category_bit(categories[k]) : 0;
        if (!bit) {
            LOG_ERROR(c, "fmi2SetDebugLogging: unknown log category '%s'", categories[k] ? categories[k] : "(null)");
            return finish(c, fmi2Error);
        }
        mask |= bit;
    }
    c->logging_on = loggingOn;
    c->log_mask = nCategories ? mask : ~0u;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    GUARD("fmi2SetupExperiment", ST_INSTANTIATED);
    (void)toleranceDefined;
    (void)tolerance;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        LOG_ERROR(c, "fmi2SetupExperiment: startTime %g / stopTime %g is not a finite, ordered interval",
                  startTime, stopTime);
        return finish(c, fmi2Error);
    }
    c->core.t_start = startTime;
    return fmi2OK;
}

/* ------------------------------------------------------------------ finite outputs */
/* The Real outputs as they were before a recomputation, so that a failed one is undone. */
typedef struct {
    double x[MODEL_NUM_REAL_OUTPUTS > 0 ? MODEL_NUM_REAL_OUTPUTS : 1];
} OutputBackup;

static double *real_output(Instance *c, int k)
{
    return (double *)((char *)&c->core.v + MODEL_VARIABLES[MODEL_REAL_OUTPUTS[k]].offset);
}

static void save_outputs(Instance *c, OutputBackup *b)
{
    int k;
    for (k = 0; k < MODEL_NUM_REAL_OUTPUTS; k++) b->x[k] = *real_output(c, k);
}

static void restore_outputs(Instance *c, const OutputBackup *b)
{
    int k;
    for (k = 0; k < MODEL_NUM_REAL_OUTPUTS; k++) *real_output(c, k) = b->x[k];
}

/* Why a result may not be finite: the input of largest magnitude, as a hint. */
static void nonfinite_cause(const Instance *c, char *cause, size_t size)
{
    double largest = -1.0;
    fmi2ValueReference vr, arg = 0;
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
        const VariableInfo *vi = &MODEL_VARIABLES[vr];
        double in;
        if (vi->type != VT_REAL || vi->causality != CAUS_INPUT) continue;
        in = fabs(*(const double *)((const char *)&c->core.v + vi->offset));
        if (in > largest) {
            largest = in;
            arg = vr;
        }
    }
    if (largest >= 0.0)
        snprintf(cause, size, "a parameter, an input or the time is too large or too small for the model; largest "
                 "input: %s = %g", MODEL_VARIABLES[arg].name,
                 *(const double *)((const char *)&c->core.v + MODEL_VARIABLES[arg].offset));
    else
        snprintf(cause, size, "a parameter or the time is too large or too small for the model");
}

static void log_nonfinite(Instance *c, fmi2Status status, const char *fn, const char *what, double value)
{
    char cause[320];
    nonfinite_cause(c, cause, sizeof cause);
    fmu_log(c, status, status == fmi2Discard ? "logStatusWarning" : "logStatusError",
            "%s: %s = %g at t = %.17g is not finite (%s); %s", fn, what, value, fmu_time(c), cause,
            status == fmi2Discard ? "the step is discarded, the outputs keep their last finite values"
                                  : "the outputs keep their last finite values");
}

int fmu_after_substeps(const Instance *c) { return c->after_substeps; }

uint64_t fmu_generation(const Instance *c) { return c->generation; }

fmi2Status fmu_discard_nonfinite(Instance *c, const char *what, double value)
{
    log_nonfinite(c, fmi2Discard, "fmi2DoStep", what, value);
    return fmi2Discard;
}

/* Nonzero if every Real output is finite; otherwise logs the first that is not, with
 * status (fmi2Error or fmi2Discard), and returns 0. */
static int outputs_finite(Instance *c, const char *fn, fmi2Status status)
{
    int k;
    for (k = 0; k < MODEL_NUM_REAL_OUTPUTS; k++) {
        double x = *real_output(c, k);
        char what[160];
        if (isfinite(x)) continue;
        snprintf(what, sizeof what, "output %s", MODEL_VARIABLES[MODEL_REAL_OUTPUTS[k]].name);
        log_nonfinite(c, status, fn, what, x);
        return 0;
    }
    return 1;
}

/* model_update_outputs, undone (and fmi2Error) if an output is not finite. */
static fmi2Status update_outputs(Instance *c, const char *fn)
{
    OutputBackup b;
    save_outputs(c, &b);
    model_update_outputs(c);
    if (outputs_finite(c, fn, fmi2Error)) return fmi2OK;
    restore_outputs(c, &b);
    return fmi2Error;
}

static fmi2Status initialize(Instance *c, const char *fn)
{
    fmi2Status status;
    double h = MODEL_INTERNAL_STEP(&c->core.v);
    if (!(h >= FMU_MIN_INTERNAL_STEP) || !isfinite(h)) {
        LOG_ERROR(c, "parameter %s: the internal step must be at least %g s, got %g (and one fmi2DoStep takes at "
                     "most %d internal steps)", fmu_var_name(MODEL_INTERNAL_STEP_VR), FMU_MIN_INTERNAL_STEP, h,
                  FMU_MAX_SUBSTEPS);
        return fmi2Error;
    }
    if (!(c->core.t_start + h > c->core.t_start)) {
        LOG_ERROR(c, "%s: the start time %g is too large for internal steps of %g s (t + h rounds back to t in "
                     "double precision)", fn, c->core.t_start, h);
        return fmi2Error;
    }
    c->core.h_internal = h;
    status = model_validate(c);
    if (status > fmi2Warning) return status;
    status = fmu_worst(status, model_initialize(c));
    if (status > fmi2Warning) return status;
    status = fmu_worst(status, update_outputs(c, fn));
    if (status > fmi2Warning) return status;
    c->core.outputs_dirty = 0;
    return status;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component component)
{
    GUARD("fmi2EnterInitializationMode", ST_INSTANTIATED);
    c->core.state = ST_INIT_MODE;
    c->core.outputs_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component component)
{
    fmi2Status status;
    GUARD("fmi2ExitInitializationMode", ST_INIT_MODE);
    status = initialize(c, "fmi2ExitInitializationMode");
    if (status > fmi2Warning) return finish(c, status);
    c->core.ticks = 0;
    c->core.offset = 0.0;
    c->core.state = ST_STEP_COMPLETE;
    LOG_EVENT(c, "initialized at t = %g with internal step %g s", c->core.t_start, c->core.h_internal);
    return status;
}

fmi2Status fmi2Terminate(fmi2Component component)
{
    GUARD("fmi2Terminate", ST_STEP_COMPLETE | ST_STEP_FAILED);
    c->core.state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component component)
{
    GUARD("fmi2Reset", ANY_BUT_FATAL);
    reset_core(c);
    LOG_EVENT(c, "reset to start values");
    return fmi2OK;
}

/* ------------------------------------------------------------------ get / set */
static int check_vr(Instance *c, const char *fn, fmi2ValueReference vr, VarType type)
{
    if (vr >= MODEL_NUM_SCALARS) {
        LOG_ERROR(c, "%s: unknown value reference %u", fn, (unsigned)vr);
        return 0;
    }
    if (MODEL_VARIABLES[vr].type != type) {
        LOG_ERROR(c, "%s: value reference %u (%s) has another type", fn, (unsigned)vr, MODEL_VARIABLES[vr].name);
        return 0;
    }
    return 1;
}

/* Outputs are computed lazily: in initialization mode from the parameters,
 * afterwards from the state and the latest inputs. */
static fmi2Status refresh_outputs(Instance *c, const char *fn)
{
    fmi2Status status = fmi2OK;
    if (!c->core.outputs_dirty) return fmi2OK;
    if (c->core.state == ST_INIT_MODE) return initialize(c, fn);
    if (c->core.state == ST_STEP_COMPLETE) status = update_outputs(c, fn);
    c->core.outputs_dirty = 0;
    return status;
}

static void *value_ptr(Instance *c, fmi2ValueReference vr)
{
    return (char *)&c->core.v + MODEL_VARIABLES[vr].offset;
}

static fmi2Status get_values(Instance *c, const char *fn, const fmi2ValueReference vr[], size_t nvr,
                             VarType type, void *out)
{
    size_t k;
    fmi2Status status;
    if (!check_array_args(c, fn, vr, nvr, out)) return finish(c, fmi2Error);
    for (k = 0; k < nvr; k++)
        if (!check_vr(c, fn, vr[k], type)) return finish(c, fmi2Error);
    status = refresh_outputs(c, fn);
    if (status > fmi2Warning) return finish(c, status);
    for (k = 0; k < nvr; k++) {
        if (type == VT_REAL) ((fmi2Real *)out)[k] = *(const double *)value_ptr(c, vr[k]);
        else ((fmi2Integer *)out)[k] = *(const int *)value_ptr(c, vr[k]);
    }
    return status;
}

/* May this variable be set now? (FMI 2.0 table of causality x state.) */
static int settable(Instance *c, const char *fn, const VariableInfo *vi)
{
    const char *why = NULL;
    if (vi->causality == CAUS_OUTPUT) why = "is an output";
    else if (vi->causality == CAUS_LOCAL) why = "is a local variable";
    else if (c->core.state == ST_STEP_COMPLETE && vi->causality == CAUS_PARAMETER && vi->variability == VAR_FIXED)
        why = "is a fixed parameter and can only be set before initialization ends";
    if (!why) return 1;
    LOG_ERROR(c, "%s: %s %s", fn, vi->name, why);
    return 0;
}

/* fmi2OK, or the status with which the value is refused (already logged). */
static fmi2Status check_value(Instance *c, const char *fn, const VariableInfo *vi, double x)
{
    if (!isfinite(x)) {
        if (MODEL_NONFINITE_INPUT_DISCARD && vi->causality == CAUS_INPUT) {
            fmu_log(c, fmi2Discard, "logStatusWarning", "%s: %s = %g is not finite; value discarded, the last "
                    "one is kept", fn, vi->name, x);
            return fmi2Discard;
        }
        LOG_ERROR(c, "%s: %s = %g is not finite; value rejected", fn, vi->name, x);
        return fmi2Error;
    }
    if (x < vi->min || x > vi->max) {
        LOG_ERROR(c, "%s: %s = %.17g is outside its bounds [%g, %g]; value rejected", fn, vi->name, x,
                  vi->min, vi->max);
        return fmi2Error;
    }
    return fmi2OK;
}

static fmi2Status set_values(Instance *c, const char *fn, const fmi2ValueReference vr[], size_t nvr,
                             VarType type, const void *in)
{
    size_t k;
    fmi2Status status;
    if (!check_array_args(c, fn, vr, nvr, in)) return finish(c, fmi2Error);
    /* validate everything first so that a rejected call changes nothing */
    for (k = 0; k < nvr; k++) {
        const VariableInfo *vi;
        double x;
        if (!check_vr(c, fn, vr[k], type)) return finish(c, fmi2Error);
        vi = &MODEL_VARIABLES[vr[k]];
        if (!settable(c, fn, vi)) return finish(c, fmi2Error);
        if (type == VT_REAL) x = ((const fmi2Real *)in)[k];
        else if (type == VT_BOOLEAN) x = ((const fmi2Boolean *)in)[k] ? 1.0 : 0.0;
        else x = (double)((const fmi2Integer *)in)[k];
        status = check_value(c, fn, vi, x);
        if (status != fmi2OK) return finish(c, status); /* a discard leaves the instance usable */
    }
    for (k = 0; k < nvr; k++) {
        if (MODEL_VARIABLES[vr[k]].causality != CAUS_INPUT) c->generation++;
        if (type == VT_REAL) *(double *)value_ptr(c, vr[k]) = ((const fmi2Real *)in)[k];
        else if (type == VT_BOOLEAN) *(int *)value_ptr(c, vr[k]) = ((const fmi2Boolean *)in)[k] ? 1 : 0;
        else *(int *)value_ptr(c, vr[k]) = ((const fmi2Integer *)in)[k];
    }
    if (nvr) c->core.outputs_dirty = 1;
    return fmi2OK;
}

#define SETTABLE_STATES (ST_INSTANTIATED | ST_INIT_MODE | ST_STEP_COMPLETE)

fmi2Status fmi2GetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    GUARD("fmi2GetReal", READABLE);
    return get_values(c, "fmi2GetReal", vr, nvr, VT_REAL, value);
}

fmi2Status fmi2GetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    GUARD("fmi2GetInteger", READABLE);
    return get_values(c, "fmi2GetInteger", vr, nvr, VT_INTEGER, value);
}

fmi2Status fmi2GetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    GUARD("fmi2GetBoolean", READABLE);
    return get_values(c, "fmi2GetBoolean", vr, nvr, VT_BOOLEAN, value);
}

fmi2Status fmi2GetString(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    size_t k;
    fmi2Status status;
    GUARD("fmi2GetString", READABLE);
    if (!check_array_args(c, "fmi2GetString", vr, nvr, value)) return finish(c, fmi2Error);
    for (k = 0; k < nvr; k++)
        if (!check_vr(c, "fmi2GetString", vr[k], VT_STRING)) return finish(c, fmi2Error);
    status = refresh_outputs(c, "fmi2GetString");
    if (status > fmi2Warning) return finish(c, status);
    for (k = 0; k < nvr; k++) value[k] = (const char *)value_ptr(c, vr[k]);
    return status;
}

fmi2Status fmi2SetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    GUARD("fmi2SetReal", SETTABLE_STATES);
    return set_values(c, "fmi2SetReal", vr, nvr, VT_REAL, value);
}

fmi2Status fmi2SetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    GUARD("fmi2SetInteger", SETTABLE_STATES);
    return set_values(c, "fmi2SetInteger", vr, nvr, VT_INTEGER, value);
}

fmi2Status fmi2SetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    GUARD("fmi2SetBoolean", SETTABLE_STATES);
    return set_values(c, "fmi2SetBoolean", vr, nvr, VT_BOOLEAN, value);
}

fmi2Status fmi2SetString(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    size_t k;
    GUARD("fmi2SetString", SETTABLE_STATES);
    if (!check_array_args(c, "fmi2SetString", vr, nvr, value)) return finish(c, fmi2Error);
    for (k = 0; k < nvr; k++) {
        if (!check_vr(c, "fmi2SetString", vr[k], VT_STRING) || !settable(c, "fmi2SetString", &MODEL_VARIABLES[vr[k]]))
            return finish(c, fmi2Error);
        if (!value[k] || strlen(value[k]) >= FMU_STRING_CAPACITY) {
            LOG_ERROR(c, "fmi2SetString: %s is NULL or longer than %d bytes; value rejected",
                      MODEL_VARIABLES[vr[k]].name, FMU_STRING_CAPACITY - 1);
            return finish(c, fmi2Error);
        }
    }
    for (k = 0; k < nvr; k++) strcpy((char *)value_ptr(c, vr[k]), value[k]);
    if (nvr) c->generation++;
    if (nvr) c->core.outputs_dirty = 1;
    return fmi2OK;
}

/* ------------------------------------------------------------------ FMU state */
/* A restored state is checked whole before any of it is taken: the glue's own fields
 * against each other, every variable against its declared bounds, the parameters by
 * model_validate (past initialization), the ModelState by model_validate_state and,
 * past initialization, its derived fields by model_derive_state (check_derived). */
static fmi2Status check_variables(Instance *t)
{
    fmi2ValueReference vr;
    for (vr = 0; vr < MODEL_NUM_SCALARS; vr++) {
        const VariableInfo *vi = &MODEL_VARIABLES[vr];
        const char *p = (const char *)&t->core.v + vi->offset;
        char why[160];
        double x;
        int i = 0;
        if (vi->type == VT_STRING) {
            if (memchr(p, '\0', FMU_STRING_CAPACITY)) continue;
            snprintf(why, sizeof why, "is not a string of at most %d bytes", FMU_STRING_CAPACITY - 1);
            return fmu_state_require(t, 0, vi->name, why);
        }
        if (vi->type == VT_REAL) {
            memcpy(&x, p, sizeof x);
        } else {
            memcpy(&i, p, sizeof i);
            x = (double)i;
        }
        if (vi->type == VT_BOOLEAN && i != 0 && i != 1) {
            snprintf(why, sizeof why, "= %d is not a Boolean (0 or 1)", i);
            return fmu_state_require(t, 0, vi->name, why);
        }
        if (!isfinite(x)) {
            snprintf(why, sizeof why, "= %g is not finite", x);
            return fmu_state_require(t, 0, vi->name, why);
        }
        if ((vi->causality == CAUS_PARAMETER || vi->causality == CAUS_INPUT) && (x < vi->min || x > vi->max)) {
            snprintf(why, sizeof why, "= %.17g is outside its bounds [%g, %g]", x, vi->min, vi->max);
            return fmu_state_require(t, 0, vi->name, why);
        }
    }
    return fmi2OK;
}

#if MODEL_FMU_STATE
/* Past initialization, the derived fields of t's ModelState against what
 * model_derive_state computes again from t's parameters (fmu_glue.h). */
static fmi2Status check_derived(Instance *t)
{
    Instance *d = (Instance *)t->cb.allocateMemory(1, sizeof *d);
    const FmuDerivedField *fields = NULL;
    size_t n = 0, f, k;
    fmi2Status st;
    if (!d) return fmu_state_require(t, 0, "model state", "cannot be checked: out of memory");
    memcpy(d, t, sizeof *d);
    st = model_derive_state(d, &fields, &n);
    for (f = 0; f < n && st <= fmi2Warning; f++) {
        const FmuDerivedField *fd = &fields[f];
        const char *have = (const char *)&t->core.s + fd->offset, *want = (const char *)&d->core.s + fd->offset;
        for (k = 0; k < fd->count && st <= fmi2Warning; k++) {
            char name[96], why[200];
            int same;
            if (fd->is_int) {
                int a, b;
                memcpy(&a, have + k * sizeof a, sizeof a);
                memcpy(&b, want + k * sizeof b, sizeof b);
                same = a == b;
                snprintf(why, sizeof why, "= %d, but initialization derives %d from the parameters", a, b);
            } else {
                double a, b;
                memcpy(&a, have + k * sizeof a, sizeof a);
                memcpy(&b, want + k * sizeof b, sizeof b);
                same = fabs(a - b) <= 1e-12 * fmax(fmax(fabs(a), fabs(b)), fd->scale);
                snprintf(why, sizeof why, "= %.17g, but initialization derives %.17g from the parameters", a, b);
            }
            if (fd->count > 1) snprintf(name, sizeof name, "%s (element %lu)", fd->name, (unsigned long)k);
            else snprintf(name, sizeof name, "%s", fd->name);
            st = fmu_state_require(t, same, name, why);
        }
    }
    t->cb.freeMemory(d);
    return st;
}
#endif

static fmi2Status check_core(Instance *t)
{
    const InstanceCore *k = &t->core;
    double h = k->h_internal, step = MODEL_INTERNAL_STEP(&k->v);
    unsigned state;
    int past_init, before_init;
    char why[200];
    fmi2Status st;
    memcpy(&state, &k->state, sizeof state);
    switch (state) {
    case ST_INSTANTIATED: case ST_INIT_MODE: case ST_STEP_COMPLETE: case ST_STEP_FAILED: case ST_TERMINATED:
    case ST_ERROR:
        break;
    default:
        snprintf(why, sizeof why, "= %u is not a machine state a state can be taken in (instantiated, "
                 "initialization mode, step complete, step failed, terminated, error)", state);
        return fmu_state_require(t, 0, "state", why);
    }
    past_init = (state & GRID_STATES) != 0;
    before_init = (state & (ST_INSTANTIATED | ST_INIT_MODE)) != 0;
    st = fmu_state_require(t, k->outputs_dirty == 0 || k->outputs_dirty == 1, "outputs_dirty", "is not 0 or 1");
    st = fmu_worst(st, fmu_state_require(t, isfinite(k->t_start), "t_start", "is not finite"));
    if (st > fmi2Warning) return st;
    if (before_init || h == 0.0) {
        snprintf(why, sizeof why, "= '%s' with h_internal = %g, but ticks = %llu and offset = %g: time has passed",
                 state_name((FmuMachineState)state), h, (unsigned long long)k->ticks, k->offset);
        st = fmu_state_require(t, k->ticks == 0 && k->offset == 0.0, "state", why);
    }
    if (state == ST_INSTANTIATED)
        st = fmu_worst(st, fmu_state_require(t, h == 0.0, "h_internal", "is set before initialization"));
    if (st <= fmi2Warning && (past_init || h != 0.0)) {
        snprintf(why, sizeof why, "= %g s is not an internal step in [%g, %g] s", h, FMU_MIN_INTERNAL_STEP,
                 MODEL_VARIABLES[MODEL_INTERNAL_STEP_VR].max);
        st = fmu_state_require(t, h >= FMU_MIN_INTERNAL_STEP && h <= MODEL_VARIABLES[MODEL_INTERNAL_STEP_VR].max,
                               "h_internal", why);
        if (st > fmi2Warning) return st;
        snprintf(why, sizeof why, "= %g s is not within one internal step %s the grid point", k->offset,
                 MODEL_SAMPLED ? "before" : "after");
        st = fmu_state_require(t, MODEL_SAMPLED ? (k->offset <= 0.0 && k->offset > -h)
                                                : (k->offset >= 0.0 && k->offset < h), "offset", why);
        snprintf(why, sizeof why, "= %llu internal steps is beyond 2^53", (unsigned long long)k->ticks);
        st = fmu_worst(st, fmu_state_require(t, (double)k->ticks < MAX_TICKS, "ticks", why));
        if (st <= fmi2Warning)
            st = fmu_state_require(t, isfinite(fmu_time(t)), "ticks", "give a time that is not finite");
        if (st <= fmi2Warning && past_init)
            st = fmu_state_require(t, k->t_start + h > k->t_start, "t_start",
                                   "is too large for the internal step (t + h rounds back to t)");
    }
    if (st <= fmi2Warning && past_init) {
        snprintf(why, sizeof why, "= %.17g s differs from the fixed parameter %s = %.17g s it was initialized with",
                 h, fmu_var_name(MODEL_INTERNAL_STEP_VR), step);
        st = fmu_state_require(t, h == step || MODEL_VARIABLES[MODEL_INTERNAL_STEP_VR].variability != VAR_FIXED,
                               "h_internal", why);
    }
    if (st > fmi2Warning) return st;
    st = check_variables(t);
    if (st > fmi2Warning) return st;
    if (past_init) {
        st = model_validate(t);
        if (st > fmi2Warning)
            return fmu_state_require(t, 0, "parameters", "do not pass the checks of initialization (logged above)");
    }
#if MODEL_FMU_STATE
    st = fmu_worst(st, model_validate_state(t, past_init));
    if (st <= fmi2Warning && past_init) st = fmu_worst(st, check_derived(t));
#endif
    return st;
}

/* Check the InstanceCore at core (any alignment) as a state for c. */
static fmi2Status check_restored(Instance *c, const void *core, const char *fn)
{
    Instance *t = (Instance *)c->cb.allocateMemory(1, sizeof *t);
    fmi2Status st;
    if (!t) {
        LOG_ERROR(c, "%s: out of memory", fn);
        return fmi2Error;
    }
    t->cb = c->cb;
    t->name = c->name;
    t->resource_location = c->resource_location;
    t->logging_on = c->logging_on;
    t->log_mask = c->log_mask;
    t->checking = fn;
    memcpy(&t->core, core, sizeof t->core);
    st = check_core(t);
    c->cb.freeMemory(t);
    return st;
}

static int header_ok(const SnapshotHeader *h)
{
    return h->magic == SNAPSHOT_MAGIC && h->version == SNAPSHOT_VERSION && h->size == sizeof(InstanceCore) &&
           strncmp(h->guid, MODEL_GUID, sizeof h->guid) == 0;
}

static void fill_header(SnapshotHeader *h)
{
    memset(h, 0, sizeof *h);
    h->magic = SNAPSHOT_MAGIC;
    h->version = SNAPSHOT_VERSION;
    h->size = sizeof(InstanceCore);
    strncpy(h->guid, MODEL_GUID, sizeof h->guid - 1);
}

/* The state's snapshot if this FMU made it, else NULL (logged). */
static Snapshot *own_snapshot(Instance *c, fmi2FMUstate state, const char *fn)
{
    Snapshot *snap = (Snapshot *)state;
    if (header_ok(&snap->h)) return snap;
    LOG_ERROR(c, "%s: the FMU state was not made by this FMU (" MODEL_GUID ")", fn);
    return NULL;
}

#if MODEL_FMU_STATE
#define STATE_GUARD(fn, states) GUARD(fn, states)
#else
#define STATE_GUARD(fn, states)                                                            \
    GUARD(fn, states);                                                                     \
    LOG_ERROR(c, "%s: not provided (canGetAndSetFMUstate = false)", fn);                   \
    return finish(c, fmi2Error)
#endif

fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *FMUstate)
{
    Snapshot *snap;
    STATE_GUARD("fmi2GetFMUstate", ANY_BUT_FATAL);
    if (!FMUstate) {
        LOG_ERROR(c, "fmi2GetFMUstate: FMUstate pointer is NULL");
        return finish(c, fmi2Error);
    }
    if (*FMUstate) {
        snap = own_snapshot(c, *FMUstate, "fmi2GetFMUstate");
        if (!snap) return finish(c, fmi2Error);
    } else {
        snap = (Snapshot *)c->cb.allocateMemory(1, sizeof *snap);
    }
    if (!snap) {
        LOG_ERROR(c, "fmi2GetFMUstate: out of memory");
        return finish(c, fmi2Error);
    }
    fill_header(&snap->h);
    memcpy(&snap->core, &c->core, sizeof snap->core);
    *FMUstate = snap;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate FMUstate)
{
    const Snapshot *snap;
    STATE_GUARD("fmi2SetFMUstate", ANY_BUT_FATAL);
    if (!FMUstate) {
        LOG_ERROR(c, "fmi2SetFMUstate: FMUstate is NULL");
        return finish(c, fmi2Error);
    }
    snap = own_snapshot(c, FMUstate, "fmi2SetFMUstate");
    if (!snap || check_restored(c, &snap->core, "fmi2SetFMUstate") > fmi2Warning) return finish(c, fmi2Error);
    memcpy(&c->core, &snap->core, sizeof c->core);
    c->generation++;
    LOG_EVENT(c, "state restored at t = %g", fmu_time(c));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *FMUstate)
{
    STATE_GUARD("fmi2FreeFMUstate", ANY_BUT_FATAL);
    if (FMUstate && *FMUstate) {
        c->cb.freeMemory(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate FMUstate, size_t *size)
{
    STATE_GUARD("fmi2SerializedFMUstateSize", ANY_BUT_FATAL);
    if (!FMUstate || !size) {
        LOG_ERROR(c, "fmi2SerializedFMUstateSize: NULL argument");
        return finish(c, fmi2Error);
    }
    *size = sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate FMUstate, fmi2Byte bytes[], size_t size)
{
    const Snapshot *snap;
    STATE_GUARD("fmi2SerializeFMUstate", ANY_BUT_FATAL);
    if (!FMUstate || !bytes || size < sizeof(Snapshot)) {
        LOG_ERROR(c, "fmi2SerializeFMUstate: NULL argument or buffer of %zu bytes is too small", size);
        return finish(c, fmi2Error);
    }
    snap = own_snapshot(c, FMUstate, "fmi2SerializeFMUstate");
    if (!snap) return finish(c, fmi2Error);
    memcpy(bytes, snap, sizeof *snap);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    SnapshotHeader h;
    Snapshot *snap;
    STATE_GUARD("fmi2DeSerializeFMUstate", ANY_BUT_FATAL);
    if (!bytes || !FMUstate || size != sizeof(Snapshot)) {
        LOG_ERROR(c, "fmi2DeSerializeFMUstate: NULL argument or %zu bytes where %zu were expected", size,
                  sizeof(Snapshot));
        return finish(c, fmi2Error);
    }
    memcpy(&h, bytes, sizeof h);
    if (!header_ok(&h)) {
        LOG_ERROR(c, "fmi2DeSerializeFMUstate: the bytes are not a state of this FMU (" MODEL_GUID ")");
        return finish(c, fmi2Error);
    }
    if (*FMUstate && !own_snapshot(c, *FMUstate, "fmi2DeSerializeFMUstate")) return finish(c, fmi2Error);
    /* checked before it replaces anything, so a refused one leaves *FMUstate as it was */
    if (check_restored(c, bytes + sizeof h, "fmi2DeSerializeFMUstate") > fmi2Warning) return finish(c, fmi2Error);
    snap = *FMUstate ? (Snapshot *)*FMUstate : (Snapshot *)c->cb.allocateMemory(1, sizeof *snap);
    if (!snap) {
        LOG_ERROR(c, "fmi2DeSerializeFMUstate: out of memory");
        return finish(c, fmi2Error);
    }
    memcpy(snap, bytes, sizeof *snap);
    *FMUstate = snap;
    return fmi2OK;
}

/* ------------------------------------------------------------------ derivatives */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component component, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    GUARD("fmi2GetDirectionalDerivative", ANY_BUT_FATAL);
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    LOG_ERROR(c, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative = false)");
    return finish(c, fmi2Error);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    GUARD("fmi2SetRealInputDerivatives", SETTABLE_STATES);
    (void)vr; (void)order; (void)value;
    if (nvr == 0) return fmi2OK;
    LOG_ERROR(c, "fmi2SetRealInputDerivatives: canInterpolateInputs is false; inputs are held constant "
                 "over each communication step");
    return finish(c, fmi2Error);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    GUARD("fmi2GetRealOutputDerivatives", READABLE);
    (void)vr; (void)order; (void)value;
    if (nvr == 0) return fmi2OK;
    LOG_ERROR(c, "fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder is 0");
    return finish(c, fmi2Error);
}

/* ------------------------------------------------------------------ stepping */
/* Communication points and step sizes within STEP_TOLERANCE internal steps of the grid
 * t_start + k h are taken as on it. A master that adds up its time in floating point
 * ends a run with a sliver (1e-13 s at 10 s) or a step a hair short (h - 1.5e-12 s at
 * 20 s), and drifts from the grid by 3e-9 h at 20 s and 1e-7 h at 100 s (h = 1 ms);
 * 1e-6 h keeps such a run on the grid, bit for bit, for about 150 s. Beyond that its
 * steps end between grid points by a few 1e-6 h and are taken as they come (below).
 * A step can lose at most this much time: 1 ns at h = 1 ms. */
#define STEP_TOLERANCE 1e-6

/* Any step works (canHandleVariableCommunicationStepSize). Sub-steps always end on
 * the grid t_start + k h, counted: a step from one grid point to another is whole
 * internal steps. A communication point between two grid points is
 *  - continuous model: reached by a partial sub-step from the grid point before it,
 *    and left by the partial sub-step to the grid point after it; every sub-step is at
 *    most h long, so the accuracy bound of a whole step holds;
 *  - MODEL_SAMPLED model: a discrete-time system sampled at the grid points. A step
 *    takes the samples whose instants fall inside [t, t + step) and nothing moves in
 *    between, so its samples, their instants and its delays are those of the grid.
 * The end of a step is the master's t + step, snapped to the grid within the
 * tolerance, so a drifting master is followed, not fought. */
static void step_end(const Instance *c, double t_end, uint64_t *ticks, double *offset)
{
    double h = c->core.h_internal, pos = (t_end - c->core.t_start) / h, k = floor(pos + 0.5);
    if (fabs(pos - k) <= STEP_TOLERANCE) {
        *ticks = k > 0.0 ? (uint64_t)k : 0; /* pos is at most 2^53 + FMU_MAX_SUBSTEPS (fmi2DoStep) */
        *offset = 0.0;
        return;
    }
    k = MODEL_SAMPLED ? ceil(pos) : floor(pos);
    if (k < 0.0) k = 0.0;
    *ticks = (uint64_t)k;
    *offset = t_end - (c->core.t_start + k * h);
}

fmi2Status fmi2DoStep(fmi2Component component, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    double t_now, h, end_offset, internal_steps;
    uint64_t end_ticks, n_sub, ticks0;
    double offset0;
    fmi2Status status = fmi2OK;
    InstanceCore before;
    OutputBackup outputs;
    GUARD("fmi2DoStep", ST_STEP_COMPLETE);
    (void)noSetFMUStatePriorToCurrentPoint;
    h = c->core.h_internal;
    t_now = fmu_time(c);
    /* a master that skipped or repeated a step would silently desynchronize */
    if (!isfinite(currentCommunicationPoint) || fabs(currentCommunicationPoint - t_now) > STEP_TOLERANCE * h) {
        LOG_ERROR(c, "fmi2DoStep: currentCommunicationPoint %.17g does not continue from the previous "
                     "communication point %.17g (tolerance %g s)", currentCommunicationPoint, t_now,
                  STEP_TOLERANCE * h);
        return finish(c, fmi2Error);
    }
    if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize)) {
        LOG_ERROR(c, "fmi2DoStep: communicationStepSize %g must be > 0", communicationStepSize);
        return finish(c, fmi2Error);
    }
    /* bounded work: at most FMU_MAX_SUBSTEPS internal steps (also keeps the counts exact) */
    internal_steps = (currentCommunicationPoint + communicationStepSize - c->core.t_start) / h - (double)c->core.ticks;
    if (!(internal_steps <= (double)FMU_MAX_SUBSTEPS)) {
        LOG_ERROR(c, "fmi2DoStep: a step of %g s at t = %.17g is %g internal steps of %g s; one fmi2DoStep takes "
                     "at most %d (split the step)", communicationStepSize, t_now, internal_steps, h, FMU_MAX_SUBSTEPS);
        return finish(c, fmi2Error);
    }
    if (!((double)c->core.ticks + internal_steps + 2.0 < MAX_TICKS)) {
        LOG_ERROR(c, "fmi2DoStep: a step to t = %.17g passes 2^53 internal steps of %g s from the start, beyond "
                     "which time is not counted exactly", currentCommunicationPoint + communicationStepSize, h);
        return finish(c, fmi2Error);
    }
    step_end(c, currentCommunicationPoint + communicationStepSize, &end_ticks, &end_offset);
    /* a sliver within the tolerance is zero internal steps: nothing moves */
    if (communicationStepSize <= STEP_TOLERANCE * h ||
        c->core.t_start + (double)end_ticks * h + end_offset <= t_now + STEP_TOLERANCE * h) {
        if (communicationStepSize > 2.0 * STEP_TOLERANCE * h) { /* no sliver, even with drift: precision */
            LOG_ERROR(c, "fmi2DoStep: a step of %g s at t = %.17g does not advance the time in double precision "
                         "(the start time %g is too large for internal steps of %g s)", communicationStepSize, t_now,
                      c->core.t_start, h);
            return finish(c, fmi2Error);
        }
        LOG_EVENT(c, "fmi2DoStep: a step of %g s at t = %.17g is within the tolerance of no step",
                  communicationStepSize, t_now);
        return fmi2OK;
    }
    ticks0 = c->core.ticks;
    offset0 = c->core.offset;
    n_sub = end_ticks - ticks0 + (!MODEL_SAMPLED && end_offset > 0.0);
    /* A failed substep leaves its own state untouched, so only a step of several
     * substeps needs a copy to roll back to (the copy can be tens of kB). */
    if (n_sub > 1) before = c->core;
    while (c->core.ticks < end_ticks || (!MODEL_SAMPLED && c->core.offset < end_offset)) {
        double t = c->core.t_start + (double)c->core.ticks * h + (MODEL_SAMPLED ? 0.0 : c->core.offset);
        int to_grid = c->core.ticks < end_ticks;
        if (MODEL_SAMPLED) c->core.offset = 0.0;
        status = fmu_worst(status, model_substep(c, t, to_grid ? h - c->core.offset : end_offset - c->core.offset));
        if (status > fmi2Warning) break;
        if (to_grid) {
            c->core.ticks++;
            c->core.offset = 0.0;
        } else {
            c->core.offset = end_offset;
        }
    }
    if (status > fmi2Warning) {
        /* leave the instance exactly as it was at the start of the step */
        if (n_sub > 1) c->core = before;
        c->generation++;
        c->core.ticks = ticks0;
        c->core.offset = offset0;
        c->core.state = status == fmi2Discard ? ST_STEP_FAILED : ST_ERROR;
        return status;
    }
    c->core.offset = end_offset;
    if (n_sub > 0) model_end_step(c);
    save_outputs(c, &outputs);
    c->after_substeps = n_sub > 0;
    model_update_outputs(c);
    c->after_substeps = 0;
    if (!outputs_finite(c, "fmi2DoStep", fmi2Discard)) {
        /* as a failed sub-step: back to the start of the step, the state too where it was
         * copied. After a single sub-step the model's state stays advanced (no copy is taken
         * for one), which no master sees: a failed step takes no further step until a state
         * is restored (fmi2SetFMUstate) or the instance is reset. */
        if (n_sub > 1) c->core = before;
        c->generation++;
        restore_outputs(c, &outputs);
        c->core.ticks = ticks0;
        c->core.offset = offset0;
        c->core.state = ST_STEP_FAILED;
        return fmi2Discard;
    }
    c->core.outputs_dirty = 0;
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component component)
{
    GUARD("fmi2CancelStep", ST_STEP_COMPLETE);
    LOG_ERROR(c, "fmi2CancelStep: doStep is synchronous; there is nothing to cancel");
    return finish(c, fmi2Error);
}

fmi2Status fmi2GetStatus(fmi2Component component, const fmi2StatusKind s, fmi2Status *value)
{
    GUARD("fmi2GetStatus", READABLE);
    (void)s;
    if (value) *value = fmi2OK;
    return fmi2Discard; /* no asynchronous step is ever pending */
}

fmi2Status fmi2GetRealStatus(fmi2Component component, const fmi2StatusKind s, fmi2Real *value)
{
    GUARD("fmi2GetRealStatus", READABLE);
    if (s != fmi2LastSuccessfulTime || !value) return fmi2Discard;
    *value = fmu_time(c);
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component component, const fmi2StatusKind s, fmi2Integer *value)
{
    GUARD("fmi2GetIntegerStatus", READABLE);
    (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component component, const fmi2StatusKind s, fmi2Boolean *value)
{
    GUARD("fmi2GetBooleanStatus", READABLE);
    if (s != fmi2Terminated || !value) return fmi2Discard;
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component component, const fmi2StatusKind s, fmi2String *value)
{
    GUARD("fmi2GetStringStatus", READABLE);
    (void)s; (void)value;
    return fmi2Discard;
}
