"""kafsim as a package a stranger installs (issue 11).

- every package folder of the repository is mapped under ``kafsim`` in pyproject.toml;
- an sdist and a wheel build, the wheel built from the sdist equals the wheel built from the tree;
- the wheel installs into a fresh venv and, from an empty directory, ``kafsim run``,
  ``kafsim build-fmus --out``, ``kafsim device emulate`` and ``kafsim test`` (the installed presets,
  with their packaged baseline) work, ``import kafsim`` works and the old
  top-level names do not import; nothing is written into site-packages.

The fresh venv installs the dependencies from pip's own cache (what CI has after ``make test``'s
set-up), so this costs tens of seconds, not minutes.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from tests.cli_helpers import REPO, as_from_a_terminal

MAPPED = ("fmus", "orchestrator", "hw_bridge", "design", "scenarios")
OLD_TOP_LEVEL = ("design", "fmus", "orchestrator", "hw_bridge")


def _pyproject():
    return tomllib.loads((REPO / "pyproject.toml").read_text())


def test_every_package_folder_is_mapped_under_kafsim():
    cfg = _pyproject()["tool"]["setuptools"]
    dirs = cfg["package-dir"]
    assert dirs["kafsim"] == "kafsim"
    assert {k: v for k, v in dirs.items() if k != "kafsim"} == {f"kafsim.{d}": d for d in MAPPED}
    listed = set(cfg["packages"])
    assert all(p == "kafsim" or p.startswith("kafsim.") for p in listed)
    found = {"kafsim"}
    # the root package's own subpackages (the command line, the sessions): folders of kafsim/ with an __init__
    for d in (REPO / "kafsim").rglob("*"):
        if d.is_dir() and d.name != "__pycache__" and (d / "__init__.py").is_file():
            found.add(".".join(d.relative_to(REPO).parts))
    for top in MAPPED:
        for d in [REPO / top, *(p for p in (REPO / top).rglob("*") if p.is_dir())]:
            if d.name == "__pycache__" or not any(f.is_file() for f in d.iterdir()):
                continue
            found.add("kafsim." + ".".join(d.relative_to(REPO).parts))
    assert found == listed, ("pyproject.toml packages", sorted(found ^ listed))


def test_the_license_is_an_spdx_expression():
    project = _pyproject()["project"]
    assert project["license"] == "MIT"
    assert (REPO / "LICENSE").is_file()


def _wheel_digest(path: Path) -> dict[str, str]:
    with zipfile.ZipFile(path) as z:
        return {n: hashlib.sha256(z.read(n)).hexdigest() for n in z.namelist() if not n.endswith("/RECORD")}


def _source_tree(dest: Path) -> Path:
    """A copy of the working tree's files that git tracks or would track (not .venv, build/, caches):
    building in it leaves no build/ folder in the repository and no stale file in the wheel."""
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                           capture_output=True, check=True).stdout.decode().split("\0")
    for f in filter(None, files):
        src = REPO / f
        if src.is_file():
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / f)
    return dest


@pytest.fixture(scope="module")
def dists(tmp_path_factory):
    """sdist + the wheel built from it, and a wheel built straight from the tree."""
    out = tmp_path_factory.mktemp("dist")
    tree = _source_tree(tmp_path_factory.mktemp("tree"))
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    builds = ([tree, "--sdist", "--wheel", "--outdir", out],            # the wheel is built from the sdist
              [tree, "--wheel", "--outdir", out / "tree"])              # straight from the tree
    for args in builds:
        proc = subprocess.run([sys.executable, "-m", "build", "-q", *map(str, args)], capture_output=True,
                              text=True, env=env, timeout=600)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    (wheel,) = out.glob("kafsim-*.whl")
    (sdist,) = out.glob("kafsim-*.tar.gz")
    (tree_wheel,) = (out / "tree").glob("kafsim-*.whl")
    return sdist, wheel, tree_wheel


@pytest.mark.slow
@pytest.mark.integration
def test_the_sdist_builds_the_same_wheel(dists):
    _, wheel, tree_wheel = dists
    assert _wheel_digest(wheel) == _wheel_digest(tree_wheel)


@pytest.mark.slow
@pytest.mark.integration
def test_the_wheel_contains_one_namespace_and_its_run_time_data(dists):
    _, wheel, _ = dists
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names} == {"kafsim", wheel.name.split("-py3")[0] + ".dist-info"}
    for need in ("kafsim/scenarios/paper-sim.toml", "kafsim/scenarios/baselines/board-emulator.mcap",
                 "kafsim/fmus/plant/src/kaf_rigid_body_gen.c",
                 "kafsim/fmus/controller/core/kaf_ctrl.c", "kafsim/hw_bridge/firmware/host/kaf_emulator.c",
                 "kafsim/orchestrator/kernel/kaf_step_kernel.c", "kafsim/fmus/fmi2/kaf_fmi2_slave.c"):
        assert need in names, need
    top = zipfile.ZipFile(wheel).read(wheel.name.split("-py3")[0] + ".dist-info/top_level.txt").decode().split()
    assert top == ["kafsim"]


def _tree(path: Path) -> set[str]:
    return {str(p.relative_to(path)) for p in path.rglob("*") if "__pycache__" not in p.parts}


@pytest.mark.slow
@pytest.mark.integration
def test_the_wheel_runs_from_an_empty_directory(dists, tmp_path):
    _, wheel, _ = dists
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py, kafsim = venv / "bin" / "python", venv / "bin" / "kafsim"
    proc = subprocess.run([str(py), "-m", "pip", "install", "--quiet", str(wheel)], capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    installed = _tree(site)
    work = tmp_path / "empty"
    work.mkdir()
    # no KAFSIM_CACHE: the default per-user cache (XDG_CACHE_HOME here) must be used
    env = {k: v for k, v in os.environ.items() if k not in ("KAFSIM_CACHE", "PYTHONPATH")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg-cache")

    def run(*args, **kw):
        return subprocess.run([str(kafsim), *args], capture_output=True, text=True, cwd=work, env=env,
                              timeout=600, **kw)

    r = subprocess.run([str(py), "-c", "import kafsim, kafsim.cli; print(kafsim.__version__)"],
                       capture_output=True, text=True, cwd=work, env=env)
    assert r.returncode == 0 and r.stdout.strip(), r.stderr
    for name in OLD_TOP_LEVEL:
        r = subprocess.run([str(py), "-c", f"import {name}"], capture_output=True, text=True, cwd=work, env=env)
        assert r.returncode == 1 and f"No module named '{name}'" in r.stderr, (name, r.stderr)

    r = run("run", "--duration", "2", "--quiet", "--summary-json", "s.json")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ended: duration reached" in r.stdout
    assert len(list((work / "recordings").glob("*_paper-sim_s2.mcap"))) == 1
    assert (tmp_path / "xdg-cache" / "kafsim" / "fmus" / "KafPlant.fmu").is_file()

    r = run("build-fmus", "--out", "X")
    assert r.returncode == 0, r.stderr
    for f in ("KafPlant.fmu", "KafController.fmu", "KafBoardIO.fmu", "KafRig.ssp"):
        assert (work / "X" / f).is_file(), f

    emu = subprocess.Popen([str(kafsim), "device", "emulate"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, cwd=work, env=env, preexec_fn=as_from_a_terminal)
    try:
        port = emu.stdout.readline().strip()
        assert port.startswith("/dev/"), emu.stderr.read() if emu.poll() is not None else port
        r = run("device", "hello", port)
        assert r.returncode == 0 and "matches this kafsim" in r.stdout, r.stdout + r.stderr
        emu.send_signal(signal.SIGINT)
        emu.communicate(timeout=20)
    finally:
        if emu.poll() is None:   # never leave an emulator behind, also when an assertion failed
            emu.kill()
            emu.communicate()
    assert emu.returncode == 0

    # kafsim test with no PATH and no ./scenarios: the installed presets. One quick case that
    # compares against a packaged baseline (the others run in make test's own suite).
    r = run("test", "-k", "board-emulator[0", "--junit", "j.xml", "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 passed, 0 failed" in r.stdout and (work / "j.xml").is_file()
    assert "rerun: " not in r.stdout

    assert _tree(site) == installed, "kafsim wrote into site-packages"
