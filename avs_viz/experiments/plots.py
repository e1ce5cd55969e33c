"""A study output's picture: curves against one axis, or a heat-map over two."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .stats import _cells_by, _collect, _label, _values, interval
from .studyfile import Output, Study


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def plot_output(study: Study, rows: dict, o: Output, path: Path) -> None:
    """The metric against one axis (a curve per ``by`` value, mean and 95% interval, seeds as dots),
    or over two axes as a heat-map (of the ratio of each ``by`` value to the first, else of the mean)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    vals = _values(study, rows, o.metric)
    xs, bys = _cells_by(study, o)
    axes = study.axes
    title = o.title or study.name
    if len(o.against) == 1:
        xv = [x[0] for x in xs]
        pos = xv if _numeric(xv) else list(range(len(xv)))
        fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
        for b in bys:
            got = [_collect(study, vals, o, x, b) for x in xs]
            st = [interval(g.values()) for g in got]
            k = [i for i, s in enumerate(st) if s[0] is not None]
            label = _label(b) if o.by else o.metric
            (line,) = ax.plot([pos[i] for i in k], [st[i][0] for i in k], "-o", label=label)
            ci = [i for i in k if st[i][1] is not None]
            ax.fill_between(
                [pos[i] for i in ci],
                [st[i][1] for i in ci],
                [st[i][2] for i in ci],
                color=line.get_color(),
                alpha=0.2,
                lw=0,
            )
            for i in k:
                ax.plot([pos[i]] * len(got[i]), list(got[i].values()), ".", color=line.get_color(), alpha=0.4, ms=4)
        if not _numeric(xv):
            ax.set_xticks(pos, [_label(v) for v in xv])
        ax.set_xlabel(o.against[0])
        ax.set_ylabel(o.metric)
        if o.log:
            ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        if o.by:
            ax.legend(fontsize=8, title=o.by)
        ax.set_title(f"{title}: mean and 95% interval over seeds (dots: seeds)", fontsize=9)
    else:
        a0, a1 = o.against
        v0, v1 = axes[a0], axes[a1]
        maps = []
        for b in bys[1:] if o.by else [None]:
            m = np.full((len(v0), len(v1)), np.nan)
            for i, x0 in enumerate(v0):
                for j, x1 in enumerate(v1):
                    num = interval(_collect(study, vals, o, (x0, x1), b).values())[0]
                    if o.by:
                        den = interval(_collect(study, vals, o, (x0, x1), bys[0]).values())[0]
                        num = None if num is None or not den else num / den
                    m[i, j] = np.nan if num is None else num
            maps.append((b, m))
        fig, axs = plt.subplots(1, len(maps), figsize=(1.2 + 4.6 * len(maps), 4.2), dpi=110, squeeze=False)
        for ax, (b, m) in zip(axs[0], maps):
            finite = m[np.isfinite(m)]
            norm = None
            if o.by and finite.size and finite.min() < 1 < finite.max():
                norm = TwoSlopeNorm(vcenter=1.0, vmin=float(finite.min()), vmax=float(finite.max()))
            im = ax.imshow(m, origin="lower", aspect="auto", cmap="RdBu_r" if o.by else "viridis", norm=norm)
            for i in range(m.shape[0]):
                for j in range(m.shape[1]):
                    ax.text(
                        j,
                        i,
                        "–" if not np.isfinite(m[i, j]) else f"{m[i, j]:.3g}",
                        ha="center",
                        va="center",
                        fontsize=7,
                    )
            ax.set_xticks(range(len(v1)), [_label(v) for v in v1])
            ax.set_yticks(range(len(v0)), [_label(v) for v in v0])
            ax.set_xlabel(a1)
            ax.set_ylabel(a0)
            ax.set_title(f"{o.metric}: {_label(b)} / {_label(bys[0])}" if o.by else f"mean {o.metric}", fontsize=9)
            fig.colorbar(im, ax=ax, shrink=0.85)
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
