"""A report as a list of blocks, and its two renderings: Markdown with figure files, self-contained HTML.

The report's content is built once (`toolkit.report.build`) as `Block`s;
the renderers below only lay it out, so the Markdown and the HTML can never
say different things. The HTML inlines every figure as a base64 data URI
and carries its own small stylesheet: it opens offline, from any folder,
and can be mailed or attached to a CI run as one file.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Heading:
    text: str
    level: int = 2


@dataclass(frozen=True)
class Paragraph:
    text: str


@dataclass(frozen=True)
class Table:
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""


@dataclass(frozen=True)
class Figure:
    """A PNG image; `name` is its file name beside report.md."""

    name: str
    png: bytes
    caption: str


@dataclass(frozen=True)
class Gallery:
    """Figures shown side by side (the failure gallery)."""

    figures: tuple[Figure, ...]
    caption: str = ""


Block = Heading | Paragraph | Table | Figure | Gallery


@dataclass
class Report:
    title: str
    blocks: list[Block] = field(default_factory=list)

    def add(self, *blocks: Block) -> None:
        self.blocks.extend(blocks)


def figures_of(report: Report) -> list[Figure]:
    out: list[Figure] = []
    for block in report.blocks:
        if isinstance(block, Figure):
            out.append(block)
        elif isinstance(block, Gallery):
            out.extend(block.figures)
    return out


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def to_markdown(report: Report, figures_dir: str) -> str:
    """Markdown whose figures are `figures_dir/<name>` (relative to report.md)."""
    lines = [f"# {report.title}", ""]
    for block in report.blocks:
        if isinstance(block, Heading):
            lines += ["#" * block.level + " " + block.text, ""]
        elif isinstance(block, Paragraph):
            lines += [block.text, ""]
        elif isinstance(block, Table):
            if block.caption:
                lines += [block.caption, ""]
            lines.append("| " + " | ".join(_md_cell(h) for h in block.header) + " |")
            lines.append("|" + "|".join("---" for _ in block.header) + "|")
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in block.rows]
            lines.append("")
        elif isinstance(block, Figure):
            lines += [f"![{block.caption}]({figures_dir}/{block.name})", "", f"*{block.caption}*", ""]
        else:
            if block.caption:
                lines += [block.caption, ""]
            for fig in block.figures:
                lines += [f"![{fig.caption}]({figures_dir}/{fig.name})", "", fig.caption, ""]
    return "\n".join(lines).rstrip() + "\n"


_STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#1d1d1f;line-height:1.45}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:.9em}
th,td{border:1px solid #ccc;padding:.3em .6em;text-align:left;vertical-align:top}
th{background:#f2f2f2}
figure{margin:1em 0}
figcaption{font-size:.9em;color:#555}
.gallery{display:flex;flex-wrap:wrap;gap:1em}
.gallery figure{width:320px;margin:0}
.gallery img{width:320px}
img{max-width:100%}
caption{caption-side:top;text-align:left;font-weight:600;padding-bottom:.3em}
"""


def _img(fig: Figure) -> str:
    data = base64.b64encode(fig.png).decode("ascii")
    alt = html.escape(fig.caption, quote=True)
    return f'<img alt="{alt}" src="data:image/png;base64,{data}">'


def to_html(report: Report) -> str:
    """One self-contained HTML page (no network: figures inlined, no scripts, no external CSS)."""
    e = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(report.title)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>{e(report.title)}</h1>",
    ]
    for block in report.blocks:
        if isinstance(block, Heading):
            parts.append(f"<h{block.level}>{e(block.text)}</h{block.level}>")
        elif isinstance(block, Paragraph):
            parts.append(f"<p>{e(block.text)}</p>")
        elif isinstance(block, Table):
            caption = f"<caption>{e(block.caption)}</caption>" if block.caption else ""
            head = "".join(f"<th>{e(h)}</th>" for h in block.header)
            body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in block.rows)
            parts.append(f"<table>{caption}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif isinstance(block, Figure):
            parts.append(f"<figure>{_img(block)}<figcaption>{e(block.caption)}</figcaption></figure>")
        else:
            if block.caption:
                parts.append(f"<p>{e(block.caption)}</p>")
            items = "".join(
                f"<figure>{_img(f)}<figcaption>{e(f.caption)}</figcaption></figure>" for f in block.figures
            )
            parts.append(f'<div class="gallery">{items}</div>')
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_report(report: Report, out_dir: Path) -> tuple[Path, Path]:
    """report.md (+ figures/*.png) and report.html under out_dir; returns both paths."""
    figures = out_dir / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    for fig in figures_of(report):
        (figures / fig.name).write_bytes(fig.png)
    md, page = out_dir / "report.md", out_dir / "report.html"
    md.write_text(to_markdown(report, "figures"), encoding="utf-8")
    page.write_text(to_html(report), encoding="utf-8")
    return md, page
