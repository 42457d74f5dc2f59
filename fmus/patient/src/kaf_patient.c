/* kafsim patient core: see kaf_patient.h. Every number here is documented in docs/patient.md. */
#include "kaf_patient.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#define PI 3.14159265358979323846
#define DEG (PI / 180.0)

/* ---- defaults (docs/patient.md, each with its source) */
/* available ROM: the robot's ROM (paper sec. 3), so the default tissue adds nothing the robot can reach */
static const double ROM_MIN[KAF_PAT_NJ] = {-50 * DEG, -60 * DEG, -70 * DEG, -50 * DEG};
static const double ROM_MAX[KAF_PAT_NJ] = {90 * DEG, 60 * DEG, 60 * DEG, 50 * DEG};
/* tissue exponents: Riener and Edrich (1999) -- knee 0.150/deg, ankle dorsiflexion 0.1949/deg,
 * ankle plantarflexion 0.0843/deg; foot A/A and S/P (not in their model): the ankle's 0.1949/deg */
static const double TISSUE_B_LOW[KAF_PAT_NJ] = {0.150 / DEG, 0.1949 / DEG, 0.0843 / DEG, 0.1949 / DEG};
static const double TISSUE_B_HIGH[KAF_PAT_NJ] = {0.150 / DEG, 0.1949 / DEG, 0.1949 / DEG, 0.1949 / DEG};
#define TISSUE_K 1.0            /* N m: moment scale at the bound (assumption, docs/patient.md) */
#define TISSUE_MAX_EXPONENT 50.0 /* exp argument clamp: 5e21 x k, far beyond any body, never inf */
/* reflex gain at MAS 1+, N m s/rad (assumption sized on isokinetic reflex torques, docs/patient.md) */
static const double REFLEX_GAIN[KAF_PAT_NJ] = {2.0, 0.3, 1.0, 0.3};
#define REFLEX_DELAY 0.040      /* s: short-latency stretch reflex of the leg, 30-50 ms */
#define ACTIVATION_TAU 0.030    /* s: muscle activation/deactivation time constant (Zajac 1989) */
/* maximal voluntary torque per body mass, N m/kg, + and - direction of each joint (docs/patient.md):
 * knee extension 2.5 / flexion 1.3; foot adduction 0.25 / abduction 0.25; ankle dorsiflexion 0.45 /
 * plantarflexion 1.6; foot supination 0.3 / pronation 0.25 */
static const double MVT_POS[KAF_PAT_NJ] = {2.5, 0.25, 0.45, 0.30};
static const double MVT_NEG[KAF_PAT_NJ] = {1.3, 0.25, 1.60, 0.25};
#define REACTION_DELAY 0.150    /* s: human reaction time to a proprioceptive cue, 100-200 ms */
#define EFFORT_SPEED_SCALE 0.1  /* rad/s: tanh speed scale of assist/resist (5.7 deg/s) */
#define TREMOR_FREQUENCY 5.0    /* Hz: in the 4-8 Hz band of pathological tremor */

size_t kaf_patient_params_size(void) { return sizeof(KafPatientParams); }
size_t kaf_patient_state_size(void) { return sizeof(KafPatientState); }

void kaf_patient_default_params(KafPatientParams *p, double mass)
{
    memset(p, 0, sizeof *p);
    p->mass = mass;
    p->inner_step = KAF_PAT_INNER_STEP;
    for (int j = 0; j < KAF_PAT_NJ; j++) {
        p->rom_min[j] = ROM_MIN[j]; p->rom_max[j] = ROM_MAX[j];
        p->tissue_k_low[j] = p->tissue_k_high[j] = TISSUE_K;
        p->tissue_b_low[j] = TISSUE_B_LOW[j]; p->tissue_b_high[j] = TISSUE_B_HIGH[j];
        p->reflex_gain[j] = REFLEX_GAIN[j];
        p->reflex_dir[j] = 0;
        p->mvt_pos[j] = MVT_POS[j]; p->mvt_neg[j] = MVT_NEG[j];
    }
    p->mas = 0.0;
    p->reflex_delay = REFLEX_DELAY;
    p->activation_tau = ACTIVATION_TAU;
    p->effort_kind = KAF_EFFORT_NONE;
    p->reaction_delay = REACTION_DELAY;
    p->effort_speed_scale = EFFORT_SPEED_SCALE;
    for (int k = 0; k < KAF_PAT_NKICKS; k++) p->kick_duration[k] = 0.2;
    p->kick_random_duration = 0.2;
    p->tremor_frequency = TREMOR_FREQUENCY;
}

/* MAS grade -> (gain factor, stretch-speed threshold): docs/patient.md "Spasticity" */
static const double MAS_GRADE[5] = {0.0, 1.0, 1.5, 2.0, 3.0};
static const double MAS_GAIN[5] = {0.0, 0.5, 1.0, 2.0, 4.0};
static const double MAS_THRESHOLD_DEG[5] = {0.0, 100.0, 60.0, 35.0, 15.0};   /* deg/s */

int kaf_patient_mas_mapping(double mas, double *gain_factor, double *threshold)
{
    for (int g = 0; g < 5; g++)
        if (mas == MAS_GRADE[g]) {
            *gain_factor = MAS_GAIN[g];
            *threshold = MAS_THRESHOLD_DEG[g] * DEG;
            return 0;
        }
    return -1;
}

static int delay_steps(double delay, double h) { return (int)floor(delay / h + 0.5); }

int kaf_patient_check(const KafPatientParams *p, char *msg, size_t n)
{
    double f, th;
    if (kaf_patient_mas_mapping(p->mas, &f, &th) != 0) {
        snprintf(msg, n, "mas = %g is not a Modified Ashworth grade: allowed 0, 1, 1.5 (= 1+), 2, 3", p->mas);
        return 1;
    }
    if (!(p->inner_step > 0.0)) {
        snprintf(msg, n, "inner_step = %g s is not allowed: > 0", p->inner_step);
        return 1;
    }
    const char *names[2] = {"reflex_delay", "reaction_delay"};
    const double delays[2] = {p->reflex_delay, p->reaction_delay};
    for (int i = 0; i < 2; i++)
        if (!(delays[i] >= 0.0) || delay_steps(delays[i], p->inner_step) >= KAF_PAT_BUF) {
            snprintf(msg, n, "%s = %g s is not allowed: 0 <= %s < %d inner steps of %g s (%g s)", names[i],
                     delays[i], names[i], KAF_PAT_BUF, p->inner_step, (KAF_PAT_BUF - 1) * p->inner_step);
            return 1;
        }
    static const char *J[KAF_PAT_NJ] = {"theta", "phi", "alpha", "psi"};
    for (int j = 0; j < KAF_PAT_NJ; j++)
        if (!(p->rom_min[j] < p->rom_max[j])) {
            snprintf(msg, n, "rom_min_%s = %g rad >= rom_max_%s = %g rad: the available ROM must be a "
                             "range rom_min < rom_max", J[j], p->rom_min[j], J[j], p->rom_max[j]);
            return 1;
        }
    if (p->effort_kind < KAF_EFFORT_NONE || p->effort_kind > KAF_EFFORT_RESIST) {
        snprintf(msg, n, "effort_kind = %d is not allowed: 0 none, 1 constant, 2 assist, 3 resist", (int)p->effort_kind);
        return 1;
    }
    return 0;
}

/* ---- the laws */
double kaf_patient_tissue(const KafPatientParams *p, int j, double q)
{
    if (q < p->rom_min[j])
        return p->tissue_k_low[j] * (exp(fmin(p->tissue_b_low[j] * (p->rom_min[j] - q), TISSUE_MAX_EXPONENT)) - 1.0);
    if (q > p->rom_max[j])
        return -p->tissue_k_high[j] * (exp(fmin(p->tissue_b_high[j] * (q - p->rom_max[j]), TISSUE_MAX_EXPONENT)) - 1.0);
    return 0.0;
}

double kaf_patient_reflex_excitation(const KafPatientParams *p, int j, double qd)
{
    double f, th;
    if (kaf_patient_mas_mapping(p->mas, &f, &th) != 0 || f == 0.0) return 0.0;
    double speed, sign;
    if (p->reflex_dir[j] == 0) { speed = fabs(qd); sign = qd > 0.0 ? 1.0 : -1.0; }
    else if (p->reflex_dir[j] > 0) { speed = qd; sign = 1.0; }
    else { speed = -qd; sign = -1.0; }
    if (speed <= th) return 0.0;
    return -sign * f * p->reflex_gain[j] * (speed - th);
}

double kaf_patient_mvt(const KafPatientParams *p, int j, int dir)
{
    return (dir >= 0 ? p->mvt_pos[j] : p->mvt_neg[j]) * p->mass;
}

double kaf_patient_effort_target(const KafPatientParams *p, int j, double t, double qd)
{
    if (p->effort_kind == KAF_EFFORT_NONE || t < p->effort_start) return 0.0;
    double fr = p->effort_fraction[j];
    if (p->effort_kind == KAF_EFFORT_CONSTANT) return fr * kaf_patient_mvt(p, j, fr >= 0.0 ? 1 : -1);
    /* smooth sign of the motion: no chattering at rest; the push is along (assist) or against (resist) it */
    double sg = tanh(qd / p->effort_speed_scale);
    if (p->effort_kind == KAF_EFFORT_RESIST) sg = -sg;
    return fabs(fr) * sg * kaf_patient_mvt(p, j, sg >= 0.0 ? 1 : -1);
}

double kaf_patient_half_sine(double t, double t0, double peak, double duration)
{
    if (!(duration > 0.0) || t < t0 || t >= t0 + duration) return 0.0;
    return peak * sin(PI * (t - t0) / duration);
}

double kaf_patient_scheduled_events(const KafPatientParams *p, int j, double t)
{
    double e = 0.0;
    for (int k = 0; k < KAF_PAT_NKICKS; k++)
        if (p->kick_joint[k] == j && p->kick_peak[k] != 0.0)
            e += kaf_patient_half_sine(t, p->kick_time[k], p->kick_peak[k], p->kick_duration[k]);
    if (p->tremor_amplitude[j] != 0.0) e += p->tremor_amplitude[j] * sin(2.0 * PI * p->tremor_frequency * t);
    return e;
}

/* ---- the seeded generator: splitmix64 (Steele, Lea, Flood 2014), uniform on [0, 1) */
static double uniform(uint64_t *s)
{
    uint64_t z = (*s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return (double)(z >> 11) * (1.0 / 9007199254740992.0);
}

void kaf_patient_init(const KafPatientParams *p, KafPatientState *s, double t0, const double qd0[KAF_PAT_NJ])
{
    memset(s, 0, sizeof *s);
    s->t0 = t0;
    for (int i = 0; i < KAF_PAT_BUF; i++)
        for (int j = 0; j < KAF_PAT_NJ; j++) s->qd_hist[i][j] = qd0[j];
    s->rng = p->seed;
}

static void inner_step(const KafPatientParams *p, KafPatientState *s, const double qd[KAF_PAT_NJ])
{
    const double h = p->inner_step, t = s->t0 + (double)s->n * h;
    const int slot = (int)(s->n % KAF_PAT_BUF);
    const int kr = delay_steps(p->reflex_delay, h), ke = delay_steps(p->reaction_delay, h);
    const int sr = (int)((s->n - kr) % KAF_PAT_BUF + KAF_PAT_BUF) % KAF_PAT_BUF;
    const int se = (int)((s->n - ke) % KAF_PAT_BUF + KAF_PAT_BUF) % KAF_PAT_BUF;
    const double c = 1.0 - exp(-h / p->activation_tau);   /* exact first-order lag over h, target held */
    for (int j = 0; j < KAF_PAT_NJ; j++) s->qd_hist[slot][j] = qd[j];
    for (int j = 0; j < KAF_PAT_NJ; j++) {
        s->reflex_act[j] += (kaf_patient_reflex_excitation(p, j, s->qd_hist[sr][j]) - s->reflex_act[j]) * c;
        s->effort_act[j] += (kaf_patient_effort_target(p, j, t, s->qd_hist[se][j]) - s->effort_act[j]) * c;
    }
    if (s->rk_active && t >= s->rk_start + p->kick_random_duration) s->rk_active = 0;
    if (p->kick_rate > 0.0) {
        double u = uniform(&s->rng);   /* one draw every inner step: the stream does not depend on the state */
        if (!s->rk_active && u < p->kick_rate * h) {
            double mag = 0.5 + 0.5 * uniform(&s->rng);
            double sgn = uniform(&s->rng) < 0.5 ? -1.0 : 1.0;
            s->rk_active = 1;
            s->rk_start = t;
            s->rk_peak = sgn * mag * p->kick_random_peak;
            s->rk_count++;
        }
    }
    s->n++;
}

int64_t kaf_patient_advance(const KafPatientParams *p, KafPatientState *s, const double q[KAF_PAT_NJ],
                            const double qd[KAF_PAT_NJ], double t_end, KafPatientOutput *out)
{
    /* inner steps whose start lies before t_end (1e-6 of a step absorbs the rounding of t_end) */
    const int64_t target = (int64_t)floor((t_end - s->t0) / p->inner_step + 1e-6);
    int64_t done = 0;
    while (s->n < target) { inner_step(p, s, qd); done++; }
    for (int j = 0; j < KAF_PAT_NJ; j++) {
        double ev = kaf_patient_scheduled_events(p, j, t_end);
        if (s->rk_active && j == p->kick_random_joint)
            ev += kaf_patient_half_sine(t_end, s->rk_start, s->rk_peak, p->kick_random_duration);
        out->tissue[j] = kaf_patient_tissue(p, j, q[j]);
        out->reflex[j] = s->reflex_act[j];
        out->effort[j] = s->effort_act[j];
        out->event[j] = ev;
        out->total[j] = out->tissue[j] + out->reflex[j] + out->effort[j] + out->event[j];
    }
    return done;
}
