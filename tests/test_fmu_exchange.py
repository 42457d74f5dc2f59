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
                                     (0.0, 0.002, "required step is 0.001 s"),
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
