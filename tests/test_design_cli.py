"""``kafsim optimize-axis`` end to end: in process via ``main`` and as a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from kafsim.cli import main

ROOT = Path(__file__).resolve().parents[1]
KAFSIM = ROOT / ".venv" / "bin" / "kafsim"
if not KAFSIM.exists():  # a venv elsewhere: the script sits next to the interpreter
    KAFSIM = Path(sys.executable).parent / "kafsim"

JSON_KEYS = {"solver": str, "L_mm": float, "cost_mm": float, "generations": int,
             "evaluations": int, "wall_s": float, "seed": int}


def _run(tmp_path, *extra):
    out_json, out_png = tmp_path / "axis.json", tmp_path / "axis.png"
    code = main(["optimize-axis", "--generations", "60", "--quiet", "--json", str(out_json),
                 "--plot", str(out_png), *extra])
    return code, out_json, out_png


@pytest.mark.parametrize("solver", ["paper", "scipy"])
def test_writes_exactly_the_json_record_and_a_png(tmp_path, capsys, solver):
    code, out_json, out_png = _run(tmp_path, "--solver", solver, "--seed", "4")
    assert code == 0
    record = json.loads(out_json.read_text())
    assert set(record) == set(JSON_KEYS)
    for key, typ in JSON_KEYS.items():
        assert type(record[key]) is typ, key
    assert record["solver"] == solver and record["seed"] == 4
    assert record["generations"] == 60 and record["evaluations"] == 100 * 61
    # the CLI is the library's search, nothing else: the same problem, solver, seed and generations
    # give the same optimum (a range check here could not fail: the search keeps L in its bounds)
    from kafsim.design.axis_search import anatomical_problem, solve
    ref = solve(anatomical_problem(), solver, generations=60, seed=4)
    assert record["L_mm"] == pytest.approx(ref.length_mm, rel=1e-9, abs=1e-9)
    assert record["cost_mm"] == pytest.approx(ref.cost_mm, rel=1e-9) and record["cost_mm"] > 0
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["axis.json", "axis.png"]
    text = capsys.readouterr().out
    assert f"{record['L_mm']:9.3f} mm below the ankle point" in text
    assert f"{record['cost_mm']:9.4f} mm" in text and "generations" in text


def test_default_is_the_self_consistent_gait2392_model(tmp_path, capsys):
    """Issue 11: without --axes the command uses gait2392's axes and joint centres (one published
    model), whose optimum puts the S/P axis 3.0 mm below the ankle at a 0.11 mm cost
    (docs/kinematics.md); Inman's orientations stay available as the alternative."""
    out = tmp_path / "axis.json"
    assert main(["optimize-axis", "--generations", "600", "--quiet", "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    assert "gait2392 axes" in capsys.readouterr().out
    assert 2.8 < record["L_mm"] < 3.2 and record["cost_mm"] < 0.12
    assert main(["optimize-axis", "--generations", "600", "--quiet", "--axes", "inman", "--json", str(out)]) == 0
    inman = json.loads(out.read_text())
    assert "inman axes" in capsys.readouterr().out
    assert inman["L_mm"] < -8.0 and inman["cost_mm"] > 5.0


def test_same_seed_same_result(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    ra = json.loads(_run(a, "--seed", "11")[1].read_text())
    rb = json.loads(_run(b, "--seed", "11")[1].read_text())
    rc = json.loads(_run(tmp_path, "--seed", "12")[1].read_text())
    assert (ra["L_mm"], ra["cost_mm"]) == (rb["L_mm"], rb["cost_mm"])
    assert ra["cost_mm"] != rc["cost_mm"]


@pytest.mark.parametrize("args, field", [
    (["--height", "1.39"], "--height"),
    (["--height", "2.2"], "--height"),
    (["--height", "abc"], "--height"),
    (["--generations", "0"], "--generations"),
    (["--generations", "2.5"], "--generations"),
    (["--seed", "1.5"], "--seed"),
    (["--seed", "seven"], "--seed"),
    (["--seed", "-1"], "--seed"),
    (["--solver", "matlab"], "--solver"),
    (["--axes", "dul"], "--axes"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, args, field):
    code, out_json, out_png = _run(tmp_path, *args)
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("kafsim optimize-axis: error: " + field)
    assert not any(tmp_path.iterdir())


def test_bad_output_paths_are_rejected_before_the_run(tmp_path, capsys):
    assert main(["optimize-axis", "--quiet", "--plot", str(tmp_path / "fig.jpg")]) == 2
    assert main(["optimize-axis", "--quiet", "--json", str(tmp_path)]) == 2
    captured = capsys.readouterr()
    assert "--plot" in captured.err and "--json" in captured.err
    assert "S/P axis" not in captured.out
    assert not any(tmp_path.iterdir())


def test_output_directories_are_created_and_other_formats_work(tmp_path):
    out = tmp_path / "new" / "dir"
    assert main(["optimize-axis", "--quiet", "--generations", "5", "--json",
                 str(out / "r.json"), "--plot", str(out / "fig.svg")]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["fig.svg", "r.json"]
    assert (out / "fig.svg").read_text().lstrip().startswith("<?xml")


def _kafsim(*args, cwd):
    return subprocess.run([str(KAFSIM), "optimize-axis", *args], cwd=cwd, text=True,
                          capture_output=True, timeout=120)


@pytest.mark.parametrize("args, words", [
    (["--height", "2.5"], "--height = '2.5' is not allowed: >= 1.4 m and <= 2.1 m"),
    (["--generations", "0"], "--generations = '0' is not allowed: a whole number >= 1"),
    (["--seed", "3.7"], "--seed = '3.7' is not allowed: a whole number"),
])
def test_subprocess_exit_status_2_on_bad_input(tmp_path, args, words):
    proc = _kafsim(*args, "--json", "r.json", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"kafsim optimize-axis: error: {words}"
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    assert not any(tmp_path.iterdir())


def test_subprocess_success(tmp_path):
    proc = _kafsim("--generations", "30", "--height", "1.85", "--json", "r.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    record = json.loads((tmp_path / "r.json").read_text())
    assert record["generations"] == 30 and record["solver"] == "paper"
    assert "mm below the ankle point" in proc.stdout
    assert proc.stderr == ""  # no progress bar when stderr is not a terminal
