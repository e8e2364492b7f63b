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

# Files whose text must not refer to the internal design notes or to tracker numbers: everything
# under the paths of `grep -rniE "DESIGN\.md|issue [0-9]" README.md docs ddct_gym baselines agents
# train.py evaluate.py` (binary files too, as grep reads them; caches aside), plus the other
# documents, mkdocs.yml, the Makefile, the benchmarks and the tests.
CHECKED_PATHS = ("README.md", "docs", "ddct_gym", "baselines", "agents", "train.py", "evaluate.py")


def _files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    return [p for p in path.rglob("*") if p.is_file() and "__pycache__" not in p.parts]


CLEAN = sorted({
    *DOCUMENTS, ROOT / "mkdocs.yml", ROOT / "Makefile",
    *(f for name in CHECKED_PATHS for f in _files(ROOT / name)),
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
        text = path.read_bytes().decode("utf-8", errors="replace")  # binary files as grep reads them
        for number, line in enumerate(text.splitlines(), 1):
            if FORBIDDEN.search(line):
                hits.append(f"{_rel(path)}:{number}: {line.strip()[:200]}")
    assert not hits, "\n".join(hits)
