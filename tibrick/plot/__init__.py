"""The plot layer: offscreen images and animations of wave fields (matplotlib Agg +
imageio).  Importing it draws nothing and loads matplotlib only when a figure is made.

* :func:`render_field`, :func:`render_snapshot`, :func:`raster_index`,
  :func:`default_overlays`: field maps (:mod:`tibrick.plot.maps`);
  :func:`render_triangles`: a per-triangle field (PDS-FEM's strains, thesis Figs
  5.3, 5.4); :func:`render_error_map`: |u_PDS - u_RBSM| / A per body (Fig. 5.8).
* :func:`render_animation`, :func:`animate_snapshots`: MP4 or GIF
  (:mod:`tibrick.plot.animation`).
* :func:`render_profiles`: sections (P-P, S-S) at several times with arrows at
  the predicted front (:mod:`tibrick.plot.profiles`); the numbers come from
  :func:`profiles_from_snapshots` (:mod:`tibrick.analysis.fronts`).
* :func:`plot_dispersion`: analytic dispersion curves (:mod:`tibrick.plot.dispersion`).

The snapshot readers :func:`list_snapshots`, :func:`load_snapshot` and
:func:`snapshot_time` are those of :mod:`tibrick.rundir`, re-exported here.
"""
from __future__ import annotations

import importlib

# name -> (module, attribute): loaded on first use (PEP 562), so that importing
# tibrick.plot (``tibrick run`` starts tibrick.plot.worker first) costs nothing
_LAZY = {
    "source_point": ("..analysis.fields", "source_point"),
    "profiles_from_snapshots": ("..analysis.fronts", "profiles_from_snapshots"),
    "list_snapshots": ("..rundir", "list_snapshots"),
    "load_snapshot": ("..rundir", "read_snapshot"),
    "snapshot_time": ("..rundir", "snapshot_time"),
    "animate_snapshots": (".animation", "animate_snapshots"),
    "render_animation": (".animation", "render_animation"),
    "plot_dispersion": (".dispersion", "plot_dispersion"),
    "render_profiles": (".profiles", "render_profiles"),
    **{n: (".maps", n) for n in ("Raster", "body_extent", "default_overlays", "raster_index", "render_error_map",
                                  "render_field", "render_snapshot", "render_triangles")},
}

__all__ = ["Raster", "body_extent", "raster_index", "default_overlays", "render_field",
           "render_snapshot", "render_triangles", "render_error_map", "render_animation",
           "animate_snapshots", "render_profiles", "profiles_from_snapshots", "plot_dispersion",
           "list_snapshots", "load_snapshot", "snapshot_time", "source_point"]


def __getattr__(name: str):
    if name in _LAZY:
        mod, attr = _LAZY[name]
        value = getattr(importlib.import_module(mod, __name__), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
