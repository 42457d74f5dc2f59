"""Python access to the patient core (``src/kaf_patient.c``): the same C code the KafPatient FMU runs.

One implementation of each law (tissue, reflex, effort, events); this module only loads it
through ctypes and mirrors its structs. Laws, parameters, defaults and sources: docs/patient.md.
All quantities SI: rad, rad/s, N m, s, kg. Joints in the plant's order (theta, phi, alpha, psi).

>>> p = default_params(mass=65.0)
>>> lib().kaf_patient_tissue(ctypes.byref(p), 0, 0.0)   # inside the available ROM: nothing
0.0
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from pathlib import Path

import numpy as np

from kafsim.errors import InputError
from kafsim.native import load_library

__all__ = ["SRC_DIR", "PATIENT_SOURCES", "JOINTS", "EFFORT_KINDS", "MAS_GRADES", "NJ", "NKICKS", "BUF",
           "KafPatientParams", "KafPatientState", "KafPatientOutput", "lib", "default_params", "check", "PatientParameterError", "Patient"]

SRC_DIR = Path(__file__).resolve().parent / "src"
PATIENT_SOURCES = [SRC_DIR / "kaf_patient.c"]
JOINTS = ("theta", "phi", "alpha", "psi")
#: effort_kind values (kaf_patient.h KAF_EFFORT_*)
EFFORT_KINDS = {"none": 0, "constant": 1, "assist": 2, "resist": 3}
#: the Modified Ashworth grades as the parameter ``mas`` takes them ("1+" = 1.5)
MAS_GRADES = {"0": 0.0, "1": 1.0, "1+": 1.5, "2": 2.0, "3": 3.0}
NJ, NKICKS, BUF = 4, 4, 2048
_D4 = ctypes.c_double * NJ
_I4 = ctypes.c_int32 * NJ


class KafPatientParams(ctypes.Structure):
    _fields_ = [
        ("mass", ctypes.c_double), ("inner_step", ctypes.c_double),
        ("rom_min", _D4), ("rom_max", _D4),
        ("tissue_k_low", _D4), ("tissue_b_low", _D4), ("tissue_k_high", _D4), ("tissue_b_high", _D4),
        ("mas", ctypes.c_double), ("reflex_gain", _D4), ("reflex_dir", _I4),
        ("reflex_delay", ctypes.c_double), ("activation_tau", ctypes.c_double),
        ("effort_kind", ctypes.c_int32), ("effort_fraction", _D4), ("mvt_pos", _D4), ("mvt_neg", _D4),
        ("reaction_delay", ctypes.c_double), ("effort_speed_scale", ctypes.c_double),
        ("effort_start", ctypes.c_double),
        ("kick_joint", ctypes.c_int32 * NKICKS), ("kick_time", ctypes.c_double * NKICKS),
        ("kick_peak", ctypes.c_double * NKICKS), ("kick_duration", ctypes.c_double * NKICKS),
        ("kick_rate", ctypes.c_double), ("kick_random_joint", ctypes.c_int32),
        ("kick_random_peak", ctypes.c_double), ("kick_random_duration", ctypes.c_double),
        ("seed", ctypes.c_uint64),
        ("tremor_amplitude", _D4), ("tremor_frequency", ctypes.c_double),
    ]


class KafPatientState(ctypes.Structure):
    _fields_ = [
        ("t0", ctypes.c_double), ("n", ctypes.c_int64), ("qd_hist", (ctypes.c_double * NJ) * BUF),
        ("reflex_act", _D4), ("effort_act", _D4), ("rng", ctypes.c_uint64),
        ("rk_active", ctypes.c_int32), ("rk_start", ctypes.c_double), ("rk_peak", ctypes.c_double),
        ("rk_count", ctypes.c_int64),
    ]


class KafPatientOutput(ctypes.Structure):
    _fields_ = [("total", _D4), ("effort", _D4), ("reflex", _D4), ("tissue", _D4), ("event", _D4)]


_P = ctypes.POINTER(KafPatientParams)
_S = ctypes.POINTER(KafPatientState)
_D = ctypes.POINTER(ctypes.c_double)
_dbl = ctypes.c_double


@lru_cache(maxsize=1)
def lib() -> ctypes.CDLL:
    """The compiled patient core (built on first use, cached like the plant's)."""
    so = load_library("kafpatient", PATIENT_SOURCES, [SRC_DIR])
    so.kaf_patient_params_size.restype = ctypes.c_size_t
    so.kaf_patient_state_size.restype = ctypes.c_size_t
    if so.kaf_patient_params_size() != ctypes.sizeof(KafPatientParams):
        raise RuntimeError("KafPatientParams in model.py does not match kaf_patient.h")
    if so.kaf_patient_state_size() != ctypes.sizeof(KafPatientState):
        raise RuntimeError("KafPatientState in model.py does not match kaf_patient.h")
    so.kaf_patient_default_params.argtypes = [_P, _dbl]
    so.kaf_patient_check.argtypes = [_P, ctypes.c_char_p, ctypes.c_size_t]
    so.kaf_patient_tissue.argtypes = [_P, ctypes.c_int, _dbl]
    so.kaf_patient_tissue.restype = _dbl
    so.kaf_patient_mas_mapping.argtypes = [_dbl, _D, _D]
    so.kaf_patient_reflex_excitation.argtypes = [_P, ctypes.c_int, _dbl]
    so.kaf_patient_reflex_excitation.restype = _dbl
    so.kaf_patient_mvt.argtypes = [_P, ctypes.c_int, ctypes.c_int]
    so.kaf_patient_mvt.restype = _dbl
    so.kaf_patient_effort_target.argtypes = [_P, ctypes.c_int, _dbl, _dbl]
    so.kaf_patient_effort_target.restype = _dbl
    so.kaf_patient_half_sine.argtypes = [_dbl, _dbl, _dbl, _dbl]
    so.kaf_patient_half_sine.restype = _dbl
    so.kaf_patient_scheduled_events.argtypes = [_P, ctypes.c_int, _dbl]
    so.kaf_patient_scheduled_events.restype = _dbl
    so.kaf_patient_init.argtypes = [_P, _S, _dbl, _D]
    so.kaf_patient_advance.argtypes = [_P, _S, _D, _D, _dbl, ctypes.POINTER(KafPatientOutput)]
    so.kaf_patient_advance.restype = ctypes.c_int64
    return so


def default_params(mass: float = 65.0) -> KafPatientParams:
    """The core's defaults (a passive patient) for a subject of ``mass`` kg."""
    p = KafPatientParams()
    lib().kaf_patient_default_params(ctypes.byref(p), float(mass))
    return p


def check(p: KafPatientParams) -> str | None:
    """None if ``p`` is usable, else the core's message naming the parameter and allowed values."""
    buf = ctypes.create_string_buffer(512)
    return buf.value.decode() if lib().kaf_patient_check(ctypes.byref(p), buf, 512) else None


class PatientParameterError(InputError):
    """A patient parameter the core refuses (kaf_patient_check): its message names the parameter, the
    value and what is allowed; ``field`` is the parameter."""

    def __init__(self, message: str):
        super(InputError, self).__init__(message)   # the core's message as it is
        self.field, self.value, self.allowed = message.split(" = ", 1)[0], None, message


class Patient:
    """One patient: the core's parameters and state, advanced like the FMU (inputs held per call)."""

    def __init__(self, params: KafPatientParams | None = None, t0: float = 0.0, qd0=(0.0,) * NJ):
        self.params = params if params is not None else default_params()
        msg = check(self.params)
        if msg:
            raise PatientParameterError(msg)
        self._lib = lib()
        self.state = KafPatientState()
        self._pp, self._sp = ctypes.byref(self.params), ctypes.byref(self.state)
        self._lib.kaf_patient_init(self._pp, self._sp, float(t0), _D4(*qd0))
        self.out = KafPatientOutput()

    def law(self, name: str, *args):
        """A law of the core with these parameters, e.g. ``law("tissue", j, q)``."""
        return getattr(self._lib, f"kaf_patient_{name}")(self._pp, *args)

    def advance(self, q, qd, t_end: float) -> dict[str, np.ndarray]:
        """Advance to ``t_end`` with q, qd held; the torques at ``t_end`` by part (and ``total``)."""
        self._lib.kaf_patient_advance(self._pp, self._sp, _D4(*q), _D4(*qd), float(t_end), ctypes.byref(self.out))
        return {k: np.array(getattr(self.out, k)[:]) for k in ("total", "effort", "reflex", "tissue", "event")}
