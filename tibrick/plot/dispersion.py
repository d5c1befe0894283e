"""Dispersion figures: the analytic branches of the continuum forms, and a run's
double-FFT spectra against them (the figures of ``tibrick verify``).

* :func:`plot_dispersion`: omega against xi a_i for GEC, CFSTE and CFIS (or any
  models, e.g. CFSTE, CFIS and PDS) along one direction (``tibrick dispersion --plot``).
* :func:`plot_dispersion_panels`: the same for several directions side by side
  (docs/figures/pds_dispersion.png).
* :func:`plot_strip`: ``dispersion_<strip>_<model>.png`` of a strip analysed by
  :func:`tibrick.analysis.spectral.analyse_strip`.

The theory (:mod:`tibrick.theory.continuum`) and the analysis compute; this module draws.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ..vocab import BRANCHES, DISPERSION_MODELS, MODELS
from .maps import _mpl


def _which(angle_deg: float) -> str:
    return "a_1" if abs(math.cos(math.radians(angle_deg))) > 0.999 else (
        "a_2" if abs(math.sin(math.radians(angle_deg))) > 0.999 else "a_i")


#: line style and width per model (the colour is the branch's); PDS also gets open
#: markers, which stay visible where its curve lies on CFIS's (e.g. bricks at 90 deg)
STYLES = {"gec": (":", 1.6), "cfste": ("--", 1.6), "cfis": ("-", 2.2), "pds": ("-.", 1.4)}
MARKERS = {"pds": "o"}
COLORS = {"p": "tab:red", "s": "tab:green", "r": "goldenrod"}


def _draw(ax, lm, angle_deg: float, models: Sequence[str], xmax: float, n: int) -> None:
    """omega(xi a_i) of every model's p, s, r branches along one direction onto ``ax``
    (negative = imaginary frequencies of a truncated form are left out)."""
    a = lm.xi_scale(angle_deg)
    xi = np.linspace(xmax / n, xmax, n)
    exact = [m for m in models if m in ("cfis", "pds")] or list(models)
    top = 0.0
    for model in models:
        br = lm.branches(xi, angle_deg, model)
        ls, lw = STYLES.get(model, ("-", 1.4))
        mk = dict(marker=MARKERS[model], markevery=max(1, n // 24), ms=4.5, mfc="none",
                  mew=1.0) if model in MARKERS else {}
        for b in BRANCHES:
            w = np.where(br[b] >= 0, br[b], np.nan)
            ax.plot(xi * a, w, ls, color=COLORS[b], lw=lw, **mk)
            if model in exact and np.any(np.isfinite(w)):
                top = max(top, float(np.nanmax(w)))
    for b in BRANCHES:
        ax.plot([], [], "-", color=COLORS[b], lw=2.0, label=f"{b}-wave")
    for model in models:
        ls, lw = STYLES.get(model, ("-", 1.4))
        mk = dict(marker=MARKERS[model], ms=4.5, mfc="none") if model in MARKERS else {}
        ax.plot([], [], ls, color="k", lw=lw, label=model.upper(), **mk)
    ax.set_ylim(0, 1.15 * top if top > 0 else None)
    ax.set_xlim(0, xmax * a)
    which = "a" if lm.cell.shape.kind == "sphere" else _which(angle_deg)
    ax.set_xlabel(rf"$\xi\,{which}$")
    ax.set_ylabel(r"$\omega$ (rad/s)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8, ncol=2)


def _check_models(models: Sequence[str]) -> tuple[str, ...]:
    models = tuple(models)
    bad = [m for m in models if m not in DISPERSION_MODELS]
    if bad or not models:
        raise ValueError(f"models {list(models)!r}; allowed: {', '.join(DISPERSION_MODELS)}")
    return models


def plot_dispersion(lm, angle_deg: float, path, xi_max: float | None = None,
                    n: int = 300, title: str | None = None, models: Sequence[str] = MODELS):
    """omega against xi * a_i for the models (default GEC, CFSTE and CFIS; any of
    :data:`~tibrick.vocab.DISPERSION_MODELS`, e.g. CFSTE, CFIS and PDS) along one
    direction (PNG).

    ``lm`` is a :class:`~tibrick.theory.continuum.LatticeModel`.  Curves coloured
    per branch like the analytical lines of Figs 4.10 to 4.12 (p red, s green,
    r gold), one line style per model (GEC dotted, CFSTE dashed, CFIS solid,
    PDS dash-dotted with open circles).  ``xi_max`` rad/m (default: xi a_i = pi/2, the shortest
    wave a strip of bodies resolves).  Returns ``path``.
    """
    models = _check_models(models)
    _, Figure, Canvas = _mpl()
    a = lm.xi_scale(angle_deg)
    xmax = xi_max if xi_max is not None else 0.5 * math.pi / a
    fig = Figure(figsize=(7.0, 4.8), dpi=120)
    Canvas(fig)
    ax = fig.subplots()
    _draw(ax, lm, angle_deg, models, xmax, n)
    ax.set_title(title or f"{lm.cell.pattern}: dispersion at {angle_deg:g} deg "
                 f"(omega_spin = {lm.omega_spin:.4g} rad/s)")
    fig.tight_layout()
    fig.savefig(path)
    return path


def plot_dispersion_panels(lm, angles_deg: Sequence[float], path, models: Sequence[str] = MODELS,
                           xi_a_max: float | None = None, n: int = 300, title: str | None = None):
    """One panel per direction (e.g. 0 and 90 deg) of :func:`plot_dispersion`'s curves,
    side by side (PNG).  ``xi_a_max``: the end of each panel in xi a_i (default: where
    the ray leaves the first Brillouin zone, ``lm.xi_zone_edge``).  Returns ``path``."""
    models = _check_models(models)
    _, Figure, Canvas = _mpl()
    angles = [float(a) for a in angles_deg]
    fig = Figure(figsize=(5.6 * len(angles), 4.6), dpi=120)
    Canvas(fig)
    axes = np.atleast_1d(fig.subplots(1, len(angles)))
    for ax, ang in zip(axes, angles):
        a = lm.xi_scale(ang)
        xmax = xi_a_max / a if xi_a_max is not None else lm.xi_zone_edge(ang)
        _draw(ax, lm, ang, models, xmax, n)
        ax.set_title(f"{ang:g} deg", fontsize=10)
    fig.suptitle(title or f"{lm.cell.pattern}: {', '.join(m.upper() for m in models)} "
                 f"(omega_spin = {lm.omega_spin:.4g} rad/s)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path)
    return path


def plot_strip(run_dir, res, models: Sequence[str], tol: float) -> list[str]:
    """``dispersion_<strip>_<model>.png`` in ``run_dir`` for each model: the strip's
    double-FFT amplitude with that model's branches and the measured ridges.

    ``res`` is a :class:`tibrick.analysis.spectral.StripAnalysis`; returns the file names.
    """
    from ..analysis import spectral as sp

    run_dir = Path(run_dir)
    names = []
    amp = res.combined_amp()
    which = _which(res.angle_deg)
    for m in models:
        fname = f"dispersion_{res.name}_{m}.png"
        rows = {r["branch"]: r for r in res.rows if r["model"] == m}
        rng = ", ".join(f"{b} {rows[b]['xi_a_valid_max']:.2f}" if rows.get(b, {}).get("xi_a_valid_max")
                        is not None else f"{b} -" for b in BRANCHES if b in rows)
        note = f", Verlet dt = {res.integrator_dt:.3g} s" if res.integrator_dt else ""
        sp.plot_spectrum(run_dir / fname, res.xi_a, res.omega, amp,
                         overlays=res.overlays([m]), ridges=res.ridges_raw,
                         xlabel=rf"$\xi\,{which}$",
                         title=f"{res.name} strip ({res.angle_deg:g} deg), {m.upper()}{note}\n"
                               f"relative error < {100 * tol:g} % up to xi a: {rng}")
        names.append(fname)
    return names
