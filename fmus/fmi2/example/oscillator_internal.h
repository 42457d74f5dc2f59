/*
 * oscillator_internal.h -- hidden state of the example FMU KafOscillator.
 *
 * Pattern for every kafsim model: include the slave contract, define ModelInternal (plain
 * values only: FMU states are byte copies), and implement the three callbacks of
 * kaf_fmi2_slave.h in the model's C file.
 */
#ifndef OSCILLATOR_INTERNAL_H
#define OSCILLATOR_INTERNAL_H

#include <stdint.h>

#include "kaf_fmi2_slave.h"

typedef struct ModelInternal {
    int64_t n;   /* steps done since initialisation */
    double work; /* input work done on the oscillator [J] */
} ModelInternal;

#endif /* OSCILLATOR_INTERNAL_H */
