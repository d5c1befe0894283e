"""The blow-up watchdog of a run: non-finite values and runaway energy, checked on the device.

Every :data:`EVERY` steps :meth:`Watchdog.check` runs one kernel over the bodies of an
:class:`~tibrick.sim.integrator.Integrator`'s state (no neighbours, no forces: cheaper
than one step) and reads back two numbers:

* whether any u_n or w_n is non-finite;
* the kinetic energy of the half-step velocities, ``K_w = sum 1/2 w.M.w`` (f64).

On a blow-up a second kernel (:meth:`Watchdog._k_where`) finds the first body that is
not finite, how many are not, and the body holding the most of K_w.

It fires when a value is non-finite, or when ``K_w`` exceeds

    bound = FACTOR x E_in / max(1 - (dt / dt_crit)^2, 1e-3),

``E_in`` being the energy put in: the balance (total + dissipated) at the first check
once every pulse has ended (the initial energy plus the pulses' work), or the initial
energy when that is larger.  Why this is safe for a stable run: in each normal mode
of frequency omega_j, leapfrog keeps the amplitude of w at A_j omega_j while the
energy it reports never drops below ``1/2 A_j^2 omega_j^2 cos^2(theta_j / 2)``, with
``sin(theta_j / 2) = omega_j dt / 2 <= dt / dt_crit``; so ``K_w <= E / (1 - (dt /
dt_crit)^2)`` at every step once no pulse does work (damping only lowers it).  The
factor 10 on top is margin; ``1e-3`` caps the factor for dt >= dt_crit (``--force``).
While a pulse is still acting only the non-finite check runs (its work is not known
yet).  An unstable mode grows by a factor |lambda| per step (1.09 at dt = 1.001
dt_crit), from round-off: the bound catches it hundreds of steps before the values
overflow.

Each check that passes copies u_n and w_n into a device buffer (:meth:`save`, or in
the check's own launch: ``check(save=True)``), so that on a blow-up the run can put the
last good state back (:meth:`restore`) and write it as a snapshot.
"""

import math

import numpy as np
import taichi as ti

from .. import runtime

#: steps between two checks (a chunk boundary of the run loop, like a sample)
EVERY = 64
#: margin of the energy bound over the estimate for a stable run (module docstring)
FACTOR = 10.0
#: the least 1 - (dt / dt_crit)^2 the bound divides by
MIN_MARGIN = 1e-3
#: on the CPU, the check's two loops run in one thread below this many bodies: a serial
#: task loads faster than a parallel one in every process (the warm ch. 4 run's first
#: check and save: 56 to 90 ms -> 33 to 35 ms), and on that wall (146,570 bodies) the
#: serial check itself takes 1.4 to 3 ms against 2.8 to 7 ms in parallel (its sums are
#: then added in body order); above it, a check's share of 64 steps grows, and the two
#: threads pay (measured on the project's 2-vCPU machine)
SERIAL_BELOW = 1_000_000


@runtime.data_oriented
class Watchdog:
    """Checks an integrator's state for a blow-up (module docstring).

    Args:
      sim: the :class:`~tibrick.sim.integrator.Integrator`.
      dt_crit: its critical step (s).
    """

    def __init__(self, sim, dt_crit: float):
        self.sim = sim
        self.dt_crit = float(dt_crit)
        n, ft = sim.N, sim.ft
        self.serial = bool(getattr(sim, "serial_reduce", False)) and n < SERIAL_BELOW     # (the CPU)
        self.Ug = ti.Vector.field(3, ft, shape=n)
        self.Wg = ti.Vector.field(3, ft, shape=n)
        # _k_where: K_w of the finite bodies, max body K, first non-finite, argmax body, non-finite count
        self.out = ti.field(ti.f64, shape=5)
        self._res = np.zeros(2, np.float64)          # K_w and whether (or how many) non-finite, from _k_check
        self.e_in: float | None = None
        self.good_step: int | None = None
        self.checks = 0

    @property
    def ratio(self) -> float:
        """dt / dt_crit."""
        return self.sim.dt / self.dt_crit

    def bound(self) -> float | None:
        """The kinetic-energy bound (J), or None while E_in is not known."""
        if self.e_in is None:
            return None
        return FACTOR * self.e_in / max(1.0 - self.ratio ** 2, MIN_MARGIN)

    @ti.func
    def _kinetic(self, i, p):
        st = self.sim.state
        c = st.tag[i]
        m = ti.Vector([self.sim.cmass[c, k] for k in ti.static(range(3))])
        w = st.w(i, p)
        w0, w1, w2 = ti.cast(w[0], ti.f64), ti.cast(w[1], ti.f64), ti.cast(w[2], ti.f64)
        return 0.5 * (ti.cast(m[0], ti.f64) * (w0 * w0 + w1 * w1) + ti.cast(m[2], ti.f64) * w2 * w2)

    @ti.func
    def _finite(self, i, p, k):
        s = k + ti.cast(self.sim.state.U[i, p].norm_sqr(), ti.f64)
        return s == s and s < 1e300

    @ti.kernel
    def _k_check(self, p: ti.i32, bound: ti.f64, save: ti.i32, res: ti.types.ndarray(), n: ti.i32):
        """res[0] = K_w, res[1] > 0 where a body is not finite: two plain sums straight
        into ``res``, a host array the caller zeroes (:meth:`_launch`).  Then u_n and w_n
        are copied into the saved state when ``save`` = 2, or when ``save`` = 1 and the
        state is good (every body finite, K_w <= ``bound``): the check and the save of a
        run's guard are one kernel of two loops and nothing else (each kernel costs 20 to
        40 ms to load in every process, and each top-level task in it 7 to 10 ms more: a
        zeroing and a copy between the loops were two more, docs/performance.md).

        Below :data:`SERIAL_BELOW` bodies on the CPU (:attr:`serial`) both loops run in
        one thread and stop early: the first at the first body that is not finite
        (res[1] = 1, res[0] the bodies before it), the second at once when the state is
        not to be kept.  A loop with an exit and a trip count known only at run time
        (``n``: the bodies) is one that LLVM neither unrolls nor vectorises: the kernel's
        IR is then 170 lines, where the counting loops unrolled 8 to 10 times made it
        1,361, and its first launch in every run takes 17 ms against 61 ms (ch. 4 wall,
        10 interleaved runs, a slow phase).  In parallel, res[1] counts the bodies that
        are not finite and res[0] sums the finite ones (thread-local, then one add per
        thread).  :meth:`_k_where` gives a blow-up's own figures."""
        st = self.sim.state
        if ti.static(self.serial):
            ti.loop_config(serialize=True)
            for i in range(n):
                k = self._kinetic(i, p)
                if not self._finite(i, p, k):
                    res[1] = 1.0
                    break
                res[0] += k
            ti.loop_config(serialize=True)
            for i in range(n):
                if not (save == 2 or (save == 1 and res[1] == 0.0 and res[0] <= bound)):
                    break
                self.Ug[i] = st.U[i, p]
                self.Wg[i] = st.w(i, p)
        else:
            for i in range(n):
                k = self._kinetic(i, p)
                ok = self._finite(i, p, k)
                res[0] += ti.select(ok, k, 0.0)
                res[1] += ti.select(ok, 0.0, 1.0)
            for i in range(n):
                if save == 2 or (save == 1 and res[1] == 0.0 and res[0] <= bound):
                    self.Ug[i] = st.U[i, p]
                    self.Wg[i] = st.w(i, p)

    def _launch(self, bound: float, save: int) -> None:
        """:meth:`_k_check` of the current state, its sums into :attr:`_res`.  The body
        tables it reads (cmass, tag) are written first if they still wait: a watchdog can be
        made before the integrator's first launch, so that its buffers join the run's
        other fields (``tibrick.sim.run``), and this is the first of its kernels to run."""
        self.sim.upload.flush()
        self._res[:] = 0.0
        self._k_check(self.sim.state.parity, bound, save, self._res, self.sim.N)

    @ti.kernel
    def _k_where(self, p: ti.i32):
        """On a blow-up only: out[0] = K_w of the finite bodies, out[1] = the largest
        finite body K, out[3] = the first body holding it, out[2] = the first non-finite
        body (N: none), out[4] = how many are not finite."""
        n = ti.static(self.sim.N)
        self.out[0] = 0.0
        self.out[1] = 0.0
        self.out[2] = n
        self.out[3] = n
        self.out[4] = 0.0
        for i in range(n):
            k = self._kinetic(i, p)
            if self._finite(i, p, k):
                self.out[0] += k
                ti.atomic_max(self.out[1], k)
            else:
                self.out[4] += 1.0
                ti.atomic_min(self.out[2], ti.cast(i, ti.f64))
        for i in range(n):
            k = self._kinetic(i, p)
            if self._finite(i, p, k) and k == self.out[1]:
                ti.atomic_min(self.out[3], ti.cast(i, ti.f64))

    @ti.kernel
    def _k_restore(self):
        st = self.sim.state
        for i in range(ti.static(self.sim.N)):
            st.set_u(i, 0, self.Ug[i])
            st.set_u(i, 1, ti.Vector.zero(self.sim.ft, 3))
            st.set_w(i, 0, self.Wg[i])
            if ti.static(st.two_w):
                st.set_w(i, 1, ti.Vector.zero(self.sim.ft, 3))

    def check(self, save: bool = False) -> dict | None:
        """Check the current state; None when it is good, else a dict: ``reason``, ``body``,
        ``kinetic`` (K_w, J), ``bound`` (J or None).  ``save``: a good state is also kept
        (:meth:`save`), in the same launch."""
        self.checks += 1
        b = self.bound()
        st = self.sim.state
        self._launch(math.inf if b is None else b, 1 if save else 0)
        k, bad_seen = float(self._res[0]), float(self._res[1])
        if bad_seen == 0 and (b is None or k <= b):
            if save:
                self.good_step = st.step
            return None
        self._k_where(self.sim.state.parity)
        k_fin, _, bad, top, n_bad = (float(v) for v in self.out.to_numpy())
        n = self.sim.N
        if bad_seen > 0:
            return {"reason": f"non-finite displacement or velocity ({int(n_bad)} bodies)",
                    "body": int(bad) if bad < n else 0, "kinetic": k_fin, "bound": b}
        return {"reason": (f"kinetic energy {k:.4g} J above the watchdog's bound {b:.4g} J "
                           f"({FACTOR:g} x the {self.e_in:.4g} J put in / max(1 - (dt/dt_crit)^2, "
                           f"{MIN_MARGIN:g}))"),
                "body": int(top) if top < n else 0, "kinetic": k, "bound": b}

    def save(self) -> None:
        """Keep the current (good) state on the device (the check's kernel, its sums unread)."""
        self._launch(math.inf, 2)
        self.good_step = self.sim.state.step

    def restore(self) -> bool:
        """Put the last saved state back into the integrator (False when none was saved)."""
        if self.good_step is None:
            return False
        self._k_restore()
        st = self.sim.state
        st.fresh = False
        st.step, st.parity = int(self.good_step), 0
        return True

    def set_input(self, energy: float) -> None:
        """E_in (J): the largest energy put in so far (module docstring)."""
        e = float(energy)
        if math.isfinite(e):
            self.e_in = max(e, self.e_in if self.e_in is not None else -np.inf)
