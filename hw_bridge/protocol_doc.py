"""The generated parts of docs/protocol.md: the parameter table CONFIG addresses, the layout string
with its hash (what a third party needs to build HELLO and CONFIG without reading this code), how the
PC splits the parameter set into CONFIG frames, and START's cross-parameter rules.

    python -m kafsim.hw_bridge.protocol_doc        rewrite the blocks of docs/protocol.md

All are ``exact`` blocks of ``benchmarks/docblocks.py``: tests/test_docs_generated.py renders them
again and requires the same text, so the document follows every change of the table or a layout.
"""

from __future__ import annotations

import sys

import math

from kafsim.fmus.controller.param_rules import RULES
from kafsim.fmus.controller.params import BY_NAME, PARAMS

from . import protocol as P
from .serial_slave import SerialControllerSlave

__all__ = ["params_table", "layout_block", "config_frames_block", "start_rules_block", "main"]

COMMAND = "python -m kafsim.hw_bridge.protocol_doc"


def _num(p, v) -> str:
    if p.ctype == "int32":
        return str(int(v))
    return repr(float(v))


def params_table() -> str:
    """Every controller parameter in CONFIG index order: type, unit, default, allowed range."""
    lines = [f"{len(PARAMS)} parameters. `type`: D = `double`, sent as `f64`; I = `int32`, sent as `i64`. "
             "`min` and `max` are inclusive; the board's core checks them at START (ERROR `PARAM_INIT`). "
             "Numbers are the exact values (shortest decimal that reads back as the same `f64`).",
             "",
             "| index | name | type | unit | default | min | max |",
             "|---|---|---|---|---|---|---|"]
    for i, p in enumerate(PARAMS):
        lines.append(f"| {i} | `{p.name}` | {'D' if p.ctype == 'double' else 'I'} | {p.unit} | {_num(p, p.default)} | "
                     f"{_num(p, p.lo)} | {_num(p, p.hi)} |")
    return "\n".join(lines)


def _split(s: str, seps: str = ";,") -> list[str]:
    out, cur = [], ""
    for ch in s:
        cur += ch
        if ch in seps:
            out.append(cur)
            cur = ""
    if cur:
        out.append(cur)
    return out


def layout_block() -> str:
    """The exact string that is hashed, its FNV-1a-32, and test vectors of the hash."""
    s = P.layout_string()
    vectors = [("", P.fnv1a32(b"")), ("a", P.fnv1a32(b"a")), ("kafsim-proto/1", P.fnv1a32(b"kafsim-proto/1"))]
    return "\n".join([
        f"The layout string of this version, {len(s)} ASCII characters, shown split after every `;` and `,`: "
        "join the lines with nothing between them (no spaces, no line ends).",
        "",
        "```",
        *_split(s),
        "```",
        "",
        f"Its layout hash: **`{P.layout_hash():#010x}`** (sent as the u32 `{P.layout_hash()}`).",
        "",
        "FNV-1a-32 test vectors: " + ", ".join(f'`"{t}"` -> `{h:#010x}`' for t, h in vectors) + ".",
    ])


def config_frames_block() -> str:
    """How many CONFIG frames the PC sends for the table, and why that many entries a frame."""
    n, per = len(PARAMS), SerialControllerSlave.CONFIG_PER_FRAME
    frames = math.ceil(n / per)
    frame_bytes = 3 + 10 * per + 5
    big = P.MAX_PAYLOAD + 5
    survive = lambda nbytes: 0.99 ** nbytes  # noqa: E731  (1 % of the bytes corrupted, independently)
    return (f"The PC (`SerialControllerSlave.setup`) sends the **whole parameter set** every session: the "
            f"table's defaults overridden by the session's parameters, every index in table order, in frames "
            f"of **{per} entries** (`SerialControllerSlave.CONFIG_PER_FRAME`), so **{frames} frames** for the "
            f"{n} parameters (the last with {n - (frames - 1) * per}), each acknowledged before the next. "
            f"Small frames survive a noisy link far better: with 1 % of the bytes corrupted, a {big}-byte "
            f"frame arrives intact {100 * survive(big):.0f} % of the time, a {frame_bytes}-byte frame of "
            f"{per} entries {100 * survive(frame_bytes):.0f} %. So the board's result never depends on its own "
            f"defaults or on an earlier session.")


def _show(name: str, v) -> str:
    p = BY_NAME[name]
    text = f"`{name} = {_num(p, v)}`"
    if p.unit == "rad" and v:
        text += f" ({math.degrees(v):.4g} deg)"
    return text


def start_rules_block() -> str:
    """Every rule kaf_ctrl_init applies after the ranges (fmus/controller/param_rules.py)."""
    lines = [f"{len(RULES)} rules, applied at START after every parameter's range, in this order; the first "
             "that fails is answered with ERROR `PARAM_INIT`, the core's message as text (`\"<name> = <value> is "
             "not allowed: ...\"`) and as `detail` the index of the parameter it names. **Which one it names:** "
             "of the parameters listed for the rule, in that order, the first whose value differs from its "
             "default (so the one a client changed), or the first of all if none does. For the ROM rules the "
             "list is, for the state that left the ROM: the parameters that give its value, then the limit it "
             "crossed (`rom_min_j` below the ROM, `rom_max_j` above), then `rom_scale_start`, `rom_scale_step` "
             "and `n_cycles` (cpm). The examples are values set alone on the defaults (for the sine rules "
             "together with `mode = 1`); each is refused with the `detail` shown "
             "(`tests/test_protocol_conformance.py` sends them to the emulated board; "
             "`tests/test_param_rules.py` checks this list against the C over sweeps of every parameter).",
             "",
             "| # | rule | parameters, in the order one is named | refused examples | `detail` names |",
             "|---|---|---|---|---|"]
    for k, r in enumerate(RULES, 1):
        ex = "; ".join(", ".join(_show(n, v) for n, v in o.items()) for o, _ in r.examples)
        named = "; ".join(f"`{n}` ({[p.name for p in PARAMS].index(n)})" for _, n in r.examples)
        lines.append(f"| {k} | {r.text} | {', '.join(f'`{n}`' for n in r.params)} | {ex} | {named} |")
    return "\n".join(lines)


BLOCKS = {"protocol-params": params_table, "protocol-layout": layout_block,
          "protocol-config-frames": config_frames_block, "protocol-start-rules": start_rules_block}


def main(argv=None) -> int:
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent.parent / "benchmarks"))
    import docblocks
    for bid, body in ((bid, f()) for bid, f in BLOCKS.items()):
        print(f"wrote {docblocks.write_block(bid, body)}: {bid}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
