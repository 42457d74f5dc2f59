"""START's cross-parameter rules (issue 22, point 19): the documented list against the C core.

fmus/controller/param_rules.py states every rule ``kaf_ctrl_init`` applies beyond the ranges and
predicts which parameter its message names; docs/protocol.md is generated from it. Here the
prediction meets the C (the same code the board, the FMU and QEMU run) on every documented example,
on a sweep of every parameter alone over its whole range, and on random combinations near the
defaults: a rule in the C that the list lacks (or states differently) is refused by one and not the
other, or names another parameter.
"""

from __future__ import annotations

import math
import random

import pytest

from kafsim.fmus.controller.params import BY_NAME, DEFAULTS, PARAMS
from kafsim.fmus.controller.core_binding import ControllerCore, CoreParamError
from kafsim.fmus.controller.param_rules import RULES, first_violation


def c_verdict(overrides: dict) -> str | None:
    """The parameter the C core names when it refuses the set, None when it accepts it."""
    try:
        ControllerCore(overrides)
    except CoreParamError as e:
        return e.c_message.split(" = ", 1)[0]
    return None


def predicted(overrides: dict) -> str | None:
    v = first_violation(overrides)
    return None if v is None else v[1]


def _value(p, x):
    return int(round(x)) if p.ctype == "int32" else float(x)


def test_every_documented_example_breaks_its_rule_and_names_what_was_changed():
    assert len(RULES) >= 25
    for rule in RULES:
        assert rule.examples, rule.id
        for overrides, named in rule.examples:
            assert first_violation(overrides)[0] == rule.id, (rule.id, overrides)
            assert named in overrides and named != "mode", (rule.id, overrides)   # the changed one
            assert all(BY_NAME[k].lo <= v <= BY_NAME[k].hi for k, v in overrides.items())  # in range
            assert c_verdict(overrides) == named, (rule.id, overrides)


def test_defaults_and_presets_pass_every_rule():
    assert first_violation({}) is None and c_verdict({}) is None
    assert first_violation({"mode": 1}) is None and c_verdict({"mode": 1}) is None


def _sweep(p):
    lo, hi, d = p.lo, p.hi, p.default
    xs = [lo, hi, *(lo + (hi - lo) * k / 40 for k in range(1, 40))]
    for f in (1e-3, 0.01, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0):
        scale = abs(d) if d else 1.0
        xs += [d + f * scale, d - f * scale, d * (1 + f), d / (1 + f)]
    out = sorted({_value(p, x) for x in xs if lo <= x <= hi and math.isfinite(x)})
    return out


@pytest.mark.parametrize("name", [p.name for p in PARAMS])
def test_each_parameter_alone_over_its_range_c_and_the_list_agree(name):
    p = BY_NAME[name]
    for mode in (0, 1):
        for x in _sweep(p):
            o = {name: x} if name == "mode" else {"mode": mode, name: x}
            assert c_verdict(o) == predicted(o), (o, first_violation(o))


def test_random_combinations_near_the_defaults_c_and_the_list_agree():
    """Two to five parameters moved together (the rules relate pairs and the reference's states);
    drawn around the defaults, where the rules bite, within each range."""
    rng = random.Random(20261224)
    related = sorted({n for r in RULES for n in r.params})
    refused = set()
    for _ in range(3000):
        names = rng.sample(related, rng.randint(2, 5))
        o = {"mode": rng.choice((0, 0, 1))}
        for n in names:
            p = BY_NAME[n]
            scale = abs(p.default) if p.default else (p.hi - p.lo) / 20
            x = min(p.hi, max(p.lo, p.default + rng.gauss(0.0, 0.6) * scale))
            o[n] = _value(p, x)
        got = c_verdict(o)
        assert got == predicted(o), (o, first_violation(o))
        if got:
            refused.add(first_violation(o)[0])
    # the draws do reach most rules (not a test that passes because nothing is ever refused)
    assert len(refused) >= 20, sorted(refused)


def test_a_changed_default_is_what_the_message_names():
    """Both orders of a pair: the parameter that differs from its default is named."""
    assert c_verdict({"rom_min_theta": 1.6}) == "rom_min_theta"
    assert c_verdict({"rom_max_theta": -1.0}) == "rom_max_theta"
    assert c_verdict({"supply_voltage": 24.0}) == "supply_voltage"          # not supply_voltage_max
    assert c_verdict({"supply_voltage": 24.0, "supply_voltage_max": 20.0}) == "supply_voltage"
    assert c_verdict({"rom_max_theta": math.radians(70)}) == "rom_max_theta"  # not theta_extended
    assert c_verdict({"cal_time": 0.01}) == "cal_time"                       # not cal_settle_time
    assert DEFAULTS["cal_settle_time"] == 0.02
