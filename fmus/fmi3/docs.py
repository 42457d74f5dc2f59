"""The FMI 3.0 variable tables of docs/fmus.md (generated block ``fmi3-variables``).

``python -m kafsim.fmus.fmi3.docs`` rewrites the block; it is an ``exact`` block of
benchmarks/docblocks.py, so tests/test_docs_generated.py renders it again and requires the same text.
"""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["tables", "main"]


def tables() -> str:
    from kafsim.fmus.fmi3.builder import FMI3_TYPES, TIME_VR, value_references3
    from kafsim.fmus.fmu_builder import value_references
    from kafsim.fmus.rig import specs
    out = []
    for mid, spec in specs().items():
        vr3, vr2 = value_references3(spec), value_references(spec)
        out += [f"#### {mid} (FMI 3.0)", "",
                "| name | causality | FMI 3.0 type | vr (3.0) | unit | FMI 2.0 type | vr (2.0) |",
                "|---|---|---|---|---|---|---|",
                f"| `time` | independent | Float64 | {TIME_VR} | s | (implicit) | |"]
        for v in spec.variables:
            unit = v.unit if v.type == "Real" and v.unit else ""
            out.append(f"| `{v.name}` | {v.causality} | {FMI3_TYPES[v.type]} | {vr3[v.name]} | {unit} | {v.type} | "
                       f"{vr2[v.name][1]} |")
        out.append("")
    return "\n".join(out).strip()


def main(argv=None) -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    import docblocks
    print(f"wrote {docblocks.write_block('fmi3-variables', tables())}: fmi3-variables")
    return 0


if __name__ == "__main__":
    sys.exit(main())
