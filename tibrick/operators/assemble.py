"""The scipy.sparse reference path: global matrices from the model's contact operators.

Everything here is assembled from the same per-type operators that the Taichi
kernels gather (:func:`tibrick.operators.rbsm.pair_operators`), so the two paths can
be compared entry for entry.  DOF order: ``3 i + (u1, u2, theta3)``.

* :func:`stiffness_matrix`, :func:`damping_matrix` (CSR, 3N x 3N), :func:`mass_vector`;
* :func:`dt_crit`: 2 / omega_max of the free DOFs, omega_max^2 the largest
  eigenvalue of M^-1 K, by Lanczos on M^-1/2 K M^-1/2 (CSR, free DOFs);
* :func:`static_solve`: K u = f on the free DOFs (the "release" excitation).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from ..errors import InputError, NumericalError
from ..geometry.model import Model
from .rbsm import omega_spin as _omega_spin, pair_operators, spin_damping


def _assemble_blocks(model: Model, ops: np.ndarray) -> sp.bsr_matrix:
    """Sum of the per-contact (6, 6) operators as a 3x3-block matrix (BSR).

    Each contact c = (a, b, type) adds its four 3x3 blocks P_AA, P_AB, P_BA, P_BB at
    block positions (a, a), (a, b), (b, a), (b, b).
    """
    m = model.n_bodies
    a, b, t = model.contact_a, model.contact_b, model.contact_type
    if m == 0:
        return sp.bsr_matrix((0, 0), blocksize=(3, 3))
    blk = ops.reshape(-1, 2, 3, 2, 3).transpose(0, 1, 3, 2, 4).reshape(-1, 4, 9)  # AA, AB, BA, BB
    # diagonal blocks: a sum over contacts, by bincount
    diag = np.zeros((m, 9))
    for k in range(9):
        diag[:, k] = (np.bincount(a, weights=blk[t, 0, k], minlength=m)
                      + np.bincount(b, weights=blk[t, 3, k], minlength=m))
    rows = np.concatenate([np.arange(m), a, b])
    cols = np.concatenate([np.arange(m), b, a])
    data = np.concatenate([diag, blk[t, 1], blk[t, 2]])
    key = rows * m + cols
    order = np.argsort(key, kind="stable")
    key, data = key[order], data[order]
    first = np.concatenate([[True], key[1:] != key[:-1]])
    if not first.all():                       # several contacts between one pair of bodies
        start = np.flatnonzero(first)
        data = np.add.reduceat(data, start, axis=0)
        key = key[start]
    brow, bcol = key // m, key % m
    indptr = np.concatenate([[0], np.cumsum(np.bincount(brow, minlength=m))])
    return sp.bsr_matrix((data.reshape(-1, 3, 3), bcol, indptr), shape=(3 * m, 3 * m))


def _assemble(model: Model, ops: np.ndarray) -> sp.csr_matrix:
    """:func:`_assemble_blocks` as CSR."""
    return _assemble_blocks(model, ops).tocsr()


def stiffness_matrix(model: Model, kn: float | None = None, kt: float | None = None) -> sp.csr_matrix:
    """K (3N, 3N) CSR, symmetric PSD: V = 1/2 u.K.u, elastic forces -K u (all bodies,
    fixed ones included: restrict to :meth:`Model.free_dofs` for the dynamics)."""
    key = ("K", kn, kt)
    if key not in model._cache:
        model._cache[key] = _assemble(model, pair_operators(model, model.k if kn is None else kn,
                                                            model.h if kt is None else kt))
    return model._cache[key]


def damping_matrix(model: Model, d: float | None = None, dbar: float | None = None,
                   rotational_zeta: float = 0.0, omega_spin: float | None = None) -> sp.csr_matrix:
    """C (3N, 3N): mortar dashpots (d, dbar) (App. F; default the model's) plus the
    rotational damping C33 = 2 zeta I33 omega_spin on every body's spin (App. E)."""
    d0, db0 = model.dashpot
    c = _assemble(model, pair_operators(model, d0 if d is None else d, db0 if dbar is None else dbar))
    if rotational_zeta:
        ws = _omega_spin(model) if omega_spin is None else float(omega_spin)
        c = (c + sp.diags(spin_damping(model, rotational_zeta, ws).reshape(-1))).tocsr()
    return c


def mass_vector(model: Model) -> np.ndarray:
    """(3N,) lumped masses (m, m, I33) per body."""
    return model.mass_vector()


def _start_vector(model: Model, free: np.ndarray, s: np.ndarray) -> np.ndarray:
    """A Lanczos start vector rich in the top of the spectrum: the periodic lattice's
    highest Bloch mode (from :class:`tibrick.theory.continuum.LatticeModel`) under a smooth
    envelope over the packing, plus a little noise.  The top of a lattice spectrum
    is clustered, and from a random vector Lanczos needs ~sqrt(N) steps to reach it."""
    rng = np.random.default_rng(0)
    noise = rng.standard_normal(len(free))
    try:
        from scipy.optimize import minimize

        from ..theory.continuum import LatticeModel
        from ..geometry.lattice import unit_cell

        lm = LatticeModel(unit_cell(model.pattern, model.shapes[0]), model.k, model.h, model.density)
        recip = 2 * math.pi * np.linalg.inv(lm.cell.lattice).T
        g = np.stack(np.meshgrid(*(np.arange(32) / 32 - 0.5,) * 2, indexing="ij"), -1).reshape(-1, 2) @ recip
        xi0 = g[np.argmax(lm.omega(g)[:, -1])]
        res = minimize(lambda z: -lm.omega(z[None])[0, -1], xi0, method="Nelder-Mead",
                       options=dict(xatol=1e-9 * np.abs(recip).max(), fatol=1e-13 * lm.omega(xi0[None]).max()))
        _, q = lm.modes(res.x[None])
        x = model.x
        lo, hi = x.min(axis=0), x.max(axis=0)
        span = np.maximum(hi - lo, model.scale)
        env = np.prod(np.sin(np.pi * (x - lo + 0.02 * span) / (1.04 * span)), axis=1)
        u = env[:, None] * np.real(q[0][:, -1][None, :] * np.exp(1j * (x @ res.x))[:, None])
        v = u.reshape(-1)[free] / s
        nv = np.linalg.norm(v)
        if nv > 0 and np.isfinite(nv):
            return v / nv + 1e-3 * noise / np.linalg.norm(noise)
    except (ValueError, np.linalg.LinAlgError):   # not a lattice pattern: no Bloch mode
        pass
    return noise


def _lanczos_max(a: sp.csr_matrix, v: np.ndarray, tol: float, maxiter: int) -> float:
    """Largest eigenvalue of symmetric ``a`` by plain Lanczos (no reorthogonalisation:
    the extreme Ritz value is unaffected by the loss of orthogonality), stopped when it
    grows by less than ``tol`` (relative) over 10 steps."""
    from scipy.linalg import eigvalsh_tridiagonal

    v = v / np.linalg.norm(v)
    v_old = np.zeros_like(v)
    alpha, beta = [], []
    b = 0.0
    theta_old = -math.inf
    for j in range(min(maxiter, a.shape[0])):
        w = a @ v
        al = float(w @ v)
        w -= al * v + b * v_old
        alpha.append(al)
        b = float(np.linalg.norm(w))
        if (j + 1) % 10 == 0 or b == 0.0:
            theta = float(eigvalsh_tridiagonal(np.array(alpha), np.array(beta), select="i",
                                               select_range=(j, j))[0])
            if b == 0.0 or theta - theta_old <= tol * abs(theta):
                return theta
            theta_old = theta
        beta.append(b)
        v_old, v = v, w / b
    return float(eigvalsh_tridiagonal(np.array(alpha), np.array(beta[:len(alpha) - 1]))[-1])


def omega_max(model: Model, tol: float = 1e-8, maxiter: int = 5000) -> float:
    """Largest natural frequency (rad/s) of the free DOFs (fixed bodies held).

    omega_max^2 is the largest eigenvalue of M^-1/2 K M^-1/2 (free DOFs): dense for
    small models, else Lanczos from a lattice-informed start vector, stopped when the
    Ritz value grows by less than ``tol`` (relative) over 10 steps.
    """
    key = ("omega_max", tol)
    if key not in model._cache:
        model._cache[key] = omega_max_of(stiffness_matrix(model), model, tol, maxiter)
    return model._cache[key]


def omega_max_of(k: sp.spmatrix, model: Model, tol: float = 1e-8, maxiter: int = 5000) -> float:
    """Largest natural frequency (rad/s) of a stiffness matrix ``k`` (3N, 3N) with the
    model's masses on its free DOFs: :func:`omega_max` for any sum of terms (not cached)."""
    free = model.free_dofs()
    if len(free) == 0:
        raise InputError("every body is fixed: the model has no free DOF")
    s = 1.0 / np.sqrt(model.mass_vector()[free])
    a = sp.csr_matrix(k, copy=True)             # scaled in place below
    if len(free) < a.shape[0]:
        a = a[free][:, free].tocsr()
    rows = np.repeat(np.arange(a.shape[0]), np.diff(a.indptr))
    a.data *= s[rows] * s[a.indices]
    a.eliminate_zeros()
    if a.shape[0] <= 600:
        lam = float(np.linalg.eigvalsh(a.toarray()).max())
    else:
        lam = _lanczos_max(a, _start_vector(model, free, s), tol, maxiter)
    return math.sqrt(max(lam, 0.0))


def dt_crit(model: Model, tol: float = 1e-8) -> float:
    """Critical time step 2 / omega_max of (undamped) velocity Verlet (s).

    omega_max^2 is the largest eigenvalue of M^-1 K over the free DOFs (see
    :func:`omega_max`; good to about ``tol``).  Cached on the model.
    """
    w = omega_max(model, tol)
    if w == 0.0:
        return math.inf
    return 2.0 / w


def static_solve(model: Model, f: np.ndarray, fixed: np.ndarray | None = None,
                 stiffness=None) -> np.ndarray:
    """Displacements u (N, 3) with K u = f on the free DOFs and u = 0 on fixed bodies.

    Args:
      f: (N, 3) generalised loads (force 1, force 2, moment 3), or (3N,).
      fixed: (N,) bool bodies held; default the model's.
      stiffness: K (3N, 3N) sparse; default the model's RBSM springs.

    Raises:
      InputError: no body is held (K is singular: the rigid motions are free).
      NumericalError: the system is singular anyway (e.g. a free cluster).
    """
    fixed = model.fixed if fixed is None else np.asarray(fixed, bool)
    if not fixed.any():
        raise InputError("static solve needs at least one fixed edge: with every body free "
                         "the stiffness matrix is singular (rigid-body motions)")
    f = np.asarray(f, dtype=float).reshape(-1)
    if f.shape[0] != model.n_dof:
        raise InputError(f"load has {f.shape[0]} entries, the model has {model.n_dof} DOFs")
    free = np.flatnonzero(np.repeat(~fixed, 3))
    k = (stiffness_matrix(model) if stiffness is None else sp.csr_matrix(stiffness))[free][:, free].tocsc()
    import scipy.sparse.linalg as spla         # here: 0.13 s of import a run without a static solve skips

    try:
        lu = spla.splu(k, permc_spec="COLAMD")
        uf = lu.solve(f[free])
    except RuntimeError as e:   # "Factor is exactly singular"
        raise NumericalError(f"static solve: the stiffness matrix of the free DOFs is singular ({e})") from e
    res = np.linalg.norm(k @ uf - f[free])
    if not np.all(np.isfinite(uf)) or res > 1e-6 * max(np.linalg.norm(f[free]), 1e-300):
        raise NumericalError(f"static solve: the stiffness matrix of the free DOFs is singular "
                             f"or ill-conditioned (relative residual {res / max(np.linalg.norm(f), 1e-300):.2e})")
    u = np.zeros(model.n_dof)
    u[free] = uf
    return u.reshape(-1, 3)
