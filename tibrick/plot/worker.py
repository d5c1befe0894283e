"""Drawing processes beside a run: matplotlib is imported while the run goes on.

Importing matplotlib and drawing a run's first figure costs about 0.5 to 0.7 s on this
project's machine (the import, the font cache, the first text layout), and each of the
two time-series figures 0.15 to 0.2 s more: a third of a warm ``tibrick run`` of the
ch. 4 wall.  ``tibrick run`` therefore starts two workers (:func:`start`) before it
imports the simulator: one fresh interpreter, which imports :mod:`tibrick.plot.series`
and draws a small figure into memory while the parent builds the model, compiles and
steps, then forks the second worker (where ``os.fork`` exists: the second worker's
import and warm-up cost no CPU of their own, 1.2 to 1.4 s of the 2-vCPU machine's in
each short run, measured) and waits on its stdin.  The forked worker reads its jobs
from a pipe of its own, which the parent made at the start and the first worker passed
on.  The workers run at nice 19: on the CPU they take only what the run leaves
(measured, at the default priority two workers' imports slowed the parent's own
imports by 0.3 s).  At the end the parent writes its data files, then hands
``energy.png`` to one worker and ``probes.png`` to the other and waits for both, then
the snapshots' field maps, half of the snapshots to each
(:meth:`PlotWorker.render_snapshots`: matplotlib and scipy.spatial are then never
imported in the run's own process, and two snapshots are drawn at once; a run without
snapshots starts its workers without scipy.spatial, ``start(maps=False)``, so that
their warm-up is done before a short run ends); the workers write their files without
touching the run's manifest, and the parent records them (one writer of the manifest
at a time).

Jobs and answers are pickles with an 8-byte length in front, on a worker's stdin and
stdout.  ``tibrick run`` starts its workers before it reads its scene (``start(maps=None)``)
and then tells the first one whether the run draws field maps, ``("maps", bool)``, its
first message (:meth:`PlotWorker.maps`), which it reads once its matplotlib is imported.
An answer is ``("ok", value)`` or ``("error", kind, args)``; an ``OSError`` (a full disk)
is raised again in the parent as the same ``OSError``, so a failed write gives the same
exit 2 line as without the workers.  A worker that cannot start, dies or
answers nonsense is not an error of the run: the parent draws that figure in-process.
"""
from __future__ import annotations

import gc
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
from pathlib import Path

from ..vocab import STRAIN_FIELDS

_ROOT = str(Path(__file__).resolve().parent.parent.parent)    # the folder that holds the tibrick package
_LEN = struct.Struct("<Q")
# set to "0" to draw in the run's own process (no worker)
ENV = "TIBRICK_PLOT_WORKER"
# the worker's argument when the run will draw field maps (start(maps=True))
MAPS_FLAG = "--maps"
# the worker's argument when the run says so later (start(maps=None), PlotWorker.maps)
MAPS_LATER_FLAG = "--maps=later"
# the worker's argument "--fork=R,W;R,W": after its warm-up it forks one worker per pair,
# which reads its jobs from descriptor R and writes its answers to W
FORK_FLAG = "--fork="


def _send(stream, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_LEN.pack(len(data)) + data)
    stream.flush()


def _recv(stream):
    head = stream.read(_LEN.size)
    if len(head) < _LEN.size:
        raise EOFError("the drawing worker closed its pipe")
    (n,) = _LEN.unpack(head)
    data = stream.read(n)
    if len(data) < n:
        raise EOFError("the drawing worker closed its pipe")
    return pickle.loads(data)


class Forked:
    """The parent's handle on a forked worker (a child of the first worker, not of the
    run): the ``subprocess.Popen`` methods :class:`PlotWorker` uses, on its two pipes.
    The worker's first answer is its process id (:meth:`kill` needs it)."""

    def __init__(self, jobs_fd: int, answers_fd: int):
        self.stdin = os.fdopen(jobs_fd, "wb")
        self.stdout = self
        self._answers = os.fdopen(answers_fd, "rb")
        self.pid = None
        self.returncode = None

    def _hello(self) -> bool:
        """Read the worker's process id once (False: it has gone without one)."""
        if self.pid is None and self.returncode is None:
            try:
                self.pid = int(_recv(self._answers))
            except (OSError, EOFError, pickle.PickleError, TypeError, ValueError):
                self.returncode = -1
        return self.pid is not None

    def read(self, n: int) -> bytes:
        """Its answers (after the process id), for :func:`_recv`."""
        return self._answers.read(n) if self._hello() else b""

    def poll(self):
        """None while it may be alive (a dead one shows when its pipe breaks), else -1."""
        if self.returncode is None and self.pid is not None:
            try:
                os.kill(self.pid, 0)
            except ProcessLookupError:
                self.returncode = -1
            except OSError:
                pass
        return self.returncode

    def wait(self, timeout=None):
        """Until its answer pipe closes (the worker has exited)."""
        fd = self._answers.fileno()
        while self.returncode is None:
            ready, _, _ = select.select([fd], [], [], timeout)
            if not ready:
                raise subprocess.TimeoutExpired("tibrick.plot.worker (forked)", timeout)
            if not os.read(fd, 1 << 16):
                self.returncode = 0
        return self.returncode

    def kill(self) -> None:
        if self._hello() and self.poll() is None:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except OSError:
                pass

    def close(self) -> None:
        self._answers.close()


class PlotWorker:
    """The parent's handle on the drawing processes: :meth:`render_run_series` (the
    same arguments as :func:`tibrick.plot.series.render_run_series`), :meth:`close`."""

    def __init__(self, procs: list[subprocess.Popen], maps_pending: bool = False):
        self.procs = list(procs)
        self._maps_pending = bool(maps_pending)      # started with maps=None, not told yet

    @property
    def proc(self):
        """The first process (None once closed)."""
        return self.procs[0] if self.procs else None

    def _dispatch(self, jobs: list, procs: list) -> tuple[list, OSError | None]:
        """Each job ``(name, args, kwargs, here)`` to its process (``procs[k]``; None: no
        process), side by side; returns the answers in job order and the first OSError a
        worker reported (its job gives no answer).  A job whose process has gone, or that
        failed there otherwise, runs here (``here(*args, **kwargs)``), where it raises as
        it would."""
        if self._maps_pending:                        # (never told: the warm-up waits for it)
            self.maps(True)
        sent = []
        for (name, a, kw, _), proc in zip(jobs, procs):
            if proc is not None and proc.poll() is None:
                try:
                    _send(proc.stdin, (name, a, kw))
                    sent.append(proc)
                    continue
                except (OSError, pickle.PickleError, TypeError, AttributeError):
                    pass
            sent.append(None)
        answers, error = [], None
        for (_, a, kw, here), proc in zip(jobs, sent):
            answer = None
            if proc is not None:
                try:
                    answer = _recv(proc.stdout)
                except (OSError, EOFError, pickle.PickleError):
                    answer = None
            if answer is not None and answer[0] == "ok":
                answers.append(answer[1])
            elif answer is not None and answer[1] == "OSError":
                error = error or OSError(*answer[2])
            else:                       # no worker, or it failed otherwise: run here
                answers.append(here(*a, **kw))
        return answers, error

    def render_run_series(self, run_dir, *args, **kwargs) -> list[str]:
        """Draw ``energy.png`` and ``probes.png``, one per process, side by side (with
        one process, both there in turn); the parent adds them to the manifest.  A
        drawing whose process has gone is drawn here."""
        from .. import rundir
        from . import series

        jobs = [(name, a, {**kw, "record": False}, getattr(series, name))
                for name, a, kw in series.run_series_jobs(run_dir, *args, **kwargs)]
        procs = [self.procs[k % len(self.procs)] if self.procs else None for k in range(len(jobs))]
        paths, error = self._dispatch(jobs, procs)
        if paths:
            rundir.record(run_dir, paths)
        if error is not None:
            raise error
        return paths

    def render_snapshots(self, run_dir, fields, lm=None, *, details: list | None = None, **kwargs) -> list[str]:
        """The field maps of a run's snapshots (:func:`tibrick.plot.maps.render_snapshot`
        with the same arguments), the snapshots split into consecutive runs, one per live
        process, drawn side by side; the paths in snapshot order, then field order, as
        drawn in-process, and ``details`` extended in that order.  The parent records
        them in the manifest.  A share whose process has gone or failed is drawn here."""
        from .. import rundir

        files = [str(f) for _, f in rundir.list_snapshots(run_dir)]
        live = [p for p in self.procs if p.poll() is None][:len(files)]
        kw = {**kwargs, "fields": list(fields), "lm": lm}
        if not any(f in STRAIN_FIELDS for f in kw["fields"]):
            kw.pop("nbr", None)     # only the strain fields read it (N x 6 ints: not worth a pickle)
        jobs = [("render_snapshots", (share, kw), {}, _render_snapshots) for share in _split(files, len(live))]
        answers, error = self._dispatch(jobs, live + [None] * (len(jobs) - len(live)))
        if error is not None:
            raise error
        paths = []
        for got, dets in answers:
            paths += got
            if details is not None:
                details.extend(dets)
        return paths

    def maps(self, flag: bool) -> None:
        """Tell processes started with ``start(maps=None)`` whether the run draws field
        maps (its first message; a forked process has the answer of the one it is forked
        from).  A process that has gone is left alone: its jobs are drawn here."""
        if not self._maps_pending:
            return
        self._maps_pending = False
        for proc in self.procs:
            if isinstance(proc, Forked):
                continue
            try:
                _send(proc.stdin, ("maps", bool(flag)))
            except (OSError, ValueError, AttributeError):
                pass

    def kill(self) -> None:
        """Stop the processes at once (an error ended the run: no drawing is wanted, and
        a warm-up still going would hold :meth:`close` up to its end)."""
        for proc in self.procs:
            try:
                proc.kill()
            except OSError:
                pass

    def close(self, wait: bool = True) -> None:
        """End the processes: each sees the end of its jobs and exits.  ``wait``: until
        they have (else this process leaves before them: ``tibrick run`` at its end, where
        the wait was 8 to 16 ms of the run's last ones, measured, and nothing is left for
        them to do but exit)."""
        procs, self.procs = self.procs, []
        for proc in procs:
            try:
                proc.stdin.close()
            except OSError:                 # it died: its pipe is broken
                pass
        for proc in procs:
            if wait:
                try:
                    proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            if proc.stdout is not None:         # (a Forked is its own stdout)
                try:
                    proc.stdout.close()
                except OSError:
                    pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _split(items: list, n: int) -> list[list]:
    """``items`` in ``n`` consecutive runs of sizes differing by at most one (none empty
    unless ``items`` is)."""
    n = max(1, min(n, len(items)))
    q, r = divmod(len(items), n)
    out, i = [], 0
    for k in range(n):
        j = i + q + (1 if k < r else 0)
        out.append(items[i:j])
        i = j
    return out


def _render_snapshots(files: list, kw: dict) -> tuple[list[str], list[dict]]:
    """The maps of these snapshot files: (paths, details), in file order, then field order."""
    from .maps import render_snapshot

    paths, details = [], []
    for f in files:
        paths += render_snapshot(f, details=details, **kw)
    return paths, details


#: drawing processes: energy.png and probes.png are drawn side by side, and so are the
#: snapshots' field maps (half of the snapshots each)
PROCESSES = 2


def start(n: int = PROCESSES, maps: bool | None = True) -> PlotWorker | None:
    """Start ``n`` drawing processes (None when ``TIBRICK_PLOT_WORKER=0`` or none starts).
    ``maps``: the run will draw field maps, so the workers' warm-up imports what they
    need (scipy.spatial: 0.45 s of import, which a short run without snapshots would
    otherwise wait for at its end, the workers running at nice 19 beside it); None: the
    run says so later (:meth:`PlotWorker.maps`, before their matplotlib is imported), so
    that they start before the run has read its scene."""
    if os.environ.get(ENV, "1").strip() == "0":
        return None
    n = int(os.environ.get("TIBRICK_PLOT_PROCS", n))
    env = dict(os.environ)
    env["PYTHONPATH"] = _ROOT + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"                  # drawing needs no BLAS threads (and a fork then copies none)
    argv = [sys.executable, "-m", "tibrick.plot.worker",
            *([MAPS_LATER_FLAG] if maps is None else [MAPS_FLAG] if maps else [])]
    if n > 1 and FORKS:
        try:
            return _start_forking(n, argv, env, maps is None)
        except OSError:
            pass
    procs = []
    for _ in range(n):
        try:
            procs.append(_popen(argv, env))
        except OSError:
            break
    return PlotWorker(procs, maps is None) if procs else None


#: whether the second worker is forked from the first (else each is a fresh interpreter)
FORKS = hasattr(os, "fork") and sys.platform != "win32"


def _popen(argv: list, env: dict, pass_fds=()) -> subprocess.Popen:
    return subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            env=env, close_fds=True, pass_fds=pass_fds)


def _start_forking(n: int, argv: list, env: dict, maps_pending: bool = False) -> PlotWorker:
    """One fresh worker, which forks ``n - 1`` more after its warm-up, each on a pair of
    pipes made here (the worker's ends passed to it, then closed here)."""
    pairs, theirs = [], []
    try:
        for _ in range(n - 1):
            jr, jw = os.pipe()
            ar, aw = os.pipe()
            pairs.append((jw, ar))
            theirs += [jr, aw]
        spec = ";".join(f"{theirs[2 * k]},{theirs[2 * k + 1]}" for k in range(n - 1))
        first = _popen(argv + [FORK_FLAG + spec], env, pass_fds=theirs)
    except OSError:
        for fd in theirs + [fd for pair in pairs for fd in pair]:
            os.close(fd)
        raise
    for fd in theirs:
        os.close(fd)
    return PlotWorker([first] + [Forked(jw, ar) for jw, ar in pairs], maps_pending)


def _warm_up(maps=True) -> None:
    """Import what drawing needs and draw a small figure into memory (fonts, text layout);
    ``maps``: scipy.spatial too (the field maps' rasters and neighbour tables); a callable:
    asked once matplotlib is imported (:func:`serve`: the run's message)."""
    import io

    from .maps import _mpl      # the field maps' module (the time series use it too)

    _, Figure, Canvas = _mpl()
    if callable(maps):
        maps = maps()
    if maps:
        from ..analysis import fields

        fields.kdtree()

    fig = Figure(figsize=(3, 2), dpi=50)
    Canvas(fig)
    ax = fig.subplots(2, 1, sharex=True)[0]
    ax.plot([0, 1], [0, 1], ".-", label="x")
    ax.legend(fontsize=8)
    ax.set_title("warm-up")
    fig.tight_layout()
    fig.savefig(io.BytesIO(), format="png")


def _fork(forks: list[tuple[int, int]]) -> tuple | None:
    """Fork one worker per (jobs, answers) descriptor pair; in a forked worker, its
    streams (its process id sent first), else None.  Each process keeps only its own
    pipes' descriptors, so that each sees the end of its jobs when the run closes them."""
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)       # the forked workers need no reaping
    for k, (jr, aw) in enumerate(forks):
        try:
            pid = os.fork()
        except OSError:                 # the run's jobs for it then break its pipe: drawn there
            pid = -1
        if pid == 0:
            signal.signal(signal.SIGCHLD, signal.SIG_DFL)
            for j, pair in enumerate(forks):
                if j != k:
                    for fd in pair:
                        _close(fd)
            null = os.open(os.devnull, os.O_RDWR)
            os.dup2(null, 0)            # not the first worker's pipes
            os.dup2(null, 1)
            os.close(null)
            stdout = os.fdopen(aw, "wb")
            _send(stdout, os.getpid())
            return os.fdopen(jr, "rb"), stdout
        for fd in (jr, aw):
            _close(fd)
    return None


def _maps_message(stdin) -> bool:
    """The run's ``("maps", bool)`` (:meth:`PlotWorker.maps`); its pipe closed or anything
    else: True (the warm-up then does all it may need)."""
    try:
        msg = _recv(stdin)
    except (OSError, EOFError, pickle.PickleError):
        return True
    return bool(msg[1]) if isinstance(msg, tuple) and len(msg) == 2 and msg[0] == "maps" else True


def _close(fd: int) -> None:
    try:
        os.close(fd)
    except OSError:
        pass


def serve(stdin=None, stdout=None, maps: bool | None = True, forks=(), pause_gc: bool = False) -> None:
    """The worker's loop: jobs from stdin until it closes (``maps``: :func:`_warm_up`'s;
    None: the first message on stdin says, ``("maps", bool)``, read once matplotlib is
    imported, :meth:`PlotWorker.maps`); ``forks``: the (jobs, answers) descriptors of the
    workers to fork after the warm-up (:func:`_fork`), each of which then runs this loop
    on its own pipes.  ``pause_gc`` (the worker process): no garbage collection during
    the warm-up, whose imports and figures live as long as the worker, then those objects
    frozen (``gc.freeze``) and the collector on again: the collections took 53 to 72 ms of
    its 0.85 to 1.0 s warm-up (measured)."""
    stdin = stdin or sys.stdin.buffer
    stdout = stdout or sys.stdout.buffer
    paused = pause_gc and gc.isenabled()
    if paused:
        gc.disable()
    try:
        from . import series

        _warm_up(maps if maps is not None else lambda: _maps_message(stdin))
        series.prepare_run_series()     # before the fork: every worker has them
    finally:
        if paused:
            gc.freeze()
            gc.enable()
    if forks:
        mine = _fork(list(forks))
        if mine is not None:
            stdin, stdout = mine
    jobs = {"render_energy": series.render_energy, "render_probes": series.render_probes,
            "render_snapshots": _render_snapshots}
    while True:
        try:
            name, args, kwargs = _recv(stdin)
        except EOFError:
            return
        try:
            answer = ("ok", jobs[name](*args, **kwargs))
        except OSError as exc:
            answer = ("error", "OSError", (exc.errno, exc.strerror, exc.filename))
        except Exception as exc:                    # noqa: BLE001 - reported to the parent, which redraws
            answer = ("error", type(exc).__name__, (str(exc),))
        _send(stdout, answer)


if __name__ == "__main__":
    try:
        os.nice(19)         # the run's own process (and its stepping threads) come first
    except OSError:
        pass
    spec = next((a[len(FORK_FLAG):] for a in sys.argv[1:] if a.startswith(FORK_FLAG)), "")
    serve(maps=None if MAPS_LATER_FLAG in sys.argv[1:] else MAPS_FLAG in sys.argv[1:],
          forks=[tuple(int(fd) for fd in pair.split(",")) for pair in spec.split(";") if pair], pause_gc=True)
    sys.stdout.flush()
    os._exit(0)             # no interpreter shutdown (0.2 s with matplotlib loaded): the parent waits on it
