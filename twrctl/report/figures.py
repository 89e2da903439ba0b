"""The frame every figure shares: its own Agg canvas, an atomic save, wrapped text, legends.

Every figure is written atomically in the format the path's suffix names
(``.png``, ``.pdf``, ``.svg``; anything else is refused before any work, see
:func:`figure_format`). No global pyplot state is touched (figures are built on
their own Agg canvas), so they are safe in workers and tests. Legends sit outside
the data areas and titles are wrapped to at most two lines (:func:`fit_text`), so
neither covers data nor runs off the figure. matplotlib is imported by
:func:`new_figure`, not by importing this module (the CLI's start-up stays fast).
"""
from __future__ import annotations

import textwrap
from pathlib import Path

from ..io.guard.atomic import atomic_path

DPI = 110

#: picture formats by suffix (matplotlib's names)
FIGURE_FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}


class FigureFormatError(ValueError):
    """A picture path whose suffix names no supported format."""


def figure_format(path) -> str:
    """``"png"``, ``"pdf"`` or ``"svg"`` from the path's suffix; FigureFormatError else."""
    suffix = Path(path).suffix.lower()
    if suffix not in FIGURE_FORMATS:
        raise FigureFormatError(
            f"{path}: cannot tell the picture format from the suffix {suffix or '(none)'!r}; "
            f"use {', '.join(FIGURE_FORMATS)}")
    return FIGURE_FORMATS[suffix]


def _load_matplotlib() -> None:
    """Import matplotlib on first use, with TeX parsing of text off (names and labels are
    user text)."""
    import matplotlib

    matplotlib.rcParams["text.parse_math"] = False


def new_figure(w: float, h: float):
    """A figure on its own Agg canvas with constrained layout (legends outside the axes
    get room)."""
    _load_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path, dpi: int = DPI) -> Path:
    """Write ``fig`` atomically in the format of ``path``'s suffix."""
    path = Path(path)
    fmt = figure_format(path)
    with atomic_path(path, suffix=f".{fmt}.tmp") as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi)
    return path


def fit_text(text: str, width_in: float, fontsize: float, max_lines: int = 2) -> str:
    """``text`` wrapped to a width of ``width_in`` inches at ``fontsize`` points, at most
    ``max_lines`` lines (the rest is cut with an ellipsis)."""
    chars = max(20, int(width_in * 72 / (0.58 * fontsize)))
    lines = [ln for part in str(text).split("\n")
             for ln in (textwrap.wrap(part, chars) or [""])]
    if len(lines) > max_lines:
        lines = lines[:max_lines]
        lines[-1] = textwrap.shorten(lines[-1] + " ...", chars - 1, placeholder="") + "\u2026"
    return "\n".join(lines)


def suptitle(fig, text: str, fontsize: float = 11) -> None:
    """The figure's title, wrapped to its width, at most two lines."""
    fig.suptitle(fit_text(text, fig.get_figwidth() * 0.95, fontsize), fontsize=fontsize)


def footnote(fig, text: str, fontsize: float = 9) -> None:
    """Secondary information below the axes (at most two lines)."""
    fig.supxlabel(fit_text(text, fig.get_figwidth() * 0.95, fontsize), fontsize=fontsize)


def legend_below(axp, handles=None, ncol: int = 3, fontsize: float = 8, **kw):
    """An axes legend under its axes, never over its data; labels are wrapped so the
    legend is no wider than its axes."""
    if handles is None:
        handles, labels = axp.get_legend_handles_labels()
    else:
        labels = [h.get_label() for h in handles]
    ncol = max(1, min(ncol, len(labels)))
    width_in = axp.get_position().width * axp.figure.get_figwidth()
    chars = max(12, int(width_in * 72 / (0.6 * fontsize) / ncol) - 4)
    labels = [textwrap.fill(str(lab), chars) for lab in labels]
    return axp.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0),
                      frameon=False, borderaxespad=kw.pop("borderaxespad", 5.0), ncol=ncol,
                      fontsize=fontsize, **kw)


def legend_right(axp, **kw):
    """An axes legend to the right of its axes, never over its data."""
    kw.setdefault("fontsize", 8)
    return axp.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                      **kw)
