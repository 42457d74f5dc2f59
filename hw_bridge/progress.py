"""Waiting on a child process by its progress, not by a short timeout (issue 21).

A board process (the emulator, QEMU) started on a busy machine may take far longer than on an
idle one to boot, print its pty path or answer: two cores both busy with other work give it a
fraction of a CPU. Whether it is still getting somewhere is known, though: it is alive, and it
prints lines, or its threads run or wait for a CPU (``/proc/PID/task/TID/stat`` and
``schedstat``). :class:`ProcessProgress` judges that, and a wait on a process gives up only when

- the process has exited (at once, with its status),
- it made no progress at all for ``stall_s`` (stopped, hung: neither output nor run nor wait), or
- the generous overall ``deadline_s`` passed (sized for two busy cores) although it kept running.

The C side of the board link applies the same rule to a silent board process during a session
(``link/kaf_link.c``, ``kaf_link_watch_process``).
"""

from __future__ import annotations

import os
import subprocess
import time

__all__ = ["BOOT_DEADLINE_S", "STALL_S", "ProcessProgress", "scheduler_ns", "communicate", "wait_exit"]

#: overall deadline of a wait on a process that keeps making progress (two busy cores)
BOOT_DEADLINE_S = 300.0
#: a process that neither printed nor ran nor waited for a CPU this long is stopped or hung
STALL_S = 30.0


def scheduler_ns(pid: int) -> tuple[int, bool] | None:
    """(run time + run-queue wait of all threads of ``pid``, ns; whether one is running or runnable),
    or None where the process is gone (or /proc does not tell: then every look counts as progress)."""
    task = f"/proc/{pid}/task"
    try:
        tids = os.listdir(task)
    except FileNotFoundError:
        return None
    except OSError:
        return 0, True
    total, running, seen = 0, False, 0
    for tid in tids:
        try:
            with open(f"{task}/{tid}/stat") as f:
                state = f.read().rpartition(")")[2].split()[0]
            with open(f"{task}/{tid}/schedstat") as f:
                run, wait = (int(x) for x in f.read().split()[:2])
        except (OSError, ValueError, IndexError):
            continue
        seen += 1
        total += run + wait
        running |= state == "R"
        if state == "Z" and len(tids) == 1:
            return None
    return (total, running) if seen else None


class ProcessProgress:
    """Is the child ``proc`` (a Popen) still getting somewhere? Call :meth:`output` when it printed
    something; :meth:`why_not` returns None while it is alive and progressing, else the reason."""

    def __init__(self, proc: subprocess.Popen, *, deadline_s: float = BOOT_DEADLINE_S, stall_s: float = STALL_S):
        self.proc = proc
        self.deadline_s = float(deadline_s)
        self.stall_s = float(stall_s)
        self.t0 = self._last = time.monotonic()
        self._sched = None

    def output(self) -> None:
        """The process printed something (or answered): progress."""
        self._last = time.monotonic()

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def why_not(self) -> str | None:
        rc = self.proc.poll()
        if rc is not None:
            return f"it exited with status {rc}"
        now = time.monotonic()
        got = scheduler_ns(self.proc.pid)
        if got is not None:
            total, running = got
            if running or self._sched is None or total > self._sched:
                self._last = now
            self._sched = total
        if now - self.t0 >= self.deadline_s:
            return f"not within {self.deadline_s:g} s, although it kept running"
        if now - self._last >= self.stall_s:
            return f"it made no progress for {self.stall_s:g} s (no output; it neither ran nor waited for a CPU)"
        return None

    def left(self, step: float = 0.5) -> float:
        """How long to wait for output before the next look."""
        return max(0.0, min(step, self.deadline_s - self.elapsed()))


def communicate(proc: subprocess.Popen, watch: ProcessProgress, what: str, error=RuntimeError) -> tuple[str, str]:
    """``proc.communicate()`` for as long as the process makes progress (see the module docstring);
    kills it and raises ``error(f"{what}: {reason}")`` otherwise."""
    while True:
        try:
            return proc.communicate(timeout=watch.left(1.0) or 0.01)
        except subprocess.TimeoutExpired:
            why = watch.why_not()
            if why is not None and proc.poll() is None:
                proc.kill()
                proc.communicate()
                raise error(f"{what}: {why}") from None


def wait_exit(proc: subprocess.Popen, *, deadline_s: float = 60.0, stall_s: float = 10.0) -> bool:
    """Wait for ``proc`` to exit (after a SIGTERM, say) while it makes progress, up to ``deadline_s``;
    True if it exited, False if it stalled or the deadline passed (the caller then kills it)."""
    watch = ProcessProgress(proc, deadline_s=deadline_s, stall_s=stall_s)
    while True:
        try:
            proc.wait(watch.left(0.2) or 0.01)
            return True
        except subprocess.TimeoutExpired:
            if watch.why_not() is not None:
                return proc.poll() is not None
