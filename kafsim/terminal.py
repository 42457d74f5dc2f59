"""User-facing output helpers: atomic file writes, tables, figures, progress bars.

Files are written to a temporary sibling and renamed, so a failed run leaves nothing
half-written.
"""

from __future__ import annotations

import os
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_write_text", "atomic_path", "print_table", "save_figure", "progress", "kafsim_command"]


def kafsim_command() -> str:
    """How to run kafsim again, as the running one was started, for hints printed to the user
    (``view it: <this> view RUN.mcap``): a command that runs as printed, from the same folder.

    - started as a console script by path (``make run`` runs ``.venv/bin/kafsim``): that path;
    - started from PATH (``kafsim``): ``kafsim``;
    - ``python -m <module>``: this interpreter with ``-m`` and the module;
    - inside another program (tests, a notebook): the console script beside this interpreter if
      there is one, else ``kafsim``.
    """
    import shlex
    import shutil
    argv0 = sys.argv[0] if sys.argv else ""
    if Path(argv0).name in ("kafsim", "kafsim.exe"):
        if os.sep in argv0 or "/" in argv0:
            return shlex.quote(argv0)
        return "kafsim"
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is not None and spec.name.startswith("kafsim"):
        name = spec.name[: -len(".__main__")] if spec.name.endswith(".__main__") else spec.name
        return f"{shlex.quote(sys.executable)} -m {name}"
    here = Path(sys.executable).parent / "kafsim"
    if here.is_file() and os.access(here, os.X_OK) and shutil.which("kafsim") != str(here):
        return shlex.quote(str(here))
    return "kafsim"


@contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path next to ``path``; rename it to ``path`` if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual mode
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def print_table(title: str, header: list[str], rows: list[list[str]], file=None, left=()) -> None:
    """Print a table with rich (plain text when not a terminal). Numbers are right-aligned; the
    first column and the columns named in ``left`` (text) are left-aligned."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    for h in header:
        table.add_column(h, justify="left" if h == header[0] or h in left else "right")
    for r in rows:
        table.add_row(*[str(c) for c in r])
    # wide enough that no cell wraps (a pipe or a file has no terminal width to respect)
    cells = [header, *[[str(c) for c in r] for r in rows]]
    natural = sum(max(len(r[i]) for r in cells) + 3 for i in range(len(header))) + 1
    Console(file=file or sys.stdout, width=max(natural, len(title) + 4)).print(table)


def save_figure(path: str | Path, draw, size=(10, 7)) -> None:
    """Draw with ``draw(fig)`` and save a PNG atomically."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=size, layout="constrained")
    try:
        draw(fig)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
    finally:
        plt.close(fig)


@contextmanager
def progress(description: str, total: float, quiet: bool = False):
    """A rich progress bar on stderr; yields ``advance(n)``. Silent when quiet or not a terminal."""
    if quiet or not sys.stderr.isatty():
        yield lambda n=1: None
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TimeElapsedColumn, TimeRemainingColumn

    with Progress("[progress.description]{task.description}", BarColumn(),
                  "[progress.percentage]{task.percentage:>3.0f}%", TimeElapsedColumn(),
                  TimeRemainingColumn(), transient=True, console=Console(stderr=True)) as bar:
        task = bar.add_task(description, total=total)
        yield lambda n=1: bar.advance(task, n)
