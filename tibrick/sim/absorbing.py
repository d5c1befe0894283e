"""Absorbing edges (``boundary.<edge> = "absorbing"``): a damping term that lets waves leave.

Two absorbers, both a per-body viscous force -C v with a diagonal C (one 3x3
block per body, zero off the diagonal), run as an explicit "damping" term
(:class:`~tibrick.sim.terms.BlockSparseTerm` named ``"absorbing"``): its
dissipated energy is ``energy()["dissipated_absorbing"]`` and
:meth:`~tibrick.sim.system.System.dt_crit` accounts for it.

* ``"viscous"`` (Lysmer-Kuhlemeyer): dashpots to the ground on the edge's own
  bodies, c_n = rho c_p A along the edge normal and c_t = rho c_s A along the
  edge, with rho the lattice's mass per volume, c_p and c_s its long-wave speeds
  along the normal (:meth:`tibrick.theory.continuum.LatticeModel.speeds_by_polarisation`,
  0 deg for left/right, 90 deg for bottom/top) and A = the body's length along
  the edge x the thickness.  It is exact for a continuum at normal incidence;
  on the lattice the edge body carries a whole cell's mass where the matched
  impedance wants half of it, which reflects ~tan(xi a / 2): 16 % at ten bodies
  per wavelength in a chain (docs/boundaries.md has the wall's figures).
* ``"layer"`` (default): a graded, mass-proportional damping layer of
  ``layer`` bodies, rate eta(d) = eta_max (1 - d / L)^2 on (m, m, I33) of each
  body whose centre lies a depth d < L = layer x (the body size along the
  normal) inside the edge's face, with eta_max = ETA_LAYER c_p / L; the
  outermost bodies carry the viscous dashpots as well, so what is left of a
  wave when it reaches the face leaves through them.  A corner body in two
  layers takes the larger rate.

:meth:`~tibrick.sim.system.System.dt_crit` bounds the step with the largest rate
of M^-1 C (the edge dashpots' c_p / (2 a1) plus eta_max) beside omega_max, taken
separately and so conservatively: on the thesis ch.4 wall dt_crit goes from 8.86 us
to 5.84 us with the default layer (8.87 us to 5.69 us with the viscous edges alone
on scenes/wall_with_window.toml).
"""
from __future__ import annotations

import numpy as np

from ..operators.blocksparse import BlockSparse
from ..vocab import ABSORBERS, EDGES
from .terms import BlockSparseTerm

#: eta_max L / c_p of the layer: the round trip through the layer damps a wave by
#: exp(-ETA_LAYER / 3) in amplitude (the integral of the quadratic ramp), and the
#: ramp's own reflection stays small while eta_max is of the order of the wave's omega
ETA_LAYER = 12.0

_NORMAL = {"left": 0, "right": 0, "bottom": 1, "top": 1}
_ANGLE = {0: 0.0, 1: 90.0}


def _speeds(lattice, axis: int) -> tuple[float, float]:
    sp = lattice.speeds_by_polarisation([_ANGLE[axis]])
    return float(sp["p"][0]), float(sp["s"][0])


def _face_depth(model, edge: str) -> np.ndarray:
    """(N,) the depth of each body centre inside the face of ``edge`` (m)."""
    ax = _NORMAL[edge]
    x, hb = model.x[:, ax], model.half[:, ax]
    if edge in ("left", "bottom"):
        return x - float((x - hb).min())
    return float((x + hb).max()) - x


def coefficients(model, lattice, edges, absorber: str = "layer", layer: int = 20,
                 dashpots: bool = True) -> np.ndarray:
    """(N, 3) the diagonal of C (N s/m on u1, u2; N m s on theta3) for the absorbing
    ``edges`` of ``model`` (see the module docstring); ``dashpots`` False leaves the
    layer's outermost dashpots out (how docs/boundaries.md measures what they add)."""
    if absorber not in ABSORBERS:
        raise ValueError(f"absorber {absorber!r}; allowed: {', '.join(ABSORBERS)}")
    edges = tuple(edges)
    for e in edges:
        if e not in EDGES or e not in model.edges:
            raise ValueError(f"edge {e!r}: the model has no such edge ({', '.join(model.edges)})")
    n = model.n_bodies
    coef = np.zeros((n, 3))
    rho = float(lattice.rho_eff)
    thick = 2.0 * model.half[:, 2]
    rate = np.zeros(n)
    for e in edges:
        ax = _NORMAL[e]
        cp, cs = _speeds(lattice, ax)
        if absorber == "layer":
            size = 2.0 * float(np.median(model.half[:, ax]))
            L = layer * size
            d = _face_depth(model, e)
            eta = ETA_LAYER * cp / L * np.clip(1.0 - d / L, 0.0, None) ** 2
            rate = np.maximum(rate, eta)
        if absorber == "layer" and not dashpots:
            continue
        b = model.edge_bodies(e)
        area = 2.0 * model.half[b, 1 - ax] * thick[b]
        coef[b, ax] += rho * cp * area
        coef[b, 1 - ax] += rho * cs * area
    if absorber == "layer":
        coef += rate[:, None] * model.mass_diag()
    coef[model.fixed] = 0.0
    return coef


def operator(coef: np.ndarray) -> BlockSparse:
    """The diagonal C of ``coef`` (N, 3) as a :class:`BlockSparse` (no cross blocks;
    equal rows share one diagonal block)."""
    coef = np.asarray(coef, float)
    n = len(coef)
    vals, inv = np.unique(coef, axis=0, return_inverse=True)
    diag = np.zeros((len(vals), 3, 3))
    diag[:, [0, 1, 2], [0, 1, 2]] = vals
    return BlockSparse(col=np.full((n, 1), -1, np.int64), cross_id=np.full((n, 1), -1, np.int32),
                       cross=np.zeros((1, 3, 3)), diag_id=inv.reshape(-1).astype(np.int32), diag=diag)


def absorbing_term(model, lattice, edges, absorber: str = "layer", layer: int = 20,
                   dashpots: bool = True) -> BlockSparseTerm:
    """The "damping" term ``"absorbing"`` of the absorbing ``edges``."""
    return BlockSparseTerm(operator(coefficients(model, lattice, edges, absorber, layer, dashpots)),
                           "damping", "absorbing")
