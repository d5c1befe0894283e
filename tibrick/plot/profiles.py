"""Profiles along sections (P-P, S-S) at several times, with arrows at the predicted
fronts (thesis Figs 3.9, 3.10, 4.7, 4.8).  The numbers come from
:func:`tibrick.analysis.fronts.profiles_from_snapshots`; this module only draws."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .maps import _mpl


def render_profiles(path_png, sections, *, normalise: bool = True, dpi: int = 100,
                    figsize=None, title: str | None = None) -> str:
    """Profiles along sections at several times, arrows at the predicted fronts.

    Args:
      sections: a list, one subplot each, of dicts
        ``{"name": "P-P", "curves": [curve, ...], "xlabel": ..., "ylabel": ...}``;
        a curve is a dict ``{"t": s, "dist": (M,), "values": (M,), "front": m or None,
        "crest": m or None, "label": optional}`` (or a tuple (t, dist, values[, front])).
      normalise: divide all curves of a section by their common max |value|.

    The arrow of a curve points down at its front (the analytic prediction);
    a measured crest, when given, is marked with a small circle.
    """
    matplotlib, Figure, Canvas = _mpl()
    sections = list(sections)
    if not sections:
        raise ValueError("no sections")
    if figsize is None:
        figsize = (8.0, 3.0 * len(sections) + 0.6)
    fig = Figure(figsize=figsize, dpi=dpi)
    Canvas(fig)
    axes = fig.subplots(len(sections), 1, squeeze=False)[:, 0]
    colors = matplotlib.colormaps["tab10"].colors
    for ax, sec in zip(axes, sections):
        curves = [c if isinstance(c, dict) else dict(zip(("t", "dist", "values", "front"), c))
                  for c in sec["curves"]]
        scale = 1.0
        if normalise:
            scale = max((float(np.nanmax(np.abs(c["values"]))) for c in curves), default=1.0) or 1.0
        top = 0.0
        for k, c in enumerate(curves):
            col = colors[k % len(colors)]
            d = np.asarray(c["dist"], float)
            v = np.asarray(c["values"], float) / scale
            lab = c.get("label") or (f"t = {c['t'] * 1e3:.4g} ms" if c.get("t") is not None else None)
            ax.plot(d, v, "-", color=col, lw=1.3, label=lab)
            top = max(top, float(np.nanmax(v)) if v.size else 0.0)
            fr = c.get("front")
            if fr is not None and np.isfinite(fr):
                o = np.argsort(d)
                y = float(np.interp(fr, d[o], v[o])) if d.size else 0.0
                ax.annotate("", xy=(fr, y), xytext=(fr, y + 0.35 * (abs(top) or 1.0)),
                            arrowprops=dict(arrowstyle="-|>", color=col, lw=1.4))
            cr = c.get("crest")
            if cr is not None and np.isfinite(cr):
                o = np.argsort(d)
                ax.plot([cr], [float(np.interp(cr, d[o], v[o]))], "o", mfc="none", color=col, ms=6)
        ymin, ymax = ax.get_ylim()
        ax.set_ylim(ymin, max(ymax, 1.45 * top))
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_title(sec.get("name", ""))
        ax.set_xlabel(sec.get("xlabel", "distance from the source (m)"))
        ax.set_ylabel(sec.get("ylabel", "u / max|u|" if normalise else "u"))
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path_png)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return str(path)
