/* The simulated exoskeleton's run cycle: hilcore.h's device section (sim/exoskeleton.py's
 * _sync, _on_command, _advance and _measure, and sim/drive.py's on_rpdo, latch_torque,
 * position_counts and tpdo_frames, for drives in OPERATION ENABLED with no fault planned,
 * step for step). What this file does not do exactly as the Python device would, it
 * hands back to Python before doing any of it. */
#include <errno.h>
#include <math.h>
#include <string.h>

#include "hilcore.h"

#define SYNC_COB 0x080
#define FMI_WARNING 1

/* Python's round(): half to even, which nearbyint gives in the default rounding mode. */
static int counts(double rad, double per_rad, int32_t *out)
{
    double c = nearbyint(rad * per_rad);
    if (!(c >= -2147483648.0 && c < 2147483648.0))
        return 0;  /* beyond int32 (or not finite): position_counts raises; Python says so */
    *out = (int32_t)c;
    return 1;
}

static void put_le(uint8_t *p, int64_t value, int size)
{
    for (int i = 0; i < size; i++)
        p[i] = (uint8_t)((uint64_t)value >> (8 * i));
}

static int64_t get_le(const uint8_t *p, int size, int is_signed)
{
    uint64_t u = 0;
    for (int i = 0; i < size; i++)
        u |= (uint64_t)p[i] << (8 * i);
    if (is_signed && size < 8 && (u >> (8 * size - 1)) & 1)
        u |= ~(uint64_t)0 << (8 * size);
    return (int64_t)u;
}

/* cantools' encode of one Intel signal: raw = round((value - offset) / scale), its low
 * `length` bits at `start_bit` of the frame read as one little-endian integer. */
static void put_signal(const HcSignal *s, double value, uint64_t *bits)
{
    int64_t raw = (int64_t)nearbyint((value - s->offset) / s->scale);
    uint64_t mask = s->length >= 64 ? ~(uint64_t)0 : (((uint64_t)1 << s->length) - 1);
    *bits |= ((uint64_t)raw & mask) << s->start_bit;
}

HC_API int hc_device_sensor_frame(const HcDeviceSpec *spec, const double *force, long counter, uint8_t *data)
{
    uint64_t bits = 0;
    int status = 0;
    for (int j = 0; j < spec->nf; j++) {
        double f = force[j];
        if (fabs(f) > spec->full_scale) {  /* saturates, with the overload bit */
            status |= spec->overload;
            f = f < 0 ? -spec->full_scale : spec->full_scale;
        }
        put_signal(&spec->force[j], f, &bits);
    }
    if (spec->has_counter)
        put_signal(&spec->counter, (double)(counter % 256), &bits);
    if (spec->has_status)
        put_signal(&spec->status, (double)status, &bits);
    put_le(data, (int64_t)bits, spec->sensor_len);
    return spec->sensor_len;
}

static int own(const HcDeviceSpec *spec, uint32_t id)
{
    for (int i = 0; i < spec->n_own; i++)
        if (spec->own_cob[i] == id)
            return 1;
    return 0;
}

static void send_frame(HcDeviceState *st, HcTransport *tr, uint32_t cob, const uint8_t *data, int len)
{
    HcFrame f = {.id = cob, .len = (uint8_t)len};
    memcpy(f.data, data, (size_t)len);
    int status = hc_send(tr, &f);
    if (status) {  /* a simulated device that cannot send is silent (Python logs the count) */
        st->send_failures++;
        st->send_error = status;
    }
}

/* _measure's checks: every drive can report its joint in counts and the force is finite. */
static int reportable(const HcDeviceSpec *spec)
{
    const HcPhysics *ph = &spec->physics;
    int32_t c;
    for (int i = 0; i < spec->n; i++)
        if (!counts(ph->signals[ph->q_index[i]], spec->counts_per_rad[i], &c)
            || !counts(ph->signals[ph->qd_index[i]], spec->counts_per_rad[i], &c))
            return 0;
    for (int j = 0; j < spec->nf; j++)
        if (!isfinite(ph->signals[ph->f_index[j]]))
            return 0;
    return 1;
}

/* _advance: the torques the drives hold (latch_torque) on the arm's inputs, one step. */
static int advance(const HcDeviceSpec *spec, HcDeviceState *st)
{
    const HcPhysics *ph = &spec->physics;
    for (int i = 0; i < spec->n; i++) {
        int32_t limit = spec->max_torque[i], target = st->target[i];
        st->applied[i] = spec->enabled[i] ? (target < -limit ? -limit : target > limit ? limit : target) : 0;
        /* applied * rated / 1e6 * gear, as Python evaluates it (the product is an exact integer) */
        st->tau[i] = (double)((int64_t)st->applied[i] * spec->rated_torque[i]) / 1e6 * spec->gear[i];
    }
    int status = ph->set_real(ph->arm, ph->tau_vr, (size_t)spec->n, st->tau);
    st->step_failed_in_set = status > FMI_WARNING;
    if (!st->step_failed_in_set)
        status = ph->run(ph->slots, ph->n_slots, ph->signals, st->step, 1, ph->h, ph->jacobi, NULL, 0, NULL,
                         ph->failure, NULL, ph->ops, ph->n_ops);
    if (status > FMI_WARNING) {
        st->step_status = status;
        return HC_DEV_STEP_FAILED;
    }
    st->step++;
    st->advanced = 1;
    return reportable(spec) ? 0 : HC_DEV_MEASURE;
}

static int all_fresh(const HcDeviceSpec *spec, const HcDeviceState *st)
{
    for (int i = 0; i < spec->n; i++)
        if (!st->fresh[i])
            return 0;
    return 1;
}

/* One TPDO's data (tpdo_frames: the mapped objects' bytes end to end). */
static int tpdo_data(const HcDeviceSpec *spec, const HcDeviceState *st, int drive, const HcTpdo *p, uint8_t *data)
{
    const HcPhysics *ph = &spec->physics;
    int len = 0;
    for (int e = 0; e < p->n; e++) {
        const HcTpdoEntry *en = &p->entry[e];
        int32_t c = 0;
        if (en->source == HC_SRC_CONST) {
            memcpy(data + len, en->value, (size_t)en->size);
        } else {
            if (en->source == HC_SRC_POSITION)
                counts(ph->signals[ph->q_index[drive]], spec->counts_per_rad[drive], &c);
            else if (en->source == HC_SRC_VELOCITY)
                counts(ph->signals[ph->qd_index[drive]], spec->counts_per_rad[drive], &c);
            else
                c = st->applied[drive];
            put_le(data + len, c, en->size);
        }
        len += en->size;
    }
    return len;
}

static void log_row(const HcDeviceSpec *spec, HcDeviceState *st, double t, double sent, int counter, long k)
{
    const HcPhysics *ph = &spec->physics;
    int n = spec->n;
    double *row = spec->log + st->log_rows * HC_DEV_LOG_WIDTH(n, spec->nf);
    row[0] = (double)st->syncs, row[1] = t, row[2] = sent, row[3] = counter, row[4] = (double)k;
    for (int i = 0; i < n; i++) {
        row[5 + i] = st->tau[i];
        row[5 + n + i] = st->applied[i];
        row[5 + 2 * n + i] = st->target[i];
        row[5 + 3 * n + i] = ph->signals[ph->q_index[i]];
    }
    for (int j = 0; j < spec->nf; j++)
        row[5 + 4 * n + j] = ph->signals[ph->f_index[j]];
    st->log_rows++;
}

/* _sync with every drive enabled and no fault due: the run begins at the first such SYNC
 * (run cycle 0); the held torque acts if no command came since the last SYNC, then the
 * drives' TPDOs due at this counter and the force frame go out. */
static int on_sync(const HcDeviceSpec *spec, HcDeviceState *st, HcTransport *tr, const HcFrame *f)
{
    double t = hc_now();
    int counter = f->len ? f->data[0] : 0;
    long k = st->cycle;
    int status;
    st->syncs++;
    st->started = 1;
    if (!st->advanced && (status = advance(spec, st)))
        return status;
    st->advanced = 0;
    for (int i = 0; i < spec->n; i++)
        st->fresh[i] = 0;
    uint8_t data[HC_MAX_DRIVES * HC_DEV_MAX_PDO][8], sensor[8];
    uint32_t cob[HC_MAX_DRIVES * HC_DEV_MAX_PDO];
    int len[HC_MAX_DRIVES * HC_DEV_MAX_PDO], n_frames = 0;
    for (int i = 0; i < spec->n; i++)
        for (int p = 0; p < spec->n_tpdo[i]; p++) {
            const HcTpdo *pdo = &spec->tpdo[i][p];
            if (pdo->trans == 0 || pdo->trans > 240)
                continue;  /* acyclic or event-driven: not used on this bus */
            if (pdo->trans > 1 && (counter - pdo->start) % pdo->trans)
                continue;  /* every trans-th SYNC, from the SYNC whose counter is the start value */
            cob[n_frames] = pdo->cob;
            len[n_frames] = tpdo_data(spec, st, i, pdo, data[n_frames]);
            n_frames++;
        }
    double force[HC_MAX_FORCE];
    for (int j = 0; j < spec->nf; j++)
        force[j] = spec->physics.signals[spec->physics.f_index[j]];
    st->sensor_counter++;  /* one sample per SYNC */
    int sensor_len = hc_device_sensor_frame(spec, force, st->sensor_counter, sensor);
    st->cycle++;
    for (int i = 0; i < n_frames; i++)
        send_frame(st, tr, cob[i], data[i], len[i]);
    send_frame(st, tr, spec->sensor_cob, sensor, sensor_len);
    memcpy(st->last_sensor, sensor, (size_t)sensor_len);
    st->last_sensor_len = sensor_len;
    log_row(spec, st, t, hc_now(), counter, k);
    return 0;
}

/* The RPDO `p` of drive `i`: 1 if it is Python's (a command other than the steady one),
 * else taken; once every drive has its command the physics runs ahead to the next SYNC. */
static int on_rpdo(const HcDeviceSpec *spec, HcDeviceState *st, int i, const HcRpdo *p, const HcFrame *f,
                   int *status)
{
    *status = 0;
    if (f->len == p->length) {  /* another length is ignored, as CiA 301 requires */
        int offset = 0;
        for (int e = 0; e < p->n; e++) {
            if (p->dest[e] == HC_DST_CONTROLWORD
                && get_le(f->data + offset, p->size[e], 0) != (int64_t)spec->controlword[i])
                return 1;
            offset += p->size[e];
        }
        offset = 0;
        for (int e = 0; e < p->n; e++) {
            if (p->dest[e] == HC_DST_TARGET_TORQUE)
                st->target[i] = (int32_t)get_le(f->data + offset, p->size[e], 1);
            offset += p->size[e];
        }
    }
    st->fresh[i] = 1;
    if (st->started && !st->advanced && all_fresh(spec, st))
        *status = advance(spec, st);
    return 0;
}

HC_API int hc_device_serve(const HcDeviceSpec *spec, HcDeviceState *st, HcTransport *tr, double deadline,
                           const volatile int *interrupt, HcFrame *frame)
{
    /* woken at least this often to look at *interrupt, with nothing on the bus */
    const double poll = 0.002;
    for (;;) {
        if (*interrupt)
            return HC_DEV_INTERRUPTED;
        if (st->log_rows >= spec->log_capacity)
            return HC_DEV_LOG_FULL;
        double now = hc_now();
        if (now >= deadline)
            return HC_DEV_TIMEOUT;
        int got = hc_recv(tr, frame, now + poll < deadline ? now + poll : deadline);
        if (got == -EBADMSG || got == 0)
            continue;  /* a datagram that is no frame is dropped, as the Python bus does */
        if (got < 0)
            return got;
        if (frame->extended || frame->error_frame || own(spec, frame->id))
            continue;  /* the bus's echo of the device's own frames */
        if (spec->heartbeat_cob && frame->id == spec->heartbeat_cob) {
            st->master_heartbeat_t = hc_now();  /* the drives' consumers read it before they fire */
            continue;
        }
        if (frame->id == SYNC_COB) {
            /* a fault acts in this cycle, or the state (Python's, before the first call) is not one the
             * drives can report: Python's SYNC handler does it, and raises what it raises */
            if (st->cycle >= spec->python_cycle || (st->advanced && !reportable(spec)))
                return HC_DEV_FRAME;
            int status = on_sync(spec, st, tr, frame);
            if (status)
                return status;
            continue;
        }
        int mine = 0;
        for (int i = 0; i < spec->n && !mine; i++)
            for (int p = 0; p < spec->n_rpdo[i] && !mine; p++)
                if (spec->rpdo[i][p].cob == frame->id) {
                    int status;
                    mine = 1;
                    if (on_rpdo(spec, st, i, &spec->rpdo[i][p], frame, &status))
                        return HC_DEV_FRAME;
                    if (status)
                        return status;
                }
        if (!mine)
            return HC_DEV_FRAME;
    }
}
