"""Issue 27: FMI 3.0 Co-Simulation FMUs beside the FMI 2.0 ones (docs/fmus.md, "FMI 3.0").

The same variable tables and C code: fmpy validates and simulates them, a closed loop of the rig
through them equals the loop through the FMI 2.0 FMUs bit for bit, the controller keeps its step
contract, and the archives are reproducible.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from kafsim.fmus.fmi3.builder import FMI3_TYPES, TIME_VR, build_all3, value_references3
from kafsim.fmus.fmu_builder import build_fmu
from kafsim.fmus.rig import COMPONENTS, CONNECTIONS, specs

pytestmark = pytest.mark.integration
TICK = 1e-3


@pytest.fixture(scope="module")
def fmi3(tmp_path_factory):
    return build_all3(tmp_path_factory.mktemp("fmi3"), platforms=("linux64",))


@pytest.fixture(scope="module")
def fmi2(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmi2")
    return {mid: build_fmu(spec, out, platforms=("linux64",)) for mid, spec in specs().items()}


@pytest.mark.parametrize("mid", ["KafPlant", "KafController", "KafBoardIO"])
def test_fmpy_validates_fmi3(fmi3, mid):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmi3[mid])) == []
    md = read_model_description(str(fmi3[mid]))
    assert md.fmiVersion == "3.0" and md.coSimulation is not None and md.modelExchange is None
    spec = specs()[mid]
    vrs = value_references3(spec)
    by_name = {v.name: v for v in md.modelVariables}
    assert by_name["time"].causality == "independent" and by_name["time"].valueReference == TIME_VR
    for v in spec.variables:            # the same table: names, types, units, ranges, causality
        w = by_name[v.name]
        assert (w.type, w.valueReference, w.causality, w.variability) == \
               (FMI3_TYPES[v.type], vrs[v.name], v.causality, v.variability), v.name
        assert (w.unit if v.type == "Real" else None) == (v.unit if v.type == "Real" else None), v.name
    assert len({v.valueReference for v in md.modelVariables}) == len(md.modelVariables)
    for v in spec.variables:            # degrees at the user boundary
        if v.type == "Real" and v.unit in ("rad", "rad/s"):
            assert by_name[v.name].displayUnit == v.unit.replace("rad", "deg"), v.name
    rad = {u.name: u for u in md.unitDefinitions}.get("rad")
    if rad is not None:
        assert [(d.name, d.factor) for d in rad.displayUnits] == [("deg", 180.0 / np.pi)]
    assert [u.variable.name for u in md.outputs] == [v.name for v in spec.variables if v.causality == "output"]


@pytest.mark.parametrize("mid", ["KafPlant", "KafController", "KafBoardIO"])
def test_fmpy_simulates_fmi3_as_fmi2(fmi2, fmi3, mid):
    """fmpy's own master with its defaults (start values, no inputs): the same rows."""
    kw = dict(stop_time=0.2, step_size=TICK, output_interval=TICK)
    a = fmpy.simulate_fmu(str(fmi2[mid]), **kw)
    b = fmpy.simulate_fmu(str(fmi3[mid]), **kw)
    assert a.dtype.names == b.dtype.names and len(a) == len(b) == 201
    for name in a.dtype.names:
        assert np.array_equal(a[name], b[name]), name


class _Rig:
    """The rig's three FMUs in a fixed-step loop (Jacobi at the tick: every input from the other
    FMUs' outputs of the previous tick, then every FMU steps), through FMI 2.0 or FMI 3.0."""

    def __init__(self, paths, version: int):
        self.version = version
        self.s, self.md, self.vr = {}, {}, {}
        for comp, mid in COMPONENTS.items():
            md = read_model_description(str(paths[mid]))
            cls = FMU2Slave if version == 2 else FMU3Slave
            s = cls(guid=md.guid, unzipDirectory=fmpy.extract(str(paths[mid])), modelIdentifier=mid,
                    instanceName=comp)
            s.instantiate()
            if version == 2:
                s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.exitInitializationMode()
            self.s[comp], self.md[comp] = s, md
            self.vr[comp] = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
        self.outputs = {comp: [v.name for v in md.modelVariables if v.causality == "output"]
                        for comp, md in self.md.items()}

    def _get(self, comp, names):
        s, out = self.s[comp], []
        for n in names:
            vr, t = self.vr[comp][n]
            if t in ("Real", "Float64"):
                out.append(s.getReal([vr])[0] if self.version == 2 else s.getFloat64([vr])[0])
            elif t in ("Integer", "Int32"):
                out.append(s.getInteger([vr])[0] if self.version == 2 else s.getInt32([vr])[0])
            else:
                out.append(bool(s.getBoolean([vr])[0]))
        return out

    def _set(self, comp, name, value):
        s = self.s[comp]
        vr, t = self.vr[comp][name]
        if t in ("Real", "Float64"):
            (s.setReal if self.version == 2 else s.setFloat64)([vr], [value])
        elif t in ("Integer", "Int32"):
            (s.setInteger if self.version == 2 else s.setInt32)([vr], [int(value)])
        else:
            s.setBoolean([vr], [bool(value)])

    def run(self, ticks: int) -> dict[str, np.ndarray]:
        rows = {comp: [] for comp in self.s}
        for k in range(ticks):
            values = {comp: dict(zip(self.outputs[comp], self._get(comp, self.outputs[comp]))) for comp in self.s}
            for comp in self.s:
                rows[comp].append([float(x) for x in values[comp].values()])
            for a, av, b, bv in CONNECTIONS:
                self._set(b, bv, values[a][av])
            for s in self.s.values():
                s.doStep(k * TICK, TICK)
        for s in self.s.values():
            s.terminate()
            s.freeInstance()
        return {comp: np.array(r) for comp, r in rows.items()}


def test_closed_loop_through_fmi3_equals_fmi2_bit_for_bit(fmi2, fmi3):
    ticks = 3000     # 3 s: the calibration (0.25 s), the approach and the first ramp
    a = _Rig(fmi2, 2).run(ticks)
    b = _Rig(fmi3, 3).run(ticks)
    for comp in a:
        assert a[comp].shape == b[comp].shape
        assert np.array_equal(a[comp].view(np.uint64), b[comp].view(np.uint64)), comp
    # a loop that does something: the controller drove the plant
    names = [v.name for v in read_model_description(str(fmi3["KafPlant"])).modelVariables if v.causality == "output"]
    moved = [np.degrees(np.ptp(a["plant"][:, names.index(j)])) for j in ("phi", "alpha")]
    assert min(moved) > 5.0, moved


def _controller(path, version):
    md = read_model_description(str(path))
    cls = FMU2Slave if version == 2 else FMU3Slave
    s = cls(guid=md.guid, unzipDirectory=fmpy.extract(str(path)), modelIdentifier="KafController",
            instanceName="c")
    s.instantiate()
    if version == 2:
        s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s, {v.name: v.valueReference for v in md.modelVariables}


def _controller3(path):
    return _controller(path, 3)


def _steps(path, version, steps):
    """(t, h) steps through the controller: its outputs after each, or the refusal (as 'refused')."""
    s, vr = _controller(path, version)
    reals = [vr[n] for n in ("ref_theta", "ref_phi", "ref_alpha", "torque_est_phi")]
    ints = [vr[n] for n in ("pwm_theta", "pwm_phi", "status", "phase", "cycle")]
    get_r = s.getReal if version == 2 else s.getFloat64
    get_i = s.getInteger if version == 2 else s.getInt32
    out = []
    for t, h in steps:
        try:
            s.doStep(t, h)
        except FMICallException as exc:
            out.append(("refused", type(exc).__name__))
            break
        out.append((get_r(reals), get_i(ints)))
    return out


@pytest.mark.parametrize("case", ["one-tick", "five-ticks", "off-grid"])
def test_controller_step_contract_is_fmi2s(fmi2, fmi3, case):
    """The controller's fixed tick: the FMI 3.0 FMU keeps the FMI 2.0 FMU's step contract (the same
    code decides), for steps of one tick, steps of several ticks and steps off the tick grid."""
    steps = {"one-tick": [(k * TICK, TICK) for k in range(500)],
             "five-ticks": [(k * 5 * TICK, 5 * TICK) for k in range(100)],
             "off-grid": [(k * TICK, TICK) for k in range(10)] + [(10 * TICK, 0.4 * TICK)]}[case]
    a = _steps(fmi2["KafController"], 2, steps)
    b = _steps(fmi3["KafController"], 3, steps)
    assert [x[0] == "refused" for x in a] == [x[0] == "refused" for x in b]
    assert [x for x in a if x[0] != "refused"] == [x for x in b if x[0] != "refused"]
    if case == "off-grid":
        assert a[-1][0] == "refused"
    if case == "one-tick":
        assert a[-1][0] != [0.0, 0.0, 0.0, 0.0]


def test_fmi3_refuses_a_value_reference_of_another_type(fmi3):
    s, vr = _controller3(fmi3["KafController"])
    s.doStep(0.0, TICK)
    with pytest.raises(FMICallException):
        s.getFloat64([vr["pwm_theta"]])      # an Int32: refused, not reinterpreted
    with pytest.raises(FMICallException):
        s.getInt32([10_000])
    assert s.getFloat64([TIME_VR]) == [TICK]


def test_fmu_state_round_trip_fmi3(fmi3):
    s, vr = _controller3(fmi3["KafController"])
    for k in range(100):
        s.doStep(k * TICK, TICK)
    state = s.getFMUState()
    for k in range(100, 300):
        s.doStep(k * TICK, TICK)
    later = s.getFloat64([vr["ref_theta"], TIME_VR])
    s.setFMUState(state)
    assert s.getFloat64([TIME_VR]) == [pytest.approx(0.1, abs=1e-12)]
    for k in range(100, 300):
        s.doStep(k * TICK, TICK)
    assert s.getFloat64([vr["ref_theta"], TIME_VR]) == later


def test_fmi3_archives_are_reproducible(fmi3, tmp_path):
    again = build_all3(tmp_path, platforms=("linux64",))
    for mid, path in fmi3.items():
        assert again[mid].read_bytes() == path.read_bytes(), mid
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            assert f"binaries/x86_64-linux/{mid}.so" in names
            assert {"sources/kaf_fmi3_slave.c", "sources/fmi3Functions.h", "sources/kaf_fmi2_slave.c"} <= set(names)
            root = ET.fromstring(z.read("modelDescription.xml"))
            assert root.get("fmiVersion") == "3.0"


@pytest.mark.parametrize("mid", ["KafPlant", "KafController", "KafBoardIO"])
def test_fmusim_runs_fmi3_as_fmi2(fmi2, fmi3, mid, tmp_path):
    """The Reference-FMUs' fmusim (a C host) with its defaults: the FMI 3.0 FMU's CSV is byte for byte
    the FMI 2.0 FMU's. fmusim is not packaged; point KAFSIM_FMUSIM at a build of it (docs/fmus.md)."""
    import os
    import subprocess
    exe = os.environ.get("KAFSIM_FMUSIM")
    if not exe:
        pytest.skip("KAFSIM_FMUSIM is not set: the path of a Reference-FMUs fmusim binary (docs/fmus.md, FMI 3.0)")
    out = []
    for paths, v in ((fmi2, 2), (fmi3, 3)):
        csv = tmp_path / f"{mid}-{v}.csv"
        r = subprocess.run([exe, "--interface-type", "cs", "--stop-time", "2", "--output-file", str(csv),
                            str(paths[mid])], capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stdout + r.stderr
        out.append(csv.read_bytes())
    assert out[0] == out[1] and out[0].count(b"\n") == 2002
