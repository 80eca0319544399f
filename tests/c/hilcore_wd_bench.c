/* CPU time of the core's watchdogs per cycle (tests/test_hil_core_watchdogs.py): one
 * bus of 2 drives and the force sensor of hw_bridge/data/ft_sensor.dbc, every cycle
 * healthy (so every check runs in full), hc_wd_command + hc_wd_received on the thread's
 * CPU clock. Prints cycles; p50_us, p99_us, max_us: each cycle timed alone, the clock's
 * two reads included; clock_p50_us: those reads alone; mean_us: a second run timed
 * once as a whole, over its cycles (no reads inside); tripped. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "hilcore.h"

static double cpu_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int by_value(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static HcWatchdogs *two_drives(void)
{
    HcWatchdogSpec spec;
    memset(&spec, 0, sizeof spec);
    spec.n = 2;
    spec.node_id[0] = 3;
    spec.node_id[1] = 4;
    spec.max_torque[0] = 30.5;
    spec.max_torque[1] = 20.0;
    spec.tpdo_missing_cycles = spec.sensor_missing_cycles = 3;
    spec.stall_cycles = spec.overrun_cycles = 5;
    spec.heartbeat_timeout = 0.1;
    spec.n_force = 2;
    for (int j = 0; j < 2; j++)
        spec.force[j] = (HcSignal){16 * j, 16, 1, 0.01220703125, 0.0};
    spec.has_counter = spec.has_status = 1;
    spec.counter = (HcSignal){48, 8, 0, 1.0, 0.0};
    spec.status = (HcSignal){56, 8, 0, 1.0, 0.0};
    spec.max_force = 150.0;
    return hc_wd_new(&spec);
}

/* `cycles` healthy cycles; with `cost`, each one's CPU time in it. 1 if nothing tripped. */
static int run(long cycles, double *cost)
{
    HcWatchdogs *wd = two_drives();
    if (wd == NULL)
        return 0;
    HcCycleRx rx;
    HcBusStats stats;
    memset(&rx, 0, sizeof rx);
    memset(&stats, 0, sizeof stats);
    uint16_t statusword[2] = {0x0027, 0x0027};
    double tau[2] = {1.5, -2.0}, tau_out[2], force[HC_MAX_FORCE];
    for (long k = 0; k < cycles; k++) {
        double now = 1000.0 + 1e-3 * (double)k;
        rx.motion_ok[0] = rx.motion_ok[1] = rx.sensor_ok = 1;
        rx.sync = k + 1;
        rx.sensor[0] = (uint8_t)k; /* a force that changes */
        rx.sensor[2] = (uint8_t)(k >> 3);
        rx.sensor[6] = (uint8_t)(k + 1); /* the counter follows the SYNCs */
        for (int i = 0; i < 2; i++) {
            stats.drive_heartbeat_t[i] = now - 0.01;
            stats.drive_heartbeat_state[i] = 5;
        }
        double t0 = cost ? cpu_now() : 0.0;
        hc_wd_command(wd, k, 1, tau, 0.0, tau_out);
        hc_wd_received(wd, k, &rx, statusword, &stats, now, force);
        if (cost)
            cost[k] = cpu_now() - t0;
    }
    int healthy = !hc_wd_tripped(wd);
    hc_wd_free(wd);
    return healthy;
}

int main(int argc, char **argv)
{
    long cycles = argc > 1 ? atol(argv[1]) : 10000;
    double *cost = malloc(sizeof *cost * (size_t)cycles), *clock_cost = malloc(sizeof *cost * (size_t)cycles);
    if (cycles < 100 || cost == NULL || clock_cost == NULL)
        return 1;
    for (long k = 0; k < cycles; k++) {
        double t0 = cpu_now();
        clock_cost[k] = cpu_now() - t0;
    }
    int healthy = run(cycles, cost);
    double whole = cpu_now();
    healthy &= run(cycles, NULL);
    whole = cpu_now() - whole;
    qsort(cost, (size_t)cycles, sizeof *cost, by_value);
    qsort(clock_cost, (size_t)cycles, sizeof *cost, by_value);
    printf("cycles=%ld p50_us=%.3f p99_us=%.3f max_us=%.3f clock_p50_us=%.3f mean_us=%.3f tripped=%d\n", cycles,
           1e6 * cost[cycles / 2], 1e6 * cost[(long)(0.99 * (double)cycles)], 1e6 * cost[cycles - 1],
           1e6 * clock_cost[cycles / 2], 1e6 * whole / (double)cycles, !healthy);
    free(cost);
    free(clock_cost);
    return 0;
}
