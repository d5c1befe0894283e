"""Excitations: prescribed DOFs (the contract's pulse) and the static "release" state.

* :func:`pulse` f(t) = 4/(3 sqrt 3) A (sin(w t / 2) - sin(w t) / 2) for
  0 <= t - t0 <= 4 pi / w (thesis Eq. 3.30 / 4.24), zero otherwise; it is smooth
  at both ends.  A :class:`Pulse` drives one DOF of one body: displacement
  controlled, velocity f'(t), and after the pulse the DOF is held at zero.
* :func:`release_state`: the equilibrium under a static load spread over an
  edge (App. E): the initial displacement of a "release" run.
* Fixed edges are part of the model (:attr:`tibrick.geometry.model.Model.fixed`).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from ..errors import InputError
from ..geometry.model import Model, dof_index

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
            raise InputError(f"the pulse body {body} at {tuple(model.x[body])} is on a fixed edge")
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


def release_state(model: Model, edge: str, force) -> np.ndarray:
    """(N, 3) the static displacement under :func:`edge_load` (needs a fixed edge):
    the initial state of a ``kind = "release"`` excitation, with zero velocity."""
    from ..operators.assemble import static_solve

    return static_solve(model, edge_load(model, edge, force))
