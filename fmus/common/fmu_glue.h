/* The FMI 2.0 co-simulation glue, written once and compiled into every FMU.
 *
 * An FMU folder provides:
 *   - variables.toml, from which fmugen (fmus/common/fmugen/) generates model_vars.h
 *     (ModelVariables, the VR_* enum, MODEL_VARIABLES[] and start values);
 *   - model.h, defining ModelState (all internal state, plain data, no pointers)
 *     and including model_vars.h;
 *   - the model_* hooks declared below.
 * The glue owns the FMI state machine, value access by reference with bounds and
 * causality checks, integer-counted time, logging and state snapshots.
 *
 * What the glue guarantees, whatever the master calls with:
 *   - an FMU state restored by fmi2SetFMUstate or fmi2DeSerializeFMUstate is checked
 *     field by field first (the machine state and time against each other, every
 *     variable against its declared bounds, the parameters against model_validate,
 *     the ModelState by model_validate_state and, past initialization, what
 *     initialization derives from the parameters against model_derive_state's
 *     recomputation); a bad one is refused with fmi2Error naming the field, and none
 *     of it is taken;
 *   - bounded work: the internal step is at least FMU_MIN_INTERNAL_STEP, one
 *     fmi2DoStep takes at most FMU_MAX_SUBSTEPS internal steps, and time always moves:
 *     a start time at which t + h rounds back to t is refused at initialization, a
 *     step that does not advance the time in double precision is refused, and the
 *     step count stays below 2^53;
 *   - fmi2OK (or Warning) only with finite Real outputs: they are checked after
 *     initialization, after every step and after every lazy recomputation; a
 *     non-finite one gives fmi2Error (initialization, getters) or fmi2Discard
 *     (fmi2DoStep), names the output, and the outputs keep their last finite values. */
#ifndef FMU_GLUE_H
#define FMU_GLUE_H

#include <stddef.h>
#include <stdint.h>
#include "fmi2Functions.h"
#include "model.h"

/* The smallest internal step (the variable table's internal_step, e.g. solver_step), s. */
#define FMU_MIN_INTERNAL_STEP 1e-6
/* The most internal steps one fmi2DoStep may take (1000 s at 1 ms): a longer step is
 * refused with fmi2Error and must be split by the master. */
#define FMU_MAX_SUBSTEPS 1000000

typedef enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT_MODE = 1 << 1,
    ST_STEP_COMPLETE = 1 << 2,
    ST_STEP_FAILED = 1 << 3,   /* last doStep returned fmi2Discard */
    ST_TERMINATED = 1 << 4,
    ST_ERROR = 1 << 5,
    ST_FATAL = 1 << 6
} FmuMachineState;

/* Everything an FMU state snapshot holds: plain data only. */
typedef struct {
    FmuMachineState state;
    double t_start;
    uint64_t ticks;          /* internal steps since t_start: time = t_start + ticks * h + offset */
    double offset;           /* 0 on the grid; a communication point between two internal steps is
                                offset s after (continuous) or before (MODEL_SAMPLED) grid point ticks */
    double h_internal;       /* fixed at exit of initialization */
    int outputs_dirty;       /* inputs changed since the outputs were computed */
    ModelVariables v;
    ModelState s;
} InstanceCore;

typedef struct Instance {
    fmi2CallbackFunctions cb;
    char *name;
    char *resource_location;
    fmi2Boolean logging_on;
    unsigned log_mask;
    const char *checking;    /* the FMI function whose restored state is being checked */
    int after_substeps;      /* model_update_outputs follows this fmi2DoStep's sub-steps */
    uint64_t generation;     /* counts what changed the core outside the model's hooks */
    InstanceCore core;
#ifdef MODEL_SCRATCH
    ModelScratch scratch;    /* a model's working values between two hooks; not FMU state */
#endif
} Instance;

#define V(field) (c->core.v.field)
#define S(field) (c->core.s.field)

/* printf-style format checking; mingw-w64 builds use its C99 printf (gnu_printf), not
 * msvcrt's (the Makefile's __USE_MINGW_ANSI_STDIO) */
#if defined(__MINGW32__)
#define FMU_PRINTF(fmt, first) __attribute__((format(gnu_printf, fmt, first)))
#elif defined(__GNUC__)
#define FMU_PRINTF(fmt, first) __attribute__((format(printf, fmt, first)))
#else
#define FMU_PRINTF(fmt, first)
#endif

/* Log through the environment's logger. category is one of the LogCategories. */
void fmu_log(Instance *c, fmi2Status status, const char *category, const char *fmt, ...) FMU_PRINTF(4, 5);
#define LOG_ERROR(c, ...) fmu_log((c), fmi2Error, "logStatusError", __VA_ARGS__)
#define LOG_WARNING(c, ...) fmu_log((c), fmi2Warning, "logStatusWarning", __VA_ARGS__)
#define LOG_EVENT(c, ...) fmu_log((c), fmi2OK, "logEvents", __VA_ARGS__)

/* The worst of two statuses, so a sequence of checks keeps the worst seen. */
fmi2Status fmu_worst(fmi2Status a, fmi2Status b);

/* Checks for model_validate(): each logs the variable's FMI name on failure. */
fmi2Status fmu_require(Instance *c, int ok, fmi2ValueReference vr, const char *why);
const char *fmu_var_name(fmi2ValueReference vr);

/* A call that the FMI 3.0 layer (fmus/common/fmi3/fmi3_glue.c) refuses itself, an FMI 3.0
 * argument that has no FMI 2.0 counterpart: having logged why, it puts the instance into
 * the error state as the glue's own refusals do, and returns fmi2Error. */
fmi2Status fmu_refuse(Instance *c);

/* Current simulation time, counted, never accumulated: t_start + ticks * h + offset. */
double fmu_time(const Instance *c);

/* Checks for model_validate_state(): each logs "<function>: restored state: <field> ...;
 * the state is refused" on failure and returns fmi2Error. */
fmi2Status fmu_state_require(Instance *c, int ok, const char *field, const char *why);
/* Every x[0..n-1] finite. */
fmi2Status fmu_state_finite(Instance *c, const double *x, size_t n, const char *field);
/* A model's own result went non-finite in a sub-step: log it as the glue logs a
 * non-finite output (naming `what`, e.g. "output u[2]" or "state x[3]", the time and the
 * input of largest magnitude) and return fmi2Discard. The model leaves its state untouched. */
fmi2Status fmu_discard_nonfinite(Instance *c, const char *what, double value);
/* A random generator's state (rng.h's Rng: s[4], spare, has_spare) that can go on. */
fmi2Status fmu_state_rng(Instance *c, const uint64_t s[4], double spare, int has_spare, const char *field);
#define FMU_STATE_RNG(c, rng, field) fmu_state_rng((c), (rng).s, (rng).spare, (rng).has_spare, (field))

/* One field of the ModelState that initialization derives from the parameters and no
 * step changes (a chain, a seeded table of frequencies, a barrier constant): ints are
 * compared exactly; doubles to rounding, |a - b| <= 1e-12 max(|a|, |b|, scale), since a
 * state may come from another build of the same interface (the GUID hashes the
 * interface, not the binary) whose libm rounds sin, exp or pow otherwise in the last
 * bit. scale: the size below which a difference is rounding (0: relative only). */
typedef struct {
    const char *name;
    size_t offset, count; /* in ModelState; elements */
    int is_int;
    double scale;
} FmuDerivedField;
#define FMU_DERIVED_REAL(field, scale) \
    {#field, offsetof(ModelState, field), sizeof(((ModelState *)0)->field) / sizeof(double), 0, (scale)}
#define FMU_DERIVED_INT(field) \
    {#field, offsetof(ModelState, field), sizeof(((ModelState *)0)->field) / sizeof(int), 1, 0.0}

/* ---- hooks each FMU implements ---- */
/* Cross-variable checks of the parameters (bounds are checked by the glue). */
fmi2Status model_validate(Instance *c);
/* Derived data and the initial state, from the parameters. Called on exit of init. */
fmi2Status model_initialize(Instance *c);
/* Advance the internal state by h from time t (fmu_time(c) == t during the call). h is
 * the internal step, or less for the partial sub-step that takes a continuous model to a
 * communication point between two grid points; a MODEL_SAMPLED model gets whole
 * samples only (see fmi2DoStep). Must leave the state untouched and return
 * fmi2Discard if the step fails. */
fmi2Status model_substep(Instance *c, double t, double h);
/* Called once at the end of each communication step (sample noise, etc.). */
void model_end_step(Instance *c);
/* Compute the outputs from the state and the current inputs. */
void model_update_outputs(Instance *c);
/* Nonzero while model_update_outputs runs at the end of a fmi2DoStep whose sub-steps
 * succeeded: the last model_substep saw the same inputs and parameters. A model that
 * defines MODEL_SCRATCH (and a ModelScratch type) in model.h may then reuse what that
 * sub-step left in c->scratch; anywhere else (initialization, outputs recomputed after
 * fmi2SetReal) the scratch is stale. The scratch is not part of an FMU state. */
int fmu_after_substeps(const Instance *c);
/* A count that changes whenever the parameters or the state may have changed other than
 * by the model's own hooks or an input's fmi2SetReal: a parameter set, fmi2SetFMUstate,
 * fmi2Reset. A model may keep in c->scratch what it derived from the state alone (in
 * model_update_outputs, say) and reuse it in its next model_substep if the count is the
 * same and no sub-step has run since. */
uint64_t fmu_generation(const Instance *c);
#if MODEL_FMU_STATE
/* Is c->core.s a ModelState this model can go on from? Called on a restored FMU state,
 * after the glue has checked its own fields and every variable against its bounds.
 * initialized: the state is past initialization (step complete, step failed or
 * terminated), so the parameters passed model_validate and the ModelState must be the
 * one model_initialize and the steps made from them; otherwise (instantiated,
 * initialization mode, error) it need only be safe: counts within their arrays, numbers
 * finite. Use fmu_state_require & co. */
fmi2Status model_validate_state(Instance *c, int initialized);

/* Derived state, past initialization: c is a copy of a restored instance whose glue
 * fields, variables, parameters (model_validate) and ModelState (model_validate_state)
 * passed. Write into c->core.s what initialization derives from the parameters and set
 * *fields, *n to the fields that hold it; the glue compares them with the restored
 * state's and refuses the state, naming the first element that differs. A field this
 * configuration does not derive (a table's rows read from a file, the estimates a mode
 * adapts) is left as it is; fields not listed may be overwritten. Return fmi2Error (with
 * fmu_state_require) if the parameters give no such state. */
fmi2Status model_derive_state(Instance *c, const FmuDerivedField **fields, size_t *n);
#endif

#endif
