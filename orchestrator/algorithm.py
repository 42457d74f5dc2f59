"""The fixed-step co-simulation algorithm at the firmware tick.

Step orders (docs/cosimulation.md):

``firmware`` (default): what the real rig does each tick -- sample the plant at t_k, quantise,
    the controller computes u_k from it, and u_k drives the plant over [t_k, t_k+1). This is a
    Gauss-Seidel pass over the slaves in ``order`` (controller first): each slave's inputs are
    gathered from the latest outputs just before it steps.
``jacobi``: every slave steps from the inputs of the last transfer, then all connections transfer
    (the controller sees y_k and its u_k reaches the plant one step later). This is what libcosim
    and other third-party masters do; on the same system it agrees with libcosim to 1e-9.

Modifiers installed by manipulators act on slave inputs (``slave.input``) or on the values of slave
outputs as connections read them (``slave.output``: e.g. a biased sensor), as ``fn(value, t_ns)``.
"""

from __future__ import annotations

from orchestrator.errors import InputError
from orchestrator.system import SystemStructure, split_name

__all__ = ["ORDERS", "FixedStepAlgorithm"]


def _getter(indices):
    """A function returning the list of ``seq[i]`` for ``indices`` (one C-level call)."""
    from operator import itemgetter
    if len(indices) == 1:
        i = indices[0]
        return lambda seq: [seq[i]]
    g = itemgetter(*indices)
    return lambda seq: list(g(seq))

ORDERS = ("firmware", "jacobi")


class FixedStepAlgorithm:
    def __init__(self, system: SystemStructure, order: str = "firmware", slave_order: list[str] | None = None):
        if order not in ORDERS:
            raise InputError("order", order, " or ".join(ORDERS))
        system.check()
        self.system = system
        self.order = order
        self.slave_order = list(slave_order or system.slaves)
        self.input_names: dict[str, list[str]] = {}
        self.output_names: dict[str, list[str]] = {}
        self.inputs: dict[str, list] = {}
        self.outputs: dict[str, list] = {}
        self.before: dict[str, list] = {}       # outputs at the start of the current step
        self._in_mods: dict[str, dict[int, object]] = {}
        self._out_mods: dict[tuple[str, int], object] = {}

    # ---------------------------------------------------------------- set-up
    def setup(self, start_ns: int) -> None:
        sysm = self.system
        for name in self.slave_order:
            slave = sysm.slaves[name]
            table = slave.variables()
            # grouped by type (stable): each type is one contiguous slice, one call to the slave
            rank = {"Real": 0, "Integer": 1, "Boolean": 2}
            self.input_names[name] = sorted((n for n, v in table.items() if v.causality == "input"),
                                            key=lambda n: rank.get(table[n].type, 3))
            self.output_names[name] = sorted((n for n, v in table.items() if v.causality == "output"),
                                             key=lambda n: rank.get(table[n].type, 3))
            self.inputs[name] = [self._start(table[n]) for n in self.input_names[name]]
            slave.setup(start_ns, sysm.parameters.get(name, {}))
            slave.bind(self.input_names[name], self.output_names[name])
            self.outputs[name] = slave.get_outputs()
            self._in_mods[name] = {}
        for name, params in sysm.parameters.items():   # inputs given as parameters keep that value
            for k, v in params.items():
                if k in self.input_names.get(name, ()):
                    self.inputs[name][self.input_names[name].index(k)] = v
        self._index = {name: {n: i for i, n in enumerate(self.output_names[name])} for name in self.slave_order}
        self._in_index = {name: {n: i for i, n in enumerate(self.input_names[name])} for name in self.slave_order}
        # per target slave: (source refs, target indices, transform)
        self._into: dict[str, list] = {name: [] for name in self.slave_order}
        for c in sysm.connections:
            src = [(s, self._index[s][v]) for s, v in map(split_name, c.sources)]
            tgt_slave = split_name(c.targets[0])[0]
            tgt = [self._in_index[tgt_slave][split_name(q)[1]] for q in c.targets]
            one = src[0][0] if len({s for s, _ in src}) == 1 else None    # all from one slave: one getter
            getter = _getter([i for _, i in src]) if one else None
            self._into[tgt_slave].append((src, tgt, c.transform, one, getter))
        if self.order == "jacobi":
            self._transfer_all(start_ns)
        self.before = {n: list(v) for n, v in self.outputs.items()}
        # bound methods, once: the step loop does no attribute lookups
        self._calls = [(name, self.inputs[name], slaves.set_inputs, slaves.step, slaves.get_outputs)
                       for name, slaves in ((n, sysm.slaves[n]) for n in self.slave_order)]

    @staticmethod
    def _start(info):
        if info.start is None:
            return 0
        if info.type == "Real":
            return float(info.start)
        if info.type == "Boolean":
            return bool(info.start)
        return int(info.start)

    # ------------------------------------------------------------- modifiers
    def set_modifier(self, qualified: str, fn) -> None:
        """Install ``fn(value, t_ns) -> value`` on ``slave.var`` (an input or an output); None removes it."""
        slave, var = split_name(qualified)
        if slave in self._in_index and var in self._in_index[slave]:
            mods, key = self._in_mods[slave], self._in_index[slave][var]
            if fn is None:
                mods.pop(key, None)
            else:
                mods[key] = fn
        elif slave in self._index and var in self._index[slave]:
            key = (slave, self._index[slave][var])
            if fn is None:
                self._out_mods.pop(key, None)
            else:
                self._out_mods[key] = fn
        else:
            raise InputError("fault target", qualified, "an input or output of a slave of the system")

    # ------------------------------------------------------------------ step
    def _gather(self, name: str, t_ns: int) -> None:
        ins = self.inputs[name]
        outs, omods = self.outputs, self._out_mods
        for src, tgt, tr, one, getter in self._into[name]:
            if omods:
                vals = [omods[(s, i)](outs[s][i], t_ns) if (s, i) in omods else outs[s][i] for s, i in src]
            elif one is not None:
                vals = getter(outs[one])
            else:
                vals = [outs[s][i] for s, i in src]
            if tr is not None:
                vals = tr.apply(vals)
            for i, v in zip(tgt, vals):
                ins[i] = v
        mods = self._in_mods[name]
        if mods:
            for i, fn in mods.items():
                ins[i] = fn(ins[i], t_ns)

    def _transfer_all(self, t_ns: int) -> None:
        for name in self.slave_order:
            self._gather(name, t_ns)

    def do_step(self, t_ns: int, dt_ns: int) -> None:
        outputs = self.outputs
        self.before = dict(outputs)
        if self.order == "firmware":
            gather = self._gather
            for name, ins, set_inputs, step, get_outputs in self._calls:
                gather(name, t_ns)
                set_inputs(ins)
                step(t_ns, dt_ns)
                outputs[name] = get_outputs()
        else:
            for name, ins, set_inputs, step, get_outputs in self._calls:
                set_inputs(ins)
                step(t_ns, dt_ns)
            for name, ins, set_inputs, step, get_outputs in self._calls:
                outputs[name] = get_outputs()
            self._transfer_all(t_ns + dt_ns)

    def terminate(self) -> None:
        for s in self.system.slaves.values():
            try:
                s.terminate()
            except Exception:  # terminate must not mask the original error
                pass

    # ------------------------------------------------------------- lookups
    def output_ref(self, qualified: str) -> tuple[str, int]:
        slave, var = split_name(qualified)
        try:
            return slave, self._index[slave][var]
        except KeyError:
            raise InputError("signal", qualified, "an output of a slave of the system") from None

    def input_ref(self, qualified: str) -> tuple[str, int]:
        slave, var = split_name(qualified)
        try:
            return slave, self._in_index[slave][var]
        except KeyError:
            raise InputError("signal", qualified, "an input of a slave of the system") from None
