"""The rules the controller core applies to a parameter set when it starts (``kaf_ctrl_init``), beyond
each parameter's own range: the one list that docs/protocol.md ("START's cross-parameter rules") is
generated from.

The rules themselves are C (``validate()`` in ``fmus/controller/core/kaf_ctrl.c``: the board, the FMU, the emulator
and QEMU run that code). This module states them for people and predicts, for any parameter set,
the first rule the core refuses and the parameter its message and the board's ERROR ``detail``
name. tests/test_param_rules.py checks the prediction against the C over sweeps of every
parameter and random combinations, so a rule added to (or changed in) the C without this list
fails there; tests/test_protocol_conformance.py sends every documented example to the emulated
board and expects ERROR ``PARAM_INIT`` with the documented ``detail``.

**Which parameter a violated rule names.** A rule relates several parameters (``Rule.params``, in
order). The core names the first of them whose value differs from its default, i.e. one the user
changed; the first of all if none does. So ``rom_min_theta = 1.6`` alone is reported as
``rom_min_theta``, not as ``rom_max_theta``, and ``supply_voltage = 24`` alone as
``supply_voltage``, not as ``supply_voltage_max``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .params import BY_NAME, DEFAULTS, PARAMS

__all__ = ["Rule", "RULES", "first_violation", "blamed"]

JOINTS = ("theta", "phi", "alpha", "psi")
_SCALE = ("rom_scale_start", "rom_scale_step", "n_cycles")


@dataclass(frozen=True)
class Rule:
    """One rule of ``validate()``, in the order the core applies them.

    id: a short name; text: the rule (markdown); params: the parameters it relates, in the order the
    core picks the one to name; examples: parameter sets (overrides of the defaults) that break this
    rule first, each with the parameter named.
    """

    id: str
    text: str
    params: tuple[str, ...]
    examples: tuple[tuple[dict, str], ...] = field(default=())


def blamed(values: dict, names) -> str:
    """The parameter the core names: the first of ``names`` that differs from its default."""
    names = [n for n in names if n is not None]
    for n in names:
        if values[n] != DEFAULTS[n]:
            return n
    return names[0]


def _rel(rid, a, b, strict, unit="", why=""):
    """a < b (strict) or a <= b; a or b may be the constant 1 (a number)."""
    def show(x):
        return f"`{x}`" if isinstance(x, str) else f"{x:g}"
    text = f"{show(a)} {'<' if strict else '<='} {show(b)}{why}"
    return Rule(rid, text, tuple(x for x in (a, b) if isinstance(x, str))), (a, b, strict)


_RELATIONS = []
RULES_LIST: list[Rule] = []
for _j in JOINTS:
    RULES_LIST.append(Rule(f"enc_sign_{_j}", f"`enc_sign_{_j}` is +1 or -1 (not 0)", (f"enc_sign_{_j}",),
                           (({f"enc_sign_{_j}": 0}, f"enc_sign_{_j}"),)))
for _j in JOINTS:
    _r, _spec = _rel(f"rom_{_j}", f"rom_min_{_j}", f"rom_max_{_j}", True)
    RULES_LIST.append(_r)
    _RELATIONS.append((_r.id, _spec, True))
for _rid, _a, _b, _strict, _why in (
        ("driver_drop<supply", "driver_drop", "supply_voltage", True, ""),
        ("supply_min", "supply_voltage_min", "supply_voltage", False, ""),
        ("supply_max", "supply_voltage", "supply_voltage_max", False, ""),
        ("drop_min", "driver_drop_min", "driver_drop", False, ""),
        ("drop_max", "driver_drop", "driver_drop_max", False, ""),
        ("model_r_min", "model_r_min", 1.0, False, ""),
        ("model_r_max", 1.0, "model_r_max", False, ""),
        ("model_kt_min", "model_kt_min", 1.0, False, ""),
        ("model_kt_max", 1.0, "model_kt_max", False, ""),
        ("model_l_min", "model_l_min", 1.0, False, ""),
        ("model_l_max", 1.0, "model_l_max", False, ""),
        ("drop_max<supply_min", "driver_drop_max", "supply_voltage_min", True,
         " (the motor model needs a positive voltage at full duty)"),
        ("cal_settle", "cal_settle_time", "cal_time", True, ", when `cal_time` > 0")):
    _r, _spec = _rel(_rid, _a, _b, _strict, why=_why)
    RULES_LIST.append(_r)
    _RELATIONS.append((_rid, _spec, False))

_ENVELOPE_CPM = {
    "theta": "state A: `theta_flexed`; state B: `theta_flexed + s*(theta_extended - theta_flexed)`",
    "phi": "`s*phi_inversion` (A), `s*phi_eversion` (B)",
    "alpha": "eq. 18, `eq18_alpha_gain*phi + eq18_alpha_offset` at those phi",
    "psi": "eq. 18, `eq18_psi_gain*phi` at those phi",
}
_ENVELOPE_SINE = {"theta": "`0` and `2*sine_theta_amp`", "phi": "`+-sine_phi_amp`",
                  "alpha": "`+-sine_alpha_amp`", "psi": "`+-sine_psi_amp`"}
_CPM_CAUSE = {"theta": ("theta_extended", "theta_flexed"), "phi": ("phi_inversion", "phi_eversion"),
              "alpha": ("phi_inversion", "phi_eversion", "eq18_alpha_gain", "eq18_alpha_offset"),
              "psi": ("phi_inversion", "phi_eversion", "eq18_psi_gain")}
for _j in JOINTS:
    RULES_LIST.append(Rule(
        f"cpm_rom_{_j}",
        f"`mode` = 0 (cpm): {_j} of states A and B of the first and the last cycle (amplitude "
        f"`s = min(1, rom_scale_start + k*rom_scale_step)`, k = 0 and `n_cycles - 1`), {_ENVELOPE_CPM[_j]}, "
        f"lies within [`rom_min_{_j}`, `rom_max_{_j}`]",
        (*_CPM_CAUSE[_j], f"rom_min_{_j}", f"rom_max_{_j}", *_SCALE)))
for _j in JOINTS:
    RULES_LIST.append(Rule(
        f"sine_rom_{_j}",
        f"`mode` = 1 (sine, eq. 17): {_j} at phase 0 and pi, {_ENVELOPE_SINE[_j]}, lies within "
        f"[`rom_min_{_j}`, `rom_max_{_j}`]",
        (f"sine_{_j}_amp", f"rom_min_{_j}", f"rom_max_{_j}")))


# ---------------------------------------------------------------------------------------------
# the core's order, as predictions
def _range_violation(v: dict):
    for p in PARAMS:
        x = v[p.name]
        if not (p.lo <= x <= p.hi):                      # NaN fails both comparisons, as in C
            return "range", p.name
    return None


def _cpm_state(v, is_b, s):
    th = v["theta_flexed"] + s * (v["theta_extended"] - v["theta_flexed"]) if is_b else v["theta_flexed"]
    ph = s * (v["phi_eversion"] if is_b else v["phi_inversion"])
    return (th, ph, v["eq18_alpha_gain"] * ph + v["eq18_alpha_offset"], v["eq18_psi_gain"] * ph)


def _rom_scale(v, k):
    s = v["rom_scale_start"] + max(k, 0) * v["rom_scale_step"]
    return s if s < 1.0 else 1.0


def _envelope(v):
    lo = {j: v[f"rom_min_{j}"] for j in JOINTS}
    hi = {j: v[f"rom_max_{j}"] for j in JOINTS}

    def outside(j, q, cause, scale):
        if lo[j] <= q <= hi[j]:
            return None
        limit = f"rom_min_{j}" if q < lo[j] else f"rom_max_{j}"
        return blamed(v, [*cause, limit, *(_SCALE if scale else ())])

    if v["mode"] == 1:
        for c in (1.0, math.cos(math.pi)):
            a = v["sine_theta_amp"]
            q = (a * (1.0 - c), v["sine_phi_amp"] * c, v["sine_alpha_amp"] * c, v["sine_psi_amp"] * c)
            for j, qj in zip(JOINTS, q):
                who = outside(j, qj, [f"sine_{j}_amp"], False)
                if who:
                    return f"sine_rom_{j}", who
        return None
    last = v["n_cycles"] - 1 if v["n_cycles"] > 0 else 0
    for k in (0, last):
        s = _rom_scale(v, k)
        for is_b in (0, 1):
            q = _cpm_state(v, is_b, s)
            ph = "phi_eversion" if is_b else "phi_inversion"
            causes = {"theta": ["theta_extended", "theta_flexed"] if is_b else ["theta_flexed"],
                      "phi": [ph], "alpha": [ph, "eq18_alpha_gain", "eq18_alpha_offset"],
                      "psi": [ph, "eq18_psi_gain"]}
            for j, qj in zip(JOINTS, q):
                who = outside(j, qj, causes[j], True)
                if who:
                    return f"cpm_rom_{j}", who
    return None


def first_violation(overrides: dict) -> tuple[str, str] | None:
    """(rule id, the parameter named) of the first rule the core refuses for the defaults with
    ``overrides``, or None if it accepts them. Rule id ``"range"`` is a parameter's own range."""
    v = {**DEFAULTS, **overrides}
    bad = _range_violation(v)
    if bad:
        return bad
    for j in JOINTS:
        if v[f"enc_sign_{j}"] == 0:
            return f"enc_sign_{j}", f"enc_sign_{j}"
    for rid, (a, b, strict), _ in _RELATIONS:
        if rid == "cal_settle" and not v["cal_time"] > 0.0:
            continue
        va = v[a] if isinstance(a, str) else a
        vb = v[b] if isinstance(b, str) else b
        if not (va < vb if strict else va <= vb):
            return rid, blamed(v, [x for x in (a, b) if isinstance(x, str)])
    return _envelope(v)


def _examples() -> dict[str, tuple]:
    """Each rule's examples: one value set alone on the defaults (mode = 1 with it for the sine
    rules), for every parameter of the rule that can break it alone."""
    D = math.radians
    ex = {
        "driver_drop<supply": ({"supply_voltage": 1.0},),
        "supply_min": ({"supply_voltage_min": 12.5}, {"supply_voltage": 10.5}),
        "supply_max": ({"supply_voltage_max": 11.5}, {"supply_voltage": 14.0}),
        "drop_min": ({"driver_drop_min": 2.0}, {"driver_drop": 1.0}),
        "drop_max": ({"driver_drop_max": 1.5}, {"driver_drop": 3.5}),
        "model_r_min": ({"model_r_min": 1.2},), "model_r_max": ({"model_r_max": 0.9},),
        "model_kt_min": ({"model_kt_min": 1.05},), "model_kt_max": ({"model_kt_max": 0.95},),
        "model_l_min": ({"model_l_min": 1.1},), "model_l_max": ({"model_l_max": 0.9},),
        "drop_max<supply_min": ({"supply_voltage_min": 3.0},),
        "cal_settle": ({"cal_settle_time": 0.3}, {"cal_time": 0.01}),
        "cpm_rom_theta": ({"theta_flexed": D(-60)}, {"theta_extended": D(100)}, {"rom_max_theta": D(75)},
                          {"rom_min_theta": D(5)}),
        "cpm_rom_phi": ({"phi_inversion": D(65)}, {"phi_eversion": D(-65)}, {"rom_max_phi": D(15)},
                        {"rom_min_phi": D(-15)}),
        "cpm_rom_alpha": ({"eq18_alpha_gain": -3.5}, {"eq18_alpha_offset": 0.8}, {"rom_max_alpha": D(10)},
                          {"rom_min_alpha": D(-15)}),
        "cpm_rom_psi": ({"eq18_psi_gain": 3.0}, {"rom_max_psi": D(10)}, {"rom_min_psi": D(-10)}),
        "sine_rom_theta": ({"mode": 1, "sine_theta_amp": D(60)}, {"mode": 1, "rom_max_theta": D(85)},
                           {"mode": 1, "rom_min_theta": D(5)}),
        "sine_rom_phi": ({"mode": 1, "sine_phi_amp": D(65)}, {"mode": 1, "rom_max_phi": D(10)},
                         {"mode": 1, "rom_min_phi": D(-10)}),
        "sine_rom_alpha": ({"mode": 1, "sine_alpha_amp": D(-65)}, {"mode": 1, "rom_max_alpha": D(15)},
                           {"mode": 1, "rom_min_alpha": D(-15)}),
        "sine_rom_psi": ({"mode": 1, "sine_psi_amp": D(55)}, {"mode": 1, "rom_max_psi": D(5)},
                         {"mode": 1, "rom_min_psi": D(-5)}),
    }
    for j in JOINTS:
        ex[f"rom_{j}"] = ({f"rom_min_{j}": D(90)}, {f"rom_max_{j}": D(-80)})
    return ex


_EX = _examples()
RULES: tuple[Rule, ...] = tuple(
    Rule(r.id, r.text, r.params,
         r.examples or tuple((o, first_violation(o)[1]) for o in _EX[r.id]))
    for r in RULES_LIST)
assert all(BY_NAME.get(n) for r in RULES for n in r.params)
