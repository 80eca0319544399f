/* Types shared by the generated variable headers and the FMI glue. */
#ifndef FMU_TYPES_H
#define FMU_TYPES_H

#include <stddef.h>

typedef enum { VT_REAL, VT_INTEGER, VT_BOOLEAN, VT_STRING } VarType;

/* Bytes held by each String variable, terminator included (fmugen.STRING_CAPACITY). */
#define FMU_STRING_CAPACITY 256
typedef enum { CAUS_PARAMETER, CAUS_INPUT, CAUS_OUTPUT, CAUS_LOCAL } VarCausality;
typedef enum { VAR_FIXED, VAR_TUNABLE, VAR_CONTINUOUS, VAR_DISCRETE } VarVariability;

/* One entry per FMI scalar variable, indexed by value reference. */
typedef struct {
    const char *name;        /* structured FMI name, e.g. "joint[2].q_min" */
    VarType type;
    VarCausality causality;
    VarVariability variability;
    size_t offset;           /* byte offset of the value inside ModelVariables */
    double min, max;         /* declared bounds (+-INFINITY when open) */
} VariableInfo;

#endif
