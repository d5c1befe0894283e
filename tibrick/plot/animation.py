"""Animations of a per-body field: MP4 (imageio-ffmpeg) or GIF, one colour scale
for all frames, drawn with the figure of :mod:`tibrick.plot.maps`."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import rundir
from ..errors import InputError
from ..vocab import STRAIN_FIELDS
from ..analysis import fields as _fields
from .maps import _field_figure, _scale, _title, default_overlays


def _pad16(img):
    h, w = img.shape[:2]
    ph, pw = (-h) % 16, (-w) % 16
    if ph or pw:
        img = np.pad(img, ((0, ph), (0, pw), (0, 0)), constant_values=255)
    return img


def _write_gif(path, frames, fps):
    import imageio.v3 as iio
    iio.imwrite(path, np.stack(frames), extension=".gif", duration=int(round(1000 / fps)), loop=0)


def mp4_problem() -> str | None:
    """Why an MP4 cannot be written here (no ffmpeg), or None when it can."""
    try:
        import imageio_ffmpeg

        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except Exception as exc:  # noqa: BLE001 - any failure means: no ffmpeg
        return f"no ffmpeg for MP4 (imageio-ffmpeg: {' '.join(str(exc).split()) or type(exc).__name__})"
    if not exe or not Path(exe).is_file():
        return f"no ffmpeg for MP4 (imageio-ffmpeg found none at {exe!r})"
    return None


def render_animation(path, frames, x, *, shape_kind: str, half=None, radius=None,
                     fps: float = 10.0, title: str | None = None, label: str | None = None,
                     normalise: bool = True, signed: bool | None = None, vmax: float | None = None,
                     cmap: str | None = None, overlays=None, source=None, dpi: int = 100,
                     width_px: int = 960, height_px: int | None = None, extent=None,
                     background: str | None = None, fill: bool | None = None) -> str:
    """An animation of a per-body field; returns the path written.

    Args:
      path: ``.mp4`` (imageio-ffmpeg, libx264) or ``.gif``.  An MP4 is an MP4 or an
        :class:`~tibrick.errors.InputError` (one line: no ffmpeg, or ffmpeg failed),
        never a GIF in its place; nothing is left under the name.
      frames: [(t, values (N,)), ...].
      x, shape_kind, half, radius: the bodies (fixed geometry).
      overlays: None, a list (the same every frame), or a callable t -> list
        (e.g. ``lambda t: default_overlays(lm, t, src)``).
      vmax: the colour scale for all frames (default: max |values| over all frames).
      Other arguments as :func:`render_field`.
    """
    frames = list(frames)
    if not frames:
        raise ValueError("no frames")
    x = np.asarray(x, float)
    if vmax is None:
        vmax = max(float(np.nanmax(np.abs(np.asarray(v, float)))) if np.isfinite(v).any() else 0.0
                   for _, v in frames) or 1.0
    if signed is None:
        signed = any(np.nanmin(np.asarray(v, float)) < -1e-12 * vmax for _, v in frames)
    _, lo, hi, signed, vmax = _scale(frames[0][1], normalise, signed, vmax)
    ff = _field_figure(x, shape_kind, half, radius, extent, fill, None, width_px, height_px, dpi,
                       cmap, signed, lo, hi, label, normalise, background, source, vmax)
    images = []
    for t, v in frames:
        data = np.asarray(v, float) / vmax if normalise else np.asarray(v, float)
        ff.set_values(data)
        ff.set_overlays(overlays(t) if callable(overlays) else overlays)
        ff.set_title(_title(title, t))
        images.append(_pad16(ff.rgb()))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        _write_gif(path, images, fps)
        return str(path)
    try:
        import imageio.v2 as iio2
        with iio2.get_writer(str(path), format="FFMPEG", fps=fps, codec="libx264",
                             pixelformat="yuv420p", quality=7, macro_block_size=16) as w:
            for im in images:
                w.append_data(im)
        if path.stat().st_size == 0:
            raise OSError("ffmpeg wrote an empty file")
        return str(path)
    except Exception as exc:  # noqa: BLE001 - ffmpeg's failures come in many types
        try:
            path.unlink()
        except OSError:
            pass
        why = mp4_problem() or f"ffmpeg failed: {' '.join(str(exc).split())[:200] or type(exc).__name__}"
        raise InputError(f'{path}: cannot write the MP4 animation: {why}; ask for output.animation = "gif" '
                         f'instead') from None


def animate_snapshots(run_dir, field: str, out_path, lm=None, source_xy="center", *,
                      shape_kind=None, half=None, radius=None, fps: float = 5.0,
                      overlay: bool = True, surface: str = "wave", t0: float = 0.0, **kw) -> str:
    """An animation of one field over the snapshots of a run directory."""
    shape_kind, half, radius = _fields.shape_params(lm, shape_kind, half, radius)
    frames, x, tab = [], None, None
    for ts, f in rundir.list_snapshots(run_dir):
        snap = rundir.read_snapshot(f)
        if x is None:
            x = np.asarray(snap["x"], float)
            if field in STRAIN_FIELDS:
                tab = _fields.neighbour_table(x, shape_kind, half, radius)
        frames.append((snap["t"] if snap["t"] is not None else float(len(frames)),
                       _fields.field(field, x, snap["u"], tab)))
    src = _fields.source_point(x, source_xy)
    ovl = (lambda t: default_overlays(lm, t, src, surface=surface, t0=t0)) if (overlay and lm) else None
    return render_animation(out_path, frames, x, shape_kind=shape_kind, half=half, radius=radius,
                            fps=fps, title=kw.pop("title", field), label=field,
                            signed=_fields.is_signed(field), overlays=ovl, source=src, **kw)
