"""Continuum forms of a lattice: tensors c, q, d, v; GEC / CFSTE / CFIS dispersion;
long-wave speeds; omega_spin; mode shapes.

Everything is derived from one object, the exact Bloch (dynamical) matrix of
the discrete equations of motion (Eq. 3.7, 4.6), assembled from the pair
operators of :mod:`tibrick.operators.contact`:

    D(xi) = sum_gamma [ P_AA + P_BB + P_AB e^{i xi.d} + P_BA e^{-i xi.d} ],
    D(xi) Q = omega^2 M Q,   M = diag(m, m, I33),   d = 2 r^gamma.

* **CFIS** (Eq. 3.27, 4.22) is D(xi) itself: the exact discrete dispersion.
* Its Taylor expansion in xi defines the continuum tensors (per cell volume V):

      c_ijkl = -1/(2V) sum d_i d_k (P_AB + P_BA)[u_j, u_l]
      v_ijkl = -1/(2V) sum d_i d_k (P_AB + P_BA)[th_j, th_l]
      q_jkl  =  1/V    sum d_k     (P_AB - P_BA)[u_j, th_l]
      d_jl   =  1/V    sum         (P_AA + P_BB + P_AB + P_BA)[th_j, th_l]

  so that rho u'' = div(c : grad u) - q : grad th, and
  I/V th'' = q^T : grad u - d th + div(v : grad th)           (Eq. 4.10, 4.19).
* **GEC** (continuumization, Eq. 4.6 with the approximations 4.9) keeps c, q, d
  and, for bricks, the second-order part of the relative-rotation springs K=
  (v_rel, the term ``K= (th+ - 2 th + th-) ~ 4 r.grad(r.grad th)``), as the
  thesis's own characteristic equation of Sec. 4.3.1 does; spheres have no K=.
* **CFSTE** (Eq. 3.22 / 4.19) keeps the whole v = v_rel + v_bar, where v_bar
  comes from expanding ``K- (th+ + 2 th + th-)`` to second order (Eq. 4.18).
* **PDS** (``model="pds"``, thesis Ch. 5) is no continuum form but the exact
  Bloch dispersion of the PDS-FEM discretisation of CFSTE's energy on the
  same lattice, :func:`tibrick.operators.pds.bloch_matrix`.  It is a finite
  trigonometric sum over the lattice vectors R_n = n1 a1 + n2 a2 that join
  corners of the cell's triangles,

      D_pds(xi) = sum_n C_n exp(i xi.R_n),   C_{-n} = C_n^H,

  whose coefficients (3, 3) are read once per lattice from ``bloch_matrix``
  itself (:meth:`LatticeModel.pds_harmonics`).  As xi -> 0 it tends to
  CFSTE: the difference is O(xi^4) in the u-u block and O(xi^3) in the
  u-theta coupling (tests/test_pds_spectral.py).

In 2D the in-plane DOFs are (u1, u2, th3).  The indices of the thesis's
tensors are 3D; :meth:`LatticeModel.tensors3d` gives them in that form (for
spheres the thesis normalises by 4 a^3 instead of the cell volume: see
docs/thesis-notes.md).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from ..operators import contact as _contact
from ..geometry.lattice import UnitCell, box, sphere, unit_cell
from ..vocab import BRANCHES, DISPERSION_MODELS, MODELS


def _split(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    m = p.shape[0] // 2
    return p[:m, :m], p[:m, m:], p[m:, :m], p[m:, m:]


@dataclass(frozen=True)
class Tensors:
    """In-plane continuum tensors (per unit cell volume).

    c: (2, 2, 2, 2) c[i, j, k, l], i, k spatial, j, l translational.
    q: (2, 2) q[j, k] = q_{j k 3}: u_j coupled to d/dx_k th3.
    d: float, d_33.
    v: (2, 2) v[i, k] = v_{i 3 k 3} (CFSTE's full second-order rotation term).
    v_rel: (2, 2) the part of v from the relative-rotation springs K= (kept by GEC).
    """

    c: np.ndarray
    q: np.ndarray
    d: float
    v: np.ndarray
    v_rel: np.ndarray


class LatticeModel:
    """The analytical toolkit for one periodic lattice (one body per cell).

    Args:
      cell: a :class:`~tibrick.geometry.lattice.UnitCell`.
      k, h: normal and tangential spring constants (per unit area for faces).
      density: body density (kg/m^3).
    """

    def __init__(self, cell: UnitCell, k: float, h: float, density: float):
        self.cell = cell
        self.k, self.h, self.density = float(k), float(h), float(density)
        self.mass = self.density * cell.shape.volume
        self.inertia = self.mass * cell.shape.inertia_unit_mass()          # (3,)
        self.mass_diag = np.array([self.mass, self.mass, self.inertia[2]])  # (u1, u2, th3)
        self.offsets = cell.offsets()                                       # (ndir, 2)
        self.volume = cell.cell_volume
        self.rho_eff = self.mass / self.volume
        p2 = [_contact.pair_matrix(c, self.k, self.h, plane=True) for c in cell.contacts]
        p3 = [_contact.pair_matrix(c, self.k, self.h) for c in cell.contacts]
        self._self2 = sum(_split(p)[0] + _split(p)[3] for p in p2)          # (3, 3)
        self._ab2 = np.array([_split(p)[1] for p in p2])                     # (ndir, 3, 3)
        self._p3 = p3
        self._p2 = p2
        self._tensors = self._compute_tensors()
        self._pds = None                                                    # pds_harmonics(), on first use

    # ------------------------------------------------------------------ constructors
    @classmethod
    def bricks(cls, pattern: str = "running_bond", length=0.060, height=0.030, thickness=0.040,
               density=1850.0, k=5.12e11, h=2.22e11) -> "LatticeModel":
        """A brick lattice from brick-plus-joint block sizes (m)."""
        return cls(unit_cell(pattern, box(length / 2, height / 2, thickness / 2)), k, h, density)

    @classmethod
    def spheres(cls, radius=0.1, density=1800.0, k=7e5, h=3e5) -> "LatticeModel":
        """Hexagonally packed spheres with point springs k, h (N/m)."""
        return cls(unit_cell("hex_spheres", sphere(radius)), k, h, density)

    @classmethod
    def from_scene(cls, scene) -> "LatticeModel":
        """From a :class:`tibrick.scene.Scene` (wall.pattern, brick/particle, mortar)."""
        if scene.wall.pattern == "hex_spheres":
            return cls.spheres(scene.particle.radius, scene.particle.density,
                               scene.mortar.k, scene.mortar.h)
        b = scene.brick
        return cls.bricks(scene.wall.pattern, b.length, b.height, b.thickness, b.density,
                          scene.mortar.k, scene.mortar.h)

    def with_springs(self, k: float, h: float) -> "LatticeModel":
        """The same lattice and density with other spring constants."""
        return LatticeModel(self.cell, k, h, self.density)

    # ------------------------------------------------------------------ geometry
    @property
    def lengths(self) -> np.ndarray:
        """(a1, a2): half-sizes used for dimensionless wavenumbers xi * a_i."""
        return self.cell.lengths

    def xi_scale(self, angle_deg: float) -> float:
        """The length a_i that makes xi dimensionless along a direction.

        a1 along x, a2 along y (thesis Figs 4.10-4.12), and in between
        a1 |cos| + a2 |sin|; spheres: a.
        """
        th = math.radians(angle_deg)
        a1, a2 = self.lengths
        return float(a1 * abs(math.cos(th)) + a2 * abs(math.sin(th)))

    def xi_zone_edge(self, angle_deg: float) -> float:
        """The wavenumber (rad/m) where a ray at this angle leaves the first Brillouin zone."""
        th = math.radians(angle_deg)
        e = np.array([math.cos(th), math.sin(th)])
        recip = 2 * math.pi * np.linalg.inv(self.cell.lattice).T         # rows b1, b2
        cands = []
        for i in range(-2, 3):
            for j in range(-2, 3):
                g = i * recip[0] + j * recip[1]
                proj = float(g @ e)
                if (i or j) and proj > 1e-12:
                    cands.append(0.5 * float(g @ g) / proj)
        return min(cands)

    # ------------------------------------------------------------------ tensors
    def _compute_tensors(self) -> Tensors:
        """The in-plane tensors: the (u1, u2, th3) slices of :meth:`tensors3d`, plus
        v_rel, the part of v from the relative-rotation springs K= (kept by GEC)."""
        t3 = self.tensors3d()
        v_rel = np.zeros((2, 2))
        for dvec, p2 in zip(self.offsets, self._p2):
            kdbar = 0.5 * (p2[2, 2] - p2[2, 5])          # K=_33: (P[thA,thA] - P[thA,thB]) / 2
            v_rel += np.outer(dvec, dvec) * kdbar / self.volume
        return Tensors(c=t3["c"][:2, :2, :2, :2].copy(), q=t3["q"][:2, :2, 2].copy(),
                       d=float(t3["d"][2, 2]), v=t3["v"][:2, 2, :2, 2].copy(), v_rel=v_rel)

    @property
    def tensors(self) -> Tensors:
        return self._tensors

    def tensors3d(self) -> dict[str, np.ndarray]:
        """The 3D tensors c (3,3,3,3), q (3,3,3), d (3,3), v (3,3,3,3), per cell volume,
        from the 3D pair operators (thesis index order: c_ijkl with i, k spatial)."""
        vol = self.volume
        c = np.zeros((3, 3, 3, 3))
        v = np.zeros((3, 3, 3, 3))
        q = np.zeros((3, 3, 3))
        d0 = np.zeros((6, 6))
        for con, p in zip(self.cell.contacts, self._p3):
            paa, pab, pba, pbb = _split(p)
            dvec = con.offset
            sym = pab + pba
            anti = pab - pba
            c += -0.5 / vol * np.einsum("i,k,jl->ijkl", dvec, dvec, sym[:3, :3])
            v += -0.5 / vol * np.einsum("i,k,jl->ijkl", dvec, dvec, sym[3:, 3:])
            q += 1.0 / vol * np.einsum("k,jl->jkl", dvec, anti[:3, 3:])
            d0 += (paa + pbb + pab + pba) / vol
        return {"c": c, "q": q, "d": d0[3:, 3:], "v": v}

    # ------------------------------------------------------------------ dynamical matrices
    def bloch_matrix(self, xi) -> np.ndarray:
        """Exact D(xi): xi (N, 2) rad/m -> (N, 3, 3) complex Hermitian."""
        xi = np.atleast_2d(np.asarray(xi, float))
        phase = np.exp(1j * (xi @ self.offsets.T))                         # (N, ndir)
        ab = np.einsum("nd,dij->nij", phase, self._ab2)
        return self._self2[None] + ab + np.conj(ab.transpose(0, 2, 1))

    def pds_harmonics(self) -> tuple[np.ndarray, np.ndarray]:
        """PDS's Bloch matrix as a trigonometric sum, computed once and cached.

        Returns (R (H, 2) m, C (H, 3, 3) complex) with

            D_pds(xi) = sum_h C_h exp(i xi.R_h) = pds.bloch_matrix(cell, tensors, xi).

        :func:`tibrick.operators.pds.bloch_matrix` is
        ``1/3 sum_tri sum_ab K^tri_ab exp(i xi.(x_b - x_a))`` over triangles whose
        corners x_a are lattice points, so every x_b - x_a is a lattice vector
        R_n = n1 a1 + n2 a2 with |n_i| <= n_max (read from the cell's triangles).
        With the reciprocal vectors b_i (a_i.b_j = delta_ij), sampling
        ``xi_k = 2 pi (k1 b1 + k2 b2) / L`` on k in [0, L)^2, L = 2 n_max + 2,
        gives xi_k.R_n = 2 pi k.n / L, so

            C_n = 1/L^2 sum_k D_pds(xi_k) exp(-2 pi i k.n / L)       (a 2-D DFT),

        exact for |n_i| < L / 2.  The sum is checked against ``bloch_matrix`` at
        a few generic xi; should it ever differ (by more than 1e-10 of |D|), R is
        None and :meth:`dynamical_matrix` calls ``bloch_matrix`` directly.

        Raises :class:`~tibrick.errors.InputError` for a lattice without
        triangles (stack bond), which PDS-FEM cannot discretise either.
        """
        if self._pds is None:
            from ..operators import pds as _pds
            from ..geometry import tessellation as _tess

            lat = np.asarray(self.cell.lattice, float)                       # rows a1, a2
            tri = _tess.cell_triangles(self.cell)                            # (6, 3, 2)
            if len(tri) == 0:
                from ..errors import InputError
                raise InputError(f'model "pds": the {self.cell.pattern} lattice has no triangle of three '
                                 "mutually touching blocks (stack bond: diagonal blocks do not touch), so "
                                 "PDS-FEM has no dispersion; allowed: running_bond or hex_spheres")
            diff = (tri[:, :, None, :] - tri[:, None, :, :]).reshape(-1, 2)
            n_max = int(np.ceil(np.abs(diff @ np.linalg.inv(lat)).max() - 1e-9))
            L = 2 * n_max + 2
            recip = 2 * math.pi * np.linalg.inv(lat).T                       # rows b1, b2 (rad/m)
            k = np.stack(np.meshgrid(np.arange(L), np.arange(L), indexing="ij"), -1).reshape(-1, 2)
            d = _pds.bloch_matrix(self.cell, self._tensors, (k / L) @ recip).reshape(L, L, 3, 3)
            c = np.fft.fft2(d, axes=(0, 1)) / L ** 2                         # C at n mod L
            n = np.stack(np.meshgrid(np.arange(L), np.arange(L), indexing="ij"), -1).reshape(-1, 2)
            n = np.where(n > L // 2, n - L, n)
            c = c.reshape(-1, 3, 3)
            keep = np.abs(c).reshape(len(c), -1).max(1) > 1e-14 * np.abs(c).max()
            R, C = n[keep] @ lat, c[keep]
            rng = np.random.default_rng(0)
            probe = rng.uniform(-0.5, 0.5, (8, 2)) @ recip * 1.37
            ref = _pds.bloch_matrix(self.cell, self._tensors, probe)
            got = np.einsum("nh,hij->nij", np.exp(1j * (probe @ R.T)), C)
            ok = np.abs(got - ref).max() <= 1e-10 * np.abs(ref).max()
            self._pds = (R, C) if ok else (None, None)
        return self._pds

    def pds_matrix(self, xi) -> np.ndarray:
        """PDS's own Bloch matrix D_pds(xi) (N, 3, 3) complex Hermitian at xi (N, 2) rad/m
        (:func:`tibrick.operators.pds.bloch_matrix`, through :meth:`pds_harmonics`)."""
        xi = np.atleast_2d(np.asarray(xi, float))
        R, C = self.pds_harmonics()
        if R is None:                                                        # pragma: no cover
            from ..operators import pds as _pds
            return _pds.bloch_matrix(self.cell, self._tensors, xi)
        return np.einsum("nh,hij->nij", np.exp(1j * (xi @ R.T)), C)

    def dynamical_matrix(self, xi, model: str = "cfis") -> np.ndarray:
        """D_model(xi) (N, 3, 3) complex Hermitian for model in gec | cfste | cfis | pds
        (:data:`tibrick.vocab.DISPERSION_MODELS`; pds: :meth:`pds_matrix`)."""
        if model == "cfis":
            return self.bloch_matrix(xi)
        if model == "pds":
            return self.pds_matrix(xi)
        if model not in MODELS:
            raise ValueError(f"unknown model {model!r}; allowed: {', '.join(DISPERSION_MODELS)}")
        xi = np.atleast_2d(np.asarray(xi, float))
        t = self._tensors
        vol = self.volume
        out = np.zeros((len(xi), 3, 3), complex)
        out[:, :2, :2] = vol * np.einsum("ni,nk,ijkl->njl", xi, xi, t.c)
        coup = 1j * vol * (xi @ t.q.T)                                      # (N, 2): q_jk xi_k
        out[:, :2, 2] = coup
        out[:, 2, :2] = np.conj(coup)
        out[:, 2, 2] = vol * t.d
        second = t.v if model == "cfste" else t.v_rel
        out[:, 2, 2] += vol * np.einsum("ni,nk,ik->n", xi, xi, second)
        return out

    def _scaled(self, xi, model):
        s = 1.0 / np.sqrt(self.mass_diag)
        return self.dynamical_matrix(xi, model) * s[None, :, None] * s[None, None, :]

    @staticmethod
    def _signed_sqrt(lam):
        return np.sign(lam) * np.sqrt(np.abs(lam))

    def omega(self, xi, model: str = "cfis") -> np.ndarray:
        """omega (N, 3) rad/s of all branches at wave vectors xi (N, 2), sorted ascending:
        the roots of det(D_model(xi) - omega^2 M) = 0, model in DISPERSION_MODELS.

        A truncated form (GEC, CFSTE) can give omega^2 < 0 at short waves; that
        branch is returned as -sqrt(|omega^2|) (negative means imaginary).
        """
        lam = np.linalg.eigvalsh(self._scaled(xi, model))
        return self._signed_sqrt(lam)

    def modes(self, xi, model: str = "cfis") -> tuple[np.ndarray, np.ndarray]:
        """omega (N, 3) ascending and mode shapes (N, 3, 3) complex, columns = (u1, u2, th3)
        of each branch, normalised to unit M-norm with the largest component real."""
        lam, w = np.linalg.eigh(self._scaled(xi, model))
        vec = w / np.sqrt(self.mass_diag)[None, :, None]
        vec /= np.sqrt(np.einsum("nib,i,nib->nb", np.conj(vec), self.mass_diag, vec).real)[:, None, :]
        big = np.take_along_axis(vec, np.abs(vec).argmax(1)[:, None, :], 1)
        vec *= (np.abs(big) / big)
        return self._signed_sqrt(lam), vec

    @staticmethod
    def polar(xi, angle_deg: float) -> np.ndarray:
        """Wave vectors (N, 2) of magnitudes xi (N,) along angle_deg."""
        th = math.radians(angle_deg)
        return np.outer(np.asarray(xi, float), [math.cos(th), math.sin(th)])

    def omega_polar(self, xi, angle_deg: float, model: str = "cfis") -> np.ndarray:
        """omega (N, 3), ascending, at |xi| = xi (N,) rad/m along angle_deg."""
        return self.omega(self.polar(xi, angle_deg), model)

    def branches(self, xi, angle_deg: float, model: str = "cfis") -> dict[str, np.ndarray]:
        """omega of the p-, s- and r-branches along a ray, followed by mode continuity.

        xi (N,) must be ascending with small steps; labels are fixed at the
        smallest xi (r: the optical branch; p: the acoustic branch polarised
        most along the ray) and carried by maximum mode overlap.
        """
        xi = np.asarray(xi, float)
        order = np.argsort(xi)
        xs = xi[order]
        start = max(xs[0], 1e-6 * self.xi_zone_edge(angle_deg))
        w0, v0 = self.modes(self.polar([start], angle_deg), model)
        th = math.radians(angle_deg)
        along = np.abs(math.cos(th) * v0[0, 0] + math.sin(th) * v0[0, 1])
        r = int(np.argmax(np.abs(w0[0])))
        ac = [b for b in range(3) if b != r]
        p = max(ac, key=lambda b: along[b])
        s = [b for b in ac if b != p][0]
        labels = [p, s, r]
        ws, vs = self.modes(self.polar(xs, angle_deg), model)
        out = np.zeros((len(xs), 3))
        prev = v0[0][:, labels] * np.sqrt(self.mass_diag)[:, None]
        for n in range(len(xs)):
            cur = vs[n] * np.sqrt(self.mass_diag)[:, None]
            ov = np.abs(np.conj(prev).T @ cur)                              # (3 labels, 3 branches)
            pick = [-1, -1, -1]
            for _ in range(3):
                i, j = np.unravel_index(np.argmax(ov), ov.shape)
                pick[i] = j
                ov[i, :] = -1
                ov[:, j] = -1
            out[n] = ws[n, pick]
            prev = cur[:, pick]
        res = np.empty_like(out)
        res[order] = out
        return {b: res[:, i] for i, b in enumerate(BRANCHES)}

    # ------------------------------------------------------------------ long waves
    def acoustic_tensor(self, angle_deg) -> np.ndarray:
        """Effective (2, 2) acoustic tensors per unit volume, (len(angles), 2, 2):
        C(n) - Q(n) Q(n)^T / d with C_jl = n_i n_k c_ijkl, Q_j = q_jk n_k
        (the rotation eliminated statically, exact as xi -> 0)."""
        ang = np.radians(np.atleast_1d(np.asarray(angle_deg, float)))
        nvec = np.stack([np.cos(ang), np.sin(ang)], 1)
        t = self._tensors
        cmat = np.einsum("ni,nk,ijkl->njl", nvec, nvec, t.c)
        qv = nvec @ t.q.T
        return cmat - np.einsum("nj,nl->njl", qv, qv) / t.d

    def speeds(self, angles_deg) -> dict[str, np.ndarray]:
        """Long-wave p and s phase speeds (m/s) at each angle: lim omega/xi of the
        acoustic branches (identical for GEC, CFSTE, CFIS and PDS).  p is the faster."""
        lam = np.linalg.eigvalsh(self.acoustic_tensor(angles_deg)) / self.rho_eff
        sp = np.sqrt(np.clip(lam, 0.0, None))
        return {"p": sp[:, 1], "s": sp[:, 0]}

    def speeds_by_polarisation(self, angles_deg) -> dict[str, np.ndarray]:
        """Long-wave speeds labelled by polarisation: p = the quasi-longitudinal wave
        (polarised most along the ray), s = the quasi-transverse one.  Equal to
        :meth:`speeds` unless the transverse wave is the faster (e.g. h > k)."""
        ang = np.radians(np.atleast_1d(np.asarray(angles_deg, float)))
        lam, vec = np.linalg.eigh(self.acoustic_tensor(np.degrees(ang)))
        along = np.abs(np.cos(ang)[:, None] * vec[:, 0, :] + np.sin(ang)[:, None] * vec[:, 1, :])
        ip = np.argmax(along, 1)
        sp = np.sqrt(np.clip(lam, 0.0, None) / self.rho_eff)
        rows = np.arange(len(ang))
        return {"p": sp[rows, ip], "s": sp[rows, 1 - ip]}

    def speed_modes(self, angles_deg) -> dict[str, np.ndarray]:
        """Polarisations (N, 2) of the long-wave p and s waves."""
        lam, vec = np.linalg.eigh(self.acoustic_tensor(angles_deg))
        return {"p": vec[:, :, 1], "s": vec[:, :, 0]}

    @property
    def omega_spin(self) -> float:
        """omega of the r-branch at xi = 0 (Eq. 4.23): sqrt(D_33(0) / I33)."""
        return math.sqrt(self._tensors.d * self.volume / self.inertia[2])

    def omega_max(self, n: int = 64, model: str = "cfis") -> float:
        """Largest frequency of a model (default CFIS) over the Brillouin zone (sampled
        n x n, rad/s)."""
        recip = 2 * math.pi * np.linalg.inv(self.cell.lattice).T
        f = (np.arange(n) + 0.5) / n - 0.5
        g = np.stack(np.meshgrid(f, f, indexing="ij"), -1).reshape(-1, 2) @ recip
        return float(self.omega(g, model).max())
