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

Blocks and the trace: :meth:`FixedStepAlgorithm.do_steps` runs up to ``n`` steps and returns their
trace, one row per step laid out as, for each slave in slave order, [outputs at the start of the
step | outputs at its end | inputs] (:meth:`trace_index`). A block ends early after a step that
changed a watched output (:meth:`watch`), so observers that act on a change (a safety trip) see it
at the step it happened. The steps are this module's Python code (the reference), or, when every
slave is an FMU, every transform has a C twin and no modifier is installed, the C step kernel
(:mod:`kafsim.orchestrator.kernel`), which runs the same order with no Python call per step and gives
bit-identical traces (tested).
"""

from __future__ import annotations

import os

import numpy as np

from kafsim.errors import InputError
from kafsim.orchestrator.system import SystemStructure, split_name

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
#: trace regions of a slave, in row order
REGIONS = ("before", "after", "input")
#: ``KAFSIM_STEP_KERNEL=0`` in the environment: always step in Python (for comparisons)
KERNEL_ENV = "KAFSIM_STEP_KERNEL"


class FixedStepAlgorithm:
    """``use_kernel``: None (default) uses the C step kernel where it applies (unless
    ``KAFSIM_STEP_KERNEL=0``); False always steps in Python; True requires the kernel."""

    def __init__(self, system: SystemStructure, order: str = "firmware", slave_order: list[str] | None = None,
                 use_kernel: bool | None = None):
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
        self._require_kernel = use_kernel is True
        if use_kernel is None:
            use_kernel = os.environ.get(KERNEL_ENV, "1") != "0"
        self.use_kernel = use_kernel
        self._kernel = None
        self._conv: dict[str, list] = {}
        self._in_conv: dict[str, list] = {}
        self._row_stale = True         # the Python lists hold state the kernel's row does not
        self._watch: list[tuple[str, int]] = []
        self.failure: BaseException | None = None
        self.kernel_steps = 0          # steps run by the C kernel (the rest ran in Python)
        #: a realtime.Pacer: each step paced to the wall clock (kafsim run --realtime), or None
        self.pacer = None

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
            # how a value of each output / input reads in Python (for the kernel's doubles)
            self._conv[name] = [float if table[n].type == "Real" else int for n in self.output_names[name]]
            self._in_conv[name] = [float if table[n].type == "Real" else int for n in self.input_names[name]]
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
        # the trace row: per slave [before | after | inputs]
        self._offsets, off = {}, 0
        for name in self.slave_order:
            n_out, n_in = len(self.output_names[name]), len(self.input_names[name])
            self._offsets[name] = (off, off + n_out, off + 2 * n_out)
            off += 2 * n_out + n_in
        self.width = off
        self._trace = np.zeros((1, self.width))
        self._kernel = None
        self._row_stale = True
        self.failure = None
        if self._require_kernel and self._kernel_parts() is None:
            raise InputError("step kernel", "required", "a system of FMUs whose transforms have C twins")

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
        self._row_stale = True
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

    # ---------------------------------------------------------------- blocks
    def trace_index(self, qualified: str, region: str) -> int:
        """Column of ``slave.var`` in a trace row: ``region`` "before"/"after" (an output at the
        start/end of the step) or "input"."""
        if region == "input":
            slave, i = self.input_ref(qualified)
        else:
            slave, i = self.output_ref(qualified)
        return self._offsets[slave][REGIONS.index(region)] + i

    def watch(self, qualified: str) -> None:
        """End a block after any step that changes output ``slave.var``."""
        ref = self.output_ref(qualified)
        if ref not in self._watch:
            self._watch.append(ref)
            self._kernel = None

    def do_steps(self, t_ns: int, dt_ns: int, n: int) -> np.ndarray:
        """Run up to ``n`` steps from ``t_ns``; return their trace rows (a view, valid until the
        next call). Fewer rows: a watched output changed in the last one, or a step failed
        (:attr:`failure` holds the error; the rows are the steps before it)."""
        self.failure = None
        if len(self._trace) < n:
            self._trace = np.zeros((n, self.width))
        if self.use_kernel and not self._out_mods and not any(self._in_mods.values()):
            kernel = self._kernel or self._build_kernel()
            if kernel is not None:
                return self._kernel_steps(kernel, t_ns, dt_ns, n)
        return self._python_steps(t_ns, dt_ns, n)

    def _row(self, buf) -> None:
        for name in self.slave_order:
            b, a, i = self._offsets[name]
            buf[b:a] = self.before[name]
            buf[a:i] = self.outputs[name]
            buf[i:i + len(self.inputs[name])] = self.inputs[name]

    def _python_steps(self, t_ns, dt_ns, n):
        trace, watch, pacer = self._trace, self._watch, self.pacer
        for k in range(n):
            if pacer is not None:
                pacer.begin(t_ns + k * dt_ns)
            try:
                self.do_step(t_ns + k * dt_ns, dt_ns)
            except Exception as exc:    # handed to the execution with the rows before it
                self.failure = exc
                return trace[:k]
            if pacer is not None:
                pacer.end(t_ns + k * dt_ns)
            self._row(trace[k])
            for s, i in watch:
                if self.outputs[s][i] != self.before[s][i]:
                    return trace[:k + 1]
        return trace[:n]

    def _kernel_parts(self):
        """Per slave (handle, inputs, outputs) and per connection the C transform, or None if
        the kernel cannot run this system."""
        parts = []
        for name in self.slave_order:
            get = getattr(self.system.slaves[name], "kernel_slave", None)
            if get is None:
                return None
            parts.append(get())
        fns = []
        for c in self.system.connections:
            fn = c.transform.kernel_function() if c.transform is not None else None
            if c.transform is not None and fn is None:
                return None
            fns.append(fn)
        return parts, fns

    def _build_kernel(self):
        from kafsim.orchestrator.kernel import StepKernel
        got = self._kernel_parts()
        if got is None:
            self.use_kernel = False
            return None
        parts, fns = got
        slaves = []
        for name, (handle, ins, outs) in zip(self.slave_order, parts):
            b, a, i = self._offsets[name]
            slaves.append((handle, {t: (vr, [i + p for p in pos]) for t, (vr, pos) in ins.items()},
                           {t: (vr, [a + p for p in pos]) for t, (vr, pos) in outs.items()},
                           b, a, len(self.output_names[name])))
        conns = []
        for c, fn in zip(self.system.connections, fns):
            src = [self.trace_index(q, "after") for q in c.sources]
            dst = [self.trace_index(q, "input") for q in c.targets]
            conns.append((self.slave_order.index(split_name(c.targets[0])[0]), src, dst, fn))
        watch = [(self._offsets[s][1] + i, self._offsets[s][0] + i) for s, i in self._watch]
        self._kernel = StepKernel(slaves, conns, self.width, self.order == "jacobi", watch, self.pacer)
        self._row_stale = True
        return self._kernel

    def _kernel_steps(self, kernel, t_ns, dt_ns, n):
        row = kernel.row
        if self._row_stale:              # Python steps ran since the last kernel block
            self._row(row)
            self._row_stale = False
        res = kernel.run(t_ns, dt_ns, n, self._trace)
        m = res.steps
        self.kernel_steps += m
        # the Python view of the state, as if the Python steps had run
        for name in self.slave_order:
            b, a, i = self._offsets[name]
            conv, iconv = self._conv[name], self._in_conv[name]
            self.before[name] = [f(x) for f, x in zip(conv, row[b:a].tolist())]
            self.outputs[name] = [f(x) for f, x in zip(conv, row[a:i].tolist())]
            self.inputs[name][:] = [f(x) for f, x in zip(iconv, row[i:i + len(iconv)].tolist())]
            setter = getattr(self.system.slaves[name], "inputs_set_elsewhere", None)
            if setter:
                setter()
        if res.status:
            typ = ("Real", "Integer", "Boolean")[res.type]
            what = (f"fmi2Set{typ}", f"fmi2DoStep at t = {(t_ns + m * dt_ns) * 1e-9:.6f} s", f"fmi2Get{typ}")[res.call]
            try:
                self.system.slaves[self.slave_order[res.slave]].fail(what, res.status)
            except Exception as exc:
                self.failure = exc
        return self._trace[:m]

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
