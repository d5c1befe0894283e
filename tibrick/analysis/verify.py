"""``tibrick verify RUN_DIR``: a run's double-FFT dispersion against GEC, CFSTE and CFIS.

:func:`verify_run` reads a run directory, Fourier transforms the strip samples
in time and along each strip (:mod:`tibrick.analysis.spectral`), extracts the
p-, s- and r-ridges near the exact (CFIS) branches, measures every model's
branches against them, writes ``dispersion_<strip>_<model>.png`` into the run
directory and returns the contract's structure::

    {"dispersion": [{"model", "branch", "strip", "median_rel_err",
                     "xi_a_valid_max", "n_bins", "angle_deg", "component",
                     "n_points"}, ...],
     "wavefronts": [...],           # from tibrick.analysis.fronts (see below)
     "strips": {name: {...}}, "figures": [...], "tol": 0.02, "run_dir": "..."}

Strip samples: ``RUN_DIR/strips.npz``
-------------------------------------
Written by ``tibrick run`` when the scene has an ``[analysis]`` section
(``strips``, ``strip_width``, ``every``).  A NumPy ``.npz`` archive with:

``t``
    (n_t,) float64, s: the sample times, uniform (every ``analysis.every``
    steps; the record starts at t = 0 or later).
``names`` (optional)
    (n_strips,) str: the strip names in order, e.g. ``["horizontal",
    "vertical"]``.  Without it the strips are the prefixes of the ``*_u`` keys.
``<name>_x``
    (n_x,) float64, m: position of each sample along the strip, measured from
    the excitation body, ascending, uniform spacing (the body spacing along
    the strip: 2 a1 for a horizontal strip of bricks, one course 2 a2 for a
    vertical one; 2 a for a row of spheres, sqrt(3) a across rows).
``<name>_u``
    (n_t, n_x, 3) float64: (u1, u2, theta3) in the global frame (m, m, rad)
    at each sample time and position, the mean over the ``strip_width``
    bodies across the strip at that position (the rows/courses or columns
    nearest the centre line through the excitation body, chosen symmetric
    about it; bodies tied by a half-brick offset share the weight).
``<name>_angle_deg`` (optional)
    () float64: the strip's direction, 0 for ``"horizontal"``, 90 for
    ``"vertical"`` (the defaults for those names; required for any other).
``<name>_width`` (optional)
    () int: the number of bodies averaged across the strip.

Example (the simulator side)::

    np.savez(run_dir / "strips.npz", t=t, names=np.array(["horizontal", "vertical"]),
             horizontal_x=xh, horizontal_u=uh, horizontal_angle_deg=0.0, horizontal_width=3,
             vertical_x=xv, vertical_u=uv, vertical_angle_deg=90.0, vertical_width=3)

The lattice (and so the analytic branches) comes from ``RUN_DIR/scene.toml``.

Wavefront hook
--------------
``"wavefronts"`` is filled by the front tracker: :func:`verify_run` takes an
explicit list (``wavefronts=[...]``), or else calls
``tibrick.analysis.fronts.verify_fronts(run_dir) -> list[dict]`` when that
module and function exist, or else leaves ``[]``.
"""
from __future__ import annotations

import importlib
import json
import math
import warnings
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import InputError
from . import spectral as sp

__all__ = ["verify_run", "load_strips", "STRIPS_FILE", "DEFAULT_ANGLES"]

STRIPS_FILE = "strips.npz"
DEFAULT_ANGLES = {"horizontal": 0.0, "vertical": 90.0}


def _fail(path, msg: str) -> InputError:
    return InputError(f"{path}: {msg}")


def load_strips(path) -> dict[str, sp.StripSamples]:
    """Read and check a ``strips.npz`` (format in this module's docstring)."""
    path = Path(path)
    try:
        npz = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except Exception as exc:                                   # corrupt, not an npz, ...
        raise _fail(path, f"cannot read strip samples ({type(exc).__name__}: {exc})") from None
    with npz:
        keys = set(npz.files)
        if "t" not in keys:
            raise _fail(path, "no array 't' (the sample times, s)")
        t = np.asarray(npz["t"], float).ravel()
        if len(t) < 8:
            raise _fail(path, f"'t' has {len(t)} samples; at least 8 are needed")
        dt = np.diff(t)
        if not np.all(np.isfinite(t)) or np.any(dt <= 0) or np.ptp(dt) > 1e-3 * np.median(dt):
            raise _fail(path, "'t' must be finite, ascending and uniformly spaced")
        if "names" in keys:
            names = [str(n) for n in np.atleast_1d(npz["names"])]
        else:
            names = sorted(k[:-2] for k in keys if k.endswith("_u"))
        if not names:
            raise _fail(path, "no strips (expected arrays '<name>_x' and '<name>_u')")
        out = {}
        for name in names:
            for suffix in ("_x", "_u"):
                if name + suffix not in keys:
                    raise _fail(path, f"strip {name!r}: no array '{name}{suffix}'")
            x = np.asarray(npz[name + "_x"], float).ravel()
            u = np.asarray(npz[name + "_u"], float)
            if u.shape != (len(t), len(x), 3):
                raise _fail(path, f"'{name}_u' has shape {u.shape}; expected (n_t, n_x, 3) = "
                                  f"({len(t)}, {len(x)}, 3)")
            if len(x) < 8:
                raise _fail(path, f"'{name}_x' has {len(x)} positions; at least 8 are needed")
            dx = np.diff(x)
            if not np.all(np.isfinite(x)) or np.any(dx <= 0) or np.ptp(dx) > 1e-3 * np.median(dx):
                raise _fail(path, f"'{name}_x' must be finite, ascending and uniformly spaced")
            if not np.all(np.isfinite(u)):
                raise _fail(path, f"'{name}_u' contains non-finite values")
            if name + "_angle_deg" in keys:
                angle = float(np.asarray(npz[name + "_angle_deg"]).ravel()[0])
            elif name in DEFAULT_ANGLES:
                angle = DEFAULT_ANGLES[name]
            else:
                raise _fail(path, f"strip {name!r}: no '{name}_angle_deg' (its direction, degrees)")
            out[name] = sp.StripSamples(name=name, angle_deg=angle, t=t, x=x, u=u)
    return out


def _load_lattice(run_dir: Path):
    from ..theory.continuum import LatticeModel
    from ..scene import load
    scene_path = run_dir / "scene.toml"
    if not scene_path.is_file():
        raise _fail(run_dir, "no scene.toml (the scene as run): is this a run directory?")
    return LatticeModel.from_scene(load(scene_path))


def _wavefronts(run_dir: Path, given):
    if given is not None:
        return list(given)
    try:
        fronts = importlib.import_module("tibrick.analysis.fronts")
    except ModuleNotFoundError as exc:
        if exc.name in ("tibrick.analysis.fronts", "tibrick.analysis"):
            return []
        raise
    fn = getattr(fronts, "verify_fronts", None)
    return list(fn(str(run_dir))) if callable(fn) else []


def _plot_strip(run_dir: Path, res: sp.StripAnalysis, models: Sequence[str], tol: float) -> list[str]:
    names = []
    amp = res.combined_amp()
    which = "a_1" if abs(math.cos(math.radians(res.angle_deg))) > 0.999 else (
        "a_2" if abs(math.sin(math.radians(res.angle_deg))) > 0.999 else "a_i")
    for m in models:
        fname = f"dispersion_{res.name}_{m}.png"
        rows = {r["branch"]: r for r in res.rows if r["model"] == m}
        rng = ", ".join(f"{b} {rows[b]['xi_a_valid_max']:.2f}" if rows.get(b, {}).get("xi_a_valid_max")
                        is not None else f"{b} -" for b in sp.BRANCHES if b in rows)
        note = f", Verlet dt = {res.integrator_dt:.3g} s" if res.integrator_dt else ""
        sp.plot_spectrum(run_dir / fname, res.xi_a, res.omega, amp,
                         overlays=res.overlays([m]), ridges=res.ridges_raw,
                         xlabel=rf"$\xi\,{which}$",
                         title=f"{res.name} strip ({res.angle_deg:g} deg), {m.upper()}{note}\n"
                               f"relative error < {100 * tol:g} % up to xi a: {rng}")
        names.append(fname)
    return names


def _run_dt(run_dir: Path) -> float | None:
    """The time step of the run from ``summary.json`` (None if absent or unreadable)."""
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
        dt = float(summary["dt"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return dt if math.isfinite(dt) and dt > 0 else None


def verify_run(run_dir, *, models: Sequence[str] = sp.MODELS, plot: bool = True,
               wavefronts: list | None = None, tol: float = 0.02,
               integrator: str | None = "verlet", **analysis) -> dict[str, Any]:
    """Double-FFT dispersion of a run's strips against the continuum forms.

    Args:
      run_dir: a directory written by ``tibrick run`` (``scene.toml``,
        ``strips.npz``).
      models: the continuum forms to judge.
      plot: write ``dispersion_<strip>_<model>.png`` into ``run_dir``.
      wavefronts: rows for ``"wavefronts"``; default: from
        ``tibrick.analysis.fronts.verify_fronts(run_dir)`` if present, else [].
      tol: relative error up to which a branch counts as valid.
      integrator: ``"verlet"`` (default): the analytic branches are mapped
        through velocity Verlet's own dispersion ``(2/dt) arcsin(omega dt/2)``
        with the run's dt from ``summary.json`` (if it has one), so that the
        table judges the continuum forms, not the time step; ``None``: compare
        the raw branches (the simulation as a whole).
      **analysis: passed to :func:`tibrick.analysis.spectral.analyse_strip`
        (``bin_width``, ``band_rel``, ``min_rel_amp``, ``min_snr``, ``pad``, ...).

    Raises:
      InputError: no strip samples, no scene, or malformed samples (one line).
    """
    run_dir = Path(run_dir)
    strips_path = run_dir / STRIPS_FILE
    if not strips_path.is_file():
        raise InputError(f"{run_dir}: no strip samples ({STRIPS_FILE}): "
                         "add an [analysis] section to the scene")
    if integrator not in (None, "verlet"):
        raise InputError(f"integrator = {integrator!r}; allowed: 'verlet' or None")
    lattice = _load_lattice(run_dir)
    strips = load_strips(strips_path)
    dt_run = _run_dt(run_dir) if integrator == "verlet" else None
    rows: list[dict] = []
    figures: list[str] = []
    info: dict[str, dict] = {}
    for name, s in strips.items():
        res = sp.analyse_strip(s, lattice, models, tol=tol, integrator_dt=dt_run, **analysis)
        rows.extend(res.rows)
        w_top = float(np.nanmax(np.abs(np.concatenate(
            [lattice.branches(np.maximum(res.xi, 1e-9 * res.xi[1]), s.angle_deg, "cfis")[b]
             for b in sp.BRANCHES]))))
        info[name] = {"angle_deg": s.angle_deg, "n_t": int(len(s.t)), "n_x": int(len(s.x)),
                      "dt_sample": s.dt, "dx": s.dx, "a_i": res.a,
                      "xi_a_nyquist": float(res.xi_a[-1]),
                      "xi_a_resolved_min": float(res.xi_min * res.a),
                      "omega_resolved_min": float(res.omega_min),
                      "omega_nyquist": float(res.omega[-1]),
                      "integrator_dt": dt_run,
                      # how far the time step alone shifts the highest CFIS frequency of the strip
                      "integrator_shift_max": (float(sp.verlet_omega(w_top, dt_run) / w_top - 1.0)
                                               if dt_run else None),
                      "omega_cfis_max": w_top,
                      "aliased": bool(w_top >= res.omega[-1])}
        if w_top >= res.omega[-1]:
            hint = ""
            if dt_run:
                every = max(1, int(math.pi / (1.05 * w_top * dt_run)))
                hint = f"; sample at least every {every} step(s) ([analysis] every <= {every})"
            warnings.warn(f"{strips_path}: strip {name!r} is sampled every {s.dt:.3g} s, whose Nyquist "
                          f"{res.omega[-1]:.4g} rad/s is below the highest CFIS frequency "
                          f"{w_top:.4g} rad/s: branches above it alias and are not measured{hint}",
                          stacklevel=2)
        if plot:
            figures.extend(_plot_strip(run_dir, res, models, tol))
    out = {"dispersion": rows, "wavefronts": _wavefronts(run_dir, wavefronts),
           "strips": info, "figures": figures, "tol": float(tol), "run_dir": str(run_dir)}
    from .bloch import verify_periodic

    per = verify_periodic(run_dir)        # a doubly periodic run: every Bloch wave against CFIS
    if per is not None:
        out["periodic"] = per
    return out
