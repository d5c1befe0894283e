"""Translation-only PDS-FEM with the rotation-induced damping C-hat (thesis Sec. 6.2,
Eq. 6.10-6.12, App. D.2, App. H).

theta is eliminated (:mod:`tibrick.theory.damped`), so the damped PDS has only
u = (u1, u2) per block:

    M u'' + D_C^ u' + K_C u = f_ext,     M = diag(m^alpha),

    K_C  = sum_beta t Psi^beta B_beta^T C(omega0)  B_beta     (2N x 2N)
    D_C^ = sum_beta t Psi^beta B_beta^T C^(omega0) B_beta     (2N x 2N)

with B_beta (4, 6) the PDS gradient of the triangle, z = (G11, G12, G21, G22),
G_jk = u_{j,k} = sum_a A_k^{beta a} u_j^a (:func:`tibrick.operators.pds.gradient_operators`),
and a (2, 2, 2, 2) tensor T entering as the 4 x 4 matrix M[2j+i, 2l+k] =
T[i, j, k, l] (:func:`tibrick.theory.damped.tensor_matrix`).  K_C is the
strain energy 1/2 int grad u : C : grad u, D_C^ the Rayleigh dissipation function
1/2 int grad u-dot : C^ : grad u-dot, both discretised by PDS's gradient: both are
symmetric positive semidefinite (C^ = G0' q(x)q >= 0), so no scene gains energy
from D_C^: dE/dt = -u-dot.D_C^.u-dot <= 0 with E = 1/2 u-dot.M.u-dot + 1/2 u.K_C.u.

**The second derivative S (Eq. 6.12, App. D.2).**  u_{ij} is constant on each
triangle (psi^beta); its derivative is approximated on the blocks, u_{ijk} ~
sum_alpha u_{ijk}^alpha phi^alpha, by least squares,
min int (sum_alpha u_ijk^alpha phi^alpha - d_k sum_beta u_ij^beta psi^beta)^2.  With
orthogonal phi^alpha, u_ijk^alpha = 1/Phi^alpha int_{Phi^alpha} d_k (sum_beta u_ij^beta psi^beta),
and d_k psi^beta = -n_k^beta delta(dPsi^beta) (psi^beta the triangle's characteristic
function, n^beta its outward normal), so

    S_k^{alpha beta} = -1/Phi^alpha int_{dPsi^beta ∩ Phi^alpha} n_k^beta dl
                     = +1/Phi^alpha int_{dPhi^alpha ∩ Psi^beta} n_k^alpha dl,

the two equal by the divergence theorem on Phi^alpha ∩ Psi^beta.  Eq. 6.12 prints
the integral over dPhi^alpha with n^beta and no minus sign; App. D.2's first
lines have the minus, but its final S drops the 1/2 of the edge midpoints.
Comparing with A^{beta alpha} = 1/Psi^beta int_{dPsi^beta ∩ Phi^alpha} n^beta dl:

    Phi^alpha S^{alpha beta} = -Psi^beta A^{beta alpha}      (exact, for the same cuts)

so the thesis's damping force on block alpha, t Phi^alpha C^_ijkl sum_beta S_i^{alpha beta}
u-dot_{l,k}^beta, gives D_S = -t Phi S C^ A = sum_beta t Psi A^T C^ A = D_C^: the two agree on every
block whose boundary cuts its triangles' edges where A assumes (the midpoints:
every full block).  At half bricks A keeps the midpoint (docs/thesis-notes.md,
note 29) while the geometric S cuts at 1/3, 2/3: there D_S is not symmetric.
:func:`second_derivative_operator` builds S from the block polygons
(``cuts="geometric"``) or from A's midpoints (``cuts="midpoint"``); the matrices
the lead runs are the energy forms above.

**theta.** The damped PDS carries no theta: :meth:`DampedPDS.stiffness_matrix`
and :meth:`DampedPDS.damping_matrix` are 2N x 2N on (u1, u2) of each body, or
with ``embed=True`` 3N x 3N on (u1, u2, th3) with the theta rows and columns
zero (an integrator must then leave theta alone: no theta force, theta = 0).
The rotation the model implies, theta^beta = a q:G^beta + b q:G-dot^beta, can be
recovered per triangle for output (:meth:`DampedPDS.recovered_rotation`).

**Bloch waves.** For a one-body lattice, u^alpha = Q e^{i xi.x^alpha + lambda t}
gives (lambda^2 m I + lambda D(xi) + K(xi)) Q = 0 with the per-cell matrices of
:func:`bloch_matrices` (the 6 triangles at the origin, each 1/3, as
:func:`tibrick.operators.pds.bloch_matrix`); :func:`bloch_lambdas` solves it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..geometry import tessellation as tess
from ..geometry.model import Model
from ..theory import damped as _damped
from . import pds as _pds


# ---------------------------------------------------------------------------- S from the geometry
def _segment_inside(p: np.ndarray, q: np.ndarray, poly: np.ndarray) -> float:
    """Fraction of the segment p -> q inside a convex counter-clockwise polygon (Cyrus-Beck)."""
    lo, hi = 0.0, 1.0
    scale = float(np.abs(poly).max() + np.abs(q - p).max())
    for e in range(len(poly)):
        a, b = poly[e], poly[(e + 1) % len(poly)]
        ed = b - a
        num = ed[0] * (p[1] - a[1]) - ed[1] * (p[0] - a[0])
        den = ed[0] * (q[1] - p[1]) - ed[1] * (q[0] - p[0])
        if abs(den) <= 1e-14 * scale * scale:
            if num < -1e-12 * scale * scale:
                return 0.0
            continue
        t = -num / den
        if den > 0:
            lo = max(lo, t)
        else:
            hi = min(hi, t)
    return max(0.0, hi - lo)


def boundary_normal_integrals(rel: np.ndarray, shapes) -> np.ndarray:
    """(3, 2) int_{dPsi ∩ Phi^a} n dl for one counter-clockwise triangle rel (3, 2)
    and the blocks (3 Shapes) centred on its corners: each edge's J(x_{e+1} - x_e)
    times the fraction of it inside block a's polygon."""
    tri = np.asarray(rel, float)
    out = np.zeros((3, 2))
    for a in range(3):
        poly = tess.block_polygon(shapes[a]) + tri[a]
        for e in range(3):
            p, q = tri[e], tri[(e + 1) % 3]
            out[a] += _pds._rot(q - p) * _segment_inside(p, q, poly)
    return out


@dataclass(frozen=True, eq=False)
class SecondDerivative:
    """S_k^{alpha beta} of a model.

    S_tri: (T, 3, 2) S_k of each triangle's corner blocks (1/m), so that
      u_ijk^alpha = sum_beta S_k^{alpha beta} u_ij^beta;
    S: (N, W, 2) the same per block and slot, zero-padded; tri, corner: (N, W) the
      slot's triangle and corner (-1 padded), from Triangles.incidence;
    phi: (N,) the block areas Phi^alpha (m^2).
    """

    S_tri: np.ndarray
    S: np.ndarray
    tri: np.ndarray
    corner: np.ndarray
    phi: np.ndarray


def second_derivative_operator(model: Model, tri: tess.Triangles | None = None,
                               cuts: str = "geometric") -> SecondDerivative:
    """S (Eq. 6.12 corrected) from the blocks' polygons (``cuts="geometric"``:
    -1/Phi^alpha int_{dPsi^beta ∩ Phi^alpha} n^beta dl, one clip per distinct triangle),
    or with A's midpoint cuts (``cuts="midpoint"``: -Psi^beta A^{beta alpha} / Phi^alpha)."""
    tri = tess.require_triangles(model) if tri is None else tri
    phi = np.array([tess.polygon_area(tess.block_polygon(s)) for s in model.shapes])[model.shape_id]
    if cuts == "geometric":
        first, inv = _pds._unique_rows(model, tri)
        integ = np.array([boundary_normal_integrals(tri.rel[f], [model.shapes[s] for s in
                                                                 model.shape_id[tri.corners[f]]])
                          for f in first]).reshape(-1, 3, 2)[inv]
    elif cuts == "midpoint":
        integ = _pds.gradient_operators(tri.rel) * tri.area()[:, None, None]
    else:
        raise ValueError(f"cuts {cuts!r}; allowed: geometric, midpoint")
    s_tri = -integ / phi[tri.corners][:, :, None]
    t_tab, k_tab = tri.incidence(model.n_bodies)
    s = np.zeros(t_tab.shape + (2,))
    ok = t_tab >= 0
    s[ok] = s_tri[t_tab[ok], k_tab[ok]]
    return SecondDerivative(S_tri=s_tri, S=s, tri=t_tab, corner=k_tab, phi=phi)


def hessian(p: _pds.PDS, sop: SecondDerivative, f) -> np.ndarray:
    """(N, 2, 2) H[alpha, j, k] = sum_beta S_k^{alpha beta} g_j^beta of a scalar field f (N,)
    on the blocks, g^beta = sum_a A^{beta a} f^a the PDS gradient (App. H's check)."""
    f = np.asarray(f, float)
    g = np.einsum("tak,ta->tk", p.A, f[p.corners])                      # (T, 2)
    contrib = np.einsum("tak,tj->tajk", sop.S_tri, g)                   # (T, 3, 2, 2)
    out = np.zeros((p.n_bodies, 2, 2))
    np.add.at(out, p.corners.reshape(-1), contrib.reshape(-1, 2, 2))
    return out


# ---------------------------------------------------------------------------- matrices
def translation_strain_matrix(A: np.ndarray) -> np.ndarray:
    """(T, 4, 6) B: z = (G11, G12, G21, G22) = B (u1, u2 of corners 0, 1, 2)."""
    b = np.zeros((A.shape[0], 4, 6))
    for a in range(3):
        for j in range(2):
            for k in range(2):
                b[:, 2 * j + k, 2 * a + j] = A[:, a, k]
    return b


def _assemble(corners: np.ndarray, local: np.ndarray, n: int) -> sp.csr_matrix:
    """Sum of (T, 6, 6) corner-pair blocks into a 2N x 2N CSR matrix."""
    dof = (2 * corners[:, :, None] + np.arange(2)[None, None]).reshape(len(corners), 6)
    rows = np.repeat(dof, 6, axis=1).reshape(-1)
    cols = np.tile(dof, (1, 6)).reshape(-1)
    return sp.coo_matrix((local.reshape(-1), (rows, cols)), shape=(2 * n, 2 * n)).tocsr()


def embed(mat: sp.spmatrix) -> sp.csr_matrix:
    """A 2N x 2N matrix on (u1, u2) as 3N x 3N on (u1, u2, th3), theta rows/columns zero."""
    n = mat.shape[0] // 2
    idx = (3 * np.arange(n)[:, None] + np.arange(2)[None]).reshape(-1)
    p = sp.csr_matrix((np.ones(2 * n), (idx, np.arange(2 * n))), shape=(3 * n, 2 * n))
    return (p @ mat @ p.T).tocsr()


@dataclass(frozen=True, eq=False)
class DampedPDS:
    """Translation-only PDS with C(omega0) and C^(omega0) (module docstring).

    pds: the geometry (:func:`tibrick.operators.pds.build`; its theta parts unused);
    ratio, omega0: omega0 / omega_spin and omega0 (rad/s); C, Chat: (2, 2, 2, 2);
    Cm, Chatm: their (4, 4) matrices; rot: (a, b) of theta ~ a q:G + b q:G-dot;
    q: (2, 2).
    """

    pds: _pds.PDS
    ratio: float
    omega0: float
    C: np.ndarray
    Chat: np.ndarray
    Cm: np.ndarray
    Chatm: np.ndarray
    rot: tuple[float, float]
    q: np.ndarray

    @property
    def n_bodies(self) -> int:
        return self.pds.n_bodies

    def strain_matrices(self) -> np.ndarray:
        return translation_strain_matrix(self.pds.A)

    def local(self, mat4: np.ndarray) -> np.ndarray:
        """(T, 6, 6) t Psi B^T mat4 B."""
        b = self.strain_matrices()
        return np.einsum("tzi,zy,tyj->tij", b, mat4, b) * self.pds.vol[:, None, None]

    def stiffness_matrix(self, embed_theta: bool = False) -> sp.csr_matrix:
        """K_C (2N x 2N, or 3N x 3N with zero theta rows)."""
        k = _assemble(self.pds.corners, self.local(self.Cm), self.n_bodies)
        return embed(k) if embed_theta else k

    def damping_matrix(self, embed_theta: bool = False) -> sp.csr_matrix:
        """D_C^ = sum t Psi B^T C^ B (2N x 2N, or 3N x 3N): force -D u-dot."""
        d = _assemble(self.pds.corners, self.local(self.Chatm), self.n_bodies)
        return embed(d) if embed_theta else d

    def damping_matrix_S(self, sop: SecondDerivative) -> sp.csr_matrix:
        """The thesis's form (final equation of Sec. 6.2.2, indices settled):
        D_S[(alpha, j), (alpha', l)] = -sum_beta t Phi^alpha S_i^{alpha beta} C^_ijkl A_k^{beta alpha'}
        (2N x 2N; force -D_S u-dot).  Equal to :meth:`damping_matrix` where
        Phi S = -Psi A^T (full blocks); not symmetric at half bricks (geometric S)."""
        p = self.pds
        thick = p.vol / tess.triangle_area(p.rel)                           # (T,) t
        m = self.Chatm.reshape(2, 2, 2, 2)                                  # [j, i, l, k]
        wphi = -(thick[:, None] * sop.phi[p.corners])[:, :, None] * sop.S_tri   # (T, 3, 2): -t Phi S
        loc = np.einsum("tai,jilk,tbk->tajbl", wphi, m, p.A).reshape(p.n, 6, 6)
        return _assemble(p.corners, loc, self.n_bodies)

    def energy(self, u) -> float:
        """1/2 u.K_C.u (J) for u (N, 2) or (N, 3) (theta ignored)."""
        u = np.asarray(u, float).reshape(self.n_bodies, -1)[:, :2].reshape(-1)
        return float(0.5 * u @ (self.stiffness_matrix() @ u))

    def dissipation(self, udot) -> float:
        """u-dot.D_C^.u-dot (W): the rate at which C^ removes energy (>= 0)."""
        v = np.asarray(udot, float).reshape(self.n_bodies, -1)[:, :2].reshape(-1)
        return float(v @ (self.damping_matrix() @ v))

    def recovered_rotation(self, u, udot) -> np.ndarray:
        """(T,) theta^beta = a q_jk G_jk + b q_jk G-dot_jk per triangle (rad): the
        rotation the eliminated model implies (Eq. 6.8 with the settled sign)."""
        b = self.strain_matrices()
        def grad(x):
            x = np.asarray(x, float).reshape(self.n_bodies, -1)[:, :2]
            return np.einsum("tzi,ti->tz", b, x[self.pds.corners].reshape(self.pds.n, 6))
        qz = self.q.reshape(-1)                                             # q[j, k] at 2j + k
        a, bb = self.rot
        return a * grad(u) @ qz + bb * grad(udot) @ qz


def build(model: Model, lattice, ratio: float) -> DampedPDS:
    """The damped translation-only PDS of a model, the lattice's tensors at
    omega0 = ratio * omega_spin.  Refuses (ValueError) what
    :func:`tibrick.theory.damped.refusal` refuses."""
    why = _damped.refusal(lattice, ratio)
    if why is not None:
        raise ValueError(why)
    w0 = _damped.omega0_of(lattice, ratio)
    c, ch = _damped.stiffness(lattice, w0), _damped.damping_tensor(lattice, w0)
    p = _pds.build(model, lattice.tensors, lattice.cell.thickness)
    return DampedPDS(pds=p, ratio=float(ratio), omega0=w0, C=c, Chat=ch, Cm=_damped.tensor_matrix(c),
                     Chatm=_damped.tensor_matrix(ch), rot=_damped.rotation_coefficients(lattice, w0),
                     q=np.asarray(lattice.tensors.q, float))


# ---------------------------------------------------------------------------- Bloch
def bloch_matrices(lattice, ratio: float, xi) -> tuple[np.ndarray, np.ndarray]:
    """(K(xi), D(xi)) (N, 2, 2) complex Hermitian per cell of the translation-only
    PDS lattice: 1/3 sum_tri P^H (t Psi B^T T B) P, P (6, 2) = [e^{i xi.x_a} I_2]_a, over
    the 6 triangles at the origin, T = C(omega0) and C^(omega0)."""
    w0 = _damped.omega0_of(lattice, ratio)
    cell = lattice.cell
    rel = tess.cell_triangles(cell)
    A = _pds.gradient_operators(rel)
    b = translation_strain_matrix(A)
    vol = cell.thickness * tess.triangle_area(rel)
    xi = np.atleast_2d(np.asarray(xi, float))
    ph = np.exp(1j * np.einsum("nd,tad->nta", xi, rel))                 # (N, 6, 3)
    P = np.einsum("nta,ij->ntaij", ph, np.eye(2)).reshape(len(xi), len(rel), 6, 2)
    out = []
    for t in (_damped.stiffness(lattice, w0), _damped.damping_tensor(lattice, w0)):
        loc = np.einsum("tzi,zy,tyj->tij", b, _damped.tensor_matrix(t), b) * vol[:, None, None]
        out.append(np.einsum("ntia,tij,ntjb->nab", np.conj(P), loc, P) / 3.0)
    return out[0], out[1]


def bloch_lambdas(lattice, ratio: float, xi) -> np.ndarray:
    """lambda (N, 4) of u^alpha = Q e^{i xi.x^alpha + lambda t} on the translation-only
    damped PDS lattice: det(lambda^2 m I + lambda D(xi) + K(xi)) = 0 (exact, no small-
    damping assumption).  Re lambda <= 0 is the decay rate, Im lambda the frequency;
    the roots come in conjugate pairs (overdamped: two real roots)."""
    k, d = bloch_matrices(lattice, ratio, xi)
    m = np.repeat((lattice.mass * np.eye(2))[None], len(k), 0)
    return _damped.quadratic_eigenvalues(m, d, k)


def bloch_frequencies(lattice, ratio: float, xi) -> np.ndarray:
    """omega = -i lambda (N, 4): the complex frequencies of (-omega^2 M + i omega D + K) Q = 0
    (time factor e^{i omega t}); Re omega the frequency, Im omega >= 0 the decay rate."""
    return -1j * bloch_lambdas(lattice, ratio, xi)
