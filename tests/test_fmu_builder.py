"""Tests of the FMI 2.0 source-FMU framework (fmus/fmu_builder.py + fmus/fmi2/kaf_fmi2_slave.c).

The example model ``KafOscillator`` (fmus/fmi2/example) is built once into a temporary
directory and exercised through three independent hosts: fmpy, libcosimpy (libcosim) and a
tiny C program that dlopens the binary with no Python in the process.
"""

from __future__ import annotations

import dataclasses
import math
import re
import shutil
import subprocess
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from kafsim.fmus.fmi2.example.spec import EXAMPLE_DIR, STEP, example_spec
from kafsim.fmus.fmu_builder import (FmuBuildWarning, FmuSpec, FmuSpecError, Variable, build_fmu, guid,
                              model_description_xml, unit_definition, value_references)

fmpy = pytest.importorskip("fmpy")
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE,  # noqa: E402
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2LastSuccessfulTime)

VR = {name: vr for name, (_, vr) in value_references(example_spec()).items()}
J0, D0, K0, X00 = 0.01, 0.05, 4.0, 0.1  # start values of the example table


def reference(n_steps, tau, J=J0, d=D0, k=K0, x0=X00, h=STEP):
    """Direct numpy/Python reference of oscillator.c: x[i], v[i] at t = i*h, i = 0..n."""
    x, v = np.empty(n_steps + 1), np.empty(n_steps + 1)
    x[0], v[0] = x0, 0.0
    for i in range(n_steps):
        a = (tau[i] - d * v[i] - k * x[i]) / J
        v[i + 1] = v[i] + h * a
        x[i + 1] = x[i] + h * v[i + 1]
    return x, v


# --------------------------------------------------------------------------- pure Python


@pytest.mark.parametrize("unit, exps", [
    ("rad", {"rad": 1}), ("rad/s", {"s": -1, "rad": 1}), ("rad/s2", {"s": -2, "rad": 1}),
    ("N.m", {"kg": 1, "m": 2, "s": -2}), ("A", {"A": 1}),
    ("V", {"kg": 1, "m": 2, "s": -3, "A": -1}), ("s", {"s": 1}), ("Hz", {"s": -1}),
    ("kg", {"kg": 1}), ("m", {"m": 1}), ("1", {}),
    ("V/rad", {"kg": 1, "m": 2, "s": -3, "A": -1, "rad": -1}),
    ("V/(rad.s)", {"kg": 1, "m": 2, "s": -4, "A": -1, "rad": -1}),
    ("V.s/rad", {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1}),
    ("N.m/A", {"kg": 1, "m": 2, "s": -2, "A": -1}),
    ("ohm", {"kg": 1, "m": 2, "s": -3, "A": -2}), ("H", {"kg": 1, "m": 2, "s": -2, "A": -2}),
    ("kg.m2", {"kg": 1, "m": 2}),
])
def test_unit_base_exponents(unit, exps):
    assert unit_definition(unit) == (exps, 1.0)


@pytest.mark.parametrize("unit", ["furlong", "N..m", "rad/", "(rad", "mm", ""])
def test_unknown_or_malformed_unit_is_rejected(unit):
    with pytest.raises(FmuSpecError, match="unit"):
        unit_definition(unit)


def test_variable_derives_fmi_legal_initial_and_field():
    p = Variable("k", "Real", "parameter", "tunable", description="d", start=1.0)
    assert (p.initial, p.field) == ("exact", "k")
    assert Variable("u", "Real", "input", "continuous", description="d", start=0).initial is None
    assert Variable("y", "Real", "output", "continuous", description="d").initial == "calculated"
    y = Variable("y", "Real", "output", "discrete", description="d", start=1.0)
    assert y.initial == "exact"
    assert Variable("a.b", "Integer", "local", "fixed", description="d", start=2,
                    field="a_b").initial == "approx"


@pytest.mark.parametrize("kwargs, match", [
    (dict(type="Integer", variability="continuous"), "never continuous"),
    (dict(type="Boolean", causality="output", variability="continuous"), "never continuous"),
    (dict(causality="input", variability="continuous", start=None), "start"),
    (dict(causality="parameter", variability="fixed", start=None), "start"),
    (dict(description=" "), "description"),
    (dict(type="Integer", variability="discrete", unit="rad", start=1), "unit"),
    (dict(unit="furlong"), "unit"),
    (dict(min=0.0, max=1.0, start=2.0), "start"),
    (dict(min=2.0, max=1.0, start=1.5), "min"),
    (dict(causality="parameter", variability="continuous"), "variability"),
    (dict(start=float("nan")), "finite"),
    (dict(name="not an identifier"), "field"),
    (dict(depends_on=("u",)), "depends_on"),
    (dict(causality="output", start=None, initial="exact"), "start"),
])
def test_variable_rules(kwargs, match):
    base = dict(name="u", type="Real", causality="input", variability="continuous",
                description="an input", start=0.0)
    base.update(kwargs)
    with pytest.raises(FmuSpecError, match=match):
        Variable(**base)


def test_spec_rejects_duplicates_and_bad_dependencies():
    spec = example_spec()
    with pytest.raises(FmuSpecError, match="unique"):
        dataclasses.replace(spec, variables=spec.variables + [spec.variables[0]])
    clash = Variable("J2", "Real", "parameter", "fixed", start=1.0, field="J", description="x")
    with pytest.raises(FmuSpecError, match="field"):
        dataclasses.replace(spec, variables=spec.variables + [clash])
    bad = Variable("y", "Real", "output", "continuous", depends_on=("x",), description="x")
    with pytest.raises(FmuSpecError, match="depends_on"):
        dataclasses.replace(spec, variables=spec.variables + [bad])
    with pytest.raises(FmuSpecError, match="fixed_step"):
        dataclasses.replace(spec, fixed_step=-1.0)


def test_value_references_are_per_type_in_table_order():
    refs = value_references(example_spec())
    assert refs["J"] == ("Real", 0) and refs["tau"] == ("Real", 4) and refs["v"] == ("Real", 6)
    assert refs["hold"] == ("Boolean", 0) and refs["steps"] == ("Integer", 0)


def _xml(spec):
    return ET.fromstring(model_description_xml(spec).encode())


def test_model_description_has_units_descriptions_structure():
    spec = example_spec()
    root = _xml(spec)
    units = {u.get("name"): u.find("BaseUnit").attrib for u in root.iter("Unit")}
    assert units["N.m"] == {"kg": "1", "m": "2", "s": "-2"}
    assert units["rad/s"] == {"s": "-1", "rad": "1"}
    svs = root.find("ModelVariables").findall("ScalarVariable")
    assert [sv.get("name") for sv in svs] == [v.name for v in spec.variables]
    for sv, v in zip(svs, spec.variables):
        assert sv.get("description") == v.description
        if v.unit:
            assert sv.find("Real").get("unit") == v.unit and v.unit in units
    k = svs[2].find("Real").attrib
    assert (k["start"], k["min"], k["max"]) == ("4.0", "0.0", "10000.0")
    outputs = root.find("ModelStructure/Outputs").findall("Unknown")
    assert [(u.get("index"), u.get("dependencies")) for u in outputs] == [
        ("7", ""), ("8", ""), ("9", "")]
    initial = root.find("ModelStructure/InitialUnknowns").findall("Unknown")
    assert [u.get("index") for u in initial] == ["7", "8", "9"]
    assert initial[0].get("dependencies") == "1 2 3 4"  # the parameters
    cs = root.find("CoSimulation").attrib
    assert cs["canHandleVariableCommunicationStepSize"] == "false"
    assert cs["canGetAndSetFMUstate"] == cs["canSerializeFMUstate"] == "true"
    assert cs["needsExecutionTool"] == "false"
    assert cs["canNotUseMemoryManagementFunctions"] == "true"
    assert cs["providesDirectionalDerivative"] == "false"
    assert root.find("DefaultExperiment").get("stepSize") == "0.001"


def test_declared_output_dependencies_reach_the_xml():
    spec = example_spec()
    extra = Variable("a", "Real", "output", "continuous", unit="rad/s2", depends_on=("tau",),
                     description="acceleration (declared to depend on tau)")
    root = _xml(dataclasses.replace(spec, variables=spec.variables + [extra]))
    outputs = {u.get("index"): u.get("dependencies")
               for u in root.find("ModelStructure/Outputs").findall("Unknown")}
    assert outputs["10"] == "5"  # tau is variable 5
    initial = {u.get("index"): u.get("dependencies")
               for u in root.find("ModelStructure/InitialUnknowns").findall("Unknown")}
    assert initial["10"] == "1 2 3 4 5"


def test_guid_depends_on_spec_and_sources(tmp_path):
    spec = example_spec()
    assert guid(spec) == guid(example_spec())
    assert guid(spec) != guid(dataclasses.replace(spec, version="9"))
    src = tmp_path / "oscillator.c"
    src.write_text(Path(EXAMPLE_DIR / "oscillator.c").read_text() + "\n/* changed */\n")
    assert guid(spec) != guid(dataclasses.replace(spec, c_sources=[src]))


# --------------------------------------------------------------------------- built FMU

@pytest.fixture(scope="module")
def fmu_path(tmp_path_factory):
    with warnings.catch_warnings():
        warnings.simplefilter("error", FmuBuildWarning)  # the C code compiles without warnings
        return build_fmu(example_spec(), tmp_path_factory.mktemp("fmu"))


@pytest.fixture(scope="module")
def unzipped(fmu_path, tmp_path_factory):
    d = tmp_path_factory.mktemp("unzipped")
    with zipfile.ZipFile(fmu_path) as zf:
        zf.extractall(d)
    return d


class Slave:
    """An fmpy FMU2Slave with a logger that records every message."""

    def __init__(self, unzipped, name="osc"):
        self.messages: list[str] = []
        self._cb = fmi2CallbackFunctions()
        self._cb.logger = fmi2CallbackLoggerTYPE(
            lambda env, inst, status, cat, msg: self.messages.append(msg.decode()))
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(lambda n, s: None)
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(lambda p: None)
        # no fmpy.logging.addLoggerProxy: it keeps one process-wide logger pointer, which later
        # fmpy default callbacks would call after this one is freed (segfault); the slave's
        # messages are preformatted anyway
        md = fmpy.read_model_description(str(unzipped))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped),
                             modelIdentifier="KafOscillator", instanceName=name)
        self.fmu.instantiate(callbacks=self._cb)

    def init(self, **start):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in start.items():
            self.fmu.setReal([VR[name]], [value])
        self.fmu.exitInitializationMode()
        self.t = 0.0
        self.k = 0
        return self

    def step(self, n=1, tau=None):
        for _ in range(n):
            if tau is not None:
                self.fmu.setReal([VR["tau"]], [tau])
            self.fmu.doStep(self.k * STEP, STEP)
            self.k += 1
        return self.out()

    def out(self):
        x, v = self.fmu.getReal([VR["x"], VR["v"]])
        return x, v, self.fmu.getInteger([VR["steps"]])[0]

    def fails(self, call, *args, match):
        with pytest.raises(FMICallException):
            call(*args)
        assert any(re.search(match, m) for m in self.messages), self.messages

    def close(self):
        self.fmu.freeInstance()


@pytest.fixture
def slave(unzipped):
    s = Slave(unzipped)
    yield s
    s.close()


@pytest.mark.integration
def test_fmu_validates_and_ships_its_sources(fmu_path):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmu_path)) == []
    with zipfile.ZipFile(fmu_path) as zf:
        names = set(zf.namelist())
        root = ET.fromstring(zf.read("modelDescription.xml"))
    listed = [f.get("name") for f in root.iter("File")]
    assert listed == ["kaf_fmi2_slave.c", "oscillator.c"]
    for name in listed + ["kaf_fmi2_slave.h", "KafOscillator_vars.h", "kaf_model.h",
                          "oscillator_internal.h", "fmi2Functions.h", "fmi2FunctionTypes.h",
                          "fmi2TypesPlatform.h"]:
        assert f"sources/{name}" in names
    assert "binaries/linux64/KafOscillator.so" in names


@pytest.mark.integration
def test_shipped_sources_compile_on_their_own(unzipped, tmp_path):
    """An importer compiles sources/*.c with nothing but a C compiler and -lm."""
    src = unzipped / "sources"
    out = tmp_path / "rebuilt.so"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-shared",
                    "-fPIC", "-o", str(out), *map(str, sorted(src.glob("*.c"))), "-lm"],
                   check=True, capture_output=True, cwd=src)


@pytest.mark.integration
def test_binary_needs_only_libc_and_libm(unzipped):
    so = unzipped / "binaries/linux64/KafOscillator.so"
    dyn = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True)
    needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[(.+?)\]", dyn.stdout))
    assert needed == {"libc.so.6", "libm.so.6"}
    syms = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True,
                          text=True, check=True).stdout.split()
    exported = {s for s in syms if not re.fullmatch(r"[0-9a-f]+|[A-Za-z]", s)}
    assert exported and all(s.startswith("fmi2") for s in exported), exported
    assert "model_do_step" not in exported  # two FMUs in one process never share model code


@pytest.mark.integration
def test_simulate_fmu_matches_numpy_reference(fmu_path):
    n = 500
    t = np.arange(n + 1) * STEP
    tau = 0.5 * np.sin(2 * np.pi * 2.0 * t)
    signal = np.array(list(zip(t, tau)), dtype=[("time", float), ("tau", float)])
    res = fmpy.simulate_fmu(str(fmu_path), stop_time=n * STEP, output_interval=STEP,
                            input=signal, output=["x", "v", "steps"])
    x, v = reference(n, tau)
    assert len(res) == n + 1
    np.testing.assert_allclose(res["time"], t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["x"], x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res["v"], v, rtol=1e-9, atol=1e-12)
    assert list(res["steps"]) == list(range(n + 1))
    assert np.ptp(res["x"]) > 0.05  # it really moved


@pytest.mark.integration
def test_fmu_state_get_set_and_serialize(unzipped, slave):
    s = slave.init()
    s.step(100, tau=0.3)
    state = s.fmu.getFMUstate()
    k_saved = s.k
    first = [s.step(tau=-0.2) for _ in range(50)]
    s.fmu.setFMUstate(state)
    s.k = k_saved
    again = [s.step(tau=-0.2) for _ in range(50)]
    assert again == first  # bit-identical, including the step counter from ModelInternal
    blob = s.fmu.serializeFMUstate(state)
    s.fmu.freeFMUstate(state)
    other = Slave(unzipped, name="other")  # a fresh instance resumes from the bytes
    try:
        other.init()
        restored = other.fmu.deSerializeFMUstate(blob)
        other.fmu.setFMUstate(restored)
        other.k = k_saved
        assert [other.step(tau=-0.2) for _ in range(50)] == first
        other.fmu.freeFMUstate(restored)
        other.fails(other.fmu.deSerializeFMUstate, blob[:-1], match="a state of this FMU has")
    finally:
        other.close()


@pytest.mark.integration
def test_instances_are_independent(unzipped, slave):
    other = Slave(unzipped, name="b")
    try:
        slave.init()
        other.init(x0=-0.5)
        slave.step(20, tau=1.0)
        assert other.out() == (-0.5, 0.0, 0)
        x, v = reference(20, np.full(20, 1.0))
        assert slave.out() == (pytest.approx(x[-1], rel=1e-12), pytest.approx(v[-1], rel=1e-12), 20)
    finally:
        other.close()


@pytest.mark.integration
def test_wrong_step_size_names_the_required_step(fmu_path):
    messages = []
    with pytest.raises(FMICallException, match="fmi2DoStep"):
        fmpy.simulate_fmu(str(fmu_path), stop_time=0.01, output_interval=0.0015,
                          logger=lambda env, inst, status, cat, msg: messages.append(msg.decode()))
    assert any("communicationStepSize = 0.0015 s is not allowed" in m
               and "required step is 0.001 s (the FMU's fixed step) or an integer multiple of it" in m
               for m in messages), messages


@pytest.mark.integration
def test_a_step_of_n_fixed_steps_runs_n_model_steps(fmu_path):
    """issue 22: a communication step that is an integer multiple of the fixed step runs that many steps."""
    res = fmpy.simulate_fmu(str(fmu_path), stop_time=0.02, output_interval=0.004, output=["steps"])
    assert list(res["steps"]) == [4 * k for k in range(6)]


@pytest.mark.integration
def test_rejected_calls_name_variable_value_and_rule(unzipped):
    cases = [
        (lambda s: s.fmu.setReal([VR["k"]], [2e4]), r"k = 20000 N\.m/rad is not allowed: "
                                                     r"must be in \[0, 10000\] N\.m/rad"),
        (lambda s: s.fmu.setReal([VR["tau"]], [float("nan")]), r"tau = NaN is not allowed"),
        (lambda s: s.fmu.setReal([VR["x"]], [1.0]), r"x \(vr 5\) is an output"),
        (lambda s: s.fmu.setReal([99], [1.0]), r"invalid value reference 99.*7 Real"),
        (lambda s: s.fmu.getInteger([3]), r"invalid value reference 3.*1 Integer"),
        (lambda s: s.fmu.doStep(0.0, STEP), r"fmi2DoStep: not allowed in state "
                                            r"initializationMode"),
    ]
    for call, match in cases:
        s = Slave(unzipped)
        try:
            s.fmu.setupExperiment(startTime=0.0)
            s.fmu.enterInitializationMode()
            s.fails(call, s, match=match)
        finally:
            s.close()


@pytest.mark.integration
def test_step_rules_after_initialization(slave):
    s = slave.init()
    s.fails(s.fmu.setReal, [VR["J"]], [0.02], match=r"J = 0\.02 is not allowed: J is a fixed "
                                                     r"parameter")
    s.fmu.reset()
    s.init()
    s.step(3)
    assert s.fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(3 * STEP, abs=1e-15)
    s.fails(s.fmu.doStep, 5 * STEP, STEP, match=r"currentCommunicationPoint = 0\.005 s is not "
                                                 r"allowed: the FMU is at t = 0\.003 s")
    # after an error only recovery is possible ...
    s.fails(s.fmu.doStep, 3 * STEP, STEP, match=r"state error.*fmi2Reset or fmi2SetFMUstate")
    # ... and fmi2Reset brings back the start values
    s.fmu.reset()
    s.init()
    assert s.out() == (X00, 0.0, 0)
    s.fmu.setReal([VR["k"]], [50.0])  # a tunable parameter changes between steps
    s.fmu.setBoolean([VR["hold"]], [True])
    assert s.step(5, tau=3.0) == (X00, 0.0, 5)
    s.fmu.terminate()


@pytest.mark.integration
def test_time_grid_of_a_master_far_from_zero_is_accepted(slave):
    """Masters send t0 + k*h and h = t_next - t (fmpy, libcosim): rounding must not be fatal."""
    t0 = 12345.678
    s = slave
    s.fmu.setupExperiment(startTime=t0)
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    for k in range(2000):
        t, t_next = t0 + k * STEP, t0 + (k + 1) * STEP
        s.fmu.doStep(t, t_next - t)
    assert s.fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(t0 + 2.0, abs=1e-9)
    assert s.out()[2] == 2000


@pytest.mark.integration
def test_model_errors_are_reported(slave):
    s = slave.init(J=1e-3)
    s.step(2)
    s.fmu.setReal([VR["k"]], [5e3])  # in range, but unstable at 1 ms with J = 1e-3
    s.fails(s.step, match=r"fmi2DoStep at t = 0\.002 s: k = 5000 N\.m/rad with J = 0\.001")


@pytest.mark.integration
def test_initial_outputs_are_visible_in_initialization_mode(slave):
    s = slave
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    s.fmu.setReal([VR["x0"]], [0.3])
    assert s.fmu.getReal([VR["x"]]) == [0.3]
    s.fmu.setReal([VR["x0"]], [-0.2])
    assert s.fmu.getReal([VR["x"]]) == [-0.2]
    s.fmu.exitInitializationMode()
    assert s.out() == (-0.2, 0.0, 0)


@pytest.mark.integration
def test_rebuild_is_a_noop_and_changes_rebuild(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(EXAMPLE_DIR, src, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
    spec = dataclasses.replace(example_spec(), c_sources=[src / "oscillator.c"],
                               internal_header=src / "oscillator_internal.h")
    out = tmp_path / "out"
    first = build_fmu(spec, out)
    mtime, data = first.stat().st_mtime_ns, first.read_bytes()
    assert build_fmu(spec, out) == first
    assert first.stat().st_mtime_ns == mtime
    (src / "oscillator.c").write_text((src / "oscillator.c").read_text() + "/* edited */\n")
    build_fmu(spec, out)
    assert first.read_bytes() != data
    assert sorted(p.name for p in out.iterdir()) == ["KafOscillator.fmu",
                                                     "KafOscillator.fmu.sha256"]


CONTROLLER_C = r"""
#include "KafCtl_vars.h"
void model_reset(ModelData *m) { m->internal.ticks = 0; }
int model_exit_initialization(ModelData *m, char *msg, size_t n) {
    (void)msg; (void)n;
    m->command = 0; m->status = 0; m->saturated = 0;
    return 0;
}
int model_do_step(ModelData *m, double t, double h, char *msg, size_t n) {
    int64_t u = m->enable ? (int64_t)m->gain * m->count : 0;
    (void)t; (void)h;
    m->saturated = u > 1000 || u < -1000;
    m->command = (int32_t)(u > 1000 ? 1000 : u < -1000 ? -1000 : u);
    m->internal.ticks++;
    m->status = (m->enable ? 1 : 0) | (m->saturated ? 2 : 0);
    if (m->saturated) { snprintf(msg, n, "command saturated at %d", (int)m->command); return 1; }
    return 0;
}
"""

CONTROLLER_H = r"""
#ifndef KAFCTL_INTERNAL_H
#define KAFCTL_INTERNAL_H
#include <stdint.h>
#include <stdio.h>
#include "kaf_fmi2_slave.h"
typedef struct ModelInternal { int64_t ticks; } ModelInternal;
#endif
"""


@pytest.mark.integration
def test_integer_only_variable_step_model(tmp_path):
    """The controller's shape: Integer/Boolean I/O, a status word, no Real, any step size."""
    (tmp_path / "ctl.c").write_text(CONTROLLER_C)
    (tmp_path / "ctl_internal.h").write_text(CONTROLLER_H)
    ints = dict(type="Integer", variability="discrete")
    spec = FmuSpec(
        model_identifier="KafCtl", description="integer controller test model",
        c_sources=[tmp_path / "ctl.c"], internal_header=tmp_path / "ctl_internal.h",
        variables=[
            Variable("gain", "Integer", "parameter", "tunable", start=3, min=0, max=100,
                     description="gain"),
            Variable("count", causality="input", start=0, min=-100000, max=100000,
                     description="encoder count", **ints),
            Variable("enable", "Boolean", "input", "discrete", start=False, description="on"),
            Variable("command", causality="output", description="DAC code", **ints),
            Variable("status", causality="output", description="status word", **ints),
            Variable("saturated", "Boolean", "output", "discrete", description="limit hit"),
        ])
    with warnings.catch_warnings():
        warnings.simplefilter("error", FmuBuildWarning)
        path = build_fmu(spec, tmp_path / "out")
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(path)) == []
    assert ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml")).find(
        "CoSimulation").get("canHandleVariableCommunicationStepSize") == "true"
    signal = np.array([(0.0, 10, True), (0.5, 500, True)],
                      dtype=[("time", float), ("count", np.int32), ("enable", np.bool_)])
    messages = []
    res = fmpy.simulate_fmu(str(path), stop_time=1.0, output_interval=0.25, input=signal,
                            logger=lambda env, i, st, cat, msg: messages.append(msg.decode()))
    assert list(res["command"]) == [0, 30, 30, 1000, 1000]
    assert list(res["status"]) == [0, 1, 1, 3, 3] and list(res["saturated"][-2:]) == [True] * 2
    assert any("command saturated at 1000" in m for m in messages)


def test_dimensionless_and_scaled_units_validate(tmp_path):
    spec = example_spec()
    extra = [Variable("ratio", "Real", "parameter", "fixed", unit="1", start=0.5,
                      description="a ratio"),
             Variable("angle_deg", "Real", "parameter", "fixed", unit="deg", start=10.0,
                      description="an angle in degrees")]
    (tmp_path / "modelDescription.xml").write_text(
        model_description_xml(dataclasses.replace(spec, variables=spec.variables + extra)))
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(tmp_path)) == []
    root = ET.parse(tmp_path / "modelDescription.xml").getroot()
    units = {u.get("name"): u.find("BaseUnit").attrib for u in root.iter("Unit")}
    assert units["1"] == {} and units["deg"] == {"rad": "1", "factor": repr(math.pi / 180)}


HOST_C = r"""
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list ap;
    (void)env; (void)category;
    va_start(ap, message);
    printf("LOG %s %d: ", name, (int)status);
    vprintf(message, ap);
    printf("\n");
    va_end(ap);
}

static int inst_wrong_guid(void *lib) {
    fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate");
    fmi2CallbackFunctions cb = {logger, NULL, NULL, NULL, NULL};
    return inst("host", fmi2CoSimulation, "{not-the-guid}", "", &cb, fmi2False, fmi2False) != NULL;
}

#define LOAD(T, f) T##TYPE *f = (T##TYPE *)dlsym(lib, #T); \
    if (!f) { printf("no %s\n", #T); return 2; }

int main(int argc, char **argv) {
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    fmi2CallbackFunctions cb = {logger, NULL, NULL, NULL, NULL};
    fmi2ValueReference vr_tau = 4, vr_x = 5, vr_steps = 0, vr_k = 2;
    fmi2Real tau = 0.5, x = 0.0, big = 1e9;
    fmi2Integer steps = -1;
    int i;
    if (argc < 3 || !lib) { printf("dlopen failed: %s\n", dlerror()); return 2; }
    {
        LOAD(fmi2Instantiate, inst) LOAD(fmi2SetupExperiment, setup)
        LOAD(fmi2EnterInitializationMode, enter) LOAD(fmi2ExitInitializationMode, exit_)
        LOAD(fmi2SetReal, setReal) LOAD(fmi2GetReal, getReal) LOAD(fmi2GetInteger, getInteger)
        LOAD(fmi2DoStep, doStep) LOAD(fmi2FreeInstance, freeInst)
        fmi2Component c = inst("host", fmi2CoSimulation, argv[2], "", &cb, fmi2False, fmi2False);
        if (!c) return 3;
        if (setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) || enter(c) || exit_(c)) return 4;
        for (i = 0; i < 10; i++) {
            if (setReal(c, &vr_tau, 1, &tau) != fmi2OK) return 5;
            if (doStep(c, i * 0.001, 0.001, fmi2True) != fmi2OK) return 6;
        }
        getReal(c, &vr_x, 1, &x);
        getInteger(c, &vr_steps, 1, &steps);
        printf("x=%.17g steps=%d\n", x, (int)steps);
        printf("bad=%d\n", (int)setReal(c, &vr_k, 1, &big));  /* rejected, logged, no crash */
        freeInst(c);
    }
    if (inst_wrong_guid(lib)) return 7;
    return 0;
}
"""



@pytest.mark.integration
def test_c_host_without_python(unzipped, tmp_path):
    host_c = tmp_path / "host.c"
    host_c.write_text(HOST_C)
    exe = tmp_path / "host"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", f"-I{unzipped / 'sources'}", "-o",
                    str(exe), str(host_c), "-ldl"], check=True, capture_output=True, text=True)
    md = fmpy.read_model_description(str(unzipped))
    so = unzipped / "binaries/linux64/KafOscillator.so"
    proc = subprocess.run([str(exe), str(so), md.guid], capture_output=True, text=True,
                          env={"PATH": "/usr/bin:/bin"}, timeout=30)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    m = re.search(r"x=(\S+) steps=(\d+)", proc.stdout)
    x_ref, _ = reference(10, np.full(10, 0.5))
    assert m and float(m.group(1)) == pytest.approx(x_ref[-1], rel=1e-12) and m.group(2) == "10"
    assert "bad=3" in proc.stdout
    assert "k = 1000000000 N.m/rad is not allowed" in proc.stdout
    assert "GUID '{not-the-guid}' does not match" in proc.stdout


@pytest.mark.integration
def test_libcosim_runs_the_fmu(fmu_path):
    cosim = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    step_ns = round(STEP * 1e9)
    execution = cosim.CosimExecution.from_step_size(step_size=step_ns)
    slave = CosimLocalSlave(fmu_path=str(fmu_path), instance_name="osc")
    index = execution.add_local_slave(local_slave=slave)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer=observer)
    assert execution.real_initial_value(index, VR["tau"], 0.5)
    assert execution.real_initial_value(index, VR["k"], 9.0)
    n = 200
    assert execution.simulate_until(target_time=n * step_ns)
    x, v = observer.last_real_values(index, [VR["x"], VR["v"]])
    steps = observer.last_integer_values(index, [VR["steps"]])[0]
    x_ref, v_ref = reference(n, np.full(n, 0.5), k=9.0)
    assert steps == n
    assert x == pytest.approx(x_ref[-1], rel=1e-12) and v == pytest.approx(v_ref[-1], rel=1e-12)
    # libcosim honours the error too: a 1.5 ms master step (no multiple of the fixed step) fails the run
    wrong = cosim.CosimExecution.from_step_size(step_size=3 * step_ns // 2)
    wrong.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(fmu_path), instance_name="w"))
    assert not wrong.simulate_until(target_time=10 * step_ns)
