"""A small source-level mutator for kafsim's C core (issue 21): one-token mutants of a C file, each
compiled and run against the tests that cover the file.

The C is tokenised (comments, string and character literals and preprocessor lines are skipped,
never mutated). Every token of these kinds yields mutants:

- ``arith``: ``+`` <-> ``-``, ``*`` <-> ``/`` (binary uses only), ``+=`` <-> ``-=``, ``*=`` <-> ``/=``, ``++`` <-> ``--``
- ``compare``: ``<`` -> ``<=``, ``<=`` -> ``<``, ``>`` -> ``>=``, ``>=`` -> ``>``, ``==`` <-> ``!=``
- ``logic``: ``&&`` <-> ``||``
- ``constant``: an integer ``n`` -> ``n + 1`` (``1`` -> ``0``), a floating constant ``x`` -> ``2 x`` (``0.0`` -> ``1.0``)
- ``index``: a constant inside ``[...]`` -> ``n + 1`` / ``n - 1``

The population is every such mutant of the file; a run takes a deterministic sample of ``cap``
of them (``random.Random(seed)``, sorted by position), so the same seed gives the same mutants
until the file changes. A mutant the compiler refuses is *invalid* and not counted. A mutant whose
tests fail, crash or exceed the timeout is *killed*; one whose tests all pass *survived*.

Each worker owns a stage (a copy of the source tree in the installed layout, made by
mutation_report.make_stage) and a fresh KAFSIM_CACHE per mutant, so no build of a mutant is
ever reused by another.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

_TOKEN = re.compile(r"""
    (?P<skip>/\*.*?\*/ | //[^\n]* | "(?:\\.|[^"\\\n])*" | '(?:\\.|[^'\\\n])*' | ^[ \t]*\#(?:\\\n|[^\n])*)
  | (?P<num>0[xX][0-9a-fA-F]+[uUlL]*|(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?[fFuUlL]*)
  | (?P<id>[A-Za-z_]\w*)
  | (?P<op>\+\+|--|\+=|-=|\*=|/=|<<=|>>=|<<|>>|<=|>=|==|!=|&&|\|\||->|[-+*/<>=!&|^~%?:;,.(){}\[\]])
  | (?P<ws>\s+)
""", re.S | re.M | re.X)

_SWAP = {"+": "-", "-": "+", "*": "/", "/": "*", "+=": "-=", "-=": "+=", "*=": "/=", "/=": "*=",
         "++": "--", "--": "++", "<": "<=", "<=": "<", ">": ">=", ">=": ">", "==": "!=", "!=": "==",
         "&&": "||", "||": "&&"}
_KIND = {"+": "arith", "-": "arith", "*": "arith", "/": "arith", "+=": "arith", "-=": "arith", "*=": "arith",
         "/=": "arith", "++": "arith", "--": "arith", "<": "compare", "<=": "compare", ">": "compare",
         ">=": "compare", "==": "compare", "!=": "compare", "&&": "logic", "||": "logic"}


@dataclass(frozen=True)
class Token:
    kind: str
    text: str
    start: int
    end: int


@dataclass(frozen=True)
class Mutant:
    """Replace ``source[start:end]`` (``original``) by ``replacement``."""

    start: int
    end: int
    original: str
    replacement: str
    kind: str
    line: int

    def apply(self, source: str) -> str:
        return source[:self.start] + self.replacement + source[self.end:]

    def ident(self) -> str:
        return f"L{self.line}:{self.kind}:{self.original}->{self.replacement}"


def tokenise(source: str) -> list[Token]:
    out, pos = [], 0
    while pos < len(source):
        m = _TOKEN.match(source, pos)
        if m is None:  # a character we do not know (e.g. a backslash-newline): step over it
            pos += 1
            continue
        kind = m.lastgroup
        if kind not in ("skip", "ws"):
            out.append(Token(kind, m.group(), m.start(), m.end()))
        pos = m.end()
    return out


def _is_binary(tokens: list[Token], i: int) -> bool:
    """A ``+ - *`` at ``i`` is binary when the token before it ends an operand."""
    if i == 0:
        return False
    prev = tokens[i - 1]
    return prev.kind in ("num", "id") and prev.text not in _NOT_OPERAND or prev.text in (")", "]")


#: identifiers after which ``*`` or ``-`` is not a binary operator (a declaration, a unary use)
_NOT_OPERAND = frozenset("return case sizeof char int short long float double void const unsigned signed "
                         "struct union enum static volatile restrict uint8_t uint16_t uint32_t uint64_t int8_t "
                         "int16_t int32_t int64_t size_t bool".split())


def _mutate_number(text: str) -> str | None:
    m = re.fullmatch(r"(0[xX][0-9a-fA-F]+|[\d.]+(?:[eE][+-]?\d+)?)([fFuUlL]*)", text)
    if not m:
        return None
    body, suffix = m.groups()
    if body.lower().startswith("0x"):
        return hex(int(body, 16) + 1) + suffix
    if re.fullmatch(r"\d+", body):
        n = int(body)
        return ("0" if n == 1 else str(n + 1)) + suffix
    x = float(body)
    return (repr(2 * x) if x != 0 else "1.0") + suffix


def mutants_of(source: str) -> list[Mutant]:
    tokens = tokenise(source)
    out = []

    def line(pos):
        return source.count("\n", 0, pos) + 1

    depth = 0
    for i, t in enumerate(tokens):
        if t.text == "[":
            depth += 1
        elif t.text == "]":
            depth = max(0, depth - 1)
        if t.kind == "op" and t.text in _SWAP:
            if t.text in ("+", "-", "*") and not _is_binary(tokens, i):
                continue  # a unary sign or a pointer dereference
            out.append(Mutant(t.start, t.end, t.text, _SWAP[t.text], _KIND[t.text], line(t.start)))
        elif t.kind == "num":
            if depth > 0 and re.fullmatch(r"\d+[uUlL]*", t.text):
                n = int(re.match(r"\d+", t.text).group())
                out.append(Mutant(t.start, t.end, t.text, str(n + 1), "index", line(t.start)))
                if n > 0:
                    out.append(Mutant(t.start, t.end, t.text, str(n - 1), "index", line(t.start)))
                continue
            r = _mutate_number(t.text)
            if r is not None and r != t.text:
                out.append(Mutant(t.start, t.end, t.text, r, "constant", line(t.start)))
    return out


def sample(mutants: list[Mutant], cap: int, seed: int) -> list[Mutant]:
    if cap <= 0 or len(mutants) <= cap:
        return list(mutants)
    picked = random.Random(seed).sample(range(len(mutants)), cap)
    return [mutants[i] for i in sorted(picked)]


def _pytest(stage: Path, tests, cache: Path, timeout: float, nice: int) -> tuple[str, float]:
    env = dict(os.environ)
    env["KAFSIM_CACHE"] = str(cache)
    env["PYTHONPATH"] = str(stage)  # a CLI subprocess started in another folder imports the stage too
    cmd = ["nice", "-n", str(nice), sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
           "-p", "no:randomly", *tests]
    t0 = time.monotonic()
    try:
        proc = subprocess.run(cmd, cwd=stage, capture_output=True, text=True, timeout=timeout, env=env,
                              start_new_session=True)
    except subprocess.TimeoutExpired:
        return "timeout", time.monotonic() - t0
    dt = time.monotonic() - t0
    if proc.returncode == 0:
        return "survived", dt
    out = proc.stdout + proc.stderr
    if "NativeBuildError" in out or "FmuBuildError" in out or "compiling" in out and "failed" in out:
        return "invalid", dt
    return "killed", dt


def _selection(row) -> list[str]:
    return [*row.tests, *(["-k", row.k] if row.k else [])]


def _compiles(path: Path, include_dirs) -> bool:
    cc = shutil.which(os.environ.get("CC") or "cc") or shutil.which("gcc")
    proc = subprocess.run([cc, "-std=c99", "-fsyntax-only", "-Werror=implicit-function-declaration",
                           *[f"-I{d}" for d in include_dirs], str(path)], capture_output=True, text=True)
    return proc.returncode == 0


def run_row(row, jobs: int, *, stage_maker, staged_path, build: Path, nice: int) -> dict:
    """Run the sample of ``row`` (mutation_report.Row with a .c path); the result for the report."""
    repo = build.parent.parent
    source = (repo / row.path).read_text()
    population = mutants_of(source)
    chosen = sample(population, row.cap, row.seed)
    jobs = max(1, jobs)
    stages = []
    for w in range(jobs):
        st = build / f"stage-{row.id}-w{w}"
        stage_maker(st)
        stages.append(st)
    rel = staged_path(row.path)
    # the clean tree first: the tests must pass, and their time sets the timeout
    with tempfile.TemporaryDirectory(prefix="kafsim-mut-") as cache:
        status, base = _pytest(stages[0], _selection(row), Path(cache), timeout=1800, nice=nice)
    if status != "survived":
        raise SystemExit(f"{row.id}: the tests {row.tests} fail on the clean tree ({status})")
    timeout = 3 * base + 60
    incs = sorted({h.parent for h in (stages[0] / "kafsim").rglob("*.h")})
    check_syntax = _compiles(stages[0] / rel, incs)
    results: list[dict | None] = [None] * len(chosen)
    # per-mutant results, kept between runs: a mutant of the same source is not run again when it
    # was killed, or when it survived and the tests are unchanged (new tests re-check survivors)
    memo_path = build / f"{row.id}-mutants.json"
    memo = json.loads(memo_path.read_text()) if memo_path.exists() else {}
    src_sha = hashlib.sha256(source.encode()).hexdigest()
    tests_sha = hashlib.sha256(b"".join((repo / t).read_bytes() for t in row.tests) + row.k.encode()).hexdigest()
    lock = threading.Lock()

    def worker(w: int):
        st = stages[w]
        target = st / rel
        for i in range(w, len(chosen), jobs):
            m = chosen[i]
            old = memo.get(m.ident())
            if old and old["src"] == src_sha and (old["result"]["status"] in ("killed", "timeout", "invalid")
                                                   or old["tests"] == tests_sha):
                results[i] = old["result"]
                continue
            target.write_text(m.apply(source))
            if check_syntax and not _compiles(target, [st / p.relative_to(stages[0])
                                                       for p in incs]):
                results[i] = {"name": m.ident(), "status": "invalid", "kind": m.kind, "line": m.line}
                with lock:
                    memo[m.ident()] = {"src": src_sha, "tests": tests_sha, "result": results[i]}
                print(f"[mutation] {row.id} {i + 1}/{len(chosen)} {m.ident()}: invalid (does not compile)", flush=True)
                continue
            with tempfile.TemporaryDirectory(prefix="kafsim-mut-") as cache:
                status, dt = _pytest(st, _selection(row), Path(cache), timeout, nice)
            results[i] = {"name": m.ident(), "status": status, "kind": m.kind, "line": m.line,
                          "function": _function_at(source, m.start),
                          "removed": _line_text(source, m.start),
                          "added": _line_text(m.apply(source), m.start), "seconds": round(dt, 1)}
            with lock:
                memo[m.ident()] = {"src": src_sha, "tests": tests_sha, "result": results[i]}
                memo_path.write_text(json.dumps(memo, indent=0))
            print(f"[mutation] {row.id} {i + 1}/{len(chosen)} {m.ident()}: {status} ({dt:.0f} s)", flush=True)
        target.write_text(source)

    with ThreadPoolExecutor(jobs) as ex:
        list(ex.map(worker, range(jobs)))
    valid = [r for r in results if r and r["status"] != "invalid"]
    return {"id": row.id, "path": row.path, "kind": "c", "seed": row.seed, "population": len(population),
            "sampled": len(chosen), "invalid": len(chosen) - len(valid), "baseline_s": round(base, 1),
            "mutants": valid}


def _line_text(source: str, pos: int) -> str:
    a = source.rfind("\n", 0, pos) + 1
    b = source.find("\n", pos)
    return source[a:b if b >= 0 else None].strip()


_FUNC = re.compile(r"^[A-Za-z_][\w \t\*]*?\b([A-Za-z_]\w*)\s*\([^;{]*\)\s*\{", re.M)


def _function_at(source: str, pos: int) -> str:
    """The C function whose definition starts last before ``pos`` (a good guess at top level)."""
    name = ""
    for m in _FUNC.finditer(source, 0, pos):
        name = m.group(1)
    return name
