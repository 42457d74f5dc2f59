"""Scenario suites: find the scenario files with ``[[expect]]``, run every case, judge, report.

What ``kafsim test`` does, in order (``kafsim sweep`` shares the loading and the runner):

1. :func:`discover` the scenario files under the paths (default ``./scenarios`` if it exists, else
   the installed presets); files without ``[[expect]]`` are not tests and are skipped;
2. :func:`load_cases`: parse every file and expand its [sweep] (any bad input: :class:`InputError`
   naming the file and the key path, before anything runs); keep the cases whose id contains
   ``-k TEXT``; load each baseline once;
3. run them all (:class:`kafsim.sessions.runner.Runner`);
4. with ``--update-baselines``: write each baseline whose data changed, from the first case that
   uses it, and compare every case against the file as written;
5. rerun the failed cases with recording when a report wants their MCAP (sessions are
   deterministic: the rerun is the same session), then write the table, the JUnit XML and the
   report.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
import re
import socket
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from kafsim.errors import InputError

__all__ = ["SuiteCase", "discover", "load_cases", "make_tasks", "update_baselines", "junit_xml", "write_report",
           "case_slug", "table_rows"]


@dataclass
class SuiteCase:
    """A case of a scenario file, with where it came from and its assessments."""

    file: Path                       #: the scenario file
    source: str                      #: how to name it on a command line (path as given, or preset name)
    case: object                     #: sweep.Case
    assessments: list = field(default_factory=list)
    key: int = 0                     #: position in the run (unique across files)

    @property
    def suite(self) -> str:
        return self.source

    @property
    def id(self) -> str:
        stem = self.case.scenario.name
        return f"{stem}[{self.case.index}: {self.case.label}]" if self.case.from_sweep else stem

    @property
    def index(self) -> int:
        return self.case.index


def default_paths() -> list[Path]:
    """``./scenarios`` if it exists, else the installed presets (package data kafsim.scenarios)."""
    from kafsim.orchestrator.scenario import SCENARIO_DIR
    here = Path("scenarios")
    return [here] if here.is_dir() else [SCENARIO_DIR]


def _has_expect(path: Path) -> bool:
    import tomllib
    try:
        return "expect" in tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        return True           # let the parser name the problem


def discover(paths) -> list[tuple[Path, str]]:
    """``(file, source)`` of every scenario file with ``[[expect]]`` under ``paths``, sorted."""
    from kafsim.orchestrator.scenario import SCENARIO_DIR
    out = []
    for p in paths or default_paths():
        p = Path(p)
        if p.is_dir():
            files = sorted(f for f in p.rglob("*.toml") if _has_expect(f))
        elif p.is_file():
            files = [p]
        else:
            raise InputError("PATH", str(p), "a scenario file or a directory of them")
        for f in files:
            preset = f.parent.resolve() == SCENARIO_DIR.resolve() and not Path("scenarios").is_dir()
            out.append((f, f.stem if preset else os.path.relpath(f)))
    return out


def _in_file(file, exc: InputError) -> InputError:
    e = InputError(f"{file}: {exc.field}", exc.value, exc.allowed)
    e.args = (f"{file}: {exc}",)
    return e


def load_cases(files, keyword: str | None = None, require_expect: bool = True, update: bool = False,
               sets=()) -> list[SuiteCase]:
    """Parse (with ``sets``, ``--set KEY=VALUE``, applied), expand and filter; attach each case's baselines
    (read once per file)."""
    from kafsim.orchestrator.assessments import read_baseline
    from kafsim.orchestrator.scenario import check_sets_against_sweep, parse_scenario
    from kafsim.orchestrator.sweep import expand
    cases = []
    for f, source in files:
        try:
            sc = parse_scenario(f.read_text(), f.stem, f, sets)
            check_sets_against_sweep(sc)
            if require_expect and not sc.expect:
                raise InputError("expect", None, "at least one [[expect]] block in a file given to kafsim test",
                                 "this scenario asserts nothing")
            for c in expand(sc, source):
                cases.append(SuiteCase(f, source, c, list(sc.expect), len(cases)))
        except InputError as exc:
            raise _in_file(f, exc) from None
    if keyword:
        cases = [c for c in cases if keyword.lower() in f"{c.source} {c.id}".lower()]
    loaded = {}
    for sc_case in cases:
        attached = []
        for a in sc_case.assessments:
            if a.kind == "baseline":
                path = a.file_for(sc_case.case)
                if not path.is_file():
                    if not update:
                        raise _in_file(sc_case.file, InputError(
                            f"{a.path}.baseline", str(path), "an existing baseline file",
                            f"case {sc_case.id}: write it with kafsim test --update-baselines"))
                    data = None
                else:
                    key = str(path.resolve())
                    if key not in loaded:
                        try:
                            loaded[key] = read_baseline(path)
                        except InputError as exc:
                            raise _in_file(sc_case.file, InputError(f"{a.path}.baseline", str(path),
                                                                    "a readable baseline recording", str(exc))) from None
                    data = loaded[key]
                a = dataclasses.replace(a, data=None if update else data, file=path)
            attached.append(a)
        sc_case.assessments = attached
    return cases


def make_tasks(cases: list[SuiteCase], fmus, update: bool = False, record: bool = False):
    from kafsim.orchestrator.assessments import signal_columns
    from kafsim.orchestrator.observers import RECORD_COLUMNS
    from kafsim.sessions.runner import CaseTask
    tasks = []
    for c in cases:
        keep = ()
        if update:
            cols = set()
            for a in c.assessments:
                if a.kind == "baseline":
                    for s in a.signals:
                        for _, _, sl, _ in signal_columns(s):
                            cols.update(RECORD_COLUMNS[sl])
            keep = tuple(sorted(cols, key=RECORD_COLUMNS.index))
        tasks.append(CaseTask(c.case, fmus, c.assessments, record=record, keep_columns=keep, key=c.key))
    return tasks


# ------------------------------------------------------------------ baselines
def _full_rows(rows_back):
    from kafsim.orchestrator.observers import RECORD_COLUMNS
    t, cols = rows_back
    full = np.full((len(t), len(RECORD_COLUMNS)), np.nan)
    for c, v in cols.items():
        full[:, RECORD_COLUMNS.index(c)] = v
    return t, full


def _same_data(existing, a, t, rows) -> bool:
    """The baseline file already holds exactly these values (at its own sample times)."""
    if existing is None:
        return False
    from kafsim.orchestrator.assessments import signal_columns
    for s in a.signals:
        for topic, f, cols, _ in signal_columns(s):
            key = f"{topic}.{f}"
            if key not in existing.signals:
                return False
            tb, xb, _ = existing.signals[key]
            if len(t) == 0 or len(tb) == 0:
                return False
            step = int(np.median(np.diff(tb))) if len(tb) > 1 else 1
            i = np.searchsorted(t, tb)
            if np.any(i >= len(t)) or t[-1] - tb[-1] >= step:      # the run is shorter or longer
                return False
            if not np.array_equal(t[i], tb) or not np.array_equal(rows[i][:, cols], xb):
                return False
    return True


def update_baselines(cases: list[SuiteCase], results: dict) -> list[tuple[Path, str, str]]:
    """Write the baselines of ``cases`` from their results; then judge every case against them.

    Returns ``(file, state, case id)`` with state ``written`` / ``unchanged`` / ``not written``.
    A file shared by several cases is written from the first of them (lowest case index)."""
    from kafsim.orchestrator.assessments import read_baseline, write_baseline
    report, by_file = [], {}
    for c in cases:
        for a in c.assessments:
            if a.kind == "baseline":
                by_file.setdefault(a.file.resolve(), []).append((c, a))
    for path, users in by_file.items():
        writer, a = min(users, key=lambda u: u[0].key)
        r = results.get(writer.key)
        r = r if r is not None and r.rows is not None else None
        if r is None:
            report.append((a.file, "not written", writer.id + " did not finish"))
            continue
        t, rows = _full_rows(r.rows)
        existing = read_baseline(a.file) if a.file.is_file() else None
        if _same_data(existing, a, t, rows):
            report.append((a.file, "unchanged", writer.id))
        else:
            from kafsim.sessions.recorder import _git_revision
            meta = {"scenario": writer.case.scenario.name, "case": str(writer.index), "case_params": writer.case.label,
                    "rerun": writer.case.rerun_command, "git_revision": _git_revision(),
                    "scenario_toml": writer.case.scenario.text}
            write_baseline(a.file, t, rows, list(a.signals), meta)
            report.append((a.file, "written", writer.id))
        data = read_baseline(a.file)
        for c, a2 in users:
            r2 = results.get(c.key)
            if r2 is None or r2.rows is None:
                continue
            judged = dataclasses.replace(a2, data=data)
            v = judged.evaluate(r2.summary, _full_rows(r2.rows))
            r2.verdicts.append((a2.path, "baseline", bool(v.passed), v.message, None))
    return report


# ------------------------------------------------------------------ the table
def _fmt_s(x) -> str:
    return f"{x:.2f}"


def table_rows(cases: list[SuiteCase], results: dict) -> list[list[str]]:
    rows = []
    for c in cases:
        r = results.get(c.key)
        if r is None:
            rows.append([c.id, "not run", "-", "-"])
            continue
        if r.error:
            rows.append([c.id, "ERROR", r.error, _fmt_s(r.wall_s)])
        elif r.failures:
            fail = r.failures
            more = f" (+{len(fail) - 1} more)" if len(fail) > 1 else ""
            rows.append([c.id, "FAIL", fail[0][3] + more, _fmt_s(r.wall_s)])
        else:
            rows.append([c.id, "pass", f"{len(r.verdicts)} assessments", _fmt_s(r.wall_s)])
    return rows


def case_slug(c: SuiteCase) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{c.case.scenario.name}_case{c.index}").strip("_")


# ------------------------------------------------------------------ JUnit XML
def junit_xml(cases: list[SuiteCase], results: dict, total_s: float) -> str:
    """JUnit XML as Jenkins, GitLab and GitHub read it: one <testsuite> per scenario file, one
    <testcase> per case, <failure message="..."> for failed assessments, <error> for a case that
    could not run, the case's rerun command in <system-out>."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")
    host = socket.gethostname()
    suites: dict[str, list] = {}
    for c in cases:
        suites.setdefault(c.source, []).append(c)
    out = ['<?xml version="1.0" encoding="UTF-8"?>']
    n_all = sum(1 for c in cases)
    n_fail = sum(1 for c in cases if (r := results.get(c.key)) is not None and not r.error and r.failures)
    n_err = sum(1 for c in cases if (r := results.get(c.key)) is None or r.error)
    out.append(f'<testsuites name="kafsim test" tests="{n_all}" failures="{n_fail}" errors="{n_err}" '
               f'time="{total_s:.3f}">')
    for sid, (source, members) in enumerate(suites.items()):
        res = [results.get(c.key) for c in members]
        fails = sum(1 for r in res if r is not None and not r.error and r.failures)
        errs = sum(1 for r in res if r is None or r.error)
        t = sum(r.wall_s for r in res if r is not None)
        out.append(f'  <testsuite id="{sid}" name={quoteattr(source)} tests="{len(members)}" '
                   f'failures="{fails}" errors="{errs}" skipped="0" time="{t:.3f}" timestamp="{stamp}" '
                   f'hostname={quoteattr(host)}>')
        for c, r in zip(members, res):
            classname = re.sub(r"[^A-Za-z0-9_.-]", "_", source.replace("/", ".").removesuffix(".toml"))
            out.append(f'    <testcase name={quoteattr(c.id)} classname={quoteattr(classname)} '
                       f'time="{(r.wall_s if r else 0.0):.3f}">')
            if r is None:
                out.append('      <error message="not run (interrupted)" type="interrupted"/>')
            elif r.error:
                out.append(f'      <error message={quoteattr(r.error)} type="error">{escape(r.error)}</error>')
            elif r.failures:
                body = "\n".join(f"{p} ({k}): {m}" for p, k, _, m, _ in r.failures)
                out.append(f'      <failure message={quoteattr(r.failures[0][3])} type="assessment">'
                           f'{escape(body)}</failure>')
            lines = [f"rerun: {c.case.rerun_command}"]
            if c.case.params:
                lines.append("parameters: " + c.case.label + (f" (seed {c.case.seed})" if c.case.seed is not None else ""))
            if r is not None:
                lines += [f"{'pass' if ok else 'FAIL'} {p} ({k}): {m}" for p, k, ok, m, _ in r.verdicts]
                if r.summary:
                    lines.append(f"outcome: {r.summary['outcome']} ({r.summary['stop_reason']}), "
                                 f"{r.summary['steps']} steps, worker {r.worker}")
            out.append(f"      <system-out>{escape(chr(10).join(lines))}</system-out>")
            out.append("    </testcase>")
        out.append("  </testsuite>")
    out.append("</testsuites>")
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------ --report DIR
def write_report(report_dir: Path, cases: list[SuiteCase], results: dict, recordings: dict, header: str) -> Path:
    """index.md with every case's verdict; for each failed case its PNG and its MCAP recording."""
    from kafsim.terminal import atomic_path, atomic_write_text, save_figure
    report_dir = Path(report_dir)
    report_dir.mkdir(parents=True, exist_ok=True)
    lines = ["# kafsim test report", "", header, "", "| case | verdict | first failing assessment | rerun |",
             "|---|---|---|---|"]
    details = []
    for c in cases:
        r = results.get(c.key)
        verdict = "not run" if r is None else ("ERROR" if r.error else ("FAIL" if r.failures else "pass"))
        first = "" if r is None else (r.error or (r.failures[0][3] if r.failures else ""))
        lines.append(f"| `{c.source}` {c.id} | {verdict} | {first.replace('|', '/')} | `{c.case.rerun_command}` |")
        if r is None or verdict == "pass":
            continue
        slug = case_slug(c)
        sec = [f"## {c.source} {c.id}: {verdict}", ""]
        if c.case.params:
            sec.append(f"Parameters: {c.case.label}" + (f" (seed {c.case.seed})" if c.case.seed is not None else ""))
            sec.append("")
        sec.append(f"Rerun alone: `{c.case.rerun_command}`")
        sec.append("")
        for p, k, ok, m, _ in r.verdicts:
            sec.append(f"- {'pass' if ok else '**FAIL**'} `{p}` ({k}): {m}")
        if r.error:
            sec.append(f"- **ERROR**: {r.error}")
        rec = recordings.get(c.key)
        if rec is not None:
            mcap = report_dir / f"{slug}.mcap"
            with atomic_path(mcap) as tmp:
                tmp.write_bytes(rec)
            sec += ["", f"Recording: [{mcap.name}]({mcap.name}) (`kafsim view {mcap}`)"]
            for a in c.assessments:
                if a.kind == "baseline":
                    rel = os.path.relpath(a.file.resolve(), report_dir.resolve())
                    sec.append(f"Baseline: [{a.file.name}]({rel}) (`kafsim view {a.file}`)")
            png = report_dir / f"{slug}.png"
            values = {p: v for p, _, ok, _, v in r.verdicts if not ok}
            failing = [a for a in c.assessments if a.path in values]
            if failing:
                save_figure(png, lambda fig: _plot_case(fig, c, failing, mcap, values),
                            size=(11, 3.2 * len(failing) + 1))
                sec += ["", f"![{c.id}]({png.name})"]
        details += sec + [""]
    atomic_write_text(report_dir / "index.md", "\n".join(lines + [""] + details) + "\n")
    return report_dir / "index.md"


def _plot_case(fig, c: SuiteCase, failing, mcap: Path, values: dict):
    """One panel per failed assessment: the compared signal against the tube or the bound."""
    from kafsim.orchestrator.recording import read_recording
    rec = read_recording(mcap)
    meas = rec.joint_states("/joint_states/measured")
    ref = rec.joint_states("/joint_states/reference")
    axes = fig.subplots(len(failing), 1, squeeze=False)[:, 0]
    fig.suptitle(f"{c.source} {c.id}")
    for ax, a in zip(axes, failing):
        ax.grid(alpha=0.3)
        ax.set_xlabel("time (s)")
        if a.kind == "baseline":
            _plot_baseline(ax, a, rec)
        elif a.kind == "metric":
            _plot_metric(ax, a, rec, meas, ref, values.get(a.path))
        else:
            t = meas.t_ns * 1e-9
            ax.plot(t, np.degrees(meas.position[:, 0]), lw=0.8, label="theta (deg)")
            for e in rec.events():
                if e.text.startswith(("fault injected", "safety trip")):
                    ax.axvline(e.t, color="C3" if e.text.startswith("safety") else "C1", lw=1)
                    ax.text(e.t, ax.get_ylim()[1], " " + e.text[:40], fontsize=7, va="top", rotation=90)
            ax.set_title(f"{a.path}: {a.describe()}", fontsize=9)
            ax.legend(fontsize=7)


def _plot_baseline(ax, a, rec):
    from kafsim.orchestrator.assessments import signal_columns, tube
    shown = False
    for s in a.signals:
        for topic, f, cols, names in signal_columns(s):
            key = f"{topic}.{f}"
            if a.data is None or key not in a.data.signals:
                continue
            t_ref, x_ref, _ = a.data.signals[key]
            if topic.startswith("/joint_states"):
                js = rec.joint_states(topic)
                t_run, x_run = js.t_ns, getattr(js, f)
            else:
                t_run, x_run, _ = rec.float_arrays(topic)
            lo, hi = tube(t_ref, x_ref, a.abs_tol, a.rel_tol, int(round(a.time_tol_ms * 1e6)))
            n = min(len(t_ref), np.searchsorted(t_ref, t_run[-1], side="right")) if len(t_run) else 0
            xr = np.column_stack([np.interp(t_ref[:n], t_run, x_run[:, j]) for j in range(x_ref.shape[1])])
            excess = np.maximum(xr - hi[:n], lo[:n] - xr)
            j = int(np.argmax(excess.max(axis=0))) if n else 0
            ts = t_ref * 1e-9
            ax.fill_between(ts, lo[:, j], hi[:, j], color="C0", alpha=0.25, step="mid", label="baseline tube")
            ax.plot(ts, x_ref[:, j], color="C0", lw=0.8, label="baseline")
            ax.plot(t_run * 1e-9, x_run[:, j], color="C3", lw=0.8, label="this run")
            bad = excess[:, j] > 0
            if bad.any():
                ax.plot(ts[:n][bad], xr[bad, j], "x", color="k", ms=3, label="outside the tube")
            ax.set_title(f"{a.path}: {key}[{names[j]}] vs {a.file.name}", fontsize=9)
            ax.legend(fontsize=7)
            shown = True
            break
        if shown:
            break


def _plot_metric(ax, a, rec, meas, ref, value):
    m = re.match(r"^(rms_deg|peak_torque_nm|peak_current_a|rom_deg)\.(\w+)(?:\[(\d)\])?$", a.metric)
    joints = ["theta", "phi", "alpha", "psi"]
    bounds = [b for _, b in a.bounds] if a.equals is None else [a.equals - a.tol, a.equals + a.tol]
    t = meas.t_ns * 1e-9
    if m and m.group(2) in joints:
        fam, j = m.group(1), joints.index(m.group(2))
        if fam == "rms_deg":
            err = np.degrees(ref.position[:, j] - meas.position[:, j])
            running = np.sqrt(np.cumsum(err ** 2) / np.arange(1, len(err) + 1))
            ax.plot(t, err, lw=0.6, color="C7", label="tracking error (deg)")
            ax.plot(t, running, lw=1.2, color="C3", label="RMS so far (deg)")
        elif fam == "peak_torque_nm":
            ax.plot(t, np.abs(meas.effort[:, j]), lw=0.7, color="C3", label="|torque| (N m)")
        elif fam == "peak_current_a":
            tc, cur, _ = rec.float_arrays("/motors/current")
            ax.plot(tc * 1e-9, np.abs(cur[:, j]), lw=0.7, color="C3", label="|current| (A)")
        else:
            ax.plot(t, np.degrees(meas.position[:, j]), lw=0.7, color="C3", label=f"{m.group(2)} (deg)")
        for b in bounds:
            ax.axhline(b, color="k", ls="--", lw=1, label=f"bound {b:g}")
    else:                                  # a scalar: the value on a number line with the bound(s)
        ax.set_xlabel(a.metric)
        ax.set_yticks([])
        for b in bounds:
            ax.axvline(b, color="k", ls="--", label=f"bound {b:g}")
        if isinstance(value, (int, float)):
            ax.plot([value], [0], "o", color="C3", label=f"measured {value:.4g}")
    ax.set_title(f"{a.path}: {a.describe()}", fontsize=9)
    ax.legend(fontsize=7)
