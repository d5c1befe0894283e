"""tibrick.plot.worker: ``tibrick run`` draws energy.png, probes.png and the snapshots'
field maps in drawing processes that imported matplotlib while the run went on; the files
are those of an in-process run, a failed write is the same OSError, and a dead worker means
drawing in-process."""
import errno
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tibrick import rundir
from tibrick.plot import worker
from tibrick.plot.series import render_run_series

ROOT = Path(__file__).resolve().parent.parent


def _series():
    t = np.linspace(0.0, 1e-3, 11)
    energy = {"t": t, "kinetic_u": np.sin(t * 3e3) ** 2, "kinetic_theta": 0.1 * t, "potential": np.cos(t * 3e3) ** 2,
              "dissipated": 0 * t, "total": 1.0 + 0 * t}
    probes = {"A": np.column_stack([t, 2 * t, 3 * t])}
    pts = [{"name": "A", "body": 3, "xy": [0.0, 0.1]}]
    return energy, t, probes, pts


def test_worker_draws_the_same_files_as_this_process(tmp_path, monkeypatch):
    monkeypatch.setenv(worker.ENV, "1")
    energy, t, probes, pts = _series()
    here, there = tmp_path / "here", tmp_path / "there"
    a = render_run_series(here, energy, t, probes, pulse_end=4e-4, probe_points=pts, name="x")
    w = worker.start()
    assert w is not None
    with w:
        b = w.render_run_series(there, energy, t, probes, pulse_end=4e-4, probe_points=pts, name="x")
    assert [Path(p).name for p in a] == [Path(p).name for p in b] == [rundir.ENERGY_PLOT, rundir.PROBES_PLOT]
    for name in (rundir.ENERGY_PLOT, rundir.PROBES_PLOT):
        assert (here / name).read_bytes() == (there / name).read_bytes()
    assert rundir.read_manifest(there) == rundir.read_manifest(here) == sorted([rundir.ENERGY_PLOT, rundir.PROBES_PLOT])
    assert w.proc is None and not w.procs           # closed: the workers have exited


@pytest.mark.parametrize("told", [None, False, True])
def test_workers_told_later_about_maps_draw_the_same_files(tmp_path, monkeypatch, told):
    """start(maps=None), as tibrick run starts them before it reads its scene: told by
    PlotWorker.maps (or, never told, at their first job) they draw what this process
    draws, time series and field maps."""
    monkeypatch.setenv(worker.ENV, "1")
    energy, t, probes, pts = _series()
    here, there = tmp_path / "here", tmp_path / "there"
    a = render_run_series(here, energy, t, probes, pulse_end=4e-4, probe_points=pts, name="x")
    w = worker.start(maps=None)
    assert w is not None
    with w:
        if told is not None:
            w.maps(told)
            w.maps(not told)                       # (one message: the first answer stands)
        b = w.render_run_series(there, energy, t, probes, pulse_end=4e-4, probe_points=pts, name="x")
    assert [Path(p).name for p in a] == [Path(p).name for p in b]
    for name in (rundir.ENERGY_PLOT, rundir.PROBES_PLOT):
        assert (here / name).read_bytes() == (there / name).read_bytes()


@pytest.mark.parametrize("flag", [False, True])
def test_the_maps_message_decides_the_warm_up(flag):
    """serve(maps=None): the first message on stdin, ("maps", flag), read once matplotlib
    is imported, decides whether scipy.spatial is imported; a closed pipe means yes."""
    code = ("import io, pickle, struct, sys; from tibrick.plot import worker; "
            "msg = pickle.dumps(('maps', %r)); "
            "worker.serve(io.BytesIO(struct.pack('<Q', len(msg)) + msg), io.BytesIO(), maps=None); "
            "print('scipy.spatial' in sys.modules, 'matplotlib' in sys.modules)" % flag)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.split() == [str(flag), "True"]
    code = ("import io, sys; from tibrick.plot import worker; worker.serve(io.BytesIO(), io.BytesIO(), maps=None); "
            "print('scipy.spatial' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.split() == ["True"]


def test_a_failed_write_in_the_worker_is_the_same_oserror(tmp_path, monkeypatch):
    monkeypatch.setenv(worker.ENV, "1")
    energy, t, probes, pts = _series()
    (tmp_path / "f").write_text("a file where the run directory would be")
    with worker.start() as w:
        with pytest.raises(OSError) as got:
            w.render_run_series(tmp_path / "f" / "run", energy, t, probes)
    with pytest.raises(OSError) as want:
        render_run_series(tmp_path / "f" / "run", energy, t, probes)
    assert got.value.errno == want.value.errno == errno.ENOTDIR


def test_a_dead_worker_means_drawing_here(tmp_path, monkeypatch):
    monkeypatch.setenv(worker.ENV, "1")
    energy, t, probes, pts = _series()
    w = worker.start()
    w.procs[0].kill()                               # energy.png's worker
    w.procs[0].wait()
    paths = w.render_run_series(tmp_path, energy, t, probes)
    assert [Path(p).name for p in paths] == [rundir.ENERGY_PLOT, rundir.PROBES_PLOT]
    assert all(Path(p).is_file() for p in paths)
    assert rundir.read_manifest(tmp_path) == sorted([rundir.ENERGY_PLOT, rundir.PROBES_PLOT])
    w.close()


@pytest.mark.skipif(not worker.FORKS, reason="no os.fork here: each worker is a fresh interpreter")
def test_the_second_worker_is_forked_from_the_first(tmp_path, monkeypatch):
    """One interpreter imports matplotlib; the second worker is its fork (a process of its
    own, on pipes of its own), it draws as the first does, and it exits when the run closes
    its pipe; killed, its drawing is done here."""

    monkeypatch.setenv(worker.ENV, "1")
    energy, t, probes, pts = _series()
    w = worker.start()
    first, forked = w.procs
    assert isinstance(forked, worker.Forked) and not isinstance(first, worker.Forked)
    paths = w.render_run_series(tmp_path / "a", energy, t, probes, probe_points=pts)
    assert all(Path(p).is_file() for p in paths)
    assert forked.pid not in (None, first.pid, os.getpid()) and forked.poll() is None
    forked.kill()
    forked.wait(timeout=10)
    assert forked.poll() is not None
    paths = w.render_run_series(tmp_path / "b", energy, t, probes, probe_points=pts)   # probes.png drawn here
    assert [Path(p).name for p in paths] == [rundir.ENERGY_PLOT, rundir.PROBES_PLOT]
    assert (tmp_path / "a" / rundir.PROBES_PLOT).read_bytes() == (tmp_path / "b" / rundir.PROBES_PLOT).read_bytes()
    w.close()
    w2 = worker.start()
    assert w2.procs[1]._hello()
    pid = w2.procs[1].pid
    w2.close()                                      # its pipe closed: it has gone
    with pytest.raises(ProcessLookupError):
        for _ in range(100):                        # (reaped by its parent, which ignores SIGCHLD)
            os.kill(pid, 0)
            time.sleep(0.05)


def test_closed_without_waiting_the_workers_go_by_themselves(tmp_path, monkeypatch):
    """``close(wait=False)`` (``tibrick run`` at its end) returns at once; the processes
    have their drawings done and leave on their own when they see their pipes close."""
    monkeypatch.setenv(worker.ENV, "1")
    energy, t, probes, pts = _series()
    w = worker.start()
    procs = list(w.procs)
    paths = w.render_run_series(tmp_path, energy, t, probes, probe_points=pts)
    assert all(Path(p).is_file() for p in paths)
    forked = [p.pid for p in procs if isinstance(p, worker.Forked)]
    w.close(wait=False)
    assert w.procs == []
    for p in procs:
        if not isinstance(p, worker.Forked):
            assert p.wait(timeout=10) == 0          # our children
    for pid in forked:                              # the first one's children (reaped there)
        with pytest.raises(ProcessLookupError):
            for _ in range(100):
                os.kill(pid, 0)
                time.sleep(0.05)


def test_off_by_the_environment(monkeypatch):
    monkeypatch.setenv(worker.ENV, "0")
    assert worker.start() is None


def test_tibrick_run_with_the_worker_writes_the_pictures(tmp_path):
    out = tmp_path / "run"
    env = {"TIBRICK_PLOT_WORKER": "1", "PATH": "/usr/bin:/bin", "HOME": str(Path.home())}
    r = subprocess.run([sys.executable, "-m", "tibrick", "run", str(ROOT / "scenes" / "thesis_ch4_wall.toml"), "--set", "wall.nx=41", "--set", "wall.ny=51",
                        "--set", "time.t_end=2e-5", "--set", "output.snapshots=[]", "--out", str(out), "--quiet"],
                       capture_output=True, text=True, env={**env, "PYTHONPATH": str(ROOT)}, timeout=600)
    assert r.returncode == 0, r.stderr
    for name in (rundir.ENERGY_PLOT, rundir.PROBES_PLOT):
        assert (out / name).stat().st_size > 1000
        assert name in rundir.read_manifest(out)


def _snapshots(run, times=(0.0005, 0.001, 0.0015)):
    """A run directory with snapshots of a 30 x 24 brick wall (a ring of u2)."""
    from tibrick.geometry.builder import build_wall

    x = build_wall(nx=30, ny=24, pattern="running_bond").x
    (run / "snapshots").mkdir(parents=True)
    for t in times:
        r = np.hypot(x[:, 0] - x[:, 0].mean(), x[:, 1] - x[:, 1].mean())
        u = np.zeros((len(x), 3))
        u[:, 1] = np.exp(-((r - 4000.0 * t * 0.05) / 0.05) ** 2)
        np.savez(run / "snapshots" / f"t_{t:g}.npz", x=x, u=u, v=np.zeros_like(u))
    return run


@pytest.mark.parametrize("kill, maps", [(None, True), (0, True), (1, True), (None, False)])
def test_snapshot_maps_in_the_workers_are_those_drawn_here(tmp_path, monkeypatch, kill, maps):
    """Half of the snapshots to each worker (and, with one killed, its half drawn here):
    the same files, bytes, order and details as :func:`render_snapshot` in this process;
    also from workers started for a run without maps (scipy.spatial imported at need)."""
    from tibrick.plot import render_snapshot
    from tibrick.theory.continuum import LatticeModel

    monkeypatch.setenv(worker.ENV, "1")
    lm = LatticeModel.bricks()
    here, there = _snapshots(tmp_path / "here"), _snapshots(tmp_path / "there")
    fields = ["umag", "u2", "hydrostatic"]
    want_d, got_d = [], []
    want = render_snapshot(here, fields, lm, source_xy="center", details=want_d, width_px=400)
    with worker.start(maps=maps) as w:
        if kill is not None:
            w.procs[kill].kill()
            w.procs[kill].wait()
        got = w.render_snapshots(there, fields, lm, source_xy="center", details=got_d, width_px=400)
    assert [Path(p).name for p in got] == [Path(p).name for p in want]
    assert len(got) == 9
    for p in want:
        assert (here / Path(p).name).read_bytes() == (there / Path(p).name).read_bytes()

    def strip(d):
        return [{k: v for k, v in e.items() if k != "path"} for e in d]

    assert strip(got_d) == strip(want_d)
    assert [Path(e["path"]).name for e in got_d] == [Path(p).name for p in got]


def test_a_failed_map_write_in_the_worker_is_the_same_oserror(tmp_path, monkeypatch):
    from tibrick.theory.continuum import LatticeModel

    monkeypatch.setenv(worker.ENV, "1")
    run = _snapshots(tmp_path / "run")
    (tmp_path / "f").write_text("a file where the pictures would go")
    with worker.start() as w:
        with pytest.raises(OSError) as got:
            w.render_snapshots(run, ["umag"], LatticeModel.bricks(), out_dir=tmp_path / "f" / "x", width_px=300)
    assert got.value.errno == errno.ENOTDIR


@pytest.mark.parametrize("maps", [False, True])
def test_the_warm_up_imports_scipy_spatial_only_for_maps(maps):
    """A run without snapshots starts its workers without scipy.spatial (and scipy.sparse):
    0.45 s less for them to import beside a short run, which waits for them at its end."""
    code = ("import sys; from tibrick.plot import worker; worker._warm_up(%r); "
            "print('scipy.spatial' in sys.modules, 'scipy.sparse' in sys.modules)" % maps)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.split() == [str(maps), str(maps)]


@pytest.mark.parametrize("pause", [False, True])
def test_the_worker_collects_no_garbage_in_its_warm_up(pause):
    """serve(pause_gc=True), the worker process's: no collection during the warm-up, then
    its objects frozen and the collector on again; without it, the collector as it was."""
    code = ("import gc, io, sys; from tibrick.plot import worker; n = []; "
            "gc.callbacks.append(lambda phase, info: n.append(1) if phase == 'start' else None); "
            "worker.serve(io.BytesIO(), io.BytesIO(), maps=False, pause_gc=%r); "
            "print(len(n) > 0, gc.isenabled(), gc.get_freeze_count() > 0)" % pause)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.split() == ([str(not pause), "True", str(pause)])


def test_split_keeps_the_order():
    assert worker._split([1, 2, 3, 4, 5], 2) == [[1, 2, 3], [4, 5]]
    assert worker._split([1], 2) == [[1]]
    assert worker._split([], 2) == [[]]
    assert sum(worker._split(list(range(7)), 3), []) == list(range(7))
