"""Issue 22, point 10: serialized FMU states carry a checksum.

For every FMU that advertises canSerializeFMUstate, a serialized state with any one byte corrupted (each byte
position in turn, the last one among them) is refused by fmi2DeSerializeFMUstate with fmi2Error and a log
line that says why; the intact bytes still restore the state bit for bit (docs/fmus.md, "FMU states").
"""

from __future__ import annotations

import fmpy
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from kafsim.fmus.rig import DEFAULT_OUT, build_all

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def fmus():
    return build_all(DEFAULT_OUT)


def _serializable(fmus):
    out = []
    for mid, path in fmus.items():
        if str(path).endswith(".fmu"):
            cs = read_model_description(str(path)).coSimulation
            if cs.canSerializeFMUstate:
                out.append(mid)
    return out


def _slave(path, mid):
    from kafsim.orchestrator.fmu_slave import _callbacks
    md = read_model_description(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path)), modelIdentifier=mid, instanceName=mid)
    log = []
    s._cb = _callbacks(lambda c, i, st, cat, msg: log.append(msg.decode()))
    s.instantiate(callbacks=s._cb)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    outs = ([v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"],
            [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Integer"])
    return s, log, outs


def _read(s, outs):
    return s.getReal(outs[0]) + s.getInteger(outs[1])


def test_every_c_fmu_serializes_its_state(fmus):
    assert sorted(_serializable(fmus)) == ["KafBoardIO", "KafController", "KafPlant"]


@pytest.mark.parametrize("mid", ["KafPlant", "KafBoardIO", "KafController"])
def test_a_serialized_state_with_any_byte_corrupted_is_refused(fmus, mid):
    s, log, outs = _slave(fmus[mid], mid)
    try:
        for k in range(20):
            s.doStep(k * 1e-3, 1e-3)
        state = s.getFMUstate()
        blob = bytes(s.serializeFMUstate(state))
        after = []
        for k in range(20, 40):
            s.doStep(k * 1e-3, 1e-3)
            after.append(_read(s, outs))
        for i in list(range(len(blob))):              # every byte position, the last one included
            bad = bytearray(blob)
            bad[i] ^= 0x01 if i % 2 else 0xFF         # one bit, or all eight
            n = len(log)
            with pytest.raises(FMICallException) as exc:
                s.deSerializeFMUstate(bytes(bad))
            assert "error" in str(exc.value), (i, str(exc.value))
            assert any("fmi2DeSerializeFMUstate: the bytes are corrupt: their checksum" in m for m in log[n:]), \
                (i, log[n:])
        # the intact bytes restore the state: the same 20 steps again, bit for bit
        restored = s.deSerializeFMUstate(blob)
        s.setFMUstate(restored)
        again = []
        for k in range(20, 40):
            s.doStep(k * 1e-3, 1e-3)
            again.append(_read(s, outs))
        assert again == after
        s.freeFMUstate(restored)
        s.freeFMUstate(state)
    finally:
        s.freeInstance()
