"""PDS-FEM of a brick (or sphere) packing, from its energy (thesis Ch. 5, App. D.1).

Fields (Eq. 5.6, 5.7): u and theta3 are constant on each block Phi^alpha;
their gradients are constant on each triangle Psi^beta (Eq. 5.8, 5.9):

    G_jk^beta = u_{j,k}^beta = sum_alpha A_k^{beta alpha} u_j^alpha,
    g_k^beta  = theta_{3,k}^beta = sum_alpha A_k^{beta alpha} theta^alpha,

with the gradient operator (Eq. 5.4) the boundary integral of the triangle's
outward normal over the part of its boundary that lies in block alpha,

    A^{beta alpha} = 1/Psi^beta  int_{dPsi^beta ∩ Phi^alpha} n ds
                   = J(Q - P) / Psi^beta,    J(v) = (v_2, -v_1),

P and Q the points where the boundary enters and leaves block alpha
(:func:`gradient_operators`).  Every full block of a lattice cuts the edges of
its triangles at their midpoints; half bricks at a straight edge would not, and
the midpoint is kept there too, so that A is exact for every linear field
(patch test) and a rigid rotation costs no energy (docs/thesis-notes.md).

Energy (Eq. 5.5 with CFSTE's tensors c, q, d, v of
:class:`tibrick.theory.continuum.LatticeModel`), per triangle of volume
t Psi (t the cell thickness):

    E^beta = t Psi [ 1/2 G_ji c_ijkl G_lk - th_bar q_jk G_jk + 1/2 g_i v_ik g_k
                     + 1/2 d sum_alpha w_alpha (theta^alpha)^2 ],

    th_bar = sum_alpha w_alpha theta^alpha,   w_alpha = |Psi ∩ Phi^alpha| / |Psi|,

the theta-terms integrated exactly over the pieces of the triangle that each
block covers (:func:`overlap_weights`).  In z = (G11, G12, G21, G22, th_bar, g1,
g2) = B u_loc (B (7, 9) per triangle), E^beta = t Psi (1/2 z.Dm.z + 1/2 d
sum w theta^2), so the triangle stiffness is K^beta = t Psi (B^T Dm B + d
diag(w) on the thetas) (:meth:`PDS.local_matrices`), the global K their sum
(:meth:`PDS.matrix`), and the force f = -dE/du (Eq. 5.10, 5.11 corrected).

One source: the Taichi term (:class:`tibrick.sim.terms.PDSTerm`), the
scipy.sparse reference path and PDS's Bloch dispersion
(:func:`bloch_matrix`) all use :func:`strain_matrix` and :func:`material`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..geometry import tessellation as tess
from ..geometry.model import Model, unique_rows

if TYPE_CHECKING:
    import scipy.sparse as sp

NZ = 7          # z = (G11, G12, G21, G22, th_bar, g1, g2)


def _rot(v: np.ndarray) -> np.ndarray:
    """J(v) = (v_2, -v_1): the outward normal times length of a counter-clockwise segment v."""
    return np.stack([v[..., 1], -v[..., 0]], axis=-1)


def gradient_operators(rel: np.ndarray, cuts: np.ndarray | None = None) -> np.ndarray:
    """(T, 3, 2) A_k^{beta alpha} of triangles rel (T, 3, 2) (counter-clockwise).

    The boundary of triangle beta inside block alpha = corner a runs from P, on
    edge a-1 -> a, to Q, on edge a -> a+1; with ``cuts`` (T, 3) the fraction
    along edge k -> k+1 where it leaves block k (default 1/2, the midpoints),
    P = x_{a-1} + c_{a-1} (x_a - x_{a-1}), Q = x_a + c_a (x_{a+1} - x_a), and
    A^{beta a} = J(Q - P) / Psi (the integral of n over the two straight pieces)."""
    rel = np.asarray(rel, float)
    t = rel.shape[0]
    cuts = np.full((t, 3), 0.5) if cuts is None else np.asarray(cuts, float)
    area = tess.triangle_area(rel)
    out = np.empty((t, 3, 2))
    for a in range(3):
        am, ap = (a - 1) % 3, (a + 1) % 3
        p = rel[:, am] + cuts[:, am, None] * (rel[:, a] - rel[:, am])
        q = rel[:, a] + cuts[:, a, None] * (rel[:, ap] - rel[:, a])
        out[:, a] = _rot(q - p) / area[:, None]
    return out


def _unique_rows(model: Model, tri: tess.Triangles) -> tuple[np.ndarray, np.ndarray]:
    """Indices of one triangle per distinct geometry (relative corners and shapes), and
    the inverse map (T,)."""
    key = np.column_stack([np.round(tri.rel.reshape(tri.n, 6) / (1e-9 * model.scale)),
                           model.shape_id[tri.corners]]).astype(np.int64)
    _, first, inv = unique_rows(key)           # np.unique(axis=0)'s result, by 1-D sorts
    return first, inv


def overlap_weights(model: Model, tri: tess.Triangles) -> np.ndarray:
    """(T, 3) w = |Psi ∩ Phi^alpha| / |Psi| from the blocks' polygons (one clip per
    distinct triangle geometry)."""
    first, inv = _unique_rows(model, tri)
    w = np.array([tess.overlap_fractions(tri.rel[f], [model.shapes[s] for s in model.shape_id[tri.corners[f]]])
                  for f in first]).reshape(-1, 3)
    return w[inv]


def geometric_cuts(model: Model, tri: tess.Triangles) -> np.ndarray:
    """(T, 3) where each triangle edge k -> k+1 leaves block k's polygon, as a fraction
    of the edge: 1/2 for full lattice blocks (tests, docs)."""
    first, inv = _unique_rows(model, tri)
    c = np.array([tess.edge_cuts(tri.rel[f], [model.shapes[s] for s in model.shape_id[tri.corners[f]]])
                  for f in first]).reshape(-1, 3)
    return c[inv]


# ---------------------------------------------------------------------------- material
def material(tensors) -> tuple[np.ndarray, float]:
    """(Dm (7, 7), d): the energy density 1/2 z.Dm.z + 1/2 d theta^2 of Eq. 5.5 in
    z = (G11, G12, G21, G22, th_bar, g1, g2), G_jk = u_{j,k}, from CFSTE's tensors
    (c[i, j, k, l], q[j, k] = q_jk3, d = d_33, v[i, k] = v_i3k3)."""
    c, q, v = np.asarray(tensors.c), np.asarray(tensors.q), np.asarray(tensors.v)
    dm = np.zeros((NZ, NZ))
    for j in range(2):
        for i in range(2):
            for l in range(2):
                for k in range(2):
                    dm[2 * j + i, 2 * l + k] = c[i, j, k, l]
            dm[2 * j + i, 4] = dm[4, 2 * j + i] = -q[j, i]
    dm[5:, 5:] = v
    return dm, float(tensors.d)


def strain_matrix(A: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(T, 7, 9) B: z = B u_loc, u_loc = (u1, u2, th3) of corners 0, 1, 2."""
    t = A.shape[0]
    b = np.zeros((t, NZ, 9))
    for a in range(3):
        for j in range(2):
            for k in range(2):
                b[:, 2 * j + k, 3 * a + j] = A[:, a, k]
        b[:, 4, 3 * a + 2] = w[:, a]
        b[:, 5, 3 * a + 2] = A[:, a, 0]
        b[:, 6, 3 * a + 2] = A[:, a, 1]
    return b


@dataclass(frozen=True, eq=False)
class PDS:
    """The PDS-FEM discretisation of a model (T triangles).

    corners: (T, 3) bodies; rel: (T, 3, 2) corner positions from corner 0 (m);
    A: (T, 3, 2) gradient operators (1/m); w: (T, 3) overlap fractions;
    vol: (T,) t Psi (m^3); Dm: (7, 7) and d: the material (:func:`material`);
    vscale: (T,) the factor on v of each triangle (:func:`v_scale`: 1 but on
    triangles where CFSTE's negative v would make the energy negative).
    source_key: the :mod:`tibrick.diskcache` key of what :func:`build` made it from
    (None: made otherwise); :func:`assembled` keys its operator by it.
    """

    n_bodies: int
    corners: np.ndarray
    rel: np.ndarray
    A: np.ndarray
    w: np.ndarray
    vol: np.ndarray
    Dm: np.ndarray
    d: float
    vscale: np.ndarray
    source_key: str | None = field(default=None, repr=False)

    @property
    def n(self) -> int:
        return int(self.corners.shape[0])

    def strain_matrices(self) -> np.ndarray:
        return strain_matrix(self.A, self.w)

    def local_matrices(self) -> np.ndarray:
        """(T, 9, 9) K^beta = t Psi (B^T Dm B + d diag(w) on the thetas), computed once
        per distinct triangle (A, w, t Psi, v factor equal to 1e-13)."""
        if self.n == 0:
            return np.zeros((0, 9, 9))
        rows = np.column_stack([self.A.reshape(self.n, 6) / np.abs(self.A).max(), self.w,
                                self.vol / self.vol.max(), self.vscale])
        _, first, inv = unique_rows(np.round(rows * 1e13).astype(np.int64))
        sub = PDS(n_bodies=self.n_bodies, corners=self.corners[first], rel=self.rel[first], A=self.A[first],
                  w=self.w[first], vol=self.vol[first], Dm=self.Dm, d=self.d, vscale=self.vscale[first])
        b = sub.strain_matrices()
        k = np.matmul(b.transpose(0, 2, 1), np.matmul(sub.material_per_triangle(), b))
        for a in range(3):
            k[:, 3 * a + 2, 3 * a + 2] += sub.d * sub.w[:, a]
        return (k * sub.vol[:, None, None])[inv.reshape(-1)]

    def material_per_triangle(self) -> np.ndarray:
        """(T, 7, 7) Dm with each triangle's v scaled by ``vscale``."""
        dm = np.repeat(self.Dm[None], self.n, axis=0)
        dm[:, 5:, 5:] *= self.vscale[:, None, None]
        return dm

    def block_matrix(self) -> sp.bsr_matrix:
        """K (3N, 3N) as a BSR matrix of 3x3 blocks: the triangles' K^beta summed per
        body pair (sorted by pair, summed with ``np.add.reduceat``)."""
        n = self.n_bodies
        k = self.local_matrices().reshape(self.n, 3, 3, 3, 3).transpose(0, 1, 3, 2, 4)   # (T, a, b, 3, 3)
        r = np.repeat(self.corners, 3, axis=1).reshape(-1)
        c = np.tile(self.corners, (1, 3)).reshape(-1)
        key = r * n + c
        order = np.argsort(key, kind="stable")
        key = key[order]
        start = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))
        data = np.add.reduceat(k.reshape(-1, 3, 3)[order], start, axis=0) if len(start) else np.zeros((0, 3, 3))
        rows, cols = key[start] // n, key[start] % n
        indptr = np.searchsorted(rows, np.arange(n + 1))
        import scipy.sparse as sp          # here: a warm run (K from the disk cache) never imports it

        return sp.bsr_matrix((data, cols, indptr), shape=(3 * n, 3 * n))

    def matrix(self) -> sp.csr_matrix:
        """K (3N, 3N) CSR: the sum of the triangles' K^beta (the reference path)."""
        return self.block_matrix().tocsr()

    def strains(self, u: np.ndarray) -> np.ndarray:
        """(T, 7) z per triangle for displacements u (N, 3)."""
        u = np.asarray(u, float).reshape(self.n_bodies, 3)
        return np.einsum("tzi,ti->tz", self.strain_matrices(), u[self.corners].reshape(self.n, 9))

    def energy(self, u: np.ndarray) -> float:
        """E = sum_beta E^beta (J) at displacements u (N, 3)."""
        u = np.asarray(u, float).reshape(self.n_bodies, 3)
        z = self.strains(u)
        th2 = np.einsum("ta,ta->t", self.w, u[self.corners, 2] ** 2)
        quad = np.einsum("tz,tzy,ty->t", z, self.material_per_triangle(), z)
        return float(np.sum(self.vol * (0.5 * quad + 0.5 * self.d * th2)))

    def diag_theta(self) -> np.ndarray:
        """(N,) the d-term's stiffness d sum_beta t Psi w_alpha on each body's theta."""
        out = np.zeros(self.n_bodies)
        np.add.at(out, self.corners.reshape(-1), (self.d * self.w * self.vol[:, None]).reshape(-1))
        return out

    def covered_volume(self) -> np.ndarray:
        """(N,) sum_beta t |Psi^beta ∩ Phi^alpha| (m^3): the part of each block under
        triangles (all of it inside, about half on an edge)."""
        out = np.zeros(self.n_bodies)
        np.add.at(out, self.corners.reshape(-1), (self.w * self.vol[:, None]).reshape(-1))
        return out


def v_scale(A: np.ndarray, w: np.ndarray, v: np.ndarray, d: float) -> np.ndarray:
    """(T,) s = min(1, s_max): the largest factor on v (<= 1) that keeps every
    triangle's strain energy >= 0.

    With th_bar = sum w theta and sum_a A_a = 0, a triangle's energy is
    1/2 t Psi [(G, th_bar).(C, -q; -q, d).(G, th_bar) + d sum w (theta - th_bar)^2
    + g.v.g]; the first term is the lattice's affine energy (>= 0), so the
    energy is >= 0 when M0 + s M1 >= 0 on theta, M0 = d (diag w - w w^T),
    M1 = A v A^T (both null on theta = const).  CFSTE's v is negative definite
    for bricks and spheres; s_max = 1 / lambda_max(-M1, M0) on the plane
    sum theta = 0.  Lattice triangles have s_max > 1 (1.56 running bond,
    1.33 hex spheres) and keep v; the narrower triangles of half bricks do not."""
    q = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, -2.0]]).T
    q /= np.linalg.norm(q, axis=0)
    m0 = d * (np.einsum("ta,ab->tab", w, np.eye(3)) - np.einsum("ta,tb->tab", w, w))
    m1 = np.einsum("tak,kl,tbl->tab", A, v, A)
    m0r = np.einsum("ai,tab,bj->tij", q, m0, q)
    m1r = np.einsum("ai,tab,bj->tij", q, m1, q)
    lc = np.linalg.cholesky(m0r)                                  # m0r = L L^T (w > 0: positive definite)
    li = np.linalg.inv(lc)
    lam = np.linalg.eigvalsh(-np.einsum("tij,tjk,tlk->til", li, m1r, li)).max(axis=1)
    with np.errstate(divide="ignore"):
        smax = np.where(lam > 0, 1.0 / np.maximum(lam, 1e-300), np.inf)
    return np.minimum(1.0, smax)


#: discretisations of 20,000 to 1,000,000 bodies and their assembled operators are
#: kept in tibrick.diskcache: a warm run of the ch. 4 wall (146,570 bricks) loads them
#: instead of 1.0 s of triangles, gradients and weights and 1.2 s of assembly (measured
#: in docs/performance.md); smaller ones take under 0.2 s, larger entries would pass ~0.3 GB
#: (the bounds: tibrick.diskcache.sized)
_FIELDS = ("corners", "rel", "A", "w", "vol", "Dm", "vscale")


def _cached(n: int) -> bool:
    from .. import diskcache

    return diskcache.sized(n)


def _sources() -> tuple:
    import sys

    from .. import diskcache
    from . import blocksparse
    from ..geometry import model as _model

    return tuple(diskcache.source_digest(m) for m in (sys.modules[__name__], tess, _model, blocksparse))


def cache_key(model: Model, tensors, thickness: float) -> str | None:
    """The :mod:`tibrick.diskcache` key of :func:`build`'s discretisation of a model
    (None: a packing of a size the cache does not keep, :func:`tibrick.diskcache.sized`):
    the packing (centres, shapes, fixed bodies, contacts), the tensors, t and the source of
    the code that builds it."""
    if not _cached(model.n_bodies):
        return None
    from .. import diskcache

    return diskcache.key("pds", model.pattern, model.x, repr(model.shapes), model.shape_id, model.fixed,
                         model.contact_a, model.contact_b, model.contact_type, repr(model.type_contacts),
                         np.asarray(tensors.c, float), np.asarray(tensors.q, float), float(tensors.d),
                         np.asarray(tensors.v, float), float(thickness), *_sources())


def build(model: Model, tensors, thickness: float, *, key: str | None = None) -> PDS:
    """The PDS of a model with the lattice's continuum tensors (per cell volume) and
    the cell thickness t (m): triangles, A, w and t Psi.  Kept in :mod:`tibrick.diskcache`
    (:func:`tibrick.diskcache.sized` bodies) under :func:`cache_key` (``key``: that key,
    when the caller has it already)."""
    from .. import diskcache

    k = key if key is not None else cache_key(model, tensors, thickness)
    if k is not None:
        hit = diskcache.get_arrays("pds", k)
        if hit is not None and set(_FIELDS) | {"d"} <= set(hit):
            return PDS(n_bodies=model.n_bodies, d=float(hit["d"]), **{f: hit[f] for f in _FIELDS}, source_key=k)
    tri = tess.require_triangles(model)
    area = tri.area()
    dm, d = material(tensors)
    A, w = gradient_operators(tri.rel), overlap_weights(model, tri)
    out = PDS(n_bodies=model.n_bodies, corners=tri.corners.astype(np.int64), rel=tri.rel, A=A, w=w,
              vol=thickness * area, Dm=dm, d=d, vscale=v_scale(A, w, np.asarray(tensors.v), d), source_key=k)
    if k is not None:
        diskcache.put_arrays("pds", k, {**{f: getattr(out, f) for f in _FIELDS}, "d": np.float64(d)})
    return out


def assembled(p: PDS):
    """K of ``p`` as a :class:`~tibrick.operators.blocksparse.BlockSparse` (the 3x3 blocks
    of :meth:`PDS.block_matrix`, compressed); kept in :mod:`tibrick.diskcache` as
    :func:`build` is, keyed by what :func:`build` made ``p`` from (``p.source_key``: its
    arrays are a function of it; hashing them took 25 to 30 ms of a warm PDS run of the
    ch. 4 wall), else by the discretisation's arrays."""
    from .. import diskcache
    from . import blocksparse

    k = None
    if _cached(p.n_bodies):
        if p.source_key is not None:
            k = _assembled_key(p.source_key)
        else:
            k = diskcache.key("pds-assembled", p.n_bodies, float(p.d), *(getattr(p, f) for f in _FIELDS), *_sources())
        hit = blocksparse.cached("pds-assembled", k)
        if hit is not None:
            return hit
    op = blocksparse.from_matrix(p.block_matrix())
    if k is not None:
        blocksparse.keep("pds-assembled", k, op)
    return op


def _assembled_key(source_key: str) -> str:
    """:func:`assembled`'s disk-cache key for the discretisation :func:`build` made under
    ``source_key`` (:func:`cache_key`)."""
    from .. import diskcache

    return diskcache.key("pds-assembled-of", source_key, *_sources())


def assembled_of(key: str | None):
    """The operator :func:`assembled` keeps for the discretisation of :func:`cache_key`
    ``key``, if the disk cache has it (else None): a warm run's K without loading the
    discretisation itself (the ch. 4 wall's is 47 MB, 65 to 175 ms to read here)."""
    if key is None:
        return None
    from . import blocksparse

    return blocksparse.cached("pds-assembled", _assembled_key(key))


def bloch_matrix(cell, tensors, xi) -> np.ndarray:
    """PDS's own Bloch matrix D(xi) (N, 3, 3) of a one-body lattice: the energy per
    cell of u^alpha = Q e^{i xi.x^alpha}, from the 6 triangles at the origin
    (:func:`tibrick.geometry.tessellation.cell_triangles`), each weighted 1/3.

    D(xi) = 1/3 sum_tri P(xi)^H K^tri P(xi),  P (9, 3) = [e^{i xi.x_a} I_3]_a."""
    rel = tess.cell_triangles(cell)
    shapes = [cell.shape] * 3
    w = np.array([tess.overlap_fractions(r, shapes) for r in rel])
    A = gradient_operators(rel)
    dm, d = material(tensors)
    p = PDS(n_bodies=1, corners=np.zeros((len(rel), 3), np.int64), rel=rel, A=A, w=w,
            vol=cell.thickness * tess.triangle_area(rel), Dm=dm, d=d,
            vscale=v_scale(A, w, np.asarray(tensors.v), d))
    k = p.local_matrices()                                          # (6, 9, 9)
    xi = np.atleast_2d(np.asarray(xi, float))
    ph = np.exp(1j * np.einsum("nd,tad->nta", xi, rel))             # (N, 6, 3)
    eye = np.eye(3)
    P = np.einsum("nta,ij->ntaij", ph, eye).reshape(len(xi), len(rel), 9, 3)
    return np.einsum("ntia,tij,ntjb->nab", np.conj(P), k, P) / 3.0
