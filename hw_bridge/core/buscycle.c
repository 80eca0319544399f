/* One bus's frame cycle (hilcore.h, "buscycle.c"): what hw_bridge/runtime/cycle.py's
 * BusCycle sends and collects, frame for frame, with its counts. */
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "hilcore.h"

#define SYNC_COB_ID 0x080u
#define EMCY_BASE 0x080u      /* CiA 301: EMCY = 0x080 + node id */
#define HEARTBEAT_BASE 0x700u
#define NMT_OPERATIONAL 5
#define MOTION_LEN 8          /* pdo.MOTION.bytes */
#define STATUS_LEN 4          /* pdo.STATUS.bytes */
#define EMCY_LEN 8            /* canopen's EMCY_STRUCT "<HB5s" takes exactly 8 */
#define NMT_STATE_MASK 0x7f   /* a heartbeat's toggle bit is no state (canopen masks it too) */

/* what a cycle awaits, one bit each */
#define MOTION_BIT(i) (1u << (i))
#define STATUS_BIT(i) (1u << (HC_MAX_DRIVES + (i)))
#define SENSOR_BIT (1u << (2 * HC_MAX_DRIVES))

struct HcBus {
    HcBusLayout layout;
    HcTransport *tr;
    HcBusStats stats;
    long k;                 /* the current cycle */
    unsigned due;           /* STATUS_BITs due this cycle */
    unsigned pending;       /* frames of the current cycle still awaited */
    HcCycleRx rx;           /* what the current cycle has received so far */
    double t_last;          /* receipt of the cycle's last frame taken; -inf: none */
    int n_emcy;             /* EMCY frames since the last collect */
    uint8_t emcy_drive[HC_MAX_EMCY];
    uint16_t emcy_code[HC_MAX_EMCY];
    uint8_t emcy_register[HC_MAX_EMCY];
    long fail_first, fail_cycles;  /* injected send errors (sim/faults.py's send_errors) */
    int has_counter;        /* the force frame's counter is expected (hc_bus_expect_counter) */
    HcSignal counter;
    long counter_offset;
};

HC_API HcBus *hc_bus_new(const HcBusLayout *layout, HcTransport *tr)
{
    if (layout == NULL || tr == NULL || layout->n < 0 || layout->n > HC_MAX_DRIVES || layout->n_own < 0
        || layout->n_own > HC_MAX_OWN || layout->counter_max < 1 || layout->sensor_len < 0 || layout->sensor_len > 8)
        return NULL;
    HcBus *bus = calloc(1, sizeof *bus);
    if (bus == NULL)
        return NULL;
    bus->layout = *layout;
    bus->tr = tr;
    bus->stats.heartbeat_sent = -INFINITY;
    for (int i = 0; i < HC_MAX_DRIVES; i++)
        bus->stats.drive_heartbeat_t[i] = -INFINITY;
    bus->t_last = -INFINITY;
    bus->rx.sync = -1;
    return bus;
}

HC_API void hc_bus_expect_counter(HcBus *bus, const HcSignal *counter, long offset)
{
    bus->has_counter = counter != NULL && offset >= 0;
    if (bus->has_counter) {
        bus->counter = *counter;
        bus->counter_offset = offset;
    }
}

/* A force frame whose counter is not the current cycle's (hc_bus_expect_counter): most
 * often the answer to the cycle before, late. Taken as this cycle's, it would complete the
 * window while this cycle's answer is still on its way, which then comes after the next
 * SYNC and completes that window too: a cascade of frames one cycle old that only ended
 * at sensor_missing_cycles (issue 28's one-arm stops). */
static int stale_count(const HcBus *bus, const HcFrame *f)
{
    return bus->has_counter && bus->rx.sync >= 0
        && hc_counter_offset((long)hc_signal_value(&bus->counter, f->data), bus->rx.sync) != bus->counter_offset;
}

static int is_own(const HcBus *bus, uint32_t id)
{
    for (int i = 0; i < bus->layout.n_own; i++)
        if (bus->layout.own_cob[i] == id)
            return 1;
    return 0;
}

/* A frame of a watched id: taken into the current cycle if it has the right length and
 * `current` (a frame read at the next send is late: dropped with its cycle). One that is
 * not `own` (an earlier cycle's, by its counter) is taken only while the cycle still awaits
 * its own, and does not end that wait. */
static int watched(HcBus *bus, const HcFrame *f, int length, unsigned bit, int current, int own)
{
    if (f->len != length) {
        bus->stats.bad_frames++;  /* no frame (the watchdog sees it as missing) */
        return 0;
    }
    if (!current || !(own || bus->pending & bit))
        return 0;
    if (own)
        bus->pending &= ~bit;
    if (f->t > bus->t_last)
        bus->t_last = f->t;
    return 1;
}

static void drive_heartbeat(HcBus *bus, int i, const HcFrame *f)
{
    if (f->len < 1) {
        bus->stats.bad_frames++;
        return;
    }
    HcBusStats *s = &bus->stats;
    if (s->drive_heartbeat_t[i] > -INFINITY && f->t - s->drive_heartbeat_t[i] > s->drive_heartbeat_gap[i])
        s->drive_heartbeat_gap[i] = f->t - s->drive_heartbeat_t[i];  /* drive.py's _on_heartbeat */
    s->drive_heartbeat_t[i] = f->t;
    s->drive_heartbeat_state[i] = f->data[0] & NMT_STATE_MASK;
}

static void emcy(HcBus *bus, int i, const HcFrame *f)
{
    if (f->len != EMCY_LEN) {
        bus->stats.bad_frames++;
        return;
    }
    if (bus->n_emcy < HC_MAX_EMCY) {
        bus->emcy_drive[bus->n_emcy] = (uint8_t)i;
        bus->emcy_code[bus->n_emcy] = (uint16_t)(f->data[0] | f->data[1] << 8);
        bus->emcy_register[bus->n_emcy] = f->data[2];
    }
    bus->n_emcy++;
}

static int32_t le32(const uint8_t *d) { return (int32_t)((uint32_t)d[0] | (uint32_t)d[1] << 8 | (uint32_t)d[2] << 16 | (uint32_t)d[3] << 24); }
static uint16_t le16(const uint8_t *d) { return (uint16_t)(d[0] | d[1] << 8); }

/* One received frame, by id (transport.EchoFilter, then canopen's subscriptions, which
 * match the id alone and skip error frames). */
static void dispatch(HcBus *bus, const HcFrame *f, int current)
{
    const HcBusLayout *L = &bus->layout;
    if (f->error_frame) {
        bus->stats.other_frames++;
        return;
    }
    if (is_own(bus, f->id)) {
        bus->stats.echoes_dropped++;
        return;
    }
    HcCycleRx *rx = &bus->rx;
    if (f->id == L->sensor_cob) {
        if (watched(bus, f, L->sensor_len, SENSOR_BIT, current, !stale_count(bus, f))) {
            rx->sensor_ok = 1;
            memcpy(rx->sensor, f->data, (size_t)L->sensor_len);
        }
        return;
    }
    for (int i = 0; i < L->n; i++) {
        if (f->id == L->motion_cob[i]) {
            if (watched(bus, f, MOTION_LEN, MOTION_BIT(i), current, 1)) {
                rx->motion_ok[i] = 1;
                rx->position[i] = le32(f->data);
                rx->velocity[i] = le32(f->data + 4);
            }
            return;
        }
        if (f->id == L->status_cob[i]) {
            if (!(bus->due & STATUS_BIT(i)) && f->len == STATUS_LEN)
                bus->stats.other_frames++;  /* not due this cycle: not its status */
            else if (watched(bus, f, STATUS_LEN, STATUS_BIT(i), current, 1)) {
                rx->status_ok[i] = 1;
                rx->statusword[i] = le16(f->data);
                rx->torque_actual[i] = (int16_t)le16(f->data + 2);
            }
            return;
        }
        if (f->id == HEARTBEAT_BASE + L->node_id[i]) {
            drive_heartbeat(bus, i, f);
            return;
        }
        if (f->id == EMCY_BASE + L->node_id[i]) {
            emcy(bus, i, f);
            return;
        }
    }
    bus->stats.other_frames++;
}

/* The current cycle's frames until all are in or `deadline` passes; or, not `current`,
 * what is queued (late frames, dropped). A failing socket ends it (the cycle then
 * misses what it awaited). */
static void receive(HcBus *bus, double deadline, int current)
{
    HcFrame f;
    while (!current || bus->pending) {
        if (current && hc_now() > deadline)
            return;  /* as cycle.py's _pump: a passed deadline reads nothing more */
        int rc = hc_recv(bus->tr, &f, deadline);
        if (rc == 1)
            dispatch(bus, &f, current);
        else if (rc == -EBADMSG)
            bus->stats.bad_datagrams++;
        else
            return;
    }
}

static int send_frame(HcBus *bus, uint32_t id, const uint8_t *data, int len, int what)
{
    HcFrame f = {.id = id, .len = (uint8_t)len};
    memcpy(f.data, data, (size_t)len);
    int injected = bus->k >= bus->fail_first && bus->k < bus->fail_first + bus->fail_cycles;
    int rc = injected ? -EIO : hc_send(bus->tr, &f);
    if (rc == 0)
        return 1;
    bus->stats.failed_sends++;
    if (bus->rx.send_error == 0) {
        bus->rx.send_error = rc;
        bus->rx.send_error_what = what;
    }
    return 0;
}

HC_API void hc_bus_send(HcBus *bus, long k, uint16_t controlword, const int16_t *permille)
{
    const HcBusLayout *L = &bus->layout;
    receive(bus, -INFINITY, 0);  /* frames that came after the last deadline are late */
    uint8_t counter = (uint8_t)(k >= 0 ? k % L->counter_max + 1 : 1);
    bus->k = k;
    bus->due = 0;
    for (int i = 0; i < L->n; i++)
        if (L->status_start[i] == 0 || L->status_start[i] == counter)
            bus->due |= STATUS_BIT(i);
    bus->pending = SENSOR_BIT | bus->due;
    for (int i = 0; i < L->n; i++)
        bus->pending |= MOTION_BIT(i);
    memset(&bus->rx, 0, sizeof bus->rx);
    bus->t_last = -INFINITY;
    double t_sync = bus->rx.t_sync = hc_now();
    if (send_frame(bus, SYNC_COB_ID, &counter, 1, HC_SENT_SYNC))
        bus->rx.sync = ++bus->stats.syncs_sent;
    else
        bus->rx.sync = -1;
    if (permille == NULL)
        return;
    for (int i = 0; i < L->n; i++) {  /* pdo.COMMAND's codec: "<Hh" */
        uint16_t p = (uint16_t)permille[i];
        uint8_t rpdo[4] = {(uint8_t)controlword, (uint8_t)(controlword >> 8), (uint8_t)p, (uint8_t)(p >> 8)};
        send_frame(bus, L->rpdo_cob[i], rpdo, sizeof rpdo, HC_SENT_RPDO);
    }
    /* by time (cycles may stretch), and only after a SYNC and RPDOs that went out (cycle.py) */
    uint8_t operational = NMT_OPERATIONAL;
    if (bus->rx.send_error == 0 && t_sync - bus->stats.heartbeat_sent >= L->heartbeat_period
        && send_frame(bus, L->heartbeat_cob, &operational, 1, HC_SENT_HEARTBEAT))
        bus->stats.heartbeat_sent = t_sync;
}

HC_API void hc_bus_collect(HcBus *bus, double deadline, HcCycleRx *rx)
{
    /* a run cycle whose SYNC did not go out: at once, since nothing answers it */
    if (!(bus->k >= 0 && bus->rx.sync < 0))
        receive(bus, deadline, 1);
    bus->rx.missed = bus->pending != 0;
    if (bus->rx.missed && bus->k >= 0)
        bus->stats.missed_cycles++;
    bus->rx.latency = bus->t_last > -INFINITY ? bus->t_last - bus->rx.t_sync : -1.0;
    bus->rx.n_emcy = bus->n_emcy;
    int kept = bus->n_emcy < HC_MAX_EMCY ? bus->n_emcy : HC_MAX_EMCY;
    memcpy(bus->rx.emcy_drive, bus->emcy_drive, (size_t)kept);
    memcpy(bus->rx.emcy_code, bus->emcy_code, (size_t)kept * sizeof bus->emcy_code[0]);
    memcpy(bus->rx.emcy_register, bus->emcy_register, (size_t)kept);
    bus->n_emcy = 0;
    *rx = bus->rx;
}

HC_API void hc_bus_seed_heartbeat(HcBus *bus, int drive, double t, uint8_t state)
{
    if (drive < 0 || drive >= bus->layout.n)
        return;
    bus->stats.drive_heartbeat_t[drive] = t;
    bus->stats.drive_heartbeat_state[drive] = state;
}

HC_API void hc_bus_inject_send_errors(HcBus *bus, long first, long cycles)
{
    bus->fail_first = first;
    bus->fail_cycles = cycles;
}

HC_API void hc_bus_stats(const HcBus *bus, HcBusStats *stats)
{
    *stats = bus->stats;
}

HC_API void hc_bus_free(HcBus *bus)
{
    if (bus == NULL)
        return;
    hc_close(bus->tr);
    free(bus);
}
