"""Issue 3: the plant, controller and board-IO FMUs and the KafRig.ssp closed loop."""

from __future__ import annotations

import zipfile
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from kafsim.fmus.board_io.model import BoardIO
from kafsim.fmus.plant.model import PlantModel, plant_parameters
from kafsim.fmus.rig import COMPONENTS, CONNECTIONS, build_all
from kafsim.fmus.controller.core_binding import ControllerCore

pytestmark = pytest.mark.integration
TICK = 1e-3


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    return build_all(tmp_path_factory.mktemp("fmus"))


@pytest.mark.parametrize("mid", list(COMPONENTS.values()))
def test_fmu_validates_with_units_descriptions_and_structure(built, mid):
    path = built[mid]
    assert validate_fmu(str(path)) == []
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        names = z.namelist()
    assert any(n.startswith("sources/") and n.endswith(".c") for n in names)   # a source FMU
    assert f"binaries/linux64/{mid}.so" in names
    svs = root.find("ModelVariables")
    for sv in svs:
        assert sv.get("description"), sv.get("name")
        real = sv.find("Real")
        if real is not None and sv.get("name") in ("theta", "current_theta", "duty_theta", "ref_theta", "kp_theta"):
            assert real.get("unit"), sv.get("name")
    structure = root.find("ModelStructure")
    assert structure.find("InitialUnknowns") is not None
    for out in structure.find("Outputs"):
        assert out.get("dependencies") == ""    # no output depends directly on an input
    assert root.find("CoSimulation").get("needsExecutionTool") == "false"


def test_plant_fmu_alone_equals_the_model_code(built):
    n = 1500
    t = np.arange(n + 1) * TICK
    sig = np.zeros(n + 1, dtype=[("time", float), ("duty_theta", float), ("duty_phi", float), ("duty_alpha", float)])
    sig["time"] = t
    sig["duty_theta"] = 0.6 * np.sin(4 * t)
    sig["duty_phi"] = 0.9 * np.sign(np.sin(7 * t))
    sig["duty_alpha"] = -0.4
    outs = ["theta", "phi", "alpha", "psi", "current_theta", "current_phi", "T_psi", "encoder_shaft_phi",
            "sensor_voltage_alpha"]
    res = simulate_fmu(str(built["KafPlant"]), stop_time=n * TICK, step_size=TICK, output_interval=TICK,
                       input=sig, output=outs, start_values={"subject": 3, "theta_start": 0.2})
    model = PlantModel(plant_parameters(3))
    x = model.consistent_state([0.2, 0, 0, 0])
    direct = [x]
    for k in range(n):
        v = [model.driver_voltage(sig[k][c]) for c in ("duty_theta", "duty_phi", "duty_alpha")]
        x = model.step(x, v, TICK, 1)   # the FMU default: one 1 ms sub-step (max_substep) per tick
        direct.append(x)
    direct = np.array(direct)
    for j, name in enumerate(["theta", "phi", "alpha", "psi"]):
        np.testing.assert_allclose(res[name], direct[:, j], atol=1e-12, rtol=0)
    np.testing.assert_allclose(res["current_phi"], direct[:, 9], atol=1e-12)
    np.testing.assert_allclose(res["encoder_shaft_phi"], 7.5 * direct[:, 1], atol=1e-12)
    assert np.ptp(res["theta"]) > 0.05 and np.ptp(res["current_theta"]) > 0.1    # it really moved


def test_controller_fmu_alone_equals_the_firmware_core(built):
    n = 3000
    t = np.arange(n + 1) * TICK
    names = ["encoder_count_theta", "encoder_count_phi", "encoder_count_alpha", "encoder_count_psi",
             "adc_code_theta", "adc_code_phi", "adc_code_alpha"]
    sig = np.zeros(n + 1, dtype=[("time", float)] + [(c, np.int32) for c in names])
    sig["time"] = t
    # a leg that follows the reference roughly, seen through the encoders
    sig["encoder_count_theta"] = (t * 3).astype(int)
    sig["encoder_count_phi"] = (np.minimum(t, 2.0) * 300).astype(int)
    sig["encoder_count_alpha"] = -(np.minimum(t, 2.0) * 20).astype(int)
    sig["encoder_count_psi"] = 5
    sig["adc_code_theta"] = 2068 + (50 * np.sin(t)).astype(int)
    sig["adc_code_phi"] = 2100
    sig["adc_code_alpha"] = 2000
    outs = ["pwm_theta", "pwm_phi", "pwm_alpha", "ref_theta", "ref_phi", "torque_est_theta", "status", "phase"]
    # a logger of our own: fmpy's default one is a process-wide proxy that an earlier
    # simulate_fmu(logger=...) in this process may have left dangling (and the core may trip here)
    res = simulate_fmu(str(built["KafController"]), stop_time=n * TICK, step_size=TICK, output_interval=TICK,
                       input=sig, output=outs, logger=lambda *a: None)
    core = ControllerCore()
    # fmpy records the outputs after each step; the step at t_k reads the inputs at t_k
    for k in range(n):
        o = core.step([int(sig[c][k]) for c in names[:4]], [int(sig[c][k]) for c in names[4:]])
        assert res["pwm_theta"][k + 1] == o["pwm"][0] and res["pwm_phi"][k + 1] == o["pwm"][1]
        assert res["pwm_alpha"][k + 1] == o["pwm"][2] and res["status"][k + 1] == o["status"]
        assert res["ref_theta"][k + 1] == o["ref"][0] and res["torque_est_theta"][k + 1] == o["torque_est"][0]
    assert np.abs(res["pwm_phi"]).max() > 100


def _slave(path, name, start=None, messages=None):
    """An fmpy FMU2Slave with our own logger callbacks (never fmpy's defaults: their logger proxy is
    one process-wide pointer that fmpy.simulate_fmu(logger=...) elsewhere leaves dangling)."""
    from kafsim.orchestrator.fmu_slave import _callbacks
    md = read_model_description(str(path))
    vr = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
    unzip = __import__("fmpy").extract(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    log = messages if messages is not None else []
    s._kafsim_callbacks = _callbacks(lambda c, i, st, cat, msg: log.append(msg.decode()))
    s.instantiate(callbacks=s._kafsim_callbacks)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    for k, v in (start or {}).items():
        _set(s, vr, k, v)
    s.exitInitializationMode()
    return s, vr


def _get(s, vr, name):
    ref, typ = vr[name]
    return (s.getReal if typ == "Real" else s.getInteger)([ref])[0]


def _set(s, vr, name, value):
    ref, typ = vr[name]
    (s.setReal if typ == "Real" else s.setInteger)([ref], [value])


def jacobi_fmpy(built, steps):
    """Our own plain Jacobi loop over the rig's FMUs: all step, then all connections transfer."""
    slaves = {c: _slave(built[mid], c) for c, mid in COMPONENTS.items()}

    def transfer():
        vals = [_get(*slaves[a], av) for a, av, b, bv in CONNECTIONS]
        for (a, av, b, bv), v in zip(CONNECTIONS, vals):
            _set(*slaves[b], bv, v)
    transfer()
    trace = []
    for k in range(steps):
        for s, _ in slaves.values():
            s.doStep(currentCommunicationPoint=k * TICK, communicationStepSize=TICK)
        transfer()
        trace.append([_get(*slaves["plant"], n) for n in ("theta", "phi", "alpha")])
    for s, _ in slaves.values():
        s.terminate()
        s.freeInstance()
    return np.array(trace)


def test_libcosim_runs_kafrig_ssp_like_our_jacobi_loop(built):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    steps = 2500
    ex = CosimExecution.from_ssp_file(str(built["KafRig"]), step_size=1_000_000)
    obs = CosimObserver.create_time_series()
    ex.add_observer(observer=obs)
    idx = {i.name.decode(): i.index for i in ex.slave_infos()}
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx["plant"])}
    for n in ("theta", "phi", "alpha"):
        obs.start_time_series(idx["plant"], value_reference=refs[n], variable_type=CosimVariableType.REAL)
    assert ex.simulate_until(target_time=steps * 1_000_000)
    ours = jacobi_fmpy(built, steps)
    for j, n in enumerate(("theta", "phi", "alpha")):
        times, _, values = obs.time_series_real_samples(idx["plant"], refs[n], 1, steps)
        assert times[0] == 1_000_000 and len(values) == steps   # the value after the first step, ...
        theirs = np.array(values)
        assert np.abs(theirs - ours[:, j]).max() < 1e-9, n
    assert np.degrees(np.ptp(ours[:, 1])) > 5.0    # the loop really moved phi


@pytest.mark.parametrize("mid", ["KafPlant", "KafController"])
def test_get_set_fmu_state_restores_everything(built, mid):
    # the synthetic inputs below are no physical leg: keep the motor-model plausibility check out of it
    s, vr = _slave(built[mid], "s", {"check_encoder_stuck": 0} if mid == "KafController" else None)
    if mid == "KafPlant":
        _set(s, vr, "duty_theta", 0.7)
        _set(s, vr, "duty_phi", -0.5)
        watch = ["theta", "phi", "alpha", "current_theta", "T_psi"]
    else:
        _set(s, vr, "encoder_count_phi", 40)
        _set(s, vr, "adc_code_theta", 2200)
        watch = ["pwm_theta", "pwm_phi", "pwm_alpha", "ref_phi", "ref_alpha", "torque_est_theta", "status", "cycle"]

    def steps(k0, n):
        """Steps k0 .. k0+n-1 (t = k TICK); the watched outputs after each."""
        out = []
        for k in range(k0, k0 + n):
            s.doStep(k * TICK, TICK)
            out.append([_get(s, vr, name) for name in watch])
        return out
    steps(0, 200)
    state = s.getFMUstate()
    first = steps(200, 300)
    s.setFMUstate(state)
    again = steps(200, 300)
    assert first == again
    assert first[0] != first[-1]
    s.freeFMUstate(state)
    s.terminate()
    s.freeInstance()


def test_controller_refuses_another_step_size(built):
    from fmpy.fmi1 import FMICallException
    messages = []
    s, vr = _slave(built["KafController"], "c", messages=messages)
    with pytest.raises(FMICallException):
        s.doStep(0.0, 0.0025)          # not a multiple of the tick (0.002 s is: 2 ticks, issue 22)
    s.freeInstance()
    text = " ".join(messages)
    assert "communicationStepSize = 0.0025 s is not allowed" in text and \
        "required step is 0.001 s (parameter tick_s) or an integer multiple of it" in text, text


@pytest.mark.parametrize("mid,name,value", [("KafPlant", "substeps", 0), ("KafController", "kp_theta", -1.0),
                                            ("KafPlant", "duty_phi", 1.5)])
def test_parameter_or_input_outside_range_is_an_fmi_error_naming_it(built, mid, name, value):
    from fmpy.fmi1 import FMICallException
    from kafsim.orchestrator.fmu_slave import _callbacks
    messages = []
    md = read_model_description(str(built[mid]))
    vr = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=__import__("fmpy").extract(str(built[mid])), modelIdentifier=mid,
                  instanceName="x")
    cb = _callbacks(lambda c, i, st, cat, msg: messages.append(msg.decode()))
    s.instantiate(callbacks=cb)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    with pytest.raises(FMICallException):
        _set(s, vr, name, value)
    s.freeInstance()
    text = " ".join(messages)
    assert name in text and "not allowed" in text, text


def test_impossible_encoder_jump_trips_the_controller_fmu(built):
    n = 100
    t = np.arange(n + 1) * TICK
    sig = np.zeros(n + 1, dtype=[("time", float), ("encoder_count_theta", np.int32)])
    sig["time"] = t
    sig["encoder_count_theta"][50:] = 400     # half a revolution in one tick
    # the motor-model (stuck) check and the calibration are off: these synthetic inputs are no
    # physical leg (and fmpy's default ADC input, 0, no sensor)
    log = []
    res = simulate_fmu(str(built["KafController"]), stop_time=n * TICK, step_size=TICK, output_interval=TICK,
                       input=sig, output=["status", "pwm_theta", "pwm_phi"],
                       start_values={"check_encoder_stuck": 0, "check_calibration": 0},
                       logger=lambda env, inst, status, cat, msg: log.append((status, cat.decode(), msg.decode())))
    tripped = (res["status"] & (1 << 3)) != 0
    assert not tripped[:50].any() and tripped[52:].all()
    # the trip is also logged through the FMI logger, once, so that any master shows why the
    # controller stopped (docs/safety.md): status fmi2Warning (1), category logStatusWarning
    trips = [m for m in log if "safety trip" in m[2]]
    assert len(trips) == 1, log
    status, cat, text = trips[0]
    assert (status, cat) == (1, "logStatusWarning")
    assert "encoder count jump" in text and "(theta" in text and "PWM set to zero" in text
    assert (res["status"][-1] & (1 << 7)) and (res["status"][-1] & (1 << 16))   # encoder jump, theta
    assert (res["pwm_theta"][52:] == 0).all() and (res["pwm_phi"][52:] == 0).all()


def test_adc_quantisation_over_the_whole_code_range():
    """code = floor(v_pin / vref * 2^bits) clamped to [0, 2^bits - 1], for every one of the 4096
    codes: a pin voltage just above a code's lower edge gives that code, just below gives the one
    before; beyond the range the code saturates; NaN gives 0."""
    from kafsim.fmus.board_io.model import lib
    so = lib()
    vref, bits = 3.3, 12
    lsb = vref / 2 ** bits
    codes = np.arange(2 ** bits)
    edges = codes * lsb
    assert [so.kaf_adc_code(float(e + 1e-3 * lsb), bits, vref) for e in edges] == list(codes)
    assert [so.kaf_adc_code(float(e + 0.999 * lsb), bits, vref) for e in edges] == list(codes)
    assert [so.kaf_adc_code(float(e - 1e-3 * lsb), bits, vref) for e in edges[1:]] == list(codes[:-1])
    assert so.kaf_adc_code(-1.0, bits, vref) == 0 and so.kaf_adc_code(float("nan"), bits, vref) == 0
    assert so.kaf_adc_code(vref, bits, vref) == 4095 and so.kaf_adc_code(10.0, bits, vref) == 4095
    # the same through the sensor sampling with the 2:3 divider, a gain error and an offset
    b = BoardIO()
    for v_sensor in np.linspace(-0.5, 5.5, 2001):
        assert b.sample([0.0] * 4, [v_sensor] * 3)[1] == [min(4095, max(0, int(np.floor(v_sensor * (2 / 3) / lsb))))] * 3
    p = b.params
    p.adc_gain_error[:] = [0.01, -0.02, 0.0]
    p.adc_offset[:] = [3.0, -2.5, 0.0]
    for v_sensor in np.linspace(0.0, 5.0, 501):
        x = v_sensor * (2 / 3) / lsb
        want = [min(4095, max(0, int(np.floor(x * (1 + g) + o)))) for g, o in ((0.01, 3.0), (-0.02, -2.5), (0, 0))]
        assert b.sample([0.0] * 4, [v_sensor] * 3)[1] == want


def test_encoder_and_pwm_quantisation_over_the_whole_range():
    """count = floor(shaft * counts_per_rev / 2 pi) + index_offset over +-10 turns (every count
    edge of the phi shaft's 60000 counts), and duty = pwm / pwm_max for every PWM value."""
    b = BoardIO()
    p = b.params
    p.index_offset[:] = [0, 123, -77, 1_000_000]
    cpr = p.counts_per_rev
    for c in range(-8000, 8001, 7):               # just past each edge, and just before it
        a = (c + 1e-6) * 2 * np.pi / cpr
        z = (c - 1e-6) * 2 * np.pi / cpr
        assert b.sample([a] * 4, [2.5] * 3)[0] == [c, c + 123, c - 77, c + 1_000_000]
        assert b.sample([z] * 4, [2.5] * 3)[0] == [c - 1, c + 122, c - 78, c + 999_999]
    pwm = list(range(-4095, 4096))
    duties = [b.actuate([k, -k, k])[0] for k in pwm]
    assert duties == [k / 4095 for k in pwm]
    assert duties[0] == -1.0 and duties[-1] == 1.0 and duties[4095] == 0.0


def test_board_io_fmu_with_non_default_parameters_equals_the_connection_transforms(built):
    """KafBoardIO (the SSP rig's board) and kafsim's connection transforms are the same code: with
    index offsets, other bit widths, dividers, gain and offset errors and seeded noise, every output
    of every step agrees exactly."""
    from kafsim.fmus.board_io.model import default_params
    q = default_params()
    q.counts_per_rev, q.adc_bits, q.pwm_max = 2000, 10, 1000
    q.index_offset[:] = [5, -300, 70000, -1]
    q.adc_divider[:] = [0.5, 0.6, 0.7]
    q.adc_gain_error[:] = [0.01, -0.015, 0.004]
    q.adc_offset[:] = [1.5, -3.0, 0.25]
    q.adc_noise_sd[:] = [0.002, 0.004, 0.0]
    board = BoardIO(q, seed=42)
    start = {"counts_per_rev": 2000, "adc_bits": 10, "pwm_max": 1000, "noise_seed": 42}
    for i, j in enumerate(("theta", "phi", "alpha", "psi")):
        start[f"index_offset_{j}"] = q.index_offset[i]
    for i, j in enumerate(("theta", "phi", "alpha")):
        start.update({f"adc_divider_{j}": q.adc_divider[i], f"adc_gain_error_{j}": q.adc_gain_error[i],
                      f"adc_offset_{j}": q.adc_offset[i], f"adc_noise_sd_{j}": q.adc_noise_sd[i]})
    s, vr = _slave(built["KafBoardIO"], "board", start)
    board.sample([0.0] * 4, [2.5] * 3)   # the FMU samples its start inputs when it leaves initialisation
    rng = np.random.default_rng(0)
    enc = [f"encoder_shaft_{j}" for j in ("theta", "phi", "alpha", "psi")]
    sv = [f"sensor_voltage_{j}" for j in ("theta", "phi", "alpha")]
    pwm = [f"pwm_{j}" for j in ("theta", "phi", "alpha")]
    try:
        for k in range(400):
            shaft = rng.uniform(-20, 20, 4)
            volts = rng.uniform(-0.2, 5.2, 3)
            cmd = [int(x) for x in rng.integers(-1000, 1001, 3)]
            for n, v in zip(enc + sv, [*shaft, *volts]):
                _set(s, vr, n, float(v))
            for n, v in zip(pwm, cmd):
                _set(s, vr, n, v)
            s.doStep(currentCommunicationPoint=k * TICK, communicationStepSize=TICK)
            counts, codes = board.sample(list(shaft), list(volts))
            got = [_get(s, vr, f"encoder_count_{j}") for j in ("theta", "phi", "alpha", "psi")]
            assert got == counts
            assert [_get(s, vr, f"adc_code_{j}") for j in ("theta", "phi", "alpha")] == codes
            assert [_get(s, vr, f"duty_{j}") for j in ("theta", "phi", "alpha")] == board.actuate(cmd)
    finally:
        s.terminate()
        s.freeInstance()
    assert len(set(codes)) > 1


def test_docs_variable_tables_are_up_to_date():
    from kafsim.fmus import docs
    assert docs.main(["--check"]) == 0, "run `python -m kafsim.fmus.docs` and commit docs/fmus.md"


def test_controller_defaults_agree_with_the_plant_and_board():
    """The board's motor model, sensor and ADC settings default to the plant's nominal values."""
    from kafsim.fmus.board_io.model import default_params
    from kafsim.fmus.plant.fmu import ACS712
    from kafsim.fmus.controller.params import DEFAULTS
    plant = plant_parameters(2)
    for j, name in enumerate(("theta", "phi", "alpha")):
        m = plant.motor[j]
        assert DEFAULTS[f"kt_{name}"] == m.Kt and DEFAULTS[f"trans_ratio_{name}"] == m.N
        assert DEFAULTS[f"r_{name}"] == pytest.approx(m.R, rel=1e-3)
        assert (DEFAULTS[f"cs_offset_{name}"], DEFAULTS[f"cs_sensitivity_{name}"]) == ACS712[name]
    bio = default_params()
    assert DEFAULTS["counts_per_rev"] == bio.counts_per_rev and DEFAULTS["pwm_max"] == bio.pwm_max
    assert DEFAULTS["adc_bits"] == bio.adc_bits and DEFAULTS["adc_vref"] == bio.adc_vref
    assert DEFAULTS["enc_gear_phi"] == plant.motor[1].N
    assert DEFAULTS["supply_voltage"] == plant.supply_voltage and DEFAULTS["driver_drop"] == plant.driver_drop


def test_rebuilding_unchanged_sources_is_a_no_op(built):
    before = {k: (p.stat().st_mtime_ns, p.read_bytes()) for k, p in built.items()}
    again = build_all(next(iter(built.values())).parent)
    assert {k: (p.stat().st_mtime_ns, p.read_bytes()) for k, p in again.items()} == before
