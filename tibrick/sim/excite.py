"""Excitations: prescribed DOFs (the contract's pulse) and the static "release" state.

* :func:`pulse` f(t) = 4/(3 sqrt 3) A (sin(w t / 2) - sin(w t) / 2) for
  0 <= t - t0 <= 4 pi / w (thesis Eq. 3.30 / 4.24), zero otherwise; it is smooth
  at both ends.  A :class:`Pulse` drives one DOF of one body: displacement
  controlled, velocity f'(t), and after the pulse the DOF is held at zero.
* :func:`release_state`: the equilibrium under a static load spread over an
  edge (App. E): the initial displacement of a "release" run.
* :func:`random_state`: a random displacement exciting every branch (periodic
  supercells).
* :class:`PulseTable`: the pulses on the device, for the integrator.
* Fixed edges are part of the model (:attr:`tibrick.geometry.model.Model.fixed`).
* :class:`GroundTable`: a ground-motion record (:class:`tibrick.ground.GroundMotion`)
  tabled per step on the device, for the integrator.
"""

from dataclasses import dataclass
import math

import numpy as np
import taichi as ti

from .. import runtime
from ..errors import InputError
from ..geometry.model import Model, dof_index
from ..ground import GroundMotion, read_record  # noqa: F401  (the record and its integrals: numpy only)
from .upload import Upload, queued

PULSE_SCALE = 4.0 / (3.0 * math.sqrt(3.0))   # makes max f = A


def pulse_duration(omega: float) -> float:
    """Length 4 pi / omega (s) of the pulse."""
    return 4.0 * math.pi / omega


def pulse(t, amplitude: float, omega: float, t0: float = 0.0):
    """f(t) (scalar or array); zero before t0 and after t0 + 4 pi / omega."""
    s = np.asarray(t, dtype=float) - t0
    on = (s >= 0.0) & (s <= pulse_duration(omega))
    f = PULSE_SCALE * amplitude * (np.sin(0.5 * omega * s) - 0.5 * np.sin(omega * s))
    out = np.where(on, f, 0.0)
    return float(out) if out.ndim == 0 else out


def pulse_velocity(t, amplitude: float, omega: float, t0: float = 0.0):
    """f'(t)."""
    s = np.asarray(t, dtype=float) - t0
    on = (s >= 0.0) & (s <= pulse_duration(omega))
    f = PULSE_SCALE * amplitude * 0.5 * omega * (np.cos(0.5 * omega * s) - np.cos(omega * s))
    out = np.where(on, f, 0.0)
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class Pulse:
    """A prescribed DOF: ``dof`` of ``body`` follows :func:`pulse`, then stays at zero.

    ``amplitude = 0`` simply holds the DOF at zero.
    """

    body: int
    dof: int
    amplitude: float
    omega: float
    t0: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "dof", dof_index(self.dof))
        if not (self.omega > 0 and math.isfinite(self.omega)):
            raise InputError(f"pulse omega must be a positive number, got {self.omega!r}")
        if not math.isfinite(self.amplitude):
            raise InputError(f"pulse amplitude must be finite, got {self.amplitude!r}")

    @classmethod
    def at(cls, model: Model, at="center", dof="u2", amplitude: float = 0.002,
           omega: float = 1.57e4, t0: float = 0.0) -> "Pulse":
        """The contract's ``[[excitation]] kind = "pulse"``: ``at`` "center" or (x, y) m."""
        body = model.center_body() if isinstance(at, str) and at == "center" else model.nearest_body(at)
        if model.fixed[body]:
            x, y = (float(v) for v in model.x[body])
            raise InputError(f"the pulse body {body} at ({x:.6g}, {y:.6g}) m is on a fixed edge: move the "
                             f"pulse (excitation.at) to a free body, or free that edge")
        return cls(body, dof_index(dof), float(amplitude), float(omega), float(t0))

    @property
    def duration(self) -> float:
        return pulse_duration(self.omega)

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration

    def value(self, t):
        return pulse(t, self.amplitude, self.omega, self.t0)

    def velocity(self, t):
        return pulse_velocity(t, self.amplitude, self.omega, self.t0)


def edge_load(model: Model, edge: str, force) -> np.ndarray:
    """(N, 3) loads: the total ``force`` (Fx, Fy) N shared equally over an edge's bodies."""
    bodies = model.edge_bodies(edge)
    free = bodies[~model.fixed[bodies]]
    if len(free) == 0:
        raise InputError(f"edge {edge!r} has no free body to load")
    fx, fy = (float(v) for v in force)
    f = np.zeros((model.n_bodies, 3))
    f[free, 0] = fx / len(free)
    f[free, 1] = fy / len(free)
    return f


def release_state(model: Model, edge: str, force, stiffness=None) -> np.ndarray:
    """(N, 3) the static displacement under :func:`edge_load` (needs a fixed edge):
    the initial state of a ``kind = "release"`` excitation, with zero velocity.
    ``stiffness``: K (3N, 3N) of the method that runs (default the RBSM springs)."""
    from ..operators.assemble import static_solve

    return static_solve(model, edge_load(model, edge, force), stiffness=stiffness)


def random_state(model: Model, amplitude: float, seed: int = 0) -> np.ndarray:
    """(N, 3) a random displacement: u ~ amplitude N(0, 1), theta ~ (amplitude / a) N(0, 1)
    with a the body's in-plane half-size, so that every branch is excited."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((model.n_bodies, 3)) * amplitude
    u[:, 2] /= np.hypot(model.half[:, 0], model.half[:, 1])
    u[model.fixed] = 0.0
    return u


@runtime.data_oriented
class PulseTable:
    """The pulses of a run on the device (allocates nothing without pulses).

    Fields (P pulses): ``body``, ``dof`` (int32), ``amp``, ``omega``, ``t0`` (f64).
    :meth:`apply` sets a body's prescribed DOFs in a vector; the integrator calls
    it only for bodies flagged as prescribed.  ``dt`` is the step, for the
    backward difference that gives the kick's w; ``ft`` the state's float type;
    ``upload``: the :class:`~tibrick.sim.upload.Upload` that writes the fields (default:
    one of its own, flushed here).
    """

    def __init__(self, pulses, dt: float, ft, upload: Upload | None = None):
        self.pulses = tuple(pulses)
        self.ft = ft
        self.n = len(self.pulses)
        self.dt = float(dt)
        if self.n:
            self.body = ti.field(ti.i32, shape=self.n)
            self.dof = ti.field(ti.i32, shape=self.n)
            self.amp = ti.field(ti.f64, shape=self.n)
            self.omega = ti.field(ti.f64, shape=self.n)
            self.t0 = ti.field(ti.f64, shape=self.n)
            with queued(upload) as up:
                for f, attr in ((self.body, "body"), (self.dof, "dof"), (self.amp, "amplitude"),
                                (self.omega, "omega"), (self.t0, "t0")):
                    up.put(f, np.array([getattr(p, attr) for p in self.pulses]))

    @ti.func
    def _eval(self, k, t, rate: ti.template()):
        """f(t) of pulse k (:func:`pulse`), or f'(t) with ``rate`` (:func:`pulse_velocity`)."""
        s = t - self.t0[k]
        w = self.omega[k]
        r = ti.cast(0.0, ti.f64)
        if s >= 0.0 and s <= 4.0 * math.pi / w:
            if ti.static(rate):
                r = PULSE_SCALE * self.amp[k] * 0.5 * w * (ti.cos(0.5 * w * s) - ti.cos(w * s))
            else:
                r = PULSE_SCALE * self.amp[k] * (ti.sin(0.5 * w * s) - 0.5 * ti.sin(w * s))
        return r

    @ti.func
    def accel(self, i, vec, t):
        """vec with body i's prescribed DOFs set to the leapfrog's second difference
        (w(t + dt) - w(t)) / dt, w(t) = (f(t) - f(t - dt)) / dt rounded to the state's float
        type (:meth:`apply` of kind 2 at t + dt and t): one loop over the pulses where
        three :meth:`apply` calls (and a mask) made three, and w at the two times in a
        loop at run time (Taichi transforms a loop's body once, an unrolled one per
        copy: each :meth:`_eval` is about 1.3 ms of every run's transform)."""
        out = vec
        if ti.static(self.n > 0):
            dt = ti.static(self.dt)
            for k in ti.static(range(self.n)):
                if self.body[k] == i:
                    hi = ti.cast(0.0, self.ft)
                    lo = ti.cast(0.0, self.ft)
                    for m in range(2):                # w(t + dt), then w(t)
                        tm = ti.select(m == 0, t + dt, t)    # ((t + dt) - dt, as the step's own kind 2 has it)
                        wm = ti.cast((self._eval(k, tm, False) - self._eval(k, tm - dt, False)) / dt, self.ft)
                        if m == 0:
                            hi = wm
                        else:
                            lo = wm
                    for d in ti.static(range(3)):
                        if self.dof[k] == d:
                            out[d] = (hi - lo) / dt
        return out

    @ti.func
    def step(self, i, w, u, t):
        """(w, u) with body i's prescribed DOFs set as the step to time t sets them: w to
        the backward difference (f(t) - f(t - dt)) / dt and u to f(t) (:meth:`apply` of
        kinds 2 and 0, one loop over the pulses and f(t) evaluated once: the same values)."""
        wo, uo = w, u
        if ti.static(self.n > 0):
            dt = ti.static(self.dt)
            for k in ti.static(range(self.n)):
                if self.body[k] == i:
                    f1 = self._eval(k, t, False)
                    wv = (f1 - self._eval(k, t - dt, False)) / dt
                    for d in ti.static(range(3)):
                        if self.dof[k] == d:
                            wo[d] = ti.cast(wv, self.ft)
                            uo[d] = ti.cast(f1, self.ft)
        return wo, uo

    @ti.func
    def apply(self, i, vec, t, kind: ti.template()):
        """vec with body i's prescribed DOFs set to f(t) (kind 0), f'(t) (kind 1) or the
        backward difference (f(t) - f(t - dt)) / dt (kind 2: the step's w)."""
        out = vec
        if ti.static(self.n > 0):
            for k in ti.static(range(self.n)):
                if self.body[k] == i:
                    val = ti.cast(0.0, ti.f64)
                    if ti.static(kind == 0):
                        val = self._eval(k, t, False)
                    elif ti.static(kind == 1):
                        val = self._eval(k, t, True)
                    else:
                        dt = ti.static(self.dt)
                        val = (self._eval(k, t, False) - self._eval(k, t - dt, False)) / dt
                    for d in ti.static(range(3)):
                        if self.dof[k] == d:
                            out[d] = ti.cast(val, self.ft)
        return out


@runtime.data_oriented
class GroundTable:
    """The base acceleration a_g(n dt), n = 0 .. n_max, on the device (``ag``, a vec3
    field with zero third component, float type ``ft``): the step loop reads one entry
    per step instead of searching the record.  n_max = ceil(t_max / dt) + 9 (a margin of
    nine steps past t_max); after the record's end
    the acceleration is zero (the base coasts, :meth:`~tibrick.ground.GroundMotion.motion`).
    ``t_end``: the last time the table covers; ``upload``: as :class:`PulseTable`'s."""

    def __init__(self, ground: GroundMotion, dt: float, ft, t_max: float | None = None,
                 upload: Upload | None = None):
        self.ground = ground
        self.dt = float(dt)
        t_max = ground.t_last if t_max is None else min(float(t_max), ground.t_last)
        self.t_max = t_max
        self.n = math.ceil(t_max / self.dt - 1e-9) + 10
        self.t_end = (self.n - 1) * self.dt
        acc = ground.acceleration(np.arange(self.n) * self.dt)
        tab = np.zeros((self.n, 3))
        tab[:, :2] = acc
        self.ag = ti.field(ft, shape=(self.n, 3))          # scalar: read under runtime.vector_codegen
        with queued(upload) as up:
            up.put(self.ag, tab)

    @ti.func
    def at(self, t):
        """a_g at the step nearest t (zero before 0, the last entry's beyond the table)."""
        k = ti.cast(ti.floor(t * ti.static(1.0 / self.dt) + 0.5), ti.i32)
        k = ti.min(ti.max(k, 0), ti.static(self.n - 1))
        return ti.Vector([self.ag[k, d] for d in ti.static(range(3))])
