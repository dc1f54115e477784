"""Comments and docstrings in ``src/terracld`` state what the code does: no tuning history,
no check-world or issue citations, no quoted scores, and at most 20 % of the source lines."""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "terracld"
MAX_SHARE = 0.20

_ORDINALS = (
    "first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|eleventh|twelfth|"
    "thirteenth|fourteenth|fifteenth|sixteenth|seventeenth|eighteenth|nineteenth|twentieth|"
    r"\d+(st|nd|rd|th)"
)
NARRATIVE = [
    re.compile(pattern, re.IGNORECASE)
    for pattern in (
        rf"\b({_ORDINALS}) pass\b",
        r"\bpass(es)? \d+",
        r"check world",
        r"\bissue \d+",
        r"history\.md",
        r"(?<!docs/)DESIGN\.md",  # the external file; docs/design.md is the repository's
        r"\bmIoU (of )?[0-9.]+",
        r"[+−-]0\.\d+ summed",
    )
]


def comments(source: str) -> list[tuple[int, str]]:
    """``(line, text)`` of every ``#`` comment in ``source``."""
    tokens = tokenize.generate_tokens(io.StringIO(source).readline)
    return [(tok.start[0], tok.string) for tok in tokens if tok.type == tokenize.COMMENT]


def docstrings(source: str) -> list[tuple[int, int, str]]:
    """``(first line, last line, text)`` of every module, class and function docstring."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        body = node.body
        if (
            body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            expr = body[0]
            found.append((expr.lineno, expr.end_lineno or expr.lineno, expr.value.value))
    return found


def narrative(source: str, name: str = "<string>") -> list[str]:
    """``name:line: text`` for each comment or docstring line that matches a narrative pattern."""
    hits = []
    texts = [(line, text) for line, text in comments(source)]
    for first, _, text in docstrings(source):
        texts += [(first + offset, part) for offset, part in enumerate(text.splitlines())]
    for line, text in sorted(texts):
        for pattern in NARRATIVE:
            match = pattern.search(text)
            if match:
                hits.append(f"{name}:{line}: {match.group(0)!r} in {text.strip()!r}")
    return hits


def comment_lines(source: str) -> tuple[int, int]:
    """``(comment and docstring lines, non-blank lines)`` of ``source``; a line holding both
    code and a trailing comment counts as a comment line."""
    lines = {line for line, _ in comments(source)}
    for first, last, _ in docstrings(source):
        lines.update(range(first, last + 1))
    non_blank = {i for i, text in enumerate(source.splitlines(), 1) if text.strip()}
    return len(lines & non_blank), len(non_blank)


def sources() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", sources(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_comments_and_docstrings_hold_no_narrative(path: Path) -> None:
    hits = narrative(path.read_text(), str(path.relative_to(ROOT)))
    assert not hits, "narrative in comments or docstrings:\n" + "\n".join(hits)


def test_comments_and_docstrings_are_at_most_a_fifth_of_the_source() -> None:
    commented = total = 0
    for path in sources():
        c, t = comment_lines(path.read_text())
        commented += c
        total += t
    share = commented / total
    assert share <= MAX_SHARE, (
        f"comments and docstrings are {share:.1%} of the {total} non-blank lines of "
        f"src/terracld ({commented} lines); at most {MAX_SHARE:.0%}"
    )


@pytest.mark.parametrize(
    "text",
    [
        "# chosen in the sixth pass\n",
        "# see pass 3\n",
        "# check worlds 4 and 5\n",
        "# fixes issue 12\n",
        "# docs/history.md has the story\n",
        "# DESIGN.md §4\n",
        "# mIoU 0.47 on validation\n",
        "# worth +0.18 summed\n",
        "# the 12th pass\n",
        'def f():\n    """Tuned in the First Pass."""\n',
        '"""Module.\n\nThe mIoU of 0.3 came from\nthe second pass.\n"""\n',
    ],
)
def test_the_checker_finds_narrative(text: str) -> None:
    assert narrative(text)


def test_the_checker_names_file_and_line() -> None:
    source = 'x = 1\n\n\ndef f():\n    """Fine.\n\n    Set in the sixth pass."""\n'
    assert narrative(source, "a.py") == ["a.py:7: 'sixth pass' in 'Set in the sixth pass.'"]


def test_the_checker_passes_contracts() -> None:
    source = (
        '"""Heights in metres; points uniform over δz give 0.29."""\n'
        "for item in items:  # one pass over the items\n"
        "    pass\n"
    )
    assert narrative(source) == []
    assert comment_lines(source) == (2, 3)
