/* One arm on one bus as a slot of the engine's native loop: hilcore.h's armslot section
 * (bridge.py's CanArm.begin_step / finish_step and the stop cycles of a trip, in C). */
#include <math.h>
#include <poll.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "hilcore.h"

#define FMI_OK 0
#define FMI_ERROR 3

struct HcArm {
    HcArmSpec spec;
    HcPacer *pacer;
    HcWatchdogs *wd;
    HcBus *bus;                 /* NULL until the arming hands the bus over */
    volatile int stop_request;  /* stepper.c ends the loop after the step that set it */
    double in[HC_MAX_DRIVES + 1];
    double q[HC_MAX_DRIVES], qd[HC_MAX_DRIVES], tau_applied[HC_MAX_DRIVES], f[HC_MAX_FORCE];
    double out[4 * HC_MAX_DRIVES + 4 + HC_MAX_FORCE];
    uint16_t statusword[HC_MAX_DRIVES];
    long last_cycle, cycles, stop_from;
    int stop_left, stopping, stopped, pending;
    double offset;              /* this bus's SYNC after the cycle's first, s */
    double cpu_begin;           /* the core's CPU time in this cycle's begin */
    double *cpu;                /* per cycle: begin + finish, thread CPU s */
    long n_cpu;
    double *latency;            /* per cycle that received anything: SYNC to its last frame, s */
    long n_latency;
    double *offsets;            /* per cycle: this bus's SYNC after the cycle's first, s */
    long n_offsets;
    long missed_run, missed_run_max;  /* consecutive cycles with an expected frame missing: now, longest */
    long stall_first, stall_cycles;  /* an injected loop stall (sim/faults.py's loop_stall) */
    int pidfd;                  /* the simulated exoskeleton's process (-1: none watched) */
    int process_ended;
    double stall_seconds;
};

static double thread_cpu(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

HC_API HcArm *hc_arm_new(const HcArmSpec *spec, HcPacer *pacer, HcWatchdogs *wd)
{
    HcArm *arm;
    if (spec->n < 1 || spec->n > HC_MAX_DRIVES || spec->nf < 0 || spec->nf > HC_MAX_FORCE || spec->capacity < 1)
        return NULL;
    arm = calloc(1, sizeof *arm);
    if (!arm) return NULL;
    arm->cpu = calloc((size_t)spec->capacity, sizeof *arm->cpu);
    arm->latency = calloc((size_t)spec->capacity, sizeof *arm->latency);
    arm->offsets = calloc((size_t)spec->capacity, sizeof *arm->offsets);
    if (!arm->cpu || !arm->latency || !arm->offsets) {
        hc_arm_free(arm);
        return NULL;
    }
    arm->spec = *spec;
    arm->pacer = pacer, arm->wd = wd;
    arm->last_cycle = -1, arm->stop_from = -1, arm->pidfd = -1;
    return arm;
}

HC_API void hc_arm_attach(HcArm *arm, HcBus *bus) { arm->bus = bus; }
HC_API const volatile int *hc_arm_stop_request(HcArm *arm) { return &arm->stop_request; }

HC_API void hc_arm_set_statusword(HcArm *arm, const uint16_t *statusword)
{
    memcpy(arm->statusword, statusword, (size_t)arm->spec.n * sizeof *statusword);
}

static void publish(HcArm *arm);

HC_API void hc_arm_set_measurement(HcArm *arm, const double *q, const double *qd, const double *f,
                                   const double *tau_applied)
{
    size_t n = (size_t)arm->spec.n;
    memcpy(arm->q, q, n * sizeof *q);
    memcpy(arm->qd, qd, n * sizeof *qd);
    memcpy(arm->f, f, (size_t)arm->spec.nf * sizeof *f);
    memcpy(arm->tau_applied, tau_applied, n * sizeof *tau_applied);
    publish(arm);
}

HC_API int hc_arm_set_real(void *instance, const unsigned int *vr, size_t n, const double *values)
{
    HcArm *arm = instance;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] > (unsigned)arm->spec.n) return FMI_ERROR;
        arm->in[vr[i]] = values[i];
    }
    return FMI_OK;
}

/* kinematics.py's planar_fk, operation for operation (its doc: chain.c's order) */
static void planar_fk(const HcArm *arm, double *x)
{
    double l1 = arm->spec.link[0], l2 = arm->spec.link[1];
    double c1 = cos(arm->q[0]), s1 = sin(arm->q[0]), c2 = cos(arm->q[1]), s2 = sin(arm->q[1]);
    double c12 = c1 * c2 - s1 * s2, s12 = s1 * c2 + c1 * s2;
    double elbow1 = c1 * l1, elbow2 = s1 * l1;
    double x1 = elbow1 + c12 * l2, x2 = elbow2 + s12 * l2;
    x[0] = x1, x[1] = x2;
    x[2] = -x2 * arm->qd[0] + -(x2 - elbow2) * arm->qd[1];
    x[3] = x1 * arm->qd[0] + (x1 - elbow1) * arm->qd[1];
}

/* bridge.py's _publish: the outputs in their value-reference order */
static void publish(HcArm *arm)
{
    int n = arm->spec.n, nf = arm->spec.nf, j = 2 * n;
    memcpy(arm->out, arm->q, (size_t)n * sizeof(double));
    memcpy(arm->out + n, arm->qd, (size_t)n * sizeof(double));
    if (arm->spec.planar) {
        planar_fk(arm, arm->out + j);
        j += 4;
    }
    memcpy(arm->out + j, arm->f, (size_t)nf * sizeof(double));
    memcpy(arm->out + j + nf, arm->tau_applied, (size_t)n * sizeof(double));
}

/* The stop's bookkeeping once the watchdogs tripped (safety.Supervisor.trip and
 * stop.StopSequence.stop_cycle_in_run): the stop cycles count from the trip's cycle. */
static void note_trip(HcArm *arm, long k)
{
    if (!arm->stopping && hc_wd_tripped(arm->wd)) {
        arm->stopping = 1;
        arm->stop_from = k;
        arm->stop_left = arm->spec.stop_cycles;
    }
}

static void finish(HcArm *arm);

HC_API int hc_arm_do_step(void *instance, double t, double h, int no_set_state_prior)
{
    HcArm *arm = instance;
    int16_t permille[HC_MAX_DRIVES];
    double tau[HC_MAX_DRIVES], t_sync;
    long k = lround(t / h);
    int i, on_time, torque;
    (void)no_set_state_prior;
    if (!arm->bus || arm->stopped) return FMI_ERROR; /* not armed (bridge.py: arm() first), or the stop is over */
    if (arm->pending) finish(arm);  /* a cycle whose outputs nothing read: its answers are still checked */
    arm->last_cycle = k;
    on_time = hc_pacer_wait(arm->pacer, k);
    arm->cpu_begin = thread_cpu();
    if (arm->pidfd >= 0 && !arm->process_ended) {  /* readable once the process has ended */
        struct pollfd p = {.fd = arm->pidfd, .events = POLLIN};
        if (poll(&p, 1, 0) > 0) {
            arm->process_ended = 1;
            hc_wd_trip(arm->wd, k, HC_EV_SIMULATOR_EXITED);
        }
    }
    torque = hc_wd_command(arm->wd, k, on_time, arm->in, arm->in[arm->spec.n], tau);
    note_trip(arm, k);
    for (i = 0; i < arm->spec.n; i++)  /* scaling.py's permille: round half to even, as Python's round */
        permille[i] = torque ? (int16_t)nearbyint(tau[i] / arm->spec.rated_joint[i] * 1000.0) : 0;
    hc_wd_expect_counter(arm->wd, arm->bus);  /* the offset the last cycle's frame kept or taught */
    t_sync = hc_now();
    hc_bus_send(arm->bus, k, torque ? arm->spec.cw_enabled : arm->spec.cw_quick_stop, permille);
    arm->offset = hc_pacer_synced(arm->pacer, k, t_sync);
    if (arm->n_offsets < arm->spec.capacity) arm->offsets[arm->n_offsets++] = arm->offset;
    arm->pending = 1;
    arm->cpu_begin = thread_cpu() - arm->cpu_begin;
    return FMI_OK;
}

/* finish_step: the cycle's answers until the bus's deadline, the watchdogs, the outputs */
static void finish(HcArm *arm)
{
    HcCycleRx rx;
    HcBusStats stats;
    double force[HC_MAX_FORCE], cpu0 = thread_cpu();
    long k = arm->last_cycle;
    int i, due;
    arm->pending = 0;
    hc_bus_collect(arm->bus, hc_pacer_deadline(arm->pacer, k, arm->offset), &rx);
    if (k > arm->cycles) arm->cycles = k;
    arm->missed_run = rx.missed ? arm->missed_run + 1 : 0;
    if (arm->missed_run > arm->missed_run_max) arm->missed_run_max = arm->missed_run;
    if (rx.latency >= 0 && arm->n_latency < arm->spec.capacity) arm->latency[arm->n_latency++] = rx.latency;
    for (i = 0; i < arm->spec.n; i++) {
        if (rx.motion_ok[i]) {
            arm->q[i] = rx.position[i] / arm->spec.counts_per_rad[i];
            arm->qd[i] = rx.velocity[i] / arm->spec.counts_per_rad[i];
        }
        if (rx.status_ok[i]) {
            arm->statusword[i] = rx.statusword[i];
            arm->tau_applied[i] = rx.torque_actual[i] * arm->spec.rated_joint[i] / 1000.0;
        }
    }
    hc_bus_stats(arm->bus, &stats);
    if (hc_wd_received(arm->wd, k, &rx, arm->statusword, &stats, hc_now(), force))
        memcpy(arm->f, force, (size_t)arm->spec.nf * sizeof *force);
    note_trip(arm, k);
    if (arm->stopping) {  /* a stop cycle counts only if its quick-stop RPDOs reached the bus */
        if (rx.send_error == 0) arm->stop_left--;
        due = arm->stop_left > 0 && arm->last_cycle - arm->stop_from < arm->spec.max_stop_attempts;
        if (!due) arm->stopped = 1, arm->stop_request = 1;
    }
    publish(arm);
    if (arm->n_cpu < arm->spec.capacity) arm->cpu[arm->n_cpu++] = arm->cpu_begin + thread_cpu() - cpu0;
    if (k >= arm->stall_first && k < arm->stall_first + arm->stall_cycles) {
        struct timespec ts;
        ts.tv_sec = (time_t)arm->stall_seconds;
        ts.tv_nsec = (long)((arm->stall_seconds - (double)ts.tv_sec) * 1e9);
        while (nanosleep(&ts, &ts) != 0) {}
    }
}

HC_API void hc_arm_watch_process(HcArm *arm, int pidfd) { arm->pidfd = pidfd; }

HC_API void hc_arm_inject_stall(HcArm *arm, long first, long cycles, double seconds)
{
    arm->stall_first = first, arm->stall_cycles = cycles, arm->stall_seconds = seconds;
}

HC_API int hc_arm_get_real(void *instance, const unsigned int *vr, size_t n, double *values)
{
    HcArm *arm = instance;
    size_t i, n_out = (size_t)(3 * arm->spec.n + arm->spec.nf + (arm->spec.planar ? 4 : 0));
    if (arm->pending) finish(arm);
    for (i = 0; i < n; i++) {
        if (vr[i] >= n_out) return FMI_ERROR;
        values[i] = arm->out[vr[i]];
    }
    return FMI_OK;
}

HC_API void hc_arm_state(const HcArm *arm, HcArmState *state)
{
    memset(state, 0, sizeof *state);
    state->last_cycle = arm->last_cycle, state->cycles = arm->cycles, state->stop_from = arm->stop_from;
    state->stop_left = arm->stop_left, state->stopping = arm->stopping, state->stopped = arm->stopped;
    state->armed = arm->bus != NULL, state->stop_request = arm->stop_request;
    state->missed_run_max = arm->missed_run_max;
    memcpy(state->q, arm->q, sizeof arm->q);
    memcpy(state->qd, arm->qd, sizeof arm->qd);
    memcpy(state->tau_applied, arm->tau_applied, sizeof arm->tau_applied);
    memcpy(state->f, arm->f, sizeof arm->f);
    memcpy(state->statusword, arm->statusword, sizeof arm->statusword);
}

HC_API long hc_arm_cpu(const HcArm *arm, const double **cpu) { *cpu = arm->cpu; return arm->n_cpu; }
HC_API long hc_arm_latency(const HcArm *arm, const double **latency) { *latency = arm->latency; return arm->n_latency; }
HC_API long hc_arm_offsets(const HcArm *arm, const double **offsets) { *offsets = arm->offsets; return arm->n_offsets; }

HC_API void hc_arm_free(HcArm *arm)
{
    if (!arm) return;
    free(arm->cpu);
    free(arm->latency);
    free(arm->offsets);
    free(arm);
}
