"""The rotation-damped continuum of a brick lattice (thesis Sec. 6.1, Eq. 6.1-6.9).

Start (the lattice's own tensors, :class:`tibrick.theory.continuum.LatticeModel`;
c[i, j, k, l] with i, k spatial and j, l translational, q[j, k] = q_{jk3}):

    rho u_j''  = d_i (c_ijkl u_{l,k}) - q_jk theta_{,k}                   (6.1)
    (I/V) theta'' = q_jk u_{j,k} - d theta                                (6.2)

Eq. 6.2 prints "v_33 theta"; it is d_33 (Eq. 6.4, 4.10).  CFSTE's
div(v grad theta) is dropped, as in Eq. 6.2: keeping it makes G depend on the
wave vector, 1/(d + xi.v.xi - omega^2 I/V), and adds O(xi^4) terms (u_{,ijkl})
to the u-equation that a PDS with piecewise-constant gradients cannot carry;
to second order in xi the u-equation below is exact.

**Elimination of theta** (time Fourier transform, F(omega) = int f e^{-i omega t}
dt, so d/dt <-> i omega):

    Theta = G(omega) q_jk U_{j,k},   G(omega) = 1 / (d - omega^2 I/V)     (6.3, 6.4)
    G'(omega) = 2 omega (I/V) G^2  (> 0 for omega > 0).

G is real on the real axis: eliminated exactly, theta gives a lossless,
frequency-dependent stiffness c - q(x)q G(omega).  Eq. 6.5-6.7 expand G to
first order about omega0 > 0 and map omega U -> -i u-dot, which leaves the
imaginary coefficient of Eq. 6.7; no real equation has one (the sign of that i
flips with the Fourier convention, and the expansion, not being even in
omega, is not the transform of a real response).  Eq. 6.8 replaces it by a
real one.  That is a modelling step (the hypothesis that energy passed to
theta is lost), not an identity, and its sign is fixed by requiring that the
result dissipate:

    theta = a q_jk u_{j,k} + b q_jk u-dot_{j,k},
    a = G0 - omega0 G0' = (1 - 3 r^2) / (d (1 - r^2)^2),
    b = -G0'            = -2 r / (omega_spin d (1 - r^2)^2),     r = omega0 / omega_spin,

with omega_spin^2 = d V / I.  Substituted into Eq. 6.1 (q_jk d_k(q_lm u_{l,m})
= d_i(q_ji q_lk u_{l,k}) for uniform q):

    rho u_j'' = d_i (C_ijkl u_{l,k}) + d_i (C^_ijkl u-dot_{l,k})           (6.9)
    Q_ijkl = q_ji q_lk                (i, k spatial; j, l translational)
    C(omega0)  = c - a Q  = C(0) + r^2 (1 + r^2) / (d (1 - r^2)^2) Q
    C^(omega0) = -b Q    = G0' Q,     C(0) = c - Q / d.

The dissipation rate is int u-dot_{j,i} C^_ijkl u-dot_{l,k} dV = int G0'
(q : grad u-dot)^2 dV >= 0: C^ is a viscosity of rank one (it damps only the
strain q : grad u that drives theta).  Eq. 6.8 and 6.9 print exactly this sign.
An independent route gives the same sign: a rotational dashpot eta theta-dot
in Eq. 6.2 makes G = 1/(d - omega^2 I/V + i omega eta/V) and
Im(c - Q G) = omega Q (eta/V)|G|^2, i.e. a viscosity +(eta/V)|G|^2 Q
(tests/test_damped.py).

**Positive definiteness.** C acts on the full gradient u_{l,k} (4 components,
rotation included: the translation-only model has no theta to carry a rigid
rotation).  C(0) is the static condensation of theta: positive semidefinite,
its null space the rigid rotation u_{1,2} = -u_{2,1} (with theta = the rotation
the lattice energy vanishes).  For 0 < r < 1 the added r^2(1+r^2)/(d(1-r^2)^2) Q
is >= 0 and q : (rotation) = d theta != 0, so C(omega0) is positive definite;
the price is that a rigid rotation is no longer free (it costs
r^2(1+r^2)/(1-r^2)^2 d theta^2 / 2 per volume).  :func:`check` tells both.

All functions take a :class:`~tibrick.theory.continuum.LatticeModel` and omega0
in rad/s or its ratio r to omega_spin; nothing here draws or imports tibrick.sim.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

#: omega0 / omega_spin must stay below this (G, G' are singular at omega_spin)
from ..vocab import OMEGA0_RATIO_MAX as RATIO_MAX  # noqa: E402 - the one definition


# ---------------------------------------------------------------------------- transfer function
def inertia_per_volume(lattice) -> float:
    """I33 / V (kg/m): the rotational inertia density of Eq. 6.2."""
    return float(lattice.inertia[2] / lattice.volume)


def transfer(lattice, omega) -> np.ndarray:
    """G(omega) = 1 / (d_33 - omega^2 I33/V) (Eq. 6.4), 1/Pa; omega in rad/s (any shape)."""
    w = np.asarray(omega, float)
    return 1.0 / (lattice.tensors.d - w * w * inertia_per_volume(lattice))


def transfer_derivative(lattice, omega) -> np.ndarray:
    """G'(omega) = dG/domega = 2 omega (I33/V) G(omega)^2 (1/(Pa rad/s)); >= 0 for omega >= 0."""
    w = np.asarray(omega, float)
    return 2.0 * w * inertia_per_volume(lattice) * transfer(lattice, w) ** 2


def omega0_of(lattice, ratio: float) -> float:
    """omega0 = ratio * omega_spin (rad/s)."""
    return float(ratio) * lattice.omega_spin


def rotation_coefficients(lattice, omega0: float) -> tuple[float, float]:
    """(a, b) of theta ~ a q:grad u + b q:grad u-dot (Eq. 6.8, sign settled):
    a = G0 - omega0 G0' (1/Pa), b = -G0' (s/Pa)."""
    g, dg = float(transfer(lattice, omega0)), float(transfer_derivative(lattice, omega0))
    return g - omega0 * dg, -dg


# ---------------------------------------------------------------------------- tensors
def coupling_tensor(lattice) -> np.ndarray:
    """Q (2, 2, 2, 2), Q_ijkl = q_ji q_lk (i, k spatial; j, l translational), Pa^2."""
    q = np.asarray(lattice.tensors.q, float)
    return np.einsum("ji,lk->ijkl", q, q)


def stiffness(lattice, omega0: float) -> np.ndarray:
    """C(omega0) (2, 2, 2, 2) Pa = c - (G0 - omega0 G0') Q (Eq. 6.9)."""
    a, _ = rotation_coefficients(lattice, omega0)
    return np.asarray(lattice.tensors.c, float) - a * coupling_tensor(lattice)


def damping_tensor(lattice, omega0: float) -> np.ndarray:
    """C-hat(omega0) (2, 2, 2, 2) Pa s = G0' Q (Eq. 6.9): the viscosity of
    rho u'' = div(C : grad u) + div(C-hat : grad u-dot)."""
    return float(transfer_derivative(lattice, omega0)) * coupling_tensor(lattice)


def static_stiffness(lattice) -> np.ndarray:
    """C(0) = c - Q / d (2, 2, 2, 2): theta statically condensed out of CFSTE's energy."""
    return np.asarray(lattice.tensors.c, float) - coupling_tensor(lattice) / lattice.tensors.d


def tensor_matrix(t) -> np.ndarray:
    """(4, 4) matrix of a (2, 2, 2, 2) tensor T[i, j, k, l] in the gradient
    z = (G11, G12, G21, G22), G_jk = u_{j,k}: M[2j+i, 2l+k] = T[i, j, k, l], so the
    energy density is 1/2 z.M.z (the order of :func:`tibrick.operators.pds.material`)."""
    t = np.asarray(t, float)
    m = np.zeros((4, 4))
    for i in range(2):
        for j in range(2):
            for k in range(2):
                for l in range(2):
                    m[2 * j + i, 2 * l + k] = t[i, j, k, l]
    return m


#: z of the rigid rotation u = theta e3 x x (G12 = -theta, G21 = theta), unit norm
ROTATION = np.array([0.0, -1.0, 1.0, 0.0]) / math.sqrt(2.0)


@dataclass(frozen=True)
class StiffnessCheck:
    """Eigen-analysis of the 4 x 4 C(omega0) on the full gradient u_{l,k}.

    ratio: omega0 / omega_spin; eigenvalues (4,) ascending (Pa);
    positive_definite: lambda_min > rtol * lambda_max;
    semidefinite_rotation_only: lambda_min >= -rtol * lambda_max and every
      eigenvector of a (near) zero eigenvalue is the rigid rotation (the state of C(0));
    rotation_energy: ROTATION.C.ROTATION (Pa): what a rigid rotation costs.
    """

    ratio: float
    eigenvalues: np.ndarray
    positive_definite: bool
    semidefinite_rotation_only: bool
    rotation_energy: float


def check(lattice, ratio: float, rtol: float = 1e-9) -> StiffnessCheck:
    """Is C(ratio * omega_spin) positive definite on the full gradient (4 x 4)?"""
    m = tensor_matrix(stiffness(lattice, omega0_of(lattice, ratio)))
    lam, vec = np.linalg.eigh(0.5 * (m + m.T))
    tol = rtol * np.abs(lam).max()
    pd = bool(lam[0] > tol)
    zero = np.abs(lam) <= tol
    rot_only = bool(lam[0] >= -tol and zero.sum() <= 1
                    and (not zero.any() or abs(abs(vec[:, zero][:, 0] @ ROTATION) - 1) < 1e-6))
    return StiffnessCheck(ratio=float(ratio), eigenvalues=lam, positive_definite=pd,
                          semidefinite_rotation_only=rot_only, rotation_energy=float(ROTATION @ m @ ROTATION))


def is_positive_definite(lattice, ratio: float, rtol: float = 1e-9) -> bool:
    """True when C(ratio * omega_spin) is positive definite on the full gradient u_{l,k}.
    False at ratio = 0 (C(0) is only semidefinite: the rigid rotation is free)."""
    return check(lattice, ratio, rtol).positive_definite


def refusal(lattice, ratio: float) -> str | None:
    """Why ``damping.omega0_ratio = ratio`` cannot be run, or None.

    Refused: ratio outside [0, RATIO_MAX] (G undefined at 1; within 2 % of it
    C-hat grows as 1/(1 - r^2)^2), or 0 < ratio with C(omega0) not positive
    definite.  ratio = 0 means no C-hat (G'(0) = 0) and C(0) may keep its
    rigid-rotation null mode."""
    r = float(ratio)
    if not (math.isfinite(r) and 0.0 <= r <= RATIO_MAX):
        return (f"omega0_ratio = {ratio!r} must be in [0, {RATIO_MAX:g}]: G(omega0) and G'(omega0) are "
                f"singular at omega0 = omega_spin = {lattice.omega_spin:.6g} rad/s")
    chk = check(lattice, r)
    if r > 0 and not chk.positive_definite:
        return (f"omega0_ratio = {r:g}: C(omega0) is not positive definite (eigenvalues "
                f"{', '.join(f'{x:.3g}' for x in chk.eigenvalues)} Pa)")
    if r == 0 and not chk.semidefinite_rotation_only:
        return f"C(0) has a null space beyond the rigid rotation (eigenvalues {chk.eigenvalues})"
    return None


def positive_definite_ratios(lattice, ratios=None) -> np.ndarray:
    """The ratios (default 0..RATIO_MAX, 197 points) where C(omega0) is positive definite."""
    rs = np.linspace(0.0, RATIO_MAX, 197) if ratios is None else np.asarray(ratios, float)
    return np.array([r for r in rs if is_positive_definite(lattice, r)])


def omega0_limits(lattice) -> dict[str, float]:
    """omega_spin, omega0_max = RATIO_MAX omega_spin (rad/s), and the ratio 1/sqrt(3)
    where a = 0 (C(omega0) = c: below it C < c, above it C > c)."""
    return {"omega_spin": lattice.omega_spin, "omega0_max": RATIO_MAX * lattice.omega_spin,
            "ratio_max": RATIO_MAX, "ratio_c_equals_c": 1.0 / math.sqrt(3.0)}


# ---------------------------------------------------------------------------- waves
def acoustic_tensors(lattice, ratio: float, angles_deg) -> tuple[np.ndarray, np.ndarray]:
    """(K, D) (len(angles), 2, 2): n_i n_k C_ijkl and n_i n_k C^_ijkl (Pa, Pa s)."""
    ang = np.radians(np.atleast_1d(np.asarray(angles_deg, float)))
    n = np.stack([np.cos(ang), np.sin(ang)], 1)
    w0 = omega0_of(lattice, ratio)
    k = np.einsum("ni,nk,ijkl->njl", n, n, stiffness(lattice, w0))
    d = np.einsum("ni,nk,ijkl->njl", n, n, damping_tensor(lattice, w0))
    return k, d


def speeds(lattice, ratio: float, angles_deg) -> dict[str, np.ndarray]:
    """Long-wave p (faster) and s speeds (m/s) of rho u'' = div(C(omega0) : grad u);
    at ratio 0 they are LatticeModel.speeds (CFSTE's, theta condensed)."""
    k, _ = acoustic_tensors(lattice, ratio, angles_deg)
    lam = np.linalg.eigvalsh(k) / lattice.rho_eff
    sp = np.sqrt(np.clip(lam, 0.0, None))
    return {"p": sp[:, 1], "s": sp[:, 0]}


def relaxation_times(lattice, ratio: float, angles_deg) -> dict[str, np.ndarray]:
    """tau (s) of the long-wave p and s modes: Q.D.Q / Q.K.Q of each mode Q of K.
    A long wave of frequency omega decays as exp(-omega^2 tau t / 2): damping
    ratio zeta = omega tau / 2, proportional to frequency (a Kelvin-Voigt viscosity)."""
    k, d = acoustic_tensors(lattice, ratio, angles_deg)
    lam, vec = np.linalg.eigh(k)
    tau = np.einsum("nib,nij,njb->nb", vec, d, vec) / lam
    return {"p": tau[:, 1], "s": tau[:, 0]}


def quadratic_eigenvalues(m, dmp, k) -> np.ndarray:
    """lambda (N, 2n) of det(lambda^2 M + lambda D + K) = 0 for batches (N, n, n)
    (M positive definite), sorted by Im then Re.  A solution is Q e^{lambda t};
    with omega = -i lambda it solves (-omega^2 M + i omega D + K) Q = 0 (e^{i omega t}),
    Im omega = -Re lambda the decay rate."""
    m, dmp, k = (np.asarray(x, complex) for x in (m, dmp, k))
    if m.ndim == 2:
        m, dmp, k = m[None], dmp[None], k[None]
    n_b, n = m.shape[0], m.shape[1]
    minv = np.linalg.inv(m)
    top = np.concatenate([np.zeros((n_b, n, n), complex), np.repeat(np.eye(n)[None], n_b, 0)], 2)
    bot = np.concatenate([-minv @ k, -minv @ dmp], 2)
    lam = np.linalg.eigvals(np.concatenate([top, bot], 1))
    order = np.lexsort((lam.real, np.round(lam.imag, 12)), axis=-1)
    return np.take_along_axis(lam, order, -1)


def continuum_bloch(lattice, ratio: float, xi) -> np.ndarray:
    """lambda (N, 4) of a plane wave Q e^{i xi.x + lambda t} of Eq. 6.9 (per cell:
    M = m I, K = V xi_i xi_k C_ijkl, D = V xi_i xi_k C^_ijkl); xi (N, 2) rad/m."""
    xi = np.atleast_2d(np.asarray(xi, float))
    w0 = omega0_of(lattice, ratio)
    v = lattice.volume
    k = v * np.einsum("ni,nk,ijkl->njl", xi, xi, stiffness(lattice, w0))
    d = v * np.einsum("ni,nk,ijkl->njl", xi, xi, damping_tensor(lattice, w0))
    m = np.repeat((lattice.mass * np.eye(2))[None], len(xi), 0)
    return quadratic_eigenvalues(m, d, k)
