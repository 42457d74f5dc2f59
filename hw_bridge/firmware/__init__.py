"""Firmware of the robot's controller board.

The board runs the controller core (``kafsim/fmus/controller/core/kaf_ctrl.c``, the control law
that the controller FMU wraps too) behind the serial protocol's board side (``proto/kaf_proto.c``).
The targets that build them: ``host/`` (the emulated board, a PC process behind a pty), ``qemu/``
(processor in the loop on the Due's Cortex-M3), ``due/`` (the Arduino Due sketch and its HAL) and
``m3/`` (the Cortex-M3 double division shared by QEMU and the Due). Every target takes its
portable C from :data:`BOARD_SOURCES` and :data:`BOARD_INCLUDE_DIRS`.
"""

from pathlib import Path

from kafsim.fmus.controller import CORE_DIR as CONTROLLER_CORE_DIR

__all__ = ["FIRMWARE_DIR", "PROTO_DIR", "CONTROLLER_CORE_DIR", "BOARD_SOURCES", "BOARD_INCLUDE_DIRS",
           "board_headers"]

FIRMWARE_DIR = Path(__file__).resolve().parent
#: the protocol's board side (kaf_proto.c/h)
PROTO_DIR = FIRMWARE_DIR / "proto"
#: the portable C of every board build: the protocol's board side and the controller core
BOARD_SOURCES = [PROTO_DIR / "kaf_proto.c", CONTROLLER_CORE_DIR / "kaf_ctrl.c"]
BOARD_INCLUDE_DIRS = [PROTO_DIR, CONTROLLER_CORE_DIR]


def board_headers() -> list[Path]:
    """The headers of :data:`BOARD_INCLUDE_DIRS` (what a build's content hash covers besides the sources)."""
    return sorted(p for d in BOARD_INCLUDE_DIRS for p in d.glob("*.h"))
