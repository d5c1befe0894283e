"""The RBSM simulator on Taichi: gather force kernel and fused velocity Verlet.

Time stepping
-------------
Velocity Verlet (kick, drift, force, kick) is run in its leapfrog form, which
produces the same u_n exactly:

    w_{n+1} = w_n + dt M^-1 f(u_n, w_n),    u_{n+1} = u_n + dt w_{n+1},

where w_n = v_{n-1/2}; the full-step velocity is v_n = w_n + dt/2 M^-1 f(u_n)
(computed only when asked: :meth:`RBSM.state`, :meth:`RBSM.energy`).  One
parallel loop per step reads u_n (ping-pong buffers, so neighbours are read
while the next u is written, race free) and needs no force array.

Forces are gathered per body over its <= 6 contact slots, deterministic and
without atomics:

    f_i = -( S_sum[class_i] q_i + sum_s C[op_s] q_{i + off_s} ).

Bodies are compressed into *classes* (same flags, shape, neighbour index
offsets and slot operators): a regular wall has a few dozen classes, so per
body only one int32 is read besides the state.  The operator blocks come from
:meth:`tibrick.geometry.model.Model.operators` (the same as :mod:`tibrick.operators.assemble`).

Damping (compiled in only when used; allocates nothing otherwise):

* rotational damping C33 = 2 zeta I33 omega_spin on each body's spin (App. E),
  trapezoidal in time (unconditionally stable for the damping term);
* mortar dashpots (d, dbar) (App. F), evaluated at the lagged velocity w_n
  (explicit; needs a second w buffer).

The dissipated energy of each mechanism is the work of its force over each
kick, accumulated in f64.

Prescribed DOFs (:class:`tibrick.sim.excite.Pulse`) are set to f(t) every step;
fixed bodies (Model.fixed) are never updated and stay at zero.
"""

import math
import time

import numpy as np
import taichi as ti

from . import runtime
from .errors import InputError, NumericalError
from .sim.excite import PULSE_SCALE, Pulse
from .geometry.model import Model

FIXED = 1
PRESCRIBED = 2
FAST = 4                   # class flag: free body with the dominant slot operators (baked in)
LAYOUTS = ("aos", "soa", "vec")
DEFAULT_LAYOUT = "aos"
DEFAULT_BLOCK = 4          # steps per launch of the parallel kernel
SERIAL_BELOW = 10000       # bodies (CPU): below this, one serial kernel runs all the steps


def class_tables(model: Model, flags: np.ndarray) -> dict:
    """Compress bodies into classes (numpy): see the module docstring.

    Returns dict(cls (N,) int32, flags (Cl,), off (Cl, ns), op (Cl, ns) with
    op = 2 type + side or -1, rep (Cl,) a body of each class, ns).
    """
    n = model.n_bodies
    cnt = (model.nbr >= 0).sum(axis=1)
    ns = max(int(cnt.max()) if n else 1, 1)
    nbr = model.nbr[:, :ns].astype(np.int64)
    has = nbr >= 0
    off = np.where(has, nbr - np.arange(n)[:, None], 0)
    op = np.where(has, 2 * model.slot_type[:, :ns].astype(np.int64) + model.slot_side[:, :ns], -1)
    key = np.column_stack([flags.astype(np.int64), model.shape_id.astype(np.int64), off, op])
    uniq, rep, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return dict(cls=inv.reshape(-1).astype(np.int32), flags=uniq[:, 0].astype(np.int32),
                off=uniq[:, 2:2 + ns].astype(np.int32), op=uniq[:, 2 + ns:].astype(np.int32),
                rep=rep, ns=ns)


def _self_sums(tab: dict, s_blocks: np.ndarray) -> np.ndarray:
    """(Cl, 3, 3) sum of the self blocks over each class's slots."""
    op = tab["op"]
    flat = s_blocks.reshape(-1, 3, 3)
    out = np.zeros((len(op), 3, 3))
    for s in range(op.shape[1]):
        o = op[:, s]
        on = o >= 0
        out[on] += flat[o[on]]
    return out


def fast_path(tab: dict, blocks, mass: np.ndarray, shape_of_class: np.ndarray, n_bodies: int,
              min_share: float = 0.5):
    """The dominant slot-operator signature, to be compiled in as constants.

    Among free, unprescribed classes, the (shape, slot operators) signature that
    covers most bodies; if it covers at least ``min_share`` of them, returns
    dict(classes, S, C, invm (3,), off), where for each operator set (s_blocks,
    c_blocks) of ``blocks`` (springs, then dashpots) S[k] is the nonzeros of its
    S_sum as (row, col, value) and C[k][slot] those of the slot's cross block;
    off are the per-slot offsets when one class alone covers ``min_share``, else
    None.  Returns None when no signature is dominant.
    """
    cnt = np.bincount(tab["cls"], minlength=len(tab["flags"]))
    free = np.flatnonzero(tab["flags"] == 0)
    if len(free) == 0:
        return None
    sig = np.column_stack([shape_of_class[free], tab["op"][free]])
    uniq, inv = np.unique(sig, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    share = np.bincount(inv, weights=cnt[free])
    best = int(np.argmax(share))
    if share[best] < min_share * n_bodies:
        return None
    classes = free[inv == best]
    op = tab["op"][classes[0]]

    def nonzeros(m):
        scale = np.abs(m).max()
        return [(r, k, float(m[r, k])) for r in range(3) for k in range(3)
                if scale > 0 and abs(m[r, k]) > 1e-14 * scale]

    S, C = [], []
    for s_blocks, c_blocks in blocks:
        flat_s, flat_c = s_blocks.reshape(-1, 3, 3), c_blocks.reshape(-1, 3, 3)
        S.append(nonzeros(sum(flat_s[o] for o in op if o >= 0)))
        C.append([nonzeros(flat_c[o]) if o >= 0 else [] for o in op])
    big = classes[np.argmax(cnt[classes])]
    off = None
    if cnt[big] >= min_share * n_bodies:
        classes = np.array([big])
        off = [int(v) for v in tab["off"][big]]
    return dict(classes=classes, S=S, C=C, has=[bool(o >= 0) for o in op],
                invm=[float(1.0 / v) for v in mass[classes[0]]], off=off)


def _damping_params(model: Model, damping) -> tuple[float, float, float, float | None]:
    """(zeta, d, dbar, omega_spin) from None | dict | object with the scene's [damping] keys."""
    d, dbar = model.dashpot
    zeta, ws = 0.0, None
    if damping is not None:
        get = damping.get if isinstance(damping, dict) else (lambda k, dflt=None: getattr(damping, k, dflt))
        zeta = float(get("rotational_zeta", 0.0) or 0.0)
        d = float(get("mortar_d", d) or 0.0)
        dbar = float(get("mortar_dbar", dbar) or 0.0)
        ws = get("omega_spin", None)
    for name, v in (("rotational_zeta", zeta), ("mortar_d", d), ("mortar_dbar", dbar)):
        if not (math.isfinite(v) and v >= 0):
            raise InputError(f"damping {name} must be >= 0, got {v!r}")
    return zeta, d, dbar, (None if ws is None else float(ws))


@ti.data_oriented
class RBSM:
    """One simulation of a :class:`~tibrick.geometry.model.Model`.

    Args:
      model: the packing.
      dt: time step (s).
      precision, arch, threads: passed to :func:`tibrick.runtime.ensure` (None:
        keep the current settings, default cpu / f64).
      damping: None (the model's dashpots, no rotational damping), or a dict /
        object with ``rotational_zeta``, ``mortar_d``, ``mortar_dbar`` (the
        scene's [damping]) and optionally ``omega_spin`` (default: the lattice's).
      pulses: prescribed DOFs (:class:`tibrick.sim.excite.Pulse`).
      dt_crit: the critical step if known (:func:`tibrick.operators.assemble.dt_crit`);
        a dt above it raises NumericalError unless ``allow_unstable``.
      layout: "aos" | "soa" | "vec" storage of the per-body state.
      block: steps per launch of the parallel kernel (even).
      serial: run the steps in one serial kernel (default: below SERIAL_BELOW bodies).
      fast: compile the dominant slot operators in as constants (:func:`fast_path`).
    """

    def __init__(self, model: Model, dt: float, precision: str | None = None, arch: str | None = None,
                 damping=None, pulses=(), dt_crit: float | None = None, allow_unstable: bool = False,
                 layout: str = DEFAULT_LAYOUT, block: int = DEFAULT_BLOCK, serial: bool | None = None,
                 threads: int | None = None, fast: bool = True, block_dim: int = 0):
        if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
            raise InputError(f"dt must be a positive number, got {dt!r}")
        if layout not in LAYOUTS:
            raise InputError(f"layout {layout!r}; allowed: {', '.join(LAYOUTS)}")
        if block < 2 or block % 2:
            raise InputError(f"block must be an even number >= 2, got {block!r}")
        self.settings = runtime.ensure(arch, precision, threads)
        self._gen = runtime.generation()
        self.model = model
        self.dt = float(dt)
        self.dt_crit = None if dt_crit is None else float(dt_crit)
        if self.dt_crit is not None and self.dt > self.dt_crit and not allow_unstable:
            raise NumericalError(f"dt = {self.dt:.6g} s is above dt_crit = {self.dt_crit:.6g} s: "
                                 "velocity Verlet would be unstable")
        self.layout = layout
        self.block = int(block)
        self.block_dim = int(block_dim)
        self.N = model.n_bodies
        on_cpu = self.settings["arch"] == "cpu"
        self.serial = (on_cpu and self.N < SERIAL_BELOW) if serial is None else bool(serial)
        self.pulses = tuple(pulses)
        for p in self.pulses:
            if not isinstance(p, Pulse):
                raise InputError(f"pulses must be tibrick.sim.excite.Pulse, got {type(p).__name__}")
            if not 0 <= p.body < self.N:
                raise InputError(f"pulse body {p.body} out of range (0..{self.N - 1})")
            if model.fixed[p.body]:
                raise InputError(f"pulse body {p.body} is fixed")
        self.n_pulses = len(self.pulses)
        zeta, d, dbar, ws = _damping_params(model, damping)
        self.zeta, self.d, self.dbar = zeta, d, dbar
        self.has_rot = zeta > 0
        self.has_dash = d > 0 or dbar > 0
        self.omega_spin = (ws if ws is not None else model.omega_spin()) if self.has_rot else 0.0
        self.beta = zeta * self.omega_spin * self.dt      # c dt / (2 I) of C33 = 2 zeta I omega_spin
        self.ft = runtime.float_type()
        self.npf = runtime.np_float()

        flags = model.fixed.astype(np.int32) * FIXED
        for p in self.pulses:
            flags[p.body] |= PRESCRIBED
        self._tab = class_tables(model, flags)
        self.ns = self._tab["ns"]
        self.n_classes = len(self._tab["flags"])
        self.fast = None
        if fast:
            sets = [Model.slot_blocks(model.stiffness_ops)]
            if self.has_dash:
                sets.append(Model.slot_blocks(model.operators(self.d, self.dbar)))
            self.fast = fast_path(self._tab, sets, model.mass_diag()[self._tab["rep"]],
                                  model.shape_id[self._tab["rep"]], self.N)
        self.has_fast = self.fast is not None
        self.fast_has = self.fast["has"] if self.has_fast else []
        self.fast_static_off = self.has_fast and self.fast["off"] is not None
        if self.has_fast:
            self._tab["flags"][self.fast["classes"]] |= FAST
        self._alloc()
        self._upload()
        self.step_count = 0
        self.t_start = 0.0
        self._cur = 0
        self.wall_s = 0.0
        self.body_steps = 0

    # ------------------------------------------------------------------ setup
    def _alloc(self):
        """Fields.  u is (N, 2): u[i, p] for the two ping-pong buffers p (runtime
        parity); w likewise with dashpots, else (N,) updated in place."""
        ft, n, ncl = self.ft, self.N, self.n_classes
        nop = 2 * self.model.n_types
        self.U = ti.Vector.field(3, ft)
        self.W = ti.Vector.field(3, ft)
        self.cls = ti.field(ti.i32)
        wdims = 2 if self.has_dash else 1
        if self.layout == "aos":        # per body: u (2 x 3), w (1 or 2 x 3), class
            body = ti.root.dense(ti.i, n)
            body.dense(ti.j, 2).place(self.U)
            (body.dense(ti.j, 2) if wdims == 2 else body).place(self.W)
            body.place(self.cls)
        else:                           # one array per buffer ("vec") or per component ("soa")
            parts = (lambda f: [f]) if self.layout == "vec" else \
                (lambda f: [f.get_scalar_field(k) for k in range(3)])
            for f in parts(self.U):
                ti.root.dense(ti.j, 2).dense(ti.i, n).place(f)
            for f in parts(self.W):
                (ti.root.dense(ti.j, 2).dense(ti.i, n) if wdims == 2 else ti.root.dense(ti.i, n)).place(f)
            ti.root.dense(ti.i, n).place(self.cls)
        self.Q = None                                    # forces(u) input, made on first use
        self.X = ti.Vector.field(2, ft, shape=n)
        self.cflag = ti.field(ti.i32, shape=ncl)
        self.coff = ti.field(ti.i32, shape=(ncl, self.ns))
        self.cop = ti.field(ti.i32, shape=(ncl, self.ns))
        self.cinvm = ti.Vector.field(3, ft, shape=ncl)
        self.cmass = ti.Vector.field(3, ft, shape=ncl)
        self.Ssum = ti.Matrix.field(3, 3, ft, shape=ncl)
        self.Cop = ti.Matrix.field(3, 3, ft, shape=max(nop, 1))
        if self.has_dash:
            self.Sdsum = ti.Matrix.field(3, 3, ft, shape=ncl)
            self.Cdop = ti.Matrix.field(3, 3, ft, shape=max(nop, 1))
        if self.n_pulses:
            p = self.n_pulses
            self.pb = ti.field(ti.i32, shape=p)
            self.pd = ti.field(ti.i32, shape=p)
            self.pA = ti.field(ti.f64, shape=p)
            self.pw = ti.field(ti.f64, shape=p)
            self.pt0 = ti.field(ti.f64, shape=p)
        self.acc = ti.field(ti.f64, shape=8)
        self.diss = ti.field(ti.f64, shape=2)            # reduced from the per-body sums below
        # per-body dissipated energy (f64), only for the mechanisms in use: a per-step
        # reduction into one scalar would be an atomic (a CAS loop on CPU) per body-step
        self.Drot = ti.field(ti.f64, shape=n) if self.has_rot else None
        self.Ddash = ti.field(ti.f64, shape=n) if self.has_dash else None

    def _upload(self):
        """All tables in one kernel (from_numpy would compile one kernel per field)."""
        m, tab, npf = self.model, self._tab, self.npf
        ncl, nop = self.n_classes, max(2 * m.n_types, 1)
        rep = tab["rep"]
        mass = m.mass_diag()[rep]
        invm = np.where(tab["flags"][:, None] & FIXED, 0.0, 1.0 / mass)
        ci = np.column_stack([tab["flags"], tab["off"], tab["op"]]).astype(np.int32)
        cf = np.column_stack([invm, mass]).astype(npf)
        s_b, c_b = Model.slot_blocks(m.stiffness_ops)
        mats = np.zeros((ncl, 2, 3, 3), npf)
        ops = np.zeros((nop, 2, 3, 3), npf)
        mats[:, 0] = _self_sums(tab, s_b)
        ops[:len(c_b.reshape(-1, 3, 3)), 0] = c_b.reshape(-1, 3, 3)
        if self.has_dash:
            sd, cd = Model.slot_blocks(m.operators(self.d, self.dbar))
            mats[:, 1] = _self_sums(tab, sd)
            ops[:len(cd.reshape(-1, 3, 3)), 1] = cd.reshape(-1, 3, 3)
        npl = max(self.n_pulses, 1)
        pi = np.zeros((npl, 2), np.int32)
        pf = np.zeros((npl, 3), np.float64)
        for k, p in enumerate(self.pulses):
            pi[k] = (p.body, p.dof)
            pf[k] = (p.amplitude, p.omega, p.t0)
        self._k_upload(tab["cls"].astype(np.int32), np.ascontiguousarray(m.x, dtype=npf), ci, cf,
                       mats, ops, pi, pf)

    @ti.kernel
    def _k_upload(self, cls: ti.types.ndarray(), x: ti.types.ndarray(), ci: ti.types.ndarray(),
                  cf: ti.types.ndarray(), mats: ti.types.ndarray(), ops: ti.types.ndarray(),
                  pi: ti.types.ndarray(), pf: ti.types.ndarray()):
        for i in range(self.N):
            self.cls[i] = cls[i]
            self.X[i] = ti.Vector([x[i, 0], x[i, 1]])
        for c in range(self.n_classes):
            self.cflag[c] = ci[c, 0]
            for s in ti.static(range(self.ns)):
                self.coff[c, s] = ci[c, 1 + s]
                self.cop[c, s] = ci[c, 1 + self.ns + s]
            for k in ti.static(range(3)):
                self.cinvm[c][k] = cf[c, k]
                self.cmass[c][k] = cf[c, 3 + k]
                for l in ti.static(range(3)):
                    self.Ssum[c][k, l] = mats[c, 0, k, l]
                    if ti.static(self.has_dash):
                        self.Sdsum[c][k, l] = mats[c, 1, k, l]
        for o in range(ops.shape[0]):
            for k, l in ti.static(ti.ndrange(3, 3)):
                self.Cop[o][k, l] = ops[o, 0, k, l]
                if ti.static(self.has_dash):
                    self.Cdop[o][k, l] = ops[o, 1, k, l]
        if ti.static(self.n_pulses > 0):
            for k in range(self.n_pulses):
                self.pb[k] = pi[k, 0]
                self.pd[k] = pi[k, 1]
                self.pA[k] = pf[k, 0]
                self.pw[k] = pf[k, 1]
                self.pt0[k] = pf[k, 2]
        self._zero_diss()

    def _check_live(self):
        if runtime.generation() != self._gen:
            raise RuntimeError("Taichi was re-initialised (tibrick.runtime.init with other settings) "
                               "after this RBSM was made: its fields are gone; make a new one")

    # ------------------------------------------------------------------ Taichi functions
    @ti.func
    def _w(self, i, p):
        """w_n of body i (buffer p with dashpots)."""
        r = ti.Vector.zero(self.ft, 3)
        if ti.static(self.has_dash):
            r = self.W[i, p]
        else:
            r = self.W[i]
        return r

    @ti.func
    def _set_w(self, i, p, value):
        if ti.static(self.has_dash):
            self.W[i, p] = value
        else:
            self.W[i] = value

    @ti.func
    def _gather(self, i, p, src: ti.template(), S: ti.template(), C: ti.template()):
        """-(S_sum q_i + sum_s C q_j) for the operator tables (S, C); q = src[., p]."""
        c = self.cls[i]
        f = -(S[c] @ src[i, p])
        for s in ti.static(range(self.ns)):
            o = self.cop[c, s]
            if o >= 0:
                f -= C[o] @ src[i + self.coff[c, s], p]
        return f

    @ti.func
    def _gather_fast(self, i, c, p, src: ti.template(), k: ti.template()):
        """_gather for a FAST class with operator set k (0 springs, 1 dashpots): the
        operators' nonzeros (and, when one class dominates, the neighbour offsets)
        are compile-time constants."""
        ui = src[i, p]
        f = ti.Vector.zero(self.ft, 3)
        for r, q, val in ti.static(self.fast["S"][k]):
            f[r] -= val * ui[q]
        for s in ti.static(range(len(self.fast_has))):
            if ti.static(self.fast_has[s]):
                j = i
                if ti.static(self.fast_static_off):
                    j = i + ti.static(self.fast["off"][s])
                else:
                    j = i + self.coff[c, s]
                uj = src[j, p]
                for r, q, val in ti.static(self.fast["C"][k][s]):
                    f[r] -= val * uj[q]
        return f

    @ti.func
    def _pulse(self, p, t):
        s = t - self.pt0[p]
        w = self.pw[p]
        r = ti.cast(0.0, ti.f64)
        if s >= 0.0 and s <= 4.0 * math.pi / w:
            r = PULSE_SCALE * self.pA[p] * (ti.sin(0.5 * w * s) - 0.5 * ti.sin(w * s))
        return r

    @ti.func
    def _pulse_rate(self, p, t):
        s = t - self.pt0[p]
        w = self.pw[p]
        r = ti.cast(0.0, ti.f64)
        if s >= 0.0 and s <= 4.0 * math.pi / w:
            r = PULSE_SCALE * self.pA[p] * 0.5 * w * (ti.cos(0.5 * w * s) - ti.cos(w * s))
        return r

    @ti.func
    def _prescribe(self, i, fl, vec, t, kind: ti.template()):
        """vec with the prescribed DOFs of body i set to f(t) (kind 0), f'(t) (kind 1)
        or the backward difference (f(t) - f(t - dt)) / dt (kind 2, the step's w)."""
        out = vec
        if ti.static(self.n_pulses > 0):
            if fl & PRESCRIBED:
                for k in ti.static(range(self.n_pulses)):
                    if self.pb[k] == i:
                        val = ti.cast(0.0, ti.f64)
                        if ti.static(kind == 0):
                            val = self._pulse(k, t)
                        elif ti.static(kind == 1):
                            val = self._pulse_rate(k, t)
                        else:
                            val = (self._pulse(k, t) - self._pulse(k, t - ti.static(self.dt))) \
                                / ti.static(self.dt)
                        for d in ti.static(range(3)):
                            if self.pd[k] == d:
                                out[d] = ti.cast(val, self.ft)
        return out

    @ti.func
    def _accel(self, i, c, p, fast: ti.template()):
        """(a, fd): acceleration from springs (u[., p]) and dashpots (w[., p]); fd the
        dashpot force.  ``fast``: use the compiled-in operators for FAST classes (the
        step kernels; the others keep to the tables, which compiles faster)."""
        a = ti.Vector.zero(self.ft, 3)
        fd = ti.Vector.zero(self.ft, 3)
        if ti.static(fast and self.has_fast):
            if self.cflag[c] == FAST:
                f = self._gather_fast(i, c, p, self.U, 0)
                if ti.static(self.has_dash):
                    fd = self._gather_fast(i, c, p, self.W, 1)
                    f += fd
                for k in ti.static(range(3)):
                    a[k] = f[k] * ti.static(self.fast["invm"][k])
            else:
                a, fd = self._accel_tables(i, c, p)
        else:
            a, fd = self._accel_tables(i, c, p)
        return a, fd

    @ti.func
    def _accel_tables(self, i, c, p):
        a = self._gather(i, p, self.U, self.Ssum, self.Cop) * self.cinvm[c]
        fd = ti.Vector.zero(self.ft, 3)
        if ti.static(self.has_dash):
            fd = self._gather(i, p, self.W, self.Sdsum, self.Cdop)
            a += fd * self.cinvm[c]
        return a, fd

    @ti.func
    def _step_body(self, i, p, t_new):
        """One leapfrog step of body i: reads buffer p, writes buffer 1 - p."""
        c = self.cls[i]
        fl = self.cflag[c]
        if fl & FIXED == 0:
            q = 1 - p
            a, fd = self._accel(i, c, p, True)
            dt = ti.static(self.dt)
            wi = self._w(i, p)
            wn = wi + dt * a
            if ti.static(self.has_rot):
                b = ti.static(self.beta)
                wn[2] = (wi[2] * (1.0 - b) + dt * a[2]) / (1.0 + b)
                om = ti.cast(0.5 * (wi[2] + wn[2]), ti.f64)
                self.Drot[i] += 2.0 * b * ti.cast(self.cmass[c][2], ti.f64) * om * om
            if ti.static(self.has_dash):
                self.Ddash[i] += -dt * ti.cast(fd.dot(0.5 * (wi + wn)), ti.f64)
            un = self._prescribe(i, fl, self.U[i, p] + dt * wn, t_new, 0)
            self._set_w(i, q, self._prescribe(i, fl, wn, t_new, 2))
            self.U[i, q] = un

    @ti.func
    def _velocity(self, i, c, p, t, a):
        """v_n = w_n + dt/2 a_n given a_n (springs + dashpots); zero on fixed bodies,
        f'(t) on prescribed DOFs."""
        fl = self.cflag[c]
        v = ti.Vector.zero(self.ft, 3)
        if fl & FIXED == 0:
            w = self._w(i, p)
            acc = a
            if ti.static(self.has_rot):
                acc[2] -= 2.0 * ti.static(self.beta / self.dt) * w[2]
            v = self._prescribe(i, fl, w + 0.5 * ti.static(self.dt) * acc, t, 1)
        return v

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _k_par(self, t0: ti.f64, p0: ti.i32, nsub: ti.template()):
        """nsub steps, one top-level parallel loop each."""
        for s in ti.static(range(nsub)):
            if ti.static(self.block_dim > 0):
                ti.loop_config(block_dim=self.block_dim)
            for i in range(self.N):
                self._step_body(i, (p0 + s) % 2, t0 + (s + 1) * self.dt)

    @ti.kernel
    def _k_ser(self, nsteps: ti.i32, t0: ti.f64, p0: ti.i32):
        """nsteps steps in one serial loop (small models: no launch or thread overhead)."""
        ti.loop_config(serialize=True)
        for s in range(nsteps):
            p = (p0 + s) % 2
            t1 = t0 + (s + 1) * self.dt
            for i in range(self.N):
                self._step_body(i, p, t1)

    @ti.kernel
    def _k_energy(self, t: ti.f64, p: ti.i32):
        for k in range(7):
            self.acc[k] = 0.0
        for i in range(self.N):
            c = self.cls[i]
            u = self.U[i, p]
            f = self._gather(i, p, self.U, self.Ssum, self.Cop)
            a = f * self.cinvm[c]
            if ti.static(self.has_dash):
                a += self._gather(i, p, self.W, self.Sdsum, self.Cdop) * self.cinvm[c]
            v = self._velocity(i, c, p, t, a)
            m = self.cmass[c]
            x = self.X[i]
            m0 = ti.cast(m[0], ti.f64)
            v0, v1, v2 = ti.cast(v[0], ti.f64), ti.cast(v[1], ti.f64), ti.cast(v[2], ti.f64)
            self.acc[0] += 0.5 * m0 * (v0 * v0 + v1 * v1)
            self.acc[1] += 0.5 * ti.cast(m[2], ti.f64) * v2 * v2
            self.acc[2] += -0.5 * ti.cast(u.dot(f), ti.f64)
            self.acc[3] += m0 * v0
            self.acc[4] += m0 * v1
            self.acc[5] += m0 * (ti.cast(x[0], ti.f64) * v1 - ti.cast(x[1], ti.f64) * v0) \
                + ti.cast(m[2], ti.f64) * v2
            self.acc[6] += ti.cast(u.norm_sqr() + self._w(i, p).norm_sqr(), ti.f64)

    @ti.func
    def _zero_diss(self):
        for i in range(self.N):
            if ti.static(self.has_rot):
                self.Drot[i] = 0.0
            if ti.static(self.has_dash):
                self.Ddash[i] = 0.0

    @ti.kernel
    def _k_zero_diss(self):
        self._zero_diss()

    @ti.kernel
    def _k_sum_diss(self):
        self.diss[0] = 0.0
        self.diss[1] = 0.0
        for i in range(self.N):
            if ti.static(self.has_rot):
                self.diss[0] += self.Drot[i]
            if ti.static(self.has_dash):
                self.diss[1] += self.Ddash[i]

    @ti.kernel
    def _k_norm(self, p: ti.i32):
        self.acc[7] = 0.0
        for i in range(self.N):
            self.acc[7] += ti.cast(self.U[i, p].norm_sqr() + self._w(i, p).norm_sqr(), ti.f64)

    @ti.kernel
    def _k_vel(self, t: ti.f64, p: ti.i32, out: ti.types.ndarray()):
        for i in range(self.N):
            c = self.cls[i]
            a, fd = self._accel(i, c, p, False)
            v = self._velocity(i, c, p, t, a)
            for k in ti.static(range(3)):
                out[i, k] = v[k]

    @ti.kernel
    def _k_get_u(self, p: ti.i32, out: ti.types.ndarray()):
        for i in range(self.N):
            for k in ti.static(range(3)):
                out[i, k] = self.U[i, p][k]

    @ti.kernel
    def _k_load(self, t: ti.f64, u: ti.types.ndarray(), v: ti.types.ndarray()):
        """u -> u[., 0] (prescribed DOFs: f(t)), v -> w[., 0]; buffers 1 zeroed."""
        for i in range(self.N):
            ui = ti.Vector([u[i, 0], u[i, 1], u[i, 2]], self.ft)
            self.U[i, 0] = self._prescribe(i, self.cflag[self.cls[i]], ui, t, 0)
            self.U[i, 1] = ti.Vector.zero(self.ft, 3)
            self._set_w(i, 0, ti.Vector([v[i, 0], v[i, 1], v[i, 2]], self.ft))
            if ti.static(self.has_dash):
                self.W[i, 1] = ti.Vector.zero(self.ft, 3)

    @ti.kernel
    def _k_init_w(self, t: ti.f64, out: ti.types.ndarray()):
        """w[., 0] holds v_n: out gets w_n = v_n - dt/2 a_n (prescribed DOFs: the
        backward difference of f)."""
        for i in range(self.N):
            c = self.cls[i]
            fl = self.cflag[c]
            w = ti.Vector.zero(self.ft, 3)
            if fl & FIXED == 0:
                a, fd = self._accel(i, c, 0, False)
                v = self._w(i, 0)
                if ti.static(self.has_rot):
                    a[2] -= 2.0 * ti.static(self.beta / self.dt) * v[2]
                w = self._prescribe(i, fl, v - 0.5 * ti.static(self.dt) * a, t, 2)
            for k in ti.static(range(3)):
                out[i, k] = w[k]

    @ti.kernel
    def _k_store_w(self, w: ti.types.ndarray()):
        for i in range(self.N):
            self._set_w(i, 0, ti.Vector([w[i, 0], w[i, 1], w[i, 2]], self.ft))

    @ti.kernel
    def _k_forces(self, out: ti.types.ndarray()):
        for i in range(self.N):
            f = self._gather(i, 0, self.Q, self.Ssum, self.Cop)
            for k in ti.static(range(3)):
                out[i, k] = f[k]

    @ti.kernel
    def _k_put_q(self, u: ti.types.ndarray()):
        for i in range(self.N):
            self.Q[i, 0] = ti.Vector([u[i, 0], u[i, 1], u[i, 2]], self.ft)

    # ------------------------------------------------------------------ Python API
    @property
    def t(self) -> float:
        """Current time (s)."""
        return self.t_start + self.step_count * self.dt

    def set_state(self, u=None, v=None, t: float = 0.0) -> None:
        """Set displacements u and velocities v (N, 3) at time t (default zeros, t = 0).

        Fixed bodies are set to zero; prescribed DOFs follow their f(t), f'(t).
        Resets the dissipated energies.
        """
        self._check_live()
        n = self.N
        u = np.zeros((n, 3)) if u is None else np.array(u, dtype=float).reshape(n, 3)
        v = np.zeros((n, 3)) if v is None else np.array(v, dtype=float).reshape(n, 3)
        u[self.model.fixed] = 0.0
        v[self.model.fixed] = 0.0
        self.t_start, self.step_count, self._cur = float(t), 0, 0
        self._k_load(self.t, u.astype(self.npf), v.astype(self.npf))
        w = np.empty((n, 3), self.npf)
        self._k_init_w(self.t, w)
        self._k_store_w(w)
        self._k_zero_diss()

    def advance(self, n_steps: int, check: bool = True) -> None:
        """Advance ``n_steps`` steps; then (``check``) raise NumericalError if any
        displacement or velocity is not finite (one reduction)."""
        self._check_live()
        n_steps = int(n_steps)
        if n_steps < 0:
            raise InputError(f"n_steps must be >= 0, got {n_steps}")
        t0 = time.perf_counter()
        if self.serial:
            if n_steps:
                self._k_ser(n_steps, self.t, self._cur)
        else:
            b = self.block
            done = 0
            while n_steps - done >= b:
                self._k_par(self.t_start + (self.step_count + done) * self.dt, (self._cur + done) % 2, b)
                done += b
            while done < n_steps:
                self._k_par(self.t_start + (self.step_count + done) * self.dt, (self._cur + done) % 2, 1)
                done += 1
        self.step_count += n_steps
        self._cur = (self._cur + n_steps) % 2
        ti.sync()
        self.wall_s += time.perf_counter() - t0
        self.body_steps += n_steps * self.N
        if check:
            self.check_finite()

    def check_finite(self) -> None:
        """Raise NumericalError if the state has a non-finite value."""
        self._check_live()
        self._k_norm(self._cur)
        if not math.isfinite(self.acc[7]):
            raise NumericalError(self._failure_message())

    def _failure_message(self) -> str:
        dtc = self.dt_crit
        if dtc is None:
            try:
                from .operators.assemble import dt_crit

                dtc = dt_crit(self.model)
            except Exception:  # noqa: BLE001 - the message must come out anyway
                dtc = float("nan")
        return (f"non-finite displacements or velocities at t = {self.t:.6g} s (step {self.step_count}): "
                f"dt = {self.dt:.6g} s, dt_crit = {dtc:.6g} s")

    def displacements(self) -> np.ndarray:
        """(N, 3) u_n as float64."""
        self._check_live()
        out = np.empty((self.N, 3), self.npf)
        self._k_get_u(self._cur, out)
        return out.astype(np.float64)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(u_n, v_n), each (N, 3) float64."""
        u = self.displacements()
        out = np.empty((self.N, 3), self.npf)
        self._k_vel(self.t, self._cur, out)
        return u, out.astype(np.float64)

    def forces(self, u) -> np.ndarray:
        """Elastic generalised forces -K u (N, 3) for displacements u (every body as given)."""
        self._check_live()
        if self.Q is None:
            self.Q = ti.Vector.field(3, self.ft, shape=(self.N, 1))
        self._k_put_q(np.ascontiguousarray(np.asarray(u, dtype=float).reshape(self.N, 3), dtype=self.npf))
        out = np.empty((self.N, 3), self.npf)
        self._k_forces(out)
        return out.astype(np.float64)

    def energy(self) -> dict:
        """Energies (J) and momenta at the current step.

        Keys: kinetic_u, kinetic_theta, potential (1/2 u.K.u), total (the three
        summed), dissipated (all mechanisms), dissipated_rotational,
        dissipated_dashpot, balance (total + dissipated), momentum (P1, P2),
        angular_momentum (L3 about the origin, incl. spins), finite, t.
        """
        self._check_live()
        self._k_energy(self.t, self._cur)
        acc = self.acc.to_numpy()
        if self.has_rot or self.has_dash:
            self._k_sum_diss()
        diss = self.diss.to_numpy()
        ku, kth, pot = float(acc[0]), float(acc[1]), float(acc[2])
        total = ku + kth + pot
        dis = float(diss.sum())
        return dict(t=self.t, kinetic_u=ku, kinetic_theta=kth, potential=pot, total=total,
                    dissipated=dis, dissipated_rotational=float(diss[0]),
                    dissipated_dashpot=float(diss[1]), balance=total + dis,
                    momentum=(float(acc[3]), float(acc[4])), angular_momentum=float(acc[5]),
                    finite=bool(math.isfinite(acc[6])))

    @property
    def body_steps_per_s(self) -> float:
        """Throughput of :meth:`advance` so far (bodies x steps / wall seconds)."""
        return self.body_steps / self.wall_s if self.wall_s > 0 else float("nan")
