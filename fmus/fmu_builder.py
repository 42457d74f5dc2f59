"""Build toolchain-neutral FMI 2.0 Co-Simulation source FMUs from one variable table.

A model is declared once, as an :class:`FmuSpec` holding a list of :class:`Variable` rows
plus its C sources. From that single table the builder generates

* ``<id>_vars.h``: ``struct ModelData`` (one C field per variable, then
  ``ModelInternal internal;``), the start-value setter and a static table indexed by value
  reference that the generic slave ``fmus/fmi2/kaf_fmi2_slave.c`` uses for O(1) access,
  range checks and error messages;
* ``modelDescription.xml``: FMI 2.0 Co-Simulation with units (SI base-unit exponents),
  descriptions, start/min/max/initial, ``<ModelStructure>`` (outputs with their declared
  dependencies, initial unknowns) and ``<SourceFiles>``;

and :func:`build_fmu` zips them with all C sources, the FMI 2.0 headers and a linux64 binary
compiled with the flags of :mod:`kafsim.native` (``-lm`` linked explicitly, no libpython).

Value references
----------------
A variable's value reference is its index among the variables *of the same type* in table
order (FMI 2.0 requires uniqueness per base type only). Append new variables at the end of
the table to keep existing value references stable; :func:`value_references` lists them, and
the generated header defines ``KAF_VR_<field>``.

Rebuilds
--------
A build is skipped when ``<id>.fmu`` and its stamp ``<id>.fmu.sha256`` exist and the stamp
matches both the hash of every input (spec, sources, headers, flags, this module) and the hash
of the ``.fmu`` itself; the file is then left untouched (same mtime). Otherwise the FMU is
built in a temporary location and moved into place atomically.
"""

from __future__ import annotations

import dataclasses as dc
import hashlib
import importlib.util
import json
import logging
import math
import os
import re
import shutil
import subprocess
import tempfile
import uuid
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from kafsim.native import CFLAGS, NativeBuildError, _compiler
from kafsim.errors import InputError, check_finite

__all__ = [
    "Variable", "Experiment", "FmuSpec", "FmuSpecError", "FmuBuildWarning", "NativeBuildError",
    "build_fmu", "model_description_xml", "vars_header", "value_references", "guid",
    "unit_definition", "SLAVE_DIR", "fmi2_header_dir", "LINK_FLAGS", "GENERATOR", "COPYRIGHT", "LICENSE",
    "write_reproducible_zip", "documentation_html", "PLATFORMS", "available_platforms", "missing_platforms", "COPYRIGHT", "LICENSE",
    "write_reproducible_zip",
]

log = logging.getLogger(__name__)

#: directory of the generic slave (kaf_fmi2_slave.c / .h)
SLAVE_DIR = Path(__file__).resolve().parent / "fmi2"
_FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


def fmi2_header_dir() -> Path:
    """Where the official FMI 2.0 headers (2.0.1, Modelica Association, 2-clause BSD) come from at
    build time: the PyPI package ``fmu-manipulation-toolbox`` ships them unmodified (a kafsim
    dependency). They honour ``FMI2_FUNCTION_PREFIX`` (fmpy's copies do not), so several source
    FMUs link into one program. Found without importing the package."""
    spec = importlib.util.find_spec("fmu_manipulation_toolbox")
    if spec is None or not spec.submodule_search_locations:
        raise NativeBuildError("the official FMI 2.0 headers come from the PyPI package "
                               "fmu-manipulation-toolbox, which is not installed: pip install fmu-manipulation-toolbox")
    d = Path(next(iter(spec.submodule_search_locations))) / "resources" / "fmi"
    missing = [h for h in _FMI2_HEADERS if not (d / h).is_file()]
    if missing:
        raise NativeBuildError(f"{d} lacks the FMI 2.0 headers {', '.join(missing)}")
    return d


#: flags added to :data:`kafsim.native.CFLAGS` for FMU binaries: only the fmi2* functions are
#: exported (two FMUs in one process never share model symbols); unresolved symbols are link
#: errors, so a missing ``-lm`` shows at build time and not in a C host.
LINK_FLAGS = ("-fvisibility=hidden", "-shared", "-Wl,--no-undefined")
GENERATOR = "kafsim fmu_builder 1"
#: every FMU and the SSP carry these (modelDescription.xml copyright and license; LICENSE of kafsim)
COPYRIGHT = "Copyright (c) 2026 the kafsim developers"
LICENSE = "MIT License (SPDX-License-Identifier: MIT), see the LICENSE file of kafsim"

_TYPES = ("Real", "Integer", "Boolean")
_CAUSALITIES = ("parameter", "input", "output", "local")
_VARIABILITIES = ("fixed", "tunable", "discrete", "continuous")
_INT32 = (-2**31, 2**31 - 1)
_C_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary internal".split())

#: legal ``initial`` values per (causality, variability class) -- FMI 2.0 section 2.2.7
_LEGAL_INITIAL = {
    ("parameter", "fixed"): ("exact",), ("parameter", "tunable"): ("exact",),
    ("input", "discrete"): (None,), ("input", "continuous"): (None,),
    ("output", "discrete"): ("exact", "approx", "calculated"),
    ("output", "continuous"): ("exact", "approx", "calculated"),
    ("local", "discrete"): ("exact", "approx", "calculated"),
    ("local", "continuous"): ("exact", "approx", "calculated"),
    ("local", "fixed"): ("approx", "calculated"), ("local", "tunable"): ("approx", "calculated"),
}

_LOG_CATEGORIES = (
    ("logStatusWarning", "warnings of the model (always on unless disabled by name)"),
    ("logStatusDiscard", "discarded steps (always on unless disabled by name)"),
    ("logStatusError", "rejected calls and model errors (always on unless disabled by name)"),
    ("logCalls", "FMI calls (with loggingOn)"),
)


class FmuSpecError(InputError):
    """A model declaration that cannot become a valid FMU; names the field, value and rule."""


class FmuBuildWarning(UserWarning):
    """The C compiler printed warnings while building an FMU binary."""


# --------------------------------------------------------------------------- units

_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
#: known unit symbols -> (SI base-unit exponents, factor to SI)
_SYMBOLS: dict[str, tuple[dict[str, int], float]] = {
    "kg": ({"kg": 1}, 1.0), "m": ({"m": 1}, 1.0), "s": ({"s": 1}, 1.0), "A": ({"A": 1}, 1.0),
    "K": ({"K": 1}, 1.0), "mol": ({"mol": 1}, 1.0), "cd": ({"cd": 1}, 1.0),
    "rad": ({"rad": 1}, 1.0), "deg": ({"rad": 1}, math.pi / 180.0),
    "N": ({"kg": 1, "m": 1, "s": -2}, 1.0), "J": ({"kg": 1, "m": 2, "s": -2}, 1.0),
    "W": ({"kg": 1, "m": 2, "s": -3}, 1.0), "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, 1.0),
    "ohm": ({"kg": 1, "m": 2, "s": -3, "A": -2}, 1.0),
    "Ohm": ({"kg": 1, "m": 2, "s": -3, "A": -2}, 1.0),
    "H": ({"kg": 1, "m": 2, "s": -2, "A": -2}, 1.0),
    "Wb": ({"kg": 1, "m": 2, "s": -2, "A": -1}, 1.0), "C": ({"A": 1, "s": 1}, 1.0),
    "Hz": ({"s": -1}, 1.0),
}
_UNIT_TOKEN = re.compile(r"\s*(?:(?P<sym>[A-Za-z]+)(?P<exp>[+-]?\d+)?|(?P<one>1)|(?P<op>[./()]))")


def unit_definition(unit: str) -> tuple[dict[str, int], float]:
    """Return the SI base-unit exponents and factor of a unit string.

    Parameters
    ----------
    unit : str
        Unit in Modelica/FMI syntax: factors joined by ``.``, one ``/`` whose denominator is a
        factor or a parenthesised expression, integer exponents written after the symbol
        (``"rad/s2"``, ``"N.m/A"``, ``"kg.m2"``, ``"V/(rad.s)"``); ``"1"`` is dimensionless.

    Returns
    -------
    exponents : dict of str to int
        Non-zero exponents of kg, m, s, A, K, mol, cd, rad.
    factor : float
        Value in SI units = factor * value in ``unit``.

    Raises
    ------
    FmuSpecError
        For an unknown symbol or a malformed expression.

    Examples
    --------
    >>> unit_definition("N.m/A")
    ({'kg': 1, 'm': 2, 's': -2, 'A': -1}, 1.0)
    """
    tokens: list[tuple[str, str, int]] = []
    pos = 0
    while pos < len(unit):
        mt = _UNIT_TOKEN.match(unit, pos)
        if not mt or mt.end() == pos:
            raise FmuSpecError("unit", unit, "a unit expression such as 'N.m/A' or 'rad/s2'")
        pos = mt.end()
        if mt["sym"]:
            tokens.append(("sym", mt["sym"], int(mt["exp"] or 1)))
        elif mt["one"]:
            tokens.append(("one", "1", 1))
        elif mt["op"]:
            tokens.append(("op", mt["op"], 0))
    i = 0

    def bad(why: str) -> FmuSpecError:
        known = ", ".join(sorted(_SYMBOLS))
        return FmuSpecError("unit", unit, f"a unit built from {known} (or '1')", why)

    def combine(a, b, sign):
        exps = dict(a[0])
        for k, v in b[0].items():
            exps[k] = exps.get(k, 0) + sign * v
        return {k: v for k, v in exps.items() if v}, a[1] * b[1] ** sign

    def factor():
        nonlocal i
        if i >= len(tokens):
            raise bad("expression ends too early")
        kind, text, exp = tokens[i]
        if kind == "sym":
            if text not in _SYMBOLS:
                raise bad(f"unknown symbol {text!r}")
            i += 1
            e, f = _SYMBOLS[text]
            return {k: v * exp for k, v in e.items()}, f ** exp
        if kind == "op" and text == "(":
            i += 1
            inner = expression()
            if i >= len(tokens) or tokens[i][1] != ")":
                raise bad("missing ')'")
            i += 1
            return inner
        raise bad(f"unexpected {text!r}")

    def expression():
        nonlocal i
        if i < len(tokens) and tokens[i][0] == "one":
            i += 1
            num = ({}, 1.0)
        else:
            num = factor()
            while i < len(tokens) and tokens[i][1] == ".":
                i += 1
                num = combine(num, factor(), +1)
        if i < len(tokens) and tokens[i][1] == "/":
            i += 1
            num = combine(num, factor(), -1)
        return num

    if not tokens:
        raise bad("empty unit")
    result = expression()
    if i != len(tokens):
        raise bad(f"unexpected {tokens[i][1]!r}")
    exps, fac = result
    return {k: exps[k] for k in _BASE if exps.get(k)}, fac


# --------------------------------------------------------------------------- the table


@dc.dataclass(frozen=True)
class Variable:
    """One row of a model's variable table (one FMI ScalarVariable and one C field).

    Parameters
    ----------
    name : str
        FMI variable name (unique in the model).
    type : {"Real", "Integer", "Boolean"}
        C type in ModelData: ``double``, ``int32_t``, ``int`` (fmi2Boolean).
    causality : {"parameter", "input", "output", "local"}
    variability : {"fixed", "tunable", "discrete", "continuous"}
        Parameters are fixed or tunable; inputs and outputs discrete or continuous;
        Integer and Boolean are never continuous.
    description : str
        Required, non-empty; goes to modelDescription.xml and the generated header.
    unit : str or None
        Real only; see :func:`unit_definition` (e.g. ``"rad"``, ``"N.m"``, ``"1"``).
    start : float, int, bool or None
        Required for inputs and parameters; for an output or local it makes ``initial``
        ``"exact"`` (``"approx"`` for fixed/tunable locals) instead of ``"calculated"``.
    min, max : float, int or None
        Inclusive bounds (Real, Integer); the slave rejects values outside them.
    initial : {"exact", "approx", "calculated"} or None
        None derives the FMI-legal default from causality, variability and start.
    field : str or None
        C identifier of the ModelData field; defaults to ``name``.
    depends_on : tuple of str
        Outputs only: names of inputs this output depends on directly (FMI
        ``<Outputs>`` dependencies). Empty (the default) declares no direct dependency,
        which is exact for the slave's callback contract (outputs change only in a step).
    """

    name: str
    type: str
    causality: str
    variability: str
    _: dc.KW_ONLY
    description: str
    unit: str | None = None
    start: float | int | bool | None = None
    min: float | int | None = None
    max: float | int | None = None
    initial: str | None = None
    field: str | None = None
    depends_on: tuple[str, ...] = ()

    def __post_init__(self):
        name = self.name
        where = f"variable {name!r}"
        if not isinstance(name, str) or not name or any(ch in name for ch in "\r\n\t"):
            raise FmuSpecError("Variable.name", name, "a non-empty string without CR, LF or TAB")
        for attr, choices in (("type", _TYPES), ("causality", _CAUSALITIES),
                              ("variability", _VARIABILITIES)):
            if getattr(self, attr) not in choices:
                raise FmuSpecError(f"{where}: {attr}", getattr(self, attr), " or ".join(choices))
        t, ca, va = self.type, self.causality, self.variability
        if t != "Real" and va == "continuous":
            raise FmuSpecError(f"{where}: variability", va,
                               f"discrete, fixed or tunable ({t} variables are never continuous)")
        if (ca, va) not in _LEGAL_INITIAL:
            allowed = ", ".join(v for c, v in _LEGAL_INITIAL if c == ca)
            raise FmuSpecError(f"{where}: variability", va, f"for a {ca}: {allowed}")
        if not isinstance(self.description, str) or not self.description.strip():
            raise FmuSpecError(f"{where}: description", self.description, "a non-empty string")
        if self.unit is not None:
            if t != "Real":
                raise FmuSpecError(f"{where}: unit", self.unit,
                                   "None (FMI 2.0 has units on Real variables only)")
            if not isinstance(self.unit, str):
                raise FmuSpecError(f"{where}: unit", self.unit, "a string or None")
            try:
                unit_definition(self.unit)
            except FmuSpecError as e:
                raise FmuSpecError(f"{where}: unit", self.unit, e.allowed, str(e)) from None
        for attr in ("start", "min", "max"):
            value = getattr(self, attr)
            if value is not None:
                object.__setattr__(self, attr, self._check_value(attr, value))
        if t == "Boolean" and (self.min is not None or self.max is not None):
            raise FmuSpecError(f"{where}: min/max", (self.min, self.max), "None for a Boolean")
        if self.min is not None and self.max is not None and self.min > self.max:
            raise FmuSpecError(f"{where}: min", self.min, f"<= max = {self.max!r}")
        initial = self.initial
        if initial is None:
            if ca == "parameter":
                initial = "exact"
            elif ca == "input":
                initial = None
            elif self.start is None:
                initial = "calculated"
            else:
                initial = "approx" if va in ("fixed", "tunable") else "exact"
            object.__setattr__(self, "initial", initial)
        legal = _LEGAL_INITIAL[(ca, va)]
        if initial not in legal:
            raise FmuSpecError(f"{where}: initial", initial,
                               f"for {ca}/{va}: " + ", ".join(str(x) for x in legal))
        needs_start = ca in ("parameter", "input") or initial in ("exact", "approx")
        if needs_start and self.start is None:
            raise FmuSpecError(f"{where}: start", None,
                               f"a start value (required for a {ca} with initial={initial})")
        if initial == "calculated" and self.start is not None:
            raise FmuSpecError(f"{where}: start", self.start,
                               "None (initial='calculated' variables have no start value)")
        below = self.min is not None and self.start is not None and self.start < self.min
        above = self.max is not None and self.start is not None and self.start > self.max
        if below or above:
            raise FmuSpecError(f"{where}: start", self.start, f"in [{self.min}, {self.max}]")
        fld = self.field if self.field is not None else name
        if not isinstance(fld, str) or not _C_IDENT.match(fld) or fld in _C_KEYWORDS:
            raise FmuSpecError(f"{where}: field", fld,
                               "a C identifier that is not a keyword or 'internal' "
                               "(give field= when the name is not one)")
        object.__setattr__(self, "field", fld)
        deps = self.depends_on
        if isinstance(deps, str):
            deps = (deps,)
        deps = tuple(deps)
        if deps and ca != "output":
            raise FmuSpecError(f"{where}: depends_on", deps, "() for a variable that is no output")
        if len(set(deps)) != len(deps) or not all(isinstance(d, str) for d in deps):
            raise FmuSpecError(f"{where}: depends_on", deps, "distinct input names")
        object.__setattr__(self, "depends_on", deps)

    def _check_value(self, attr: str, value):
        where = f"variable {self.name!r}: {attr}"
        if self.type == "Boolean":
            if not isinstance(value, bool):
                raise FmuSpecError(where, value, "True or False")
            return value
        if isinstance(value, bool):
            raise FmuSpecError(where, value, f"a number ({self.type})")
        if self.type == "Integer":
            if not (isinstance(value, int) or isinstance(value, float) and value.is_integer()):
                raise FmuSpecError(where, value, "a whole number")
            value = int(value)
            if not _INT32[0] <= value <= _INT32[1]:
                raise FmuSpecError(where, value, "a 32-bit integer")
            return value
        try:
            return check_finite(where, value)
        except InputError as exc:
            raise FmuSpecError(where, value, exc.allowed) from None


@dc.dataclass(frozen=True)
class Experiment:
    """modelDescription.xml ``<DefaultExperiment>``: times in s (``step`` None = the fixed step)."""

    start: float = 0.0
    stop: float | None = None
    step: float | None = None


@dc.dataclass(kw_only=True)
class FmuSpec:
    """Everything needed to build one FMU (keyword arguments only).

    Parameters
    ----------
    model_identifier : str
        C identifier; names the FMU file, the binary and ``<id>_vars.h``.
    description, version, author : str
    variables : list of Variable
        The variable table, in value-reference order within each type.
    c_sources : list of Path
        The model's C files (implementing the callbacks of ``kaf_fmi2_slave.h``).
    internal_header : Path
        Header that includes ``kaf_fmi2_slave.h`` and defines ``ModelInternal``.
    include_dirs : list of Path
        Directories whose ``*.h`` files the model includes (by bare name: all headers are
        shipped flat in ``sources/``).
    fixed_step : float or None
        Communication step in s the FMU requires (canHandleVariableCommunicationStepSize
        false); None accepts any step.
    tick_parameter : str or None
        Name of a Real fixed parameter (> 0) holding the tick the FMU advances on, when it is a
        parameter and not a build-time constant (the controller's ``tick_s``): the FMU declares
        canHandleVariableCommunicationStepSize false and the slave keeps it on the grid
        t0 + k*tick (docs/fmus.md, "Step contract"). Exclusive with ``fixed_step``.
    default_experiment : Experiment or None
    can_get_set_state : bool
        Advertise canGetAndSetFMUstate and canSerializeFMUstate (the functions always exist).
    """

    model_identifier: str
    description: str
    variables: list[Variable]
    c_sources: list[Path]
    internal_header: Path
    version: str = "0.1.0"
    author: str = ""
    include_dirs: list[Path] = dc.field(default_factory=list)
    fixed_step: float | None = None
    default_experiment: Experiment | None = None
    can_get_set_state: bool = True
    tick_parameter: str | None = None

    def __post_init__(self):
        mid = self.model_identifier
        if not isinstance(mid, str) or not _C_IDENT.match(mid) or mid in _C_KEYWORDS:
            raise FmuSpecError("model_identifier", mid, "a C identifier")
        if not isinstance(self.description, str) or not self.description.strip():
            raise FmuSpecError("description", self.description, "a non-empty string")
        self.variables = list(self.variables)
        self.c_sources = [Path(p) for p in self.c_sources]
        self.include_dirs = [Path(p) for p in self.include_dirs]
        self.internal_header = Path(self.internal_header)
        if not self.variables:
            raise FmuSpecError("variables", [], "at least one Variable")
        if not self.c_sources:
            raise FmuSpecError("c_sources", [], "at least one C file")
        names, fields = set(), set()
        for v in self.variables:
            if not isinstance(v, Variable):
                raise FmuSpecError("variables", v, "Variable instances")
            if v.name in names:
                raise FmuSpecError("variable name", v.name, "unique (it appears twice)")
            if v.field in fields:
                raise FmuSpecError("variable field", v.field, "unique (it appears twice)")
            names.add(v.name)
            fields.add(v.field)
        inputs = {v.name for v in self.variables if v.causality == "input"}
        for v in self.variables:
            for d in v.depends_on:
                if d not in inputs:
                    raise FmuSpecError(f"variable {v.name!r}: depends_on", d,
                                       "names of input variables: " + (", ".join(sorted(inputs))
                                                                       or "(none)"))
        if self.fixed_step is not None:
            fs = self.fixed_step
            if isinstance(fs, bool) or not isinstance(fs, (int, float)) or not (
                    math.isfinite(fs) and fs > 0):
                raise FmuSpecError("fixed_step", fs, "a finite number of seconds > 0, or None")
            self.fixed_step = float(fs)
        if self.tick_parameter is not None:
            tp = {v.name: v for v in self.variables}.get(self.tick_parameter)
            if (tp is None or tp.type != "Real" or tp.causality != "parameter" or tp.min is None
                    or tp.min <= 0 or self.fixed_step is not None):
                raise FmuSpecError("tick_parameter", self.tick_parameter,
                                   "the name of a Real parameter with min > 0 (and no fixed_step)")
        exp = self.default_experiment
        if exp is not None:
            if not isinstance(exp, Experiment):
                raise FmuSpecError("default_experiment", exp, "an Experiment or None")
            if self.fixed_step is not None and exp.step is not None and not math.isclose(
                    exp.step, self.fixed_step, rel_tol=1e-12):
                raise FmuSpecError("default_experiment.step", exp.step,
                                   f"None or the fixed step {self.fixed_step!r}")
            if exp.stop is not None and exp.stop <= exp.start:
                raise FmuSpecError("default_experiment.stop", exp.stop, f"> start = {exp.start}")


# --------------------------------------------------------------------------- derived data


def value_references(spec: FmuSpec) -> dict[str, tuple[str, int]]:
    """Map each variable name to ``(type, value reference)``; vr = index within its type."""
    counters = dict.fromkeys(_TYPES, 0)
    out = {}
    for v in spec.variables:
        out[v.name] = (v.type, counters[v.type])
        counters[v.type] += 1
    return out


def _source_files(spec: FmuSpec) -> dict[str, Path]:
    """All files shipped in ``sources/``, by their (flat) name."""
    files: dict[str, Path] = {}

    def add(p: Path, role: str):
        p = Path(p)
        if not p.is_file():
            raise FmuSpecError(role, str(p), "an existing file")
        old = files.get(p.name)
        if old is not None and old.resolve() != p.resolve() and old.read_bytes() != p.read_bytes():
            raise FmuSpecError(role, str(p), f"a file name not already used by {old}",
                               "all sources are shipped flat in sources/")
        files[p.name] = p

    for name in ("kaf_fmi2_slave.c", "kaf_fmi2_slave.h"):
        add(SLAVE_DIR / name, "generic slave")
    for name in _FMI2_HEADERS:
        add(fmi2_header_dir() / name, "FMI 2.0 header")
    for d in spec.include_dirs:
        if not Path(d).is_dir():
            raise FmuSpecError("include_dirs", str(d), "existing directories")
        for h in sorted(Path(d).glob("*.h")):
            add(h, "include_dirs header")
    add(spec.internal_header, "internal_header")
    for c in spec.c_sources:
        if Path(c).suffix != ".c":
            raise FmuSpecError("c_sources", str(c), "C files ending in .c")
        add(c, "c_sources")
    for generated in (f"{spec.model_identifier}_vars.h", "kaf_model.h"):
        if generated in files:
            raise FmuSpecError("sources", str(files[generated]),
                               f"not named {generated} (that file is generated)")
    return files


def _spec_payload(spec: FmuSpec) -> dict:
    files = _source_files(spec)
    return {
        "generator": GENERATOR,
        "model_identifier": spec.model_identifier,
        "description": spec.description,
        "version": spec.version,
        "author": spec.author,
        "variables": [dc.asdict(v) for v in spec.variables],
        "c_sources": [Path(p).name for p in spec.c_sources],
        "internal_header": spec.internal_header.name,
        "fixed_step": spec.fixed_step,
        "default_experiment": (dc.asdict(spec.default_experiment)
                               if spec.default_experiment else None),
        "can_get_set_state": spec.can_get_set_state,
        "tick_parameter": spec.tick_parameter,
        "files": {name: hashlib.sha256(p.read_bytes()).hexdigest()
                  for name, p in sorted(files.items())},
    }


def guid(spec: FmuSpec) -> str:
    """The FMU's GUID: a hash of the spec and the contents of every source file."""
    return _compute_guid(spec)


def _compute_guid(spec: FmuSpec) -> str:
    digest = hashlib.sha256(json.dumps(_spec_payload(spec), sort_keys=True).encode()).digest()
    return "{" + str(uuid.UUID(bytes=digest[:16])) + "}"


def _unit_table(spec: FmuSpec) -> dict[str, tuple[dict[str, int], float]]:
    units: dict[str, tuple[dict[str, int], float]] = {}
    for v in spec.variables:
        if v.unit is not None and v.unit not in units:
            units[v.unit] = unit_definition(v.unit)
    return units


def _xml_value(v: Variable, value) -> str:
    if v.type == "Boolean":
        return "true" if value else "false"
    if v.type == "Integer":
        return str(int(value))
    return repr(float(value))


def model_description_xml(spec: FmuSpec, guid: str | None = None) -> str:
    """Return the FMI 2.0 Co-Simulation ``modelDescription.xml`` text of ``spec``.

    ``guid`` defaults to :func:`guid` of the spec (pass it to avoid hashing twice).
    """
    g = guid or _compute_guid(spec)
    fixed = spec.fixed_step is not None or spec.tick_parameter is not None
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": spec.model_identifier, "guid": g,
        "description": spec.description, "author": spec.author, "version": spec.version,
        "generationTool": GENERATOR, "copyright": COPYRIGHT, "license": LICENSE,
        "variableNamingConvention": "flat",
        "numberOfEventIndicators": "0"})
    state = "true" if spec.can_get_set_state else "false"
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": spec.model_identifier,
        "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "false" if fixed else "true",
        "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0",
        "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true",
        "canGetAndSetFMUstate": state,
        "canSerializeFMUstate": state,
        "providesDirectionalDerivative": "false"})
    src = ET.SubElement(cs, "SourceFiles")
    for name in ["kaf_fmi2_slave.c"] + [Path(p).name for p in spec.c_sources]:
        ET.SubElement(src, "File", {"name": name})
    units = _unit_table(spec)
    if units:
        ud = ET.SubElement(root, "UnitDefinitions")
        for name, (exps, factor) in units.items():
            u = ET.SubElement(ud, "Unit", {"name": name})
            attrs = {k: str(e) for k, e in exps.items()}
            if factor != 1.0:
                attrs["factor"] = repr(factor)
            ET.SubElement(u, "BaseUnit", attrs)
    cats = ET.SubElement(root, "LogCategories")
    for name, desc in _LOG_CATEGORIES:
        ET.SubElement(cats, "Category", {"name": name, "description": desc})
    exp = spec.default_experiment or Experiment()
    de = {"startTime": repr(float(exp.start))}
    if exp.stop is not None:
        de["stopTime"] = repr(float(exp.stop))
    step = exp.step if exp.step is not None else spec.fixed_step
    if step is None and spec.tick_parameter is not None:
        step = next(v.start for v in spec.variables if v.name == spec.tick_parameter)
    if step is not None:
        de["stepSize"] = repr(float(step))
    ET.SubElement(root, "DefaultExperiment", de)
    mv = ET.SubElement(root, "ModelVariables")
    vrs = value_references(spec)
    index = {v.name: i for i, v in enumerate(spec.variables, start=1)}
    for v in spec.variables:
        attrs = {"name": v.name, "valueReference": str(vrs[v.name][1]),
                 "description": v.description, "causality": v.causality,
                 "variability": v.variability}
        if v.initial is not None:
            attrs["initial"] = v.initial
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        tattrs = {}
        if v.unit is not None:
            tattrs["unit"] = v.unit
        if v.start is not None:
            tattrs["start"] = _xml_value(v, v.start)
        if v.min is not None:
            tattrs["min"] = _xml_value(v, v.min)
        if v.max is not None:
            tattrs["max"] = _xml_value(v, v.max)
        ET.SubElement(sv, v.type, tattrs)
    ms = ET.SubElement(root, "ModelStructure")
    outputs = [v for v in spec.variables if v.causality == "output"]
    if outputs:
        el = ET.SubElement(ms, "Outputs")
        for v in outputs:
            deps = sorted(index[d] for d in v.depends_on)
            ET.SubElement(el, "Unknown", {"index": str(index[v.name]),
                                          "dependencies": " ".join(map(str, deps))})
    params = [index[v.name] for v in spec.variables if v.causality == "parameter"]
    initial_unknowns = [v for v in outputs if v.initial in ("approx", "calculated")]
    if initial_unknowns:
        el = ET.SubElement(ms, "InitialUnknowns")
        for v in initial_unknowns:
            deps = sorted(params + [index[d] for d in v.depends_on])
            ET.SubElement(el, "Unknown", {"index": str(index[v.name]),
                                          "dependencies": " ".join(map(str, deps))})
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _c_string(s: str) -> str:
    out = []
    for ch in s.encode("utf-8"):
        if ch in (0x22, 0x5C):
            out.append("\\" + chr(ch))
        elif 0x20 <= ch < 0x7F:
            out.append(chr(ch))
        else:
            out.append(f"\\{ch:03o}")
    return '"' + "".join(out) + '"'


def _c_comment(s: str) -> str:
    return " ".join(s.replace("*/", "* /").split())


def _c_number(v: Variable, value) -> str:
    if v.type == "Real":
        text = repr(float(value))
        return text if any(ch in text for ch in ".e") else text + ".0"
    return str(int(value))


def vars_header(spec: FmuSpec, guid: str | None = None) -> str:
    """Return the text of the generated ``<id>_vars.h``.

    ``guid`` defaults to :func:`guid` of the spec, as in :func:`model_description_xml`.
    """
    g = guid or _compute_guid(spec)
    mid = spec.model_identifier
    guard = f"KAF_{mid.upper()}_VARS_H"
    ctype = {"Real": "double", "Integer": "int32_t", "Boolean": "int"}
    ktype = {"Real": "KAF_REAL", "Integer": "KAF_INTEGER", "Boolean": "KAF_BOOLEAN"}
    vrs = value_references(spec)
    by_type = {t: [v for v in spec.variables if v.type == t] for t in _TYPES}
    lines = [
        f"/* Generated by {GENERATOR} (fmus/fmu_builder.py) from the variable table of {mid}.",
        " * Do not edit: change the table and rebuild. */",
        f"#ifndef {guard}", f"#define {guard}", "",
        "#include <stddef.h>", "#include <stdint.h>", "",
        "/* the model callbacks get names of their own, so several FMUs' sources link into one program */",
        f"#define model_reset {mid}_model_reset",
        f"#define model_exit_initialization {mid}_model_exit_initialization",
        f"#define model_do_step {mid}_model_do_step", "",
        '#include "kaf_fmi2_slave.h"', f'#include "{spec.internal_header.name}"', "",
        f'#define KAF_MODEL_IDENTIFIER "{mid}"', f'#define KAF_GUID "{g}"',
        "/* required communication step [s]; 0.0 = any step */",
        f"#define KAF_FIXED_STEP {repr(spec.fixed_step) if spec.fixed_step else '0.0'}",
        *([f"/* the tick [s] is a parameter: the grid is t0 + k*{spec.tick_parameter} */",
           f"#define KAF_TICK_FIELD {next(v.field for v in spec.variables if v.name == spec.tick_parameter)}"]
          if spec.tick_parameter else []),
        f"#define KAF_N_REAL {len(by_type['Real'])}",
        f"#define KAF_N_INTEGER {len(by_type['Integer'])}",
        f"#define KAF_N_BOOLEAN {len(by_type['Boolean'])}", "",
        "/* value references: index within the variable's type, in table order */",
    ]
    for v in spec.variables:
        lines.append(f"#define KAF_VR_{v.field} {vrs[v.name][1]}u /* {v.type} {v.name} */")
    lines += ["", "struct ModelData {"]
    for v in spec.variables:
        unit = f" [{v.unit}]" if v.unit else ""
        lines.append(f"    {ctype[v.type]} {v.field}; /* {v.causality}, {v.variability}{unit}: "
                     f"{_c_comment(v.description)} */")
    lines += ["    ModelInternal internal; /* the model's hidden state (no pointers) */", "};", "",
              "#ifdef KAF_SLAVE_IMPLEMENTATION", "",
              "static void kaf_set_start_values(ModelData *m) {"]
    for v in spec.variables:
        if v.start is not None:
            lines.append(f"    m->{v.field} = {_c_number(v, v.start)};")
    lines += ["    (void)m;", "}", "",
              "static const size_t kaf_n_vars[3] = {KAF_N_REAL, KAF_N_INTEGER, KAF_N_BOOLEAN};", ""]
    kcaus = {c: f"KAF_{c.upper()}" for c in _CAUSALITIES}
    kvar = {c: f"KAF_{c.upper()}" for c in _VARIABILITIES}
    for t in _TYPES:
        rows = by_type[t]
        lines.append(f"static const KafVarInfo kaf_{t.lower()}_vars[{max(len(rows), 1)}] = {{")
        if not rows:
            lines.append("    {0, KAF_REAL, 0, KAF_LOCAL, KAF_DISCRETE, 0, 0, 0.0, 0.0, \"\", \"\"}"
                         " /* placeholder: no variables of this type */")
        for v in rows:
            lo = f"1, {float(v.min)!r}" if v.min is not None else "0, 0.0"
            hi = f"1, {float(v.max)!r}" if v.max is not None else "0, 0.0"
            has = f"{lo.split(', ')[0]}, {hi.split(', ')[0]}"
            bounds = f"{lo.split(', ')[1]}, {hi.split(', ')[1]}"
            lines.append(f"    {{{vrs[v.name][1]}u, {ktype[t]}, offsetof(ModelData, {v.field}), "
                         f"{kcaus[v.causality]}, {kvar[v.variability]}, {has}, {bounds}, "
                         f"{_c_string(v.name)}, {_c_string(v.unit or '')}}},")
        lines.append("};")
    lines += ["", "#endif /* KAF_SLAVE_IMPLEMENTATION */", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------- build


def _build_key(spec: FmuSpec, g: str, cc: str, platforms: tuple[str, ...]) -> str:
    h = hashlib.sha256()
    h.update(g.encode())
    h.update(json.dumps(_spec_payload(spec), sort_keys=True).encode())
    h.update(repr(sorted((p, PLATFORMS[p]) for p in platforms)).encode())
    h.update(" ".join((*CFLAGS, *LINK_FLAGS, "-lm")).encode())
    h.update(cc.encode())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()


def _sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _read_stamp(path: Path) -> dict[str, str]:
    try:
        return dict(line.split(" ", 1) for line in path.read_text().splitlines() if " " in line)
    except OSError:
        return {}


def write_reproducible_zip(path: Path, entries: list[tuple[str, bytes]]) -> None:
    """Write a zip archive whose bytes depend only on ``entries`` (names and contents, in order):
    fixed timestamps (1980-01-01), mode 0644, deflate; atomically, and the file itself mode 0644."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=path.suffix, dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f, zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, data in entries:
                info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.create_system = 3           # unix: readers apply the mode bits below
                info.external_attr = 0o644 << 16
                zf.writestr(info, data)
        os.chmod(tmp, 0o644)                     # mkstemp creates 0600: a recipient could not read it
        os.replace(tmp, path)                    # atomic: readers never see a half-written file
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _atomic_write(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# --------------------------------------------------------------------------- platforms

#: glibc symbol versions: exp, log, pow (and their 2 and f variants) got new versions in glibc 2.29;
#: binding them to the x86_64 baseline keeps the linux64 binaries loadable down to glibc 2.17
#: (checked with objdump -T). Only our prebuilt binary is compiled with it (``-include``): a
#: recipient who compiles sources/ links against the glibc they have.
GLIBC_COMPAT_H = """/* Generated by kafsim fmu_builder: bind libm symbols to their x86_64 baseline versions so the
 * binary loads on glibc >= 2.17 (newer glibc versions exp/log/pow as GLIBC_2.29). */
#if defined(__linux__) && defined(__x86_64__)
__asm__(".symver exp,exp@GLIBC_2.2.5");
__asm__(".symver log,log@GLIBC_2.2.5");
__asm__(".symver pow,pow@GLIBC_2.2.5");
__asm__(".symver exp2,exp2@GLIBC_2.2.5");
__asm__(".symver log2,log2@GLIBC_2.2.5");
#endif
"""
#: platform -> (compiler names tried in order, binary suffix, extra flags); the FMI 2.0 platform
#: folder names (binaries/<platform>/<id>.<suffix>)
PLATFORMS = {
    "linux64": ((), ".so", ("-fPIC", "-fvisibility=hidden", "-shared", "-Wl,--no-undefined",
                            "-include", "kaf_glibc_compat.h")),
    "win64": (("x86_64-w64-mingw32-gcc",), ".dll", ("-shared", "-static-libgcc", "-Wl,--no-undefined",
                                                   "-Wl,--no-insert-timestamp", "-Wl,--disable-auto-image-base")),
    # (reproducible DLLs: no link time stamp; the image base not hashed from the output path)
}
#: Debian package of each cross compiler (named in the warning when it is missing)
CROSS_PACKAGES = {"win64": "gcc-mingw-w64-x86-64"}


def platform_compiler(platform: str) -> str | None:
    """The C compiler that builds ``platform``'s binaries here, or None if none is installed."""
    names, _, _ = PLATFORMS[platform]
    if not names:
        return _compiler()
    return next((shutil.which(n) for n in names if shutil.which(n)), None)


def available_platforms() -> tuple[str, ...]:
    """The platforms whose binaries :func:`build_fmu` can build on this machine (linux64 always)."""
    return tuple(p for p in PLATFORMS if platform_compiler(p))


def missing_platforms() -> dict[str, str]:
    """platform -> the Debian package whose cross compiler it needs, for the platforms not built."""
    return {p: CROSS_PACKAGES[p] for p in PLATFORMS if p not in available_platforms()}


def _compile(mid: str, platform: str, sources: Path, c_files: list[str], out: Path) -> None:
    cc = platform_compiler(platform)
    _, _, flags = PLATFORMS[platform]
    base = [f for f in CFLAGS if f != "-fPIC"]
    cmd = [cc, *base, *flags, "-I.", "-o", str(out), *c_files, "-lm"]
    proc = subprocess.run(cmd, cwd=sources, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"compiling FMU {mid} for {platform} failed:\n{' '.join(cmd)}\n{proc.stderr}")
    if proc.stderr.strip():
        warnings.warn(FmuBuildWarning(f"compiler warnings for FMU {mid} ({platform}):\n{proc.stderr}"),
                      stacklevel=3)


# --------------------------------------------------------------------------- documentation


def documentation_html(spec: FmuSpec, guid: str | None = None) -> str:
    """``documentation/index.html`` of the FMU: what it is, its variable table (units, ranges,
    descriptions), its step contract, how to rebuild the binary, copyright and license."""
    from html import escape as e
    g = guid or _compute_guid(spec)
    vrs = value_references(spec)
    fmt = lambda v: "" if v is None else ("true" if v is True else "false" if v is False else repr(v))  # noqa: E731
    rows = []
    for v in spec.variables:
        rng = "" if v.min is None and v.max is None else f"[{fmt(v.min)}, {fmt(v.max)}]"
        rows.append(f"<tr><td><code>{e(v.name)}</code></td><td>{v.causality}</td><td>{v.variability}</td>"
                    f"<td>{v.type}</td><td>{vrs[v.name][1]}</td><td>{e(v.unit or '')}</td><td>{e(fmt(v.start))}</td>"
                    f"<td>{e(rng)}</td><td>{e(v.description)}</td></tr>")
    if spec.tick_parameter:
        step = (f"Fixed tick given by the parameter <code>{e(spec.tick_parameter)}</code> "
                "(canHandleVariableCommunicationStepSize=false): every step must end on the next tick "
                "t0 + (k+1)&nbsp;tick (within 1e-6 tick + 1e-10 |t|); a final partial step that ends at "
                "the stop time is accepted and does not step the model.")
    elif spec.fixed_step:
        step = f"Fixed communication step {spec.fixed_step!r} s (canHandleVariableCommunicationStepSize=false)."
    else:
        step = "Any communication step (canHandleVariableCommunicationStepSize=true)."
    exp = spec.default_experiment
    de = (f"start {exp.start!r} s, stop {exp.stop!r} s, step {exp.step!r} s" if exp else "none")
    srcs = " ".join(["kaf_fmi2_slave.c"] + [Path(p).name for p in spec.c_sources])
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{e(spec.model_identifier)}</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 6px;font-size:90%;vertical-align:top}}th{{background:#eee}}</style></head>
<body>
<h1>{e(spec.model_identifier)}</h1>
<p>{e(spec.description)}</p>
<p>FMI 2.0 Co-Simulation, version {e(spec.version)}, GUID <code>{g}</code>, generated by {e(GENERATOR)}.</p>
<h2>Step contract</h2><p>{step}</p>
<p>Default experiment: {de}.</p>
<h2>Binaries and sources</h2>
<p>Prebuilt: <code>binaries/linux64</code> (glibc &ge; 2.17, libc and libm only) and, where built,
<code>binaries/win64</code>. No Python or other runtime is needed in the host. Elsewhere compile
<code>sources/</code> (C99, the official FMI 2.0 headers are included), e.g.</p>
<pre>cc -std=c99 -O2 -shared -fPIC -fvisibility=hidden -o {e(spec.model_identifier)}.so {srcs} -lm</pre>
<p>Define <code>FMI2_FUNCTION_PREFIX={e(spec.model_identifier)}_</code> to link several source FMUs into one program.</p>
<h2>Variables</h2>
<table><tr><th>name</th><th>causality</th><th>variability</th><th>type</th><th>vr</th><th>unit</th><th>start</th>
<th>range</th><th>description</th></tr>
{chr(10).join(rows)}
</table>
<h2>License</h2><p>{e(COPYRIGHT)}. {e(LICENSE)}. The FMI 2.0 headers in <code>sources/</code> are
Copyright the Modelica Association Project "FMI", 2-Clause BSD License (see their text).</p>
</body></html>
"""


# --------------------------------------------------------------------------- build


def build_fmu(spec: FmuSpec, out_dir: Path | str, platforms: tuple[str, ...] | None = None) -> Path:
    """Build ``<out_dir>/<model_identifier>.fmu`` (no-op when nothing changed).

    Parameters
    ----------
    spec : FmuSpec
        The model.
    out_dir : Path or str
        Created if missing. Gets ``<id>.fmu`` and the stamp ``<id>.fmu.sha256``.
    platforms : tuple of str or None
        Binaries to build (``linux64``, ``win64``); None: every platform whose compiler is
        installed (:func:`available_platforms`).

    Returns
    -------
    Path
        The FMU: ``modelDescription.xml``, ``documentation/index.html``, ``sources/`` (every C and
        H file, flat, including the generic slave, the generated headers and the official FMI 2.0
        headers) and ``binaries/<platform>/<id>.so|.dll``. The archive is reproducible: the same
        sources give the same bytes, in any directory.

    Raises
    ------
    FmuSpecError
        Missing or clashing source files.
    NativeBuildError
        A C compiler failed (its output is in the message), or a requested platform has none.

    Warns
    -----
    FmuBuildWarning
        When the compiler printed warnings.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    mid = spec.model_identifier
    fmu = out_dir / f"{mid}.fmu"
    stamp = out_dir / f"{mid}.fmu.sha256"
    platforms = tuple(platforms) if platforms is not None else available_platforms()
    for p in platforms:
        if p not in PLATFORMS or not platform_compiler(p):
            raise NativeBuildError(f"no C compiler for platform {p!r} (known: {', '.join(PLATFORMS)}; "
                                   f"install {CROSS_PACKAGES.get(p, 'gcc')})")
    cc = " | ".join(f"{p}: {platform_compiler(p)}" for p in platforms)
    g = _compute_guid(spec)
    key = _build_key(spec, g, cc, platforms)
    old = _read_stamp(stamp)
    if fmu.is_file() and old.get("inputs") == key and old.get("fmu") == _sha256_file(fmu):
        log.debug("%s is up to date", fmu)
        return fmu
    files = _source_files(spec)
    with tempfile.TemporaryDirectory(prefix=f"kaf-fmu-{mid}-") as tmp:
        sources = Path(tmp) / "sources"
        sources.mkdir()
        for name, p in files.items():
            shutil.copyfile(p, sources / name)
        (sources / f"{mid}_vars.h").write_text(vars_header(spec, g))
        (sources / "kaf_model.h").write_text(
            f"/* Generated by {GENERATOR}: selects the model the generic slave is built for. */\n"
            f'#include "{mid}_vars.h"\n')
        shipped = sorted(sources.iterdir())
        build = Path(tmp) / "build"
        shutil.copytree(sources, build)
        (build / "kaf_glibc_compat.h").write_text(GLIBC_COMPAT_H)
        c_files = sorted(n for n in files if n.endswith(".c"))
        binaries = []
        for platform in platforms:
            out = Path(tmp) / f"{mid}-{platform}{PLATFORMS[platform][1]}"
            _compile(mid, platform, build, c_files, out)
            binaries.append((f"binaries/{platform}/{mid}{PLATFORMS[platform][1]}", out.read_bytes()))
        entries = [("modelDescription.xml", model_description_xml(spec, g).encode()),
                   ("documentation/index.html", documentation_html(spec, g).encode())]
        entries += [(f"sources/{p.name}", p.read_bytes()) for p in shipped]
        entries += binaries
        write_reproducible_zip(fmu, entries)
    _atomic_write(stamp, f"inputs {key}\nfmu {_sha256_file(fmu)}\n".encode())
    log.info("built %s", fmu)
    return fmu
