"""Analytic wavefronts of a point source, sections through a field, crest tracking.

Wavefronts
----------
With long-wave phase speeds c(phi) (phi: direction of the wave normal n(phi)
= (cos phi, sin phi)), the front of a point source at time t is the envelope
of the plane-wave fronts ``x . n(phi) = c(phi) t``:

    x(phi) = t (c(phi) n(phi) + c'(phi) n_perp(phi)),   n_perp = (-sin phi, cos phi),

the wave (group-velocity, ray) surface (:func:`wave_surface`).  It touches the
circle-like *phase* curve ``c(phi) t n(phi)`` (:func:`phase_front`, the
thesis's simpler overlay of Fig. 4.6) wherever c'(phi) = 0, e.g. on the axes of
a brick wall; elsewhere each of its points lies farther from the source than
the phase-curve point with the same phi (|x| = t sqrt(c^2 + c'^2) >= c t), and
the phase curve is the pedal curve of the wave surface (x(phi) . n(phi) = c t).
Seen along a *fixed direction* from the source, a convex wave surface (p) is
inside or on the phase curve.  The quasi-s surface of a strongly anisotropic
lattice folds into cusps (swallowtails): these are physical (several fronts
arrive along one ray) and are drawn as they come.

``speeds`` everywhere is anything that gives c(phi):

* a :class:`~tibrick.theory.continuum.LatticeModel` (or any object with
  ``.speeds(angles_deg) -> {"p": ..., "s": ...}``),
* a callable ``f(angles_deg) -> c`` (arrays),
* a number (an isotropic medium), or a dict ``{"p": c_p, "s": c_s}`` of numbers.

Sections and crests
-------------------
:func:`section_profile` takes the bodies in a strip along a straight line
(P-P: through the source along the excitation, S-S: across it), sorted by the
distance along the line; :func:`crest_position` locates an extremum near an
expected distance with sub-sample parabolic refinement, and
:func:`speed_between` turns the crest positions at two times into a speed
(the thesis's Sec. 3.4.2 measurement).

:func:`profiles_from_snapshots` does all of that for snapshot files, and
:func:`verify_fronts` for a run directory (read through :mod:`tibrick.rundir`).
Everything here returns numbers; the figures are drawn by :mod:`tibrick.plot`.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .. import rundir
from ..vocab import EXACT_MODEL, WAVES
from . import fields as _fields


# ---------------------------------------------------------------------------- speeds
def speed_function(speeds, wave: str = "p"):
    """A function phi (rad, array) -> c(phi) (m/s, array) from any ``speeds`` (see module)."""
    if wave not in WAVES:
        raise ValueError(f"wave {wave!r}; allowed: {', '.join(WAVES)}")
    if hasattr(speeds, "speeds"):
        return lambda phi: np.asarray(speeds.speeds(np.degrees(phi))[wave], float).reshape(
            np.shape(phi))
    if isinstance(speeds, dict):
        c = float(speeds[wave])
        return lambda phi: np.full(np.shape(phi), c)
    if callable(speeds):
        return lambda phi: np.broadcast_to(np.asarray(speeds(np.degrees(phi)), float),
                                           np.shape(phi)).astype(float)
    c = float(speeds)
    return lambda phi: np.full(np.shape(phi), c)


def _c_and_derivative(f, phi, step=1e-4):
    c = f(phi)
    both = f(np.concatenate([phi + step, phi - step]))
    dc = (both[: len(phi)] - both[len(phi):]) / (2 * step)
    return c, dc


def _angles(n: int) -> np.ndarray:
    if n < 4:
        raise ValueError("n must be at least 4")
    return np.linspace(0.0, 2 * math.pi, int(n))


def wave_surface(speeds, t: float, wave: str = "p", n: int = 721, center=(0.0, 0.0)) -> np.ndarray:
    """(n, 2) points of the analytic front at time t of a point source at ``center``:
    the envelope x(phi) = t (c n + c' n_perp), phi from 0 to 2 pi (closed: the
    last point repeats the first)."""
    phi = _angles(n)
    c, dc = _c_and_derivative(speed_function(speeds, wave), phi)
    cs, sn = np.cos(phi), np.sin(phi)
    pts = t * np.column_stack([c * cs - dc * sn, c * sn + dc * cs])
    return pts + np.asarray(center, float)[None, :]


def group_velocity(speeds, angles_deg, wave: str = "p") -> np.ndarray:
    """(N, 2) group (ray) velocity c n + c' n_perp for wave normals at angles_deg."""
    phi = np.radians(np.atleast_1d(np.asarray(angles_deg, float)))
    c, dc = _c_and_derivative(speed_function(speeds, wave), phi)
    cs, sn = np.cos(phi), np.sin(phi)
    return np.column_stack([c * cs - dc * sn, c * sn + dc * cs])


def phase_front(speeds, t: float, wave: str = "p", n: int = 721, center=(0.0, 0.0)) -> np.ndarray:
    """(n, 2) points c(phi) t n(phi): the phase-speed curve (the thesis's overlay)."""
    phi = _angles(n)
    c = speed_function(speeds, wave)(phi)
    return t * c[:, None] * np.column_stack([np.cos(phi), np.sin(phi)]) + np.asarray(center, float)


def front_distances(speeds, t: float, angle_deg: float, wave: str = "p", n: int = 4001,
                    surface: str = "wave") -> np.ndarray:
    """Distances from the source at which the front crosses the ray at angle_deg,
    descending (one for a convex front; up to three inside a cusp).

    surface: "wave" (the envelope) or "phase" (c(angle) t)."""
    if surface == "phase":
        return np.array([t * float(speed_function(speeds, wave)(np.radians([angle_deg]))[0])])
    if surface != "wave":
        raise ValueError(f"surface {surface!r}; allowed: wave, phase")
    pts = wave_surface(speeds, t, wave, n)
    e = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    ep = np.array([-e[1], e[0]])
    along, across = pts @ e, pts @ ep
    a0, a1 = across[:-1], across[1:]
    hit = ((a0 <= 0) & (a1 > 0)) | ((a0 > 0) & (a1 <= 0))
    k = np.flatnonzero(hit)
    w = a0[k] / (a0[k] - a1[k])
    rad = np.hypot(along, across)
    r = rad[k] + w * (rad[k + 1] - rad[k])        # radius interpolated: exact on circles
    r = r[along[k] + w * (along[k + 1] - along[k]) > 0]
    if len(r) == 0:
        return r
    r = np.sort(r)[::-1]
    keep = np.r_[True, np.abs(np.diff(r)) > 1e-9 * max(r[0], 1e-300)]
    return r[keep]


def front_distance(speeds, t: float, angle_deg: float, wave: str = "p",
                   surface: str = "wave") -> float:
    """The outermost front crossing along the ray at angle_deg (m); see :func:`front_distances`."""
    r = front_distances(speeds, t, angle_deg, wave, surface=surface)
    return float(r[0]) if len(r) else float("nan")


# ---------------------------------------------------------------------------- sections
class Profile(NamedTuple):
    """A field along a section: ``dist`` (m, ascending, signed along the direction),
    ``values``, ``index`` (body ids; for a binned profile, -1)."""

    dist: np.ndarray
    values: np.ndarray
    index: np.ndarray


def _direction(direction) -> np.ndarray:
    if isinstance(direction, str):
        named = {"vertical": 90.0, "horizontal": 0.0, "x": 0.0, "y": 90.0}
        if direction not in named:
            raise ValueError(f"direction {direction!r}; allowed: {', '.join(named)} or an angle/vector")
        direction = named[direction]
    d = np.atleast_1d(np.asarray(direction, float))
    if d.size == 1:
        a = math.radians(float(d[0]))
        return np.array([math.cos(a), math.sin(a)])
    d = d[:2]
    nrm = float(np.hypot(*d))
    if nrm == 0:
        raise ValueError("direction vector is zero")
    return d / nrm


def section_profile(x, values, start, direction, width: float, *, one_sided: bool = False,
                    bin: float | None = None) -> Profile:
    """The field along a straight section.

    Args:
      x: (N, 2) centres; values: (N,).
      start: (2,) a point on the line (the source); distances are measured from it.
      direction: angle in degrees from +x, a vector, or "vertical" / "horizontal".
      width: full width of the strip (m): bodies with |offset across the line| <= width / 2.
      one_sided: keep only distances >= 0.
      bin: if given, average the values over bins of this length (m) along the line
        (strips several bodies wide), bin centres as ``dist``.
    """
    x = np.asarray(x, float)
    values = np.asarray(values, float)
    e = _direction(direction)
    rel = x - np.asarray(start, float)[None, :]
    along = rel @ e
    across = rel @ np.array([-e[1], e[0]])
    sel = np.abs(across) <= 0.5 * width * (1 + 1e-12)
    if one_sided:
        sel &= along >= -1e-12 * max(width, 1.0)
    idx = np.flatnonzero(sel)
    idx = idx[np.argsort(along[idx], kind="stable")]
    d, v = along[idx], values[idx]
    if bin is None:
        return Profile(d, v, idx)
    if bin <= 0:
        raise ValueError("bin must be positive")
    k = np.floor(d / bin + 0.5).astype(np.int64)
    uk, inv = np.unique(k, return_inverse=True)
    ok = np.isfinite(v)
    s = np.bincount(inv, weights=np.where(ok, v, 0.0), minlength=len(uk))
    cnt = np.bincount(inv, weights=ok.astype(float), minlength=len(uk))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s / cnt
    return Profile(uk * bin, mean, np.full(len(uk), -1, np.int64))


def _collapse(dist, values):
    """Average values at equal distances (strips have several bodies per distance)."""
    u, inv = np.unique(dist, return_inverse=True)
    if len(u) == len(dist):
        return dist, values
    s = np.bincount(inv, weights=values, minlength=len(u))
    c = np.bincount(inv, minlength=len(u))
    return u, s / c


def crest(dist, values, near: float | None = None, window: float | None = None,
          kind: str = "abs") -> tuple[float, float]:
    """(position, value) of an extremum with parabolic sub-sample refinement.

    Args:
      dist, values: a profile (any order).
      near, window: search only |dist - near| <= window (both or neither).
      kind: "abs" (largest |value|), "max" or "min".

    The three samples around the discrete extremum are fitted by a parabola
    (unequal spacing allowed); at the edge of the search range the sample is returned.
    """
    d = np.asarray(dist, float)
    v = np.asarray(values, float)
    ok = np.isfinite(d) & np.isfinite(v)
    d, v = d[ok], v[ok]
    order = np.argsort(d, kind="stable")
    d, v = _collapse(d[order], v[order])
    if (near is None) != (window is None):
        raise ValueError("give both near and window, or neither")
    if near is not None:
        m = np.abs(d - near) <= window
        d, v = d[m], v[m]
    if len(d) == 0:
        raise ValueError("no samples in the search range")
    if kind == "abs":
        score = np.abs(v)
    elif kind == "max":
        score = v
    elif kind == "min":
        score = -v
    else:
        raise ValueError(f"kind {kind!r}; allowed: abs, max, min")
    i = int(np.argmax(score))
    if i == 0 or i == len(d) - 1:
        return float(d[i]), float(v[i])
    x0, x1, x2 = d[i - 1], d[i], d[i + 1]
    y0, y1, y2 = score[i - 1], score[i], score[i + 1]
    # parabola through three points: vertex
    den = (x0 - x1) * (x0 - x2) * (x1 - x2)
    a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
    b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
    if a >= 0:
        return float(x1), float(v[i])
    xv = -b / (2 * a)
    xv = min(max(xv, x0), x2)
    c = y1 - a * x1 * x1 - b * x1
    peak = a * xv * xv + b * xv + c
    sign = -1.0 if kind == "min" or (kind == "abs" and v[i] < 0) else 1.0
    return float(xv), float(sign * peak)


def crest_position(dist, values, near: float | None = None, window: float | None = None,
                   kind: str = "abs") -> float:
    """Position (m) of an extremum near ``near`` (see :func:`crest`)."""
    return crest(dist, values, near, window, kind)[0]


def speed_between(t1: float, t2: float, d1: float, d2: float) -> float:
    """Speed (m/s) of a crest at distance d1 at time t1 and d2 at t2."""
    if t2 == t1:
        raise ValueError("the two times must differ")
    return (d2 - d1) / (t2 - t1)


def measure_speed(profiles, times, near, window: float, kind: str = "abs") -> dict:
    """A crest tracked over two (or more) profiles.

    Args:
      profiles: [(dist, values), ...] or :class:`Profile` objects, one per time.
      times: the times (s).
      near: expected crest distances, one per time (e.g. from :func:`front_distance`).
      window: search half-width (m).

    Returns ``{"positions": [...], "speed": (last - first) / (t_last - t_first)}``.
    """
    pos = [crest_position(p[0], p[1], n_, window, kind) for p, n_ in zip(profiles, near)]
    return {"positions": pos, "speed": speed_between(times[0], times[-1], pos[0], pos[-1])}


def profiles_from_snapshots(snapshots, lm, source_xy="center", *, field: str = "umag",
                            excitation: str = "u2", width: float | None = None,
                            window: float | None = None, surface: str = "wave",
                            t0: float = 0.0, crest_delay: float = 0.0, one_sided: bool = True,
                            kind: str = "abs") -> dict:
    """P-P and S-S sections of snapshot files with predicted fronts and measured crests.

    Args:
      snapshots: snapshot files (two or more times) or a run directory.
      lm: the :class:`~tibrick.theory.continuum.LatticeModel` of the packing.
      source_xy: as :func:`tibrick.analysis.fields.source_point`.
      field: the field along the sections.
      excitation: "u2" (vertical pulse: P-P vertical, S-S horizontal) or "u1".
      width: strip width (m); default 3 bodies across.
      window: crest search half-width (m) around the predicted crest; default 15 % of
        the predicted p distance at the first time.
      t0: delay of the front (s); crest_delay: extra delay of the tracked crest behind
        the front (e.g. 4 pi / (3 omega), the peak of the Eq. 3.30 wavelet).
      one_sided: the half of each section on the positive side of the source.

    Returns {"sections": [...] for :func:`tibrick.plot.profiles.render_profiles`,
    "speeds": {"p": {"measured", "predicted", "crests", "fronts"}, "s": {...}},
    "source": (2,)}.  Speeds are the crest displacements over the time between the
    first and last snapshot; "predicted" is the front speed along the section (the
    ray-surface distance per unit time).
    """
    if isinstance(snapshots, (str, os.PathLike)):
        files = [f for _, f in rundir.list_snapshots(snapshots)]
    else:
        files = [Path(f) for f in snapshots]
    snaps = [rundir.read_snapshot(f) for f in files]
    shape_kind, half, radius = _fields.shape_params(lm)
    x = np.asarray(snaps[0]["x"], float)
    if width is None:
        body = 2 * (min(half) if shape_kind == "box" else radius)
        width = 3.0 * body
    src = _fields.source_point(x, source_xy)
    p_dir, s_dir = (90.0, 0.0) if excitation == "u2" else (0.0, 90.0)
    out_sections, speeds = [], {}
    for name, wave, ang in (("P-P", "p", p_dir), ("S-S", "s", s_dir)):
        curves, pos, times, preds = [], [], [], []
        for sn in snaps:
            xx = np.asarray(sn["x"], float)
            vals = _fields.field(field, xx, sn["u"], None, shape_kind=shape_kind, half=half,
                                 radius=radius)
            prof = section_profile(xx, vals, src, ang, width, one_sided=one_sided)
            t = sn["t"]
            fr = front_distance(lm, t - t0, ang, wave, surface) if t - t0 > 0 else float("nan")
            near = front_distance(lm, t - t0 - crest_delay, ang, wave, surface) \
                if t - t0 - crest_delay > 0 else fr
            win = window if window is not None else 0.15 * max(
                front_distance(lm, max(snaps[0]["t"] - t0, 1e-12), p_dir, "p", surface), 1e-9)
            try:
                cr = crest_position(prof.dist, prof.values, near, win, kind)
            except ValueError:
                cr = float("nan")
            curves.append({"t": t, "dist": prof.dist, "values": prof.values, "front": fr,
                           "crest": cr})
            pos.append(cr)
            times.append(t)
            preds.append(fr)
        meas = speed_between(times[0], times[-1], pos[0], pos[-1]) if len(times) > 1 else float("nan")
        pred = speed_between(times[0], times[-1], preds[0], preds[-1]) if len(times) > 1 else float("nan")
        speeds[wave] = {"measured": meas, "predicted": pred, "crests": pos, "fronts": preds}
        out_sections.append({"name": f"{name} ({field}, {wave}-wave)", "curves": curves})
    return {"sections": out_sections, "speeds": speeds, "source": src}


def run_profiles(run_dir) -> dict | None:
    """The P-P / S-S profiles of a pulse run (:func:`profiles_from_snapshots` of its
    snapshots, tracking the pulsed component), with ``"dof"`` and ``"amplitude"`` of
    the pulse added; None for a run without a u1/u2 pulse, without ``scene.toml``,
    or with fewer than two snapshots."""
    from ..theory.continuum import LatticeModel

    run_dir = Path(run_dir)
    if not (run_dir / rundir.SCENE_FILE).is_file():
        return None
    scene = rundir.read_scene(run_dir)
    pulses = [e for e in scene.excitation if e.kind == "pulse" and e.dof in ("u1", "u2")]
    try:
        snaps = [f for t, f in rundir.list_snapshots(run_dir) if t is not None]
    except FileNotFoundError:                       # a run without snapshots: no fronts
        snaps = []
    if not pulses or len(snaps) < 2:
        return None
    ex = pulses[0]
    lm = LatticeModel.from_scene(scene)
    src = "center"
    if (run_dir / rundir.SUMMARY_FILE).is_file():
        src = tuple(rundir.read_summary(run_dir).get("source_xy", (0.0, 0.0)))
    res = profiles_from_snapshots(run_dir, lm, source_xy=src, field=ex.dof, excitation=ex.dof,
                                  crest_delay=4 * math.pi / (3 * ex.omega),
                                  kind="max" if ex.amplitude > 0 else "min")
    p_dir, s_dir = (90.0, 0.0) if ex.dof == "u2" else (0.0, 90.0)
    exact = EXACT_MODEL[scene.method]              # the lattice's own dispersion: CFIS, or PDS's for PDS
    res.update(dof=ex.dof, amplitude=ex.amplitude, omega=ex.omega, exact_model=exact,
               phase_speeds={"p": phase_speed(lm, ex.omega, p_dir, "p", exact),
                             "s": phase_speed(lm, ex.omega, s_dir, "s", exact)})
    return res


def phase_speed(lm, omega: float, angle_deg: float, wave: str, model: str = "cfis") -> float:
    """omega / xi of the branch ``wave`` ("p" or "s") of ``model`` (the exact
    dispersion of the run's method: "cfis" for RBSM, "pds" for PDS-FEM) at frequency
    ``omega`` along ``angle_deg`` (NaN when omega lies above the branch within the
    first Brillouin zone)."""
    edge = float(lm.xi_zone_edge(angle_deg))
    xi = np.linspace(edge * 1e-4, edge, 2001)
    w = np.asarray(lm.branches(xi, angle_deg, model)[wave], float)
    top = int(np.argmax(w))
    if not (np.isfinite(w[top]) and omega <= w[top]):
        return float("nan")
    x = float(np.interp(omega, w[: top + 1], xi[: top + 1]))
    return omega / x


def front_rows(profiles: dict, tol: float = 0.02) -> list[dict]:
    """The rows of :func:`verify_fronts` from :func:`run_profiles`'s result.

    ``predicted`` is the long-wave front speed along the section.  The crest of a
    pulse keeps it only where the lattice does not disperse over the pulse's band.
    With ``profiles["phase_speeds"]`` (the exact dispersion of the run's method, CFIS
    or PDS's own, at the pulse's omega, the top
    frequency of the wavelet sin(omega t / 2) - sin(omega t) / 2: ``dispersion``
    is its relative difference from ``predicted``) a section where that
    difference exceeds ``tol`` is judged against the band between the two
    speeds: the pulse's frequencies lie between 0 and about omega, and so its
    crest speed between the long-wave speed and the phase speed at omega
    (``predicted_band``, each end widened by ``tol``; ``note`` says so).
    Otherwise ``passed`` is ``rel_err <= tol``."""
    rows = []
    p_dir, s_dir = (90.0, 0.0) if profiles["dof"] == "u2" else (0.0, 90.0)
    phase = profiles.get("phase_speeds") or {}
    for wave, section, ang in (("p", "P-P", p_dir), ("s", "S-S", s_dir)):
        sp = profiles["speeds"][wave]
        meas, pred = float(sp["measured"]), float(sp["predicted"])
        err = abs(meas / pred - 1) if math.isfinite(meas) and pred > 0 else float("nan")
        row = {"wave": wave, "section": section, "angle_deg": ang, "measured": meas,
               "predicted": pred, "rel_err": err, "passed": bool(err <= tol)}
        if wave in phase:
            c = float(phase[wave])
            disp = c / pred - 1 if math.isfinite(c) and pred > 0 else float("nan")
            row["dispersion"] = disp if math.isfinite(disp) else None
            om = profiles.get("omega", float("nan"))
            exact = str(profiles.get("exact_model", "cfis")).upper()
            if not math.isfinite(disp):
                row["passed"] = None
                row["note"] = (f"no check: the pulse's omega = {om:.4g} rad/s lies above the {exact} "
                               f"{wave}-branch along {ang:g} deg")
            elif abs(disp) > tol:
                lo, hi = sorted((pred, c))
                row["predicted_band"] = [lo, hi]
                row["passed"] = bool(lo * (1 - tol) <= meas <= hi * (1 + tol))
                row["note"] = (f"dispersive pulse: at its omega = {om:.4g} rad/s the {exact} {wave}-wave along "
                               f"{ang:g} deg runs at {c:.6g} m/s, {disp:+.1%} off the long-wave {pred:.6g} m/s, "
                               f"so the crest is judged against {lo:.6g} .. {hi:.6g} m/s (+/- {tol:.0%})")
        rows.append(row)
    return rows


def verify_fronts(run_dir, tol: float = 0.02, *, plot: bool = True) -> list[dict]:
    """Wavefront speeds of a pulse run: crests along the sections P-P and S-S.

    For a pulse on u2 (u1) the P-P section is vertical (horizontal) and S-S the
    other axis, as in thesis Figs 3.9, 3.10, 4.7 and 4.8.  The tracked signal is
    the pulsed component itself (longitudinal along P-P, transverse along S-S),
    its main crest (the wavelet's peak, 4 pi / (3 omega) after the start) is
    located in the first and the last snapshot, and the speed between them is
    compared with the analytic front speed along the section.  A run without a
    u1/u2 pulse or with fewer than two snapshots gives [].

    Returns rows {"wave", "section", "angle_deg", "measured", "predicted",
    "rel_err", "passed", "dispersion", ["predicted_band", "note"]}
    (:func:`front_rows`: a pulse too short for the long-wave speed alone is judged
    against the band up to the phase speed at its omega).  With ``plot`` (the default), the plot layer also draws
    the sections into ``RUN_DIR/profiles.png`` (:func:`tibrick.plot.profiles.render_profiles`).
    """
    res = run_profiles(run_dir)
    if res is None:
        return []
    if plot:
        try:
            from ..plot.profiles import render_profiles

            render_profiles(Path(run_dir) / "profiles.png", res["sections"])
        except Exception:  # noqa: BLE001 - the figure is a by-product; the numbers still count
            pass
    return front_rows(res, tol)
