"""A small document model for benchmark reports, written as Markdown and as self-contained HTML.

A :class:`Document` is a list of blocks (headings, paragraphs, tables, code, images). Markdown
refers to image files written next to it; HTML embeds every image as base64, so that
``report.html`` is one file that opens anywhere. (Reporting for the experiments of Section VI.)
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Document:
    """Blocks of a report, in order.

    Attributes
    ----------
    title : str
    blocks : list of tuple
        ``("heading", level, text)``, ``("paragraph", text)``, ``("table", headers, rows)``,
        ``("code", text)``, ``("image", png_bytes, file_name, caption)``.
    """

    title: str
    blocks: list = field(default_factory=list)

    def heading(self, text: str, level: int = 2) -> None:
        self.blocks.append(("heading", int(level), str(text)))

    def paragraph(self, text: str) -> None:
        self.blocks.append(("paragraph", str(text)))

    def table(self, headers, rows) -> None:
        self.blocks.append(
            ("table", [str(h) for h in headers], [[_cell(v) for v in row] for row in rows])
        )

    def code(self, text: str) -> None:
        self.blocks.append(("code", str(text)))

    def image(self, png: bytes, file_name: str, caption: str = "") -> None:
        self.blocks.append(("image", bytes(png), str(file_name), str(caption)))

    # -- output -----------------------------------------------------------------------------
    def to_markdown(self, image_dir: str = "plots") -> str:
        """Markdown text; images are referenced as ``<image_dir>/<file_name>``."""
        lines = [f"# {self.title}", ""]
        for block in self.blocks:
            kind = block[0]
            if kind == "heading":
                lines += ["#" * block[1] + " " + block[2], ""]
            elif kind == "paragraph":
                lines += [block[1], ""]
            elif kind == "table":
                headers, rows = block[1], block[2]
                lines.append("| " + " | ".join(_md_escape(h) for h in headers) + " |")
                lines.append("|" + "---|" * len(headers))
                for row in rows:
                    lines.append("| " + " | ".join(_md_escape(v) for v in row) + " |")
                lines.append("")
            elif kind == "code":
                lines += ["```", block[1], "```", ""]
            elif kind == "image":
                lines += [f"![{block[3]}]({image_dir}/{block[2]})", ""]
        return "\n".join(lines)

    def to_html(self) -> str:
        """One self-contained HTML page (images as base64 data URIs)."""
        out = [
            "<!DOCTYPE html>",
            '<html lang="en"><head><meta charset="utf-8">',
            f"<title>{html.escape(self.title)}</title>",
            "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;"
            "line-height:1.4}table{border-collapse:collapse;margin:0.5em 0 1.5em}"
            "td,th{border:1px solid #bbb;padding:3px 8px;text-align:left;font-size:0.9em}"
            "th{background:#eee}tr:nth-child(even){background:#fafafa}"
            "pre{background:#f4f4f4;padding:0.6em;overflow-x:auto}img{max-width:100%}"
            "figcaption{font-size:0.85em;color:#555}</style>",
            "</head><body>",
            f"<h1>{html.escape(self.title)}</h1>",
        ]
        for block in self.blocks:
            kind = block[0]
            if kind == "heading":
                level = min(6, max(2, block[1]))
                out.append(f"<h{level}>{html.escape(block[2])}</h{level}>")
            elif kind == "paragraph":
                out.append(f"<p>{_inline(block[1])}</p>")
            elif kind == "table":
                out.append(
                    "<table><thead><tr>"
                    + "".join(f"<th>{_inline(h)}</th>" for h in block[1])
                    + "</tr></thead><tbody>"
                )
                for row in block[2]:
                    out.append("<tr>" + "".join(f"<td>{_inline(v)}</td>" for v in row) + "</tr>")
                out.append("</tbody></table>")
            elif kind == "code":
                out.append(f"<pre>{html.escape(block[1])}</pre>")
            elif kind == "image":
                data = base64.b64encode(block[1]).decode("ascii")
                out.append(
                    f'<figure><img alt="{html.escape(block[3])}" src="data:image/png;base64,{data}">'
                    f"<figcaption>{html.escape(block[3])}</figcaption></figure>"
                )
        out.append("</body></html>")
        return "\n".join(out)

    def write(self, out_dir, name: str = "report") -> dict:
        """Write ``<name>.md`` (+ ``plots/*.png``) and ``<name>.html``; returns the paths."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        plots = out_dir / "plots"
        for block in self.blocks:
            if block[0] == "image":
                plots.mkdir(exist_ok=True)
                (plots / block[2]).write_bytes(block[1])
        md = out_dir / f"{name}.md"
        md.write_text(self.to_markdown("plots"))
        page = out_dir / f"{name}.html"
        page.write_text(self.to_html())
        return {"markdown": md, "html": page}


def _cell(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.2f}" if abs(value) < 1e4 else f"{value:.3g}"
    return str(value)


def _md_escape(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _inline(text: str) -> str:
    """HTML of a line with Markdown's **bold** and `code`."""
    import re

    escaped = html.escape(str(text))
    escaped = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", escaped)
    escaped = re.sub(r"`(.+?)`", r"<code>\1</code>", escaped)
    return escaped
