"""The integrator's state in and out: set, checkpoint and restore it; read u_n, v_n and
a_n (all bodies, or per probe on the device); the stiffness forces at a given u.

:class:`StateIO` is a mixin of :class:`~tibrick.sim.integrator.Integrator`, as
:class:`~tibrick.sim.energy.EnergyAccounting` and :class:`~tibrick.sim.lanes.LanesPath`
are: its ``ti.func`` methods and kernels read the integrator's state, terms and tables
(``state``, ``stiff``, ``damp``, ``cflag``, ``cinvm``, ``beta``, ``pulses``, ``Q``,
``ft``, ``npf``, ``dt``, ``N``, ``_sum``, ``_prepass``, ``_prescribe``,
``_ground_acc``, ``_velocity``; ``_launchers``, where the per-probe kernel's
:class:`~tibrick.runtime.Launcher` is kept), and :meth:`StateIO.set_state` resets the energy
records through the :class:`~tibrick.sim.energy.EnergyAccounting` kernels.  The
stepping itself (:meth:`~tibrick.sim.integrator.Integrator.advance`) is the
integrator's.

Shapes: u, v, a, forces (N, 3) float64 in and out (u1, u2, theta3 per body); on the
device the state's own float type (:attr:`npf`).
"""

import numpy as np
import taichi as ti

from .. import runtime
from ..errors import InputError
from .classes import FIXED, PRESCRIBED
from .sampling import row_sum


class StateIO:
    """Setting and reading the integrator's state (module docstring)."""

    # ------------------------------------------------------------------ Taichi functions
    @ti.func
    def _accel_tables(self, i, c, p):
        """a_n from every explicit term by the tables, and the stiffness force alone."""
        fk = self._sum([t.force(i, c, self.state.U, p) for t in ti.static(self.stiff)])
        f = fk + self._sum([t.force(i, c, self.state.W, p) for t in ti.static(self.damp)])
        return f * ti.Vector([self.cinvm[c, k] for k in ti.static(range(3))]), fk

    @ti.func
    def _accel_body(self, i, p, t):
        """The acceleration a_n of body i at step n (time t, buffer p) that the
        integrator uses: M^-1 f(u_n, w_n) of every stiffness and explicit damping term,
        less rate_k w_n of the diagonal terms (so v_n = w_n + dt/2 a_n, as in
        :meth:`_velocity`); zero on fixed bodies; on prescribed DOFs the leapfrog's
        second difference (f(t + dt) - 2 f(t) + f(t - dt)) / dt^2.
        Needs pass 1 (:meth:`_prepass`) of the current u first."""
        c = self.state.tag[i]
        fl = self.cflag[c]
        a = ti.Vector.zero(self.ft, 3)
        if fl & FIXED == 0:
            a, fk = self._accel_tables(i, c, p)
            a = a - self._ground_acc(t)            # (x = x - y: a vector -= aborts under vector_codegen)
            w = self.state.w(i, p)
            for k in ti.static(range(3)):
                if ti.static(self.beta[k] != 0.0):
                    a[k] -= 2.0 * ti.static(self.beta[k] / self.dt) * w[k]
            if ti.static(self.pulses.n > 0):
                if fl & PRESCRIBED:                   # prescribed DOFs: the second difference of f
                    a = self.pulses.accel(i, a, t)
        return a

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _k_accel(self, t: ti.f64, p: ti.i32, out: ti.types.ndarray()):
        self._prepass(self.state.U, p)
        for i in range(self.N):
            a = self._accel_body(i, p, t)
            for k in ti.static(range(3)):
                out[i, k] = a[k]

    @ti.kernel
    def _k_accel_rows(self, t: ti.f64, p: ti.i32, indptr: ti.template(), col: ti.template(), wt: ti.template(),
                      out: ti.types.ndarray(), uout: ti.types.ndarray(), with_u: ti.template(),
                      sptr: ti.template(), scol: ti.template(), swt: ti.template(), sw: ti.template(),
                      sout: ti.types.ndarray(), ns: ti.i32):
        """out[r] = sum_e wt[e] a_n(col[e]) over row r's entries (a CSR row per probe; out
        (R, 3)): pass 1, if any, then only the sampled bodies; ``with_u``: uout[r] the same
        sum of u_n; and, in the same loop, the first ``ns`` rows of a second CSR set of u
        only (sptr, scol, swt: the strips, of :func:`~tibrick.sim.sampling.row_sum`'s width
        ``sw``, -1: no such set in this kernel; ns = 0: none this time): sout[r] = sum_e
        swt[e] u_n(scol[e])."""
        self._prepass(self.state.U, p)
        self._gather_rows(t, p, indptr, col, wt, out, uout, with_u, sptr, scol, swt, sw, sout, 1, ns)

    @ti.func
    def _gather_rows(self, t, p, indptr: ti.template(), col: ti.template(), wt: ti.template(), out: ti.template(),
                     uout: ti.template(), with_u: ti.template(), sptr: ti.template(), scol: ti.template(),
                     swt: ti.template(), sw: ti.template(), sout: ti.template(), na_on, ns):
        """:meth:`_k_accel_rows`'s loop (after pass 1), in the kernel that inlines it: the
        probes' rows when ``na_on`` = 1 (none for 0), then ``ns`` rows of the strips
        (:func:`~tibrick.sim.sampling.row_sum` of width ``sw``; ``sw`` = -1: none compiled
        in); one thread on the CPU (a few hundred rows: Taichi's parallel dispatch costs
        more).  Inlined in the energy step too, which compiles under
        :func:`tibrick.runtime.vector_codegen` on the lanes path: its sums are written
        ``x = x + y`` (a vector ``+=`` aborts there)."""
        na = ti.static(indptr.shape[0] - 1)
        if ti.static(self.serial_reduce):               # the CPU: a few rows, one thread
            ti.loop_config(serialize=True)
        for r in range(na * na_on + ns):
            if r < na * na_on:
                acc = ti.Vector.zero(self.ft, 3)
                uacc = ti.Vector.zero(self.ft, 3)
                for e in range(indptr[r], indptr[r + 1]):
                    acc = acc + wt[e] * self._accel_body(col[e], p, t)
                    if ti.static(with_u):
                        uacc = uacc + wt[e] * self.state.U[col[e], p]
                for d in ti.static(range(3)):
                    out[r, d] = acc[d]
                    if ti.static(with_u):
                        uout[r, d] = uacc[d]
            elif ti.static(sw >= 0):
                q = r - na * na_on
                uacc = row_sum(sptr, scol, swt, sw, self.state.U, p, q, self.ft)
                for d in ti.static(range(3)):
                    sout[q, d] = uacc[d]

    @ti.kernel
    def _k_vel(self, t: ti.f64, p: ti.i32, out: ti.types.ndarray()):
        self._prepass(self.state.U, p)
        for i in range(self.N):
            c = self.state.tag[i]
            a, fk = self._accel_tables(i, c, p)
            v = self._velocity(i, c, p, t, a)
            for k in ti.static(range(3)):
                out[i, k] = v[k]

    @ti.kernel
    def _k_load(self, t: ti.f64, u: ti.types.ndarray(), v: ti.types.ndarray()):
        """u -> u[., 0] (prescribed DOFs: f(t)), v -> w[., 0]; buffers 1 zeroed."""
        for i in range(self.N):
            ui = ti.Vector([u[i, 0], u[i, 1], u[i, 2]], self.ft)
            self.state.set_u(i, 0, self._prescribe(i, self.cflag[self.state.tag[i]], ui, t, 0))
            self.state.set_u(i, 1, ti.Vector.zero(self.ft, 3))
            self.state.set_w(i, 0, ti.Vector([v[i, 0], v[i, 1], v[i, 2]], self.ft))
            if ti.static(self.state.two_w):
                self.state.set_w(i, 1, ti.Vector.zero(self.ft, 3))

    @ti.kernel
    def _k_init_w(self, t: ti.f64, out: ti.types.ndarray()):
        """w[., 0] holds v_n: out gets w_n = v_n - dt/2 a_n (prescribed DOFs: the
        backward difference of f)."""
        self._prepass(self.state.U, 0)
        for i in range(self.N):
            c = self.state.tag[i]
            fl = self.cflag[c]
            w = ti.Vector.zero(self.ft, 3)
            if fl & FIXED == 0:
                a, fk = self._accel_tables(i, c, 0)
                a = a - self._ground_acc(t)            # (x = x - y: a vector -= aborts under vector_codegen)
                v = self.state.w(i, 0)
                for k in ti.static(range(3)):
                    if ti.static(self.beta[k] != 0.0):
                        a[k] -= 2.0 * ti.static(self.beta[k] / self.dt) * v[k]
                w = self._prescribe(i, fl, v - 0.5 * ti.static(self.dt) * a, t, 2)
            for k in ti.static(range(3)):
                out[i, k] = w[k]

    @ti.kernel
    def _k_store_w(self, w: ti.types.ndarray()):
        for i in range(self.N):
            self.state.set_w(i, 0, ti.Vector([w[i, 0], w[i, 1], w[i, 2]], self.ft))

    @ti.kernel
    def _k_forces(self, out: ti.types.ndarray()):
        self._prepass(self.Q, 0)
        for i in range(self.N):
            c = self.state.tag[i]
            f = self._sum([t.force(i, c, self.Q, 0) for t in ti.static(self.stiff)])
            for k in ti.static(range(3)):
                out[i, k] = f[k]

    @ti.kernel
    def _k_put_q(self, u: ti.types.ndarray()):
        for i in range(self.N):
            self.Q[i, 0] = ti.Vector([u[i, 0], u[i, 1], u[i, 2]], self.ft)
    # ------------------------------------------------------------------ Python API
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
        self.state.reset(t)
        # at rest before every pulse (the common start): a_n = 0 and every f(t) = f(t - dt) = 0,
        # so w_n = v_n = 0 and the half kicks are 0, exactly what the kernels below give; a
        # warm run then compiles neither (0.2 to 0.4 s of Taichi's per-process AST transform),
        # and a state never written yet (all zero as allocated) is what the load would write
        at_rest = (not self.has_ground and not u.any() and not v.any()
                   and all(float(t) - p.t0 <= 0.0 for p in self.system.pulses))
        if not (at_rest and self.state.fresh):
            self._k_load(self.t, u.astype(self.npf), v.astype(self.npf))
            self.state.fresh = False
        if not at_rest:
            w = np.empty((n, 3), self.npf)
            self._k_init_w(self.t, w)
            self._k_store_w(w)
        self._k_zero_diss()
        self._half0 = np.zeros(len(self.D))
        self._fused = None
        if self.has_ground:
            self._k_zero_ground()
        if (self.D or self.has_ground) and not at_rest:     # dissipated counts from t: no half kick before it
            self._k_energy(self.t, self.state.parity, self._eout)
            acc = self._energy_sums()
            self._half0 = acc[7:7 + len(self.D)]
            if self.has_ground:
                self._gw0 = float(acc[self._ng])
                self._gref = self._ground_cross(self.t, np.array([acc[3], acc[4]]))

    def checkpoint(self) -> dict:
        """Everything needed to go on bit for bit (:meth:`restore`): the state's raw u_n
        and w_n (:meth:`State.to_numpy`, its precision), t0, step, dt, and the dissipation
        bookkeeping: ``D`` (n_dissipative, N) f64, the per-body work of each dissipative
        term so far, and ``half0``, the half kick at :meth:`set_state`."""
        self._check_live()
        d = self.state.to_numpy()
        d["D"] = (np.stack([f.to_numpy() for f in self.D]) if self.D else np.zeros((0, self.N)))
        d["half0"] = np.asarray(self._half0, np.float64)
        if self.has_ground:                      # the base's work so far, per body, and its references
            d["WG"] = self.WG.to_numpy()
            d["gw0"] = np.float64(self._gw0)
            d["gref"] = np.float64(self._gref)
        return d

    def restore(self, d: dict) -> None:
        """Go on from :meth:`checkpoint`'s dict of an integrator of the same system and dt."""
        self._check_live()
        if abs(float(d["dt"]) - self.dt) > 0 or np.shape(d["u"]) != (self.N, 3):
            raise InputError(f"checkpoint of {np.shape(d['u'])[0]} bodies at dt = {float(d['dt']):.17g} s; "
                             f"this simulation has {self.N} bodies at dt = {self.dt:.17g} s")
        self.state.from_numpy(d)
        D = np.asarray(d["D"], np.float64)
        if D.shape != (len(self.D), self.N):
            raise InputError(f"checkpoint holds {D.shape[0]} dissipated-energy records; this simulation "
                             f"has {len(self.D)} dissipative terms")
        for f, row in zip(self.D, D):
            f.from_numpy(np.ascontiguousarray(row))
        self._half0 = np.asarray(d["half0"], np.float64).copy()
        self._fused = None
        if self.has_ground:
            self.WG.from_numpy(np.ascontiguousarray(d["WG"], np.float64))
            self._gw0 = float(d["gw0"])
            self._gref = float(d["gref"])

    def displacements(self) -> np.ndarray:
        """(N, 3) u_n as float64."""
        self._check_live()
        return self.state.displacements().astype(np.float64)

    def velocities(self) -> np.ndarray:
        """(N, 3) the full-step velocity v_n as float64."""
        self._check_live()
        out = np.empty((self.N, 3), self.npf)
        self._k_vel(self.t, self.state.parity, out)
        return out.astype(np.float64)

    def accelerations(self) -> np.ndarray:
        """(N, 3) the acceleration a_n of the current step as float64, the one of
        v_n = w_n + dt/2 a_n (:meth:`velocities`): M^-1 f(u_n, w_n) of the stiffness and
        explicit damping terms, less rate_k w_n of the diagonal ones (the rotational
        damping); zero on fixed bodies; on prescribed DOFs the second difference of f(t).
        Without diagonal terms it is the kick's (w_{n+1} - w_n) / dt exactly; with them
        the trapezoidal kick divides by 1 + rate dt / 2, an O(dt) difference."""
        self._check_live()
        out = np.empty((self.N, 3), self.npf)
        self._k_accel(self.t, self.state.parity, out)
        return out.astype(np.float64)

    def sample_accelerations(self, indptr, col, weights, out, u_out=None, also=None, also_out=None) -> None:
        """``out[r] = sum_e weights[e] a_n(col[e])`` for the CSR rows (``indptr`` (R + 1,),
        ``col``, ``weights`` Taichi fields; ``out`` an (R, 3) array of the state's float
        type, written in place), computing a_n (:meth:`accelerations`) only for those
        bodies after pass 1 of the terms that have one
        (:class:`~tibrick.sim.sampling.DeviceSampler`); with ``u_out`` (an array like
        ``out``) also ``u_out[r] = sum_e weights[e] u_n(col[e])`` in the same launch (a
        launch costs 40 to 85 us on the CPU).

        ``also``: (indptr, col, weights, width) of a second CSR set, of u only (the
        strips: its fields and :func:`~tibrick.sim.sampling.row_width`; without the width,
        rows of any length), gathered in the
        same launch into ``also_out`` (R2, 3) when that is given (None: none of them this
        time, the same kernel)."""
        self._check_live()
        if also is None:                        # (no second set: its code compiled out, width -1)
            also, also_out = (indptr, col, weights, -1), None
        elif len(also) == 3:                    # (fields alone: rows of any length, the loop)
            also = (*also, 0)
        ns = 0 if also_out is None else also[0].shape[0] - 1
        fields = (indptr, col, weights, *also[:3])               # the template arguments (and u_out's flag)
        key = ("rows", u_out is not None, also[3], *map(id, fields))
        lp = self._launchers.get(key)
        if lp is None:                          # (it keeps the fields: their ids stay theirs)
            lp = self._launchers[key] = runtime.Launcher(self._k_accel_rows, 0.0, 0, indptr, col, weights, out, out,
                                                         u_out is not None, *also, out, 0, keep=fields)
        lp(self.t, self.state.parity, out, out if u_out is None else u_out, out if also_out is None else also_out, ns)

    def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        """(u_n, v_n), each (N, 3) float64."""
        return self.displacements(), self.velocities()

    def forces(self, u) -> np.ndarray:
        """Generalised forces of the stiffness terms (N, 3) at displacements u (every
        body as given): -K u for linear terms."""
        self._check_live()
        if self.Q is None:
            self.Q = ti.Vector.field(3, self.ft, shape=(self.N, 1))
        self._k_put_q(np.ascontiguousarray(np.asarray(u, dtype=float).reshape(self.N, 3), dtype=self.npf))
        out = np.empty((self.N, 3), self.npf)
        self._k_forces(out)
        return out.astype(np.float64)

    # ------------------------------------------------------------------ ground motion
    def base_motion(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u_g, v_g, a_g) of the base at time t (default now), each (3,) (u1, u2, theta3
        components; theta3 zero); zeros without ground motion."""
        if not self.has_ground:
            return np.zeros(3), np.zeros(3), np.zeros(3)
        g = self.system.ground.motion(self.t if t is None else float(t))
        return tuple(np.array([x[0], x[1], 0.0]) for x in g)

    def total(self, u=None, v=None, t: float | None = None):
        """The state in the total frame: u + r u_g(t), v + r v_g(t) (every body, the base
        included; (N, 3) each, None passes through).  ``u``, ``v``: relative (what
        :meth:`snapshot` returns); without ground motion they are returned as given."""
        ug, vg, _ = self.base_motion(t)
        return (None if u is None else np.asarray(u, float) + ug,
                None if v is None else np.asarray(v, float) + vg)
