/* stub/Arduino.h -- stands in for the Arduino core's header when the sketch file
 * (kafsim_due.ino) is compiled on the host as C++ (tests/test_bridge_firmware.py). The sketch
 * file uses nothing from it: all hardware access is behind kaf_hal.h. */
#ifndef KAF_STUB_ARDUINO_H
#define KAF_STUB_ARDUINO_H
#include <stdint.h>
#endif
