"""How much simulated time a session loses when it is killed (SIGKILL) at a random moment.

Real sessions (the default paper-sim session, a few with the step kernel off) run in processes
forked from one prepared "zygote" process (kafsim imported, FMUs built), so a kill costs a fork
and an FMU instantiation, not an interpreter start-up. Each session's recorder publishes the time of
the last tick handed to it in a small memory-mapped file, written just *before* each
``record_block`` call (the strictest reading: a tick counts as handed once the call starts), which
survives the kill. The controller of the experiment draws a random moment of simulated time in the
middle of the session, waits until the session has got there (the simulation is running, start-up
is over), then a further random 0-3 ms of wall time (several blocks of ticks, so the kill lands at
any phase of the hand-over, the writing and the stepping), and kills it. Then ``recover_file``
rebuilds the file, and the loss is

    loss = last tick handed to the recorder - last tick in the recovered recording.

Every recovered recording must be a clean prefix of an un-killed run of the same session
(bit-identical joint states: sessions are deterministic) and end with the "recording recovered"
event. The promise (docs/recording.md, ``kafsim recover --help``) is a loss of at most
``CRASH_LOSS_BOUND_NS`` = 100 ms.

Usage::

    .venv/bin/python benchmarks/crash_loss.py [--kills 40] [--seed 1] [--write-doc]

``--write-doc`` writes the figures into docs/recording.md (generated block ``recording-crash-loss``).
tests/test_recording_crash.py runs the same experiment with 20 kills.
"""

from __future__ import annotations

import argparse
import json
import mmap
import os
import random
import signal
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["Kill", "CrashExperiment", "kill_sessions", "summarise_losses", "main"]

REPO = Path(__file__).resolve().parent.parent

#: simulated seconds of each killed session (short: 20 kills must cost seconds, not minutes)
SESSION_S = 4.0
#: kills land between these fractions of the session (never in start-up, never after the end)
KILL_WINDOW = (0.1, 0.9)
#: and up to this much wall time after the session reached the moment drawn
MAX_DELAY_S = 0.003

# The zygote: prepares everything once, then forks one session per command line on stdin
# ("run <kernel 0|1> <mcap path> <progress path>"), answers "pid <pid>", and later
# "exit <pid> <status>" when that session has ended (killed or not).
_ZYGOTE = r"""
import json, mmap, os, struct, sys
from pathlib import Path
duration = float(sys.argv[1])
from kafsim.fmus.rig import build_all
from kafsim.orchestrator.scenario import load_scenario
from kafsim.sessions import run_session
from kafsim.sessions.recorder import open_recorder
build_all()
sc = load_scenario("paper-sim")

def session(kernel, path, progress):
    os.environ["KAFSIM_STEP_KERNEL"] = kernel
    with open(progress, "r+b") as f:
        mm = mmap.mmap(f.fileno(), 16)
    rec, _ = open_recorder(path, sc)
    inner = rec.record_block

    def record_block(t_ns, rows):
        mm[0:8] = struct.pack("<q", int(t_ns[-1]))      # handed over: published before the call
        inner(t_ns, rows)
    rec.record_block = record_block
    mm[8:16] = struct.pack("<q", 1)                     # start-up done, the simulation starts
    res = run_session(sc, duration_s=duration, recorder=rec)
    rec.close()
    os._exit(0 if res.error is None else 1)

print("ready", flush=True)
for line in sys.stdin:
    cmd = line.split()
    if not cmd:
        continue
    if cmd[0] == "quit":
        break
    _, kernel, path, progress = cmd
    pid = os.fork()
    if pid == 0:
        try:
            session(kernel, path, progress)
        finally:
            os._exit(2)
    print(f"pid {pid}", flush=True)
    _, status = os.waitpid(pid, 0)
    print(f"exit {pid} {status}", flush=True)
"""


@dataclass
class Kill:
    """One killed session."""

    target_ns: int          #: the moment drawn (simulated time)
    handed_ns: int          #: last tick handed to the recorder when the process died
    recovered_ns: int       #: last tick of /joint_states/measured in the recovered recording
    kernel: bool            #: the step kernel ran the session (else Python steps)
    path: Path              #: the killed recording
    recovered: Path         #: what recover_file made of it

    @property
    def loss_ns(self) -> int:
        return self.handed_ns - self.recovered_ns


class CrashExperiment:
    """A zygote process that forks sessions to be killed (use as a context manager)."""

    def __init__(self, workdir: Path, duration_s: float = SESSION_S):
        self.workdir = Path(workdir)
        self.duration_s = duration_s
        env = dict(os.environ)
        self.proc = subprocess.Popen([sys.executable, "-c", _ZYGOTE, repr(duration_s)], cwd=self.workdir,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
        line = self.proc.stdout.readline()
        if line.strip() != "ready":
            raise RuntimeError(f"the crash-test zygote did not start (exit {self.proc.wait()})")

    def __enter__(self) -> "CrashExperiment":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.flush()
                self.proc.wait(timeout=30)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()

    def _start(self, kernel: bool, path: Path, progress: Path) -> int:
        progress.write_bytes(struct.pack("<qq", -1, 0))
        self.proc.stdin.write(f"run {int(kernel)} {path} {progress}\n")
        self.proc.stdin.flush()
        word, pid = self.proc.stdout.readline().split()
        assert word == "pid", word
        return int(pid)

    def _wait_exit(self, pid: int) -> int:
        word, got, status = self.proc.stdout.readline().split()
        assert word == "exit" and int(got) == pid, (word, got)
        return int(status)

    def run(self, name: str, kernel: bool = True) -> Path:
        """Run one session to its end (not killed); returns its recording."""
        path, progress = self.workdir / f"{name}.mcap", self.workdir / f"{name}.progress"
        pid = self._start(kernel, path, progress)
        status = self._wait_exit(pid)
        if status != 0:
            raise RuntimeError(f"the reference session failed (wait status {status})")
        return path

    def kill_at(self, name: str, target_ns: int, kernel: bool = True, delay_s: float = 0.0,
                timeout_s: float = 120.0) -> tuple[Path, int]:
        """Start a session, SIGKILL it ``delay_s`` of wall time after it has handed over the tick at
        ``target_ns``; returns (recording, last tick handed)."""
        path, progress = self.workdir / f"{name}.mcap", self.workdir / f"{name}.progress"
        pid = self._start(kernel, path, progress)
        with open(progress, "rb") as f:
            mm = mmap.mmap(f.fileno(), 16, access=mmap.ACCESS_READ)
            deadline = time.monotonic() + timeout_s
            try:
                while struct.unpack_from("<q", mm, 0)[0] < target_ns:
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"session {name} never reached t = {target_ns * 1e-9:.3f} s")
                    time.sleep(0.0002)
                until = time.perf_counter() + delay_s
                while time.perf_counter() < until:
                    pass
                os.kill(pid, signal.SIGKILL)
            finally:
                status = self._wait_exit(pid)
            handed = struct.unpack_from("<q", mm, 0)[0]
            started = struct.unpack_from("<q", mm, 8)[0]
            mm.close()
        if not (os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL):
            raise RuntimeError(f"session {name} was not killed (wait status {status}): it ended first")
        if started != 1:
            raise RuntimeError(f"session {name} was killed in start-up")
        return path, handed


def kill_sessions(workdir: Path, kills: int = 20, seed: int = 1, duration_s: float = SESSION_S,
                  python_steps_every: int = 4, progress=None) -> tuple[list[Kill], Path]:
    """Kill ``kills`` sessions at random moments; returns the kills and the un-killed reference run.

    Every ``python_steps_every``-th session runs with the step kernel off (Python steps).
    """
    from kafsim.orchestrator.recording.reader import read_recording
    from kafsim.orchestrator.recording.recovery import recover_file
    rng = random.Random(seed)
    lo, hi = (int(f * duration_s * 1e9) for f in KILL_WINDOW)
    out = []
    workdir = Path(workdir)
    with CrashExperiment(workdir, duration_s) as ex:
        reference = ex.run("reference")
        for k in range(kills):
            kernel = not (python_steps_every and k % python_steps_every == python_steps_every - 1)
            target = rng.randrange(lo, hi) // 1_000_000 * 1_000_000
            path, handed = ex.kill_at(f"kill{k:02d}", target, kernel=kernel, delay_s=rng.uniform(0.0, MAX_DELAY_S))
            rep = recover_file(path)
            meas = read_recording(rep.output).joint_states("/joint_states/measured")
            end = int(meas.t_ns[-1]) if len(meas.t_ns) else -1
            out.append(Kill(target, handed, end, kernel, path, rep.output))
            if progress:
                progress(out[-1])
    return out, reference


def summarise_losses(kills: list[Kill]) -> dict:
    """max, median, min loss (ms) and how many exceed the bound."""
    from kafsim.orchestrator.recording.session import CRASH_LOSS_BOUND_NS
    loss = np.array([k.loss_ns for k in kills], dtype=np.int64) * 1e-6
    return {"kills": len(kills), "max_ms": float(loss.max()), "median_ms": float(np.median(loss)),
            "min_ms": float(loss.min()), "bound_ms": CRASH_LOSS_BOUND_NS * 1e-6,
            "over_bound": int(np.sum(loss > CRASH_LOSS_BOUND_NS * 1e-6)),
            "python_steps": sum(not k.kernel for k in kills)}


def _doc_block(s: dict, seed: int) -> str:
    return (f"| kills | loss max | median | min | over {s['bound_ms']:.0f} ms |\n|---|---|---|---|---|\n"
            f"| {s['kills']} ({s['python_steps']} with Python steps) | {s['max_ms']:.0f} ms | "
            f"{s['median_ms']:.0f} ms | {s['min_ms']:.0f} ms | {s['over_bound']} |\n\n"
            f"{SESSION_S:g} s paper-sim sessions, killed between {KILL_WINDOW[0] * SESSION_S:g} s and "
            f"{KILL_WINDOW[1] * SESSION_S:g} s of simulated time (seed {seed}); loss = last tick handed to "
            f"the recorder - last tick recovered.")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--kills", type=int, default=40)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--write-doc", action="store_true", help="write the figures into docs/recording.md")
    p.add_argument("--json", help="write every kill as JSON")
    args = p.parse_args(argv)
    sys.path.insert(0, str(REPO / "benchmarks"))
    import docblocks
    machine = docblocks.machine_state()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        kills, _ = kill_sessions(Path(tmp), args.kills, args.seed, progress=lambda k: print(
            f"  killed at {k.handed_ns * 1e-9:7.3f} s ({'kernel' if k.kernel else 'Python steps'}): "
            f"recovered to {k.recovered_ns * 1e-9:7.3f} s, lost {k.loss_ns * 1e-6:5.1f} ms", flush=True))
        s = summarise_losses(kills)
        if args.json:
            Path(args.json).write_text(json.dumps([{"target_ns": k.target_ns, "handed_ns": k.handed_ns,
                                                    "recovered_ns": k.recovered_ns, "kernel": k.kernel}
                                                   for k in kills], indent=1))
    print(f"{s['kills']} kills in {time.perf_counter() - t0:.1f} s: loss max {s['max_ms']:.1f} ms, "
          f"median {s['median_ms']:.1f} ms, min {s['min_ms']:.1f} ms; {s['over_bound']} over the "
          f"{s['bound_ms']:.0f} ms bound ({machine[0]} machine: {machine[1]})")
    if args.write_doc:
        print(f"wrote {docblocks.write_block('recording-crash-loss', _doc_block(s, args.seed), machine)}")
    return 0 if s["over_bound"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
