/* Hidden state of the KafPatient FMU (plain values only: FMU states are byte copies). */
#ifndef KAF_PATIENT_FMU_INTERNAL_H
#define KAF_PATIENT_FMU_INTERNAL_H

#include "kaf_fmi2_slave.h"
#include "kaf_patient.h"

typedef struct ModelInternal {
    KafPatientParams params;   /* resolved at initialisation from the FMU parameters */
    KafPatientState state;     /* delay line, activations, generator, random kick */
    int32_t started;           /* 0 until the first step (which fixes the inner grid's t0) */
} ModelInternal;

#endif
