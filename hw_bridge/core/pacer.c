/* The run's shared clock: hilcore.h's pacer section (rt.py's Pacer, in C). */
#include <math.h>
#include <stdlib.h>
#include <time.h>

#include "hilcore.h"

struct HcPacer {
    double period, deadline, spin, unpaced_timeout;
    int paced, has_t0;
    double t0;
    long cycle;
    long first_sync_k;
    double first_sync_t;
    double *starts;
    long *misses;
    long capacity, n_starts, n_misses;
    long last_miss;     /* the cycle of the last miss, -1: none */
};

HC_API HcPacer *hc_pacer_new(double period, double deadline, double spin, int paced, double unpaced_timeout,
                             long capacity)
{
    HcPacer *p = calloc(1, sizeof *p);
    if (!p) return NULL;
    p->starts = calloc((size_t)(capacity > 0 ? capacity : 1), sizeof *p->starts);
    p->misses = calloc((size_t)(capacity > 0 ? capacity : 1), sizeof *p->misses);
    if (!p->starts || !p->misses) {
        hc_pacer_free(p);
        return NULL;
    }
    p->period = period, p->deadline = deadline, p->spin = spin, p->paced = paced;
    p->unpaced_timeout = unpaced_timeout, p->capacity = capacity;
    p->cycle = -1, p->first_sync_k = -1, p->last_miss = -1;
    return p;
}

static void keep_start(HcPacer *p, double t)
{
    if (p->n_starts < p->capacity) p->starts[p->n_starts++] = t;
}

static void sleep_until(double t)
{
    struct timespec ts;
    ts.tv_sec = (time_t)floor(t);
    ts.tv_nsec = (long)((t - floor(t)) * 1e9);
    if (ts.tv_nsec >= 1000000000L) ts.tv_sec++, ts.tv_nsec -= 1000000000L;
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) != 0) {} /* EINTR: sleep on to the same time */
}

HC_API int hc_pacer_wait(HcPacer *p, long k)
{
    double now, target;
    if (k == p->cycle) return p->last_miss != k;
    p->cycle = k;
    now = hc_now();
    if (!p->has_t0) p->t0 = now - (double)k * p->period, p->has_t0 = 1;
    if (!p->paced) {
        keep_start(p, now);
        return 1;
    }
    target = p->t0 + (double)k * p->period;
    if (target - now > p->spin) sleep_until(target - p->spin);
    while ((now = hc_now()) < target) {}
    keep_start(p, now);
    if (now - target > p->deadline * p->period) {
        if (p->n_misses < p->capacity) p->misses[p->n_misses++] = k;
        p->last_miss = k;
        if (now - target > p->period) p->t0 = now - (double)k * p->period; /* skip the lost slots */
        return 0;
    }
    return 1;
}

HC_API double hc_pacer_synced(HcPacer *p, long k, double t)
{
    if (p->first_sync_k != k) p->first_sync_k = k, p->first_sync_t = t;
    return t - p->first_sync_t;
}

HC_API double hc_pacer_deadline(const HcPacer *p, long k, double offset)
{
    if (!p->paced) return hc_now() + p->unpaced_timeout;
    return p->t0 + ((double)k + p->deadline) * p->period + offset;
}

HC_API long hc_pacer_starts(const HcPacer *p, const double **starts) { *starts = p->starts; return p->n_starts; }
HC_API long hc_pacer_misses(const HcPacer *p, const long **misses) { *misses = p->misses; return p->n_misses; }
HC_API long hc_pacer_cycle(const HcPacer *p) { return p->cycle; }

HC_API void hc_pacer_free(HcPacer *p)
{
    if (!p) return;
    free(p->starts);
    free(p->misses);
    free(p);
}
