"""What a sweep measures in each run: the numbers of one row of ``sweep.csv``.

From the run directory alone (:mod:`tibrick.rundir`), so that a finished run can be
measured again without running it:

* **Summary figures** (``summary.json``): ``n_bodies``, ``dt``, ``wall_s``,
  ``energy_max_rel_drift``, ``dissipated`` (the total, J) and ``dissipated.<mechanism>``
  per mechanism.
* **Dominant frequency at each probe** (``probes.csv``): for each probe P and DOF d,
  ``P.f_<d>_hz``, the frequency (Hz) of the largest peak of the amplitude spectrum of
  the mean-removed record, refined by a least-squares sinusoid (:func:`dominant_frequency`); ``P.f_hz`` is that of the
  largest-amplitude DOF, named in ``P.f_dof``: the DOFs compare by their largest
  excursion from the mean, theta3 as ``r * theta3`` (the displacement the rotation
  gives the block's end, r = a1; for spheres the radius), so that metres compare with
  metres.  ``P.peak_<d>`` is the largest ``|value|`` of each DOF (m, or rad).
* **Front speeds** (when the run has two or more snapshots and a u1 / u2 pulse):
  ``p_speed`` and ``s_speed``, the crest speeds along the P-P and S-S sections between
  the first and the last snapshot (m/s, as ``tibrick verify`` measures them), beside
  the analytic front speeds along the same sections, ``p_speed_theory`` and
  ``s_speed_theory``; ``p_angle_deg``, ``s_angle_deg`` are the sections' directions.

Nothing here runs a simulation or draws.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import rundir
from ..vocab import DOFS, WAVES

#: zero padding of the probe record before the FFT (a finer grid for the peak)
PAD = 8


def dominant_frequency(t, signal) -> float | None:
    """The dominant frequency (Hz) of a uniformly sampled ``signal``: the largest peak of
    ``|rfft|`` of the mean-removed record zero-padded to :data:`PAD` times its length,
    refined to the frequency of the sinusoid that fits the record best in least squares
    within one frequency bin (1 / record length) of that peak; None when the record is
    shorter than 4 samples or holds no variation."""
    t = np.asarray(t, float)
    y = np.asarray(signal, float)
    if len(t) < 4 or len(y) != len(t):
        return None
    dt = float(np.median(np.diff(t)))
    if not (dt > 0 and math.isfinite(dt)):
        return None
    y = y - y.mean()
    if not np.any(np.abs(y) > 0) or not np.all(np.isfinite(y)):
        return None
    n = PAD * len(y)
    spec = np.abs(np.fft.rfft(y, n))
    spec[0] = 0.0                                   # no DC
    k = int(np.argmax(spec))
    f0, df = k / (n * dt), 1.0 / (len(y) * dt)
    # the sinusoid (with an offset) that fits best in least squares, near the peak: exact for
    # one sinusoid even over a period or two, where the spectrum's mirror image pulls the peak
    from scipy.optimize import minimize_scalar

    tt = t - t[0]

    def misfit(f):
        a = np.column_stack([np.cos(2 * np.pi * f * tt), np.sin(2 * np.pi * f * tt), np.ones_like(tt)])
        coef, *_ = np.linalg.lstsq(a, y, rcond=None)
        return float(np.sum((y - a @ coef) ** 2))

    lo, hi = max(f0 - df, 0.05 * df), min(f0 + df, 0.5 / dt)
    if not hi > lo:
        return float(f0)
    best = minimize_scalar(misfit, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6 * df})
    return float(best.x if best.success and misfit(best.x) <= misfit(f0) else f0)


def probe_measures(t, probes, body_size: float) -> dict:
    """``P.f_hz``, ``P.f_dof``, ``P.f_<dof>_hz``, ``P.peak_<dof>`` for each probe
    ({name: (n, 3)}); ``body_size`` is r of ``r * theta3`` (m)."""
    out = {c: None for c in probe_columns(probes)}
    for name, u in probes.items():
        u = np.asarray(u, float)
        excursion = {}
        for j, d in enumerate(DOFS):
            col = u[:, j] if len(u) else np.zeros(0)
            out[f"{name}.f_{d}_hz"] = dominant_frequency(t, col)
            out[f"{name}.peak_{d}"] = float(np.max(np.abs(col))) if len(col) else None
            scale = body_size if d == "theta3" else 1.0
            excursion[d] = float(np.max(np.abs(col - col.mean())) * scale) if len(col) else 0.0
        best = max(DOFS, key=lambda d: excursion[d])
        if excursion[best] > 0:
            out[f"{name}.f_dof"] = best
            out[f"{name}.f_hz"] = out[f"{name}.f_{best}_hz"]
    return out


def probe_columns(names) -> list[str]:
    """The columns of :func:`probe_measures` for probes ``names``, in order."""
    cols = []
    for n in names:
        cols += [f"{n}.f_hz", f"{n}.f_dof"] + [f"{n}.f_{d}_hz" for d in DOFS] + [f"{n}.peak_{d}" for d in DOFS]
    return cols


FRONT_COLUMNS = tuple(c for w in WAVES for c in (f"{w}_speed", f"{w}_speed_theory", f"{w}_angle_deg"))
SUMMARY_COLUMNS = ("n_bodies", "dt", "wall_s", "energy_max_rel_drift", "dissipated")


def front_speeds(run_dir) -> dict:
    """``p_speed``, ``s_speed`` (measured crest speeds, m/s), ``*_speed_theory`` and
    ``*_angle_deg``; all None for a run with fewer than two snapshots or no u1/u2 pulse."""
    from .fronts import run_profiles

    out = {c: None for c in FRONT_COLUMNS}
    res = run_profiles(run_dir)
    if res is None:
        return out
    angles = {"p": 90.0, "s": 0.0} if res["dof"] == "u2" else {"p": 0.0, "s": 90.0}
    for w in WAVES:
        sp = res["speeds"][w]
        meas, pred = float(sp["measured"]), float(sp["predicted"])
        out[f"{w}_speed"] = meas if math.isfinite(meas) else None
        out[f"{w}_speed_theory"] = pred if math.isfinite(pred) else None
        out[f"{w}_angle_deg"] = angles[w]
    return out


def summary_figures(summary: dict) -> dict:
    """n_bodies, dt, wall_s, energy_max_rel_drift, dissipated (total) and
    ``dissipated.<mechanism>`` of a ``summary.json``."""
    diss = summary.get("dissipated") or {}
    out = {k: summary.get(k) for k in SUMMARY_COLUMNS if k != "dissipated"}
    out["dissipated"] = float(sum(float(v) for v in diss.values())) if diss else 0.0
    for k, v in diss.items():
        out[f"dissipated.{k}"] = float(v)
    return out


def run_measures(run_dir) -> dict:
    """Every measured number of a finished run directory (see the module docstring)."""
    run_dir = Path(run_dir)
    out = summary_figures(rundir.read_summary(run_dir))
    scene = rundir.read_scene(run_dir)
    size = scene.particle.radius if scene.is_spheres else scene.brick.a1
    t, probes = rundir.read_probes(run_dir)
    out.update(probe_measures(t, probes, size))
    out.update(front_speeds(run_dir))
    return out
