"""Ground motion at the base: the record (CSV ``t,a1,a2``) and its exact integrals.

numpy only (the scene parser reads records through it without starting Taichi).
The integrator's side is :class:`tibrick.sim.excite.GroundTable`; docs/ground.md
derives the formulation (relative to the moving base) and its energy balance.
"""
import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError

GROUND_HEADER = ("t", "a1", "a2")


def read_record(path, rows: bool = False):
    """A ground-motion record ``t,a1,a2`` (s, m/s^2): ``(t (n,), a (n, 2))`` (with
    ``rows``, also each sample's row number in the file).

    Checks (each failure is one :class:`InputError` line naming the file and the
    row, row 1 being the header): the header is exactly ``t,a1,a2``; every row
    has three finite numbers; t starts at 0 and increases strictly; at least two
    rows.  Blank lines and lines starting with ``#`` are skipped (their rows are
    still counted, so the row is the file's line number)."""
    want_rows, path = rows, str(path)
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except FileNotFoundError:
        raise InputError(f"{path}: cannot read the ground-motion record: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: cannot read the ground-motion record: it is a directory") from None
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: the ground-motion record is not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read the ground-motion record: {e.strerror or e}") from None
    rows = [(k + 1, ln.strip()) for k, ln in enumerate(lines)]
    rows = [(k, ln) for k, ln in rows if ln and not ln.startswith("#")]
    if not rows:
        raise InputError(f"{path}: the ground-motion record is empty; it needs the header t,a1,a2 and rows")
    k0, head = rows[0]
    cols = tuple(c.strip() for c in head.split(","))
    if cols != GROUND_HEADER:
        raise InputError(f"{path}: row {k0}: header {head!r}; must be exactly t,a1,a2 (s, m/s^2, m/s^2)")
    data = np.empty((len(rows) - 1, 3))
    rows_data = rows[1:]
    for j, (k, ln) in enumerate(rows_data):
        parts = ln.split(",")
        if len(parts) != 3:
            raise InputError(f"{path}: row {k}: {ln!r} has {len(parts)} field(s); each row is t,a1,a2")
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise InputError(f"{path}: row {k}: {ln!r} is not three numbers t,a1,a2") from None
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"{path}: row {k}: {ln!r}: every value must be finite")
        if j == 0 and vals[0] != 0.0:
            raise InputError(f"{path}: row {k}: t = {vals[0]:g} s; the record must start at t = 0 "
                             f"(the run starts there with the base at rest)")
        if j > 0 and not vals[0] > data[j - 1, 0]:
            raise InputError(f"{path}: row {k}: t = {vals[0]:.10g} s is not above the previous "
                             f"t = {data[j - 1, 0]:.10g} s; t must increase strictly")
        data[j] = vals
    if len(data) < 2:
        raise InputError(f"{path}: the ground-motion record has {len(data)} row(s) of data; it needs at least 2")
    if want_rows:
        return data[:, 0].copy(), data[:, 1:].copy(), np.array([k for k, _ in rows_data])
    return data[:, 0].copy(), data[:, 1:].copy()


GROUND_DOFS = {"both": (True, True), "a1": (True, False), "a2": (False, True)}


@dataclass(frozen=True, eq=False)
class GroundMotion:
    """Uniform base motion: every fixed body (the base, ``edge``) translates by u_g(t).

    The record's acceleration is piecewise linear between its samples (``t`` (n,),
    ``a`` (n, 2) m/s^2), times ``scale``, with the components not in ``dof`` zero;
    the base starts at rest at t = 0, so v_g and u_g are its exact integrals
    (piecewise quadratic and cubic).  The integrator runs in the frame of the base
    (docs/ground.md): the free bodies' relative displacement y = u - r u_g obeys
    M y'' + C y' + K y = -M r a_g(t), r the rigid translation."""

    t: np.ndarray
    a: np.ndarray
    edge: str = "bottom"
    scale: float = 1.0
    dof: str = "both"
    source: str = ""

    def __post_init__(self):
        t = np.asarray(self.t, float)
        a = np.asarray(self.a, float).reshape(len(t), 2)
        if self.dof not in GROUND_DOFS:
            raise InputError(f"ground dof {self.dof!r}; allowed: {', '.join(GROUND_DOFS)}")
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise InputError(f"ground scale must be a positive number, got {self.scale!r}")
        if len(t) < 2 or t[0] != 0.0 or not np.all(np.diff(t) > 0) or not np.all(np.isfinite(a)):
            raise InputError("a ground record needs t from 0, strictly increasing, and finite values")
        a = a * self.scale * np.array(GROUND_DOFS[self.dof], float)
        h = np.diff(t)
        v = np.concatenate([[np.zeros(2)], np.cumsum(0.5 * h[:, None] * (a[1:] + a[:-1]), 0)])
        # u_{k+1} = u_k + v_k h + h^2 (2 a_k + a_{k+1}) / 6 (exact for a linear in the segment)
        du = v[:-1] * h[:, None] + h[:, None] ** 2 * (2 * a[:-1] + a[1:]) / 6.0
        u = np.concatenate([[np.zeros(2)], np.cumsum(du, 0)])
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "a", a)          # scaled and masked
        object.__setattr__(self, "_v", v)
        object.__setattr__(self, "_u", u)

    @classmethod
    def from_file(cls, path, edge="bottom", scale=1.0, dof="both") -> "GroundMotion":
        t, a = read_record(path)
        return cls(t, a, edge, float(scale), dof, str(path))

    @property
    def t_last(self) -> float:
        return float(self.t[-1])

    def motion(self, t):
        """(u_g, v_g, a_g) at time(s) t, each (..., 2): the exact integrals of the
        piecewise-linear acceleration; beyond the record the acceleration is zero."""
        s = np.asarray(t, float)
        tt = np.clip(s, 0.0, self.t_last)
        k = np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, len(self.t) - 2)
        h = (self.t[k + 1] - self.t[k])[..., None]
        x = (tt - self.t[k])[..., None]
        a0, a1 = self.a[k], self.a[k + 1]
        slope = (a1 - a0) / h
        acc = a0 + slope * x
        vel = self._v[k] + a0 * x + 0.5 * slope * x ** 2
        dis = self._u[k] + self._v[k] * x + 0.5 * a0 * x ** 2 + slope * x ** 3 / 6.0
        late = (s - tt)[..., None]                       # after the record: coast at v_g(t_last)
        dis = dis + vel * late
        acc = np.where(late > 0, 0.0, acc)
        acc = np.where((s < 0)[..., None], 0.0, acc)
        return dis, vel, acc

    def acceleration(self, t):
        return self.motion(t)[2]

    def velocity(self, t):
        return self.motion(t)[1]

    def displacement(self, t):
        return self.motion(t)[0]

    def base_bodies(self, model) -> np.ndarray:
        """The bodies the base drives: the model's fixed bodies, which must be exactly the
        edge's bodies (a second fixed edge would be a support that does not move)."""
        base = model.edge_bodies(self.edge)
        fixed = np.flatnonzero(model.fixed)
        if not np.array_equal(np.sort(base), fixed):
            raise InputError(f"ground motion drives edge {self.edge!r}: its bodies must be the fixed ones "
                             f"({len(base)} on the edge, {len(fixed)} fixed)")
        return base
