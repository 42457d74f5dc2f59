/* kafsim patient core: the torques a person's leg adds at the four anatomical joints (issue 23).
 *
 * The single implementation of the patient laws, used by the KafPatient FMU and, through ctypes,
 * by fmus/patient/model.py and the tests. Every law, parameter, default and source: docs/patient.md.
 * SI units throughout: rad, rad/s, N m, s, kg. Joints j = 0 theta (knee F/E, + extension),
 * 1 phi (foot A/A, + adduction), 2 alpha (ankle P/D, + dorsiflexion), 3 psi (foot S/P, + supination),
 * as in the plant (fmus/plant/src/kaf_plant.h). Every torque is in its joint's positive direction.
 *
 * The patient's total torque at joint j is the sum of four parts:
 *   tissue (contracture beyond the available ROM), reflex (spasticity), effort (voluntary),
 *   event (scheduled and random kicks, tremor).
 * Reflex and effort have state (a delay line of the joint rates, first-order activations) that is
 * advanced at a fixed inner step, whatever the communication step; the random kicks draw from a
 * seeded generator at each inner step. All state is plain values (FMU states are byte copies).
 */
#ifndef KAF_PATIENT_H
#define KAF_PATIENT_H

#include <stddef.h>
#include <stdint.h>

#define KAF_PAT_NJ 4          /* joints theta, phi, alpha, psi */
#define KAF_PAT_NKICKS 4      /* scheduled kicks */
#define KAF_PAT_BUF 2048      /* delay line length in inner steps (delay < KAF_PAT_BUF inner steps) */
#define KAF_PAT_INNER_STEP 1e-3   /* s, default inner step */

enum { KAF_EFFORT_NONE = 0, KAF_EFFORT_CONSTANT = 1, KAF_EFFORT_ASSIST = 2, KAF_EFFORT_RESIST = 3 };

typedef struct {
    double mass;                          /* subject mass, kg (scales the maximal voluntary torques) */
    double inner_step;                    /* s: the fixed step of the delay line and activations */
    /* tissue beyond the available ROM (contracture), Riener and Edrich (1999) double-exponential form */
    double rom_min[KAF_PAT_NJ], rom_max[KAF_PAT_NJ];            /* rad: the patient's available ROM */
    double tissue_k_low[KAF_PAT_NJ], tissue_b_low[KAF_PAT_NJ];  /* N m, 1/rad: below rom_min */
    double tissue_k_high[KAF_PAT_NJ], tissue_b_high[KAF_PAT_NJ];/* N m, 1/rad: above rom_max */
    /* spasticity: velocity-dependent stretch reflex (Lance 1980) */
    double mas;                           /* Modified Ashworth grade: 0, 1, 1.5 (= 1+), 2, 3 */
    double reflex_gain[KAF_PAT_NJ];       /* N m s/rad of stretch speed above threshold, at MAS 1+ */
    int32_t reflex_dir[KAF_PAT_NJ];       /* +1: stretched by + motion, -1: by - motion, 0: both */
    double reflex_delay;                  /* s */
    double activation_tau;                /* s, first-order muscle activation lag */
    /* voluntary effort */
    int32_t effort_kind;                  /* KAF_EFFORT_* */
    double effort_fraction[KAF_PAT_NJ];   /* of the maximal voluntary torque; signed for constant */
    double mvt_pos[KAF_PAT_NJ], mvt_neg[KAF_PAT_NJ];  /* N m/kg: maximal voluntary torque / mass, + and - */
    double reaction_delay;                /* s */
    double effort_speed_scale;            /* rad/s: smooth sign tanh(qd / scale) of assist/resist */
    double effort_start;                  /* s: time the effort starts */
    /* erratic events: scheduled kicks (half-sine pulses), random kicks, tremor */
    int32_t kick_joint[KAF_PAT_NKICKS];
    double kick_time[KAF_PAT_NKICKS], kick_peak[KAF_PAT_NKICKS], kick_duration[KAF_PAT_NKICKS];
    double kick_rate;                     /* 1/s, mean rate of random kicks (0: none) */
    int32_t kick_random_joint;
    double kick_random_peak;              /* N m, largest random peak (drawn in [0.5, 1] x this, random sign) */
    double kick_random_duration;          /* s */
    uint64_t seed;
    double tremor_amplitude[KAF_PAT_NJ];  /* N m */
    double tremor_frequency;              /* Hz */
} KafPatientParams;

typedef struct {
    double t0;                            /* s, time of inner step 0 */
    int64_t n;                            /* inner steps done */
    double qd_hist[KAF_PAT_BUF][KAF_PAT_NJ];  /* joint rates of the last inner steps (ring) */
    double reflex_act[KAF_PAT_NJ];        /* N m: the reflex torque after the activation lag */
    double effort_act[KAF_PAT_NJ];        /* N m: the voluntary torque after the activation lag */
    uint64_t rng;                         /* splitmix64 state */
    int32_t rk_active;                    /* a random kick is running */
    double rk_start, rk_peak;             /* its start time (s) and signed peak (N m) */
    int64_t rk_count;                     /* random kicks started */
} KafPatientState;

typedef struct {
    double total[KAF_PAT_NJ], effort[KAF_PAT_NJ], reflex[KAF_PAT_NJ], tissue[KAF_PAT_NJ], event[KAF_PAT_NJ];
} KafPatientOutput;

size_t kaf_patient_params_size(void);
size_t kaf_patient_state_size(void);

/* Defaults (docs/patient.md): a passive patient (every part 0 inside the robot's ROM). */
void   kaf_patient_default_params(KafPatientParams *p, double mass);
/* 0 if p is usable; otherwise 1 and a message naming the parameter, value and allowed values. */
int    kaf_patient_check(const KafPatientParams *p, char *msg, size_t n);

/* ---- the laws (pure functions) */
/* Tissue torque at joint j, angle q: 0 inside [rom_min, rom_max];
 * below: k_low (exp(b_low (rom_min - q)) - 1) > 0; above: -k_high (exp(b_high (q - rom_max)) - 1) < 0. */
double kaf_patient_tissue(const KafPatientParams *p, int j, double q);
/* MAS grade -> gain factor (x reflex_gain) and stretch-speed threshold (rad/s); -1 if not a grade. */
int    kaf_patient_mas_mapping(double mas, double *gain_factor, double *threshold);
/* Reflex torque target (N m, against the stretch) for the (delayed) joint rate qd, before the
 * activation lag: -sign(stretch) x gain_factor(mas) x reflex_gain x (stretch speed - threshold(mas))
 * above the threshold, 0 below it. */
double kaf_patient_reflex_excitation(const KafPatientParams *p, int j, double qd);
/* Maximal voluntary torque at joint j in direction dir (+1 / -1), N m: mvt_pos/neg x mass. */
double kaf_patient_mvt(const KafPatientParams *p, int j, int dir);
/* Voluntary effort target (N m) at time t for the (delayed) joint rate qd. */
double kaf_patient_effort_target(const KafPatientParams *p, int j, double t, double qd);
/* Half-sine pulse peak sin(pi (t - t0) / duration) on [t0, t0 + duration), 0 elsewhere. */
double kaf_patient_half_sine(double t, double t0, double peak, double duration);
/* Scheduled kicks + tremor at joint j, time t (without the random kick, which has state). */
double kaf_patient_scheduled_events(const KafPatientParams *p, int j, double t);

/* ---- the state */
/* Start at time t0 with joint rates qd0 (the delay line holds qd0: the leg's history before t0). */
void   kaf_patient_init(const KafPatientParams *p, KafPatientState *s, double t0, const double qd0[KAF_PAT_NJ]);
/* Advance the inner steps up to t_end with the joint angles q and rates qd held, then write the
 * torques at t_end into *out. Returns the number of inner steps done. */
int64_t kaf_patient_advance(const KafPatientParams *p, KafPatientState *s, const double q[KAF_PAT_NJ],
                            const double qd[KAF_PAT_NJ], double t_end, KafPatientOutput *out);

#endif
