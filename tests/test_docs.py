"""The documentation's links and the code's pointers into it lead to files that exist."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MARKDOWN_LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
DOC_POINTER = re.compile(r"docs/[A-Za-z0-9_./-]+\.(?:md|png|sh)")


def documents() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("doc", documents(), ids=lambda p: p.name)
def test_relative_links_lead_to_files(doc: Path) -> None:
    missing = [
        target
        for target in MARKDOWN_LINK.findall(doc.read_text())
        if "://" not in target
        and not target.startswith("../shared")  # kept beside the repository, not in it
        and not (doc.parent / target).exists()
    ]
    assert not missing, f"{doc.name} links to files that do not exist: {missing}"


def test_pointers_into_docs_name_files_that_exist() -> None:
    sources = [*ROOT.glob("src/terracld/**/*.py"), *ROOT.glob("src/terracld/**/*.yaml")]
    sources += [*ROOT.glob("benchmarks/*.py"), *documents()]
    missing = {
        f"{path.relative_to(ROOT)}: {pointer}"
        for path in sources
        for pointer in DOC_POINTER.findall(path.read_text())
        if not (ROOT / pointer).exists()
    }
    assert not missing, f"pointers to missing docs: {sorted(missing)}"
