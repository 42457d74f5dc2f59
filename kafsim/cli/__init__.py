"""The ``kafsim`` command line.

Each subcommand lives in its own module under :mod:`kafsim.cli.commands` and exposes
``register(subparsers)``, which adds its parser and sets ``func(args) -> int`` (the exit status).
Bad input raises :class:`kafsim.errors.InputError`: one line on stderr, exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from kafsim.errors import KafsimError

__all__ = ["main", "COMMAND_MODULES"]

#: subcommand modules, in the order ``kafsim --help`` lists them
COMMAND_MODULES = [
    "kafsim.cli.commands.run",
    "kafsim.cli.commands.torques",
    "kafsim.cli.commands.build_fmus",
    "kafsim.cli.commands.view",
    "kafsim.cli.commands.inspect",
    "kafsim.cli.commands.recover",
    "kafsim.cli.commands.device",
    "kafsim.cli.commands.optimize_axis",
    "kafsim.cli.commands.export_controller",
    "kafsim.cli.commands.test",
    "kafsim.cli.commands.sweep",
    "kafsim.cli.commands.identify",
    "kafsim.cli.commands.tune",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="kafsim",
        description="Co-simulation and HIL toolkit for the 4-DOF knee and ankle-foot "
                    "rehabilitation robot (Alipour et al.).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a command still being written
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()           # a closed pipe shows here, not in Python's flush at exit
        return code
    except KafsimError as exc:
        print(f"kafsim {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"kafsim {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return _stdout_closed()


#: exit status when the reader of stdout went away (``kafsim run | head -1``): 1, as in the Python docs'
#: recipe and as rich's console exits when its table meets the closed pipe
EXIT_BROKEN_PIPE = 1


def _stdout_closed() -> int:
    """The pipe on stdout was closed by its reader: end quietly, as ``cat file | head -1`` does.

    Python would print a BrokenPipeError traceback when it flushes stdout at exit; pointing stdout
    at /dev/null first makes that flush a no-op (the recipe of the Python docs, "Note on SIGPIPE")."""
    import os
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return EXIT_BROKEN_PIPE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
