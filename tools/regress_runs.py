"""Regression runs: the same small scenes run by two builds, compared file by file.

    python tools/regress_runs.py run OUT_DIR        # run every case with the installed tibrick
    python tools/regress_runs.py compare DIR_A DIR_B [--rtol 1e-12]

``run`` (from the repository root) writes each case's scene to ``OUT_DIR/<case>.toml`` and runs it through the
command line (``tibrick run``, CPU, f64, images only for the Quick start scene), so that
any two builds, before and after a refactor, are compared through the contract
only.  ``compare`` reads ``probes.csv`` and ``energy.csv`` of every case in both
directories and prints the largest difference relative to the scale of its
quantity (displacements, rotations, energies; the files hold 10 significant digits); it exits 1 if any exceeds ``--rtol``.  The cases cover every force term
and excitation a scene can ask for: pulses on walls and spheres, fixed edges, jagged
and straight edges, stack bond, dashpots and rotational damping, a static release,
a doubly periodic box with a random start, and the Quick start scene.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import subprocess
import sys

import numpy as np

_PROBES = '[[output.probe]]\nname = "A"\nat = [0.0, 0.3]\n[[output.probe]]\nname = "B"\nat = [0.2, -0.1]\n'

CASES = {
    "pulse_wall": """[scene]\nname = "pulse-wall"\n[wall]\npattern = "running_bond"\nnx = 41\nny = 51
[[excitation]]\nkind = "pulse"\ndof = "u2"\namplitude = 0.002\nomega = 4e4
[analysis]\nstrips = ["horizontal", "vertical"]\nstrip_width = 3\nevery = 2
[time]\nt_end = 3e-4\ndt = "auto"\n[output]\nevery = 1\n""" + _PROBES,
    "damped_stack": """[scene]\nname = "damped-stack"\n[wall]\npattern = "stack_bond"\nnx = 21\nny = 21
[boundary]\nbottom = "fixed"\nleft = "fixed"
[[excitation]]\nkind = "pulse"\ndof = "u1"\namplitude = 0.002\nomega = 4e4
[damping]\nrotational_zeta = 0.05\nmortar_d = 2e6\nmortar_dbar = 1e6
[time]\nt_end = 3e-4\ndt = "auto"\n[output]\nevery = 2\n""" + _PROBES,
    "jagged_theta": """[scene]\nname = "jagged-theta"\n[wall]\npattern = "running_bond"\nnx = 30\nny = 40
edges = "jagged"\n[boundary]\ntop = "fixed"
[[excitation]]\nkind = "pulse"\ndof = "theta3"\namplitude = 0.03\nomega = 1e5
[damping]\nmortar_d = 5e6
[time]\nt_end = 2e-4\ndt = 1e-6\n[output]\nevery = 3\n""" + _PROBES,
    "release": """[scene]\nname = "release"\n[wall]\npattern = "running_bond"\nnx = 12\nny = 20
[boundary]\nbottom = "fixed"
[[excitation]]\nkind = "release"\nedge = "top"\nforce = [9000.0, 0.0]
[time]\nt_end = 1e-3\ndt = "auto"\ndt_safety = 0.5\n[output]\nevery = 5\n""" + _PROBES,
    "spheres": """[scene]\nname = "spheres"\n[wall]\npattern = "hex_spheres"\nshape = "circle"\nradius = 4.0
[[excitation]]\nkind = "pulse"\ndof = "u1"\namplitude = 0.002\nomega = 430.0
[damping]\nrotational_zeta = 0.02
[time]\nt_end = 0.03\ndt = "auto"\n[output]\nevery = 2\n""" + _PROBES,
    "periodic": """[scene]\nname = "periodic"\n[wall]\npattern = "running_bond"\nnx = 12\nny = 12
[boundary]\nperiodic = ["x", "y"]
[[excitation]]\nkind = "random"\namplitude = 1e-6\nseed = 3
[analysis]\nstrips = ["horizontal"]\nevery = 4
[time]\nt_end = 2e-4\ndt = "auto"\n[output]\nevery = 1\n""" + _PROBES,
    "sphere_box": """[scene]\nname = "sphere-box"\n[wall]\npattern = "hex_spheres"\nshape = "rectangle"
nx = 20\nny = 14\n[particle]\nradius = 0.05\ndensity = 1800.0\n[mortar]\nk = 1e5\nh = 4e4
[[excitation]]\nkind = "pulse"\ndof = "u2"\namplitude = 0.001\nomega = 2000.0
[time]\nt_end = 0.02\ndt = "auto"\n[output]\nevery = 1\n""" + _PROBES,
}


def run(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    cases = dict(CASES)
    cases["quickstart"] = None
    for name, text in cases.items():
        if text is None:
            scene = Path.cwd() / "scenes" / "thesis_ch4_small.toml"
            extra = ["--set", "output.snapshots=[7e-4]", "--set", 'output.fields=["umag"]']
        else:
            scene = out / f"{name}.toml"
            scene.write_text(text)
            extra = []
        cmd = [sys.executable, "-m", "tibrick", "run", str(scene), "--out", str(out / name), "--overwrite",
               "--quiet", "--precision", "f64", *extra]
        r = subprocess.run(cmd, capture_output=True, text=True)
        print(f"{name}: exit {r.returncode} {r.stderr.strip()[-300:]}")
        if r.returncode:
            sys.exit(r.returncode)


def _table(path: Path) -> tuple[list[str], np.ndarray]:
    cols = path.read_text().splitlines()[0].split(",")
    return cols, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def _groups(cols: list[str]) -> list[list[int]]:
    """Columns that share a scale: t; displacements (every .u1, .u2); rotations
    (every .theta3); energies (every other column, J)."""
    kinds: dict[str, list[int]] = {}
    for i, c in enumerate(cols):
        kind = "t" if c == "t" else "u" if c.endswith((".u1", ".u2")) else "theta" if c.endswith(".theta3") \
            else "energy"
        kinds.setdefault(kind, []).append(i)
    return list(kinds.values())


def compare(a: Path, b: Path, rtol: float) -> int:
    """Largest difference relative to the scale of its quantity (the largest magnitude of
    the columns of the same kind), per file; the CSVs hold 10 significant digits."""
    worst = 0.0
    for case in sorted(p.name for p in a.iterdir() if p.is_dir()):
        for f in ("probes.csv", "energy.csv"):
            (cols, x), (cols_b, y) = _table(a / case / f), _table(b / case / f)
            if x.shape != y.shape or cols != cols_b:
                print(f"{case}/{f}: columns or shapes differ {cols} {x.shape} vs {cols_b} {y.shape}")
                return 1
            rel, n_diff = 0.0, int(np.count_nonzero(x != y))
            for g in _groups(cols):
                scale = np.abs(x[:, g]).max() if x.size else 0.0
                if scale > 0:
                    rel = max(rel, float(np.abs(x[:, g] - y[:, g]).max() / scale))
            worst = max(worst, rel)
            print(f"{case}/{f}: {x.shape[0]} rows, {n_diff} of {x.size} entries differ, max rel diff {rel:.3e}")
    print(f"worst {worst:.3e} (rtol {rtol:g})")
    return 0 if worst <= rtol else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("out", type=Path)
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    c.add_argument("--rtol", type=float, default=1e-12)
    args = ap.parse_args(argv)
    if args.cmd == "run":
        run(args.out)
        return 0
    return compare(args.a, args.b, args.rtol)


if __name__ == "__main__":
    sys.exit(main())
