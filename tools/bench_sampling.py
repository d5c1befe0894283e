"""Sampling overhead on the thesis ch. 4 wall (146,570 bricks): the default outputs' loop
(energy, the two probes with accelerations and the two strips every 10 steps, as
``tibrick run`` does them) against plain stepping, interleaved in one process.

Each repetition times, back to back, 40 steps of each loop; the figure is the median
over the repetitions of each loop's time over the plain stepping's of the same
repetition (a ratio of neighbours: this VM's speed drifts by 30 % within a minute).
Wall time with the run's threads (default: all), or with ``--threads 1`` CPU time.

    python tools/bench_sampling.py [--precision f64|f32] [--reps 40] [--threads N] [--layout L]

prints JSON (docs/performance.md, "Sampling").
"""
import argparse
import json
import time

import numpy as np

from tibrick import runtime
from tibrick.scene import load
from tibrick.sim import Integrator
from tibrick.sim.run import strip_weights
from tibrick.sim.sampling import DeviceSampler, Rows
from tibrick.sim.system import from_scene

ap = argparse.ArgumentParser()
ap.add_argument("--precision", default="f64")
ap.add_argument("--reps", type=int, default=40)
ap.add_argument("--threads", type=int, default=None)
ap.add_argument("--layout", default=None, help="the state's layout (default: the integrator's)")
args = ap.parse_args()
runtime.init("cpu", args.precision, threads=args.threads)
clock = time.process_time if args.threads == 1 else time.perf_counter
sc = load("scenes/thesis_ch4_wall.toml", ["wall.nx=338", "wall.ny=433"])
setup = from_scene(sc)
sim = Integrator(setup.system, 1e-6, **({"layout": args.layout} if args.layout else {}))
ti = runtime.taichi()
w_p = Rows.from_coo(np.ones(2), np.arange(2), [5, 77], (2, sim.N))
probes = DeviceSampler(w_p, 1000000, accelerations=True)
mats = [strip_weights(setup.model, setup.lattice, setup.source, d, 3)[1] for d in ("horizontal", "vertical")]
strips = DeviceSampler(Rows.vstack(mats), 1000000)
sim.attach_samples(probes, strips)           # as tibrick run: the samples in the energy step's launch
sim.set_state(setup.u0)
sim.warm_up()


def plain():
    sim.advance(40, check=False)


def chunks():
    for _ in range(4):
        sim.advance(10, check=False)


def energy():
    for _ in range(4):
        sim.advance(10, check=False, energy=True, momenta=False)
        sim.energy_before()


def default():
    rows = probes.reserve(also=strips)            # as tibrick run: taken in the next energy step's launch
    for _ in range(4):
        sim.advance(10, check=False, energy=True, sample=rows, momenta=False)
        sim.energy_before()
        rows = probes.reserve(also=strips)
    probes.count -= 1                             # (the last reservation: not taken)
    strips.count -= 1


def own_launch():
    for _ in range(4):
        sim.advance(10, check=False, energy=True, momenta=False)
        sim.energy_before()
        probes.sample(sim.state, sim, also=strips)    # the strips in the probes' launch


def two_launches():
    for _ in range(4):
        sim.advance(10, check=False, energy=True, momenta=False)
        sim.energy_before()
        probes.sample(sim.state, sim)
        strips.sample(sim.state)


loops = {"plain stepping (40 steps a call)": plain, "10-step chunks, nothing sampled": chunks,
         "10-step chunks, fused energy": energy, "default outputs (energy, probes, strips)": default,
         "the same, probes and strips in a launch of their own": own_launch,
         "the same, probes and strips in two launches": two_launches}
for f in loops.values():
    f()
res = {k: [] for k in loops}
for _ in range(args.reps):
    for k, f in loops.items():
        probes.count = strips.count = 0
        ti.sync()
        t0 = clock()
        f()
        ti.sync()
        res[k].append((clock() - t0) / 40)
base = res[next(iter(loops))]
out = {"precision": args.precision, "threads": runtime.settings().get("threads"), "reps": args.reps,
       "clock": "process_time" if clock is time.process_time else "wall",
       "loops": {k: {"median_ms_per_step": 1e3 * float(np.median(v)),
                     "ratio_to_plain_median": float(np.median([a / b for a, b in zip(v, base)])),
                     "ratio_q25": float(np.quantile([a / b for a, b in zip(v, base)], 0.25)),
                     "ratio_q75": float(np.quantile([a / b for a, b in zip(v, base)], 0.75))}
               for k, v in res.items()}}
print(json.dumps(out, indent=1))
