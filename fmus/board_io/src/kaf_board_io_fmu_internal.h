/* Hidden state of the KafBoardIO FMU. */
#ifndef KAF_BOARD_IO_FMU_INTERNAL_H
#define KAF_BOARD_IO_FMU_INTERNAL_H

#include "kaf_fmi2_slave.h"
#include "kaf_board_io.h"

typedef struct ModelInternal {
    KafBoardIOParams params;
    KafRng rng;
} ModelInternal;

#endif
