"""``tibrick verify RUN_DIR``: a run's double-FFT dispersion against GEC, CFSTE and CFIS
(and, for a PDS-FEM run, against PDS's own Bloch dispersion).

:func:`verify_run` reads a run directory, Fourier transforms the strip samples
in time and along each strip (:mod:`tibrick.analysis.spectral`), extracts the
p-, s- and r-ridges near the exact branches of the method that ran (the
*reference*, :data:`tibrick.vocab.EXACT_MODEL`: CFIS for ``scene.method =
"rbsm"``, PDS for ``"pds"``), measures every model's branches against them,
has the plot layer draw ``dispersion_<strip>_<model>.png`` into the run
directory (``plot=True``; :func:`tibrick.plot.dispersion.plot_strip`) and
returns the contract's structure::

    {"dispersion": [{"model", "branch", "strip", "median_rel_err",
                     "xi_a_valid_max", "xi_a_valid_theory", "max_dev", "passed",
                     "n_bins", "angle_deg", "component", "n_points", "reference"}, ...],
     "wavefronts": [...],           # from tibrick.analysis.fronts (see below)
     "periodic": {...} or None,     # tibrick.analysis.bloch, doubly periodic runs
     "passed": bool,                # no row with "passed": false
     "strips": {name: {...}}, "figures": [...], "tol": 0.02, "run_dir": "...",
     "method": "rbsm" | "pds", "reference": "cfis" | "pds"}

Models judged by default: GEC, CFSTE, CFIS for an RBSM run; the same and PDS
for a PDS run, whose CFSTE and CFIS rows are then the applicability ranges of
PDS-FEM against those two forms (where the PDS data follow them within ``tol``).

Pass or fail
------------
Each dispersion row is judged against the theory, bin by bin (bins of xi a_i,
as for the ranges): the run's error of a form (``|omega_form - omega_ridge| /
omega_ridge``) must equal the form's own error against the exact dispersion CFIS
at the same wavenumbers (``|omega_form - omega_CFIS| / omega_CFIS``) to within
``tol`` in every bin with data (``max_dev``, the largest difference, <= tol).
For CFIS that is its error itself; for GEC and CFSTE it says that the run shows
the form failing where, and as much as, theory says it fails (for a PDS run the
exact dispersion is PDS's own, ``reference``)
(``xi_a_valid_theory`` beside the measured ``xi_a_valid_max``).  A row without a
ridge (a branch the source does not send along that strip) has ``"passed":
null``.  Wavefront rows have their own ``"passed"`` (:mod:`tibrick.analysis.fronts`).
``tibrick verify`` exits with status 4 when any row has ``"passed": false``.

Strip samples: ``RUN_DIR/strips.npz``
-------------------------------------
Written by ``tibrick run`` when the scene has an ``[analysis]`` section
(``strips``, ``strip_width``, ``every``); the format (arrays ``t``, ``names``,
``<name>_x``, ``<name>_u`` (n_t, n_x, 3), ``<name>_angle_deg``,
``<name>_width``) is documented, read and written in :mod:`tibrick.rundir`
(:func:`~tibrick.rundir.read_strips`, :func:`~tibrick.rundir.write_strips`).
:func:`load_strips` adds what the analysis needs: at least 8 samples in time and
along each strip, both uniformly spaced.

The lattice (and so the analytic branches) comes from ``RUN_DIR/scene.toml``,
the run's dt from ``RUN_DIR/summary.json``.

Wavefront hook
--------------
``"wavefronts"`` is filled by the front tracker: :func:`verify_run` takes an
explicit list (``wavefronts=[...]``), or else calls
``tibrick.analysis.fronts.verify_fronts(run_dir) -> list[dict]`` when that
module and function exist (which also has ``profiles.png`` drawn), or else
leaves ``[]``.
"""
from __future__ import annotations

import importlib
import math
import warnings
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .. import rundir
from ..errors import InputError
from ..rundir import DEFAULT_ANGLES, STRIPS_FILE
from ..vocab import DISPERSION_MODELS, EXACT_MODEL, MODELS
from . import spectral as sp

__all__ = ["verify_run", "load_strips", "STRIPS_FILE", "DEFAULT_ANGLES"]


def _fail(path, msg: str) -> InputError:
    return InputError(f"{path}: {msg}")


def _uniform(v: np.ndarray) -> bool:
    d = np.diff(v)
    return bool(np.all(np.isfinite(v)) and not np.any(d <= 0) and np.ptp(d) <= 1e-3 * np.median(d))


def load_strips(path) -> dict[str, sp.StripSamples]:
    """Read ``strips.npz`` (:func:`tibrick.rundir.read_strips`) and check that the
    analysis can use it: at least 8 samples in time and along each strip, uniformly
    spaced."""
    path = Path(path)
    path = path / STRIPS_FILE if path.is_dir() else path
    data = rundir.read_strips(path)
    t = data["t"]
    if len(t) < 8:
        raise _fail(path, f"'t' has {len(t)} samples; at least 8 are needed")
    if not _uniform(t):
        raise _fail(path, "'t' must be finite, ascending and uniformly spaced")
    out = {}
    for name, s in data["strips"].items():
        x = s["x"]
        if len(x) < 8:
            raise _fail(path, f"'{name}_x' has {len(x)} positions; at least 8 are needed")
        if not _uniform(x):
            raise _fail(path, f"'{name}_x' must be finite, ascending and uniformly spaced")
        out[name] = sp.StripSamples(name=name, angle_deg=s["angle_deg"], t=t, x=x, u=s["u"])
    return out


def _load_lattice(scene):
    from ..theory.continuum import LatticeModel
    return LatticeModel.from_scene(scene)


def default_models(method: str) -> tuple[str, ...]:
    """The models :func:`verify_run` judges for a method: the continuum forms, and for
    PDS also PDS's own dispersion."""
    return DISPERSION_MODELS if method == "pds" else MODELS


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


def _run_dt(run_dir: Path) -> float | None:
    """The time step of the run from ``summary.json`` (None if absent or unreadable)."""
    try:
        dt = float(rundir.read_summary(run_dir)["dt"])
    except (InputError, KeyError, TypeError, ValueError):
        return None
    return dt if math.isfinite(dt) and dt > 0 else None


def verify_run(run_dir, *, models: Sequence[str] | None = None, plot: bool = True,
               wavefronts: list | None = None, tol: float = 0.02,
               integrator: str | None = "verlet", **analysis) -> dict[str, Any]:
    """Double-FFT dispersion of a run's strips against the continuum forms.

    Args:
      run_dir: a directory written by ``tibrick run`` (``scene.toml``,
        ``strips.npz``).
      models: the models to judge (of :data:`~tibrick.vocab.DISPERSION_MODELS`);
        default :func:`default_models` of the run's ``scene.method``.  The
        ridges are always sought near the method's exact dispersion
        (:data:`~tibrick.vocab.EXACT_MODEL`).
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
    scene = rundir.read_scene(run_dir)
    method = str(scene.method)
    reference = EXACT_MODEL.get(method)
    if reference is None:
        raise InputError(f"{run_dir / rundir.SCENE_FILE}: scene.method = {method!r}; "
                         f"allowed: {', '.join(EXACT_MODEL)}")
    models = default_models(method) if models is None else tuple(models)
    bad = [m for m in models if m not in DISPERSION_MODELS]
    if bad:
        raise InputError(f"models = {bad[0]!r}; allowed: {', '.join(DISPERSION_MODELS)}")
    lattice = _load_lattice(scene)
    strips = load_strips(strips_path)
    dt_run = _run_dt(run_dir) if integrator == "verlet" else None
    rows: list[dict] = []
    figures: list[str] = []
    info: dict[str, dict] = {}
    for name, s in strips.items():
        res = sp.analyse_strip(s, lattice, models, tol=tol, integrator_dt=dt_run, reference=reference,
                               **analysis)
        rows.extend(_judge(res, tol, reference))
        xs = np.maximum(res.xi, 1e-9 * res.xi[1])
        w_cfis, w_top = (float(np.nanmax(np.abs(np.concatenate(
            [lattice.branches(xs, s.angle_deg, m)[b] for b in sp.BRANCHES])))) for m in ("cfis", reference))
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
                      "omega_cfis_max": w_cfis,
                      "omega_reference_max": w_top,
                      "aliased": bool(w_top >= res.omega[-1])}
        if w_top >= res.omega[-1]:
            hint = ""
            if dt_run:
                every = max(1, int(math.pi / (1.05 * w_top * dt_run)))
                hint = f"; sample at least every {every} step(s) ([analysis] every <= {every})"
            warnings.warn(f"{strips_path}: strip {name!r} is sampled every {s.dt:.3g} s, whose Nyquist "
                          f"{res.omega[-1]:.4g} rad/s is below the highest {reference.upper()} frequency "
                          f"{w_top:.4g} rad/s: branches above it alias and are not measured{hint}",
                          stacklevel=2)
        if plot:
            from ..plot.dispersion import plot_strip

            figures.extend(plot_strip(run_dir, res, models, tol))
    out = {"dispersion": rows, "wavefronts": _wavefronts(run_dir, wavefronts),
           "strips": info, "figures": figures, "tol": float(tol), "run_dir": str(run_dir),
           "method": method, "reference": reference}
    from .bloch import verify_periodic

    # a doubly periodic run: every Bloch wave against the reference; None (null) for any other run
    out["periodic"] = verify_periodic(run_dir)
    judged = rows + list(out["wavefronts"]) + ([out["periodic"]] if out["periodic"] else [])
    out["passed"] = not any(r.get("passed") is False for r in judged)
    recorded = [run_dir / f for f in figures] + [run_dir / "profiles.png"]
    rundir.record(run_dir, [f for f in recorded if f.is_file()])     # --overwrite removes them
    return out


def _judge(res: sp.StripAnalysis, tol: float, reference: str = "cfis") -> list[dict]:
    """The rows of a strip with the theory's ranges and a verdict (module docstring); the
    exact dispersion is the reference's (CFIS for RBSM runs, PDS's own for PDS runs)."""
    rows = []
    xa = res.xi_a
    for row in res.rows:
        m, b = row["model"], row["branch"]
        ridge = res.ridges[b]
        exact = np.where(np.isfinite(ridge), res.model_branches[reference][b], np.nan)
        cen, med_th, cnt = sp.branch_errors(xa, exact, res.model_branches[m][b], res.bin_edges)
        _, med, _ = res.binned[(m, b)]
        have = cnt > 0
        out = dict(row)
        if have.any():
            top = float(res.bin_edges[np.nonzero(have)[0][-1] + 1])
            vr = sp.valid_range(cen, med_th, tol=tol, xi_a_max=top)
            dev = float(np.nanmax(np.abs(med[have] - med_th[have])))
            out.update(xi_a_valid_theory=vr if math.isfinite(vr) else None, max_dev=dev,
                       passed=bool(dev <= tol))
        else:
            out.update(xi_a_valid_theory=None, max_dev=None, passed=None)
        rows.append(out)
    return rows
