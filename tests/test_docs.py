"""The code cites only documents in the repository: docs/protocol.md by numbered section.

The behaviour specification and design notes the project started from are not part of the
repository, so a comment citing them cannot be followed; docs/protocol.md replaces them.
"""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROTOCOL = ROOT / "docs" / "protocol.md"
CODE_DIRS = ("jaxvis", "experiments", "benchmarks", "tests")
# Documents outside the repository, spelled so that this file does not match itself.
EXTERNAL = re.compile(r"\b(?:" + "SP" + "EC" + "|" + "DES" + "IGN" + r")\b")
# "docs/protocol.md §4", "docs/protocol.md §11-§13", "docs/protocol.md §1, §2".
CITATION = re.compile(r"docs/protocol\.md\s+(§\d+(?:\s*(?:-|,|and)\s*§?\d+)*)")
HEADING = re.compile(r"^## (\d+)\. ", flags=re.M)
README_ANCHOR = re.compile(r"docs/protocol\.md#([\w-]+)")


def _files(pattern: str) -> list[Path]:
    files = [p for d in CODE_DIRS for p in sorted((ROOT / d).rglob(pattern))]
    return [p for p in files if "__pycache__" not in p.parts]


def _lines(paths: list[Path]):
    for path in paths:
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            yield f"{path.relative_to(ROOT)}:{number}", line


def _sections() -> list[int]:
    return [int(n) for n in HEADING.findall(PROTOCOL.read_text(encoding="utf-8"))]


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_protocol_sections_are_numbered_in_order():
    sections = _sections()
    assert sections == list(range(1, len(sections) + 1)), sections


def test_code_cites_no_document_outside_the_repository():
    docs = [ROOT / "README.md", ROOT / "benchmarks" / "README.md"]
    paths = _files("*.py") + _files("*.yaml") + docs
    hits = [f"{where}: {line.strip()}" for where, line in _lines(paths) if EXTERNAL.search(line)]
    assert not hits, "cite docs/protocol.md instead:\n" + "\n".join(hits)


def test_cited_protocol_sections_exist():
    sections = set(_sections())
    missing = []
    for where, line in _lines(_files("*.py") + _files("*.yaml") + [ROOT / "README.md"]):
        for citation in CITATION.findall(line):
            cited = {int(n) for n in re.findall(r"\d+", citation)}
            if not cited <= sections:
                missing.append(f"{where}: §{sorted(cited - sections)} in {line.strip()}")
    assert not missing, "no such section in docs/protocol.md:\n" + "\n".join(missing)


def test_readme_links_to_protocol_headings():
    text = PROTOCOL.read_text(encoding="utf-8")
    anchors = {_slug(h) for h in re.findall(r"^#+ (.+)$", text, flags=re.M)}
    linked = README_ANCHOR.findall((ROOT / "README.md").read_text(encoding="utf-8"))
    assert linked, "README.md should link to docs/protocol.md sections"
    assert set(linked) <= anchors, sorted(set(linked) - anchors)
