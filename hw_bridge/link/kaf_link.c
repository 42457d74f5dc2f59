/* kaf_link.c -- see kaf_link.h. */
#define _GNU_SOURCE
#include "kaf_link.h"

#include <dirent.h>
#include <errno.h>
#include <math.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

static int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

uint32_t kaf_link_sizeof(void) { return (uint32_t)sizeof(KafLink); }
uint32_t kaf_link_io_sizeof(void) { return (uint32_t)sizeof(KafLinkIO); }

void kaf_link_init(KafLink *l, int fd, int64_t timeout_ns, int32_t retries, int64_t silence_ns,
                   int32_t max_attempts)
{
    memset(l, 0, sizeof *l);
    l->io.fd = fd;
    l->io.timeout_ns = timeout_ns;
    l->io.retries = retries;
    l->io.silence_ns = silence_ns;
    l->io.max_attempts = max_attempts;
    l->io.last_rx_ns = now_ns();
    kaf_frame_decoder_init(&l->dec);
}

int32_t kaf_link_watch_process(KafLink *l, int32_t pid, int64_t deadline_ns)
{
    l->board_deadline_ns = deadline_ns;
    l->board_busy_until_ns = 0;
    l->board_sched_ns = 0;
    if (pid <= 0) {
        l->n_board_pids = 0;
        return 0;
    }
    if (l->n_board_pids >= KAF_LINK_MAX_PIDS) {
        return -1;
    }
    l->board_pids[l->n_board_pids++] = pid;
    return 0;
}

/* Add the threads of process `pid` (but not the calling thread) to *sum (run time plus run-queue
 * wait, schedstat, ns); 1 if one is running or runnable (state R), 0 if not, -1 if it is gone. */
static int look_at_process(int32_t pid, long self, uint64_t *sum)
{
    char path[64], line[512];
    struct dirent *e;
    int running = 0, threads = 0;
    DIR *d;
    snprintf(path, sizeof path, "/proc/%d/task", (int)pid);
    d = opendir(path);
    if (d == NULL) {
        return -1;
    }
    while ((e = readdir(d)) != NULL) {
        FILE *f;
        const char *state;
        unsigned long long run = 0, wait = 0;
        if (e->d_name[0] < '0' || e->d_name[0] > '9' || atol(e->d_name) == self) {
            continue;
        }
        snprintf(path, sizeof path, "/proc/%d/task/%.16s/stat", (int)pid, e->d_name);
        f = fopen(path, "r");
        if (f == NULL) {
            continue;
        }
        state = fgets(line, sizeof line, f) ? strrchr(line, ')') : NULL;
        fclose(f);
        if (state == NULL || state[1] != ' ' || state[2] == 'Z') {
            continue;
        }
        threads += 1;
        if (state[2] == 'R') {
            running = 1;
        }
        snprintf(path, sizeof path, "/proc/%d/task/%.16s/schedstat", (int)pid, e->d_name);
        f = fopen(path, "r");
        if (f != NULL) {
            if (fscanf(f, "%llu %llu", &run, &wait) == 2) {
                *sum += (uint64_t)run + (uint64_t)wait;
            }
            fclose(f);
        }
    }
    closedir(d);
    return threads == 0 ? -1 : running;
}

/* Are the board's processes getting somewhere? 1 if one of their threads is running or runnable,
 * or their run time plus run-queue wait grew since the last look; 0 if they are gone, zombies,
 * stopped, or all their threads slept through the interval. */
static int board_progressed(KafLink *l)
{
    uint64_t sum = 0;
    int i, running = 0, alive = 0;
    long self = (long)syscall(SYS_gettid);
    for (i = 0; i < l->n_board_pids; ++i) {
        int r = look_at_process(l->board_pids[i], self, &sum);
        if (r >= 0) {
            alive = 1;
            running |= r;
        }
    }
    if (!alive) {
        return 0;
    }
    if (sum > l->board_sched_ns) {
        running = 1;
    }
    l->board_sched_ns = sum;
    return running;
}

/* After silence_ns without a byte: go on while the board's process makes progress (looked at once
 * per silence_ns), until board_deadline_ns after the first send. */
static int board_busy(KafLink *l, int64_t t_first)
{
    int64_t now;
    if (l->n_board_pids == 0) {
        return 0;
    }
    now = now_ns();
    if (now - t_first >= l->board_deadline_ns) {
        return 0;
    }
    if (now < l->board_busy_until_ns) {
        return 1;
    }
    if (!board_progressed(l)) {
        return 0;
    }
    l->board_busy_until_ns = now + l->io.silence_ns;
    return 1;
}

void kaf_link_reset_decoder(KafLink *l)
{
    l->dec.len = 0;
    l->dec.skipping = 0;
}

static uint32_t le32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static int lost(KafLink *l, const char *what, int err)
{
    const char *e = err ? strerror(err) : "end of file";
    size_t n = strlen(what), m = strlen(e);
    if (n + m + 3 > sizeof l->io.text) {
        m = sizeof l->io.text - n - 3;
    }
    memcpy(l->io.text, what, n);
    l->io.text[n] = ':';
    l->io.text[n + 1] = ' ';
    memcpy(l->io.text + n + 2, e, m);
    l->io.text[n + 2 + m] = '\0';
    l->io.result = KAF_LINK_LOST;
    return KAF_LINK_LOST;
}

static int send_all(KafLink *l, const uint8_t *data, size_t n)
{
    size_t done = 0;
    while (done < n) {
        ssize_t w = write(l->io.fd, data + done, n - done);
        if (w > 0) {
            done += (size_t)w;
        } else if (w < 0 && errno == EINTR) {
            continue;
        } else if (w < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
            struct pollfd p;
            p.fd = l->io.fd;
            p.events = POLLOUT;
            if (poll(&p, 1, 2000) <= 0) {
                return lost(l, "writing to the port timed out", ETIMEDOUT);
            }
        } else {
            return lost(l, "writing to the port failed", w < 0 ? errno : EIO);
        }
    }
    return KAF_LINK_OK;
}

/* is this payload a reply the board may send (type and length)? */
static int valid_reply(const uint8_t *p, size_t n)
{
    switch (p[0]) {
    case KAF_MSG_HELLO_REPLY: return n == KAF_MSG_HELLO_REPLY_SIZE;
    case KAF_MSG_CONFIG_ACK: return n == KAF_MSG_CONFIG_ACK_SIZE;
    case KAF_MSG_START_ACK: return n == KAF_MSG_START_ACK_SIZE;
    case KAF_MSG_ACTUATE: return n == KAF_MSG_ACTUATE_SIZE;
    case KAF_MSG_STOP_ACK: return n == KAF_MSG_STOP_ACK_SIZE;
    case KAF_MSG_ERROR: return n >= KAF_MSG_ERROR_HEAD_SIZE;
    default: return 0;
    }
}

int32_t kaf_link_request(KafLink *l, const uint8_t *payload, size_t n, uint8_t reply_type, int64_t tick)
{
    KafLinkIO *io = &l->io;
    const uint8_t seq = payload[1], request = payload[0];
    const int32_t attempts_min = 1 + io->retries;
    const int64_t t_first = now_ns();
    int64_t last_bytes = t_first;
    size_t flen = kaf_frame_encode(payload, n, l->frame, sizeof l->frame);
    int32_t attempt = 0;
    io->result = KAF_LINK_OK;
    io->text[0] = '\0';
    if (flen == 0) {
        return lost(l, "a request that does not fit a frame", EINVAL);
    }
    l->board_busy_until_ns = 0;
    while (attempt < attempts_min ||
           (now_ns() - last_bytes < io->silence_ns && attempt < io->max_attempts) || board_busy(l, t_first)) {
        int64_t deadline;
        if (attempt > 0) {
            io->retried_frames += 1;
            if (l->n_board_pids != 0 && l->board_busy_until_ns == 0) {
                board_progressed(l); /* the reference for the first look (off the fast path) */
                l->board_busy_until_ns = 1;
            }
        }
        attempt += 1;
        if (send_all(l, l->frame, flen) != KAF_LINK_OK) {
            io->attempts = attempt;
            io->silent_ns = now_ns() - io->last_rx_ns;
            return KAF_LINK_LOST;
        }
        deadline = now_ns() + io->timeout_ns;
        for (;;) {
            struct pollfd p;
            struct timespec ts;
            int64_t left = deadline - now_ns();
            ssize_t got;
            uint32_t bad0;
            int resend = 0;
            size_t i, plen;
            if (left <= 0) {
                break; /* timeout: send again */
            }
            p.fd = io->fd;
            p.events = POLLIN;
            p.revents = 0;
            ts.tv_sec = (time_t)(left / 1000000000);
            ts.tv_nsec = (long)(left % 1000000000);
            if (ppoll(&p, 1, &ts, NULL) < 0) {
                if (errno == EINTR) {
                    continue;
                }
                io->attempts = attempt;
                return lost(l, "waiting for the port failed", errno);
            }
            if (p.revents == 0) {
                break;
            }
            got = read(io->fd, l->buf, sizeof l->buf);
            if (got < 0 && (errno == EAGAIN || errno == EINTR)) {
                continue;
            }
            if (got <= 0) { /* a pty whose other end closed: EIO; a device that is gone: EOF */
                io->attempts = attempt;
                io->silent_ns = now_ns() - io->last_rx_ns;
                return lost(l, "reading from the port failed", got < 0 ? errno : 0);
            }
            last_bytes = now_ns();
            bad0 = l->dec.bad_frames;
            for (i = 0; i < (size_t)got; ++i) {
                if (!kaf_frame_decoder_feed(&l->dec, l->buf[i], l->payload, &plen)) {
                    continue;
                }
                io->last_rx_ns = last_bytes;
                if (!valid_reply(l->payload, plen)) {
                    io->bad_frames += 1; /* a valid frame, but not a reply the board may send */
                    continue;
                }
                if (l->payload[0] == reply_type && l->payload[1] == seq &&
                    (tick < 0 || le32(l->payload + 2) == (uint32_t)tick)) {
                    memcpy(io->reply, l->payload, plen);
                    io->reply_n = (int32_t)plen;
                    io->bad_frames += l->dec.bad_frames - bad0;
                    io->attempts = attempt;
                    io->elapsed_ns = now_ns() - t_first;
                    return KAF_LINK_OK;
                }
                if (l->payload[0] == KAF_MSG_ERROR && l->payload[1] == seq && l->payload[3] == request) {
                    memcpy(io->reply, l->payload, plen);
                    io->reply_n = (int32_t)plen;
                    io->bad_frames += l->dec.bad_frames - bad0;
                    io->attempts = attempt;
                    io->result = KAF_LINK_BOARD_ERROR;
                    return KAF_LINK_BOARD_ERROR;
                }
                io->stale_frames += 1; /* e.g. the late answer to a request sent again */
            }
            if (l->dec.bad_frames != bad0) {
                io->bad_frames += l->dec.bad_frames - bad0;
                resend = 1; /* a corrupted frame, most likely our reply: send again now */
            }
            if (resend) {
                break;
            }
        }
    }
    io->attempts = attempt;
    io->elapsed_ns = now_ns() - t_first;
    io->silent_ns = now_ns() - io->last_rx_ns;
    io->result = KAF_LINK_NO_REPLY;
    return KAF_LINK_NO_REPLY;
}

static void put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static double f32_at(const uint8_t *p)
{
    uint32_t u = le32(p);
    float f;
    memcpy(&f, &u, sizeof f);
    return (double)f;
}

int32_t kaf_link_tick(KafLink *l, uint32_t tick)
{
    KafLinkIO *io = &l->io;
    uint8_t s[KAF_MSG_SENSORS_SIZE];
    const uint8_t *r;
    int j, rc, wd;
    io->seq = (io->seq + 1) & 0xFF;
    io->tick_now = tick;
    s[0] = KAF_MSG_SENSORS;
    s[1] = (uint8_t)io->seq;
    put32(s + 2, tick);
    for (j = 0; j < 7; ++j) {
        put32(s + 6 + 4 * j, (uint32_t)io->inputs[j]);
    }
    rc = kaf_link_request(l, s, sizeof s, KAF_MSG_ACTUATE, (int64_t)tick);
    if (rc != KAF_LINK_OK) {
        return rc;
    }
    /* ACTUATE: type seq tick(4) flags(1) pwm(3x4) ref(4xf32) torque(3xf32) status(4) phase(1) cycle(4) */
    r = io->reply;
    io->flags = r[6];
    for (j = 0; j < 3; ++j) {
        io->int_out[j] = (int32_t)le32(r + 7 + 4 * j);
    }
    for (j = 0; j < 7; ++j) {
        io->real_out[j] = f32_at(r + 19 + 4 * j);
    }
    io->int_out[3] = (int32_t)le32(r + 47);
    io->int_out[4] = r[51];
    io->int_out[5] = (int32_t)le32(r + 52);
    if (io->flags & KAF_ACT_REPLAY) {
        io->replayed_frames += 1;
    }
    wd = (io->flags & KAF_ACT_WATCHDOG) != 0;
    if (wd && !io->last_watchdog) {
        io->watchdog_events += 1;
        if (io->n_events < KAF_LINK_MAX_EVENTS) {
            io->event_ticks[io->n_events++] = tick;
        }
    }
    io->last_watchdog = wd;
    if (io->flags & KAF_ACT_LATE) {
        io->late_ticks += 1;
    }
    io->ticks += 1;
    return KAF_LINK_OK;
}

/* ---- fmi2-shaped ------------------------------------------------------------------------- */
int kaf_link_fmi2_set_integer(void *c, const unsigned int *vr, size_t n, const int *v)
{
    KafLink *l = (KafLink *)c;
    size_t i;
    for (i = 0; i < n; ++i) {
        if (vr[i] > 6u) {
            return 3;
        }
        l->io.inputs[vr[i]] = v[i];
    }
    return 0;
}

int kaf_link_fmi2_get_integer(void *c, const unsigned int *vr, size_t n, int *v)
{
    KafLink *l = (KafLink *)c;
    size_t i;
    for (i = 0; i < n; ++i) {
        if (vr[i] <= 2u) {
            v[i] = l->io.int_out[vr[i]];
        } else if (vr[i] >= 10u && vr[i] <= 12u) {
            v[i] = l->io.int_out[vr[i] - 7u];
        } else {
            return 3;
        }
    }
    return 0;
}

int kaf_link_fmi2_get_real(void *c, const unsigned int *vr, size_t n, double *v)
{
    KafLink *l = (KafLink *)c;
    size_t i;
    for (i = 0; i < n; ++i) {
        if (vr[i] < 3u || vr[i] > 9u) {
            return 3;
        }
        v[i] = l->io.real_out[vr[i] - 3u];
    }
    return 0;
}

int kaf_link_fmi2_set_real(void *c, const unsigned int *vr, size_t n, const double *v)
{
    (void)c;
    (void)vr;
    (void)v;
    return n == 0 ? 0 : 3; /* the board has no Real inputs */
}

int kaf_link_fmi2_do_step(void *c, double t, double h, int new_step)
{
    KafLink *l = (KafLink *)c;
    double k = floor(t / h + 0.5); /* t = k h exactly in a fixed-step co-simulation from 0 */
    (void)new_step;
    if (!(k >= 0.0 && k <= 4294967294.0)) {
        l->io.result = KAF_LINK_NO_REPLY;
        return 3;
    }
    return kaf_link_tick(l, (uint32_t)k) == KAF_LINK_OK ? 0 : 3;
}
