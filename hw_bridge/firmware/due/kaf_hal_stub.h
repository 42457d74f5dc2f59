/* kaf_hal_stub.h -- the host stub of kaf_hal.h: in-memory fakes that tests drive (ctypes). */
#ifndef KAF_HAL_STUB_H
#define KAF_HAL_STUB_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* bytes "from the PC" for kaf_hal_serial_read() (returns 0 if they do not fit) */
int kaf_stub_feed(const uint8_t *data, size_t n);
/* take (and clear) what the sketch wrote with kaf_hal_serial_write(); returns the count */
size_t kaf_stub_take_tx(uint8_t *out, size_t cap);
void kaf_stub_set_micros(uint32_t now_us);
void kaf_stub_set_sensors(const int32_t counts[4], const int32_t codes[3]);
/* the PWM last applied with kaf_hal_set_pwm() and its pwm_max */
void kaf_stub_pwm(int32_t out[3], int32_t *pwm_max);
uint32_t kaf_stub_pwm_calls(void);
/* the last kaf_hal_log() line ("" if none) and how many there were */
const char *kaf_stub_last_log(void);
uint32_t kaf_stub_log_count(void);
uint32_t kaf_stub_baud(void);
/* the whole stub back to power-up (the sketch's own state is reset by kaf_sketch_setup()) */
void kaf_stub_reset(void);

#ifdef __cplusplus
}
#endif

#endif /* KAF_HAL_STUB_H */
