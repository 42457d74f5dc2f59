/*
 * kaf_fmi2_slave.h -- contract between kafsim's generic FMI 2.0 Co-Simulation slave
 * (kaf_fmi2_slave.c) and one model.
 *
 * A model provides three things:
 *   1. a variable table in Python (fmus/fmu_builder.py), from which the builder generates
 *      <ModelIdentifier>_vars.h: `struct ModelData` with one field per variable, plus
 *      `ModelInternal internal;` as its last member;
 *   2. an internal header that includes this file and defines `ModelInternal` (the model's
 *      hidden state: plain values and fixed-size arrays only, NO pointers, because FMU
 *      states are byte copies of ModelData);
 *   3. C sources implementing the three callbacks declared below.
 *
 * Call order (driven by the FMI master through the generic slave):
 *   fmi2Instantiate / fmi2Reset: start values are written into ModelData, then model_reset().
 *   fmi2Set*: inputs and parameters are copied into ModelData after range checks.
 *   fmi2ExitInitializationMode: model_exit_initialization() validates parameters, initialises
 *      the internal state and writes the initial outputs.
 *   fmi2DoStep(t, h): model_do_step() advances from t to t + h and writes the outputs; an FMU on a
 *      tick grid gets one call per tick of the step (h = the tick), the inputs held between them.
 *   fmi2Get* in Initialization Mode: model_exit_initialization() runs on a scratch COPY of
 *      ModelData, so initial outputs reflect the parameters and inputs set so far.
 *
 * Rules for the callbacks:
 *   - They are pure functions of *m: no globals, no I/O, no allocation (they may be called
 *     on copies of ModelData, and several instances live in one process).
 *   - They never exit, abort or print; they report through the return code and `msg`
 *     (a NUL-terminated buffer of `n` bytes, empty on entry; it is passed to the FMI logger).
 *   - Outputs change only in model_exit_initialization and model_do_step, so no output has
 *     direct feedthrough from an input at the same communication point.
 */
#ifndef KAF_FMI2_SLAVE_H
#define KAF_FMI2_SLAVE_H

#include <stddef.h>
#include <stdint.h>

/* Defined in the generated <ModelIdentifier>_vars.h. */
typedef struct ModelData ModelData;

/* Return codes of model_do_step. */
#define KAF_STEP_OK 0      /* step done */
#define KAF_STEP_WARNING 1 /* step done; msg logged, fmi2Warning returned */
#define KAF_STEP_ERROR 2   /* msg logged, fmi2Error returned, instance enters the Error state */
#define KAF_STEP_DISCARD 3 /* step not done; msg logged, fmi2Discard, instance in StepFailed */
#define KAF_STEP_EVENT 4   /* step done, fmi2OK returned; msg logged with status fmi2Warning in the
                              category logStatusWarning (e.g. the controller's safety trip) */

/* After start values were written: clear the internal state (ModelData.internal). */
void model_reset(ModelData *m);

/* Validate the parameters, initialise the internal state and write the initial outputs.
 * Returns 0 on success; any other value is an error described in msg. */
int model_exit_initialization(ModelData *m, char *msg, size_t n);

/* Advance from time t [s] by h [s] (h is the fixed step when the FMU has one).
 * Returns one of KAF_STEP_OK, KAF_STEP_WARNING, KAF_STEP_ERROR, KAF_STEP_DISCARD. */
int model_do_step(ModelData *m, double t, double h, char *msg, size_t n);

/* ---- used by the generated variable table (not by models) ---- */
typedef enum { KAF_REAL = 0, KAF_INTEGER = 1, KAF_BOOLEAN = 2 } KafType;
typedef enum { KAF_PARAMETER = 0, KAF_INPUT = 1, KAF_OUTPUT = 2, KAF_LOCAL = 3 } KafCausality;
typedef enum { KAF_FIXED = 0, KAF_TUNABLE = 1, KAF_DISCRETE = 2, KAF_CONTINUOUS = 3 } KafVariability;

/* One row per variable; rows of a type are indexed by value reference (O(1) access). */
typedef struct {
    unsigned int vr;         /* value reference = index among the variables of this type */
    KafType type;
    size_t offset;           /* offsetof(ModelData, field) */
    KafCausality causality;
    KafVariability variability;
    int has_min, has_max;
    double min, max;         /* inclusive bounds, checked on fmi2Set* */
    const char *name;        /* FMI variable name */
    const char *unit;        /* "" when the variable has no unit */
} KafVarInfo;

#endif /* KAF_FMI2_SLAVE_H */
