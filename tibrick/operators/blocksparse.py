"""Block-sparse linear operators over bodies (numpy data): :class:`BlockSparse`.

An operator A acts on the per-body generalised coordinates q (N, 3) as

    (A q)_i = D[diag_id[i]] q_i + sum_s X[cross_id[i, s]] q_{col[i, s]},     s < ns,

with 3x3 blocks.  Row i has ``ns`` neighbour *slots*; an empty slot has
``col = cross_id = -1``.  Blocks are stored once per distinct value: ``X``
(n_cross, 3, 3) and ``D`` (n_diag, 3, 3) are tables and the per-slot / per-body
ids index them, so a regular lattice needs a handful of blocks however many
bodies it has.  Any number of slots is allowed (RBSM contacts: up to 6 on a
lattice; a PDS stencil is wider).

The Taichi force terms (:mod:`tibrick.sim.terms`) gather rows of these tables
(compressed further into body classes, :mod:`tibrick.sim.classes`); the
reference path is :meth:`BlockSparse.to_scipy`, the same operator as a
scipy.sparse matrix.  DOF order ``3 i + (u1, u2, theta3)``.

:func:`from_pairs` builds an operator from a list of pair operators (6, 6)
over ``(q_a, q_b)``, which is how contact springs and dashpots arise from the
contact energy: each pair (a, b) of type t adds P_aa to row a's diagonal, P_ab
to row a's slot for b, and symmetrically for b.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..geometry.model import pair_slots, unique_rows

if TYPE_CHECKING:
    import scipy.sparse as sp


@dataclass(frozen=True, eq=False)
class BlockSparse:
    """A (3N, 3N) operator of 3x3 blocks (see the module docstring).

    Attributes:
      col: (N, ns) int64 neighbour body of each slot, -1 empty.
      cross_id: (N, ns) int32 index into ``cross``, -1 empty.
      cross: (n_cross, 3, 3) distinct off-diagonal blocks.
      diag_id: (N,) int32 index into ``diag``.
      diag: (n_diag, 3, 3) distinct diagonal blocks.
    """

    col: np.ndarray
    cross_id: np.ndarray
    cross: np.ndarray
    diag_id: np.ndarray
    diag: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def n(self) -> int:
        return int(self.col.shape[0])

    @property
    def ns(self) -> int:
        """Slots per row (the widest row)."""
        return int(self.col.shape[1])

    def matvec(self, q: np.ndarray) -> np.ndarray:
        """A q for q (N, 3) -> (N, 3) (numpy, slot by slot)."""
        q = np.asarray(q, dtype=float).reshape(self.n, 3)
        out = np.einsum("nij,nj->ni", self.diag[self.diag_id], q)
        for s in range(self.ns):
            on = self.cross_id[:, s] >= 0
            out[on] += np.einsum("nij,nj->ni", self.cross[self.cross_id[on, s]], q[self.col[on, s]])
        return out

    def to_scipy(self) -> sp.csr_matrix:
        """A as a (3N, 3N) CSR matrix (the reference path); slots to the same body add."""
        if "csr" not in self._cache:
            import scipy.sparse as sp           # here: a run that never asks never imports it (0.15 s)

            n, ns = self.n, self.ns
            on = self.cross_id >= 0
            rows = np.concatenate([np.arange(n), np.repeat(np.arange(n), ns)[on.reshape(-1)]])
            cols = np.concatenate([np.arange(n), self.col[on]])
            blocks = np.concatenate([self.diag[self.diag_id], self.cross[self.cross_id[on]]])
            r = (3 * rows[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2)
            c = (3 * cols[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1)
            m = sp.coo_matrix((blocks.reshape(-1), (r.reshape(-1), c.reshape(-1))), shape=(3 * n, 3 * n))
            csr = m.tocsr()
            csr.sum_duplicates()
            csr.eliminate_zeros()
            self._cache["csr"] = csr
        return self._cache["csr"]


def from_pairs(n: int, a: np.ndarray, b: np.ndarray, ptype: np.ndarray, ops: np.ndarray,
               digest: str | None = None) -> BlockSparse:
    """The sum of pair operators as a :class:`BlockSparse`.

    Args:
      n: number of bodies.
      a, b: (C,) the two bodies of each pair (side A, side B).
      ptype: (C,) the pair's operator type.
      ops: (T, 6, 6) pair operators over (q_a, q_b).

    Row i's slots are its pairs ordered by the other body's index (ties by pair
    order); slot s of a pair where i is side A holds P_AB (cross id 2 t), side B
    P_BA (2 t + 1).  Diagonal blocks are the sums of P_AA / P_BB over the row's
    slots, in slot order, one per distinct slot signature.

    Packings of :func:`tibrick.diskcache.sized` keep the result in
    :mod:`tibrick.diskcache`, keyed by the arguments and this module's source: the
    ch. 4 wall's springs (146,570 bodies, 438,169 pairs) take about 25 ms with the key
    instead of 36 to 96 ms, the same arrays (``tests/test_terms.py``).
    ``digest``: :func:`pairs_digest` of (n, a, b, ptype), when the caller holds it (the
    key then hashes no pair array again).
    """
    from .. import diskcache

    a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
    ptype = np.asarray(ptype, np.int64)
    ops = np.asarray(ops, float).reshape(-1, 6, 6)
    k = None
    if diskcache.sized(n):
        k = diskcache.key("pairs", digest or pairs_digest(n, a, b, ptype), ops, diskcache.source_digest(__name__))
        hit = cached("blocksparse", k)
        if hit is not None:
            return hit
    out = _from_pairs(n, a, b, ptype, ops)
    if k is not None:
        keep("blocksparse", k, out)
    return out


def pairs_digest(n: int, a: np.ndarray, b: np.ndarray, ptype: np.ndarray) -> str:
    """A :func:`tibrick.diskcache.key` of n pairs' endpoints and types, the part of the keys
    of :func:`from_pairs` and of the springs' dt_crit that the pairs make (hashed as int32
    where they fit: half the bytes of int64; the ch. 4 wall's 438,169 pairs: 5 MB)."""
    from .. import diskcache

    small = np.int32 if n < 2**31 else np.int64
    return diskcache.key("pairs-of", int(n), *(np.asarray(x).astype(small, copy=False) for x in (a, b, ptype)))


#: the arrays of a BlockSparse (what from_pairs and tibrick.operators.pds.assembled keep in the
#: disk cache)
ARRAYS = ("col", "cross_id", "cross", "diag_id", "diag")


def cached(kind: str, k: str) -> BlockSparse | None:
    """The operator :func:`keep` stored in :mod:`tibrick.diskcache` under (``kind``, ``k``),
    or None."""
    from .. import diskcache

    hit = diskcache.get_arrays(kind, k)
    if hit is None or not set(ARRAYS) <= set(hit):
        return None
    return BlockSparse(hit["col"].astype(np.int64, copy=False), hit["cross_id"], hit["cross"], hit["diag_id"],
                       hit["diag"])


def keep(kind: str, k: str, op: BlockSparse) -> None:
    """Store ``op``'s arrays in :mod:`tibrick.diskcache` under (``kind``, ``k``) (its
    columns as int32 where they fit)."""
    from .. import diskcache

    small = np.int32 if op.col.shape[0] < 2**31 else np.int64
    diskcache.put_arrays(kind, k, {f: getattr(op, f) for f in ARRAYS} | {"col": op.col.astype(small)})


def _from_pairs(n: int, a: np.ndarray, b: np.ndarray, ptype: np.ndarray, ops: np.ndarray) -> BlockSparse:
    """:func:`from_pairs` computed (a, b, ptype int64; ops (T, 6, 6) float)."""
    body, slot, order, ns = pair_slots(n, a, b)
    col = np.full((n, ns), -1, np.int64)
    cross_id = np.full((n, ns), -1, np.int32)
    col[body, slot] = np.concatenate([b, a])[order]
    cross_id[body, slot] = np.concatenate([2 * ptype, 2 * ptype + 1])[order]
    cross = np.stack([ops[:, :3, 3:], ops[:, 3:, :3]], axis=1).reshape(-1, 3, 3)      # P_AB, P_BA
    selfb = np.stack([ops[:, :3, :3], ops[:, 3:, 3:]], axis=1).reshape(-1, 3, 3)      # P_AA, P_BB
    sig, _, diag_id = unique_rows(cross_id)
    diag = np.zeros((len(sig), 3, 3))
    for s in range(ns):                       # in slot order: the same sums as a gather would make
        o = sig[:, s]
        on = o >= 0
        diag[on] += selfb[o[on]]
    return BlockSparse(col, cross_id, cross, diag_id.reshape(-1).astype(np.int32), diag)


def from_matrix(k, rtol: float = 1e-13) -> BlockSparse:
    """A (3N, 3N) sparse matrix as a :class:`BlockSparse`: its 3x3 blocks, the diagonal
    one and one slot per other block column (increasing), blocks that agree to
    ``rtol`` of the largest entry stored once (the first of them).

    Used for operators assembled elsewhere (PDS-FEM's triangles, Ch. 5), so that
    they run through the same gather as the RBSM springs."""
    import scipy.sparse as sp

    bsr = sp.bsr_matrix(k, blocksize=(3, 3))
    bsr.sort_indices()
    n = bsr.shape[0] // 3
    indptr, indices, data = bsr.indptr, bsr.indices.astype(np.int64), np.asarray(bsr.data, float)
    row = np.repeat(np.arange(n), np.diff(indptr))
    is_diag = indices == row
    scale = float(np.abs(data).max()) if len(data) else 1.0
    key = np.round(data.reshape(len(data), 9) / (rtol * scale)).astype(np.int64)
    _, first, inv = unique_rows(key)           # np.unique(axis=0)'s result, by 1-D sorts (10x faster)
    blocks = data[first]                                             # distinct blocks
    diag_id = np.full(n, -1, np.int64)
    diag_id[row[is_diag]] = inv[is_diag]
    zero = None
    if (diag_id < 0).any():                                          # a body with no diagonal block
        blocks = np.concatenate([blocks, np.zeros((1, 3, 3))])
        zero = len(blocks) - 1
        diag_id[diag_id < 0] = zero
    off = ~is_diag
    r_off = row[off]
    count = np.bincount(r_off, minlength=n)
    ns = max(int(count.max()) if len(r_off) else 0, 1)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    slot = np.arange(len(r_off)) - start[r_off]
    col = np.full((n, ns), -1, np.int64)
    cross_id = np.full((n, ns), -1, np.int32)
    col[r_off, slot] = indices[off]
    cross_id[r_off, slot] = inv[off]
    return BlockSparse(col, cross_id, blocks, diag_id.astype(np.int32), blocks)
