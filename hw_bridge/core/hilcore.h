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
/* One DBC signal, Intel (little-endian) byte order. */
typedef struct {
    int start_bit, length, is_signed;
    double scale, offset;
} HcSignal;
/* The signal's value in an 8-byte frame (watchdogs.c): raw * scale + offset, as cantools. */
double hc_signal_value(const HcSignal *s, const uint8_t *data);
/* The force frame's counter runs mod 256; its offset from the SYNCs sent (safety.py's). */
#define HC_COUNTER_MODULUS 256
static inline long hc_counter_offset(long counter, long sync)
{
    return ((counter - sync) % HC_COUNTER_MODULUS + HC_COUNTER_MODULUS) % HC_COUNTER_MODULUS;
}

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
/* The force frame's counter as the supervision expects it in the cycles sent from now on:
 * `offset` = counter - SYNCs sent, mod 256 (the watchdogs' learnt offset; -1: none yet, or
 * counter NULL: the frame has no counter). A force frame whose counter is off it is not
 * this cycle's (an earlier cycle's, late; or a stalled sensor's): it does not complete the
 * cycle, which waits on for this cycle's frame until the deadline, and it is the cycle's
 * force frame only if none of the right count comes (the watchdogs then see it late). */
HC_API void hc_bus_expect_counter(HcBus *bus, const HcSignal *counter, long offset);
HC_API void hc_bus_stats(const HcBus *bus, HcBusStats *stats);
/* Drive `drive`'s last heartbeat before the bus was handed over (canopen's, during the
 * arming): the watchdogs' heartbeat check goes on from it. */
HC_API void hc_bus_seed_heartbeat(HcBus *bus, int drive, double t, uint8_t state);
/* A fault for the tests (sim/faults.py's send_errors): every send of cycles [first, first
 * + cycles) fails with -EIO, as a bus whose controller refuses them. */
HC_API void hc_bus_inject_send_errors(HcBus *bus, long first, long cycles);
HC_API void hc_bus_free(HcBus *bus);

/* ------------------------------------------------------------------ watchdogs.c */

/* safety.py's Watchdogs and Supervisor: bounds from protocol/config.py's SafetyConfig. */
typedef struct {
    int n;
    uint8_t node_id[HC_MAX_DRIVES];
    double max_torque[HC_MAX_DRIVES];        /* N.m at the joint */
    int tpdo_missing_cycles, sensor_missing_cycles, stall_cycles, overrun_cycles; /* the stop cycles are the arm's */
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
    HC_EV_SENSOR_IMPLAUSIBLE, HC_EV_SENSOR_STALLED, HC_EV_SENSOR_MISSING,
    HC_EV_SIMULATOR_EXITED  /* the simulated exoskeleton's process ended (hc_arm_watch_process) */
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
/* Tells `bus` the force frame's counter the cycles from now on expect (hc_bus_expect_counter). */
HC_API void hc_wd_expect_counter(const HcWatchdogs *wd, HcBus *bus);
/* A trip of `kind` in cycle k that the cycle's own checks do not make (the arm's). */
HC_API void hc_wd_trip(HcWatchdogs *wd, long k, int kind);
/* Moves up to `max` events from the ring to `out`; returns how many. */
HC_API int hc_wd_drain(HcWatchdogs *wd, HcEvent *out, int max);
HC_API long hc_wd_dropped(const HcWatchdogs *wd);     /* events lost to a full ring */
HC_API void hc_wd_free(HcWatchdogs *wd);

/* ------------------------------------------------------------------ pacer.c */
/* The run's shared clock (hw_bridge/runtime/rt.py's Pacer, rule for rule): cycle k starts
 * at t0 + k period (never accumulated), reached by an absolute-deadline sleep
 * (clock_nanosleep, TIMER_ABSTIME) to `spin` before it and a spin on the clock; the
 * first caller in a cycle waits, later ones go at once; a start later than `deadline`
 * periods past its target is a miss, and one later than a whole period moves t0 so that
 * the lost slots are skipped, not burst through. Starts and misses are kept in buffers
 * allocated once (capacity cycles; later ones are not kept). */
typedef struct HcPacer HcPacer;
HC_API HcPacer *hc_pacer_new(double period, double deadline, double spin, int paced, double unpaced_timeout,
                             long capacity);
HC_API int hc_pacer_wait(HcPacer *pacer, long k);            /* 0 if cycle k started past its deadline */
HC_API double hc_pacer_synced(HcPacer *pacer, long k, double t);
HC_API double hc_pacer_deadline(const HcPacer *pacer, long k, double offset);
HC_API long hc_pacer_starts(const HcPacer *pacer, const double **starts);  /* kept starts; *starts: them */
HC_API long hc_pacer_misses(const HcPacer *pacer, const long **misses);
HC_API long hc_pacer_cycle(const HcPacer *pacer);            /* the cycle started last */
HC_API void hc_pacer_free(HcPacer *pacer);

/* ------------------------------------------------------------------ armslot.c */
/* One arm on one bus as a slot of the engine's native loop (orchestrator/cosim/native/
 * stepper.c), with FMI 2.0's set/step/get signatures (hw_bridge/runtime/bridge.py's
 * CanArm.begin_step / finish_step, in C): do_step waits for the cycle's start, gates the
 * torque through the watchdogs and sends SYNC and the RPDOs; the first get_real after it
 * collects the answers until the bus's deadline, runs the watchdogs on them and
 * publishes the outputs. After a trip the arm sends quick stop and zero torque for the
 * stop cycles, then sets its stop_request: the loop ends after that step, and Python
 * takes the rest of the safe stop. Value references: inputs 0..n-1 tau[i], n violation;
 * outputs, in order, q[n], qd[n], x[2] and xd[2] (planar), f_sensor[nf], tau_applied[n]. */
typedef struct {
    int n, nf, planar;
    double link[2];                          /* planar: l1, l2 (kinematics.py) */
    double counts_per_rad[HC_MAX_DRIVES];
    double rated_joint[HC_MAX_DRIVES];       /* N.m at the joint per 1000 per-mille */
    int stop_cycles, max_stop_attempts;
    uint16_t cw_enabled, cw_quick_stop;
    long capacity;                           /* cycles whose CPU time is kept */
} HcArmSpec;

/* What Python reads of the arm after the loop (its supervisor's and stop's state). */
typedef struct {
    long last_cycle, cycles, stop_from;
    int stop_left, stopping, stopped, armed;
    int stop_request;
    long missed_run_max;                     /* the longest run of cycles with an expected frame missing */
    double q[HC_MAX_DRIVES], qd[HC_MAX_DRIVES], tau_applied[HC_MAX_DRIVES], f[HC_MAX_FORCE];
    uint16_t statusword[HC_MAX_DRIVES];
} HcArmState;

typedef struct HcArm HcArm;
HC_API HcArm *hc_arm_new(const HcArmSpec *spec, HcPacer *pacer, HcWatchdogs *wd);
/* The run's cycle gets the bus (the arming is done); NULL: it no longer has it. */
HC_API void hc_arm_attach(HcArm *arm, HcBus *bus);
HC_API const volatile int *hc_arm_stop_request(HcArm *arm);
HC_API int hc_arm_set_real(void *arm, const unsigned int *vr, size_t n, const double *values);
HC_API int hc_arm_get_real(void *arm, const unsigned int *vr, size_t n, double *values);
HC_API int hc_arm_do_step(void *arm, double t, double h, int no_set_state_prior);
HC_API void hc_arm_state(const HcArm *arm, HcArmState *state);
/* The initial measurement (bridge.py's initialize: the last of its warm-up cycles), the
 * outputs until the first cycle's: q, qd, tau_applied [n], f [nf]. */
HC_API void hc_arm_set_measurement(HcArm *arm, const double *q, const double *qd, const double *f,
                                   const double *tau_applied);
/* The drives' statuswords as the arming left them (read by SDO), before the run. */
HC_API void hc_arm_set_statusword(HcArm *arm, const uint16_t *statusword);
HC_API long hc_arm_cpu(const HcArm *arm, const double **cpu);  /* the core's CPU s per cycle */
HC_API long hc_arm_latency(const HcArm *arm, const double **latency); /* SYNC to the last frame, s, per cycle */
HC_API long hc_arm_offsets(const HcArm *arm, const double **offsets); /* the SYNC's offset in its cycle, s */
/* A fault for the tests (sim/faults.py's loop_stall): after each of cycles [first, first +
 * cycles), the loop stalls `seconds`, as a slow computation in it would. */
HC_API void hc_arm_inject_stall(HcArm *arm, long first, long cycles, double seconds);
/* The simulated exoskeleton's process, by its pidfd (pidfd_open): once it has ended, the
 * next cycle trips HC_EV_SIMULATOR_EXITED before it sends any torque (a poll per cycle). */
HC_API void hc_arm_watch_process(HcArm *arm, int pidfd);
HC_API void hc_arm_free(HcArm *arm);

/* ------------------------------------------------------------------ device.c */
/* The simulated exoskeleton's run cycle (hw_bridge/sim/exoskeleton.py's SimExoskeleton,
 * its SYNC and RPDO handlers, in C): once every drive is in OPERATION ENABLED, the
 * device's process serves the SYNCs and the drives' RPDOs here, with its physics (the
 * arm FMU and the human, stepper.c's loop) stepped through their entry points. Python
 * keeps everything else: what comes back to it (hc_device_serve's HC_DEV_FRAME) is
 * handled by canopen as before, unprocessed here, and so are the cycles a planned fault
 * acts in. The spec and the state are Python's (ctypes), read and written between calls:
 * the C side keeps nothing of its own. */
#define HC_DEV_MAX_PDO 2        /* PDOs per drive and direction (0x1400/0x1800 + 0, 1) */
#define HC_DEV_MAX_ENTRIES 8
#define HC_DEV_MAX_OWN 64

/* A TPDO entry's bytes: a constant (the object's bytes when the spec was made: the
 * statusword, whose state the device does not leave here), or a value of the cycle. */
enum { HC_SRC_CONST = 0, HC_SRC_POSITION, HC_SRC_VELOCITY, HC_SRC_TORQUE_ACTUAL };
/* An RPDO entry's object: a dummy (index below 0x1000, skipped), the controlword, the target torque. */
enum { HC_DST_SKIP = 0, HC_DST_CONTROLWORD, HC_DST_TARGET_TORQUE };

typedef struct {
    int source;
    int size;                                /* bytes: the object's whole value, as its dictionary keeps it */
    uint8_t value[8];                        /* HC_SRC_CONST */
} HcTpdoEntry;

typedef struct {
    uint32_t cob;
    int trans, start;                        /* transmission type, SYNC start value */
    int n;
    HcTpdoEntry entry[HC_DEV_MAX_ENTRIES];
} HcTpdo;

typedef struct {
    uint32_t cob;
    int length;                              /* bytes the mapping makes: another length is ignored */
    int n;
    int dest[HC_DEV_MAX_ENTRIES], size[HC_DEV_MAX_ENTRIES];
} HcRpdo;

typedef int (*HcStepperRun)(const void *slots, int n_slots, double *signals, long k0, long n_steps, double h,
                            int jacobi, const long *rec_index, int n_rec, double *rec, void *fail, double *busy,
                            const int *ops, int n_ops);
typedef int (*HcSetReal)(void *instance, const unsigned int *vr, size_t n, const double *values);

/* The physics: stepper.c's stepper_run over the device's system for one step (its slots,
 * signals, schedule and Failure), after the torques are set on the arm FMU's inputs. */
typedef struct {
    HcStepperRun run;
    const void *slots;
    int n_slots;
    double *signals;
    double h;
    int jacobi;
    const int *ops;
    int n_ops;
    void *failure;
    void *arm;
    HcSetReal set_real;
    unsigned int tau_vr[HC_MAX_DRIVES];
    long q_index[HC_MAX_DRIVES], qd_index[HC_MAX_DRIVES], f_index[HC_MAX_FORCE];
} HcPhysics;

typedef struct {
    int n, nf;
    int n_tpdo[HC_MAX_DRIVES], n_rpdo[HC_MAX_DRIVES];
    HcTpdo tpdo[HC_MAX_DRIVES][HC_DEV_MAX_PDO];
    HcRpdo rpdo[HC_MAX_DRIVES][HC_DEV_MAX_PDO];
    uint16_t controlword[HC_MAX_DRIVES];     /* the steady command: an RPDO with another goes to Python */
    int enabled[HC_MAX_DRIVES];              /* in OPERATION ENABLED and cyclic synchronous torque */
    int32_t max_torque[HC_MAX_DRIVES];       /* 0x6072, per-mille */
    int32_t rated_torque[HC_MAX_DRIVES];     /* 0x6076, mN.m at the motor */
    double gear[HC_MAX_DRIVES], counts_per_rad[HC_MAX_DRIVES];
    uint32_t sensor_cob;
    int sensor_len;
    HcSignal force[HC_MAX_FORCE];
    int has_counter, has_status;
    HcSignal counter, status;
    double full_scale;                       /* N: beyond it the reading saturates and sets `overload` */
    int overload;                            /* the status bit of an overload */
    uint32_t heartbeat_cob;                  /* the bridge's heartbeat, which every drive's consumer watches
                                              * (0: Python takes it): its time in master_heartbeat_t */
    uint32_t own_cob[HC_DEV_MAX_OWN];        /* the device's own frames: their echoes are dropped */
    int n_own;
    long python_cycle;                       /* the first run cycle a planned fault acts in: its SYNC goes to Python */
    HcPhysics physics;
    double *log;                             /* log_capacity rows of HC_DEV_LOG_WIDTH(n, nf) */
    long log_capacity;
} HcDeviceSpec;

/* A log row: sync, t, t_sent, counter, cycle, tau[n], permille[n], target[n], q[n], f[nf]. */
#define HC_DEV_LOG_WIDTH(n, nf) (5 + 4 * (n) + (nf))

typedef struct {
    long cycle, syncs, sensor_counter, step;  /* run cycles, SYNCs, sensor samples, physics steps */
    int started;                             /* the run has begun: its first SYNC with every drive enabled */
    int advanced;                            /* the physics has stepped since the last SYNC */
    int fresh[HC_MAX_DRIVES];                /* a command arrived since the last SYNC */
    int32_t target[HC_MAX_DRIVES], applied[HC_MAX_DRIVES];  /* per-mille */
    double tau[HC_MAX_DRIVES];               /* N.m at the joint, acting during the step */
    double master_heartbeat_t;               /* the bridge's last heartbeat heard here (0: none) */
    uint8_t last_sensor[8];                  /* the force frame sent last (a stalled sensor repeats it) */
    int last_sensor_len;                     /* 0: none sent here */
    long log_rows;
    long send_failures;
    int send_error;                          /* the last failed send's -errno */
    int step_status;                         /* HC_DEV_STEP_FAILED: the failing call's status */
    int step_failed_in_set;                  /* 1: fmi2SetReal of the torques failed; 0: stepper_run (its Failure) */
} HcDeviceState;

enum {
    HC_DEV_TIMEOUT = 0,      /* nothing for Python by the deadline */
    HC_DEV_FRAME = 1,        /* a frame for Python in *frame, unprocessed */
    HC_DEV_LOG_FULL = 2,     /* the log's rows are all used */
    HC_DEV_INTERRUPTED = 3,  /* *interrupt was set */
    HC_DEV_STEP_FAILED = 4,  /* an FMI call failed: state.step_status, the Failure */
    HC_DEV_MEASURE = 5,      /* the physics stepped to a state the drives cannot report (beyond int32
                              * counts, a non-finite force): Python measures it, and says why */
};

/* Serve the bus until something is for Python, the deadline, or *interrupt; returns
 * HC_DEV_*, or -errno of a failing socket. */
HC_API int hc_device_serve(const HcDeviceSpec *spec, HcDeviceState *state, HcTransport *tr, double deadline,
                           const volatile int *interrupt, HcFrame *frame);
/* One frame of the sensor (protocol/scaling.py's ForceScaling.encode, Intel layout): its length. */
HC_API int hc_device_sensor_frame(const HcDeviceSpec *spec, const double *force, long counter, uint8_t *data);

#endif
