"""Process-wide test set-up.

fmpy's logger proxy (``fmpy.logging.addLoggerProxy``) keeps ONE process-wide pointer: the logger of
the callbacks it was last given. ``fmpy.simulate_fmu(logger=...)`` gives it callbacks that live only
for that call, so afterwards the pointer dangles, and the next FMU that logs through fmpy's default
callbacks (``fmpy.ssp.simulate_ssp``, ``FMU2Slave.instantiate()`` without callbacks) calls freed
memory: a segmentation fault or an illegal instruction, depending on what reused it. kafsim's own
``FmuSlave`` never registers a proxy (orchestrator/fmu_slave.py). Here every callbacks struct given
to the proxy is kept for the life of the test process, so the pointer never dangles.
"""

from __future__ import annotations

import fmpy.logging as _fmpy_logging

_KEPT: list = []
_add_logger_proxy = _fmpy_logging.addLoggerProxy


def _add_logger_proxy_keeping(ref):
    _KEPT.append(getattr(ref, "_obj", ref))   # byref(callbacks) -> the callbacks, with its logger thunk
    return _add_logger_proxy(ref)


_fmpy_logging.addLoggerProxy = _add_logger_proxy_keeping
