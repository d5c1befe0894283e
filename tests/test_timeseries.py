"""Time-series pictures of every run (issue 13, item 3): energy.png and probes.png,
drawn offscreen like the wave images."""
from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest

from tibrick import rundir
from tibrick.plot import series
from tibrick.scene import from_dict
from tibrick.sim import run as simulate
from tibrick.vocab import DOFS


def _ink(png) -> float:
    """The fraction of pixels that are not white."""
    img = iio.imread(png)[..., :3]
    return float((img < 250).any(-1).mean())


def _energy(n=200):
    t = np.linspace(0, 1e-3, n)
    ku = 1.0 - np.exp(-t / 1e-4)
    return {"t": t, "kinetic_u": ku, "kinetic_theta": 0.1 * ku, "potential": 0.9 * ku,
            "dissipated": 0.0 * t, "total": 2.0 * ku}


def test_energy_png_draws_each_energy_and_the_drift(tmp_path):
    e = _energy()
    p = series.render_energy(tmp_path / "energy.png", e, pulse_end=3e-4, title="x")
    assert _ink(p) > 0.05
    assert rundir.read_manifest(tmp_path) == ["energy.png"]
    # a run that ends before its pulse: no drift curve, a note instead; less ink
    q = series.render_energy(tmp_path / "e2.png", e, pulse_end=2e-3)
    assert _ink(q) < _ink(p)


def test_probes_png_has_a_panel_per_dof_and_one_for_acceleration(tmp_path):
    t = np.linspace(0, 1e-3, 300)
    u = np.column_stack([np.sin(2e4 * t), 1e-3 * np.cos(2e4 * t), 1e-2 * np.sin(1e4 * t)])
    a = series.render_probes(tmp_path / "a.png", t, {"A": u, "B": -u})
    b = series.render_probes(tmp_path / "b.png", t, {"A": u, "B": -u}, accel={"A": u[:, :2] * 4e8})
    ha, hb = iio.imread(a).shape[0], iio.imread(b).shape[0]
    assert hb > ha * 1.2                                        # the acceleration panel
    with pytest.raises(ValueError):
        series.render_probes(tmp_path / "c.png", t, {})


def _drawings():
    """(name, draw(path)) of energy.png and probes.png in the cases their code branches on."""
    t = np.linspace(0, 1e-3, 300)
    u = np.column_stack([np.sin(2e4 * t), 1e-3 * np.cos(2e4 * t), 1e-2 * np.sin(1e4 * t)])
    big = np.column_stack([1e5 + t, -3e-12 * t, 7.0 + 0 * t])            # an offset text, tiny values, a flat line
    e, few = _energy(), _energy(12)
    w = dict(e, work_base=2.0 * e["kinetic_u"] + 1e-3)
    return [
        ("energy drift", lambda p: series.render_energy(p, e, pulse_end=3e-4, title="x", record=False)),
        ("energy no drift", lambda p: series.render_energy(p, e, pulse_end=2e-3, record=False)),
        ("energy work", lambda p: series.render_energy(p, w, record=False)),
        ("energy few", lambda p: series.render_energy(p, few, pulse_end=1e-4, record=False)),
        ("probes", lambda p: series.render_probes(p, t, {"A": u, "B": -u}, where={"A": "(here)"}, record=False)),
        ("probes accel", lambda p: series.render_probes(p, t, {"A": u}, accel={"A": u[:, :2] * 4e8}, record=False)),
        ("probes offset", lambda p: series.render_probes(p, t[:9], {"A": big[:9]}, record=False)),
    ]


@pytest.mark.parametrize("case", range(len(_drawings())), ids=[n for n, _ in _drawings()])
def test_a_prepared_figure_draws_the_same_bytes(tmp_path, case, monkeypatch):
    """The drawing workers make the time series' figures before their data
    (``series.prepare_run_series``): a drawing that takes one writes the bytes of one
    drawn on a new figure, and takes it (the next one gets a new figure again)."""
    monkeypatch.setattr(series, "_READY", {})
    _, draw = _drawings()[case]
    fresh = (tmp_path / "fresh.png").read_bytes() if draw(tmp_path / "fresh.png") else None
    series.prepare_run_series()
    assert sum(map(len, series._READY.values())) == 2                   # energy.png's, probes.png's
    series.prepare(len(DOFS) + 1, height=series.PROBES_PANEL_H)           # (the acceleration panel's)
    ready = sum(map(len, series._READY.values()))
    prepared = (tmp_path / "prepared.png").read_bytes() if draw(tmp_path / "prepared.png") else None
    assert sum(map(len, series._READY.values())) == ready - 1           # it took one
    assert prepared == fresh


@pytest.mark.parametrize("case", range(len(_drawings())), ids=[n for n, _ in _drawings()])
def test_ticks_made_once_draw_the_same_bytes(tmp_path, case, monkeypatch):
    """``series._ticks_once`` (each axis's ticks made once per layout and per draw) changes
    no pixel: the bytes of each case with it and with matplotlib's own repeated calls; and
    it leaves the axes as they were."""
    import contextlib

    _, draw = _drawings()[case]
    calls = []
    real = series._ticks_once

    def counted(fig):
        calls.append(fig)
        return real(fig)

    monkeypatch.setattr(series, "_ticks_once", counted)
    once = (tmp_path / "once.png").read_bytes() if draw(tmp_path / "once.png") else None
    assert len(calls) == 2                                      # the layout, then the draw
    fig = calls[0]
    assert all("_update_ticks" not in a.__dict__ for ax in fig.axes for a in (ax.xaxis, ax.yaxis))
    monkeypatch.setattr(series, "_ticks_once", lambda fig: contextlib.nullcontext())
    every = (tmp_path / "every.png").read_bytes() if draw(tmp_path / "every.png") else None
    assert once == every


def test_ticks_once_keeps_each_axis_first_ticks_within_the_block_only(monkeypatch):
    """Inside ``_ticks_once`` an axis's ``_update_ticks`` runs once and returns its first
    ticks to every later call; after the block matplotlib's own method is back."""
    import matplotlib.axis

    made = []
    real = matplotlib.axis.Axis._update_ticks
    monkeypatch.setattr(matplotlib.axis.Axis, "_update_ticks", lambda self: made.append(self) or real(self))
    _, fig, axes = series._new_figure(2, 4.0, 1.0, 50)
    ax = axes[0]
    with series._ticks_once(fig):
        first = ax.xaxis._update_ticks()
        assert ax.xaxis._update_ticks() is first and made.count(ax.xaxis) == 1
    assert "_update_ticks" not in ax.xaxis.__dict__
    ax.xaxis._update_ticks()
    assert made.count(ax.xaxis) == 2


def test_every_run_writes_them(tmp_path):
    d = {"wall": {"nx": 6, "ny": 6},
         "excitation": [{"kind": "pulse", "at": "center", "dof": "u2", "amplitude": 1e-4, "omega": 1e5}],
         "time": {"t_end": 3e-4}, "output": {"snapshots": [], "every": 1,
                                             "probe": [{"name": "P", "at": [0.06, 0.03]}]}}
    res = simulate.run(from_dict(d), tmp_path / "r")
    for name in ("energy.png", "probes.png"):
        assert (tmp_path / "r" / name).is_file() and name in rundir.read_manifest(tmp_path / "r")
        assert _ink(tmp_path / "r" / name) > 0.03
    # no probes: no probes.png; render=False: neither
    d["output"].pop("probe")
    simulate.run(from_dict(d), tmp_path / "s")
    assert (tmp_path / "s" / "energy.png").is_file() and not (tmp_path / "s" / "probes.png").exists()
    simulate.run(from_dict(d), tmp_path / "n", render=False)
    assert not (tmp_path / "n" / "energy.png").exists()
    assert res.summary["images"] == []                          # the field maps' list, unchanged
