"""The state of a simulation on the device: :class:`State`.

Velocity Verlet runs in its leapfrog form (:mod:`tibrick.sim.integrator`), so the
state is u_n and w_n = v_{n - 1/2}:

* ``U``: (N, 2) vec3 fields, u of body i in buffer ``U[i, p]``; the integrator
  reads buffer ``parity`` and writes ``1 - parity`` (ping-pong, race free).
* ``W``: (N, 2) vec3 with explicit damping terms (they read the lagged w of the
  neighbours), else (N,) updated in place.
* ``tag``: (N,) int32, each body's class in the integrator's tables; placed with
  the state so that one cache line holds a body's state and class (AoS).
* ``t``, ``step``: the time and the number of steps since ``t0``.

Layouts: "aos" (per body: u, w, tag together), "vec" (one array of vec3 per
buffer), "soa" (one array per component) and "lanes": groups of L consecutive
bodies, each component of a group's u (per buffer) and w L consecutive scalars,
``Uc[k][g, p, l]`` = u_k of body g L + l (L = :func:`lanes_for`: 4 in f64, 8 in f32,
one 256-bit vector either way), one array per component and buffer with the groups
end to end (body g L + l of buffer p at (p G + g) L + l: any L consecutive bodies are
contiguous).  On "lanes" the integrator steps the groups whose
bodies are all of the dominant class with L-wide arithmetic
(:mod:`tibrick.sim.lanes`); ``U`` and ``W`` are then :class:`LaneView` s, read per
body as the other layouts' fields are.  The lanes are scalar fields, not
``ti.Vector.field`` s, because the step kernels of that path are compiled with
Taichi's matrix types kept as LLVM vectors (:func:`tibrick.runtime.vector_codegen`),
and Taichi 1.7.4 cannot load or store a whole vector field element then.

Readers (samplers, energy, checkpoints) use :meth:`State.u_field` and
:attr:`State.parity` on the device, and :meth:`to_numpy` / :meth:`from_numpy`
on the host (raw u_n and w_n, t0 and the step count).
"""

import numpy as np
import taichi as ti
from taichi.lang import impl as _ti_impl

from .. import runtime
from ..errors import InputError
from ..vocab import LAYOUTS

# bodies per group of the "lanes" layout, by precision: one 256-bit AVX2 vector of either
# float type.  Taichi 1.7.4 JIT-compiles for the host (AVX2 on the Zen 3: VEX-encoded code),
# but with its matrices scalarised LLVM's vectoriser packs the lanes of f64 and f32 alike,
# mostly 2-wide (docs/performance.md, "Lanes"); with them kept as vectors
# (runtime.vector_codegen) an L-vector statement is one AVX2 instruction.  Measured on the
# ch. 4 wall's group step, vector codegen against scalarised, interleaved in one process
# (Zen 3): f64 4 lanes 1.25 x, 8 lanes 1.21 x (and 8 lanes 0.8 x of 4); f32 4 lanes
# 1.47 x, 8 lanes 1.74 x (8 lanes 1.27 x of 4).
LANES = {"f64": 4, "f32": 8}


def lanes_for(npf) -> int:
    """Bodies per group of a "lanes" state of numpy float type ``npf``."""
    return LANES["f32" if np.dtype(npf) == np.float32 else "f64"]


@runtime.data_oriented
class LaneView:
    """Per-body view of a "lanes" quantity: ``view[i, p]`` (two buffers) or ``view[i]``
    (one) is body i's vec3, from ``comps[k][i // L, p, i % L]``.

    comps: 3 scalar fields of shape (G, 2, L) (``two``) or (G, 1, L); ft: their
    float type.  The group code (``force_lanes``, ``Integrator._kick_drift_lanes``) reads and
    writes ``comps`` directly.
    """

    def __init__(self, comps, lanes: int, two: bool, ft):
        self.comps, self.L, self.two, self.ft = comps, int(lanes), bool(two), ft
        self.shift = self.L.bit_length() - 1

    def __getitem__(self, idx):
        """Body i's vec3 (called by Taichi while it compiles a read ``view[i, p]``).  The
        loads are built here with Taichi 1.7's ``impl.subscript``, not by a ti.func: a
        ti.func's AST is transformed again at every use (about 3 ms each, in every
        process), and kernels read the state at many places."""
        i, p = idx if isinstance(idx, tuple) else (idx, 0)
        g, lane = i >> self.shift, i & (self.L - 1)
        sub = _ti_impl.subscript
        return ti.Vector([sub(None, c, g, p if self.two else 0, lane) for c in self.comps])

    @ti.func
    def set(self, i, p, value):
        g = i >> ti.static(self.shift)
        l = i & ti.static(self.L - 1)
        for k in ti.static(range(3)):
            self.comps[k][g, p * ti.static(int(self.two)), l] = value[k]


class LaneRow:
    """One component of a "lanes" quantity by group: ``row[g, p]`` is the L-vector
    ``comp[g, p, 0 .. L - 1]`` (one buffer), built while Taichi compiles the read: L
    scalar loads in a row, which LLVM makes one vector load.  Not a whole-vector field
    load: Taichi 1.7.4 cannot compile those under :func:`tibrick.runtime.vector_codegen`."""

    def __init__(self, comp, lanes: int):
        self.comp, self.L = comp, int(lanes)

    def __getitem__(self, idx):
        g, p = idx
        sub = _ti_impl.subscript
        return ti.Vector([sub(None, self.comp, g, p, lane) for lane in range(self.L)])


@runtime.data_oriented
class State:
    """u, w, t and the step count of N bodies (see the module docstring).

    Args:
      n: number of bodies.
      dt: time step (s): ``t = t0 + step * dt``.
      ft, npf: Taichi and numpy float types.
      two_w: keep two w buffers (explicit damping terms).
      layout: one of :data:`tibrick.vocab.LAYOUTS`.
    """

    def __init__(self, n: int, dt: float, ft, npf, two_w: bool, layout: str = "aos"):
        if layout not in LAYOUTS:
            raise InputError(f"layout {layout!r}; allowed: {', '.join(LAYOUTS)}")
        self.n, self.dt, self.ft, self.npf = int(n), float(dt), ft, npf
        self.two_w, self.layout = bool(two_w), layout
        # the buffers as allocated, all zero, until a step or a load writes them (then
        # whoever writes them clears it): an integrator need not load zeros into them
        self.fresh = True
        self.tag = ti.field(ti.i32)
        self.lanes = lanes_for(npf) if layout == "lanes" else 1
        if layout == "lanes":
            L = self.lanes
            self.groups = -(-n // L) + 1         # one more: a group's neighbour groups stay in bounds
            self.Uc = [ti.field(ft) for _ in range(3)]
            self.Wc = [ti.field(ft) for _ in range(3)]
            # one array per component and buffer, the groups' lanes end to end: c[g, p, l] is
            # element (p G + g) L + l, so that a neighbour at a lane offset, L consecutive
            # bodies across two groups, is contiguous and LLVM can load it as one vector (a
            # group's components side by side in one cell instead: the step 1.05 to 1.27x
            # slower in f64, 1.08 to 1.13x in f32, measured; docs/performance.md)
            for comps, nbuf in ((self.Uc, 2), (self.Wc, 2 if two_w else 1)):
                for c in comps:
                    ti.root.dense(ti.j, nbuf).dense(ti.i, self.groups).dense(ti.k, L).place(c)
            ti.root.dense(ti.i, n).place(self.tag)
            self.U = LaneView(self.Uc, L, True, ft)
            self.W = LaneView(self.Wc, L, two_w, ft)
            self.Ur = [LaneRow(c, L) for c in self.Uc]
            self.Wr = [LaneRow(c, L) for c in self.Wc]
        else:
            self.U = ti.Vector.field(3, ft)
            self.W = ti.Vector.field(3, ft)
        if layout == "aos":
            body = ti.root.dense(ti.i, n)
            body.dense(ti.j, 2).place(self.U)
            (body.dense(ti.j, 2) if two_w else body).place(self.W)
            body.place(self.tag)
        elif layout != "lanes":
            parts = (lambda f: [f]) if layout == "vec" else \
                (lambda f: [f.get_scalar_field(k) for k in range(3)])
            for f in parts(self.U):
                ti.root.dense(ti.j, 2).dense(ti.i, n).place(f)
            for f in parts(self.W):
                (ti.root.dense(ti.j, 2).dense(ti.i, n) if two_w else ti.root.dense(ti.i, n)).place(f)
            ti.root.dense(ti.i, n).place(self.tag)
        self.t0 = 0.0
        self.step = 0
        self.parity = 0

    @property
    def t(self) -> float:
        """Current time (s)."""
        return self.t0 + self.step * self.dt

    def u_field(self):
        """The (N, 2) u field; ``u_field()[i, parity]`` is u_n of body i."""
        return self.U

    def advanced(self, n_steps: int) -> None:
        """Record that ``n_steps`` steps were taken (the buffers flip each step)."""
        self.step += int(n_steps)
        self.parity = (self.parity + int(n_steps)) % 2
        self.fresh = self.fresh and int(n_steps) == 0

    def reset(self, t0: float) -> None:
        self.t0, self.step, self.parity = float(t0), 0, 0

    # ---------------------------------------------------------------- Taichi side
    @ti.func
    def w(self, i, p):
        """w_n of body i (buffer p with two buffers)."""
        r = ti.Vector.zero(self.ft, 3)
        if ti.static(self.two_w):
            r = self.W[i, p]
        else:
            r = self.W[i]
        return r

    @ti.func
    def set_w(self, i, p, value):
        if ti.static(self.layout == "lanes"):
            self.W.set(i, p, value)
        elif ti.static(self.two_w):
            self.W[i, p] = value
        else:
            self.W[i] = value

    @ti.func
    def set_u(self, i, p, value):
        """u of body i in buffer p := value."""
        if ti.static(self.layout == "lanes"):
            self.U.set(i, p, value)
        else:
            self.U[i, p] = value

    @ti.kernel
    def _k_get(self, p: ti.i32, u: ti.types.ndarray(), w: ti.types.ndarray()):
        for i in range(self.n):
            wi = self.w(i, p)
            for k in ti.static(range(3)):
                u[i, k] = self.U[i, p][k]
                w[i, k] = wi[k]

    @ti.kernel
    def _k_get_u(self, p: ti.i32, out: ti.types.ndarray()):
        for i in range(self.n):
            for k in ti.static(range(3)):
                out[i, k] = self.U[i, p][k]

    @ti.kernel
    def _k_put(self, u: ti.types.ndarray(), w: ti.types.ndarray()):
        """u -> U[., 0], w -> W[., 0]; the second buffers zeroed."""
        for i in range(self.n):
            self.set_u(i, 0, ti.Vector([u[i, 0], u[i, 1], u[i, 2]], self.ft))
            self.set_u(i, 1, ti.Vector.zero(self.ft, 3))
            self.set_w(i, 0, ti.Vector([w[i, 0], w[i, 1], w[i, 2]], self.ft))
            if ti.static(self.two_w):
                self.set_w(i, 1, ti.Vector.zero(self.ft, 3))

    # ---------------------------------------------------------------- host side
    def displacements(self) -> np.ndarray:
        """(N, 3) u_n in the state's precision."""
        out = np.empty((self.n, 3), self.npf)
        self._k_get_u(self.parity, out)
        return out

    def to_numpy(self) -> dict:
        """dict(u (N, 3), w (N, 3), t0, step, dt): everything needed to continue."""
        u = np.empty((self.n, 3), self.npf)
        w = np.empty((self.n, 3), self.npf)
        self._k_get(self.parity, u, w)
        return dict(u=u, w=w, t0=self.t0, step=self.step, dt=self.dt)

    def from_numpy(self, d: dict) -> None:
        """Load :meth:`to_numpy`'s dict (raw u_n, w_n: no prescription applied)."""
        self._k_put(np.ascontiguousarray(d["u"], dtype=self.npf), np.ascontiguousarray(d["w"], dtype=self.npf))
        self.fresh = False
        self.t0, self.step, self.parity = float(d["t0"]), int(d["step"]), 0
