/* kaf_link.h -- the PC side of the board link in C: one request/reply exchange with retries, and the
 * lockstep SENSORS -> ACTUATE tick, for hw_bridge/serial_slave.py (docs/protocol.md, "Timeouts,
 * retries, loss"; docs/hil.md).
 *
 * SerialControllerSlave drives every exchange through this file (set-up in Python, each tick in
 * one call), so there is one implementation of the retry rules, and the step kernel
 * (orchestrator/kernel) can run a system with a serial board without a Python call per tick: the
 * kaf_link_fmi2_* functions have the signatures of the fmi2 functions the kernel calls. Framing
 * (COBS, CRC) is core/kaf_proto.c's, the same code as on the board. POSIX.
 *
 * Retry rules: send the request; wait up to timeout_ns for the reply with its type and seq (and,
 * for ACTUATE, its tick); on a timeout or as soon as a corrupted frame arrives, send it again with
 * the same seq. Give up after at least 1 + retries attempts AND once no byte at all arrived for
 * silence_ns (a noisy link keeps delivering bytes and is retried up to max_attempts; a dead board
 * delivers none). A port that fails (hang-up, EIO) ends the exchange at once.
 *
 * A board that is a process on this machine (the emulator, QEMU; kaf_link_watch_process): its
 * silence means nothing while the process is still getting somewhere, since a busy host may not
 * run it for a while. Once silence_ns has passed, the exchange goes on retrying as long as one of
 * its threads (other than the caller) is running or waiting for a CPU, or they ran or waited since the last look
 * (/proc/PID/task/TID/stat and schedstat), up to board_deadline_ns after the request's first
 * send; a stopped, hung or gone process still ends it after silence_ns.
 */
#ifndef KAF_LINK_H
#define KAF_LINK_H

#include <stddef.h>
#include <stdint.h>

#include "kaf_proto.h"

/* results of kaf_link_request / kaf_link_tick (KafLinkIO.result) */
#define KAF_LINK_OK 0
#define KAF_LINK_BOARD_ERROR 1 /* the board answered ERROR: its payload is in reply */
#define KAF_LINK_NO_REPLY 2    /* gave up: attempts, elapsed_ns, silent_ns say how */
#define KAF_LINK_LOST 3        /* the port failed: text says how */
#define KAF_LINK_MAX_EVENTS 64
#define KAF_LINK_MAX_PIDS 4     /* processes a link may watch (kaf_link_watch_process) */

/* the part Python reads and writes (ctypes mirror in hw_bridge/board_link.py) */
typedef struct KafLinkIO {
    /* configuration */
    int64_t timeout_ns;
    int64_t silence_ns;
    int32_t retries;
    int32_t max_attempts;
    int32_t fd;
    int32_t seq;               /* the last seq used (requests take seq + 1, mod 256) */
    /* the tick: SENSORS inputs in, ACTUATE outputs out */
    int32_t inputs[7];         /* encoder counts theta, phi, alpha, psi; ADC codes theta, phi, alpha */
    int32_t int_out[6];        /* pwm theta, phi, alpha; status, phase, cycle */
    double real_out[7];        /* ref theta, phi, alpha, psi; torque_est theta, phi, alpha (float32 values) */
    int32_t flags;             /* ACTUATE flags of the last tick */
    int64_t tick_now;          /* the tick of the last kaf_link_tick call */
    /* statistics since kaf_link_init */
    int64_t ticks, retried_frames, bad_frames, stale_frames, replayed_frames, watchdog_events, late_ticks;
    int32_t last_watchdog;     /* the last ACTUATE had the WATCHDOG flag */
    /* the last exchange */
    int32_t result;            /* KAF_LINK_* */
    int32_t attempts;
    int64_t elapsed_ns, silent_ns;
    int64_t last_rx_ns;        /* monotonic time of the last valid frame */
    int32_t reply_n;
    uint8_t reply[KAF_PROTO_MAX_PAYLOAD];
    char text[160];
    /* ticks at which a run of WATCHDOG-flagged replies began (drained by Python) */
    int32_t n_events;
    uint32_t event_ticks[KAF_LINK_MAX_EVENTS];
} KafLinkIO;

typedef struct KafLink {
    KafLinkIO io;
    KafFrameDecoder dec;
    uint8_t payload[KAF_PROTO_MAX_BODY];
    uint8_t frame[KAF_PROTO_MAX_FRAME];
    uint8_t buf[4096];
    /* kaf_link_watch_process: the board's processes (n_board_pids of them), how long a request may
     * wait on them while they make progress, what their threads had run and waited at the last look */
    int32_t board_pids[KAF_LINK_MAX_PIDS];
    int32_t n_board_pids;
    int64_t board_deadline_ns;
    int64_t board_busy_until_ns;
    uint64_t board_sched_ns;
} KafLink;

uint32_t kaf_link_sizeof(void);
uint32_t kaf_link_io_sizeof(void);
void kaf_link_init(KafLink *l, int fd, int64_t timeout_ns, int32_t retries, int64_t silence_ns,
                   int32_t max_attempts);
/* Wait on the progress of the board's process `pid` too when it is silent (0: watch none again),
 * up to deadline_ns per request (see the retry rules above). The board side may be several
 * processes (a relay and the board); the link's own process may be one of them: the calling
 * thread does not count. Returns 0, or -1 when KAF_LINK_MAX_PIDS are watched already. */
int32_t kaf_link_watch_process(KafLink *l, int32_t pid, int64_t deadline_ns);
/* Forget a partial frame (after the port was reopened). */
void kaf_link_reset_decoder(KafLink *l);
/* Send payload[0..n) as a frame (its seq byte is payload[1]) until the reply of type reply_type
 * with the same seq (and tick, if tick >= 0) arrives; the reply goes to io.reply. Returns io.result. */
int32_t kaf_link_request(KafLink *l, const uint8_t *payload, size_t n, uint8_t reply_type, int64_t tick);
/* One lockstep tick: SENSORS with io.inputs for `tick`, ACTUATE into io.int_out/real_out. */
int32_t kaf_link_tick(KafLink *l, uint32_t tick);

/* fmi2-shaped access for the step kernel: value references are the indices of the controller
 * FMU's inputs (0..6: SENSORS order) and outputs (0..12: pwm 0-2, ref 3-6, torque_est 7-9,
 * status 10, phase 11, cycle 12), as in serial_slave.INPUTS / OUTPUTS. 0 = fmi2OK, 3 = fmi2Error. */
int kaf_link_fmi2_set_integer(void *c, const unsigned int *vr, size_t n, const int *v);
int kaf_link_fmi2_get_integer(void *c, const unsigned int *vr, size_t n, int *v);
int kaf_link_fmi2_get_real(void *c, const unsigned int *vr, size_t n, double *v);
int kaf_link_fmi2_set_real(void *c, const unsigned int *vr, size_t n, const double *v);
int kaf_link_fmi2_do_step(void *c, double t, double h, int new_step);

#endif
