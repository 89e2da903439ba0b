"""A study: one value per cell of its axes, with the reference values marked.

Takes a study (``spec``, ``axes`` with ``name``, ``unit``, ``labels``, ``numeric``)
and its rendered rows (``labels``, ``value``, ``reference``, ``shown``), as
:mod:`twrctl.analysis.study` builds them.
"""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from .figures import fit_text, legend_right, new_figure, save_figure


def plot_study(path, study, rows, *, units: str, column: int | None) -> Path:
    """Write :func:`study_figure` to ``path`` (format from the suffix)."""
    return save_figure(study_figure(study, rows, units=units, column=column), path)


def study_figure(study, rows, *, units: str, column: int | None):
    """Heat map for two numeric axes; lines over a numeric column axis (index ``column``)
    of 3 or more values (one per combination of the other axes; a cell without a value is
    a gap); otherwise grouped bars with the reference marked. Legends beside the data,
    title at most two lines; ``units``: those of the cells' values."""
    label = ("max. initial pitch" if study.spec.compute.kind == "max_angle"
             else study.spec.compute.value) + f" [{units}]"
    by = {r.labels: r for r in rows}
    num = [a.numeric for a in study.axes]
    if len(study.axes) == 2 and all(n and len(n) > 1 for n in num):
        ay, ax_ = study.axes
        z = np.array([[np.nan if by[(ly, lx)].value is None else by[(ly, lx)].value
                       for lx in ax_.labels] for ly in ay.labels])
        fig = new_figure(7, 5)
        axp = fig.subplots()
        m = axp.pcolormesh(num[1], num[0], z, shading="nearest", cmap="viridis")
        fig.colorbar(m, ax=axp, label=label)
        for (iy, ix), v in np.ndenumerate(z):
            if np.isfinite(v):
                axp.text(num[1][ix], num[0][iy], f"{v:.{study.spec.table.digits}f}",
                         ha="center", va="center", fontsize=7, color="w")
        axp.set_xlabel(f"{ax_.name} [{ax_.unit}]" if ax_.unit else ax_.name)
        axp.set_ylabel(f"{ay.name} [{ay.unit}]" if ay.unit else ay.name)
    elif (col := column) is not None and num[col] and len(num[col]) > 2:
        # a numeric column axis with 3 or more values: one line per combination of the others
        row_axes = [i for i in range(len(study.axes)) if i != col]
        groups = list(itertools.product(*(range(len(study.axes[i].labels)) for i in row_axes)))
        cax = study.axes[col]
        fig = new_figure(9.5, 5)
        axp = fig.subplots()
        styles = itertools.cycle([(ls, mk) for ls in ("-", "--", ":", "-.")
                                  for mk in ("o", "s", "^", "v", "D")])
        for g in groups:
            vs, refs = [], []
            for k in range(len(cax.labels)):
                full = list(g)
                full.insert(col, k)
                r = by[tuple(study.axes[a].labels[j] for a, j in enumerate(full))]
                vs.append(np.nan if r.value is None else r.value)
                refs.append(np.nan if r.reference is None else r.reference)
            ls, mk = next(styles)
            axp.plot(num[col], vs, ls=ls, marker=mk, ms=4,
                     label=", ".join(study.axes[i].labels[j] for i, j in zip(row_axes, g)))
            if any(np.isfinite(refs)):
                axp.plot(num[col], refs, "kx", ms=7)
        axp.set_xlabel(f"{cax.name} [{cax.unit}]" if cax.unit else cax.name)
        axp.set_ylabel(label)
        legend_right(axp, fontsize=7)
        axp.grid(alpha=0.3)
    else:
        col = column
        row_axes = [i for i in range(len(study.axes)) if i != col]
        groups = list(itertools.product(*(range(len(study.axes[i].labels)) for i in row_axes)))
        series = study.axes[col].labels if col is not None else [""]
        fig = new_figure(9.5, 1.2 + 0.45 * len(groups) * max(1, len(series)) ** 0.6)
        axp = fig.subplots()
        h = 0.8 / len(series)
        for k, sl in enumerate(series):
            ys, vs, refs = [], [], []
            for gi, g in enumerate(groups):
                full = list(g)
                if col is not None:
                    full.insert(col, k)
                r = by[tuple(study.axes[a].labels[j] for a, j in enumerate(full))]
                ys.append(gi + (k - (len(series) - 1) / 2) * h)
                vs.append(np.nan if r.value is None else r.value)
                if r.value is None:
                    axp.text(0, ys[-1], f" {r.shown}", va="center", fontsize=7, color="0.4")
                refs.append(np.nan if r.reference is None else r.reference)
            u = study.axes[col].unit if col is not None else ""
            axp.barh(ys, vs, height=h * 0.9, label=f"{sl} {u}".strip() or "twrctl")
            axp.plot(refs, ys, "k|", markersize=12, mew=2,
                     label="thesis" if k == 0 and any(np.isfinite(refs)) else None)
        axp.set_yticks(range(len(groups)))
        axp.set_yticklabels([", ".join(study.axes[i].labels[j] for i, j in zip(row_axes, g))
                             for g in groups], fontsize=8)
        axp.invert_yaxis()
        axp.set_xlabel(label)
        legend_right(axp)
        axp.grid(axis="x", alpha=0.3)
    axp.set_title(fit_text(study.spec.name, fig.get_figwidth() * 0.7, 10), fontsize=10)
    return fig
