"""Issue 6 at the session level: the emulated board in place of the controller FMU."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from kafsim.orchestrator.scenario import load_scenario
from kafsim.orchestrator.session import summarise
from kafsim.sessions import run_session
from tests.cli_helpers import REPO

pytestmark = pytest.mark.integration


def _run(sc, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run_session(sc, **kw)


F32 = [f"ref_{j}" for j in ("theta", "phi", "alpha", "psi")] + [f"torque_est_{j}" for j in ("theta", "phi", "alpha")]


def assert_same_rows(a, b):
    """Bit-identical, except the columns the protocol carries as float32 (docs/protocol.md)."""
    from kafsim.orchestrator.observers import RECORD_COLUMNS
    exact = [i for i, c in enumerate(RECORD_COLUMNS) if c not in F32]
    f32 = [RECORD_COLUMNS.index(c) for c in F32]
    np.testing.assert_array_equal(a[:, exact], b[:, exact])
    np.testing.assert_allclose(a[:, f32], b[:, f32], rtol=2.0 ** -23, atol=1e-30)


def _events(res):
    return [(e.t_ns, e.level, e.text) for e in res.events if not e.text.startswith("serial link")]


def test_full_paper_sim_on_the_emulated_board_equals_the_fmu():
    sc = load_scenario("paper-sim")
    fmu = _run(sc)
    emu = _run(sc, controller="emulator")
    assert emu.error is None and emu.stop_reason == "session finished"
    a, b = summarise(fmu)["rms_deg"], summarise(emu)["rms_deg"]
    for j in a:
        assert abs(a[j] - b[j]) < 0.01
    assert_same_rows(fmu.log.data, emu.log.data)        # PWM, plant, sensors: bit-identical
    assert _events(fmu) == _events(emu)
    link = [e.text for e in emu.events if e.text.startswith("serial link")]
    assert link and "66513 ticks" in link[0]


def test_session_survives_a_corrupting_link_without_stepping_a_tick_twice(monkeypatch):
    from kafsim.hw_bridge.emulator import start_emulator
    from kafsim.hw_bridge.serial_slave import SerialControllerSlave
    from kafsim.hw_bridge.testing import CorruptingRelay
    sc = load_scenario("paper-sim")
    with start_emulator() as emu, CorruptingRelay(emu.port, seed=3, byte_error=0.01, burst_rate=0.01) as relay:
        # the board side runs on this machine, the relay's thread in this process and the emulator: a
        # busy host that keeps them from running is no lost link (kaf_link_watch_process)
        monkeypatch.setattr(SerialControllerSlave, "board_pids", (os.getpid(), emu.process.pid))
        res = _run(sc, controller=f"serial:{relay.port}", duration_s=2.0)
        assert relay.stats.corrupted["to_board"] > 0 and relay.stats.corrupted["to_pc"] > 0
    assert res.error is None, res.error
    ref = _run(sc, duration_s=2.0)
    assert_same_rows(ref.log.data, res.log.data)        # a tick stepped twice would differ
    link = [e.text for e in res.events if e.text.startswith("serial link")][0]
    retried = int(link.split(" retried frames")[0].split(", ")[-1])
    assert retried > 0
    assert link in [e["text"] for e in summarise(res)["events"]]


def test_killing_the_board_mid_session_ends_the_run_cleanly(tmp_path):
    rec, out = tmp_path / "r.mcap", tmp_path / "s.json"
    proc = subprocess.Popen([sys.executable, "-m", "kafsim.cli", "run", "paper-sim", "--controller", "emulator",
                             "--record", rec, "--summary-json", out, "--quiet"], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # mid-session: the emulator is the run's child, and the recording has grown by a few chunks of
        # 50 ms (progress of the session, not a guess of how long start-up takes on this machine)
        from kafsim.hw_bridge.progress import ProcessProgress
        watch = ProcessProgress(proc)
        board, size0 = None, None
        while (why := watch.why_not()) is None:
            if board is None:
                kids = subprocess.run(["pgrep", "-P", str(proc.pid), "-f", "kaf_emulator"], capture_output=True,
                                      text=True).stdout.split()
                board = int(kids[0]) if kids else None
            elif rec.exists():
                size = rec.stat().st_size
                size0 = size if size0 is None else size0
                if size > size0 + 100_000:
                    break
            time.sleep(0.05)
        assert why is None and board, (why, proc.stderr.read() if proc.poll() is not None else "")
        os.kill(board, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode not in (0, 2, 3), (proc.returncode, stderr)
    assert "kafsim run: error:" in stderr and "controller" in stderr
    s = json.loads(out.read_text())
    errors = [e for e in s["events"] if e["level"] == "ERROR"]
    assert errors and "run aborted" in errors[0]["text"]
    ins = subprocess.run([sys.executable, "-m", "kafsim.cli", "inspect", rec, "--json"], cwd=REPO,
                         capture_output=True, text=True)
    assert ins.returncode == 0, ins.stderr                     # finished properly: no recovery needed
    got = json.loads(ins.stdout)
    assert any(e["level"] == "ERROR" and "run aborted" in e["text"] for e in got["events"])
    assert 0.0 < got["duration_s"] < 60


def test_the_command_line_controller_overrides_the_scenario_files_either_way():
    """`--controller fmu` runs the FMU for a scenario that names the emulated board (it used to be taken
    for "not given"), `--controller emulator` the board for one that names none, and without the flag
    the scenario's own choice stands."""
    from tests.cli_helpers import kafsim
    board = REPO / "scenarios" / "board-emulator.toml"          # [scenario] controller = "emulator"
    link = "serial link:"
    for args, on_board in (([str(board)], True), ([str(board), "--controller", "fmu"], False),
                           (["paper-sim", "--controller", "emulator"], True), (["paper-sim"], False)):
        proc = kafsim("run", *args, "--duration", "0.2", "--no-record", "--quiet")
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert (link in proc.stdout) is on_board, args
