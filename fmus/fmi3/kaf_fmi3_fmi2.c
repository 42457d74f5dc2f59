/*
 * kaf_fmi3_fmi2.c -- the generic FMI 2.0 slave, compiled into an FMI 3.0 FMU under the prefix
 * kaf2_ (kaf2_fmi2DoStep, ...), which kaf_fmi3_slave.c calls. Nothing of its own.
 */
#define FMI2_FUNCTION_PREFIX kaf2_
#include "kaf_fmi2_slave.c"
