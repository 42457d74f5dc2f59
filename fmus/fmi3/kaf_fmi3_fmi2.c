/*
 * kaf_fmi3_fmi2.c -- the generic FMI 2.0 slave, compiled into an FMI 3.0 FMU under the prefix
 * <ModelIdentifier>_kaf2_ (KafPlant_kaf2_fmi2DoStep, ...), which kaf_fmi3_slave.c calls. Nothing of
 * its own.
 */
#include "kaf_fmi3_prefix.h" /* generated: FMI2_FUNCTION_PREFIX */
#include "kaf_fmi2_slave.c"
