"""Every generated block of README.md and docs/ is registered and current (benchmarks/docblocks.py)."""

from __future__ import annotations

import shutil
import sys

import pytest

from tests.cli_helpers import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
import docblocks  # noqa: E402


def test_every_generated_block_is_registered_and_current():
    assert docblocks.stale_blocks() == []


# ------------------------------------------------------------------ what makes a block stale (issue 20)
_MEASURED = [b for b in docblocks.BLOCKS if b.kind != "exact"]


@pytest.fixture
def tree(tmp_path):
    """A copy of what the blocks' inputs are read from (the package folders, presets, benchmarks)."""
    for name in ("pyproject.toml",):
        shutil.copy2(REPO / name, tmp_path / name)
    for d in ("kafsim", "fmus", "orchestrator", "hw_bridge", "design", "scenarios", "benchmarks"):
        shutil.copytree(REPO / d, tmp_path / d, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path


def _digests(repo):
    return {b.id: docblocks.inputs_digest(b.inputs, repo) for b in _MEASURED}


def _edit(path, old, new):
    text = path.read_text()
    assert old in text, f"{path}: {old!r} not found (the test needs updating)"
    path.write_text(text.replace(old, new, 1))


def test_comments_docstrings_and_a_moved_module_leave_every_block_current(tree):
    before = _digests(tree)
    # the module that holds the step loop: a comment, a docstring and a blank line
    _edit(tree / "orchestrator/execution.py", "    def run(self, n_steps: int) -> RunResult:\n",
          "    def run(self, n_steps: int) -> RunResult:  # the step loop (a comment)\n\n")
    _edit(tree / "orchestrator/execution.py", '"""', '"""A docstring edited. ')
    # a comment in the plant's C
    _edit(tree / "fmus/plant/src/kaf_plant.c", "#define PI 3.14159265358979323846",
          "/* an edited comment */\n#define PI   3.14159265358979323846   // pi")
    # a module moved: orchestrator/metrics.py -> orchestrator/tracking.py, its importers updated
    (tree / "orchestrator/metrics.py").rename(tree / "orchestrator/tracking.py")
    for f in ("kafsim/cli/commands/inspect.py", "orchestrator/recording/review.py", "orchestrator/session.py"):
        _edit(tree / f, "kafsim.orchestrator.metrics import", "kafsim.orchestrator.tracking import")
    assert _digests(tree) == before


def test_a_changed_constant_in_the_plant_c_makes_the_session_blocks_stale(tree):
    before = _digests(tree)
    _edit(tree / "fmus/plant/src/kaf_plant.c", "#define WINTER_SHANK_COM       0.433",
          "#define WINTER_SHANK_COM       0.434")
    after = _digests(tree)
    changed = {k for k in before if before[k] != after[k]}
    for bid in ("cosim-speed", "readme-speed", "results-stuck", "plant-integration-error", "safety-faults",
                "sweep-speed", "bench-bridge"):
        assert bid in changed, bid
    assert "axis-seeds" not in changed and "recording-speed" not in changed   # they run no plant


def test_a_changed_statement_in_the_step_loop_makes_its_blocks_stale(tree):
    before = _digests(tree)
    _edit(tree / "orchestrator/execution.py", "self.block_length(t, n_steps - done)",
          "self.block_length(t, n_steps - done + 0)")
    after = _digests(tree)
    assert before["cosim-speed"] != after["cosim-speed"]
    assert before["axis-bench"] == after["axis-bench"]
