"""Issue 27: the FMI 3.0 FMUs' binaries from a C host (no Python in the process), linux64 and win64.

tests/c_hosts/rig_session3.c is rig_session.c (tests/test_fmu_platforms.py) written against the FMI
3.0 API: the same closed loop prints exactly the same text through the FMI 3.0 binaries as through
the FMI 2.0 ones, from the linux64 shared objects and from the win64 DLLs under wine; only the fmi3
functions are exported.
"""

from __future__ import annotations

import re
import shutil
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from kafsim.fmus.fmi3.builder import PLATFORM_DIRS, build_all3, fmi3_header_dir, value_references3
from kafsim.fmus.fmu_builder import available_platforms
from kafsim.fmus.rig import COMPONENTS, CONNECTIONS, DEFAULT_OUT, build_all, specs

from .test_fmu_platforms import ORDER, STEPS, _exported, _host_dir, _need, _run

pytestmark = pytest.mark.integration
HOST3_C = Path(__file__).resolve().parent / "c_hosts" / "rig_session3.c"


@pytest.fixture(scope="module")
def fmus():
    return build_all(DEFAULT_OUT)


@pytest.fixture(scope="module")
def fmus3(tmp_path_factory):
    return build_all3(tmp_path_factory.mktemp("fmi3"))


def _unzip(paths, d: Path) -> Path:
    for mid in COMPONENTS.values():
        with zipfile.ZipFile(paths[mid]) as z:
            z.extractall(d / mid)
    return d


@pytest.fixture(scope="module")
def unzipped(fmus, tmp_path_factory):
    return _unzip(fmus, tmp_path_factory.mktemp("unzipped2"))


@pytest.fixture(scope="module")
def unzipped3(fmus3, tmp_path_factory):
    return _unzip(fmus3, tmp_path_factory.mktemp("unzipped3"))


def _host3_dir(fmus3, tmp_path) -> Path:
    sp = specs()
    comp_index = {c: i for i, c in enumerate(ORDER)}
    refs = {c: value_references3(sp[COMPONENTS[c]]) for c in ORDER}
    types = {c: {v.name: v.type for v in sp[COMPONENTS[c]].variables} for c in ORDER}
    tokens = [read_model_description(str(fmus3[COMPONENTS[c]])).guid for c in ORDER]
    rows = []
    for a, av, b, bv in CONNECTIONS:
        assert types[a][av] == types[b][bv] and types[a][av] in ("Real", "Integer")
        rows.append(f"    {{{comp_index[a]}, {refs[a][av]}u, {comp_index[b]}, {refs[b][bv]}u, "
                    f"{0 if types[a][av] == 'Real' else 1}}},")
    p, c = refs["plant"], refs["controller"]
    d = tmp_path / "host3"
    d.mkdir()
    shutil.copy(HOST3_C, d / "rig_session3.c")
    for h in ("fmi3FunctionTypes.h", "fmi3PlatformTypes.h"):
        shutil.copy(fmi3_header_dir() / h, d / h)
    (d / "rig_connections3.h").write_text("\n".join([
        '#include "fmi3FunctionTypes.h"',
        "typedef struct { int src; fmi3ValueReference src_vr; int dst; fmi3ValueReference dst_vr; int type; } "
        "KafConnection;",
        "static const char *KAF_TOKENS[3] = {" + ", ".join(f'"{g}"' for g in tokens) + "};",
        f"#define KAF_N_CONNECTIONS {len(rows)}", "static const KafConnection KAF_CONNECTIONS[] = {", *rows, "};",
        *[f"#define KAF_VR_{j.upper()} {p[j]}u" for j in ("theta", "phi", "alpha", "psi")],
        f"#define KAF_VR_STATUS {c['status']}u", ""]))
    return d


def _binaries(root: Path, platform: str, fmi: int) -> list[Path]:
    sub = platform if fmi == 2 else PLATFORM_DIRS[platform]
    ext = ".so" if platform == "linux64" else ".dll"
    return [root / COMPONENTS[c] / "binaries" / sub / f"{COMPONENTS[c]}{ext}" for c in ORDER]


def test_c_host_fmi3_linux64_prints_what_fmi2_prints(fmus, unzipped, fmus3, unzipped3, tmp_path):
    d2 = _host_dir(fmus, unzipped, tmp_path)
    _run(["gcc", "-std=c99", "-O2", "-Wall", "-Werror", "-I.", "-o", "rig2", "rig_session.c", "-ldl"], cwd=d2)
    d3 = _host3_dir(fmus3, tmp_path)
    _run(["gcc", "-std=c99", "-O2", "-Wall", "-Werror", "-I.", "-o", "rig3", "rig_session3.c", "-ldl"], cwd=d3)
    env = {"PATH": "/usr/bin:/bin"}
    out2 = _run([str(d2 / "rig2"), *map(str, _binaries(unzipped, "linux64", 2)), str(STEPS)], env=env)
    out3 = _run([str(d3 / "rig3"), *map(str, _binaries(unzipped3, "linux64", 3)), str(STEPS)], env=env)
    assert out3 == out2 and out3.count("t=") == STEPS // 100


def test_c_host_fmi3_win64_under_wine_prints_what_fmi2_prints(fmus, unzipped, fmus3, unzipped3, tmp_path):
    mingw = _need("x86_64-w64-mingw32-gcc", "gcc-mingw-w64-x86-64")
    wine = _need("wine64", "wine64")
    assert "win64" in available_platforms()
    outs = []
    for fmi, d, src, root in ((2, _host_dir(fmus, unzipped, tmp_path), "rig_session.c", unzipped),
                              (3, _host3_dir(fmus3, tmp_path), "rig_session3.c", unzipped3)):
        _run([mingw, "-std=c99", "-O2", "-Wall", "-Werror", "-I.", "-o", "rig.exe", src, "-static-libgcc"], cwd=d)
        dlls = []
        for p in _binaries(root, "win64", fmi):
            shutil.copy(p, d / p.name)
            dlls.append(p.name)
        env = {"PATH": "/usr/bin:/bin", "WINEPREFIX": str(tmp_path / f"wineprefix{fmi}"), "WINEDEBUG": "-all",
               "HOME": str(tmp_path), "WINEDLLOVERRIDES": "mscoree,mshtml="}
        outs.append(_run([wine, "rig.exe", *dlls, str(STEPS)], cwd=d, env=env))
    assert outs[1] == outs[0] and outs[1].count("t=") == STEPS // 100


def _listed_sources(root: Path, mid: str) -> list[Path]:
    from fmpy.model_description import read_build_description
    (bc,) = read_build_description(str(root / mid))
    assert bc.modelIdentifier == mid
    return [root / mid / "sources" / f for sfs in bc.sourceFileSets for f in sfs.sourceFiles]


def test_fmi3_sources_build_as_documented(fmus3, unzipped3, tmp_path):
    """sources/buildDescription.xml's files with the documented cc command: binaries that run the
    loop as the prebuilt ones; with FMI3_FUNCTION_PREFIX the three link into one program."""
    d3 = _host3_dir(fmus3, tmp_path)
    _run(["gcc", "-std=c99", "-O2", "-Wall", "-Werror", "-I.", "-o", "rig3", "rig_session3.c", "-ldl"], cwd=d3)
    env = {"PATH": "/usr/bin:/bin"}
    prebuilt = _run([str(d3 / "rig3"), *map(str, _binaries(unzipped3, "linux64", 3)), str(STEPS)], env=env)
    sos, objs = [], []
    for c in ORDER:
        mid = COMPONENTS[c]
        srcs = _listed_sources(unzipped3, mid)
        so = tmp_path / f"{mid}.so"
        _run(["cc", "-std=c99", "-O2", "-shared", "-fPIC", "-fvisibility=hidden", "-o", str(so), *map(str, srcs),
              "-lm"], cwd=unzipped3 / mid / "sources")
        sos.append(str(so))
        out = tmp_path / f"obj-{mid}"
        out.mkdir()
        for src in srcs:
            o = out / (src.stem + ".o")
            _run(["gcc", "-std=c99", "-O2", "-Wall", "-Werror", f"-DFMI3_FUNCTION_PREFIX={mid}_",
                  f"-I{src.parent}", "-c", str(src), "-o", str(o)])
            objs.append(str(o))
    assert _run([str(d3 / "rig3"), *sos, str(STEPS)], env=env) == prebuilt
    _run(["gcc", "-std=c99", "-O2", "-Wall", "-Werror", "-DKAF_STATIC", "-I.", "-o", "rig3_static",
          "rig_session3.c", *objs, "-lm"], cwd=d3)
    assert _run([str(d3 / "rig3_static"), "-", "-", "-", str(STEPS)], env=env) == prebuilt


@pytest.mark.parametrize("platform", ["linux64", "win64"])
def test_fmi3_binaries_export_only_fmi3_functions(unzipped3, platform):
    if platform not in available_platforms():
        pytest.skip(f"no {platform} compiler here")
    header = (fmi3_header_dir() / "fmi3Functions.h").read_text()
    api = set(re.findall(r"^FMI3_Export\s+\w+\s+(fmi3\w+);", header, re.M))
    assert len(api) == 75
    for lib in _binaries(unzipped3, platform, 3):
        assert _exported(lib) == api, lib.name
