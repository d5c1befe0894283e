"""Force terms: what the integrator (:mod:`tibrick.sim.integrator`) sums into each body's force.

A term is a small object with a ``kind`` and Taichi functions; the integrator
composes the terms of a :class:`~tibrick.sim.system.System` at compile time
(``ti.static`` loops), so a term a scene does not use is neither compiled nor
allocated.  Kinds:

* ``"stiffness"``: a linear conservative force f = -K u on the displacements;
  the integrator reads its potential as V = -1/2 sum_i u_i.f_i (= 1/2 u.K.u).
* ``"damping"``: an explicit viscous force f(w) on the lagged velocity w_n
  (velocity Verlet's half-step velocity).  Its dissipated energy, the work
  -dt f.(w_n + w_{n+1}) / 2 of each kick, is accounted per term.
* ``"diagonal"``: a viscous force -rate_k m_k v_k on DOF k of every free body,
  integrated by the trapezoidal rule inside the kick (unconditionally stable for
  this term); ``rate`` (3,) is a compile-time constant.  Dissipation as above.

Every term has ``name`` (its dissipation key: ``energy()["dissipated_<name>"]``)
and ``setup(ctx)``, called once by the integrator with a :class:`Context`.  A
stiffness or damping term provides the Taichi functions

    force(i, c, src, p) -> (3,) vector      the force on body i of class c, src[., p] the field read
    force_fast(i, c, src, p)                the same for bodies of the dominant class (default: force)

where ``src`` is the state's u (stiffness) or w (damping) field with buffer
index ``p``.  Terms on a :class:`~tibrick.operators.blocksparse.BlockSparse`
operator (:class:`BlockSparseTerm`) also give the integrator their per-body
signature, so that bodies are compressed into classes that share operator
tables, and they compile the dominant class's blocks in as constants.  Any
other term (a test's spring to the ground, say) needs only ``force``.
"""

from dataclasses import dataclass

import numpy as np
import taichi as ti

from ..operators.blocksparse import BlockSparse

KINDS = ("stiffness", "damping", "diagonal")


@dataclass(frozen=True)
class Context:
    """What a term's ``setup`` gets: N bodies, the float type, and the body classes.

    cls: (N,) class of each body; rep: (Cl,) one body of each class;
    fast_rep: a body of the dominant class (or None); static_off: whether the
    dominant class is a single class (its neighbour offsets become constants).
    """

    n: int
    ft: object
    npf: type
    cls: np.ndarray
    rep: np.ndarray
    fast_rep: int | None
    static_off: bool


def _nonzeros(m: np.ndarray) -> list[tuple[int, int, float]]:
    """(row, col, value) of a 3x3 block's entries above 1e-14 of its largest."""
    scale = np.abs(m).max()
    return [(r, k, float(m[r, k])) for r in range(3) for k in range(3)
            if scale > 0 and abs(m[r, k]) > 1e-14 * scale]


@ti.data_oriented
class BlockSparseTerm:
    """f = -A q for a :class:`~tibrick.operators.blocksparse.BlockSparse` A.

    ``kind`` "stiffness" (q = u) or "damping" (q = w).  On the device, per class
    c: ``coff`` (Cl, ns) neighbour offsets j - i, ``cop`` (Cl, ns) cross-block
    ids (-1 empty), ``Ssum`` (Cl) the diagonal block; ``Cop`` (n_cross) the
    cross blocks.  The gather is

        f_i = -( Ssum[c] q_i + sum_s Cop[cop[c, s]] q_{i + coff[c, s]} )

    with no atomics (each body reads its neighbours).
    """

    def __init__(self, op: BlockSparse, kind: str = "stiffness", name: str = "springs"):
        if kind not in ("stiffness", "damping"):
            raise ValueError(f"kind {kind!r}; a BlockSparseTerm is 'stiffness' or 'damping'")
        self.op, self.kind, self.name = op, kind, name

    # ---------------------------------------------------------------- numpy side
    def op_signature(self) -> np.ndarray:
        """(N, 1 + ns) the blocks each body uses (diagonal id, cross ids)."""
        return np.column_stack([self.op.diag_id.astype(np.int64), self.op.cross_id.astype(np.int64)])

    def signature(self) -> np.ndarray:
        """(N, 1 + 2 ns) blocks and neighbour offsets: bodies equal here gather alike."""
        col = self.op.col
        off = np.where(col >= 0, col - np.arange(self.op.n)[:, None], 0)
        return np.column_stack([self.op_signature(), off])

    def matrix(self):
        """A as scipy.sparse CSR (3N, 3N): the reference path of this term."""
        return self.op.to_scipy()

    def potential(self, q: np.ndarray) -> float:
        """1/2 q.A.q (numpy; q (N, 3))."""
        return 0.5 * float(np.sum(q * self.op.matvec(q)))

    def setup(self, ctx: Context) -> None:
        op = self.op
        self.ns, self.ft = op.ns, ctx.ft
        rep = ctx.rep
        ncl = len(rep)
        col, cid = op.col[rep], op.cross_id[rep]
        off = np.where(col >= 0, col - rep[:, None], 0).astype(np.int32)
        self.coff = ti.field(ti.i32, shape=(ncl, self.ns))
        self.cop = ti.field(ti.i32, shape=(ncl, self.ns))
        self.Ssum = ti.Matrix.field(3, 3, ctx.ft, shape=ncl)
        self.Cop = ti.Matrix.field(3, 3, ctx.ft, shape=max(len(op.cross), 1))
        cross = np.zeros((max(len(op.cross), 1), 3, 3), ctx.npf)
        cross[:len(op.cross)] = op.cross
        self._k_upload(np.ascontiguousarray(off), np.ascontiguousarray(cid, dtype=np.int32),
                       np.ascontiguousarray(op.diag[op.diag_id[rep]], dtype=ctx.npf), cross)
        self.fast_S, self.fast_C, self.fast_has, self.fast_off = [], [], [], []
        self.static_off = False
        if ctx.fast_rep is not None:
            r = ctx.fast_rep
            self.fast_S = _nonzeros(op.diag[op.diag_id[r]])
            self.fast_C = [_nonzeros(op.cross[o]) if o >= 0 else [] for o in op.cross_id[r]]
            self.fast_has = [bool(o >= 0) for o in op.cross_id[r]]
            self.static_off = bool(ctx.static_off)
            if ctx.static_off:
                self.fast_off = [int(op.col[r, s] - r) if o >= 0 else 0 for s, o in enumerate(op.cross_id[r])]

    @ti.kernel
    def _k_upload(self, off: ti.types.ndarray(), cid: ti.types.ndarray(), diag: ti.types.ndarray(),
                  cross: ti.types.ndarray()):
        for c in range(off.shape[0]):
            for s in ti.static(range(self.ns)):
                self.coff[c, s] = off[c, s]
                self.cop[c, s] = cid[c, s]
            for k, l in ti.static(ti.ndrange(3, 3)):
                self.Ssum[c][k, l] = diag[c, k, l]
        for o in range(cross.shape[0]):
            for k, l in ti.static(ti.ndrange(3, 3)):
                self.Cop[o][k, l] = cross[o, k, l]

    # ---------------------------------------------------------------- Taichi side
    @ti.func
    def force(self, i, c, src: ti.template(), p):
        f = -(self.Ssum[c] @ src[i, p])
        for s in ti.static(range(self.ns)):
            o = self.cop[c, s]
            if o >= 0:
                f -= self.Cop[o] @ src[i + self.coff[c, s], p]
        return f

    @ti.func
    def force_fast(self, i, c, src: ti.template(), p):
        """``force`` with the dominant class's nonzeros (and, when one class dominates,
        its neighbour offsets) as compile-time constants."""
        ui = src[i, p]
        f = ti.Vector.zero(self.ft, 3)
        for r, q, val in ti.static(self.fast_S):
            f[r] -= val * ui[q]
        for s in ti.static(range(len(self.fast_has))):
            if ti.static(self.fast_has[s]):
                j = i
                if ti.static(self.static_off):
                    j = i + ti.static(self.fast_off[s])
                else:
                    j = i + self.coff[c, s]
                uj = src[j, p]
                for r, q, val in ti.static(self.fast_C[s]):
                    f[r] -= val * uj[q]
        return f


class DiagonalDamping:
    """Viscous damping -rate_k m_k v_k on DOF k of every free body (kind "diagonal").

    ``rate`` (3,) 1/s, compile-time constants.  The rotational damping of App. E,
    C33 = 2 zeta I33 omega_spin, is ``rate = (0, 0, 2 zeta omega_spin)``
    (:func:`spin_damping`).
    """

    kind = "diagonal"

    def __init__(self, rate, name: str = "rotational"):
        self.rate = tuple(float(r) for r in rate)
        if len(self.rate) != 3 or any(not np.isfinite(r) or r < 0 for r in self.rate):
            raise ValueError(f"rate must be 3 finite numbers >= 0, got {rate!r}")
        self.name = name

    def setup(self, ctx: Context) -> None:
        pass


def spin_damping(zeta: float, omega_spin: float) -> DiagonalDamping:
    """The rotational damping C33 = 2 zeta I33 omega_spin of App. E."""
    return DiagonalDamping((0.0, 0.0, 2.0 * float(zeta) * float(omega_spin)), name="rotational")
