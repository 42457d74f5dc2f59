"""Issue 15: binaries and sources a recipient on another platform can use.

A small C master (tests/c_hosts/rig_session.c) runs the KafRig closed loop from the linux64 shared
objects, from the win64 DLLs under wine, and with the three FMUs' sources linked into it under
FMI2_FUNCTION_PREFIX; the linux64 binaries need glibc 2.17 at most; every documented build path
exports only the fmi2 functions; rebuilding in another directory gives the same bytes.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from kafsim.fmus.fmu_builder import available_platforms, value_references
from kafsim.fmus.rig import COMPONENTS, CONNECTIONS, DEFAULT_OUT, build_all, specs

pytestmark = pytest.mark.integration
HOST_C = Path(__file__).resolve().parent / "c_hosts" / "rig_session.c"
STEPS = 2000
ORDER = ("plant", "board", "controller")


def _need(tool: str, package: str) -> str:
    path = shutil.which(tool) or (f"/usr/lib/wine/{tool}" if Path(f"/usr/lib/wine/{tool}").exists() else None)
    if not path:
        pytest.skip(f"{tool} not installed (Debian package {package}; `make test` installs it as root)")
    return path


@pytest.fixture(scope="module")
def fmus():
    return build_all(DEFAULT_OUT)


@pytest.fixture(scope="module")
def unzipped(fmus, tmp_path_factory):
    d = tmp_path_factory.mktemp("unzipped")
    for mid in COMPONENTS.values():
        with zipfile.ZipFile(fmus[mid]) as z:
            z.extractall(d / mid)
    return d


def _connections_header(fmus) -> str:
    """rig_connections.h: GUIDs in host order, the connections with value references and types."""
    sp = specs()
    comp_index = {c: i for i, c in enumerate(ORDER)}
    refs = {c: value_references(sp[COMPONENTS[c]]) for c in ORDER}
    guids = [read_model_description(str(fmus[COMPONENTS[c]])).guid for c in ORDER]
    rows = []
    for a, av, b, bv in CONNECTIONS:
        typ, src = refs[a][av]
        typ2, dst = refs[b][bv]
        assert typ == typ2
        rows.append(f"    {{{comp_index[a]}, {src}u, {comp_index[b]}, {dst}u, {0 if typ == 'Real' else 1}}},")
    p, c = refs["plant"], refs["controller"]
    return "\n".join([
        "typedef struct { int src; fmi2ValueReference src_vr; int dst; fmi2ValueReference dst_vr; int type; } KafConnection;",
        "static const char *KAF_GUIDS[3] = {" + ", ".join(f'"{g}"' for g in guids) + "};",
        f"#define KAF_N_CONNECTIONS {len(rows)}",
        "static const KafConnection KAF_CONNECTIONS[] = {", *rows, "};",
        *[f"#define KAF_VR_{j.upper()} {p[j][1]}u" for j in ("theta", "phi", "alpha", "psi")],
        f"#define KAF_VR_STATUS {c['status'][1]}u", ""])


def _host_dir(fmus, unzipped, tmp_path) -> Path:
    d = tmp_path / "host"
    d.mkdir()
    shutil.copy(HOST_C, d / "rig_session.c")
    (d / "rig_connections.h").write_text("#include \"fmi2FunctionTypes.h\"\n" + _connections_header(fmus))
    for h in ("fmi2FunctionTypes.h", "fmi2TypesPlatform.h", "fmi2Functions.h"):
        shutil.copy(unzipped / "KafPlant" / "sources" / h, d / h)
    return d


def _parse(out: str):
    rows = [list(map(float, line.split()[1:])) for line in out.splitlines() if line.startswith("t=")]
    m = re.search(r"sum=(\S+) status=(-?\d+)", out)
    assert m, out
    return np.array(rows), float(m.group(1)), int(m.group(2))


def _run(cmd, **kw):
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)
    assert proc.returncode == 0, f"{cmd}: exit {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


@pytest.fixture(scope="module")
def linux_result(fmus, unzipped, tmp_path_factory):
    d = _host_dir(fmus, unzipped, tmp_path_factory.mktemp("linux"))
    exe = d / "rig_session"
    _run(["gcc", "-std=c99", "-O2", "-Wall", "-Werror", "-I.", "-o", str(exe), "rig_session.c", "-ldl"], cwd=d)
    sos = [str(unzipped / COMPONENTS[c] / "binaries" / "linux64" / f"{COMPONENTS[c]}.so") for c in ORDER]
    return _parse(_run([str(exe), *sos, str(STEPS)], env={"PATH": "/usr/bin:/bin"}))


def test_c_host_runs_the_rig_like_libcosim(fmus, linux_result):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(fmus["KafRig"]), step_size=1_000_000)
    obs = CosimObserver.create_time_series()
    ex.add_observer(observer=obs)
    idx = {i.name.decode(): i.index for i in ex.slave_infos()}
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx["plant"])}
    for n in ("theta", "phi", "alpha", "psi"):
        obs.start_time_series(idx["plant"], value_reference=refs[n], variable_type=CosimVariableType.REAL)
    assert ex.simulate_until(target_time=STEPS * 1_000_000)
    theirs = np.array([obs.time_series_real_samples(idx["plant"], refs[n], 1, STEPS)[2]
                       for n in ("theta", "phi", "alpha", "psi")]).T
    rows, _, status = linux_result
    np.testing.assert_allclose(rows, theirs[99::100], rtol=0, atol=1e-9)
    assert status & 1 and not status & 8           # running, not tripped
    assert np.degrees(np.ptp(rows[:, 1])) > 1.0     # the loop really moved phi


def test_three_source_fmus_link_into_one_program_with_prefixes(fmus, unzipped, linux_result, tmp_path):
    """The official header's FMI2_FUNCTION_PREFIX: no duplicate symbol, the same session."""
    d = _host_dir(fmus, unzipped, tmp_path)
    objs = []
    for mid in COMPONENTS.values():
        src = unzipped / mid / "sources"
        out = tmp_path / f"obj-{mid}"
        out.mkdir()
        for c in sorted(src.glob("*.c")):
            o = out / (c.stem + ".o")
            _run(["gcc", "-std=c99", "-O2", "-Wall", "-Werror", f"-DFMI2_FUNCTION_PREFIX={mid}_", f"-I{src}", "-c",
                  str(c), "-o", str(o)])
            objs.append(str(o))
    exe = d / "rig_static"
    _run(["gcc", "-std=c99", "-O2", "-Wall", "-Werror", "-DKAF_STATIC", "-I.", "-o", str(exe), "rig_session.c",
          *objs, "-lm"], cwd=d)
    rows, total, status = _parse(_run([str(exe), "-", "-", "-", str(STEPS)], env={"PATH": "/usr/bin:/bin"}))
    ref_rows, ref_total, ref_status = linux_result
    np.testing.assert_allclose(rows, ref_rows, rtol=0, atol=1e-12)
    assert abs(total - ref_total) <= 1e-12 * max(1.0, abs(ref_total)) and status == ref_status


def test_win64_binaries_run_under_wine_like_linux64(fmus, unzipped, linux_result, tmp_path):
    mingw = _need("x86_64-w64-mingw32-gcc", "gcc-mingw-w64-x86-64")
    wine = _need("wine64", "wine64")
    assert "win64" in available_platforms()
    d = _host_dir(fmus, unzipped, tmp_path)
    _run([mingw, "-std=c99", "-O2", "-Wall", "-Werror", "-I.", "-o", "rig_session.exe", "rig_session.c",
          "-static-libgcc"], cwd=d)
    dlls = []
    for c in ORDER:
        mid = COMPONENTS[c]
        shutil.copy(unzipped / mid / "binaries" / "win64" / f"{mid}.dll", d / f"{mid}.dll")
        dlls.append(f"{mid}.dll")
    env = {"PATH": "/usr/bin:/bin", "WINEPREFIX": str(tmp_path / "wineprefix"), "WINEDEBUG": "-all",
           "HOME": str(tmp_path), "WINEDLLOVERRIDES": "mscoree,mshtml="}
    rows, total, status = _parse(_run([wine, "rig_session.exe", *dlls, str(STEPS)], cwd=d, env=env))
    ref_rows, ref_total, ref_status = linux_result
    np.testing.assert_allclose(rows, ref_rows, rtol=0, atol=1e-12)
    assert abs(total - ref_total) <= 1e-12 * max(1.0, abs(ref_total)) and status == ref_status


def test_linux64_binaries_need_at_most_glibc_2_17(unzipped):
    objdump = _need("objdump", "binutils")
    for mid in COMPONENTS.values():
        so = unzipped / mid / "binaries" / "linux64" / f"{mid}.so"
        out = subprocess.run([objdump, "-T", str(so)], capture_output=True, text=True, check=True).stdout
        versions = {tuple(map(int, v.split("."))) for v in re.findall(r"GLIBC_(\d+(?:\.\d+)+)", out)}
        assert versions and max(versions) <= (2, 17), (mid, sorted(versions))


def _exported(lib: Path) -> set[str]:
    if lib.suffix == ".dll":
        out = subprocess.run([_need("x86_64-w64-mingw32-objdump", "binutils-mingw-w64-x86-64"), "-p", str(lib)],
                             capture_output=True, text=True, check=True).stdout
        table = out.split("[Ordinal/Name Pointer] Table", 1)[1].split("\n\n", 1)[0]
        return set(re.findall(r"\]\s+(\w+)", table))
    out = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True, check=True).stdout
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


@pytest.mark.parametrize("path", ["prebuilt linux64", "prebuilt win64", "documented cc command", "fmpy cmake"])
def test_every_documented_build_path_exports_only_fmi2_functions(unzipped, tmp_path, path):
    """docs/fmus.md, "Rebuilding from the sources": internal symbols are hidden on every path."""
    for mid in COMPONENTS.values():
        root = unzipped / mid
        if path == "prebuilt linux64":
            lib = root / "binaries" / "linux64" / f"{mid}.so"
        elif path == "prebuilt win64":
            lib = root / "binaries" / "win64" / f"{mid}.dll"
            if not lib.exists():
                pytest.skip("no win64 binary (x86_64-w64-mingw32-gcc not installed: Debian gcc-mingw-w64-x86-64)")
        elif path == "documented cc command":
            lib = tmp_path / f"{mid}.so"
            src = root / "sources"
            _run(["cc", "-std=c99", "-O2", "-shared", "-fPIC", "-fvisibility=hidden", "-o", str(lib),
                  *map(str, sorted(src.glob("*.c"))), "-lm"], cwd=src)
        else:
            pytest.importorskip("cmake", reason="fmpy's CMake build needs the cmake package")
            from fmpy.build import build_platform_binary
            work = tmp_path / mid
            shutil.copytree(root, work)
            shutil.rmtree(work / "binaries")
            build_platform_binary(work, cmake_options={"CMAKE_C_STANDARD_LIBRARIES:STRING": "-lm",
                                                       "CMAKE_C_VISIBILITY_PRESET:STRING": "hidden"})
            lib = next((work / "binaries").rglob(f"{mid}.so"))
        exported = _exported(lib)
        assert exported and all(s.startswith("fmi2") for s in exported), (path, mid, sorted(exported - {""})[:10])
        assert len([s for s in exported if s.startswith("fmi2")]) >= 30


def test_rebuilding_in_another_directory_gives_byte_identical_files(tmp_path, fmus):
    a = build_all(tmp_path / "a" / "deep" / "out")
    b = build_all(tmp_path / "b")
    for name in a:
        assert a[name].read_bytes() == b[name].read_bytes(), name
        assert a[name].read_bytes() == fmus[name].read_bytes(), name     # and the same as the cache's
        assert (a[name].stat().st_mode & 0o777) == 0o644, name
        with zipfile.ZipFile(a[name]) as z:
            for info in z.infolist():
                assert info.date_time == (1980, 1, 1, 0, 0, 0) and (info.external_attr >> 16) & 0o777 == 0o644


def test_build_fmus_without_mingw_builds_linux64_with_one_warning_line(tmp_path, monkeypatch, capsys):
    import argparse
    from kafsim.fmus import fmu_builder
    from kafsim.cli.commands import build_fmus
    names, suffix, flags = fmu_builder.PLATFORMS["win64"]
    monkeypatch.setitem(fmu_builder.PLATFORMS, "win64", (("no-such-x86_64-w64-mingw32-gcc",), suffix, flags))
    assert build_fmus.run(argparse.Namespace(out=str(tmp_path))) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "warning" in err[0] and "win64" in err[0] and "gcc-mingw-w64-x86-64" in err[0], err
    with zipfile.ZipFile(tmp_path / "KafPlant.fmu") as z:
        binaries = [n for n in z.namelist() if n.startswith("binaries/")]
    assert binaries == ["binaries/linux64/KafPlant.so"]
