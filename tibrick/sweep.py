"""Parameter sweeps on Dask: ``tibrick sweep`` and :func:`run`.

>>> from tibrick import sweep
>>> table = sweep.run("scenes/thesis_ch4_wall.toml", {"mortar.h": [1e11, 2.22e11, 4e11]},
...                   out="sweeps/h", workers=2)
>>> table.column("mortar.h"), table.column("A.f_hz"), table.n_failed

A sweep is a set of **points**, each an ordinary run directory ``DIR/<point>/`` with
its own ``scene.toml``: the scene, the common ``--set`` overrides, then the point's
own overrides.  The points are the cartesian product of the axes: each ``--grid
KEY=V1,V2,...`` is one axis; all ``--zip KEY=V1,V2,...`` together are one more axis
whose keys change together (they must have as many values each), placed where the
first ``--zip`` stands.  Values are read as ``--set`` reads them (TOML, else a bare
string); commas inside ``[...]``, ``{...}`` or quotes do not split.

* **Up front**: every point's scene is built and checked before anything runs; one
  bad value is an :class:`~tibrick.errors.InputError` (exit 2) naming the point, the
  file, the key, the value and what is allowed.  So is a point directory that holds a
  finished run of another scene (unless ``overwrite``).
* **Resumable**: a point whose directory holds a finished run of the same scene
  (:func:`tibrick.rundir.run_complete`, the same ``scene.toml`` but for
  ``output.dir``) is skipped and measured from its files; an unfinished one (a sweep
  killed in the middle of it) is run again from scratch.
* **Dask**: by default a local cluster (:class:`dask.distributed.LocalCluster`) of
  single-threaded worker processes, one point at a time each, on the loopback
  address only, with no dashboard unless asked for (``dashboard``); or an existing
  scheduler (``scheduler="tcp://host:8786"``, e.g. one of dask-jobqueue's SLURM
  clusters; the workers must see ``DIR`` at the same path).  Each worker process
  starts Taichi once (:func:`tibrick.runtime.init`, ``threads`` CPU threads, 1 by
  default, so that N workers use N cores).
* **Failures**: a point that fails (bad input found while running, exit 2; a numerical
  failure, exit 3; anything else, 1) is recorded with its one-line message, and the
  sweep goes on.  :data:`SOME_FAILED` (5) is the exit status of a sweep in which at
  least one point failed; the count is in ``sweep.json`` (``n_failed``) and on stderr.
* **Results**: ``DIR/sweep.csv`` and ``DIR/sweep.json`` (through :mod:`tibrick.rundir`,
  listed in ``DIR/manifest.json``), one row per point: ``point``, ``run_dir``,
  ``status`` ("ok", "failed", or "pending" when the sweep was interrupted first),
  ``exit_status``, ``message``, ``resumed`` (finished by an earlier sweep), ``worker``
  (host:pid) and ``threads`` (its Taichi CPU threads), one column per swept key, then
  the measured numbers of :mod:`tibrick.analysis.measures`. The table is written when
  the sweep starts, as points finish, and at the end (Ctrl-C: exit status 130, SIGTERM
  through :class:`Terminated`: 143, both recorded in ``sweep.json``).
* **Warnings** of a point's run come back from its worker and go to stderr, one line
  each (``tibrick: warning: point <point>: ...``).
"""
from __future__ import annotations

import itertools
import json
import math
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from . import rundir
from .errors import InputError, NumericalError, TibrickError
from .scene import Scene, SceneError, load as load_scene, loads as loads_scene, parse_override, _toml_value

__all__ = ["run", "SweepTable", "Axis", "Point", "parse_axes", "split_values", "plan", "SOME_FAILED",
           "INTERRUPTED", "TERMINATED", "Terminated", "BASE_COLUMNS"]

#: exit status of a sweep in which at least one point failed
SOME_FAILED = 5
#: exit status of a sweep interrupted by Ctrl-C, and by SIGTERM (:class:`Terminated`)
INTERRUPTED, TERMINATED = 130, 143
#: the first columns of every row
BASE_COLUMNS = ("point", "run_dir", "status", "exit_status", "message", "resumed", "worker", "threads")
#: keys a sweep sets itself
_RESERVED = ("output.dir",)
_NAME_DROP = re.compile(r"[\[\]{}\"'\s]+")
_NAME_BAD = re.compile(r"[^A-Za-z0-9._+=,-]+")
_WRITE_EVERY_S = 2.0


class Terminated(KeyboardInterrupt):
    """Raised (by the command line's SIGTERM handler) to stop a sweep as Ctrl-C does."""


# ---------------------------------------------------------------------------- axes and points
@dataclass(frozen=True)
class Axis:
    """One axis of the product: ``kind`` "grid" (one key) or "zip" (keys that change
    together); ``values[k]`` are the texts of ``keys[k]``, all of one length."""

    kind: str
    keys: tuple[str, ...]
    values: tuple[tuple[str, ...], ...]

    def __len__(self) -> int:
        return len(self.values[0])


@dataclass
class Point:
    """One point: its index, directory name, overrides ``[(key, text)]``, the checked
    scene and the run directory."""

    index: int
    name: str
    overrides: list
    scene: Scene
    run_dir: Path
    values: dict = field(default_factory=dict)


def split_values(text: str) -> list[str]:
    """``"1e11,2e11"`` -> ["1e11", "2e11"]; commas inside brackets, braces or quotes stay."""
    out, cur, depth, quote = [], [], 0, None
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = None
            continue
        if ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def _key_values(text: str, option: str) -> tuple[str, list[str]]:
    if not isinstance(text, str) or "=" not in text:
        raise InputError(f'{option} = "{text}": must be KEY=V1,V2,... with a dotted scene KEY, '
                         f"e.g. {option} mortar.h=1e11,2e11")
    key, vals = text.split("=", 1)
    key = key.strip()
    values = split_values(vals)
    if not key or not vals.strip() or any(v == "" for v in values):
        raise InputError(f'{option} = "{text}": must be KEY=V1,V2,... with no empty value, '
                         f"e.g. {option} mortar.h=1e11,2e11")
    try:
        parse_override(f"{key}={values[0]}", file=option)
    except SceneError as exc:
        raise InputError(f'{option} = "{text}": {exc.allowed}') from None
    if key in _RESERVED:
        raise InputError(f'{option} = "{text}": {key} is set by the sweep (each point runs in DIR/<point>); '
                         "choose DIR with --out")
    return key, values


def parse_axes(specs: Iterable[tuple[str, str]]) -> list[Axis]:
    """Axes from ``[("grid" | "zip", "KEY=V1,V2,..."), ...]`` in command-line order."""
    axes: list[Axis] = []
    zip_at, zip_keys, zip_vals = None, [], []
    seen = set()
    for kind, text in specs:
        option = f"--{kind}"
        key, values = _key_values(text, option)
        if key in seen:
            raise InputError(f'{option} = "{text}": {key} is swept twice; give each key once')
        seen.add(key)
        if kind == "grid":
            axes.append(Axis("grid", (key,), (tuple(values),)))
        elif kind == "zip":
            if zip_at is None:
                zip_at = len(axes)
                axes.append(None)                      # placeholder
            elif len(values) != len(zip_vals[0]):
                raise InputError(f'--zip = "{text}": {len(values)} values, but --zip {zip_keys[0]} has '
                                 f"{len(zip_vals[0])}; zipped keys change together and need as many values each")
            zip_keys.append(key)
            zip_vals.append(tuple(values))
        else:
            raise ValueError(f"axis kind {kind!r}")
    if zip_at is not None:
        axes[zip_at] = Axis("zip", tuple(zip_keys), tuple(zip_vals))
    if not axes:
        raise InputError("--grid: no axis given; a sweep needs at least one --grid KEY=V1,V2,... or --zip")
    return axes


def _text(v) -> str:
    """A Python value as the text of a --grid value."""
    if isinstance(v, str):
        return v
    return _toml_value(v.item() if hasattr(v, "item") else (list(v) if isinstance(v, tuple) else v))


def _axes_from_api(grid, zip) -> list[Axis]:
    specs = []
    for kind, spec in (("grid", grid), ("zip", zip)):
        if spec is None:
            continue
        if isinstance(spec, Mapping):
            for k, vals in spec.items():
                if isinstance(vals, (str, bytes)) or not hasattr(vals, "__iter__"):
                    raise InputError(f"--{kind} {k}: give a list of values, not {vals!r}")
                specs.append((kind, f"{k}=" + ",".join(_text(v) for v in vals)))
        elif isinstance(spec, str):
            specs.append((kind, spec))
        else:
            specs += [(kind, s) for s in spec]
    return parse_axes(specs)


def _combinations(axes: Sequence[Axis]) -> list[list[tuple[str, str]]]:
    per_axis = []
    for ax in axes:
        per_axis.append([[(k, ax.values[j][i]) for j, k in enumerate(ax.keys)] for i in range(len(ax))])
    return [sum(combo, []) for combo in itertools.product(*per_axis)]


def point_name(index: int, n: int, overrides) -> str:
    """``p003_mortar.h=2e11_wall.nx=11``: the index (zero-padded to at least 3 digits) and
    the overrides; brackets, braces, quotes and blanks dropped (``output.probe.0.at=0.5,0``),
    other characters than letters, digits and ``._+=,-`` as ``-``; at most 96 characters
    after the index (the index alone keeps names distinct)."""
    width = max(3, len(str(max(n - 1, 0))))
    tail = "_".join(f"{k}={_NAME_DROP.sub('', str(v))}" for k, v in overrides)
    tail = _NAME_BAD.sub("-", tail).strip("-")[:96]
    return f"p{index:0{width}d}" + (f"_{tail}" if tail else "")


def _comparable(scene: Scene) -> dict:
    d = scene.to_dict()
    d["output"].pop("dir", None)
    return d


def plan(scene, axes: Sequence[Axis], out, overrides: Sequence[str] = (), precision: str | None = None) -> list[Point]:
    """Every point of the sweep with its checked scene (InputError, exit 2, on the
    first bad one)."""
    base = scene if isinstance(scene, Scene) else load_scene(scene, list(overrides))
    if isinstance(scene, Scene) and overrides:
        base = base.with_overrides(overrides)
    if precision:
        base = base.replace(scene={"precision": precision})
    out = Path(out)
    combos = _combinations(axes)
    points = []
    for i, ov in enumerate(combos):
        name = point_name(i, len(combos), ov)
        run_dir = out / name
        texts = [f"{k}={v}" for k, v in ov]
        try:
            sc = base.with_overrides(texts).replace(output={"dir": run_dir.as_posix()})
        except SceneError as exc:
            shown = ", ".join(texts)
            raise InputError(f"point {name} ({shown}): {exc}".replace("(from --set)", "(from --grid/--zip)")) from None
        values = {k: parse_override(f"{k}={v}")[1] for k, v in ov}
        points.append(Point(i, name, ov, sc, run_dir, values))
    return points


# ---------------------------------------------------------------------------- the worker's task
def _one_line(text) -> str:
    return " ".join(str(text).split())


def _run_point(spec: dict) -> dict:
    """Run one point on a Dask worker (or here): the scene's TOML in, a result dict out.
    Never raises for a failed run: the exit status and the one-line message come back."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    from . import runtime

    import socket
    import warnings

    out = {"index": spec["index"], "status": "failed", "exit_status": 1, "message": None, "measures": {},
           "worker": f"{socket.gethostname()}:{os.getpid()}", "threads": None, "warnings": []}
    caught = warnings.catch_warnings(record=True)        # back to the sweep, one line each
    seen = caught.__enter__()
    warnings.simplefilter("always")
    try:
        with runtime.stdout_to_stderr():                 # the worker's stdout is the sweep's
            scene = loads_scene(spec["toml"], source=spec["source"])
            runtime.ensure(spec["arch"], scene.precision, spec["threads"],       # one ti.init per process
                           fast_math=scene.scene.fast_math)
            from .sim import run as simulate

            out["threads"] = runtime.settings()["threads"]
            simulate.run(scene, spec["run_dir"], arch=spec["arch"], overwrite=True, quiet=True)
        out.update(status="ok", exit_status=0)
    except InputError as exc:
        out.update(exit_status=2, message=f"error: {_one_line(exc)}")
    except NumericalError as exc:
        out.update(exit_status=3, message=f"numerical failure: {_one_line(exc)}")
    except TibrickError as exc:
        out.update(exit_status=getattr(exc, "exit_status", 1), message=f"error: {_one_line(exc)}")
    except Exception as exc:  # noqa: BLE001 - one point's failure must not stop the sweep
        out.update(exit_status=1, message=f"internal error: {type(exc).__name__}: {_one_line(exc)}")
    finally:
        caught.__exit__(None, None, None)
        out["warnings"] = list(dict.fromkeys(_one_line(w.message) for w in seen if not issubclass(
            w.category, (DeprecationWarning, PendingDeprecationWarning, FutureWarning))))    # libraries' own
    if out["status"] == "ok":
        out["measures"], out["message"] = _measure(spec["run_dir"])
    return out


def _measure(run_dir) -> tuple[dict, str | None]:
    from .analysis.measures import run_measures

    try:
        return run_measures(run_dir), None
    except Exception as exc:  # noqa: BLE001 - the run is there; say why the numbers are not
        return {}, f"not measured: {type(exc).__name__}: {_one_line(exc)}"


# ---------------------------------------------------------------------------- the table
def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if hasattr(v, "item") and not isinstance(v, (list, tuple, dict, str)):
        return _clean(v.item())
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    return v


@dataclass
class SweepTable:
    """The result of a sweep: one row (dict) per point, in point order.

    ``columns`` orders the keys; ``column(name)`` gives one column (a numpy float
    array, NaN for null, when every value is a number or null; else a list);
    ``n_failed``, ``n_pending``, ``exit_status`` (0, :data:`SOME_FAILED`, or 130 when
    interrupted) and ``document`` (``sweep.json``'s content) describe the whole."""

    columns: list
    rows: list
    out: Path
    document: dict

    def __len__(self) -> int:
        return len(self.rows)

    def __iter__(self):
        return iter(self.rows)

    def __getitem__(self, i):
        return self.rows[i]

    @property
    def n_failed(self) -> int:
        return sum(r["status"] == "failed" for r in self.rows)

    @property
    def n_pending(self) -> int:
        return sum(r["status"] == "pending" for r in self.rows)

    @property
    def exit_status(self) -> int:
        return int(self.document.get("exit_status", 0))

    @property
    def failed(self) -> list:
        return [r for r in self.rows if r["status"] == "failed"]

    def column(self, name: str):
        vals = [r.get(name) for r in self.rows]
        if all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in vals):
            import numpy as np

            return np.array([math.nan if v is None else float(v) for v in vals])
        return vals


def _columns(points, rows) -> list[str]:
    cols = list(BASE_COLUMNS)
    for p in points:
        for k, _ in p.overrides:
            if k not in cols:
                cols.append(k)
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    return cols


class _Book:
    """The rows and the writing of sweep.csv / sweep.json."""

    def __init__(self, points, out: Path, meta: dict):
        self.points, self.out, self.meta = points, out, meta
        self.rows = []
        for p in points:
            row = {"point": p.name, "run_dir": p.run_dir.as_posix(), "status": "pending", "exit_status": None,
                   "message": None, "resumed": False, "worker": None, "threads": None}
            row.update(p.values)
            self.rows.append(row)
        self.last_write = 0.0
        self.t0 = time.perf_counter()

    def set(self, index: int, status: str, exit_status, message, measures: dict, resumed: bool,
            worker=None, threads=None) -> None:
        row = self.rows[index]
        row.update(status=status, exit_status=exit_status, message=message, resumed=resumed, worker=worker,
                   threads=threads)
        row.update(_clean(measures))

    def document(self, exit_status: int | None) -> dict:
        rows = self.rows
        failed = [{"point": r["point"], "run_dir": r["run_dir"], "exit_status": r["exit_status"],
                   "message": r["message"]} for r in rows if r["status"] == "failed"]
        n_pending = sum(r["status"] == "pending" for r in rows)
        doc = dict(self.meta)
        doc.update(n_points=len(rows), n_ok=sum(r["status"] == "ok" for r in rows), n_failed=len(failed),
                   n_pending=n_pending, n_resumed=sum(bool(r["resumed"]) for r in rows), failed=failed,
                   complete=n_pending == 0, exit_status=exit_status, wall_s=time.perf_counter() - self.t0,
                   columns=_columns(self.points, rows),
                   points=[{c: r.get(c) for c in _columns(self.points, rows)} for r in rows])
        return _clean(doc)

    def write(self, exit_status: int | None = None, force: bool = True) -> dict:
        now = time.perf_counter()
        if not force and now - self.last_write < _WRITE_EVERY_S:
            return {}
        doc = self.document(exit_status)
        rundir.write_sweep(self.out, doc["columns"], doc["points"], doc)
        self.last_write = now
        return doc


# ---------------------------------------------------------------------------- Dask
#: what Dask's HTTP servers serve without a dashboard: the health check alone (no pages)
_HTTP_ROUTES_QUIET = {"distributed.scheduler.http.routes": ["distributed.http.health"],
                      "distributed.worker.http.routes": ["distributed.http.health"]}


def _local_cluster(workers: int, dashboard: str | None):
    """A LocalCluster of ``workers`` single-threaded processes on 127.0.0.1.

    Dask always starts an HTTP server beside its scheduler and each worker; without
    ``dashboard`` they listen on 127.0.0.1 at a free port and serve only ``/health``
    (no dashboard, no info pages, no metrics).  ``dashboard`` ("127.0.0.1:8787", or
    an outside address the user chooses) serves the dashboard there (it needs bokeh)."""
    import logging

    import dask
    from dask.distributed import LocalCluster

    kw = dict(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", scheduler_port=0,
              worker_dashboard_address=None, silence_logs=logging.ERROR)
    if dashboard is not None:
        return LocalCluster(dashboard_address=dashboard, **kw)
    with dask.config.set(_HTTP_ROUTES_QUIET):       # the workers are given this config as they start
        return LocalCluster(dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False}, **kw)


def _check_dask(scheduler, workers, dashboard):
    try:
        import dask.distributed  # noqa: F401
    except ModuleNotFoundError:
        raise InputError("tibrick sweep needs dask.distributed: pip install 'dask[distributed]'") from None
    if scheduler is not None:
        if workers is not None:
            raise InputError(f'--workers = {workers}: not used with --scheduler {scheduler} (the scheduler\'s '
                             "cluster has its own workers); give one or the other")
        if dashboard is not None:
            raise InputError(f"--dashboard: not used with --scheduler {scheduler} (that scheduler serves its own)")
        if not isinstance(scheduler, str) or not re.match(r"^[a-z]+://\S+$", scheduler):
            raise InputError(f'--scheduler = "{scheduler}": must be a Dask scheduler address such as '
                             "tcp://10.0.0.5:8786")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise InputError(f"--workers = {workers}: must be a positive integer")
    if dashboard is not None:
        import importlib.util

        if importlib.util.find_spec("bokeh") is None:
            raise InputError("--dashboard: Dask's dashboard needs bokeh (pip install 'bokeh>=3.1')")


# ---------------------------------------------------------------------------- the sweep
def run(scene, grid=None, *, zip=None, out, workers: int | None = None, scheduler: str | None = None,
        overrides: Sequence[str] = (), arch: str = "auto", precision: str | None = None, threads: int = 1,
        overwrite: bool = False, progress: bool = False, dashboard: str | None = None, axes=None,
        client=None) -> SweepTable:
    """Run a sweep; returns its :class:`SweepTable` (and writes ``out/sweep.csv``,
    ``out/sweep.json``).

    Args:
      scene: a scene file or a :class:`~tibrick.scene.Scene`.
      grid: ``{key: [values]}`` (or ``["KEY=V1,V2", ...]``): one product axis per key.
      zip: ``{key: [values]}``: keys that change together, one more axis.
      out: the sweep directory ``DIR``.
      workers: local Dask worker processes (default: as many as points to run, at most
        the CPU count / ``threads``); not with ``scheduler``.
      scheduler: the address of a running Dask scheduler ("tcp://host:8786").
      overrides: ``--set`` strings for every point.
      arch, precision: as ``tibrick run --arch / --precision``.
      threads: Taichi CPU threads per point (1: one core per worker).
      overwrite: rerun points whose directory holds a finished run of another scene.
      progress: a progress bar over points on stderr.
      dashboard: serve Dask's dashboard of the local cluster at this address.
      axes: :class:`Axis` objects instead of ``grid`` / ``zip``.
      client: an existing :class:`dask.distributed.Client` to submit to.

    Raises InputError (exit 2) before anything runs for a bad point, and
    KeyboardInterrupt after the table was written when interrupted.
    """
    from .vocab import ARCHS

    if arch not in ARCHS:
        raise InputError(f'--arch = "{arch}": must be one of {", ".join(ARCHS)}')
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise InputError(f"--threads = {threads}: must be a positive integer")
    if client is None:
        _check_dask(scheduler, workers, dashboard)
    if arch == "cuda" and scheduler is None and client is None:
        from . import runtime

        if not runtime._cuda_available():
            raise InputError("--arch = \"cuda\": CUDA is not available on this machine; use cpu or auto")
    axes = list(axes) if axes is not None else _axes_from_api(grid, zip)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f'--out = "{out}": exists and is not a directory')
    points = plan(scene, axes, out, overrides, precision)
    source = points[0].scene.path

    # what is finished already, and what must not be touched
    done, todo = [], []
    for p in points:
        if rundir.run_complete(p.run_dir):
            try:
                same = _comparable(rundir.read_scene(p.run_dir)) == _comparable(p.scene)
            except InputError:
                same = False
            if same:
                done.append(p)
                continue
            if not overwrite:
                raise InputError(f'point {p.name}: "{p.run_dir}" holds a finished run of another scene '
                                 "(its scene.toml differs); use another --out DIR, or --overwrite to run the "
                                 "point again")
        elif p.run_dir.exists() and not p.run_dir.is_dir():
            raise InputError(f'point {p.name}: "{p.run_dir}" exists and is not a directory')
        todo.append(p)

    meta = {"tibrick": 1, "scene": str(source), "out": out.as_posix(),
            "axes": [{"kind": a.kind, "keys": list(a.keys), "values": [list(v) for v in a.values]} for a in axes],
            "overrides": list(overrides), "arch": arch, "threads": threads,
            "scheduler": scheduler or ("client" if client is not None else "local")}
    n_workers = None
    if scheduler is None and client is None and todo:
        n_workers = workers or max(1, min(len(todo), (os.cpu_count() or 1) // threads))
    meta["workers"] = n_workers
    book = _Book(points, out, meta)
    for p in done:
        measures, msg = _measure(p.run_dir)
        book.set(p.index, "ok", 0, msg, measures, resumed=True)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(points), initial=len(done), unit="point", desc="sweep", file=sys.stderr,
                   leave=True, dynamic_ncols=True)
    try:
        if todo:
            _submit_all(todo, book, bar, arch, threads, scheduler, n_workers, dashboard, client)
    except KeyboardInterrupt as exc:
        # points whose run finished while their result was on its way count as done
        for p in todo:
            if book.rows[p.index]["status"] == "pending" and rundir.run_complete(p.run_dir):
                measures, msg = _measure(p.run_dir)
                book.set(p.index, "ok", 0, msg, measures, resumed=False)
        book.write(exit_status=TERMINATED if isinstance(exc, Terminated) else INTERRUPTED)
        raise
    finally:
        if bar is not None:
            bar.close()
    n_failed = sum(r["status"] == "failed" for r in book.rows)
    doc = book.write(exit_status=SOME_FAILED if n_failed else 0)
    return SweepTable(columns=doc["columns"], rows=doc["points"], out=out, document=doc)


def _specs(todo, arch, threads):
    return [{"index": p.index, "toml": p.scene.to_toml(), "source": str(p.scene.path),
             "run_dir": str(p.run_dir.resolve()), "arch": arch, "threads": threads} for p in todo]


def _submit_all(todo, book, bar, arch, threads, scheduler, n_workers, dashboard, client) -> None:
    from dask.distributed import Client, as_completed

    from . import runtime

    own_client = client is None
    cluster = None
    futures = []
    try:
        # the workers inherit the file descriptors of this process: while they start, its
        # standard output is standard error, so that nothing they print reaches stdout
        with runtime.stdout_to_stderr():
            if own_client:
                if scheduler is not None:
                    try:
                        client = Client(scheduler, timeout="10s")
                    except (OSError, TimeoutError) as exc:
                        raise InputError(f'--scheduler = "{scheduler}": cannot connect ({_one_line(exc)})') from None
                else:
                    cluster = _local_cluster(n_workers, dashboard)
                    client = Client(cluster)
            book.write()                    # the table as the points start (resumed ones filled in)
            token = os.urandom(4).hex()
            specs = _specs(todo, arch, threads)
            futures = [client.submit(_run_point, spec, key=f"tibrick-point-{spec['index']}-{token}", pure=False,
                                     retries=0) for spec in specs]
            index_of = {f.key: spec["index"] for f, spec in zip(futures, specs)}
            for fut in as_completed(futures):
                i = index_of[fut.key]
                try:
                    res = fut.result()
                except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the process died
                    res = {"status": "failed", "exit_status": 1, "measures": {},
                           "message": f"internal error: {type(exc).__name__}: {_one_line(exc)}"}
                book.set(i, res["status"], res["exit_status"], res["message"], res.get("measures") or {},
                         resumed=False, worker=res.get("worker"), threads=res.get("threads"))
                book.write(force=False)
                for w in res.get("warnings") or ():
                    _say(bar, f"tibrick: warning: point {book.rows[i]['point']}: {w}")
                if res["status"] == "failed":
                    _say(bar, f"tibrick sweep: point {book.rows[i]['point']} failed (exit {res['exit_status']}): "
                              f"{res['message']}")
                if bar is not None:
                    bar.update(1)
    finally:
        if futures and client is not None:
            try:
                client.cancel(futures)
            except Exception:  # noqa: BLE001 - shutting down anyway
                pass
        if own_client and client is not None:
            try:
                client.close()
            except Exception:  # noqa: BLE001
                pass
        if cluster is not None:
            try:
                cluster.close()
            except Exception:  # noqa: BLE001
                pass


def _say(bar, line: str) -> None:
    """One line on stderr (above the progress bar, when there is one)."""
    if bar is not None:
        bar.write(line, file=sys.stderr)
    else:
        sys.stderr.write(line + "\n")


def summary_line(table: SweepTable) -> str | None:
    """The one stderr line of a sweep in which points failed (None when none did)."""
    failed = table.failed
    if not failed:
        return None
    first = "; ".join(f"{r['point']} (exit {r['exit_status']}): {r['message']}" for r in failed[:2])
    more = " ..." if len(failed) > 2 else ""
    return f"{len(failed)} of {len(table)} point(s) failed: {first}{more}"


def text_table(table: SweepTable, keys: Sequence[str]) -> str:
    """A readable table of the rows: point, status, the swept keys and a few figures."""
    cols = ["point", "status", *keys, "n_bodies", "wall_s", "energy_max_rel_drift"]
    extra = [c for c in table.columns if c.endswith(".f_hz") or c in ("p_speed", "s_speed")]
    cols += extra
    cells = [[_fmt(r.get(c)) for c in cols] for r in table.rows]
    width = [max(len(c), *(len(row[j]) for row in cells)) for j, c in enumerate(cols)]
    lines = ["  ".join(f"{c:>{w}}" if j else f"{c:<{w}}" for j, (c, w) in enumerate(zip(cols, width)))]
    for row in cells:
        lines.append("  ".join(f"{c:>{w}}" if j else f"{c:<{w}}" for j, (c, w) in enumerate(zip(row, width))))
    return "\n".join(lines)


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)
