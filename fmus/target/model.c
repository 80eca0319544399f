/* target: the moving target of the tracking task, with analytic t, td and tdd.
 *
 * KIND_MULTISINE (0), seeded random multi-sine (the papers say only "randomly
 * moving"; a sum of sines is the usual choice in the human-human tracking
 * literature, Takagi et al. 2017): per axis, t = c + sum_i (A/n) sin(w_i t + phi_i), with w_i uniform in
 * [f_min, f_max] (times 2 pi) and phi_i uniform in [0, 2 pi), so |t - c| <= A.
 * KIND_CIRCLE (1), circle: t = c + r (cos 2 pi f t, sin 2 pi f t).
 * KIND_TABLE (2), table: a natural cubic spline through the (time, x, y) rows of a CSV
 * file, so td and tdd are continuous; before the first and after the last row the
 * target holds still. */
#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "fmu_glue.h"
#include "rng.h"

#define M DIM_m

static const double TWO_PI = 6.283185307179586476925286766559;

/* Bounded work reading the table: a regular file (not a FIFO, a device or a directory)
 * of at most TABLE_MAX_BYTES, at most TABLE_MAX_LINES lines (blank and comment lines
 * count) of at most TABLE_MAX_LINE - 1 bytes. */
#define TABLE_MAX_BYTES (1L << 20)
#define TABLE_MAX_LINES 16384
#define TABLE_MAX_LINE 512

fmi2Status model_validate(Instance *c)
{
    return fmu_require(c, V(f_max) >= V(f_min), VR_f_max, "must be >= f_min");
}

/* ------------------------------------------------------------------ table */
static int hex_value(char ch) { return isdigit((unsigned char)ch) ? ch - '0' : tolower((unsigned char)ch) - 'a' + 10; }

static int is_absolute(const char *path)
{
#ifdef _WIN32
    if (isalpha((unsigned char)path[0]) && path[1] == ':' && (path[2] == '/' || path[2] == '\\')) return 1;
    if (path[0] == '\\') return 1;
#endif
    return path[0] == '/';
}

/* The table's path: absolute as given, otherwise inside the resources folder whose
 * file: URI the environment passed to fmi2Instantiate. */
static int table_path(Instance *c, char *out, size_t size)
{
    const char *uri = c->resource_location, *p;
    size_t n = 0;
    if (is_absolute(V(table_file))) return snprintf(out, size, "%s", V(table_file)) < (int)size;
    if (!uri || strncmp(uri, "file:", 5) != 0) return 0;
    p = uri + 5;
    if (strncmp(p, "///", 3) == 0) p += 2;
    else if (strncmp(p, "//localhost/", 12) == 0) p += 11;
#ifdef _WIN32
    if (p[0] == '/' && isalpha((unsigned char)p[1]) && p[2] == ':') p++; /* file:///C:/dir is C:/dir */
#endif
    for (; *p && n + 1 < size; p++) { /* percent-decode */
        if (*p == '%' && isxdigit((unsigned char)p[1]) && isxdigit((unsigned char)p[2])) {
            out[n++] = (char)(hex_value(p[1]) * 16 + hex_value(p[2]));
            p += 2;
        } else {
            out[n++] = *p;
        }
    }
    if (n > 0 && out[n - 1] == '/') n--;
    out[n] = '\0';
    return (size_t)snprintf(out + n, size - n, "/%s", V(table_file)) < size - n;
}

static fmi2Status table_error(Instance *c, const char *path, int line, const char *why)
{
    LOG_ERROR(c, "parameter %s: %s, line %d: %s", fmu_var_name(VR_table_file), path, line, why);
    return fmi2Error;
}

static void spline_second_derivatives(Instance *c, int axis)
{
    double sub[MAX_TABLE_ROWS], rhs[MAX_TABLE_ROWS];
    const double *t = S(time), *y = S(pos)[axis];
    double *m2 = S(second)[axis];
    int n = S(rows), i;
    m2[0] = m2[n - 1] = 0.0; /* natural ends */
    sub[0] = rhs[0] = 0.0;
    for (i = 1; i < n - 1; i++) { /* Thomas algorithm on the tridiagonal system */
        double h0 = t[i] - t[i - 1], h1 = t[i + 1] - t[i];
        double diag = 2.0 * (h0 + h1) - h0 * sub[i - 1];
        double r = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0) - h0 * rhs[i - 1];
        sub[i] = h1 / diag;
        rhs[i] = r / diag;
    }
    for (i = n - 2; i >= 1; i--) m2[i] = rhs[i] - sub[i] * m2[i + 1];
}

/* The whole table file, read with bounded work into memory from the callbacks; NULL
 * (logged) if it is not a regular file within TABLE_MAX_BYTES or cannot be read. */
static char *read_table_file(Instance *c, const char *path, long *size)
{
    struct stat st;
    char *text;
    long n = 0, limit;
    ssize_t got;
    /* O_NONBLOCK: opening a FIFO does not wait for a writer; fstat then refuses it.
     * Windows has neither (its named pipes are not files open() opens), and O_BINARY
     * keeps it from translating line ends. */
#ifdef _WIN32
    int fd = open(path, O_RDONLY | O_BINARY);
#else
    int fd = open(path, O_RDONLY | O_NONBLOCK);
#endif
    if (fd < 0) {
        LOG_ERROR(c, "parameter %s: cannot read %s: %s", fmu_var_name(VR_table_file), path, strerror(errno));
        return NULL;
    }
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        LOG_ERROR(c, "parameter %s: %s is not a regular file (a FIFO, a device or a directory is not read)",
                  fmu_var_name(VR_table_file), path);
        close(fd);
        return NULL;
    }
    if (st.st_size > TABLE_MAX_BYTES) {
        LOG_ERROR(c, "parameter %s: %s has %lld bytes; a table has at most %ld", fmu_var_name(VR_table_file), path,
                  (long long)st.st_size, TABLE_MAX_BYTES);
        close(fd);
        return NULL;
    }
    limit = (long)st.st_size;
    text = (char *)c->cb.allocateMemory((size_t)limit + 2, 1);
    if (!text) {
        LOG_ERROR(c, "parameter %s: out of memory reading %s", fmu_var_name(VR_table_file), path);
        close(fd);
        return NULL;
    }
    /* read one byte past the size, in case the file grew since fstat */
    while (n <= limit && (got = read(fd, text + n, (size_t)(limit + 1 - n))) != 0) {
        if (got < 0) {
            if (errno == EINTR) continue;
            LOG_ERROR(c, "parameter %s: cannot read %s: %s", fmu_var_name(VR_table_file), path, strerror(errno));
            c->cb.freeMemory(text);
            close(fd);
            return NULL;
        }
        n += (long)got;
    }
    close(fd);
    if (n > limit) {
        LOG_ERROR(c, "parameter %s: %s grew while it was read", fmu_var_name(VR_table_file), path);
        c->cb.freeMemory(text);
        return NULL;
    }
    text[n] = '\0';
    *size = n;
    return text;
}

/* Parse one line (NUL-terminated, newline included or not) into the table. */
static fmi2Status table_line(Instance *c, const char *path, int lineno, char *line, int *rows)
{
    char *p = line, *end;
    double v[1 + M];
    int k;
    while (isspace((unsigned char)*p)) p++;
    if (*p == '\0' || *p == '#') return fmi2OK;
    if (*rows == 0 && lineno == 1 && isalpha((unsigned char)*p) && strncmp(p, "nan", 3) && strncmp(p, "inf", 3))
        return fmi2OK; /* a header line */
    for (k = 0; k < 1 + M; k++) {
        v[k] = strtod(p, &end);
        if (end == p) return table_error(c, path, lineno, "expected numbers time,x,y");
        if (!isfinite(v[k])) return table_error(c, path, lineno, "a value is not finite");
        p = end;
        while (isspace((unsigned char)*p)) p++;
        if (k < M && *p++ != ',') return table_error(c, path, lineno, "expected numbers time,x,y");
    }
    if (*p != '\0') return table_error(c, path, lineno, "more than the three columns time,x,y");
    if (*rows >= MAX_TABLE_ROWS) return table_error(c, path, lineno, "too many rows (at most 1024)");
    if (*rows > 0 && !(v[0] > S(time)[*rows - 1])) return table_error(c, path, lineno, "time does not increase");
    S(time)[*rows] = v[0];
    for (k = 0; k < M; k++) S(pos)[k][*rows] = v[1 + k];
    (*rows)++;
    return fmi2OK;
}

static fmi2Status load_table(Instance *c)
{
    char path[1024], line[TABLE_MAX_LINE];
    int lineno = 0, rows = 0, k;
    long size = 0, at = 0;
    char *text;
    fmi2Status st = fmi2OK;
    if (!table_path(c, path, sizeof path)) {
        LOG_ERROR(c, "parameter %s: '%s' is relative, but no file: resource location was given to "
                     "fmi2Instantiate (or the path is too long)", fmu_var_name(VR_table_file), V(table_file));
        return fmi2Error;
    }
    text = read_table_file(c, path, &size);
    if (!text) return fmi2Error;
    while (at < size && st == fmi2OK) {
        const char *nl = memchr(text + at, '\n', (size_t)(size - at));
        long len = nl ? (long)(nl - (text + at)) + 1 : size - at; /* the newline included, as fgets */
        lineno++;
        if (lineno > TABLE_MAX_LINES) {
            st = table_error(c, path, lineno, "too many lines (at most 16384, blank and comment lines included)");
        } else if (len >= TABLE_MAX_LINE) {
            st = table_error(c, path, lineno, "the line is longer than 511 bytes");
        } else {
            memcpy(line, text + at, (size_t)len); /* a NUL byte ends the line's text, as with fgets */
            line[len] = '\0';
            st = table_line(c, path, lineno, line, &rows);
        }
        at += len;
    }
    c->cb.freeMemory(text);
    if (st != fmi2OK) return st;
    if (rows < 2) return table_error(c, path, lineno, "the table needs at least two rows");
    S(rows) = rows;
    for (k = 0; k < M; k++) spline_second_derivatives(c, k);
    LOG_EVENT(c, "read %d rows from %s", rows, path);
    return fmi2OK;
}

/* The multi-sine's frequencies and phases, from the seed (every kind draws them). */
static void draw_sines(Instance *c)
{
    Rng rng;
    int k, i;
    memset(S(freq), 0, sizeof S(freq));
    memset(S(phase), 0, sizeof S(phase));
    rng_seed(&rng, (uint64_t)(int64_t)V(seed));
    for (k = 0; k < M; k++)
        for (i = 0; i < V(components); i++) {
            S(freq)[k][i] = TWO_PI * (V(f_min) + (V(f_max) - V(f_min)) * rng_uniform(&rng));
            S(phase)[k][i] = TWO_PI * rng_uniform(&rng);
        }
}

fmi2Status model_initialize(Instance *c)
{
    memset(&c->core.s, 0, sizeof c->core.s);
    draw_sines(c);
    return V(kind) == KIND_TABLE ? load_table(c) : fmi2OK;
}

fmi2Status model_substep(Instance *c, double t, double h)
{
    (void)c; (void)t; (void)h; /* the target is analytic in time */
    return fmi2OK;
}

void model_end_step(Instance *c) { (void)c; }

static void spline_at(const Instance *c, double t, double out[3][M])
{
    const double *x = S(time);
    int n = S(rows), lo = 0, hi = n - 1, k;
    double h, a, b;
    if (t < x[0] || t > x[n - 1]) { /* outside the table: hold still */
        int end = t < x[0] ? 0 : n - 1;
        for (k = 0; k < M; k++) {
            out[0][k] = S(pos)[k][end];
            out[1][k] = out[2][k] = 0.0;
        }
        return;
    }
    while (hi - lo > 1) { /* x[lo] <= t <= x[hi] */
        int mid = (lo + hi) / 2;
        if (x[mid] <= t) lo = mid;
        else hi = mid;
    }
    h = x[hi] - x[lo];
    a = (x[hi] - t) / h;
    b = (t - x[lo]) / h;
    for (k = 0; k < M; k++) {
        const double *y = S(pos)[k], *m2 = S(second)[k];
        out[0][k] = a * y[lo] + b * y[hi] + ((a * a * a - a) * m2[lo] + (b * b * b - b) * m2[hi]) * h * h / 6.0;
        out[1][k] = (y[hi] - y[lo]) / h - (3.0 * a * a - 1.0) / 6.0 * h * m2[lo] + (3.0 * b * b - 1.0) / 6.0 * h * m2[hi];
        out[2][k] = a * m2[lo] + b * m2[hi];
    }
}

void model_update_outputs(Instance *c)
{
    double t = fmu_time(c), out[3][M];
    int k, i;
    if (V(kind) == KIND_TABLE) {
        spline_at(c, t, out);
    } else if (V(kind) == KIND_CIRCLE) {
        double w = TWO_PI * V(frequency), cs = cos(w * t), sn = sin(w * t), r = V(radius);
        out[0][0] = V(centre)[0] + r * cs;
        out[0][1] = V(centre)[1] + r * sn;
        out[1][0] = -r * w * sn;
        out[1][1] = r * w * cs;
        out[2][0] = -r * w * w * cs;
        out[2][1] = -r * w * w * sn;
    } else {
        double amp = V(amplitude) / V(components);
        for (k = 0; k < M; k++) {
            out[0][k] = V(centre)[k];
            out[1][k] = out[2][k] = 0.0;
            for (i = 0; i < V(components); i++) {
                double w = S(freq)[k][i], arg = w * t + S(phase)[k][i], sn = sin(arg);
                out[0][k] += amp * sn;
                out[1][k] += amp * w * cos(arg);
                out[2][k] -= amp * w * w * sn;
            }
        }
    }
    if (V(kind) != KIND_TABLE && V(fade_in) > 0.0 && t < V(fade_in)) {
        /* blend from rest at the centre: c + s(t)(p - c), s the quintic smoothstep,
           so position, velocity and acceleration all start at rest and stay continuous;
           before t = 0 (a negative start time) the target rests at the centre */
        double u = fmax(t, 0.0) / V(fade_in), T = V(fade_in);
        double s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u));
        double s1 = 30.0 * u * u * (1.0 - u) * (1.0 - u) / T;
        double s2 = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (T * T);
        for (k = 0; k < M; k++) {
            double d = out[0][k] - V(centre)[k];
            out[2][k] = s * out[2][k] + 2.0 * s1 * out[1][k] + s2 * d;
            out[1][k] = s * out[1][k] + s1 * d;
            out[0][k] = V(centre)[k] + s * d;
        }
    }
    for (k = 0; k < M; k++) {
        V(t)[k] = out[0][k];
        V(td)[k] = out[1][k];
        V(tdd)[k] = out[2][k];
    }
}

/* A restored state: the row count fits the table, every number is finite and, past
 * initialization, a table (kind = table) has at least two rows of increasing time. */
fmi2Status model_validate_state(Instance *c, int initialized)
{
    fmi2Status st;
    int k, i, n = S(rows);
    st = fmu_state_require(c, n >= 0 && n <= MAX_TABLE_ROWS, "rows", "is outside [0, 1024]");
    if (st > fmi2Warning) return st;
    for (k = 0; k < M; k++) {
        st = fmu_worst(st, fmu_state_finite(c, S(freq)[k], MAX_SINES, "freq"));
        st = fmu_worst(st, fmu_state_finite(c, S(phase)[k], MAX_SINES, "phase"));
        st = fmu_worst(st, fmu_state_finite(c, S(pos)[k], (size_t)n, "pos"));
        st = fmu_worst(st, fmu_state_finite(c, S(second)[k], (size_t)n, "second"));
    }
    st = fmu_worst(st, fmu_state_finite(c, S(time), (size_t)n, "time"));
    if (st > fmi2Warning || !initialized || V(kind) != KIND_TABLE) return st;
    st = fmu_state_require(c, n >= 2, "rows", "is below the two rows a table (kind = table) needs");
    for (i = 1; i < n && st <= fmi2Warning; i++)
        st = fmu_state_require(c, S(time)[i] > S(time)[i - 1], "time", "does not increase from row to row");
    return st;
}

/* What initialization derives: the multi-sine's frequencies (rad/s) and phases (rad) from
 * the seed, whatever the kind; a table's spline from its rows (the rows themselves come
 * from the file, which is not read again); no table at all for the other kinds. */
static const FmuDerivedField DERIVED[] = {
    FMU_DERIVED_REAL(freq, 1.0), FMU_DERIVED_REAL(phase, 1.0), FMU_DERIVED_INT(rows),
    FMU_DERIVED_REAL(time, 1.0), FMU_DERIVED_REAL(pos, 1.0), FMU_DERIVED_REAL(second, 1.0)};

fmi2Status model_derive_state(Instance *c, const FmuDerivedField **fields, size_t *n)
{
    int k;
    *fields = DERIVED;
    *n = sizeof DERIVED / sizeof DERIVED[0];
    draw_sines(c);
    if (V(kind) == KIND_TABLE) {
        for (k = 0; k < M; k++) spline_second_derivatives(c, k);
    } else {
        S(rows) = 0;
        memset(S(time), 0, sizeof S(time));
        memset(S(pos), 0, sizeof S(pos));
        memset(S(second), 0, sizeof S(second));
    }
    return fmi2OK;
}
