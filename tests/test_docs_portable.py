"""Docs that work outside this repository (issue 22, points 11 and 12).

- Every link and image of README.md and docs/**.md whose target is relative points at a file of
  this repository that exists (and, for ``#anchor`` into a markdown file, at one of its headings),
  and no path written in the text leaves the repository (a reader of a clone has nothing else).
- kafsim is not on PyPI: every ``pip install`` in the docs and the CI examples installs kafsim from
  a git URL, a wheel or a checkout, never by the bare name; the CI examples parse as YAML.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import yaml
from packaging.requirements import Requirement

from .cli_helpers import REPO

DOCS = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
EXAMPLES = sorted((REPO / "docs" / "examples").glob("*.yml"))

_FENCE = re.compile(r"^```.*?^```", re.S | re.M)
#: an inline code span (`...`, ``...``): what it holds is code, not a link (a mutant's source line, say)
_CODE = re.compile(r"(`+)(?:(?!\1).)+?\1")
_INLINE = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_REFDEF = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$", re.M)
_HTML = re.compile(r"<(?:a|img|source)\b[^>]*?\b(?:href|src)\s*=\s*[\"']([^\"']+)[\"']", re.I)
_SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")
#: a path in the text that climbs out of its folder, or an absolute path into a machine's home/work
_CLIMB = re.compile(r"(?<![\w./-])((?:\.\./)+[\w.-][\w./-]*)")
_ABS = re.compile(r"(?<![\w.-])(/(?:work|home|root|Users)/[\w./-]+)")


def links(text: str) -> list[str]:
    """Targets of the inline links and images, reference definitions and HTML links/images (not
    inside code blocks or code spans)."""
    text = _CODE.sub("", _FENCE.sub("", text))
    return [m.group(1) for rx in (_INLINE, _REFDEF, _HTML) for m in rx.finditer(text)]


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    h = re.sub(r"[`*_]|\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip()).lower()
    return re.sub(r"[^\w\- ]", "", h).replace(" ", "-")


def anchors(md: Path) -> set[str]:
    text = _FENCE.sub("", md.read_text())
    return {slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.*?)\s*#*\s*$", text, re.M)}


def link_problems(doc: Path) -> list[str]:
    out = []
    for target in links(doc.read_text()):
        if _SCHEME.match(target):
            continue                                          # http(s), mailto: not a path
        path, _, anchor = target.partition("#")
        dest = (doc.parent / path).resolve() if path else doc
        where = f"{doc.relative_to(REPO)}: link {target!r}"
        if not dest.is_relative_to(REPO):
            out.append(f"{where} leaves the repository")
        elif not dest.exists():
            out.append(f"{where}: {dest.relative_to(REPO)} does not exist")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            out.append(f"{where}: {dest.relative_to(REPO)} has no heading #{anchor}")
    text = doc.read_text()
    for rx in (_INLINE, _REFDEF, _HTML):                     # checked above as links
        text = rx.sub("", text)
    for m in _CLIMB.finditer(text):
        dest = (doc.parent / m.group(1)).resolve()
        if not dest.is_relative_to(REPO) or not dest.exists():
            out.append(f"{doc.relative_to(REPO)}: path {m.group(1)!r} is not a file of the repository")
    for m in _ABS.finditer(text):
        out.append(f"{doc.relative_to(REPO)}: absolute path {m.group(1)!r} (a clone does not have it)")
    return out


def test_no_link_or_path_of_the_docs_leaves_the_repository():
    problems = [p for doc in DOCS for p in link_problems(doc)]
    assert problems == []
    assert sum(len(links(d.read_text())) for d in DOCS) >= 8      # the parser does find the links


def test_the_link_checker_catches_what_it_must(tmp_path, monkeypatch):
    doc = REPO / "docs" / "ci.md"
    fake = {
        "[a](../../outside.md)": "leaves the repository",
        "![b](missing.png)": "does not exist",
        "[c](cosimulation.md#no-such-heading)": "no heading",
        "[d]: ../shared/x.md": "does not exist",
        '<img src="nothere.png">': "does not exist",
        "see ../shared/notes/style-anchors.md": "not a file of the repository",
        "see /work/shared/notes": "absolute path",
    }
    real = Path.read_text
    for text, expected in fake.items():
        monkeypatch.setattr(Path, "read_text", lambda self, *a, t=text, **k: t if self == doc else real(self, *a, **k))
        got = link_problems(doc)
        assert len(got) == 1 and expected in got[0], (text, got)
    for ok in ("[e](cosimulation.md#assessments)", "[f](https://example.org/x)", "## 2. Run them (in `CI`)\n[g](#2-run-them-in-ci)",
               "```\n[h](../../nowhere)\n```"):
        monkeypatch.setattr(Path, "read_text", lambda self, *a, t=ok, **k: t if self == doc else real(self, *a, **k))
        assert link_problems(doc) == [], ok


# ---------------------------------------------------------------------------------------------
# point 12: kafsim is not on PyPI
def pip_installs(command: str) -> list[list[str]]:
    """The arguments of every `pip install` in a shell command or script (comments dropped)."""
    out = []
    for line in command.splitlines():
        try:
            words = shlex.split(line, comments=True)
        except ValueError:
            continue
        for i in range(len(words) - 1):
            if re.fullmatch(r"(.*/)?pip3?", words[i]) and words[i + 1] == "install":
                out.append([w for w in words[i + 2:] if not w.startswith("-")])
    return out


def names_pypi_kafsim(arg: str) -> bool:
    """True for a requirement that pip would look up on an index: `kafsim`, `kafsim[x]`, `kafsim>=1`."""
    if arg.startswith((".", "/", "git+", "file:", "http")) or arg.endswith(".whl"):
        return False
    try:
        req = Requirement(arg)
    except Exception:
        return False
    return req.name.lower() == "kafsim" and req.url is None


def _expand(cmd: str, env: dict) -> str:
    return re.sub(r"\$\{(\w+)\}|\$(\w+)", lambda m: str(env.get(m.group(1) or m.group(2), m.group(0))), cmd)


def example_commands(path: Path) -> list[str]:
    """Every shell command of a GitHub Actions workflow (``run``) or GitLab job (``script``),
    with the ``env``/``variables`` it sees expanded."""
    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict), path
    cmds = []

    def walk(node, env):
        if isinstance(node, dict):
            env = {**env, **(node.get("env") or {}), **(node.get("variables") or {})}
            for key, value in node.items():
                if key == "run" and isinstance(value, str):
                    cmds.append(_expand(value, env))
                elif key in ("script", "before_script", "after_script"):
                    cmds.extend(_expand(c, env) for c in ([value] if isinstance(value, str) else value))
                else:
                    walk(value, env)
        elif isinstance(node, list):
            for item in node:
                walk(item, env)

    walk(data, {})
    return cmds


def test_the_ci_examples_parse_and_install_kafsim_from_a_url_not_pypi():
    assert {p.name for p in EXAMPLES} == {"github-actions-kafsim.yml", "gitlab-ci-kafsim.yml"}
    for path in EXAMPLES:
        installs = [a for c in example_commands(path) for a in pip_installs(c)]
        assert installs, f"{path.name}: no pip install found"
        for args in installs:
            assert not any(names_pypi_kafsim(a) for a in args), (path.name, args)
            reqs = [Requirement(a) for a in args if " @ " in a]
            assert [r.name for r in reqs] == ["kafsim"] and reqs[0].url.startswith("git+https://"), args
            assert reqs[0].extras == {"cluster"}
        assert any("kafsim test" in c for c in example_commands(path))


def test_no_doc_installs_kafsim_by_its_bare_name():
    found = []
    for doc in DOCS:
        for m in re.finditer(r"pip install[^\n`]*", doc.read_text()):
            line = m.group(0)
            for args in pip_installs(line.rstrip("'\"") if line.count("'") % 2 else line):
                found += [(doc.name, a) for a in args if names_pypi_kafsim(a)]
    assert found == []
    readme = (REPO / "README.md").read_text()
    assert "not on PyPI" in readme and "git+https://" in readme


@pytest.mark.parametrize("arg, pypi", [("kafsim", True), ("kafsim[cluster]", True), ("kafsim>=0.1", True),
                                       ("KafSim[cluster,python-controller]", True),
                                       ("kafsim[cluster] @ git+https://github.com/o/kafsim.git", False),
                                       ("kafsim @ file:///tmp/kafsim-0.1.0-py3-none-any.whl", False),
                                       ("./dist/kafsim-0.1.0-py3-none-any.whl", False), (".", False),
                                       (".[test,cluster]", False), ("numpy", False)])
def test_the_pypi_check_itself(arg, pypi):
    assert names_pypi_kafsim(arg) is pypi
    assert names_pypi_kafsim(shlex.split(f"pip install '{arg}'")[2]) is pypi
