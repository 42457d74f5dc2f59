"""Run import-linter's layers contract (pyproject.toml ``[tool.importlinter]``) on kafsim's namespace.

kafsim's namespace is mapped by setuptools ``package-dir`` onto the repository's top-level folders
(``fmus/`` is ``kafsim.fmus``, ...), which import-linter cannot see from the source tree: it finds a
package's modules by walking the package's folder. So this copies the Python files into the layout
they have once installed (``build/import-layers/kafsim/...``, the same files with the same line
numbers) and runs ``lint-imports`` there with the repository's configuration. A broken contract
prints the importing module and line, and exits non-zero.

    python tests/lint_layers.py            # what `make test` runs
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def stage(out: Path, repo: Path = REPO) -> Path:
    """Copy every ``.py`` of the package-dir mapping into ``out/<package path>``; return ``out``."""
    config = tomllib.loads((repo / "pyproject.toml").read_text())
    mapping = config["tool"]["setuptools"]["package-dir"]
    if out.exists():
        shutil.rmtree(out)
    for package, folder in mapping.items():
        src, dst = repo / folder, out.joinpath(*package.split("."))
        for p in src.rglob("*.py"):
            rel = p.relative_to(src)
            if "__pycache__" in rel.parts:
                continue
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(p, dst / rel)
    shutil.copy2(repo / "pyproject.toml", out / "pyproject.toml")
    return out


def lint(staged: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` on a staged tree (its output and exit status)."""
    exe = Path(sys.executable).with_name("lint-imports")
    env = {**os.environ, "PYTHONPATH": str(staged)}
    return subprocess.run([str(exe) if exe.exists() else "lint-imports", "--no-cache", "pyproject.toml"],
                          cwd=staged, env=env, capture_output=True, text=True)


def main() -> int:
    proc = lint(stage(REPO / "build" / "import-layers"))
    out = proc.stdout + proc.stderr
    # the banner is import-linter's; the report below it is what matters
    i = out.find("---------\nContracts")
    print(out[i:] if i >= 0 else out, end="")
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
