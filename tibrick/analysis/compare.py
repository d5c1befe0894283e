"""PDS-FEM against RBSM on the same scene: the error map of thesis Sec. 5.4 (Fig. 5.8).

Two run directories of one scene, one run with ``scene.method = "pds"`` and one with
``"rbsm"`` (same bodies, same excitation, same dt), are read through
:mod:`tibrick.rundir` at one snapshot time t they share; per body i,

    e_i = |u_i^PDS - u_i^RBSM| / A,      u = (u1, u2) (translations only),

A the input amplitude (the scene's u1 / u2 pulse, m).  :func:`compare_runs`
returns e (N,) and its numbers: the maximum, where it is (body, centre (x, y) m,
distance from the source), the mean and the 99th percentile, all in percent of A
as the thesis gives them, and 100 max |u^RBSM| / A for scale (the wave's own
amplitude at t).  :func:`write_outputs` draws the map
(:func:`tibrick.plot.maps.render_error_map`, with the analytic p and s fronts)
and writes ``compare_t<seconds>.json`` (:func:`tibrick.rundir.write_comparison`).

What makes two runs comparable is checked, and refused with one line
(:class:`~tibrick.errors.InputError`): the two methods differ (one ``pds``, one
``rbsm``), both have a snapshot at the time asked (within the larger dt), the
same number of bodies at the same centres, and the same pulses.  A different dt
is reported (``same_dt``), not refused: the comparison then includes the time
discretisation error too.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path

import numpy as np

from .. import rundir
from ..errors import InputError
from ..vocab import DOFS, METHODS

TRANSLATIONS = DOFS[:2]          # u1, u2: the DOFs whose pulse amplitude is A (m)


@dataclass
class Comparison:
    """One PDS-against-RBSM comparison at time ``t``.

    x: (N, 2) body centres (m); error: (N,) |u_PDS - u_RBSM| / A (fraction of A);
    u_pds, u_rbsm: (N, 3) the snapshots; half: (N, 3) body half sizes or None;
    info: the JSON-able numbers (:meth:`to_dict`).
    """

    t: float
    x: np.ndarray
    error: np.ndarray
    u_pds: np.ndarray
    u_rbsm: np.ndarray
    half: np.ndarray | None
    info: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dict(self.info)


def _method(run: Path, what: str) -> str:
    m = rundir.read_summary(run).get("method")
    if m not in METHODS:
        raise InputError(f'{what} = "{run}": summary.json has method {m!r}; expected one of '
                         f"{', '.join(METHODS)}")
    return m


def _snapshots(run: Path, what: str) -> list[tuple[float, Path]]:
    try:
        snaps = rundir.list_snapshots(run)
    except FileNotFoundError:
        raise InputError(f'{what} = "{run}": no snapshots/t_<seconds>.npz (give output.snapshots '
                         "in the scene)") from None
    return [(t, p) for t, p in snaps if t is not None]


def _pulse_key(scene) -> tuple:
    return tuple((e.dof, float(e.amplitude), float(e.omega), str(e.at)) for e in scene.pulses)


def input_amplitude(scene) -> float | None:
    """A (m): the largest amplitude of the scene's u1 / u2 pulses; None without one."""
    amps = [abs(float(e.amplitude)) for e in scene.pulses if e.dof in TRANSLATIONS]
    return max(amps) if amps else None


def compare_runs(run_a, run_b, t: float | None = None, amplitude: float | None = None) -> Comparison:
    """Compare a PDS-FEM run with an RBSM run (either order) at one snapshot time.

    Args:
      run_a, run_b: run directories (``tibrick run``), one ``pds`` and one ``rbsm``.
      t: the time (s): the common snapshot nearest to it, which must lie within the
        larger dt of t; default the latest common snapshot.
      amplitude: A (m); default the scene's u1 / u2 pulse amplitude.

    Returns a :class:`Comparison`; ``info`` holds the numbers (keys in
    :mod:`tibrick.rundir`, ``compare_t<seconds>.json``).  Raises InputError (one line)
    when the runs cannot be compared.
    """
    runs = {"RUN_PDS": Path(run_a), "RUN_RBSM": Path(run_b)}
    for what, r in runs.items():
        if not r.is_dir():
            raise InputError(f'{what} = "{r}": no such run directory (give a folder written by tibrick run)')
    ma, mb = _method(runs["RUN_PDS"], "RUN_PDS"), _method(runs["RUN_RBSM"], "RUN_RBSM")
    if ma == mb:
        raise InputError(f'RUN_PDS and RUN_RBSM are both method = "{ma}" runs: compare a "pds" run with an '
                         '"rbsm" run of the same scene')
    by = {ma: runs["RUN_PDS"], mb: runs["RUN_RBSM"]}
    p_run, r_run = by["pds"], by["rbsm"]
    sums = {m: rundir.read_summary(by[m]) for m in ("pds", "rbsm")}
    dts = {m: sums[m].get("dt") for m in ("pds", "rbsm")}
    dt_tol = max((float(v) for v in dts.values() if v), default=0.0)

    # ---- a common snapshot time
    sa, sb = _snapshots(p_run, "RUN_PDS"), _snapshots(r_run, "RUN_RBSM")
    common = []
    for ta, fa in sa:
        for tb, fb in sb:
            if abs(ta - tb) <= 1e-9 * max(abs(ta), abs(tb), 1e-300) + 1e-15:
                common.append((ta, fa, fb))
    listed = ", ".join(f"{ta:.6g}" for ta, _ in sa) or "none"
    if not common:
        raise InputError(f"the runs share no snapshot time (pds: {listed}; rbsm: "
                         f"{', '.join(f'{tb:.6g}' for tb, _ in sb) or 'none'} s): run both with the same "
                         "time.dt and output.snapshots")
    if t is None:
        ts, fa, fb = common[-1]
    else:
        if not math.isfinite(t) or t < 0:
            raise InputError(f"--time = {t!r}: must be a finite time >= 0 (s), one of "
                             f"{', '.join(f'{c[0]:.6g}' for c in common)}")
        ts, fa, fb = min(common, key=lambda c: abs(c[0] - t))
        if abs(ts - t) > max(dt_tol, 1e-9 * abs(t)):
            raise InputError(f"--time = {t:g}: no common snapshot there; the runs share "
                             f"{', '.join(f'{c[0]:.6g}' for c in common)} s")
    snap_p, snap_r = rundir.read_snapshot(fa), rundir.read_snapshot(fb)

    # ---- the same bodies
    xp, xr = np.asarray(snap_p["x"], float), np.asarray(snap_r["x"], float)
    if xp.shape != xr.shape:
        raise InputError(f"the runs have different bodies: {len(xp)} in the pds run, {len(xr)} in the rbsm run "
                         "(run the same scene twice, changing only scene.method)")
    scale = float(np.ptp(xr, axis=0).max()) if len(xr) > 1 else 1.0
    off = float(np.abs(xp - xr).max()) if len(xr) else 0.0
    if off > 1e-6 * max(scale, 1e-300):
        raise InputError(f"the runs have different bodies: centres differ by up to {off:.3g} m "
                         "(run the same scene twice, changing only scene.method)")

    # ---- the same excitation and its amplitude
    scenes = {m: rundir.read_scene(by[m]) for m in ("pds", "rbsm")}
    if _pulse_key(scenes["pds"]) != _pulse_key(scenes["rbsm"]):
        raise InputError("the runs have different pulses ([[excitation]] kind = \"pulse\": dof, amplitude, "
                         "omega, at): compare runs of the same scene")
    src = "--amplitude"
    if amplitude is None:
        amplitude, src = input_amplitude(scenes["pds"]), "scene"
        if amplitude is None:
            raise InputError("the scene has no u1 / u2 pulse to take the input amplitude from: give "
                             "--amplitude A (m)")
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise InputError(f"--amplitude = {amplitude!r}: must be a finite length > 0 (m)")

    up, ur = np.asarray(snap_p["u"], float), np.asarray(snap_r["u"], float)
    err = np.hypot(up[:, 0] - ur[:, 0], up[:, 1] - ur[:, 1]) / amplitude
    if not np.all(np.isfinite(err)):
        raise InputError("a snapshot holds non-finite displacements: the run went unstable")
    i = int(np.argmax(err))
    source = sums["pds"].get("source_xy")
    source = [float(v) for v in source] if source is not None else None
    info = {
        "t": float(ts),
        "runs": {"pds": str(p_run), "rbsm": str(r_run)},
        "dt": {m: (float(v) if v is not None else None) for m, v in dts.items()},
        "same_dt": dts["pds"] is not None and dts["pds"] == dts["rbsm"],
        "n_bodies": int(len(xr)),
        "amplitude": float(amplitude),
        "amplitude_from": src,
        "max_percent": 100.0 * float(err[i]),
        "max_body": i,
        "max_xy": [float(v) for v in xr[i]],
        "max_distance": (float(np.hypot(*(xr[i] - np.asarray(source)))) if source is not None else None),
        "mean_percent": 100.0 * float(err.mean()),
        "p99_percent": 100.0 * float(np.percentile(err, 99.0)),
        "u_rbsm_max_percent": 100.0 * float(np.hypot(ur[:, 0], ur[:, 1]).max() / amplitude),
        "source_xy": source,
    }
    half = snap_r.get("half")
    return Comparison(t=float(ts), x=xr, error=err, u_pds=up, u_rbsm=ur,
                      half=None if half is None else np.asarray(half, float), info=info)


def write_outputs(cmp: Comparison, out_dir=None, *, figure: bool = True, width_px: int = 1400) -> dict:
    """Write ``compare_t<seconds>.json`` and (``figure``) ``error_t<seconds>.png`` into
    ``out_dir`` (default the PDS run directory); returns the numbers with ``file`` and
    ``figure`` (the paths) added."""
    from ..theory.continuum import LatticeModel

    out = Path(out_dir) if out_dir is not None else Path(cmp.info["runs"]["pds"])
    if out.exists() and not out.is_dir():
        raise InputError(f'--out = "{out}": exists and is not a directory')
    info = dict(cmp.info)
    if figure:
        from ..plot.maps import render_error_map
        from .fields import shape_params

        lm = LatticeModel.from_scene(rundir.read_scene(info["runs"]["pds"]))
        kind, half, radius = shape_params(lm)
        if cmp.half is not None and kind == "box":
            half = cmp.half
        png = out / rundir.error_map_name(cmp.t)
        render_error_map(png, cmp.x, 100.0 * cmp.error, shape_kind=kind, half=half, radius=radius, lm=lm,
                         t=cmp.t, source=info["source_xy"], worst=info["max_xy"], width_px=width_px,
                         title=f"|u_PDS - u_RBSM| / A: max {info['max_percent']:.3g} %")
        info["figure"] = str(png)
    info["file"] = str(out / rundir.comparison_name(cmp.t))
    rundir.write_comparison(out, cmp.t, info)
    return info


def text(info: dict) -> str:
    """The numbers of a comparison as a few readable lines."""
    x, y = info["max_xy"]
    dist = info.get("max_distance")
    lines = [f"PDS-FEM ({info['runs']['pds']}) against RBSM ({info['runs']['rbsm']}) at t = "
             f"{info['t'] * 1e3:.6g} ms; input amplitude A = {info['amplitude']:.6g} m",
             f"|u_PDS - u_RBSM| / A: max {info['max_percent']:.4g} % at body {info['max_body']} "
             f"(x, y) = ({x:.4g}, {y:.4g}) m" + (f", {dist:.4g} m from the source" if dist is not None else "")
             + f"; mean {info['mean_percent']:.4g} %; 99th percentile {info['p99_percent']:.4g} %",
             f"max |u_RBSM| / A = {info['u_rbsm_max_percent']:.4g} %"]
    if not info.get("same_dt"):
        lines.append(f"warning: the runs have different dt (pds {info['dt']['pds']}, rbsm {info['dt']['rbsm']} s)")
    for k in ("figure", "file"):
        if info.get(k):
            lines.append(f"{k}: {info[k]}")
    return "\n".join(lines)
