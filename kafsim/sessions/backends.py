"""Controller backends: which controller a session puts in the loop.

``kafsim run --controller`` (and a scenario's ``[scenario] controller``) names one:

- ``fmu``: the controller FMU KafController (or ``--controller-fmu``), run by the master itself;
- ``emulator``: the board firmware built for this PC, behind a pty (issue 6);
- ``qemu``: the board firmware on the Due's Cortex-M3 in QEMU, processor in the loop (issue 14);
- ``serial:PORT[@BAUD]``: a real board on a serial port.

Every backend but ``fmu`` is a :class:`~kafsim.hw_bridge.serial_slave.SerialControllerSlave`
with KafController's interface, so the master's system does not tell them apart.
"""

from __future__ import annotations

from kafsim.errors import InputError
from kafsim.orchestrator.scenario import check_controller_kind

__all__ = ["DEFAULT_BAUD", "controller_slave"]
#: a real board's default baud rate (docs/hil.md: the Due's native USB port)
DEFAULT_BAUD = 921600


def controller_slave(spec: str, realtime: bool = False):
    """The controller slave for ``spec``; None for ``fmu`` (the master builds the FMU's slave).

    ``realtime``: the board counts late ticks (START PACED) and the session's pacer does the
    waiting (docs/cosimulation.md, "Real-time paced mode")."""
    check_controller_kind("controller", spec)
    if spec == "fmu":
        return None
    slave = _board_slave(spec, realtime)
    if realtime:
        slave.paced, slave.external_pacing = True, True
    return slave


def _board_slave(spec: str, realtime: bool):
    """A board over a serial link: the emulated board or QEMU (a process behind a pty), or ``serial:PORT[@BAUD]``."""
    from kafsim.hw_bridge.serial_slave import SerialControllerSlave
    if spec in ("emulator", "qemu"):
        from kafsim.hw_bridge.emulator import board_process_slave
        return board_process_slave("controller", spec, realtime=realtime)
    port, _, baud = spec[len("serial:"):].partition("@")
    try:
        b = int(baud) if baud else DEFAULT_BAUD
    except ValueError:
        raise InputError("controller", spec, "serial:PORT[@BAUD] with an integer baud rate") from None
    return SerialControllerSlave("controller", port, b)
