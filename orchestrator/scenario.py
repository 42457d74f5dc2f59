"""Scenarios: TOML files in ``scenarios/`` describing one session.

```toml
[scenario]      # name, description, duration_s (default: until the session finishes), tick_us, order
[subject]       # preset = 1|2|3, or mass (kg) and height (m)
[plant]         # any KafPlant parameter (docs/fmus.md), e.g. theta_start = 0.0, stiffness_scale_phi = 0.5
[controller]    # gains = "simulation" | "experiment" | ...; any controller parameter (docs/controller.md)
[quantisation]  # enabled, encoders, adc, pwm (bool), adc_noise_sd (V), seed; the board's tolerances
                # adc_noise_sd_<j> (V), adc_gain_error_<j>, adc_offset_<j> (LSB), index_offset_<j> (counts)
[[faults]]      # kind, t_s, joint, until_s, counts, bias_V, voltage (orchestrator/manipulators.py)
[[expect]]      # assessments of the run (orchestrator/assessments.py): metric, outcome, event, baseline
[sweep]         # many cases: lists per key path, [sweep.monte_carlo] draws (orchestrator/sweep.py)
```

Unknown keys, wrong types and out-of-range values are rejected before the run with the key's path
in the message (e.g. ``faults[0].joint``). Parameter names and ranges come from the FMUs' variable
tables and the controller's parameter table, so they are never written twice.
"""

from __future__ import annotations

import importlib.resources
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from kafsim.errors import InputError
from kafsim.orchestrator.manipulators import FAULT_KINDS, Fault
from kafsim.orchestrator.transforms import QuantisationConfig

__all__ = ["SCENARIO_DIR", "Scenario", "load_scenario", "parse_scenario", "preset_names", "CONTROLLER_KINDS",
           "check_controller_kind"]

#: the presets: package data of :mod:`kafsim.scenarios` (``scenarios/`` in the repository)
SCENARIO_DIR = Path(importlib.resources.files("kafsim.scenarios"))
#: controller parameters the scenario may not set: derived from [scenario] and [quantisation]
DERIVED_CONTROLLER = {"tick_s": "scenario.tick_us", "counts_per_rev": "quantisation", "adc_bits": "quantisation",
                      "pwm_max": "quantisation", "adc_vref": "quantisation", "adc_divider_theta": "quantisation",
                      "adc_divider_phi": "quantisation", "adc_divider_alpha": "quantisation",
                      **{f"index_offset_{j}": "quantisation" for j in ("theta", "phi", "alpha", "psi")}}
#: plant parameters set from [subject]
SUBJECT_KEYS = ("subject", "mass", "height")
ENC_JOINTS = ("theta", "phi", "alpha", "psi")
MOTOR_JOINTS = ("theta", "phi", "alpha")



#: the controller backends a session can have in the loop (kafsim.sessions.backends makes them)
CONTROLLER_KINDS = ("fmu", "emulator", "qemu", "serial:PORT[@BAUD]")


def check_controller_kind(field: str, kind: str) -> str:
    """``kind`` if it names a controller backend of :data:`CONTROLLER_KINDS`, else an InputError naming ``field``."""
    if kind in CONTROLLER_KINDS[:-1] or (kind.startswith("serial:") and len(kind) > len("serial:")):
        return kind
    raise InputError(field, kind, ", ".join(CONTROLLER_KINDS[:-1]) + " or " + CONTROLLER_KINDS[-1])

def preset_names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))



@dataclass
class Scenario:
    name: str
    description: str = ""
    duration_s: float | None = None
    tick_us: int = 1000
    order: str = "firmware"
    subject: int | None = 2
    mass: float | None = None
    height: float | None = None
    plant: dict = field(default_factory=dict)
    controller: dict = field(default_factory=dict)
    gains: str = "simulation"
    quantisation: QuantisationConfig = field(default_factory=QuantisationConfig)
    faults: list[Fault] = field(default_factory=list)
    text: str = ""
    path: Path | None = None
    controller_kind: str = "fmu"                       #: [scenario] controller: fmu, emulator, qemu, serial:PORT[@BAUD]
    expect: list = field(default_factory=list)         #: [[expect]]: assessments (orchestrator/assessments.py)
    sweep: object = None                               #: [sweep]: orchestrator.sweep.Sweep, or None
    data: dict = field(default_factory=dict, repr=False, compare=False)   #: the parsed TOML, for sweep cases

    def with_overrides(self, **kw) -> "Scenario":
        kw = {k: v for k, v in kw.items() if v is not None}
        return replace(self, **kw)


# ----------------------------------------------------------------- checking helpers
def _type_name(v):
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}.get(type(v), type(v).__name__)


def _check_type(path, value, kind):
    if kind == "bool":
        if not isinstance(value, bool):
            raise InputError(path, value, "true or false", f"got {_type_name(value)}")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(path, value, "an integer", f"got {_type_name(value)}")
        return value
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(path, value, "a finite number", f"got {_type_name(value)}")
        return float(value)
    if kind == "str":
        if not isinstance(value, str):
            raise InputError(path, value, "a string", f"got {_type_name(value)}")
        return value
    raise AssertionError(kind)


def _check_range(path, value, lo=None, hi=None, lo_open=False):
    if lo is not None and (value <= lo if lo_open else value < lo) or hi is not None and value > hi:
        lo_t = "" if lo is None else (f"> {lo:g}" if lo_open else f">= {lo:g}")
        hi_t = "" if hi is None else f"<= {hi:g}"
        raise InputError(path, value, " and ".join(t for t in (lo_t, hi_t) if t))
    return value


def _check_choice(path, value, choices):
    if value not in choices:
        raise InputError(path, value, "one of " + ", ".join(map(str, choices)))
    return value


def _table(path, value):
    if not isinstance(value, dict):
        raise InputError(path, value, "a table", f"got {_type_name(value)}")
    return value


def _no_unknown(path, table, known):
    for k in table:
        if k not in known:
            p = f"{path}.{k}" if path else k
            raise InputError(p, table[k], f"a known key ({', '.join(sorted(known))})", "unknown key")


# ------------------------------------------------------------------ the schema
def _plant_table():
    from kafsim.fmus.plant.fmu import variables
    return {v.name: v for v in variables() if v.causality in ("parameter", "input") and v.name not in SUBJECT_KEYS}


def _board_table():
    """The board's tolerance parameters a scenario may set in [quantisation] (KafBoardIO's variables)."""
    from kafsim.fmus.board_io.fmu import variables
    return {v.name: v for v in variables() if v.causality == "parameter"
            and v.name.startswith(("adc_noise_sd_", "adc_gain_error_", "adc_offset_", "index_offset_"))}


def _controller_table():
    from kafsim.fmus.controller.params import PARAMS
    return {p.name: p for p in PARAMS}


def _check_fmu_param(path, value, var):
    kind = {"Real": "float", "Integer": "int", "Boolean": "bool"}[var.type]
    v = _check_type(path, value, kind)
    if kind != "bool":
        _check_range(path, v, var.min, var.max)
    return v


def parse_scenario(text: str, name: str, path: Path | None = None) -> Scenario:
    """Validate scenario TOML ``text``; raise :class:`InputError` naming the key path on any problem."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(str(path or name), "(file)", "valid TOML", str(exc)) from None
    sc = scenario_from_data(data, name, text, path)
    if "sweep" in data:
        from kafsim.orchestrator.sweep import parse_sweep
        sc.sweep = parse_sweep(data["sweep"], sc)
    if "expect" in data:
        from kafsim.orchestrator.assessments import parse_expectations
        sc.expect = parse_expectations(data["expect"], sc)
    return sc


def scenario_from_data(data: dict, name: str, text: str = "", path: Path | None = None) -> Scenario:
    """The scenario of already parsed TOML ``data`` (without its [[expect]] and [sweep], which
    :func:`parse_scenario` adds); a sweep case is the base data with its values set."""
    _no_unknown("", data, {"scenario", "subject", "plant", "controller", "quantisation", "faults", "expect", "sweep"})
    sc = Scenario(name=name, text=text, path=path, data=data)

    s = _table("scenario", data.get("scenario", {}))
    _no_unknown("scenario", s, {"name", "description", "duration_s", "tick_us", "order", "controller"})
    if "name" in s:
        sc.name = _check_type("scenario.name", s["name"], "str")
    sc.description = _check_type("scenario.description", s.get("description", ""), "str")
    if "duration_s" in s:
        sc.duration_s = _check_range("scenario.duration_s", _check_type("scenario.duration_s", s["duration_s"], "float"),
                                     0.0, 36000.0, lo_open=True)
    if "tick_us" in s:
        sc.tick_us = _check_range("scenario.tick_us", _check_type("scenario.tick_us", s["tick_us"], "int"), 100, 100000)
    if "order" in s:
        sc.order = _check_choice("scenario.order", _check_type("scenario.order", s["order"], "str"), ("firmware", "jacobi"))
    if "controller" in s:
        sc.controller_kind = check_controller_kind("scenario.controller",
                                                   _check_type("scenario.controller", s["controller"], "str"))

    subj = _table("subject", data.get("subject", {}))
    _no_unknown("subject", subj, {"preset", "mass", "height"})
    if "preset" in subj:
        sc.subject = _check_choice("subject.preset", _check_type("subject.preset", subj["preset"], "int"), (1, 2, 3))
    if "mass" in subj or "height" in subj:
        if "preset" not in subj:
            sc.subject = None
        if "mass" in subj:
            sc.mass = _check_range("subject.mass", _check_type("subject.mass", subj["mass"], "float"), 30.0, 150.0)
        if "height" in subj:
            sc.height = _check_range("subject.height", _check_type("subject.height", subj["height"], "float"), 1.6, 1.9)

    plant = _table("plant", data.get("plant", {}))
    table = _plant_table()
    for k, v in plant.items():
        if k in SUBJECT_KEYS:
            raise InputError(f"plant.{k}", v, "set in [subject]", "the subject is configured in [subject]")
        if k not in table:
            raise InputError(f"plant.{k}", v, "a KafPlant parameter (docs/fmus.md)", "unknown key")
        sc.plant[k] = _check_fmu_param(f"plant.{k}", v, table[k])

    ctrl = _table("controller", data.get("controller", {}))
    ctable = _controller_table()
    from kafsim.fmus.controller.params import PRESETS as GAIN_PRESETS
    for k, v in ctrl.items():
        p = f"controller.{k}"
        if k == "gains":
            sc.gains = _check_choice(p, _check_type(p, v, "str"), tuple(GAIN_PRESETS))
            continue
        if k in DERIVED_CONTROLLER:
            raise InputError(p, v, f"set through {DERIVED_CONTROLLER[k]}", "derived, so board and firmware agree")
        if k not in ctable:
            raise InputError(p, v, "a controller parameter (docs/controller.md) or gains", "unknown key")
        par = ctable[k]
        val = _check_type(p, v, "int" if par.ctype == "int32" else "float")
        sc.controller[k] = _check_range(p, val, par.lo, par.hi)

    q = _table("quantisation", data.get("quantisation", {}))
    board = _board_table()
    _no_unknown("quantisation", q, {"enabled", "encoders", "adc", "pwm", "adc_noise_sd", "seed", *board})
    on = _check_type("quantisation.enabled", q.get("enabled", True), "bool")
    noise = _check_range("quantisation.adc_noise_sd",
                         _check_type("quantisation.adc_noise_sd", q.get("adc_noise_sd", 0.0), "float"), 0.0, 1.0)
    tol = {k: _check_fmu_param(f"quantisation.{k}", v, board[k]) for k, v in q.items() if k in board}
    sc.quantisation = QuantisationConfig(
        encoders=_check_type("quantisation.encoders", q.get("encoders", on), "bool"),
        adc=_check_type("quantisation.adc", q.get("adc", on), "bool"),
        pwm=_check_type("quantisation.pwm", q.get("pwm", on), "bool"),
        adc_noise_sd=noise,
        seed=_check_range("quantisation.seed", _check_type("quantisation.seed", q.get("seed", 0), "int"), 0, 2**63 - 1),
        adc_noise_sd_ch=(tuple(tol.get(f"adc_noise_sd_{j}", noise) for j in MOTOR_JOINTS)
                         if any(k.startswith("adc_noise_sd_") for k in tol) else None),
        adc_gain_error=tuple(tol.get(f"adc_gain_error_{j}", 0.0) for j in MOTOR_JOINTS),
        adc_offset=tuple(tol.get(f"adc_offset_{j}", 0.0) for j in MOTOR_JOINTS),
        index_offset=tuple(tol.get(f"index_offset_{j}", 0) for j in ENC_JOINTS))

    faults = data.get("faults", [])
    if not isinstance(faults, list):
        raise InputError("faults", faults, "an array of tables [[faults]]")
    for i, f in enumerate(faults):
        p = f"faults[{i}]"
        _table(p, f)
        _no_unknown(p, f, {"kind", "t_s", "joint", "until_s", "counts", "bias_V", "voltage"})
        if "kind" not in f:
            raise InputError(f"{p}.kind", None, "one of " + ", ".join(FAULT_KINDS), "missing")
        kind = _check_choice(f"{p}.kind", _check_type(f"{p}.kind", f["kind"], "str"), FAULT_KINDS)
        if "t_s" not in f:
            raise InputError(f"{p}.t_s", None, "a time >= 0 s", "missing")
        t = _check_range(f"{p}.t_s", _check_type(f"{p}.t_s", f["t_s"], "float"), 0.0, None)
        until = None
        if "until_s" in f:
            until = _check_range(f"{p}.until_s", _check_type(f"{p}.until_s", f["until_s"], "float"), t, None, lo_open=True)
        joint = None
        if kind != "supply_drop":
            joints = ENC_JOINTS if kind in ("stuck_encoder", "encoder_jump") else MOTOR_JOINTS
            if "joint" not in f:
                raise InputError(f"{p}.joint", None, "one of " + ", ".join(joints), "missing")
            joint = _check_choice(f"{p}.joint", _check_type(f"{p}.joint", f["joint"], "str"), joints)
        counts = _check_type(f"{p}.counts", f.get("counts", 0), "int")
        if kind == "encoder_jump" and counts == 0:
            raise InputError(f"{p}.counts", counts, "a non-zero number of counts")
        bias = _check_type(f"{p}.bias_V", f.get("bias_V", 0.0), "float")
        volt = _check_range(f"{p}.voltage", _check_type(f"{p}.voltage", f.get("voltage", 0.0), "float"), 0.0, 46.0)
        sc.faults.append(Fault(kind, t, joint, until, counts, bias, volt))
    return sc


def load_scenario(name_or_path: str) -> Scenario:
    """A preset name (``scenarios/<name>.toml``) or a path to a TOML file."""
    p = Path(name_or_path)
    if not p.suffix and (SCENARIO_DIR / f"{name_or_path}.toml").is_file():
        p = SCENARIO_DIR / f"{name_or_path}.toml"
    if not p.is_file():
        raise InputError("scenario", name_or_path,
                         f"a preset ({', '.join(preset_names())}) or an existing TOML file")
    return parse_scenario(p.read_text(), p.stem, p)
