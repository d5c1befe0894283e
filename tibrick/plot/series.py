"""Time series of a run, drawn offscreen like the wave images (matplotlib Agg).

* :func:`render_energy`: ``energy.png``: each energy of ``energy.csv`` against time
  (kinetic of translation and of rotation, potential, the mechanical total, the
  dissipated energy and the balance = total + dissipated), and below it the balance's
  drift ``(balance - balance_ref) / balance_ref`` after the last pulse has ended (the
  figure behind ``summary.json``'s ``energy_max_rel_drift``).
* :func:`render_probes`: ``probes.png``: u1, u2 and theta3 of every probe against
  time, one panel per component (all probes in each, so that they compare), and a
  panel of each probe's acceleration (a1, a2) where one is recorded.

Both files go through :mod:`tibrick.rundir` (atomic, into the run's manifest).
"""
from __future__ import annotations

import contextlib
import functools
from pathlib import Path
from typing import Mapping

import numpy as np

from .. import rundir
from ..vocab import DOFS

#: energy.csv's columns as drawn: (column, label, style)
_ENERGY_CURVES = (("kinetic_u", "kinetic (translation)", "-"),
                  ("kinetic_theta", "kinetic (rotation)", "-"),
                  ("potential", "potential", "-"),
                  ("total", "total (kinetic + potential)", "-"),
                  ("dissipated", "dissipated", "--"))
_UNITS = {"u1": "m", "u2": "m", "theta3": "rad"}


#: the figures' panel heights (inches): energy.png's two panels, probes.png's three or four
ENERGY_PANEL_H = 2.4
PROBES_PANEL_H = 2.0
#: tick marks made on each axis of a prepared figure (more than a panel of these draws)
READY_TICKS = 12
#: zlib level of the PNG files: 1 encodes probes.png (1100 x 957) in 30 ms, PIL's default 6
#: in 50 ms, for a file 25 % larger (81 against 65 kB; measured).  The drawing at a run's end
#: is what the run waits for last
PNG_COMPRESS_LEVEL = 1
#: figures made before their data (:func:`prepare`): {(n_panels, width, height, dpi): [figure]}
_READY: dict[tuple, list] = {}


def _new_figure(n_panels: int, width: float, height: float, dpi: int):
    from .maps import _mpl          # here: importing this module (tibrick.plot.worker's parent) stays light

    matplotlib, Figure, Canvas = _mpl()
    fig = Figure(figsize=(width, height * n_panels + 0.7), dpi=dpi)
    Canvas(fig)
    axes = fig.subplots(n_panels, 1, squeeze=False, sharex=True)[:, 0]
    return matplotlib, fig, axes


def _figure(n_panels: int, width: float = 10.0, height: float = ENERGY_PANEL_H, dpi: int = 110):
    """(matplotlib, figure, its (n_panels,) axes): a prepared one of this shape if there is one."""
    ready = _READY.get((n_panels, width, height, dpi))
    return ready.pop() if ready else _new_figure(n_panels, width, height, dpi)


def prepare(n_panels: int, width: float = 10.0, height: float = ENERGY_PANEL_H, dpi: int = 110) -> None:
    """Make the empty figure of one later drawing now: its panels and :data:`READY_TICKS`
    tick marks on each axis (matplotlib makes a tick mark as two lines and two texts, 2 ms
    each on the project's machine, at the drawing's first layout otherwise).  The drawing
    that takes it gives the same bytes as with a new figure: the ticks it does not use
    are not drawn, and every tick takes the later tick settings (``grid``, the shared
    axis's hidden labels) as the first one does (``tests/test_timeseries.py``)."""
    made = _new_figure(n_panels, width, height, dpi)
    for ax in made[2]:
        ax.xaxis.get_major_ticks(READY_TICKS)
        ax.yaxis.get_major_ticks(READY_TICKS)
    _READY.setdefault((n_panels, width, height, dpi), []).append(made)


def prepare_run_series() -> None:
    """One empty figure for each drawing of :func:`render_run_series`: ``energy.png`` and
    ``probes.png`` (its three panels: a run's probes.png draws no acceleration panel).  The
    drawing workers make them after their warm-up, while the run steps
    (:mod:`tibrick.plot.worker`); the drawing of the larger ``probes.png`` at the run's end
    then takes about 0.1 s less (0.37 to 0.49 s -> 0.24 to 0.37 s, warm, the ch. 4 wall's
    two probes).  Only those two: a short run can end before its workers are ready (their
    warm-up and these figures take about 1 s of CPU at nice 19), and a third figure, of the
    acceleration panel no run draws, cost 0.07 s more of it."""
    prepare(2)
    prepare(len(DOFS), height=PROBES_PANEL_H)


def _legend(ax) -> None:
    """The legend beside the panel, where it hides no curve."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)


def _marker(t) -> str | None:
    """Dots on the samples when they are few (a coarse ``output.every`` shows as such)."""
    return "." if len(t) <= 80 else None


@contextlib.contextmanager
def _ticks_once(fig):
    """While the block runs, each axis of ``fig`` makes its ticks once: the first call of
    its ``_update_ticks`` (matplotlib's: the locator, the formatter, each tick's position
    and label) is kept and returned to the later calls.  A layout or a draw calls it 8 to
    14 times per axis (the title's position, the tight boxes, the labels' positions, of the
    axis itself and of the axes sharing it); nothing in between changes what it makes as long
    as the axes keep their size, so the block is one tight layout or one draw, never both
    (the layout resizes the axes).  The same pixels (``tests/test_timeseries.py``); energy.png
    and probes.png together 12 % faster (8 pairs of alternating drawings, measured).  A matplotlib
    without ``Axis._update_ticks`` draws as it would."""
    axes = [a for ax in fig.axes for a in (ax.xaxis, ax.yaxis)]
    if not all(callable(getattr(a, "_update_ticks", None)) for a in axes):
        yield
        return
    for a in axes:
        a._update_ticks = functools.cache(a._update_ticks)      # (no arguments: its first result)
    try:
        yield
    finally:
        for a in axes:
            a.__dict__.pop("_update_ticks", None)


def _save(fig, path, record: bool = True) -> str:
    with _ticks_once(fig):
        fig.tight_layout()
    # tight_layout leaves a placeholder layout engine, for which savefig draws the whole
    # figure once more before the draw it encodes (a third of the save, measured); the
    # layout is done, so there is no engine to run: the same pixels, one draw fewer
    fig.set_layout_engine(None)

    def save(f) -> None:
        with _ticks_once(fig):
            fig.savefig(f, format="png", pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})

    return str(rundir.write_figure(path, save, record=record))


def render_energy(path_png, energy: Mapping[str, np.ndarray], *, pulse_end: float | None = None,
                  title: str | None = None, record: bool = True) -> str:
    """``energy.png`` from ``{column: (n_e,)}`` (the columns of ``energy.csv``).

    ``pulse_end``: when the last pulse ends (s; ``summary.json``'s ``pulse_end``): a
    vertical line in both panels, and the drift panel starts there (at the first
    sample from then on, the reference of ``energy_max_rel_drift``)."""
    t = np.asarray(energy["t"], float)
    tm = t * 1e3
    mk = _marker(t)
    matplotlib, fig, (ax, ax2) = _figure(2)
    colors = matplotlib.colormaps["tab10"].colors
    for k, (col, label, style) in enumerate(_ENERGY_CURVES):
        if col in energy:
            ax.plot(tm, np.asarray(energy[col], float), style, color=colors[k], lw=1.3, label=label, marker=mk,
                    ms=3)
    balance = np.asarray(energy["total"], float) + np.asarray(energy["dissipated"], float)
    work = energy.get("work_base")           # ground motion: the base's work enters the balance
    if work is not None:
        work = np.asarray(work, float)
        ax.plot(tm, work, "--", color=colors[5], lw=1.3, label="work by the base", marker=mk, ms=3)
        balance = balance - work
        ax.plot(tm, balance, ":", color="k", lw=1.8, label="balance (total + dissipated - work)")
    else:
        ax.plot(tm, balance, ":", color="k", lw=1.8, label="balance (total + dissipated)")
    ax.set_ylabel("energy (J)")
    ax.grid(alpha=0.3)
    _legend(ax)
    after = np.ones(len(t), bool) if pulse_end is None else t >= pulse_end - 1e-12 * max(abs(pulse_end), 1.0)
    ref = balance[after][0] if after.any() else 0.0
    big = max(float(np.max(np.abs(work))), float(np.max(np.abs(energy["total"])))) if work is not None else 0.0
    if work is not None and len(t) >= 2 and big > 0:
        ax2.plot(tm, (balance - balance[0]) / big, "-", color="k", lw=1.2, marker=mk, ms=3)
        ax2.set_ylabel("balance error\n(B - B_0) / max|W, E|")
        ax2.axhline(0.0, color="0.6", lw=0.6)
    elif after.sum() >= 2 and ref > 0:
        ax2.plot(tm[after], (balance[after] - ref) / ref, "-", color="k", lw=1.2, marker=mk, ms=3)
        ax2.set_ylabel("balance drift\n(B - B_ref) / B_ref")
        ax2.axhline(0.0, color="0.6", lw=0.6)
    else:
        why = ("the run ends before the pulse does" if after.sum() < 2
               else "nothing holds energy once the excitation has stopped")
        ax2.text(0.5, 0.5, f"no drift to draw: {why}", ha="center", va="center", transform=ax2.transAxes,
                 fontsize=9, color="0.3")
        ax2.set_yticks([])
    if pulse_end is not None and 0 < pulse_end <= (t[-1] if len(t) else 0):
        for a in (ax, ax2):
            a.axvline(pulse_end * 1e3, color="0.5", lw=0.8, ls="--")
        ax2.text(pulse_end * 1e3, 0.04, " last pulse ends", transform=ax2.get_xaxis_transform(), va="bottom",
                 fontsize=8, color="0.4")
    ax2.grid(alpha=0.3)
    ax2.set_xlabel("t (ms)")
    ax.set_title(title or "energy")
    return _save(fig, path_png, record)


def render_probes(path_png, t, probes: Mapping[str, np.ndarray], *, accel: Mapping[str, np.ndarray] | None = None,
                  t_accel=None, where: Mapping[str, str] | None = None, title: str | None = None,
                  record: bool = True) -> str:
    """``probes.png``: u1, u2, theta3 (one panel each) of every probe against time.

    Args:
      t: (n,) s; probes: {name: (n, 3)} (u1, u2, theta3), as in ``probes.csv``.
      accel: {name: (m, 2)} (a1, a2, m/s^2) of the probes where an acceleration is
        recorded (at ``t_accel``, default ``t``): one more panel.
      where: {name: text} added to each probe's legend entry (e.g. its position).
      record: add the file to the run directory's manifest (else the caller does).
    """
    if not probes:
        raise ValueError("no probes to draw")
    t = np.asarray(t, float)
    accel = {k: v for k, v in (accel or {}).items() if v is not None}
    n_panels = len(DOFS) + (1 if accel else 0)
    matplotlib, fig, axes = _figure(n_panels, height=PROBES_PANEL_H)
    colors = matplotlib.colormaps["tab10"].colors
    names = list(probes)
    for j, dof in enumerate(DOFS):
        ax = axes[j]
        for k, name in enumerate(names):
            lab = name + (f" {where[name]}" if where and name in where else "")
            ax.plot(t * 1e3, np.asarray(probes[name], float)[:, j], "-", color=colors[k % 10], lw=1.2,
                    label=lab, marker=_marker(t), ms=3)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_ylabel(f"{dof} ({_UNITS[dof]})")
        ax.grid(alpha=0.3)
        if j == 0:
            _legend(ax)
    if accel:
        ax = axes[-1]
        ta = np.asarray(t if t_accel is None else t_accel, float)
        for k, name in enumerate(names):
            if name in accel:
                a = np.asarray(accel[name], float)
                ax.plot(ta * 1e3, a[:, 0], "-", color=colors[k % 10], lw=1.2, label=f"{name} a1")
                ax.plot(ta * 1e3, a[:, 1], "--", color=colors[k % 10], lw=1.2, label=f"{name} a2")
        ax.set_ylabel("acceleration (m/s^2)")
        ax.grid(alpha=0.3)
        _legend(ax)
    axes[-1].set_xlabel("t (ms)")
    axes[0].set_title(title or "probes")
    return _save(fig, path_png, record)


def run_series_jobs(run_dir, energy, probe_t, probes, *, pulse_end=None, probe_points=(),
                    name: str | None = None) -> list[tuple[str, tuple, dict]]:
    """What :func:`render_run_series` draws, as (function name in this module, args,
    kwargs): ``energy.png`` and, when the run has probes, ``probes.png``."""
    run_dir = Path(run_dir)
    jobs = [("render_energy", (run_dir / rundir.ENERGY_PLOT, energy),
             {"pulse_end": pulse_end, "title": f"{name}: energy" if name else None})]
    if probes:
        def xy(v):                      # 1.1e-16 -> 0
            return f"{round(float(v), 9) + 0.0:.4g}"
        where = {p["name"]: f"(body {p['body']} at {xy(p['xy'][0])}, {xy(p['xy'][1])} m)" for p in probe_points
                 if "name" in p}
        jobs.append(("render_probes", (run_dir / rundir.PROBES_PLOT, probe_t, probes),
                     {"where": where, "title": f"{name}: probes" if name else None}))
    return jobs


def render_run_series(run_dir, energy, probe_t, probes, *, pulse_end=None, probe_points=(),
                      name: str | None = None) -> list[str]:
    """``energy.png`` and, when the run has probes, ``probes.png`` in ``run_dir``."""
    return [globals()[f](*a, **k) for f, a, k in run_series_jobs(run_dir, energy, probe_t, probes,
                                                                 pulse_end=pulse_end, probe_points=probe_points,
                                                                 name=name)]
