"""Speed against measured error, RBSM and PDS-FEM, f32 and f64: the Pareto table and plot.

    python tools/pareto.py                       # writes docs/pareto.png, docs/pareto.json and
                                                 # the "Speed against error" section of docs/performance.md
    python tools/pareto.py --factors 0.9 0.5 --methods rbsm --precisions f64 --no-docs

For each method (``scene.method`` = rbsm | pds), precision and time step dt = factor x
dt_crit (``time.dt = "auto"``, ``time.dt_safety = factor``) the script runs the scene
with ``python -m tibrick run`` (a fresh process each, as a user would) and measures,
from the run itself:

* the spectral error: ``tibrick verify``'s dispersion rows (:func:`tibrick.analysis.verify.verify_run`)
  of the method's exact dispersion, the *reference* (CFIS for RBSM, PDS's own Bloch
  dispersion for PDS), the median over the strips' p-, s- and r-ridges of each
  ridge's ``median_rel_err``.  Two readings: ``raw`` against the exact branches as
  they are (``integrator=None``: the whole simulation, time step included), and
  ``verlet`` as ``tibrick verify`` prints it (the branches first mapped through
  velocity Verlet's own dispersion (2/dt) arcsin(omega dt / 2), which takes the
  time-step error out again);
* the wavefront-speed error: verify's ``wavefronts`` rows, |measured / predicted - 1|
  of the p- and s-crest speeds between the two snapshots (the larger of the two);

against the wall time per simulated millisecond: ``summary.json``'s ``step_wall_s``
(the step loop, sampling included) and ``wall_s`` (end to end, one process), each
over t_end in ms.  A point is on the Pareto front of an error when no other point is
both faster and more accurate.

The scene: ``scenes/thesis_ch4_small.toml`` (39,000 bricks, 1.6 ms, strips sampled every
step and two snapshots; sized for ``tibrick verify``: see its header) with its
pictures cut to one field (``output.fields = ["u2"]``) and energies every 10 steps
(``output.every = 10``, the default): neither enters an error, and both would only
add fixed time.
"""
from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
SECTION = "## Speed against error"


def run_one(scene: str, out: Path, method: str, precision: str, factor: float, extra=()) -> dict:
    cmd = [sys.executable, "-m", "tibrick", "run", scene, "--out", str(out), "--overwrite", "--quiet",
           "--precision", precision, "--set", f"scene.method={method}", "--set", "time.dt=auto",
           "--set", f"time.dt_safety={factor}", "--set", 'output.fields=["u2"]', "--set", "output.every=10",
           *extra]
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"pareto: {' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    summ = json.loads((out / "summary.json").read_text())
    summ["process_s"] = time.perf_counter() - t0
    return summ


def spectral(res: dict) -> tuple[float, list[dict]]:
    """Median over the reference's ridges of their median_rel_err, and those rows."""
    ref = res["reference"]
    rows = [r for r in res["dispersion"] if r.get("model") == ref and r.get("median_rel_err") is not None
            and math.isfinite(float(r["median_rel_err"]))]
    vals = sorted(float(r["median_rel_err"]) for r in rows)
    if not vals:
        return float("nan"), rows
    m = len(vals)
    med = vals[m // 2] if m % 2 else 0.5 * (vals[m // 2 - 1] + vals[m // 2])
    return med, [{"branch": r["branch"], "strip": r["strip"], "median_rel_err": float(r["median_rel_err"]),
                  "n_points": r.get("n_points")} for r in rows]


def measure(run_dir: Path) -> dict:
    from tibrick.analysis.verify import verify_run

    raw = verify_run(run_dir, plot=False, integrator=None)
    fronts = raw["wavefronts"]
    mapped = verify_run(run_dir, plot=False, wavefronts=fronts)
    e_raw, rows_raw = spectral(raw)
    e_map, rows_map = spectral(mapped)
    fr = {r["wave"]: (float(r["rel_err"]) if r.get("rel_err") is not None else float("nan"),
                      float(r["measured"]), float(r["predicted"])) for r in fronts}
    e_front = max((v[0] for v in fr.values() if math.isfinite(v[0])), default=float("nan"))
    return dict(spectral_raw=e_raw, spectral_verlet=e_map, rows_raw=rows_raw, rows_verlet=rows_map,
                front=e_front, fronts={k: dict(rel_err=v[0], measured=v[1], predicted=v[2]) for k, v in fr.items()},
                reference=raw["reference"])


def pareto_flags(points: list[dict], err: str, cost: str = "s_per_ms") -> list[bool]:
    flags = []
    for p in points:
        dominated = any(q is not p and q[cost] <= p[cost] and q[err] <= p[err]
                        and (q[cost] < p[cost] or q[err] < p[err]) for q in points
                        if math.isfinite(q[err]))
        flags.append(math.isfinite(p[err]) and not dominated)
    return flags


def table(points: list[dict]) -> str:
    fs = pareto_flags(points, "spectral_raw")
    ff = pareto_flags(points, "front")
    lines = ["| method | precision | dt / dt_crit | dt (us) | steps | ms per step | step loop (s per ms) | end to end (s per ms) "
             "| spectral error, raw | spectral error, Verlet-mapped | wavefront error (p, s) | Pareto (spectral, front) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for p, a, b in zip(points, fs, ff):
        fr = p["fronts"]
        fstr = ", ".join(f"{fr[w]['rel_err']:.2%}" for w in ("p", "s") if w in fr)
        lines.append(f"| {p['method']} | {p['precision']} | {p['factor']:g} | {p['dt'] * 1e6:.3f} | {p['n_steps']} "
                     f"| {1e3 * p['step_wall_s'] / p['n_steps']:.2f} | {p['s_per_ms']:.2f} | {p['e2e_per_ms']:.2f} | {p['spectral_raw']:.2%} "
                     f"| {p['spectral_verlet']:.2%} | {fstr} | {'x' if a else ''}, {'x' if b else ''} |")
    return "\n".join(lines)


def plot(points: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    style = {("rbsm", "f64"): ("tab:blue", "o"), ("rbsm", "f32"): ("tab:cyan", "s"),
             ("pds", "f64"): ("tab:red", "^"), ("pds", "f32"): ("tab:orange", "v")}
    panels = (("spectral_raw", "spectral error vs exact branches (raw)"),
              ("spectral_verlet", "spectral error, Verlet-mapped (tibrick verify)"),
              ("front", "wavefront-speed error (max of p, s)"))
    for ax, (key, label) in zip(axes, panels):
        for (m, pr), (c, mk) in style.items():
            pts = sorted((p for p in points if p["method"] == m and p["precision"] == pr), key=lambda p: p["factor"])
            if not pts:
                continue
            ax.plot([p["s_per_ms"] for p in pts], [100 * p[key] for p in pts], color=c, marker=mk, ls="-",
                    label=f"{m.upper()} {pr}")
            for p in pts:
                ax.annotate(f"{p['factor']:g}", (p["s_per_ms"], 100 * p[key]), textcoords="offset points",
                            xytext=(4, 4), fontsize=7, color=c)
        flags = pareto_flags(points, key)
        front = sorted((p for p, f in zip(points, flags) if f), key=lambda p: p["s_per_ms"])
        if front:
            ax.step([p["s_per_ms"] for p in front], [100 * p[key] for p in front], where="post", color="k",
                    lw=0.8, ls=":", label="Pareto front")
        ax.set_xscale("log")
        from matplotlib.ticker import FuncFormatter, NullFormatter

        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("wall time per simulated ms, step loop (s)")
        ax.set_ylabel("error (%)")
        ax.set_title(label, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title + "   (labels: dt / dt_crit)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


BEGIN, END = "<!-- pareto:begin (tools/pareto.py writes between these marks) -->", "<!-- pareto:end -->"


def write_section(md: Path, body: str) -> None:
    """Put ``body`` between the marks in ``md`` (text around them is kept), or append a
    "Speed against error" section holding them."""
    text = md.read_text() if md.is_file() else "# Performance\n"
    block = f"{BEGIN}\n{body.strip()}\n{END}"
    if BEGIN in text and END in text:
        text = text[:text.index(BEGIN)] + block + text[text.index(END) + len(END):]
    else:
        text = text.rstrip("\n") + f"\n\n{SECTION}\n\n{block}\n"
    md.write_text(text.rstrip("\n") + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="scenes/thesis_ch4_small.toml")
    ap.add_argument("--out", default="runs/pareto", help="run directories go here")
    ap.add_argument("--factors", type=float, nargs="+", default=[0.9, 0.5, 0.25])
    ap.add_argument("--methods", nargs="+", default=["rbsm", "pds"], choices=["rbsm", "pds"])
    ap.add_argument("--precisions", nargs="+", default=["f64", "f32"], choices=["f64", "f32"])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="more scene overrides")
    ap.add_argument("--json", default="docs/pareto.json")
    ap.add_argument("--png", default="docs/pareto.png")
    ap.add_argument("--md", default="docs/performance.md")
    ap.add_argument("--no-docs", action="store_true", help="print the table; write no docs file")
    ap.add_argument("--replot", action="store_true",
                    help="no runs: redraw the plot and the table from the --json file of an earlier run")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    extra = [x for kv in args.set for x in ("--set", kv)]
    points = []
    if args.replot:
        saved = json.loads(Path(args.json).read_text())
        points, args.scene, args.set = saved["points"], saved["scene"], saved["overrides"]
    for method in ([] if args.replot else args.methods):
        for prec in args.precisions:
            for f in args.factors:
                out = Path(args.out) / f"{method}_{prec}_{f:g}"
                s = run_one(args.scene, out, method, prec, f, extra)
                m = measure(out)
                t_ms = 1e3 * float(s["t_end"])
                p = dict(method=method, precision=prec, factor=f, dt=s["dt"], dt_crit=s["dt_crit"],
                         n_steps=s["n_steps"], n_bodies=s["n_bodies"], step_wall_s=s["step_wall_s"],
                         wall_s=s["wall_s"], s_per_ms=s["step_wall_s"] / t_ms, e2e_per_ms=s["wall_s"] / t_ms,
                         **m)
                points.append(p)
                print(f"{method} {prec} {f:g}: dt {p['dt']:.4g} s, {p['s_per_ms']:.2f} s/ms (loop), "
                      f"{p['e2e_per_ms']:.2f} s/ms (end to end), spectral raw {p['spectral_raw']:.3%}, "
                      f"Verlet-mapped {p['spectral_verlet']:.3%}, front {p['front']:.3%}", flush=True)
    tab = table(points)
    print(tab)
    if args.no_docs:
        return
    if not args.replot:
        Path(args.json).write_text(json.dumps(dict(scene=args.scene, overrides=args.set, points=points), indent=1))
    plot(points, Path(args.png), f"{Path(args.scene).name}: {points[0]['n_bodies']} bodies, "
                                 f"{1e3 * points[0]['n_steps'] * points[0]['dt']:.2g} ms")
    body = (f"Scene `{args.scene}` ({points[0]['n_bodies']} bodies), `python tools/pareto.py`; "
            f"plot: [pareto.png](pareto.png), data: `{Path(args.json).name}`.\n\n{tab}\n")
    write_section(Path(args.md), body)


if __name__ == "__main__":
    main()
