"""Issue 15: KafRig.ssp runs in every master available here, with that master's own start-up.

fmpy.ssp (starts every connection at 0 and ignores parameter bindings), libcosimpy (libcosim) and
ecospy run the closed loop for 20 s without a safety trip and agree; the SSD validates against the
SSP 1.0 schema and carries the units and the OMSimulator annotation (docs/fmus.md, "SSP").
KafRig3.ssp (the FMI 3.0 FMUs, issue 27) passes the same schema checks; ecospy runs it equal to KafRig.ssp
bit for bit, fmpy.ssp and libcosim refuse it with the answers docs/fmus.md quotes.
"""

from __future__ import annotations

import zipfile
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from kafsim.fmus.rig import DEFAULT_OUT, OMS_NAMESPACE, build_all

pytestmark = [pytest.mark.integration, pytest.mark.slow]
STOP_S = 20.0
EVERY = 10                        # ticks between compared samples
N = int(STOP_S * 1000)
J = ("theta", "phi", "alpha")
#: docs/fmus.md: the masters' plant angles agree within this over the session (about two theta
#: encoder counts; they differ by their start-up and the quantisation limit cycles that follow)
AGREE_MAX_DEG, AGREE_RMS_DEG = 1.0, 0.25
TRIPPED = 1 << 3


@pytest.fixture(scope="module")
def ssp():
    return build_all(DEFAULT_OUT)["KafRig"]


@pytest.fixture(scope="module")
def ssp3():
    from kafsim.fmus.fmi3.builder import build_all3, default_out
    return build_all3(default_out())["KafRig3"]


@pytest.fixture(params=[2, 3], ids=["KafRig", "KafRig3"])
def rig_ssp(request, ssp, ssp3):
    """KafRig.ssp (FMI 2.0 FMUs) and KafRig3.ssp (FMI 3.0 FMUs): the same SSD writer, the same checks."""
    return ssp if request.param == 2 else ssp3


@pytest.fixture(scope="module")
def libcosim(ssp):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=1_000_000)
    last = CosimObserver.create_last_value()
    ex.add_observer(observer=last)
    idx = {i.name.decode(): i.index for i in ex.slave_infos()}
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx["plant"])}
    crefs = {v.name.decode(): v.reference for v in ex.slave_variables(idx["controller"])}
    rows = []
    for k in range(EVERY, N + 1, EVERY):
        assert ex.simulate_until(target_time=k * 1_000_000)
        rows.append(last.last_real_values(idx["plant"], [refs[j] for j in J]))
    status = last.last_integer_values(idx["controller"], [crefs["status"]])[0]
    return np.array(rows), status


def _agree(a, b, what):
    d = np.degrees(np.abs(a - b))
    assert d.max() <= AGREE_MAX_DEG and np.sqrt((d ** 2).mean(axis=0)).max() <= AGREE_RMS_DEG, (what, d.max(axis=0))


def test_libcosim_runs_20_s_without_a_trip(libcosim):
    rows, status = libcosim
    assert status & 1 and not status & TRIPPED, status
    assert np.degrees(np.ptp(rows[:, 0])) > 60.0          # the CPM session really ran (theta 0 .. 80 deg)


def test_fmpy_ssp_runs_20_s_without_a_trip_and_agrees(ssp, libcosim, monkeypatch):
    import fmpy.ssp.simulation as fs
    status = {}
    free = fs.free_fmu

    def spy(component):          # the controller's status is no connector: read it before fmpy frees it
        if component.name == "controller":
            status["controller"] = fs.get_value(component, "status")
        return free(component)
    monkeypatch.setattr(fs, "free_fmu", spy)
    res = fs.simulate_ssp(str(ssp), stop_time=STOP_S, step_size=1e-3)
    assert status["controller"] & 1 and not status["controller"] & TRIPPED, status
    # fmpy's row k holds the values after the step at t_k, i.e. the plant at t_(k+1)
    rows = np.array([[res[f"plant.encoder_shaft_{j}"][k - 1] for j in J] for k in range(EVERY, N + 1, EVERY)])
    rows[:, 1] /= 7.5                                        # the phi encoder sits on the motor shaft
    _agree(rows, libcosim[0], "fmpy.ssp vs libcosim")


def test_ecospy_runs_20_s_without_a_trip_and_agrees(ssp, libcosim):
    try:
        from ecospy import EcosSimulation
    except (ImportError, OSError) as exc:   # its engine needs libtbb12 (Debian), installed by `make test`
        pytest.skip(f"ecospy cannot load: {exc}")
    sim = EcosSimulation(step_size=1e-3, ssp_path=str(ssp))
    sim.init()
    rows = []
    for _ in range(EVERY, N + 1, EVERY):
        sim.step(EVERY)
        rows.append([sim.get_real(f"plant::{j}") for j in J])
    status = sim.get_integer("controller::status")
    sim.terminate()
    assert status & 1 and not status & TRIPPED, status
    _agree(np.array(rows), libcosim[0], "ecospy vs libcosim")


def test_ssd_is_standard_conforming_with_units_and_the_omsimulator_annotation(rig_ssp):
    ssp = rig_ssp
    from fmpy.ssp.ssd import read_ssd
    read_ssd(str(ssp), validate=True)                        # the SSP 1.0 XML schema
    root = ET.fromstring(zipfile.ZipFile(ssp).read("SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon", "oms": OMS_NAMESPACE}
    units = {u.get("name") for u in root.iterfind("ssd:Units/ssc:Unit", ns)}
    used = {r.get("unit") for r in root.iter(f"{{{ns['ssc']}}}Real") if r.get("unit")}
    assert used and used <= units, used - units
    master = root.find("ssd:System/ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/oms:Annotations/"
                       "oms:SimulationInformation/oms:FixedStepMaster", ns)
    assert master is not None and float(master.get("stepSize")) == 1e-3
    assert root.get("license", "").startswith("MIT") and root.get("copyright")


_LIBCOSIM_DEFAULT = """
import sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
log_output_level(CosimLogLevel.ERROR)
ex = CosimExecution.from_ssp_file(sys.argv[1])      # no step size: the SSD's osp:FixedStepAlgorithm
ex.step()
first = ex.status().current_time
assert ex.simulate_until(target_time=2_000_000_000)
print("first_step_ns", first, "t_ns", ex.status().current_time)
"""


def test_libcosim_runs_the_ssp_with_no_step_size(ssp):
    """libcosimpy's CosimExecution.from_ssp_file(path) with no step size takes the base step from the SSD's
    osp:FixedStepAlgorithm annotation (it ended the process with a segmentation fault without one)."""
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-c", _LIBCOSIM_DEFAULT, str(ssp)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    assert "first_step_ns 1000000 t_ns 2000000000" in proc.stdout, proc.stdout


def test_default_experiment_carries_the_osp_and_omsimulator_annotations(rig_ssp):
    ssp = rig_ssp
    from kafsim.fmus.rig import OSP_NAMESPACE
    from fmpy.ssp.ssd import read_ssd
    read_ssd(str(ssp), validate=True)                        # still the SSP 1.0 XML schema
    root = ET.fromstring(zipfile.ZipFile(ssp).read("SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon", "oms": OMS_NAMESPACE, "osp": OSP_NAMESPACE}
    de = root.find("ssd:DefaultExperiment", ns)
    algo = de.find("ssd:Annotations/ssc:Annotation[@type='com.opensimulationplatform']/osp:Algorithm/"
                   "osp:FixedStepAlgorithm", ns)
    assert algo is not None and float(algo.get("baseStepSize")) == 1e-3
    info = de.find("ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/oms:Annotations/"
                   "oms:SimulationInformation", ns)
    assert info is not None
    # libcosim matches the element names with their prefix (boost property tree): it must be "osp:"
    assert b"<osp:FixedStepAlgorithm " in zipfile.ZipFile(ssp).read("SystemStructure.ssd")



def _agreement():
    import sys
    from pathlib import Path
    bench = str(Path(__file__).resolve().parents[1] / "benchmarks")
    if bench not in sys.path:
        sys.path.insert(0, bench)
    import ssp_agreement
    return ssp_agreement


def test_fmpy_loop_with_libcosims_time_arithmetic_is_bit_identical_to_libcosim(ssp):
    """docs/fmus.md, "Why a plain Jacobi loop parts from libcosim after 8 s": libcosim hands the FMUs
    t_k = k 1e6 ns / 1e9 and h_k = t_(k+1) - t_k; a fmpy Jacobi loop doing the same is bit-identical to
    libcosim, one with t_k = k h, h = 1e-3 agrees below 1e-12 rad for 8 s, then drifts apart."""
    from kafsim.fmus.rig import DEFAULT_OUT, build_all
    sa = _agreement()
    fmus = build_all(DEFAULT_OUT)
    stop = 10.0
    lc = sa.libcosim_rows(ssp, stop_s=stop)
    same = sa.jacobi_rows(fmus, libcosim_time=True, stop_s=stop)
    assert np.array_equal(same, lc)                                   # bit for bit, every step
    plain = sa.jacobi_rows(fmus, libcosim_time=False, stop_s=stop)
    d = np.abs(plain - lc).max(axis=1)
    apart = np.nonzero(d >= 1e-12)[0]
    assert len(apart) and apart[0] >= 7000, apart[:3]               # the first 7 s at least: the same loop
    assert d.max() > 1e-9                                             # then it parts: the time arithmetic
    # the steps really differ: h_k = t_(k+1) - t_k is 1e-3 give or take a unit of rounding of t_k
    h = np.array([((k + 1) * 1_000_000) / 1e9 - (k * 1_000_000) / 1e9 for k in range(int(stop * 1000))])
    assert (h != 1e-3).any() and np.abs(h - 1e-3).max() <= np.spacing(stop)


def test_ecospy_runs_kafrig3_equal_to_kafrig_bit_for_bit(ssp, ssp3):
    """docs/fmus.md, "KafRig3.ssp": ecospy (Vico's ecos, FMI 3.0 through fmi4c) runs the FMI 3.0 rig; every
    plant angle, the phi duty and the controller's PWM and status equal the FMI 2.0 rig's at every tick, 3 s."""
    try:
        from ecospy import EcosSimulation
    except (ImportError, OSError) as exc:   # its engine needs libtbb12 (Debian), installed by `make test`
        pytest.skip(f"ecospy cannot load: {exc}")
    reals = [f"plant::{j}" for j in ("theta", "phi", "alpha", "psi")] + ["board::duty_phi"]
    ints = ["controller::pwm_theta", "controller::pwm_phi", "controller::status"]
    out = []
    for path in (ssp, ssp3):
        sim = EcosSimulation(step_size=1e-3, ssp_path=str(path))
        sim.init()
        rows = []
        for _ in range(3000):
            sim.step(1)
            rows.append([sim.get_real(n) for n in reals] + [float(sim.get_integer(n)) for n in ints])
        sim.terminate()
        out.append(np.array(rows))
    a, b = out
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64))
    assert np.degrees(np.ptp(b[:, 1])) > 5.0 and int(b[-1, -1]) & 1 and not int(b[-1, -1]) & TRIPPED


_LIBCOSIM_REFUSES = """
import sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy._internal import get_last_error_message
log_output_level(CosimLogLevel.ERROR)
try:
    CosimExecution.from_ssp_file(sys.argv[1], step_size=1_000_000)
    print("made an execution")
except AssertionError:
    print("refused:", get_last_error_message())
"""


def test_fmpy_ssp_and_libcosim_cannot_run_kafrig3(ssp3):
    """docs/fmus.md, "KafRig3.ssp": what the two masters answered (fmpy 0.3.32, libcosimpy 0.0.6); when one
    of them starts running FMI 3.0 FMUs this fails, and the docs' table of masters is out of date."""
    import subprocess
    import sys
    import fmpy.ssp.simulation as fs
    with pytest.raises(Exception, match=r"Cannot find shared library .*binaries/linux64/Kaf\w+\.so"):
        fs.simulate_ssp(str(ssp3), stop_time=0.01, step_size=1e-3)    # it makes FMI 2.0 slaves of every FMU
    proc = subprocess.run([sys.executable, "-c", _LIBCOSIM_REFUSES, str(ssp3)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "refused: Unsupported feature: Unsupported FMI version for FMU" in proc.stdout, proc.stdout
