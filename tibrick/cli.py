"""The ``tibrick`` command line: run, sweep, speeds, dispersion, estimate, verify, bench.

Exit status: 0 success; 1 internal error; 2 bad input (scene, option, value);
3 numerical failure; 4 ``tibrick verify``: a check failed; 5 ``tibrick sweep``: some
points failed; 130 interrupted (143 terminated by SIGTERM: a sweep, or a run, which
first writes a checkpoint).
Every failure prints exactly one line on stderr and no traceback.  Standard
output holds only what a command is asked for (with ``--json`` exactly the JSON
document, with ``run --quiet`` exactly one line); progress, warnings and
errors go to stderr.  The modules doing the work are imported inside each command, so
``tibrick --help`` and the analytical commands never import Taichi.
"""
from __future__ import annotations

import argparse
import contextlib
import gc
import importlib
import json
import math
import os
import sys
import warnings
from pathlib import Path
from typing import Any, Sequence

from .errors import InputError, Interrupted, NumericalError, PlausibilityWarning, TibrickError
from .vocab import ARCHS, DISPERSION_MODELS, MODELS, PRECISIONS

__all__ = ["main", "build_parser"]

DEFAULT_ANGLES = "0,45,90"
#: exit status of ``tibrick verify`` when a check fails (a row FAIL)
VERIFY_FAILED = 4


class _UsageError(Exception):
    """argparse's complaints, turned into one line and exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # noqa: D401 - argparse API
        raise _UsageError(f"{self.prog}: error: {message} (see {self.prog} --help)")


# --------------------------------------------------------------------------
# helpers

def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


def _jsonable(obj):
    """numpy scalars/arrays, tuples, paths -> plain JSON types; NaN/inf -> null."""
    try:
        import numpy as np
    except ImportError:  # pragma: no cover - numpy is a dependency
        np = None
    if np is not None:
        if isinstance(obj, np.ndarray):
            return _jsonable(obj.tolist())
        if isinstance(obj, np.generic):
            return _jsonable(obj.item())
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "to_dict"):
        return _jsonable(obj.to_dict())
    return str(obj)


def _print_json(obj) -> None:
    print(json.dumps(_jsonable(obj), allow_nan=False))


def _angle_value(a: float):
    """0.0 -> 0 in JSON (as in the contract), 22.5 stays 22.5."""
    return int(a) if float(a).is_integer() else float(a)


def _numbers(text: str, option: str, cmd: str, *, lo: float | None = None, unit: str = "") -> list[float]:
    """``"1,5,10"`` -> [1.0, 5.0, 10.0]; one-line InputError naming the option otherwise."""
    items = [t.strip() for t in str(text).split(",")]
    allowed = "a comma-separated list of numbers" + (f" >= {lo:g}" if lo is not None else "")
    allowed += f" ({unit})" if unit else ""
    if not items or any(t == "" for t in items):
        raise InputError(f'{option} = "{text}": must be {allowed}, e.g. 1,5,10')
    out = []
    for t in items:
        try:
            v = float(t)
        except ValueError:
            raise InputError(f'{option} = "{text}": "{t}" is not a number; '
                             f"must be {allowed}") from None
        if not math.isfinite(v) or (lo is not None and v < lo):
            raise InputError(f'{option} = "{text}": {t} is out of range; '
                             f"must be {allowed}")
        out.append(v)
    return out


def _number(text: str, option: str, cmd: str, unit: str = "") -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise InputError(f'{option} = "{text}": must be a finite number'
                         + (f" ({unit})" if unit else ""))
    return v


def _import(modname: str, what: str, cmd: str):
    """Import a module that another part of tibrick provides, or say it is missing.  The
    command's modules are then loaded: the garbage collector paused by :func:`console`
    starts again (:func:`_resume_gc`)."""
    try:
        return importlib.import_module(modname)
    except ModuleNotFoundError as exc:
        if exc.name and (exc.name == modname or modname.startswith(exc.name + ".")):
            raise InputError(f"{what} is not installed in this build "
                             f"(no module {modname})") from None
        raise
    finally:
        _resume_gc()


# whether console() paused the garbage collector for the command's imports
_gc_paused = False
# whether the process leaves right after the command (console(): no interpreter teardown);
# the drawing processes are then not waited for (PlotWorker.close)
_leaving = False


def _pause_gc() -> None:
    """No garbage collection while the command's modules load (:func:`console`).
    Importing numpy, Taichi and the simulator makes objects that live as long as the
    process, and the collector, run every 700 of them, went through them again and again:
    about 140 collections, 33 to 43 ms of a warm ``tibrick run`` of the ch. 4 wall on the
    project's 2-vCPU machine, and 5 ms with this (measured with ``gc.callbacks``)."""
    global _gc_paused
    if gc.isenabled():
        gc.disable()
        _gc_paused = True


def _resume_gc() -> None:
    """After the imports (:func:`_import`): what they made is moved out of the collector's
    sight (``gc.freeze``: those objects are never collected, as modules are not), and
    the collector runs again, on what the command makes."""
    global _gc_paused
    if _gc_paused:
        _gc_paused = False
        gc.freeze()
        gc.enable()


def _load_scene(args, check: bool = True):
    """The scene of SCENE and --set; ``check``: warn about implausible values
    (``tibrick run`` leaves that to the simulator, which also checks the points)."""
    from .scene import load
    scene = load(args.scene, args.set or ())
    if check:
        from . import plausible
        plausible.warn(plausible.scene_problems(scene))
    return scene


def _lattice(scene, cmd: str):
    continuum = _import("tibrick.theory.continuum", "the analytical toolkit", cmd)
    return continuum, continuum.LatticeModel.from_scene(scene)


def _fmt_num(v, width=12) -> str:
    if v is None:
        return f"{'-':>{width}}"
    return f"{v:>{width}.6g}"


def _print_mapping(d, indent: int = 0) -> None:
    """A readable, nested listing of a result dict."""
    pad = "  " * indent
    for k, v in d.items():
        if isinstance(v, dict):
            print(f"{pad}{k}:")
            _print_mapping(v, indent + 1)
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            print(f"{pad}{k}:")
            keys = list(dict.fromkeys(key for row in v for key in row))
            print(pad + "  " + "  ".join(f"{key:>12}" for key in keys))
            for row in v:
                cells = []
                for key in keys:
                    x = row.get(key)
                    cells.append(_fmt_num(x) if isinstance(x, (int, float)) and not isinstance(x, bool)
                                 else f"{str(x):>12}")
                print(pad + "  " + "  ".join(cells))
        elif isinstance(v, float):
            print(f"{pad}{k}: {v:.6g}")
        else:
            print(f"{pad}{k}: {v}")


# --------------------------------------------------------------------------
# commands

def cmd_speeds(args) -> int:
    angles = _numbers(args.angles, "--angles", "speeds", unit="degrees")
    scene = _load_scene(args)
    _, lm = _lattice(scene, "speeds")
    sp = lm.speeds(angles)
    result = {
        "omega_spin": float(lm.omega_spin),
        "speeds": [{"angle_deg": _angle_value(a), "p": float(p), "s": float(s)}
                   for a, p, s in zip(angles, sp["p"], sp["s"])],
    }
    if args.json:
        _print_json(result)
        return 0
    print(f"{scene.name} ({scene.wall.pattern}): long-wave speeds")
    print(f"omega_spin = {result['omega_spin']:.6g} rad/s")
    print(f"{'angle_deg':>10}  {'p (m/s)':>12}  {'s (m/s)':>12}")
    for row in result["speeds"]:
        print(f"{row['angle_deg']:>10g}  {row['p']:>12.6g}  {row['s']:>12.6g}")
    return 0


def cmd_dispersion(args) -> int:
    angle = _number(args.angle, "--angle", "dispersion", "degrees")
    xi = _numbers(args.xi, "--xi", "dispersion", lo=0.0, unit="rad/m")
    scene = _load_scene(args)
    continuum, lm = _lattice(scene, "dispersion")
    omega = lm.omega_polar(xi, angle, args.model)
    rows = [[float(w) for w in row] for row in omega]
    rows = [sorted(r) for r in rows]
    result = {"model": args.model, "angle_deg": _angle_value(angle), "xi": xi, "omega": rows}
    plot = None
    if args.plot:
        plot = Path(args.plot)
        if plot.suffix.lower() != ".png":
            raise InputError(f'--plot = "{args.plot}": must be a file name ending in .png')
        try:
            plot.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f'--plot = "{args.plot}": cannot create its folder: '
                             f"{exc.strerror or exc}") from None
        zone = getattr(lm, "xi_zone_edge", None)
        xi_max = max(xi) if xi else None
        if zone is not None:
            xi_max = max(xi_max or 0.0, float(zone(angle)))
        # PDS is drawn beside CFSTE (its energy) and CFIS (the RBSM lattice) when asked for,
        # or when the scene runs PDS-FEM
        pds_plot = args.model == "pds" or getattr(scene, "method", "rbsm") == "pds"
        models = ("cfste", "cfis", "pds") if pds_plot else MODELS
        try:
            from .plot.dispersion import plot_dispersion

            plot_dispersion(lm, angle, str(plot), xi_max=xi_max, models=models)
        except OSError as exc:
            raise InputError(f'--plot = "{args.plot}": cannot write: '
                             f"{exc.strerror or exc}") from None
    if args.json:
        if plot is not None:
            result["plot"] = str(plot)
        _print_json(result)
        return 0
    scale = getattr(lm, "xi_scale", None)
    a = float(scale(angle)) if scale is not None else None
    print(f"{scene.name} ({scene.wall.pattern}): {args.model.upper()} dispersion at {angle:g} deg"
          + (f", xi*a with a = {a:.6g} m" if a is not None else ""))
    head = f"{'xi (rad/m)':>12}" + (f"  {'xi*a':>10}" if a is not None else "")
    print(head + "".join(f"  {'omega_' + str(i + 1) + ' (rad/s)':>18}" for i in range(3)))
    for x, row in zip(xi, rows):
        line = f"{x:>12.6g}" + (f"  {x * a:>10.4g}" if a is not None else "")
        print(line + "".join(f"  {w:>18.6g}" for w in row))
    if plot is not None:
        print(plot)
    return 0


def cmd_estimate(args) -> int:
    scene = _load_scene(args)
    _, lm = _lattice(scene, "estimate")
    est = _import("tibrick.theory.estimate", "the analytical toolkit", "estimate")
    data = est.read_speeds_csv(args.speeds)
    from . import plausible
    plausible.warn(plausible.speed_data_problems(data, lm))
    res = est.fit_kh(lm, data)
    d = res.to_dict() if hasattr(res, "to_dict") else dict(res)
    if args.json:
        _print_json(d)
        return 0
    unit = "N/m" if scene.is_spheres else "N/m^3"
    print(f"{scene.name} ({scene.wall.pattern}): k and h from {args.speeds}")
    for key in ("k", "h"):
        line = f"{key} = {d[key]:.6g} {unit}"
        if d.get(f"{key}_std") is not None:
            line += f"  (std {d[f'{key}_std']:.3g}"
            ci = d.get(f"{key}_ci95")
            line += f", 95% CI {ci[0]:.4g} .. {ci[1]:.4g})" if ci else ")"
        print(line)
    rest = {k: v for k, v in d.items() if k not in ("k", "h", "k_std", "h_std", "k_ci95", "h_ci95")
            and v not in (None, "")}
    _print_mapping(rest)
    return 0


def cmd_run(args) -> int:
    if args.resume is not None:
        return _cmd_resume(args)
    if args.scene is None:
        raise _UsageError("tibrick run: error: the following arguments are required: SCENE (or --resume RUN_DIR) "
                          "(see tibrick run --help)")
    if args.checkpoint_every is not None and args.checkpoint_every < 0:
        raise InputError(f"--checkpoint-every {args.checkpoint_every}: must be an integer >= 0 "
                         "(steps between checkpoints; 0: none)")
    _one_blas_thread()
    # the drawing processes first (matplotlib loads there meanwhile), before this process
    # reads its scene and imports numpy (rundir): their warm-up, which on the ch. 4 wall
    # ends about when stepping starts, starts about 0.1 s sooner (measured); whether they
    # will draw field maps is said once the scene is read
    with _plot_worker(maps=None) as plots:
        scene = _load_scene(args, check=False)
        updates = {}
        if args.precision:
            updates["scene"] = {"precision": args.precision}
        output = {}
        if args.out:
            output["dir"] = args.out
        if args.checkpoint_every is not None:
            output["checkpoint_every"] = args.checkpoint_every
        if output:
            updates["output"] = output
        if updates:
            scene = scene.replace(**updates)
        if plots is not None:
            plots.maps(bool(scene.output.snapshots))
        from . import rundir, runtime

        out = rundir.check_out_dir(scene.output.dir, args.overwrite)
        sim = _import("tibrick.sim.run", "the simulator", "run")
        extra = {"force": True} if args.force else {}
        with runtime.stdout_to_stderr():           # stdout: the JSON or the run directory, nothing else
            summary = sim.run_scene(scene, out_dir=str(out), arch=args.arch or "auto", precision=scene.precision,
                                    overwrite=args.overwrite, quiet=args.quiet, plots=plots, **extra)
    return _run_output(args, summary, out)


def _one_blas_thread() -> None:
    """A run's process does no BLAS work worth a thread (Taichi steps with its own threads):
    ``OPENBLAS_NUM_THREADS=1`` unless the environment says otherwise, before numpy loads
    OpenBLAS.  Its second thread spun for 0.1 s of CPU after numpy's import (perf, the
    project's 2-vCPU machine), on the core the drawing processes' warm-up needs (they run
    at nice 19).  No effect once numpy is imported (``main`` called in-process)."""
    if "numpy" not in sys.modules:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


@contextlib.contextmanager
def _plot_worker(maps: bool | None = True):
    """:mod:`tibrick.plot.worker`'s drawing processes for the run (None: draw in-process);
    ``maps``: the run draws field maps (:func:`tibrick.plot.worker.start`).  An error in
    the block kills them: its one line comes out without waiting for their warm-up."""
    from .plot import worker

    w = worker.start(maps=maps)
    try:
        yield w
    except BaseException:
        if w is not None:               # an error: no drawing to wait for
            w.kill()
        raise
    finally:
        if w is not None:
            w.close(wait=not _leaving)


def _cmd_resume(args) -> int:
    """``tibrick run --resume RUN_DIR``: the scene, the options and the state are the checkpoint's."""
    given = [name for name, v in (("SCENE", args.scene), ("--set", args.set), ("--out", args.out),
                                  ("--precision", args.precision), ("--overwrite", args.overwrite),
                                  ("--checkpoint-every", args.checkpoint_every), ("--force", args.force))
             if v not in (None, False, [])]
    if given:
        raise InputError(f"--resume {args.resume}: {', '.join(given)} cannot be given with --resume: the run goes on "
                         f"with the scene and options of {Path(args.resume) / 'scene.toml'} and its checkpoint")
    _one_blas_thread()
    from . import runtime

    with _plot_worker(maps=True) as plots:
        sim = _import("tibrick.sim.run", "the simulator", "run")
        with runtime.stdout_to_stderr():
            summary = sim.resume(args.resume, arch=args.arch, quiet=args.quiet, handle_signals=True,
                                 plots=plots).summary
    return _run_output(args, summary, Path(args.resume))


def _run_output(args, summary, out) -> int:
    if args.json:
        _print_json(summary)
        return 0
    if not args.quiet and isinstance(summary, dict):
        keys = ("method", "precision", "arch", "n_bodies", "n_contacts", "n_steps", "t_end", "dt", "dt_crit",
                "wall_s", "body_steps_per_s", "energy_max_rel_drift")
        shown = {k: summary[k] for k in keys if k in summary}
        if summary.get("dt_note"):
            shown["dt"] = f"{summary['dt']:.6g} ({summary['dt_note']})"
        if shown.get("energy_max_rel_drift", 0) is None and summary.get("energy_drift_note"):
            shown["energy_max_rel_drift"] = summary["energy_drift_note"]
        _print_mapping(shown)
    print(out)
    return 0


def cmd_sweep(args) -> int:
    """``tibrick sweep``: the points on Dask (:mod:`tibrick.sweep`); exit 5 when some failed."""
    import signal

    sweep = _import("tibrick.sweep", "the sweep module", "sweep")
    axes = sweep.parse_axes(args.axes or [])
    def on_term(signum, frame):               # SIGTERM: as Ctrl-C, the table is written first
        raise sweep.Terminated

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        table = sweep.run(args.scene, axes=axes, out=args.out, workers=args.workers, scheduler=args.scheduler,
                          overrides=args.set or (), arch=args.arch, precision=args.precision,
                          threads=args.threads, overwrite=args.overwrite,
                          progress=not args.quiet, dashboard=args.dashboard)
    except sweep.Terminated:
        _err("tibrick sweep: terminated; the finished points are in "
             f"{Path(args.out) / 'sweep.csv'}, and a rerun goes on from there")
        return sweep.TERMINATED
    finally:
        signal.signal(signal.SIGTERM, old)
    if args.json:
        _print_json(table.document)
    elif not args.quiet:
        print(sweep.text_table(table, [k for a in axes for k in a.keys]))
    line = sweep.summary_line(table)
    if line:
        _err(f"tibrick sweep: {line}")
    if not args.json:
        print(Path(args.out) / "sweep.csv")
    return table.exit_status


def cmd_verify(args) -> int:
    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise InputError(f'RUN_DIR = "{args.run_dir}": no such run directory '
                         "(give a folder written by tibrick run)")
    mod = _import("tibrick.analysis.verify", "the verification module", "verify")
    result = mod.verify_run(str(run_dir))
    result.setdefault("periodic", None)
    if args.json:
        _print_json(result)
    else:
        print(_verify_text(result))
    failed = _verify_failures(result)
    if failed:
        _err(f"tibrick verify: FAILED: {len(failed)} check(s): {'; '.join(failed[:4])}"
             + (" ..." if len(failed) > 4 else ""))
        return VERIFY_FAILED
    return 0


def _verdict(row: dict) -> str:
    """PASS, FAIL or n/a (nothing to judge, e.g. no ridge of that branch in the strip)."""
    ok = row.get("passed")
    return "n/a" if ok is None else ("PASS" if ok else "FAIL")


def _verify_failures(result: dict) -> list[str]:
    out = []
    for r in result.get("dispersion", []):
        if r.get("passed") is False:
            out.append(f"{r['strip']} {r['model']} {r['branch']}")
    for r in result.get("wavefronts") or []:
        if r.get("passed") is False:
            out.append(f"{r['wave']}-front {r['section']}")
    per = result.get("periodic")
    if per and per.get("passed") is False:
        out.append("periodic Bloch check")
    return out


def _verify_text(result: dict) -> str:
    """The verification as tables: dispersion per strip/model/branch, fronts, periodic;
    a PASS / FAIL column, and n/a where a row has nothing to judge."""
    tol = result.get("tol", 0.02)
    ref = result.get("reference", "cfis")
    lines = [f"{result.get('run_dir', '')}: double-FFT dispersion of a {result.get('method', 'rbsm').upper()} "
             f"run, ridges near {ref.upper()} (median relative error; "
             f"xi*a_i up to which it stays under {tol:.0%}, measured and from the theory)",
             f"{'strip':>11} {'model':>6} {'branch':>6} {'median_err':>11} {'xi_a_valid':>10} {'theory':>7} "
             f"{'bins':>5}  result"]
    for r in result.get("dispersion", []):
        med = r.get("median_rel_err")
        med_s = "-" if med is None or med != med else f"{med:.3%}"
        xv = r.get("xi_a_valid_max")
        xv_s = "-" if xv is None or xv != xv else f"{xv:.3f}"
        th = r.get("xi_a_valid_theory")
        th_s = "-" if th is None or th != th else f"{th:.3f}"
        lines.append(f"{r['strip']:>11} {r['model']:>6} {r['branch']:>6} {med_s:>11} {xv_s:>10} {th_s:>7} "
                     f"{r.get('n_bins', 0):>5}  {_verdict(r)}")
    fronts = result.get("wavefronts") or []
    if fronts:
        lines.append("wavefronts (crest speed between the first and last snapshot)")
        lines.append(f"{'wave':>5} {'section':>8} {'angle':>6} {'measured':>10} {'predicted':>10} {'error':>8}"
                     f"  result")
        notes = []
        for r in fronts:
            band = r.get("predicted_band")
            mark = " *" if band else ""
            lines.append(f"{r['wave']:>5} {r['section']:>8} {r['angle_deg']:>6g} {r['measured']:>10.2f} "
                         f"{r['predicted']:>10.2f} {r['rel_err']:>8.2%}  {_verdict(r)}{mark}")
            if r.get("note"):
                notes.append(("  * " if band else "    ") + f"{r['section']}: {r['note']}")
        lines.extend(notes)
    per = result.get("periodic")
    if per:
        lines.append(f"periodic supercell: {per['n_modes']} Bloch modes at {per['n_wavevectors']} wave vectors "
                     f"against {per.get('model', 'cfis').upper()}: max error {per['max_rel_err']:.2e}, "
                     f"median {per['median_rel_err']:.2e}, "
                     f"{per['n_within_tol']} within {per['tol']:.1%}: {'PASS' if per['passed'] else 'FAIL'}")
    for f in result.get("figures", []):
        lines.append(f"figure: {f}")
    n_fail = len(_verify_failures(result))
    lines.append("result: " + ("PASS: every check passed" if not n_fail else f"FAIL: {n_fail} check(s) failed"))
    return "\n".join(lines)


def cmd_compare(args) -> int:
    t = None if args.time is None else _number(args.time, "--time", "compare", "s")
    amp = None if args.amplitude is None else _number(args.amplitude, "--amplitude", "compare", "m")
    mod = _import("tibrick.analysis.compare", "the comparison module", "compare")
    cmp = mod.compare_runs(args.run_pds, args.run_rbsm, t=t, amplitude=amp)
    info = mod.write_outputs(cmp, args.out)
    if args.json:
        _print_json(info)
    else:
        print(mod.text(info))
    return 0


def cmd_bench(args) -> int:
    mod = _import("tibrick.bench", "the benchmark module", "bench")
    result = mod.run_bench()
    if args.json:
        _print_json(result)
    else:
        _print_mapping(_jsonable(result))
    return 0


# --------------------------------------------------------------------------
# parser

def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = _Parser(prog="tibrick",
                description="Rigid-body-spring wave simulation of brick walls and sphere packings, "
                            "checked against lattice wave theory.",
                epilog="Exit status: 0 success, 1 internal error, 2 bad input, 3 numerical failure, "
                       "4 verification failed (tibrick verify), 5 some points failed (tibrick sweep), 130 interrupted.")
    p.add_argument("--version", action="version", version=f"tibrick {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    def scene_args(sp):
        sp.add_argument("scene", metavar="SCENE", help="scene file (TOML)")
        sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scene key, e.g. --set mortar.k=3.1e11 (repeatable)")

    sp = sub.add_parser("run", help="simulate a scene and write the run directory",
                        epilog="Exit status: 0 done, 2 bad input (or a full disk), 3 numerical failure (a dt above "
                               "dt_crit, or the watchdog caught a blow-up: the last good state is left in "
                               "RUN_DIR/snapshots/), 130 interrupted (Ctrl-C), 143 terminated (SIGTERM): both "
                               "write a checkpoint first, and --resume RUN_DIR goes on.")
    sp.add_argument("scene", metavar="SCENE", nargs="?", help="scene file (TOML); not with --resume")
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scene key, e.g. --set mortar.k=3.1e11 (repeatable)")
    sp.add_argument("--out", metavar="DIR", help="run directory (default: output.dir of the scene)")
    sp.add_argument("--arch", choices=ARCHS, default=None,
                    help="Taichi backend (default auto; with --resume the checkpoint's)")
    sp.add_argument("--checkpoint-every", type=int, metavar="N",
                    help="write RUN_DIR/checkpoint/state.npz every N steps (default: output.checkpoint_every, "
                         "0: only when interrupted)")
    sp.add_argument("--resume", metavar="RUN_DIR",
                    help="go on with the killed or interrupted run in RUN_DIR from its checkpoint")
    sp.add_argument("--force", action="store_true",
                    help="run a time.dt above dt_crit anyway (a warning; the watchdog stops the blow-up): "
                         "for testing")
    sp.add_argument("--precision", choices=PRECISIONS, help="override scene.precision")
    sp.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    sp.add_argument("--quiet", action="store_true", help="no progress output; print only the run directory")
    sp.add_argument("--json", action="store_true", help="print summary.json's content")
    sp.set_defaults(func=cmd_run)

    sp = sub.add_parser("sweep", help="run a scene over a grid of overrides on Dask (a local cluster by "
                                      "default); DIR/sweep.csv, DIR/sweep.json",
                        epilog="Exit status: 0 every point ran, 2 bad input (before anything runs), "
                               "5 some points failed (the count on stderr and in sweep.json), 130 interrupted, "
                               "143 terminated (SIGTERM); a rerun skips the finished points.")
    scene_args(sp)
    sp.add_argument("--grid", dest="axes", action="append", type=lambda s: ("grid", s), metavar="KEY=V1,V2,...",
                    help="one axis of the product: the values of one scene key (repeatable)")
    sp.add_argument("--zip", dest="axes", action="append", type=lambda s: ("zip", s), metavar="KEY=V1,V2,...",
                    help="keys that change together (repeatable, same number of values each): one more axis")
    sp.add_argument("--out", required=True, metavar="DIR", help="the sweep directory: one run directory per point")
    sp.add_argument("--workers", type=int, metavar="N",
                    help="local Dask worker processes, single-threaded (default: one per point, at most the CPU "
                         "count)")
    sp.add_argument("--scheduler", metavar="ADDRESS",
                    help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (dask-jobqueue, dask-ssh, ...)")
    sp.add_argument("--dashboard", nargs="?", const="127.0.0.1:8787", metavar="ADDRESS",
                    help="serve the local cluster's Dask dashboard (default off; ADDRESS default 127.0.0.1:8787)")
    sp.add_argument("--threads", type=int, default=1, metavar="N", help="Taichi CPU threads per point (default 1)")
    sp.add_argument("--arch", choices=ARCHS, default="auto", help="Taichi backend of each point (default auto)")
    sp.add_argument("--precision", choices=PRECISIONS, help="override scene.precision")
    sp.add_argument("--overwrite", action="store_true",
                    help="rerun points whose directory holds a finished run of another scene")
    sp.add_argument("--quiet", action="store_true", help="no progress bar or table; print only DIR/sweep.csv")
    sp.add_argument("--json", action="store_true", help="print sweep.json's content")
    sp.set_defaults(func=cmd_sweep)

    sp = sub.add_parser("speeds", help="long-wave p and s speeds per angle, and omega_spin")
    scene_args(sp)
    sp.add_argument("--angles", default=DEFAULT_ANGLES, metavar="A1,A2,...",
                    help=f"propagation angles in degrees from the bed joints (default {DEFAULT_ANGLES})")
    sp.add_argument("--json", action="store_true", help="print JSON")
    sp.set_defaults(func=cmd_speeds)

    sp = sub.add_parser("dispersion", help="omega of all three branches at wavenumbers xi")
    scene_args(sp)
    sp.add_argument("--model", required=True, choices=DISPERSION_MODELS,
                    help="continuum form gec, cfste or cfis, or pds: the Bloch dispersion of the "
                         "PDS-FEM system")
    sp.add_argument("--angle", required=True, metavar="DEG", help="propagation angle in degrees")
    sp.add_argument("--xi", required=True, metavar="X1,X2,...", help="wavenumbers in rad/m, >= 0")
    sp.add_argument("--plot", metavar="PNG",
                    help="also draw omega against xi*a for the three continuum forms (with "
                         "--model pds or a PDS scene: CFSTE, CFIS and PDS) over the first "
                         "Brillouin zone (further if --xi goes further)")
    sp.add_argument("--json", action="store_true", help="print JSON")
    sp.set_defaults(func=cmd_dispersion)

    sp = sub.add_parser("estimate", help="k and h from measured speeds")
    scene_args(sp)
    sp.add_argument("--speeds", required=True, metavar="CSV",
                    help="CSV with header angle_deg,speed,wave (wave p or s)")
    sp.add_argument("--json", action="store_true", help="print JSON")
    sp.set_defaults(func=cmd_estimate)

    sp = sub.add_parser("verify", help="wavefronts and double-FFT dispersion against the continuum")
    sp.add_argument("run_dir", metavar="RUN_DIR", help="a directory written by tibrick run")
    sp.add_argument("--json", action="store_true", help="print JSON")
    sp.set_defaults(func=cmd_verify)

    sp = sub.add_parser("compare", help="error map |u_PDS - u_RBSM| / A of a PDS-FEM run against an RBSM run "
                                        "of the same scene (thesis Fig. 5.8)")
    sp.add_argument("run_pds", metavar="RUN_PDS", help="a run directory of scene.method = \"pds\"")
    sp.add_argument("run_rbsm", metavar="RUN_RBSM", help="a run directory of the same scene with \"rbsm\"")
    sp.add_argument("--time", metavar="T", help="snapshot time in s (default: the latest both runs have)")
    sp.add_argument("--amplitude", metavar="A", help="input amplitude in m (default: the scene's u1/u2 pulse)")
    sp.add_argument("--out", metavar="DIR", help="where compare_t<seconds>.json and error_t<seconds>.png go "
                                                 "(default RUN_PDS)")
    sp.add_argument("--json", action="store_true", help="print JSON")
    sp.set_defaults(func=cmd_compare)

    sp = sub.add_parser("bench", help="performance table against the baselines")
    sp.add_argument("--json", action="store_true", help="print JSON")
    sp.set_defaults(func=cmd_bench)
    return p


_NUMBER_OPTIONS = ("--angles", "--xi", "--angle")


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--xi -1,2`` would read as an option to argparse: make it ``--xi=-1,2``."""
    out = []
    i = 0
    while i < len(argv):
        a = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if (a in _NUMBER_OPTIONS and nxt is not None and nxt.startswith("-")
                and len(nxt) > 1 and (nxt[1].isdigit() or nxt[1] == ".")):
            out.append(f"{a}={nxt}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def _one_line_warning(message, category, filename, lineno, line=None):
    if issubclass(category, PlausibilityWarning):
        return f"tibrick: warning: {_one_line(message)}\n"
    return f"tibrick: warning: {category.__name__}: {_one_line(message)}\n"


def console() -> None:
    """The ``tibrick`` command and ``python -m tibrick``: :func:`main`, then a quick exit.
    The garbage collector waits until the command's modules are imported
    (:func:`_pause_gc`).  Taichi is shut down first (its offline cache written,
    :func:`tibrick.runtime.finalize`), and the interpreter's teardown, 0.1 s after a run
    (measured), is skipped."""
    global _leaving
    _pause_gc()
    _leaving = True
    rc = main()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):       # a closed pipe: nothing more to say
        pass
    if "tibrick.runtime" in sys.modules:
        try:
            sys.modules["tibrick.runtime"].finalize()
        except Exception:               # noqa: BLE001 - leave the normal way, which finalises it
            sys.exit(rc)
    os._exit(rc)


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (``argv``: default ``sys.argv[1:]``); returns the exit status."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    argv = list(sys.argv[1:] if argv is None else argv)
    old_format = warnings.formatwarning
    warnings.formatwarning = _one_line_warning
    prog = "tibrick"
    try:
        args = build_parser().parse_args(_join_negative_values(argv))
        prog = f"tibrick {args.command}"
        return int(args.func(args) or 0)
    except _UsageError as exc:
        _err(_one_line(exc))
        return 2
    except SystemExit as exc:       # --help / --version
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 2)
    except InputError as exc:
        _err(f"{prog}: error: {_one_line(exc)}")
        return 2
    except NumericalError as exc:
        _err(f"{prog}: numerical failure: {_one_line(exc)}")
        return 3
    except Interrupted as exc:
        _err(f"{prog}: interrupted: {_one_line(exc)}")
        return exc.exit_status
    except TibrickError as exc:
        _err(f"{prog}: error: {_one_line(exc)}")
        return getattr(exc, "exit_status", 1)
    except KeyboardInterrupt:
        _err(f"{prog}: interrupted")
        return 130
    except BrokenPipeError:         # e.g. `tibrick speeds ... | head -1`
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except OSError:
            pass
        return 0
    except Exception as exc:        # noqa: BLE001 - nothing may leak a traceback
        _err(f"{prog}: internal error: {type(exc).__name__}: {_one_line(exc)}")
        return 1
    finally:
        warnings.formatwarning = old_format


def _err(line: str) -> None:
    try:
        sys.stderr.write(line + "\n")
        sys.stderr.flush()
    except Exception:  # pragma: no cover
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
