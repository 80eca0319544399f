/* The watchdogs that act within the cycle: hw_bridge/runtime/safety.py's Watchdogs and
 * Supervisor in C, with its bounds, its order of checks and its reasons (as numbers:
 * hw_bridge/core/watchdogs.py words them with safety.py's own functions).
 *
 * Every check counts consecutive bad cycles per kind; the first bad cycle of a bound > 1
 * is noted, the cycle that reaches the bound trips; the first trip begins the safe stop
 * and later ones are recorded. Events leave through a lock-free single-producer
 * (the cycle) single-consumer (Python) ring that never blocks the producer: a full
 * ring drops the new event and counts it. */
#include <math.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>

#include "hilcore.h"

#define NMT_OPERATIONAL 5
#define FAULT_BIT 0x0008u /* statusword bit 3: FAULT and FAULT REACTION ACTIVE (CiA 402) */

/* The consecutive-cycle counters, one per kind; the drives' TPDOs one each. */
enum { RUN_OVERRUN, RUN_SEND, RUN_STALLED, RUN_SENSOR_MISSING, RUN_TPDO0, RUN_KINDS = RUN_TPDO0 + HC_MAX_DRIVES };

struct HcWatchdogs {
    HcWatchdogSpec spec;
    atomic_int tripped; /* the cycle sets it, Python may read it at any time */
    int runs[RUN_KINDS];
    int has_last_counter, has_counter_offset, has_resumed_offset, has_offset_candidate;
    long last_counter, counter_offset, resumed_offset, offset_candidate;
    /* the ring: head (next to write) only the producer stores, tail (next to read) only
     * the consumer; both run on without wrapping, so head - tail is the fill */
    _Atomic unsigned long head, tail;
    _Atomic long dropped;
    HcEvent ring[HC_RING_EVENTS];
};

static void push(HcWatchdogs *wd, const HcEvent *ev)
{
    unsigned long head = atomic_load_explicit(&wd->head, memory_order_relaxed);
    unsigned long tail = atomic_load_explicit(&wd->tail, memory_order_acquire);
    if (head - tail >= HC_RING_EVENTS) {
        atomic_fetch_add_explicit(&wd->dropped, 1, memory_order_relaxed);
        return;
    }
    wd->ring[head % HC_RING_EVENTS] = *ev;
    atomic_store_explicit(&wd->head, head + 1, memory_order_release);
}

static HcEvent event(long cycle, int kind, int index)
{
    HcEvent ev;
    memset(&ev, 0, sizeof ev);
    ev.cycle = cycle;
    ev.kind = kind;
    ev.index = index;
    return ev;
}

/* Supervisor.note: an event that does not stop the arm. */
static void note(HcWatchdogs *wd, HcEvent ev)
{
    ev.trip = 0;
    ev.bound = 0;
    push(wd, &ev);
}

/* Supervisor.trip: the first trip wins, later ones are recorded. `bound` > 0: a count's. */
static void trip(HcWatchdogs *wd, HcEvent ev, int bound)
{
    ev.trip = !atomic_load_explicit(&wd->tripped, memory_order_relaxed);
    ev.bound = bound;
    atomic_store_explicit(&wd->tripped, 1, memory_order_relaxed);
    push(wd, &ev);
}

/* Supervisor.count: trip once the kind has been bad for `bound` consecutive cycles. */
static void count(HcWatchdogs *wd, int run, int bad, int bound, HcEvent ev)
{
    if (!bad) {
        wd->runs[run] = 0;
        return;
    }
    int n = ++wd->runs[run];
    if (n == 1 && bound > 1)
        note(wd, ev);
    if (n == bound)
        trip(wd, ev, bound);
}

/* One DBC signal of an 8-byte frame, Intel byte order: bit b is data[b / 8] >> (b % 8).
 * raw * scale + offset in doubles, rounded after each operation as cantools' Python is
 * (ISO -std=c11 keeps GCC from fusing them). */
double hc_signal_value(const HcSignal *s, const uint8_t *data)
{
    uint64_t frame = 0;
    for (int i = 0; i < 8; i++)
        frame |= (uint64_t)data[i] << (8 * i);
    uint64_t raw = s->length >= 64 ? frame >> s->start_bit : (frame >> s->start_bit) & ((UINT64_C(1) << s->length) - 1);
    if (s->is_signed && s->length < 64 && (raw >> (s->length - 1)) & 1)
        return (double)(int64_t)(raw | ~((UINT64_C(1) << s->length) - 1)) * s->scale + s->offset;
    if (s->is_signed)
        return (double)(int64_t)raw * s->scale + s->offset;
    return (double)raw * s->scale + s->offset;
}

/* A signal within the 8 bytes of a classic CAN frame. */
static int signal_fits(const HcSignal *s)
{
    return s->start_bit >= 0 && s->length >= 1 && s->start_bit + s->length <= 64;
}

/* NULL for a spec the core cannot hold (hw_bridge/core/watchdogs.py says why first). */
HC_API HcWatchdogs *hc_wd_new(const HcWatchdogSpec *spec)
{
    if (spec->n < 0 || spec->n > HC_MAX_DRIVES || spec->n_force < 0 || spec->n_force > HC_MAX_FORCE)
        return NULL;
    for (int j = 0; j < spec->n_force; j++)
        if (!signal_fits(&spec->force[j]))
            return NULL;
    if ((spec->has_counter && !signal_fits(&spec->counter)) || (spec->has_status && !signal_fits(&spec->status)))
        return NULL;
    HcWatchdogs *wd = calloc(1, sizeof *wd);
    if (wd == NULL)
        return NULL;
    wd->spec = *spec;
    atomic_init(&wd->tripped, 0);
    atomic_init(&wd->head, 0);
    atomic_init(&wd->tail, 0);
    atomic_init(&wd->dropped, 0);
    return wd;
}

HC_API int hc_wd_command(HcWatchdogs *wd, long k, int on_time, const double *tau, double violation, double *tau_out)
{
    const HcWatchdogSpec *s = &wd->spec;
    count(wd, RUN_OVERRUN, !on_time, s->overrun_cycles, event(k, HC_EV_DEADLINE_OVERRUN, 0));
    if (atomic_load_explicit(&wd->tripped, memory_order_relaxed))
        return 0;
    if (violation > 0.5) { /* NaN is no violation, as in safety.py */
        trip(wd, event(k, HC_EV_BARRIER_VIOLATION, 0), 0);
        return 0;
    }
    for (int i = 0; i < s->n; i++) {
        if (!isfinite(tau[i]) || fabs(tau[i]) > s->max_torque[i]) {
            HcEvent ev = event(k, HC_EV_TORQUE_REJECTED, i);
            ev.value[0] = tau[i];
            trip(wd, ev, 0);
            return 0;
        }
    }
    memcpy(tau_out, tau, sizeof *tau * (size_t)s->n);
    return 1;
}

static void heartbeat(HcWatchdogs *wd, long k, int i, const HcBusStats *stats, double now)
{
    double seen = stats->drive_heartbeat_t[i];
    int never = isinf(seen) && seen < 0;
    HcEvent ev = event(k, HC_EV_HEARTBEAT_LOST, i);
    if (never || now - seen > wd->spec.heartbeat_timeout) {
        ev.code = -1;
        ev.value[0] = never ? -1.0 : now - seen;
        trip(wd, ev, 0);
    } else if (stats->drive_heartbeat_state[i] != NMT_OPERATIONAL) {
        ev.code = stats->drive_heartbeat_state[i];
        trip(wd, ev, 0);
    }
}

/* safety.Watchdogs._force_frame */
static int force_frame(HcWatchdogs *wd, long k, const HcCycleRx *rx, double *force_out)
{
    const HcWatchdogSpec *s = &wd->spec;
    int valid = rx->sensor_ok, publish = 0;
    if (valid) {
        double force[HC_MAX_FORCE];
        int plausible = 1;
        for (int j = 0; j < s->n_force; j++) {
            force[j] = hc_signal_value(&s->force[j], rx->sensor);
            plausible &= fabs(force[j]) <= s->max_force; /* NaN fails it too */
        }
        long counter = s->has_counter ? (long)hc_signal_value(&s->counter, rx->sensor) : -1;
        long status = s->has_status ? (long)hc_signal_value(&s->status, rx->sensor) : 0;
        if (status || !plausible) {
            HcEvent ev = event(k, HC_EV_SENSOR_IMPLAUSIBLE, 0);
            ev.code = status;
            memcpy(ev.value, force, sizeof *force * (size_t)s->n_force);
            trip(wd, ev, 0);
        } else {
            memcpy(force_out, force, sizeof *force * (size_t)s->n_force);
            publish = 1;
        }
        if (s->has_counter) {
            /* the counter advances once per SYNC sent; see safety.py for the stall and
             * late logic, and for the offset a resumed sensor comes back on */
            int stalled = wd->has_last_counter && counter == wd->last_counter;
            wd->last_counter = counter;
            wd->has_last_counter = 1;
            int late = rx->sync < 0;
            if (!late) {
                long offset = hc_counter_offset(counter, rx->sync);
                if (stalled) {
                    wd->resumed_offset = offset;
                    wd->has_resumed_offset = 1;
                } else {
                    if (wd->has_resumed_offset && offset == wd->resumed_offset) {
                        wd->counter_offset = offset;
                        wd->has_counter_offset = 1;
                    } else if (!wd->has_counter_offset) {  /* learnt from two fresh frames that agree */
                        if (wd->has_offset_candidate && offset == wd->offset_candidate) {
                            wd->counter_offset = offset;
                            wd->has_counter_offset = 1;
                        }
                        wd->offset_candidate = offset;
                        wd->has_offset_candidate = 1;
                    }
                    wd->has_resumed_offset = 0;
                    late = wd->has_counter_offset && offset != wd->counter_offset;
                }
            }
            HcEvent ev = event(k, HC_EV_SENSOR_STALLED, 0);
            ev.code = counter;
            count(wd, RUN_STALLED, stalled, s->stall_cycles, ev);
            valid = !late;
        }
    }
    count(wd, RUN_SENSOR_MISSING, !valid, s->sensor_missing_cycles, event(k, HC_EV_SENSOR_MISSING, 0));
    return publish;
}

HC_API void hc_wd_expect_counter(const HcWatchdogs *wd, HcBus *bus)
{
    hc_bus_expect_counter(bus, wd->spec.has_counter ? &wd->spec.counter : NULL,
                          wd->has_counter_offset ? wd->counter_offset : -1);
}

HC_API void hc_wd_trip(HcWatchdogs *wd, long k, int kind)
{
    trip(wd, event(k, kind, 0), 0);
}

HC_API int hc_wd_received(HcWatchdogs *wd, long k, const HcCycleRx *rx, const uint16_t *statusword,
                          const HcBusStats *stats, double now, double *force_out)
{
    const HcWatchdogSpec *s = &wd->spec;
    HcEvent send = event(k, HC_EV_SEND_ERROR, rx->send_error_what);
    send.code = rx->send_error;
    count(wd, RUN_SEND, rx->send_error != 0, s->tpdo_missing_cycles, send);
    int kept = rx->n_emcy < HC_MAX_EMCY ? rx->n_emcy : HC_MAX_EMCY;
    for (int i = 0; i < s->n; i++) {
        count(wd, RUN_TPDO0 + i, !rx->motion_ok[i], s->tpdo_missing_cycles, event(k, HC_EV_TPDO_MISSING, i));
        if (statusword[i] & FAULT_BIT) {
            HcEvent ev = event(k, HC_EV_DRIVE_FAULT, i);
            ev.code = statusword[i];
            trip(wd, ev, 0);
        }
        heartbeat(wd, k, i, stats, now);
        for (int e = 0; e < kept; e++) {
            if (rx->emcy_drive[e] == i && rx->emcy_code[e]) { /* code 0: error reset, no error */
                HcEvent ev = event(k, HC_EV_EMCY, i);
                ev.code = rx->emcy_code[e];
                ev.value[0] = rx->emcy_register[e];
                trip(wd, ev, 0);
            }
        }
    }
    if (rx->n_emcy > HC_MAX_EMCY) {
        /* EMCY frames counted but not kept: their codes are unknown, so they may be faults */
        HcEvent ev = event(k, HC_EV_EMCY, -1);
        ev.code = rx->n_emcy;
        trip(wd, ev, 0);
    }
    return force_frame(wd, k, rx, force_out);
}

HC_API int hc_wd_tripped(const HcWatchdogs *wd)
{
    return atomic_load_explicit(&wd->tripped, memory_order_relaxed);
}

HC_API int hc_wd_drain(HcWatchdogs *wd, HcEvent *out, int max)
{
    unsigned long tail = atomic_load_explicit(&wd->tail, memory_order_relaxed);
    unsigned long head = atomic_load_explicit(&wd->head, memory_order_acquire);
    int n = 0;
    for (; n < max && tail != head; n++, tail++)
        out[n] = wd->ring[tail % HC_RING_EVENTS];
    atomic_store_explicit(&wd->tail, tail, memory_order_release);
    return n;
}

HC_API long hc_wd_dropped(const HcWatchdogs *wd)
{
    return atomic_load_explicit(&wd->dropped, memory_order_relaxed);
}

HC_API void hc_wd_free(HcWatchdogs *wd)
{
    free(wd);
}
