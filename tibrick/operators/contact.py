"""Contact energy -> stiffness (and dashpot) operators.  numpy; shared by every solver.

The relative displacement at a point rho = x_t t + x_s s of a contact face
(thesis Eq. 4.1, written with both arms so that half bricks need no special
case) is

    L(rho) = u_B + theta_B x (arm_B + rho) - u_A - theta_A x (arm_A + rho)
           = B(rho) . q,      q = (u_A, theta_A, u_B, theta_B)  (12,)

and the contact energy (Eq. 4.2 per unit area; Eq. 3.2 for a point spring) is

    V = 1/2 int L . D . L dA,   D = k n(x)n + h (t(x)t + s(x)s).

The pair matrix ``P = int B^T D B dA`` (12, 12) is computed by Gauss-Legendre
quadrature over the face (exact: the integrand is quadratic in rho), so it is
derived from the energy and never typed in.  V = 1/2 q.P.q, and the generalised
forces on the pair are -P.q.  Dashpots (App. F) use the same operator with
(d, dbar) in place of (k, h).

DOF order: 3D ``(u1, u2, u3, th1, th2, th3)`` per body; the 2D in-plane model
keeps ``(u1, u2, th3)`` (indices :data:`PLANE`).
"""
from __future__ import annotations

import numpy as np

from ..geometry.lattice import Contact

PLANE = np.array([0, 1, 5])                   # in-plane DOFs of one body in the 3D ordering
PLANE_PAIR = np.concatenate([PLANE, PLANE + 6])
_GAUSS = np.array([-1.0, 1.0]) / np.sqrt(3.0)  # 2-point Gauss-Legendre nodes on [-1, 1]


def skew(r) -> np.ndarray:
    """[r]x such that [r]x . w = r x w."""
    r = np.asarray(r, float)
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def strain_matrix(c: Contact, rho) -> np.ndarray:
    """B(rho) (3, 12): L(rho) = B . q (see module docstring)."""
    rho = np.asarray(rho, float)
    eye = np.eye(3)
    return np.hstack([-eye, skew(c.arm_a + rho), eye, -skew(c.arm_b + rho)])


def quadrature(c: Contact) -> list[tuple[np.ndarray, float]]:
    """[(rho (3,), weight)] integrating exactly any quadratic over the face."""
    if c.is_point:
        return [(np.zeros(3), 1.0)]
    w = c.area / 4.0
    return [(xt * c.half_t * c.t + xs * c.half_s * c.s, w) for xt in _GAUSS for xs in _GAUSS]


def pair_matrix(c: Contact, kn: float, kt: float, plane: bool = False) -> np.ndarray:
    """P (12, 12), or (6, 6) with ``plane=True``: symmetric PSD pair operator.

    kn, kt: normal and tangential stiffness per unit area (N/m^3) for a face,
    or point-spring constants (N/m) for a point contact.  Linear in (kn, kt).
    """
    dmat = kn * np.outer(c.n, c.n) + kt * (np.outer(c.t, c.t) + np.outer(c.s, c.s))
    p = np.zeros((12, 12))
    for rho, w in quadrature(c):
        b = strain_matrix(c, rho)
        p += w * b.T @ dmat @ b
    p = 0.5 * (p + p.T)
    return p[np.ix_(PLANE_PAIR, PLANE_PAIR)] if plane else p


def energy(p: np.ndarray, qa, qb) -> float:
    """Contact energy 1/2 q.P.q for body DOF vectors qa, qb (matching P's size)."""
    q = np.concatenate([np.asarray(qa, float), np.asarray(qb, float)])
    return 0.5 * float(q @ p @ q)


def forces(p: np.ndarray, qa, qb) -> tuple[np.ndarray, np.ndarray]:
    """Generalised forces (force, moment) on A and on B: -P.q split per body."""
    q = np.concatenate([np.asarray(qa, float), np.asarray(qb, float)])
    f = -p @ q
    m = len(f) // 2
    return f[:m], f[m:]


def thesis_blocks(c: Contact, kn: float, kt: float) -> dict[str, np.ndarray]:
    """The 3x3 blocks K, K^, K-, K= of Eq. 4.5 (bricks) / Eq. 3.3 (spheres).

    Read off the pair operator of a lattice contact (arm_b = -arm_a = -r), using
    the structure of Eq. 4.6:  force on A from gamma+ = K (u+ - u) - K^ (th+ + th),
    moment on A = K^T (u+ - u) - K- (th+ + th) - K= (th - th+).
    """
    if not np.allclose(c.arm_a, -c.arm_b):
        raise ValueError("thesis blocks are defined for lattice contacts with arm_b = -arm_a")
    p = pair_matrix(c, kn, kt)
    ua, ta, ub, tb = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
    return {
        "K": p[ub, ub].copy(),
        "K_hat": p[ua, tb].copy(),
        "K_bar": 0.5 * (p[ta, ta] + p[ta, tb]),
        "K_dbar": 0.5 * (p[ta, ta] - p[ta, tb]),
    }


def rigid_modes(c: Contact, plane: bool = False) -> np.ndarray:
    """(n_dof, n_rigid) rigid-body motions of the pair (columns), for tests.

    3D: 3 translations + 3 rotations about A's centre; 2D: u1, u2, th3.
    """
    xa, xb = np.zeros(3), c.offset
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        cols.append(np.concatenate([e, np.zeros(3), e, np.zeros(3)]))
    for k in range(3):
        w = np.zeros(3)
        w[k] = 1.0
        cols.append(np.concatenate([np.cross(w, xa), w, np.cross(w, xb), w]))
    m = np.array(cols).T
    if plane:
        m = m[PLANE_PAIR][:, [0, 1, 5]]
    return m
