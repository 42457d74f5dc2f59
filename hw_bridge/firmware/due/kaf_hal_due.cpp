/* kaf_hal_due.cpp -- kaf_hal.h on the Arduino Due (SAM3X8E, Arduino core arduino:sam).
 *
 * Compiled only against the Arduino SAM core (ARDUINO_ARCH_SAM; `kafsim device build --target
 * due`, which CI runs with -Wall -Wextra, tests/test_due_build.py); on the host, kaf_hal_stub.c
 * stands in. It is compiled and linked in CI but has never run (no Due emulator exists): check
 * it on a board (docs/hil.md, "First run on a new board").
 *
 * Pin map (docs/hil.md):
 *   theta encoder  hardware QDEC of TC0: A = pin 2 (PB25/TIOA0), B = pin 13 (PB27/TIOB0)
 *   phi encoder    hardware QDEC of TC2: A = pin 5 (PC25/TIOA6), B = pin 4 (PC26/TIOB6)
 *   alpha encoder  software x4 decoding (pin-change interrupts): A = pin 22, B = pin 23
 *   psi encoder    software x4 decoding (pin-change interrupts): A = pin 24, B = pin 25
 *   current sensors (ACS712 via 2:3 dividers): theta A0, phi A1, alpha A2 (12-bit ADC)
 *   motor drivers (L298): enable/PWM theta 6, phi 7, alpha 8 (12-bit PWM);
 *                         IN1/IN2 theta 30/31, phi 32/33, alpha 34/35
 *   PC link: the native USB port (SerialUSB); the LED (pin 13 is an encoder input, so the
 *   LED is not used: watchdog events are counted in HELLO_REPLY instead)
 */
#if defined(ARDUINO_ARCH_SAM)

#include <Arduino.h>

#include "kaf_hal.h"

static const uint8_t PWM_PIN[3] = {6, 7, 8};
static const uint8_t IN1_PIN[3] = {30, 32, 34};
static const uint8_t IN2_PIN[3] = {31, 33, 35};
static const uint8_t ADC_PIN[3] = {A0, A1, A2};
static const uint8_t SW_A_PIN[2] = {22, 24}; /* alpha, psi */
static const uint8_t SW_B_PIN[2] = {23, 25};
#define PWM_FULL 4095 /* analogWriteResolution(12) */

/* x4 decoding of software encoders: transition (prev << 2 | now), state = A << 1 | B;
 * A leading B counts up; an impossible transition (both lines changed) counts 0 */
static const int8_t QDEC_STEP[16] = {0, -1, +1, 0, +1, 0, 0, -1, -1, 0, 0, +1, 0, +1, -1, 0};
static volatile int32_t sw_count[2];
static volatile uint8_t sw_state[2];

static uint8_t sw_read(int k)
{
    return (uint8_t)((digitalRead(SW_A_PIN[k]) << 1) | digitalRead(SW_B_PIN[k]));
}

static void sw_update(int k)
{
    uint8_t now = sw_read(k);
    sw_count[k] += QDEC_STEP[(sw_state[k] << 2) | now];
    sw_state[k] = now;
}

static void isr_alpha(void) { sw_update(0); }
static void isr_psi(void) { sw_update(1); }

static void qdec_start(Tc *tc, uint32_t id)
{
    pmc_enable_periph_clk(id);
    tc->TC_CHANNEL[0].TC_CMR = TC_CMR_TCCLKS_XC0;
    tc->TC_BMR = TC_BMR_QDEN | TC_BMR_POSEN | TC_BMR_EDGPHA;
    tc->TC_CHANNEL[0].TC_CCR = TC_CCR_CLKEN | TC_CCR_SWTRG;
}

void kaf_hal_init(uint32_t baud)
{
    int k;
    SerialUSB.begin(baud);
    analogReadResolution(12);
    analogWriteResolution(12);
    for (k = 0; k < 3; ++k) {
        pinMode(IN1_PIN[k], OUTPUT);
        pinMode(IN2_PIN[k], OUTPUT);
        digitalWrite(IN1_PIN[k], LOW);
        digitalWrite(IN2_PIN[k], LOW);
        analogWrite(PWM_PIN[k], 0);
    }
    /* hardware quadrature decoders: the pins to peripheral B (TIOAx/TIOBx) */
    PIO_Configure(PIOB, PIO_PERIPH_B, PIO_PB25B_TIOA0 | PIO_PB27B_TIOB0, PIO_DEFAULT);
    qdec_start(TC0, ID_TC0);
    PIO_Configure(PIOC, PIO_PERIPH_B, PIO_PC25B_TIOA6 | PIO_PC26B_TIOB6, PIO_DEFAULT);
    qdec_start(TC2, ID_TC6);
    /* software decoders */
    for (k = 0; k < 2; ++k) {
        pinMode(SW_A_PIN[k], INPUT_PULLUP);
        pinMode(SW_B_PIN[k], INPUT_PULLUP);
        sw_state[k] = sw_read(k);
        sw_count[k] = 0;
    }
    attachInterrupt(digitalPinToInterrupt(SW_A_PIN[0]), isr_alpha, CHANGE);
    attachInterrupt(digitalPinToInterrupt(SW_B_PIN[0]), isr_alpha, CHANGE);
    attachInterrupt(digitalPinToInterrupt(SW_A_PIN[1]), isr_psi, CHANGE);
    attachInterrupt(digitalPinToInterrupt(SW_B_PIN[1]), isr_psi, CHANGE);
}

size_t kaf_hal_serial_read(uint8_t *buf, size_t cap)
{
    size_t n = 0;
    while (n < cap && SerialUSB.available() > 0) {
        int c = SerialUSB.read();
        if (c < 0) {
            break;
        }
        buf[n++] = (uint8_t)c;
    }
    return n;
}

void kaf_hal_serial_write(const uint8_t *data, size_t n)
{
    SerialUSB.write(data, n);
}

uint32_t kaf_hal_micros(void)
{
    return (uint32_t)micros();
}

void kaf_hal_read_encoders(int32_t counts[4])
{
    counts[0] = (int32_t)TC0->TC_CHANNEL[0].TC_CV;
    counts[1] = (int32_t)TC2->TC_CHANNEL[0].TC_CV;
    noInterrupts();
    counts[2] = sw_count[0];
    counts[3] = sw_count[1];
    interrupts();
}

void kaf_hal_read_adc(int32_t codes[3])
{
    int k;
    for (k = 0; k < 3; ++k) {
        codes[k] = (int32_t)analogRead(ADC_PIN[k]);
    }
}

void kaf_hal_set_pwm(const int32_t pwm[3], int32_t pwm_max)
{
    int k;
    for (k = 0; k < 3; ++k) {
        int32_t v = pwm_max > 0 ? pwm[k] : 0;
        uint32_t mag = (uint32_t)(v < 0 ? -(int64_t)v : (int64_t)v);
        uint32_t duty = (uint32_t)(((uint64_t)mag * PWM_FULL + (uint32_t)pwm_max / 2u) /
                                   (uint32_t)(pwm_max > 0 ? pwm_max : 1));
        if (duty > PWM_FULL) {
            duty = PWM_FULL;
        }
        /* direction first, then duty; 0 = both IN low (coast) */
        digitalWrite(IN1_PIN[k], v > 0 ? HIGH : LOW);
        digitalWrite(IN2_PIN[k], v < 0 ? HIGH : LOW);
        analogWrite(PWM_PIN[k], duty);
    }
}

void kaf_hal_log(const char *line)
{
    (void)line; /* no second channel to the PC: HELLO_REPLY counts the watchdog trips */
}

#endif /* ARDUINO_ARCH_SAM */
