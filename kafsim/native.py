"""Compile C sources into a cached shared library for ctypes (in the per-user cache, :func:`cache_dir`).

The C sources under ``fmus/`` and ``hw_bridge/firmware/`` are the single implementation of the
plant physics and the controller law. The FMUs compile them into their binaries; Python (CLI,
tests, benchmarks) loads the very same sources through this module. A library is rebuilt only
when its sources or flags change (content hash in the file name), so repeated calls are cheap.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from kafsim.errors import KafsimError

__all__ = ["CACHE_DIR", "cache_dir", "CFLAGS", "build_shared_library", "load_library", "NativeBuildError"]


def cache_dir() -> Path:
    """Where kafsim puts what it builds: ``$KAFSIM_CACHE``, else the per-user cache directory
    (``platformdirs.user_cache_dir("kafsim")``, e.g. ``~/.cache/kafsim`` on Linux).

    Never the installed package: a wheel runs from a read-only site-packages, from any directory.
    Every build in it is keyed by the content of its sources, so one cache serves every checkout.
    """
    env = os.environ.get("KAFSIM_CACHE")
    if env:
        return Path(env).expanduser().resolve()
    import platformdirs
    return Path(platformdirs.user_cache_dir("kafsim", appauthor=False))


#: the cache directory of this process (read once, at import)
CACHE_DIR = cache_dir()
#: flags shared by every host build of our C code (FMU binaries and ctypes libraries alike)
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror=implicit-function-declaration",
          "-fno-fast-math")


class NativeBuildError(KafsimError):
    """The C compiler failed; the message holds its output."""


def _compiler() -> str:
    for cc in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cc and shutil.which(cc):
            return cc
    raise NativeBuildError("no C compiler found (set CC, or install gcc)")


def build_shared_library(name: str, sources: list[Path], include_dirs: list[Path] = (),
                         defines: dict[str, str] | None = None,
                         out_dir: Path | None = None) -> Path:
    """Compile ``sources`` into ``lib<name>-<hash>.so`` in ``out_dir`` and return its path."""
    out_dir = Path(out_dir or CACHE_DIR / "native")
    defines = dict(defines or {})
    flags = list(CFLAGS) + [f"-I{d}" for d in include_dirs] + [
        f"-D{k}={v}" if v is not None else f"-D{k}" for k, v in sorted(defines.items())]
    h = hashlib.sha256(" ".join(flags).encode())
    headers = sorted({p for d in include_dirs for p in Path(d).glob("*.h")})
    for p in list(sources) + headers:
        h.update(str(Path(p).name).encode())
        h.update(Path(p).read_bytes())
    lib = out_dir / f"lib{name}-{h.hexdigest()[:16]}.so"
    if lib.exists():
        return lib
    out_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{name}-", suffix=".so", dir=out_dir)
    os.close(fd)
    cmd = [_compiler(), *flags, "-shared", "-o", tmp, *map(str, sources), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise NativeBuildError(f"compiling {name} failed:\n{' '.join(cmd)}\n{proc.stderr}")
    os.replace(tmp, lib)  # atomic: concurrent builders never see a half-written library
    return lib


def load_library(name: str, sources: list[Path], include_dirs: list[Path] = (),
                 defines: dict[str, str] | None = None) -> ctypes.CDLL:
    """Build (if needed) and load the shared library."""
    return ctypes.CDLL(str(build_shared_library(name, sources, include_dirs, defines)))
