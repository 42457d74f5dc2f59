"""Example model of the FMI 2.0 framework: a damped rotational oscillator (KafOscillator)."""
