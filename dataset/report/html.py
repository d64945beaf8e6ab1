"""Building one self-contained HTML page: sections, tables, inline images, no network.

Every image is a ``data:`` URI (PNG from matplotlib or OpenCV), the style sheet is inline, and
the page carries a Content-Security-Policy that forbids any fetch, so it opens the same from a
disk, an e-mail attachment or a browser without network. There is no script.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from dataset.errors import DatasetError
from schemas.files import write_bytes_atomic

#: No fetch of any kind; images only from data: URIs; the inline style sheet.
CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1200px;
       color: #222; line-height: 1.35; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.2em; border-bottom: 1px solid #ccc; margin-top: 1.8em; }
p.lead { color: #555; margin-top: 0; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.85em; }
th, td { border: 1px solid #ddd; padding: 2px 7px; text-align: right; }
th { background: #f3f3f3; }
td.l, th.l { text-align: left; }
td.bad { background: #f8d0c8; }
td.ok { background: #dcefd8; }
figure { margin: 0.6em 0; }
figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; font-size: 0.85em; }
.frames { display: flex; flex-wrap: wrap; gap: 10px; }
.frames figure { margin: 0; }
.frames .group { padding-right: 14px; }
.frames .row { display: flex; gap: 4px; }
.frames .gtitle { font-size: 0.85em; font-weight: 600; }
.note { color: #8a5a00; }
"""


class ReportError(DatasetError):
    """A report cannot be built or written."""


def esc(value: object) -> str:
    """HTML-escape ``str(value)``."""
    return html.escape(str(value), quote=True)


def png_uri(data: bytes) -> str:
    """A ``data:`` URI of PNG bytes."""
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def figure_png(fig: Any, dpi: int = 80) -> bytes:
    """A matplotlib figure as PNG bytes (the figure is closed)."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def image_png(rgb: npt.NDArray[np.uint8]) -> bytes:
    """An RGB (H, W, 3) uint8 image as PNG bytes."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise ReportError("cannot encode a frame as PNG")
    return bytes(buf)


def count_colour(count: int, top: int) -> str:
    """Background for a count cell: white at 0, deepening blue up to ``top``."""
    if count <= 0 or top <= 0:
        return "#ffffff"
    frac = min(1.0, count / top)
    r = int(235 - 160 * frac)
    g = int(243 - 110 * frac)
    return f"rgb({r},{g},255)"


@dataclass
class Section:
    """One titled part of a page; ``id`` is its anchor (and what tests look for)."""

    id: str
    title: str
    parts: list[str] = field(default_factory=list)

    def text(self, text: str, cls: str = "") -> None:
        """A paragraph of plain text."""
        attr = f' class="{esc(cls)}"' if cls else ""
        self.parts.append(f"<p{attr}>{esc(text)}</p>")

    def image(self, png: bytes, caption: str, alt: str | None = None) -> None:
        """An inline PNG with a caption."""
        self.parts.append(
            f'<figure><img src="{png_uri(png)}" alt="{esc(alt or caption)}">'
            f"<figcaption>{esc(caption)}</figcaption></figure>"
        )

    def images(self, items: Iterable[tuple[bytes, str]]) -> None:
        """A row of small inline PNGs, each with its caption."""
        cells = [
            f'<figure><img src="{png_uri(png)}" alt="{esc(cap)}">'
            f"<figcaption>{esc(cap)}</figcaption></figure>"
            for png, cap in items
        ]
        self.parts.append('<div class="frames">' + "".join(cells) + "</div>")

    def image_groups(self, groups: Iterable[tuple[str, Sequence[tuple[bytes, str]]]]) -> None:
        """Titled groups of small inline PNGs (e.g. the frames of one condition) that wrap as
        units."""
        out = ['<div class="frames">']
        for title, items in groups:
            out.append(
                f'<div class="group"><div class="gtitle">{esc(title)}</div><div class="row">'
            )
            out += [
                f'<figure><img src="{png_uri(png)}" alt="{esc(title)} {esc(cap)}">'
                f"<figcaption>{esc(cap)}</figcaption></figure>"
                for png, cap in items
            ]
            out.append("</div></div>")
        out.append("</div>")
        self.parts.append("".join(out))

    def table(
        self,
        head: Sequence[str],
        rows: Iterable[Sequence[object]],
        *,
        styles: Iterable[Sequence[str]] | None = None,
        left: int = 1,
    ) -> None:
        """A table; ``styles`` gives per cell either '', a class ('bad', 'ok') or a CSS
        ``background:`` colour; the first ``left`` columns are left-aligned."""
        out = ["<table><thead><tr>"]
        out += [
            f'<th class="l">{esc(h)}</th>' if i < left else f"<th>{esc(h)}</th>"
            for i, h in enumerate(head)
        ]
        out.append("</tr></thead><tbody>")
        style_rows = list(styles) if styles is not None else None
        for r, row in enumerate(rows):
            out.append("<tr>")
            for i, cell in enumerate(row):
                style = style_rows[r][i] if style_rows is not None else ""
                classes = ["l"] if i < left else []
                attr = ""
                if style.startswith("rgb") or style.startswith("#"):
                    attr = f' style="background:{style}"'
                elif style:
                    classes.append(style)
                cls = f' class="{" ".join(classes)}"' if classes else ""
                out.append(f"<td{cls}{attr}>{esc(cell)}</td>")
            out.append("</tr>")
        out.append("</tbody></table>")
        self.parts.append("".join(out))


@dataclass
class Page:
    """A whole report: a title, a lead line and its sections in order."""

    title: str
    lead: str
    sections: list[Section] = field(default_factory=list)

    def section(self, id_: str, title: str) -> Section:
        """Append and return a new section."""
        s = Section(id_, title)
        self.sections.append(s)
        return s

    def render(self) -> str:
        """The page's HTML text."""
        toc = " · ".join(f'<a href="#{esc(s.id)}">{esc(s.title)}</a>' for s in self.sections)
        body = "".join(
            f'<section id="{esc(s.id)}"><h2>{esc(s.title)}</h2>{"".join(s.parts)}</section>'
            for s in self.sections
        )
        return (
            "<!DOCTYPE html>\n"
            '<html lang="en"><head><meta charset="utf-8">'
            f'<meta http-equiv="Content-Security-Policy" content="{CSP}">'
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{esc(self.title)}</title><style>{_STYLE}</style></head><body>"
            f'<h1>{esc(self.title)}</h1><p class="lead">{esc(self.lead)}</p>'
            f"<nav>{toc}</nav>{body}</body></html>\n"
        )

    def write(self, path: Path) -> Path:
        """Write the page to ``path`` via a temporary name (it appears only when whole)."""
        path = Path(path)
        try:
            write_bytes_atomic(path, self.render().encode("utf-8"))
        except OSError as exc:
            raise ReportError(f"{path}: cannot write the report: {exc.strerror or exc}") from exc
        return path
