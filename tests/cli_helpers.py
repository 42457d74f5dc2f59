"""Run the kafsim CLI as a user would: a subprocess with the installed interpreter."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def as_from_a_terminal():
    """``preexec_fn`` for a child that a test then stops with SIGINT, as Ctrl-C in a terminal would:
    SIGINT back to its default. A test run started as a background job (``make test &``, a CI runner
    that starts it so) inherits SIGINT ignored, and so would every child: Python keeps an ignored
    SIGINT ignored, and the Ctrl-C of the test would never arrive."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def kafsim(*args, timeout=300, env=None, cwd=None):
    """Run ``kafsim ARGS`` and return the CompletedProcess (text mode)."""
    e = dict(os.environ)
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "kafsim.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=e, cwd=cwd or REPO)


def assert_clean_input_error(proc, *words):
    """Exit status 2, one line on stderr naming ``words``, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
