"""Sessions composed from their parts, and many of them at once.

The top of the house below the command line (docs/architecture.md): it chooses the parts a
session is made of -- which controller backend (:mod:`.backends`: the FMU, the emulated board,
QEMU or a real board), which recorder (:mod:`.recorder`: the MCAP session recorder) -- and hands
them to the master (:func:`kafsim.orchestrator.session.execute_session`). :mod:`.runner` runs
many sessions on every core or a Dask cluster, :mod:`.suite` turns scenario files into the cases
of ``kafsim test`` and ``kafsim sweep``.

:func:`run_session` is the one session function of the CLI, the runner, the tests and the benchmarks.
"""

from __future__ import annotations

from pathlib import Path

from kafsim.orchestrator.scenario import Scenario
from kafsim.orchestrator.session import SessionResult, execute_session

__all__ = ["run_session"]


def run_session(sc: Scenario, *, fmu_dir: Path | None = None, controller: str = "fmu", duration_s: float | None = None,
                recorder=None, progress=None, controller_fmu: Path | None = None, build: bool = True,
                realtime: bool = False) -> SessionResult:
    """Run ``sc`` with the controller backend ``controller`` (:mod:`.backends`: ``fmu``, ``emulator``,
    ``qemu`` or ``serial:PORT[@BAUD]``). The other arguments are those of
    :func:`~kafsim.orchestrator.session.execute_session`."""
    from .backends import controller_slave
    return execute_session(sc, fmu_dir=fmu_dir, controller_slave=controller_slave(controller, realtime),
                           duration_s=duration_s, recorder=recorder, progress=progress,
                           controller_fmu=controller_fmu, build=build, realtime=realtime)
