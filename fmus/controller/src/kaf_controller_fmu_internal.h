/* Hidden state of the controller FMU KafController: the firmware's controller core itself. */
#ifndef KAF_CONTROLLER_FMU_INTERNAL_H
#define KAF_CONTROLLER_FMU_INTERNAL_H

#include "kaf_fmi2_slave.h"
#include "kaf_ctrl.h"

typedef struct ModelInternal {
    KafController ctrl;
    int started;   /* the first tick with a sensor reading has happened (kaf_controller_fmu.c) */
    uint32_t logged_trip;   /* the trip already logged (TRIPPED bit set once logged) */
    uint32_t last_status;   /* last tick's status word (the yield events: YIELDING, PATIENT_STOP) */
} ModelInternal;

#endif
