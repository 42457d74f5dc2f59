"""Issue 15: a controller prototyped in Python (pythonfmu) runs in the controller's place.

``kafsim export-controller examples/python_pi_controller.py`` gives an FMU with exactly KafController's
variables that passes ``fmpy validate``; ``kafsim run --controller-fmu`` runs it, and the Python port
of the PI law reproduces the C controller's paper-sim session.
"""

from __future__ import annotations

import zipfile
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from tests.cli_helpers import REPO, assert_clean_input_error, kafsim

pytest.importorskip("pythonfmu", reason="pythonfmu is the optional extra kafsim[python-controller]")
pytestmark = [pytest.mark.integration, pytest.mark.slow]
EXAMPLE = REPO / "examples" / "python_pi_controller.py"
J3 = ("theta", "phi", "alpha")


@pytest.fixture(scope="module")
def py_fmu(tmp_path_factory):
    out = tmp_path_factory.mktemp("pyfmu")
    proc = kafsim("export-controller", EXAMPLE, "--out", out)
    assert proc.returncode == 0, proc.stderr
    path = out / "PiController.fmu"
    assert str(path) in proc.stdout
    return path


def _variables(path):
    root = ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))
    out = {}
    for sv in root.find("ModelVariables"):
        t = sv[0]
        out[sv.get("name")] = (t.tag, sv.get("causality"), sv.get("variability"), sv.get("valueReference"),
                               t.get("unit"), t.get("start"), t.get("min"), t.get("max"))
    return root, out


def test_exported_fmu_has_exactly_kafcontrollers_interface_and_validates(py_fmu):
    from fmpy.validation import validate_fmu
    from kafsim.fmus.rig import DEFAULT_OUT, build_all
    assert validate_fmu(str(py_fmu)) == []
    root, ours = _variables(py_fmu)
    _, theirs = _variables(build_all(DEFAULT_OUT)["KafController"])
    assert ours.keys() == theirs.keys()
    for name, (typ, caus, var, vr, unit, start, lo, hi) in theirs.items():
        o = ours[name]
        assert o[:5] == (typ, caus, var, vr, unit), name
        for a, b in zip(o[5:], (start, lo, hi)):
            assert (a is None) == (b is None) and (a is None or float(a) == float(b)), name
    cs = root.find("CoSimulation")
    assert cs.get("canHandleVariableCommunicationStepSize") == "false"
    assert root.get("license", "").startswith("MIT")


def test_python_pi_controller_reproduces_the_c_controllers_session(py_fmu):
    from kafsim.orchestrator.scenario import load_scenario
    from kafsim.orchestrator.session import summarise
    from kafsim.sessions import run_session
    sc = load_scenario("paper-sim")
    c_res = run_session(sc)
    py_res = run_session(sc, controller_fmu=py_fmu)
    assert py_res.error is None and not py_res.tripped and py_res.stop_reason == c_res.stop_reason
    c_sum, py_sum = summarise(c_res), summarise(py_res)
    for j in J3:
        assert abs(py_sum["rms_deg"][j] - c_sum["rms_deg"][j]) <= 1e-6, j
    # stronger: the port does the C code's operations in its order on IEEE doubles -> bit for bit
    assert py_res.steps == c_res.steps
    cols = [f"ref_{j}" for j in J3] + list(J3) + [f"duty_{j}" for j in J3]
    assert np.array_equal(py_res.log.columns(cols), c_res.log.columns(cols))


_RUN_EXPORTED = """
import json, sys
from kafsim.fmus.controller.fmu import INPUTS, OUTPUTS
from kafsim.orchestrator.fmu_slave import FmuSlave
from kafsim.orchestrator.slave import SlaveError
path, t0, n, dt = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), 1_000_000
s = FmuSlave("controller", path)
s.setup(t0, {})
s.bind([v for v, _ in INPUTS], [v for v, _ in OUTPUTS])
got = []
try:
    for k in range(n):
        s.set_inputs([k // 50, 0, -(k // 80), 0, 2069 + k % 3, 2069, 2068])
        s.step(t0 + k * dt, dt)
        got.append(s.get_outputs())
except SlaveError as exc:
    got.append(str(exc))
print(json.dumps(got))
"""


def _run_exported(path, t0_ns: int, n: int) -> list:
    """Step the exported FMU as kafsim's master does (FmuSlave, integer ns) from start time t0_ns,
    n ticks on its grid t0 + k*tick, in a fresh interpreter (pythonfmu's FMU cannot be instantiated
    again in a process where an instance was freed: it crashes). Returns each tick's outputs; a
    failed step ends the list with its SlaveError text."""
    import json
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-c", _RUN_EXPORTED, str(path), str(t0_ns), str(n)],
                          capture_output=True, text=True, cwd=REPO, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1])


# issue 21, row "exported Python controller": the tick grid counts from the experiment's start time;
# a grid from 0 made the first doStep fail from startTime = 1 s.
@pytest.fixture(scope="module")
def from_zero(py_fmu):
    return _run_exported(py_fmu, 0, 400)


@pytest.mark.parametrize("t0_ns", [1_000_000_000, 500_000_000, 1_234_567_000_000])
def test_an_exported_controller_started_later_steps_on_its_grid_like_one_started_at_zero(
        py_fmu, from_zero, t0_ns):
    """startTime = t0: every doStep on t0 + k*tick_s is accepted, and the controller's outputs
    equal those of a start at 0 tick for tick (the law only counts ticks), through the start-up
    calibration into the approach."""
    from kafsim.fmus.controller.fmu import OUTPUTS
    got = _run_exported(py_fmu, t0_ns, len(from_zero))
    assert not isinstance(got[-1], str), got[-1]
    assert got == from_zero
    pwm = [v for v, _ in OUTPUTS].index("pwm_theta")
    assert len(from_zero) == 400 and any(r[pwm] for r in from_zero)   # the loop drove the motors


def test_run_with_a_controller_fmu_of_another_interface_is_a_clean_input_error(tmp_path):
    from kafsim.fmus.rig import DEFAULT_OUT, build_all
    plant = build_all(DEFAULT_OUT)["KafPlant"]
    proc = kafsim("run", "--duration", "0.1", "--no-record", "--controller-fmu", plant)
    assert_clean_input_error(proc, "--controller-fmu", "adc_code_theta")
    proc = kafsim("run", "--duration", "0.1", "--no-record", "--controller-fmu", tmp_path / "missing.fmu")
    assert_clean_input_error(proc, "--controller-fmu", "an existing .fmu file")


def test_export_names_the_class_it_needs(tmp_path):
    src = tmp_path / "two.py"
    src.write_text("class A:\n    def step(self, e, a):\n        pass\n\nclass B:\n    def step(self, e, a):\n        pass\n")
    proc = kafsim("export-controller", src, "--out", tmp_path / "o")
    assert_clean_input_error(proc, "--class", "A, B")
    proc = kafsim("export-controller", src, "--class", "C", "--out", tmp_path / "o")
    assert_clean_input_error(proc, "--class", "C")


def test_controller_fmu_with_another_controller_names_where_that_controller_came_from():
    """``--controller-fmu`` replaces the controller FMU only: with a board in the loop it is refused,
    and the message says which controller the session has and whether the scenario or the command
    line chose it (issue 20: "(the default)" was wrong for a preset whose controller is a board)."""
    from kafsim.fmus.rig import build_all
    ctrl = build_all()["KafController"]
    proc = kafsim("run", "--duration", "0.1", "--no-record", "--controller", "emulator", "--controller-fmu", ctrl)
    assert_clean_input_error(proc, "--controller-fmu", "used with the controller fmu",
                             "this session's controller is emulator (--controller)")
    proc = kafsim("run", "board-emulator", "--duration", "0.1", "--no-record", "--controller-fmu", ctrl)
    assert_clean_input_error(proc, "--controller-fmu", "this session's controller is emulator "
                                                       "([scenario] controller of board-emulator)")
