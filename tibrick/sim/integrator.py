"""Velocity Verlet on Taichi over the force terms of a :class:`~tibrick.sim.system.System`.

Time stepping
-------------
Velocity Verlet (kick, drift, force, kick) runs in its leapfrog form, which
produces the same u_n exactly:

    w_{n+1} = w_n + dt M^-1 f(u_n, w_n),    u_{n+1} = u_n + dt w_{n+1},

where w_n = v_{n-1/2}; the full-step velocity is v_n = w_n + dt/2 M^-1 f(u_n)
(computed only when asked: :meth:`Integrator.snapshot`, :meth:`Integrator.energy`),
and a_n = M^-1 f(u_n, w_n) likewise (:meth:`Integrator.accelerations`, and per
probe on the device, :meth:`Integrator.sample_accelerations`).
One parallel loop per step reads u_n (ping-pong buffers of the
:class:`~tibrick.sim.state.State`, so neighbours are read while the next u is
written, race free) and needs no force array.

The force is the sum of the system's terms (:mod:`tibrick.sim.terms`), composed
at compile time and gathered per body without atomics; each body's kick and drift,
with its damping, prescribed DOFs, ground load and dissipation records, is
:mod:`tibrick.sim.kick`'s (:class:`~tibrick.sim.kick.BodyStep`, a mixin of the
integrator).  The energies, momenta and those records are
:mod:`tibrick.sim.energy`'s (:class:`~tibrick.sim.energy.EnergyAccounting`, a mixin of
the integrator, like the "lanes" group path of :mod:`tibrick.sim.lanes` and the state's
input and output of :mod:`tibrick.sim.stateio`: set_state, checkpoint, restore, the
read-outs of u, v and a, and the forces at a given u).  This module keeps the
allocation, the step kernels (loops over the bodies or groups) and the Python API.

Bodies are compressed into classes (:mod:`tibrick.sim.classes`); the dominant
class's blocks are compiled in as constants.  Those choices, the state's layout and the
steps per launch are made on the host first (:func:`tibrick.sim.plan.plan`, the
integrator's :attr:`Integrator.plan`); the integrator allocates and compiles what they
ask for.  Prescribed DOFs
(:class:`tibrick.sim.excite.PulseTable`) are set to f(t) every step; fixed
bodies are never updated and stay at zero.

Ground motion (:class:`tibrick.ground.GroundMotion`, ``system.ground``)
-----------------------------------------------------------------------
The state is then the displacement relative to the moving base, y = u - r u_g(t)
(r: the rigid translation; the fixed bodies are the base, y = 0 there), and every
free body feels the inertial load -m a_g(t_n) (its acceleration gets -a_g, read from
a per-step table on the device, :class:`~tibrick.sim.excite.GroundTable`).  The
work of that load is accounted like the dissipations (per body, f64, the kick's
mid velocity).  :meth:`Integrator.energy` reports the energies in the total frame
(v = y' + r v_g) and ``work_base``, the work of the base reactions on the wall:
E(t) - E(0) + dissipated = work_base (docs/ground.md derives it).
"""

import contextlib
import math
import time

import numpy as np
import taichi as ti

from .. import runtime
from ..errors import InputError, NumericalError
from .classes import FAST
from .energy import EnergyAccounting
from .excite import GroundTable, PulseTable
from .kick import BodyStep
from .lanes import LanesPath, fast_groups
from .plan import (BLOCK_MIN_WORK, DEFAULT_BLOCK, DEFAULT_LAYOUT, LANES_MIN_WORK, SERIAL_BELOW,  # noqa: F401
                   default_block, default_layout, plan)
from .state import State
from .stateio import StateIO
from .terms import Context
from .upload import Upload

@runtime.data_oriented
class Integrator(BodyStep, StateIO, LanesPath, EnergyAccounting):
    """One simulation of a system: its state, and velocity Verlet over its terms.

    Args:
      system: bodies, force terms and pulses (:class:`~tibrick.sim.system.System`).
      dt: time step (s).
      precision, arch, threads: passed to :func:`tibrick.runtime.ensure` (None:
        keep the current settings, default cpu / f64).
      dt_crit: the critical step if known; a dt above it raises NumericalError
        unless ``allow_unstable``.
      layout: "aos" | "soa" | "vec" | "lanes" storage of the per-body state (None:
        :func:`default_layout`, which ``work`` informs).
      work: the body-steps the caller means to run (bodies x steps; None: unknown):
        only for the default layout and block.
      block: steps per launch of the parallel kernel (>= 1; None: :func:`default_block`).
      serial: run the steps in one serial kernel (default: below SERIAL_BELOW bodies).
      fast: compile the dominant class's blocks in as constants.
      block_dim: Taichi block_dim of the step loop (0: Taichi's default).
      t_max: with ground motion, the latest time the run reaches (default: the
        record's end); the device table of a_g covers [0, t_max].
      fuse_energy: sum the energies in the step's launch (``advance(n, energy=True)``;
        default: on the CPU's parallel path).
    """

    def __init__(self, system, dt: float, precision: str | None = None, arch: str | None = None,
                 dt_crit: float | None = None, allow_unstable: bool = False, layout: str | None = None,
                 block: int | None = None, serial: bool | None = None, threads: int | None = None,
                 fast: bool = True, block_dim: int = 0, t_max: float | None = None,
                 fuse_energy: bool | None = None, work: float | None = None):
        self.settings = runtime.ensure(arch, precision, threads)
        self._gen = runtime.generation()
        # the compile-time choices, on the host (tibrick.sim.plan): what the kernels read of them
        pl = self.plan = plan(system, dt, self.settings["arch"], layout=layout, block=block, serial=serial,
                              fast=fast, fuse_energy=fuse_energy, work=work)
        self.system = system
        self.model = model = system.model
        self.dt = pl.dt
        self.dt_crit = None if dt_crit is None else float(dt_crit)
        if self.dt_crit is not None and self.dt > self.dt_crit and not allow_unstable:
            raise NumericalError(f"dt = {self.dt:.6g} s is above dt_crit = {self.dt_crit:.6g} s: "
                                 "velocity Verlet would be unstable")
        self.block, self.block_dim = pl.block, int(block_dim)
        self.N = n = pl.n
        # the norm's reduction runs in one thread on the CPU, body 0 first: an atomic sum over
        # threads adds in a different order each time (docs/simulator.md, determinism); the
        # energies use fixed-order block partial sums instead (eparts)
        self.serial_reduce, self.serial = pl.serial_reduce, pl.serial
        self.ft = runtime.float_type()
        self.npf = runtime.np_float()
        self.stiff, self.damp, self.diag, self.dissipative = pl.stiff, pl.damp, pl.diag, pl.dissipative
        self.pre = []                                    # stiffness terms with a pass 1 (after setup)
        self.diag_beta, self.beta = pl.diag_beta, pl.beta
        tab = pl.classes
        self.has_fast, self.fast_invm, self.n_classes = pl.has_fast, pl.fast_invm, pl.n_classes

        self.state = State(n, self.dt, self.ft, self.npf, two_w=bool(self.damp), layout=pl.layout)
        # the set-up tables of the integrator, its terms, pulses and ground table (and of
        # samplers given it), written by one kernel at the first launch (tibrick.sim.upload)
        self.upload = Upload()
        self._launchers: dict = {}                 # runtime.Launcher by kernel: the step kernels, the per-probe one
        self.pulses = PulseTable(system.pulses, self.dt, self.ft, self.upload)
        ground = getattr(system, "ground", None)
        self.ground = None if ground is None else GroundTable(ground, self.dt, self.ft, t_max, self.upload)
        self.has_ground = self.ground is not None
        if self.has_ground:
            self.base = ground.base_bodies(model)
            self.m_total = float(model.mass_diag()[:, 0].sum())
        ctx = Context(n=n, ft=self.ft, npf=self.npf, cls=tab["cls"], rep=tab["rep"], fast_rep=pl.fast_rep,
                      static_off=pl.static_off, upload=self.upload)
        for t in pl.terms:
            t.setup(ctx)
        self.pre = [t for t in self.stiff if getattr(t, "n_pre", 0) > 0]
        self.Q = None                                    # forces(u) input, made on first use
        # scalar fields, not ti.Vector fields: the lanes path's step kernels compile under
        # runtime.vector_codegen, where Taichi 1.7.4 miscompiles a component read of a
        # vector field (tests/test_lanes.py's probe of it)
        self.X = ti.field(self.ft, shape=(n, 2))
        self.cflag = ti.field(ti.i32, shape=self.n_classes)
        self.cinvm = ti.field(self.ft, shape=(self.n_classes, 3))
        self.cmass = ti.field(self.ft, shape=(self.n_classes, 3))
        self.norm = ti.field(ti.f64, shape=())              # |u|^2 + |w|^2 (check_finite)
        self._init_energy(n)
        # the rows the energy step gathers a sample of (attach_samples): none yet, a CSR of no
        # rows; then the strips' row width (sampling.row_sum; -1: no strips, compiled out)
        self._no_rows = (ti.field(ti.i32, shape=1), ti.field(ti.i32, shape=1), ti.field(self.ft, shape=1))
        self._rows = self._no_rows + self._no_rows + (-1,)
        self._no_out = np.zeros((1, 3), self.npf)
        # on the CPU the energy of step n is summed in the launch that steps n -> n + 1
        # (advance(..., energy=True)): the forces are computed once for both
        self.fuse_energy = pl.fuse_energy
        self._fused = None
        self.lanes_path = bool(pl.layout == "lanes" and pl.lanes_ok and not self.pre)
        # the step kernels of the group path compile with Taichi's vectors kept as LLVM
        # vectors (one AVX2 instruction per L-vector statement); everything else scalarised
        self._codegen = runtime.vector_codegen if self.lanes_path else contextlib.nullcontext
        self.n_groups = self.state.groups if pl.layout == "lanes" else 0
        self.n_items = self.n_groups if self.lanes_path else n      # what a step kernel's loop runs over
        gfast = np.zeros(1, np.int32)
        if self.lanes_path:
            gfast = fast_groups(tab["flags"][tab["cls"]] == FAST, self.state.lanes, self.n_groups)
            self.fast_mass = [float(self.npf(v)) for v in model.mass_diag()[pl.fast_rep]]   # as cmass holds it
        self.gfast = ti.field(ti.i32, shape=len(gfast))
        self.fast_groups = int(gfast.sum()) if self.lanes_path else 0
        up = self.upload                     # written at the first launch (_check_live)
        up.put(self.state.tag, tab["cls"])
        up.put(self.X, model.x)
        up.put(self.cflag, tab["flags"])
        up.put(self.cinvm, pl.invm)
        up.put(self.cmass, pl.mass)
        up.put(self.gfast, gfast)
        self.wall_s = 0.0
        self.body_steps = 0

    # ------------------------------------------------------------------ setup
    def _check_live(self):
        if runtime.generation() != self._gen:
            raise RuntimeError("Taichi was re-initialised (tibrick.runtime.init with other settings) "
                               "after this simulation was made: its fields are gone; make a new one")
        self.upload.flush()                  # the set-up tables, before the first kernel reads them

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _k_par(self, t0: ti.f64, p0: ti.i32, nsub: ti.template(), n: ti.i32):
        """nsub steps, one top-level parallel loop each, over the first ``n`` bodies (or
        groups on the lanes path): all of them (:attr:`n_items`), or none for
        :meth:`warm_up` (compiled and loaded, nothing stepped)."""
        for s in ti.static(range(nsub)):
            self._prepass(self.state.U, (p0 + s) % 2)
            if ti.static(self.block_dim > 0):
                ti.loop_config(block_dim=self.block_dim)
            if ti.static(self.lanes_path):
                for g in range(n):
                    self._step_group(g, (p0 + s) % 2, t0 + (s + 1) * self.dt, False)
            else:
                for i in range(n):
                    self._step_body(i, (p0 + s) % 2, t0 + (s + 1) * self.dt, False)

    @ti.kernel
    def _k_step1(self, t0: ti.f64, p0: ti.i32, want: ti.i32, eout: ti.types.ndarray(), nb: ti.i32,
                 indptr: ti.template(), col: ti.template(), wt: ti.template(), sptr: ti.template(),
                 scol: ti.template(), swt: ti.template(), sw: ti.template(), aout: ti.types.ndarray(),
                 uout: ti.types.ndarray(), sout: ti.types.ndarray(), na_on: ti.i32, ns: ti.i32):
        """One step, over blocks of :attr:`eblock` bodies; when ``want`` != 0 it also
        writes the energies of its starting step into :attr:`eparts` (each block summed
        in body order by one thread, from the forces the step computes anyway:
        :attr:`fuse_energy`), and their sum into ``eout`` (:meth:`_sum_blocks`); ``want``
        = 2: the energies only (:meth:`_kick_drift`); 3: without the momenta.  With
        ``want`` = 0 it is also the odd step of a chunk, one less kernel to compile than a
        one-step :meth:`_k_par`, though slower: 0.74x a :meth:`_k_par` step's rate on
        ``aos``, 0.87x on ``lanes`` (ch. 4 wall, measured); a default 2000-step run has 55
        odd steps.  ``nb``: the blocks stepped, all (:attr:`n_eblk`) or none for
        :meth:`warm_up`.

        First, the sample of the starting step (:meth:`attach_samples`' rows, the
        template arguments): the probes' a_n and u_n into ``aout``, ``uout`` when ``na_on``
        = 1, and ``ns`` rows of the strips' u_n into ``sout`` (:meth:`_gather_rows`, as
        :meth:`sample_accelerations` gathers them in a launch of their own; ``sw``: their
        width, -1 for none)."""
        self._prepass(self.state.U, p0)
        self._gather_rows(t0, p0, indptr, col, wt, aout, uout, True, sptr, scol, swt, sw, sout, na_on, ns)
        for b in range(nb):
            if want != 0:
                for k in ti.static(range(self.n_e)):
                    self.eparts[b, k] = 0.0
            if ti.static(self.lanes_path):      # blocks of whole groups: eblock is a multiple of L
                gb = ti.static(self.eblock // self.state.lanes)
                for g in range(b * gb, ti.min(b * gb + gb, self.n_groups)):
                    self._step_group(g, p0, t0 + self.dt, True, want, b)
            else:
                for i in range(b * self.eblock, ti.min(b * self.eblock + self.eblock, self.N)):
                    self._step_body(i, p0, t0 + self.dt, True, want, True, b)
        if want != 0:
            self._sum_blocks(eout)

    @ti.kernel
    def _k_ser(self, nsteps: ti.i32, t0: ti.f64, p0: ti.i32):
        """nsteps steps in one serial loop (small models: no launch or thread overhead)."""
        ti.loop_config(serialize=True)
        for s in range(nsteps):
            p = (p0 + s) % 2
            t1 = t0 + (s + 1) * self.dt
            for t in ti.static(self.pre):
                t.prepass(self.state.U, p)
            for i in range(self.N):
                self._step_body(i, p, t1, False)

    @ti.kernel
    def _k_norm(self, p: ti.i32):
        self.norm[None] = 0.0
        if ti.static(self.serial_reduce):
            ti.loop_config(serialize=True)
        for i in range(self.N):
            self.norm[None] += ti.cast(self.state.U[i, p].norm_sqr() + self.state.w(i, p).norm_sqr(), ti.f64)


    # ------------------------------------------------------------------ Python API
    @property
    def t(self) -> float:
        """Current time (s)."""
        return self.state.t

    @property
    def step_count(self) -> int:
        return self.state.step

    def _par(self, nsub: int) -> "runtime.Launcher":
        """:meth:`_k_par` of ``nsub`` steps a launch, as a :class:`~tibrick.runtime.Launcher`
        (made at its first use, inside the codegen context): called (t0, p0, n)."""
        lp = self._launchers.get(("par", nsub))
        if lp is None:
            lp = self._launchers[("par", nsub)] = runtime.Launcher(self._k_par, 0.0, 0, nsub, 0)
        return lp

    def attach_samples(self, probes=None, strips=None) -> None:
        """The :class:`~tibrick.sim.sampling.DeviceSampler` s whose rows the energy step
        gathers when a launch asks for a sample (``advance(..., sample=)``,
        ``energy(sample=)``): ``probes`` with accelerations, ``strips`` of u only (None:
        none).  Their tables are the energy step's template arguments: attach before
        :meth:`warm_up` (after it, the next energy step compiles once more)."""
        if probes is not None and not probes.with_accel:
            raise ValueError("attach_samples: the probes' sampler records accelerations")
        if strips is not None and strips.with_accel:
            raise ValueError("attach_samples: the strips' sampler records u only")
        no = self._no_rows
        self._rows = ((probes.indptr, probes.col, probes.w) if probes is not None else no) + \
                     ((strips.indptr, strips.col, strips.w, strips.width) if strips is not None and strips.n_rows
                      else no + (-1,))

    def _step1(self, t0: float, p0: int, want: int, nb: int, sample=None) -> None:
        """A launch of :meth:`_k_step1` (a :class:`~tibrick.runtime.Launcher`, made at its
        first use, inside the codegen context, for the attached rows); ``sample``: (aout,
        uout, sout) record rows of the attached samplers to fill (sout None: no strips
        this time), or None."""
        rows = self._rows
        key = ("step1", rows[6], *map(id, rows[:6]))
        lp = self._launchers.get(key)
        no = self._no_out
        if lp is None:
            lp = self._launchers[key] = runtime.Launcher(self._k_step1, 0.0, 0, 0, self._eout, 0, *rows, no, no, no,
                                                         0, 0, keep=rows[:6])
        if sample is None:
            lp(t0, p0, want, self._eout, nb, no, no, no, 0, 0)
        else:
            aout, uout, sout = sample
            lp(t0, p0, want, self._eout, nb, aout, uout, no if sout is None else sout, 1,
               0 if sout is None else rows[3].shape[0] - 1)

    def warm_up(self) -> float:
        """Compile and load the step kernels before the clock starts, so that
        :attr:`wall_s` and :attr:`body_steps_per_s` measure stepping alone: each kernel
        a run launches (:meth:`_k_par` of a block, :meth:`_k_step1` with
        :attr:`fuse_energy`, else :meth:`_k_par` of one step; :meth:`_k_ser` when
        serial) is launched once with nothing to step (its loop over no body), so the
        state, the clock and the records stay as they are (no :meth:`set_state` after
        it: a warm run then never launches the load kernel at rest, 55 to 80 ms).
        Returns the seconds it took (compilation or loading from the offline cache)."""
        self._check_live()
        t0 = time.perf_counter()
        st = self.state
        if self.serial:
            self._k_ser(0, self.t, st.parity)
        else:
            with self._codegen():
                if self.fuse_energy:
                    self._step1(self.t, st.parity, 0, 0)
                self._par(self.block)(self.t, st.parity, 0)
                if not self.fuse_energy and self.block != 1:
                    self._par(1)(self.t, st.parity, 0)
        ti.sync()
        self.wall_s = 0.0
        self.body_steps = 0
        return time.perf_counter() - t0

    def advance(self, n_steps: int, check: bool = True, energy: bool = False, sample=None,
                momenta: bool = True) -> None:
        """Advance ``n_steps`` steps; then (``check``) raise NumericalError if any
        displacement or velocity is not finite (one reduction).

        ``energy``: also take the energies of the starting step, for
        :meth:`energy_before` (on the CPU's parallel path they are summed in the first
        step's launch, from the forces that step computes anyway; otherwise
        :meth:`energy` runs first).  ``sample``: with them, the attached samplers'
        sample of the starting step into these record rows, in the same launch
        (:meth:`_step1`; only where the energy is fused, :attr:`fuse_energy`).  ``momenta``
        False: the fused energies leave the momenta out (``momentum`` and
        ``angular_momentum`` None in :meth:`energy_before`; on the ch. 4 wall that step
        costs 0.05 of a plain step less on ``aos`` and 0.1 to 0.2 less on ``lanes``), where
        the energies do not need them (no ground motion)."""
        self._check_live()
        n_steps = int(n_steps)
        if n_steps < 0:
            raise InputError(f"n_steps must be >= 0, got {n_steps}")
        fused = bool(energy) and self.fuse_energy and n_steps > 0
        keep_mom = bool(momenta) or self.has_ground    # (the total frame's kinetic energy needs them)
        if sample is not None and not fused:
            raise ValueError("advance(sample=) needs the fused energy step (energy=True, fuse_energy, n_steps > 0)")
        if energy and not fused:
            self._fused = self.energy()
        st = self.state
        if self.has_ground and n_steps and self.t + n_steps * self.dt > self.ground.t_end + 1e-6 * self.dt:
            raise InputError(f"the ground-motion record ({self.system.ground.source or 'given'}) is tabled "
                             f"to t = {self.ground.t_end:.6g} s (Integrator t_max); advancing {n_steps} steps from "
                             f"t = {self.t:.6g} s would pass it")
        t_start = self.t
        t0 = time.perf_counter()
        if self.serial:
            if n_steps:
                self._k_ser(n_steps, self.t, st.parity)
        else:
            b = self.block
            done = 0
            with self._codegen():
                if fused:
                    self._step1(st.t0 + st.step * self.dt, st.parity, 1 if keep_mom else 3, self.n_eblk, sample)
                    done = 1
                par = self._par(b) if n_steps - done >= b else None
                while n_steps - done >= b:
                    par(st.t0 + (st.step + done) * self.dt, (st.parity + done) % 2, self.n_items)
                    done += b
                while done < n_steps:              # (on a GPU the block loop is the slower one)
                    if self.fuse_energy:
                        self._step1(st.t0 + (st.step + done) * self.dt, (st.parity + done) % 2, 0, self.n_eblk)
                    else:
                        self._par(1)(st.t0 + (st.step + done) * self.dt, (st.parity + done) % 2, self.n_items)
                    done += 1
        if fused:
            self._fused = self._energy_dict(self._energy_sums(), t_start, keep_mom)
        st.advanced(n_steps)
        ti.sync()
        self.wall_s += time.perf_counter() - t0
        self.body_steps += n_steps * self.N
        if check:
            self.check_finite()

    def check_finite(self) -> None:
        """Raise NumericalError if the state has a non-finite value."""
        self._check_live()
        self._k_norm(self.state.parity)
        if not math.isfinite(self.norm[None]):
            raise NumericalError(self._failure_message())

    def _failure_message(self) -> str:
        dtc = self.dt_crit
        if dtc is None:
            try:
                dtc = self.system.dt_crit()
            except Exception:  # noqa: BLE001 - the message must come out anyway
                dtc = float("nan")
        return (f"non-finite displacements or velocities at t = {self.t:.6g} s (step {self.step_count}): "
                f"dt = {self.dt:.6g} s, dt_crit = {dtc:.6g} s")

    @property
    def body_steps_per_s(self) -> float:
        """Throughput of :meth:`advance` so far (bodies x steps / wall seconds)."""
        return self.body_steps / self.wall_s if self.wall_s > 0 else float("nan")
