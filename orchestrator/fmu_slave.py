"""An FMI 2.0 co-simulation FMU as a :class:`~kafsim.orchestrator.slave.Slave`, through fmpy.

fmpy loads, instantiates and initialises the FMU; in the step loop the adapter calls the FMU's
own ``fmi2SetReal/Integer/Boolean``, ``fmi2DoStep`` and ``fmi2Get*`` through ctypes with value
references and buffers prepared by :meth:`FmuSlave.bind` (fmpy's per-call wrapping is most of the
cost of a step, see docs/cosimulation.md). Every non-OK status raises :class:`SlaveError` with the
FMU's own log messages.
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
from pathlib import Path

from kafsim.errors import InputError
from kafsim.orchestrator.slave import SlaveError, VariableInfo

__all__ = ["FmuSlave"]

_CT = {"Real": ctypes.c_double, "Integer": ctypes.c_int32, "Boolean": ctypes.c_int32}
_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


def _callbacks(logger):
    """fmi2CallbackFunctions whose logger collects the FMU's messages."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                           fmi2CallbackLoggerTYPE)
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    # No fmpy.logging.addLoggerProxy here: it keeps ONE process-wide pointer to the last logger
    # registered, so fmpy's own default callbacks would later call ours after it is freed.
    # kafsim's FMUs pass preformatted messages (with '%' escaped as '%%').
    return cb


class _Group:
    """Variables of one type, with a value-reference array and a value buffer."""

    def __init__(self, typ, refs, positions):
        self.type = typ
        self.n = len(refs)
        self.vr = (ctypes.c_uint32 * self.n)(*refs)
        self.buf = (_CT[typ] * self.n)()
        self.positions = positions          # index in the caller's value list


class FmuSlave:
    """Run one FMU. ``name`` is the instance name used in connections (e.g. ``plant``)."""

    def __init__(self, name: str, fmu_path: str | Path):
        from fmpy import read_model_description
        self.name = name
        self.path = Path(fmu_path)
        if not self.path.is_file():
            raise InputError(f"{name}.fmu", str(fmu_path), "an existing FMU file (run `kafsim build-fmus`)")
        self._md = read_model_description(str(self.path))
        self._vars = {}
        self._vr = {}
        for v in self._md.modelVariables:
            self._vars[v.name] = VariableInfo(v.name, v.type, v.causality, getattr(v, "unit", None),
                                              v.start, v.description or "")
            self._vr[v.name] = v.valueReference
        self.guid = self._md.guid
        self._fmu = None
        self._tmp = None
        self.log: list[str] = []

    # --------------------------------------------------------------- slave interface
    def variables(self) -> dict[str, VariableInfo]:
        return dict(self._vars)

    def setup(self, start_ns: int, parameters: dict) -> None:
        from fmpy import extract
        from fmpy.fmi2 import FMU2Slave
        self._tmp = tempfile.mkdtemp(prefix=f"kafsim-{self.name}-")
        unzip = extract(str(self.path), unzipdir=self._tmp)

        def logger(component, instance, status, category, message):
            text = message.decode(errors="replace") if isinstance(message, bytes) else str(message)
            self.log.append(text.replace("%%", "%"))

        self._fmu = FMU2Slave(guid=self.guid, unzipDirectory=unzip, modelIdentifier=self._md.coSimulation.modelIdentifier,
                              instanceName=self.name)
        self._callbacks = _callbacks(logger)   # keep a reference for the FMU's lifetime
        self._call("instantiate", lambda: self._fmu.instantiate(loggingOn=False, callbacks=self._callbacks))
        self._call("setupExperiment", lambda: self._fmu.setupExperiment(startTime=start_ns * 1e-9))
        self._call("enterInitializationMode", self._fmu.enterInitializationMode)
        for key, value in parameters.items():
            info = self._vars.get(key)
            if info is None or info.causality not in ("parameter", "input"):
                raise InputError(f"{self.name}.{key}", value, f"a parameter of {self.path.name}")
            vr = [self._vr[key]]
            setter = {"Real": self._fmu.setReal, "Integer": self._fmu.setInteger,
                      "Boolean": self._fmu.setBoolean}[info.type]
            v = float(value) if info.type == "Real" else (bool(value) if info.type == "Boolean" else int(value))
            self._call(f"set {key} = {value!r}", lambda: setter(vr, [v]), field=f"{self.name}.{key}", value=value)
        self._call("exitInitializationMode", self._fmu.exitInitializationMode)
        dll = self._fmu.dll
        self._c = self._fmu.component
        self._do_step = dll.fmi2DoStep
        self._do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        self._do_step.restype = ctypes.c_int
        self._setters, self._getters = {}, {}
        for typ, ct in _CT.items():
            for kind, table in (("Set", self._setters), ("Get", self._getters)):
                f = getattr(dll, f"fmi2{kind}{typ}")
                f.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint32), ctypes.c_size_t, ctypes.POINTER(ct)]
                f.restype = ctypes.c_int
                table[typ] = f

    def bind(self, input_names, output_names) -> None:
        self._in = self._groups(input_names)
        self._out = self._groups(output_names)
        self._n_out = len(output_names)
        self._last_in = [None] * len(self._in)
        # fast path: groups that are contiguous, ordered slices of the value list
        self._in_slices = [self._slice(g) for g in self._in]
        self._out_slices = [self._slice(g) for g in self._out]

    @staticmethod
    def _slice(g):
        p = g.positions
        return (p[0], p[-1] + 1) if p == list(range(p[0], p[0] + len(p))) else None

    def _groups(self, names):
        by_type: dict[str, tuple[list, list]] = {}
        for i, n in enumerate(names):
            info = self._vars.get(n)
            if info is None:
                raise InputError(f"{self.name}.{n}", n, f"a variable of {self.path.name}")
            refs, pos = by_type.setdefault(info.type, ([], []))
            refs.append(self._vr[n])
            pos.append(i)
        return [_Group(t, refs, pos) for t, (refs, pos) in by_type.items()]

    def set_inputs(self, values) -> None:
        for k, g in enumerate(self._in):
            sl = self._in_slices[k]
            vals = values[sl[0]:sl[1]] if sl else [values[i] for i in g.positions]
            if vals == self._last_in[k]:
                continue          # unchanged since the last call: nothing to tell the FMU
            self._last_in[k] = vals
            g.buf[:] = vals
            st = self._setters[g.type](self._c, g.vr, g.n, g.buf)
            if st:
                self._last_in[k] = None
                self._fail(f"fmi2Set{g.type}", st)

    def step(self, t_ns: int, dt_ns: int) -> None:
        st = self._do_step(self._c, t_ns * 1e-9, dt_ns * 1e-9, 1)
        if st:
            self._fail(f"fmi2DoStep at t = {t_ns * 1e-9:.6f} s", st)

    def get_outputs(self) -> list:
        if len(self._out) == 1 and self._out_slices[0] == (0, self._n_out):
            g = self._out[0]
            st = self._getters[g.type](self._c, g.vr, g.n, g.buf)
            if st:
                self._fail(f"fmi2Get{g.type}", st)
            return g.buf[:]
        out = [0] * self._n_out
        for k, g in enumerate(self._out):
            st = self._getters[g.type](self._c, g.vr, g.n, g.buf)
            if st:
                self._fail(f"fmi2Get{g.type}", st)
            sl = self._out_slices[k]
            if sl:
                out[sl[0]:sl[1]] = g.buf[:]
            else:
                buf = g.buf
                for j, i in enumerate(g.positions):
                    out[i] = buf[j]
        return out

    # ------------------------------------------------------- the step kernel's view
    def kernel_slave(self):
        """``(handle, inputs, outputs)`` for :mod:`kafsim.orchestrator.kernel`: the component and the
        addresses of its fmi2 functions, and per type the value references and bound positions."""
        dll = self._fmu.dll
        comp = self._c.value if hasattr(self._c, "value") else self._c
        handle = {"component": comp}
        for f in ("fmi2DoStep", "fmi2SetReal", "fmi2GetReal", "fmi2SetInteger", "fmi2GetInteger",
                  "fmi2SetBoolean", "fmi2GetBoolean"):
            handle[f] = ctypes.cast(getattr(dll, f), ctypes.c_void_p).value
        groups = lambda gs: {g.type: (list(g.vr), list(g.positions)) for g in gs}   # noqa: E731
        return handle, groups(self._in), groups(self._out)

    def inputs_set_elsewhere(self) -> None:
        """The kernel set this FMU's inputs: forget what :meth:`set_inputs` last sent."""
        self._last_in = [None] * len(self._in)

    def fail(self, what: str, status: int):
        """Raise the :class:`SlaveError` of a failed call made on this FMU by the kernel."""
        self._fail(what, status)

    def terminate(self) -> None:
        try:
            if self._fmu is not None:
                try:
                    self._fmu.terminate()
                except Exception:
                    pass
                try:
                    self._fmu.freeInstance()
                except Exception:
                    pass
                self._fmu = None
        finally:
            if self._tmp:
                shutil.rmtree(self._tmp, ignore_errors=True)
                self._tmp = None

    # ------------------------------------------------------------------ helpers
    def _call(self, what, fn, field=None, value=None):
        try:
            return fn()
        except Exception as exc:  # fmpy raises FMICallException on a non-OK status
            detail = self._last_messages() or str(exc)
            if field is not None:
                raise InputError(field, value, "within the FMU's range", detail) from None
            raise SlaveError(f"{self.name}: {what} failed: {detail}") from None

    def _fail(self, what, status):
        raise SlaveError(f"{self.name}: {what} returned {_STATUS.get(status, status)}"
                         + (f": {self._last_messages()}" if self._last_messages() else ""))

    def _last_messages(self):
        return " | ".join(self.log[-3:])
