"""Sampling overhead on the thesis ch. 4 wall (146,570 bricks): the default outputs' loop
(energy, the two probes with accelerations and the two strips every 10 steps) against
plain stepping, interleaved in one process, 5 repetitions; the energy taken by the
energy kernel after each chunk ("old") or inside the next chunk's first launch
("fused", what ``tibrick run`` does on the CPU).  CPU time of one thread per step
(less sensitive to a loaded machine than wall time).

    python tools/bench_sampling.py [f64|f32]      prints JSON (docs/performance.md, "Sampling")
"""
import time, sys, json, numpy as np
from scipy import sparse
from tibrick import runtime
from tibrick.scene import load
from tibrick.sim.system import from_scene
from tibrick.sim import Integrator
from tibrick.sim.sampling import DeviceSampler
from tibrick.sim.run import strip_weights
runtime.init("cpu", sys.argv[1] if len(sys.argv) > 1 else "f64", threads=1)
sc = load("scenes/thesis_ch4_wall.toml", ["wall.nx=338", "wall.ny=433"])
setup = from_scene(sc)
sim = Integrator(setup.system, 1e-6); sim.set_state(setup.u0); sim.warm_up()
ti = runtime.taichi()
N = sim.N
w_p = sparse.csr_matrix((np.ones(2), (np.arange(2), [5, 77])), shape=(2, N))
ps = DeviceSampler(w_p, 100000, accelerations=True)
mats = [strip_weights(setup.model, setup.lattice, setup.source, d, 3)[1] for d in ("horizontal", "vertical")]
ss = DeviceSampler(sparse.vstack(mats).tocsr(), 100000)
def t(f):
    ti.sync(); t0 = time.process_time(); f(); ti.sync(); return time.process_time() - t0
def plain(): sim.advance(200, check=False)
def old():
    for _ in range(20):
        sim.advance(10, check=False); sim.energy(); ps.sample(sim.state, sim); ss.sample(sim.state)
def fused():
    for _ in range(20):
        sim.advance(10, check=False, energy=True); sim.energy_before(); ps.sample(sim.state, sim); ss.sample(sim.state)
def chunks():
    for _ in range(20):
        sim.advance(10, check=False)
def energy_only():
    for _ in range(20):
        sim.advance(10, check=False, energy=True); sim.energy_before()
res = {"plain": [], "old": [], "fused": [], "chunks_only": [], "fused_energy_only": []}
for rep in range(5):
    for k, f in (("plain", plain), ("old", old), ("fused", fused), ("chunks_only", chunks),
                 ("fused_energy_only", energy_only)):
        res[k].append(t(f) / 200)
out = {k: {"median_ms": 1e3 * float(np.median(v)), "min_ms": 1e3 * min(v), "max_ms": 1e3 * max(v)} for k, v in res.items()}
ratios = {k: [a / b for a, b in zip(res[k], res["plain"])] for k in res if k != "plain"}
out["ratio_vs_plain"] = {k: {"median": float(np.median(v)), "min": min(v), "max": max(v)} for k, v in ratios.items()}
print(json.dumps(out, indent=1))
