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
    force_lanes(g, src, p) -> (3, L)        optional: the force on the L bodies of group g of a "lanes"
                                            state (all of the dominant class, its offsets static)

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
from taichi.lang import impl as _ti_impl

from .. import runtime
from ..geometry.model import unique_rows
from ..operators.blocksparse import BlockSparse
from .upload import Upload

KINDS = ("stiffness", "damping", "diagonal")


@dataclass(frozen=True)
class Context:
    """What a term's ``setup`` gets: N bodies, the float type, and the body classes.

    cls: (N,) class of each body; rep: (Cl,) one body of each class;
    fast_rep: a body of the dominant class (or None); static_off: whether the
    dominant class is a single class (its neighbour offsets become constants);
    upload: where a term queues its fields' tables (:class:`~tibrick.sim.upload.Upload`,
    written before the integrator's first kernel).
    """

    n: int
    ft: object
    npf: type
    cls: np.ndarray
    rep: np.ndarray
    fast_rep: int | None
    static_off: bool
    upload: Upload


def _nonzeros(m: np.ndarray) -> list[tuple[int, int, float]]:
    """(row, col, value) of a 3x3 block's entries above 1e-14 of its largest."""
    scale = np.abs(m).max()
    return [(r, k, float(m[r, k])) for r in range(3) for k in range(3)
            if scale > 0 and abs(m[r, k]) > 1e-14 * scale]


def factorise(blocks: list) -> tuple[list, list]:
    """The linear form f_r = sum_b sum_{(r, k, v) in blocks[b]} v q_b[k] (rows r < 3) with
    the entries of one row and column that are equal in magnitude sharing one product:

        f_r = sum_j c_rj S_j,    S_j = sum_{(b, s) in members_j} s q_b[k_j],  s = +-1.

    Returns (sums, rows): sums [(k_j, b_j, rest_j)], S_j = q_{b_j}[k_j] + sum_{(b, s) in
    rest_j} s q_b[k_j] (the members in block order, the first one's sign +1); rows
    [[(c_rj, j), ...] for r in 0, 1, 2].  Exact in exact arithmetic; in floating point
    each S_j adds before it multiplies.  The mirror-image neighbours of a box lattice
    have equal magnitudes exactly (:func:`tibrick.geometry.lattice.snap_offset`): the
    running bond's 41 products of a brick's force are 15 products and 26 additions then
    (the lanes step in f64 0.79x to 0.88x the time, docs/performance.md)."""
    groups: dict = {}
    for b, entries in enumerate(blocks):
        for r, k, v in entries:
            groups.setdefault((r, k, abs(float(v))), []).append((b, 1.0 if v > 0 else -1.0))
    sums, index, rows = [], {}, [[], [], []]
    for (r, k, mag), members in groups.items():
        s0 = members[0][1]
        key = (k, tuple((b, s * s0) for b, s in members))
        if key not in index:
            index[key] = len(sums)
            sums.append((k, key[1][0][0], key[1][1:]))
        rows[r].append((mag * s0, index[key]))
    return sums, rows


@runtime.data_oriented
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
    def op_signature(self, rows=None) -> np.ndarray:
        """(N, 1 + ns) the blocks each body uses (diagonal id, cross ids); ``rows``: those
        bodies' only."""
        sel = slice(None) if rows is None else np.asarray(rows)
        return np.column_stack([self.op.diag_id[sel].astype(np.int64), self.op.cross_id[sel].astype(np.int64)])

    def signature(self) -> tuple[np.ndarray, ...]:
        """Blocks and neighbour offsets, bodies equal here gather alike: the columns of
        the (N, 1 + 2 ns) signature as (N,) and (N, ns) arrays side by side (the
        :func:`~tibrick.geometry.model.unique_rows` form: no 17 MB stacked copy on the
        ch. 4 wall, 43 ms)."""
        col = self.op.col
        off = np.where(col >= 0, col - np.arange(self.op.n)[:, None], 0)
        return self.op.diag_id, self.op.cross_id, off

    def matrix(self):
        """A as scipy.sparse CSR (3N, 3N): the reference path of this term."""
        return self.op.to_scipy()

    def potential(self, q: np.ndarray) -> float:
        """1/2 q.A.q (numpy; q (N, 3))."""
        return 0.5 * float(np.sum(q * self.op.matvec(q)))

    def setup(self, ctx: Context) -> None:
        op = self.op
        self.ns, self.ft = op.ns, ctx.ft
        # force's slots unrolled at compile time only when the tables are the main path
        self.unroll = ctx.fast_rep is None
        rep = ctx.rep
        ncl = len(rep)
        col, cid = op.col[rep], op.cross_id[rep]
        off = np.where(col >= 0, col - rep[:, None], 0).astype(np.int32)
        self.coff = ti.field(ti.i32, shape=(ncl, self.ns))
        self.cop = ti.field(ti.i32, shape=(ncl, self.ns))
        # scalar fields (not Matrix fields): read under runtime.vector_codegen (lanes path)
        self.Ssum = ti.field(ctx.ft, shape=(ncl, 3, 3))
        self.Cop = ti.field(ctx.ft, shape=(max(len(op.cross), 1), 3, 3))
        cross = np.zeros((max(len(op.cross), 1), 3, 3), ctx.npf)
        cross[:len(op.cross)] = op.cross
        up = ctx.upload
        up.put(self.coff, off)
        up.put(self.cop, cid)
        up.put(self.Ssum, op.diag[op.diag_id[rep]])
        up.put(self.Cop, cross)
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
        # the dominant class's blocks with nonzeros (the diagonal: slot -1), factorised
        self.fast_blocks = ([-1] if self.fast_S else []) + [s for s, has in enumerate(self.fast_has)
                                                            if has and self.fast_C[s]]
        self.fast_sums, self.fast_rows = factorise([self.fast_S if b < 0 else self.fast_C[b]
                                                    for b in self.fast_blocks])
        self.fast_boff = [0 if b < 0 else self.fast_off[b] for b in self.fast_blocks] if self.static_off else []
        # per block (offset known at compile time, that offset, the slot of coff to read otherwise)
        self.fast_nbrs = [(b < 0 or self.static_off, 0 if b < 0 or not self.static_off else self.fast_off[b], max(b, 0))
                          for b in self.fast_blocks]

    # ---------------------------------------------------------------- Taichi side
    @ti.func
    def force(self, i, c, src: ti.template(), p):
        """f_i by the class tables (the class docstring's gather).  The slots are unrolled
        (:attr:`unroll`) only where these tables step most bodies (no dominant class).
        Otherwise they step the few bodies outside it (edges, prescribed bodies) and the
        slot loop runs at run time: Taichi then transforms its body once, not ``ns`` times.
        This function is inlined in three places of a warm run (the step, the energy step
        and the probes' accelerations).  Measured on the ch. 4 wall (ns = 6): the kernels'
        transform 0.12 to 0.14 s less, their first launches 0.03 to 0.05 s less.  The same
        bits either way, because the sums are added in the same order."""
        # the 3x3 products written out: Taichi's ``@`` transforms a helper function per
        # use, 10 ms each, and this function is inlined in every kernel that steps
        # whole-vector statements (under runtime.vector_codegen: the lanes path's edge groups)
        f = ti.Vector.zero(self.ft, 3)
        qi = src[i, p]
        for k in ti.static(range(3)):
            f = f - ti.Vector([self.Ssum[c, r, k] for r in ti.static(range(3))]) * qi[k]
        if ti.static(self.unroll):
            for s in ti.static(range(self.ns)):
                o = self.cop[c, s]
                if o >= 0:
                    qj = src[i + self.coff[c, s], p]
                    for k in ti.static(range(3)):
                        f = f - ti.Vector([self.Cop[o, r, k] for r in ti.static(range(3))]) * qj[k]
        else:
            for s in range(self.ns):
                o = self.cop[c, s]
                if o >= 0:
                    qj = src[i + self.coff[c, s], p]
                    for k in ti.static(range(3)):
                        f = f - ti.Vector([self.Cop[o, r, k] for r in ti.static(range(3))]) * qj[k]
        return f

    def _factorised_sums(self, q: list, vectors: bool) -> list:
        """The signed sums S_j of :func:`factorise` (``fast_sums``) of the neighbours'
        values ``q[b]`` (per block of ``fast_blocks``), built while Taichi transforms the
        caller (``ti.static(self._factorised_sums(q, ...))`` in :meth:`force_fast` and
        :meth:`force_lanes`: one piece of Python for both, and no function to transform).
        ``vectors``: each ``q[b]`` is a Taichi 3-vector (component k its subscript), else
        a list of 3 components (L-vectors of a "lanes" state).  Each sum is written
        ``x = x + y`` / ``x - y``: the statements the vector codegen compiles."""
        def part(qb, k):
            return _ti_impl.subscript(None, qb, k) if vectors else qb[k]

        S = [part(q[b0], k) for k, b0, _ in self.fast_sums]
        for j, (k, _, rest) in enumerate(self.fast_sums):
            for b, sgn in rest:
                S[j] = (S[j] + part(q[b], k)) if sgn > 0 else (S[j] - part(q[b], k))
        return S

    @ti.func
    def force_fast(self, i, c, src: ti.template(), p):
        """``force`` with the dominant class's nonzeros (and, when one class dominates,
        its neighbour offsets) as compile-time constants, factorised (:func:`factorise`:
        the entries of equal magnitude share a product)."""
        # (a static conditional expression: Taichi builds both sides and keeps one)
        q = [src[i + (ti.static(off) if ti.static(known) else self.coff[c, slot]), p]
             for known, off, slot in ti.static(self.fast_nbrs)]
        S = ti.static(self._factorised_sums(q, True))
        f = ti.Vector.zero(self.ft, 3)
        for r in ti.static(range(3)):
            for cf, j in ti.static(self.fast_rows[r]):
                f[r] -= cf * S[j]
        return f

    @ti.func
    def force_lanes(self, g, src: ti.template(), p):
        """``force_fast`` on the L bodies g L + l of a "lanes" state at once (src a
        :class:`~tibrick.sim.state.LaneView`): a (3, L) matrix, column l body g L + l.
        Only with static offsets (the integrator checks :attr:`static_off`).  A
        neighbour at offset q L + r is bodies g L + q L + r + l: L consecutive scalars
        from group g + q (lane l + r < L) and g + q + 1, one unaligned vector load
        (compile-time indices).  Each sum and product of :func:`factorise` is one
        L-vector statement, one vector instruction under
        :func:`tibrick.runtime.vector_codegen`; written as ``x = x - ...`` (a vector
        ``-=`` does not compile there).  Taichi transforms a kernel's Python AST in every
        process, so the code is written for few statements and no helper ti.func (about 3
        ms a use)."""
        L = ti.static(src.L)
        pp = p * ti.static(int(src.two))
        q = [[ti.Vector([src.comps[k][g + ti.static((off + lane) // L), pp, ti.static((off + lane) % L)]
                         for lane in ti.static(range(L))]) for k in ti.static(range(3))]
             for off in ti.static(self.fast_boff)]
        S = ti.static(self._factorised_sums(q, False))
        f = [ti.Vector.zero(self.ft, L) for _ in ti.static(range(3))]
        for r in ti.static(range(3)):
            for cf, j in ti.static(self.fast_rows[r]):
                f[r] = f[r] - cf * S[j]
        return ti.Matrix.rows([f[0], f[1], f[2]])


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


@runtime.data_oriented
class PDSAssembled(BlockSparseTerm):
    """PDS-FEM's stiffness summed into 3x3 blocks once (:func:`~tibrick.operators.blocksparse.from_matrix`
    of :meth:`~tibrick.operators.pds.PDS.matrix`) and gathered as the RBSM springs
    are: f = -K u.  The triangles share the RBSM's neighbour pattern (their edges
    are contacts), so the step costs what RBSM's does.  :attr:`pds` is kept for the
    per-triangle outputs (strains).

    ``pds``: the :class:`~tibrick.operators.pds.PDS`, or a function that makes it, called
    at the first read of :attr:`pds` (a run that draws no strain map never reads it);
    ``op``: its assembled K, when known (:func:`~tibrick.operators.pds.assembled_of`),
    else :func:`~tibrick.operators.pds.assembled` of ``pds``."""

    def __init__(self, pds, name: str = "pds", *, op=None):
        from ..operators.pds import assembled

        self._pds, self._make_pds = (None, pds) if callable(pds) else (pds, None)
        super().__init__(op if op is not None else assembled(self.pds), "stiffness", name)

    @property
    def pds(self):
        """The discretisation (made at the first read when a function was given)."""
        if self._pds is None:
            self._pds = self._make_pds()
        return self._pds


@runtime.data_oriented
class PDSTerm:
    """PDS-FEM's force f = -dE/du (kind "stiffness") of a :class:`~tibrick.operators.pds.PDS`,
    per triangle, gathered per body with no atomics.

    Pass 1 (``prepass``, one parallel loop over the T triangles) evaluates each
    triangle beta once from its three corners,

        z = B^beta u_loc                 (G_jk, th_bar, g_k: Eq. 5.8, 5.9)
        sigma = Dm z                     (stresses and couples; Dm compile-time)
        F[beta, a] = -t Psi (B^beta_a)^T sigma,   a = 0, 1, 2 (each corner's share),

    pass 2 (``force``, per body) gathers its triangles' shares and the d-term,

        f_i = -dth_i theta_i e3 + sum_{(beta, a) at i} F[beta, a].

    Fields: ``corner`` (T) 3-vectors of bodies, ``Ab`` (T, 3) A^{beta a} (2-vectors),
    ``wt`` (T) w, ``vol`` (T) t Psi, ``F`` (T, 3) 3-vectors, ``slot`` (N, S) the
    flat index 3 beta + a of each body's shares (-1 padded), ``dth`` (N); ``vs`` (T)
    the triangles' factor on v, allocated only when a triangle needs one
    (:func:`tibrick.operators.pds.v_scale`).  docs/pds.md has the measurements
    of this layout against one-pass recomputation.
    """

    kind = "stiffness"

    def __init__(self, pds, name: str = "pds"):
        self.pds, self.name = pds, name

    def matrix(self):
        """K (3N, 3N) CSR: the scipy.sparse reference path of this term."""
        return self.pds.matrix()

    def potential(self, q: np.ndarray) -> float:
        return self.pds.energy(q)

    def setup(self, ctx: Context) -> None:
        p = self.pds
        t_tab, k_tab = _incidence(p.corners, ctx.n)
        self.S = t_tab.shape[1]
        self.ft = ctx.ft
        npf = ctx.npf
        T = max(p.n, 1)
        self.n_pre = p.n
        order, self.groups = _triangle_groups(p)
        corners, A, w, vol, vsc = p.corners[order], p.A[order], p.w[order], p.vol[order], p.vscale[order]
        inv = np.empty(p.n, np.int64)
        inv[order] = np.arange(p.n)
        self.corner = ti.Vector.field(3, ti.i32, shape=T)
        self.Ab = ti.Vector.field(2, ctx.ft, shape=(T, 3))
        self.wt = ti.Vector.field(3, ctx.ft, shape=T)
        self.vol = ti.field(ctx.ft, shape=T)
        self.F = ti.Vector.field(3, ctx.ft, shape=3 * T)
        self.slot = ti.field(ti.i32, shape=(ctx.n, self.S))
        self.dth = ti.field(ctx.ft, shape=ctx.n)
        self.Dm = [[float(p.Dm[r, c]) for c in range(7)] for r in range(7)]
        self.scaled = bool(np.any(vsc != 1.0))
        self.vs = ti.field(ctx.ft, shape=T if self.scaled else 1)
        if self.scaled:
            ctx.upload.put(self.vs, vsc)
        self.const = [(int(lo), int(hi), [[float(x) for x in A[lo, a]] for a in range(3)],
                       [float(x) for x in w[lo]], float(vol[lo]), float(vsc[lo])) for lo, hi in self.groups]
        self.rest = int(self.groups[-1][1]) if self.groups else 0
        flat = np.where(t_tab >= 0, 3 * inv[np.maximum(t_tab, 0)] + k_tab, -1).astype(np.int32)
        up = ctx.upload
        if p.n:                             # (no triangle: fields of one, unread)
            up.put(self.corner, corners)
            up.put(self.Ab, A)
            up.put(self.wt, w)
            up.put(self.vol, vol)
        up.put(self.slot, flat)
        up.put(self.dth, p.diag_theta())

    @ti.func
    def _triangle(self, t, src: ti.template(), p, g: ti.template()):
        """Triangle t: z, sigma = Dm z, and each corner's share F[t, a]; g >= 0: a
        triangle of group g, whose A, w, t Psi and v factor are compile-time constants."""
        A0 = ti.Vector.zero(self.ft, 2)
        A1 = ti.Vector.zero(self.ft, 2)
        A2 = ti.Vector.zero(self.ft, 2)
        w = ti.Vector.zero(self.ft, 3)
        if ti.static(g >= 0):
            A0 = ti.Vector(ti.static(self.const[g][2][0]), self.ft)
            A1 = ti.Vector(ti.static(self.const[g][2][1]), self.ft)
            A2 = ti.Vector(ti.static(self.const[g][2][2]), self.ft)
            w = ti.Vector(ti.static(self.const[g][3]), self.ft)
        else:
            A0, A1, A2, w = self.Ab[t, 0], self.Ab[t, 1], self.Ab[t, 2], self.wt[t]
        A = [A0, A1, A2]
        z = ti.Vector.zero(self.ft, 7)
        for a in ti.static(range(3)):
            u = src[self.corner[t][a], p]
            z[0] += A[a][0] * u[0]
            z[1] += A[a][1] * u[0]
            z[2] += A[a][0] * u[1]
            z[3] += A[a][1] * u[1]
            z[4] += w[a] * u[2]
            z[5] += A[a][0] * u[2]
            z[6] += A[a][1] * u[2]
        sg = ti.Vector.zero(self.ft, 7)
        for r in ti.static(range(7)):
            for c in ti.static(range(7)):
                if ti.static(self.Dm[r][c] != 0.0):
                    sg[r] += ti.static(self.Dm[r][c]) * z[c]
        if ti.static(g >= 0):
            sg[5] *= ti.static(self.const[g][5])
            sg[6] *= ti.static(self.const[g][5])
            sg *= ti.static(-self.const[g][4])
        else:
            if ti.static(self.scaled):
                sg[5] *= self.vs[t]
                sg[6] *= self.vs[t]
            sg *= -self.vol[t]
        for a in ti.static(range(3)):
            self.F[3 * t + a] = ti.Vector([A[a][0] * sg[0] + A[a][1] * sg[1], A[a][0] * sg[2] + A[a][1] * sg[3],
                                           w[a] * sg[4] + A[a][0] * sg[5] + A[a][1] * sg[6]])

    @ti.func
    def prepass(self, src: ti.template(), p):
        """Pass 1: one top-level loop per group of equal triangles (constants), one
        over the rest (tables)."""
        for g in ti.static(range(len(self.const))):
            for t in range(ti.static(self.const[g][0]), ti.static(self.const[g][1])):
                self._triangle(t, src, p, g)
        for t in range(ti.static(self.rest), ti.static(self.n_pre)):
            self._triangle(t, src, p, -1)

    @ti.func
    def force(self, i, c, src: ti.template(), p):
        """Pass 2, body i: the d-term and its triangles' shares (pass 1 has run on src[., p])."""
        f = ti.Vector.zero(self.ft, 3)
        f[2] = -self.dth[i] * src[i, p][2]
        for s in ti.static(range(self.S)):
            e = self.slot[i, s]
            if e >= 0:
                f += self.F[e]
        return f


def _triangle_groups(p, min_share: float = 0.1, max_groups: int = 4):
    """(order, groups): triangles reordered so that each group of equal triangles (same
    A, w, t Psi, v factor) covering at least ``min_share`` of them is contiguous,
    groups (lo, hi) first, the rest after."""
    if p.n == 0:
        return np.arange(0), []
    scale = np.abs(p.A).max()
    key = np.column_stack([np.round(p.A.reshape(p.n, 6) / (1e-12 * scale)), np.round(p.w * 1e12),
                           np.round(p.vol / (1e-12 * p.vol.max())), np.round(p.vscale * 1e12)]).astype(np.int64)
    _, _, inv, cnt = unique_rows(key, return_counts=True)       # np.unique(axis=0)'s, by 1-D sorts
    big = [int(g) for g in np.argsort(-cnt)[:max_groups] if cnt[g] >= min_share * p.n]
    rank = np.full(len(cnt), len(big))
    rank[big] = np.arange(len(big))
    order = np.lexsort((np.arange(p.n), rank[inv]))
    groups, lo = [], 0
    for g in big:
        groups.append((lo, lo + int(cnt[g])))
        lo += int(cnt[g])
    return order, groups


def _incidence(corners: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, S) triangle ids and corner indices of each body's triangles (-1 padded)."""
    from ..geometry.tessellation import Triangles

    t_tab, k_tab = Triangles(corners=corners, rel=np.zeros((len(corners), 3, 2))).incidence(n)
    return np.ascontiguousarray(t_tab), np.ascontiguousarray(k_tab)
