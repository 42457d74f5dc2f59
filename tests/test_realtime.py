"""Real-time paced mode (issue 14): ``kafsim run --realtime``, the C pacer, the C board link.

Logic only: what is counted and reported, and that pacing really waits (a lower bound on the
elapsed time, which no load can break). How many deadlines a loaded machine misses is a benchmark
(benchmarks/bench_bridge.py), not a test.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import warnings

import pytest

from kafsim.orchestrator.realtime import Pacer
from kafsim.orchestrator.scenario import load_scenario
from kafsim.orchestrator.session import summarise
from kafsim.sessions import run_session

from .cli_helpers import REPO, kafsim


def _run(sc, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run_session(sc, **kw)


def test_pacer_waits_for_each_step_and_counts_late_and_missed_steps():
    p = Pacer(2_000_000, spin_us=100)          # 2 ms steps
    t0 = time.monotonic()
    for k in range(5):
        p.begin(k * 2_000_000)
        p.end(k * 2_000_000)
    assert time.monotonic() - t0 >= 0.008      # steps 1..4 began 2, 4, 6, 8 ms after step 0
    assert p.steps == 5
    p.begin(5 * 2_000_000)
    time.sleep(0.005)                          # a step that takes 5 ms misses its 2 ms deadline ...
    p.end(5 * 2_000_000)
    p.begin(6 * 2_000_000)                     # ... and the next one begins late
    p.end(6 * 2_000_000)
    st = p.stats()
    assert st["ticks"] == 7 and st["missed"] >= 1 and 5 * 2_000_000 in p.missed_at()   # (a stall may add others)
    assert st["late_us"]["max"] >= 2900        # step 6 was due at 12 ms, began after 15 ms
    assert st["late_us"]["median"] <= st["late_us"]["p99"] <= st["late_us"]["max"] + 1
    assert st["missed_fraction"] == st["missed"] / 7


def test_realtime_run_reports_in_the_summary_and_the_table(tmp_path):
    out = tmp_path / "s.json"
    r = kafsim("run", "paper-sim", "--duration", "0.3", "--realtime", "--no-record", "--quiet", "--summary-json", out)
    assert r.returncode == 0, r.stderr
    s = json.loads(out.read_text())
    assert s["wall_s"] >= 0.299                               # 300 steps of 1 ms, paced (unpaced: ~0.03 s)
    rt = s["realtime"]
    assert set(rt) == {"ticks", "missed", "missed_fraction", "late_us"}
    assert set(rt["late_us"]) == {"median", "p99", "max"}
    assert rt["ticks"] == s["steps"] == 300
    assert rt["missed_fraction"] == rt["missed"] / 300
    assert rt["late_us"]["median"] <= rt["late_us"]["p99"] <= rt["late_us"]["max"] + 1
    assert "Real-time pacing" in r.stdout and "late start median" in r.stdout
    assert any(e["text"].startswith("real-time mode: every step paced") for e in s["events"])
    assert "real-time mode" in r.stdout
    plain = tmp_path / "p.json"
    r = kafsim("run", "paper-sim", "--duration", "0.05", "--no-record", "--quiet", "--summary-json", plain)
    assert r.returncode == 0 and json.loads(plain.read_text())["realtime"] is None
    assert "Real-time pacing" not in r.stdout


def test_realtime_session_with_the_emulated_board_runs_in_the_c_kernel():
    """Pacing, the exchange and the plant all in C: every step in the step kernel, and the same
    numbers as the FMU session (real time changes when a step runs, not what it computes)."""
    from kafsim.hw_bridge.testing import same_rows_as_on_the_wire
    sc = load_scenario("paper-sim")
    res = _run(sc, controller="emulator", duration_s=0.4, realtime=True)
    assert res.error is None, res.error
    assert res.kernel_steps == res.steps == 400
    assert res.realtime["ticks"] == 400 and res.wall_s >= 0.399
    ref = _run(sc, duration_s=0.4)
    assert same_rows_as_on_the_wire(ref.log.data, res.log.data)
    assert summarise(res)["realtime"] == res.realtime


def test_a_lockstep_serial_session_runs_in_the_kernel_too():
    res = _run(load_scenario("paper-sim"), controller="emulator", duration_s=0.3)
    assert res.error is None and res.kernel_steps == res.steps == 300 and res.realtime is None


def test_python_steps_are_paced_too(monkeypatch):
    """With the step kernel off (as while a fault is active) the Python steps call the same pacer."""
    monkeypatch.setenv("KAFSIM_STEP_KERNEL", "0")
    res = _run(load_scenario("paper-sim"), duration_s=0.2, realtime=True)
    assert res.kernel_steps == 0 and res.realtime["ticks"] == res.steps == 200
    assert res.wall_s >= 0.199


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to run a child as another user")
def test_a_user_without_permission_gets_a_clear_message():
    code = ("from kafsim.orchestrator.realtime import enter_realtime, leave_realtime\n"
            "got, why = enter_realtime(); leave_realtime(got); print(got); print(why)\n")
    from kafsim.orchestrator.realtime import _lib
    _lib()  # built and cached before the child runs (it cannot write the cache)

    def drop():
        os.setgid(65534)
        os.setuid(65534)
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, preexec_fn=drop,
                           timeout=60)
    except (PermissionError, OSError) as exc:
        pytest.skip(f"cannot run as nobody here: {exc}")
    if r.returncode != 0:
        pytest.skip(f"the package does not load as nobody here: {r.stderr.strip()[-300:]}")
    got, why = r.stdout.splitlines()[0], r.stdout.splitlines()[1]
    assert int(got) & 1 == 0
    assert "SCHED_FIFO refused (Operation not permitted)" in why and "rtprio" in why and "CAP_SYS_NICE" in why


def test_a_refused_sched_fifo_is_reported_with_the_remedy():
    from kafsim.orchestrator.realtime import enter_realtime, leave_realtime
    got, why = enter_realtime(priority=0)        # SCHED_FIFO has priorities 1..99: always refused
    leave_realtime(got)
    assert got & 1 == 0
    assert why.startswith(("SCHED_FIFO refused", "mlockall() refused")) and "SCHED_FIFO refused" in why
    assert "rtprio" in why and "CAP_SYS_NICE" in why and "run as root" in why
