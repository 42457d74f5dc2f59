"""Firmware of the robot's controller board.

``core/`` holds the portable C99 controller core (the single implementation of the control
law, shared by the controller FMU, the Arduino Due sketch and the emulated board);
:mod:`.controller_params` is its parameter table (the source of the generated C header) and
:mod:`.core_binding` loads the core into Python through ctypes.
"""
