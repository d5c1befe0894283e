"""Bodies, contacts and periodic unit cells, as data.

A *contact* joins body A and body B.  It is fully described by its geometry
(thesis App. A, Fig. 4.2):

* ``arm_a``  (3,): contact centroid relative to the centre of A,
* ``arm_b``  (3,): contact centroid relative to the centre of B,
* ``n, t, s`` (3,): contact frame, ``n`` the normal from A to B, ``s = e3``,
  ``t = s x n`` (so that ``n = t x s`` as in the thesis),
* ``half_t, half_s``: half-sizes b_t, b_s of the rectangular contact face;
  both zero for a point contact (spheres, Eq. 3.1).

For a regular lattice ``arm_a = r`` and ``arm_b = -r`` with ``2 r`` the
offset between the centres (Eq. 4.1); for half bricks at a wall edge the
arms differ, and nothing else in the code has to know.

A pattern is nothing but its *cell definition*: a body shape and two lattice
vectors.  The contacts of the cell are found by one generic routine
(:func:`touching`) that is also used by the finite-wall builder.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from ..vocab import PATTERNS

E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Shape:
    """A rigid body shape.

    kind ``"box"``: half-sizes ``half = (a1, a2, a3)`` (the block = brick plus
    half of each surrounding joint).  kind ``"sphere"``: ``radius``.
    """

    kind: str
    half: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.0

    @property
    def volume(self) -> float:
        if self.kind == "box":
            a1, a2, a3 = self.half
            return 8.0 * a1 * a2 * a3
        return 4.0 / 3.0 * math.pi * self.radius ** 3

    def inertia_unit_mass(self) -> np.ndarray:
        """(3,) principal moments of inertia per unit mass about the centre."""
        if self.kind == "box":
            a1, a2, a3 = self.half
            return np.array([a2 * a2 + a3 * a3, a1 * a1 + a3 * a3, a1 * a1 + a2 * a2]) / 3.0
        return np.full(3, 0.4 * self.radius ** 2)


def box(a1: float, a2: float, a3: float) -> Shape:
    return Shape("box", half=(float(a1), float(a2), float(a3)))


def sphere(radius: float) -> Shape:
    return Shape("sphere", radius=float(radius))


@dataclass(frozen=True)
class Contact:
    """Geometry of one contact between bodies A and B (see module docstring)."""

    arm_a: np.ndarray
    arm_b: np.ndarray
    n: np.ndarray
    t: np.ndarray
    s: np.ndarray
    half_t: float = 0.0
    half_s: float = 0.0

    @property
    def offset(self) -> np.ndarray:
        """x_B - x_A, = 2 r^gamma for a lattice contact."""
        return self.arm_a - self.arm_b

    @property
    def is_point(self) -> bool:
        return self.half_t == 0.0 and self.half_s == 0.0

    @property
    def area(self) -> float:
        return 4.0 * self.half_t * self.half_s


def frame_from_normal(n) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """In-plane normal n -> (n, t, s) with s = e3, t = s x n (thesis Table A.1, A.2)."""
    n = np.asarray(n, dtype=float)
    n = n / np.linalg.norm(n)
    s = E3.copy()
    t = np.cross(s, n)
    return n, t, s


#: a contact's centre offset is rounded to this many decimals of the bodies' size
#: (:func:`snap_offset`)
SNAP_DECIMALS = 12


def snap_offset(d: np.ndarray, scale: float) -> np.ndarray:
    """``d`` rounded to :data:`SNAP_DECIMALS` decimals of ``scale`` (the bodies' size):
    ``round(d / scale, 12) * scale``, a change of at most 5e-13 ``scale``.  Neighbours'
    centre offsets carry the round-off of their absolute positions (about 1e-16 m on a
    10 m wall), different for each pair; rounded, a box lattice's offsets are the sums
    of its half sizes again (0.03 m, not 0.030000000000000027), and mirror-image
    neighbours (the left and the right one, the four half-brick ones of a running bond)
    have exactly mirrored offsets, hence exactly mirrored contacts and pair operators,
    entry for entry in magnitude (the compiled-in blocks of the dominant class share
    their products then: :func:`tibrick.sim.terms.factorise`).  The rounding is odd
    (``snap_offset(-d) = -snap_offset(d)``)."""
    scale = float(scale)
    return np.round(np.asarray(d, float) / scale, SNAP_DECIMALS) * scale


def touching(shape_a: Shape, xa, shape_b: Shape, xb, rtol: float = 1e-9) -> Contact | None:
    """The contact between two bodies with centres ``xa``, ``xb`` (2,) or (3,), or None.

    Boxes touch when two faces coincide over a segment of positive length;
    spheres touch when the centre distance equals the sum of the radii.  The geometry is
    that of the centre offset ``xb - xa``, in the frame of A; between boxes the offset
    is rounded first (:func:`snap_offset`: a box lattice's offsets are sums of the half
    sizes, which the rounding gives back exactly; a sphere lattice's are irrational,
    which it would move).
    """
    xa = np.pad(np.asarray(xa, float), (0, 3 - len(xa)))
    xb = np.pad(np.asarray(xb, float), (0, 3 - len(xb)))
    d = xb - xa
    if shape_a.kind == "box" and shape_b.kind == "box":
        d = snap_offset(d, max(max(shape_a.half), max(shape_b.half)))
    xa, xb = np.zeros(3), d
    if shape_a.kind == "sphere" and shape_b.kind == "sphere":
        ra, rb = shape_a.radius, shape_b.radius
        dist = float(np.linalg.norm(d))
        if abs(dist - (ra + rb)) > rtol * (ra + rb):
            return None
        n, t, s = frame_from_normal(d / dist)
        return Contact(arm_a=ra * n, arm_b=-rb * n, n=n, t=t, s=s)
    if shape_a.kind == "box" and shape_b.kind == "box":
        ha, hb = np.array(shape_a.half), np.array(shape_b.half)
        scale = float(max(ha.max(), hb.max()))
        for ax in (0, 1):
            other = 1 - ax
            if abs(abs(d[ax]) - (ha[ax] + hb[ax])) > rtol * scale:
                continue
            lo = max(xa[other] - ha[other], xb[other] - hb[other])
            hi = min(xa[other] + ha[other], xb[other] + hb[other])
            if hi - lo <= rtol * scale:
                return None
            normal = np.zeros(3)
            normal[ax] = math.copysign(1.0, d[ax])
            n, t, s = frame_from_normal(normal)
            centroid = np.zeros(3)
            centroid[ax] = xa[ax] + normal[ax] * ha[ax]
            centroid[other] = 0.5 * (lo + hi)
            return Contact(arm_a=centroid - xa, arm_b=centroid - xb, n=n, t=t, s=s,
                           half_t=0.5 * (hi - lo), half_s=float(min(ha[2], hb[2])))
        return None
    raise ValueError(f"no contact law between {shape_a.kind} and {shape_b.kind}")


@dataclass(frozen=True)
class UnitCell:
    """A periodic lattice with one body per cell.

    Attributes:
      pattern: name.
      shape: the body.
      lattice: (2, 2) rows are the lattice vectors (m).
      contacts: the gamma+ contacts of the body at the origin, one per
        neighbour direction (the gamma- ones are their mirror images).
      thickness: out-of-plane size of the cell (m), for the cell volume.
    """

    pattern: str
    shape: Shape
    lattice: np.ndarray
    contacts: tuple[Contact, ...] = field(default_factory=tuple)
    thickness: float = 1.0

    @property
    def cell_volume(self) -> float:
        """Volume V of one cell: the normalisation of the continuum tensors."""
        return abs(float(np.linalg.det(self.lattice))) * self.thickness

    @property
    def lengths(self) -> np.ndarray:
        """(2,) the lengths a_i used to make wavenumbers dimensionless (xi a_i)."""
        if self.shape.kind == "box":
            return np.array(self.shape.half[:2])
        return np.array([self.shape.radius, self.shape.radius])

    def offsets(self) -> np.ndarray:
        """(n_dirs, 2) centre offsets 2 r^gamma of the gamma+ neighbours."""
        return np.array([c.offset[:2] for c in self.contacts])


def lattice_vectors(pattern: str, shape: Shape) -> np.ndarray:
    """(2, 2) lattice vectors of a pattern."""
    if pattern == "running_bond":
        a1, a2, _ = shape.half
        return np.array([[2 * a1, 0.0], [a1, 2 * a2]])
    if pattern == "stack_bond":
        a1, a2, _ = shape.half
        return np.array([[2 * a1, 0.0], [0.0, 2 * a2]])
    if pattern == "hex_spheres":
        a = shape.radius
        return np.array([[2 * a, 0.0], [a, math.sqrt(3.0) * a]])
    raise ValueError(f"unknown pattern {pattern!r}; allowed: {', '.join(PATTERNS)}")


def unit_cell(pattern: str, shape: Shape) -> UnitCell:
    """The periodic cell of a pattern, its contacts found by :func:`touching`."""
    lat = lattice_vectors(pattern, shape)
    contacts = []
    for i in range(-2, 3):
        for j in range(-2, 3):
            off = i * lat[0] + j * lat[1]
            # one of each +/- pair: offsets with dy > 0, or dy == 0 and dx > 0
            scale = np.abs(lat).max()
            if off[1] < -1e-12 * scale or (abs(off[1]) <= 1e-12 * scale and off[0] <= 1e-12 * scale):
                continue
            c = touching(shape, np.zeros(2), shape, off)
            if c is not None:
                contacts.append(c)
    # order: horizontal first, then by angle (thesis numbering gamma = 1, 2, 3)
    contacts.sort(key=lambda c: math.atan2(c.offset[1], c.offset[0]))
    thickness = 2 * shape.half[2] if shape.kind == "box" else 2 * shape.radius
    return UnitCell(pattern=pattern, shape=shape, lattice=lat, contacts=tuple(contacts),
                    thickness=thickness)
