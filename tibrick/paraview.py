"""ParaView output: each snapshot as a VTU unstructured grid, and a ``.pvd`` collection.

A scene with ``output.vtk = true`` gets, beside ``snapshots/t_<seconds>.npz``,

* ``vtk/t_<seconds>.vtu`` per snapshot (same ``<seconds>``), and
* ``snapshots.pvd``, the collection of the time series (open it in ParaView, press
  play), all written through :mod:`tibrick.rundir` (meshio's VTU writer, binary,
  zlib) and listed in the run's ``manifest.json``.

Bricks (``shape_kind = "box"``): one **polygon cell per brick**, its four corners
in the reference configuration (counter-clockwise from the lower left, the body's
own half sizes, so the half bricks that close alternate courses are half as long).
Corners are not shared: each brick is its own cell.  Cell data, one value per brick:

============== ==========================================================
``u1``, ``u2``  displacement of the brick's centre (m)
``theta3``      rotation (rad)
``umag``        ``sqrt(u1^2 + u2^2)`` (m)
``v1``, ``v2``  velocity of the centre (m/s)
``omega3``      angular velocity (rad/s)
``vmag``        ``sqrt(v1^2 + v2^2)`` (m/s)
``hydrostatic``, ``max_shear``  the strain maps of the PNGs
                (:func:`tibrick.analysis.fields.strain_fields`: least squares over
                the touching neighbours; NaN where they do not span the plane).
                RBSM only: a PDS-FEM run has its own strains per triangle (below).
``displacement``, ``velocity``  the same as 3-vectors (u1, u2, 0), (v1, v2, 0)
``body``        the body's index (its row in the snapshot's arrays)
============== ==========================================================

and point data ``corner_displacement`` (the rigid-body displacement of each corner,
``(u1 - theta3 * ry, u2 + theta3 * rx, 0)``): *Warp By Vector* on it draws the
bricks moved and turned.

Spheres (``shape_kind = "sphere"``): **each sphere a point** (its centre, with a
``vertex`` cell so that every filter sees it), the same arrays as point data
(the strains from the touching spheres, as in the PNGs), plus ``radius`` (m) for the
*Glyph* filter's scale.

PDS-FEM (``scene.method = "pds"``): the bodies as above without ``hydrostatic`` and
``max_shear``, and ``vtk/triangles_t_<seconds>.vtu``, one triangle cell per
triangle Psi^beta of three touching blocks (corners at the three block centres),
carrying PDS-FEM's own strains: ``hydrostatic``, ``max_shear`` (the PNGs' per-triangle
maps, :func:`tibrick.analysis.fields.triangle_strains`) and ``eps11``, ``eps22``,
``eps12`` (the small-strain tensor).  The ``.pvd`` lists both, as part 0 "bodies" and
part 1 "triangles" of one multiblock dataset per time.

Points are at z = 0 (the wall's plane); arrays keep the snapshot's dtype (float64,
or float32 in an f32 run), so that reading the file back gives the snapshot's values
exactly.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import rundir
from .analysis import fields as _fields

__all__ = ["body_mesh", "triangle_mesh", "write_snapshot_vtk", "write_run_vtk", "CORNERS"]

#: corner offsets of a brick in units of its half sizes, counter-clockwise from the lower left
CORNERS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def _vec3(a2: np.ndarray) -> np.ndarray:
    out = np.zeros((len(a2), 3), dtype=a2.dtype)
    out[:, :2] = a2
    return out


def _body_arrays(u: np.ndarray, v: np.ndarray | None) -> dict:
    d = {"u1": u[:, 0], "u2": u[:, 1], "theta3": u[:, 2], "umag": np.hypot(u[:, 0], u[:, 1]),
         "displacement": _vec3(u[:, :2])}
    if v is not None:
        d.update({"v1": v[:, 0], "v2": v[:, 1], "omega3": v[:, 2], "vmag": np.hypot(v[:, 0], v[:, 1]),
                  "velocity": _vec3(v[:, :2])})
    return d


def body_mesh(x, u, v=None, *, shape_kind: str, half=None, radius=None, nbr=None,
              strains: bool = True) -> dict:
    """The mesh of the bodies of one snapshot (see the module docstring), as
    :func:`tibrick.rundir.write_vtu` takes it.

    Args:
      x: (N, 2) centres; u, v: (N, 3) (u1, u2, theta3) and their rates (v may be None).
      shape_kind: "box" (polygon cells) or "sphere" (points).
      half: boxes: (N, 2|3) per-body half sizes, or one (a1, a2[, a3]) for all.
      radius: spheres: the radius (m).
      nbr: the neighbour table for the strain fields (None: found from the centres).
      strains: add ``hydrostatic`` and ``max_shear`` (False for PDS-FEM, whose strains
        live on its triangles).
    """
    x = np.asarray(x)
    u = np.asarray(u)
    v = None if v is None else np.asarray(v)
    n = len(x)
    arrays = _body_arrays(u, v)
    if strains and n >= 2:
        tab = nbr if nbr is not None else _fields.neighbour_table(x, shape_kind, half, radius)
        arrays.update(_fields.strain_fields(x, u, tab))
    arrays["body"] = np.arange(n, dtype=np.int64)
    if shape_kind == "sphere":
        pts = np.zeros((n, 3), dtype=np.float64)
        pts[:, :2] = x
        r = float(radius) if radius is not None else _fields.infer_radius(x)
        pd = dict(arrays)
        pd["radius"] = np.full(n, r)
        return {"points": pts, "cells": [("vertex", np.arange(n, dtype=np.int64)[:, None])],
                "point_data": pd, "cell_data": {}}
    if shape_kind != "box":
        raise ValueError(f"shape_kind {shape_kind!r}; allowed: box, sphere")
    hb = _fields.box_half_sizes(np.asarray(x, float), half)             # (N, 2)
    rel = CORNERS[None, :, :] * hb[:, None, :]                           # (N, 4, 2)
    pts = np.zeros((4 * n, 3))
    pts[:, :2] = (np.asarray(x, float)[:, None, :] + rel).reshape(-1, 2)
    th = np.asarray(u[:, 2], float)[:, None]
    corner = np.zeros((n, 4, 3))
    corner[:, :, 0] = np.asarray(u[:, 0], float)[:, None] - th * rel[:, :, 1]
    corner[:, :, 1] = np.asarray(u[:, 1], float)[:, None] + th * rel[:, :, 0]
    cells = np.arange(4 * n, dtype=np.int64).reshape(n, 4)
    return {"points": pts, "cells": [("polygon", cells)],
            "point_data": {"corner_displacement": corner.reshape(-1, 3)},
            "cell_data": {k: [a] for k, a in arrays.items()}}


def triangle_mesh(pds, x, u) -> dict:
    """The triangles of a PDS-FEM run at one snapshot (see the module docstring)."""
    verts = _fields.triangle_vertices(pds, x)                            # (T, 3, 2)
    t = len(verts)
    pts = np.zeros((3 * t, 3))
    pts[:, :2] = verts.reshape(-1, 2)
    g = _fields.triangle_gradient(pds, u)
    st = _fields.strain_measures(g)
    cd = {"hydrostatic": st["hydrostatic"], "max_shear": st["max_shear"],
          "eps11": g[:, 0, 0], "eps22": g[:, 1, 1], "eps12": 0.5 * (g[:, 0, 1] + g[:, 1, 0]),
          "triangle": np.arange(t, dtype=np.int64)}
    return {"points": pts, "cells": [("triangle", np.arange(3 * t, dtype=np.int64).reshape(t, 3))],
            "point_data": {}, "cell_data": {k: [a] for k, a in cd.items()}}


def write_snapshot_vtk(run_dir, t: float, x, u, v=None, *, shape_kind: str, half=None, radius=None,
                       nbr=None, pds=None, decimals: int | None = None) -> list[tuple[float, str, Path]]:
    """The .vtu file(s) of one snapshot; returns ``[(t, part, path)]`` for the .pvd."""
    out = [(t, "bodies", rundir.write_vtu(run_dir, t, body_mesh(x, u, v, shape_kind=shape_kind, half=half,
                                                                   radius=radius, nbr=nbr,
                                                                   strains=pds is None),
                                          decimals=decimals, part="bodies"))]
    if pds is not None:
        out.append((t, "triangles", rundir.write_vtu(run_dir, t, triangle_mesh(pds, x, u), decimals=decimals,
                                                     part="triangles")))
    return out


def write_run_vtk(run_dir, snapshots, *, shape_kind: str, half=None, radius=None, nbr=None, pds=None,
                  decimals: int | None = None) -> list[Path]:
    """Every snapshot of a run ({t: {"x", "u", "v"}}) as .vtu, and ``snapshots.pvd``;
    returns the paths written."""
    datasets = []
    for t, s in sorted(snapshots.items()):
        datasets += write_snapshot_vtk(run_dir, t, s["x"], s["u"], s.get("v"), shape_kind=shape_kind, half=half,
                                       radius=radius, nbr=nbr, pds=pds, decimals=decimals)
    pvd = rundir.write_pvd(run_dir, datasets)
    return [p for _, _, p in datasets] + [pvd]
