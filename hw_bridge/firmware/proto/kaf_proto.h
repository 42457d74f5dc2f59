/* kaf_proto.h -- the board side of the PC <-> board protocol (docs/protocol.md).
 *
 * Framing (COBS, CRC-16/CCITT-FALSE), message encoding/decoding and the board's session state
 * machine: handshake with layout-hash check, CONFIG of the controller's parameters, START,
 * one controller step per new SENSORS tick with a cached reply for a repeated tick, STOP, and
 * the watchdog that zeroes the PWM after a stated silence.
 *
 * Portable C99 like kaf_ctrl.c: no dynamic memory, no mutable static data, no I/O and no
 * hardware access. Everything the board does to the outside world goes through KafBoardIo
 * callbacks (send bytes, drive the PWM, optionally read the board's own sensors, log a line);
 * time comes in as an argument (a free-running microsecond counter that may wrap). The same
 * file runs in the Arduino Due sketch (firmware/due) and in the emulated board
 * (firmware/host/kaf_emulator.c).
 *
 * Use:
 *     static KafBoard board;                          (about 3.5 kB)
 *     kaf_board_init(&board, &io, "kafsim-due", 0, 1, 0);
 *     loop: n = read available bytes; now = micros();
 *           kaf_board_rx(&board, bytes, n, now);      (replies go out through io.write)
 *           kaf_board_poll(&board, now);              (the watchdog; call at least every ms)
 */
#ifndef KAF_PROTO_H
#define KAF_PROTO_H

#include <stddef.h>
#include <stdint.h>

#include "kaf_ctrl.h"

#ifdef __cplusplus
extern "C" {
#endif

#define KAF_PROTO_VERSION 1u
/* longest payload (type .. last field, without the CRC) */
#define KAF_PROTO_MAX_PAYLOAD 248u
#define KAF_PROTO_MAX_BODY (KAF_PROTO_MAX_PAYLOAD + 2u) /* payload + CRC */
#define KAF_PROTO_MAX_ENCODED (KAF_PROTO_MAX_BODY + KAF_PROTO_MAX_BODY / 254u + 1u)
#define KAF_PROTO_MAX_FRAME (KAF_PROTO_MAX_ENCODED + 2u) /* with both 0x00 delimiters: 253 */
#define KAF_PROTO_NO_TICK 0xFFFFFFFFu                   /* last_tick when none was stepped */
#define KAF_PROTO_WATCHDOG_MS_DEFAULT 100u              /* silence before the PWM is zeroed */
#define KAF_PROTO_CONFIG_MAX_ENTRIES 24u

/* The message layouts, as hashed into the layout hash. hw_bridge/protocol.py builds the same
 * string from its struct formats (LAYOUT); a test checks that the two are equal. */
#define KAF_PROTO_LAYOUT                                                                    \
    "kafsim-proto/1;frame=00|cobs(payload|crc16-ccitt-false-le)|00;max_payload=248;"         \
    "HELLO=01:<BBHI;CONFIG=02:<BBB+n*<H8s(d|q);START=03:<BBBH;SENSORS=04:<BBI4i3i;"          \
    "STOP=05:<BB;HELLO_REPLY=81:<BBH16sBBBBIHHHBIIIIII3i;CONFIG_ACK=82:<BBB;"               \
    "START_ACK=83:<BBHI;ACTUATE=84:<BBIB3i4f3fIBi;STOP_ACK=85:<BB6I;ERROR=ff:<BBBBH+text"

/* ---- message types: a reply has the request's type | 0x80, or is ERROR ------------------ */
#define KAF_MSG_HELLO 0x01u
#define KAF_MSG_CONFIG 0x02u
#define KAF_MSG_START 0x03u
#define KAF_MSG_SENSORS 0x04u
#define KAF_MSG_STOP 0x05u
#define KAF_MSG_REPLY 0x80u
#define KAF_MSG_HELLO_REPLY 0x81u
#define KAF_MSG_CONFIG_ACK 0x82u
#define KAF_MSG_START_ACK 0x83u
#define KAF_MSG_ACTUATE 0x84u
#define KAF_MSG_STOP_ACK 0x85u
#define KAF_MSG_ERROR 0xFFu

/* payload sizes (fixed-size messages) */
#define KAF_MSG_HELLO_SIZE 8u
#define KAF_MSG_HELLO_REPLY_SIZE 71u
#define KAF_MSG_CONFIG_HEAD_SIZE 3u
#define KAF_MSG_CONFIG_ENTRY_SIZE 10u
#define KAF_MSG_CONFIG_ACK_SIZE 3u
#define KAF_MSG_START_SIZE 5u
#define KAF_MSG_START_ACK_SIZE 8u
#define KAF_MSG_SENSORS_SIZE 34u
#define KAF_MSG_ACTUATE_SIZE 56u
#define KAF_MSG_STOP_SIZE 2u
#define KAF_MSG_STOP_ACK_SIZE 26u
#define KAF_MSG_ERROR_HEAD_SIZE 6u

/* board states (HELLO_REPLY state) */
#define KAF_STATE_IDLE 0u    /* no HELLO with a matching layout hash: CONFIG/START refused */
#define KAF_STATE_READY 1u   /* handshake done */
#define KAF_STATE_RUNNING 2u /* session running */

/* START flags */
#define KAF_START_PACED 0x01u         /* count ticks that arrive late by the board's clock */
#define KAF_START_BOARD_SENSORS 0x02u /* step with io.read_sensors(), not the SENSORS values */

/* ACTUATE flags */
#define KAF_ACT_REPLAY 0x01u   /* repeated tick: the cached reply, the controller not stepped */
#define KAF_ACT_WATCHDOG 0x02u /* the watchdog had zeroed the PWM when this SENSORS arrived */
#define KAF_ACT_LATE 0x04u     /* paced: more than 1.5 ticks since the previous new tick */

/* ERROR codes */
#define KAF_ERR_UNKNOWN_TYPE 1u
#define KAF_ERR_LENGTH 2u
#define KAF_ERR_LAYOUT 3u
#define KAF_ERR_STATE 4u
#define KAF_ERR_PARAM_INDEX 5u
#define KAF_ERR_PARAM_VALUE 6u
#define KAF_ERR_PARAM_INIT 7u
#define KAF_ERR_TICK 8u
#define KAF_ERR_UNSUPPORTED 9u
#define KAF_ERR_WATCHDOG 10u   /* board-sensor session stopped by the watchdog: STOP, then START */
/* ERROR detail (u16) when the code has none */
#define KAF_ERR_DETAIL_NONE 0xFFFFu

/* ---- CRC, COBS, frames ------------------------------------------------------------------ */
/* CRC-16/CCITT-FALSE (poly 0x1021, MSB first, no final xor); start with crc = 0xFFFF. */
uint16_t kaf_crc16(const uint8_t *data, size_t n, uint16_t crc);
/* COBS-encode n bytes into out (room for n + n/254 + 1 bytes); returns the encoded length.
 * Canonical form: a final block of exactly 254 non-zero bytes gets no trailing code byte. */
size_t kaf_cobs_encode(const uint8_t *in, size_t n, uint8_t *out);
/* Decode; returns 0 and the length in *out_n, or -1 if in is not valid COBS or needs more
 * than cap bytes. */
int kaf_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *out_n);
/* 0x00 | COBS(payload | CRC little-endian) | 0x00 into out; returns the frame length, or 0 if
 * the payload is not 2..KAF_PROTO_MAX_PAYLOAD bytes or out (cap bytes) is too small. */
size_t kaf_frame_encode(const uint8_t *payload, size_t n, uint8_t *out, size_t cap);
/* One frame without its delimiters -> payload (room for KAF_PROTO_MAX_BODY bytes).
 * Returns 0, or -1 (too long), -2 (bad COBS), -3 (too short), -4 (bad CRC). */
int kaf_frame_decode(const uint8_t *enc, size_t n, uint8_t *payload, size_t *payload_n);

/* Streaming decoder: resynchronises on every 0x00; counts what it discards. */
typedef struct KafFrameDecoder {
    uint8_t buf[KAF_PROTO_MAX_ENCODED];
    size_t len;
    int skipping;        /* an overlong stretch: drop bytes until the next 0x00 */
    uint32_t frames;     /* valid frames */
    uint32_t bad_frames; /* non-empty stretches between delimiters that were not valid frames */
} KafFrameDecoder;
void kaf_frame_decoder_init(KafFrameDecoder *d);
/* Feed one byte. Returns 1 when it completes a valid frame: the payload is in payload (room for
 * KAF_PROTO_MAX_BODY bytes) and its length in *n. */
int kaf_frame_decoder_feed(KafFrameDecoder *d, uint8_t byte, uint8_t *payload, size_t *n);

/* The layout string and its hash: FNV-1a-32 of KAF_PROTO_LAYOUT ";params=<n>:" and the
 * parameter table as "name:D" / "name:I" joined by ",", in table order. */
const char *kaf_proto_layout(void);
uint32_t kaf_proto_layout_hash(void);
/* FNV-1a-32 over n bytes, continuing from h (start with 0x811C9DC5). */
uint32_t kaf_fnv1a32(const uint8_t *data, size_t n, uint32_t h);

/* ---- the board's session ----------------------------------------------------------------- */
typedef struct KafBoardIo {
    /* send bytes to the PC (required) */
    void (*write)(void *ctx, const uint8_t *data, size_t n);
    /* drive the three motors; all zero = off (required) */
    void (*set_pwm)(void *ctx, const int32_t pwm[KAF_N_MOTORS]);
    /* read the board's own encoders and ADCs (optional: NULL refuses KAF_START_BOARD_SENSORS) */
    void (*read_sensors)(void *ctx, KafCtrlInputs *in);
    /* one diagnostic line without newline (optional) */
    void (*log)(void *ctx, const char *line);
    void *ctx;
} KafBoardIo;

typedef struct KafBoardStats {
    uint32_t last_tick;      /* KAF_PROTO_NO_TICK if none */
    uint32_t steps;          /* controller steps: one per new tick */
    uint32_t repeats;        /* repeated ticks answered from the cache */
    uint32_t bad_frames;     /* frames discarded by the decoder */
    uint32_t watchdog_trips; /* times the watchdog zeroed the PWM */
    uint32_t late_ticks;     /* paced mode: ticks that arrived late */
} KafBoardStats;

typedef struct KafBoard {
    KafBoardIo io;
    char name[17];
    uint8_t fw_version[3];
    uint32_t layout_hash;
    uint16_t default_watchdog_ms;
    /* session */
    uint8_t state;         /* KAF_STATE_* */
    uint8_t hash_ok;       /* the last HELLO carried our layout hash */
    uint8_t flags;         /* START flags of the session */
    uint8_t start_seq;     /* seq of the START that started it (a repeated START is answered) */
    uint16_t watchdog_ms;
    uint32_t watchdog_us;
    uint32_t tick_us;      /* tick_s in microseconds */
    KafCtrlParams staged;  /* CONFIG writes here; START initialises the controller from it */
    KafController ctrl;
    uint8_t have_tick;
    uint32_t last_tick;
    KafCtrlOutputs last_out; /* the cached outputs of last_tick */
    uint32_t last_sensors_us;
    uint32_t last_step_us;
    uint8_t wd_fired;      /* the watchdog zeroed the PWM; cleared by the next new tick */
    int32_t pwm_applied[KAF_N_MOTORS];
    /* counters */
    uint32_t steps, repeats, watchdog_trips, late_ticks;
    KafBoardStats at_start;  /* totals at START */
    KafBoardStats session;   /* the last session's counters (STOP_ACK) */
    /* buffers */
    KafFrameDecoder dec;
    uint8_t rx[KAF_PROTO_MAX_BODY];
    uint8_t tx_payload[KAF_PROTO_MAX_PAYLOAD];
    uint8_t tx[KAF_PROTO_MAX_FRAME];
    char msg[192];
} KafBoard;

/* Initialise the board (state IDLE, PWM 0 through io->set_pwm). name: at most 16 bytes. */
void kaf_board_init(KafBoard *b, const KafBoardIo *io, const char *name, uint8_t major,
                    uint8_t minor, uint8_t patch);
/* Change the watchdog used when START asks for the default (0); 1..65535 ms. */
void kaf_board_set_default_watchdog(KafBoard *b, uint16_t ms);
/* Bytes received from the PC at time now_us; replies are sent through io.write. */
void kaf_board_rx(KafBoard *b, const uint8_t *data, size_t n, uint32_t now_us);
/* Run the watchdog at time now_us: if a session is running, a tick was stepped and no SENSORS
 * frame arrived for watchdog_ms, zero the PWM (once per silence), count it and log a line. */
void kaf_board_poll(KafBoard *b, uint32_t now_us);
/* Current totals (last_tick of the session, counters since kaf_board_init). */
KafBoardStats kaf_board_stats(const KafBoard *b);
uint32_t kaf_board_sizeof(void);

#ifdef __cplusplus
}
#endif

#endif /* KAF_PROTO_H */
