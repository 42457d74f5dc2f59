"""The board's PI controller, ported to Python: a starting point for prototyping a control law.

A line-by-line port of the controller core fmus/controller/core/kaf_ctrl.c (Alipour et al.,
sec. 4.2, Figure 10): sensor decoding, the start-up calibration of the current sensors' zeros
(PWM 0 for cal_time, docs/controller.md), the CPM / sine reference generator (eqs. 17, 18), the 1.6 Hz
current filter and torque estimate (sec. 5.1), the robot-ROM, session-ROM, tracking, encoder-jump and
calibration safety checks, and three PI loops (volts from rad) with conditional-integration anti-windup and
PWM rounding half away from zero. Every operation is done in the C code's order on IEEE doubles,
so the paper-sim session it drives is the C controller's, bit for bit (tests/test_python_controller.py).
Not ported: the motor-model consistency check (check_encoder_stuck is ignored; docs/safety.md), and
the parameter validation of kaf_ctrl_init (the FMU's ranges still apply).

Export and run it in the controller's place::

    kafsim export-controller examples/python_pi_controller.py --out build/py
    kafsim run paper-sim --controller-fmu build/py/PiController.fmu

Change ``step`` to try another law; the interface (KafController's variables) stays.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * 3.14159265358979323846
ENC = ("theta", "phi", "alpha", "psi")
MOT = ("theta", "phi", "alpha")
# status bits and phases of kaf_ctrl.h
RUNNING, DWELL, FINISHED, TRIPPED = 1 << 0, 1 << 1, 1 << 2, 1 << 3
TRIP_ROBOT_ROM, TRIP_SESSION_ROM, TRIP_TRACKING, TRIP_ENCODER_JUMP = 1 << 4, 1 << 5, 1 << 6, 1 << 7
TRIP_CALIBRATION = 1 << 10
APPROACH, RAMP, DWELL_PHASE, FINISHED_PHASE, CALIBRATE = 0, 1, 2, 3, 4


def joint_bit(j: int) -> int:
    return 1 << (16 + j)


def c_round(x: float) -> float:
    """C's round(): half away from zero (Python's round() rounds half to even). floor(|x| + 0.5) would
    round 0.49999999999999994 up; the difference to the floor is exact and compares exactly."""
    a = abs(x)
    r = math.floor(a)
    if a - r >= 0.5:
        r += 1.0
    return math.copysign(r, x)


class PiController:
    """Three PI position loops on theta, phi, alpha; the session of kaf_ctrl.c."""

    def __init__(self, params: dict):
        p = self.p = dict(params)
        self.tick = 0
        self.trip = 0
        self.integ = [0.0, 0.0, 0.0]
        self.i_filt = [0.0, 0.0, 0.0]
        self.prev_counts = [0, 0, 0, 0]
        self.start_pose = [0.0] * 4
        self.approach_time = 0.0
        counts_per_rev = float(p["counts_per_rev"])
        adc_full = math.ldexp(1.0, int(p["adc_bits"]))
        self.enc_num, self.enc_den, self.max_counts = [], [], []
        for j in ENC:
            counts_per_rad = counts_per_rev * p[f"enc_gear_{j}"] / TWO_PI
            mc = math.ceil(p["enc_max_speed"] * p["tick_s"] * counts_per_rad)
            self.enc_num.append(float(p[f"enc_sign_{j}"]) * TWO_PI)
            self.enc_den.append(counts_per_rev * p[f"enc_gear_{j}"])
            self.max_counts.append(1 if mc < 1.0 else (1000000000 if mc > 1e9 else int(mc)))
        self.amp_per_code = [p["adc_vref"] / adc_full / p[f"adc_divider_{j}"] / p[f"cs_sensitivity_{j}"] for j in MOT]
        self.amp_offset = [p[f"cs_offset_{j}"] / p[f"cs_sensitivity_{j}"] for j in MOT]
        # start-up calibration: ticks 0 .. cal_ticks - 1 with PWM 0, the mean code from cal_settle on
        self.cal_ticks = int(math.floor(p["cal_time"] / p["tick_s"] + 0.5))
        self.cal_settle = int(math.floor(p["cal_settle_time"] / p["tick_s"] + 0.5))
        if self.cal_ticks > 0 and self.cal_settle >= self.cal_ticks:
            self.cal_settle = self.cal_ticks - 1
        self.cal_sum = [0, 0, 0]
        self.cal_lo = [(p[f"cs_offset_{j}"] - p[f"cal_offset_tol_{j}"]) / p[f"cs_sensitivity_{j}"] / a
                       for j, a in zip(MOT, self.amp_per_code)]
        self.cal_hi = [(p[f"cs_offset_{j}"] + p[f"cal_offset_tol_{j}"]) / p[f"cs_sensitivity_{j}"] / a
                       for j, a in zip(MOT, self.amp_per_code)]
        self.torque_per_amp = [p[f"kt_{j}"] * p[f"trans_ratio_{j}"] for j in MOT]
        self.filt_a = math.exp(-TWO_PI * p["current_filter_fc"] * p["tick_s"])
        self.rom_lo = [p[f"rom_min_{j}"] for j in ENC]
        self.rom_hi = [p[f"rom_max_{j}"] for j in ENC]
        self._envelope()
        if int(p["mode"]) == 1:      # sine: eq. 17
            half = 0.5 * p["sine_period"]
            q = self._sine_pose(0.0)
            self.speed = [abs(2.0 * p["sine_theta_amp"]) / half, abs(2.0 * p["sine_phi_amp"]) / half]
        else:
            s0 = self._rom_scale(0)
            q, qb = self._cpm_state(False, s0), self._cpm_state(True, s0)
            self.speed = [abs(qb[0] - q[0]) / p["ramp_time"], abs(qb[1] - q[1]) / p["ramp_time"]]
        self.speed = [max(s, p["approach_speed_min"]) for s in self.speed]
        self.start_ref = list(q)

    # ---- reference states (sec. 4.2, 5.3; eqs. 17, 18)
    def _rom_scale(self, k: int) -> float:
        s = self.p["rom_scale_start"] + float(0 if k < 0 else k) * self.p["rom_scale_step"]
        return s if s < 1.0 else 1.0

    def _cpm_state(self, is_b: bool, s: float) -> list[float]:
        p = self.p
        theta = p["theta_flexed"] + s * (p["theta_extended"] - p["theta_flexed"]) if is_b else p["theta_flexed"]
        phi = s * (p["phi_eversion"] if is_b else p["phi_inversion"])
        return [theta, phi, p["eq18_alpha_gain"] * phi + p["eq18_alpha_offset"], p["eq18_psi_gain"] * phi]

    def _sine_pose(self, w: float) -> list[float]:
        p, c = self.p, math.cos(w)
        return [p["sine_theta_amp"] * (1.0 - c), p["sine_phi_amp"] * c, p["sine_alpha_amp"] * c,
                p["sine_psi_amp"] * c]

    def _envelope(self):
        p = self.p
        self.state_lo, self.state_hi = [math.inf] * 4, [-math.inf] * 4
        if int(p["mode"]) == 1:
            states = [self._sine_pose(0.0), self._sine_pose(math.pi)]
        else:
            last = p["n_cycles"] - 1 if p["n_cycles"] > 0 else 0
            states = [self._cpm_state(b, self._rom_scale(k)) for k in (0, last) for b in (False, True)]
        for q in states:
            self.state_lo = [min(a, b) for a, b in zip(self.state_lo, q)]
            self.state_hi = [max(a, b) for a, b in zip(self.state_hi, q)]

    @staticmethod
    def _lerp(a, b, f):
        return [x + f * (y - x) for x, y in zip(a, b)]

    def _ref_cpm(self, t2):
        p = self.p
        period = 2.0 * (p["ramp_time"] + p["dwell_time"])
        kd = math.floor(t2 / period)
        if kd >= float(p["n_cycles"]):
            return self._cpm_state(False, self._rom_scale(p["n_cycles"] - 1)), FINISHED_PHASE, p["n_cycles"]
        k = int(kd)
        tau = t2 - kd * period
        a_prev = self._cpm_state(False, self._rom_scale(k - 1))
        a_k, b_k = self._cpm_state(False, self._rom_scale(k)), self._cpm_state(True, self._rom_scale(k))
        if tau < p["ramp_time"]:
            return self._lerp(a_prev, b_k, tau / p["ramp_time"]), RAMP, k
        if tau < p["ramp_time"] + p["dwell_time"]:
            return list(b_k), DWELL_PHASE, k
        if tau < 2.0 * p["ramp_time"] + p["dwell_time"]:
            return self._lerp(b_k, a_k, (tau - p["ramp_time"] - p["dwell_time"]) / p["ramp_time"]), RAMP, k
        return list(a_k), DWELL_PHASE, k

    def _ref_sine(self, ts):
        p = self.p
        kd = math.floor(ts / p["sine_period"])
        if kd >= float(p["n_cycles"]):
            return self._sine_pose(0.0), FINISHED_PHASE, p["n_cycles"]
        return self._sine_pose(TWO_PI * ((ts - kd * p["sine_period"]) / p["sine_period"])), RAMP, int(kd)

    def _reference(self, t):
        p = self.p
        if t < self.approach_time:
            return self._lerp(self.start_pose, self.start_ref, t / self.approach_time), APPROACH, -1
        t1 = t - self.approach_time
        if int(p["mode"]) == 1:
            return self._ref_sine(t1)
        if t1 < p["dwell_time"]:
            return list(self.start_ref), DWELL_PHASE, -1
        return self._ref_cpm(t1 - p["dwell_time"])

    # ---- the tick
    def step(self, encoder_counts, adc_codes) -> dict:
        p = self.p
        dt = p["tick_s"]
        calibrating = self.tick < self.cal_ticks
        cal_end = self.cal_ticks > 0 and self.tick == self.cal_ticks - 1
        first = self.tick == self.cal_ticks
        offs = [p[f"index_offset_{j}"] for j in ENC]
        angle = [float(int(encoder_counts[j]) - int(offs[j])) * self.enc_num[j] / self.enc_den[j] for j in range(4)]
        current = [float(adc_codes[j]) * self.amp_per_code[j] - self.amp_offset[j] for j in range(3)]
        if self.tick == 0:
            self.prev_counts = [int(c) for c in encoder_counts]
        if calibrating and self.tick >= self.cal_settle:
            self.cal_sum = [s + int(c) for s, c in zip(self.cal_sum, adc_codes)]
        if cal_end:
            n_used = float(self.cal_ticks - self.cal_settle)
            bad = 0
            for j in range(3):
                zero = float(self.cal_sum[j]) / n_used
                shift = zero * self.amp_per_code[j] - self.amp_offset[j]
                if p["check_calibration"] and not (self.cal_lo[j] <= zero <= self.cal_hi[j]):
                    bad |= TRIP_CALIBRATION | joint_bit(j)
                self.amp_offset[j] += shift
                current[j] -= shift
            if bad and self.trip == 0:
                self.trip = bad | TRIPPED
        if first:
            self.start_pose = list(angle)
            self.i_filt = list(current)
            d0 = abs(self.start_ref[0] - self.start_pose[0]) / self.speed[0]
            d1 = abs(self.start_ref[1] - self.start_pose[1]) / self.speed[1]
            self.approach_time = max(d0, d1)
        elif not calibrating:
            a = self.filt_a
            self.i_filt = [a * f + (1.0 - a) * i for f, i in zip(self.i_filt, current)]
        torque_est = [0.0 if calibrating else self.torque_per_amp[j] * self.i_filt[j] for j in range(3)]
        if calibrating:
            ref, phase, cycle = list(angle), CALIBRATE, -1
        else:
            ref, phase, cycle = self._reference(float(self.tick - self.cal_ticks) * dt)
        if self.trip == 0:
            trip = 0
            if p["check_robot_rom"]:
                for j in range(4):
                    if angle[j] < self.rom_lo[j] or angle[j] > self.rom_hi[j]:
                        trip |= TRIP_ROBOT_ROM | joint_bit(j)
            if p["check_session_rom"] and not calibrating:
                for j, name in enumerate(ENC):
                    lo, hi = self.state_lo[j], self.state_hi[j]
                    if phase == APPROACH:
                        lo, hi = min(lo, self.start_pose[j]), max(hi, self.start_pose[j])
                    m = p[f"session_margin_{name}"]
                    if angle[j] < lo - m or angle[j] > hi + m:
                        trip |= TRIP_SESSION_ROM | joint_bit(j)
            if p["check_tracking"] and not calibrating:
                for j, name in enumerate(MOT):
                    if abs(ref[j] - angle[j]) > p[f"track_err_max_{name}"]:
                        trip |= TRIP_TRACKING | joint_bit(j)
            if p["check_encoder_jump"] and self.tick > 0:
                for j in range(4):
                    d = int(encoder_counts[j]) - self.prev_counts[j]
                    if d > self.max_counts[j] or -d > self.max_counts[j]:
                        trip |= TRIP_ENCODER_JUMP | joint_bit(j)
            if trip:
                self.trip = trip | TRIPPED
        pwm = [0, 0, 0]
        vmax, pm = p["supply_voltage"], float(p["pwm_max"])
        for j, name in enumerate(MOT):
            if self.trip == 0 and not calibrating:
                kp, ki = p[f"kp_{name}"], p[f"ki_{name}"]
                e = ref[j] - angle[j]
                u_pre = kp * e + ki * self.integ[j]
                if not ((u_pre >= vmax and e > 0.0) or (u_pre <= -vmax and e < 0.0)):
                    self.integ[j] += e * dt
                u = kp * e + ki * self.integ[j]
                u = vmax if u > vmax else (-vmax if u < -vmax else u)
                d = c_round(u / vmax * pm)
                pwm[j] = int(pm if d > pm else (-pm if d < -pm else d))
        status = self.trip
        if self.trip == 0 and phase != FINISHED_PHASE:
            status |= RUNNING
        if phase == DWELL_PHASE:
            status |= DWELL
        if phase == FINISHED_PHASE:
            status |= FINISHED
        self.prev_counts = [int(c) for c in encoder_counts]
        self.tick += 1
        return {"pwm": pwm, "ref": ref, "torque_est": torque_est, "status": status, "phase": phase, "cycle": cycle}
