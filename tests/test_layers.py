"""The rooms in layers (issue 20, docs/architecture.md): imports only point down.

``make test`` runs the contract (tests/lint_layers.py); these tests check that it passes, that it
names every room of the namespace, and that it catches a back-arrow -- a lazy import inside a
function included -- naming the importing line.
"""

from __future__ import annotations

import re
import tomllib

import pytest

from tests.cli_helpers import REPO
from tests import lint_layers

CONFIG = tomllib.loads((REPO / "pyproject.toml").read_text())
LAYERS = CONFIG["tool"]["importlinter"]["contracts"][0]["layers"]


def _rooms_in_contract() -> set[str]:
    return {name.strip("() ") for layer in LAYERS for name in layer.split("|")}


def _rooms_in_namespace() -> set[str]:
    """``kafsim.<x>`` for every package folder of the mapping and every module/package in kafsim/."""
    rooms = {k for k in CONFIG["tool"]["setuptools"]["package-dir"] if k.count(".") == 1}
    for p in (REPO / "kafsim").iterdir():
        if p.suffix == ".py" and p.stem != "__init__":
            rooms.add(f"kafsim.{p.stem}")
        elif p.is_dir() and (p / "__init__.py").is_file():
            rooms.add(f"kafsim.{p.name}")
    return rooms


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    return lint_layers.stage(tmp_path_factory.mktemp("layers") / "tree")


def test_the_layers_contract_is_kept(staged):
    proc = lint_layers.lint(staged)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert re.search(r"Contracts: 1 kept, 0 broken", proc.stdout), proc.stdout


def test_the_contract_names_every_room_of_the_namespace():
    missing = _rooms_in_namespace() - _rooms_in_contract()
    assert not missing, f"rooms not in [tool.importlinter] layers (pyproject.toml): {sorted(missing)}"


@pytest.mark.parametrize("importer, target", [
    ("kafsim/native.py", "kafsim.orchestrator.session"),          # ground -> orchestrator
    ("kafsim/fmus/plant/model.py", "kafsim.hw_bridge.protocol"),  # fmus -> hw_bridge
    ("kafsim/orchestrator/observers.py", "kafsim.sessions"),      # orchestrator -> the composition
    ("kafsim/hw_bridge/pil.py", "kafsim.design.robot_axis"),      # sideways between independent rooms
])
def test_a_lazy_back_arrow_breaks_the_contract_and_names_the_line(staged, tmp_path, importer, target):
    import shutil
    tree = tmp_path / "tree"
    shutil.copytree(staged, tree)
    f = tree / importer
    lines = f.read_text().splitlines()
    lines += ["", "", "def _planted():", f"    import {target}  # a lazy import inside a function", ""]
    f.write_text("\n".join(lines))
    planted_line = len(lines) - 1
    proc = lint_layers.lint(tree)
    assert proc.returncode != 0, proc.stdout
    importer_mod = importer[:-3].replace("/", ".").removesuffix(".__init__")
    assert f"{importer_mod} -> {target} (l.{planted_line})" in proc.stdout, proc.stdout
