"""Issue 15: the FMUs run in other tools with those tools' defaults.

The plant at any communication step, the controller's step contract under a master's rounding and
its final partial step (docs/fmus.md, "Step contract").
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave, fmi2LastSuccessfulTime

from kafsim.fmus.rig import DEFAULT_OUT, build_all

pytestmark = pytest.mark.integration
#: docs/fmus.md: at any step the plant's angles agree with its 1 ms result within this (twice the
#: worst integration error of docs/model.md's table, 6e-5 deg, rounded up)
ANY_STEP_AGREEMENT_DEG = 2e-4


@pytest.fixture(scope="module")
def fmus():
    return build_all(DEFAULT_OUT)


def _plant(fmus, h, stop):
    inp = np.array([(0.0, 0.3, -0.5, 0.4)],
                   dtype=[("time", float), ("duty_theta", float), ("duty_phi", float), ("duty_alpha", float)])
    return simulate_fmu(str(fmus["KafPlant"]), stop_time=stop, step_size=h, output_interval=h,
                        start_values={"theta_start": 0.3, "phi_start": -0.2}, input=inp,
                        output=["theta", "phi", "alpha", "psi", "current_theta"])


def test_plant_runs_with_fmpy_defaults(fmus):
    """`fmpy simulate KafPlant.fmu` with no options: fmpy picks a 0.064 s step over 60 s."""
    res = simulate_fmu(str(fmus["KafPlant"]))
    assert res["time"][-1] == pytest.approx(60.0) and len(res) > 100
    assert np.diff(res["time"]).max() > 0.05          # a coarse step, far above the 1 ms tick
    for name in res.dtype.names:
        assert np.isfinite(res[name]).all(), name


@pytest.mark.parametrize("h", [1e-6, 1e-4, 1e-3, 1e-2, 0.064, 0.1, 1.0])
def test_plant_at_any_step_agrees_with_its_1ms_result(fmus, h):
    stop = 0.02 if h < 1e-4 else (4.0 if h < 1e-3 else int(4.0 / h) * h)   # on both grids
    ref = _plant(fmus, 1e-3, stop)
    res = _plant(fmus, h, stop)
    # compare where both have samples: the coarser grid
    grid = res if h >= 1e-3 else ref
    times = grid["time"]
    iref = np.rint(times / 1e-3).astype(int)
    ires = np.rint(times / h).astype(int)
    assert np.allclose(ref["time"][iref], times, atol=1e-9) and np.allclose(res["time"][ires], times, atol=1e-9)
    for j in ("theta", "phi", "alpha", "psi"):
        assert np.isfinite(res[j]).all()
        d = np.degrees(np.abs(res[j][ires] - ref[j][iref]).max())
        assert d <= ANY_STEP_AGREEMENT_DEG, (j, d)
    if stop > 1:
        assert np.degrees(np.ptp(res["theta"])) > 5.0       # it really moved


def _controller(fmus, stop):
    from kafsim.orchestrator.fmu_slave import _callbacks
    path = fmus["KafController"]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=__import__("fmpy").extract(str(path)),
                  modelIdentifier="KafController", instanceName="c")
    log = []
    s._cb = _callbacks(lambda c, i, st, cat, msg: log.append(msg.decode()))
    s.instantiate(callbacks=s._cb)
    s.setupExperiment(startTime=0.0, stopTime=stop)
    s.enterInitializationMode()
    for name in ("check_tracking", "check_encoder_stuck", "check_session_rom"):
        s.setInteger([vr[name]], [0])     # the inputs below are no physical leg
    s.exitInitializationMode()
    return s, vr, log


def _run(s, vr, steps):
    """Drive the controller through (t, h) steps; the outputs after each."""
    out = []
    enc = [vr[f"encoder_count_{j}"] for j in ("theta", "phi", "alpha", "psi")]
    for k, (t, h) in enumerate(steps):
        s.setInteger(enc, [min(k, 300) // 3, min(k, 300), 0, 0])
        s.doStep(t, h)
        out.append(s.getReal([vr["ref_theta"], vr["ref_phi"]]) + s.getInteger([vr["pwm_theta"], vr["pwm_phi"]]))
    return out


def test_controller_step_contract_under_accumulated_master_times(fmus):
    """OMSimulator-like: time summed step by step, 0.000999999999 s steps near t = 10 s and 20 s, and
    a tiny final step to reach the stop time; the controller ticks exactly as on an exact grid."""
    stop = 20.0
    steps, t = [], 0.0
    while stop - t > 1e-15:
        h = 0.000999999999 if (abs(t - 10.0) < 0.003 or abs(t - 20.0) < 0.003) else 1e-3
        h = min(h, stop - t)
        steps.append((t, h))
        t += h
    assert any(h < 1e-9 for _, h in steps[-2:]) or len(steps) > 20000   # a rounding step at the end
    s, vr, log = _controller(fmus, stop)
    ours = _run(s, vr, steps)
    assert s.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(stop, abs=1e-9)
    s.terminate()
    s.freeInstance()
    e, evr, _ = _controller(fmus, stop)
    exact = _run(e, evr, [(k * 1e-3, 1e-3) for k in range(20000)])
    e.freeInstance()
    # every step that ended on a tick ticked the law once: the same outputs as on the exact grid
    ticks = [o for (t, h), o in zip(steps, ours) if h > 5e-4]
    assert len(ticks) == 20000 and ticks == exact, [m for m in log[-3:]]


def test_controller_final_partial_step_holds_the_outputs(fmus):
    stop = 0.0505                                   # not on the 1 ms grid
    s, vr, log = _controller(fmus, stop)
    steps = [(k * 1e-3, 1e-3) for k in range(50)] + [(0.05, 0.0005)]
    out = _run(s, vr, steps)
    assert out[-1][:2] == out[-2][:2]               # no tick: the reference did not move ...
    assert out[-2][:2] != out[-3][:2]               # ... though it moves every tick
    assert s.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(stop, abs=1e-12)
    from fmpy.fmi1 import FMICallException
    with pytest.raises(FMICallException):           # nothing after the stop time
        s.doStep(stop, 1e-3)
    assert any("past stopTime" in m for m in log), log
    s.freeInstance()


@pytest.mark.parametrize("t,h,why", [(0.0, 0.0005, "required step is 0.001 s"),
                                     (0.0, 0.0015, "required step is 0.001 s (parameter tick_s) or an integer multiple"),
                                     (0.0, 0.0640005, "required step is 0.001 s (parameter tick_s) or an integer multiple"),
                                     (0.0005, 0.001, "currentCommunicationPoint = 0.0005 s is not allowed")])
def test_controller_refuses_steps_off_its_grid(fmus, t, h, why):
    from fmpy.fmi1 import FMICallException
    s, vr, log = _controller(fmus, 1.0)
    with pytest.raises(FMICallException):
        s.doStep(t, h)
    s.freeInstance()
    assert any(why in m for m in log), log


def test_controller_declares_a_fixed_step(fmus):
    md = read_model_description(str(fmus["KafController"]))
    assert md.coSimulation.canHandleVariableCommunicationStepSize is False
    assert md.defaultExperiment.stepSize == "0.001" or float(md.defaultExperiment.stepSize) == 1e-3


@pytest.mark.parametrize("mid", ["KafPlant", "KafController", "KafBoardIO", "KafPatient"])
def test_model_description_a_recipient_trusts(fmus, mid):
    """Units on every Real, a DefaultExperiment with stop time and step, copyright and license, and
    documentation/index.html with every variable (issue 15)."""
    import zipfile
    import xml.etree.ElementTree as ET
    with zipfile.ZipFile(fmus[mid]) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        doc = z.read("documentation/index.html").decode()
    reals = [sv for sv in root.find("ModelVariables") if sv.find("Real") is not None]
    assert reals and all(sv.find("Real").get("unit") for sv in reals), \
        [sv.get("name") for sv in reals if not sv.find("Real").get("unit")]
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    assert {sv.find("Real").get("unit") for sv in reals} <= units
    de = root.find("DefaultExperiment")
    assert float(de.get("stopTime")) > 0 and float(de.get("stepSize")) == 1e-3
    assert root.get("copyright") and root.get("license", "").startswith("MIT")
    for sv in root.find("ModelVariables"):
        assert f"<code>{sv.get('name')}</code>" in doc, sv.get("name")


# ---- issue 22, point 7: a step that is an integer multiple of the tick runs that many ticks ----

def _slave(path, mid, stop):
    """A controller FMU (KafController or an exported one: the same interface) ready to step."""
    from kafsim.orchestrator.fmu_slave import _callbacks
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=__import__("fmpy").extract(str(path)), modelIdentifier=mid,
                  instanceName="c")
    log = []
    s._cb = _callbacks(lambda c, i, st, cat, msg: log.append(msg.decode()))
    s.instantiate(callbacks=s._cb)
    s.setupExperiment(startTime=0.0, stopTime=stop)
    s.enterInitializationMode()
    for name in ("check_tracking", "check_encoder_stuck", "check_session_rom"):
        s.setInteger([vr[name]], [0])     # the inputs below are no physical leg
    s.exitInitializationMode()
    return s, vr, log


def _blocks(s, vr, n, blocks, multi):
    """Blocks of n ticks with the inputs held; one n-tick step (multi) or n single steps. All outputs
    after each block."""
    enc = [vr[f"encoder_count_{j}"] for j in ("theta", "phi", "alpha", "psi")]
    reals = [vr[f"ref_{j}"] for j in ("theta", "phi", "alpha", "psi")] + \
        [vr[f"torque_est_{j}"] for j in ("theta", "phi", "alpha")]
    ints = [vr[f"pwm_{j}"] for j in ("theta", "phi", "alpha")] + [vr["status"], vr["phase"], vr["cycle"]]
    out = []
    for b in range(blocks):
        s.setInteger(enc, [min(b * n, 300) // 3, min(b * n, 300), (b * n) % 7, 0])
        if multi:
            s.doStep(b * n * 1e-3, n * 1e-3)
        else:
            for i in range(n):
                s.doStep((b * n + i) * 1e-3, 1e-3)
        out.append(s.getReal(reals) + s.getInteger(ints))
    return out


def _check_multi_tick_is_n_single_ticks(path, mid, n, stop):
    blocks = int(stop / (n * 1e-3) + 1e-9)
    a, avr, alog = _slave(path, mid, stop)
    multi = _blocks(a, avr, n, blocks, multi=True)
    assert a.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(blocks * n * 1e-3, abs=1e-9)
    a.freeInstance()
    b, bvr, _ = _slave(path, mid, stop)
    single = _blocks(b, bvr, n, blocks, multi=False)
    b.freeInstance()
    assert multi == single, (n, alog[-3:])          # bit-identical: the same ticks
    assert len({o[0] for o in multi}) > blocks // 2     # the reference moved: the law really ran


@pytest.mark.parametrize("n", [2, 7, 64, 120, 200])
def test_controller_multi_tick_step_is_n_single_ticks_bit_for_bit(fmus, n):
    """0.064 s (fmpy's default step), 0.12 s (fmuCheck's stop/500), 0.2 s (fmpy.ssp's stop/100 for 20 s)."""
    _check_multi_tick_is_n_single_ticks(fmus["KafController"], "KafController", n, 2.4 if n < 100 else 4.0)


def test_controller_multi_tick_final_step_to_an_off_grid_stop_time(fmus):
    """A last step of 2.5 ticks to stopTime: 2 ticks, then time reaches stopTime without a tick."""
    stop = 0.0525
    a, vr, _ = _slave(fmus["KafController"], "KafController", stop)
    a.doStep(0.0, 0.05)
    a.doStep(0.05, 0.0025)
    assert a.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(stop, abs=1e-12)
    ra = a.getReal([vr["ref_theta"]])
    b, _, _ = _slave(fmus["KafController"], "KafController", stop)
    for k in range(52):
        b.doStep(k * 1e-3, 1e-3)
    assert ra == b.getReal([vr["ref_theta"]])        # 52 ticks, not 53
    b.doStep(0.052, 0.0005)
    assert ra == b.getReal([vr["ref_theta"]])
    a.freeInstance()
    b.freeInstance()


def test_fmpy_simulate_runs_the_controller_with_its_default_step(fmus, tmp_path):
    """`fmpy simulate KafController.fmu` with no options: 0.064 s steps = 64 ticks each, to 60 s."""
    import subprocess
    import sys
    out = tmp_path / "c.csv"
    from pathlib import Path
    proc = subprocess.run([str(Path(sys.executable).with_name("fmpy")), "simulate", str(fmus["KafController"]),
                           "--output-file", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    t = np.loadtxt(out, delimiter=",", skiprows=1, usecols=0)
    assert np.allclose(np.diff(t), 0.064) and t[-1] == pytest.approx(59.968)


def _fmucheck():
    import os
    import shutil
    exe = os.environ.get("KAFSIM_FMUCHECK") or shutil.which("fmuCheck.linux64")
    if not exe:
        pytest.skip("the FMU Compliance Checker (fmuCheck.linux64) is not on PATH (nor KAFSIM_FMUCHECK); it "
                    "is no Debian or PyPI package: build it from modelica-tools/FMUComplianceChecker")
    return exe


def test_fmu_compliance_checker_runs_the_controller_with_its_default_step(fmus, tmp_path):
    """`fmuCheck.linux64 KafController.fmu`: its default step is stop time / 500 = 0.12 s (120 ticks)."""
    import subprocess
    exe = _fmucheck()
    out = tmp_path / "check.csv"
    proc = subprocess.run([exe, "-o", str(out), str(fmus["KafController"])], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Simulation finished successfully" in proc.stderr and "\t0 Error(s)" in proc.stderr, proc.stderr[-3000:]
    t = np.loadtxt(out, delimiter=",", skiprows=1, usecols=0)
    # (the checker writes a row per output interval and skips one now and then: steps are multiples of 0.12 s)
    steps = np.diff(t) / 0.12
    assert len(t) > 490 and t[-1] >= 60.0 - 1e-9 and np.allclose(steps, np.rint(steps)) and np.rint(np.median(steps)) == 1


def test_fmpy_ssp_runs_the_rig_with_its_default_step(fmus):
    """`simulate_ssp(KafRig.ssp, stop_time=20)` with no step size: fmpy.ssp takes stop/100 = 0.2 s, i.e. the
    controller runs 200 ticks per step with the plant's encoders held (and the plant 0.2 s with the duty held)."""
    from fmpy.ssp.simulation import simulate_ssp
    res = simulate_ssp(str(fmus["KafRig"]), stop_time=20.0)
    assert np.allclose(np.diff(res["time"]), 0.2) and res["time"][-1] >= 20.0 - 0.2 - 1e-9, res["time"][-3:]
    assert np.isfinite(res["plant.encoder_shaft_theta"]).all()
