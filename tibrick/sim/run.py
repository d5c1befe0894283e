"""The run loop: a scene in, a run directory (and numpy arrays) out.

>>> from tibrick.sim import run as simulate
>>> res = simulate.run("scenes/thesis_ch4_small.toml", out_dir="runs/small", quiet=True)
>>> res.summary["body_steps_per_s"], res.energy["total"][-1], res.probes["A"].shape

``run`` turns the scene into a system (:func:`tibrick.sim.system.from_scene`: model,
force terms, excitations), finds dt_crit by Lanczos (:mod:`tibrick.operators.assemble`),
advances the integrator (:mod:`tibrick.sim.integrator`) in chunks between output
events (Python never enters the step loop itself), and writes every file of the
contract: ``summary.json``, ``scene.toml``, ``probes.csv``, ``energy.csv``,
``snapshots/t_<seconds>.npz``, ``strips.npz`` (for ``tibrick verify``), ``field.npz``
(a doubly periodic run with an ``[analysis]`` section), all through :mod:`tibrick.rundir`
(where their formats are documented), the PNGs of the requested fields with the
analytic p- and s-fronts overlaid, and an animation on request.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
import errno
import json
import math
from pathlib import Path
import signal
import threading
import time
from typing import NamedTuple

import numpy as np

from .. import plausible, rundir, runtime
from ..errors import InputError, Interrupted, NumericalError
from ..geometry.model import Model, column_range
from ..scene import Scene, SceneInfo, load as load_scene
from ..theory.continuum import LatticeModel
from ..vocab import ENERGY_COLUMNS, ENERGY_EXTRA, STRAIN_FIELDS
from . import watchdog
from .integrator import Integrator
from .sampling import DeviceSampler, Rows
from .system import from_scene

MECHANISMS = ("rotational", "dashpot", "chat", "absorbing")     # summary.json's "dissipated" always names these


@dataclass
class RunResult:
    """What a run returns to a script (arrays in SI units).

    energy: {column: (n_e,)} with the columns of energy.csv.
    probes: {name: (n_p, 3)} (u1, u2, theta3) at ``probe_t``.
    probe_accel: {name: (n_p, 3)} (a1, a2, alpha3) at ``probe_t``: the integrator's
      a_n = M^-1 f(u_n, w_n) of the probe's body (:meth:`Integrator.accelerations`).
    snapshots: {t: {"x": (N, 2), "u": (N, 3), "v": (N, 3)}}.
    strips: {name: {"x": (n_x,), "u": (n_t, n_x, 3)}} with ``strip_t``.
    """

    summary: dict
    model: Model
    lattice: LatticeModel
    energy: dict = field(default_factory=dict)
    probe_t: np.ndarray | None = None
    probes: dict = field(default_factory=dict)
    probe_accel: dict = field(default_factory=dict)
    snapshots: dict = field(default_factory=dict)
    strip_t: np.ndarray | None = None
    strips: dict = field(default_factory=dict)
    out_dir: Path | None = None
    images: list = field(default_factory=list)
    field: dict | None = None


# ---------------------------------------------------------------------------- strips
class StripRows(NamedTuple):
    """A strip's sample points and the wall's body rows (:func:`strip_rows`)."""

    dx: float                   # the spacing along a body row (m)
    x0: float                   # the source's x (m)
    offs: np.ndarray            # (width,) the rows (horizontal) or columns (vertical) averaged
    along: np.ndarray           # (n,) the sample points' indices along the strip
    pos: np.ndarray             # (n,) their positions along it (m)
    order: np.ndarray           # (N,) the bodies by row, then by x
    rix: dict                   # body row -> (start, end) in ``order``


def strip_rows(model: Model, lattice: LatticeModel, source: int, direction: str, width: int) -> StripRows:
    """The geometry :func:`strip_weights` weighs: bodies lie in horizontal rows (courses,
    or sphere rows) at spacing ``dy`` and at spacing ``dx`` along a row."""
    if lattice.cell.shape.kind == "sphere":
        a = lattice.cell.shape.radius
        dx, dy = 2 * a, math.sqrt(3.0) * a
    else:
        a1, a2 = lattice.lengths
        dx, dy = 2 * a1, 2 * a2
    x = model.x
    x0, y0 = x[source]
    row = np.rint((x[:, 1] - y0) / dy).astype(np.int64)
    offs = np.arange(width) - (width - 1) // 2
    lo, hi = column_range(x)
    if direction == "horizontal":
        n_lo, n_hi = int(math.ceil((lo[0] - x0) / dx)), int(math.floor((hi[0] - x0) / dx))
        along = np.arange(n_lo, n_hi + 1)
        pos = along * dx
    else:
        n_lo, n_hi = int(math.ceil((lo[1] - y0) / dy)), int(math.floor((hi[1] - y0) / dy))
        along = np.arange(n_lo, n_hi + 1)
        pos = along * dy
    order = _by_row_then_x(row, x[:, 0])
    r = row[order]                              # sorted: its runs are the rows
    starts = np.flatnonzero(np.r_[True, r[1:] != r[:-1]]) if len(r) else np.zeros(0, np.int64)
    rows_u = r[starts]
    ends = np.append(starts[1:], len(order))
    rix = {int(r): (s, e) for r, s, e in zip(rows_u, starts, ends)}
    return StripRows(dx, x0, offs, along, pos, order, rix)


def _by_row_then_x(row: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``np.lexsort((x, row))``: the bodies by row, then by x, ties in body order.  A
    builder's wall lists its bodies course by course, each from left to right: then
    that order is the identity, found by one pass (the lexsort of the ch. 4 wall's
    146,570 bodies took 5 ms of each strip's set-up)."""
    if len(row) < 2:
        return np.arange(len(row))
    same = row[1:] == row[:-1]
    if np.all((row[1:] > row[:-1]) | (same & (x[1:] >= x[:-1]))):
        return np.arange(len(row))
    return np.lexsort((x, row))


def strip_weights(model: Model, lattice: LatticeModel, source: int, direction: str,
                  width: int) -> tuple[np.ndarray, Rows]:
    """Sample positions along a strip through ``source`` and the (n_x, N) averaging matrix
    (:class:`~tibrick.sim.sampling.Rows`: CSR arrays; ``.to_scipy()`` for scipy.sparse).

    A sample point takes the bodies of its row (:func:`strip_rows`) with hat weights
    ``max(0, 1 - |x_b - x_s| / dx)`` (one body when aligned, two halves across a
    running-bond offset); ``width`` rows (horizontal strip) or columns (vertical strip)
    centred on the source are averaged.
    """
    dx, x0, offs, along, pos, order, rix = strip_rows(model, lattice, source, direction, width)
    x = model.x
    # the queries: along position k and offset m -> a body row r and a point xs on it
    kk, mm = np.meshgrid(np.arange(len(along)), np.arange(len(offs)), indexing="ij")
    kk, mm = kk.reshape(-1), mm.reshape(-1)
    if direction == "horizontal":
        q_x, q_r = x0 + along[kk] * dx, offs[mm]
    else:
        q_x, q_r = x0 + offs[mm] * dx, along[kk]
    nq, no = len(kk), len(offs)
    ok, (e_q, e_b, e_w) = _hat_entries(x[:, 0], dx, order, rix, q_x, q_r)
    keep = np.flatnonzero(ok.reshape(len(along), no).all(axis=1))
    out_row = np.full(len(along), -1, np.int64)
    out_row[keep] = np.arange(len(keep))
    sel = np.flatnonzero(out_row[e_q // no] >= 0)
    sel = sel[np.argsort(e_q[sel], kind="stable")]          # by position, offset, then along the row
    mat = Rows.from_coo(e_w[sel] / no, out_row[e_q[sel] // no], e_b[sel], (len(keep), model.n_bodies))
    return pos[keep].astype(float), mat


def _hat_entries(xb: np.ndarray, dx: float, order: np.ndarray, rix: dict, q_x: np.ndarray,
                 q_r: np.ndarray) -> tuple[np.ndarray, tuple]:
    """The hat weights of :func:`strip_weights`' queries (point ``q_x`` on body row
    ``q_r``): ``ok`` (nq,) whether a query's weights sum to more than 0.25 (else it is off
    the end of its row), and its entries (query, body, weight / sum), by query, then along
    the row.

    Each weight ``max(0, 1 - |x_b - x_q| / dx)`` is nonzero only for the bodies of the row
    within dx of the point: those are found by a binary search of the bodies sorted by
    row and x (``order``), a window of 1.5 dx each side, where a query once weighed its
    whole row (the ch. 4 wall's two strips: 38 ms of a warm run's set-up, in a Python
    loop over its 433 rows).  The same bits: each weight is the same expression; a sum of
    at most two nonzero weights among zeros is their one rounded sum, as NumPy's sum of
    the whole row gives it; a query with more (bodies closer than dx: half bricks) takes
    the sum of its whole row, as before."""
    q_x = np.asarray(q_x, np.float64)
    nq = len(q_x)
    rows = np.array(sorted(rix), np.int64)
    if nq == 0 or len(rows) == 0:
        return np.zeros(nq, bool), (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    start = np.array([rix[int(r)][0] for r in rows], np.int64)
    end = np.array([rix[int(r)][1] for r in rows], np.int64)
    q_r = np.asarray(q_r, np.int64)
    at = np.minimum(np.searchsorted(rows, q_r), len(rows) - 1)
    has = rows[at] == q_r
    xs = xb[order]                              # (every row holds a body: not empty)
    # one ascending key over the rows side by side: row rank * span + x
    lo_x = float(xs.min())
    span = float(xs.max()) - lo_x + 4.0 * dx + 1.0
    rank = np.repeat(np.arange(len(rows), dtype=np.float64), end - start)
    key = rank * span + (xs - lo_x)
    qkey = at * span + (q_x - lo_x)
    a = np.clip(np.searchsorted(key, qkey - 1.5 * dx, "left"), start[at], end[at])
    b = np.clip(np.searchsorted(key, qkey + 1.5 * dx, "right"), start[at], end[at])
    b = np.where(has, b, a)
    cand = a[:, None] + np.arange(max(int((b - a).max()), 1))[None, :]
    inside = cand < b[:, None]
    cand = np.where(inside, cand, 0)            # (outside the window: any body, weighed 0)
    wgt = np.where(inside, np.clip(1.0 - np.abs(xs[cand] - q_x[:, None]) / dx, 0.0, None), 0.0)
    nz = wgt > 0
    count = nz.sum(axis=1)
    tot = wgt.sum(axis=1)                       # (<= 2 nonzero weights: their sum, exactly)
    for q in np.flatnonzero(count > 2):         # the whole row's sum, as before
        s, e = start[at[q]], end[at[q]]
        tot[q] = np.clip(1.0 - np.abs(xs[s:e] - q_x[q]) / dx, 0.0, None).sum()
    ok = has & (tot > 0.25)
    nz &= ok[:, None]
    j, c = np.nonzero(nz)                       # by query, then along the row
    return ok, (j.astype(np.int64), order[cand[j, c]].astype(np.int64), (wgt[j, c] / tot[j]).astype(np.float64))


# ---------------------------------------------------------------------------- the run
class _Stop:
    """SIGINT / SIGTERM as a request to stop at the next chunk boundary (``enabled`` and
    in the main thread only): the handler only records the signal; a second Ctrl-C
    raises KeyboardInterrupt at once (the files already written stay valid)."""

    def __init__(self, enabled: bool):
        self.enabled = bool(enabled) and threading.current_thread() is threading.main_thread()
        self.signum: int | None = None
        self._old: dict = {}

    def _on(self, signum, frame):
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signum = signum

    def __enter__(self):
        if self.enabled:
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._on)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}
        return False


@dataclass
class _Ctx:
    """What :func:`run` hands to :func:`_run`, and what it learns back."""

    force: bool = False
    resume: tuple | None = None          # (arrays, meta) of the checkpoint
    stop: _Stop | None = None
    keep: bool = False                   # the step loop began: the files stay, whatever happens
    plots: object = None                 # run()'s plots: what draws the time series


def run(scene, out_dir=None, *, overrides=(), arch: str | None = None, precision: str | None = None,
        overwrite: bool = True, quiet: bool = True, write: bool = True, render: bool = True,
        force: bool = False, handle_signals: bool = False, plots=None, _resume=None) -> RunResult:
    """Run a scene (a :class:`~tibrick.scene.Scene` or a TOML path) and return arrays.

    Args:
      out_dir: run directory (default: the scene's ``output.dir``); nothing is
        written with ``write=False``.
      overrides: ``--set`` strings, when ``scene`` is a path.
      arch, precision: override the scene / runtime settings.
      render: draw the PNGs (and the animation) of ``output.fields``.
      force: allow ``time.dt`` above dt_crit (a warning; the watchdog stops the run
        when it blows up).
      handle_signals: SIGINT / SIGTERM stop the run at the next chunk boundary with a
        checkpoint and ``summary.json`` ``"status": "interrupted"`` (raises
        :class:`~tibrick.errors.Interrupted`); ``tibrick run`` sets it.
      plots: what draws ``energy.png``, ``probes.png`` and the snapshots' field maps (an
        object with ``render_run_series`` and ``render_snapshots``, e.g.
        :class:`tibrick.plot.worker.PlotWorker`: ``tibrick run``'s drawing processes);
        default: this process.

    Checkpoints (``output.checkpoint_every``) and :func:`resume`: docs/interface.md.
    """
    t_wall0 = time.perf_counter()
    if not isinstance(scene, Scene):
        scene = load_scene(scene, list(overrides))
    plausible.warn(plausible.scene_problems(scene))      # one line each on stderr; the run goes on
    if render and write and scene.output.animation == "mp4" and scene.output.snapshots:
        from ..plot.animation import mp4_problem

        why = mp4_problem()                 # before the run, not after it: an MP4 or exit 2, never a GIF
        if why:
            raise InputError(f'{scene.path}: output.animation = "mp4": {why}; use "gif" or install imageio-ffmpeg')
    prec = precision or scene.precision
    settings = runtime.ensure(arch, prec, fast_math=scene.scene.fast_math)
    out = Path(out_dir if out_dir is not None else scene.output.dir)
    existed = out.exists()
    if write and _resume is None:
        rundir.prepare(out, overwrite)          # what tibrick wrote there last time is removed
    ctx = _Ctx(force=bool(force), resume=_resume, plots=plots)
    try:
        try:
            with _Stop(handle_signals) as stop:
                ctx.stop = stop
                return _run(scene, out, settings, t_wall0, write=write, render=render, quiet=quiet, ctx=ctx)
        except OSError as exc:                  # a full disk, a read-only directory: one line, exit 2
            if not write:
                raise
            raise InputError(_write_failure(out, exc)) from None
    except BaseException:
        # a run that fails before its first step leaves nothing of its own; once stepping has
        # begun its files stay (snapshots, the checkpoint, the last good state of a blow-up)
        if write and not ctx.keep and _resume is None:
            rundir.remove_recorded(out)
            if not existed:
                try:
                    out.rmdir()
                except OSError:
                    pass
        raise


def resume(run_dir, *, arch: str | None = None, quiet: bool = True, render: bool = True,
           handle_signals: bool = False, plots=None) -> RunResult:
    """Go on with the run in ``run_dir`` from its checkpoint (``checkpoint/state.npz``)
    to ``time.t_end``: the scene of its ``scene.toml``, the state, time, step, pulses,
    dissipated energies and the samples recorded so far.  On the CPU in f64 the files
    are bit-identical to those of the same run never stopped."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"--resume {run_dir}: no such directory")
    if rundir.run_status(run_dir) == "complete":
        raise InputError(f"--resume {run_dir}: the run is complete (summary.json); nothing to resume")
    scene = rundir.read_scene(run_dir)
    arrays, meta = rundir.read_checkpoint(run_dir)
    if not _same_scene(meta.get("scene"), scene):
        raise InputError(f"--resume {run_dir}: {rundir.CHECKPOINT_FILE} was written for another scene than "
                         f"{rundir.SCENE_FILE}; start the run again with --overwrite")
    rundir.remove_stale_temps(run_dir)          # half files of a killed process, never renamed into place
    try:                                        # the stale "interrupted" summary goes: the run is going on
        (run_dir / rundir.SUMMARY_FILE).unlink()
    except FileNotFoundError:
        pass
    return run(scene, run_dir, arch=arch or meta.get("arch"), precision=meta["precision"], quiet=quiet,
               render=render, force=bool(meta.get("force")), handle_signals=handle_signals, plots=plots,
               _resume=(arrays, meta))


def _scene_key(scene) -> str:
    return json.dumps(scene.to_dict(), sort_keys=True, default=list)


def _same_scene(key: str | None, scene) -> bool:
    """Whether a checkpoint's scene (its :func:`_scene_key`) is ``scene``.  A ``[scene]``
    key that a later tibrick added (``fast_math``) is missing from an older checkpoint's;
    there it had its default, which it must still have."""
    if key is None:
        return False
    if key == _scene_key(scene):
        return True
    try:
        old = json.loads(key)
    except ValueError:
        return False
    new = json.loads(_scene_key(scene))
    if not isinstance(old, dict) or not isinstance(old.get("scene"), dict):
        return False
    defaults = _scene_info_defaults()
    for k, v in new.get("scene", {}).items():
        if k not in old["scene"] and k in defaults and v == defaults[k]:
            old["scene"][k] = v
    return old == new


def _scene_info_defaults() -> dict:
    """``[scene]``'s defaults as :meth:`Scene.to_dict` writes them."""
    return {f.name: f.default for f in fields(SceneInfo)}


def _write_failure(out: Path, exc: OSError) -> str:
    what = f"cannot write {exc.filename}" if exc.filename else "cannot write the run directory"
    why = exc.strerror or str(exc) or type(exc).__name__
    if exc.errno == errno.ENOSPC:
        hint = ("the disk is full: free some space, then `tibrick run --resume` goes on from the last "
                "checkpoint if one was written, else run again with --overwrite")
    else:
        hint = "check the directory's permissions and space, or choose another with --out DIR"
    code = f" (errno {exc.errno})" if exc.errno is not None else ""
    return f"{out}: {what}: {why}{code}; {hint}"


def time_steps(t_end: float, dt: float) -> tuple[int, float]:
    """``(n, t_end / n)`` with ``n = ceil(t_end / dt)``: the largest step <= dt that ends
    the run exactly at t_end (a quotient within 1e-9 of an integer counts as that
    integer, so that dt = 1e-6 and t_end = 2e-3 give 2000 steps of 1e-6)."""
    q = float(t_end) / float(dt)
    n = max(1, int(math.ceil(q - 1e-9 * max(q, 1.0))))
    return n, float(t_end) / n


def _size_keys(scene) -> str:
    w = scene.wall
    if scene.is_spheres and w.shape == "circle":
        return f"wall.radius = {w.radius:g}"
    parts = [f"wall.nx = {w.nx}" if w.nx is not None else f"wall.width = {w.width:g}",
             f"wall.ny = {w.ny}" if w.ny is not None else f"wall.height = {w.height:g}"]
    return ", ".join(parts)


def _run(scene: Scene, out: Path, settings: dict, t_wall0: float, *, write: bool, render: bool,
         quiet: bool, ctx: _Ctx) -> RunResult:
    t_build0 = time.perf_counter()
    setup = from_scene(scene)
    t_build = time.perf_counter() - t_build0
    model, lattice, pulses, source = setup.model, setup.lattice, setup.system.pulses, setup.source
    if model.n_contacts == 0:
        body = "sphere" if scene.is_spheres else "brick"
        raise InputError(f"{scene.path}: {_size_keys(scene)}: {model.n_bodies} {body}(s) and no contact between "
                         f"them: nothing to simulate (dt_crit is infinite); the wall needs at least two touching "
                         f"bodies, e.g. wall.nx >= 2 or wall.ny >= 2")
    points = locate_points(scene, model, pulses)
    ck_arrays, ck_meta = ctx.resume if ctx.resume is not None else (None, None)
    t0 = time.perf_counter()
    if ck_meta is not None:                  # the checkpoint's dt and dt_crit: the same steps exactly
        dtc, dt_req, n_steps, dt = (float(ck_meta["dt_crit"]), float(ck_meta["dt_requested"]),
                                    int(ck_meta["n_steps"]), float(ck_meta["dt"]))
    else:
        dtc = setup.system.dt_crit()
    t_dtc = time.perf_counter() - t0
    if not (math.isfinite(dtc) and dtc > 0):
        raise NumericalError(f"{scene.path}: dt_crit = {dtc!r} s: no stable time step for this wall")
    if ck_meta is None:
        if scene.time.dt == "auto":
            dt_req = scene.time.dt_safety * dtc
        else:
            dt_req = float(scene.time.dt)
            if dt_req > dtc:
                if not ctx.force:
                    raise NumericalError(f"{scene.path}: time.dt = {dt_req:.6g} s is above dt_crit = {dtc:.6g} s "
                                         "(2 / omega_max of M^-1 K): velocity Verlet is unstable; use a smaller "
                                         "dt or dt = \"auto\" (--force runs it anyway, for testing the watchdog)")
                plausible.warn([f"{scene.path}: time.dt = {dt_req:.6g} s is {dt_req / dtc:.6g} x dt_crit = "
                                f"{dtc:.6g} s: unstable, run anyway (--force); the watchdog stops it when it "
                                "blows up"])
        n_steps, dt = time_steps(scene.time.t_end, dt_req)     # ends exactly at t_end, dt <= dt_req
    dt_adjusted = abs(dt - dt_req) > 1e-12 * dt_req
    ground = setup.system.ground
    layout, spl = scene.scene.layout, scene.scene.steps_per_launch
    sim = Integrator(setup.system, dt, dt_crit=dtc, t_max=scene.time.t_end,
                     allow_unstable=ctx.force or dt > dtc, layout=None if layout == "auto" else layout,
                     block=None if spl == "auto" else spl, work=float(model.n_bodies) * n_steps)
    t_pulse_end = max((p.t0 + p.duration for p in pulses), default=0.0)
    decimals = rundir.time_decimals(dt)
    half = model.half                        # (model.neighbours(), cached, where a snapshot needs it)

    # ---- output schedule
    out_cfg = scene.output
    e_every = max(1, int(out_cfg.every))
    ck_every = int(out_cfg.checkpoint_every)
    probe_body = {p["name"]: p["body"] for p in points["probes"]}
    snap_steps = sorted({min(n_steps, max(0, int(round(t / dt)))) for t in out_cfg.snapshots})
    strips = {}
    s_every = None
    if scene.analysis is not None:
        s_every = max(1, int(scene.analysis.every))
        for name in scene.analysis.strips:
            strips[name] = strip_weights(model, lattice, source, name, scene.analysis.strip_width)
    full_field = (scene.analysis is not None and set(scene.boundary.periodic) == {"x", "y"})
    if full_field:
        n_samples = n_steps // s_every + 1
        if n_samples * model.n_bodies * 3 > 3e8:
            raise InputError(f"{scene.path}: analysis.every = {scene.analysis.every}: a periodic run records the "
                             f"whole field ({n_samples} samples x {model.n_bodies} bodies): too large; "
                             "raise analysis.every or shorten time.t_end")
    field_t, field_u = [], []
    anim_steps = []
    if out_cfg.animation != "none" and out_cfg.frames > 0:
        anim_steps = sorted({int(round(v)) for v in np.linspace(0, n_steps, out_cfg.frames + 1)[1:]})

    # chunks end at the output events, every watchdog.EVERY steps (the watchdog) and at the
    # checkpoints: the same boundaries in a resumed run (bit-identical)
    events = {0, n_steps, *snap_steps, *anim_steps}
    events.update(range(0, n_steps + 1, e_every))
    events.update(range(0, n_steps + 1, watchdog.EVERY))
    if ck_every:
        events.update(range(0, n_steps + 1, ck_every))
    if s_every:
        events.update(range(0, n_steps + 1, s_every))
    events = sorted(events)

    # strips and probes are gathered on the device (tibrick.sim.sampling): no host copy per sample
    probe_ids = list(probe_body.values())
    probe_sampler = None
    if probe_ids:
        w_p = Rows.from_coo(np.ones(len(probe_ids)), np.arange(len(probe_ids)), probe_ids,
                            (len(probe_ids), model.n_bodies))
        probe_sampler = DeviceSampler(w_p, sum(1 for ev in events if ev % e_every == 0), accelerations=True,
                                      upload=sim.upload)
    strip_sampler, strip_rows = None, {}
    if strips:
        mats, r0 = [], 0
        for name, (_, mat) in strips.items():
            strip_rows[name] = (r0, r0 + mat.shape[0])
            r0 += mat.shape[0]
            mats.append(mat)
        strip_sampler = DeviceSampler(Rows.vstack(mats), sum(1 for ev in events if ev % s_every == 0),
                                      upload=sim.upload)
    # the probes' and strips' samples are taken in the energy step's launch where it is fused
    # (one launch fewer a sample; the per-probe kernel is then never loaded in a run)
    fuse_samples = sim.fuse_energy and probe_sampler is not None
    if fuse_samples:
        sim.attach_samples(probe_sampler, strip_sampler)
    # the watchdog's buffers before any launch: every field of the run is then in one Taichi
    # tree, materialised at the first launch (a field made after a launch starts a tree of its
    # own, compiled at the next one: 0.06 s more in a warm run, measured)
    wd = watchdog.Watchdog(sim, dtc)
    # the samplers' tables are queued with the integrator's: set_state's launch writes them all
    sim.set_state(setup.u0)
    warmup_s = sim.warm_up()                 # compile before the clock starts (body_steps_per_s)

    e_cols = ENERGY_COLUMNS + (ENERGY_EXTRA if ground is not None else ())
    total_frame = ground is not None and scene.output.frame == "total"
    energy_rows, probe_t, last_diss = [], [], {}
    strip_t = []
    snaps, frames = {}, []
    anim_field = out_cfg.fields[0] if out_cfg.fields else "umag"
    # the energy put in is known once every pulse has ended and the ground record is over
    t_input_end = max(t_pulse_end, float(ground.t_last) if ground is not None else 0.0)
    resumed_from = []
    start = 0
    if ck_meta is not None:                  # ---- resume: the state and everything recorded so far
        sim.restore(ck_arrays)
        start = int(ck_meta["step"])
        energy_rows = [tuple(r) for r in np.asarray(ck_arrays["energy"], np.float64).reshape(-1, len(e_cols))]
        probe_t = [float(v) for v in ck_arrays["probe_t"]]
        strip_t = [float(v) for v in ck_arrays["strip_t"]]
        if probe_sampler is not None:
            probe_sampler.restore({"u": ck_arrays["probe_u"], "a": ck_arrays["probe_a"]})
        if strip_sampler is not None:
            strip_sampler.restore({"u": ck_arrays["strip_u"]})
        field_t = [float(v) for v in ck_arrays["field_t"]]
        field_u = list(ck_arrays["field_u"])
        frames = list(zip((float(v) for v in ck_arrays["frame_t"]), ck_arrays["frame_f"]))
        for ts in ck_meta["snapshots"]:
            d = rundir.read_snapshot(out / rundir.SNAPSHOT_DIR / rundir.snapshot_name(ts, decimals))
            snaps[ts] = {"x": model.x.copy(), "u": d["u"], "v": d["v"]}
        last_diss = dict(ck_meta["last_diss"])
        wd.e_in = ck_meta["e_in"]
        resumed_from = list(ck_meta.get("resumed_from", [])) + [start]
    wd.save()

    def checkpoint_data() -> tuple[dict, dict]:
        arrays = sim.checkpoint()
        arrays.update(energy=np.array(energy_rows, np.float64).reshape(-1, len(e_cols)),
                      probe_t=np.array(probe_t, np.float64), strip_t=np.array(strip_t, np.float64),
                      field_t=np.array(field_t, np.float64),
                      field_u=(np.array(field_u) if field_u else np.zeros((0, model.n_bodies, 3))),
                      frame_t=np.array([f[0] for f in frames], np.float64),
                      frame_f=(np.array([f[1] for f in frames]) if frames else np.zeros((0, model.n_bodies))))
        empty = {"u": np.zeros((0, 1, 3)), "a": np.zeros((0, 1, 3))}
        rec = probe_sampler.records() if probe_sampler is not None else empty
        arrays.update(probe_u=rec["u"], probe_a=rec.get("a", empty["a"]))
        arrays.update(strip_u=(strip_sampler.records()["u"] if strip_sampler is not None else empty["u"]))
        meta = {"step": int(sim.step_count), "t": sim.t, "n_steps": n_steps, "dt": dt, "dt_crit": dtc,
                "dt_requested": dt_req, "precision": settings["precision"], "arch": settings["arch"],
                "scene": _scene_key(scene), "snapshots": [float(t) for t in snaps], "last_diss": last_diss,
                "e_in": wd.e_in, "force": bool(ctx.force), "resumed_from": resumed_from,
                "energy_due": bool(energy_due)}
        return arrays, meta

    def save_checkpoint() -> None:
        arrays, meta = checkpoint_data()
        rundir.write_checkpoint(out, arrays, meta)

    def partial_records() -> None:
        """energy.csv and probes.csv of the steps run so far (an interrupted or failed run)."""
        E = np.array(energy_rows, np.float64).reshape(-1, len(e_cols))
        rundir.write_energy(out, {c: E[:, i] for i, c in enumerate(e_cols)})
        if probe_sampler is not None and not total_frame:     # (total frame: written at the end only)
            P, A = probe_sampler.to_numpy(), probe_sampler.accelerations()
            rundir.write_probes(out, np.array(probe_t), {n: P[:, i, :] for i, n in enumerate(probe_body)},
                                {n: A[:, i, :] for i, n in enumerate(probe_body)})

    def blow_up(bad: dict) -> None:
        step_bad, t_bad = sim.step_count, sim.t
        b = min(max(int(bad["body"]), 0), model.n_bodies - 1)
        where = f"body #{b} at ({model.x[b][0]:.4g}, {model.x[b][1]:.4g}) m"
        kept = "no state was kept"
        if wd.restore():
            kept = f"the last good state is step {sim.step_count} (t = {sim.t:.6g} s)"
            if write:
                u, v = sim.snapshot()
                if total_frame:
                    u, v = sim.total(u, v)
                path = rundir.write_snapshot(out, sim.t, model.x.copy(), u, v, nbr=model.neighbours(), half=half,
                                             decimals=decimals)
                kept += f", written to {path}"
                partial_records()
        raise NumericalError(f"{scene.path}: the run blew up at step {step_bad} (t = {t_bad:.6g} s): "
                             f"{bad['reason']}, largest at {where}; dt = {dt:.6g} s = {dt / dtc:.6g} x "
                             f"dt_crit ({dtc:.6g} s); {kept}")

    def guard() -> None:
        """The watchdog at this step: E_in once the pulses are over, then the check."""
        if wd.e_in is None and sim.t >= t_input_end - 1e-12 * max(dt, 1.0):
            e = sim.energy()
            e0 = energy_rows[0][ENERGY_COLUMNS.index("total")] if energy_rows else 0.0
            if e["finite"]:
                wd.set_input(max(e0, e["balance"], e.get("work_base", 0.0)))
        bad = wd.check(save=True)                    # a good state is kept in the same launch
        if bad is not None:
            blow_up(bad)

    if write and ck_meta is None:
        rundir.write_scene(out, scene)              # first: what --resume reads
    bar = None
    if not quiet:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, initial=start, unit="step", desc=scene.name, leave=True)
    ctx.keep = True
    last_e = {}

    def take_energy(e):
        nonlocal last_diss
        if not e["finite"]:
            guard()                                  # reports the blow-up (exit 3)
            raise NumericalError(f"{scene.path}: non-finite state at t = {e['t']:.6g} s: "
                                 f"dt = {dt:.6g} s, dt_crit = {dtc:.6g} s")
        last_e.update(e)
        energy_rows.append(tuple(e[c] for c in e_cols))
        last_diss = {t.name: e[f"dissipated_{t.name}"] for t in sim.dissipative}

    step = start
    # the energy of a sampled step is taken in the next advance's first launch (fused with
    # the step, Integrator.advance(energy=True)), except at the last step and at checkpoints;
    # a run stopped by a signal leaves it due, and its resumed run takes it the same way
    energy_due = bool(ck_meta.get("energy_due", False)) if ck_meta is not None else False
    # the probes' (and strips') sample of a step whose energy is taken later goes with it: the
    # record rows reserved at that step, filled by the energy step's launch (fuse_samples)
    pending = None
    for ev in events:
        if ev < start or (ev == start and ck_meta is not None):
            continue                                 # done before the checkpoint
        if ev > step:
            # (momenta: the summary's come from the last sample, taken by sim.energy())
            sim.advance(ev - step, check=False, energy=energy_due, sample=pending, momenta=False)
            pending = None
            if energy_due:
                take_energy(sim.energy_before())
                energy_due = False
            if bar is not None:
                bar.update(ev - step)
            step = ev
        due_ck = bool(ck_every) and ev % ck_every == 0 and 0 < ev < n_steps
        stop = ctx.stop is not None and ctx.stop.signum is not None and ev < n_steps
        if ev % watchdog.EVERY == 0 or ev == n_steps or due_ck or stop:
            guard()
        strip_due = strip_sampler is not None and ev % s_every == 0
        if strip_due:
            strip_t.append(sim.t)
        rows = None
        if probe_sampler is not None and ev % e_every == 0:
            probe_t.append(sim.t)
            if fuse_samples:                     # in the energy step's launch (now or the next one)
                rows = probe_sampler.reserve(also=strip_sampler, also_due=strip_due)
                if stop:                         # now, by the same kernel: no checkpoint holds a reserved row
                    sim.energy(sample=rows)
                    rows = None
            else:                                # u_n and a_n of the probes, and the strips when due, in one launch
                probe_sampler.sample(sim.state, sim, also=strip_sampler, also_due=strip_due)
        elif strip_due:
            strip_sampler.sample(sim.state)
        if ev % e_every == 0 or ev == n_steps:
            if ev < n_steps and not due_ck:
                energy_due = True
                pending = rows
            else:
                take_energy(sim.energy(sample=rows))
        if ev in snap_steps or ev in anim_steps or (full_field and ev % s_every == 0):
            if ev in snap_steps:
                u, v = sim.snapshot()
            else:
                u, v = sim.displacements(), None
            if total_frame:                   # output.frame = "total": add the base's rigid motion
                u, v = sim.total(u, v)
            if full_field and ev % s_every == 0:
                field_t.append(sim.t)
                field_u.append(u.astype(np.float32 if settings["precision"] == "f32" else np.float64))
            if ev in snap_steps:
                snaps[sim.t] = {"x": model.x.copy(), "u": u, "v": v}
                if write:                            # now: a run killed later keeps it
                    rundir.write_snapshot(out, sim.t, model.x, u, v, nbr=model.neighbours(), half=half,
                                          decimals=decimals)
            if ev in anim_steps:
                frames.append((sim.t, _field(anim_field, model, u)))
        if write and (due_ck or stop):
            save_checkpoint()
        if stop:
            name = signal.Signals(ctx.stop.signum).name
            if write:
                partial_records()
                rundir.write_summary(out, {
                    "status": "interrupted", "signal": name, "scene": scene.name, "method": scene.method,
                    "precision": settings["precision"], "arch": settings["arch"], "n_bodies": model.n_bodies,
                    "n_contacts": model.n_contacts, "n_steps": n_steps, "step": int(sim.step_count),
                    "t": sim.t, "t_end": float(scene.time.t_end), "dt": dt, "dt_crit": dtc,
                    "checkpoint": rundir.CHECKPOINT_FILE, "resumed_from": resumed_from,
                    "wall_s": time.perf_counter() - t_wall0})
            if bar is not None:
                bar.close()
            where = f"; checkpoint {out / rundir.CHECKPOINT_FILE}: `tibrick run --resume {out}` goes on" \
                if write else ""
            raise Interrupted(f"{name} at step {sim.step_count} of {n_steps} (t = {sim.t:.6g} s){where}",
                              ctx.stop.signum)
    if bar is not None:
        bar.close()
    if wd.good_step != sim.state.step:          # the watchdog checked the last step already (u and w finite)
        sim.check_finite()

    # ---- energy bookkeeping
    E = np.array(energy_rows)
    energy = {c: E[:, i] for i, c in enumerate(e_cols)}
    balance = energy["total"] + energy["dissipated"]
    after = energy["t"] >= t_pulse_end - 1e-12 * max(dt, 1.0)
    drift, drift_note = None, None
    ground_summary = None
    if ground is not None:
        # the balance E(t) - E(0) + dissipated = work_base, measured against the largest work
        # or energy of the run (the wall starts at rest: E(0) may be 0)
        resid = balance - energy["work_base"] - (balance[0] - energy["work_base"][0])
        scale = max(float(np.max(np.abs(energy["work_base"]))), float(np.max(np.abs(energy["total"]))))
        if scale > 0:
            drift = float(np.max(np.abs(resid)) / scale)
        else:
            drift_note = "null: the base did no work and the wall holds no energy"
        ug, vg, ag = ground.motion(energy["t"])
        ground_summary = {
            "record": ground.source, "edge": ground.edge, "dof": ground.dof, "scale": ground.scale,
            "frame": scene.output.frame, "base_bodies": len(ground.base_bodies(model)),
            "record_t_end": ground.t_last,
            "peak_acceleration": [float(v) for v in np.max(np.abs(ground.a), 0)],
            "base_displacement_final": [float(v) for v in ug[-1]],
            "base_velocity_final": [float(v) for v in vg[-1]],
            "work_base_final": float(energy["work_base"][-1]),
            "balance_note": "energy_max_rel_drift is max |E - E0 + dissipated - work_base| / max(|work_base|, E)",
        }
    elif after.sum() >= 2:
        ref = balance[after][0]
        if ref > 0:
            drift = float(np.max(np.abs(balance[after] - ref)) / ref)
        else:
            drift_note = ("null: the wall holds no energy once the excitation has stopped "
                          "(nothing to measure a drift against)")
    else:
        drift_note = (f"null: the drift is measured once no pulse does work, and the pulse lasts until "
                      f"t = {t_pulse_end:.6g} s (4 pi / omega) while the run ends at time.t_end = "
                      f"{scene.time.t_end:.6g} s: fewer than two energy samples (output.every = {e_every} "
                      f"steps) follow it; lengthen time.t_end")
    steps_s = sim.body_steps_per_s
    summary = {
        "status": "complete",
        "scene": scene.name, "method": scene.method, "precision": settings["precision"],
        "arch": settings["arch"], "layout": sim.state.layout, "lanes_path": bool(sim.lanes_path),
        "steps_per_launch": sim.block, "fast_math": bool(settings["fast_math"]),
        "n_bodies": model.n_bodies, "n_contacts": model.n_contacts,
        "n_steps": n_steps, "dt": dt, "dt_crit": dtc, "t_end": float(scene.time.t_end),
        "dt_requested": dt_req, "dt_adjusted": bool(dt_adjusted),
        "dt_note": (f"dt lowered from {dt_req:.6g} s ({'time.dt' if scene.time.dt != 'auto' else 'dt_safety x dt_crit'}"
                    f") to t_end / n_steps = {dt:.6g} s, so that the run ends exactly at t_end"
                    if dt_adjusted else None),
        "wall_s": None, "step_wall_s": sim.wall_s, "dt_crit_s": t_dtc, "warmup_s": warmup_s,
        "build_s": t_build, "write_s": None,
        "body_steps_per_s": steps_s,
        "energy_initial": float(energy["total"][0]), "energy_final": float(energy["total"][-1]),
        "energy_max_rel_drift": drift, "energy_drift_note": drift_note,
        "energy_reference_t": float(energy["t"][after][0]) if after.any() else None,
        "dissipated": {**{m: 0.0 for m in MECHANISMS}, **{k: float(v) for k, v in last_diss.items()}},
        "momentum_final": list(last_e["momentum"]),
        "omega_spin": lattice.omega_spin, "source_body": int(source),
        "source_xy": [float(v) for v in model.x[source]],
        "pulse_end": t_pulse_end,
        "snapshot_times": [float(t) for t in snaps],
        "excitation_points": points["excitations"], "probe_points": points["probes"],
        "images": [],
        "checkpoint_every": ck_every, "resumed_from": resumed_from,
        "watchdog": {"every": watchdog.EVERY, "checks": wd.checks, "energy_in": wd.e_in, "bound": wd.bound(),
                     "forced": bool(ctx.force)},
    }
    if ground_summary is not None:
        summary["ground"] = ground_summary
    res = RunResult(summary=summary, model=model, lattice=lattice, energy=energy,
                    probe_t=np.array(probe_t), snapshots=snaps, strip_t=np.array(strip_t), out_dir=out)
    if probe_sampler is not None:
        P = probe_sampler.to_numpy()                                   # (n_t, n_probes, 3)
        A = probe_sampler.accelerations()
        if total_frame:                      # the probes are single bodies: add the base's motion
            ug, _, ag = ground.motion(np.array(probe_t))
            P = P.copy()
            P[:, :, :2] += ug[:, None, :]
            A = A.copy()
            A[:, :, :2] += ag[:, None, :]
        res.probes = {n: P[:, i, :] for i, n in enumerate(probe_body)}
        res.probe_accel = {n: A[:, i, :] for i, n in enumerate(probe_body)}
    if strip_sampler is not None:
        S = strip_sampler.to_numpy()
        if total_frame:                      # strip samples are weighted means (weights sum to 1)
            S = S.copy()
            S[:, :, :2] += ground.displacement(np.array(strip_t))[:, None, :]
        for name, (pos, _) in strips.items():
            a, b = strip_rows[name]
            res.strips[name] = {"x": pos, "u": S[:, a:b, :]}
    if full_field:
        res.field = {"t": np.array(field_t), "x": model.x.copy(), "u": np.array(field_u), "dt": dt,
                     "period": np.array(model.meta["period"])}

    if write:
        # a PDS run draws its strain maps per triangle, from its own strains (tibrick.plot.maps)
        t_write0 = time.perf_counter()
        tri = setup.system.term("pds").pds if scene.method == "pds" and res.snapshots else None
        _write(res, scene, out, frames, anim_field, pulses, render, decimals, tri, plots=ctx.plots)
        summary["write_s"] = time.perf_counter() - t_write0
    summary["wall_s"] = time.perf_counter() - t_wall0
    if write:
        rundir.write_summary(out, summary)
        rundir.remove_checkpoint(out)               # complete: nothing to resume
    return res


def _outline(scene, model: Model):
    """The wall's outline in contract coordinates: ("disc", R) for a circular sphere
    domain, else ("box", (xmin, xmax, ymin, ymax)) of the bodies themselves."""
    half = np.asarray(model.half, float)[:, :2]
    if scene.is_spheres and scene.wall.shape == "circle":
        return "disc", float(np.max(np.hypot(model.x[:, 0], model.x[:, 1]) + half[:, 0]))
    lo, hi = column_range(model.x - half)[0], column_range(model.x + half)[1]
    return "box", (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def locate_points(scene, model: Model, pulses=()) -> dict:
    """Where the scene's points (pulse ``at``, ``[[output.probe]]`` ``at``) really act.

    A point outside the wall's outline is an :class:`InputError` (one line naming
    the key, the value and the outline).  A point inside it names the nearest
    body; when that body's centre is more than one body size (its larger side, or
    a sphere's diameter) away, a :class:`~tibrick.errors.PlausibilityWarning` says
    so.  Returns ``{"excitations": [...], "probes": [...]}``, one dict per point:
    ``key``, ``at`` (as given), ``body``, ``xy`` (the body's centre, m) and
    ``offset`` (its distance from the point, m); probes also ``name``.
    """
    kind, shape = _outline(scene, model)
    scale = float(model.scale) if hasattr(model, "scale") else 1.0
    eps = 1e-9 * max(scale, 1.0)
    half = np.asarray(model.half, float)[:, :2]

    def one(key, at, body=None):
        xy = np.zeros(2) if (isinstance(at, str) and at == "center") else np.asarray(at, float)
        if kind == "disc":
            inside = math.hypot(*xy) <= shape + eps
            where = f"within {shape:.6g} m of the centre (the circular domain)"
        else:
            x0, x1, y0, y1 = shape
            inside = x0 - eps <= xy[0] <= x1 + eps and y0 - eps <= xy[1] <= y1 + eps
            where = f"x in [{x0:.6g}, {x1:.6g}] m and y in [{y0:.6g}, {y1:.6g}] m"
        if not inside:
            shown = "\"center\"" if isinstance(at, str) else f"[{xy[0]:g}, {xy[1]:g}]"
            raise InputError(f"{scene.path}: {key} = {shown}: outside the wall; must lie in {where} "
                             f"(metres from the centre of the bodies' bounding box)")
        b = int(model.nearest_body(xy) if body is None else body)
        bxy = model.x[b]
        off = float(math.hypot(*(bxy - xy)))
        size = 2.0 * float(half[b].max())
        if off > size + eps:
            plausible.warn([f"{scene.path}: {key} = [{xy[0]:g}, {xy[1]:g}]: the nearest body (#{b}) is "
                            f"{off:.3g} m away, more than one body size ({size:.3g} m); it acts at "
                            f"[{bxy[0]:.6g}, {bxy[1]:.6g}]"])
        return {"key": key, "at": at if isinstance(at, str) else [float(v) for v in xy], "body": b,
                "xy": [float(bxy[0]), float(bxy[1])], "offset": off}

    exc, k = [], 0
    for i, ex in enumerate(scene.excitation):
        if ex.kind != "pulse":
            continue
        body = pulses[k].body if k < len(pulses) else None
        exc.append(one(f"excitation[{i}].at", ex.at, body))
        k += 1
    probes = [{"name": p.name, **one(f"output.probe[{j}].at", p.at)} for j, p in enumerate(scene.output.probe)]
    return {"excitations": exc, "probes": probes}


def _field(name, model, u):
    from ..analysis.fields import field as fld

    return fld(name, model.x, u, model.neighbours() if name in STRAIN_FIELDS else None)


def _write(res: RunResult, scene: Scene, out: Path, frames, anim_field, pulses, render: bool,
           decimals: int | None = None, pds=None, plots=None):
    """Every data file of the run directory, through :mod:`tibrick.rundir` (formats there);
    the pictures are added to its manifest.  ``pds``: a PDS-FEM run's
    :class:`~tibrick.operators.pds.PDS`, whose hydrostatic and max_shear maps are drawn
    per triangle.  ``plots``: :func:`run`'s."""
    rundir.write_energy(out, res.energy)          # scene.toml and the snapshots: written by _run already
    rundir.write_probes(out, res.probe_t, res.probes, res.probe_accel)
    if res.strips:
        rundir.write_strips(out, res.strip_t, {name: {"x": s["x"], "u": s["u"],
                                                      "width": scene.analysis.strip_width}
                                               for name, s in res.strips.items()})
    if res.field is not None:
        from ..geometry.box import allowed_wavevectors

        m = res.model           # what the Bloch check needs, so that it never rebuilds the model
        rundir.write_field(out, {**res.field, "nx": int(m.meta["nx"]), "ny": int(m.meta["ny"]),
                                 "mass_diag": m.mass_diag(), "xis": allowed_wavevectors(m)})
    if scene.output.vtk and res.snapshots:         # ParaView: vtk/t_<seconds>.vtu and snapshots.pvd
        from .. import paraview

        shp = res.lattice.cell.shape
        paraview.write_run_vtk(out, res.snapshots, shape_kind="sphere" if shp.kind == "sphere" else "box",
                               half=res.model.half, radius=shp.radius or None, nbr=res.model.neighbours(),
                               pds=pds, decimals=decimals)
    if render:                                      # energy.png, probes.png
        if plots is None:
            from ..plot.series import render_run_series as draw
        else:                                       # (no matplotlib, no scipy.spatial in this process)
            draw = plots.render_run_series
        draw(out, res.energy, res.probe_t, res.probes, pulse_end=res.summary.get("pulse_end"),
             probe_points=res.summary.get("probe_points") or (), name=scene.name)
    if not render or not res.snapshots:
        return
    src = tuple(res.model.x[pulses[0].body]) if pulses else "center"
    overlay = bool(pulses) and scene.output.overlay_fronts
    details: list = []
    if plots is None:
        from ..plot import render_snapshot as maps
    else:                                           # side by side in the drawing processes
        maps = plots.render_snapshots
    res.images = maps(out, scene.output.fields, res.lattice, source_xy=src,
                      overlay=overlay, nbr=res.model.neighbours(), details=details, pds=pds)
    rundir.record(out, res.images)
    res.summary["images"] = [{"file": Path(d["path"]).name, "field": d["field"], "t": d["t"],
                              "max_abs": d["vmax"], "unit": d["unit"]} for d in details]
    if frames:
        from .. import plot as rnd

        kind = res.lattice.cell.shape.kind
        over = None
        if overlay:
            over = lambda t: rnd.default_overlays(res.lattice, t, src)  # noqa: E731
        path = out / f"{anim_field}.{scene.output.animation}"
        res.images.append(rnd.render_animation(path, frames, res.model.x, shape_kind="box" if kind == "box"
                                                else "sphere", half=res.model.half,
                                                radius=res.lattice.cell.shape.radius or None,
                                                overlays=over, title=f"{scene.name}: {anim_field}"))
        rundir.record(out, res.images[-1:])


def run_scene(scene: Scene, out_dir=None, arch: str | None = None, precision: str | None = None,
              overwrite: bool = False, quiet: bool = False, force: bool = False,
              handle_signals: bool = True, plots=None) -> dict:
    """The ``tibrick run`` entry point: run and return ``summary.json``'s dict (SIGINT and
    SIGTERM stop it at the next chunk boundary with a checkpoint)."""
    return run(scene, out_dir, arch=arch, precision=precision, overwrite=overwrite, quiet=quiet, force=force,
               handle_signals=handle_signals, plots=plots).summary
