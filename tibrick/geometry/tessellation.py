"""PDS's conjugate tessellations of a packing (thesis Ch. 5, Fig. 5.1), as data.

* Phi^alpha: each block (brick plus half joints; for spheres the hexagonal
  Voronoi cell of the packing), :func:`block_polygon`.
* Psi^beta: each triangle joining the centroids of three *mutually touching*
  blocks, found from the contact graph (:func:`triangles`), so that any
  packing with 3-cliques in its contact graph gets them: running bond (an
  interior brick is a corner of 6 triangles) and hexagonal sphere packings.
  Stack bond has none: four blocks meet at each corner and diagonal blocks do
  not touch, so PDS refuses it (:func:`require_triangles`).

A triangle is stored counter-clockwise, its corners' positions taken along the
contacts (x_b = x_a + offset), so a periodic box gets its wrapped triangles
right.  What lies outside every triangle -- the outer half of each edge block
-- carries no PDS strain energy: see docs/pds.md.

Nothing here knows PDS's energy; :mod:`tibrick.operators.pds` builds the
gradient operators and the stiffness from these triangles.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from ..errors import InputError
from .lattice import Shape, UnitCell
from .model import Model, pair_slots


@dataclass(frozen=True, eq=False)
class Triangles:
    """The Psi tessellation of a model (T triangles).

    corners: (T, 3) int body indices, counter-clockwise.
    rel: (T, 3, 2) corner positions relative to corner 0 (m), taken along the
      contacts (rel[:, 0] = 0).
    """

    corners: np.ndarray
    rel: np.ndarray

    @property
    def n(self) -> int:
        return int(self.corners.shape[0])

    def area(self) -> np.ndarray:
        """(T,) Psi^beta (m^2), positive."""
        return triangle_area(self.rel)

    def incidence(self, n_bodies: int) -> tuple[np.ndarray, np.ndarray]:
        """(N, S) triangle ids and (N, S) corner index (0..2) of each body's
        triangles (-1 padded; S the largest count), ordered by triangle id."""
        body = self.corners.reshape(-1)
        tri = np.repeat(np.arange(self.n), 3)
        k = np.tile(np.arange(3), self.n)
        order = np.lexsort((tri, body))
        body, tri, k = body[order], tri[order], k[order]
        count = np.bincount(body, minlength=n_bodies)
        width = max(int(count.max()) if len(body) else 0, 1)
        start = np.concatenate([[0], np.cumsum(count)[:-1]])
        slot = np.arange(len(body)) - start[body]
        t_tab = np.full((n_bodies, width), -1, np.int32)
        k_tab = np.full((n_bodies, width), -1, np.int32)
        t_tab[body, slot] = tri
        k_tab[body, slot] = k
        return t_tab, k_tab


def triangle_area(rel: np.ndarray) -> np.ndarray:
    """(T,) signed area of triangles (T, 3, 2) (positive counter-clockwise)."""
    e1 = rel[:, 1] - rel[:, 0]
    e2 = rel[:, 2] - rel[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def triangles(model: Model) -> Triangles:
    """The triangles of three mutually touching bodies (each once, counter-clockwise,
    starting at its lowest body index).  Vectorised over bodies: for each pair of
    neighbour slots (s, r) of body i, the candidate (i, j, k) is kept when j, k > i,
    the turn d_ij x d_ik is positive and j touches k along d_ik - d_ij."""
    n = model.n_bodies
    off = np.array([c.offset[:2] for c in model.type_contacts]).reshape(-1, 2)[model.contact_type]
    body, slot, order, width = pair_slots(n, model.contact_a, model.contact_b)
    nb = np.full((n, width), -1, np.int64)
    dv = np.zeros((n, width, 2))
    nb[body, slot] = np.concatenate([model.contact_b, model.contact_a])[order]
    dv[body, slot] = np.concatenate([off, -off])[order]
    tol = 1e-6 * model.scale
    ids = np.arange(n)
    out_c, out_r = [], []
    for s in range(width):
        for r in range(width):
            j, k = nb[:, s], nb[:, r]
            d1, d2 = dv[:, s], dv[:, r]
            ok = (j > ids) & (k > ids) & (j != k)
            ok &= d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] > tol * tol
            cand = np.flatnonzero(ok)
            if len(cand) == 0:
                continue
            jj, kk, want = j[cand], k[cand], (d2 - d1)[cand]
            hit = np.zeros(len(cand), bool)
            for s2 in range(width):
                hit |= (nb[jj, s2] == kk) & (np.abs(dv[jj, s2] - want).max(axis=1) < tol)
            cand = cand[hit]
            out_c.append(np.column_stack([cand, j[cand], k[cand]]))
            out_r.append(np.stack([np.zeros((len(cand), 2)), d1[cand], d2[cand]], axis=1))
    if not out_c:
        return Triangles(corners=np.zeros((0, 3), np.int64), rel=np.zeros((0, 3, 2)))
    corners = np.concatenate(out_c)
    rel = np.concatenate(out_r)
    order = np.lexsort((corners[:, 2], corners[:, 1], corners[:, 0]))
    return Triangles(corners=corners[order], rel=rel[order])


def require_triangles(model: Model, where: str = "method = \"pds\"") -> Triangles:
    """:func:`triangles`, refusing (InputError) a packing that has none or that leaves
    a free body outside every triangle (stack bond: four blocks meet at a corner)."""
    tri = triangles(model)
    covered = np.zeros(model.n_bodies, bool)
    covered[tri.corners.reshape(-1)] = True
    if tri.n == 0 or not covered[~model.fixed].all():
        lost = int((~covered & ~model.fixed).sum())
        why = ("stack bond: four blocks meet at each corner and diagonal blocks do not touch; PDS needs "
               "running_bond or hex_spheres" if model.pattern == "stack_bond" else
               "a single course or row, a lone body or too small a domain has none: PDS needs bodies "
               "touching across courses (rows), e.g. wall.ny >= 2 or a larger wall.radius")
        raise InputError(f"{where}: the {model.pattern} packing has {lost} free bodies that are a corner of "
                         f"no triangle of three mutually touching blocks ({why})")
    return tri


def cell_triangles(cell: UnitCell) -> np.ndarray:
    """(6, 3, 2) the triangles of a one-body lattice that have the body at the origin
    as a corner, counter-clockwise, corner 0 at the origin: (0, d1, d2) for
    neighbour offsets d1, d2 with d2 - d1 a neighbour offset too.  Each lattice
    triangle has three corners, so the cell holds 6 / 3 = 2 triangles."""
    offs = cell.offsets()
    nbr = np.concatenate([offs, -offs])
    scale = float(np.abs(nbr).max())
    out = []
    for d1 in nbr:
        for d2 in nbr:
            if d1[0] * d2[1] - d1[1] * d2[0] <= 1e-12 * scale * scale:
                continue
            if np.min(np.abs(nbr - (d2 - d1)).max(axis=1)) < 1e-9 * scale:
                out.append((np.zeros(2), d1, d2))
    return np.array(out, float).reshape(-1, 3, 2)


# ---------------------------------------------------------------------------- blocks Phi
def block_polygon(shape: Shape) -> np.ndarray:
    """(V, 2) the block Phi of a body about its centre, counter-clockwise: the box's
    rectangle (brick plus half joints), or for a sphere the hexagonal Voronoi cell
    of the hexagonal packing (inradius r, flat sides facing the six neighbours)."""
    if shape.kind == "box":
        a1, a2 = shape.half[0], shape.half[1]
        return np.array([[-a1, -a2], [a1, -a2], [a1, a2], [-a1, a2]], float)
    r = 2.0 * shape.radius / math.sqrt(3.0)
    ang = np.radians(30.0 + 60.0 * np.arange(6))
    return np.column_stack([r * np.cos(ang), r * np.sin(ang)])


def clip_polygon(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """(V', 2) the intersection of a polygon with a convex counter-clockwise polygon
    (Sutherland-Hodgman); empty (0, 2) if they do not overlap."""
    out = np.asarray(subject, float)
    n = len(clip)
    for e in range(n):
        p, q = clip[e], clip[(e + 1) % n]
        ed = q - p
        if len(out) == 0:
            break
        side = ed[0] * (out[:, 1] - p[1]) - ed[1] * (out[:, 0] - p[0])     # >= 0 inside
        new = []
        m = len(out)
        for k in range(m):
            cur, nxt = out[k], out[(k + 1) % m]
            sc, sn = side[k], side[(k + 1) % m]
            if sc >= 0:
                new.append(cur)
            if (sc >= 0) != (sn >= 0):
                s = sc / (sc - sn)
                new.append(cur + s * (nxt - cur))
        out = np.array(new, float).reshape(-1, 2)
    return out


def polygon_area(poly: np.ndarray) -> float:
    """Signed area of a polygon (V, 2) (shoelace)."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def overlap_fractions(rel: np.ndarray, shapes) -> np.ndarray:
    """(3,) |Psi ∩ Phi^alpha| / |Psi| for one triangle rel (3, 2) whose corners are the
    centres of blocks of the given shapes (3 :class:`Shape`)."""
    tri = np.asarray(rel, float)
    area = polygon_area(tri)
    return np.array([polygon_area(clip_polygon(tri, block_polygon(s) + tri[k])) / area
                     for k, s in enumerate(shapes)])


def edge_cuts(rel: np.ndarray, shapes) -> np.ndarray:
    """(3,) where each edge k -> k+1 of a triangle leaves block k, as a fraction of the
    edge (0.5: the edge midpoint).  The edge is clipped by block k's polygon."""
    tri = np.asarray(rel, float)
    out = np.empty(3)
    for k in range(3):
        p, q = tri[k], tri[(k + 1) % 3]
        poly = block_polygon(shapes[k]) + p
        t_hi = 1.0
        m = len(poly)
        for e in range(m):                       # Cyrus-Beck: largest t with p + t (q - p) inside
            a, b = poly[e], poly[(e + 1) % m]
            ed = b - a
            num = ed[0] * (p[1] - a[1]) - ed[1] * (p[0] - a[0])
            den = ed[0] * (q[1] - p[1]) - ed[1] * (q[0] - p[0])
            if den < 0:
                t_hi = min(t_hi, -num / den)
        out[k] = t_hi
    return out
