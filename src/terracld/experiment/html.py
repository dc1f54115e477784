"""``report.html`` beside every ``report.md``: one self-contained page that a browser opens offline.

Rendered with markdown-it-py (CommonMark + tables); local images are embedded as ``data:`` URIs.
"""

from __future__ import annotations

import base64
import html
import mimetypes
from pathlib import Path

from terracld.io import atomic_write_text

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 72rem; margin: 2rem auto; padding: 0 1rem;
       line-height: 1.45; color: #222; }
table { border-collapse: collapse; margin: 1rem 0; font-size: 0.92rem; }
th, td { border: 1px solid #ccc; padding: 0.25rem 0.6rem; text-align: right; }
th:first-child, td:first-child { text-align: left; }
thead { background: #f2f2f2; }
img { max-width: 100%; height: auto; display: block; margin: 0.5rem 0; }
pre { background: #f6f6f6; padding: 0.8rem; overflow-x: auto; font-size: 0.85rem; }
"""


def data_uri(path: Path) -> str:
    """The file as a ``data:`` URI, its type from its suffix."""
    kind = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
    return f"data:{kind};base64,{base64.b64encode(path.read_bytes()).decode('ascii')}"


def markdown_to_html(markdown: str, folder: Path) -> str:
    """A whole HTML page of ``markdown``; images relative to ``folder`` are embedded."""
    from markdown_it import MarkdownIt

    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    tokens = md.parse(markdown)
    title = "terracld report"
    for k, token in enumerate(tokens):
        if token.type == "heading_open" and token.tag == "h1" and k + 1 < len(tokens):
            title = tokens[k + 1].content
            break
    for token in tokens:
        for child in token.children or []:
            src = child.attrGet("src") if child.type == "image" else None
            if isinstance(src, str) and "://" not in src and not src.startswith("data:"):
                image = folder / src
                if image.is_file():
                    child.attrSet("src", data_uri(image))
    body = fold_configuration(md.renderer.render(tokens, md.options, {}))
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{STYLE}</style>\n</head>\n"
        f"<body>\n{body}</body>\n</html>\n"
    )


def fold_configuration(body: str) -> str:
    """The ``Configuration`` section's code block folded (``<details>``), open on a click."""
    import re

    return re.sub(
        r"<h2>Configuration</h2>\n(<pre>.*?</pre>)",
        r"<details><summary><strong>Configuration</strong> (the resolved settings)</summary>"
        r"\n\1</details>",
        body,
        count=1,
        flags=re.DOTALL,
    )


def write_html_report(markdown_path: Path) -> Path:
    """Write ``report.html`` beside the Markdown report ``markdown_path``; its path."""
    out = markdown_path.with_suffix(".html")
    text = markdown_path.read_text(encoding="utf-8")
    atomic_write_text(out, markdown_to_html(text, markdown_path.parent))
    return out
