"""Error types of kafsim.

Every error a user can cause by bad input is an :class:`InputError`. The CLI turns it into a
one-line message on stderr and exit status 2, with no traceback and nothing half-written.
The types subclass builtins so callers may catch either (python-control's convention).
"""

from __future__ import annotations

import math

__all__ = ["KafsimError", "InputError", "SafetyTrip", "check_range", "check_finite", "check_int"]


class KafsimError(Exception):
    """Base class of kafsim's own errors. ``exit_code`` is the CLI's exit status for it."""

    exit_code = 1


class InputError(KafsimError, ValueError):
    """Bad user input: names the field, the value and what is allowed."""

    exit_code = 2

    def __init__(self, field: str, value, allowed: str, detail: str | None = None):
        self.field, self.value, self.allowed = field, value, allowed
        msg = f"{field} = {value!r} is not allowed: {allowed}"
        if detail:
            msg += f" ({detail})"
        super().__init__(msg)


class SafetyTrip(KafsimError):
    """A session ended by the controller's safety stop (CLI exit status 3)."""

    exit_code = 3


def check_finite(field: str, value) -> float:
    """Return ``value`` as float, or raise :class:`InputError` if it is not a finite number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(field, value, "a finite number") from None
    if not math.isfinite(v):
        raise InputError(field, value, "a finite number")
    return v


def check_range(field: str, value, lo: float | None = None, hi: float | None = None,
                lo_open: bool = False, unit: str = "") -> float:
    """Return ``value`` as float if it lies in [lo, hi] (or (lo, hi] with ``lo_open``)."""
    v = check_finite(field, value)
    u = f" {unit}" if unit else ""
    lo_txt = "" if lo is None else (f"> {lo:g}{u}" if lo_open else f">= {lo:g}{u}")
    hi_txt = "" if hi is None else f"<= {hi:g}{u}"
    allowed = " and ".join(t for t in (lo_txt, hi_txt) if t)
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise InputError(field, value, allowed)
    if hi is not None and v > hi:
        raise InputError(field, value, allowed)
    return v


def check_int(field: str, value, lo: int | None = None, hi: int | None = None) -> int:
    """Return ``value`` as int if it is a whole number in [lo, hi]."""
    if isinstance(value, bool) or not isinstance(value, (int, str)) and not (
            isinstance(value, float) and value.is_integer()):
        raise InputError(field, value, "a whole number")
    try:
        v = int(value)
    except (TypeError, ValueError):
        raise InputError(field, value, "a whole number") from None
    rng = " ".join(t for t in (f">= {lo}" if lo is not None else "",
                               f"<= {hi}" if hi is not None else "") if t)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise InputError(field, value, f"a whole number {rng}".strip())
    return v
