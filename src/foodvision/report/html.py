"""A small, dependency-free HTML report builder (tables, PNG figures, notes).

Figures are written as PNG files next to the page (matplotlib, Agg backend) and
referenced relatively, so a report folder can be zipped and mailed.  The page is
written atomically.
"""

from __future__ import annotations

import html
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from foodvision.io.atomic import atomic_write_text

__all__ = ["HtmlReport", "error_stats_table"]

_CSS = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}
th{background:#eee}td:first-child,th:first-child{text-align:left}
figure{display:inline-block;margin:.5em;vertical-align:top}figcaption{font-size:.9em;color:#555;max-width:520px}
img{max-width:520px;border:1px solid #ddd}.note{background:#f6f6ee;border-left:4px solid #cc9;padding:.5em 1em}
"""


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


class HtmlReport:
    """Accumulate sections and write ``index.html`` into ``folder``.

    Parameters
    ----------
    folder : path-like
        Output folder (created if missing).  Figures go into it.
    title : str
        Page title.
    """

    def __init__(self, folder: str | os.PathLike, title: str) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.title = title
        self._parts: list[str] = []

    def heading(self, text: str, level: int = 2) -> None:
        self._parts.append(f"<h{level}>{html.escape(text)}</h{level}>")

    def paragraph(self, text: str, *, note: bool = False) -> None:
        cls = ' class="note"' if note else ""
        self._parts.append(f"<p{cls}>{html.escape(text)}</p>")

    def table(self, header: Sequence[str], rows: Sequence[Sequence[Any]], caption: str | None = None) -> None:
        out = ["<table>"]
        if caption:
            out.append(f"<caption>{html.escape(caption)}</caption>")
        out.append("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>")
        for row in rows:
            out.append("<tr>" + "".join(f"<td>{_fmt(v)}</td>" for v in row) + "</tr>")
        out.append("</table>")
        self._parts.append("".join(out))

    def figure(self, fig: Any, name: str, caption: str = "", *, dpi: int = 110) -> Path:
        """Save a matplotlib figure as ``name``.png in the folder and reference it."""
        import matplotlib.pyplot as plt

        fname = name if name.endswith(".png") else f"{name}.png"
        path = self.folder / fname
        tmp = self.folder / f".{fname}.tmp.png"
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
        plt.close(fig)
        os.replace(tmp, path)
        self._parts.append(f'<figure><img src="{html.escape(fname)}" alt="{html.escape(caption or fname)}">'
                           f"<figcaption>{html.escape(caption)}</figcaption></figure>")
        return path

    def raw(self, fragment: str) -> None:
        """Append trusted HTML (already escaped by the caller)."""
        self._parts.append(fragment)

    def write(self, name: str = "index.html", *, overwrite: bool = True) -> Path:
        page = (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(self.title)}</title>"
                f"<style>{_CSS}</style></head><body><h1>{html.escape(self.title)}</h1>"
                + "\n".join(self._parts) + "</body></html>\n")
        return atomic_write_text(self.folder / name, page, overwrite=overwrite)


def error_stats_table(stats: Mapping[str, Mapping[str, Mapping[str, float]]]) -> tuple[list[str], list[list[Any]]]:
    """Rows for tables 4.1-4.3 from ``{camera: {"px": {mean, rms, std, max}, "mm": {...}}}``."""
    header = ["camera", "MEAN px", "RMS px", "STD px", "MAX px", "MEAN mm", "RMS mm", "STD mm", "MAX mm"]
    rows = []
    for cam, s in stats.items():
        px, mm = s.get("px", {}), s.get("mm", {})
        rows.append([cam] + [px.get(k, float("nan")) for k in ("mean", "rms", "std", "max")]
                    + [mm.get(k, float("nan")) for k in ("mean", "rms", "std", "max")])
    return header, rows
