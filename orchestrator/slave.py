"""The slave interface: the least a model must implement to take part in a co-simulation.

A slave has named variables, each with a type (``"Real"``, ``"Integer"``, ``"Boolean"``) and a
causality (``"parameter"``, ``"input"``, ``"output"``). The algorithm talks to it by **index
lists** fixed before the run (fast: no name lookups in the step loop).

Call order (the algorithm guarantees it; a slave may assume it)::

    variables()                          # any time: the variable table
    setup(start_ns, parameters)          # once: instantiate, set parameters, initialise
    bind(input_names, output_names)      # once: the order of set_inputs/get_outputs values
    get_outputs() -> list                # initial outputs at start_ns
    repeat:  set_inputs(values); step(t_ns, dt_ns); get_outputs()
    terminate()                          # once, also after an error (must not raise)

Error contract: any method may raise :class:`SlaveError` (a :class:`~kafsim.errors.KafsimError`)
with a message naming the slave and what failed; the execution stops, records the error event
and calls ``terminate`` on every slave. A slave never exits the process.

Times are integer nanoseconds (``t_ns``, ``dt_ns``), SI units everywhere else.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence, runtime_checkable

from kafsim.errors import KafsimError

__all__ = ["VariableInfo", "Slave", "SlaveError", "FunctionSlave"]


class SlaveError(KafsimError):
    """A slave failed (FMU error, lost serial link, ...); ``exit_code`` 1 unless subclassed."""

    exit_code = 1


@dataclass(frozen=True)
class VariableInfo:
    name: str
    type: str          # "Real" | "Integer" | "Boolean"
    causality: str     # "parameter" | "input" | "output" | "local"
    unit: str | None = None
    start: float | int | bool | None = None
    description: str = ""


@runtime_checkable
class Slave(Protocol):
    name: str

    def variables(self) -> dict[str, VariableInfo]: ...
    def setup(self, start_ns: int, parameters: dict[str, float | int | bool]) -> None: ...
    def bind(self, input_names: Sequence[str], output_names: Sequence[str]) -> None: ...
    def set_inputs(self, values: Sequence) -> None: ...
    def step(self, t_ns: int, dt_ns: int) -> None: ...
    def get_outputs(self) -> list: ...
    def terminate(self) -> None: ...


class FunctionSlave:
    """A slave built from a Python function, for tests and simple models (cf. libcosim's
    ``mock_slave``): ``fn(t_ns, dt_ns, inputs: dict, state: dict) -> outputs: dict``.
    Outputs before the first step are ``initial`` (default 0 for every output)."""

    def __init__(self, name: str, inputs: dict[str, str], outputs: dict[str, str], fn,
                 initial: dict | None = None, parameters: dict[str, str] | None = None):
        self.name = name
        self._vars = {n: VariableInfo(n, t, "input", start=0) for n, t in inputs.items()}
        self._vars.update({n: VariableInfo(n, t, "output") for n, t in outputs.items()})
        self._vars.update({n: VariableInfo(n, t, "parameter", start=0) for n, t in (parameters or {}).items()})
        self._fn = fn
        self._initial = dict.fromkeys(outputs, 0)
        self._initial.update(initial or {})
        self.state: dict = {}
        self.calls: list[tuple[str, int]] = []

    def variables(self):
        return dict(self._vars)

    def setup(self, start_ns, parameters):
        self.calls.append(("setup", start_ns))
        self.parameters = dict(parameters)
        self._in = {n: 0 for n, v in self._vars.items() if v.causality == "input"}
        self._out = dict(self._initial)

    def bind(self, input_names, output_names):
        self._in_names, self._out_names = list(input_names), list(output_names)

    def set_inputs(self, values):
        for n, v in zip(self._in_names, values):
            self._in[n] = v

    def step(self, t_ns, dt_ns):
        self.calls.append(("step", t_ns))
        self._out.update(self._fn(t_ns, dt_ns, dict(self._in), self.state))

    def get_outputs(self):
        return [self._out[n] for n in self._out_names]

    def terminate(self):
        self.calls.append(("terminate", -1))
