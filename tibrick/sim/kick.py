"""One body's velocity Verlet step, the per-body code of the step kernels of
:class:`~tibrick.sim.integrator.Integrator`.

In its leapfrog form (w_n = v_{n-1/2}), body i of class c steps from buffer p of the
:class:`~tibrick.sim.state.State` to buffer 1 - p as

    a_n = M_c^-1 f_i(u_n, w_n),    w_{n+1} = w_n + dt a_n,    u_{n+1} = u_n + dt w_{n+1},

where the force is the sum of the system's terms (:mod:`tibrick.sim.terms`), composed
at compile time and each gathered per body without atomics:

    f_i = sum_stiffness f_t(u)_i + sum_damping f_t(w_n)_i.

"diagonal" damping terms (the rotational damping of App. E) enter the kick by the
trapezoidal rule,

    w_{n+1,k} = (w_{n,k} (1 - b_k) + dt a_k) / (1 + b_k),    b_k = rate_k dt / 2,

unconditionally stable for that term.  The dissipated energy of each dissipative term
is the work of its force over each kick at the kick's mid velocity, accumulated per body
in f64 (``D``; a per-step reduction into one scalar would be an atomic per body-step).
With ground motion every free body also feels the inertial load -m a_g(t_n) (its
acceleration gets -a_g), whose work is kept the same way (``WG``).  Prescribed DOFs
(:class:`~tibrick.sim.excite.PulseTable`) are set to f(t) after the drift, and the
kick's w to the backward difference of f; fixed bodies are never updated.  The
full-step velocity v_n = w_n + dt/2 a_n is :meth:`BodyStep._velocity`'s.

On an energy step (``energy`` compiled in, ``want`` != 0 at run time) the step also
takes the body's share of the energies of step n from the forces it computes anyway
(:meth:`~tibrick.sim.energy.EnergyAccounting._energy_body`) and adds it to its block's
partial sums (:meth:`BodyStep._add_eparts`).

:class:`BodyStep` is a mixin of the integrator, as :class:`~tibrick.sim.lanes.LanesPath`
(the same step for L bodies at once) and :class:`~tibrick.sim.energy.EnergyAccounting`
are: its ``ti.func`` methods read the integrator's state, terms and tables (``state``,
``stiff``, ``damp``, ``diag``, ``diag_beta``, ``beta``, ``pre``, ``pulses``, ``ground``,
``has_ground``, ``has_fast``, ``fast_invm``, ``cflag``, ``cinvm``, ``cmass``, ``D``,
``WG``, ``eparts``, ``n_e``, ``dt``, ``ft``), and the integrator's kernels loop over
the bodies (or groups) and call :meth:`BodyStep._step_body`.  Taichi transforms each
use of a ``ti.func`` in every process, so the code is written for few statements.
"""

import taichi as ti

from .classes import FAST, FIXED, PRESCRIBED


class BodyStep:
    """The per-body step functions of the integrator (module docstring)."""

    @ti.func
    def _term_force(self, term: ti.template(), i, c, fl, src: ti.template(), p, fast: ti.template()):
        """One term's force on body i: with ``fast``, the compiled-in blocks of the
        dominant class when body i's class is FAST (flags ``fl``), else the tables."""
        f = ti.Vector.zero(self.ft, 3)
        if ti.static(fast and hasattr(term, "force_fast")):
            if fl == FAST:
                f = term.force_fast(i, c, src, p)
            else:
                f = term.force(i, c, src, p)
        else:
            f = term.force(i, c, src, p)
        return f

    @ti.func
    def _add_eparts(self, b, e):
        """eparts[b] += e (one thread steps block b), inside the energy step's branch.  The
        shares went into a register sum in the caller before.  With that sum, the energy
        step's plain steps (``want`` = 0) ran at 1.67x a :meth:`_k_par` step on ``aos``
        and 1.37x on ``lanes``.  They run at 1.36x and 1.15x now (ch. 4 wall, in one
        process; the energy steps themselves 2.04x -> 1.95x on ``aos``).  The sums are
        added in the same order, so they give the same bits."""
        for k in ti.static(range(self.n_e)):
            self.eparts[b, k] = self.eparts[b, k] + e[k]

    @ti.func
    def _prepass(self, src: ti.template(), p):
        """Pass 1 of the terms that have one (``prepass(src, p)``: top-level parallel
        loops, e.g. PDS's triangle stresses), before any body gathers from it."""
        for t in ti.static(self.pre):
            t.prepass(src, p)

    @ti.func
    def _sum(self, forces: ti.template()):
        """The sum of a (compile-time) list of force vectors, zero for none."""
        f = ti.Vector.zero(self.ft, 3)
        if ti.static(len(forces) > 0):
            f = forces[0]
            for k in ti.static(range(1, len(forces))):
                f = f + forces[k]
        return f

    @ti.func
    def _prescribe(self, i, fl, vec, t, kind: ti.template()):
        out = vec
        if ti.static(self.pulses.n > 0):
            if fl & PRESCRIBED:
                out = self.pulses.apply(i, vec, t, kind)
        return out

    @ti.func
    def _prescribe_step(self, i, fl, w, u, t):
        """(w, u) of the step to time t with the prescribed DOFs of body i (flags ``fl``) set
        (:meth:`~tibrick.sim.excite.PulseTable.step`: w the backward difference of f, u
        f(t)); unchanged elsewhere."""
        wo, uo = w, u
        if ti.static(self.pulses.n > 0):
            if fl & PRESCRIBED:
                wo, uo = self.pulses.step(i, w, u, t)
        return wo, uo

    @ti.func
    def _ground_acc(self, t):
        """(a_g1, a_g2, 0) at the step of time t; zero without ground motion."""
        g = ti.Vector.zero(self.ft, 3)
        if ti.static(self.has_ground):
            g = self.ground.at(t)
        return g

    @ti.func
    def _velocity(self, i, c, p, t, a, fast: ti.template() = False):
        """v_n = w_n + dt/2 a_n given a_n (all explicit terms); the diagonal terms'
        share -rate w_n; zero on fixed bodies, f'(t) on prescribed DOFs (``fast``: a
        FAST class, never prescribed)."""
        fl = self.cflag[c]
        v = ti.Vector.zero(self.ft, 3)
        if fl & FIXED == 0:
            w = self.state.w(i, p)
            acc = a - self._ground_acc(t)
            for k in ti.static(range(3)):
                if ti.static(self.beta[k] != 0.0):
                    acc[k] -= 2.0 * ti.static(self.beta[k] / self.dt) * w[k]
            v = w + 0.5 * ti.static(self.dt) * acc
            if ti.static(not fast):
                v = self._prescribe(i, fl, v, t, 1)
        return v

    @ti.func
    def _step_body(self, i, p, t_new, energy: ti.template(), want=0, fast: ti.template() = True, eb=0,
                   direct: ti.template() = True):
        """One leapfrog step of body i: reads buffer p, writes buffer 1 - p
        (:meth:`_kick_drift`, where a branch on the class picks the compiled-in blocks of
        the FAST classes or the tables; the tables alone without ``fast``: the bodies of
        "lanes" groups not all FAST).  With
        ``energy`` (compiled in) and ``want`` != 0 (at run time) it also takes body i's
        share of the energies of step n (:meth:`_energy_body`), from the same forces:
        it adds the share to block ``eb``'s partial sums (``direct``), or returns it (else
        zeros are returned; the lanes path's groups of the tables sum their bodies first)."""
        c = self.state.tag[i]
        fl = self.cflag[c]
        e = ti.Vector.zero(ti.f64, self.n_e)
        if fl & FIXED == 0:
            e = self._kick_drift(i, c, fl, p, t_new, ti.static(self.has_fast and fast), energy, want, eb, direct)
        return e

    @ti.func
    def _kick_drift(self, i, c, fl, p, t_new, fast: ti.template(), energy: ti.template(), want, eb=0,
                    direct: ti.template() = True):
        """Kick and drift of a free body of class c (flags ``fl``).  With ``fast`` compiled
        in, the force and the inverse mass are each a branch on ``fl == FAST`` (the
        compiled-in blocks and masses, or the tables) and the rest is one code for both:
        it had been two instances of this function, one per branch, and Taichi transforms
        each in every process (the two step kernels' transform 186 -> 146 ms, the same
        rate; the FAST classes are never prescribed, so their pulses' checks find
        nothing).  With ``energy`` and ``want`` != 0 its share of step n's energies, added to block ``eb``'s
        partial sums (``direct``) or returned (else zeros; ``want`` = 3: without the
        momenta, :meth:`advance`'s ``momenta``); with
        ``want`` = 2 the dissipated-energy and base-work records are left as they are, and
        so is w when the state keeps one w buffer (the step's u, and w with two buffers,
        go to the buffer the state does not read: :meth:`energy`)."""
        q = 1 - p
        fs = [self._term_force(t, i, c, fl, self.state.U, p, fast) for t in ti.static(self.stiff)]
        fd = [self._term_force(t, i, c, fl, self.state.W, p, fast) for t in ti.static(self.damp)]
        f = self._sum(fs + fd)
        a = ti.Vector.zero(self.ft, 3)
        if ti.static(fast):
            if fl == FAST:
                for k in ti.static(range(3)):
                    a[k] = f[k] * ti.static(self.fast_invm[k])
            else:
                a = f * ti.Vector([self.cinvm[c, k] for k in ti.static(range(3))])
        else:
            a = f * ti.Vector([self.cinvm[c, k] for k in ti.static(range(3))])
        dt = ti.static(self.dt)
        wi = self.state.w(i, p)
        e = ti.Vector.zero(ti.f64, self.n_e)
        if ti.static(energy):                   # a of the terms alone, as _k_energy's (_velocity adds -a_g)
            if want != 0:
                e = self._energy_body(i, c, p, t_new - dt, a, self._sum(fs), fd, wi, False, want != 3)
                if ti.static(direct):
                    self._add_eparts(eb, e)
        if ti.static(self.has_ground):
            a = a - self.ground.at(t_new - dt)
        wn = wi + dt * a
        for k in ti.static(range(3)):
            if ti.static(self.beta[k] != 0.0):
                b = ti.static(self.beta[k])
                wn[k] = (wi[k] * (1.0 - b) + dt * a[k]) / (1.0 + b)
        # the work of the dissipative forces over the step, at the velocity the body really has:
        # on a prescribed DOF that is the pulse's (f(t_new) - f(t)) / dt, not the kick's wn (a DOF
        # held at zero after its pulse does no work; counting dt a there made the balance O(dt));
        # u_{n+1} there is f(t_new) (a FAST class's flags are FAST alone: never prescribed)
        wq, un = self._prescribe_step(i, fl, wn, self.state.U[i, p] + dt * wn, t_new)
        commit = 1                              # want = 2: the energies only (Integrator.energy)
        if ti.static(energy):
            if want == 2:
                commit = 0
        if commit != 0:
            for m in ti.static(range(len(self.damp))):
                self.D[m][i] += -dt * ti.cast(fd[m].dot(0.5 * (wi + wq)), ti.f64)
            for m in ti.static(range(len(self.diag))):
                for k in ti.static(range(3)):
                    if ti.static(self.diag_beta[m][k] != 0.0):
                        om = ti.cast(0.5 * (wi[k] + wq[k]), ti.f64)
                        self.D[ti.static(len(self.damp) + m)][i] += 2.0 * ti.static(self.diag_beta[m][k]) \
                            * ti.cast(self.cmass[c, k], ti.f64) * om * om
            if ti.static(self.has_ground):          # the work of the inertial load -m a_g over the kick
                g = self.ground.at(t_new - dt)
                m0 = ti.cast(self.cmass[c, 0], ti.f64)
                self.WG[i] += -dt * m0 * (ti.cast(g[0], ti.f64) * ti.cast(0.5 * (wi[0] + wn[0]), ti.f64)
                                          + ti.cast(g[1], ti.f64) * ti.cast(0.5 * (wi[1] + wn[1]), ti.f64))
        if ti.static(self.state.two_w):
            self.state.set_w(i, q, wq)
        elif commit != 0:                       # one w buffer: it is the state's own
            self.state.set_w(i, q, wq)
        self.state.set_u(i, q, un)
        r = ti.Vector.zero(ti.f64, self.n_e)
        if ti.static(not direct):
            r = e
        return r
