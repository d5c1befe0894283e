"""Finite packings -> :class:`~tibrick.geometry.model.Model` (numpy; static topology).

* :func:`build_wall` / :func:`build_wall_size`: running bond or stack bond
  brick walls, with straight edges (half bricks close alternate courses) or
  jagged ones (full bricks only), and any edge held fixed.
* :func:`build_hex_circle`: hexagonally packed spheres inside a circle (ch. 3).

Contacts are found generically (and kept in :mod:`tibrick.diskcache` for the next run of
the same packing, :func:`find_contacts`): candidate pairs come from a cell list
(:func:`pairs_within`, O(N)) or, for large packings, scipy's k-d tree (O(N log N)), and :func:`tibrick.geometry.lattice.touching` decides each *class* of pair, a class being
the two shapes and the centre offset (rounded to 1e-9 of a body size): a regular
packing has a handful of classes however many bodies it has, so ``touching``
and :func:`tibrick.operators.contact.pair_matrix` run a handful of times.  Contacts whose
operators agree (for the springs and for the dashpots alike) share a *type*.
"""
from __future__ import annotations

import math
import sys
from typing import Iterable, Mapping

import numpy as np

from .. import diskcache
from ..errors import InputError
from ..operators import contact as _contact
from ..vocab import BRICK_PATTERNS as WALL_PATTERNS, EDGE_STYLES as EDGE_KINDS, EDGES as EDGE_NAMES
from .lattice import Contact, Shape, box, sphere, touching
from .model import Model, column_range, unique_rows


# ---------------------------------------------------------------------------- contacts
def _circumradius(s: Shape) -> float:
    if s.kind == "box":
        return math.hypot(s.half[0], s.half[1])
    return s.radius


def _dedupe_key(*mats: np.ndarray) -> bytes:
    parts = []
    for m in mats:
        scale = float(np.abs(m).max()) or 1.0
        parts.append(np.round(m / scale, 9) + 0.0)   # + 0.0: no negative zeros
        parts.append(np.array([float(f"{scale:.9e}")]))
    return b"".join(p.tobytes() for p in parts)


def find_contacts(x: np.ndarray, shapes: tuple[Shape, ...], shape_id: np.ndarray,
                  rtol: float = 1e-9):
    """All contacts of a packing.

    Args:
      x: (N, 2) centres; shapes, shape_id: body shapes.

    Returns:
      (a, b, ctype, type_contacts, ops_n, ops_t): contact endpoints (C,) with
      a < b, their type ids (C,), and per type its representative contact and
      in-plane operators for (kn, kt) = (1, 0) and (0, 1), each (T, 6, 6).

    Packings of :func:`tibrick.diskcache.sized` (20,000 to 1,000,000 bodies) keep the
    endpoints and types in :mod:`tibrick.diskcache` (a warm run of the ch. 4 wall,
    146,570 bricks, loads 4 MB in 0.02 s instead of a 0.4 s search and the 0.1 to 0.3 s
    import of scipy.spatial; larger entries would pass ~50 MB), keyed by the centres,
    the shapes, rtol and the source of the code that finds them; a hit recomputes each
    type's contact from the pair that made it, as the search does (the same bits).
    """
    x = np.asarray(x, dtype=float)
    shape_id = np.asarray(shape_id)
    n = len(x)
    k = None
    if diskcache.sized(n):
        from . import lattice, model as _model

        k = diskcache.key("contacts", float(rtol), repr(tuple(shapes)), x, shape_id.astype(np.int64),
                          *(diskcache.source_digest(m) for m in (sys.modules[__name__], lattice, _model, _contact)))
        hit = diskcache.get_arrays("contacts", k)
        if hit is not None:
            types = []
            for a, b in hit["rep"]:
                c = touching(shapes[int(shape_id[a])], np.zeros(2), shapes[int(shape_id[b])], x[b] - x[a], rtol=rtol)
                if c is None:                   # not what the search found: search again
                    types = None
                    break
                types.append(c)
            if types is not None:
                ops_n = np.array([_contact.pair_matrix(c, 1.0, 0.0, plane=True) for c in types]).reshape(-1, 6, 6)
                ops_t = np.array([_contact.pair_matrix(c, 0.0, 1.0, plane=True) for c in types]).reshape(-1, 6, 6)
                return (hit["a"].astype(np.int64), hit["b"].astype(np.int64), hit["ctype"].astype(np.int32),
                        tuple(types), ops_n, ops_t)
    out, rep = _search_contacts(x, shapes, shape_id, rtol)
    if k is not None:
        small = np.int32 if n < 2**31 else np.int64
        diskcache.put_arrays("contacts", k, {"a": out[0].astype(small), "b": out[1].astype(small),
                                             "ctype": out[2].astype(np.int32), "rep": rep})
    return out


#: below this many bodies candidate pairs come from :func:`pairs_within` (numpy, no
#: scipy.spatial: its import, 0.12 to 0.19 s on this project's machine, is most of a
#: small wall's build), from scipy's k-d tree at and above it
KDTREE_MIN = diskcache.BODIES_MIN


def pairs_within(x: np.ndarray, reach: float) -> np.ndarray:
    """(P, 2) int64: every pair (i, j), i < j, of the points x (N, 2) at most ``reach``
    apart (|x_j - x_i|^2 <= reach^2), in no particular order: what
    ``scipy.spatial.cKDTree(x).query_pairs(reach)`` finds.

    A cell list: the points binned into square cells of side ``reach`` (so that two
    points of cells that are not neighbours are farther apart than ``reach``), and each
    point paired with the later points of its own cell and with the points of its four
    "forward" neighbour cells (right, and the three above), so that each pair of cells
    is visited once.  O(N) time and memory for a packing of bounded density."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    if n < 2 or not reach >= 0:
        return np.zeros((0, 2), np.int64)
    side = float(reach) or 1.0                                         # reach 0: coincident points
    cell = np.floor((x - x.min(0)) / side).astype(np.int64) + 1        # >= 1: a free column left
    width = int(cell[:, 0].max()) + 2                                  # and one right
    key = cell[:, 1] * width + cell[:, 0]
    order = np.argsort(key, kind="stable")
    sorted_keys = key[order]
    r2 = float(reach) * float(reach)
    out = []
    for dk in (0, 1, width - 1, width, width + 1):
        start = np.searchsorted(sorted_keys, key + dk, "left")
        count = np.searchsorted(sorted_keys, key + dk, "right") - start
        total = int(count.sum())
        if total == 0:
            continue
        i = np.repeat(np.arange(n, dtype=np.int64), count)
        first = np.repeat(start - (np.cumsum(count) - count), count)   # each run's offset
        j = order[first + np.arange(total, dtype=np.int64)]
        keep = i < j if dk == 0 else np.ones(total, bool)
        i, j = i[keep], j[keep]
        d = x[j] - x[i]
        close = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] <= r2
        i, j = i[close], j[close]
        out.append(np.column_stack([np.minimum(i, j), np.maximum(i, j)]))
    return np.concatenate(out) if out else np.zeros((0, 2), np.int64)


def _search_contacts(x: np.ndarray, shapes: tuple[Shape, ...], shape_id: np.ndarray, rtol: float):
    """:func:`find_contacts` from candidate pairs (:func:`pairs_within` below
    :data:`KDTREE_MIN` bodies, else scipy's k-d tree), and (T, 2) the pair (a, b) whose
    offset made each type's representative contact."""
    n = len(x)
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int32), (),
             np.zeros((0, 6, 6)), np.zeros((0, 6, 6))), np.zeros((0, 2), np.int64)
    if n < 2:
        return empty
    scale = max(max(s.half[:2]) if s.kind == "box" else s.radius for s in shapes)
    reach = 2.0 * max(_circumradius(s) for s in shapes) * (1.0 + 1e-6)
    if n < KDTREE_MIN:
        pairs = pairs_within(x, reach)
    else:
        from scipy.spatial import cKDTree      # here: a warm run that hits the cache never imports it

        pairs = cKDTree(x).query_pairs(reach, output_type="ndarray")
    if len(pairs) == 0:
        return empty
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    pa, pb = pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64)
    d = x[pb] - x[pa]
    quantum = rtol * scale
    classes, first, inverse = unique_rows([shape_id[pa], shape_id[pb], np.rint(d / quantum).astype(np.int64)])

    type_of_class = np.full(len(classes), -1, dtype=np.int32)
    type_contacts: list[Contact] = []
    ops_n: list[np.ndarray] = []
    ops_t: list[np.ndarray] = []
    type_ids: dict[bytes, int] = {}
    rep: list[tuple[int, int]] = []
    for ci, fi in enumerate(first):
        sa, sb = shapes[int(classes[ci, 0])], shapes[int(classes[ci, 1])]
        c = touching(sa, np.zeros(2), sb, d[fi], rtol=rtol)
        if c is None:
            continue
        pn = _contact.pair_matrix(c, 1.0, 0.0, plane=True)
        pt = _contact.pair_matrix(c, 0.0, 1.0, plane=True)
        tkey = _dedupe_key(pn, pt)
        if tkey not in type_ids:
            type_ids[tkey] = len(type_contacts)
            type_contacts.append(c)
            rep.append((int(pa[fi]), int(pb[fi])))
            ops_n.append(pn)
            ops_t.append(pt)
        type_of_class[ci] = type_ids[tkey]
    ctype = type_of_class[inverse]
    keep = ctype >= 0
    if not type_contacts:
        return empty
    return (pa[keep], pb[keep], ctype[keep], tuple(type_contacts),
            np.array(ops_n), np.array(ops_t)), np.array(rep, np.int64).reshape(-1, 2)


def build_model(pattern: str, x_raw: np.ndarray, shapes: tuple[Shape, ...], shape_id: np.ndarray,
                density: float, k: float, h: float, fixed_mask: np.ndarray | None = None,
                edges: Mapping[str, np.ndarray] | None = None,
                damping: tuple[float, float] = (0.0, 0.0), meta: dict | None = None) -> Model:
    """The generic part of every builder: contacts, types, masses, origin."""
    x_raw = np.asarray(x_raw, dtype=float)
    shape_id = np.asarray(shape_id, dtype=np.int32)
    n = len(x_raw)
    if n == 0:
        raise InputError("the packing has no bodies")
    lo, hi = column_range(x_raw)
    origin = 0.5 * (lo + hi)
    x = x_raw - origin
    a, b, ctype, tcontacts, _, _ = find_contacts(x, shapes, shape_id)
    half = np.array([s.half if s.kind == "box" else (s.radius,) * 3 for s in shapes])[shape_id]
    mass_s = np.array([density * s.volume for s in shapes])
    inertia_s = np.array([density * s.volume * s.inertia_unit_mass()[2] for s in shapes])
    fixed = np.zeros(n, bool) if fixed_mask is None else np.asarray(fixed_mask, bool).copy()
    d, dbar = (0.0, 0.0) if damping is None else (float(damping[0]), float(damping[1]))
    if d < 0 or dbar < 0:
        raise InputError(f"dashpot constants must be >= 0, got (d, dbar) = ({d}, {dbar})")
    return Model(pattern=pattern, x=x, origin=origin, shapes=tuple(shapes), shape_id=shape_id,
                 half=half, mass=mass_s[shape_id], inertia=inertia_s[shape_id], fixed=fixed,
                 contact_a=a, contact_b=b, contact_type=ctype.astype(np.int32),
                 type_contacts=tcontacts, k=float(k), h=float(h),
                 density=float(density), dashpot=(d, dbar),
                 edges={kk: np.asarray(v, np.int64) for kk, v in (edges or {}).items()},
                 meta=dict(meta or {}))


# ---------------------------------------------------------------------------- walls
def _fixed_edges(fixed) -> tuple[str, ...]:
    """dict(bottom=True|"fixed"|"free"...) | iterable of names | None -> names."""
    if fixed is None:
        return ()
    if isinstance(fixed, str):
        fixed = (fixed,)
    if isinstance(fixed, Mapping):
        names = []
        for kk, v in fixed.items():
            if kk not in EDGE_NAMES:
                raise InputError(f"unknown edge {kk!r}; allowed: {', '.join(EDGE_NAMES)}")
            if v in (True, "fixed"):
                names.append(kk)
            elif v not in (False, None, "free"):
                raise InputError(f"edge {kk}: {v!r}; allowed: 'fixed', 'free', True, False")
        return tuple(names)
    names = tuple(fixed)
    for kk in names:
        if kk not in EDGE_NAMES:
            raise InputError(f"unknown edge {kk!r}; allowed: {', '.join(EDGE_NAMES)}")
    return names


def _check_positive(**vals):
    for kk, v in vals.items():
        if not (isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) and v > 0):
            raise InputError(f"{kk} must be a positive number, got {v!r}")


def build_wall(pattern: str = "running_bond", nx: int = 10, ny: int = 10,
               a: tuple[float, float, float] = (0.03, 0.015, 0.02), density: float = 1850.0,
               k: float = 5.12e11, h: float = 2.22e11, edges: str = "straight",
               fixed: Mapping[str, bool] | Iterable[str] | None = None,
               damping: tuple[float, float] = (0.0, 0.0)) -> Model:
    """A brick wall of ``ny`` courses of ``nx`` blocks.

    Args:
      pattern: "running_bond" (courses alternate, offset by a1) or "stack_bond".
      nx, ny: blocks per course, courses.  Course 0 is the bottom one, blocks
        are numbered course by course, left to right.
      a: block half-sizes (a1, a2, a3) (m): brick plus half of each joint.
      density: kg/m^3; k, h: normal and tangential springs per unit area (N/m^3).
      edges: running bond only. "straight": odd courses are closed at both
        ends by half blocks (a1/2 wide, their own mass, inertia and contacts),
        so each odd course has nx - 1 full blocks and 2 halves; "jagged": full
        blocks only, odd courses stick out by a1 on the right.
      fixed: the edges held (all DOFs zero): bottom/top = the first/last course,
        left/right = the first/last block of every course.
      damping: mortar dashpots (d, dbar) per unit area (N s/m^3), App. F.
    """
    if pattern not in WALL_PATTERNS:
        raise InputError(f"wall pattern {pattern!r}; allowed: {', '.join(WALL_PATTERNS)}")
    if edges not in EDGE_KINDS:
        raise InputError(f"edges {edges!r}; allowed: {', '.join(EDGE_KINDS)}")
    for kk, v in (("nx", nx), ("ny", ny)):
        if not isinstance(v, (int, np.integer)) or v < 1:
            raise InputError(f"{kk} must be an integer >= 1, got {v!r}")
    a1, a2, a3 = (float(v) for v in a)
    _check_positive(a1=a1, a2=a2, a3=a3, density=density, k=k, h=h)
    nx, ny = int(nx), int(ny)
    full, halfb = box(a1, a2, a3), box(0.5 * a1, a2, a3)
    straight = pattern == "running_bond" and edges == "straight"
    shapes = (full, halfb) if straight else (full,)

    xs, ys, sids, course = [], [], [], []
    first, last = [], []
    idx = 0
    for j in range(ny):
        y = (2 * j + 1) * a2
        odd = pattern == "running_bond" and j % 2 == 1
        if not odd:
            cx = (2 * np.arange(nx) + 1) * a1
            cs = np.zeros(nx, np.int32)
        elif straight:
            cx = np.concatenate([[0.5 * a1], 2 * a1 * (np.arange(nx - 1) + 1), [(2 * nx - 0.5) * a1]])
            cs = np.concatenate([[1], np.zeros(nx - 1, np.int32), [1]]).astype(np.int32)
        else:
            cx = 2 * a1 * (np.arange(nx) + 1)
            cs = np.zeros(nx, np.int32)
        xs.append(cx)
        ys.append(np.full(len(cx), y))
        sids.append(cs)
        course.append(np.full(len(cx), j))
        first.append(idx)
        idx += len(cx)
        last.append(idx - 1)
    x_raw = np.column_stack([np.concatenate(xs), np.concatenate(ys)])
    shape_id = np.concatenate(sids)
    course = np.concatenate(course)
    edge_sets = {
        "bottom": np.flatnonzero(course == 0),
        "top": np.flatnonzero(course == ny - 1),
        "left": np.array(first),
        "right": np.array(last),
    }
    fixed_mask = np.zeros(len(x_raw), bool)
    names = _fixed_edges(fixed)
    for e in names:
        fixed_mask[edge_sets[e]] = True
    meta = dict(nx=nx, ny=ny, a=(a1, a2, a3), edges=edges, fixed=names, course=course)
    return build_model(pattern, x_raw, shapes, shape_id, density, k, h, fixed_mask, edge_sets,
                       damping, meta)


def body_count(length: float, half: float) -> int:
    """Bodies of half-size ``half`` along about ``length`` m: the nearest count, at least 1."""
    _check_positive(length=length)
    return max(1, int(round(length / (2.0 * half))))


def wall_counts(width: float, height: float, a: tuple[float, float, float]) -> tuple[int, int]:
    """(nx, ny) for a wall of about ``width`` x ``height`` m (:func:`body_count`)."""
    return body_count(width, a[0]), body_count(height, a[1])


def build_wall_size(width: float, height: float, pattern: str = "running_bond",
                    a: tuple[float, float, float] = (0.03, 0.015, 0.02), **kwargs) -> Model:
    """:func:`build_wall` with the size in metres (the thesis ch. 4 wall: 20.3 x 13.0 m
    gives 338 x 433 blocks)."""
    nx, ny = wall_counts(width, height, a)
    return build_wall(pattern, nx, ny, a=a, **kwargs)


# ---------------------------------------------------------------------------- spheres
def build_hex_circle(radius_domain: float = 72.0, a: float = 0.1, density: float = 1800.0,
                     k: float = 7e5, h: float = 3e5,
                     damping: tuple[float, float] = (0.0, 0.0)) -> Model:
    """Hexagonally packed spheres of radius ``a`` whose centres lie within
    ``radius_domain - a`` of the origin (thesis ch. 3: 72 m, a = 0.1 m: 470k spheres).

    One sphere sits at the origin; rows are horizontal (lattice vectors
    (2a, 0) and (a, sqrt(3) a)).  k, h are point springs (N/m).
    ``edges["rim"]`` holds the spheres with fewer than six contacts.
    """
    _check_positive(radius_domain=radius_domain, a=a, density=density, k=k, h=h)
    rmax = radius_domain - a
    if rmax < 0:
        raise InputError(f"radius_domain {radius_domain} is smaller than the sphere radius {a}")
    dy = math.sqrt(3.0) * a
    jmax = int(math.floor(rmax / dy + 1e-9))
    rows = []
    for j in range(-jmax, jmax + 1):
        y = j * dy
        half_w = math.sqrt(max(rmax * rmax - y * y, 0.0))
        # x = a (2 i + j), |x| <= half_w
        lo = math.ceil((-half_w / a - j) / 2 - 1e-9)
        hi = math.floor((half_w / a - j) / 2 + 1e-9)
        i = np.arange(lo, hi + 1)
        rows.append(np.column_stack([a * (2 * i + j), np.full(len(i), y)]))
    x_raw = np.concatenate(rows)
    shapes = (sphere(a),)
    shape_id = np.zeros(len(x_raw), np.int32)
    model = build_model("hex_spheres", x_raw, shapes, shape_id, density, k, h, None, None, damping,
                        dict(radius_domain=float(radius_domain), a=float(a)))
    model.edges["rim"] = np.flatnonzero(model.contact_counts() < 6)     # fewer than a hex site's 6
    return model
