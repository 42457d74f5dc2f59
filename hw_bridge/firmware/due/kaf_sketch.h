/* kaf_sketch.h -- the Due sketch's logic, independent of the Arduino API (see kaf_sketch.c). */
#ifndef KAF_SKETCH_H
#define KAF_SKETCH_H

#include "kaf_proto.h"

#ifdef __cplusplus
extern "C" {
#endif

#define KAF_SKETCH_NAME "kafsim-due"
#define KAF_SKETCH_VERSION_MAJOR 0
#define KAF_SKETCH_VERSION_MINOR 1
#define KAF_SKETCH_VERSION_PATCH 0
#define KAF_SKETCH_BAUD 921600u /* ignored by the native USB port (USB CDC) */

/* Arduino setup(): HAL, then the board session (state IDLE, PWM 0). */
void kaf_sketch_setup(void);
/* Arduino loop(): bytes from the PC into the protocol, then the watchdog. Never blocks. */
void kaf_sketch_loop(void);
/* The board session (read only; for tests and diagnostics). */
const KafBoard *kaf_sketch_board(void);

#ifdef __cplusplus
}
#endif

#endif /* KAF_SKETCH_H */
