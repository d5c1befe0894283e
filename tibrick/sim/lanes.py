"""The "lanes" group path of :class:`~tibrick.sim.integrator.Integrator` (CPU).

A "lanes" :class:`~tibrick.sim.state.State` stores each displacement and velocity
component of L = :func:`~tibrick.sim.state.lanes_for` consecutive bodies side by side
(4 in f64, 8 in f32), group g holding bodies g L .. g L + L - 1.  The step kernels of
this path compile under :func:`tibrick.runtime.vector_codegen` (an L-vector statement is
one AVX2 instruction), so what they read are scalar fields and their vector sums are
written ``x = x + y``.  A group whose L bodies are all of the
dominant class (the integrator's ``gfast[g]``; static neighbour offsets) steps with
L-wide arithmetic: each force term's ``force_lanes`` gives the (3, L) force of the
group (the dominant class's blocks as compile-time constants), and the kick, drift,
dissipation records and, on an energy step, the energies are one L-vector
statement per component,

    w_{n+1} = w_n + dt M^-1 f(u_n, w_n),    u_{n+1} = u_n + dt w_{n+1},

exactly the arithmetic of :meth:`~tibrick.sim.kick.BodyStep._kick_drift` body by body (the same
bits: ``tests/test_lanes.py``).  Any other group (a prescribed, fixed or edge
body among its L) steps body by body by the class tables
(:meth:`~tibrick.sim.kick.BodyStep._step_body`, in a run-time loop: one copy of its code).

:class:`LanesPath` is a mixin of the integrator: its ``ti.func`` methods read the
integrator's state, terms and constants (``state``, ``stiff``, ``damp``, ``diag``,
``diag_beta``, ``beta``, ``fast_invm``, ``fast_mass``, ``D``, ``WG``, ``X``,
``ground``, ``dt``, ``ft``, ``n_e``, ``_ng``, ``gfast``, ``N``), so that the
integrator module keeps the integrator and this one the group arithmetic.
Taichi transforms a kernel's Python AST in every process, so the code is written
for few statements: reads written out at trace time, no helper ``ti.func`` per
lane.
"""

import numpy as np
import taichi as ti
from taichi.lang import impl as _ti_impl


class _CastF64:
    """``F64[v, L]``: the f64 L-vector of the L-vector v, cast lane by lane while Taichi
    compiles the caller (a whole-vector ``ti.cast`` does not compile under
    :func:`tibrick.runtime.vector_codegen` when it changes the type; a subscript, not a
    call, so that Taichi takes it for no foreign function)."""

    def __getitem__(self, idx):
        v, L = idx
        return ti.Vector([ti.cast(_ti_impl.subscript(None, v, lane), ti.f64) for lane in range(L)])


F64 = _CastF64()


def fast_groups(is_fast: np.ndarray, lanes: int, groups: int) -> np.ndarray:
    """(groups,) int32: 1 where all ``lanes`` bodies of a group are of the dominant
    class (``is_fast`` (N,) bool); a group's places past body N - 1 (the state's last
    groups, :attr:`~tibrick.sim.state.State.groups`) count as not."""
    full = np.zeros(groups * lanes, bool)
    full[:len(is_fast)] = is_fast
    return full.reshape(groups, lanes).all(axis=1).astype(np.int32)


class LanesPath:
    """The group step of a "lanes" state (module docstring): :meth:`_step_group`."""

    @ti.func
    def _step_group(self, g, p, t_new, energy: ti.template(), want=0, eb=0):
        """One step of group g's L bodies ("lanes" state): all of the dominant class ->
        :meth:`_kick_drift_lanes`, else body by body by the tables (:meth:`_step_body`);
        with ``energy`` and ``want`` != 0 the group's share of the energies is added to
        the block ``eb``'s partial sums (:meth:`~tibrick.sim.kick.BodyStep._add_eparts`; the bodies'
        shares of a group of the tables summed first, in body order)."""
        L = ti.static(self.state.lanes)
        e = ti.Vector.zero(ti.f64, self.n_e)
        if self.gfast[g] != 0:
            self._kick_drift_lanes(g, p, t_new, energy, want, eb)
        else:
            for lane in range(L):                   # a run-time loop: one copy of the body code
                i = g * L + lane
                if i < self.N:
                    e = e + self._step_body(i, p, t_new, energy, want, False, eb, False)
            if ti.static(energy):
                if want != 0:
                    self._add_eparts(eb, e)

    @ti.func
    def _kick_drift_lanes(self, g, p, t_new, energy: ti.template(), want, eb=0):
        """:meth:`_kick_drift` (``fast``) of the L bodies of group g, each quantity an
        L-vector per component: the same kick, drift and dissipation records; with
        ``energy`` and ``want`` != 0 the group's share of step n's energies added to block
        ``eb``'s partial sums (:meth:`_energy_lanes`, from the forces of the step)."""
        L = ti.static(self.state.lanes)
        st = self.state
        q = 1 - p
        pw_, qw_ = p * ti.static(int(st.two_w)), q * ti.static(int(st.two_w))   # w's buffers (one: 0)
        dt = ti.static(self.dt)
        fk = ti.Matrix.zero(self.ft, 3, L)
        for t in ti.static(self.stiff):
            fk = fk + t.force_lanes(g, st.U, p)
        fdm = [t.force_lanes(g, st.W, p) for t in ti.static(self.damp)]
        f = fk
        for m in ti.static(range(len(self.damp))):
            f = f + fdm[m]
        gacc = ti.Vector.zero(self.ft, 3)
        if ti.static(self.has_ground):
            gacc = self.ground.at(t_new - dt)
        # per component k an L-vector over the lanes (one Taichi statement each)
        wi = [st.Wr[k][g, pw_] for k in ti.static(range(3))]
        a = [ti.Vector([f[k, lane] for lane in ti.static(range(L))]) * ti.static(self.fast_invm[k])
             for k in ti.static(range(3))]
        if ti.static(energy):                   # a of the terms alone, as in _kick_drift
            if want != 0:
                self._add_eparts(eb, self._energy_lanes(g, p, t_new - dt, a, fk, fdm, wi, want != 3))
        wn = [ti.Vector.zero(self.ft, L) for _ in ti.static(range(3))]
        for k in ti.static(range(3)):
            ak = a[k]
            if ti.static(self.has_ground and k < 2):
                ak = a[k] - gacc[k]
            if ti.static(self.beta[k] != 0.0):
                b = ti.static(self.beta[k])
                wn[k] = (wi[k] * (1.0 - b) + dt * ak) / (1.0 + b)
            else:
                wn[k] = wi[k] + dt * ak
        commit = 1                              # want = 2: the energies only (Integrator.energy)
        if ti.static(energy):
            if want == 2:
                commit = 0
        if commit != 0:
            mid = [0.5 * (wi[k] + wn[k]) for k in ti.static(range(3))]
            for m in ti.static(range(len(self.damp))):
                pw = ti.Vector([fdm[m][0, lane] for lane in ti.static(range(L))]) * mid[0]
                for k in ti.static(range(1, 3)):
                    pw = pw + ti.Vector([fdm[m][k, lane] for lane in ti.static(range(L))]) * mid[k]
                for lane in ti.static(range(L)):
                    self.D[m][g * L + lane] += -dt * ti.cast(pw[lane], ti.f64)
            for m in ti.static(range(len(self.diag))):
                for k in ti.static(range(3)):
                    if ti.static(self.diag_beta[m][k] != 0.0):
                        om = F64[mid[k], L]
                        dk = ti.static(2.0 * self.diag_beta[m][k] * self.fast_mass[k]) * om * om
                        for lane in ti.static(range(L)):
                            self.D[ti.static(len(self.damp) + m)][g * L + lane] += dk[lane]
            if ti.static(self.has_ground):
                wg = ti.static(-self.dt * self.fast_mass[0]) * (
                    ti.cast(gacc[0], ti.f64) * F64[mid[0], L] + ti.cast(gacc[1], ti.f64) * F64[mid[1], L])
                for lane in ti.static(range(L)):
                    self.WG[g * L + lane] += wg[lane]
        store_w = commit                        # one w buffer: it is the state's own
        if ti.static(st.two_w):
            store_w = 1
        for k in ti.static(range(3)):
            un = st.Ur[k][g, p] + dt * wn[k]
            for lane in ti.static(range(L)):
                st.Uc[k][g, q, lane] = un[lane]
            if store_w != 0:
                for lane in ti.static(range(L)):
                    st.Wc[k][g, qw_, lane] = wn[k][lane]

    @ti.func
    def _energy_lanes(self, g, p, t, a, fk, fdm: ti.template(), wi: ti.template(), with_mom=1):
        """:meth:`_energy_body` of the L bodies of group g, all of the dominant class (free,
        never prescribed), summed over the lanes: a, wi (3 L-vectors each) the terms'
        acceleration and w_n, fk and fdm[m] (3, L) the stiffness and damping forces.
        Computed per component as L-vectors (f64 for the sums), so that the energy step
        of a "lanes" state costs about what its plain step does.  ``with_mom`` = 0 (at run
        time): the momenta left out (zeros; :meth:`Integrator.advance`'s ``momenta``)."""
        L = ti.static(self.state.lanes)
        st = self.state
        dt = ti.static(self.dt)
        m0, m2 = ti.static(self.fast_mass[0], self.fast_mass[2])
        gacc = ti.Vector.zero(self.ft, 3)
        if ti.static(self.has_ground):
            gacc = self.ground.at(t)
        kin_u = ti.Vector.zero(ti.f64, L)
        kin_t = ti.Vector.zero(ti.f64, L)
        pot = ti.Vector.zero(ti.f64, L)
        nrm = ti.Vector.zero(ti.f64, L)
        vs = [ti.Vector.zero(ti.f64, L) for _ in ti.static(range(3))]
        half = [ti.Vector.zero(ti.f64, L) for _ in ti.static(range(len(self.damp) + len(self.diag)))]
        gh = ti.Vector.zero(ti.f64, L)
        for k in ti.static(range(3)):
            acc = a[k]
            if ti.static(self.has_ground and k < 2):
                acc = a[k] - gacc[k]
            if ti.static(self.beta[k] != 0.0):
                acc = acc - ti.static(2.0 * self.beta[k] / self.dt) * wi[k]
            vk = wi[k] + ti.static(0.5 * self.dt) * acc
            v64 = F64[vk, L]
            vs[k] = v64
            uk = st.Ur[k][g, p]
            fkk = ti.Vector([fk[k, lane] for lane in ti.static(range(L))])
            if ti.static(k < 2):
                kin_u = kin_u + ti.static(0.5 * m0) * v64 * v64
            else:
                kin_t = kin_t + ti.static(0.5 * m2) * v64 * v64
            pot = pot - 0.5 * F64[uk * fkk, L]
            nrm = nrm + F64[uk * uk + wi[k] * wi[k], L]
            wv = wi[k] + vk
            for m in ti.static(range(len(self.damp))):
                fdk = ti.Vector([fdm[m][k, lane] for lane in ti.static(range(L))])
                half[m] = half[m] - 0.25 * dt * F64[fdk * wv, L]
            for m in ti.static(range(len(self.diag))):
                if ti.static(self.diag_beta[m][k] != 0.0):
                    j = ti.static(len(self.damp) + m)
                    half[j] = half[j] + ti.static(self.diag_beta[m][k] * self.fast_mass[k]) * v64 * v64
            if ti.static(self.has_ground and k < 2):
                gh = gh + ti.static(-0.25 * self.dt * m0) * F64[gacc[k] * wv, L]
        e = ti.Vector.zero(ti.f64, self.n_e)
        e[0], e[1], e[2] = kin_u.sum(), kin_t.sum(), pot.sum()
        e[6] = nrm.sum()
        if with_mom != 0:                       # (a run's samples between its last leave them out)
            x = [ti.Vector([ti.cast(self.X[g * L + lane, d], ti.f64) for lane in ti.static(range(L))])
                 for d in ti.static(range(2))]
            zero = ti.Vector.zero(ti.f64, L)
            ang = ((zero + (-m0 * x[1] * vs[0])) + (m0 * x[0] * vs[1])) + m2 * vs[2]
            e[3], e[4], e[5] = (zero + m0 * vs[0]).sum(), (zero + m0 * vs[1]).sum(), ang.sum()
        for j in ti.static(range(len(self.D))):
            e[ti.static(7 + j)] = half[j].sum()
            for lane in ti.static(range(L)):
                e[ti.static(7 + len(self.D) + j)] += self.D[j][g * L + lane]
        if ti.static(self.has_ground):
            e[ti.static(self._ng)] = gh.sum()
            for lane in ti.static(range(L)):
                e[ti.static(self._ng + 1)] += self.WG[g * L + lane]
        return e
