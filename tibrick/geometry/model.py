"""The finite packing as data (numpy side, static topology): :class:`Model`.

A model is the description of a packing, built once (:mod:`tibrick.geometry.builder`)
and never changed: bodies (positions, shapes, masses, fixed flags, edge sets),
their contacts, and the mortar's constants.  It carries nothing of a particular
discretisation: the RBSM operators (:mod:`tibrick.operators.rbsm`), a PDS
tessellation or the lattice theory are derived from it elsewhere.

Contacts
--------
Contact ``c`` joins bodies ``contact_a[c]`` (side A) and ``contact_b[c]``
(side B) and has *type* ``contact_type[c]``, one distinct contact geometry
(``type_contacts``: arms, normal, face size).  A regular packing has a handful
of types however many contacts there are; the RBSM pair operator of each type
comes from its geometry (:func:`tibrick.operators.rbsm.pair_operators`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import numpy as np

from ..vocab import DOFS
from .lattice import Contact, Shape


def dof_index(dof) -> int:
    """'u1' | 'u2' | 'theta3' (or 0, 1, 2) -> 0, 1, 2."""
    if isinstance(dof, (int, np.integer)) and 0 <= int(dof) < 3:
        return int(dof)
    if dof in DOFS:
        return DOFS.index(dof)
    raise ValueError(f"unknown DOF {dof!r}; allowed: {', '.join(DOFS)}")


def column_range(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x.min(0), x.max(0)) of an (N, d) array, column by column: the same values, 30x
    faster for N x 2 (numpy reduces a C-ordered array's axis 0 slowly: 5 ms at 146,570
    x 2, measured)."""
    x = np.asarray(x)
    return (np.array([x[:, k].min() for k in range(x.shape[1])], x.dtype),
            np.array([x[:, k].max() for k in range(x.shape[1])], x.dtype))


def pair_slots(n: int, a: np.ndarray, b: np.ndarray):
    """Slots of pairs (a, b) per body: each pair in the rows of both its bodies, a row's
    pairs ordered by the other body's index (ties by pair order).

    Returns (body, slot, order, width): pair-side e = order[k] of the sides
    ``concatenate([a, b])`` (other body ``concatenate([b, a])``) sits in row body[k],
    slot slot[k]; width is the widest row (at least 1).
    """
    body = np.concatenate([a, b]).astype(np.int64)
    other = np.concatenate([b, a]).astype(np.int64)
    # lexsort((other, body)) as one stable sort of an int64 key (n^2 < 2^63 up to 3e9
    # bodies): the same order, 2.5x faster (the ch. 4 wall's 876,338 sides: 24 -> 10 ms)
    order = np.argsort(body * max(int(n), 1) + other, kind="stable")
    body = body[order]
    count = np.bincount(body, minlength=n)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    width = max(int(count.max()) if len(body) else 0, 1)
    return body, np.arange(len(body)) - start[body], order, width


def unique_rows(a, return_counts: bool = False):
    """``np.unique(a, axis=0, return_index=True, return_inverse=True)`` of a 2-D numeric
    array, by 1-D sorts: (rows, first, inverse[, counts]) in the same (lexicographic) order.

    ``a`` may also be a list of (N,) or (N, k) arrays, taken as the columns of one
    array side by side (not stacked in memory).  ``np.unique`` with ``axis=0`` sorts
    the rows as structured records, 10 to 20 times slower than a sort of int64 keys;
    at 1e7 bodies it was most of the build.  Here each column becomes order-preserving
    integer codes (its offset from the minimum when its range is small, else its
    rank), the codes are packed column by column into one int64 key (``key * range +
    code``; re-ranked whenever the next product could overflow), and one 1-D
    ``np.unique`` of the key gives the result.
    """
    parts = [np.asarray(a)] if not isinstance(a, (list, tuple)) else [np.asarray(p) for p in a]
    cols = [c for p in parts for c in (p.reshape(len(p), int(np.prod(p.shape[1:]))).T if p.ndim != 1 else [p])]
    n = len(parts[0])
    if n == 0 or not cols:
        rows = np.zeros((0 if n == 0 else 1, len(cols)))
        first = np.zeros(0 if n == 0 else 1, np.int64)
        out = (rows, first, np.zeros(n, np.int64))
        return out + ((np.full(len(first), n, np.int64),) if return_counts else ())
    key = np.zeros(n, np.int64)
    bound = 1                                      # key < bound
    limit = 1 << 62
    for col in cols:
        code = None
        if np.issubdtype(col.dtype, np.integer):
            lo, hi = int(col.min()), int(col.max())
            if hi - lo < 4 * n + 16:
                code, m = col.astype(np.int64) - lo, hi - lo + 1
        if code is None:
            _, code = np.unique(col, return_inverse=True)
            code = code.reshape(-1).astype(np.int64)
            m = int(code.max()) + 1
        if bound * m >= limit:                     # compress the key to its ranks first
            _, key = np.unique(key, return_inverse=True)
            key = key.reshape(-1).astype(np.int64)
            bound = int(key.max()) + 1
        key = key * m + code
        bound *= m
    res = np.unique(key, return_index=True, return_inverse=True, return_counts=return_counts)
    first, inverse = res[1], res[2].reshape(-1)
    rows = np.column_stack([c[first] for c in cols]) if isinstance(a, (list, tuple)) else parts[0][first]
    out = (rows, first, inverse)
    return out + ((res[3],) if return_counts else ())


@dataclass(eq=False)
class Model:
    """A finite packing of rigid bodies joined by contacts (see module docstring).

    Attributes (N bodies, C contacts, T contact types):
      pattern: "running_bond" | "stack_bond" | "hex_spheres".
      x: (N, 2) body centres (m), relative to the centre of the bounding box of
        all body centres (the contract's origin).
      origin: (2,) where that centre lies in the builder's own coordinates.
      shapes: the distinct body shapes; ``shape_id`` (N,) indexes them.
      half: (N, 3) shape half-sizes (spheres: (r, r, r)), for rendering.
      mass: (N,) kg;  inertia: (N,) I33 (kg m^2).
      fixed: (N,) bool, the body is held (all DOFs zero).
      contact_a, contact_b, contact_type: (C,) int.
      type_contacts: (T,) representative geometry (:class:`~tibrick.geometry.lattice.Contact`) of each type.
      k, h: spring constants (per unit area for faces, N/m for point springs).
      density: kg/m^3.
      dashpot: (d, dbar) mortar dashpots (App. F), (0, 0) for none.
      edges: {"bottom"|"top"|"left"|"right": (n,) int} the bodies of each edge
        (walls), {"rim": ...} for a circular packing.
      meta: free-form description (nx, ny, a, edges, ...).
    """

    pattern: str
    x: np.ndarray
    origin: np.ndarray
    shapes: tuple[Shape, ...]
    shape_id: np.ndarray
    half: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    fixed: np.ndarray
    contact_a: np.ndarray
    contact_b: np.ndarray
    contact_type: np.ndarray
    type_contacts: tuple[Contact, ...]
    k: float
    h: float
    density: float
    dashpot: tuple[float, float]
    edges: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    _cache: dict = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ sizes
    @property
    def n_bodies(self) -> int:
        return int(self.x.shape[0])

    @property
    def n_contacts(self) -> int:
        return int(self.contact_a.shape[0])

    @property
    def n_types(self) -> int:
        return len(self.type_contacts)

    @property
    def n_dof(self) -> int:
        return 3 * self.n_bodies

    # ------------------------------------------------------------------ contacts
    def contact_counts(self) -> np.ndarray:
        """(N,) the number of contacts of each body."""
        return np.bincount(np.concatenate([self.contact_a, self.contact_b]), minlength=self.n_bodies)

    def neighbours(self) -> np.ndarray:
        """(N, S) int32 the bodies each body touches, in increasing order, -1 padded
        (S the largest contact count): the table :mod:`tibrick.analysis.fields` takes."""
        if "neighbours" not in self._cache:
            body, slot, order, width = pair_slots(self.n_bodies, self.contact_a, self.contact_b)
            table = np.full((self.n_bodies, width), -1, np.int32)
            table[body, slot] = np.concatenate([self.contact_b, self.contact_a])[order]
            self._cache["neighbours"] = table
        return self._cache["neighbours"]

    # ------------------------------------------------------------------ per-DOF vectors
    def mass_diag(self) -> np.ndarray:
        """(N, 3) the lumped mass per DOF: (m, m, I33)."""
        return np.stack([self.mass, self.mass, self.inertia], axis=1)

    def mass_vector(self) -> np.ndarray:
        """(3N,) the lumped mass vector in DOF order 3 i + (u1, u2, theta3)."""
        return self.mass_diag().reshape(-1)

    def free_dofs(self) -> np.ndarray:
        """(n,) indices of the DOFs of bodies that are not fixed."""
        free = np.repeat(~self.fixed, 3)
        return np.flatnonzero(free)

    # ------------------------------------------------------------------ positions
    @property
    def scale(self) -> float:
        """A typical body size (m): the largest half-size."""
        return float(np.max(self.half[:, :2]))

    def nearest_body(self, xy) -> int:
        """Index of the body whose centre is nearest to ``xy`` (m, contract origin).

        Ties (equal distances up to 1e-9 of a body size) go to the lowest index,
        so the answer never depends on round-off.
        """
        xy = np.asarray(xy, dtype=float).reshape(2)
        d = np.hypot(self.x[:, 0] - xy[0], self.x[:, 1] - xy[1])
        dmin = d.min()
        return int(np.flatnonzero(d <= dmin + 1e-9 * self.scale)[0])

    def center_body(self) -> int:
        """The body nearest to the origin (the contract's ``at = "center"``)."""
        return self.nearest_body((0.0, 0.0))

    def bodies_near(self, xy, radius: float) -> np.ndarray:
        """Indices of bodies with centres within ``radius`` of ``xy``."""
        xy = np.asarray(xy, dtype=float).reshape(2)
        return np.flatnonzero(np.hypot(*(self.x - xy).T) <= radius)

    def edge_bodies(self, edge: str) -> np.ndarray:
        """The bodies of an edge ("bottom", "top", "left", "right", or "rim")."""
        if edge not in self.edges:
            raise ValueError(f"model has no edge {edge!r}; it has: {', '.join(self.edges)}")
        return self.edges[edge]

    # ------------------------------------------------------------------ summary
    def summary(self) -> str:
        return (f"{self.pattern}: {self.n_bodies} bodies, {self.n_contacts} contacts, "
                f"{self.n_types} contact types, {int(self.fixed.sum())} fixed")
