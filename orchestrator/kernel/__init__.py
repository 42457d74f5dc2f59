"""The step kernel: a block of fixed steps of a system of FMUs with no Python call per step.

:class:`~kafsim.orchestrator.algorithm.FixedStepAlgorithm` is the reference implementation of the step
orders; this C kernel (``kaf_step_kernel.c``) runs the same order over the FMUs' own ``fmi2*``
functions and the connections' C transforms, writing the algorithm's trace rows. It is used when
every slave offers :meth:`kernel_slave` (an FMU) and every transform offers ``kernel_function``
(the board-IO quantisation stage), and while no modifier (fault) is installed. A test checks that
the kernel and the Python steps give bit-identical traces in both step orders.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from pathlib import Path

import numpy as np

from kafsim.native import load_library

__all__ = ["KERNEL_SOURCES", "TYPES", "KGroup", "KSlave", "KConnection", "KSystem", "KResult", "lib", "StepKernel"]

SRC_DIR = Path(__file__).resolve().parent
KERNEL_SOURCES = [SRC_DIR / "kaf_step_kernel.c", SRC_DIR / "kaf_pacer.c"]
TYPES = {"Real": 0, "Integer": 1, "Boolean": 2}
MAX_GROUP = 256          # KAF_K_MAX_GROUP
_I32P = ctypes.POINTER(ctypes.c_int32)
_U32P = ctypes.POINTER(ctypes.c_uint)


class KGroup(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int32), ("vr", _U32P), ("pos", _I32P)]


class KSlave(ctypes.Structure):
    _fields_ = [("component", ctypes.c_void_p), ("do_step", ctypes.c_void_p), ("set_real", ctypes.c_void_p),
                ("get_real", ctypes.c_void_p), ("set_int", ctypes.c_void_p * 2), ("get_int", ctypes.c_void_p * 2),
                ("in_", KGroup * 3), ("out", KGroup * 3),
                ("before_off", ctypes.c_int32), ("out_off", ctypes.c_int32), ("n_out", ctypes.c_int32)]


class KConnection(ctypes.Structure):
    _fields_ = [("target", ctypes.c_int32), ("n_src", ctypes.c_int32), ("n_dst", ctypes.c_int32),
                ("src", _I32P), ("dst", _I32P), ("fn", ctypes.c_void_p), ("ctx", ctypes.c_void_p)]


class KSystem(ctypes.Structure):
    _fields_ = [("n_slaves", ctypes.c_int32), ("slaves", ctypes.POINTER(KSlave)), ("n_conn", ctypes.c_int32),
                ("conns", ctypes.POINTER(KConnection)), ("jacobi", ctypes.c_int32), ("width", ctypes.c_int32),
                ("n_watch", ctypes.c_int32), ("watch", _I32P), ("watch_before", _I32P), ("pacer", ctypes.c_void_p)]


class KResult(ctypes.Structure):
    _fields_ = [("steps", ctypes.c_int32), ("status", ctypes.c_int32), ("slave", ctypes.c_int32),
                ("call", ctypes.c_int32), ("type", ctypes.c_int32)]


@lru_cache(maxsize=1)
def lib() -> ctypes.CDLL:
    so = load_library("kafstepkernel", KERNEL_SOURCES, [SRC_DIR])
    so.kaf_step_kernel_run.argtypes = [ctypes.POINTER(KSystem), ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64,
                                       ctypes.c_int32, ctypes.c_void_p, ctypes.POINTER(KResult)]
    so.kaf_step_kernel_run.restype = ctypes.c_int32
    return so


def _i32(values):
    return (ctypes.c_int32 * max(1, len(values)))(*values)


class StepKernel:
    """The C description of one algorithm's system, and :meth:`run` over it.

    ``slaves``: per slave in slave order, ``(handle, in_groups, out_groups, before_off, out_off, n_out)``
    where ``handle`` is the slave's :meth:`kernel_slave` dict and the groups are
    ``{type: (value references, row indices)}``; ``connections``: ``(target index, source row
    indices, target row indices, (fn address, ctx address) or None)``; ``watch``: ``(after index,
    before index)`` pairs of the outputs whose change ends a block.
    """

    def __init__(self, slaves, connections, width: int, jacobi: bool, watch: list[int], pacer=None):
        self._keep = []                  # ctypes arrays the C structures point into
        ks = (KSlave * len(slaves))()
        for k, (h, ins, outs, before_off, out_off, n_out) in enumerate(slaves):
            s = ks[k]
            s.component = h["component"]
            s.do_step, s.set_real, s.get_real = h["fmi2DoStep"], h["fmi2SetReal"], h["fmi2GetReal"]
            s.set_int[0], s.set_int[1] = h["fmi2SetInteger"], h["fmi2SetBoolean"]
            s.get_int[0], s.get_int[1] = h["fmi2GetInteger"], h["fmi2GetBoolean"]
            for groups, target in ((ins, s.in_), (outs, s.out)):
                for typ, (vrs, pos) in groups.items():
                    if len(vrs) > MAX_GROUP:
                        raise ValueError(f"more than {MAX_GROUP} {typ} variables in one direction")
                    vr, ps = (ctypes.c_uint * len(vrs))(*vrs), _i32(pos)
                    self._keep += [vr, ps]
                    g = target[TYPES[typ]]
                    g.n, g.vr, g.pos = len(vrs), vr, ps
            s.before_off, s.out_off, s.n_out = before_off, out_off, n_out
        kc = (KConnection * max(1, len(connections)))()
        for k, (target, src, dst, fn) in enumerate(connections):
            if max(len(src), len(dst)) > MAX_GROUP:
                raise ValueError(f"a connection of more than {MAX_GROUP} variables")
            a, b = _i32(src), _i32(dst)
            self._keep += [a, b]
            c = kc[k]
            c.target, c.n_src, c.n_dst, c.src, c.dst = target, len(src), len(dst), a, b
            c.fn, c.ctx = (fn if fn is not None else (None, None))
        w, wb = _i32([a for a, _ in watch]), _i32([b for _, b in watch])
        self._keep += [ks, kc, w, wb]
        self.system = KSystem(len(slaves), ks, len(connections), kc, int(jacobi), width, len(watch), w, wb,
                              pacer.address if pacer is not None else None)
        self._pacer = pacer
        self.width = width
        self.row = np.zeros(width)
        self.result = KResult()
        self._run = lib().kaf_step_kernel_run
        self._sys = ctypes.byref(self.system)
        self._res = ctypes.byref(self.result)

    def run(self, t0_ns: int, dt_ns: int, n: int, trace: np.ndarray) -> KResult:
        """Up to ``n`` steps from ``self.row``; their rows go to ``trace[:result.steps]``
        (a C-contiguous float64 array of at least ``(n, width)``)."""
        if trace.shape[0] < n or trace.shape[1] != self.width or not trace.flags.c_contiguous:
            raise ValueError(f"trace of shape {trace.shape}: ({n}, {self.width}) C-contiguous needed")
        self._run(self._sys, self.row.ctypes.data, t0_ns, dt_ns, n, trace.ctypes.data, self._res)
        return self.result
