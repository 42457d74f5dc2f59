/*
 * kaf_fmi2_slave.c -- kafsim's generic FMI 2.0 Co-Simulation slave.
 *
 * Implements every fmi2 function for any model described by a generated variable table
 * (kaf_model.h -> <ModelIdentifier>_vars.h) and the three model callbacks declared in
 * kaf_fmi2_slave.h. The slave owns the FMI state machine, value access by value reference,
 * range and NaN checks, the time grid (t = t0 + k*h for a fixed step), FMU states and logging;
 * the model owns only the physics or the firmware logic.
 *
 * Error contract: every rejected call logs one message naming the function, the variable,
 * the value and the rule, returns fmi2Error and moves the instance to the Error state, from
 * which fmi2Reset or fmi2SetFMUstate recover (fmi2Get* stays available for diagnosis;
 * fmi2Terminate is accepted there quietly because masters call it while cleaning up).
 * Nothing here exits, aborts or prints; a NULL instance yields fmi2Error.
 *
 * Standard C99 only; link with -lm. Needs no Python, no FMI library, no memory callbacks.
 */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define KAF_SLAVE_IMPLEMENTATION
#include "kaf_model.h" /* generated: includes <ModelIdentifier>_vars.h */

#ifndef KAF_FIXED_STEP
#error "the generated variable header must define KAF_FIXED_STEP (0.0 for a variable step)"
#endif

/* C99 compile-time check: fmi2Integer and the int32_t fields of ModelData must agree. */
typedef char kaf_int_size_check[(sizeof(fmi2Integer) == sizeof(int32_t)) ? 1 : -1];

#define KAF_MSG_LEN 512
#define KAF_STRINGIFY_(x) #x
#define KAF_STRINGIFY(x) KAF_STRINGIFY_(x)
#define KAF_STATE_MAGIC 0x4B414632u /* "KAF2" */

/* ---------------------------------------------------------------- states and logging */

typedef enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT = 1 << 1,
    ST_STEP_COMPLETE = 1 << 2,
    ST_STEP_FAILED = 1 << 3,
    ST_TERMINATED = 1 << 4,
    ST_ERROR = 1 << 5
} KafState;

#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED | ST_ERROR)
#define ST_GET (ST_INIT | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED | ST_ERROR)
#define ST_SET (ST_INSTANTIATED | ST_INIT | ST_STEP_COMPLETE)
#define ST_STATUS (ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED)

enum { LOG_WARNING = 1, LOG_DISCARD = 2, LOG_ERROR = 4, LOG_CALLS = 8 };
#define LOG_STATUS (LOG_WARNING | LOG_DISCARD | LOG_ERROR)
static const char *const kaf_category_names[] = {"logStatusWarning", "logStatusDiscard",
                                                 "logStatusError", "logCalls"};
#define KAF_N_CATEGORIES 4

/* Everything an FMU state holds: a byte copy (ModelData contains no pointers by contract). */
typedef struct {
    unsigned int magic;
    unsigned int size;
    char guid[64];
    int state;
    long long k;                 /* steps done since fmi2ExitInitializationMode */
    double t0;                   /* start time from fmi2SetupExperiment */
    double time;                 /* current time (variable-step FMUs; tick FMUs after the final step) */
    int at_stop;                 /* tick FMUs: the final partial step to stopTime was done */
    double last_successful_time; /* fmi2LastSuccessfulTime */
    int stop_defined;
    double stop_time;
    ModelData m;
} KafSnapshot;

typedef struct {
    KafSnapshot s;
    ModelData scratch; /* initial outputs computed in Initialization Mode */
    int scratch_valid;
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    unsigned int log_mask;
    char msg[KAF_MSG_LEN];
} KafInstance;

static const char *kaf_state_name(int st) {
    switch (st) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INIT: return "initializationMode";
    case ST_STEP_COMPLETE: return "stepComplete";
    case ST_STEP_FAILED: return "stepFailed";
    case ST_TERMINATED: return "terminated";
    case ST_ERROR: return "error";
    default: return "unknown";
    }
}

static void kaf_vlog(const char *name, fmi2CallbackLogger logger, fmi2ComponentEnvironment env,
                     fmi2Status status, const char *category, const char *fmt, va_list ap) {
    char text[1024], escaped[2048];
    size_t i, j = 0;
    if (!logger) return;
    vsnprintf(text, sizeof text, fmt, ap);
    /* the logger treats the message as a printf format: escape '%' */
    for (i = 0; text[i] && j + 2 < sizeof escaped; i++) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    logger(env, name ? name : "kaf", status, category, escaped);
}

static void kaf_log(KafInstance *c, fmi2Status status, unsigned int cat, const char *fmt, ...) {
    va_list ap;
    int idx = 0;
    if (!c || !(c->log_mask & cat)) return;
    while (idx < KAF_N_CATEGORIES - 1 && !(cat & (1u << idx))) idx++;
    va_start(ap, fmt);
    kaf_vlog(c->name, c->logger, c->env, status, kaf_category_names[idx], fmt, ap);
    va_end(ap);
}

/* Log an error, enter the Error state, return fmi2Error. */
static fmi2Status kaf_fail(KafInstance *c, const char *fmt, ...) {
    va_list ap;
    if (!c) return fmi2Error;
    if (c->log_mask & LOG_ERROR) {
        va_start(ap, fmt);
        kaf_vlog(c->name, c->logger, c->env, fmi2Error, "logStatusError", fmt, ap);
        va_end(ap);
    }
    c->s.state = ST_ERROR;
    c->scratch_valid = 0;
    return fmi2Error;
}

/* Shortest of %.15g / %.17g that reads back as x. */
static const char *kaf_num(char *buf, size_t n, double x) {
    snprintf(buf, n, "%.15g", x);
    if (strtod(buf, NULL) != x) snprintf(buf, n, "%.17g", x);
    return buf;
}

static void kaf_states_text(char *buf, size_t n, int mask) {
    int bit, first = 1;
    size_t len;
    buf[0] = '\0';
    for (bit = 1; bit <= ST_ERROR; bit <<= 1) {
        if (!(mask & bit)) continue;
        len = strlen(buf);
        snprintf(buf + len, n - len, "%s%s", first ? "" : ", ", kaf_state_name(bit));
        first = 0;
    }
}

/* 1 if the call is allowed in the current state; otherwise fails the instance. */
static int kaf_allowed(KafInstance *c, const char *fn, int mask) {
    char allowed[160];
    if (!c) return 0;
    if (c->s.state & mask) return 1;
    kaf_states_text(allowed, sizeof allowed, mask);
    if (c->s.state == ST_ERROR)
        kaf_fail(c, "%s: not allowed in state error (an earlier call failed); allowed in: %s. "
                    "Recover with fmi2Reset or fmi2SetFMUstate.", fn, allowed);
    else
        kaf_fail(c, "%s: not allowed in state %s; allowed in: %s", fn,
                 kaf_state_name(c->s.state), allowed);
    return 0;
}

#define KAF_ENTER(fn, mask)                                   \
    KafInstance *c = (KafInstance *)comp;                     \
    if (!c) return fmi2Error;                                 \
    if (!kaf_allowed(c, fn, mask)) return fmi2Error;          \
    kaf_log(c, fmi2OK, LOG_CALLS, "%s", fn)

/* ---------------------------------------------------------------- model data helpers */

/* The tick of an FMU that advances on a fixed grid t0 + k*tick (canHandleVariableCommunication-
 * StepSize=false): a build-time constant (KAF_FIXED_STEP) or a parameter (KAF_TICK_FIELD, e.g. the
 * controller's tick_s); 0.0 for an FMU that takes any step. */
static double kaf_tick(const KafInstance *c) {
#ifdef KAF_TICK_FIELD
    return c->s.m.KAF_TICK_FIELD;
#else
    (void)c;
    return KAF_FIXED_STEP;
#endif
}

static double kaf_now(const KafInstance *c) {
    double tick = kaf_tick(c);
    if (tick > 0.0 && !c->s.at_stop) return c->s.t0 + (double)c->s.k * tick;
    return c->s.time;
}

/* How far a master's time may be from the FMU's grid: 1e-6 of a tick, plus 1e-10 of |t| for the
 * rounding a master accumulates when it sums its steps (OMSimulator sends 0.000999999999 s steps
 * near t = 10 s). A wrong step size is off by a sizeable fraction of a tick and still refused. */
static double kaf_grid_tol(double tick, double t) { return 1e-6 * tick + 1e-10 * fabs(t); }

static void kaf_start(KafInstance *c) {
    memset(&c->s.m, 0, sizeof c->s.m);
    kaf_set_start_values(&c->s.m);
    model_reset(&c->s.m);
    c->s.k = 0;
    c->s.at_stop = 0;
    c->s.t0 = 0.0;
    c->s.time = 0.0;
    c->s.last_successful_time = 0.0;
    c->s.stop_defined = 0;
    c->s.stop_time = 0.0;
    c->s.state = ST_INSTANTIATED;
    c->scratch_valid = 0;
}

static const char *kaf_type_name(KafType t) {
    return t == KAF_REAL ? "Real" : t == KAF_INTEGER ? "Integer" : "Boolean";
}

static const char *kaf_causality_name(KafCausality ca) {
    switch (ca) {
    case KAF_PARAMETER: return "parameter";
    case KAF_INPUT: return "input";
    case KAF_OUTPUT: return "output";
    default: return "local";
    }
}

static const KafVarInfo *kaf_table(KafType t, size_t *n) {
    *n = kaf_n_vars[t];
    switch (t) {
    case KAF_REAL: return kaf_real_vars;
    case KAF_INTEGER: return kaf_integer_vars;
    default: return kaf_boolean_vars;
    }
}

/* Real outputs must be finite after the model wrote them. */
static fmi2Status kaf_check_outputs(KafInstance *c, const ModelData *m, const char *fn, double t) {
    size_t i;
    char b[40];
    for (i = 0; i < kaf_n_vars[KAF_REAL]; i++) {
        const KafVarInfo *v = &kaf_real_vars[i];
        double x;
        if (v->causality != KAF_OUTPUT) continue;
        x = *(const double *)((const char *)m + v->offset);
        if (!isfinite(x))
            return kaf_fail(c, "%s: the model produced %s = %s at t = %s s; outputs must be finite",
                            fn, v->name, isnan(x) ? "NaN" : (x > 0 ? "+inf" : "-inf"),
                            kaf_num(b, sizeof b, t));
    }
    return fmi2OK;
}

/* The data Get* reads: in Initialization Mode outputs/locals come from a scratch copy on which
 * model_exit_initialization ran, so they reflect the parameters and inputs set so far. */
static const ModelData *kaf_read_source(KafInstance *c, const char *fn, int need_computed) {
    int rc;
    if (c->s.state != ST_INIT || !need_computed) return &c->s.m;
    if (!c->scratch_valid) {
        memcpy(&c->scratch, &c->s.m, sizeof c->scratch);
        c->msg[0] = '\0';
        rc = model_exit_initialization(&c->scratch, c->msg, sizeof c->msg);
        if (rc != 0) {
            kaf_fail(c, "%s: cannot compute the initial outputs: %s", fn,
                     c->msg[0] ? c->msg : "model_exit_initialization failed without a message");
            return NULL;
        }
        c->scratch_valid = 1;
    }
    return &c->scratch;
}

static int kaf_needs_computed(KafType t, const fmi2ValueReference vr[], size_t nvr) {
    size_t i, n;
    const KafVarInfo *tab = kaf_table(t, &n);
    for (i = 0; i < nvr; i++)
        if (vr[i] < n && (tab[vr[i]].causality == KAF_OUTPUT || tab[vr[i]].causality == KAF_LOCAL))
            return 1;
    return 0;
}

static fmi2Status kaf_get(fmi2Component comp, const char *fn, KafType t,
                          const fmi2ValueReference vr[], size_t nvr, void *values) {
    size_t i, n;
    const KafVarInfo *tab;
    const ModelData *src;
    KAF_ENTER(fn, ST_GET);
    if (nvr == 0) return fmi2OK;
    if (!vr || !values) return kaf_fail(c, "%s: vr[] or value[] is NULL with nvr = %lu", fn,
                                        (unsigned long)nvr);
    tab = kaf_table(t, &n);
    for (i = 0; i < nvr; i++)
        if (vr[i] >= n)
            return kaf_fail(c, "%s: invalid value reference %u: the model has %lu %s variable(s)%s",
                            fn, vr[i], (unsigned long)n, kaf_type_name(t),
                            n ? " (vr 0 .. n-1)" : "");
    src = kaf_read_source(c, fn, c->s.state == ST_INIT && kaf_needs_computed(t, vr, nvr));
    if (!src) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        const char *p = (const char *)src + tab[vr[i]].offset;
        switch (t) {
        case KAF_REAL: ((fmi2Real *)values)[i] = *(const double *)p; break;
        case KAF_INTEGER: ((fmi2Integer *)values)[i] = (fmi2Integer) * (const int32_t *)p; break;
        default: ((fmi2Boolean *)values)[i] = *(const int *)p ? fmi2True : fmi2False; break;
        }
    }
    return fmi2OK;
}

/* Checks one value; returns 0 (ok) or fails the instance. */
static int kaf_check_set(KafInstance *c, const char *fn, const KafVarInfo *v, double x) {
    char b1[40], b2[40], b3[40], allowed[120];
    const char *sp = v->unit[0] ? " " : "";
    if (v->causality == KAF_OUTPUT || v->causality == KAF_LOCAL) {
        kaf_fail(c, "%s: %s (vr %u) is an %s variable and cannot be set; outputs and locals are "
                    "computed by the FMU", fn, v->name, v->vr, kaf_causality_name(v->causality));
        return 1;
    }
    if (v->causality == KAF_PARAMETER && v->variability == KAF_FIXED &&
        !(c->s.state & (ST_INSTANTIATED | ST_INIT))) {
        kaf_fail(c, "%s: %s = %s is not allowed: %s is a fixed parameter and can only be set "
                    "before fmi2ExitInitializationMode (state is %s)", fn, v->name,
                 kaf_num(b1, sizeof b1, x), v->name, kaf_state_name(c->s.state));
        return 1;
    }
    if (v->type == KAF_REAL && !isfinite(x)) {
        kaf_fail(c, "%s: %s = %s is not allowed: must be a finite number", fn, v->name,
                 isnan(x) ? "NaN" : (x > 0 ? "+inf" : "-inf"));
        return 1;
    }
    if ((v->has_min && x < v->min) || (v->has_max && x > v->max)) {
        if (v->has_min && v->has_max)
            snprintf(allowed, sizeof allowed, "in [%s, %s]%s%s", kaf_num(b2, sizeof b2, v->min),
                     kaf_num(b3, sizeof b3, v->max), sp, v->unit);
        else if (v->has_min)
            snprintf(allowed, sizeof allowed, ">= %s%s%s", kaf_num(b2, sizeof b2, v->min), sp,
                     v->unit);
        else
            snprintf(allowed, sizeof allowed, "<= %s%s%s", kaf_num(b2, sizeof b2, v->max), sp,
                     v->unit);
        kaf_fail(c, "%s: %s = %s%s%s is not allowed: must be %s", fn, v->name,
                 kaf_num(b1, sizeof b1, x), sp, v->unit, allowed);
        return 1;
    }
    return 0;
}

static fmi2Status kaf_set(fmi2Component comp, const char *fn, KafType t,
                          const fmi2ValueReference vr[], size_t nvr, const void *values) {
    size_t i, n;
    const KafVarInfo *tab;
    KAF_ENTER(fn, ST_SET);
    if (nvr == 0) return fmi2OK;
    if (!vr || !values) return kaf_fail(c, "%s: vr[] or value[] is NULL with nvr = %lu", fn,
                                        (unsigned long)nvr);
    tab = kaf_table(t, &n);
    /* validate all, then apply all: a rejected call changes nothing */
    for (i = 0; i < nvr; i++) {
        double x;
        if (vr[i] >= n)
            return kaf_fail(c, "%s: invalid value reference %u: the model has %lu %s variable(s)%s",
                            fn, vr[i], (unsigned long)n, kaf_type_name(t),
                            n ? " (vr 0 .. n-1)" : "");
        x = t == KAF_REAL ? ((const fmi2Real *)values)[i]
            : t == KAF_INTEGER ? (double)((const fmi2Integer *)values)[i]
                               : (double)(((const fmi2Boolean *)values)[i] != 0);
        if (kaf_check_set(c, fn, &tab[vr[i]], x)) return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        char *p = (char *)&c->s.m + tab[vr[i]].offset;
        switch (t) {
        case KAF_REAL: *(double *)p = ((const fmi2Real *)values)[i]; break;
        case KAF_INTEGER: *(int32_t *)p = (int32_t)((const fmi2Integer *)values)[i]; break;
        default: *(int *)p = ((const fmi2Boolean *)values)[i] ? fmi2True : fmi2False; break;
        }
    }
    c->scratch_valid = 0;
    return fmi2OK;
}

/* ---------------------------------------------------------------- common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    size_t i;
    int j, unknown = 0;
    KAF_ENTER("fmi2SetDebugLogging", ST_ANY);
    if (nCategories == 0) {
        c->log_mask = loggingOn ? (LOG_STATUS | LOG_CALLS) : LOG_STATUS;
        return fmi2OK;
    }
    if (!categories) return kaf_fail(c, "fmi2SetDebugLogging: categories[] is NULL");
    for (i = 0; i < nCategories; i++) {
        for (j = 0; j < KAF_N_CATEGORIES; j++)
            if (categories[i] && strcmp(categories[i], kaf_category_names[j]) == 0) break;
        if (j == KAF_N_CATEGORIES) {
            kaf_log(c, fmi2Warning, LOG_WARNING,
                    "fmi2SetDebugLogging: unknown log category '%s' ignored; known: "
                    "logStatusWarning, logStatusDiscard, logStatusError, logCalls",
                    categories[i] ? categories[i] : "(null)");
            unknown = 1;
            continue;
        }
        if (loggingOn) c->log_mask |= 1u << j;
        else c->log_mask &= ~(1u << j);
    }
    return unknown ? fmi2Warning : fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    KafInstance tmp, *c;
    size_t len;
    (void)fmuResourceLocation;
    (void)visible;
    memset(&tmp, 0, sizeof tmp);
    tmp.name = (char *)(instanceName ? instanceName : KAF_MODEL_IDENTIFIER);
    tmp.logger = functions ? functions->logger : NULL;
    tmp.env = functions ? functions->componentEnvironment : NULL;
    tmp.log_mask = LOG_STATUS;
    if (fmuType != fmi2CoSimulation) {
        kaf_fail(&tmp, "fmi2Instantiate: %s supports Co-Simulation only (fmuType = %d)",
                 KAF_MODEL_IDENTIFIER, (int)fmuType);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, KAF_GUID) != 0) {
        kaf_fail(&tmp, "fmi2Instantiate: GUID '%s' does not match this binary's GUID '%s' "
                       "(modelDescription.xml and binary come from different builds)",
                 fmuGUID ? fmuGUID : "(null)", KAF_GUID);
        return NULL;
    }
    c = (KafInstance *)calloc(1, sizeof *c);
    if (!c) {
        kaf_fail(&tmp, "fmi2Instantiate: out of memory");
        return NULL;
    }
    len = strlen(tmp.name);
    c->name = (char *)malloc(len + 1);
    if (!c->name) {
        free(c);
        kaf_fail(&tmp, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memcpy(c->name, tmp.name, len + 1);
    c->logger = tmp.logger;
    c->env = tmp.env;
    c->log_mask = LOG_STATUS | (loggingOn ? LOG_CALLS : 0u);
    c->s.magic = KAF_STATE_MAGIC;
    c->s.size = (unsigned int)sizeof(KafSnapshot);
    strncpy(c->s.guid, KAF_GUID, sizeof c->s.guid - 1);
    kaf_start(c);
    kaf_log(c, fmi2OK, LOG_CALLS, "fmi2Instantiate: %s (GUID %s)", KAF_MODEL_IDENTIFIER, KAF_GUID);
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    KafInstance *c = (KafInstance *)comp;
    if (!c) return;
    free(c->name);
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    char b1[40], b2[40];
    KAF_ENTER("fmi2SetupExperiment", ST_INSTANTIATED);
    (void)toleranceDefined;
    (void)tolerance;
    if (!isfinite(startTime))
        return kaf_fail(c, "fmi2SetupExperiment: startTime = %s is not allowed: must be finite",
                        kaf_num(b1, sizeof b1, startTime));
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))
        return kaf_fail(c, "fmi2SetupExperiment: stopTime = %s is not allowed: must be finite "
                           "and >= startTime = %s", kaf_num(b1, sizeof b1, stopTime),
                        kaf_num(b2, sizeof b2, startTime));
    c->s.t0 = startTime;
    c->s.time = startTime;
    c->s.last_successful_time = startTime;
    c->s.stop_defined = stopTimeDefined ? 1 : 0;
    c->s.stop_time = stopTimeDefined ? stopTime : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    KAF_ENTER("fmi2EnterInitializationMode", ST_INSTANTIATED);
    c->s.state = ST_INIT;
    c->scratch_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    int rc;
    KAF_ENTER("fmi2ExitInitializationMode", ST_INIT);
    c->msg[0] = '\0';
    rc = model_exit_initialization(&c->s.m, c->msg, sizeof c->msg);
    if (rc != 0)
        return kaf_fail(c, "fmi2ExitInitializationMode: %s",
                        c->msg[0] ? c->msg : "model_exit_initialization failed without a message");
    if (kaf_check_outputs(c, &c->s.m, "fmi2ExitInitializationMode", c->s.t0) != fmi2OK)
        return fmi2Error;
    c->s.k = 0;
    c->s.at_stop = 0;
    c->s.time = c->s.t0;
    c->s.last_successful_time = c->s.t0;
    c->s.state = ST_STEP_COMPLETE;
    c->scratch_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    KafInstance *c = (KafInstance *)comp;
    if (!c) return fmi2Error;
    /* Masters (libcosim among them) call fmi2Terminate while cleaning up after an error:
     * accept it quietly there; the instance stays in the Error state. */
    if (c->s.state == ST_ERROR) return fmi2OK;
    if (!kaf_allowed(c, "fmi2Terminate", ST_STEP_COMPLETE | ST_STEP_FAILED)) return fmi2Error;
    kaf_log(c, fmi2OK, LOG_CALLS, "fmi2Terminate");
    c->s.state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    KAF_ENTER("fmi2Reset", ST_ANY);
    kaf_start(c);
    return fmi2OK;
}

/* ---------------------------------------------------------------- getters and setters */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return kaf_get(c, "fmi2GetReal", KAF_REAL, vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    return kaf_get(c, "fmi2GetInteger", KAF_INTEGER, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    return kaf_get(c, "fmi2GetBoolean", KAF_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    KAF_ENTER("fmi2GetString", ST_GET);
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return kaf_fail(c, "fmi2GetString: invalid value reference: %s has no String variables",
                    KAF_MODEL_IDENTIFIER);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    return kaf_set(c, "fmi2SetReal", KAF_REAL, vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return kaf_set(c, "fmi2SetInteger", KAF_INTEGER, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    return kaf_set(c, "fmi2SetBoolean", KAF_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    KAF_ENTER("fmi2SetString", ST_SET);
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return kaf_fail(c, "fmi2SetString: invalid value reference: %s has no String variables",
                    KAF_MODEL_IDENTIFIER);
}

/* ---------------------------------------------------------------- FMU states */

/* Checks the header of a state through memcpy: the pointer may come from anywhere. */
static int kaf_snapshot_ok(const void *p) {
    KafSnapshot h;
    if (!p) return 0;
    memcpy(&h, p, offsetof(KafSnapshot, k));
    return h.magic == KAF_STATE_MAGIC && h.size == (unsigned int)sizeof(KafSnapshot) &&
           strncmp(h.guid, KAF_GUID, sizeof h.guid) == 0 && (h.state & ST_ANY) != 0 &&
           (h.state & (h.state - 1)) == 0;
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    KafSnapshot *st;
    KAF_ENTER("fmi2GetFMUstate", ST_ANY);
    if (!FMUstate) return kaf_fail(c, "fmi2GetFMUstate: FMUstate is NULL");
    st = (KafSnapshot *)*FMUstate;
    if (st && !kaf_snapshot_ok(st))
        return kaf_fail(c, "fmi2GetFMUstate: *FMUstate is neither NULL nor a state of this FMU");
    if (!st) {
        st = (KafSnapshot *)malloc(sizeof *st);
        if (!st) return kaf_fail(c, "fmi2GetFMUstate: out of memory");
    }
    memcpy(st, &c->s, sizeof *st);
    *FMUstate = st;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate) {
    const KafSnapshot *st = (const KafSnapshot *)FMUstate;
    KAF_ENTER("fmi2SetFMUstate", ST_ANY);
    if (!kaf_snapshot_ok(st))
        return kaf_fail(c, "fmi2SetFMUstate: not a state of this FMU (NULL, corrupt, or from "
                           "another build; GUID must be %s)", KAF_GUID);
    memcpy(&c->s, st, sizeof c->s);
    c->scratch_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    KAF_ENTER("fmi2FreeFMUstate", ST_ANY);
    if (!FMUstate || !*FMUstate) return fmi2OK;
    ((KafSnapshot *)*FMUstate)->magic = 0;
    free(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

/* A serialized state is the KafSnapshot's bytes followed by their 64-bit FNV-1a checksum
 * (KAF_STATE_CHECKSUM_LEN bytes, little-endian): fmi2DeSerializeFMUstate refuses bytes whose checksum
 * does not match, so any corrupted byte (of the state or of the checksum) is an error, not a silently
 * different state. FNV-1a changes with every single-byte change: one byte is xored in, then multiplied
 * by an odd prime (a bijection modulo 2^64), so two inputs that differ in one byte never hash alike. */
#define KAF_STATE_CHECKSUM_LEN 8u

static unsigned long long kaf_fnv1a64(const unsigned char *p, size_t n) {
    unsigned long long h = 1469598103934665603ULL; /* FNV offset basis */
    size_t i;
    for (i = 0; i < n; i++) {
        h ^= p[i];
        h *= 1099511628211ULL;                     /* FNV prime */
    }
    return h;
}

static void kaf_put_u64(unsigned char *p, unsigned long long x) {
    unsigned int i;
    for (i = 0; i < KAF_STATE_CHECKSUM_LEN; i++) p[i] = (unsigned char)(x >> (8u * i));
}

static unsigned long long kaf_get_u64(const unsigned char *p) {
    unsigned long long x = 0;
    unsigned int i;
    for (i = 0; i < KAF_STATE_CHECKSUM_LEN; i++) x |= (unsigned long long)p[i] << (8u * i);
    return x;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size) {
    KAF_ENTER("fmi2SerializedFMUstateSize", ST_ANY);
    (void)FMUstate;
    if (!size) return kaf_fail(c, "fmi2SerializedFMUstateSize: size is NULL");
    *size = sizeof(KafSnapshot) + KAF_STATE_CHECKSUM_LEN;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size) {
    const KafSnapshot *st = (const KafSnapshot *)FMUstate;
    KAF_ENTER("fmi2SerializeFMUstate", ST_ANY);
    if (!kaf_snapshot_ok(st))
        return kaf_fail(c, "fmi2SerializeFMUstate: FMUstate is not a state of this FMU");
    if (!serializedState || size < sizeof *st + KAF_STATE_CHECKSUM_LEN)
        return kaf_fail(c, "fmi2SerializeFMUstate: size = %lu is not allowed: must be >= %lu "
                           "(fmi2SerializedFMUstateSize)", (unsigned long)size,
                        (unsigned long)(sizeof *st + KAF_STATE_CHECKSUM_LEN));
    memcpy(serializedState, st, sizeof *st);
    kaf_put_u64((unsigned char *)serializedState + sizeof *st,
                kaf_fnv1a64((const unsigned char *)serializedState, sizeof *st));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    KafSnapshot tmp, *st;
    unsigned long long stored, computed;
    KAF_ENTER("fmi2DeSerializeFMUstate", ST_ANY);
    if (!FMUstate || !serializedState)
        return kaf_fail(c, "fmi2DeSerializeFMUstate: serializedState or FMUstate is NULL");
    if (size != sizeof tmp + KAF_STATE_CHECKSUM_LEN)
        return kaf_fail(c, "fmi2DeSerializeFMUstate: size = %lu is not allowed: a state of this "
                           "FMU has %lu bytes", (unsigned long)size,
                        (unsigned long)(sizeof tmp + KAF_STATE_CHECKSUM_LEN));
    stored = kaf_get_u64((const unsigned char *)serializedState + sizeof tmp);
    computed = kaf_fnv1a64((const unsigned char *)serializedState, sizeof tmp);
    if (stored != computed)
        return kaf_fail(c, "fmi2DeSerializeFMUstate: the bytes are corrupt: their checksum (FNV-1a 64 "
                           "of the first %lu bytes) is 0x%016llx, the state carries 0x%016llx; "
                           "refusing a state that is not the one serialized", (unsigned long)sizeof tmp,
                        computed, stored);
    memcpy(&tmp, serializedState, sizeof tmp);
    if (!kaf_snapshot_ok(&tmp))
        return kaf_fail(c, "fmi2DeSerializeFMUstate: the bytes are not a state of this FMU "
                           "(from another build; GUID must be %s)", KAF_GUID);
    st = (KafSnapshot *)malloc(sizeof *st); /* always a new copy, as the standard says */
    if (!st) return kaf_fail(c, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(st, &tmp, sizeof *st);
    *FMUstate = st;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    KAF_ENTER("fmi2GetDirectionalDerivative", ST_ANY);
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    return kaf_fail(c, "fmi2GetDirectionalDerivative: not supported "
                       "(providesDirectionalDerivative=false)");
}

/* ---------------------------------------------------------------- co-simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    KAF_ENTER("fmi2SetRealInputDerivatives", ST_ANY);
    (void)vr; (void)nvr; (void)order; (void)value;
    return kaf_fail(c, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    KAF_ENTER("fmi2GetRealOutputDerivatives", ST_ANY);
    (void)vr; (void)nvr; (void)order; (void)value;
    return kaf_fail(c, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder=0)");
}

/* fmi2DoStep of an FMU on a tick grid. Accepted: a step that ends on a tick of the grid
 * t0 + K*tick, K > k (within kaf_grid_tol, a few millionths of a tick): the model steps K - k times
 * with the inputs held (one step or an integer multiple of the tick, as fixed-step exports from
 * Simulink do); a step that ends where the FMU already is (a master's rounding, e.g. a 1e-13 s
 * step): nothing to do; and the final step that ends at stopTime off the grid: the model steps over
 * the whole ticks before stopTime, then time advances to stopTime without a tick (its outputs hold).
 * Everything else is refused, naming the step the FMU needs. *n_ticks is set to the number of
 * model steps, *to_stop to 1 when the step ends at stopTime off the grid. */
static fmi2Status kaf_tick_step(KafInstance *c, double ccp, double h, double tick, long long *n_ticks,
                                int *to_stop) {
    char b1[40], b2[40], b3[40], b4[40];
    double t = kaf_now(c), next = c->s.t0 + (double)(c->s.k + 1) * tick, end = ccp + h;
    double tol = kaf_grid_tol(tick, end), q = (end - c->s.t0) / tick;
    long long K;
    *n_ticks = 0;
    *to_stop = 0;
    if (!c->s.at_stop && q < 9e15) {
        K = (long long)floor(q + 0.5);    /* the nearest tick of the grid */
        if (K > c->s.k && fabs(end - (c->s.t0 + (double)K * tick)) <= tol) {
            *n_ticks = K - c->s.k;
            return fmi2OK;
        }
    }
    if (fabs(end - t) <= tol) return fmi2OK; /* zero-length step (rounding of the master's time) */
    if (!c->s.at_stop && c->s.stop_defined && fabs(end - c->s.stop_time) <= tol && end > t) {
        K = (long long)floor(q);           /* the last whole tick before stopTime */
        *n_ticks = K > c->s.k ? K - c->s.k : 0;
        *to_stop = 1;                      /* then the final partial step: time reaches stopTime */
        return fmi2OK;
    }
    snprintf(b4, sizeof b4, "%.2g", tol);
    return kaf_fail(c, "fmi2DoStep: communicationStepSize = %s s is not allowed: %s advances on a fixed "
                       "tick (canHandleVariableCommunicationStepSize=false); the required step is %s s "
                       "(%s) or an integer multiple of it, ending on the tick grid (next tick t = %s s) "
                       "within %s s%s",
                    kaf_num(b1, sizeof b1, h), KAF_MODEL_IDENTIFIER, kaf_num(b2, sizeof b2, tick),
#ifdef KAF_TICK_FIELD
                    "parameter " KAF_STRINGIFY(KAF_TICK_FIELD),
#else
                    "the FMU's fixed step",
#endif
                    kaf_num(b3, sizeof b3, next), b4,
                    c->s.stop_defined ? ", or a final step ending at stopTime" : "");
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    char b1[40], b2[40], b3[40];
    double t, h = communicationStepSize, tol, tick;
    long long i, n_ticks = 1;
    int rc, to_stop = 0;
    fmi2Status status;
    KAF_ENTER("fmi2DoStep", ST_STEP_COMPLETE);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!isfinite(h) || h <= 0.0)
        return kaf_fail(c, "fmi2DoStep: communicationStepSize = %s s is not allowed: must be a "
                           "finite number > 0", kaf_num(b1, sizeof b1, h));
    if (!isfinite(currentCommunicationPoint))
        return kaf_fail(c, "fmi2DoStep: currentCommunicationPoint = %s is not allowed: must be "
                           "finite", kaf_num(b1, sizeof b1, currentCommunicationPoint));
    t = kaf_now(c);
    tick = kaf_tick(c);
    tol = tick > 0.0 ? kaf_grid_tol(tick, t) : 1e-9 * h + 8.0 * DBL_EPSILON * fabs(t);
    if (fabs(currentCommunicationPoint - t) > tol)
        return kaf_fail(c, "fmi2DoStep: currentCommunicationPoint = %s s is not allowed: the FMU "
                           "is at t = %s s (difference %s s); steps must continue where the last "
                           "one ended", kaf_num(b1, sizeof b1, currentCommunicationPoint),
                        kaf_num(b2, sizeof b2, t),
                        kaf_num(b3, sizeof b3, currentCommunicationPoint - t));
    if (c->s.stop_defined && currentCommunicationPoint + h > c->s.stop_time + tol)
        return kaf_fail(c, "fmi2DoStep: a step from t = %s s by %s s goes past stopTime = %s s",
                        kaf_num(b1, sizeof b1, t), kaf_num(b2, sizeof b2, h),
                        kaf_num(b3, sizeof b3, c->s.stop_time));
    if (tick > 0.0) {
        if (kaf_tick_step(c, currentCommunicationPoint, h, tick, &n_ticks, &to_stop) != fmi2OK)
            return fmi2Error;
        h = tick;
    }
    status = fmi2OK;
    /* n_ticks model steps with the inputs held (1 for a variable-step FMU) */
    for (i = 0; i < n_ticks; i++) {
        t = kaf_now(c);
        c->msg[0] = '\0';
        rc = model_do_step(&c->s.m, t, h, c->msg, sizeof c->msg);
        switch (rc) {
        case KAF_STEP_OK:
        case KAF_STEP_EVENT:
        case KAF_STEP_WARNING:
            c->s.k++;
            c->s.time = tick > 0.0 ? kaf_now(c) : currentCommunicationPoint + h;
            c->s.last_successful_time = kaf_now(c);
            if (rc == KAF_STEP_WARNING) {
                kaf_log(c, fmi2Warning, LOG_WARNING, "fmi2DoStep at t = %s s: %s",
                        kaf_num(b1, sizeof b1, t), c->msg[0] ? c->msg : "(no message)");
                status = fmi2Warning;
            } else if (rc == KAF_STEP_EVENT) {
                kaf_log(c, fmi2Warning, LOG_WARNING, "fmi2DoStep at t = %s s: %s",
                        kaf_num(b1, sizeof b1, t), c->msg[0] ? c->msg : "(no message)");
            }
            if (kaf_check_outputs(c, &c->s.m, "fmi2DoStep", kaf_now(c)) != fmi2OK) return fmi2Error;
            break;
        case KAF_STEP_DISCARD:
            kaf_log(c, fmi2Discard, LOG_DISCARD, "fmi2DoStep at t = %s s discarded: %s",
                    kaf_num(b1, sizeof b1, t), c->msg[0] ? c->msg : "(no message)");
            c->s.last_successful_time = t;
            c->s.state = ST_STEP_FAILED;
            return fmi2Discard;
        case KAF_STEP_ERROR:
            return kaf_fail(c, "fmi2DoStep at t = %s s: %s", kaf_num(b1, sizeof b1, t),
                            c->msg[0] ? c->msg : "model_do_step failed without a message");
        default:
            return kaf_fail(c, "fmi2DoStep at t = %s s: model_do_step returned %d, which is not one "
                               "of 0 (ok), 1 (warning), 2 (error), 3 (discard), 4 (event)",
                            kaf_num(b1, sizeof b1, t), rc);
        }
    }
    if (to_stop) {                /* the final partial step: time reaches stopTime, no tick */
        c->s.at_stop = 1;
        c->s.time = c->s.stop_time;
    }
    c->s.last_successful_time = kaf_now(c);
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
    KAF_ENTER("fmi2CancelStep", ST_ANY);
    return kaf_fail(c, "fmi2CancelStep: no step is in progress (fmi2DoStep is synchronous and "
                       "never returns fmi2Pending)");
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    KAF_ENTER("fmi2GetStatus", ST_STATUS);
    (void)s;
    (void)value;
    return fmi2Discard; /* fmi2DoStepStatus only exists after fmi2Pending, which never happens */
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    KAF_ENTER("fmi2GetRealStatus", ST_STATUS);
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    if (!value) return kaf_fail(c, "fmi2GetRealStatus: value is NULL");
    *value = c->s.last_successful_time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value) {
    KAF_ENTER("fmi2GetIntegerStatus", ST_STATUS);
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    KAF_ENTER("fmi2GetBooleanStatus", ST_STATUS);
    if (s != fmi2Terminated) return fmi2Discard;
    if (!value) return kaf_fail(c, "fmi2GetBooleanStatus: value is NULL");
    *value = fmi2False; /* the models never ask the master to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    KAF_ENTER("fmi2GetStringStatus", ST_STATUS);
    (void)s;
    (void)value;
    return fmi2Discard;
}
