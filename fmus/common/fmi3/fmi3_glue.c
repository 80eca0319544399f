/* FMI 3.0 co-simulation entry points: a thin layer over the FMI 2.0 glue (fmu_glue.c),
 * compiled with it and the model into an FMU's FMI 3.0 binary.
 *
 * Every call goes to the FMI 2.0 function that does the same thing, so the model code,
 * the state machine and every guarantee of fmu_glue.h are the FMI 2.0 FMU's, bit for bit:
 * rejected sets change nothing, a failed step rolls back, outputs are finite or the step
 * is discarded naming the output, a restored FMU state is checked first, any step size
 * works. What this layer adds is what FMI 3.0 has and FMI 2.0 has not:
 *   - array variables: an FMI 3.0 value reference is that of its variable's first FMI 2.0
 *     scalar and stands for MODEL_FMI3_COUNT[vr] scalars (fmugen/fmi3.py); a call is
 *     expanded into one FMI 2.0 call over those scalars, so a refused element refuses
 *     the whole call, and nValues must be the sum of the counts;
 *   - the independent variable time (MODEL_FMI3_TIME_VR), readable, never settable;
 *   - fmi3DoStep's flags and lastSuccessfulTime: no events, no early return, and the
 *     time the instance is at (the step's start after a discarded step);
 *   - logging through fmi3LogMessageCallback, with the FMI 2.0 function names of the
 *     glue's messages written as their FMI 3.0 counterparts;
 *   - resourcePath, a directory, handed to the glue as the file: URI FMI 2.0 passes.
 * Event mode, clocks, configuration mode, intermediate update, derivatives and the
 * Model Exchange and Scheduled Execution interfaces are not provided: their functions
 * refuse with fmi3Error and a message (the model description says so too). */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#define MODEL_VARS_DEFINE_FMI3_TABLE
#include "fmu_glue.h"

typedef char fmi3_int32_is_fmi2_integer[sizeof(fmi3Int32) == sizeof(fmi2Integer) ? 1 : -1];
typedef char fmi3_status_is_fmi2_status[(int)fmi3Discard == (int)fmi2Discard && (int)fmi3Fatal == (int)fmi2Fatal
                                            ? 1 : -1];

/* What the FMI 2.0 glue's logger needs to reach the FMI 3.0 environment. */
typedef struct {
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
} LogBridge;

/* FMI 2.0 names in the glue's messages, and what an FMI 3.0 user called instead; any
 * other fmi2 prefix becomes fmi3 (fmi2Discard -> fmi3Discard). */
static const char *const RENAMED[][2] = {
    {"fmi2GetReal", "fmi3GetFloat64"}, {"fmi2SetReal", "fmi3SetFloat64"},
    {"fmi2GetInteger", "fmi3GetInt32"}, {"fmi2SetInteger", "fmi3SetInt32"},
    {"fmi2GetFMUstate", "fmi3GetFMUState"}, {"fmi2SetFMUstate", "fmi3SetFMUState"},
    {"fmi2FreeFMUstate", "fmi3FreeFMUState"}, {"fmi2SerializedFMUstateSize", "fmi3SerializedFMUStateSize"},
    {"fmi2SerializeFMUstate", "fmi3SerializeFMUState"}, {"fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"},
    {"fmi2SetupExperiment", "fmi3EnterInitializationMode"}, {"fmi2Instantiate", "fmi3InstantiateCoSimulation"},
    {"fmi2GetRealOutputDerivatives", "fmi3GetOutputDerivatives"}, {"fmi2GetRealStatus", "fmi3DoStep"},
    {"canGetAndSetFMUstate", "canGetAndSetFMUState"},
};

static int identifier_char(char ch)
{
    return (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') || ch == '_';
}

/* in, with the FMI 2.0 names written as FMI 3.0's, into out[size]. */
static void rename_fmi2(const char *in, char *out, size_t size)
{
    size_t n = 0, k;
    while (*in && n + 1 < size) {
        const char *to = NULL;
        size_t len = 0;
        for (k = 0; k < sizeof RENAMED / sizeof RENAMED[0] && !to; k++) {
            size_t l = strlen(RENAMED[k][0]);
            if (strncmp(in, RENAMED[k][0], l) == 0 && !identifier_char(in[l])) {
                to = RENAMED[k][1];
                len = l;
            }
        }
        if (!to && strncmp(in, "fmi2", 4) == 0) {
            to = "fmi3";
            len = 4;
        }
        if (!to) {
            out[n++] = *in++;
            continue;
        }
        for (k = 0; to[k] && n + 1 < size; k++) out[n++] = to[k];
        in += len;
    }
    out[n] = '\0';
}

/* The FMI 2.0 logger the glue calls: its message is a format string (the glue escapes
 * every '%'), formatted here, renamed, and passed on. */
static void forward_log(fmi2ComponentEnvironment env, fmi2String instanceName, fmi2Status status,
                        fmi2String category, fmi2String message, ...)
{
    const LogBridge *bridge = (const LogBridge *)env;
    char text[2048], renamed[2400];
    va_list ap;
    (void)instanceName;
    if (!bridge || !bridge->log_message) return;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message, ap);
    va_end(ap);
    rename_fmi2(text, renamed, sizeof renamed);
    bridge->log_message(bridge->environment, (fmi3Status)status, category, renamed);
}

/* Refuse a call this layer checks itself: log why, error state (fmu_refuse). */
static fmi3Status refuse(fmi3Instance instance, const char *fmt, ...) FMU_PRINTF(2, 3);
static fmi3Status refuse(fmi3Instance instance, const char *fmt, ...)
{
    Instance *c = (Instance *)instance;
    char why[512];
    va_list ap;
    if (!c) return fmi3Error;
    va_start(ap, fmt);
    vsnprintf(why, sizeof why, fmt, ap);
    va_end(ap);
    LOG_ERROR(c, "%s", why);
    return (fmi3Status)fmu_refuse(c);
}

/* used in the function that is not provided: its own name (__func__) opens the message */
#define NOT_PROVIDED(why) refuse(instance, "%s: not provided (%s)", __func__, why)

/* ------------------------------------------------------------------ instance */
/* resourcePath (a directory) as the file: URI fmi2Instantiate takes, percent-encoded. */
static char *resource_uri(const char *path)
{
    static const char hex[] = "0123456789ABCDEF";
    size_t n = 0, k, size;
    char *uri;
    if (!path) return NULL;
    size = 8 + 3 * strlen(path) + 1;
    uri = (char *)calloc(size, 1);
    if (!uri) return NULL;
    n = (size_t)snprintf(uri, size, "file://%s", path[0] == '/' ? "" : "/");
    for (k = 0; path[k]; k++) {
        unsigned char ch = (unsigned char)(path[k] == '\\' ? '/' : path[k]);
        if (identifier_char((char)ch) || ch == '/' || ch == '-' || ch == '.' || ch == '~' || ch == ':') {
            uri[n++] = (char)ch;
        } else {
            uri[n++] = '%';
            uri[n++] = hex[ch >> 4];
            uri[n++] = hex[ch & 15];
        }
    }
    uri[n] = '\0';
    return uri;
}

static void log_without_instance(fmi3InstanceEnvironment env, fmi3LogMessageCallback log_message, const char *text)
{
    if (log_message) log_message(env, fmi3Error, "logStatusError", text);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    LogBridge *bridge;
    char *uri;
    fmi2Component c;
    (void)earlyReturnAllowed; /* a step never returns early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    if (eventModeUsed) {
        log_without_instance(instanceEnvironment, logMessage, "fmi3InstantiateCoSimulation: eventModeUsed, but "
                             "the FMU has no event mode (hasEventMode = false)");
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        log_without_instance(instanceEnvironment, logMessage, "fmi3InstantiateCoSimulation: intermediate "
                             "variables are required, but the FMU provides no intermediate update");
        return NULL;
    }
    bridge = (LogBridge *)calloc(1, sizeof *bridge);
    if (!bridge) return NULL;
    bridge->environment = instanceEnvironment;
    bridge->log_message = logMessage;
    uri = resource_uri(resourcePath);
    {
        const fmi2CallbackFunctions callbacks = {forward_log, calloc, free, NULL, bridge};
        c = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken, uri, &callbacks,
                            visible ? fmi2True : fmi2False, loggingOn ? fmi2True : fmi2False);
    }
    free(uri);
    if (!c) free(bridge);
    return c;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    log_without_instance(instanceEnvironment, logMessage,
                         "fmi3InstantiateModelExchange: " MODEL_IDENTIFIER_STR " supports co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    log_without_instance(instanceEnvironment, logMessage,
                         "fmi3InstantiateScheduledExecution: " MODEL_IDENTIFIER_STR " supports co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    Instance *c = (Instance *)instance;
    LogBridge *bridge;
    if (!c) return;
    bridge = (LogBridge *)c->cb.componentEnvironment;
    fmi2FreeInstance(c);
    free(bridge);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    return (fmi3Status)fmi2SetDebugLogging(instance, loggingOn ? fmi2True : fmi2False, nCategories, categories);
}

/* ------------------------------------------------------------------ modes */
fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    fmi2Status st = fmi2SetupExperiment(instance, toleranceDefined ? fmi2True : fmi2False, tolerance, startTime,
                                        stopTimeDefined ? fmi2True : fmi2False, stopTime);
    if (st > fmi2Warning) return (fmi3Status)st;
    return (fmi3Status)fmu_worst(st, fmi2EnterInitializationMode(instance));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    return (fmi3Status)fmi2ExitInitializationMode(instance);
}

fmi3Status fmi3Terminate(fmi3Instance instance) { return (fmi3Status)fmi2Terminate(instance); }
fmi3Status fmi3Reset(fmi3Instance instance) { return (fmi3Status)fmi2Reset(instance); }

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    return NOT_PROVIDED("hasEventMode = false");
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    return NOT_PROVIDED("there is no event mode to leave; the FMU is in step mode after "
                        "fmi3ExitInitializationMode");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return NOT_PROVIDED("the FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return NOT_PROVIDED("the FMU has no structural parameters");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return NOT_PROVIDED("hasEventMode = false");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime;
    return NOT_PROVIDED("hasEventMode = false");
}

/* ------------------------------------------------------------------ value references */
/* The FMI 2.0 scalars of vr[0..nvr-1], into *out (nValues of them, allocated; time as
 * MODEL_FMI3_TIME_VR where with_time), and how many of them are not time. NULL-free on
 * refusal (logged, error state). */
static int expand(Instance *c, const char *fn, const fmi3ValueReference vr[], size_t nvr, const void *values,
                  size_t nValues, int with_time, fmi2ValueReference **out, size_t *n_scalars)
{
    size_t k, total = 0, n = 0, j;
    *out = NULL;
    *n_scalars = 0;
    if (nvr > 0 && (!vr || !values)) {
        refuse(c, "%s: NULL value-reference or value array", fn);
        return 0;
    }
    for (k = 0; k < nvr; k++) {
        if (vr[k] == MODEL_FMI3_TIME_VR) {
            if (!with_time) {
                refuse(c, "%s: value reference %u is the independent variable time, which cannot be set", fn,
                       (unsigned)vr[k]);
                return 0;
            }
            total += 1;
        } else if (vr[k] < MODEL_NUM_SCALARS && MODEL_FMI3_COUNT[vr[k]] > 0) {
            total += MODEL_FMI3_COUNT[vr[k]];
        } else {
            refuse(c, "%s: unknown value reference %u (%s)", fn, (unsigned)vr[k],
                   vr[k] < MODEL_NUM_SCALARS ? "an element of an array variable, not its value reference"
                                             : "no variable has it");
            return 0;
        }
    }
    if (total != nValues) {
        refuse(c, "%s: the %lu value references hold %lu values, but nValues = %lu", fn, (unsigned long)nvr,
               (unsigned long)total, (unsigned long)nValues);
        return 0;
    }
    *out = (fmi2ValueReference *)calloc(total ? total : 1, sizeof **out);
    if (!*out) {
        refuse(c, "%s: out of memory", fn);
        return 0;
    }
    for (k = 0; k < nvr; k++) {
        if (vr[k] == MODEL_FMI3_TIME_VR) {
            (*out)[n++] = MODEL_FMI3_TIME_VR;
            continue;
        }
        for (j = 0; j < MODEL_FMI3_COUNT[vr[k]]; j++) (*out)[n++] = vr[k] + (fmi2ValueReference)j;
        *n_scalars += MODEL_FMI3_COUNT[vr[k]];
    }
    return 1;
}

/* ------------------------------------------------------------------ get / set */
fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues)
{
    Instance *c = (Instance *)instance;
    fmi2ValueReference *scalars;
    size_t n, k, j = 0;
    double *got;
    fmi2Status st;
    if (!c) return fmi3Error;
    if (!expand(c, "fmi3GetFloat64", vr, nvr, values, nValues, 1, &scalars, &n)) return fmi3Error;
    got = (double *)calloc(nValues ? nValues : 1, sizeof *got);
    if (!got) {
        free(scalars);
        return refuse(c, "fmi3GetFloat64: out of memory");
    }
    for (k = 0; k < nValues; k++) /* the scalars other than time, together */
        if (scalars[k] != MODEL_FMI3_TIME_VR) scalars[j++] = scalars[k];
    st = fmi2GetReal(c, scalars, n, got);
    if (st <= fmi2Warning && n < nValues) { /* time was asked for: where the instance is */
        double t;
        st = fmu_worst(st, fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &t));
        if (st <= fmi2Warning) { /* spread got[0..n-1] from the back, time in its places */
            size_t from = n, to = nValues, r;
            for (r = nvr; r-- > 0;) {
                if (vr[r] == MODEL_FMI3_TIME_VR) got[--to] = t;
                else for (j = MODEL_FMI3_COUNT[vr[r]]; j-- > 0;) got[--to] = got[--from];
            }
        }
    }
    if (st <= fmi2Warning) memcpy(values, got, nValues * sizeof *got);
    free(got);
    free(scalars);
    return (fmi3Status)st;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues)
{
    fmi2ValueReference *scalars;
    size_t n;
    fmi2Status st;
    if (!instance) return fmi3Error;
    if (!expand(instance, "fmi3SetFloat64", vr, nvr, values, nValues, 0, &scalars, &n)) return fmi3Error;
    st = fmi2SetReal(instance, scalars, n, values);
    free(scalars);
    return (fmi3Status)st;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                        size_t nValues)
{
    fmi2ValueReference *scalars;
    size_t n;
    fmi2Status st;
    if (!instance) return fmi3Error;
    if (!expand(instance, "fmi3GetInt32", vr, nvr, values, nValues, 0, &scalars, &n)) return fmi3Error;
    st = fmi2GetInteger(instance, scalars, n, (fmi2Integer *)values);
    free(scalars);
    return (fmi3Status)st;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[],
                        size_t nValues)
{
    fmi2ValueReference *scalars;
    size_t n;
    fmi2Status st;
    if (!instance) return fmi3Error;
    if (!expand(instance, "fmi3SetInt32", vr, nvr, values, nValues, 0, &scalars, &n)) return fmi3Error;
    st = fmi2SetInteger(instance, scalars, n, (const fmi2Integer *)values);
    free(scalars);
    return (fmi3Status)st;
}

/* FMI 3.0 Booleans are bool, FMI 2.0's int: converted through a copy. */
fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean values[],
                          size_t nValues)
{
    fmi2ValueReference *scalars;
    fmi2Boolean *got;
    size_t n, k;
    fmi2Status st;
    if (!instance) return fmi3Error;
    if (!expand(instance, "fmi3GetBoolean", vr, nvr, values, nValues, 0, &scalars, &n)) return fmi3Error;
    got = (fmi2Boolean *)calloc(n ? n : 1, sizeof *got);
    if (!got) {
        free(scalars);
        return refuse(instance, "fmi3GetBoolean: out of memory");
    }
    st = fmi2GetBoolean(instance, scalars, n, got);
    if (st <= fmi2Warning)
        for (k = 0; k < n; k++) values[k] = got[k] != 0;
    free(got);
    free(scalars);
    return (fmi3Status)st;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues)
{
    fmi2ValueReference *scalars;
    fmi2Boolean *in;
    size_t n, k;
    fmi2Status st;
    if (!instance) return fmi3Error;
    if (!expand(instance, "fmi3SetBoolean", vr, nvr, values, nValues, 0, &scalars, &n)) return fmi3Error;
    in = (fmi2Boolean *)calloc(n ? n : 1, sizeof *in);
    if (!in) {
        free(scalars);
        return refuse(instance, "fmi3SetBoolean: out of memory");
    }
    for (k = 0; k < n; k++) in[k] = values[k] ? fmi2True : fmi2False;
    st = fmi2SetBoolean(instance, scalars, n, in);
    free(in);
    free(scalars);
    return (fmi3Status)st;
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3String values[],
                         size_t nValues)
{
    fmi2ValueReference *scalars;
    size_t n;
    fmi2Status st;
    if (!instance) return fmi3Error;
    if (!expand(instance, "fmi3GetString", vr, nvr, values, nValues, 0, &scalars, &n)) return fmi3Error;
    st = fmi2GetString(instance, scalars, n, values);
    free(scalars);
    return (fmi3Status)st;
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3String values[],
                         size_t nValues)
{
    fmi2ValueReference *scalars;
    size_t n;
    fmi2Status st;
    if (!instance) return fmi3Error;
    if (!expand(instance, "fmi3SetString", vr, nvr, values, nValues, 0, &scalars, &n)) return fmi3Error;
    st = fmi2SetString(instance, scalars, n, values);
    free(scalars);
    return (fmi3Status)st;
}

/* Types the FMU has no variables of: an empty call is fine, any other refused. */
static fmi3Status no_variables_of_type(fmi3Instance instance, const char *fn, size_t nvr)
{
    if (!instance) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    return refuse(instance, "%s: the FMU has no variables of this type", fn);
}

#define NO_VARIABLES_OF_TYPE(Type, ctype)                                                                        \
    fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, ctype values[],   \
                             size_t nValues)                                                                     \
    {                                                                                                            \
        (void)vr; (void)values; (void)nValues;                                                                   \
        return no_variables_of_type(instance, "fmi3Get" #Type, nvr);                                             \
    }                                                                                                            \
    fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,                   \
                             const ctype values[], size_t nValues)                                               \
    {                                                                                                            \
        (void)vr; (void)values; (void)nValues;                                                                   \
        return no_variables_of_type(instance, "fmi3Set" #Type, nvr);                                             \
    }
NO_VARIABLES_OF_TYPE(Float32, fmi3Float32)
NO_VARIABLES_OF_TYPE(Int8, fmi3Int8)
NO_VARIABLES_OF_TYPE(UInt8, fmi3UInt8)
NO_VARIABLES_OF_TYPE(Int16, fmi3Int16)
NO_VARIABLES_OF_TYPE(UInt16, fmi3UInt16)
NO_VARIABLES_OF_TYPE(UInt32, fmi3UInt32)
NO_VARIABLES_OF_TYPE(Int64, fmi3Int64)
NO_VARIABLES_OF_TYPE(UInt64, fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues)
{
    (void)vr; (void)valueSizes; (void)values; (void)nValues;
    return no_variables_of_type(instance, __func__, nvr);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
{
    (void)vr; (void)valueSizes; (void)values; (void)nValues;
    return no_variables_of_type(instance, __func__, nvr);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[])
{
    (void)vr; (void)values;
    return no_variables_of_type(instance, __func__, nvr);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[])
{
    (void)vr; (void)values;
    return no_variables_of_type(instance, __func__, nvr);
}

/* ------------------------------------------------------------------ clocks */
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{
    (void)vr; (void)intervals; (void)qualifiers;
    return no_variables_of_type(instance, __func__, nvr);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)vr; (void)counters; (void)resolutions; (void)qualifiers;
    return no_variables_of_type(instance, __func__, nvr);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[])
{
    (void)vr; (void)shifts;
    return no_variables_of_type(instance, __func__, nvr);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)vr; (void)counters; (void)resolutions;
    return no_variables_of_type(instance, __func__, nvr);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[])
{
    (void)vr; (void)intervals;
    return no_variables_of_type(instance, __func__, nvr);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)vr; (void)counters; (void)resolutions;
    return no_variables_of_type(instance, __func__, nvr);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[])
{
    (void)vr; (void)shifts;
    return no_variables_of_type(instance, __func__, nvr);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)vr; (void)counters; (void)resolutions;
    return no_variables_of_type(instance, __func__, nvr);
}

/* ------------------------------------------------------------------ dependencies, derivatives */
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference; (void)nDependencies;
    return NOT_PROVIDED("the ModelStructure lists the dependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    return NOT_PROVIDED("the ModelStructure lists the dependencies");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    return NOT_PROVIDED("providesDirectionalDerivatives = false");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    return NOT_PROVIDED("providesAdjointDerivatives = false");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
{
    (void)nValues;
    return (fmi3Status)fmi2GetRealOutputDerivatives(instance, vr, nvr, orders, values);
}

/* ------------------------------------------------------------------ FMU state */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return (fmi3Status)fmi2GetFMUstate(instance, FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    return (fmi3Status)fmi2SetFMUstate(instance, FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return (fmi3Status)fmi2FreeFMUstate(instance, FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    return (fmi3Status)fmi2SerializedFMUstateSize(instance, FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size)
{
    return (fmi3Status)fmi2SerializeFMUstate(instance, FMUState, (fmi2Byte *)serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    return (fmi3Status)fmi2DeSerializeFMUstate(instance, (const fmi2Byte *)serializedState, size, FMUState);
}

/* ------------------------------------------------------------------ stepping */
/* fmi2DoStep's step (any size; see fmu_glue.c), with FMI 3.0's flags: no event is ever
 * pending, the FMU never asks to terminate and never returns early, and
 * lastSuccessfulTime is where the instance now is: the step's end, or its start after
 * a discarded step (rolled back; a state may be restored, or the run terminated). */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    fmi2Status st;
    if (!instance) return fmi3Error;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return refuse(instance, "fmi3DoStep: eventHandlingNeeded, terminateSimulation, earlyReturn or "
                                "lastSuccessfulTime is NULL");
    st = fmi2DoStep(instance, currentCommunicationPoint, communicationStepSize,
                    noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = fmu_time((const Instance *)instance);
    return (fmi3Status)st;
}

/* ------------------------------------------------------------------ other interfaces */
/* Model Exchange and Scheduled Execution: never instantiated (see above), so any call
 * comes with an instance of co-simulation, and is refused. */
#define ME_ONLY() NOT_PROVIDED("a Model Exchange function; the FMU supports co-simulation only")

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { return ME_ONLY(); }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return ME_ONLY();
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    return ME_ONLY();
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates; (void)nContinuousStates;
    return ME_ONLY();
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    (void)derivatives; (void)nContinuousStates;
    return ME_ONLY();
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{
    (void)eventIndicators; (void)nEventIndicators;
    return ME_ONLY();
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates)
{
    (void)continuousStates; (void)nContinuousStates;
    return ME_ONLY();
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates)
{
    (void)nominals; (void)nContinuousStates;
    return ME_ONLY();
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    (void)nEventIndicators;
    return ME_ONLY();
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    (void)nContinuousStates;
    return ME_ONLY();
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference; (void)activationTime;
    return NOT_PROVIDED("a Scheduled Execution function; the FMU supports "
                        "co-simulation only");
}
