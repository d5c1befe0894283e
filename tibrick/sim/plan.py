"""What an :class:`~tibrick.sim.integrator.Integrator` compiles for a system, decided on the
host before any device array exists.

:func:`plan` reads a :class:`~tibrick.sim.system.System`, the time step and the run's
size, and returns a :class:`Plan`: the force terms split by kind (per-integrator copies,
set up later on the device), the body classes and the dominant class whose blocks are
compiled in, the state's layout, the steps per launch, the serial or parallel path and
whether the energy is summed in the step's launch.  The integrator then allocates the
state and the tables of that plan and compiles its kernels (warp.sim's
``ModelBuilder`` -> ``Model`` split: the decisions here, the device data there).  Pure
numpy: no Taichi call, so the choices can be tested without a device.

Shapes: N bodies, Cl classes; ``classes["cls"]`` (N,) int32, ``classes["flags"]``,
``classes["rep"]`` (Cl,), ``mass``, ``invm`` (Cl, 3) (m, m, I33 of each class and their
inverses, 0 on fixed classes).
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .classes import FAST, FIXED, PRESCRIBED, body_classes, dominant

# the state's layout: "lanes" on the CPU's parallel path (groups of the dominant class
# stepped 4 (f64) or 8 (f32) bodies wide, tibrick.sim.state.LANES: docs/performance.md,
# "Vector codegen"), this elsewhere
DEFAULT_LAYOUT = "aos"


# "lanes" is chosen for runs of at least this many body-steps: its kernels take longer to
# transform (0.3 s more in every process on the Zen 3, 0.12 s on the Zen 5) and to compile
# (the README main job's first run 16.1 s against 11.2 s on "aos"), which 1.2 to 1.3 x faster
# steps repay after about 1.5 s of stepping on "aos" (7e7 to 2.5e8 body-steps/s)
LANES_MIN_WORK = 1.5e8


def default_layout(arch: str, lanes_ok: bool, work: float | None = None) -> str:
    """The layout an integrator takes when none is given (DEFAULT_LAYOUT): "lanes" on
    the CPU when its group path can run (``lanes_ok``: the parallel path, one dominant
    class with static offsets, every force term with ``force_lanes``) and the run is
    long enough to repay its compilation (``work``, bodies x steps, at least
    :data:`LANES_MIN_WORK`; None: unknown, taken as long)."""
    long_enough = work is None or work >= LANES_MIN_WORK
    return "lanes" if arch == "cpu" and lanes_ok and long_enough else DEFAULT_LAYOUT


# steps per launch of the parallel kernel: each costs its AST transform in every process
# (0.14 s a step); measured against 4 (50 interleaved repetitions, ch. 4 wall): plain
# stepping 0.994 x, the default outputs' 10-step chunks 0.977 x (an energy step and three
# launches of 3, no odd step), the warm-up 0.46 s against 0.66 s; 2 cost 7 % more stepping
DEFAULT_BLOCK = 3
# ... but a short run is better off with one step a launch: its step kernels are then two
# copies of the step (the launch of one step and the energy step) instead of four, 0.3 to
# 0.6 s less transform and cache load in every warm process (Zen 3, ch. 4 wall, 200-step
# runs), for 1 % slower stepping on "aos" (0.99 x, quartiles 0.91 to 1.06: the default
# outputs' 10-step chunks, interleaved in one process) and 7 to 10 % on "lanes"; measured,
# it pays up to about the work where "lanes" starts to (one threshold for both)
BLOCK_MIN_WORK = LANES_MIN_WORK


def default_block(work: float | None = None) -> int:
    """Steps per launch of the parallel kernel for a run of ``work`` body-steps
    (bodies x steps; None: unknown, taken as long): :data:`DEFAULT_BLOCK` from
    :data:`BLOCK_MIN_WORK` on, 1 below."""
    return DEFAULT_BLOCK if work is None or work >= BLOCK_MIN_WORK else 1


SERIAL_BELOW = 10000       # bodies (CPU): below this, one serial kernel runs all the steps


@dataclass(frozen=True, eq=False)
class Plan:
    """An integrator's compile-time choices for one system (module docstring).

    Attributes:
      n: bodies; dt: the step (s); arch: "cpu" or a GPU's.
      block: steps per launch of the parallel kernel; serial: one serial kernel runs
        every step (small models on the CPU); fuse_energy: the energy of step n is
        summed in the launch that steps n -> n + 1; serial_reduce: reductions in one
        thread, body 0 first (the CPU: the same bits for any thread count).
      terms: the system's terms, copied (each integrator sets its own up); stiff, damp,
        diag: those of kind "stiffness", "damping", "diagonal"; dissipative: damp +
        diag.
      diag_beta: per diagonal term b_k = rate_k dt / 2; beta: their sum per DOF.
      classes: the body classes (:func:`~tibrick.sim.classes.body_classes`), the
        dominant one's flagged FAST; fast_rep: a body of it (None: no fast path);
        static_off: its neighbour offsets are compile-time constants; fast_invm: its
        (1/m, 1/m, 1/I33).
      lanes_ok: the "lanes" group path can run; layout: the state's layout.
      mass, invm: (Cl, 3) per class.
    """

    n: int
    dt: float
    arch: str
    block: int
    serial: bool
    serial_reduce: bool
    fuse_energy: bool
    terms: tuple
    stiff: list
    damp: list
    diag: list
    dissipative: list
    diag_beta: list
    beta: tuple
    classes: dict
    fast_rep: int | None
    static_off: bool
    fast_invm: list | None
    lanes_ok: bool
    layout: str
    mass: np.ndarray
    invm: np.ndarray

    @property
    def has_fast(self) -> bool:
        return self.fast_rep is not None

    @property
    def n_classes(self) -> int:
        return len(self.classes["flags"])


def plan(system, dt: float, arch: str, *, layout: str | None = None, block: int | None = None,
         serial: bool | None = None, fast: bool = True, fuse_energy: bool | None = None,
         work: float | None = None) -> Plan:
    """The :class:`Plan` of an integrator of ``system`` at step ``dt`` on ``arch`` (the
    arguments as :class:`~tibrick.sim.integrator.Integrator` takes them; None: the
    defaults, :func:`default_layout` and :func:`default_block` informed by ``work``).
    InputError for a bad dt or block, dissipative terms of one name, or ground motion
    with pulses."""
    if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
        raise InputError(f"dt must be a positive number, got {dt!r}")
    if block is not None and (not isinstance(block, (int, np.integer)) or block < 1):
        raise InputError(f"block must be an integer >= 1 or None, got {block!r}")
    dt = float(dt)
    model = system.model
    n = model.n_bodies
    on_cpu = arch == "cpu"
    if getattr(system, "ground", None) is not None and system.pulses:
        raise InputError("ground motion and pulses together are not supported: a pulse's DOF "
                         "would be prescribed relative to the moving base")
    is_serial = (on_cpu and n < SERIAL_BELOW) if serial is None else bool(serial)

    terms = tuple(copy.copy(t) for t in system.terms)     # set up per integrator: a system may serve several
    stiff = [t for t in terms if t.kind == "stiffness"]
    damp = [t for t in terms if t.kind == "damping"]
    diag = [t for t in terms if t.kind == "diagonal"]
    dissipative = damp + diag
    names = [t.name for t in dissipative]
    if len(set(names)) != len(names):
        raise InputError(f"dissipative terms need distinct names, got {names}")
    diag_beta = [tuple(0.5 * r * dt for r in t.rate) for t in diag]
    beta = tuple(sum(b[k] for b in diag_beta) for k in range(3))

    flags = model.fixed.astype(np.int32) * FIXED
    for p in system.pulses:
        flags[p.body] |= PRESCRIBED
    classed = [t for t in terms if hasattr(t, "signature")]
    tab = body_classes(flags, model.mass_diag(), [t.signature() for t in classed])
    dom = dominant(tab, [t.op_signature for t in classed], n) if fast else None
    fast_rep, static_off, fast_invm = None, False, None
    if dom is not None:
        fast_classes, fast_rep, static_off = dom
        tab["flags"][fast_classes] |= FAST
        fast_invm = [float(1.0 / v) for v in model.mass_diag()[fast_rep]]

    # the "lanes" state's group path: groups of L bodies all of the one dominant class
    # (static offsets) step with L-wide arithmetic (_kick_drift_lanes), the others body
    # by body; every force term must have force_lanes
    lanes_ok = bool(dom is not None and static_off and not is_serial
                    and all(hasattr(t, "force_lanes") for t in stiff + damp))
    mass = model.mass_diag()[tab["rep"]]
    return Plan(n=n, dt=dt, arch=arch, block=default_block(work) if block is None else int(block),
                serial=is_serial, serial_reduce=on_cpu,
                fuse_energy=(on_cpu and not is_serial) if fuse_energy is None else (bool(fuse_energy)
                                                                                   and not is_serial),
                terms=terms, stiff=stiff, damp=damp, diag=diag, dissipative=dissipative, diag_beta=diag_beta,
                beta=beta, classes=tab, fast_rep=fast_rep, static_off=bool(static_off), fast_invm=fast_invm,
                lanes_ok=lanes_ok,
                layout=default_layout(arch, lanes_ok, work) if layout is None else layout,
                mass=mass, invm=np.where(tab["flags"][:, None] & FIXED, 0.0, 1.0 / mass))
