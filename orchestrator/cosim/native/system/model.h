/* The exported scenario FMU (fmu_export.py): its "model" is our master loop over the
 * scenario's FMUs, which it loads from its resources/. The generated headers give its
 * variables (model_vars.h, by fmugen) and its wiring (system_config.h). */
#ifndef MODEL_H
#define MODEL_H

#include "model_vars.h"

struct SysRuntime;

typedef struct {
    /* the inner FMUs, owned by the instance from fmi2Instantiate to fmi2FreeInstance;
     * the only pointer, which is why this FMU cannot get or set its state */
    struct SysRuntime *rt;
} ModelState;

#endif
