"""Printable PDF reports: a plain-text report laid out on A4 pages, with its figures after it.

Written with matplotlib's :class:`~matplotlib.backends.backend_pdf.PdfPages` (already a
dependency; no pyplot state): the report's text in a monospaced font, wrapped to the page and
broken across pages, then each figure (a monitoring trace, a trend plot) on a page of its own.
The page content is written uncompressed, so that the text is searchable and checkable.
"""

from __future__ import annotations

import datetime as dt
import textwrap
from collections.abc import Sequence
from pathlib import Path

import matplotlib
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from spg.outputs import private_file

__all__ = ["write_text_pdf"]

_A4_IN = (8.27, 11.69)
_MARGIN_IN = 0.7
_FONT_PT = 8.0
_LINE_PT = 10.5
_CHARS = 100  # characters of the monospaced font across the text width


def _wrapped(text: str) -> list[str]:
    lines: list[str] = []
    for line in text.splitlines():
        if len(line) <= _CHARS:
            lines.append(line)
            continue
        indent = " " * min(len(line) - len(line.lstrip()), 20)
        lines.extend(
            textwrap.wrap(line, _CHARS, subsequent_indent=indent + "  ", break_long_words=True)
        )
    return lines


def write_text_pdf(
    path: Path,
    text: str,
    *,
    title: str,
    figures: Sequence[Figure] = (),
    created: dt.datetime | None = None,
) -> Path:
    """Write ``text`` (then ``figures``, one a page) as an A4 PDF.

    Parameters
    ----------
    path : Path
        The file to write (its directory is made).
    text : str
        The report, plain UTF-8 lines (wrapped at 100 characters).
    title : str
        The document title (its metadata and each page's footer).
    figures : sequence of Figure
        Drawn after the text, each on its own page.
    created : datetime, optional
        The creation time in the metadata (default: now).

    Returns
    -------
    Path
        ``path``.
    """
    lines = _wrapped(text)
    per_page = int((_A4_IN[1] - 2 * _MARGIN_IN) * 72.0 / _LINE_PT) - 2
    pages = [lines[i : i + per_page] for i in range(0, max(len(lines), 1), per_page)]
    total = len(pages) + len(figures)
    path.parent.mkdir(parents=True, exist_ok=True)
    metadata = {
        "Title": title,
        "Creator": "SPG",
        "CreationDate": created or dt.datetime.now(dt.UTC),
    }
    with (
        matplotlib.rc_context({"pdf.compression": 0, "pdf.fonttype": 3}),
        private_file(path, "wb") as handle,
        PdfPages(handle, metadata=metadata) as pdf,
    ):
        for number, page_lines in enumerate(pages, start=1):
            fig = Figure(figsize=_A4_IN)
            top = 1.0 - _MARGIN_IN / _A4_IN[1]
            step = _LINE_PT / 72.0 / _A4_IN[1]
            x = _MARGIN_IN / _A4_IN[0]
            for k, line in enumerate(page_lines):
                if line.strip():
                    fig.text(x, top - k * step, line, family="DejaVu Sans Mono",
                             fontsize=_FONT_PT, va="top")  # fmt: skip
            _footer(fig, title, number, total)
            pdf.savefig(fig)
        for k, figure in enumerate(figures, start=len(pages) + 1):
            _footer(figure, title, k, total)
            pdf.savefig(figure)
    return path


def _footer(fig: Figure, title: str, number: int, total: int) -> None:
    fig.text(0.5, 0.02, f"{title} - page {number} of {total}", ha="center",
             fontsize=7.0, color="0.35")  # fmt: skip
