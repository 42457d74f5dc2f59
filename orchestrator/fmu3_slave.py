"""An FMI 3.0 co-simulation FMU as a :class:`~kafsim.orchestrator.slave.Slave`, through fmpy.

The FMI 3.0 twin of :class:`~kafsim.orchestrator.fmu_slave.FmuSlave`: fmpy's ``FMU3Slave`` loads,
instantiates and initialises the FMU and sets the parameters; in the step loop the adapter calls the
FMU's own ``fmi3SetFloat64/Int32/Boolean``, ``fmi3DoStep`` and ``fmi3Get*`` through ctypes with value
references and buffers prepared by :meth:`Fmu3Slave.bind`. Every non-OK status (and a ``DoStep`` that
asks to terminate) raises :class:`SlaveError` with the FMU's own log messages.

FMI 3.0's ``Float64``, ``Int32`` and ``Boolean`` variables are the slave interface's ``Real``,
``Integer`` and ``Boolean`` (values pass unchanged: C double, int32 and bool); variables of FMI 3.0's
other types (Float32, Int8..UInt64, String, Binary, Clock) are refused by name when a system uses them.
It offers no :meth:`kernel_slave`, so the algorithm steps a system holding it in Python.
"""

from __future__ import annotations

import ctypes
import tempfile
from pathlib import Path

from kafsim.errors import InputError
from kafsim.orchestrator.slave import SlaveError, VariableInfo
from kafsim.orchestrator.fmu_slave import FmuSlave as _Fmi2Slave, _Group as _Fmi2Group

__all__ = ["Fmu3Slave", "TYPES"]

#: FMI 3.0 type -> the slave interface's type
TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean"}
_FMI3 = {v: k for k, v in TYPES.items()}
_CT = {"Real": ctypes.c_double, "Integer": ctypes.c_int32, "Boolean": ctypes.c_bool}
_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal"}


class _Group(_Fmi2Group):
    """:class:`kafsim.orchestrator.fmu_slave._Group` with FMI 3.0's value types: a Boolean is a C
    ``bool`` here (an ``int`` in FMI 2.0)."""

    def __init__(self, typ, refs, positions):
        super().__init__(typ, refs, positions)
        self.buf = (_CT[typ] * self.n)()


class Fmu3Slave:
    """Run one FMI 3.0 Co-Simulation FMU. ``name`` is the instance name used in connections."""

    def __init__(self, name: str, fmu_path: str | Path):
        from fmpy import read_model_description
        self.name = name
        self.path = Path(fmu_path)
        if not self.path.is_file():
            raise InputError(f"{name}.fmu", str(fmu_path), "an existing FMU file (run `kafsim build-fmus --fmi-version 3`)")
        self._md = read_model_description(str(self.path))
        if not str(self._md.fmiVersion).startswith("3.") or self._md.coSimulation is None:
            raise InputError(f"{name}.fmu", str(fmu_path), "an FMI 3.0 Co-Simulation FMU",
                             f"it is FMI {self._md.fmiVersion}"
                             + ("" if self._md.coSimulation is not None else " without Co-Simulation"))
        self._vars, self._vr, self._other = {}, {}, {}
        for v in self._md.modelVariables:
            if v.causality == "independent":
                continue                    # time: the master's, through fmi3DoStep
            if v.type not in TYPES:
                self._other[v.name] = v.type
                continue
            self._vars[v.name] = VariableInfo(v.name, TYPES[v.type], v.causality, getattr(v, "unit", None),
                                              v.start, v.description or "")
            self._vr[v.name] = v.valueReference
        self.guid = self._md.guid           # fmpy's name for FMI 3.0's instantiationToken
        self._fmu = None
        self._tmp = None
        self.log: list[str] = []

    @property
    def unsupported(self) -> dict[str, str]:
        """Variables of FMI 3.0 types this slave does not exchange: name -> FMI 3.0 type (not in :meth:`variables`)."""
        return dict(self._other)

    # --------------------------------------------------------------- slave interface
    def variables(self) -> dict[str, VariableInfo]:
        return dict(self._vars)

    def setup(self, start_ns: int, parameters: dict) -> None:
        from fmpy import extract
        from fmpy.fmi3 import FMU3Slave
        self.log = []                       # this instance's messages only
        self._tmp = tempfile.mkdtemp(prefix=f"kafsim-{self.name}-")
        unzip = extract(str(self.path), unzipdir=self._tmp)

        def log_message(env, status, category, message):
            self.log.append(message.decode(errors="replace") if isinstance(message, bytes) else str(message))

        self._fmu = FMU3Slave(guid=self.guid, unzipDirectory=unzip,
                              modelIdentifier=self._md.coSimulation.modelIdentifier, instanceName=self.name)
        self._call("fmi3InstantiateCoSimulation", lambda: self._fmu.instantiate(loggingOn=False, logMessage=log_message))
        self._call("fmi3EnterInitializationMode", lambda: self._fmu.enterInitializationMode(startTime=start_ns * 1e-9))
        for key, value in parameters.items():
            info = self._vars.get(key)
            if info is None or info.causality not in ("parameter", "input"):
                self._unknown(key, value, "a parameter")
            vr = [self._vr[key]]
            setter = {"Real": self._fmu.setFloat64, "Integer": self._fmu.setInt32,
                      "Boolean": self._fmu.setBoolean}[info.type]
            v = self._value(key, info, value)
            self._call(f"set {key} = {value!r}", lambda: setter(vr, [v]), field=f"{self.name}.{key}", value=value)
        self._call("fmi3ExitInitializationMode", self._fmu.exitInitializationMode)
        dll = self._fmu.dll
        self._c = self._fmu.component
        self._do_step = dll.fmi3DoStep
        pb = ctypes.POINTER(ctypes.c_bool)
        self._do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool, pb, pb, pb,
                                  ctypes.POINTER(ctypes.c_double)]
        self._do_step.restype = ctypes.c_int
        self._event, self._terminate, self._early = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool()
        self._last_t = ctypes.c_double()
        self._step_args = tuple(ctypes.byref(x) for x in (self._event, self._terminate, self._early, self._last_t))
        self._setters, self._getters = {}, {}
        for typ, ct in _CT.items():
            for kind, table in (("Set", self._setters), ("Get", self._getters)):
                f = getattr(dll, f"fmi3{kind}{_FMI3[typ]}")
                f.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint32), ctypes.c_size_t, ctypes.POINTER(ct),
                              ctypes.c_size_t]
                f.restype = ctypes.c_int
                table[typ] = f

    def bind(self, input_names, output_names) -> None:
        self._in = self._groups(input_names)
        self._out = self._groups(output_names)
        self._n_out = len(output_names)
        self._last_in = [None] * len(self._in)

    def _groups(self, names):
        by_type: dict[str, tuple[list, list]] = {}
        for i, n in enumerate(names):
            if self._vars.get(n) is None:
                self._unknown(n, n, "a variable")
            refs, pos = by_type.setdefault(self._vars[n].type, ([], []))
            refs.append(self._vr[n])
            pos.append(i)
        return [_Group(t, refs, pos) for t, (refs, pos) in by_type.items()]

    def set_inputs(self, values) -> None:
        for k, g in enumerate(self._in):
            vals = [values[i] for i in g.positions]
            if vals == self._last_in[k]:
                continue          # unchanged since the last call: nothing to tell the FMU
            self._last_in[k] = vals
            g.buf[:] = vals
            st = self._setters[g.type](self._c, g.vr, g.n, g.buf, g.n)
            if st:
                self._last_in[k] = None
                self._fail(f"fmi3Set{_FMI3[g.type]}", st)

    def step(self, t_ns: int, dt_ns: int) -> None:
        st = self._do_step(self._c, t_ns * 1e-9, dt_ns * 1e-9, True, *self._step_args)
        if st:
            self._fail(f"fmi3DoStep at t = {t_ns * 1e-9:.6f} s", st)
        if self._terminate.value:
            self._fail(f"fmi3DoStep at t = {t_ns * 1e-9:.6f} s (terminateSimulation)", st)

    def get_outputs(self) -> list:
        out = [0] * self._n_out
        for g in self._out:
            st = self._getters[g.type](self._c, g.vr, g.n, g.buf, g.n)
            if st:
                self._fail(f"fmi3Get{_FMI3[g.type]}", st)
            buf = g.buf
            if g.type == "Boolean":        # as FmuSlave gives FMI 2.0 Booleans: 0 or 1
                for j, i in enumerate(g.positions):
                    out[i] = int(buf[j])
            else:
                for j, i in enumerate(g.positions):
                    out[i] = buf[j]
        return out

    #: the same clean-up as an FMI 2.0 FMU's (terminate, free, remove the extracted files)
    terminate = _Fmi2Slave.terminate

    # ------------------------------------------------------------------ helpers
    def _unknown(self, key, value, what):
        if key in self._other:
            raise InputError(f"{self.name}.{key}", value, "a Float64, Int32 or Boolean variable",
                             f"{self.path.name} declares it {self._other[key]}, which kafsim's FMI 3.0 slave "
                             "does not exchange")
        raise InputError(f"{self.name}.{key}", value, f"{what} of {self.path.name}")

    def _value(self, key, info, value):
        """``value`` as the variable's type; a value that type cannot hold is refused, not rounded."""
        if info.type == "Real":
            ok = isinstance(value, (int, float))
        elif info.type == "Integer":
            ok = isinstance(value, int) or (isinstance(value, float) and value.is_integer())
        else:
            ok = isinstance(value, bool) or (isinstance(value, int) and value in (0, 1))
        if not ok:
            raise InputError(f"{self.name}.{key}", value, f"a value of type {_FMI3[info.type]} ({self.path.name})")
        return float(value) if info.type == "Real" else (bool(value) if info.type == "Boolean" else int(value))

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
