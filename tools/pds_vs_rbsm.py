"""Run one scene with RBSM and with PDS-FEM, the same in everything else, and compare them.

    python tools/pds_vs_rbsm.py SCENE [--out DIR] [--set KEY=VALUE]... [--time T]
                                [--overwrite] [--json] [--quiet]

The thesis's check of PDS-FEM against RBSM (Sec. 5.4, Fig. 5.8) in one go:
``DIR/rbsm`` and ``DIR/pds`` are the two run directories (as ``tibrick run`` writes
them, ``scene.method`` set to each), then ``tibrick compare DIR/pds DIR/rbsm``
writes ``DIR/compare_t<seconds>.json`` and ``DIR/error_t<seconds>.png``, the map of
|u_PDS - u_RBSM| / A per body (A the input amplitude), and prints its maximum
(where, which body), mean and 99th percentile.  DIR defaults to
``runs/<scene name>-pds-vs-rbsm``.

Both runs take the same dt: the scene's, or with ``time.dt = "auto"`` dt_safety
times the smaller of the two methods' dt_crit (so that the snapshots fall on the
same steps).  Exit status as ``tibrick``: 0, 2 bad input (one line on stderr), 3
numerical failure.

    python tools/pds_vs_rbsm.py scenes/thesis_ch4_vertical.toml --out runs/pds-vs-rbsm-vertical
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

METHOD_ORDER = ("rbsm", "pds")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and exit 2, as tibrick
        sys.stderr.write(f"pds_vs_rbsm: error: {message} (see --help)\n")
        sys.exit(2)


def common_dt(scenes: dict) -> float:
    """dt for both runs: the scene's, or dt_safety * min over the methods of dt_crit."""
    first = next(iter(scenes.values()))
    if first.time.dt != "auto":
        return float(first.time.dt)
    from tibrick.sim.system import from_scene

    return first.time.dt_safety * min(from_scene(s).system.dt_crit() for s in scenes.values())


def run_both(scene_path, out, sets=(), *, overwrite=False, quiet=True) -> dict:
    """Run the scene once per method into ``out/<method>``; returns {method: run directory}."""
    from tibrick.errors import InputError
    from tibrick.scene import load
    from tibrick.sim import run as simulate

    base = load(scene_path, list(sets))
    out = Path(out) if out is not None else Path("runs") / f"{base.name}-pds-vs-rbsm"
    dirs = {m: out / m for m in METHOD_ORDER}
    for d in dirs.values():
        if d.exists() and (not d.is_dir() or (any(d.iterdir()) and not overwrite)):
            raise InputError(f'--out = "{out}": {d} exists and is not empty; pass --overwrite or give another --out')
    scenes = {m: base.replace(scene={"method": m}, output={"dir": str(dirs[m])}) for m in METHOD_ORDER}
    dt = common_dt(scenes)
    for m in METHOD_ORDER:
        sc = scenes[m].replace(time={"dt": dt})
        if not quiet:
            print(f"{m}: {dirs[m]} (dt = {dt:.6g} s)", file=sys.stderr)
        simulate.run(sc, dirs[m], overwrite=True, quiet=quiet)
    return {"out": out, **dirs}


def main(argv=None) -> int:
    ap = _Parser(prog="pds_vs_rbsm", description=__doc__.splitlines()[0])
    ap.add_argument("scene", metavar="SCENE", help="scene file (TOML)")
    ap.add_argument("--out", metavar="DIR", help="output folder (default runs/<scene name>-pds-vs-rbsm)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scene key, as tibrick run --set (repeatable)")
    ap.add_argument("--time", metavar="T", help="compare at this snapshot time, s (default: the last)")
    ap.add_argument("--overwrite", action="store_true", help="replace DIR/rbsm and DIR/pds")
    ap.add_argument("--json", action="store_true", help="print the comparison as JSON")
    ap.add_argument("--quiet", action="store_true", help="no progress output")
    args = ap.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    from tibrick.errors import InputError, NumericalError

    try:
        t = None
        if args.time is not None:
            try:
                t = float(args.time)
            except ValueError:
                raise InputError(f'--time = "{args.time}": must be a number (s)') from None
        dirs = run_both(args.scene, args.out, args.set, overwrite=args.overwrite, quiet=args.quiet)
        from tibrick.analysis import compare

        cmp = compare.compare_runs(dirs["pds"], dirs["rbsm"], t=t)
        info = compare.write_outputs(cmp, dirs["out"])
    except InputError as exc:
        sys.stderr.write(f"pds_vs_rbsm: error: {' '.join(str(exc).split())}\n")
        return 2
    except NumericalError as exc:
        sys.stderr.write(f"pds_vs_rbsm: numerical failure: {' '.join(str(exc).split())}\n")
        return 3
    except Exception as exc:        # noqa: BLE001 - one line, as tibrick, never a traceback
        sys.stderr.write(f"pds_vs_rbsm: internal error: {type(exc).__name__}: {' '.join(str(exc).split())}\n")
        return 1
    print(json.dumps(info) if args.json else compare.text(info))
    return 0


if __name__ == "__main__":
    sys.exit(main())
