"""Sweep h/k with `tibrick sweep` and plot the measured p- and s-wave speeds against the
lattice theory.

    python examples/sweep_hk.py [--out sweeps/hk] [--workers 2] [--plot sweep_hk.png]

The scene (examples/sweep_hk.toml) drives the centre brick of a running-bond wall
horizontally (u1).  `tibrick sweep` runs one point per h (k fixed) on a local Dask
cluster and measures, in each run, the crest speed of the p-wave along the courses
(P-P, 0 deg) and of the s-wave up the centre line (S-S, 90 deg) between the two
snapshots: the columns p_speed and s_speed of DIR/sweep.csv.  This script only draws
them, against

* the long-wave front speeds of the lattice (solid; thesis Table 4.1: along the courses
  c_p(0) = sqrt(k a2 (eta + 4 zeta) / (2 rho zeta^2)), eta = h/k, zeta = a2/a1), and
* the CFIS phase speed at the pulse's omega (dashed): a pulse of frequencies up to
  omega runs between the two where the lattice disperses.

Rerunning the script reuses the finished points (the sweep is resumable).
"""
import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np

from tibrick import rundir
from tibrick.analysis.fronts import front_distance, phase_speed
from tibrick.scene import load
from tibrick.theory.continuum import LatticeModel

SCENE = Path(__file__).with_name("sweep_hk.toml")
#: the swept mortar.h (N/m^3): h / k = 0.1, 0.2, 0.434 (the thesis ch.4 wall), 0.7, 1 with k = 5.12e11
H_VALUES = ("5.12e10", "1.024e11", "2.22e11", "3.584e11", "5.12e11")


def run_sweep(out: Path, workers: int | None) -> int:
    """`tibrick sweep SCENE --grid mortar.h=... --out DIR`: the command a user types."""
    grid = ",".join(H_VALUES)
    cmd = [sys.executable, "-m", "tibrick", "sweep", str(SCENE), "--grid", f"mortar.h={grid}", "--out", str(out)]
    if workers:
        cmd += ["--workers", str(workers)]
    print(" ".join(cmd[2:]), file=sys.stderr)
    return subprocess.run(cmd).returncode


def theory(scene, ratios):
    """Long-wave front speeds along the sections, and the CFIS phase speeds at the pulse's omega."""
    omega = scene.pulses[0].omega
    out = {w: ([], []) for w in ("p", "s")}
    for r in ratios:
        lm = LatticeModel.from_scene(scene.replace(mortar={"h": r * scene.mortar.k}))
        for w, ang in (("p", 0.0), ("s", 90.0)):
            out[w][0].append(front_distance(lm, 1.0, ang, w))       # m in 1 s: the front speed
            out[w][1].append(phase_speed(lm, omega, ang, w))
    return {w: (np.array(a), np.array(b)) for w, (a, b) in out.items()}


def plot(out: Path, png: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    scene = load(SCENE)
    _, rows = rundir.read_sweep_csv(out)
    rows = [r for r in rows if r["status"] == "ok"]
    eta = np.array([r["mortar.h"] / scene.mortar.k for r in rows])
    fine = np.linspace(0.05, 1.05, 60)
    th = theory(scene, fine)
    fig = Figure(figsize=(7, 4.5), dpi=120)
    ax = fig.subplots()
    for w, colour in (("p", "tab:blue"), ("s", "tab:red")):
        section = "P-P, 0 deg" if w == "p" else "S-S, 90 deg"
        ax.plot(fine, th[w][0], "-", color=colour, lw=1.5, label=f"{w}: long-wave front speed ({section})")
        ax.plot(fine, th[w][1], "--", color=colour, lw=1.0, label=f"{w}: CFIS phase speed at the pulse's omega")
        meas = np.array([r[f"{w}_speed"] if r[f"{w}_speed"] is not None else np.nan for r in rows])
        ax.plot(eta, meas, "o", color=colour, ms=7, mfc="white", mew=1.8, label=f"{w}: RBSM crest (tibrick sweep)")
    ax.set_xlabel("h / k")
    ax.set_ylabel("wave speed (m/s)")
    ax.set_title(f"{scene.name}: measured against the lattice theory ({len(rows)} points)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left")
    fig.tight_layout()
    fig.savefig(png)
    for r, e in zip(rows, eta):
        p, s = r["p_speed"], r["s_speed"]
        print(f"h/k = {e:6.4f}: p = {p:8.1f} m/s ({p / r['p_speed_theory'] - 1:+.2%}), "
              f"s = {s:8.1f} m/s ({s / r['s_speed_theory'] - 1:+.2%}) against the long-wave fronts")
    print(png)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="sweeps/hk", help="the sweep directory (default sweeps/hk)")
    ap.add_argument("--workers", type=int, help="local Dask workers (default: one per core)")
    ap.add_argument("--plot", default="sweep_hk.png", help="the figure (default sweep_hk.png)")
    args = ap.parse_args(argv)
    rc = run_sweep(Path(args.out), args.workers)
    if rc not in (0, 5):                       # 5: some points failed; draw the others
        return rc
    plot(Path(args.out), Path(args.plot))
    return rc


if __name__ == "__main__":
    sys.exit(main())
