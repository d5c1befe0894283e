"""The run directory: the one module that reads and writes its files.

``tibrick run`` writes, and ``tibrick verify`` and the plot layer read, these
files (the public contract, ``interface.md``).  Every writer writes to a
temporary name in the same directory and :func:`os.replace`\\ s it into place,
so a reader never sees half a file.  N is the number of bodies.

``summary.json``
    One JSON object (``indent=1``, a trailing newline): scene, method,
    precision, arch, n_bodies, n_contacts, n_steps, dt, dt_crit, wall_s,
    body_steps_per_s, energy_initial, energy_final, energy_max_rel_drift,
    dissipated (object: per mechanism, J), and more keys as the simulator adds
    them (t_end, omega_spin, source_body, source_xy, pulse_end, ...).
    :func:`write_summary`, :func:`read_summary`.

``scene.toml``
    The scene as run, overrides applied (``Scene.to_toml()``).
    :func:`write_scene`, :func:`read_scene`.

``energy.csv``
    Header ``t,kinetic_u,kinetic_theta,potential,dissipated,total``
    (:data:`tibrick.vocab.ENERGY_COLUMNS`), one row per energy sample,
    comma separated, ``%.10g``.  ``total`` is the mechanical energy (kinetic +
    potential); ``total + dissipated`` is the balance.  With ground motion a last
    column ``work_base``, the work of the base reactions (J), and the balance is
    ``total + dissipated - work_base`` (constant); the energies are then in the
    total frame (docs/ground.md).
    :func:`write_energy`, :func:`read_energy`.

``probes.csv``
    Header ``t,A.u1,A.u2,A.theta3,B.u1,...`` (three columns per probe, in
    the order of ``[[output.probe]]``), then the accelerations
    ``A.a1,A.a2,A.alpha3,B.a1,...`` (m/s^2, m/s^2, rad/s^2; three more per probe,
    same order, after all the displacement columns), one row per saved step,
    ``%.10g``; only ``t`` (and no rows) without probes.  The acceleration is the
    integrator's a_n = M^-1 f(u_n, w_n) at that step
    (:meth:`tibrick.sim.integrator.Integrator.accelerations`).  Files from before
    the accelerations were added have only the displacement columns; both read.
    :func:`write_probes`, :func:`read_probes`.

``manifest.json``
    What tibrick wrote into the directory: ``{"tibrick": 1, "files": [...]}``,
    the paths relative to the run directory (POSIX separators), sorted.  Every
    writer here adds its file, and :func:`record` adds the pictures (the run's
    PNGs and animation, ``tibrick verify``'s figures).  ``--overwrite``
    (:func:`prepare`) removes exactly these files, so that nothing of the
    previous run is left beside the new one, and leaves every other file alone.
    :func:`record`, :func:`read_manifest`.

``snapshots/t_<seconds>.npz``
    One per snapshot time, ``<seconds>`` in fixed-point notation (never an
    exponent), with the same number of decimals for every snapshot of a run:
    ``tibrick run`` uses :func:`time_decimals` of its dt (``t_0.000400.npz``,
    ``t_0.000700.npz``); without ``decimals`` the time is written to the
    nanosecond with trailing zeros dropped (``t_0.00025.npz``).  The exact time
    is also stored, as the array ``t``.  Arrays ``x``
    (N, 2) body centres (m, relative to the centre of their bounding box),
    ``u`` (N, 3) (u1, u2, theta3), ``v`` (N, 3) their rates, and, from the
    simulator, ``nbr`` (N, S) int the neighbour table (-1: empty slot) and
    ``half`` (N, 3) the body half sizes (spheres: (r, r, r)).
    :func:`write_snapshot`, :func:`list_snapshots`, :func:`read_snapshot`,
    :func:`snapshot_time`.

``strips.npz``
    Strip samples for ``tibrick verify``, written when the scene has an
    ``[analysis]`` section (``strips``, ``strip_width``, ``every``):

    ``t``
        (n_t,) float64, s: the sample times, uniform (every ``analysis.every``
        steps; the record starts at t = 0 or later).
    ``names`` (optional)
        (n_strips,) str: the strip names in order, e.g. ``["horizontal",
        "vertical"]``.  Without it the strips are the prefixes of the ``*_u`` keys.
    ``<name>_x``
        (n_x,) float64, m: position of each sample along the strip, measured from
        the excitation body, ascending, uniform spacing (the body spacing along
        the strip: 2 a1 for a horizontal strip of bricks, one course 2 a2 for a
        vertical one; 2 a for a row of spheres, sqrt(3) a across rows).
    ``<name>_u``
        (n_t, n_x, 3) float64: (u1, u2, theta3) in the global frame (m, m, rad)
        at each sample time and position, the mean over the ``strip_width``
        bodies across the strip at that position (the rows/courses or columns
        nearest the centre line through the excitation body, chosen symmetric
        about it; bodies tied by a half-brick offset share the weight).
    ``<name>_angle_deg`` (optional)
        () float64: the strip's direction, 0 for ``"horizontal"``, 90 for
        ``"vertical"`` (the defaults for those names, :data:`DEFAULT_ANGLES`;
        required for any other).
    ``<name>_width`` (optional)
        () int: the number of bodies averaged across the strip.

    :func:`write_strips`, :func:`read_strips`.

``field.npz``
    The whole field of a doubly periodic run with an ``[analysis]`` section,
    every ``analysis.every`` steps, and what the Bloch check needs to go with
    it (so that post-processing never rebuilds the model): ``t`` (n_t,) s,
    ``x`` (N, 2), ``u`` (n_t, N, 3) (float32 in an f32 run), ``dt`` () the
    integrator's step, ``period`` (2,) (W, H) m, ``nx``, ``ny`` () int the
    bodies per row and rows, ``mass_diag`` (N, 3) (m, m, I33) per body and
    ``xis`` (M, 2) rad/m the allowed Bloch wave vectors
    (:func:`tibrick.geometry.box.allowed_wavevectors`).  Files from before
    ``nx`` .. ``xis`` were added lack those four.
    :func:`write_field`, :func:`read_field`.

``compare_t<seconds>.json`` and ``error_t<seconds>.png``
    Written by ``tibrick compare RUN_PDS RUN_RBSM`` (into RUN_PDS, or ``--out DIR``):
    PDS-FEM against RBSM on the same bodies at one common snapshot time
    (:mod:`tibrick.analysis.compare`, thesis Sec. 5.4, Fig. 5.8).  The JSON object
    (``indent=1``, a trailing newline) holds ``t`` (s), ``runs`` {"pds", "rbsm"}
    (paths), ``dt`` {"pds", "rbsm"} (s), ``same_dt``, ``n_bodies``, ``amplitude`` (m,
    the input amplitude A), ``max_percent``, ``mean_percent``, ``p99_percent`` of
    100 |u_PDS - u_RBSM| / A over the bodies (translations u1, u2 only),
    ``max_body``, ``max_xy`` (m, centre of that body), ``max_distance`` (m, from
    the source), ``source_xy``, ``u_rbsm_max_percent`` (100 max |u_RBSM| / A), and
    more keys as the comparison adds them; the PNG is the map of that error.
    :func:`comparison_name`, :func:`write_comparison`, :func:`read_comparison`.

``energy.png`` and ``probes.png``
    Offscreen time-series figures of every run (:mod:`tibrick.plot.series`): each
    energy and the balance against time, and each probe's u1, u2, theta3.  Written
    by the plot layer, recorded here (:func:`record`); names :data:`ENERGY_PLOT`,
    :data:`PROBES_PLOT`.

``vtk/t_<seconds>.vtu``, ``vtk/triangles_t_<seconds>.vtu`` and ``snapshots.pvd``
    ParaView output of a scene with ``output.vtk = true`` (meshio's VTU writer,
    binary, zlib): one unstructured grid per snapshot, same ``<seconds>`` as the
    snapshot; the meshes are built by :mod:`tibrick.paraview` (what each array
    holds is documented there).  ``snapshots.pvd`` is the VTK collection of the
    time series (``<DataSet timestep= part= name= file=>``; part 0 "bodies", and
    for a PDS-FEM run part 1 "triangles"), paths relative to the run directory.
    :func:`write_vtu`, :func:`read_vtu`, :func:`write_pvd`, :func:`read_pvd`.

``sweep.csv`` and ``sweep.json`` (a sweep directory, not a run directory)
    Written by ``tibrick sweep`` into its ``--out DIR`` beside the points' run
    directories, and listed in that directory's own ``manifest.json``.  CSV: a
    header of column names, one row per point, empty cells for null.  JSON: one
    object (``indent=1``) with ``points`` (one object per row) and the sweep's
    bookkeeping (:mod:`tibrick.sweep`).  :func:`write_sweep`, :func:`read_sweep_csv`,
    :func:`read_sweep_json`.

Readers raise :class:`~tibrick.errors.InputError` (one line naming the file)
for a missing or malformed file.  This module imports neither the simulator nor
the plot layer.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import uuid
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from .errors import InputError
from .vocab import DOFS, ENERGY_COLUMNS, ENERGY_EXTRA, FIELDS, MODELS, STRIPS

__all__ = [
    "SUMMARY_FILE", "SCENE_FILE", "PROBES_FILE", "ENERGY_FILE", "SNAPSHOT_DIR", "STRIPS_FILE",
    "FIELD_FILE", "MANIFEST_FILE", "DEFAULT_ANGLES", "CSV_FMT", "ACCELS",
    "prepare", "check_out_dir", "holds_files", "record", "read_manifest", "remove_recorded",
    "time_decimals", "time_label", "write_summary", "read_summary", "write_scene", "read_scene",
    "write_energy", "read_energy", "write_probes", "read_probes",
    "snapshot_name", "snapshot_time", "write_snapshot", "list_snapshots", "read_snapshot",
    "write_strips", "read_strips", "write_field", "read_field",
    "comparison_name", "error_map_name", "write_comparison", "read_comparison",
    "ENERGY_PLOT", "PROBES_PLOT", "VTK_DIR", "PVD_FILE", "SWEEP_CSV", "SWEEP_JSON",
    "run_complete", "write_figure", "vtu_name", "write_vtu", "read_vtu", "write_pvd", "read_pvd",
    "write_sweep", "read_sweep_csv", "read_sweep_json",
    "CHECKPOINT_DIR", "CHECKPOINT_FILE", "write_checkpoint", "read_checkpoint", "remove_checkpoint",
    "run_status", "remove_stale_temps",
]

SUMMARY_FILE = "summary.json"
SCENE_FILE = "scene.toml"
PROBES_FILE = "probes.csv"
ENERGY_FILE = "energy.csv"
SNAPSHOT_DIR = "snapshots"
STRIPS_FILE = "strips.npz"
FIELD_FILE = "field.npz"
MANIFEST_FILE = "manifest.json"
ENERGY_PLOT = "energy.png"
PROBES_PLOT = "probes.png"
VTK_DIR = "vtk"
CHECKPOINT_DIR = "checkpoint"
CHECKPOINT_FILE = "checkpoint/state.npz"
PVD_FILE = "snapshots.pvd"
SWEEP_CSV = "sweep.csv"
SWEEP_JSON = "sweep.json"
CSV_FMT = "%.10g"
ACCELS = ("a1", "a2", "alpha3")          # probes.csv: the acceleration of each of DOFS, in order
DEFAULT_ANGLES = {"horizontal": 0.0, "vertical": 90.0}
_SNAP_RE = re.compile(r"^t_(.+)\.npz$")


def _fail(path, msg: str) -> InputError:
    return InputError(f"{path}: {msg}")


# ---------------------------------------------------------------------------- atomic writes
def _atomic(path, write: Callable[[Any], None], binary: bool, record_it: bool = True) -> Path:
    """Write through ``write(file)`` to a temporary file next to ``path``, then rename;
    the file goes into the manifest of its run directory (``record_it``; see
    :func:`_run_dir_of`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)   # the umask applies
    try:
        with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="")) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    if record_it:
        record(_run_dir_of(path), path)
    return path


def _atomic_path(path, write: Callable[[Path], None]) -> Path:
    """Like :func:`_atomic`, for writers that want a file name (``write(tmp_path)``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    record(_run_dir_of(path), path)
    return path


def _run_dir_of(path: Path) -> Path:
    """The run directory a written file belongs to (``snapshots/`` and ``vtk/`` files:
    its parent)."""
    parent = path.parent
    return parent.parent if parent.name in (SNAPSHOT_DIR, VTK_DIR, CHECKPOINT_DIR) else parent


def write_figure(path, save: Callable[[Any], None], record: bool = True) -> Path:
    """A picture through ``save(file)`` (e.g. ``lambda f: fig.savefig(f, format="png")``),
    written atomically and added to its run directory's manifest (``record=False``: the
    caller records it, e.g. a drawing process beside the run, :mod:`tibrick.plot.worker`)."""
    return _atomic(path, save, binary=True, record_it=record)


def _write_text(path, text: str) -> Path:
    return _atomic(path, lambda f: f.write(text), binary=False)


def _write_npz(path, arrays: Mapping[str, Any]) -> Path:
    return _atomic(path, lambda f: np.savez(f, **arrays), binary=True)


def _write_csv(path, data: np.ndarray, columns) -> Path:
    def w(f):
        np.savetxt(f, data, delimiter=",", header=",".join(columns), comments="", fmt=CSV_FMT)
    return _atomic(path, w, binary=False)


def _read_csv(path) -> tuple[list[str], np.ndarray]:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise _fail(path, "empty file (expected a header line)")
    cols = lines[0].strip().split(",")
    body = "\n".join(ln for ln in lines[1:] if ln.strip())
    if not body:
        return cols, np.zeros((0, len(cols)))
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise _fail(path, f"cannot read numbers ({exc})") from None
    if data.shape[1] != len(cols):
        raise _fail(path, f"{data.shape[1]} columns, header has {len(cols)}")
    return cols, data


def _np_load(path, what: str):
    path = Path(path)
    try:
        return np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except Exception as exc:                                   # corrupt, not an npz, ...
        raise _fail(path, f"cannot read {what} ({type(exc).__name__}: {exc})") from None


def _file(run_dir_or_file, name: str) -> Path:
    """The file ``name`` of a run directory, or the file itself when given one."""
    p = Path(run_dir_or_file)
    return p if p.is_file() or p.name == name else p / name


# ---------------------------------------------------------------------------- the directory
def holds_files(path) -> bool:
    """Whether a directory holds any file (in any sub-folder); empty folders do not count."""
    p = Path(path)
    if not p.is_dir():
        return False
    return any(not q.is_dir() for q in p.rglob("*"))


def check_out_dir(run_dir, overwrite: bool) -> Path:
    """Refuse a run directory that is a file, or that holds files, unless ``overwrite``."""
    out = Path(run_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f'output dir = "{out}": exists and is not a directory')
    below = next((p for p in out.absolute().parents if p.exists()), None)
    if below is not None and not below.is_dir():
        raise InputError(f'output dir = "{out}": {below} is a file, not a directory; choose another with --out DIR')
    if holds_files(out) and not overwrite:
        raise InputError(f'output dir = "{out}": exists and is not empty; '
                         "pass --overwrite to replace it or --out DIR for another")
    return out


def prepare(run_dir, overwrite: bool = True) -> Path:
    """Make ``run_dir`` ready for a run; nothing is created (the writers make the folders).

    A directory that holds files needs ``overwrite``; then everything tibrick wrote
    there before (the files of :data:`MANIFEST_FILE`, see :func:`remove_recorded`)
    is removed, and the user's own files are left alone.
    """
    out = check_out_dir(run_dir, overwrite)
    if out.is_dir():
        remove_recorded(out)
    return out


def _rel(run_dir: Path, path) -> str | None:
    """``path`` (as any path: absolute or relative to the current directory) relative
    to ``run_dir`` (POSIX), or None when it lies outside."""
    try:
        rel = Path(path).resolve().relative_to(run_dir.resolve())
    except ValueError:
        return None
    return rel.as_posix() if rel.parts else None


def read_manifest(run_dir) -> list[str] | None:
    """The files tibrick wrote into ``run_dir`` (relative POSIX paths), or None
    when there is no (readable) ``manifest.json``."""
    path = Path(run_dir) / MANIFEST_FILE
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    files = d.get("files") if isinstance(d, dict) else None
    if not isinstance(files, list):
        return None
    return [f for f in files if isinstance(f, str)]


def record(run_dir, paths) -> None:
    """Add files (paths inside ``run_dir``, absolute or relative to it) to its manifest."""
    run_dir = Path(run_dir)
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    new = [r for r in (_rel(run_dir, p) for p in paths) if r and r != MANIFEST_FILE]
    if not new:
        return
    listed = read_manifest(run_dir)
    had = listed is not None
    if not had and (run_dir / SUMMARY_FILE).is_file():
        # a finished run of an older tibrick, without a manifest (e.g. verify on it): keep
        # its files in view, so that --overwrite still removes them
        listed = [p.relative_to(run_dir).as_posix() for p in _legacy_files(run_dir)]
    files = set(listed or [])
    if had and files.issuperset(new):
        return
    files.update(new)
    text = json.dumps({"tibrick": 1, "files": sorted(files)}, indent=1) + "\n"
    _atomic(run_dir / MANIFEST_FILE, lambda f: f.write(text), binary=False, record_it=False)


def _legacy_files(run_dir: Path) -> list[Path]:
    """What an older tibrick (without a manifest) wrote: the names of the contract."""
    if not any((run_dir / n).is_file() for n in (SUMMARY_FILE, SCENE_FILE)):
        return []                                  # not a run directory: touch nothing
    out = [run_dir / n for n in (SUMMARY_FILE, SCENE_FILE, PROBES_FILE, ENERGY_FILE, STRIPS_FILE, FIELD_FILE,
                                 "profiles.png")]
    out += sorted((run_dir / SNAPSHOT_DIR).glob("t_*.npz"))
    for f in FIELDS:
        out += sorted(run_dir.glob(f"{f}_t*.png"))
        out += [run_dir / f"{f}.{ext}" for ext in ("mp4", "gif")]
    for strip in STRIPS:
        out += [run_dir / f"dispersion_{strip}_{m}.png" for m in MODELS]
    return [p for p in out if p.is_file()]


def remove_recorded(run_dir) -> list[str]:
    """Remove the files tibrick wrote into ``run_dir`` (those of its manifest; in a
    directory of an older tibrick, which kept none, the file names of the contract),
    the manifest, and the folders this leaves empty; every other file stays.
    Returns the relative paths removed."""
    run_dir = Path(run_dir)
    files = read_manifest(run_dir)
    targets = _legacy_files(run_dir) if files is None else [run_dir / f for f in files]
    removed = []
    for p in targets:
        try:
            p.unlink()
        except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
            continue
        removed.append(p.relative_to(run_dir).as_posix())
    try:
        (run_dir / MANIFEST_FILE).unlink()
    except (FileNotFoundError, NotADirectoryError):      # (none; or run_dir lies below a file)
        pass
    for d in sorted({p.parent for p in targets}, key=lambda q: len(q.parts), reverse=True):
        while d != run_dir and run_dir in d.parents:
            try:
                d.rmdir()                          # only an empty folder goes
            except OSError:
                break
            d = d.parent
    return removed


def run_complete(run_dir) -> bool:
    """Whether ``run_dir`` holds a finished run: ``summary.json`` (written last) is there,
    is listed in the manifest (a directory of an older tibrick without a manifest:
    ``summary.json`` alone), and does not say ``"status": "interrupted"``."""
    return run_status(run_dir) == "complete"


def run_status(run_dir) -> str | None:
    """``"complete"``, ``"interrupted"`` (a ``summary.json`` written on SIGINT / SIGTERM,
    with a checkpoint to resume from), or None: no (listed, readable) summary, e.g. a
    run that is still going, was killed or failed."""
    run_dir = Path(run_dir)
    if not (run_dir / SUMMARY_FILE).is_file():
        return None
    files = read_manifest(run_dir)
    if files is not None and SUMMARY_FILE not in files:
        return None
    try:
        d = json.loads((run_dir / SUMMARY_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    status = d.get("status", "complete") if isinstance(d, dict) else None
    return status if status in ("complete", "interrupted") else None


# ---------------------------------------------------------------------------- checkpoint/
def write_checkpoint(run_dir, arrays: Mapping[str, Any], meta: Mapping) -> Path:
    """``checkpoint/state.npz``: the arrays a run needs to go on (:mod:`tibrick.sim.run`:
    the raw state, the dissipation records, the samples so far, each in its own
    precision, so that a resumed run is bit-identical) and ``meta``, a JSON object
    stored as the string array ``meta`` (step, t, n_steps, dt, the scene's TOML, ...).
    Written atomically: a run killed while writing keeps the previous checkpoint."""
    data = dict(arrays)
    data["meta"] = np.array(json.dumps(meta))
    return _write_npz(Path(run_dir) / CHECKPOINT_FILE, data)


def read_checkpoint(run_dir) -> tuple[dict, dict]:
    """``(arrays, meta)`` of :func:`write_checkpoint`'s file."""
    path = Path(run_dir) / CHECKPOINT_FILE
    if not path.is_file():
        raise _fail(Path(run_dir), f"no {CHECKPOINT_FILE}: nothing to resume from (a run writes one every "
                                   "output.checkpoint_every steps, --checkpoint-every N, and when it is "
                                   "interrupted by Ctrl-C or SIGTERM)")
    with _np_load(path, "the checkpoint") as z:
        d = {k: z[k] for k in z.files}
    try:
        meta = json.loads(str(d.pop("meta")))
    except (KeyError, ValueError) as exc:
        raise _fail(path, f"cannot read the checkpoint ({type(exc).__name__}: {exc})") from None
    return d, meta


_TEMP_RE = re.compile(r"^\..+\.\d+\.[0-9a-f]{8}\.tmp(\.[A-Za-z0-9]+)?$")


def remove_stale_temps(run_dir) -> list[str]:
    """Remove the temporary files of :func:`_atomic` that a killed process left behind
    (``.<name>.<pid>.<8 hex>.tmp``, in the run directory and its folders); they never
    held a finished file.  Returns the relative paths removed."""
    run_dir = Path(run_dir)
    removed = []
    for d in (run_dir, run_dir / SNAPSHOT_DIR, run_dir / VTK_DIR, run_dir / CHECKPOINT_DIR):
        if not d.is_dir():
            continue
        for p in d.iterdir():
            if p.is_file() and _TEMP_RE.match(p.name):
                p.unlink()
                removed.append(p.relative_to(run_dir).as_posix())
    return removed


def remove_checkpoint(run_dir) -> None:
    """Remove ``checkpoint/state.npz`` (and its folder when empty) once the run is complete."""
    run_dir = Path(run_dir)
    path = run_dir / CHECKPOINT_FILE
    try:
        path.unlink()
    except FileNotFoundError:
        return
    try:
        path.parent.rmdir()
    except OSError:
        pass
    files = read_manifest(run_dir)
    if files is not None and CHECKPOINT_FILE in files:
        text = json.dumps({"tibrick": 1, "files": sorted(set(files) - {CHECKPOINT_FILE})}, indent=1) + "\n"
        _atomic(run_dir / MANIFEST_FILE, lambda f: f.write(text), binary=False, record_it=False)


# ---------------------------------------------------------------------------- summary.json
def write_summary(run_dir, summary: Mapping) -> Path:
    """``summary.json``: ``json.dumps(summary, indent=1)`` and a newline."""
    return _write_text(Path(run_dir) / SUMMARY_FILE, json.dumps(summary, indent=1) + "\n")


def read_summary(run_dir) -> dict:
    """The dict of ``summary.json`` (a run directory or the file itself)."""
    path = _file(run_dir, SUMMARY_FILE)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except (OSError, ValueError) as exc:
        raise _fail(path, f"cannot read the run summary ({type(exc).__name__}: {exc})") from None
    if not isinstance(d, dict):
        raise _fail(path, "not a JSON object")
    return d


# ---------------------------------------------------------------------------- scene.toml
def write_scene(run_dir, scene) -> Path:
    """``scene.toml``: a :class:`~tibrick.scene.Scene` (``to_toml()``) or TOML text."""
    text = scene if isinstance(scene, str) else scene.to_toml()
    return _write_text(Path(run_dir) / SCENE_FILE, text)


def read_scene(run_dir):
    """The :class:`~tibrick.scene.Scene` of ``scene.toml`` (the scene as run)."""
    from .scene import load

    p = Path(run_dir)
    path = p / SCENE_FILE if not p.is_file() else p
    if not path.is_file():
        raise _fail(p, f"no {SCENE_FILE} (the scene as run): is this a run directory?")
    return load(path)


# ---------------------------------------------------------------------------- energy.csv
def write_energy(run_dir, energy: Mapping[str, np.ndarray]) -> Path:
    """``energy.csv`` from ``{column: (n_e,)}`` with the columns of ``ENERGY_COLUMNS``, then
    those of ``ENERGY_EXTRA`` that ``energy`` has (``work_base``: ground motion)."""
    cols = ENERGY_COLUMNS + tuple(c for c in ENERGY_EXTRA if c in energy)
    data = np.column_stack([np.asarray(energy[c], float) for c in cols])
    return _write_csv(Path(run_dir) / ENERGY_FILE, data, cols)


def read_energy(run_dir) -> dict[str, np.ndarray]:
    """``{column: (n_e,)}`` of ``energy.csv``, one entry per header column."""
    path = _file(run_dir, ENERGY_FILE)
    cols, data = _read_csv(path)
    missing = [c for c in ENERGY_COLUMNS if c not in cols]
    if missing:
        raise _fail(path, f"no column {missing[0]!r}; expected {','.join(ENERGY_COLUMNS)}")
    return {c: data[:, i].copy() for i, c in enumerate(cols)}


# ---------------------------------------------------------------------------- probes.csv
def write_probes(run_dir, t, probes: Mapping[str, np.ndarray],
                 accelerations: Mapping[str, np.ndarray] | None = None) -> Path:
    """``probes.csv`` from the times ``t`` (n_p,), ``{name: (n_p, 3)}`` (u1, u2, theta3)
    and, optionally, ``{name: (n_p, 3)}`` (a1, a2, alpha3) for the same names (the
    acceleration columns follow all the displacement columns)."""
    accel = dict(accelerations or {})
    if accel and list(accel) != list(probes):
        raise ValueError(f"accelerations for {list(accel)}, probes {list(probes)}: the same names in the same order")
    cols = ["t"] + [f"{n}.{d}" for n in probes for d in DOFS] + [f"{n}.{d}" for n in accel for d in ACCELS]
    if probes:
        data = np.column_stack([np.asarray(t, float)] + [np.asarray(probes[n], float) for n in probes]
                               + [np.asarray(accel[n], float) for n in accel])
    else:
        data = np.zeros((0, 1))
    return _write_csv(Path(run_dir) / PROBES_FILE, data, cols)


def read_probes(run_dir, accelerations: bool = False):
    """``(t (n_p,), {name: (n_p, 3)})`` of ``probes.csv``, probes in file order; with
    ``accelerations``, ``(t, probes, accel)``, ``accel`` ``{name: (n_p, 3)}`` (a1, a2,
    alpha3), empty for a file without acceleration columns."""
    path = _file(run_dir, PROBES_FILE)
    cols, data = _read_csv(path)
    if cols[0] != "t" or (len(cols) - 1) % len(DOFS):
        raise _fail(path, "header must be t followed by <name>.u1,<name>.u2,<name>.theta3 per probe, "
                          "then optionally <name>.a1,<name>.a2,<name>.alpha3 per probe")
    probes, accel = {}, {}
    for k in range(1, len(cols), len(DOFS)):
        names = [c.rsplit(".", 1) for c in cols[k:k + len(DOFS)]]
        suffix = tuple(nd[-1] for nd in names)
        want = ACCELS if (accel or (probes and suffix == ACCELS)) else DOFS
        if any(len(nd) != 2 or nd[0] != names[0][0] for nd in names) or suffix != want:
            kind = "<name>." + ",<name>.".join(want)
            raise _fail(path, f"columns {','.join(cols[k:k + len(DOFS)])}: expected {kind}")
        (accel if want is ACCELS else probes)[names[0][0]] = data[:, k:k + len(DOFS)].copy()
    if accel and list(accel) != list(probes):
        raise _fail(path, f"acceleration columns for {','.join(accel)}: expected one block per probe, "
                          f"in the order {','.join(probes)}")
    t = data[:, 0].copy()
    return (t, probes, accel) if accelerations else (t, probes)


# ---------------------------------------------------------------------------- snapshots
def time_decimals(dt: float) -> int:
    """Decimals of the snapshot names of a run with step ``dt``: enough that two
    steps never share a name (0.9 us -> 7, 8e-6 s -> 6, 1.65e-3 s -> 3)."""
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        return 9
    return int(min(12, max(0, math.ceil(-math.log10(dt) - 1e-9))))


def time_label(t: float, decimals: int | None = None) -> str:
    """``<seconds>`` of a snapshot name: fixed-point, ``decimals`` places (None: to
    the nanosecond, trailing zeros dropped)."""
    if decimals is None:
        text = f"{t:.9f}".rstrip("0").rstrip(".")
        return text or "0"
    return f"{t:.{int(decimals)}f}"


def snapshot_name(t: float, decimals: int | None = None) -> str:
    """``t_<seconds>.npz`` (see :func:`time_label`)."""
    return f"t_{time_label(t, decimals)}.npz"


def snapshot_time(path) -> float | None:
    """Seconds from a ``t_<seconds>.npz`` name (None when the name does not say)."""
    m = _SNAP_RE.match(Path(path).name)
    if not m:
        return None
    try:
        return float(m.group(1))
    except ValueError:
        return None


def write_snapshot(run_dir, t: float, x, u, v, *, nbr=None, half=None, decimals: int | None = None,
                   **extra) -> Path:
    """``snapshots/t_<seconds>.npz`` (``decimals``: :func:`snapshot_name`) with ``t`` () s,
    ``x`` (N, 2), ``u`` (N, 3), ``v`` (N, 3) and, when given, ``nbr`` (N, S), ``half``
    (N, 3) and any ``extra`` arrays."""
    arrays = {"t": np.float64(t), "x": x, "u": u, "v": v}
    if nbr is not None:
        arrays["nbr"] = nbr
    if half is not None:
        arrays["half"] = half
    arrays.update(extra)
    return _write_npz(Path(run_dir) / SNAPSHOT_DIR / snapshot_name(t, decimals), arrays)


def list_snapshots(run_dir_or_npz) -> list[tuple[float | None, Path]]:
    """[(t, path)] of the snapshot files of a run directory (sorted by t), of a
    ``snapshots/`` folder, or of one file.

    Raises FileNotFoundError when a directory holds no ``t_<seconds>.npz``."""
    p = Path(run_dir_or_npz)
    if p.is_file():
        return [(snapshot_time(p), p)]
    d = p / SNAPSHOT_DIR if (p / SNAPSHOT_DIR).is_dir() else p
    files = sorted(d.glob("t_*.npz"))
    out = [(snapshot_time(f), f) for f in files]
    if not out:
        raise FileNotFoundError(f"{p}: no {SNAPSHOT_DIR}/t_<seconds>.npz files")
    return sorted(out, key=lambda tf: (tf[0] is None, tf[0] or 0.0))


def read_snapshot(path) -> dict:
    """{"x", "u", "v", "t", ...} of one snapshot file (extra arrays kept; ``t`` in s
    from an array ``t`` if present, else from the name, else None)."""
    with _np_load(path, "the snapshot") as z:
        d = {k: z[k] for k in z.files}
    if "t" in d:
        d["t"] = float(np.asarray(d["t"]).reshape(-1)[0])
    else:
        d["t"] = snapshot_time(path)
    return d


# ---------------------------------------------------------------------------- strips.npz
def write_strips(run_dir, t, strips: Mapping[str, Mapping[str, Any]]) -> Path:
    """``strips.npz`` from the times ``t`` (n_t,) and ``{name: {"x": (n_x,), "u": (n_t, n_x, 3),
    "angle_deg": optional, "width": optional}}``; the angle defaults to
    :data:`DEFAULT_ANGLES` (0 horizontal, 90 otherwise)."""
    arrs: dict[str, Any] = {"t": np.asarray(t), "names": np.array(list(strips))}
    for name, s in strips.items():
        arrs[f"{name}_x"] = s["x"]
        arrs[f"{name}_u"] = s["u"]
        angle = s.get("angle_deg")
        arrs[f"{name}_angle_deg"] = float(angle if angle is not None else DEFAULT_ANGLES.get(name, 90.0))
        if s.get("width") is not None:
            arrs[f"{name}_width"] = int(s["width"])
    return _write_npz(Path(run_dir) / STRIPS_FILE, arrs)


def read_strips(run_dir_or_file) -> dict:
    """Read and check the format of ``strips.npz`` (a run directory or the file).

    Returns ``{"t": (n_t,), "strips": {name: {"x": (n_x,), "u": (n_t, n_x, 3),
    "angle_deg": float, "width": int | None}}}``, strips in file order (float64).
    Raises InputError (one line) for a missing, unreadable or malformed file:
    no ``t``, no strips, a missing ``<name>_x`` / ``<name>_u``, shapes that do
    not agree, non-finite values, or no angle for a strip without a default.
    """
    path = _file(run_dir_or_file, STRIPS_FILE)
    with _np_load(path, "strip samples") as npz:
        keys = set(npz.files)
        if "t" not in keys:
            raise _fail(path, "no array 't' (the sample times, s)")
        t = np.asarray(npz["t"], float).ravel()
        if "names" in keys:
            names = [str(n) for n in np.atleast_1d(npz["names"])]
        else:
            names = sorted(k[:-2] for k in keys if k.endswith("_u"))
        if not names:
            raise _fail(path, "no strips (expected arrays '<name>_x' and '<name>_u')")
        out = {}
        for name in names:
            for suffix in ("_x", "_u"):
                if name + suffix not in keys:
                    raise _fail(path, f"strip {name!r}: no array '{name}{suffix}'")
            x = np.asarray(npz[name + "_x"], float).ravel()
            u = np.asarray(npz[name + "_u"], float)
            if u.shape != (len(t), len(x), 3):
                raise _fail(path, f"'{name}_u' has shape {u.shape}; expected (n_t, n_x, 3) = "
                                  f"({len(t)}, {len(x)}, 3)")
            if not np.all(np.isfinite(u)):
                raise _fail(path, f"'{name}_u' contains non-finite values")
            if name + "_angle_deg" in keys:
                angle = float(np.asarray(npz[name + "_angle_deg"]).ravel()[0])
            elif name in DEFAULT_ANGLES:
                angle = DEFAULT_ANGLES[name]
            else:
                raise _fail(path, f"strip {name!r}: no '{name}_angle_deg' (its direction, degrees)")
            width = int(np.asarray(npz[name + "_width"]).ravel()[0]) if name + "_width" in keys else None
            out[name] = {"x": x, "u": u, "angle_deg": angle, "width": width}
    return {"t": t, "strips": out}


# ---------------------------------------------------------------------------- field.npz
_FIELD_REQUIRED = ("t", "x", "u", "dt", "period")


def write_field(run_dir, field: Mapping[str, Any]) -> Path:
    """``field.npz`` from ``{"t", "x", "u", "dt", "period", "nx", "ny", "mass_diag", "xis"}``
    (shapes in the module docstring; more arrays are kept)."""
    missing = [k for k in _FIELD_REQUIRED if k not in field]
    if missing:
        raise ValueError(f"field.npz needs {', '.join(missing)}")
    return _write_npz(Path(run_dir) / FIELD_FILE, dict(field))


def read_field(run_dir_or_file) -> dict:
    """The arrays of ``field.npz`` (a run directory or the file): ``dt`` as float,
    ``nx`` / ``ny`` as int; ``nx``, ``ny``, ``mass_diag``, ``xis`` absent in old files."""
    path = _file(run_dir_or_file, FIELD_FILE)
    with _np_load(path, "the periodic field") as z:
        d = {k: z[k] for k in z.files}
    missing = [k for k in _FIELD_REQUIRED if k not in d]
    if missing:
        raise _fail(path, f"no array {missing[0]!r}")
    d["dt"] = float(np.asarray(d["dt"]).reshape(-1)[0])
    for k in ("nx", "ny"):
        if k in d:
            d[k] = int(np.asarray(d[k]).reshape(-1)[0])
    if d["u"].ndim != 3 or d["u"].shape[0] != len(d["t"]) or d["u"].shape[1:] != (len(d["x"]), 3):
        raise _fail(path, f"'u' has shape {d['u'].shape}; expected (n_t, N, 3) = "
                          f"({len(d['t'])}, {len(d['x'])}, 3)")
    return d


# ---------------------------------------------------------------------------- compare_t<seconds>.json
def comparison_name(t: float) -> str:
    """``compare_t<seconds>.json``, ``<seconds>`` as ``f"{t:.6g}"`` (the snapshot's)."""
    return f"compare_t{t:.6g}.json"


def error_map_name(t: float) -> str:
    """``error_t<seconds>.png``: the error map beside :func:`comparison_name`."""
    return f"error_t{t:.6g}.png"


def write_comparison(out_dir, t: float, result: Mapping) -> Path:
    """``<out_dir>/compare_t<seconds>.json`` from a JSON-able dict (keys in the module
    docstring): ``json.dumps(result, indent=1)`` and a newline."""
    return _write_text(Path(out_dir) / comparison_name(t), json.dumps(result, indent=1) + "\n")


def read_comparison(path) -> dict:
    """The dict of one ``compare_t<seconds>.json`` file."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except (OSError, ValueError) as exc:
        raise _fail(path, f"cannot read the comparison ({type(exc).__name__}: {exc})") from None
    if not isinstance(d, dict) or "max_percent" not in d:
        raise _fail(path, "not a comparison (expected a JSON object with max_percent)")
    return d


# ---------------------------------------------------------------------------- ParaView: vtk/*.vtu, snapshots.pvd
#: the parts of a run's .pvd collection: the bodies, and a PDS-FEM run's triangles
VTU_PARTS = {"bodies": 0, "triangles": 1}


def vtu_name(t: float, decimals: int | None = None, part: str = "bodies") -> str:
    """``t_<seconds>.vtu`` (part "bodies") or ``triangles_t_<seconds>.vtu``: the
    snapshot's ``<seconds>`` (:func:`time_label`)."""
    if part not in VTU_PARTS:
        raise ValueError(f"part {part!r}; allowed: {', '.join(VTU_PARTS)}")
    stem = f"t_{time_label(t, decimals)}"
    return f"{stem}.vtu" if part == "bodies" else f"{part}_{stem}.vtu"


def write_vtu(run_dir, t: float, mesh: Mapping[str, Any], *, decimals: int | None = None,
              part: str = "bodies") -> Path:
    """``vtk/<vtu_name>`` from ``mesh`` = {"points": (P, 3), "cells": [(type, (C, k) int)],
    "point_data": {name: (P,) or (P, 3)}, "cell_data": {name: [one array per cell block]}}
    (meshio's names: "polygon", "triangle", "vertex"), binary and zlib-compressed."""
    import meshio

    m = meshio.Mesh(np.asarray(mesh["points"]), [(k, np.asarray(c)) for k, c in mesh["cells"]],
                    point_data=dict(mesh.get("point_data") or {}),
                    cell_data={k: [np.asarray(a) for a in v] for k, v in (mesh.get("cell_data") or {}).items()})
    path = Path(run_dir) / VTK_DIR / vtu_name(t, decimals, part)
    return _atomic_path(path, lambda tmp: meshio.write(tmp, m, file_format="vtu", binary=True,
                                                       compression="zlib"))


def read_vtu(path) -> dict:
    """``{"points", "cells": [(type, array)], "point_data", "cell_data"}`` of one .vtu file."""
    import meshio

    path = Path(path)
    if not path.is_file():
        raise _fail(path, "no such file")
    try:
        m = meshio.read(path, file_format="vtu")
    except Exception as exc:                                   # corrupt, not a vtu, ...
        raise _fail(path, f"cannot read the VTU file ({type(exc).__name__}: {exc})") from None
    return {"points": m.points, "cells": [(b.type, b.data) for b in m.cells],
            "point_data": dict(m.point_data), "cell_data": {k: list(v) for k, v in m.cell_data.items()}}


def write_pvd(run_dir, datasets) -> Path:
    """``snapshots.pvd``: the VTK collection of ``datasets``, an iterable of
    ``(t, part, path)`` (part "bodies" or "triangles"; ``path`` of the .vtu, inside
    ``run_dir``), sorted by time and part."""
    run_dir = Path(run_dir)
    rows = []
    for t, part, path in datasets:
        rel = _rel(run_dir, path)            # path: absolute, or relative to the current directory
        if rel is None:
            raise ValueError(f"{path}: not inside {run_dir}")
        rows.append((float(t), VTU_PARTS[part], part, rel))
    rows.sort()
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for t, k, part, rel in rows:
        lines.append(f'    <DataSet timestep="{t!r}" group="" part="{k}" name="{part}" file="{rel}"/>')
    lines += ["  </Collection>", "</VTKFile>"]
    return _write_text(run_dir / PVD_FILE, "\n".join(lines) + "\n")


def read_pvd(run_dir_or_file) -> list[dict]:
    """``[{"t", "part", "name", "file"}]`` of ``snapshots.pvd`` (``file``: the .vtu's path)."""
    import xml.etree.ElementTree as ET

    path = _file(run_dir_or_file, PVD_FILE)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except (OSError, ET.ParseError) as exc:
        raise _fail(path, f"cannot read the collection ({exc})") from None
    out = []
    for ds in root.iter("DataSet"):
        try:
            out.append({"t": float(ds.get("timestep")), "part": int(ds.get("part", 0)),
                        "name": ds.get("name"), "file": path.parent / ds.get("file")})
        except (TypeError, ValueError):
            raise _fail(path, f"malformed DataSet {ds.attrib}") from None
    return out


# ---------------------------------------------------------------------------- sweep.csv, sweep.json
def _csv_cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, np.floating):
        return _csv_cell(float(v))
    return str(v)


def write_sweep(out_dir, columns, rows, document: Mapping) -> tuple[Path, Path]:
    """``sweep.csv`` (``columns``, one line per dict of ``rows``; null as an empty cell)
    and ``sweep.json`` (``document``, which holds the rows as ``points``) in ``out_dir``."""
    out_dir = Path(out_dir)

    def w(f):
        wr = csv.writer(f, lineterminator="\n")
        wr.writerow(list(columns))
        for r in rows:
            wr.writerow([_csv_cell(r.get(c)) for c in columns])
    p_csv = _atomic(out_dir / SWEEP_CSV, w, binary=False)
    p_json = _write_text(out_dir / SWEEP_JSON, json.dumps(document, indent=1, allow_nan=False) + "\n")
    return p_csv, p_json


def _csv_value(text: str):
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def read_sweep_csv(out_dir_or_file) -> tuple[list[str], list[dict]]:
    """``(columns, rows)`` of ``sweep.csv``: numbers as int or float, empty cells None."""
    path = _file(out_dir_or_file, SWEEP_CSV)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    reader = csv.reader(io.StringIO(text))
    try:
        columns = next(reader)
    except StopIteration:
        raise _fail(path, "empty file (expected a header line)") from None
    rows = []
    for line in reader:
        if len(line) != len(columns):
            raise _fail(path, f"a row of {len(line)} cells, header has {len(columns)}")
        rows.append({c: _csv_value(v) for c, v in zip(columns, line)})
    return columns, rows


def read_sweep_json(out_dir_or_file) -> dict:
    """The dict of ``sweep.json``."""
    path = _file(out_dir_or_file, SWEEP_JSON)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except (OSError, ValueError) as exc:
        raise _fail(path, f"cannot read the sweep table ({type(exc).__name__}: {exc})") from None
    if not isinstance(d, dict) or "points" not in d:
        raise _fail(path, "not a sweep table (expected a JSON object with points)")
    return d
