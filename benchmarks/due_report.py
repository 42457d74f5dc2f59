"""The Arduino Due firmware's size table of docs/hil.md (generated block ``due-build``).

``make due`` runs this: it builds the firmware against the Arduino SAM core (``--core PATH`` or
``$KAFSIM_SAM_CORE``) into ``build/due`` (``kafsim device build --target due`` does the same build)
and writes the block. The block is ``pinned``: the sizes are deterministic for one compiler and one
core, so the block records the compiler and the core's version in its text and the sha256 of the
sources in its header; tests/test_due_build.py builds again in CI and requires the same table when
the compiler and the core are the ones the block names.

Usage::

    .venv/bin/python benchmarks/due_report.py [--core PATH] [--out DIR] [--no-write]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import docblocks  # noqa: E402

BLOCK = "due-build"


def render(build) -> str:
    """The block's body for a :class:`~kafsim.hw_bridge.due_build.DueBuild`."""
    from kafsim.hw_bridge import due_build as D
    props = D.read_properties(build.core / "platform.txt")
    version = props.get("version", "?")
    checked = (f", the checked copy: commit {D.VENDORED_CORE['commit'][:12]} of {D.VENDORED_CORE['date']}"
               if version == D.VENDORED_CORE["platform_version"] else "")
    s = build.sizes
    chain = " -> ".join(f"`{f}`" for f in s.stack_path)
    return "\n".join([
        f"Toolchain: {build.toolchain}; Arduino SAM core {props.get('name', '?')} {version}{checked}; board "
        f"`{D.BOARD}`; platform.txt's recipes, the C core with the PIL's flags, linked with `flash.ld`, "
        f"libsam and `-Wl,--unresolved-symbols=report-all`.",
        "",
        D.size_table(build),
        "",
        D.component_table(build),
        "",
        f"Deepest stack (static bound, bytes of each frame from `-fstack-usage`, an interrupt on top): {chain}.",
    ])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--core", default=None, help="folder of the Arduino SAM core (default $KAFSIM_SAM_CORE)")
    ap.add_argument("--out", default=str(docblocks.REPO / "build" / "due"), help="build folder (default build/due)")
    ap.add_argument("--no-write", action="store_true", help="print the block, do not write docs/hil.md")
    args = ap.parse_args(argv)
    from kafsim.hw_bridge import due_build as D
    from kafsim.errors import KafsimError
    try:
        build = D.build_due(args.core, args.out)
    except KafsimError as exc:
        print(f"due_report: {exc}", file=sys.stderr)
        return exc.exit_code
    body = render(build)
    print(f"{build.elf}\n{build.bin}\n{build.map}\n\n{body}")
    if not args.no_write:
        print(docblocks.write_block(BLOCK, body))
    return 0


if __name__ == "__main__":
    sys.exit(main())
