"""The generated parts of docs/protocol.md: the parameter table CONFIG addresses, and the layout string
with its hash (what a third party needs to build HELLO and CONFIG without reading this code).

    python -m kafsim.hw_bridge.protocol_doc        rewrite both blocks of docs/protocol.md

Both are ``exact`` blocks of ``benchmarks/docblocks.py``: tests/test_docs_generated.py renders them
again and requires the same text, so the document follows every change of the table or a layout.
"""

from __future__ import annotations

import sys

from . import protocol as P
from kafsim.fmus.controller.params import PARAMS

__all__ = ["params_table", "layout_block", "main"]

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


def main(argv=None) -> int:
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent.parent / "benchmarks"))
    import docblocks
    for bid, body in (("protocol-params", params_table()), ("protocol-layout", layout_block())):
        print(f"wrote {docblocks.write_block(bid, body)}: {bid}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
