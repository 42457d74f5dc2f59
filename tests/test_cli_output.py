"""Issue 22, points 6, 13 and 15 (the run table): what the CLI prints must be true, runnable and quiet.

- ``kafsim run ... | head -1`` ends without a traceback;
- ``kafsim device ports`` says what it lists and how an Arduino Due shows up;
- ``kafsim sweep`` prints the count by outcome and only the failed cases (drawn values: the CSV);
- the "view it:" hint after a run is a command that runs as printed;
- the run table says why psi has no RMS, bound or current.
"""

from __future__ import annotations

import csv
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tests.cli_helpers import REPO, kafsim

SCRIPT = Path(sys.executable).parent / "kafsim"


# ------------------------------------------------------------------ a closed pipe
@pytest.mark.parametrize("args", [
    ["run", "paper-sim", "--duration", "0.3", "--no-record", "--quiet"],        # rich's table meets the pipe
    ["sweep", "{sweep}", "--out", "{out}", "--jobs", "1", "--quiet"],           # print(), flushed at the end
])
def test_output_into_a_pipe_closed_early_ends_quietly(args, tmp_path):
    """The reader of stdout goes away (as ``| head -1`` does once it has its line) before kafsim
    writes: the process must end without a traceback or an "Exception ignored" message."""
    f = tmp_path / "sw.toml"
    f.write_text('[scenario]\nname = "s"\nduration_s = 0.1\n[sweep]\n"plant.k_theta" = [3.0, 4.0]\n')
    args = [a.format(sweep=f, out=tmp_path / "rows.csv") for a in args]
    proc = subprocess.Popen([sys.executable, "-m", "kafsim.cli", *args], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                              # long before the first line: start-up takes a second
    err = proc.stderr.read().decode()
    code = proc.wait(timeout=300)
    assert "Traceback" not in err and "BrokenPipeError" not in err and "Exception ignored" not in err, err
    assert err.strip() == ""
    assert code == 1


# ------------------------------------------------------------------ device ports
class _Port:
    def __init__(self, device, vid=None, pid=None, description="n/a", hwid="n/a"):
        self.device, self.vid, self.pid, self.description, self.hwid = device, vid, pid, description, hwid
        self.name = os.path.basename(device)


def _ports(monkeypatch, capsys, ports):
    from serial.tools import list_ports
    from kafsim.cli import main
    monkeypatch.setattr(list_ports, "comports", lambda: ports)
    assert main(["device", "ports"]) == 0
    return capsys.readouterr().out


def test_device_ports_says_what_it_lists_and_how_a_due_shows_up(monkeypatch, capsys):
    out = _ports(monkeypatch, capsys, [_Port("/dev/ttyS0", description="ttyS0")])
    lines = out.splitlines()
    assert "serial ports" in lines[0] and "/dev/ttyACM" in lines[0] and "VID:PID" in lines[0]
    assert "/dev/ttyS0" in lines[1] and "no USB id" in lines[1]
    assert "2341:003e" in out and "2341:003d" in out and "native" in out and "programming" in out
    assert "kafsim device emulate" in out


def test_device_ports_marks_a_due_by_its_usb_ids(monkeypatch, capsys):
    out = _ports(monkeypatch, capsys, [_Port("/dev/ttyACM0", 0x2341, 0x003E, "Arduino Due"),
                                       _Port("/dev/ttyACM1", 0x2341, 0x003D, "Arduino Due Prog. Port"),
                                       _Port("/dev/ttyS0")])
    acm0 = next(ln for ln in out.splitlines() if "/dev/ttyACM0" in ln)
    acm1 = next(ln for ln in out.splitlines() if "/dev/ttyACM1" in ln)
    assert "USB 2341:003e" in acm0 and "native USB port (use this one)" in acm0
    assert "USB 2341:003d" in acm1 and "programming port" in acm1
    assert "no Arduino Due among them" not in out


# ------------------------------------------------------------------ sweep output
FAULT_SWEEP = """
[scenario]
name = "tiny-fault-sweep"
duration_s = 0.8

[subject]
preset = 2

[[faults]]
kind = "encoder_jump"
joint = "theta"
t_s = 0.3
counts = 4000

[[expect]]
outcome = "{outcome}"

[sweep]
"faults[0].joint" = ["theta", "alpha"]

[sweep.monte_carlo]
n = 3
seed = 1
"quantisation.adc_offset_theta" = {{ normal = [0.0, 1.0] }}
"quantisation.adc_offset_phi" = {{ normal = [0.0, 1.0] }}
"quantisation.adc_gain_error_alpha" = {{ normal = [0.0, 0.001] }}
"""


def _drawn_texts(rows):
    """Every drawn value as the CSV holds it, and as a label would print it."""
    keys = ("quantisation.adc_offset_theta", "quantisation.adc_offset_phi", "quantisation.adc_gain_error_alpha")
    out = set()
    for r in rows:
        for k in keys:
            out |= {r[k], f"{float(r[k]):.6g}"}
    return out


def test_fault_sweep_whose_expectations_pass_prints_counts_not_cases(tmp_path):
    f = tmp_path / "fs.toml"
    f.write_text(FAULT_SWEEP.format(outcome="safety_trip"))
    out = tmp_path / "fs.csv"
    proc = kafsim("sweep", f, "--out", out, "--jobs", "1", "--quiet")
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 6 and all(r["outcome"] == "safety_trip" for r in rows)
    assert "outcomes: 6 safety_trip; [[expect]]: 6 passed, 0 failed" in proc.stdout
    assert "case " not in proc.stdout and "rerun" not in proc.stdout, proc.stdout
    assert not any(v in proc.stdout for v in _drawn_texts(rows))
    assert len(proc.stdout.splitlines()) == 2


def test_sweep_lists_the_failed_cases_with_rerun_commands_and_no_drawn_values(tmp_path):
    f = tmp_path / "fs.toml"
    f.write_text(FAULT_SWEEP.format(outcome="completed"))
    out = tmp_path / "fs.csv"
    proc = kafsim("sweep", f, "--out", out, "--jobs", "1", "--quiet")
    assert proc.returncode == 1
    rows = list(csv.DictReader(out.open()))
    assert "[[expect]]: 0 passed, 6 failed" in proc.stdout
    assert "6 cases failed their [[expect]]" in proc.stdout
    cases = [ln for ln in proc.stdout.splitlines() if ln.startswith("  case ")]
    assert [ln.split()[1] for ln in cases] == ["0", "1", "2", "3", "4", "5"]
    assert "faults[0].joint=theta, 3 drawn values: see the output" in cases[0]
    assert not any(v in proc.stdout for v in _drawn_texts(rows))
    reruns = [ln.split("rerun:", 1)[1].strip() for ln in proc.stdout.splitlines() if "rerun:" in ln]
    assert reruns == [f"kafsim run {shlex.quote(str(f))} --case {i}" for i in range(6)]
    assert max(map(len, proc.stdout.splitlines())) < 400


# ------------------------------------------------------------------ the view hint
def test_view_hint_after_a_run_is_a_command_that_runs_as_printed(tmp_path):
    """As make run starts it: the console script by its path, kafsim not on PATH."""
    if not SCRIPT.is_file():
        pytest.skip(f"no kafsim console script beside {sys.executable}")
    env = dict(os.environ, PATH="/usr/bin:/bin")
    rec = tmp_path / "run.mcap"
    script = os.path.relpath(SCRIPT, REPO)             # .venv/bin/kafsim, as the Makefile's $(BIN)/kafsim
    proc = subprocess.run([script, "run", "paper-sim", "--subject", "2", "--duration", "0.1", "--quiet",
                           "--record", str(rec)], cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    hint = next(ln for ln in proc.stdout.splitlines() if ln.startswith("view it:"))
    command = shlex.split(hint.split(":", 1)[1])
    assert command[1:] == ["view", str(rec)]
    view = subprocess.run(command + ["--rrd-only"], cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert view.returncode == 0, view.stderr
    assert rec.with_suffix(".rrd").stat().st_size > 1000


def test_kafsim_command_follows_how_kafsim_was_started(monkeypatch):
    from kafsim import terminal as output
    monkeypatch.setattr(sys, "argv", ["/opt/k env/bin/kafsim", "run"])
    assert output.kafsim_command() == "'/opt/k env/bin/kafsim'"
    monkeypatch.setattr(sys, "argv", ["kafsim", "run"])
    assert output.kafsim_command() == "kafsim"


# ------------------------------------------------------------------ psi in the run table
def test_run_table_says_why_psi_has_no_rms_bound_or_current():
    proc = kafsim("run", "paper-sim", "--subject", "2", "--duration", "0.1", "--no-record", "--quiet")
    assert proc.returncode == 0, proc.stderr
    psi = next(ln for ln in proc.stdout.splitlines() if ln.strip("│ ").startswith("psi "))
    assert "passive, no motor: no RMS, bound or current" in psi
