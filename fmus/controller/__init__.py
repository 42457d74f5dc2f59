"""The controller: the passive-assistance (CPM) control law of the robot's board (paper sec. 4.2).

``core/`` holds the portable C99 controller core (``kaf_ctrl.c``: the reference generator, the PI
loops of eqs. 15-16 and the safety checks), the single implementation of the control law. The
controller FMU (:mod:`.fmu`), the Python controller export (:mod:`.python_fmu`), the emulated board,
the QEMU processor-in-the-loop build and the Arduino Due sketch (:mod:`kafsim.hw_bridge.firmware`)
all compile these very sources. :mod:`.params` is its parameter table (the source of the
generated C header ``core/kaf_ctrl_params.h``), :mod:`.tolerance_model` derives the safety
thresholds from datasheet tolerances, and :mod:`.core_binding` loads the core through ctypes.
"""

from pathlib import Path

#: the controller core's C sources (kaf_ctrl.c, kaf_ctrl.h, kaf_ctrl_params.h)
CORE_DIR = Path(__file__).resolve().parent / "core"
