"""The finite packing as data (numpy side, static topology): :class:`Model`.

A model is built once (:mod:`tibrick.geometry.builder`) and never changes; the Taichi
side (:mod:`tibrick.rbsm`) and the scipy.sparse reference path
(:mod:`tibrick.operators.assemble`) both read the same arrays, so both apply the same
contact operators.

Contacts and their operators
----------------------------
Contact ``c`` joins bodies ``contact_a[c]`` (side A) and ``contact_b[c]``
(side B) and has operator *type* ``contact_type[c]``.  A type is one distinct
contact geometry; the in-plane pair operator (6, 6) over
``(uA1, uA2, thA3, uB1, uB2, thB3)`` of a type is

    P = kn * ops_n[type] + kt * ops_t[type]          (contact.pair_matrix is linear)

with ``(kn, kt) = (k, h)`` for the springs and ``(d, dbar)`` for mortar
dashpots (App. F).  A uniform material needs a handful of types, however many
contacts there are; no per-contact 6x6 array is stored.

Slots
-----
Each body has at most :data:`MAX_SLOTS` contact slots: ``nbr[i, s]`` the other
body (-1 = empty), ``slot_type[i, s]`` the contact type and ``slot_side[i, s]``
0 when body i is side A of that contact, 1 when it is side B.  The generalised
force on body i is gathered as

    f_i = -sum_s ( S q_i + C q_nbr ),  (S, C) = (P_AA, P_AB) on side A, (P_BB, P_BA) on side B,

(:meth:`Model.slot_blocks`), with q = (u1, u2, theta3).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import numpy as np

from .lattice import Contact, Shape

MAX_SLOTS = 6
DOFS = ("u1", "u2", "theta3")
EDGE_NAMES = ("bottom", "top", "left", "right")


def dof_index(dof) -> int:
    """'u1' | 'u2' | 'theta3' (or 0, 1, 2) -> 0, 1, 2."""
    if isinstance(dof, (int, np.integer)) and 0 <= int(dof) < 3:
        return int(dof)
    if dof in DOFS:
        return DOFS.index(dof)
    raise ValueError(f"unknown DOF {dof!r}; allowed: {', '.join(DOFS)}")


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
      ops_n, ops_t: (T, 6, 6) pair operators for (kn, kt) = (1, 0) and (0, 1).
      k, h: spring constants (per unit area for faces, N/m for point springs).
      density: kg/m^3.
      dashpot: (d, dbar) mortar dashpots (App. F), (0, 0) for none.
      nbr, slot_type: (N, 6) int32, -1 where empty;  slot_side: (N, 6) int8.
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
    ops_n: np.ndarray
    ops_t: np.ndarray
    k: float
    h: float
    density: float
    dashpot: tuple[float, float]
    nbr: np.ndarray
    slot_type: np.ndarray
    slot_side: np.ndarray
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
        return int(self.ops_n.shape[0])

    @property
    def n_dof(self) -> int:
        return 3 * self.n_bodies

    # ------------------------------------------------------------------ operators
    def operators(self, kn: float | None = None, kt: float | None = None) -> np.ndarray:
        """(T, 6, 6) pair operators for (kn, kt); default the springs (k, h)."""
        kn = self.k if kn is None else float(kn)
        kt = self.h if kt is None else float(kt)
        return kn * self.ops_n + kt * self.ops_t

    @property
    def stiffness_ops(self) -> np.ndarray:
        """(T, 6, 6) spring operators."""
        return self.operators()

    def dashpot_ops(self, d: float | None = None, dbar: float | None = None) -> np.ndarray:
        """(T, 6, 6) dashpot operators (App. F): the pair operator with (d, dbar)."""
        d0, db0 = self.dashpot
        return self.operators(d0 if d is None else d, db0 if dbar is None else dbar)

    @staticmethod
    def slot_blocks(ops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per (type, side) the 3x3 self and cross blocks: S, C each (T, 2, 3, 3)."""
        s = np.stack([ops[:, :3, :3], ops[:, 3:, 3:]], axis=1)
        c = np.stack([ops[:, :3, 3:], ops[:, 3:, :3]], axis=1)
        return s, c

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

    # ------------------------------------------------------------------ checks
    def check_slots(self) -> None:
        """Raise if the slot tables disagree with the contact list (used by tests)."""
        n = self.n_bodies
        cnt = np.bincount(np.concatenate([self.contact_a, self.contact_b]), minlength=n)
        if not np.array_equal(cnt, (self.nbr >= 0).sum(axis=1)):
            raise AssertionError("slot counts differ from contact counts")

    def summary(self) -> str:
        return (f"{self.pattern}: {self.n_bodies} bodies, {self.n_contacts} contacts, "
                f"{self.n_types} contact types, {int(self.fixed.sum())} fixed")

    # ------------------------------------------------------------------ spin
    def omega_spin(self) -> float:
        """omega_spin of the packing's periodic lattice (Eq. 4.23; rad/s), via
        :class:`tibrick.theory.continuum.LatticeModel`: the scale of the rotational damping
        C33 = 2 zeta I33 omega_spin (App. E)."""
        if "omega_spin" not in self._cache:
            from ..theory.continuum import LatticeModel
            from .lattice import unit_cell

            cell = unit_cell(self.pattern, self.shapes[0])
            self._cache["omega_spin"] = LatticeModel(cell, self.k, self.h, self.density).omega_spin
        return self._cache["omega_spin"]

