"""Per-body fields from a snapshot: displacements, rotation and strains.

Everything here works from body centres ``x`` (N, 2) and generalised
displacements ``u`` (N, 3) = (u1, u2, theta3) alone, i.e. from a
``snapshots/t_<seconds>.npz`` file, without the :class:`~tibrick.geometry.model.Model`.

Neighbours
----------
:func:`neighbour_table` finds the touching bodies from the centres (a k-d
tree plus the touching rule of the shape):

* boxes (``shape_kind="box"``): faces coincide over a segment of positive
  length, with per-body half sizes; the half blocks that close alternate
  courses of a straight-edged running bond are recognised from the centres
  (:func:`box_half_sizes`);
* spheres: centre distance = 2 r.

The table is (N, S) int with -1 for an empty slot, S = max(6, largest degree),
the same layout as ``Model.nbr``; a table from the model can be passed instead.

Strains
-------
:func:`strain_fields` fits, per body i, the in-plane displacement gradient
``G[a, b] = d u_a / d x_b`` by least squares to its neighbour differences,

    u_j - u_i  ~  G (x_j - x_i)   for the neighbours j of i,

i.e. ``G = (sum du dx^T) (sum dx dx^T)^-1`` (exact for an affine field), and
returns, with the small-strain tensor eps = (G + G^T) / 2 (a rigid rotation of
the body centres gives eps = 0; theta3 is not used):

* ``hydrostatic`` = (eps11 + eps22) / 2, the mean in-plane normal strain
  (extension positive, the engineering sign convention);
* ``max_shear`` = sqrt(((eps11 - eps22) / 2)^2 + eps12^2), the radius of Mohr's
  circle of strain = (eps1 - eps2) / 2, i.e. the largest *tensor* shear strain;
  the largest *engineering* shear strain gamma_max = 2 * max_shear.

Bodies whose neighbour offsets do not span the plane (fewer than two
non-parallel neighbours) get NaN.

Per-triangle strains (PDS-FEM)
------------------------------
A PDS-FEM run (``scene.method = "pds"``, :mod:`tibrick.operators.pds`) has its
own displacement gradient, constant on each triangle Psi^beta of three touching
blocks (thesis Eq. 5.8): ``G^beta[j, k] = d u_j / d x_k = sum_a A_k^{beta a} u_j^a``,
the first four entries of ``PDS.strains(u)``.  :func:`triangle_strains` turns it into
the same ``hydrostatic`` and ``max_shear`` as above (:func:`strain_measures`, one
formula for both methods), one value per triangle (T,): the fields of thesis
Figs 5.3 and 5.4.
"""
from __future__ import annotations

import numpy as np

from ..vocab import DOFS, FIELDS as FIELD_NAMES, SIGNED_FIELDS, STRAIN_FIELDS


def kdtree():
    """scipy.spatial's cKDTree, imported where it is used (here and in
    :mod:`tibrick.plot.maps`): importing either module (the drawing workers' warm-up
    before a run without field maps) stays without scipy.spatial and scipy.sparse
    (0.45 s of import)."""
    from scipy.spatial import cKDTree

    return cKDTree


MIN_SLOTS = 6


# ---------------------------------------------------------------------------- geometry
def infer_spacing(x: np.ndarray) -> tuple[float, float]:
    """(sx, sy): the typical centre spacing along a row and between rows of a
    packing whose rows are horizontal (brick courses, hex sphere rows).

    For a brick wall (sx, sy) = (2 a1, 2 a2); for hexagonal spheres (2 r, sqrt(3) r).
    """
    x = np.asarray(x, float)
    if len(x) < 2:
        raise ValueError("need at least two bodies to infer a spacing")
    d, _ = kdtree()(x).query(x, k=2)
    dmin = float(np.median(d[:, 1]))
    tol = 1e-3 * dmin
    rows = np.round(x[:, 1] / tol).astype(np.int64)
    order = np.lexsort((x[:, 0], rows))
    xs, rs = x[order, 0], rows[order]
    same = rs[1:] == rs[:-1]
    dx = np.diff(xs)[same]
    sx = float(np.median(dx)) if len(dx) else dmin
    ur = np.unique(x[:, 1][np.unique(rows, return_index=True)[1]])
    dy = np.diff(np.sort(ur))
    dy = dy[dy > tol]
    sy = float(np.median(dy)) if len(dy) else sx
    return sx, sy


def box_half_sizes(x: np.ndarray, half=None) -> np.ndarray:
    """Per-body in-plane half sizes (N, 2) of a tessellating box wall.

    Args:
      x: (N, 2) centres.
      half: the full block's (a1, a2[, a3]), or an (N, 2|3) per-body array
        (returned as is, first two columns), or None to infer (a1, a2) from the
        spacing.

    A block at either end of a course whose centre gap g to its in-course
    neighbour is less than 2 a1 is taken as a shortened block (the half bricks
    of a straight-edged running bond): its half width is g - a1.
    """
    x = np.asarray(x, float)
    n = len(x)
    if half is not None:
        h = np.asarray(half, float)
        if h.ndim == 2:
            if h.shape[0] != n:
                raise ValueError(f"half has {h.shape[0]} rows for {n} bodies")
            return h[:, :2].copy()
        a1, a2 = float(h[0]), float(h[1])
    else:
        sx, sy = infer_spacing(x)
        a1, a2 = 0.5 * sx, 0.5 * sy
    out = np.empty((n, 2))
    out[:, 0], out[:, 1] = a1, a2
    if n < 2:
        return out
    rows = np.round(x[:, 1] / (1e-3 * a2)).astype(np.int64)
    order = np.lexsort((x[:, 0], rows))
    rs = rows[order]
    xs = x[order, 0]
    start = np.r_[True, rs[1:] != rs[:-1]]
    end = np.r_[rs[1:] != rs[:-1], True]
    tol = 1e-6 * a1
    # first block of a course: gap to the next one
    first = np.flatnonzero(start & ~end)
    g = xs[first + 1] - xs[first]
    short = (g < 2 * a1 - tol) & (g > a1 + tol)
    out[order[first[short]], 0] = g[short] - a1
    last = np.flatnonzero(end & ~start)
    g = xs[last] - xs[last - 1]
    short = (g < 2 * a1 - tol) & (g > a1 + tol)
    out[order[last[short]], 0] = g[short] - a1
    return out


def infer_radius(x: np.ndarray) -> float:
    """Sphere radius from the centres: half the median nearest-neighbour distance."""
    d, _ = kdtree()(np.asarray(x, float)).query(x, k=2)
    return 0.5 * float(np.median(d[:, 1]))


def neighbour_pairs(x: np.ndarray, shape_kind: str, half=None, radius=None,
                    rtol: float = 1e-3) -> np.ndarray:
    """Touching pairs (P, 2), i < j, found from the centres alone.

    Args:
      x: (N, 2) centres.
      shape_kind: "box" (brick walls) or "sphere" (hexagonal packings).
      half: boxes: full block half sizes (a1, a2[, a3]) or per-body (N, 2|3);
        None infers them (see :func:`box_half_sizes`).
      radius: spheres; None infers it.
      rtol: tolerance relative to the body size (snapshots may be f32).
    """
    x = np.asarray(x, float)
    n = len(x)
    if n < 2:
        return np.zeros((0, 2), np.int64)
    if shape_kind == "sphere":
        r = infer_radius(x) if radius is None else float(radius)
        pairs = kdtree()(x).query_pairs(2 * r * (1 + rtol), output_type="ndarray")
        return _sorted_pairs(pairs)
    if shape_kind != "box":
        raise ValueError(f"shape_kind {shape_kind!r}; allowed: box, sphere")
    hb = box_half_sizes(x, half)
    scale = hb.max(axis=0)
    # candidates: |dx| <= 2 a1, |dy| <= 2 a2 (a box touches nothing farther)
    pairs = kdtree()(x / scale).query_pairs(2.0 * (1 + rtol), p=np.inf, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 2), np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    d = np.abs(x[j] - x[i])
    s = hb[i] + hb[j]
    tol = rtol * scale.min()
    gap = d - s                      # 0 on a touching face, < 0 across the overlap direction
    touch_x = (np.abs(gap[:, 0]) <= tol) & (gap[:, 1] < -tol)
    touch_y = (np.abs(gap[:, 1]) <= tol) & (gap[:, 0] < -tol)
    return _sorted_pairs(pairs[touch_x | touch_y])


def _sorted_pairs(pairs: np.ndarray) -> np.ndarray:
    pairs = np.sort(np.asarray(pairs, np.int64).reshape(-1, 2), axis=1)
    if len(pairs):
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    return pairs


def pairs_to_table(pairs: np.ndarray, n: int, min_slots: int = MIN_SLOTS) -> np.ndarray:
    """(N, S) neighbour table (-1 = empty) from pairs (P, 2); S = max(min_slots, degree)."""
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    body = np.concatenate([pairs[:, 0], pairs[:, 1]])
    other = np.concatenate([pairs[:, 1], pairs[:, 0]])
    order = np.lexsort((other, body))
    body, other = body[order], other[order]
    deg = np.bincount(body, minlength=n)
    width = max(min_slots, int(deg.max()) if len(deg) else 0)
    startpos = np.cumsum(deg) - deg
    slot = np.arange(len(body)) - startpos[body]
    table = np.full((n, width), -1, np.int64)
    table[body, slot] = other
    return table


def neighbour_table(x: np.ndarray, shape_kind: str, half=None, radius=None,
                    rtol: float = 1e-3) -> np.ndarray:
    """(N, S) table of touching neighbours, -1 padded (see :func:`neighbour_pairs`)."""
    return pairs_to_table(neighbour_pairs(x, shape_kind, half, radius, rtol), len(x))


def as_table(nbr, n: int) -> np.ndarray:
    """Accept a (N, S) table (``Model.nbr``) or (P, 2) pairs; return a table."""
    nbr = np.asarray(nbr)
    if nbr.ndim == 2 and nbr.shape[0] == n and nbr.shape[1] != 2:
        return nbr.astype(np.int64)
    if nbr.ndim == 2 and nbr.shape[1] == 2 and nbr.shape[0] != n:
        return pairs_to_table(nbr, n)
    if nbr.ndim == 2 and nbr.shape == (n, 2):
        # ambiguous: a 2-slot table has -1 entries or rows i with nbr != i pattern;
        # pairs have i < j in every row
        if (nbr < 0).any() or not (nbr[:, 0] < nbr[:, 1]).all():
            return nbr.astype(np.int64)
        return pairs_to_table(nbr, n)
    raise ValueError(f"neighbours must be an (N, S) table or (P, 2) pairs, got shape {nbr.shape}")


# ---------------------------------------------------------------------------- strains
def displacement_gradient(x: np.ndarray, u: np.ndarray, nbr) -> np.ndarray:
    """Least-squares G (N, 2, 2), G[i, a, b] = d u_a / d x_b at body i; NaN where the
    neighbour offsets do not span the plane."""
    x = np.asarray(x, float)
    u = np.asarray(u, float)
    n = len(x)
    tab = as_table(nbr, n)
    valid = tab >= 0
    safe = np.where(valid, tab, 0)
    w = valid.astype(float)[:, :, None]
    dx = (x[safe] - x[:, None, :]) * w                        # (N, S, 2)
    du = (u[safe, :2] - u[:, None, :2]) * w                   # (N, S, 2)
    a11 = np.einsum("ns,ns->n", dx[..., 0], dx[..., 0])
    a12 = np.einsum("ns,ns->n", dx[..., 0], dx[..., 1])
    a22 = np.einsum("ns,ns->n", dx[..., 1], dx[..., 1])
    b = np.einsum("nsa,nsb->nab", du, dx)                    # sum du dx^T
    det = a11 * a22 - a12 * a12
    tr = a11 + a22
    ok = det > 1e-10 * tr * tr
    inv_det = np.where(ok, 1.0 / np.where(ok, det, 1.0), np.nan)
    ainv = np.empty((n, 2, 2))
    ainv[:, 0, 0] = a22 * inv_det
    ainv[:, 1, 1] = a11 * inv_det
    ainv[:, 0, 1] = ainv[:, 1, 0] = -a12 * inv_det
    return np.einsum("nab,nbc->nac", b, ainv)


def strain_measures(g: np.ndarray) -> dict[str, np.ndarray]:
    """``{"hydrostatic": (M,), "max_shear": (M,)}`` of displacement gradients g (M, 2, 2),
    ``g[m, a, b] = d u_a / d x_b``, through eps = (g + g^T) / 2:

        hydrostatic = (eps11 + eps22) / 2,
        max_shear   = sqrt(((eps11 - eps22) / 2)^2 + eps12^2)   (Mohr's radius).

    The one definition of both fields, per body (RBSM, :func:`strain_fields`) and per
    triangle (PDS, :func:`triangle_strains`)."""
    g = np.asarray(g, float)
    e11, e22 = g[:, 0, 0], g[:, 1, 1]
    e12 = 0.5 * (g[:, 0, 1] + g[:, 1, 0])
    return {"hydrostatic": 0.5 * (e11 + e22),
            "max_shear": np.sqrt((0.5 * (e11 - e22)) ** 2 + e12 ** 2)}


def strain_fields(x: np.ndarray, u: np.ndarray, nbr) -> dict[str, np.ndarray]:
    """``{"hydrostatic": (N,), "max_shear": (N,)}`` from neighbour differences
    (conventions in the module docstring)."""
    return strain_measures(displacement_gradient(x, u, nbr))


def triangle_gradient(pds, u: np.ndarray) -> np.ndarray:
    """PDS-FEM's displacement gradient per triangle, (T, 2, 2), ``G[t, j, k] = d u_j / d x_k``.

    ``pds``: a :class:`tibrick.operators.pds.PDS` (T triangles over N bodies);
    ``u``: (N, 3) (u1, u2, theta3).  From ``z = pds.strains(u)`` (T, 7) =
    (G11, G12, G21, G22, th_bar, g1, g2): ``G = z[:, :4].reshape(T, 2, 2)``, i.e.
    ``G^beta_jk = sum_a A_k^{beta a} u_j^a`` over the triangle's corners a (Eq. 5.8)."""
    u = np.asarray(u, float)
    if u.ndim != 2 or u.shape != (pds.n_bodies, 3):
        raise ValueError(f"u has shape {u.shape}; the PDS has {pds.n_bodies} bodies: expected "
                         f"({pds.n_bodies}, 3)")
    z = pds.strains(u)
    return z[:, :4].reshape(-1, 2, 2)


def triangle_strains(pds, u: np.ndarray) -> dict[str, np.ndarray]:
    """``{"hydrostatic": (T,), "max_shear": (T,)}`` per triangle of a PDS-FEM run:
    :func:`strain_measures` of :func:`triangle_gradient` (the definitions of the RBSM
    maps, exact for a uniform strain: G is exact for every linear field)."""
    return strain_measures(triangle_gradient(pds, u))


def triangle_vertices(pds, x: np.ndarray) -> np.ndarray:
    """(T, 3, 2) corner positions of the triangles (m): ``x[corners[:, 0]] + rel``, so that
    a triangle of a periodic box that wraps keeps its shape (it sticks out of the box by
    up to one block) instead of spanning the box."""
    x = np.asarray(x, float)
    if len(x) != pds.n_bodies:
        raise ValueError(f"x has {len(x)} bodies; the PDS has {pds.n_bodies}")
    return x[np.asarray(pds.corners)[:, 0]][:, None, :] + np.asarray(pds.rel, float)


def field(name: str, x: np.ndarray, u: np.ndarray, nbr=None, *, shape_kind: str | None = None,
          half=None, radius=None) -> np.ndarray:
    """One named field (N,): "umag" = |(u1, u2)|, "u1", "u2", "theta3",
    "hydrostatic", "max_shear".

    The strain fields need neighbours: ``nbr`` (table or pairs), or
    ``shape_kind`` (+ ``half`` / ``radius``) to find them from the centres.
    """
    u = np.asarray(u, float)
    if name == "umag":
        return np.hypot(u[:, 0], u[:, 1])
    if name in DOFS:
        return u[:, DOFS.index(name)].copy()
    if name in STRAIN_FIELDS:
        if nbr is None:
            if shape_kind is None:
                raise ValueError(f"field {name!r} needs nbr or shape_kind to find neighbours")
            nbr = neighbour_table(x, shape_kind, half, radius)
        return strain_fields(x, u, nbr)[name]
    raise ValueError(f"unknown field {name!r}; allowed: {', '.join(FIELD_NAMES)}")


def fields(names, x, u, nbr=None, *, shape_kind=None, half=None, radius=None) -> dict:
    """Several fields at once; neighbours and strains are computed once."""
    names = list(names)
    out = {}
    if any(nm in STRAIN_FIELDS for nm in names):
        if nbr is None:
            if shape_kind is None:
                raise ValueError("strain fields need nbr or shape_kind to find neighbours")
            nbr = neighbour_table(x, shape_kind, half, radius)
        st = strain_fields(x, u, nbr)
    for nm in names:
        out[nm] = st[nm] if nm in STRAIN_FIELDS else field(nm, x, u)
    return out


def is_signed(name: str) -> bool:
    """Whether a named field takes both signs (drawn on a symmetric colour scale)."""
    return name in SIGNED_FIELDS


# ---------------------------------------------------------------------------- bodies and source
def shape_params(lm=None, shape_kind: str | None = None, half=None, radius=None):
    """``(shape_kind, half, radius)`` of the bodies: as given, or from a
    :class:`~tibrick.theory.continuum.LatticeModel` ``lm`` when ``shape_kind`` is None."""
    if shape_kind is None:
        if lm is None:
            raise ValueError("give lm or shape_kind (box | sphere)")
        shp = lm.cell.shape
        shape_kind = shp.kind
        if shape_kind == "box" and half is None:
            half = shp.half[:2]
        if shape_kind == "sphere" and radius is None:
            radius = shp.radius
    return shape_kind, half, radius


def source_point(x, source_xy="center") -> np.ndarray:
    """The excited body's centre: ``source_xy`` ("center" or (x, y), relative to the
    centre of the bounding box of all body centres, the scene convention) snapped
    to the nearest body centre."""
    x = np.asarray(x, float)
    c = 0.5 * (x.min(0) + x.max(0))
    p = c if (isinstance(source_xy, str) and source_xy == "center") else c + np.asarray(source_xy, float)
    i = int(np.argmin(((x - p) ** 2).sum(1)))
    return x[i].copy()
