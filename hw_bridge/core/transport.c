/* The core's two transports (hilcore.h, "transport.c"): python-can's udp_multicast on
 * the wire, and SocketCAN raw sockets for the real arm. Send and receive use only the
 * buffers allocated at open: nothing is allocated per frame. */
#include <errno.h>
#include <math.h>
#include <poll.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <arpa/inet.h>
#include <net/if.h>
#include <netinet/in.h>
#include <sys/ioctl.h>
#include <sys/socket.h>

#include <linux/can.h>
#include <linux/can/raw.h>

#include "hilcore.h"

/* A classic frame's map is under 200 bytes (python-can receives up to 4096): a longer
 * datagram is no frame of ours. */
#define DATAGRAM_MAX 1024
#define TX_MAX 256  /* what one frame's map or struct can_frame takes, with room */
/* Datagrams taken per receive call (recvmmsg): a cycle's echoes and answers mostly come
 * together, and each system call costs the cycle CPU time. */
#define RX_BATCH 16

enum { KIND_UDP, KIND_SOCKETCAN };

struct HcTransport {
    int kind;
    int fd;
    struct sockaddr_in group;   /* udp: where frames go */
    uint8_t rx[RX_BATCH][DATAGRAM_MAX];
    struct iovec rx_iov[RX_BATCH];
    struct mmsghdr rx_msg[RX_BATCH];
    int rx_count, rx_next;      /* datagrams of the last batch, and the next one to hand out */
    double rx_t;                /* when the batch was read */
};

static void set_error(char *err, size_t n_err, const char *fmt, ...)
{
    if (err == NULL || n_err == 0)
        return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, n_err, fmt, ap);
    va_end(ap);
}

static HcTransport *transport_new(int kind, int fd)
{
    HcTransport *tr = calloc(1, sizeof *tr);
    if (tr == NULL)
        return NULL;
    tr->kind = kind;
    tr->fd = fd;
    for (int i = 0; i < RX_BATCH; i++) {
        tr->rx_iov[i] = (struct iovec){.iov_base = tr->rx[i], .iov_len = sizeof tr->rx[i]};
        tr->rx_msg[i].msg_hdr = (struct msghdr){.msg_iov = &tr->rx_iov[i], .msg_iovlen = 1};
    }
    return tr;
}

/* ------------------------------------------------------------------ msgpack, for one map */
/* python-can's utils.pack_message: msgpack.packb(dict, use_bin_type=True) of these keys in
 * this order; its unpack_message takes them in any order (Message(**map)). */

typedef struct {
    uint8_t *p, *end;
} Writer;

static int put(Writer *w, const void *src, size_t n)
{
    if ((size_t)(w->end - w->p) < n)
        return -1;
    memcpy(w->p, src, n);
    w->p += n;
    return 0;
}

static int put_byte(Writer *w, uint8_t b) { return put(w, &b, 1); }

static int put_be(Writer *w, uint8_t tag, uint64_t v, int bytes)
{
    uint8_t out[9] = {tag};
    for (int i = 0; i < bytes; i++)
        out[1 + i] = (uint8_t)(v >> (8 * (bytes - 1 - i)));
    return put(w, out, (size_t)bytes + 1);
}

static int put_key(Writer *w, const char *key)
{
    size_t n = strlen(key);  /* every key is shorter than 32: a fixstr */
    return put_byte(w, (uint8_t)(0xa0 | n)) || put(w, key, n);
}

static int put_uint(Writer *w, uint32_t v)  /* msgpack's smallest form, as msgpack-python packs */
{
    if (v < 0x80)
        return put_byte(w, (uint8_t)v);
    if (v <= 0xff)
        return put_be(w, 0xcc, v, 1);
    if (v <= 0xffff)
        return put_be(w, 0xcd, v, 2);
    return put_be(w, 0xce, v, 4);
}

static int put_bool(Writer *w, int b) { return put_byte(w, b ? 0xc3 : 0xc2); }

static int put_double(Writer *w, double d)
{
    uint64_t bits;
    memcpy(&bits, &d, sizeof bits);
    return put_be(w, 0xcb, bits, 8);
}

/* The datagram's length, or -1 if it does not fit. */
static long udp_pack(const HcFrame *f, uint8_t *out, size_t n)
{
    Writer w = {out, out + n};
    int len = f->len > 8 ? 8 : f->len;
    int fail = put_byte(&w, 0x80 | 11)
        || put_key(&w, "timestamp") || put_double(&w, hc_now())
        || put_key(&w, "arbitration_id") || put_uint(&w, f->id)
        || put_key(&w, "is_extended_id") || put_bool(&w, f->extended)
        || put_key(&w, "is_remote_frame") || put_bool(&w, 0)
        || put_key(&w, "is_error_frame") || put_bool(&w, f->error_frame)
        || put_key(&w, "channel") || put_byte(&w, 0xc0)
        || put_key(&w, "dlc") || put_uint(&w, (uint32_t)len)
        || put_key(&w, "data") || put_be(&w, 0xc4, (uint64_t)len, 1) || put(&w, f->data, (size_t)len)
        || put_key(&w, "is_fd") || put_bool(&w, 0)
        || put_key(&w, "bitrate_switch") || put_bool(&w, 0)
        || put_key(&w, "error_state_indicator") || put_bool(&w, 0);
    return fail ? -1 : (long)(w.p - out);
}

typedef struct {
    const uint8_t *p, *end;
} Reader;

/* One msgpack scalar: its kind and, for numbers and bools, its value (integers exact in
 * `i` when they fit an int64); strings and bins by pointer and length. 0, or -1 for
 * anything else (arrays, maps, ext, a truncated value). */
enum { V_NIL, V_BOOL, V_INT, V_FLOAT, V_STR, V_BIN };
typedef struct {
    int kind;
    int64_t i;
    double f;
    const uint8_t *s;
    size_t n;
} Value;

static int take(Reader *r, size_t n, const uint8_t **at)
{
    if ((size_t)(r->end - r->p) < n)
        return -1;
    *at = r->p;
    r->p += n;
    return 0;
}

static int take_be(Reader *r, int bytes, uint64_t *v)
{
    const uint8_t *at;
    if (take(r, (size_t)bytes, &at))
        return -1;
    *v = 0;
    for (int i = 0; i < bytes; i++)
        *v = (*v << 8) | at[i];
    return 0;
}

static int take_blob(Reader *r, int length_bytes, int kind, Value *v)
{
    uint64_t n;
    if (take_be(r, length_bytes, &n) || take(r, (size_t)n, &v->s))
        return -1;
    v->kind = kind;
    v->n = (size_t)n;
    return 0;
}

static int take_value(Reader *r, Value *v)
{
    const uint8_t *at;
    uint64_t u;
    if (take(r, 1, &at))
        return -1;
    uint8_t tag = *at;
    if (tag < 0x80 || tag >= 0xe0) {
        v->kind = V_INT;  /* positive and negative fixint */
        v->i = tag < 0x80 ? (int64_t)tag : (int64_t)(int8_t)tag;
        return 0;
    }
    if ((tag & 0xe0) == 0xa0) {
        v->kind = V_STR;
        v->n = tag & 0x1f;
        return take(r, v->n, &v->s);
    }
    switch (tag) {
    case 0xc0: v->kind = V_NIL; return 0;
    case 0xc2: case 0xc3: v->kind = V_BOOL; v->i = tag == 0xc3; return 0;
    case 0xc4: return take_blob(r, 1, V_BIN, v);
    case 0xc5: return take_blob(r, 2, V_BIN, v);
    case 0xc6: return take_blob(r, 4, V_BIN, v);
    case 0xd9: return take_blob(r, 1, V_STR, v);
    case 0xda: return take_blob(r, 2, V_STR, v);
    case 0xdb: return take_blob(r, 4, V_STR, v);
    case 0xca: {
        if (take_be(r, 4, &u))
            return -1;
        uint32_t bits = (uint32_t)u;
        float f;
        memcpy(&f, &bits, sizeof f);
        v->kind = V_FLOAT;
        v->f = f;
        return 0;
    }
    case 0xcb:
        if (take_be(r, 8, &u))
            return -1;
        v->kind = V_FLOAT;
        memcpy(&v->f, &u, sizeof v->f);
        return 0;
    case 0xcc: case 0xcd: case 0xce: case 0xcf: {
        int bytes = 1 << (tag - 0xcc);
        if (take_be(r, bytes, &u) || u > INT64_MAX)
            return -1;
        v->kind = V_INT;
        v->i = (int64_t)u;
        return 0;
    }
    case 0xd0: case 0xd1: case 0xd2: case 0xd3: {
        int bytes = 1 << (tag - 0xd0);
        if (take_be(r, bytes, &u))
            return -1;
        int shift = 64 - 8 * bytes;  /* sign-extend from `bytes` */
        v->kind = V_INT;
        v->i = shift ? (int64_t)(u << shift) >> shift : (int64_t)u;
        return 0;
    }
    default:
        return -1;
    }
}

static int key_is(const Value *k, const char *name)
{
    return k->kind == V_STR && k->n == strlen(name) && memcmp(k->s, name, k->n) == 0;
}

static int truthy(const Value *v) { return (v->kind == V_BOOL || v->kind == V_INT) && v->i != 0; }

/* A classic CAN frame from one datagram: 0, or -EBADMSG for one that is no such map
 * (and for CAN FD and remote frames, which HcFrame cannot hold). */
static int udp_unpack(const uint8_t *d, size_t n, HcFrame *f)
{
    Reader r = {d, d + n};
    const uint8_t *at;
    if (take(&r, 1, &at))
        return -EBADMSG;
    size_t entries;
    uint64_t u;
    if ((*at & 0xf0) == 0x80)
        entries = *at & 0x0f;
    else if (*at == 0xde && take_be(&r, 2, &u) == 0)
        entries = (size_t)u;
    else
        return -EBADMSG;
    int have_id = 0, dlc = -1;
    memset(f, 0, sizeof *f);
    for (size_t e = 0; e < entries; e++) {
        Value k, v;
        if (take_value(&r, &k) || take_value(&r, &v))
            return -EBADMSG;
        if (key_is(&k, "arbitration_id")) {
            if (v.kind != V_INT || v.i < 0 || v.i > 0x1fffffff)
                return -EBADMSG;
            f->id = (uint32_t)v.i;
            have_id = 1;
        } else if (key_is(&k, "is_extended_id")) {
            f->extended = (uint8_t)truthy(&v);
        } else if (key_is(&k, "is_error_frame")) {
            f->error_frame = (uint8_t)truthy(&v);
        } else if (key_is(&k, "is_remote_frame") || key_is(&k, "is_fd")) {
            if (truthy(&v))
                return -EBADMSG;
        } else if (key_is(&k, "dlc")) {
            if (v.kind != V_INT || v.i < 0 || v.i > 8)
                return -EBADMSG;
            dlc = (int)v.i;
        } else if (key_is(&k, "data")) {
            if ((v.kind != V_BIN && v.kind != V_NIL) || (v.kind == V_BIN && v.n > 8))
                return -EBADMSG;
            f->len = v.kind == V_BIN ? (uint8_t)v.n : 0;
            if (f->len)
                memcpy(f->data, v.s, f->len);
        }
    }
    if (!have_id || r.p != r.end || (!f->extended && f->id > 0x7ff))
        return -EBADMSG;
    if (dlc >= 0 && dlc != f->len)  /* python-can's Message(check=True) refuses it too */
        return -EBADMSG;
    return 0;
}

/* ------------------------------------------------------------------ udp_multicast */
HC_API HcTransport *hc_open_udp(const char *group, int port, int rcvbuf, char *err, size_t n_err)
{
    struct in_addr addr;
    if (inet_pton(AF_INET, group, &addr) != 1 || !IN_MULTICAST(ntohl(addr.s_addr))) {
        set_error(err, n_err, "udp_multicast %s: not an IPv4 multicast address", group);
        return NULL;
    }
    if (port <= 0 || port > 65535) {
        set_error(err, n_err, "udp_multicast %s:%d: no such port", group, port);
        return NULL;
    }
    int fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (fd < 0) {
        set_error(err, n_err, "udp_multicast %s:%d: socket: %s", group, port, strerror(errno));
        return NULL;
    }
    /* python-can's _create_socket: TTL (hop limit 1), shared address and port, bound to
     * the port on any interface, member of the group on any interface */
    int one = 1, ttl = 1;
    struct sockaddr_in bound = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port),
                                .sin_addr.s_addr = htonl(INADDR_ANY)};
    struct ip_mreq membership = {.imr_multiaddr = addr, .imr_interface.s_addr = htonl(INADDR_ANY)};
    const char *step = NULL;
    if (setsockopt(fd, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof ttl))
        step = "IP_MULTICAST_TTL";
    else if (setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one))
        step = "SO_REUSEADDR";
    else if (setsockopt(fd, SOL_SOCKET, SO_REUSEPORT, &one, sizeof one))
        step = "SO_REUSEPORT";
    else if (rcvbuf > 0 && setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf))
        step = "SO_RCVBUF";
    else if (bind(fd, (struct sockaddr *)&bound, sizeof bound))
        step = "bind";
    else if (setsockopt(fd, IPPROTO_IP, IP_ADD_MEMBERSHIP, &membership, sizeof membership))
        step = "IP_ADD_MEMBERSHIP";
    HcTransport *tr = step == NULL ? transport_new(KIND_UDP, fd) : NULL;
    if (tr == NULL) {
        set_error(err, n_err, "udp_multicast %s:%d: %s: %s", group, port, step ? step : "calloc",
                  strerror(step ? errno : ENOMEM));
        close(fd);
        return NULL;
    }
    tr->group = (struct sockaddr_in){.sin_family = AF_INET, .sin_port = htons((uint16_t)port), .sin_addr = addr};
    return tr;
}

/* ------------------------------------------------------------------ SocketCAN */
/* struct can_frame from HcFrame: the flags in the id's top bits (linux/can.h). */
HC_API int hc_socketcan_pack(const HcFrame *f, void *out, size_t n)
{
    if (n < sizeof(struct can_frame) || f->len > CAN_MAX_DLEN)
        return -EINVAL;
    struct can_frame cf;
    memset(&cf, 0, sizeof cf);
    if (f->error_frame)
        cf.can_id = (f->id & CAN_ERR_MASK) | CAN_ERR_FLAG;
    else if (f->extended)
        cf.can_id = (f->id & CAN_EFF_MASK) | CAN_EFF_FLAG;
    else
        cf.can_id = f->id & CAN_SFF_MASK;
    cf.len = f->len;
    memcpy(cf.data, f->data, f->len);
    memcpy(out, &cf, sizeof cf);
    return (int)sizeof cf;
}

/* HcFrame from struct can_frame: 0, or -EBADMSG (a remote frame, or a length past 8). */
HC_API int hc_socketcan_unpack(const void *in, size_t n, HcFrame *f)
{
    struct can_frame cf;
    if (n != sizeof cf)
        return -EBADMSG;
    memcpy(&cf, in, sizeof cf);
    if ((cf.can_id & CAN_RTR_FLAG) || cf.len > CAN_MAX_DLEN)
        return -EBADMSG;
    memset(f, 0, sizeof *f);
    f->error_frame = (cf.can_id & CAN_ERR_FLAG) != 0;
    f->extended = !f->error_frame && (cf.can_id & CAN_EFF_FLAG) != 0;
    f->id = cf.can_id & (f->error_frame ? CAN_ERR_MASK : f->extended ? CAN_EFF_MASK : CAN_SFF_MASK);
    f->len = cf.len;
    memcpy(f->data, cf.data, cf.len);
    return 0;
}

HC_API HcTransport *hc_open_socketcan(const char *ifname, char *err, size_t n_err)
{
    if (strlen(ifname) >= IFNAMSIZ) {
        set_error(err, n_err, "SocketCAN %s: interface name longer than %d", ifname, IFNAMSIZ - 1);
        return NULL;
    }
    int fd = socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
    if (fd < 0) {
        set_error(err, n_err, "SocketCAN %s: socket(AF_CAN, SOCK_RAW, CAN_RAW): %s", ifname, strerror(errno));
        return NULL;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    memcpy(ifr.ifr_name, ifname, strlen(ifname));
    can_err_mask_t errors = CAN_ERR_MASK;  /* error frames too: bus-off and the like reach the cycle */
    const char *step = NULL;
    if (ioctl(fd, SIOCGIFINDEX, &ifr))
        step = "no such interface (SIOCGIFINDEX)";
    else if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &errors, sizeof errors))
        step = "CAN_RAW_ERR_FILTER";
    else {
        struct sockaddr_can where = {.can_family = AF_CAN, .can_ifindex = ifr.ifr_ifindex};
        if (bind(fd, (struct sockaddr *)&where, sizeof where))
            step = "bind";
    }
    HcTransport *tr = step == NULL ? transport_new(KIND_SOCKETCAN, fd) : NULL;
    if (tr == NULL) {
        set_error(err, n_err, "SocketCAN %s: %s: %s", ifname, step ? step : "calloc", strerror(step ? errno : ENOMEM));
        close(fd);
    }
    return tr;
}

/* ------------------------------------------------------------------ both */
/* Safe to call from several threads at once (the simulated exoskeleton's heartbeat
 * producers send beside its cycle): the datagram is built on the caller's stack. */
HC_API int hc_send(HcTransport *tr, const HcFrame *frame)
{
    uint8_t tx[TX_MAX];
    long n = tr->kind == KIND_UDP ? udp_pack(frame, tx, sizeof tx) : hc_socketcan_pack(frame, tx, sizeof tx);
    if (n < 0)
        return -EINVAL;
    ssize_t sent;
    do  /* never blocks the cycle: a full send queue is a failed send */
        sent = tr->kind == KIND_UDP
            ? sendto(tr->fd, tx, (size_t)n, MSG_DONTWAIT, (struct sockaddr *)&tr->group, sizeof tr->group)
            : send(tr->fd, tx, (size_t)n, MSG_DONTWAIT);
    while (sent < 0 && errno == EINTR);
    if (sent < 0)
        return -errno;
    return sent == n ? 0 : -EMSGSIZE;
}

/* What is left until `deadline`, for ppoll: zero once it has passed. */
static struct timespec remaining(double deadline)
{
    double left = deadline - hc_now();
    if (!(left > 0))
        return (struct timespec){0, 0};
    double whole = floor(left);
    return (struct timespec){(time_t)whole, (long)((left - whole) * 1e9)};
}

/* The next datagram of the batch as a frame: 1, or -EBADMSG. */
static int next_frame(HcTransport *tr, HcFrame *frame)
{
    const struct mmsghdr *m = &tr->rx_msg[tr->rx_next++];
    int rc = (m->msg_hdr.msg_flags & MSG_TRUNC) ? -EBADMSG  /* longer than any frame's map */
        : tr->kind == KIND_UDP ? udp_unpack(tr->rx[tr->rx_next - 1], m->msg_len, frame)
        : hc_socketcan_unpack(tr->rx[tr->rx_next - 1], m->msg_len, frame);
    frame->t = tr->rx_t;
    return rc == 0 ? 1 : rc;
}

HC_API int hc_recv(HcTransport *tr, HcFrame *frame, double deadline)
{
    for (;;) {
        if (tr->rx_next < tr->rx_count)
            return next_frame(tr, frame);
        int got = recvmmsg(tr->fd, tr->rx_msg, RX_BATCH, MSG_DONTWAIT, NULL);
        if (got > 0) {
            tr->rx_t = hc_now();
            tr->rx_count = got;
            tr->rx_next = 0;
            continue;
        }
        if (errno == EINTR)
            continue;
        if (errno != EAGAIN && errno != EWOULDBLOCK)
            return -errno;
        struct timespec wait = remaining(deadline);
        if (wait.tv_sec == 0 && wait.tv_nsec == 0)
            return 0;
        struct pollfd p = {.fd = tr->fd, .events = POLLIN};
        int ready = ppoll(&p, 1, &wait, NULL);
        if (ready < 0 && errno != EINTR)
            return -errno;
        if (ready > 0 && (p.revents & (POLLERR | POLLNVAL)) && !(p.revents & POLLIN))
            return p.revents & POLLNVAL ? -EBADF : -EIO;
    }
}

HC_API void hc_close(HcTransport *tr)
{
    if (tr == NULL)
        return;
    close(tr->fd);
    free(tr);
}
