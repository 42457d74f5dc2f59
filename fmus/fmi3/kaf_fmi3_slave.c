/*
 * kaf_fmi3_slave.c -- kafsim's FMI 3.0 Co-Simulation interface, as a translation layer over the
 * generic FMI 2.0 slave (fmus/fmi2/kaf_fmi2_slave.c).
 *
 * The FMI 2.0 slave is compiled into the same binary with FMI2_FUNCTION_PREFIX =
 * <ModelIdentifier>_kaf2_ (kaf_fmi3_fmi2.c; the official header then maps the fmi2* names called
 * here onto the prefixed ones, and source FMUs of several models still link into one program), so
 * every fmi3 call here forwards to the one implementation of the state
 * machine, the range checks, the fixed-tick step contract and the FMU state of kafsim's FMUs:
 * an FMI 3.0 FMU and the FMI 2.0 FMU of a model run the same code for every step.
 *
 * FMI 3.0 value references are unique over all variables: the builder numbers the variables
 * 1, 2, ... in table order (the index FMI 2.0's <ModelStructure> uses) and generates
 * kaf_fmi3_vrs.h, which maps each to its FMI 2.0 type and per-type value reference; value
 * reference 0 is the independent variable `time` (FMI 3.0 requires one), kept here.
 * Types: Real -> Float64, Integer -> Int32, Boolean -> Boolean (fmi3Boolean is a C bool).
 * Not supported (fmi3Error with a message): Model Exchange, Scheduled Execution, event mode,
 * clocks, early return, intermediate update, the other variable types.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kaf_fmi3_prefix.h" /* generated: FMI2_FUNCTION_PREFIX <ModelIdentifier>_kaf2_ */
#include "fmi2Functions.h"
#include "fmi3Functions.h"

#include "kaf_model.h"     /* generated: <ModelIdentifier>_vars.h (KAF_MODEL_IDENTIFIER, KAF_GUID) */
#include "kaf_fmi3_vrs.h"  /* generated: KAF3_N_VARS, kaf3_type[], kaf3_vr2[] */

#define KAF3_MSG_LEN 1024

typedef struct {
    fmi2Component c2;                  /* the FMI 2.0 slave's instance */
    fmi2CallbackFunctions cb;          /* what it was given (its logger is kaf3_logger) */
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    double time;                       /* the independent variable (value reference 0) */
} Kaf3Instance;

static fmi3Status kaf3_status(fmi2Status s) {
    switch (s) {
    case fmi2OK: return fmi3OK;
    case fmi2Warning: return fmi3Warning;
    case fmi2Discard: return fmi3Discard;
    case fmi2Error: return fmi3Error;
    case fmi2Fatal: return fmi3Fatal;
    default: return fmi3Error; /* fmi2Pending: never returned (no asynchronous steps) */
    }
}

static fmi3Status kaf3_status_of_fmi2(fmi2Status s) { return kaf3_status(s); }

/* The FMI 2.0 slave's messages, formatted and handed to the FMI 3.0 logger. */
static void kaf3_logger(fmi2ComponentEnvironment env, fmi2String instanceName, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Kaf3Instance *k = (Kaf3Instance *)env;
    char buf[KAF3_MSG_LEN];
    va_list ap;
    (void)instanceName;
    if (!k || !k->log) return;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message ? message : "", ap);
    va_end(ap);
    k->log(k->env, kaf3_status_of_fmi2(status), category ? category : "logStatusError", buf);
}

static void kaf3_msg(Kaf3Instance *k, fmi3Status status, const char *fmt, ...) {
    char buf[KAF3_MSG_LEN];
    va_list ap;
    if (!k || !k->log) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    k->log(k->env, status, status == fmi3OK ? "logCalls" : "logStatusError", buf);
}

static fmi3Status kaf3_unsupported(fmi3Instance instance, const char *fn) {
    kaf3_msg((Kaf3Instance *)instance, fmi3Error, "%s: not supported by %s (FMI 3.0 Co-Simulation with "
             "Float64, Int32 and Boolean variables, no event mode, no clocks)", fn, KAF_MODEL_IDENTIFIER);
    return fmi3Error;
}

/* FMI 3.0 value references -> FMI 2.0 ones of one type; 0 and a message when one is not of it. */
static int kaf3_map(Kaf3Instance *k, const char *fn, KafType t, const fmi3ValueReference vr[], size_t nvr,
                    size_t nValues, fmi2ValueReference *out) {
    size_t i;
    static const char *const names[] = {"Float64", "Int32", "Boolean"};
    if (nValues != nvr) {
        kaf3_msg(k, fmi3Error, "%s: nValues = %lu is not allowed: must equal nValueReferences = %lu "
                 "(every variable is a scalar)", fn, (unsigned long)nValues, (unsigned long)nvr);
        return 0;
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] < 1u || vr[i] > KAF3_N_VARS || kaf3_type[vr[i] - 1u] != (unsigned char)t) {
            kaf3_msg(k, fmi3Error, "%s: value reference %u is not a %s variable of %s", fn, vr[i], names[t],
                     KAF_MODEL_IDENTIFIER);
            return 0;
        }
        out[i] = kaf3_vr2[vr[i] - 1u];
    }
    return 1;
}

#define KAF3_CHUNK 64

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    if (!k) return fmi3Error;
    return kaf3_status(fmi2SetDebugLogging(k->c2, loggingOn ? fmi2True : fmi2False, nCategories,
                                                (const fmi2String *)categories));
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    Kaf3Instance tmp, *k;
    (void)resourcePath;
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    memset(&tmp, 0, sizeof tmp);
    tmp.env = instanceEnvironment;
    tmp.log = logMessage;
    if (eventModeUsed || earlyReturnAllowed || nRequiredIntermediateVariables > 0) {
        kaf3_msg(&tmp, fmi3Error, "fmi3InstantiateCoSimulation: %s has no event mode, early return or "
                 "intermediate variables (eventModeUsed = %d, earlyReturnAllowed = %d, "
                 "nRequiredIntermediateVariables = %lu)", KAF_MODEL_IDENTIFIER, (int)eventModeUsed,
                 (int)earlyReturnAllowed, (unsigned long)nRequiredIntermediateVariables);
        return NULL;
    }
    if (!instantiationToken || strcmp(instantiationToken, KAF_GUID) != 0) {
        kaf3_msg(&tmp, fmi3Error, "fmi3InstantiateCoSimulation: instantiationToken '%s' does not match this "
                 "binary's '%s' (modelDescription.xml and binary come from different builds)",
                 instantiationToken ? instantiationToken : "(null)", KAF_GUID);
        return NULL;
    }
    k = (Kaf3Instance *)calloc(1, sizeof *k);
    if (!k) {
        kaf3_msg(&tmp, fmi3Error, "fmi3InstantiateCoSimulation: out of memory");
        return NULL;
    }
    k->env = instanceEnvironment;
    k->log = logMessage;
    k->cb.logger = kaf3_logger;
    k->cb.allocateMemory = NULL;
    k->cb.freeMemory = NULL;
    k->cb.stepFinished = NULL;
    k->cb.componentEnvironment = k;
    k->c2 = fmi2Instantiate(instanceName, fmi2CoSimulation, KAF_GUID, NULL, &k->cb,
                                 visible ? fmi2True : fmi2False, loggingOn ? fmi2True : fmi2False);
    if (!k->c2) {
        free(k);
        return NULL;
    }
    return k;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    if (!k) return;
    fmi2FreeInstance(k->c2);
    free(k);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    fmi2Status s;
    if (!k) return fmi3Error;
    s = fmi2SetupExperiment(k->c2, toleranceDefined ? fmi2True : fmi2False, tolerance, startTime,
                                 stopTimeDefined ? fmi2True : fmi2False, stopTime);
    if (s <= fmi2Warning) k->time = startTime;
    if (s > fmi2Warning) return kaf3_status(s);
    return kaf3_status(fmi2EnterInitializationMode(k->c2));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    return k ? kaf3_status(fmi2ExitInitializationMode(k->c2)) : fmi3Error;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    return k ? kaf3_status(fmi2Terminate(k->c2)) : fmi3Error;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    if (!k) return fmi3Error;
    k->time = 0.0;
    return kaf3_status(fmi2Reset(k->c2));
}

/* Get/Set in chunks of KAF3_CHUNK (no allocation). */
#define KAF3_GETSET(STORAGE, NAME, T3, T2, KT, CALL, CONV_IN, CONV_OUT, CONST)                          \
    STORAGE fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, CONST T3 values[], \
                    size_t nValues) {                                                                \
        Kaf3Instance *k = (Kaf3Instance *)instance;                                                  \
        fmi2ValueReference v2[KAF3_CHUNK];                                                           \
        T2 buf[KAF3_CHUNK];                                                                          \
        size_t i, j, n;                                                                              \
        fmi2Status s, worst = fmi2OK;                                                                \
        if (!k) return fmi3Error;                                                                    \
        if (nvr > 0 && (!vr || !values)) {                                                           \
            kaf3_msg(k, fmi3Error, #NAME ": valueReferences[] or values[] is NULL");                 \
            return fmi3Error;                                                                        \
        }                                                                                            \
        if (nValues != nvr) {                                                                        \
            fmi2ValueReference dummy[1];                                                             \
            kaf3_map(k, #NAME, KT, vr, nvr, nValues, dummy);                                         \
            return fmi3Error;                                                                        \
        }                                                                                            \
        for (i = 0; i < nvr; i += n) {                                                               \
            n = nvr - i < KAF3_CHUNK ? nvr - i : KAF3_CHUNK;                                         \
            if (!kaf3_map(k, #NAME, KT, vr + i, n, n, v2)) return fmi3Error;                         \
            CONV_IN;                                                                                 \
            s = CALL;                                                                                \
            if (s > fmi2Warning) return kaf3_status(s);                                              \
            if (s > worst) worst = s;                                                                \
            CONV_OUT;                                                                                \
        }                                                                                            \
        return kaf3_status(worst);                                                                   \
    }

KAF3_GETSET(static, kaf3_get_float64, fmi3Float64, fmi2Real, KAF_REAL, fmi2GetReal(k->c2, v2, n, buf), (void)0,
            for (j = 0; j < n; j++) values[i + j] = buf[j], )

/* time (value reference 0) here, the model's Float64 variables from the FMI 2.0 slave */
fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    size_t i, start = 0;
    fmi3Status s, worst = fmi3OK;
    if (!k || nvr == 0 || !vr || !values || nValues != nvr)
        return kaf3_get_float64(instance, vr, nvr, values, nValues);
    for (i = 0; i <= nvr; i++) {
        if (i == nvr || vr[i] == 0u) {
            if (i > start) {
                s = kaf3_get_float64(instance, vr + start, i - start, values + start, i - start);
                if (s > fmi3Warning) return s;
                if (s > worst) worst = s;
            }
            if (i < nvr) values[i] = k->time;
            start = i + 1;
        }
    }
    return worst;
}
KAF3_GETSET(, fmi3GetInt32, fmi3Int32, fmi2Integer, KAF_INTEGER, fmi2GetInteger(k->c2, v2, n, buf), (void)0,
            for (j = 0; j < n; j++) values[i + j] = (fmi3Int32)buf[j], )
KAF3_GETSET(, fmi3GetBoolean, fmi3Boolean, fmi2Boolean, KAF_BOOLEAN, fmi2GetBoolean(k->c2, v2, n, buf),
            (void)0, for (j = 0; j < n; j++) values[i + j] = buf[j] ? fmi3True : fmi3False, )
KAF3_GETSET(, fmi3SetFloat64, fmi3Float64, fmi2Real, KAF_REAL, fmi2SetReal(k->c2, v2, n, buf),
            for (j = 0; j < n; j++) buf[j] = values[i + j], (void)0, const)
KAF3_GETSET(, fmi3SetInt32, fmi3Int32, fmi2Integer, KAF_INTEGER, fmi2SetInteger(k->c2, v2, n, buf),
            for (j = 0; j < n; j++) buf[j] = (fmi2Integer)values[i + j], (void)0, const)
KAF3_GETSET(, fmi3SetBoolean, fmi3Boolean, fmi2Boolean, KAF_BOOLEAN, fmi2SetBoolean(k->c2, v2, n, buf),
            for (j = 0; j < n; j++) buf[j] = values[i + j] ? fmi2True : fmi2False, (void)0, const)

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    return k ? kaf3_status(fmi2GetFMUstate(k->c2, (fmi2FMUstate *)FMUState)) : fmi3Error;
}

/* time after a state was restored: the slave's last successful time (a stepping state), else unchanged */
static void kaf3_sync_time(Kaf3Instance *k) {
    fmi2Real t;
    if (fmi2GetRealStatus(k->c2, fmi2LastSuccessfulTime, &t) == fmi2OK) k->time = t;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    fmi2Status s;
    if (!k) return fmi3Error;
    s = fmi2SetFMUstate(k->c2, (fmi2FMUstate)FMUState);
    if (s <= fmi2Warning) kaf3_sync_time(k);
    return kaf3_status(s);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    return k ? kaf3_status(fmi2FreeFMUstate(k->c2, (fmi2FMUstate *)FMUState)) : fmi3Error;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    return k ? kaf3_status(fmi2SerializedFMUstateSize(k->c2, (fmi2FMUstate)FMUState, size)) : fmi3Error;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    return k ? kaf3_status(fmi2SerializeFMUstate(k->c2, (fmi2FMUstate)FMUState, (fmi2Byte *)serializedState,
                                                      size))
             : fmi3Error;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    return k ? kaf3_status(fmi2DeSerializeFMUstate(k->c2, (const fmi2Byte *)serializedState, size,
                                                        (fmi2FMUstate *)FMUState))
             : fmi3Error;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    Kaf3Instance *k = (Kaf3Instance *)instance;
    fmi2Status s;
    if (!k) return fmi3Error;
    s = fmi2DoStep(k->c2, currentCommunicationPoint, communicationStepSize,
                        noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = s >= fmi2Error ? fmi3True : fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (s <= fmi2Warning) k->time = currentCommunicationPoint + communicationStepSize;
    if (lastSuccessfulTime) *lastSuccessfulTime = k->time;
    return kaf3_status(s);
}

/* ---- the rest of the FMI 3.0 API: not supported ---- */
fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)instanceEnvironment;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "fmi3InstantiateModelExchange: " KAF_MODEL_IDENTIFIER " is a Co-Simulation FMU only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)instanceEnvironment;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "fmi3InstantiateScheduledExecution: " KAF_MODEL_IDENTIFIER " is a Co-Simulation FMU only");
    return NULL;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    
    return kaf3_unsupported(instance, "fmi3EnterEventMode");
}

fmi3Status fmi3GetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3GetFloat32");
}

fmi3Status fmi3GetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int8 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3GetInt8");
}

fmi3Status fmi3GetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt8 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3GetUInt8");
}

fmi3Status fmi3GetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int16 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3GetInt16");
}

fmi3Status fmi3GetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt16 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3GetUInt16");
}

fmi3Status fmi3GetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3GetUInt32");
}

fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3GetInt64");
}

fmi3Status fmi3GetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3GetUInt64");
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3String values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3GetString");
}

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)valueSizes; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3GetBinary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Clock values[]) {
    (void)valueReferences; (void)nValueReferences; (void)values;
    return kaf3_unsupported(instance, "fmi3GetClock");
}

fmi3Status fmi3SetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3SetFloat32");
}

fmi3Status fmi3SetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int8 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3SetInt8");
}

fmi3Status fmi3SetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt8 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3SetUInt8");
}

fmi3Status fmi3SetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int16 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3SetInt16");
}

fmi3Status fmi3SetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt16 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3SetUInt16");
}

fmi3Status fmi3SetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3SetUInt32");
}

fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3SetInt64");
}

fmi3Status fmi3SetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3SetUInt64");
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3String values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3SetString");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)valueSizes; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3SetBinary");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Clock values[]) {
    (void)valueReferences; (void)nValueReferences; (void)values;
    return kaf3_unsupported(instance, "fmi3SetClock");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference, size_t* nDependencies) {
    (void)valueReference; (void)nDependencies;
    return kaf3_unsupported(instance, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return kaf3_unsupported(instance, "fmi3GetVariableDependencies");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    return kaf3_unsupported(instance, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    return kaf3_unsupported(instance, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    
    return kaf3_unsupported(instance, "fmi3EnterConfigurationMode");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    
    return kaf3_unsupported(instance, "fmi3ExitConfigurationMode");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers;
    return kaf3_unsupported(instance, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; (void)qualifiers;
    return kaf3_unsupported(instance, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return kaf3_unsupported(instance, "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return kaf3_unsupported(instance, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals;
    return kaf3_unsupported(instance, "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return kaf3_unsupported(instance, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return kaf3_unsupported(instance, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return kaf3_unsupported(instance, "fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    
    return kaf3_unsupported(instance, "fmi3EvaluateDiscreteStates");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate, fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged, fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined, fmi3Float64* nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime;
    return kaf3_unsupported(instance, "fmi3UpdateDiscreteStates");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    
    return kaf3_unsupported(instance, "fmi3EnterContinuousTimeMode");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return kaf3_unsupported(instance, "fmi3CompletedIntegratorStep");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return kaf3_unsupported(instance, "fmi3SetTime");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    return kaf3_unsupported(instance, "fmi3SetContinuousStates");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates) {
    (void)derivatives; (void)nContinuousStates;
    return kaf3_unsupported(instance, "fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators; (void)nEventIndicators;
    return kaf3_unsupported(instance, "fmi3GetEventIndicators");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    return kaf3_unsupported(instance, "fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    (void)nominals; (void)nContinuousStates;
    return kaf3_unsupported(instance, "fmi3GetNominalsOfContinuousStates");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t* nEventIndicators) {
    (void)nEventIndicators;
    return kaf3_unsupported(instance, "fmi3GetNumberOfEventIndicators");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t* nContinuousStates) {
    (void)nContinuousStates;
    return kaf3_unsupported(instance, "fmi3GetNumberOfContinuousStates");
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    
    return kaf3_unsupported(instance, "fmi3EnterStepMode");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    return kaf3_unsupported(instance, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    return kaf3_unsupported(instance, "fmi3ActivateModelPartition");
}

