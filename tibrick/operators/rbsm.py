"""RBSM operators of a :class:`~tibrick.geometry.model.Model` as block-sparse data.

* :func:`springs`: the contact springs, K with V = 1/2 u.K.u and forces -K u;
  per contact type the pair operator ``k ops_n + h ops_t`` (:func:`pair_basis`:
  Gauss quadrature of the contact energy, :mod:`tibrick.operators.contact`).
* :func:`dashpots`: the mortar dashpots (App. F), the same pair operator with
  (d, dbar): forces -C v.
* :func:`spin_damping`: the artificial rotational damping C33 = 2 zeta I33
  omega_spin on each body's spin (App. E), a diagonal (N, 3) coefficient.

Each is cached on the model; the Taichi force terms, the scipy.sparse
reference path (:mod:`tibrick.operators.assemble`) and the dt_crit estimate
all read these.
"""
from __future__ import annotations

import numpy as np

from ..geometry.model import Model
from .blocksparse import BlockSparse, from_pairs, pairs_digest
from .contact import pair_matrix


def pair_basis(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """(ops_n, ops_t), each (T, 6, 6): per contact type the in-plane pair operator over
    (uA1, uA2, thA3, uB1, uB2, thB3) for (kn, kt) = (1, 0) and (0, 1) (cached)."""
    if "pair_basis" not in model._cache:
        ops_n = np.array([pair_matrix(c, 1.0, 0.0, plane=True) for c in model.type_contacts]).reshape(-1, 6, 6)
        ops_t = np.array([pair_matrix(c, 0.0, 1.0, plane=True) for c in model.type_contacts]).reshape(-1, 6, 6)
        model._cache["pair_basis"] = (ops_n, ops_t)
    return model._cache["pair_basis"]


def pair_operators(model: Model, kn: float, kt: float) -> np.ndarray:
    """(T, 6, 6) the in-plane pair operator of each contact type for (kn, kt):
    kn ops_n + kt ops_t (the pair operator is linear in (kn, kt))."""
    ops_n, ops_t = pair_basis(model)
    return float(kn) * ops_n + float(kt) * ops_t


def _operator_key(kn: float, kt: float) -> tuple:
    """The model's in-memory cache entry of :func:`contact_operator`'s (kn, kt)."""
    return ("contact_operator", float(kn), float(kt))


def contacts_digest(model: Model) -> str:
    """:func:`~tibrick.operators.blocksparse.pairs_digest` of the model's contacts (cached):
    hashed once, for the disk cache's keys of its operators and of their dt_crit."""
    if "contacts_digest" not in model._cache:
        model._cache["contacts_digest"] = pairs_digest(model.n_bodies, model.contact_a, model.contact_b,
                                                       model.contact_type)
    return model._cache["contacts_digest"]


def contact_operator(model: Model, kn: float, kt: float) -> BlockSparse:
    """The sum over contacts of the pair operators for (kn, kt) (cached)."""
    key = _operator_key(kn, kt)
    if key not in model._cache:
        from .. import diskcache

        digest = contacts_digest(model) if diskcache.sized(model.n_bodies) else None
        model._cache[key] = from_pairs(model.n_bodies, model.contact_a, model.contact_b,
                                       model.contact_type, pair_operators(model, kn, kt), digest=digest)
    return model._cache[key]


def springs(model: Model) -> BlockSparse:
    """K: the contact springs (k, h) of the model."""
    return contact_operator(model, model.k, model.h)


def is_springs(model: Model, op) -> bool:
    """Whether ``op`` is :func:`springs` of the model, without building them (a PDS
    system asks: the springs of the ch. 4 wall, from the disk cache, took 40 ms)."""
    return op is not None and model._cache.get(_operator_key(model.k, model.h)) is op


def dashpots(model: Model, d: float, dbar: float) -> BlockSparse:
    """C: mortar dashpots (d, dbar) on every contact (App. F)."""
    return contact_operator(model, d, dbar)


def omega_spin(model: Model) -> float:
    """omega_spin of the model's periodic lattice (Eq. 4.23; rad/s), the scale of the
    rotational damping (App. E), from :class:`tibrick.theory.continuum.LatticeModel`."""
    if "omega_spin" not in model._cache:
        from ..geometry.lattice import unit_cell
        from ..theory.continuum import LatticeModel

        cell = unit_cell(model.pattern, model.shapes[0])
        model._cache["omega_spin"] = LatticeModel(cell, model.k, model.h, model.density).omega_spin
    return model._cache["omega_spin"]


def spin_damping(model: Model, zeta: float, omega_spin: float) -> np.ndarray:
    """(N, 3) diagonal damping coefficients: 2 zeta I33 omega_spin on theta3 (App. E)."""
    c = np.zeros((model.n_bodies, 3))
    c[:, 2] = 2.0 * float(zeta) * model.inertia * float(omega_spin)
    return c
