/*
 * oscillator.c -- example model for kafsim's FMI 2.0 framework: a damped rotational
 * oscillator J*x'' + d*x' + k*x = tau, integrated with semi-implicit Euler at the fixed step.
 *
 *   a = (tau - d*v - k*x) / J;   v += h*a;   x += h*v;
 *
 * While the Boolean input `hold` is true the rotor is clamped (v = 0, x kept).
 */
#include <math.h>
#include <stdio.h>

#include "KafOscillator_vars.h"

/* semi-implicit Euler is stable for h*sqrt(k/J) < 2 */
static int unstable(const ModelData *m, double h, char *msg, size_t n) {
    double wh = h * sqrt(m->k / m->J);
    if (wh < 2.0) return 0;
    snprintf(msg, n, "k = %g N.m/rad with J = %g kg.m2 gives h*sqrt(k/J) = %g at h = %g s; "
                     "the integration needs h*sqrt(k/J) < 2 (lower k or raise J)",
             m->k, m->J, wh, h);
    return 1;
}

void model_reset(ModelData *m) {
    m->internal.n = 0;
    m->internal.work = 0.0;
}

int model_exit_initialization(ModelData *m, char *msg, size_t n) {
    if (unstable(m, KAF_FIXED_STEP, msg, n)) return 1;
    model_reset(m);
    m->x = m->x0;
    m->v = 0.0;
    m->steps = 0;
    return 0;
}

int model_do_step(ModelData *m, double t, double h, char *msg, size_t n) {
    (void)t;
    if (unstable(m, h, msg, n)) return KAF_STEP_ERROR;
    if (m->hold) {
        m->v = 0.0;
    } else {
        double a = (m->tau - m->d * m->v - m->k * m->x) / m->J;
        m->v += h * a;
        m->x += h * m->v;
        m->internal.work += m->tau * m->v * h;
    }
    m->internal.n++;
    m->steps = (int32_t)m->internal.n;
    return KAF_STEP_OK;
}
