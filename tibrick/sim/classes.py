"""Body classes: bodies that gather alike share one row of the device tables.

A regular wall has a few dozen distinct rows (interior bricks, each edge, each
corner, half bricks) among its N bodies, so per body the integrator reads one
int32 class besides its state, and the operator tables are tiny.  A class is a
distinct row of

    key_i = (flags_i, mass id_i, signature_i of every class-based term),

where a term's signature holds its block ids and neighbour offsets
(:meth:`tibrick.sim.terms.BlockSparseTerm.signature`).

:func:`dominant` picks the block signature (ignoring offsets) that covers most
free bodies; the integrator compiles its blocks in as constants (the fast
path).  If a single class covers at least ``min_share`` of the bodies, its
neighbour offsets become constants too.
"""
from __future__ import annotations

import numpy as np

from ..geometry.model import unique_rows

FIXED = 1          # class flags
PRESCRIBED = 2
FAST = 4           # a free class of the dominant signature (blocks compiled in)


def body_classes(flags: np.ndarray, mass_diag: np.ndarray, signatures) -> dict:
    """Compress bodies into classes.

    Args:
      flags: (N,) int FIXED | PRESCRIBED bits.
      mass_diag: (N, 3) (m, m, I33).
      signatures: per class-based term a tuple of (N,) and (N, k_j) int arrays, taken
        side by side (:meth:`~tibrick.sim.terms.BlockSparseTerm.signature`).

    Returns dict(cls (N,) int32, flags (Cl,) int32, rep (Cl,) a body of each class,
    mass_id (N,)).
    """
    n = len(flags)
    _, _, mass_id = unique_rows(np.asarray(mass_diag, float))
    _, rep, inv = unique_rows([np.asarray(flags, np.int64), mass_id]
                              + [np.asarray(p).reshape(n, -1) for s in signatures for p in s])
    return dict(cls=inv.astype(np.int32), flags=np.asarray(flags, np.int32)[rep].copy(), rep=rep,
                mass_id=mass_id)


def dominant(tab: dict, op_signatures, n_bodies: int, min_share: float = 0.5):
    """The fast path: (classes, rep body, static offsets) or None.

    Among free, unprescribed classes, the (mass, blocks) signature that covers most
    bodies; None if it covers less than ``min_share`` of them.  ``classes`` are the
    classes to flag FAST; when one class alone covers ``min_share`` it is the only
    one, and its offsets are static.  ``op_signatures``: per class-based term a
    callable giving the block ids of the bodies asked for
    (:meth:`~tibrick.sim.terms.BlockSparseTerm.op_signature`: here the classes'
    representatives only).
    """
    cls, flags, rep = tab["cls"], tab["flags"], tab["rep"]
    cnt = np.bincount(cls, minlength=len(flags))
    free = np.flatnonzero(flags == 0)
    if len(free) == 0:
        return None
    cols = [tab["mass_id"][rep[free]][:, None]] + [
        np.asarray(s(rep[free])).reshape(len(free), -1) for s in op_signatures]
    sig = np.column_stack(cols)
    _, inv = np.unique(sig, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    share = np.bincount(inv, weights=cnt[free])
    best = int(np.argmax(share))
    if share[best] < min_share * n_bodies:
        return None
    classes = free[inv == best]
    big = classes[np.argmax(cnt[classes])]
    if cnt[big] >= min_share * n_bodies:
        return np.array([big]), int(rep[big]), True
    return classes, int(rep[classes[0]]), False
