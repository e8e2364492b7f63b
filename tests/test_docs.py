"""The user's documents: README size, links that resolve, no references to internal notes.

Links of README.md, the other READMEs and docs/*.md must point to files that exist (and, for
Markdown targets, to headings that exist). Under docs/, ``img/<path>`` is the copy of the
repository's ``<path>`` that ``make docs`` makes, so it resolves to ``<path>``.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README_LIMIT = 12 * 1024  # bytes

DOCUMENTS = sorted({ROOT / "README.md", ROOT / "baselines" / "README.md",
                    *ROOT.glob("agents/pretrained/*/README.md"), *(ROOT / "docs").glob("*.md")})

# Files whose text must not refer to the internal design notes or to tracker numbers: the
# documents and the modules whose docstrings the documentation owns. The rest of the tree
# (ddct_gym/env.py, driveline.py, suites.py, agents/loading.py, train.py, evaluate.py, ...) is
# owned elsewhere and not checked here.
CLEAN = sorted({
    *DOCUMENTS, ROOT / "mkdocs.yml", ROOT / "Makefile",
    *(ROOT / "docs").rglob("*.md"),
    *(ROOT / "ddct_gym" / f"{name}.py" for name in
      ("scenarios", "params", "rollout", "metrics", "engine", "rendering", "demo", "sb3")),
    *(ROOT / "baselines").glob("*.py"),
    *(ROOT / "agents" / f"{name}.py" for name in
      ("shaping", "residual", "plan_bandit", "curves", "front_curve", "plan_effect")),
    *(ROOT / "benchmarks").glob("*.py"),
    *(ROOT / "tests").glob("*.py"),
})
# The pattern of `grep -rniE "DESIGN\.md|issue [0-9]"`, spelled so that this file does not match it.
FORBIDDEN = re.compile("DESIGN" + r"\.md|issue [0-9]", re.IGNORECASE)

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def _slug(heading: str) -> str:
    """The anchor Python-Markdown's toc gives a heading (its default slugify)."""
    text = re.sub(r"[`*_]", "", heading)
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def _anchors(path: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.DOTALL)
    return {_slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.+?)\s*#*\s*$", text, re.MULTILINE)}


def _links(path: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.DOTALL)
    text = re.sub(r"`[^`\n]*`", "", text)
    return LINK.findall(text)


def _resolve(document: Path, target: str) -> Path:
    if document.parent == ROOT / "docs" and target.startswith("img/"):
        return ROOT / target[len("img/"):]
    return (document.parent / target).resolve()


def test_readme_is_at_most_12_kib():
    size = (ROOT / "README.md").stat().st_size
    assert size <= README_LIMIT, f"README.md is {size} bytes, above {README_LIMIT}"


@pytest.mark.parametrize("document", DOCUMENTS, ids=_rel)
def test_links_point_to_files_and_headings_that_exist(document):
    broken = []
    for target in _links(document):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto: ...
            continue
        file_part, _, anchor = target.partition("#")
        path = _resolve(document, file_part) if file_part else document
        if not path.exists():
            broken.append(f"{target}: no file {path}")
        elif anchor and path.suffix == ".md" and anchor not in _anchors(path):
            broken.append(f"{target}: no heading #{anchor} in {_rel(path)}")
    assert not broken, f"{_rel(document)}: " + "; ".join(broken)


def test_every_docs_page_is_in_the_site_navigation():
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = {p.name for p in (ROOT / "docs").glob("*.md")}
    missing = sorted(p for p in pages if f": {p}" not in nav)
    assert not missing, f"docs pages missing from mkdocs.yml's nav: {missing}"


def test_no_references_to_internal_notes():
    hits = []
    for path in CLEAN:
        if not path.is_file():
            continue
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if FORBIDDEN.search(line):
                hits.append(f"{_rel(path)}:{number}: {line.strip()}")
    assert not hits, "\n".join(hits)
