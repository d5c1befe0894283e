"""The energy accounting of :class:`~tibrick.sim.integrator.Integrator`.

Energies and momenta at step n (time t_n, full-step velocity v_n = w_n + dt/2 a_n)
are sums over the bodies of

    kinetic_u = 1/2 m (v1^2 + v2^2),   kinetic_theta = 1/2 J v3^2,
    potential = -1/2 u_n . f_k(u_n)   (every stiffness term: 1/2 u.K u),
    P = m (v1, v2),   L3 = m (x1 v2 - x2 v1) + J v3,

and the dissipated energy of each dissipative term, the work of its force over each
kick at the kick's mid velocity, ``D_i += -dt f_d . (w_n + w_{n+1}) / 2`` (the
diagonal terms: ``2 b_k m_k ((w_n + w_{n+1}) / 2)^2``), accumulated per body in f64
by the step itself (:meth:`~tibrick.sim.kick.BodyStep._kick_drift`); the first half of kick n has
dissipated ``dt/4 f_d . (w_n + v_n)`` more by t_n, added at the sample.  With ground
motion, the work WG of the inertial load -m a_g is kept the same way and the energies
are turned into the total frame (:meth:`EnergyAccounting._ground_energy`,
docs/ground.md).

The sums are per-block partial sums, each block summed in body order by one thread,
the blocks then in block order (:meth:`EnergyAccounting._sum_blocks`): no contended
atomics, and the same bits for any thread count (docs/simulator.md, determinism).
Columns of :attr:`eparts` (``n_e`` of them): kinetic_u, kinetic_theta, potential, P1,
P2, L3, |u|^2 + |w|^2 (finiteness), the current half kick of each dissipative term,
then each term's D (kicks 0 .. n-1); with ground motion two more from column ``_ng``:
the inertial load's current half kick and WG.

:class:`EnergyAccounting` is a mixin of the integrator, as
:class:`~tibrick.sim.lanes.LanesPath` is: its ``ti.func`` methods and kernels read
the integrator's state, terms and tables (``state``, ``damp``, ``diag``,
``diag_beta``, ``dissipative``, ``cflag``, ``cmass``, ``X``, ``ground``,
``has_ground``, ``dt``, ``N``, ``_velocity``, ``_accel_tables``, ``_prepass``), and
:meth:`EnergyAccounting.energy` steps without committing through the integrator's
energy step (``_k_step1`` with ``want`` = 2), so that a run compiles no energy kernel
of its own.
"""

import math

import numpy as np
import taichi as ti

from .classes import FIXED

ENERGY_BLOCK = {"cpu": 1024, "cuda": 64}   # the most bodies per partial sum of the energy reduction
# Taichi 1.7's CPU backend runs a top-level loop of a few hundred iterations on one thread
# (measured: 144 to 576 iterations of equal work took the 1-thread time with 2 threads,
# 1024 and more split evenly), so the energy's block loop has at least this many blocks
ENERGY_MIN_BLOCKS = {"cpu": 2048, "cuda": 1}
ENERGY_MIN_BLOCK = 16


def energy_block(n: int, arch: str, lanes: int = 1) -> int:
    """Bodies per partial sum of the energy reduction for n bodies: ENERGY_BLOCK, made
    smaller (down to ENERGY_MIN_BLOCK) so that there are ENERGY_MIN_BLOCKS blocks, then
    rounded up to a multiple of ``lanes`` (the "lanes" state's groups: powers of 2 that
    divide ENERGY_MIN_BLOCK and ENERGY_BLOCK)."""
    key = "cpu" if arch == "cpu" else "cuda"
    b = max(ENERGY_MIN_BLOCK, min(ENERGY_BLOCK[key], -(-n // ENERGY_MIN_BLOCKS[key])))
    return -(-b // lanes) * lanes


class EnergyAccounting:
    """Energies, momenta and dissipation records of an integrator (module docstring)."""

    def _init_energy(self, n: int) -> None:
        """The energy records of n bodies: the block partial sums (:attr:`eparts`, their
        sum :attr:`_eout`), the dissipated energy per body and dissipative term
        (:attr:`D`) and, with ground motion, the work of the inertial load (:attr:`WG`);
        after the integrator has set ``dissipative``, ``has_ground``, ``settings`` and
        ``state``."""
        self.WG = ti.field(ti.f64, shape=n if self.has_ground else 1)   # per body: work of -m a_g
        self._gw0 = 0.0                                      # the half kick's value at set_state
        self._gref = 0.0                                     # v_g . P_rel + m_tot |v_g|^2 / 2 at set_state
        # the columns of eparts (module docstring); _ng: the first ground-motion column
        self._ng = 7 + 2 * len(self.dissipative)
        self.n_e = self._ng + (2 if self.has_ground else 0)
        self.eblock = energy_block(n, self.settings["arch"], self.state.lanes)
        self.n_eblk = (n + self.eblock - 1) // self.eblock
        self.eparts = ti.field(ti.f64, shape=(self.n_eblk, self.n_e))
        self._eout = np.zeros(self.n_e, np.float64)       # their sum, written by the kernels in place
        self.D = [ti.field(ti.f64, shape=n) for _ in self.dissipative]
        self._half0 = np.zeros(len(self.dissipative))                       # its value at set_state

    @ti.func
    def _energy_body(self, i, c, p, t, a, fk, fd: ti.template(), w, fast: ti.template() = False, with_mom=1):
        """Body i's share of the energies and momenta of step n (time t, buffer p),
        given its acceleration a_n (all explicit terms, as the kick uses it), its
        stiffness force fk, the explicit damping forces fd and w_n: the columns of
        :attr:`eparts` (module docstring), in f64.  ``with_mom`` = 0 (at run time): the
        momenta left out (zeros; :meth:`Integrator.advance`'s ``momenta``)."""
        e = ti.Vector.zero(ti.f64, self.n_e)
        u = self.state.U[i, p]
        v = self._velocity(i, c, p, t, a, fast)
        if self.cflag[c] & FIXED == 0:
            # the first half of kick n (t_n - dt/2 .. t_n in velocity Verlet's half kicks) has
            # dissipated dt/2 P_n already; D (kicks 0 .. n-1) leaves it out: O(dt) otherwise
            for j in ti.static(range(len(self.damp))):
                e[7 + j] = -0.25 * ti.static(self.dt) * ti.cast(fd[j].dot(w + v), ti.f64)
            for j in ti.static(range(len(self.diag))):
                for k in ti.static(range(3)):
                    if ti.static(self.diag_beta[j][k] != 0.0):
                        vk = ti.cast(v[k], ti.f64)
                        e[ti.static(7 + len(self.damp) + j)] += ti.static(self.diag_beta[j][k]) \
                            * ti.cast(self.cmass[c, k], ti.f64) * vk * vk
        for j in ti.static(range(len(self.D))):
            e[ti.static(7 + len(self.D) + j)] = self.D[j][i]
        if ti.static(self.has_ground):
            if self.cflag[c] & FIXED == 0:           # the inertial load's first half kick, as for D
                g = self.ground.at(t)
                wv = w + v
                e[ti.static(self._ng)] = -0.25 * ti.static(self.dt) * ti.cast(self.cmass[c, 0], ti.f64) * (
                    ti.cast(g[0] * wv[0], ti.f64) + ti.cast(g[1] * wv[1], ti.f64))
            e[ti.static(self._ng + 1)] = self.WG[i]
        m = ti.Vector([self.cmass[c, k] for k in ti.static(range(3))])
        m0 = ti.cast(m[0], ti.f64)
        v0, v1, v2 = ti.cast(v[0], ti.f64), ti.cast(v[1], ti.f64), ti.cast(v[2], ti.f64)
        e[0] = 0.5 * m0 * (v0 * v0 + v1 * v1)
        e[1] = 0.5 * ti.cast(m[2], ti.f64) * v2 * v2
        e[2] = -0.5 * ti.cast(u.dot(fk), ti.f64)
        if with_mom != 0:                       # (a run's samples between its last leave them out)
            x = ti.Vector([self.X[i, d] for d in ti.static(range(2))])
            e[3] = m0 * v0
            e[4] = m0 * v1
            e[5] = m0 * (ti.cast(x[0], ti.f64) * v1 - ti.cast(x[1], ti.f64) * v0) + ti.cast(m[2], ti.f64) * v2
        e[6] = ti.cast(u.norm_sqr() + w.norm_sqr(), ti.f64)
        return e

    @ti.kernel
    def _k_energy(self, t: ti.f64, p: ti.i32, eout: ti.types.ndarray()):
        """The energies of step n (time t, buffer p) into :attr:`eparts` (per-block
        partial sums, as the fused step writes them; the tables' forces), summed into
        ``eout``."""
        self._prepass(self.state.U, p)
        for b in range(self.n_eblk):
            acc = ti.Vector.zero(ti.f64, self.n_e)
            for i in range(b * self.eblock, ti.min(b * self.eblock + self.eblock, self.N)):
                c = self.state.tag[i]
                a, fk = self._accel_tables(i, c, p)
                fd = [term.force(i, c, self.state.W, p) for term in ti.static(self.damp)]
                acc += self._energy_body(i, c, p, t, a, fk, fd, self.state.w(i, p))
            for k in ti.static(range(self.n_e)):
                self.eparts[b, k] = acc[k]
        self._sum_blocks(eout)

    @ti.func
    def _sum_blocks(self, eout: ti.template()):
        """eout[k] = the blocks of :attr:`eparts` summed in block order, by one thread
        (Taichi's parallel dispatch costs about 85 us a loop on this CPU, measured; the
        7 to 13 x 2048 sums cost a few)."""
        s = ti.Vector.zero(ti.f64, self.n_e)
        ti.loop_config(serialize=True)
        for b in range(self.n_eblk):
            for k in ti.static(range(self.n_e)):
                s[k] += self.eparts[b, k]
        for k in ti.static(range(self.n_e)):
            eout[k] = s[k]

    @ti.func
    def _zero_diss(self):
        for i in range(self.N):
            for m in ti.static(range(len(self.D))):
                self.D[m][i] = 0.0

    @ti.kernel
    def _k_zero_diss(self):
        self._zero_diss()

    @ti.kernel
    def _k_zero_ground(self):
        for i in range(self.WG.shape[0]):
            self.WG[i] = 0.0

    def _energy_sums(self) -> np.ndarray:
        """The columns of :attr:`eparts` summed over the blocks, in block order: what the
        last :meth:`_k_energy` or energy step wrote into :attr:`_eout` (a copy)."""
        return self._eout.copy()

    def _energy_dict(self, acc: np.ndarray, t: float, momenta: bool = True) -> dict:
        nd = len(self.D)
        diss = acc[7 + nd:7 + 2 * nd] + acc[7:7 + nd] - self._half0
        ku, kth, pot = float(acc[0]), float(acc[1]), float(acc[2])
        total = ku + kth + pot
        dis = float(diss.sum())
        out = dict(t=t, kinetic_u=ku, kinetic_theta=kth, potential=pot, total=total,
                   dissipated=dis, balance=total + dis,
                   momentum=(float(acc[3]), float(acc[4])) if momenta else None,
                   angular_momentum=float(acc[5]) if momenta else None,
                   finite=bool(math.isfinite(acc[6])))
        for term, d in zip(self.dissipative, diss):
            out[f"dissipated_{term.name}"] = float(d)
        if self.has_ground:
            self._ground_energy(out, acc, t)
        return out

    def _ground_cross(self, t: float, p_rel: np.ndarray) -> float:
        """v_g . P_rel + m_tot |v_g|^2 / 2: total minus relative kinetic energy."""
        vg = self.system.ground.velocity(t)
        return float(vg @ p_rel + 0.5 * self.m_total * (vg @ vg))

    def _ground_energy(self, out: dict, acc: np.ndarray, t: float) -> None:
        """Turn energy()'s relative-frame numbers into the total frame and add work_base.

        With v = y' + r v_g and K r = 0 (a rigid translation strains nothing, C r = 0
        likewise): T = T_rel + v_g . P_rel + m_tot |v_g|^2 / 2, V unchanged, and
        E - E0 + D = W_rel + [v_g . P_rel + m_tot |v_g|^2 / 2] from t0, W_rel the work of
        the inertial loads -m a_g on y' (accounted per kick like the dissipations)."""
        p_rel = np.array([acc[3], acc[4]], float)
        cross = self._ground_cross(t, p_rel)
        w_rel = float(acc[self._ng + 1]) + float(acc[self._ng]) - self._gw0
        vg = self.system.ground.velocity(t)
        mx = self.model.mass_diag()[:, 0] @ self.model.x
        out["kinetic_u"] += cross
        out["total"] += cross
        out["balance"] = out["total"] + out["dissipated"]
        out["momentum"] = tuple(float(v) for v in p_rel + self.m_total * vg)
        out["angular_momentum"] += float(mx[0] * vg[1] - mx[1] * vg[0])
        out["work_base"] = w_rel + cross - self._gref
        out["work_inertial_relative"] = w_rel

    def energy(self, sample=None) -> dict:
        """Energies (J) and momenta at the current step.

        Keys: kinetic_u, kinetic_theta, potential (of every stiffness term), total
        (the three summed), dissipated (all dissipative terms), dissipated_<name>
        per dissipative term, balance (total + dissipated), momentum (P1, P2),
        angular_momentum (L3 about the origin, incl. spins), finite, t.

        Reduced without atomics: per-block partial sums in a fixed order, so the
        same state gives the same bits with any number of threads.

        ``sample``: also the attached samplers' sample of this step into these record
        rows, in the same launch (:meth:`Integrator.attach_samples`; only where the
        energy is fused, :attr:`fuse_energy`).
        """
        if not self.fuse_energy:
            if sample is not None:
                raise ValueError("energy(sample=) needs the fused energy step (fuse_energy)")
            return self.energy_by_kernel()
        self._check_live()
        # a step that commits nothing (its u, w go to the buffer the state does not read,
        # the dissipation records stay): the same sums as the fused sample, and a run
        # compiles no energy kernel of its own
        st = self.state
        with self._codegen():
            self._step1(st.t0 + st.step * self.dt, st.parity, 2, self.n_eblk, sample)
        return self._energy_dict(self._energy_sums(), self.t)

    def energy_by_kernel(self) -> dict:
        """:meth:`energy` from the energy kernel (the tables' forces, no step): the
        reference the fused sums are tested against."""
        self._check_live()
        self._k_energy(self.t, self.state.parity, self._eout)
        return self._energy_dict(self._energy_sums(), self.t)

    def energy_before(self) -> dict:
        """:meth:`energy` of the step the last ``advance(..., energy=True)`` started from
        (``momentum`` and ``angular_momentum`` None where it was asked with
        ``momenta=False`` and the energies were fused)."""
        if self._fused is None:
            raise RuntimeError("no energy was taken: call advance(n, energy=True) first")
        return self._fused
