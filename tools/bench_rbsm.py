"""Benchmark of the RBSM kernel against a scipy.sparse CSR velocity Verlet, in one run.

    python tools/bench_rbsm.py                 # the thesis ch. 4 wall, 338 x 433, dt 1e-6
    python tools/bench_rbsm.py --quick         # fewer variants
    python tools/bench_rbsm.py --json out.json

Each (threads, precision) runs in its own subprocess (Taichi is initialised once
per process), where the layouts are timed in turns.  Figures are the best of
``--repeat`` timed chunks of ``--steps`` steps, after a warm-up that compiles.
The scipy baseline runs in the main process; ratios are taken against it.  Also: a Taichi
copy kernel (bandwidth probe for the roofline), and the full thesis ch. 4 run
(build + dt_crit + compile + 2000 steps with the centre pulse), wall clock.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

CH4 = dict(pattern="running_bond", nx=338, ny=433, a=(0.03, 0.015, 0.02), density=1850.0,
           k=5.12e11, h=2.22e11)
DT = 1e-6


def _model():
    from tibrick.geometry.builder import build_wall

    return build_wall(**CH4)


def bench_scipy(steps: int, repeat: int) -> dict:
    """u'' = -M^-1 K u by velocity Verlet with a CSR product (what a user would write):
    :func:`tibrick.bench.scipy_baseline`, best of ``repeat``."""
    from tibrick.bench import scipy_baseline

    m = _model()
    u0 = 1e-6 * np.random.default_rng(0).standard_normal((m.n_bodies, 3))
    runs = [scipy_baseline(m, DT, steps, u0) for _ in range(repeat)]
    best = max(runs, key=lambda r: r["body_steps_per_s"])
    return dict(code=best["code"], nnz=best["nnz"], body_steps_per_s=best["body_steps_per_s"])


def bench_taichi(threads: int, precision: str, layouts, steps: int, repeat: int, block: int) -> list:
    """One process per (threads, precision); the layouts' sims are timed in turns,
    chunk after chunk, so that the machine's drifts hit them all alike."""
    from tibrick import runtime
    from tibrick.sim.excite import Pulse
    from tibrick.sim import rbsm_simulation as RBSM

    runtime.init("cpu", precision, threads=threads)
    m = _model()
    sims, compile_s = {}, {}
    for layout in layouts:
        t0 = time.perf_counter()
        sim = RBSM(m, DT, layout=layout, block=block, serial=False,
                   pulses=[Pulse.at(m, "center", "u2", 0.002, 1.57e4)])
        sim.set_state()
        sim.advance(block)
        sims[layout], compile_s[layout] = sim, time.perf_counter() - t0
    best = dict.fromkeys(layouts, 0.0)
    for _ in range(repeat):
        for layout, sim in sims.items():
            sim.wall_s, sim.body_steps = 0.0, 0
            sim.advance(steps)
            best[layout] = max(best[layout], sim.body_steps_per_s)
    return [dict(code="tibrick RBSM", threads=threads, precision=precision, layout=layout, block=block,
                 classes=sims[layout].n_classes, compile_s=compile_s[layout],
                 body_steps_per_s=best[layout]) for layout in layouts]


def bench_serial(precision: str, n_side: int, steps: int, repeat: int) -> dict:
    """Small walls: the serial kernel against the parallel one (launch overhead)."""
    from tibrick import runtime
    from tibrick.geometry.builder import build_wall
    from tibrick.sim import rbsm_simulation as RBSM

    runtime.init("cpu", precision)
    m = build_wall(nx=n_side, ny=n_side)
    out = dict(n_bodies=m.n_bodies)
    for serial in (True, False):
        sim = RBSM(m, DT, serial=serial)
        rng = np.random.default_rng(0)
        sim.set_state(1e-7 * rng.standard_normal((m.n_bodies, 3)))
        sim.advance(8)
        best = 0.0
        for _ in range(repeat):
            sim.wall_s, sim.body_steps = 0.0, 0
            sim.advance(steps)
            best = max(best, sim.body_steps_per_s)
        out["serial" if serial else "parallel"] = best
    return out


def bench_copy(threads: int, precision: str, repeat: int) -> dict:
    """Bandwidth probe (:func:`tibrick.bench.bandwidth_probe`): y = x on vec3 fields of
    the wall's size (cache resident here) and of 2^25 elements (768 MB in f64: main memory)."""
    from tibrick.bench import bandwidth_probe

    out = dict(code="taichi copy kernel", threads=threads, precision=precision)
    for label, n in (("wall", 146570), ("dram", 1 << 25)):
        out[f"bytes_per_s_{label}"] = 1e9 * bandwidth_probe(n, precision, repeat, threads)["GB_per_s"]
    return out


def full_run(threads: int, precision: str = "f64") -> dict:
    """The thesis ch. 4 run as a user runs it: build, dt_crit, compile, 2000 steps, energy."""
    t0 = time.perf_counter()
    from tibrick.operators import assemble
    from tibrick import runtime
    from tibrick.sim.excite import Pulse
    from tibrick.sim import rbsm_simulation as RBSM

    runtime.init("cpu", precision, threads=threads)
    m = _model()
    t_build = time.perf_counter() - t0
    dtc = assemble.dt_crit(m)
    t_dtc = time.perf_counter() - t0 - t_build
    sim = RBSM(m, DT, dt_crit=dtc, pulses=[Pulse.at(m, "center", "u2", 0.002, 1.57e4)])
    sim.set_state()
    e0 = sim.energy()
    for _ in range(20):
        sim.advance(100)
    e1 = sim.energy()
    total = time.perf_counter() - t0
    return dict(code="full ch.4 run", threads=threads, precision=precision, build_s=t_build,
                dt_crit_s=t_dtc, dt_crit=dtc, total_s=total, steps_s=sim.wall_s,
                body_steps_per_s=sim.body_steps_per_s, energy_final=e1["total"],
                energy_initial=e0["total"])


def _sub(fn: str, **kw):
    code = (f"import sys, json; sys.path.insert(0, {ROOT!r}); sys.path.insert(0, {os.path.dirname(__file__)!r});"
            f"import bench_rbsm as b; print('RESULT', json.dumps(b.{fn}(**{kw!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"{fn}{kw} failed:\n{out.stdout}\n{out.stderr}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--block", type=int, default=None)
    ap.add_argument("--quick", action="store_true", help="default layout only; no serial/full run")
    ap.add_argument("--json", default=None, help="write all results to this file")
    args = ap.parse_args(argv)
    from tibrick.sim.plan import DEFAULT_BLOCK, default_layout
    from tibrick.vocab import LAYOUTS

    block = args.block or DEFAULT_BLOCK
    results = []

    def show(r):
        results.append(r)
        print(json.dumps(r), flush=True)

    base = bench_scipy(max(args.steps // 4, 10), args.repeat)
    show(base)
    layouts = (default_layout("cpu", True),) if args.quick else LAYOUTS
    for threads in (1, 2):
        for precision in ("f64", "f32"):
            for r in _sub("bench_taichi", threads=threads, precision=precision, layouts=list(layouts),
                          steps=args.steps, repeat=args.repeat, block=block):
                r["ratio_vs_scipy"] = r["body_steps_per_s"] / base["body_steps_per_s"]
                show(r)
        show(_sub("bench_copy", threads=threads, precision="f64", repeat=args.repeat))
    if not args.quick:
        for n_side in (10, 30, 60):
            show(_sub("bench_serial", precision="f64", n_side=n_side, steps=2000, repeat=args.repeat))
        for threads in (1, 2):
            show(_sub("full_run", threads=threads))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()
