"""The patient in the loop (issue 23, items 1-2): KafPlant's patient torque inputs and the KafPatient
core and FMU. docs/patient.md holds the laws and defaults; docs/model.md "Patient torques" the plant side.

Every law is the C core's (fmus/patient/src/kaf_patient.c, fmus/plant/src/kaf_plant.c) through ctypes;
the expected values here are computed independently from the formulas of the docs.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest

from kafsim.fmus.patient.model import (BUF, EFFORT_KINDS, JOINTS, MAS_GRADES, Patient, check,
                                       default_params, lib)
from kafsim.errors import InputError
from kafsim.fmus.plant.model import PlantModel, plant_parameters

DEG = math.pi / 180.0
H = 1e-3   # the default inner step


def _run(p, q, qd, t_end, dt=H, t0=0.0):
    """Patient advanced from t0 to t_end in communication steps dt with q, qd held: times, parts."""
    pat = Patient(p, t0=t0)
    n = int(round((t_end - t0) / dt))
    ts = t0 + dt * np.arange(1, n + 1)
    out = [pat.advance(q, qd, t) for t in ts]
    return ts, {k: np.array([o[k] for o in out]) for k in out[0]}


# ------------------------------------------------------------------ tissue (contracture)

@pytest.mark.parametrize("j", range(4))
def test_tissue_zero_inside_rom_steep_outside_continuous_at_bounds(j):
    p = default_params()
    p.rom_min[j], p.rom_max[j] = -10 * DEG, 25 * DEG
    p.tissue_k_low[j], p.tissue_k_high[j] = 1.5, 0.8
    f = lambda q: lib().kaf_patient_tissue(ctypes.byref(p), j, q)  # noqa: E731
    inside = np.linspace(p.rom_min[j], p.rom_max[j], 201)
    assert all(f(q) == 0.0 for q in inside)
    # outside: the exact form of docs/patient.md, restoring (positive below, negative above)
    for d in np.linspace(1e-6, 40 * DEG, 50):
        assert f(p.rom_min[j] - d) == pytest.approx(1.5 * (math.exp(p.tissue_b_low[j] * d) - 1.0), rel=1e-12)
        assert f(p.rom_max[j] + d) == pytest.approx(-0.8 * (math.exp(p.tissue_b_high[j] * d) - 1.0), rel=1e-12)
    below = [f(p.rom_min[j] - d) for d in np.linspace(0, 40 * DEG, 400)]
    above = [f(p.rom_max[j] + d) for d in np.linspace(0, 40 * DEG, 400)]
    assert np.all(np.diff(below) > 0) and np.all(np.diff(above) < 0)           # monotone
    assert np.all(np.diff(below, 2) > 0) and np.all(np.diff(above, 2) < 0)     # stiffening (convex)
    # continuous at the bounds: the torque just outside is its slope times the distance
    for eps in (1e-9, 1e-7):
        assert abs(f(p.rom_min[j] - eps)) <= 1.5 * p.tissue_b_low[j] * eps * 1.001
        assert abs(f(p.rom_max[j] + eps)) <= 0.8 * p.tissue_b_high[j] * eps * 1.001
    # steep: 10 degrees beyond the bound the tissue is more than twice as stiff as at the bound
    stiff = lambda q: abs(f(q + 0.5 * DEG) - f(q - 0.5 * DEG)) / DEG  # noqa: E731
    assert stiff(p.rom_max[j] + 10 * DEG) > 2.0 * stiff(p.rom_max[j] + 0.5 * DEG)
    assert stiff(p.rom_min[j] - 10 * DEG) > 2.0 * stiff(p.rom_min[j] - 0.5 * DEG)


def test_default_tissue_is_silent_over_the_robot_rom():
    """The default patient is passive: the robot's ROM (sec. 3) is the default available ROM."""
    p = default_params()
    rom = {"theta": (-50, 90), "phi": (-60, 60), "alpha": (-70, 60), "psi": (-50, 50)}
    for j, name in enumerate(JOINTS):
        for q in np.linspace(*rom[name], 300):
            assert lib().kaf_patient_tissue(ctypes.byref(p), j, q * DEG) == 0.0


# ------------------------------------------------------------------ spasticity

def test_mas_mapping_is_the_documented_table_and_rejects_other_grades():
    g, th = ctypes.c_double(), ctypes.c_double()
    table = {0.0: (0.0, 0.0), 1.0: (0.5, 100.0), 1.5: (1.0, 60.0), 2.0: (2.0, 35.0), 3.0: (4.0, 15.0)}
    for mas, (gain, thr) in table.items():
        assert lib().kaf_patient_mas_mapping(mas, ctypes.byref(g), ctypes.byref(th)) == 0
        assert (g.value, th.value) == pytest.approx((gain, thr * DEG))
    assert set(MAS_GRADES.values()) == set(table)
    for bad in (0.5, 1.25, 2.5, 4.0, -1.0):
        assert lib().kaf_patient_mas_mapping(bad, ctypes.byref(g), ctypes.byref(th)) == -1
        p = default_params()
        p.mas = bad
        assert f"mas = {bad:g} is not a Modified Ashworth grade" in check(p)


@pytest.mark.parametrize("mas", [1.0, 1.5, 2.0, 3.0])
def test_reflex_absent_below_threshold_present_after_the_delay_above(mas):
    p = default_params()
    p.mas = mas
    g, th = ctypes.c_double(), ctypes.c_double()
    lib().kaf_patient_mas_mapping(mas, ctypes.byref(g), ctypes.byref(th))
    # below the threshold: nothing, ever
    _, below = _run(p, [0.0] * 4, [0.98 * th.value, 0, -0.98 * th.value, 0], 1.0)
    assert np.all(below["reflex"] == 0.0)
    # above it (knee stretched in +, ankle in -): nothing before the delay, then against the stretch
    speed = th.value + 1.0
    ts, above = _run(p, [0.0] * 4, [speed, 0, -speed, 0], 1.0)
    first = ts[np.argmax(above["reflex"][:, 0] != 0.0)]
    assert first == pytest.approx(p.reflex_delay + H, abs=1e-9)     # the inner step at t = delay acts on it
    assert np.all(above["reflex"][ts <= p.reflex_delay + 1e-9] == 0.0)
    assert above["reflex"][-1, 0] < 0.0 < above["reflex"][-1, 2]
    # after the activation lag it reaches gain(mas) x reflex_gain x (speed - threshold)
    for j, sgn in ((0, -1.0), (2, 1.0)):
        target = sgn * g.value * p.reflex_gain[j] * (speed - th.value)
        assert above["reflex"][-1, j] == pytest.approx(target, rel=1e-9)
        # first-order lag: 1 - exp(-(t - delay) / tau) of the target
        k = np.searchsorted(ts, p.reflex_delay + p.activation_tau + 1e-9)
        assert above["reflex"][k, j] / target == pytest.approx(1 - math.exp(-(ts[k] - p.reflex_delay) / p.activation_tau), abs=0.02)
    assert np.all(above["total"] == above["reflex"])


@pytest.mark.parametrize("speed_deg", [120.0, 200.0, 400.0])
def test_reflex_scales_with_mas_grade(speed_deg):
    """Higher grade: more torque at the same stretch speed, from a higher gain (per rad/s above the
    threshold) and a lower threshold, both strictly monotone over 0, 1, 1+, 2, 3."""
    speed = speed_deg * DEG
    peaks, gains = [], []
    for grade in ("0", "1", "1+", "2", "3"):
        p = default_params()
        p.mas = MAS_GRADES[grade]
        _, r = _run(p, [0.0] * 4, [speed, 0, 0, 0], 0.5)
        peaks.append(-r["reflex"][-1, 0])
        # the gain seen just above the threshold: torque per rad/s of excess speed
        excess = [lib().kaf_patient_reflex_excitation(ctypes.byref(p), 0, v) for v in (speed, speed + 0.1)]
        gains.append((excess[0] - excess[1]) / 0.1)
    assert peaks[0] == 0.0 and gains[0] == 0.0
    assert all(b > a for a, b in zip(peaks, peaks[1:])), peaks
    assert all(b > a for a, b in zip(gains, gains[1:])), gains


def test_reflex_direction_parameter():
    p = default_params()
    p.mas = 2.0
    p.reflex_dir[0] = 1     # only + motion (extension) stretches the spastic knee flexors
    _, pos = _run(p, [0.0] * 4, [2.0, 0, 0, 0], 0.3)
    _, neg = _run(p, [0.0] * 4, [-2.0, 0, 0, 0], 0.3)
    assert pos["reflex"][-1, 0] < 0.0 and np.all(neg["reflex"][:, 0] == 0.0)


# ------------------------------------------------------------------ voluntary effort

@pytest.mark.parametrize("mass", [45.0, 65.0, 85.0])
def test_effort_sign_and_magnitude_fraction_of_mvt(mass):
    fr = 0.3
    for kind, along in (("assist", 1.0), ("resist", -1.0)):
        for qd in (1.5, -1.5):
            p = default_params(mass)
            p.effort_kind = EFFORT_KINDS[kind]
            p.effort_fraction[:] = [fr] * 4
            ts, r = _run(p, [0.0] * 4, [qd] * 4, 1.0)
            push = along * math.copysign(1.0, qd)
            for j in range(4):
                mvt = (p.mvt_pos[j] if push > 0 else p.mvt_neg[j]) * mass
                assert r["effort"][-1, j] == pytest.approx(push * fr * mvt, rel=1e-9), (kind, qd, j)
            # nothing before the reaction delay
            assert np.all(r["effort"][ts <= p.reaction_delay + 1e-9] == 0.0)
            assert np.all(r["effort"][ts > p.reaction_delay + H + 1e-9] != 0.0)
    p = default_params(mass)
    p.effort_kind = EFFORT_KINDS["constant"]
    p.effort_fraction[:] = [-0.5, 0.5, -0.2, 0.1]
    _, r = _run(p, [0.0] * 4, [0.0] * 4, 1.0)
    want = [-0.5 * p.mvt_neg[0], 0.5 * p.mvt_pos[1], -0.2 * p.mvt_neg[2], 0.1 * p.mvt_pos[3]]
    assert r["effort"][-1] == pytest.approx(np.array(want) * mass, rel=1e-9)


def test_effort_smooth_sign_no_chattering_at_rest():
    p = default_params()
    p.effort_kind = EFFORT_KINDS["resist"]
    p.effort_fraction[0] = 0.2
    f = lambda qd: lib().kaf_patient_effort_target(ctypes.byref(p), 0, 1.0, qd)  # noqa: E731
    assert f(0.0) == 0.0
    qds = np.linspace(-3 * p.effort_speed_scale, 3 * p.effort_speed_scale, 601)
    ys = np.array([f(x) for x in qds])
    assert np.all(np.diff(ys) < 0)                                   # resist: monotone against the motion
    mvt = 0.2 * p.mvt_neg[0] * p.mass
    assert abs(f(1e-3 * p.effort_speed_scale)) < 1.01e-3 * mvt       # linear through 0, no sign jump
    assert f(p.effort_speed_scale) == pytest.approx(-mvt * math.tanh(1.0), rel=1e-12)


# ------------------------------------------------------------------ erratic events

def test_kicks_half_sine_shape_and_timing():
    p = default_params()
    kicks = [(0, 0.30, 25.0, 0.30), (2, 0.50, -8.0, 0.05), (0, 0.45, 5.0, 0.10), (3, 1.20, 3.0, 0.2)]
    for k, (j, t0, pk, d) in enumerate(kicks):
        p.kick_joint[k], p.kick_time[k], p.kick_peak[k], p.kick_duration[k] = j, t0, pk, d
    ts, r = _run(p, [0.0] * 4, [0.0] * 4, 1.6)
    want = np.zeros((len(ts), 4))
    for j, t0, pk, d in kicks:
        on = (ts >= t0) & (ts < t0 + d)
        want[on, j] += pk * np.sin(np.pi * (ts[on] - t0) / d)
    assert np.allclose(r["event"], want, atol=1e-12, rtol=0)
    # the peak at mid-pulse (kick 3 starts there, from 0); overlapping kicks add up
    assert r["event"][np.argmin(np.abs(ts - 0.45)), 0] == pytest.approx(25.0, abs=1e-9)
    assert r["event"][np.argmin(np.abs(ts - 0.50)), 0] == pytest.approx(25 * math.sin(np.pi * 0.2 / 0.3) + 5, abs=1e-9)
    assert np.all(r["event"][ts < 0.30] == 0.0)
    assert np.all(r["total"] == r["event"])


def _random_kicks(seed, rate=2.0, t_end=100.0, dt=10e-3):
    p = default_params()
    p.kick_rate, p.kick_random_peak, p.kick_random_duration, p.kick_random_joint = rate, 20.0, 0.1, 2
    p.seed = seed
    pat = Patient(p)
    ev = np.array([pat.advance([0.0] * 4, [0.0] * 4, t)["event"][2] for t in dt * np.arange(1, int(t_end / dt) + 1)])
    return ev, pat.state.rk_count


def test_random_kicks_reproducible_from_the_seed_and_at_the_rate():
    a, na = _random_kicks(7)
    b, nb = _random_kicks(7)
    c, nc = _random_kicks(8)
    assert np.array_equal(a, b) and na == nb
    assert not np.array_equal(a, c)
    # rate: kicks start as a Bernoulli process of p = rate h on the inner steps outside a running kick
    for n, seed in ((na, 7), (nc, 8)):
        expected = 2.0 * 100.0 * (1 - 2.0 * 0.1 / (1 + 2.0 * 0.1))   # the dead time of a running kick
        assert abs(n - expected) < 5 * math.sqrt(expected), (seed, n, expected)
    assert np.abs(a).max() <= 20.0 and np.abs(a).max() > 10.0
    assert (a > 0).any() and (a < 0).any()


@pytest.mark.parametrize("freq", [4.0, 5.5, 8.0])
def test_tremor_frequency_and_amplitude(freq):
    p = default_params()
    p.tremor_frequency, p.tremor_amplitude[1] = freq, 0.7
    ts, r = _run(p, [0.0] * 4, [0.0] * 4, 8.0)
    y = r["event"][:, 1]
    spec = np.abs(np.fft.rfft(y))
    f = np.fft.rfftfreq(len(y), H)
    assert f[np.argmax(spec)] == pytest.approx(freq, abs=1.0 / 8.0)
    assert y.max() == pytest.approx(0.7, rel=1e-3)
    assert np.all(r["event"][:, [0, 2, 3]] == 0.0)


# ------------------------------------------------------------------ the inner step

def _busy():
    p = default_params()
    p.mas, p.effort_kind, p.effort_fraction[0] = 2.0, EFFORT_KINDS["resist"], 0.2
    p.kick_rate, p.kick_random_peak, p.seed = 3.0, 10.0, 3
    p.kick_peak[0], p.kick_time[0], p.kick_duration[0] = 5.0, 0.2, 0.1
    p.rom_max[0] = 10 * DEG
    return p


@pytest.mark.parametrize("dt", [1e-3, 2e-3, 5e-3, 10e-3, 25e-3])
def test_any_communication_step_gives_the_inner_step_result(dt):
    """Sub-stepping at the fixed inner step: at common times, outputs equal the 1 ms result."""
    q, qd = [12 * DEG, 0, 0, 0], [1.8, 0, 0, 0]
    t1, ref = _run(_busy(), q, qd, 1.0, dt=1e-3)
    t2, got = _run(_busy(), q, qd, 1.0, dt=dt)
    idx = np.searchsorted(t1, t2 - 1e-9)
    for k in ("reflex", "effort", "tissue"):
        assert np.array_equal(got[k], ref[k][idx]), k
    # events are evaluated at the output time itself: equal up to the rounding of t
    assert np.allclose(got["event"], ref["event"][idx], atol=1e-9)


def test_delays_beyond_the_delay_line_are_rejected():
    p = default_params()
    p.inner_step = 1e-4
    p.reaction_delay = 0.3
    msg = check(p)
    assert "reaction_delay" in msg and str(BUF) in msg
    with pytest.raises(InputError, match="reaction_delay") as exc:
        Patient(p)
    assert exc.value.field == "reaction_delay"


# ------------------------------------------------------------------ the FMU

@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    from kafsim.fmus.fmu_builder import build_fmu
    from kafsim.fmus.patient.fmu import patient_spec
    from kafsim.fmus.plant.fmu import plant_spec
    out = tmp_path_factory.mktemp("patient_fmus")
    return {"KafPatient": build_fmu(patient_spec(), out), "KafPlant": build_fmu(plant_spec(), out)}


def test_fmu_validates(fmus):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmus["KafPatient"])) == []


def _inputs(t_end, qd):
    return np.array([(0.0, 20 * DEG, qd), (t_end, 20 * DEG, qd)],
                    dtype=[("time", float), ("theta", float), ("theta_dot", float)])


@pytest.mark.parametrize("step", ["default", 1e-3, 4e-3])
def test_fmu_simulates_with_fmpy_like_the_core(fmus, step):
    from fmpy import read_model_description, simulate_fmu
    md = read_model_description(str(fmus["KafPatient"]))
    h = md.defaultExperiment.stepSize if step == "default" else step
    h = float(h)
    start = {"mas": 2.0, "effort_kind": 3, "effort_fraction_theta": 0.2, "rom_max_theta": 10 * DEG,
             "kick1_peak": 5.0, "kick1_time": 0.2, "kick1_duration": 0.1, "tremor_amplitude_theta": 0.5}
    res = simulate_fmu(str(fmus["KafPatient"]), stop_time=0.6, step_size=h, output_interval=h,
                       start_values=start, input=_inputs(0.6, 1.8),
                       output=["patient_torque_theta", "effort_theta", "reflex_theta", "tissue_theta", "event_theta"])
    p = default_params(65.0)
    p.mas, p.effort_kind, p.effort_fraction[0], p.rom_max[0] = 2.0, 3, 0.2, 10 * DEG
    p.kick_peak[0], p.kick_time[0], p.kick_duration[0], p.tremor_amplitude[0] = 5.0, 0.2, 0.1, 0.5
    pat = Patient(p, qd0=[1.8, 0, 0, 0])   # the FMU's delay line holds the rate set before initialisation
    rows = res[res["time"] > 0]
    core = [pat.advance([20 * DEG, 0, 0, 0], [1.8, 0, 0, 0], t) for t in rows["time"]]
    for part in ("effort", "reflex", "tissue", "event"):
        assert np.allclose(rows[f"{part}_theta"], [c[part][0] for c in core], atol=1e-9, rtol=0), part
    assert np.allclose(rows["patient_torque_theta"], [c["total"][0] for c in core], atol=1e-9, rtol=0)
    assert rows["reflex_theta"][-1] < 0 and rows["effort_theta"][-1] < 0 and rows["tissue_theta"][-1] < 0


def test_fmu_rejects_a_non_grade_mas(fmus):
    from fmpy import simulate_fmu
    from fmpy.fmi1 import FMICallException
    logged = []
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode"):
        simulate_fmu(str(fmus["KafPatient"]), stop_time=0.01, start_values={"mas": 2.5},
                     logger=lambda *a: logged.append(a[-1].decode() if isinstance(a[-1], bytes) else str(a[-1])))
    assert any("mas = 2.5 is not a Modified Ashworth grade" in m for m in logged), logged


def test_fmu_state_get_set_serialize_with_the_random_kicks(fmus):
    """The delay line, activations and generator are in the FMU state: a restored state continues alike."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path = str(fmus["KafPatient"])
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="KafPatient", instanceName="p")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setReal([vr["mas"], vr["kick_rate"], vr["kick_random_peak"]], [3.0, 5.0, 10.0])
    s.setInteger([vr["effort_kind"], vr["seed"]], [3, 11])
    s.setReal([vr["effort_fraction_theta"]], [0.3])
    s.exitInitializationMode()
    outs = [vr[f"{p}_{j}"] for p in ("patient_torque", "reflex", "effort", "event") for j in JOINTS]
    t, h = 0.0, 2e-3

    def run(n, t):
        rows = []
        for k in range(n):
            s.setReal([vr["theta_dot"], vr["theta"]], [2.0 * math.sin(7.0 * t), 0.1])
            s.doStep(t, h)
            t += h
            rows.append(s.getReal(outs))
        return np.array(rows), t

    _, t = run(150, t)
    st = s.getFMUstate()
    blob = s.serializeFMUstate(st)
    a, _ = run(300, t)
    s.setFMUstate(st)
    b, _ = run(300, t)
    s.setFMUstate(s.deSerializeFMUstate(blob))
    c, _ = run(300, t)
    assert np.abs(a).max() > 0 and np.array_equal(a, b) and np.array_equal(a, c)
    s.freeFMUstate(st)
    s.terminate()
    s.freeInstance()


# ------------------------------------------------------------------ KafPlant's patient inputs

def _states(model, rng, n):
    for _ in range(n):
        q = rng.uniform(-0.6, 0.6, 4)
        qd = rng.uniform(-1.5, 1.5, 4)
        yield model.consistent_state(q, qd, rng.uniform(-2, 2, 3)), rng.uniform(-10, 10, 3)


@pytest.mark.parametrize("subject", [1, 2, 3])
@pytest.mark.parametrize("reduced", [True, False])
def test_zero_patient_torque_is_bit_identical_in_the_core(subject, reduced):
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = PlantModel(plant_parameters(subject, reduced=reduced))
    rng = np.random.default_rng(subject)
    for x, v in _states(m, rng, 20):
        for method in ("etdrk4", "rk4"):
            a = m.step(x, v, 1e-3, 1, method=method)
            b = m.step(x, v, 1e-3, 1, method=method, patient=[0.0, -0.0, 0.0, 0.0])
            assert a.tobytes() == b.tobytes()
        da, ta = m.derivatives(x, v)
        db, tb = m.derivatives(x, v, patient=np.zeros(4))
        assert da.tobytes() == db.tobytes() and ta == tb


@pytest.mark.parametrize("subject", [1, 2, 3])
@pytest.mark.parametrize("reduced", [True, False])
def test_patient_torque_moves_the_leg_as_inverse_dynamics_predicts(subject, reduced):
    """qdd of the plant with patient torques P satisfies eq. 16 with P added to the generalized forces;
    in the reduced model P_psi enters the phi equation times psi_coupling (docs/model.md)."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = PlantModel(plant_parameters(subject, reduced=reduced))
    c = m.params.psi_coupling
    rng = np.random.default_rng(10 + subject)
    for x, v in _states(m, rng, 20):
        P = rng.uniform(-8, 8, 4)
        dx, T_psi = m.derivatives(x, v, patient=P)
        q, qd, qdd = x[:4], x[4:8], dx[4:8]
        T = m.inverse_dynamics(q, qd, qdd)
        motor = [m.motor_joint_torque(j, x[8 + j], qd[j]) for j in range(3)]
        rotor = [m.params.motor[j].J * m.params.motor[j].N ** 2 * qdd[j] for j in range(3)]
        want = np.array([motor[0] + P[0], motor[1] + P[1] + (c * P[3] if reduced else 0.0), motor[2] + P[2],
                         T_psi if reduced else P[3]])
        got = T + np.array(rotor + [0.0])
        assert got == pytest.approx(want, abs=1e-9 * (1 + np.abs(want).max()))
        if reduced:
            assert qdd[3] == pytest.approx(c * qdd[1], rel=1e-12, abs=1e-15)
        assert np.array_equal(m.patient_generalized_forces(P), [P[0], P[1] + c * P[3], P[2], 0.0] if reduced
                              else P)


def _plant_fmu_run(fmus, patient, n=400, h=1e-3):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path = str(fmus["KafPlant"])
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="KafPlant", instanceName="pl")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    duty = [vr[f"duty_{j}"] for j in ("theta", "phi", "alpha")]
    xs = []
    for k in range(n):
        s.setReal(duty, [0.3 * math.sin(0.01 * k), 0.2, -0.1])
        if patient is not None:
            s.setReal([vr[f"patient_torque_{j}"] for j in JOINTS], list(patient))
        s.doStep(k * h, h)
        xs.append(s.getReal([vr[n_] for n_ in (*JOINTS, *(f"{j}_dot" for j in JOINTS),
                                                "current_theta", "current_phi", "current_alpha")]))
    s.terminate()
    s.freeInstance()
    return np.array(xs)


def _core_run(patient, n=400, h=1e-3):
    from kafsim.fmus.plant.fmu import TICK_S  # noqa: F401  (the FMU's default tick = h)
    m = PlantModel(plant_parameters(2))
    x = m.consistent_state([0.0] * 4)
    xs = []
    for k in range(n):
        v = [m.driver_voltage(d) for d in (0.3 * math.sin(0.01 * k), 0.2, -0.1)]
        x = m.step(x, v, h, 1, patient=patient)
        xs.append(x.copy())
    return np.array(xs)


def test_plant_fmu_with_zero_patient_inputs_equals_the_core_without_patient(fmus):
    """The FMU (always on the patient path) at zero patient torque, bit for bit the core without one."""
    core = _core_run(None)
    assert _plant_fmu_run(fmus, None).tobytes() == core.tobytes()
    assert _plant_fmu_run(fmus, [0.0] * 4).tobytes() == core.tobytes()


def test_plant_fmu_patient_inputs_act_on_the_leg(fmus):
    P = [3.0, -0.5, 1.0, 0.4]
    got = _plant_fmu_run(fmus, P)
    assert got.tobytes() == _core_run(P).tobytes()
    rest = _core_run(None)
    assert got[-1, 0] > rest[-1, 0] + 1e-3 and got[-1, 2] > rest[-1, 2] + 1e-4


def _with_rom_max(rom_max):
    p = default_params(65.0)
    p.rom_max[0] = rom_max
    return p


def test_patient_fmu_drives_the_plant_fmu_into_its_contracture(fmus):
    """KafPatient -> KafPlant at 1 ms (the coupling of the next step, here by hand): a constant knee
    extension effort pushes the leg past the patient's rom_max, where the tissue stops it. Without the
    gearbox's Coulomb friction (tau_c_theta = 0) the knee swings; gravity, spring and damper only take
    energy (the theta motor's leads are open), so it cannot pass the angle where the tissue's work
    equals the effort's."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    def slave(mid, real=None, integer=None, boolean=None):
        path = str(fmus[mid])
        md = read_model_description(path)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=mid, instanceName=mid)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        for k, val in (real or {}).items():
            s.setReal([vr[k]], [val])
        for k, val in (integer or {}).items():
            s.setInteger([vr[k]], [val])
        for k, val in (boolean or {}).items():
            s.setBoolean([vr[k]], [val])
        s.exitInitializationMode()
        return s, vr

    rom_max, fraction = 30 * DEG, 0.1
    theta0 = 28 * DEG
    plant, pv = slave("KafPlant", {"theta_start": theta0, "tau_c_theta": 0.0},
                      boolean={"motor_connected_theta": False})   # no back-EMF braking either
    pat, av = slave("KafPatient", {"rom_max_theta": rom_max, "effort_fraction_theta": fraction},
                    {"effort_kind": EFFORT_KINDS["constant"]})
    joint_out = [pv[n] for n in (*JOINTS, *(f"{j}_dot" for j in JOINTS))]
    joint_in = [av[n] for n in (*JOINTS, *(f"{j}_dot" for j in JOINTS))]
    torque_out = [av[f"patient_torque_{j}"] for j in JOINTS]
    torque_in = [pv[f"patient_torque_{j}"] for j in JOINTS]
    h, theta, tissue = 1e-3, [], []
    for k in range(3000):
        pat.setReal(joint_in, plant.getReal(joint_out))
        plant.setReal(torque_in, pat.getReal(torque_out))
        plant.doStep(k * h, h)
        pat.doStep(k * h, h)
        theta.append(plant.getReal([pv["theta"]])[0])
        tissue.append(pat.getReal([av["tissue_theta"]])[0])
    for s in (plant, pat):
        s.terminate()
        s.freeInstance()
    p = default_params(65.0)
    effort = fraction * p.mvt_pos[0] * 65.0
    k, b = p.tissue_k_high[0], p.tissue_b_high[0]
    work = lambda th: effort * (th - theta0) - k * ((math.exp(b * (th - rom_max)) - 1) / b - (th - rom_max))  # noqa: E731
    lo, hi = rom_max, rom_max + 1.0          # bisection for work(wall) = 0 beyond rom_max
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if work(mid) > 0 else (lo, mid)
    wall = lo
    theta, tissue = np.array(theta), np.array(tissue)
    assert theta.max() > rom_max + 1 * DEG and tissue.min() < -1.0
    assert theta.max() < wall
    # the tissue output follows the plant's angle of the step before (no feedthrough)
    for i in range(1, len(theta)):
        assert tissue[i] == lib().kaf_patient_tissue(ctypes.byref(_with_rom_max(rom_max)), 0, theta[i - 1])


@pytest.mark.parametrize("reduced", [True, False])
def test_energy_balance_with_patient_torques(reduced):
    """E(t) - E(0) = integral of (T_psi psi_dot + P . qd): the patient's torques do exactly their work
    P . qd (with psi_dot = c phi_dot in the reduced model), on top of the paper's T_psi (docs/model.md)."""
    from scipy.integrate import solve_ivp
    p = plant_parameters(2, reduced=reduced)
    p.b_theta = 0.0
    for j in range(3):
        p.motor[j].tau_c, p.motor[j].b = 0.0, 0.0
    m = PlantModel(p)
    P = np.array([2.0, -0.7, 1.1, 0.9])

    def f(t, y):
        dx, tpsi = m.derivatives(y[:11], [0.0] * 3, connected=(0, 0, 0), patient=P)
        return np.concatenate([dx, [tpsi * y[7] + P @ y[4:8]]])

    x0 = m.consistent_state([0.5, 0.2, -0.3, 0.1])
    sol = solve_ivp(f, (0, 2.0), np.concatenate([x0, [0.0]]), method="DOP853", rtol=1e-11, atol=1e-11,
                    t_eval=np.linspace(0, 2.0, 201))
    E = np.array([m.energy(y[:4], y[4:8], with_motor_inertia=True) for y in sol.y.T])
    work = sol.y[11]
    assert np.abs(P @ (sol.y[:4, -1] - x0[:4])) > 1e-2        # the patient does real work
    np.testing.assert_allclose(E - E[0], work, atol=1e-7 * np.abs(E - E[0]).max())


def test_a_scenario_may_hold_a_constant_patient_torque_as_a_plant_start_value(tmp_path):
    """Until KafPatient joins the sessions, [plant] patient_torque_<j> (a plant input's start value, held:
    no connection drives it) is a constant patient torque; at 0 the session is the default one."""
    import json
    from kafsim.cli import main
    out = {}
    for v in ("0", "0.0", "3"):
        f = tmp_path / f"s{v}.json"
        assert main(["run", "paper-sim", "--duration", "2", "--no-record", "--quiet",
                     "--set", f"plant.patient_torque_theta={v}", "--summary-json", str(f)]) == 0
        out[v] = json.loads(f.read_text())
    f = tmp_path / "default.json"
    assert main(["run", "paper-sim", "--duration", "2", "--no-record", "--quiet", "--summary-json", str(f)]) == 0
    default = json.loads(f.read_text())
    keep = lambda s: {k: s[k] for k in ("rms_deg", "peak_torque_nm", "rom_deg", "peak_current_a")}  # noqa: E731
    assert keep(out["0"]) == keep(default) == keep(out["0.0"])
    assert out["3"]["rom_deg"]["theta"][1] > default["rom_deg"]["theta"][1] + 0.1   # the leg is pushed up
