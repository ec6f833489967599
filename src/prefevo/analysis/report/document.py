"""A tiny document model, rendered twice: Markdown and HTML from the same blocks.

The report writes both files from one :class:`Document` rather than through a
Markdown library: the HTML needs no extra dependency and says exactly what the
Markdown says.
"""

from __future__ import annotations

import html
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

_MD_SPECIAL = re.compile(r"([\\`*_\[\]<>|#])")


def _md(text: str) -> str:
    """Escape text for Markdown so that names like ``a_b_c`` show as written."""
    return _MD_SPECIAL.sub(r"\\\1", text)


@dataclass
class Document:
    """Blocks of a report: headings, paragraphs, tables, figures, code, lists."""

    title: str
    blocks: list[tuple[str, Any]] = field(default_factory=list)

    def heading(self, level: int, text: str) -> None:
        self.blocks.append(("heading", (level, text)))

    def paragraph(self, text: str) -> None:
        self.blocks.append(("paragraph", text))

    def bullets(self, items: Sequence[str]) -> None:
        self.blocks.append(("bullets", list(items)))

    def table(self, header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
        self.blocks.append(("table", (list(header), [list(r) for r in rows])))

    def figure(self, image: str, caption: str, link: str | None = None) -> None:
        """An image by relative path, with a caption and an optional link (the PDF)."""
        self.blocks.append(("figure", (image, caption, link)))

    def code(self, text: str, language: str = "") -> None:
        self.blocks.append(("code", (text, language)))

    def include(self, other: Document, heading: str) -> None:
        """``other``'s blocks under a heading of level 1, its own headings one level
        down (its title is replaced by ``heading``): one page holding several reports."""
        self.heading(1, heading)
        for kind, value in other.blocks:
            if kind == "heading":
                level, text = value
                value = (level + 1, text)
            self.blocks.append((kind, value))

    def markdown(self) -> str:
        out = [f"# {_md(self.title)}", ""]
        for kind, value in self.blocks:
            if kind == "heading":
                level, text = value
                out += ["#" * (level + 1) + " " + _md(text), ""]
            elif kind == "paragraph":
                out += [_md(value), ""]
            elif kind == "bullets":
                out += [f"- {_md(item)}" for item in value] + [""]
            elif kind == "table":
                header, rows = value
                out.append("| " + " | ".join(_md(h) for h in header) + " |")
                out.append("|" + "|".join("---" for _ in header) + "|")
                out += ["| " + " | ".join(_md(c) for c in row) + " |" for row in rows]
                out.append("")
            elif kind == "figure":
                image, caption, link = value
                out += [f"![{_md(caption)}]({image})", ""]
                tail = f" ([PDF]({link}))" if link else ""
                out += [f"*{_md(caption)}*{tail}", ""]
            elif kind == "code":
                text, language = value
                longest = max((len(m) for m in re.findall(r"`+", text)), default=0)
                fence = "`" * max(3, longest + 1)
                out += [fence + language, text.rstrip("\n"), fence, ""]
        return "\n".join(out).rstrip("\n") + "\n"

    def html(self) -> str:
        e = html.escape
        body = [f"<h1>{e(self.title)}</h1>"]
        for kind, value in self.blocks:
            if kind == "heading":
                level, text = value
                body.append(f"<h{level + 1}>{e(text)}</h{level + 1}>")
            elif kind == "paragraph":
                body.append(f"<p>{e(value)}</p>")
            elif kind == "bullets":
                body.append("<ul>" + "".join(f"<li>{e(i)}</li>" for i in value) + "</ul>")
            elif kind == "table":
                header, rows = value
                head = "".join(f"<th>{e(h)}</th>" for h in header)
                lines = "".join(
                    "<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in rows
                )
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{lines}</tbody></table>")
            elif kind == "figure":
                image, caption, link = value
                tail = f' (<a href="{e(link)}">PDF</a>)' if link else ""
                body.append(
                    f'<figure><img src="{e(image)}" alt="{e(caption)}">'
                    f"<figcaption>{e(caption)}{tail}</figcaption></figure>"
                )
            elif kind == "code":
                text, _ = value
                body.append(f"<pre><code>{e(text)}</code></pre>")
        style = (
            "body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em;"
            "line-height:1.4}table{border-collapse:collapse;margin:1em 0}"
            "th,td{border:1px solid #bbb;padding:.25em .6em;text-align:left}"
            "th{background:#eee}img{max-width:100%}pre{background:#f5f5f5;padding:.6em;"
            "overflow-x:auto}figure{margin:1em 0}figcaption{font-style:italic}"
        )
        return (
            '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f"<title>{e(self.title)}</title>\n<style>{style}</style>\n</head>\n<body>\n"
            + "\n".join(body)
            + "\n</body>\n</html>\n"
        )
