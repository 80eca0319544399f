/* The machine's floor for the 1 kHz HIL cycle (issue 28): a loop that does nothing but
 * sleep to absolute 1 ms deadlines, set up as a real-time cycle would be (SCHED_FIFO at
 * the bridge's priority, memory locked, every buffer allocated and touched before the
 * first cycle). Whatever jitter and late cycles it shows are the kernel's and the other
 * jobs', not any cycle's work; bench/bench_hil.py reads the bridge's figures against it.
 *
 *   bare_loop SECONDS [--json [--trace]]
 *
 * Cycle k's target is t0 + k * 1 ms (never accumulated). A cycle is late when it starts
 * more than 0.8 of a period past its target, and one that starts more than a whole period
 * late moves t0 so that the lost slots are skipped rather than burst through: the miss
 * rule of hw_bridge/runtime/rt.py's Pacer. Period jitter is |actual period - nominal| over
 * consecutive wake-ups, its percentiles interpolated linearly as numpy's (Pacer.report).
 * A cycle's CPU time is the thread's CPU time (user and system, CLOCK_THREAD_CPUTIME_ID)
 * from its wake-up to the next one: the whole cost of one pass, the sleep's system call
 * included. --trace adds t0 and every cycle's wake-up and CPU time to the JSON, so that
 * the figures can be recounted from them. */
#include <errno.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

#define PERIOD_NS 1000000LL
#define LATE_FRACTION 0.8 /* rt.Pacer.deadline */
#define PRIORITY 50       /* rt.BRIDGE_PRIORITY */

static int64_t read_ns(clockid_t clock)
{
    struct timespec ts;
    clock_gettime(clock, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static void sleep_until(int64_t t)
{
    struct timespec ts = {(time_t)(t / 1000000000LL), (long)(t % 1000000000LL)};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR)
        ;
}

static int compare(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* the q-th percentile of sorted v[0..n-1], linearly interpolated (numpy's default) */
static double percentile(const double *v, long n, double q)
{
    double pos = q / 100.0 * (double)(n - 1);
    long i = (long)pos;
    return i + 1 < n ? v[i] + (pos - (double)i) * (v[i + 1] - v[i]) : v[n - 1];
}

static void usage(const char *name)
{
    fprintf(stderr, "usage: %s SECONDS [--json [--trace]]\n", name);
    exit(2);
}

int main(int argc, char **argv)
{
    int json = 0, trace = 0;
    char *end;
    if (argc < 2)
        usage(argv[0]);
    double seconds = strtod(argv[1], &end);
    if (*end || seconds < 0.002 || seconds > 3600)
        usage(argv[0]);
    for (int i = 2; i < argc; i++) {
        if (!strcmp(argv[i], "--json"))
            json = 1;
        else if (!strcmp(argv[i], "--trace"))
            trace = 1;
        else
            usage(argv[0]);
    }
    if (trace && !json)
        usage(argv[0]);

    char scheduling[160], memory[160];
    struct sched_param param = {.sched_priority = PRIORITY};
    if (sched_setscheduler(0, SCHED_FIFO, &param) == 0)
        snprintf(scheduling, sizeof scheduling, "SCHED_FIFO priority %d", PRIORITY);
    else
        snprintf(scheduling, sizeof scheduling, "SCHED_OTHER (SCHED_FIFO not permitted: %s)", strerror(errno));
    if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0)
        snprintf(memory, sizeof memory, "locked");
    else
        snprintf(memory, sizeof memory, "not locked (mlockall: %s)", strerror(errno));
    if (strncmp(scheduling, "SCHED_FIFO", 10) || strcmp(memory, "locked"))
        fprintf(stderr, "bare_loop: running anyway: %s, memory %s\n", scheduling, memory);

    long n = (long)(seconds * 1e9 / PERIOD_NS + 0.5);
    int64_t *wake = malloc(n * sizeof *wake), *cpu = malloc(n * sizeof *cpu);
    double *sorted = malloc(n * sizeof *sorted);
    char *late = malloc(n);
    if (!wake || !cpu || !sorted || !late) {
        fprintf(stderr, "bare_loop: out of memory for %ld cycles\n", n);
        return 1;
    }
    /* touched now, so that no page fault lands in the loop (mlockall's MCL_FUTURE maps them too) */
    memset(wake, 0, n * sizeof *wake);
    memset(cpu, 0, n * sizeof *cpu);
    memset(sorted, 0, n * sizeof *sorted);
    memset(late, 0, n);

    const int64_t first_target = read_ns(CLOCK_MONOTONIC) + PERIOD_NS;
    int64_t t0 = first_target;
    long misses = 0;
    for (long k = 0; k < n; k++) {
        int64_t target = t0 + k * PERIOD_NS;
        sleep_until(target);
        int64_t now = read_ns(CLOCK_MONOTONIC);
        wake[k] = now;
        cpu[k] = read_ns(CLOCK_THREAD_CPUTIME_ID);
        if (now - target > LATE_FRACTION * PERIOD_NS) {
            late[k] = 1;
            misses++;
            if (now - target > PERIOD_NS) /* skip the slots that are gone rather than burst to catch up */
                t0 = now - k * PERIOD_NS;
        }
    }

    /* per cycle k: its period (wake k+1 - wake k) and its CPU time (to the next wake-up) */
    long periods = n - 1;
    for (long k = 0; k < periods; k++)
        sorted[k] = llabs(wake[k + 1] - wake[k] - PERIOD_NS) * 1e-6;
    qsort(sorted, periods, sizeof *sorted, compare);
    double rate = periods * 1e9 / (double)(wake[n - 1] - wake[0]);
    double jit50 = percentile(sorted, periods, 50), jit99 = percentile(sorted, periods, 99);
    double jitmax = sorted[periods - 1];
    for (long k = 0; k < periods; k++)
        sorted[k] = (cpu[k + 1] - cpu[k]) * 1e-3;
    qsort(sorted, periods, sizeof *sorted, compare);
    double cpu50 = percentile(sorted, periods, 50), cpu99 = percentile(sorted, periods, 99);

    if (!json) {
        printf("bare loop, %g s at 1 kHz (%s, memory %s):\n", seconds, scheduling, memory);
        printf("  rate %.1f Hz over %ld cycles; period jitter p50 %.3f ms, p99 %.3f ms, max %.3f ms; "
               "late cycles %ld (%.2f %%); CPU per cycle p50 %.1f us, p99 %.1f us\n",
               rate, n, jit50, jit99, jitmax, misses, 100.0 * misses / n, cpu50, cpu99);
        return 0;
    }
    printf("{\"seconds\": %g, \"period_ms\": %g, \"late_fraction_of_period\": %g, \"scheduling\": \"%s\", "
           "\"memory\": \"%s\", \"cycles\": %ld, \"rate_hz\": %.6f, \"jitter_p50_ms\": %.6f, "
           "\"jitter_p99_ms\": %.6f, \"jitter_max_ms\": %.6f, \"late_cycles\": %ld, \"cpu_p50_us\": %.4f, "
           "\"cpu_p99_us\": %.4f, \"late_cycle_indices\": [",
           seconds, PERIOD_NS * 1e-6, LATE_FRACTION, scheduling, memory, n, rate, jit50, jit99, jitmax, misses,
           cpu50, cpu99);
    for (long k = 0, printed = 0; k < n; k++)
        if (late[k])
            printf("%s%ld", printed++ ? ", " : "", k);
    printf("]");
    if (trace) {
        /* times in ns after the first target, exactly as the loop read them */
        printf(", \"trace\": {\"t0_ns\": 0, \"wake_ns\": [");
        for (long k = 0; k < n; k++)
            printf("%s%lld", k ? ", " : "", (long long)(wake[k] - first_target));
        printf("], \"cpu_ns\": [");
        for (long k = 0; k < n; k++)
            printf("%s%lld", k ? ", " : "", (long long)(cpu[k] - cpu[0]));
        printf("]}");
    }
    printf("}\n");
    return 0;
}
