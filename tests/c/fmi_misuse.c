/* Bad use of an FMU through its FMI 2.0 API, built with AddressSanitizer and
 * UndefinedBehaviorSanitizer around the FMU's own sources.
 *
 * Generic over the FMU: it finds variables by name in the generated table.
 * Usage: <fmu>_misuse [NAME=VALUE[,NAME=VALUE...][@EXPECTED] ...]
 *   each argument is a bad parameter set that must be rejected, at the setter
 *   or at initialization, with an error message naming EXPECTED (default: the
 *   first NAME).
 * Prints one "ok"/"not ok" line per check, then "N passed, N failed". */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MODEL_VARS_DEFINE_TABLES
#include "fmi2Functions.h"
#include "model_vars.h"

static char log_text[16384];
static int passed, failed;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    size_t used = strlen(log_text);
    (void)env; (void)name; (void)status; (void)category;
    if (used + strlen(message) + 2 < sizeof log_text) {
        strcat(log_text, message);
        strcat(log_text, "\n");
    }
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void check(int ok, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    printf("%s - ", ok ? "ok" : "not ok");
    vprintf(fmt, ap);
    printf("\n");
    va_end(ap);
    if (ok) passed++;
    else {
        failed++;
        printf("  log was:\n%s", log_text);
    }
}

static int logged(const char *needle) { return strstr(log_text, needle) != NULL; }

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
    test_non_finite_inputs();
    test_step_sizes();
    test_states();
    for (k = 1; k < argc; k++) test_bad_parameter(argv[k]);
    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
