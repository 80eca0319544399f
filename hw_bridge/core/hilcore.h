/* The HIL cycle core: one bus's 1 kHz cycle outside the Python interpreter (issue 28).
 *
 * Python (hw_bridge/runtime) keeps everything that is not the cycle: configuration by
 * SDO through canopen, NMT, the CiA 402 start-up and safe-stop sequences, supervision
 * reports and the observers. The core does, per cycle and bus: SYNC, the drives' RPDOs
 * and the bridge's heartbeat (transport.c, buscycle.c), the TPDOs, heartbeats, EMCY and
 * the force frame until the bus's deadline, and the watchdogs that must act within the
 * cycle (watchdogs.c), with the bounds and reasons of hw_bridge/runtime/safety.py.
 * Events go to Python through a single-producer single-consumer ring (HcRing).
 *
 * Time is CLOCK_MONOTONIC in seconds, the clock of Python's time.perf_counter on Linux,
 * so that the core's times and the Python side's compare directly.
 *
 * hw_bridge/core/__init__.py mirrors these structs with ctypes: change both together. */
#ifndef HILCORE_H
#define HILCORE_H

#include <stddef.h>
#include <stdint.h>

#define HC_MAX_DRIVES 8
#define HC_MAX_OWN 32     /* COB-IDs one bridge sends on a bus (SYNC, RPDOs, heartbeat) */
#define HC_MAX_EMCY 8     /* EMCY frames kept per cycle (more are counted, not kept) */
#define HC_MAX_FORCE 3

#ifndef HC_API
#define HC_API __attribute__((visibility("default")))
#endif

/* ------------------------------------------------------------------ transport.c */
/* One CAN frame (classic CAN, 11-bit or 29-bit id); t: CLOCK_MONOTONIC s of its receipt. */
typedef struct {
    uint32_t id;
    uint8_t len;
    uint8_t extended;
    uint8_t error_frame;
    uint8_t data[8];
    double t;
} HcFrame;

typedef struct HcTransport HcTransport;

/* python-can's udp_multicast, on the wire the same (one msgpack map per datagram), so
 * that the simulated exoskeleton and canopen's stack on python-can stay as they are.
 * group: an IPv4 multicast address; rcvbuf: SO_RCVBUF bytes (0: the system's).
 * NULL on failure, with the reason in err. */
HC_API HcTransport *hc_open_udp(const char *group, int port, int rcvbuf, char *err, size_t n_err);
/* A SocketCAN raw socket on interface `ifname` (the real arm). */
HC_API HcTransport *hc_open_socketcan(const char *ifname, char *err, size_t n_err);
/* 0, or -errno (the frame did not go out). */
HC_API int hc_send(HcTransport *tr, const HcFrame *frame);
/* 1: a frame in *frame; 0: none by `deadline` (a deadline already past: only what is
 * queued); -errno on a failing socket; -EBADMSG for a datagram that is no frame. */
HC_API int hc_recv(HcTransport *tr, HcFrame *frame, double deadline);
HC_API void hc_close(HcTransport *tr);
HC_API double hc_now(void);
/* SocketCAN's frame conversion, exported for its tests (no bus here): `can_frame` is a
 * struct can_frame (linux/can.h). pack: its size, or -EINVAL (n too small, len > 8);
 * unpack: 0, or -EBADMSG (not its size, a remote frame, len > 8). */
HC_API int hc_socketcan_pack(const HcFrame *frame, void *can_frame, size_t n);
HC_API int hc_socketcan_unpack(const void *can_frame, size_t n, HcFrame *frame);

/* ------------------------------------------------------------------ buscycle.c */
/* One bus's frames (hw_bridge/runtime/cycle.py's BusCycle; protocol/pdo.py's layout). */
typedef struct {
    int n;                                   /* drives on the bus */
    uint8_t node_id[HC_MAX_DRIVES];
    uint32_t rpdo_cob[HC_MAX_DRIVES];        /* controlword u16 + target torque i16 per-mille, little endian */
    uint32_t motion_cob[HC_MAX_DRIVES];      /* position i32 + velocity i32 (counts) */
    uint32_t status_cob[HC_MAX_DRIVES];      /* statusword u16 + torque actual i16 */
    int status_start[HC_MAX_DRIVES];         /* pdo.status_start: 0 = every SYNC, else the counter it is due at */
    int counter_max;                         /* SYNC counter 1..counter_max (pdo.sync_overflow) */
    uint32_t sensor_cob;
    int sensor_len;
    uint32_t heartbeat_cob;                  /* 0x700 + the bridge's id; its one data byte is NMT operational (5) */
    double heartbeat_period;                 /* s */
    uint32_t own_cob[HC_MAX_OWN];            /* frames with these ids received are the bus's echo: dropped */
    int n_own;
} HcBusLayout;

/* What one cycle received by its deadline. */
typedef struct {
    int motion_ok[HC_MAX_DRIVES];
    int32_t position[HC_MAX_DRIVES], velocity[HC_MAX_DRIVES];
    int status_ok[HC_MAX_DRIVES];            /* due and received this cycle */
    uint16_t statusword[HC_MAX_DRIVES];
    int16_t torque_actual[HC_MAX_DRIVES];
    int sensor_ok;
    uint8_t sensor[8];
    int send_error;                          /* 0, or -errno of the cycle's first failed send */
    int send_error_what;                     /* HC_SENT_* of that send */
    long sync;                               /* SYNCs sent on the bus up to this cycle's; -1: its SYNC failed */
    double t_sync;                           /* when its SYNC left */
    double latency;                          /* SYNC to the last frame received, s; -1: nothing received */
    int missed;                              /* an expected frame was still missing at the deadline */
    int n_emcy;                              /* EMCY frames this cycle (n_emcy > HC_MAX_EMCY: the rest counted only) */
    uint8_t emcy_drive[HC_MAX_EMCY];         /* drive index */
    uint16_t emcy_code[HC_MAX_EMCY];
    uint8_t emcy_register[HC_MAX_EMCY];
} HcCycleRx;

enum { HC_SENT_SYNC = 0, HC_SENT_RPDO = 1, HC_SENT_HEARTBEAT = 2 };

/* The bus's running counts and the drives' heartbeats (kept across cycles). */
typedef struct {
    long syncs_sent, failed_sends, missed_cycles, bad_frames, echoes_dropped, other_frames, bad_datagrams;
    double heartbeat_sent;                   /* when the bridge's last heartbeat left; -inf: never */
    double drive_heartbeat_t[HC_MAX_DRIVES]; /* the drive's last heartbeat; -inf: none */
    uint8_t drive_heartbeat_state[HC_MAX_DRIVES];
    double drive_heartbeat_gap[HC_MAX_DRIVES]; /* the longest interval between two of its heartbeats, s */
} HcBusStats;

typedef struct HcBus HcBus;
/* The bus takes the transport over (hc_bus_free closes it). */
HC_API HcBus *hc_bus_new(const HcBusLayout *layout, HcTransport *tr);
/* SYNC for cycle k (counter k % counter_max + 1), then, with permille != NULL, every
 * drive's RPDO (controlword, permille[i]), then, if the SYNC and RPDOs went out and a
 * heartbeat period has passed since the last, the bridge's heartbeat. */
HC_API void hc_bus_send(HcBus *bus, long k, uint16_t controlword, const int16_t *permille);
/* The cycle's frames until all expected are in or `deadline` passes (at once when the
 * cycle's SYNC failed: nothing answers it). Frames left from an earlier cycle are late:
 * dropped at the next hc_bus_send. */
HC_API void hc_bus_collect(HcBus *bus, double deadline, HcCycleRx *rx);
HC_API void hc_bus_stats(const HcBus *bus, HcBusStats *stats);
HC_API void hc_bus_free(HcBus *bus);

/* ------------------------------------------------------------------ watchdogs.c */
/* One DBC signal, Intel (little-endian) byte order. */
typedef struct {
    int start_bit, length, is_signed;
    double scale, offset;
} HcSignal;

/* safety.py's Watchdogs and Supervisor: bounds from protocol/config.py's SafetyConfig. */
typedef struct {
    int n;
    uint8_t node_id[HC_MAX_DRIVES];
    double max_torque[HC_MAX_DRIVES];        /* N.m at the joint */
    int tpdo_missing_cycles, sensor_missing_cycles, stall_cycles, overrun_cycles, stop_cycles;
    double heartbeat_timeout;                /* s */
    int n_force;
    HcSignal force[HC_MAX_FORCE];
    int has_counter, has_status;
    HcSignal counter, status;
    double max_force;                        /* N */
} HcWatchdogSpec;

/* Event kinds: safety.py's, by number; the Python side formats each event's detail from
 * its numbers with safety.py's own words. */
enum {
    HC_EV_DEADLINE_OVERRUN = 1, HC_EV_BARRIER_VIOLATION, HC_EV_TORQUE_REJECTED, HC_EV_SEND_ERROR,
    HC_EV_TPDO_MISSING, HC_EV_DRIVE_FAULT, HC_EV_HEARTBEAT_LOST, HC_EV_EMCY,
    HC_EV_SENSOR_IMPLAUSIBLE, HC_EV_SENSOR_STALLED, HC_EV_SENSOR_MISSING
};

/* One event: `trip` 1 if it began the safe stop; `bound` the consecutive cycles counted
 * (0: an event that is not counted). The numbers, by kind:
 * TORQUE_REJECTED: index = joint (0-based), value[0] = the torque command;
 * SEND_ERROR: code = -errno, index = HC_SENT_*;
 * TPDO_MISSING, DRIVE_FAULT, HEARTBEAT_LOST, EMCY: index = drive (0-based);
 *   DRIVE_FAULT: code = statusword; HEARTBEAT_LOST: value[0] = age s (-1: never heard),
 *   code = -1, or the NMT state of a drive heard but not operational;
 *   EMCY: code = error code, value[0] = error register;
 * SENSOR_IMPLAUSIBLE: value[0..2] = force N, code = status;
 * SENSOR_STALLED: code = counter. */
typedef struct {
    long cycle;
    int kind;
    int trip;
    int bound;
    int index;
    long code;
    double value[HC_MAX_FORCE];
} HcEvent;

/* Single-producer (the cycle) single-consumer (Python) ring of events, lock-free:
 * head and tail are C11 atomics in watchdogs.c; a full ring counts what it drops. */
#define HC_RING_EVENTS 4096

typedef struct HcWatchdogs HcWatchdogs;
HC_API HcWatchdogs *hc_wd_new(const HcWatchdogSpec *spec);
/* safety.Watchdogs.command: the torque cycle k may send (1, in tau_out), or 0 for quick
 * stop with zero torque (a trip now or earlier). */
HC_API int hc_wd_command(HcWatchdogs *wd, long k, int on_time, const double *tau, double violation, double *tau_out);
/* safety.Watchdogs.received: what cycle k received (statusword: each drive's latest,
 * stats: the bus's heartbeats), at time `now`. 1 if force_out holds a force to publish,
 * 0 to keep the last one. */
HC_API int hc_wd_received(HcWatchdogs *wd, long k, const HcCycleRx *rx, const uint16_t *statusword,
                          const HcBusStats *stats, double now, double *force_out);
HC_API int hc_wd_tripped(const HcWatchdogs *wd);      /* 1 once a trip began the safe stop */
/* Moves up to `max` events from the ring to `out`; returns how many. */
HC_API int hc_wd_drain(HcWatchdogs *wd, HcEvent *out, int max);
HC_API long hc_wd_dropped(const HcWatchdogs *wd);     /* events lost to a full ring */
HC_API void hc_wd_free(HcWatchdogs *wd);

#endif
