/* kaf_sketch.c -- the Due sketch's logic: the protocol session (kaf_proto.c) wired to the HAL.
 *
 * Plain C99 calling only kaf_hal.h, so that it compiles with host gcc against the stub HAL
 * (kaf_hal_stub.c) and runs in the tests exactly as on the board. The one board object is
 * allocated statically (no dynamic memory).
 */
#include "kaf_sketch.h"

#include "kaf_hal.h"

static KafBoard board;

static void io_write(void *ctx, const uint8_t *data, size_t n)
{
    (void)ctx;
    kaf_hal_serial_write(data, n);
}

static void io_set_pwm(void *ctx, const int32_t pwm[KAF_N_MOTORS])
{
    (void)ctx;
    /* staged.pwm_max is the session's full scale while one runs (START initialised the
     * controller from staged), the default (4095) otherwise */
    kaf_hal_set_pwm(pwm, board.staged.pwm_max);
}

static void io_read_sensors(void *ctx, KafCtrlInputs *in)
{
    (void)ctx;
    kaf_hal_read_encoders(in->enc_counts);
    kaf_hal_read_adc(in->adc_codes);
}

static void io_log(void *ctx, const char *line)
{
    (void)ctx;
    kaf_hal_log(line);
}

void kaf_sketch_setup(void)
{
    KafBoardIo io;
    kaf_hal_init(KAF_SKETCH_BAUD);
    io.write = io_write;
    io.set_pwm = io_set_pwm;
    io.read_sensors = io_read_sensors;
    io.log = io_log;
    io.ctx = NULL;
    kaf_board_init(&board, &io, KAF_SKETCH_NAME, KAF_SKETCH_VERSION_MAJOR,
                   KAF_SKETCH_VERSION_MINOR, KAF_SKETCH_VERSION_PATCH);
}

void kaf_sketch_loop(void)
{
    uint8_t buf[64];
    size_t n = kaf_hal_serial_read(buf, sizeof buf);
    uint32_t now = kaf_hal_micros();
    if (n > 0u) {
        kaf_board_rx(&board, buf, n, now);
    }
    kaf_board_poll(&board, now);
}

const KafBoard *kaf_sketch_board(void)
{
    return &board;
}
