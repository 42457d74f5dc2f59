/* kaf_hal_stub.c -- kaf_hal.h for the host: in-memory fakes, so that the sketch's logic
 * (kaf_sketch.c + the core) compiles with host gcc and the tests can run it with controlled
 * time and sensors (tests/test_bridge_firmware.py, through ctypes). Not for the board. */
#ifndef ARDUINO

#include "kaf_hal_stub.h"

#include <string.h>

#include "kaf_hal.h"

static struct {
    uint8_t rx[8192];
    size_t rx_len, rx_pos;
    uint8_t tx[65536];
    size_t tx_len;
    uint32_t now_us, baud, pwm_calls, log_count;
    int32_t counts[4], codes[3], pwm[3], pwm_max;
    char log[256];
} stub;

void kaf_stub_reset(void) { memset(&stub, 0, sizeof stub); }

int kaf_stub_feed(const uint8_t *data, size_t n)
{
    if (stub.rx_pos == stub.rx_len) {
        stub.rx_pos = stub.rx_len = 0;
    }
    if (n > sizeof stub.rx - stub.rx_len) {
        return 0;
    }
    memcpy(stub.rx + stub.rx_len, data, n);
    stub.rx_len += n;
    return 1;
}

size_t kaf_stub_take_tx(uint8_t *out, size_t cap)
{
    size_t n = stub.tx_len < cap ? stub.tx_len : cap;
    memcpy(out, stub.tx, n);
    memmove(stub.tx, stub.tx + n, stub.tx_len - n);
    stub.tx_len -= n;
    return n;
}

void kaf_stub_set_micros(uint32_t now_us) { stub.now_us = now_us; }

void kaf_stub_set_sensors(const int32_t counts[4], const int32_t codes[3])
{
    memcpy(stub.counts, counts, sizeof stub.counts);
    memcpy(stub.codes, codes, sizeof stub.codes);
}

void kaf_stub_pwm(int32_t out[3], int32_t *pwm_max)
{
    memcpy(out, stub.pwm, sizeof stub.pwm);
    *pwm_max = stub.pwm_max;
}

uint32_t kaf_stub_pwm_calls(void) { return stub.pwm_calls; }
const char *kaf_stub_last_log(void) { return stub.log; }
uint32_t kaf_stub_log_count(void) { return stub.log_count; }
uint32_t kaf_stub_baud(void) { return stub.baud; }

/* ---- kaf_hal.h --------------------------------------------------------------------------- */
void kaf_hal_init(uint32_t baud) { stub.baud = baud; }

size_t kaf_hal_serial_read(uint8_t *buf, size_t cap)
{
    size_t n = stub.rx_len - stub.rx_pos;
    if (n > cap) {
        n = cap;
    }
    memcpy(buf, stub.rx + stub.rx_pos, n);
    stub.rx_pos += n;
    return n;
}

void kaf_hal_serial_write(const uint8_t *data, size_t n)
{
    if (n > sizeof stub.tx - stub.tx_len) {
        n = sizeof stub.tx - stub.tx_len; /* a full USB buffer drops bytes */
    }
    memcpy(stub.tx + stub.tx_len, data, n);
    stub.tx_len += n;
}

uint32_t kaf_hal_micros(void) { return stub.now_us; }

void kaf_hal_read_encoders(int32_t counts[4]) { memcpy(counts, stub.counts, sizeof stub.counts); }

void kaf_hal_read_adc(int32_t codes[3]) { memcpy(codes, stub.codes, sizeof stub.codes); }

void kaf_hal_set_pwm(const int32_t pwm[3], int32_t pwm_max)
{
    memcpy(stub.pwm, pwm, sizeof stub.pwm);
    stub.pwm_max = pwm_max;
    ++stub.pwm_calls;
}

void kaf_hal_log(const char *line)
{
    size_t n = strlen(line);
    if (n >= sizeof stub.log) {
        n = sizeof stub.log - 1u;
    }
    memcpy(stub.log, line, n);
    stub.log[n] = '\0';
    ++stub.log_count;
}

#endif /* !ARDUINO */
