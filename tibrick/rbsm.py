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
:meth:`tibrick.model.Model.operators` (the same as :mod:`tibrick.assemble`).

Damping (compiled in only when used; allocates nothing otherwise):

* rotational damping C33 = 2 zeta I33 omega_spin on each body's spin (App. E),
  trapezoidal in time (unconditionally stable for the damping term);
* mortar dashpots (d, dbar) (App. F), evaluated at the lagged velocity w_n
  (explicit; needs a second w buffer).

The dissipated energy of each mechanism is the work of its force over each
kick, accumulated in f64.

Prescribed DOFs (:class:`tibrick.excite.Pulse`) are set to f(t) every step;
fixed bodies (Model.fixed) are never updated and stay at zero.
"""

import math
import time

import numpy as np
import taichi as ti

from . import runtime
from .errors import InputError, NumericalError
from .excite import PULSE_SCALE, Pulse
from .model import Model

FIXED = 1
PRESCRIBED = 2
LAYOUTS = ("aos", "soa", "vec")
DEFAULT_LAYOUT = "aos"
DEFAULT_BLOCK = 4          # steps per launch of the parallel kernel
SERIAL_BELOW = 4000        # bodies: below this, one serial kernel runs all the steps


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
    """One simulation of a :class:`~tibrick.model.Model`.

    Args:
      model: the packing.
      dt: time step (s).
      precision, arch, threads: passed to :func:`tibrick.runtime.ensure` (None:
        keep the current settings, default cpu / f64).
      damping: None (the model's dashpots, no rotational damping), or a dict /
        object with ``rotational_zeta``, ``mortar_d``, ``mortar_dbar`` (the
        scene's [damping]) and optionally ``omega_spin`` (default: the lattice's).
      pulses: prescribed DOFs (:class:`tibrick.excite.Pulse`).
      dt_crit: the critical step if known (:func:`tibrick.assemble.dt_crit`);
        a dt above it raises NumericalError unless ``allow_unstable``.
      layout: "aos" | "soa" | "vec" storage of the per-body state.
      block: steps per launch of the parallel kernel (even).
      serial: run the steps in one serial kernel (default: below SERIAL_BELOW bodies).
    """

    def __init__(self, model: Model, dt: float, precision: str | None = None, arch: str | None = None,
                 damping=None, pulses=(), dt_crit: float | None = None, allow_unstable: bool = False,
                 layout: str = DEFAULT_LAYOUT, block: int = DEFAULT_BLOCK, serial: bool | None = None,
                 threads: int | None = None):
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
        self.N = model.n_bodies
        self.serial = (self.N < SERIAL_BELOW) if serial is None else bool(serial)
        self.pulses = tuple(pulses)
        for p in self.pulses:
            if not isinstance(p, Pulse):
                raise InputError(f"pulses must be tibrick.excite.Pulse, got {type(p).__name__}")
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
        self._alloc()
        self._upload()
        self.step_count = 0
        self.t_start = 0.0
        self._cur = 0
        self.wall_s = 0.0
        self.body_steps = 0

    # ------------------------------------------------------------------ setup
    def _alloc(self):
        ft, n, ncl = self.ft, self.N, self.n_classes
        nop = 2 * self.model.n_types
        vec = lambda: ti.Vector.field(3, ft)  # noqa: E731
        self.U0, self.U1, self.W = vec(), vec(), vec()
        self.W1 = vec() if self.has_dash else None
        self.cls = ti.field(ti.i32)
        state = [self.U0, self.U1, self.W] + ([self.W1] if self.has_dash else [])
        if self.layout == "aos":
            ti.root.dense(ti.i, n).place(*state, self.cls)
        elif self.layout == "vec":
            for f in state + [self.cls]:
                ti.root.dense(ti.i, n).place(f)
        else:
            for f in state:
                for k in range(3):
                    ti.root.dense(ti.i, n).place(f.get_scalar_field(k))
            ti.root.dense(ti.i, n).place(self.cls)
        self.U = (self.U0, self.U1)
        self.Wb = (self.W, self.W1 if self.has_dash else self.W)
        self.V = ti.Vector.field(3, ft, shape=n)         # scratch: velocities, forces
        self.Q = ti.Vector.field(3, ft, shape=n)         # scratch: forces(u) input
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
        self.diss = ti.field(ti.f64, shape=2)

    def _upload(self):
        m, tab, npf = self.model, self._tab, self.npf
        self.cls.from_numpy(tab["cls"])
        self.cflag.from_numpy(tab["flags"])
        self.coff.from_numpy(tab["off"])
        self.cop.from_numpy(tab["op"])
        rep = tab["rep"]
        mass = m.mass_diag()[rep]
        invm = np.where(tab["flags"][:, None] & FIXED, 0.0, 1.0 / mass)
        self.cmass.from_numpy(mass.astype(npf))
        self.cinvm.from_numpy(invm.astype(npf))
        s_b, c_b = Model.slot_blocks(m.stiffness_ops)
        self.Ssum.from_numpy(_self_sums(tab, s_b).astype(npf))
        if m.n_types:
            self.Cop.from_numpy(c_b.reshape(-1, 3, 3).astype(npf))
        if self.has_dash:
            sd, cd = Model.slot_blocks(m.operators(self.d, self.dbar))
            self.Sdsum.from_numpy(_self_sums(tab, sd).astype(npf))
            if m.n_types:
                self.Cdop.from_numpy(cd.reshape(-1, 3, 3).astype(npf))
        if self.n_pulses:
            self.pb.from_numpy(np.array([p.body for p in self.pulses], np.int32))
            self.pd.from_numpy(np.array([p.dof for p in self.pulses], np.int32))
            self.pA.from_numpy(np.array([p.amplitude for p in self.pulses], np.float64))
            self.pw.from_numpy(np.array([p.omega for p in self.pulses], np.float64))
            self.pt0.from_numpy(np.array([p.t0 for p in self.pulses], np.float64))
        self.X.from_numpy(m.x.astype(npf))
        self.diss.fill(0.0)

    def _check_live(self):
        if runtime.generation() != self._gen:
            raise RuntimeError("Taichi was re-initialised (tibrick.runtime.init with other settings) "
                               "after this RBSM was made: its fields are gone; make a new one")

    # ------------------------------------------------------------------ Taichi functions
    @ti.func
    def _gather(self, i, src: ti.template(), S: ti.template(), C: ti.template()):
        """-(S_sum q_i + sum_s C q_j) for the operator tables (S, C)."""
        c = self.cls[i]
        f = -(S[c] @ src[i])
        for s in ti.static(range(self.ns)):
            o = self.cop[c, s]
            if o >= 0:
                f -= C[o] @ src[i + self.coff[c, s]]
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
    def _accel(self, i, c, src: ti.template(), wsrc: ti.template()):
        """(a, fd): acceleration from the springs and dashpots (at w), and the dashpot force."""
        f = self._gather(i, src, self.Ssum, self.Cop)
        fd = ti.Vector.zero(self.ft, 3)
        if ti.static(self.has_dash):
            fd = self._gather(i, wsrc, self.Sdsum, self.Cdop)
        return (f + fd) * self.cinvm[c], fd

    @ti.func
    def _step_body(self, i, src: ti.template(), dst: ti.template(), wsrc: ti.template(),
                   wdst: ti.template(), t_new):
        c = self.cls[i]
        fl = self.cflag[c]
        if fl & FIXED == 0:
            a, fd = self._accel(i, c, src, wsrc)
            dt = ti.static(self.dt)
            wi = wsrc[i]
            wn = wi + dt * a
            if ti.static(self.has_rot):
                b = ti.static(self.beta)
                wn[2] = (wi[2] * (1.0 - b) + dt * a[2]) / (1.0 + b)
                om = ti.cast(0.5 * (wi[2] + wn[2]), ti.f64)
                self.diss[0] += 2.0 * b * ti.cast(self.cmass[c][2], ti.f64) * om * om
            if ti.static(self.has_dash):
                self.diss[1] += -dt * ti.cast(fd.dot(0.5 * (wi + wn)), ti.f64)
            un = src[i] + dt * wn
            if ti.static(self.n_pulses > 0):
                if fl & PRESCRIBED:
                    for p in ti.static(range(self.n_pulses)):
                        if self.pb[p] == i:
                            fnew = self._pulse(p, t_new)
                            fold = self._pulse(p, t_new - dt)
                            for k in ti.static(range(3)):
                                if self.pd[p] == k:
                                    un[k] = ti.cast(fnew, self.ft)
                                    wn[k] = ti.cast((fnew - fold) / dt, self.ft)
            wdst[i] = wn
            dst[i] = un

    @ti.func
    def _velocity(self, i, src: ti.template(), t):
        """v_n = w_n + dt/2 a_n (zero on fixed bodies, f'(t) on prescribed DOFs)."""
        c = self.cls[i]
        fl = self.cflag[c]
        v = ti.Vector.zero(self.ft, 3)
        if fl & FIXED == 0:
            a, fd = self._accel(i, c, src, self.W)
            w = self.W[i]
            if ti.static(self.has_rot):
                a[2] -= 2.0 * ti.static(self.beta / self.dt) * w[2]
            v = w + 0.5 * ti.static(self.dt) * a
            if ti.static(self.n_pulses > 0):
                if fl & PRESCRIBED:
                    for p in ti.static(range(self.n_pulses)):
                        if self.pb[p] == i:
                            for k in ti.static(range(3)):
                                if self.pd[p] == k:
                                    v[k] = ti.cast(self._pulse_rate(p, t), self.ft)
        return v

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _k_par(self, t0: ti.f64, cur: ti.template(), nsub: ti.template()):
        for s in ti.static(range(nsub)):
            for i in range(self.N):
                self._step_body(i, self.U[(cur + s) % 2], self.U[(cur + s + 1) % 2],
                                self.Wb[(cur + s) % 2], self.Wb[(cur + s + 1) % 2],
                                t0 + (s + 1) * self.dt)

    @ti.kernel
    def _k_ser(self, npairs: ti.i32, t0: ti.f64, cur: ti.template()):
        ti.loop_config(serialize=True)
        for s in range(npairs):
            t1 = t0 + (2 * s + 1) * self.dt
            for i in range(self.N):
                self._step_body(i, self.U[cur], self.U[1 - cur], self.Wb[cur], self.Wb[1 - cur], t1)
            for i in range(self.N):
                self._step_body(i, self.U[1 - cur], self.U[cur], self.Wb[1 - cur], self.Wb[cur],
                                t1 + self.dt)

    @ti.kernel
    def _k_energy(self, t: ti.f64, cur: ti.template()):
        for k in range(8):
            self.acc[k] = 0.0
        for i in range(self.N):
            c = self.cls[i]
            u = self.U[cur][i]
            f = self._gather(i, self.U[cur], self.Ssum, self.Cop)
            v = self._velocity(i, self.U[cur], t)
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
            self.acc[6] += ti.cast(u.norm_sqr() + self.W[i].norm_sqr(), ti.f64)

    @ti.kernel
    def _k_norm(self, cur: ti.template()):
        self.acc[7] = 0.0
        for i in range(self.N):
            self.acc[7] += ti.cast(self.U[cur][i].norm_sqr() + self.W[i].norm_sqr(), ti.f64)

    @ti.kernel
    def _k_vel(self, t: ti.f64, cur: ti.template()):
        for i in range(self.N):
            self.V[i] = self._velocity(i, self.U[cur], t)

    @ti.kernel
    def _k_init_w(self, t: ti.f64, cur: ti.template()):
        """W holds v_n on entry; V gets w_n = v_n - dt/2 a_n."""
        for i in range(self.N):
            c = self.cls[i]
            fl = self.cflag[c]
            w = ti.Vector.zero(self.ft, 3)
            if fl & FIXED == 0:
                a, fd = self._accel(i, c, self.U[cur], self.W)
                v = self.W[i]
                if ti.static(self.has_rot):
                    a[2] -= 2.0 * ti.static(self.beta / self.dt) * v[2]
                w = v - 0.5 * ti.static(self.dt) * a
                if ti.static(self.n_pulses > 0):
                    if fl & PRESCRIBED:
                        for p in ti.static(range(self.n_pulses)):
                            if self.pb[p] == i:
                                fn = self._pulse(p, t)
                                rate = (fn - self._pulse(p, t - ti.static(self.dt))) / ti.static(self.dt)
                                for k in ti.static(range(3)):
                                    if self.pd[p] == k:
                                        self.U[cur][i][k] = ti.cast(fn, self.ft)
                                        w[k] = ti.cast(rate, self.ft)
            self.V[i] = w

    @ti.kernel
    def _k_copy_w(self):
        for i in range(self.N):
            self.W[i] = self.V[i]

    @ti.kernel
    def _k_forces(self):
        for i in range(self.N):
            self.V[i] = self._gather(i, self.Q, self.Ssum, self.Cop)

    # ------------------------------------------------------------------ Python API
    @property
    def t(self) -> float:
        """Current time (s)."""
        return self.t_start + self.step_count * self.dt

    def set_state(self, u=None, v=None, t: float = 0.0) -> None:
        """Set displacements u and velocities v (N, 3) at time t (default zeros, t = 0).

        Fixed bodies are set to zero; prescribed DOFs to their f(t), f'(t).
        """
        self._check_live()
        n = self.N
        u = np.zeros((n, 3)) if u is None else np.array(u, dtype=float).reshape(n, 3)
        v = np.zeros((n, 3)) if v is None else np.array(v, dtype=float).reshape(n, 3)
        u[self.model.fixed] = 0.0
        v[self.model.fixed] = 0.0
        self._cur = 0
        self.U0.from_numpy(u.astype(self.npf))
        self.U1.from_numpy(np.zeros((n, 3), self.npf))
        self.W.from_numpy(v.astype(self.npf))
        self.t_start, self.step_count = float(t), 0
        self._k_init_w(self.t, 0)
        self._k_copy_w()
        if self.has_dash:
            self.W1.from_numpy(np.zeros((n, 3), self.npf))
        self.diss.fill(0.0)

    def advance(self, n_steps: int, check: bool = True) -> None:
        """Advance ``n_steps`` steps; then (``check``) raise NumericalError if any
        displacement or velocity is not finite (one reduction)."""
        self._check_live()
        n_steps = int(n_steps)
        if n_steps < 0:
            raise InputError(f"n_steps must be >= 0, got {n_steps}")
        t0 = time.perf_counter()
        left = n_steps
        if self.serial:
            if left >= 2:
                self._k_ser(left // 2, self.t, self._cur)
                self.step_count += 2 * (left // 2)
                left -= 2 * (left // 2)
        else:
            b = self.block
            while left >= b:
                self._k_par(self.t, self._cur, b)
                self.step_count += b
                left -= b
        while left > 0:
            self._k_par(self.t, self._cur, 1)
            self._cur ^= 1
            self.step_count += 1
            left -= 1
        ti.sync()
        self.wall_s += time.perf_counter() - t0
        self.body_steps += n_steps * self.N
        self._fix_w_buffer()
        if check:
            self.check_finite()

    def _fix_w_buffer(self):
        """With dashpots w ping-pongs with u: bring w_n back to W after an odd count."""
        if self.has_dash and self._cur == 1:
            self._k_swap_w()

    @ti.kernel
    def _k_swap_w(self):
        for i in range(self.N):
            self.W[i] = self.W1[i]

    def check_finite(self) -> None:
        """Raise NumericalError if the state has a non-finite value."""
        self._k_norm(self._cur)
        s = self.acc[7]
        if not math.isfinite(s):
            raise NumericalError(self._failure_message())

    def _failure_message(self) -> str:
        dtc = self.dt_crit
        if dtc is None:
            try:
                from .assemble import dt_crit

                dtc = dt_crit(self.model)
            except Exception:  # noqa: BLE001 - the message must come out anyway
                dtc = float("nan")
        return (f"non-finite displacements or velocities at t = {self.t:.6g} s (step {self.step_count}): "
                f"dt = {self.dt:.6g} s, dt_crit = {dtc:.6g} s")

    def displacements(self) -> np.ndarray:
        """(N, 3) u_n as float64."""
        self._check_live()
        return self.U[self._cur].to_numpy().astype(np.float64)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(u_n, v_n), each (N, 3) float64."""
        self._check_live()
        self._k_vel(self.t, self._cur)
        return self.displacements(), self.V.to_numpy().astype(np.float64)

    def forces(self, u) -> np.ndarray:
        """Elastic generalised forces -K u (N, 3) for displacements u (every body as given)."""
        self._check_live()
        self.Q.from_numpy(np.asarray(u, dtype=float).reshape(self.N, 3).astype(self.npf))
        self._k_forces()
        return self.V.to_numpy().astype(np.float64)

    def energy(self) -> dict:
        """Energies (J) and momenta at the current step.

        Keys: kinetic_u, kinetic_theta, potential (1/2 u.K.u), total (= the three
        summed), dissipated (all mechanisms), dissipated_rotational,
        dissipated_dashpot, balance (total + dissipated), momentum (P1, P2),
        angular_momentum (L3 about the origin, incl. spins), t.
        """
        self._check_live()
        self._k_energy(self.t, self._cur)
        acc = self.acc.to_numpy()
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
        return self.body_steps / self.wall_s if self.wall_s > 0 else float("nan")
