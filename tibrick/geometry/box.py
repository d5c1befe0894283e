"""Lattice patches in a rectangular box, optionally periodic (a supercell of the lattice).

:func:`build_box` places ``nx`` bodies per row and ``ny`` rows of a pattern's
unit cell (:func:`tibrick.geometry.lattice.unit_cell`) in a rectangle, and joins each
body to its lattice neighbours with the cell's own contact operators; along a
periodic axis the neighbours wrap around.  With both axes periodic the model is
a torus whose normal modes are exactly the Bloch waves of the lattice at

    xi = (2 pi m / W, 2 pi n / H),   W = nx |L1|,  H = ny L2_y

(:func:`allowed_wavevectors`), so a simulation of it can be compared with CFIS
wave vector by wave vector (:mod:`tibrick.analysis.bloch`).

Running bond and hex rows alternate, so a periodic ``y`` needs an even ``ny``.
A non-periodic axis ends in free, jagged edges (no half bodies).
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from .lattice import Shape, unit_cell
from .model import Model, column_range


def _sites(cell, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) raw positions and the row shift function of rows j (lattice coordinates)."""
    l1, l2 = cell.lattice
    if abs(l1[1]) > 0 or l1[0] <= 0:
        raise ValueError("the first lattice vector must point along +x")
    shift = lambda j: np.mod(j * l2[0], l1[0])  # noqa: E731 - x offset of row j within a period
    j = np.repeat(np.arange(ny), nx)
    i = np.tile(np.arange(nx), ny)
    x = np.column_stack([i * l1[0] + shift(j), j * l2[1]])
    return x, shift


def build_box(pattern: str, nx: int, ny: int, shape: Shape, density: float, k: float, h: float,
              periodic=("x", "y"), damping: tuple[float, float] = (0.0, 0.0)) -> Model:
    """A rectangular patch of ``ny`` rows of ``nx`` bodies; ``periodic`` axes wrap."""
    periodic = tuple(periodic)
    for ax in periodic:
        if ax not in ("x", "y"):
            raise InputError(f"periodic axis {ax!r}; allowed: x, y")
    for name, v, lo in (("nx", nx, 3), ("ny", ny, 3)):
        if not isinstance(v, (int, np.integer)) or v < (lo if name[1] in "".join(periodic) else 1):
            raise InputError(f"{name} = {v!r}: must be an integer >= {lo} on a periodic axis, >= 1 otherwise")
    cell = unit_cell(pattern, shape)
    l1, l2 = cell.lattice
    if "y" in periodic and abs(math.remainder(ny * l2[0], l1[0])) > 1e-9 * l1[0]:
        raise InputError(f"ny = {ny}: a periodic y needs an even number of rows for {pattern} "
                         "(alternate rows are offset)")
    x_raw, shift = _sites(cell, nx, ny)
    n = nx * ny
    W, H = nx * l1[0], ny * l2[1]
    a_list, b_list, t_list = [], [], []
    for g, c in enumerate(cell.contacts):
        d = c.offset[:2]
        dj = int(round(d[1] / l2[1])) if l2[1] else 0
        j = np.arange(n) // nx
        jj = j + dj
        ok = np.ones(n, bool)
        if "y" in periodic:
            jj = np.mod(jj, ny)
        else:
            ok &= (jj >= 0) & (jj < ny)
        tx = x_raw[:, 0] + d[0] - shift(np.clip(jj, 0, ny - 1))
        ii = np.rint(tx / l1[0]).astype(np.int64)
        if "x" in periodic:
            ii = np.mod(ii, nx)
        else:
            ok &= (ii >= 0) & (ii < nx)
        src = np.flatnonzero(ok)
        a_list.append(src)
        b_list.append((ii + nx * jj)[ok])
        t_list.append(np.full(len(src), g, np.int32))
    a = np.concatenate(a_list)
    b = np.concatenate(b_list)
    ctype = np.concatenate(t_list)
    lo, hi = column_range(x_raw)
    origin = 0.5 * (lo + hi)
    half = np.tile(np.array(shape.half if shape.kind == "box" else (shape.radius,) * 3), (n, 1))
    mass = density * shape.volume
    inertia = mass * shape.inertia_unit_mass()[2]
    rows = np.arange(n) // nx
    edges = {}
    if "y" not in periodic:
        edges.update(bottom=np.flatnonzero(rows == 0), top=np.flatnonzero(rows == ny - 1))
    if "x" not in periodic:
        edges.update(left=np.arange(ny) * nx, right=np.arange(ny) * nx + nx - 1)
    d_, dbar = (float(damping[0]), float(damping[1]))
    return Model(pattern=pattern, x=x_raw - origin, origin=origin, shapes=(shape,),
                 shape_id=np.zeros(n, np.int32), half=half, mass=np.full(n, mass),
                 inertia=np.full(n, inertia), fixed=np.zeros(n, bool), contact_a=a, contact_b=b,
                 contact_type=ctype, type_contacts=tuple(cell.contacts), k=float(k), h=float(h),
                 density=float(density),
                 dashpot=(d_, dbar), edges=edges,
                 meta=dict(nx=nx, ny=ny, periodic=periodic, period=(W, H), box=True))


def allowed_wavevectors(model: Model) -> np.ndarray:
    """(M, 2) the Bloch wave vectors of a doubly periodic box, (m, n) in the half plane
    (xi and -xi carry the same mode of a real field), excluding xi = 0."""
    if set(model.meta.get("periodic", ())) != {"x", "y"}:
        raise ValueError("allowed_wavevectors needs a box periodic in x and y")
    nx, ny = model.meta["nx"], model.meta["ny"]
    W, H = model.meta["period"]
    out = []
    for m in range(-(nx // 2), nx // 2 + 1):
        for n_ in range(0, ny // 2 + 1):
            if n_ == 0 and m <= 0:
                continue
            out.append((2 * math.pi * m / W, 2 * math.pi * n_ / H))
    return np.array(out)

