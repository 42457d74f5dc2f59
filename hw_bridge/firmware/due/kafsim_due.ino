/* kafsim_due.ino -- the kafsim controller board: Arduino Due (SAM3X8E) sketch.
 *
 * The board side of the PC <-> board protocol (docs/protocol.md) on the Due's native USB port
 * (SerialUSB): HELLO / CONFIG / START, then one controller step per SENSORS tick, answered by
 * ACTUATE; STOP; the watchdog zeroes the PWM after a stated silence. The control law is the
 * controller core (kaf_ctrl.c), the protocol kaf_proto.c: both unchanged from
 * fmus/controller/core (with the protocol of hw_bridge/firmware/proto), compiled into the controller FMU and the emulated board too.
 *
 * All logic is in kaf_sketch.c (plain C, HAL calls only); this file only hands setup() and
 * loop() to it, so the logic also compiles on the host against the stub HAL (kaf_hal_stub.c).
 * Build and flash: hw_bridge/firmware/due/README.md (make -C hw_bridge/firmware/due upload).
 */
#include "kaf_sketch.h"

void setup()
{
    kaf_sketch_setup();
}

void loop()
{
    kaf_sketch_loop();
}
