/* Load an FMU's binary (FMI 2.0 or 3.0), run it on fixed input profiles and write every
 * step's outputs. Built twice from this one file: natively (dlopen) for the Linux .so,
 * and with mingw-w64 (LoadLibrary) for the win64 DLL, run under Wine; tests/test_wine.py
 * compares the two runs.
 *
 * Usage: fmu_driver VERSION LIBRARY TOKEN RESOURCES STOP STEP INPUTS OUTPUTS OUT_FILE
 *   VERSION    2 or 3
 *   RESOURCES  the unpacked resources/ folder ("-": none)
 *   INPUTS     VR[*COUNT]:START:AMPLITUDE,... ("-": none); an FMI 3.0 array's COUNT
 *              elements share START and AMPLITUDE; each scalar k of the run follows
 *              START + AMPLITUDE * tri(t / (0.7 + 0.13 k) + k / 7), a triangle wave of
 *              period 1: arithmetic and floor only, so the inputs are the same to the bit
 *              on every platform and only the FMU's own arithmetic and libm can differ
 *   OUTPUTS    VR[*COUNT],...
 *   OUT_FILE   one line per step: each output's IEEE-754 bits as 16 hex digits
 * Exits 0 after STOP / STEP steps, 1 (with the status and the log on stderr) otherwise. */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

/* any function, to be cast to its own type (ISO C converts between function pointers only) */
typedef void (*AnyFunction)(void);
#ifdef _WIN32
#include <windows.h>
static void *open_library(const char *path) { return (void *)LoadLibraryA(path); }
static AnyFunction symbol(void *lib, const char *name) { return (AnyFunction)GetProcAddress((HMODULE)lib, name); }
#else
#include <dlfcn.h>
static void *open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static AnyFunction symbol(void *lib, const char *name)
{
    void *p = dlsym(lib, name);
    AnyFunction f;
    memcpy(&f, &p, sizeof f); /* POSIX: a symbol's address is the function's */
    return f;
}
#endif

#define MAX_VALUES 4096

typedef struct {
    unsigned vr[MAX_VALUES], count[MAX_VALUES];
    double start[MAX_VALUES], amplitude[MAX_VALUES];
    size_t n_refs, n_values;
} Ports;

static void die(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
    exit(1);
}

/* VR[*COUNT][:START:AMPLITUDE],... */
static void parse_ports(const char *text, Ports *p, int with_profile)
{
    const char *s = text;
    memset(p, 0, sizeof *p);
    if (strcmp(text, "-") == 0) return;
    while (*s) {
        char *end;
        size_t k = p->n_refs;
        if (k >= MAX_VALUES) die("too many ports");
        p->vr[k] = (unsigned)strtoul(s, &end, 10);
        p->count[k] = 1;
        if (*end == '*') p->count[k] = (unsigned)strtoul(end + 1, &end, 10);
        if (with_profile) {
            if (*end != ':') die("bad input %s", s);
            p->start[k] = strtod(end + 1, &end);
            if (*end != ':') die("bad input %s", s);
            p->amplitude[k] = strtod(end + 1, &end);
        }
        p->n_values += p->count[k];
        p->n_refs++;
        if (p->n_values > MAX_VALUES) die("too many values");
        if (*end == ',') end++;
        else if (*end) die("bad port list at %s", end);
        s = end;
    }
}

static double triangle(double x) { return 4.0 * fabs(x - floor(x + 0.5)) - 1.0; }

static void profile(const Ports *p, double t, double *u)
{
    size_t r, j, k = 0;
    for (r = 0; r < p->n_refs; r++)
        for (j = 0; j < p->count[r]; j++, k++)
            u[k] = p->start[r] + p->amplitude[r] * triangle(t / (0.7 + 0.13 * (double)k) + (double)k / 7.0);
}

/* The scalars of ports, for FMI 2.0 (each element its own reference). */
static void scalars(const Ports *p, unsigned *out)
{
    size_t r, j, k = 0;
    for (r = 0; r < p->n_refs; r++)
        for (j = 0; j < p->count[r]; j++) out[k++] = p->vr[r] + (unsigned)j;
}

static void log2_message(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                         fmi2String message, ...)
{
    va_list ap;
    (void)env; (void)category;
    fprintf(stderr, "[%s %d] ", name, (int)status);
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static void log3_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env; (void)category;
    fprintf(stderr, "[%d] %s\n", (int)status, message);
}

static void write_row(FILE *f, const double *y, size_t n)
{
    size_t k;
    for (k = 0; k < n; k++) {
        uint64_t bits;
        memcpy(&bits, &y[k], sizeof bits);
        fprintf(f, "%s%016llx", k ? " " : "", (unsigned long long)bits);
    }
    fputc('\n', f);
}

/* The resources folder as FMI 2.0's file: URI (forward slashes, absolute). */
static void resource_uri(const char *dir, char *out, size_t size)
{
    size_t n, k;
    n = (size_t)snprintf(out, size, "file://%s", dir[0] == '/' ? "" : "/");
    for (k = 0; dir[k] && n + 1 < size; k++) out[n++] = dir[k] == '\\' ? '/' : dir[k];
    out[n] = '\0';
}

#define LOAD(lib, type, name)                                                   \
    type *name = (type *)symbol(lib, #name);                                    \
    if (!name) die("%s is not exported", #name)

static int run2(void *lib, const char *token, const char *resources, double stop, double h, const Ports *in,
                const Ports *outp, FILE *f)
{
    static unsigned in_vr[MAX_VALUES], out_vr[MAX_VALUES];
    static double u[MAX_VALUES], y[MAX_VALUES];
    char uri[4096];
    const fmi2CallbackFunctions cb = {log2_message, calloc, free, NULL, NULL};
    long k, n = (long)floor(stop / h + 0.5);
    fmi2Component c;
    LOAD(lib, fmi2InstantiateTYPE, fmi2Instantiate);
    LOAD(lib, fmi2SetupExperimentTYPE, fmi2SetupExperiment);
    LOAD(lib, fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode);
    LOAD(lib, fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode);
    LOAD(lib, fmi2SetRealTYPE, fmi2SetReal);
    LOAD(lib, fmi2GetRealTYPE, fmi2GetReal);
    LOAD(lib, fmi2DoStepTYPE, fmi2DoStep);
    LOAD(lib, fmi2TerminateTYPE, fmi2Terminate);
    LOAD(lib, fmi2FreeInstanceTYPE, fmi2FreeInstance);
    if (strcmp(resources, "-") != 0) resource_uri(resources, uri, sizeof uri);
    scalars(in, in_vr);
    scalars(outp, out_vr);
    c = fmi2Instantiate("driver", fmi2CoSimulation, token, strcmp(resources, "-") ? uri : NULL, &cb, fmi2False,
                        fmi2False);
    if (!c || fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning ||
        fmi2EnterInitializationMode(c) > fmi2Warning || fmi2ExitInitializationMode(c) > fmi2Warning)
        die("FMI 2.0 initialization failed");
    for (k = 0; k < n; k++) {
        double t = (double)k * h;
        fmi2Status st;
        profile(in, t, u);
        if (in->n_values && fmi2SetReal(c, in_vr, in->n_values, u) > fmi2Warning) die("fmi2SetReal at %g", t);
        st = fmi2DoStep(c, t, h, fmi2True);
        if (st > fmi2Warning) die("fmi2DoStep at t = %g: status %d", t, (int)st);
        if (fmi2GetReal(c, out_vr, outp->n_values, y) > fmi2Warning) die("fmi2GetReal at %g", t);
        write_row(f, y, outp->n_values);
    }
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    return 0;
}

static int run3(void *lib, const char *token, const char *resources, double stop, double h, const Ports *in,
                const Ports *outp, FILE *f)
{
    static double u[MAX_VALUES], y[MAX_VALUES];
    long k, n = (long)floor(stop / h + 0.5);
    fmi3Instance c;
    LOAD(lib, fmi3InstantiateCoSimulationTYPE, fmi3InstantiateCoSimulation);
    LOAD(lib, fmi3EnterInitializationModeTYPE, fmi3EnterInitializationMode);
    LOAD(lib, fmi3ExitInitializationModeTYPE, fmi3ExitInitializationMode);
    LOAD(lib, fmi3SetFloat64TYPE, fmi3SetFloat64);
    LOAD(lib, fmi3GetFloat64TYPE, fmi3GetFloat64);
    LOAD(lib, fmi3DoStepTYPE, fmi3DoStep);
    LOAD(lib, fmi3TerminateTYPE, fmi3Terminate);
    LOAD(lib, fmi3FreeInstanceTYPE, fmi3FreeInstance);
    c = fmi3InstantiateCoSimulation("driver", token, strcmp(resources, "-") ? resources : NULL, fmi3False, fmi3False,
                                    fmi3False, fmi3False, NULL, 0, NULL, log3_message, NULL);
    if (!c || fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) > fmi3Warning ||
        fmi3ExitInitializationMode(c) > fmi3Warning)
        die("FMI 3.0 initialization failed");
    for (k = 0; k < n; k++) {
        double t = (double)k * h, last;
        fmi3Boolean event, terminate, early;
        fmi3Status st;
        profile(in, t, u);
        if (in->n_refs && fmi3SetFloat64(c, in->vr, in->n_refs, u, in->n_values) > fmi3Warning)
            die("fmi3SetFloat64 at %g", t);
        st = fmi3DoStep(c, t, h, fmi3True, &event, &terminate, &early, &last);
        if (st > fmi3Warning) die("fmi3DoStep at t = %g: status %d", t, (int)st);
        if (fmi3GetFloat64(c, outp->vr, outp->n_refs, y, outp->n_values) > fmi3Warning)
            die("fmi3GetFloat64 at %g", t);
        write_row(f, y, outp->n_values);
    }
    fmi3Terminate(c);
    fmi3FreeInstance(c);
    return 0;
}

int main(int argc, char **argv)
{
    static Ports in, outp;
    void *lib;
    FILE *f;
    int rc;
    if (argc != 10) die("usage: fmu_driver VERSION LIBRARY TOKEN RESOURCES STOP STEP INPUTS OUTPUTS OUT_FILE");
    parse_ports(argv[7], &in, 1);
    parse_ports(argv[8], &outp, 0);
    lib = open_library(argv[2]);
    if (!lib) die("cannot load %s", argv[2]);
    f = fopen(argv[9], "wb");
    if (!f) die("cannot write %s", argv[9]);
    rc = strcmp(argv[1], "3") == 0 ? run3(lib, argv[3], argv[4], atof(argv[5]), atof(argv[6]), &in, &outp, f)
                                   : run2(lib, argv[3], argv[4], atof(argv[5]), atof(argv[6]), &in, &outp, f);
    fclose(f);
    return rc;
}
