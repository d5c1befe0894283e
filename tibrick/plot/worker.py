"""A drawing process beside a run: matplotlib is imported while the run goes on.

Importing matplotlib and drawing a run's first figure costs about 0.5 to 0.7 s on this
project's machine (the import, the font cache, the first text layout): a third of a
warm ``tibrick run`` of the ch. 4 wall.  ``tibrick run`` therefore starts a worker (a
fresh interpreter, :func:`start`) before it imports the simulator; the worker imports
:mod:`tibrick.plot.series` and draws a small figure into memory while the parent builds
the model, compiles and steps, then waits on its stdin.  At the end the parent writes
its data files first, then hands the worker the series to draw and waits for it, so the
two processes never write the run directory (or its manifest) at the same time.

Jobs and answers are pickles with an 8-byte length in front, on the worker's stdin and
stdout.  An answer is ``("ok", value)`` or ``("error", kind, args)``; an ``OSError``
(a full disk) is raised again in the parent as the same ``OSError``, so a failed write
gives the same exit 2 line as without the worker.  A worker that cannot start, dies or
answers nonsense is not an error of the run: the parent draws in-process instead.
"""
from __future__ import annotations

import os
import pickle
import struct
import subprocess
import sys
from pathlib import Path

_ROOT = str(Path(__file__).resolve().parent.parent.parent)    # the folder that holds the tibrick package
_LEN = struct.Struct("<Q")
# set to "0" to draw in the run's own process (no worker)
ENV = "TIBRICK_PLOT_WORKER"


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


class PlotWorker:
    """The parent's handle: :meth:`render_run_series` (the same arguments as
    :func:`tibrick.plot.series.render_run_series`), :meth:`close`."""

    def __init__(self, proc: subprocess.Popen):
        self.proc = proc

    def render_run_series(self, *args, **kwargs) -> list[str]:
        """Draw ``energy.png`` and ``probes.png`` in the worker (in this process if the
        worker has gone)."""
        from .series import render_run_series

        if self.proc is None or self.proc.poll() is not None:
            return render_run_series(*args, **kwargs)
        try:
            _send(self.proc.stdin, ("render_run_series", args, kwargs))
            answer = _recv(self.proc.stdout)
        except (OSError, EOFError, pickle.PickleError):
            self.close()
            return render_run_series(*args, **kwargs)
        if answer[0] == "ok":
            return answer[1]
        _, kind, exc_args = answer
        if kind == "OSError":
            raise OSError(*exc_args)
        self.close()                    # anything else: draw here, where it raises as it would have
        return render_run_series(*args, **kwargs)

    def close(self) -> None:
        proc, self.proc = self.proc, None
        if proc is None:
            return
        try:
            proc.stdin.close()
        except OSError:                 # it died: its pipe is broken
            pass
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if proc.stdout is not None:
            try:
                proc.stdout.close()
            except OSError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def start() -> PlotWorker | None:
    """Start a worker (None when ``TIBRICK_PLOT_WORKER=0`` or it cannot start)."""
    if os.environ.get(ENV, "1").strip() == "0":
        return None
    env = dict(os.environ)
    env["PYTHONPATH"] = _ROOT + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    try:
        proc = subprocess.Popen([sys.executable, "-m", "tibrick.plot.worker"], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, close_fds=True)
    except OSError:
        return None
    return PlotWorker(proc)


def _warm_up() -> None:
    """Import what drawing needs and draw a small figure into memory (fonts, text layout)."""
    import io

    from .maps import _mpl

    _, Figure, Canvas = _mpl()
    fig = Figure(figsize=(3, 2), dpi=50)
    Canvas(fig)
    ax = fig.subplots(2, 1, sharex=True)[0]
    ax.plot([0, 1], [0, 1], ".-", label="x")
    ax.legend(fontsize=8)
    ax.set_title("warm-up")
    fig.tight_layout()
    fig.savefig(io.BytesIO(), format="png")


def serve(stdin=None, stdout=None) -> None:
    """The worker's loop: jobs from stdin until it closes."""
    stdin = stdin or sys.stdin.buffer
    stdout = stdout or sys.stdout.buffer
    from . import series

    _warm_up()
    jobs = {"render_run_series": series.render_run_series}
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
    serve()
    sys.stdout.flush()
    os._exit(0)             # no interpreter shutdown (0.2 s with matplotlib loaded): the parent waits on it
