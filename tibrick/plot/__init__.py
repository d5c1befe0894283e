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

from ..analysis.fields import source_point
from ..analysis.fronts import profiles_from_snapshots
from ..rundir import list_snapshots, read_snapshot as load_snapshot, snapshot_time
from .animation import animate_snapshots, render_animation
from .dispersion import plot_dispersion
from .maps import (Raster, body_extent, default_overlays, raster_index, render_error_map, render_field,
                   render_snapshot, render_triangles)
from .profiles import render_profiles

__all__ = ["Raster", "body_extent", "raster_index", "default_overlays", "render_field",
           "render_snapshot", "render_triangles", "render_error_map", "render_animation",
           "animate_snapshots", "render_profiles", "profiles_from_snapshots", "plot_dispersion",
           "list_snapshots", "load_snapshot", "snapshot_time", "source_point"]
