"""Dispersion figures: the analytic branches of the continuum forms, and a run's
double-FFT spectra against them (the figures of ``tibrick verify``).

* :func:`plot_dispersion`: omega against xi a_i for GEC, CFSTE and CFIS along one
  direction (``tibrick dispersion --plot``).
* :func:`plot_strip`: ``dispersion_<strip>_<model>.png`` of a strip analysed by
  :func:`tibrick.analysis.spectral.analyse_strip`.

The theory (:mod:`tibrick.theory.continuum`) and the analysis compute; this module draws.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ..vocab import BRANCHES, MODELS
from .maps import _mpl


def _which(angle_deg: float) -> str:
    return "a_1" if abs(math.cos(math.radians(angle_deg))) > 0.999 else (
        "a_2" if abs(math.sin(math.radians(angle_deg))) > 0.999 else "a_i")


def plot_dispersion(lm, angle_deg: float, path, xi_max: float | None = None,
                    n: int = 300, title: str | None = None):
    """omega against xi * a_i for GEC, CFSTE and CFIS along one direction (PNG).

    ``lm`` is a :class:`~tibrick.theory.continuum.LatticeModel`.  Curves coloured
    per branch like the analytical lines of Figs 4.10 to 4.12 (p red, s green,
    r gold), one line style per model.  Returns ``path``.
    """
    _, Figure, Canvas = _mpl()
    a = lm.xi_scale(angle_deg)
    # default: xi a_i up to pi/2, the shortest wave a strip of bodies resolves (lambda = 4 a_i)
    xmax = xi_max if xi_max is not None else 0.5 * math.pi / a
    xi = np.linspace(xmax / n, xmax, n)
    colors = {"p": "tab:red", "s": "tab:green", "r": "goldenrod"}
    styles = {"gec": (":", 1.6), "cfste": ("--", 1.6), "cfis": ("-", 2.2)}
    fig = Figure(figsize=(7.0, 4.8), dpi=120)
    Canvas(fig)
    ax = fig.subplots()
    top = 0.0
    for model in MODELS:
        br = lm.branches(xi, angle_deg, model)
        ls, lw = styles[model]
        for b in BRANCHES:
            w = np.where(br[b] >= 0, br[b], np.nan)
            ax.plot(xi * a, w, ls, color=colors[b], lw=lw,
                    label=f"{b}-wave" if model == "cfis" else None)
            if model == "cfis":
                top = max(top, float(np.nanmax(w)))
    for model in MODELS:
        ls, lw = styles[model]
        ax.plot([], [], ls, color="k", lw=lw, label=model.upper())
    ax.set_ylim(0, 1.15 * top)
    ax.set_xlim(0, xmax * a)
    which = "a" if lm.cell.shape.kind == "sphere" else _which(angle_deg)
    ax.set_xlabel(rf"$\xi\,{which}$")
    ax.set_ylabel(r"$\omega$ (rad/s)")
    ax.set_title(title or f"{lm.cell.pattern}: dispersion at {angle_deg:g} deg "
                 f"(omega_spin = {lm.omega_spin:.4g} rad/s)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8, ncol=2)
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
