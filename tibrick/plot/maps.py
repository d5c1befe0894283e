"""Field maps: offscreen PNGs of per-body fields (matplotlib Agg).

* :func:`render_field`: one field over the bodies, normalised u / u_max as in
  the thesis (Figs 3.8, 4.6), colour bar (its label gives the absolute maximum
  and its unit), axes in metres, equal aspect, with analytic p- and s-wavefronts
  overlaid (solid p, dashed s; :func:`default_overlays`).  The fronts are drawn
  in the colour that stands out against the map's zero, where a front runs into
  still ground: white with a black edge on "turbo" (dark at zero), black with a
  white edge on "RdBu_r" (white at zero); the legend shows them exactly so.
* :func:`render_snapshot`: the same for ``snapshots/t_<seconds>.npz`` files of
  a run directory (read through :mod:`tibrick.rundir`), writing
  ``<field>_t<seconds>.png`` per field; given a PDS-FEM run's ``pds``, its
  hydrostatic and max_shear maps per triangle.
* :func:`render_triangles`: one per-triangle field (PDS-FEM's strains, thesis
  Figs 5.3, 5.4), flat-filled triangles in the frame and colours of
  :func:`render_field`.  In a wave that varies along the bed joints the "up"
  and "down" triangles of a running bond differ by a curvature term,
  G22 = +-(a1^2 / 4 a2) d^2u2/dx^2 ~ (xi a1 / 2) |du2/dx| (the gradient of a
  linear interpolant of a curved field): a fine checkerboard that shows in the
  hydrostatic map where a strong s-wave meets a weak p-field (at a few pixels
  per triangle it reads as speckle).  It is the PDS strain itself, not drawn in.
* :func:`render_error_map`: |u_PDS - u_RBSM| / A per body (thesis Fig. 5.8).

Animations are in :mod:`tibrick.plot.animation`, profiles in
:mod:`tibrick.plot.profiles`, dispersion curves in :mod:`tibrick.plot.dispersion`.

Rasterising
-----------
Each pixel shows the body that contains it.  Boxes: a k-d tree over centres
scaled by the block's half sizes, queried in the max-norm, gives the
containing rectangle of a tessellating wall; pixels that the nearest centre
does not contain (next to the shorter half bricks, outside the wall) try the
next candidates and are left blank when none contains them.  Spheres: the
nearest centre within the radius (discs, blank gaps), or within the
hexagonal cell's circumradius 2r/sqrt(3) (``fill=True``, filled cells; the
default once a pixel is wider than r/2, where discs would alias into moire).
The index raster is computed once per geometry and reused across fields and
frames (:func:`raster_index`).

Nothing here uses pyplot or a display: figures are
:class:`matplotlib.figure.Figure` with an Agg canvas.
"""
from __future__ import annotations

import math
import time as _time
from pathlib import Path
from typing import Iterable, NamedTuple, Sequence

import numpy as np

from .. import rundir
from ..analysis import fields as _fields
from ..analysis import fronts as _fronts
from ..vocab import FIELD_UNITS, STRAIN_FIELDS


# figure margins in pixels: left, right (colour bar), top (title), bottom (axis label)
_MARGINS = (78, 120, 44, 54)


def _mpl():
    import matplotlib
    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    return matplotlib, Figure, FigureCanvasAgg


def _pe():
    from matplotlib import patheffects
    return patheffects


# ---------------------------------------------------------------------------- raster
class Raster(NamedTuple):
    """Which body (-1: none) each pixel shows; row 0 is the *bottom* row."""

    index: np.ndarray            # (H, W) int64
    extent: tuple[float, float, float, float]   # xmin, xmax, ymin, ymax (m)

    @property
    def mask(self) -> np.ndarray:
        return self.index < 0


def body_extent(x, shape_kind: str, half=None, radius=None, pad: float = 0.0):
    """(xmin, xmax, ymin, ymax) of the bodies themselves (not only their centres)."""
    x = np.asarray(x, float)
    if shape_kind == "box":
        hb = _fields.box_half_sizes(x, half)
        lo, hi = (x - hb).min(0), (x + hb).max(0)
    else:
        r = _fields.infer_radius(x) if radius is None else float(radius)
        lo, hi = x.min(0) - r, x.max(0) + r
    w = hi - lo
    lo, hi = lo - pad * w, hi + pad * w
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


#: a pixel belongs to a box when its centre lies within the box grown by this fraction
#: of its half-sizes (f32 snapshots put borders off by ~1e-6 m)
BOX_EPS = 1e-4


def _paint_boxes(x, hb, px, py, dx: float, dy: float) -> np.ndarray:
    """(H W,) int64: the box (-1: none) that holds each pixel centre (px[c], py[r]) of a
    grid of spacing (dx, dy), row-major from the bottom row: each box's pixel rectangle
    enumerated (a pixel more on each side, then the exact test
    ``|p - x_b| <= hb_b (1 + BOX_EPS)``), and where
    several boxes hold a pixel (within the tolerance of a shared border) the one whose
    centre is nearest in the norm max_k |p_k - x_k| / max_b hb_bk, lowest index on a tie:
    what the k-d tree of the other path finds.  O(N + pixels)."""
    wpx, hpx = len(px), len(py)
    out = np.full(hpx * wpx, -1, np.int64)
    if len(x) == 0 or wpx == 0 or hpx == 0:
        return out
    tol = hb * (1 + BOX_EPS)

    def span(c, t, p0, d, m):               # the first and one-past-last index, a pixel wide each side
        lo = np.floor((c - t - p0) / d).astype(np.int64)
        hi = np.ceil((c + t - p0) / d).astype(np.int64) + 1
        return np.clip(lo, 0, m), np.clip(hi, 0, m)

    c0, c1 = span(x[:, 0], tol[:, 0], px[0], dx, wpx)
    r0, r1 = span(x[:, 1], tol[:, 1], py[0], dy, hpx)
    nc, nr = c1 - c0, np.maximum(r1 - r0, 0)
    cnt = nc * nr
    body = np.repeat(np.arange(len(x), dtype=np.int64), cnt)
    k = np.arange(int(cnt.sum()), dtype=np.int64) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    ncb = nc[body]
    col, row = c0[body] + k % ncb, r0[body] + k // ncb
    inside = (np.abs(px[col] - x[body, 0]) <= tol[body, 0]) & (np.abs(py[row] - x[body, 1]) <= tol[body, 1])
    body, col, row = body[inside], col[inside], row[inside]
    pix = row * wpx + col
    single = np.bincount(pix, minlength=hpx * wpx)[pix] == 1
    out[pix[single]] = body[single]
    if not single.all():                   # shared borders: the nearest centre
        many = ~single
        pm, bm = pix[many], body[many]
        scale = hb.max(0)
        dist = np.maximum(np.abs(px[col[many]] - x[bm, 0]) / scale[0], np.abs(py[row[many]] - x[bm, 1]) / scale[1])
        o = np.lexsort((bm, dist, pm))
        pm, bm = pm[o], bm[o]
        first = np.r_[True, pm[1:] != pm[:-1]]
        out[pm[first]] = bm[first]
    return out


def raster_index(x, shape_kind: str, size: tuple[int, int], *, half=None, radius=None,
                 extent=None, fill: bool | None = None, workers: int = -1,
                 kdtree: bool | None = None) -> Raster:
    """The body index of each pixel of a (W, H) = ``size`` raster over ``extent``.

    Args:
      x: (N, 2) centres; shape_kind "box" | "sphere".
      half: boxes: (a1, a2[, a3]) of the full block or per-body (N, 2|3); None infers.
      radius: spheres; None infers.
      extent: (xmin, xmax, ymin, ymax); default :func:`body_extent`.
      fill: spheres: fill the hexagonal cells (see module docstring); None = auto.
      kdtree: boxes: find each pixel's box with a k-d tree of the centres (True) or paint
        each box's pixels (False, :func:`_paint_boxes`: 0.2 to 0.3 s against 0.6 to 1.6 s
        for the README main job's 2.2-megapixel maps on this project's machine); None:
        the tree only when there are more than a quarter as many boxes as pixels.  Both
        give each pixel a box that holds its centre (within :data:`BOX_EPS`), the nearest
        one where several do.
    """
    x = np.asarray(x, float)
    wpx, hpx = int(size[0]), int(size[1])
    if extent is None:
        extent = body_extent(x, shape_kind, half, radius)
    xmin, xmax, ymin, ymax = extent
    px = xmin + (np.arange(wpx) + 0.5) * (xmax - xmin) / wpx
    py = ymin + (np.arange(hpx) + 0.5) * (ymax - ymin) / hpx
    n = len(x)

    def centres():                          # (H W, 2) pixel centres, for the k-d tree queries
        gx, gy = np.meshgrid(px, py)
        return np.column_stack([gx.ravel(), gy.ravel()])

    if shape_kind == "box" and kdtree is None:
        kdtree = n * 4 > wpx * hpx            # many bodies a pixel: the tree finds each pixel's fast
    if shape_kind == "box" and not kdtree:
        out = _paint_boxes(x, _fields.box_half_sizes(x, half), px, py, (xmax - xmin) / wpx, (ymax - ymin) / hpx)
    elif shape_kind == "box":
        pts = centres()
        hb = _fields.box_half_sizes(x, half)
        scale = hb.max(0)
        tree = _fields.kdtree()(x / scale)
        q = pts / scale
        eps = BOX_EPS
        _, idx = tree.query(q, k=1, p=np.inf, distance_upper_bound=1.0 + 1e-6, workers=workers)
        out = np.full(len(pts), -1, np.int64)
        found = idx < n
        cand = np.where(found, idx, 0)
        inside = found & np.all(np.abs(pts - x[cand]) <= hb[cand] * (1 + eps), axis=1)
        out[inside] = idx[inside]
        # nearest centre does not contain the pixel: next candidates (half bricks, rims)
        retry = np.flatnonzero(found & ~inside)
        if len(retry):
            k = min(4, n)
            _, idk = tree.query(q[retry], k=k, p=np.inf, distance_upper_bound=1.0 + 1e-6,
                                workers=workers)
            idk = np.atleast_2d(idk).reshape(len(retry), k)
            for col in range(k):
                c = idk[:, col]
                ok = c < n
                cc = np.where(ok, c, 0)
                hit = ok & (out[retry] < 0) & np.all(
                    np.abs(pts[retry] - x[cc]) <= hb[cc] * (1 + eps), axis=1)
                out[retry[hit]] = c[hit]
    elif shape_kind == "sphere":
        r = _fields.infer_radius(x) if radius is None else float(radius)
        if fill is None:
            fill = (xmax - xmin) / wpx > 0.5 * r
        reach = r * (2.0 / math.sqrt(3.0) if fill else 1.0) * (1 + 1e-9)
        _, idx = _fields.kdtree()(x).query(centres(), k=1, distance_upper_bound=reach, workers=workers)
        out = np.where(idx < n, idx, -1).astype(np.int64)
    else:
        raise ValueError(f"shape_kind {shape_kind!r}; allowed: box, sphere")
    return Raster(out.reshape(hpx, wpx), tuple(float(e) for e in extent))


def _layout(extent, width_px: int, height_px: int | None, colorbar: bool = True):
    """Figure (W, H) px and axes / colour-bar rectangles (px, from bottom-left)."""
    left, right, top, bottom = _MARGINS
    if not colorbar:
        right = 24
    ew = extent[1] - extent[0]
    eh = extent[3] - extent[2]
    width_px = int(width_px)
    aw = max(width_px - left - right, 16)
    ah = aw * eh / ew
    if height_px is None:
        cap = 1.35 * width_px
        if ah + top + bottom > cap:
            ah = cap - top - bottom
            aw = ah * ew / eh
        height_px = int(round(ah + top + bottom))
    else:
        height_px = int(height_px)
        avail = max(height_px - top - bottom, 16)
        if ah > avail:
            ah = avail
            aw = ah * ew / eh
    aw, ah = int(round(aw)), int(round(ah))
    ax_rect = (left + (width_px - left - right - aw) // 2, bottom + (height_px - top - bottom - ah) // 2, aw, ah)
    return width_px, height_px, ax_rect


def _frac(rect, w, h):
    return (rect[0] / w, rect[1] / h, rect[2] / w, rect[3] / h)


def _style(style) -> dict:
    """Line properties from None, a dict, or a format string such as "-", "k--", "r:"
    (no colour: the figure's front colour, see :class:`_FieldFigure`)."""
    d = {"color": None, "linestyle": "-", "linewidth": 1.4}
    if style is None:
        return d
    if isinstance(style, dict):
        d.update(style)
        return d
    s = str(style)
    for ls in ("--", "-.", ":", "-"):
        if ls in s:
            d["linestyle"] = ls
            s = s.replace(ls, "", 1)
            break
    if s:
        d["color"] = s
    return d


def default_overlays(speeds, t: float, center=(0.0, 0.0), *, surface: str = "wave",
                     t0: float = 0.0, n: int = 1441, waves=("p", "s")) -> list:
    """p (solid) and s (dashed) fronts at time t - t0 around ``center``, in the
    figure's front colour (white on "turbo", black on "RdBu_r").

    surface: "wave" (the envelope / ray surface, cusps included) or "phase"
    (c(phi) (t - t0) along phi, the thesis's simpler curves)."""
    fn = _fronts.wave_surface if surface == "wave" else _fronts.phase_front
    styles = {"p": "-", "s": "--"}
    tt = t - t0
    if tt <= 0:
        return []
    return [(fn(speeds, tt, w, n, center), f"{w}-wavefront", styles[w]) for w in waves]


def _scale(values, normalise, signed, vmax):
    v = np.asarray(values, float)
    if signed is None:
        finite = v[np.isfinite(v)]
        big = float(np.abs(finite).max()) if finite.size else 0.0
        signed = bool(finite.size and finite.min() < -1e-12 * max(big, 1e-300))
    if vmax is None:
        finite = v[np.isfinite(v)]
        vmax = float(np.abs(finite).max()) if finite.size else 1.0
    vmax = float(vmax) if vmax and np.isfinite(vmax) and vmax > 0 else 1.0
    if normalise:
        data = v / vmax
        lo, hi = (-1.0, 1.0) if signed else (0.0, 1.0)
    else:
        data = v
        lo, hi = (-vmax, vmax) if signed else (0.0, vmax)
    return data, lo, hi, signed, vmax


def _pixel_image_class():
    """:class:`_PixelImage`, made on first use (matplotlib is imported only to draw)."""
    global _PixelImage
    if _PixelImage is None:
        from matplotlib.image import FigureImage

        class PixelImage(FigureImage):
            """A figure image of RGBA bytes drawn pixel for pixel: at the figure's own
            dpi (a PNG of the map) it hands its array to the renderer as it is, which
            is what matplotlib's resampling gives at scale 1 (the same bytes, measured),
            without its 0.1 to 0.5 s a map of float conversion and resampling; at
            any other dpi matplotlib resamples it as usual."""

            def make_image(self, renderer, magnification=1.0, unsampled=False):
                fig = self.get_figure(root=True)
                a = self._A
                if (magnification != 1.0 or renderer.dpi != fig.dpi or a.dtype != np.uint8 or a.ndim != 3
                        or a.shape[2] != 4 or self.origin != "lower"):
                    return super().make_image(renderer, magnification, unsampled)
                return a, float(self.ox), float(self.oy), None

        _PixelImage = PixelImage
    return _PixelImage


_PixelImage = None


class _FieldFigure:
    """A reusable figure: raster image, colour bar, overlays; for stills and frames.

    The raster has one pixel per pixel of the map's axes (:func:`_layout`), so the image
    is coloured here (the colour map's table, NaN and the bodies' gaps in the
    background colour) and put onto the figure's pixels as it is (``figimage``, under
    the axes, whose own face is left out): ``imshow`` resampled it, 1 to 1, at every
    save (0.17 s of a 2.2-megapixel map on this project's machine, a third of the
    map).  The colour bar reads the same norm and colour map."""

    def __init__(self, raster: Raster, *, width_px, height_px, dpi, cmap, lo, hi, cbar_label,
                 background, xlabel="x (m)", ylabel="y (m)"):
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        self.raster = raster
        self.cmap = self._frame(raster.extent, width_px, height_px, dpi, cmap, background, lo, hi)
        self.norm = Normalize(vmin=lo, vmax=hi)
        left, top, aw, ah = self.axes_px
        if raster.index.shape != (ah, aw):
            raise ValueError(f"raster of {raster.index.shape[::-1]} px for a map of {aw} x {ah} px")
        self.image = self.fig.figimage(np.zeros((ah, aw, 4), np.uint8), xo=left, yo=self.size[1] - top - ah,
                                       origin="lower", zorder=-1)
        self.image.__class__ = _pixel_image_class()   # made by figimage (its bookkeeping), drawn as it is
        self.ax.patch.set_visible(False)      # the image is the map's background
        self._bad = np.asarray(self.cmap(np.nan, bytes=True), np.uint8)      # no value: the background
        self.image.set_data(np.broadcast_to(self._bad, (ah, aw, 4)))
        self._finish(ScalarMappable(norm=self.norm, cmap=self.cmap), cbar_label, xlabel, ylabel)

    def _frame(self, extent, width_px, height_px, dpi, cmap, background, lo, hi):
        """Figure, map axes and colour-bar axes of the layout of :func:`_layout`; the
        colour map with ``background`` for NaN; the fronts' colours against the map's
        zero on the scale [lo, hi]."""
        matplotlib, Figure, Canvas = _mpl()
        self.extent = tuple(extent)
        w, h, rect = _layout(extent, width_px, height_px)
        self.size = (w, h)
        # the axes in image pixels: left, top, width, height (rows counted from the top)
        self.axes_px = (rect[0], h - rect[1] - rect[3], rect[2], rect[3])
        self.fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi)
        self.canvas = Canvas(self.fig)
        self.dpi = dpi
        self.ax = self.fig.add_axes(_frac(rect, w, h))
        cb_rect = (rect[0] + rect[2] + 16, rect[1], 16, rect[3])
        self.cax = self.fig.add_axes(_frac(cb_rect, w, h))
        base = matplotlib.colormaps[cmap] if isinstance(cmap, str) else cmap
        cm = base.with_extremes(bad=background)
        # the fronts run into still ground: draw them in what stands out against the map's zero
        zero = np.asarray(base(float(np.clip((0.0 - lo) / (hi - lo), 0, 1)) if hi > lo else 0.0))[:3]
        dark = float(zero @ np.array([0.2126, 0.7152, 0.0722])) < 0.5
        self.zero_color = tuple(float(c) for c in zero)
        self.front_color, self.edge_color = ("white", "black") if dark else ("black", "white")
        self.ax.set_facecolor(background)
        return cm

    def _finish(self, mappable, cbar_label, xlabel, ylabel):
        """Colour bar, limits, axis labels, title of a figure from :meth:`_frame`."""
        self.cb = self.fig.colorbar(mappable, cax=self.cax)
        self.cb.set_label(cbar_label)
        self.ax.set_xlim(self.extent[0], self.extent[1])
        self.ax.set_ylim(self.extent[2], self.extent[3])
        self.ax.set_xlabel(xlabel)
        self.ax.set_ylabel(ylabel)
        self.lines = []
        self.legend = None
        self.title = self.ax.set_title("")

    def set_values(self, data):
        """Colour the map by ``data`` (N,): body index -> colour-map colour (NaN, and the
        pixels of no body: the background)."""
        idx = self.raster.index
        lo, hi = self.norm.vmin, self.norm.vmax
        d = (np.asarray(data, float) - lo) / (hi - lo) if hi > lo else np.zeros(len(data))   # what Normalize gives
        img = np.where(idx >= 0, d[np.maximum(idx, 0)], np.nan)       # NaN: the colour map's "bad" colour
        self.image.set_data(self.cmap(img, bytes=True))

    def set_overlays(self, overlays):
        for ln in self.lines:
            ln.remove()
        self.lines = []
        if self.legend is not None:
            self.legend.remove()
            self.legend = None
        for ov in overlays or ():
            pts, label, style = (tuple(ov) + (None, None))[:3]
            pts = np.asarray(pts, float)
            st = _style(style)
            halo = st.pop("halo", True)
            if st["color"] is None:
                st["color"] = self.front_color
            (ln,) = self.ax.plot(pts[:, 0], pts[:, 1], label=label, **st)
            if halo:   # a thin edge of the opposite colour keeps the curve visible on any colour
                edge = self.edge_color if st["color"] == self.front_color else (
                    "black" if st["color"] in ("white", "w", "#ffffff") else "white")
                ln.set_path_effects([_pe().Stroke(linewidth=st["linewidth"] + 1.6,
                                                  foreground=edge, alpha=0.8), _pe().Normal()])
            self.lines.append(ln)
        self.ax.set_xlim(self.extent[0], self.extent[1])
        self.ax.set_ylim(self.extent[2], self.extent[3])
        if any(ln.get_label() and not ln.get_label().startswith("_") for ln in self.lines):
            # the legend on the map's zero colour, each entry drawn as its curve (edge included)
            self.legend = self.ax.legend(loc="upper right", fontsize=8, framealpha=0.85,
                                         facecolor=self.zero_color, labelcolor=self.front_color)
            shown = [ln for ln in self.lines if ln.get_label() and not ln.get_label().startswith("_")]
            for handle, ln in zip(self.legend.get_lines(), shown):
                handle.set_color(ln.get_color())
                handle.set_linestyle(ln.get_linestyle())
                handle.set_path_effects(ln.get_path_effects())

    def set_title(self, text):
        self.title.set_text(text)

    def save(self, path):
        self.fig.savefig(path, dpi=self.dpi)

    def rgb(self) -> np.ndarray:
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def _title(title, t):
    parts = [title] if title else []
    if t is not None:
        parts.append(f"t = {t * 1e3:.4g} ms")
    return "  |  ".join(parts)


def _cbar_label(label, normalise, vmax=None):
    """``umag / max|umag|  (max|umag| = 1.23e-03 m)``: the scale in absolute terms too."""
    name = label or "u"
    unit = FIELD_UNITS.get(name, "")
    if not normalise:
        return f"{name} ({unit})" if unit else name
    text = f"{name} / max|{name}|"
    if vmax is not None and np.isfinite(vmax):
        text += f"   (max|{name}| = {vmax:.3g}{' ' + unit if unit else ''})"
    return text


def _default_background(signed):
    # outside the bodies: white beside "turbo"; grey beside "RdBu_r", whose zero is white
    return "#c8c8c8" if signed else "white"


def _default_cmap(signed):
    return "RdBu_r" if signed else "turbo"


def _field_figure(x, shape_kind, half, radius, extent, fill, raster, width_px, height_px, dpi,
                  cmap, signed, lo, hi, label, normalise, background, source, vmax=None) -> "_FieldFigure":
    """The figure of a field map (pixel map built unless ``raster`` is given), with the
    source marked: shared by :func:`render_field` and :func:`render_animation`."""
    if raster is None:
        ext = extent if extent is not None else body_extent(x, shape_kind, half, radius)
        _, _, rect = _layout(ext, width_px, height_px)
        raster = raster_index(x, shape_kind, (rect[2], rect[3]), half=half, radius=radius,
                              extent=ext, fill=fill)
    ff = _FieldFigure(raster, width_px=width_px, height_px=height_px, dpi=dpi,
                      cmap=cmap or _default_cmap(signed), lo=lo, hi=hi,
                      cbar_label=_cbar_label(label, normalise, vmax),
                      background=background or _default_background(signed))
    if source is not None:
        ff.ax.plot([source[0]], [source[1]], marker="+", color=ff.front_color, markersize=9, mew=1.5)
    return ff


def render_field(path_png, x, values, *, shape_kind: str, half=None, radius=None,
                 title: str | None = None, t: float | None = None, normalise: bool = True,
                 signed: bool | None = None, vmax: float | None = None, cmap: str | None = None,
                 overlays: Sequence = (), dpi: int = 100, width_px: int = 1400,
                 height_px: int | None = None, extent=None, label: str | None = None,
                 source=None, background: str | None = None, fill: bool | None = None,
                 raster: Raster | None = None) -> dict:
    """Write a PNG of one per-body field.

    Args:
      path_png: output file.
      x: (N, 2) centres (m); values: (N,) the field (NaN: drawn blank).
      shape_kind, half, radius: the bodies (see :func:`raster_index`).
      title, t: the title; the time (s) is appended as "t = ... ms".
      normalise: divide by max |values| (or ``vmax``): u / u_max as in the thesis.
      signed: symmetric colour scale [-1, 1] (u1, u2, theta3, hydrostatic); False:
        [0, 1] (umag, max_shear); None: signed when the values take both signs.
      vmax: the scale (default max |values|); fix it to compare several images.
      cmap: default "turbo" (unsigned) / "RdBu_r" (signed).
      overlays: [(points (n, 2), label, style), ...], style a matplotlib format
        ("k-", "k--") or a dict of line properties; see :func:`default_overlays`.
      dpi, width_px, height_px: the PNG is exactly (width_px, height_px) pixels
        (height from the aspect when None).
      label: the field's name for the colour bar ("umag", ...).
      source: (2,) a point to mark (the excited body).
      raster: a precomputed :func:`raster_index` (same geometry and size) to reuse.

    Returns {"path", "size": (W, H), "axes_px": (left, top, width, height) of the
    map in image pixels, "extent": (xmin, xmax, ymin, ymax) it shows, "vmax" (the
    absolute scale, also in the colour bar's label), "signed", "seconds",
    "front_color": the colour of the fronts and their legend entries}.
    """
    t_start = _time.perf_counter()
    x = np.asarray(x, float)
    data, lo, hi, signed, vmax = _scale(values, normalise, signed, vmax)
    ff = _field_figure(x, shape_kind, half, radius, extent, fill, raster, width_px, height_px, dpi,
                       cmap, signed, lo, hi, label, normalise, background, source, vmax)
    raster = ff.raster
    ff.set_values(data)
    ff.set_overlays(overlays)
    ff.set_title(_title(title, t))
    path = Path(path_png)
    path.parent.mkdir(parents=True, exist_ok=True)
    ff.save(path)
    return {"path": str(path), "size": ff.size, "axes_px": ff.axes_px, "extent": raster.extent,
            "vmax": vmax, "signed": signed, "seconds": _time.perf_counter() - t_start,
            "front_color": ff.front_color}


# ---------------------------------------------------------------------------- per-triangle maps
class _TriangleFigure(_FieldFigure):
    """The figure of :class:`_FieldFigure` with a per-triangle field (a PolyCollection of
    the triangles, filled flat, no edges) instead of the per-body raster."""

    def __init__(self, verts, extent, *, width_px, height_px, dpi, cmap, lo, hi, cbar_label,
                 background, xlabel="x (m)", ylabel="y (m)"):
        from matplotlib.collections import PolyCollection

        self.raster = None
        cm = self._frame(extent, width_px, height_px, dpi, cmap, background, lo, hi)
        self.coll = PolyCollection(np.asarray(verts, float), cmap=cm, edgecolors="none",
                                   linewidths=0.0, antialiaseds=False)
        self.coll.set_clim(lo, hi)
        self.coll.set_array(np.ma.masked_all(len(verts)))
        self.ax.add_collection(self.coll)
        self.ax.set_aspect("equal")
        self._finish(self.coll, cbar_label, xlabel, ylabel)

    def set_values(self, data):
        self.coll.set_array(np.ma.masked_invalid(np.asarray(data, float)))


def render_triangles(path_png, verts, values, *, extent, title: str | None = None,
                     t: float | None = None, normalise: bool = True, signed: bool | None = None,
                     vmax: float | None = None, cmap: str | None = None, overlays: Sequence = (),
                     dpi: int = 100, width_px: int = 1400, height_px: int | None = None,
                     label: str | None = None, source=None, background: str | None = None) -> dict:
    """Write a PNG of one per-triangle field (PDS-FEM's strains, thesis Figs 5.3, 5.4).

    Args:
      path_png: output file.
      verts: (T, 3, 2) triangle corners (m), e.g.
        :func:`tibrick.analysis.fields.triangle_vertices`; values: (T,) (NaN: blank).
      extent: (xmin, xmax, ymin, ymax) shown, e.g. :func:`body_extent` of the bodies,
        so that a PDS map frames the wall as the RBSM map does (the outer halves of
        the edge blocks, under no triangle, show the background).
      Everything else as :func:`render_field` (normalise, signed, vmax, cmap,
      overlays, dpi, width_px, height_px, label, source, background).

    Returns the dict of :func:`render_field` ("path", "size", "axes_px", "extent",
    "vmax", "signed", "seconds").
    """
    t_start = _time.perf_counter()
    verts = np.asarray(verts, float)
    vals = np.asarray(values, float)
    if verts.ndim != 3 or verts.shape[1:] != (3, 2) or vals.shape != (verts.shape[0],):
        raise ValueError(f"verts {verts.shape} and values {vals.shape}: expected (T, 3, 2) and (T,)")
    data, lo, hi, signed, vmax = _scale(vals, normalise, signed, vmax)
    ff = _TriangleFigure(verts, extent, width_px=width_px, height_px=height_px, dpi=dpi,
                         cmap=cmap or _default_cmap(signed), lo=lo, hi=hi,
                         cbar_label=_cbar_label(label, normalise, vmax),
                         background=background or _default_background(signed))
    if source is not None:
        ff.ax.plot([source[0]], [source[1]], marker="+", color="k", markersize=9, mew=1.5)
    ff.set_values(data)
    ff.set_overlays(overlays)
    ff.set_title(_title(title, t))
    path = Path(path_png)
    path.parent.mkdir(parents=True, exist_ok=True)
    ff.save(path)
    return {"path": str(path), "size": ff.size, "axes_px": ff.axes_px, "extent": ff.extent,
            "vmax": vmax, "signed": signed, "seconds": _time.perf_counter() - t_start}


#: the analytic front drawn on each per-triangle strain map (thesis Fig. 5.3: p, Fig. 5.4: s)
TRIANGLE_FRONTS = {"hydrostatic": "p", "max_shear": "s"}


def render_error_map(path_png, x, error, *, shape_kind: str, half=None, radius=None, lm=None,
                     t: float | None = None, source=None, worst=None, title: str | None = None,
                     label: str = "|u_PDS - u_RBSM| / A (%)", surface: str = "wave",
                     vmax: float | None = None, **render_kw) -> dict:
    """Write a PNG of an error map per body (thesis Fig. 5.8), in percent, unnormalised.

    Args:
      x: (N, 2) centres (m); error: (N,) the error (%), e.g. 100 |u_PDS - u_RBSM| / A
        (:func:`tibrick.analysis.compare.compare_runs`).
      shape_kind, half, radius: the bodies (:func:`raster_index`).
      lm, t, source: with a :class:`~tibrick.theory.continuum.LatticeModel`, the analytic
        p (solid) and s (dashed) fronts at time t around ``source`` (:func:`default_overlays`).
      worst: (x, y) of the largest error: circled in white, labelled "max error".
      vmax: the top of the colour scale (default: the largest error).
      render_kw: passed to :func:`render_field` (dpi, width_px, cmap, ...).

    Returns :func:`render_field`'s dict.
    """
    x = np.asarray(x, float)
    ovl = []
    if lm is not None and t is not None and source is not None:
        ovl = default_overlays(lm, t, source, surface=surface)
    if worst is not None:
        ext = body_extent(x, shape_kind, half, radius)
        r = 0.02 * max(ext[1] - ext[0], ext[3] - ext[2])
        a = np.linspace(0.0, 2.0 * np.pi, 73)
        ring = np.column_stack([worst[0] + r * np.cos(a), worst[1] + r * np.sin(a)])
        ovl.append((ring, "max error", {"color": "w", "linestyle": "-", "linewidth": 1.6, "halo": False}))
    return render_field(path_png, x, error, shape_kind=shape_kind, half=half, radius=radius,
                        title=title or "PDS-FEM against RBSM", t=t, normalise=False, signed=False,
                        vmax=vmax, overlays=ovl, label=label, source=source, **render_kw)


# ---------------------------------------------------------------------------- snapshots
def _tstr(t, path):
    """The ``<seconds>`` of a ``t_<seconds>.npz`` name, else ``f"{t:g}"``."""
    name = Path(path).name if path is not None else ""
    if name.startswith("t_") and name.endswith(".npz") and len(name) > 6:
        return name[2:-4]
    return f"{t:g}"


def render_snapshot(run_dir_or_npz, fields: Iterable[str] = ("umag",), lm=None,
                    source_xy="center", t: float | None = None, out_dir=None, *,
                    shape_kind: str | None = None, half=None, radius=None,
                    surface: str = "wave", t0: float = 0.0, overlay: bool = True,
                    nbr=None, vmax: dict | None = None, pds=None, details: list | None = None,
                    **render_kw) -> list[str]:
    """PNGs ``<field>_t<seconds>.png`` for the snapshots of a run (or one .npz).

    Args:
      run_dir_or_npz: a run directory (its ``snapshots/t_*.npz``) or one file.
      fields: names from "umag", "u1", "u2", "theta3", "hydrostatic", "max_shear".
      lm: a :class:`~tibrick.theory.continuum.LatticeModel`: the body shape and, with
        ``overlay``, the analytic fronts (None: give shape_kind / half / radius).
      source_xy: "center" or (x, y) relative to the bounding-box centre; snapped to
        the nearest body (the pulse's body; :func:`tibrick.analysis.fields.source_point`).
      t: only the snapshot nearest to this time (default: all).
      out_dir: default the run directory (the parent of ``snapshots/``).
      surface: "wave" (envelope) or "phase" fronts; t0: a delay subtracted from t.
      nbr: a neighbour table for the strain fields (default: found from the centres).
      vmax: {field: scale} to fix colour scales across snapshots.
      pds: the :class:`tibrick.operators.pds.PDS` of a PDS-FEM run
        (``setup.system.term("pds").pds``): "hydrostatic" and "max_shear" are then
        drawn per triangle (:func:`tibrick.analysis.fields.triangle_strains`,
        :func:`render_triangles`), each with its front only (p, s:
        :data:`TRIANGLE_FRONTS`, thesis Figs 5.3, 5.4); the other fields, and every
        field without ``pds``, per body as before.
      details: a list to which one dict per image is appended: ``path``, ``field``,
        ``t`` (s), ``vmax`` (the absolute maximum the colours are scaled to) and
        ``unit`` of the field.
      render_kw: passed to :func:`render_field` (dpi, width_px, cmap, ...).
    """
    snaps = rundir.list_snapshots(run_dir_or_npz)
    if t is not None:
        timed = [s for s in snaps if s[0] is not None]
        if timed:
            snaps = [min(timed, key=lambda s: abs(s[0] - t))]
    p = Path(run_dir_or_npz)
    if out_dir is None:
        base = p.parent if p.is_file() else p
        out_dir = base.parent if base.name == "snapshots" else base
    out_dir = Path(out_dir)
    shape_kind, half, radius = _fields.shape_params(lm, shape_kind, half, radius)
    fields = list(fields)
    title = render_kw.pop("title", None)
    written = []
    raster = None
    tab = None
    geom = None
    strains = any(fn in STRAIN_FIELDS for fn in fields)
    tri_fields = [fn for fn in fields if fn in TRIANGLE_FRONTS] if pds is not None else []
    body_fields = [fn for fn in fields if fn not in tri_fields]
    strains = strains and any(fn in STRAIN_FIELDS for fn in body_fields)
    verts = None
    for ts, f in snaps:
        snap = rundir.read_snapshot(f)
        x, u = np.asarray(snap["x"], float), np.asarray(snap["u"], float)
        tt = snap["t"] if snap["t"] is not None else (t if t is not None else None)
        key = (x.shape, float(x[:, 0].sum()), float(x[:, 1].sum()))
        if geom != key:
            geom = key
            ext = body_extent(x, shape_kind, half, radius)
            _, _, rect = _layout(ext, render_kw.get("width_px", 1400), render_kw.get("height_px"))
            raster = raster_index(x, shape_kind, (rect[2], rect[3]), half=half, radius=radius,
                                  extent=ext, fill=render_kw.get("fill"))
            tab = None
            verts = _fields.triangle_vertices(pds, x) if tri_fields else None
            if strains:
                tab = nbr if nbr is not None else snap.get("nbr")
                if tab is None:
                    tab = _fields.neighbour_table(x, shape_kind, half, radius)
        vals = _fields.fields(body_fields, x, u, tab)
        if tri_fields:
            vals.update(_fields.triangle_strains(pds, u))
        src = _fields.source_point(x, source_xy)
        ovl = []
        if overlay and lm is not None and tt is not None:
            ovl = default_overlays(lm, tt, src, surface=surface, t0=t0)
        tname = _tstr(tt, f) if tt is not None else f.stem
        for fn in fields:
            out = out_dir / f"{fn}_t{tname}.png"
            if fn in tri_fields:
                tovl = []
                if overlay and lm is not None and tt is not None:
                    tovl = default_overlays(lm, tt, src, surface=surface, t0=t0, waves=(TRIANGLE_FRONTS[fn],))
                info = render_triangles(out, verts, vals[fn], extent=ext, title=title or f"{fn} (PDS-FEM)",
                                        t=tt, label=fn, signed=_fields.is_signed(fn), overlays=tovl,
                                        source=src, vmax=(vmax or {}).get(fn),
                                        **{k: v for k, v in render_kw.items() if k != "fill"})
                written.append(info["path"])
                if details is not None:
                    details.append({"path": info["path"], "field": fn, "t": tt, "vmax": info["vmax"],
                                    "unit": FIELD_UNITS.get(fn, "")})
                continue
            info = render_field(out, x, vals[fn], shape_kind=shape_kind, half=half, radius=radius,
                                title=title or fn, t=tt, label=fn,
                                signed=_fields.is_signed(fn), overlays=ovl, source=src,
                                vmax=(vmax or {}).get(fn), raster=raster,
                                **{k: v for k, v in render_kw.items() if k != "fill"})
            written.append(info["path"])
            if details is not None:
                details.append({"path": info["path"], "field": fn, "t": tt, "vmax": info["vmax"],
                                "unit": FIELD_UNITS.get(fn, "")})
    return written
