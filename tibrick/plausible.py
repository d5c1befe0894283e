"""Plausibility checks: inputs that are allowed but unlikely to be meant.

A scene in mm where m are expected (``brick.length = 60``), a density in g/cm^3,
speeds in km/s for ``tibrick estimate``: each passes every range check of the
scene parser and then gives results wrong by orders of magnitude.  These checks
catch what no masonry wall or granular packing has:

* a block (``brick.length``, ``.height``, ``.thickness``) or a wall whose sides
  differ by more than :data:`ASPECT_MAX` : 1;
* a density (``brick.density``, ``particle.density``) outside
  :data:`DENSITY_RANGE` kg/m^3;
* a long-wave p-speed of the scene (from ``mortar.k``, ``mortar.h``, the block
  and its density) above :data:`SPEED_MAX` m/s;
* measured speeds (``tibrick estimate``) above :data:`SPEED_MAX`, or on average
  more than :data:`SPEED_RATIO` times off the scene's own predicted speeds
  (km/s given for m/s);
* a run (``time.t_end``) that ends before a pulse does (4 pi / omega): it
  never sees the free waves, and the energy drift cannot be measured;
* a point (a pulse's or a probe's ``at``) farther than one body size from the
  body it names (:func:`tibrick.sim.run.locate_points`; a point outside the wall
  is an error there).

Each problem is one line naming the file and the key; :func:`warn` issues them as
:class:`~tibrick.errors.PlausibilityWarning` (the command line prints each on
stderr) and the command goes on.  Nothing here imports Taichi.
"""
from __future__ import annotations

import math
import warnings
from typing import Iterable

import numpy as np

from .errors import PlausibilityWarning

__all__ = ["ASPECT_MAX", "SPEED_MAX", "DENSITY_RANGE", "SPEED_RATIO", "scene_problems",
           "speed_data_problems", "warn"]

ASPECT_MAX = 100.0
SPEED_MAX = 1.0e4                       # m/s: faster than steel (5.9e3) by far
DENSITY_RANGE = (100.0, 30000.0)        # kg/m^3: light foam .. beyond osmium (22.6e3)
SPEED_RATIO = 10.0

_UNITS = "the scene is in SI units (m, kg/m^3, N/m^3 for brick mortar, N/m for spheres)"


def warn(problems: Iterable[str]) -> None:
    """Issue each line as a :class:`PlausibilityWarning`."""
    for line in problems:
        warnings.warn(PlausibilityWarning(line), stacklevel=2)


def _g(v: float) -> str:
    return f"{v:.6g}"


def scene_problems(scene) -> list[str]:
    """The plausibility problems of a :class:`~tibrick.scene.Scene` (one line each)."""
    f = scene.path
    out: list[str] = []
    if not scene.is_spheres:
        b = scene.brick
        dims = {"brick.length": b.length, "brick.height": b.height, "brick.thickness": b.thickness}
        hi_key = max(dims, key=dims.get)
        lo_key = min(dims, key=dims.get)
        ratio = dims[hi_key] / dims[lo_key]
        if ratio > ASPECT_MAX:
            mid = sorted(dims.values())[1]
            key = hi_key if dims[hi_key] / mid >= mid / dims[lo_key] else lo_key
            out.append(f"{f}: {key} = {_g(dims[key])}: the block's sides differ by {ratio:.3g} : 1, more than "
                       f"{ASPECT_MAX:g} : 1 ({', '.join(f'{k} = {_g(v)}' for k, v in dims.items())} m); "
                       f"lengths are in m (60 mm = 0.060)")
        w = scene.wall
        width = w.width if w.width is not None else (w.nx or 1) * b.length
        height = w.height if w.height is not None else (w.ny or 1) * b.height
        wr = max(width, height) / min(width, height)
        if wr > ASPECT_MAX:
            key = ("wall.nx" if w.nx is not None else "wall.width") if width > height else \
                  ("wall.ny" if w.ny is not None else "wall.height")
            out.append(f"{f}: {key} = {_g(getattr(w, key.split('.')[1]))}: the wall is {_g(width)} m x "
                       f"{_g(height)} m, sides {wr:.3g} : 1, more than {ASPECT_MAX:g} : 1")
        dens = ("brick.density", b.density)
    else:
        dens = ("particle.density", scene.particle.density)
    lo, hi = DENSITY_RANGE
    if not lo <= dens[1] <= hi:
        out.append(f"{f}: {dens[0]} = {_g(dens[1])}: outside {lo:g} to {hi:g} kg/m^3, the range of real "
                   f"materials (brick about 1800, stone 2650); densities are in kg/m^3 (1.85 g/cm^3 = 1850)")
    try:
        from .theory.continuum import LatticeModel

        sp = LatticeModel.from_scene(scene).speeds([0.0, 45.0, 90.0])
        p = float(np.nanmax(sp["p"]))
    except Exception:  # noqa: BLE001 - a scene the theory cannot take is judged elsewhere
        p = float("nan")
    if math.isfinite(p) and p > SPEED_MAX:
        body = "particle.radius" if scene.is_spheres else "brick.length"
        size = scene.particle.radius if scene.is_spheres else scene.brick.length
        out.append(f"{f}: mortar.k = {_g(scene.mortar.k)}, {body} = {_g(size)}, {dens[0]} = {_g(dens[1])}: "
                   f"the long-wave p-speed of these is {p:.3g} m/s, beyond {SPEED_MAX:g} m/s; "
                   f"check that {_UNITS}")
    for i, ex in enumerate(scene.excitation):
        if ex.kind == "pulse" and ex.duration is not None and scene.time.t_end < ex.duration:
            out.append(f"{f}: time.t_end = {_g(scene.time.t_end)}: shorter than the pulse of excitation[{i}] "
                       f"(4 pi / omega = {_g(ex.duration)} s): the run ends while the pulse still drives the "
                       f"wall (and energy_max_rel_drift is null)")
            break
    return out


def speed_data_problems(data, lattice) -> list[str]:
    """The plausibility problems of measured speeds (:class:`tibrick.theory.estimate.SpeedData`)
    against the scene's :class:`~tibrick.theory.continuum.LatticeModel`."""
    f = data.source
    out: list[str] = []
    speed = np.asarray(data.speed, float)
    fast = np.flatnonzero(speed > SPEED_MAX)
    if fast.size:
        i = int(fast[0])
        out.append(f"{f}: speed = {_g(speed[i])} (angle_deg = {_g(data.angle_deg[i])}, wave = {data.wave[i]}): "
                   f"beyond {SPEED_MAX:g} m/s ({fast.size} row(s)); speeds are in m/s")
    try:
        pred = np.empty(len(speed))
        for w in set(data.wave):
            sel = np.array([x == w for x in data.wave])
            pred[sel] = np.asarray(lattice.speeds(np.asarray(data.angle_deg)[sel])[w], float)
        ratio = float(np.exp(np.median(np.log(speed / pred))))
    except Exception:  # noqa: BLE001 - nothing to compare with
        ratio = float("nan")
    if math.isfinite(ratio) and not 1.0 / SPEED_RATIO <= ratio <= SPEED_RATIO:
        hint = "; km/s given for m/s?" if 3e-4 <= ratio <= 3e-3 else ""
        out.append(f"{f}: speed: the measured speeds are {ratio:.3g} times the scene's own long-wave speeds "
                   f"(median over {len(speed)} rows), off by more than {SPEED_RATIO:g}x; speeds are in m/s{hint} "
                   f"(the fitted k and h scale with the square of the speeds)")
    return out
