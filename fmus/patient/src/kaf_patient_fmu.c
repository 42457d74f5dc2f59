/* KafPatient FMU callbacks (kaf_fmi2_slave.h): thin glue from FMU variables to the patient core.
 * Outputs at t + h are computed from the inputs set before the step (no direct feedthrough);
 * inside a step the core advances at its fixed inner step (parameter inner_step). */
#include <string.h>

#include "KafPatient_vars.h"

#define J4(name) {m->name##_theta, m->name##_phi, m->name##_alpha, m->name##_psi}

static void write_outputs(ModelData *m, const KafPatientOutput *o)
{
    m->patient_torque_theta = o->total[0]; m->patient_torque_phi = o->total[1];
    m->patient_torque_alpha = o->total[2]; m->patient_torque_psi = o->total[3];
    m->effort_theta = o->effort[0]; m->effort_phi = o->effort[1]; m->effort_alpha = o->effort[2]; m->effort_psi = o->effort[3];
    m->reflex_theta = o->reflex[0]; m->reflex_phi = o->reflex[1]; m->reflex_alpha = o->reflex[2]; m->reflex_psi = o->reflex[3];
    m->tissue_theta = o->tissue[0]; m->tissue_phi = o->tissue[1]; m->tissue_alpha = o->tissue[2]; m->tissue_psi = o->tissue[3];
    m->event_theta = o->event[0]; m->event_phi = o->event[1]; m->event_alpha = o->event[2]; m->event_psi = o->event[3];
}

static void set4(double dst[KAF_PAT_NJ], const double src[KAF_PAT_NJ]) { memcpy(dst, src, KAF_PAT_NJ * sizeof(double)); }

void model_reset(ModelData *m) { memset(&m->internal, 0, sizeof m->internal); }

int model_exit_initialization(ModelData *m, char *msg, size_t n)
{
    KafPatientParams *p = &m->internal.params;
    kaf_patient_default_params(p, m->mass);
    p->inner_step = m->inner_step;
    { const double a[4] = J4(rom_min); set4(p->rom_min, a); }
    { const double a[4] = J4(rom_max); set4(p->rom_max, a); }
    { const double a[4] = J4(tissue_k_low); set4(p->tissue_k_low, a); }
    { const double a[4] = J4(tissue_b_low); set4(p->tissue_b_low, a); }
    { const double a[4] = J4(tissue_k_high); set4(p->tissue_k_high, a); }
    { const double a[4] = J4(tissue_b_high); set4(p->tissue_b_high, a); }
    p->mas = m->mas;
    { const double a[4] = J4(reflex_gain); set4(p->reflex_gain, a); }
    p->reflex_dir[0] = m->reflex_dir_theta; p->reflex_dir[1] = m->reflex_dir_phi;
    p->reflex_dir[2] = m->reflex_dir_alpha; p->reflex_dir[3] = m->reflex_dir_psi;
    p->reflex_delay = m->reflex_delay;
    p->activation_tau = m->activation_tau;
    p->effort_kind = m->effort_kind;
    { const double a[4] = J4(effort_fraction); set4(p->effort_fraction, a); }
    { const double a[4] = J4(mvt_pos); set4(p->mvt_pos, a); }
    { const double a[4] = J4(mvt_neg); set4(p->mvt_neg, a); }
    p->reaction_delay = m->reaction_delay;
    p->effort_speed_scale = m->effort_speed_scale;
    p->effort_start = m->effort_start;
    const int32_t kj[4] = {m->kick1_joint, m->kick2_joint, m->kick3_joint, m->kick4_joint};
    const double kt[4] = {m->kick1_time, m->kick2_time, m->kick3_time, m->kick4_time};
    const double kp[4] = {m->kick1_peak, m->kick2_peak, m->kick3_peak, m->kick4_peak};
    const double kd[4] = {m->kick1_duration, m->kick2_duration, m->kick3_duration, m->kick4_duration};
    for (int k = 0; k < KAF_PAT_NKICKS; k++) {
        p->kick_joint[k] = kj[k]; p->kick_time[k] = kt[k]; p->kick_peak[k] = kp[k]; p->kick_duration[k] = kd[k];
    }
    p->kick_rate = m->kick_rate;
    p->kick_random_joint = m->kick_random_joint;
    p->kick_random_peak = m->kick_random_peak;
    p->kick_random_duration = m->kick_random_duration;
    p->seed = (uint64_t)(uint32_t)m->seed;
    { const double a[4] = J4(tremor_amplitude); set4(p->tremor_amplitude, a); }
    p->tremor_frequency = m->tremor_frequency;
    if (kaf_patient_check(p, msg, n) != 0) return 1;
    const double q[4] = {m->theta, m->phi, m->alpha, m->psi};
    const double qd[4] = {m->theta_dot, m->phi_dot, m->alpha_dot, m->psi_dot};
    kaf_patient_init(p, &m->internal.state, 0.0, qd);
    m->internal.started = 0;
    KafPatientOutput o;
    kaf_patient_advance(p, &m->internal.state, q, qd, 0.0, &o);   /* no inner step: the torques at t = 0 */
    write_outputs(m, &o);
    return 0;
}

int model_do_step(ModelData *m, double t, double h, char *msg, size_t n)
{
    (void)msg; (void)n;
    if (!m->internal.started) {   /* the inner grid starts at the first communication point */
        m->internal.state.t0 = t;
        m->internal.started = 1;
    }
    const double q[4] = {m->theta, m->phi, m->alpha, m->psi};
    const double qd[4] = {m->theta_dot, m->phi_dot, m->alpha_dot, m->psi_dot};
    KafPatientOutput o;
    kaf_patient_advance(&m->internal.params, &m->internal.state, q, qd, t + h, &o);
    write_outputs(m, &o);
    return KAF_STEP_OK;
}
