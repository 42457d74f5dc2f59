"""``kafsim export-controller``: a controller prototyped in Python as an FMU with KafController's interface.

FILE.py holds a plain class with ``__init__(self, params)`` (every KafController parameter by name,
SI units) and ``step(self, encoder_counts, adc_codes)`` returning ``pwm``, ``ref``, ``torque_est``,
``status``, ``phase`` and ``cycle`` (examples/python_pi_controller.py is the board's PI law). The
FMU (pythonfmu) has exactly KafController's variables and step contract; run it with
``kafsim run --controller-fmu DIR/<NAME>.fmu``. It needs Python with pythonfmu in the host: it is for
prototyping; the C FMUs are what you exchange (docs/fmus.md, "A controller prototyped in Python").
"""

from __future__ import annotations

import argparse

__all__ = ["register"]


def register(sub):
    p = sub.add_parser("export-controller", help="export a Python controller class as an FMU with KafController's interface",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE.py", help="the Python file with the controller class")
    p.add_argument("--class", dest="class_name", metavar="NAME",
                   help="the class to export (default: the one class of FILE.py with a step() method)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (gets NAME.fmu)")
    p.set_defaults(func=run)


def run(args) -> int:
    from kafsim.fmus.controller.python_fmu import export_controller
    path = export_controller(args.file, args.out, args.class_name)
    print(f"{path}\nrun it: kafsim run --controller-fmu {path}")
    return 0
