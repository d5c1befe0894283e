"""``tibrick bench``: speed against the baselines, and speed against error, in one run.

Measured in this process, on the thesis ch. 4 wall (338 x 433 running-bond
bricks, 146,570 bodies) unless told otherwise:

* the Taichi RBSM step (gather kernel, fused velocity Verlet) in f64 and f32;
* the PDS-FEM step (Ch. 5) on the same wall, both kernels ("assembled": the
  triangles' stiffness summed into 3x3 blocks, "triangles": triangle stresses
  then a per-body gather), with its ratio to RBSM's step and its difference
  from RBSM after the same steps (the model error of PDS on smooth waves);
* the baseline a user would write: velocity Verlet with a scipy.sparse CSR
  product of the same assembled stiffness (``tibrick.operators.assemble``);
* a bandwidth probe: a Taichi copy kernel over the same state size, giving the
  roofline ``bandwidth / bytes per body-step``; and ``side_by_side``: the kernel, the
  probe and the scipy baseline timed in turn, repetition after repetition, the
  medians of their ratios (this VM's speed drifts: only neighbours compare);
* f32 against f64 in neighbouring processes (``precision_pairs``): child processes
  alternating f64 and f32, each timing the same steps of the same wall, the ratio of
  each f64 process's step time to the next f32 one's (the two precisions cannot share
  a Taichi runtime, and the rows and ``side_by_side`` time them half a minute apart);
* speed against error: the f32 run's deviation from the f64 run after the same
  steps, and for each time-step choice the Verlet phase error at omega_spin
  (the top of the spectrum) and at a 1.57e4 rad/s pulse, against the wall time
  per simulated millisecond;
* end to end (``end_to_end``): ``tibrick run`` as a user runs it, in a child
  process, on the same wall with the scene's default outputs (energy, probes and
  strips every 10 steps, energy.png and probes.png; no snapshots), RBSM and PDS:
  the rate from the difference of a long and a short run (so that the fixed costs
  cancel: both on the layout and steps per launch the long run takes by itself,
  ``scene.layout = "lanes"``, ``scene.steps_per_launch = 3``, where the short one alone
  would take "aos" and 1, :data:`~tibrick.sim.plan.LANES_MIN_WORK`), beside the
  kernel rate and scipy.sparse; and the fixed costs of a first run (empty Taichi and
  tibrick caches) and a warm one (the same scene again): build, dt_crit, compilation,
  output writing and the rest (imports, process start), from each run's
  ``summary.json``; and ``warm_auto``, the warm short run as a user runs it (the
  scene's own "auto" layout and steps per launch; after one unmeasured run of it, which
  compiles its kernels into the caches), its fixed cost its wall time less its own
  stepping (``step_wall_s``): the median run of two per repeat (the upper middle; each in
  ``warm_auto_runs_fixed_s``, beside its stepping rate: the VM's phase at that moment).

Figures are ratios taken in one run (the machine's absolute speed varies);
the first call of each kernel (compilation) is not timed.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

from .operators import assemble
from .geometry import builder
from . import runtime
from .theory.continuum import LatticeModel

CH4 = dict(pattern="running_bond", a=(0.03, 0.015, 0.02), density=1850.0, k=5.12e11, h=2.22e11)


def _state(model, seed=0):
    """A smooth random displacement (long waves), the same for every variant."""
    rng = np.random.default_rng(seed)
    x = model.x / np.abs(model.x).max()
    u = np.zeros((model.n_bodies, 3))
    for _ in range(6):
        kx, ky = rng.uniform(-8, 8, 2)
        ph = rng.uniform(0, 2 * np.pi)
        w = np.cos(kx * x[:, 0] + ky * x[:, 1] + ph)
        u += 1e-6 * w[:, None] * rng.standard_normal(3)[None, :] * np.array([1, 1, 30])
    return u


def _scipy_verlet(k, invm, u, v, a, dt: float, steps: int):
    """``steps`` of velocity Verlet with the CSR product ``k @ u`` (the baseline a user
    would write), on u and v in place, from the acceleration ``a`` of u; returns the
    last acceleration."""
    for _ in range(steps):
        v += 0.5 * dt * a
        u += dt * v
        a = -invm * (k @ u)
        v += 0.5 * dt * a
    return a


def scipy_baseline(model, dt, steps, u0) -> dict:
    k = assemble.stiffness_matrix(model)
    invm = 1.0 / assemble.mass_vector(model)
    u = u0.reshape(-1).copy()
    v = np.zeros_like(u)
    a = -invm * (k @ u)
    t0 = time.perf_counter()
    _scipy_verlet(k, invm, u, v, a, dt, steps)
    wall = time.perf_counter() - t0
    return {"code": "scipy.sparse CSR velocity Verlet", "nnz": int(k.nnz),
            "body_steps_per_s": steps * model.n_bodies / wall, "u": u.reshape(-1, 3)}


def taichi_run(model, dt, steps, u0, precision, system=None, label=None) -> dict:
    """A timed run of ``system`` (default: the model's RBSM) in this precision."""
    from .sim import Integrator, rbsm_system

    runtime.init("cpu", precision)
    sim = Integrator(rbsm_system(model) if system is None else system, dt)
    sim.set_state(u0)
    sim.advance(8)                                    # compile and warm up, not timed
    sim.set_state(u0)
    t0 = time.perf_counter()
    sim.advance(steps, check=False)
    wall = time.perf_counter() - t0
    u = sim.displacements()
    return {"code": f"tibrick {label or 'RBSM'} ({precision})", "body_steps_per_s": steps * model.n_bodies / wall,
            "u": u}


def _copy_kernel(n: int):
    """The bandwidth probe's kernel, y = x over two vec3 fields of n bodies in the
    runtime's precision, compiled (called once)."""
    ti = runtime.taichi()
    ft = runtime.float_type()
    a = ti.Vector.field(3, ft, shape=n)
    b = ti.Vector.field(3, ft, shape=n)

    with runtime.fast_frame_lines():        # (the decoration's frame read: upload._kernel)

        @ti.kernel
        def copy():
            for i in range(n):
                b[i] = a[i]

    copy()
    ti.sync()
    return copy


def side_by_side(model, dt, u0, precision: str, reps: int = 15, steps: int = 40, scipy_steps: int = 10) -> dict:
    """The kernel against the copy probe (and, in f64, the scipy.sparse baseline),
    interleaved: each repetition times ``steps`` Taichi steps, then the probe right
    after (then, in a second series, ``scipy_steps`` scipy steps and the kernel), so
    that the machine's drift (30 % within a minute on this VM) cancels in each ratio;
    the medians and quartiles of the ratios over the repetitions.  The probe is timed
    as the kernel is (one median statistic for both, not the probe's best)."""
    from .sim import Integrator, rbsm_system

    ti = runtime.taichi()
    runtime.init("cpu", precision)
    sim = Integrator(rbsm_system(model), dt)
    sim.set_state(u0)
    sim.advance(8)
    n = model.n_bodies
    copy = _copy_kernel(n)
    item = 8 if precision == "f64" else 4
    per_step = 4 * 3 * item
    k_csr = invm = None
    if precision == "f64":
        k_csr = assemble.stiffness_matrix(model)
        invm = 1.0 / assemble.mass_vector(model)
        uu = u0.reshape(-1).copy()
        vv = np.zeros_like(uu)
    rate, gbs, roof, vs_scipy = [], [], [], []
    copies = max(2, min(500, int(2e8 // n)))

    def kernel_rate():
        ti.sync()
        t0 = time.perf_counter()
        sim.advance(steps, check=False)
        ti.sync()
        return n * steps / (time.perf_counter() - t0)

    for _ in range(reps):                   # the kernel and the probe (both in cache)
        kr = kernel_rate()
        t0 = time.perf_counter()
        for _ in range(copies):
            copy()
        ti.sync()
        g = copies * n * 3 * item * 2 / (time.perf_counter() - t0)
        rate.append(kr)
        gbs.append(g)
        roof.append(kr / (g / per_step))
    if k_csr is not None:                   # then the kernel and scipy (whose 110 MB CSR empties the cache)
        acc = -invm * (k_csr @ uu)
        for _ in range(reps):
            t0 = time.perf_counter()
            acc = _scipy_verlet(k_csr, invm, uu, vv, acc, dt, scipy_steps)
            sr = n * scipy_steps / (time.perf_counter() - t0)
            vs_scipy.append(kernel_rate() / sr)

    def stats(v):
        return {"median": float(np.median(v)), "q25": float(np.quantile(v, 0.25)), "q75": float(np.quantile(v, 0.75))}

    out = {"precision": precision, "reps": reps, "kernel_body_steps_per_s": stats(rate), "probe_GB_per_s": stats(gbs),
           "bytes_per_body_step": per_step, "kernel_vs_roofline": stats(roof)}
    if vs_scipy:
        out["kernel_vs_scipy"] = stats(vs_scipy)
    return out


def bandwidth_probe(n_bodies, precision, repeat=5, threads=None) -> dict:
    """Best copy bandwidth y = x over vec3 fields of ``n_bodies`` (GB/s) and the
    roofline it implies for a step that reads and writes u and v."""
    ti = runtime.taichi()
    runtime.init("cpu", precision, threads=threads)
    copy = _copy_kernel(n_bodies)
    itemsize = 8 if precision == "f64" else 4
    reps = max(2, min(500, int(2e8 // n_bodies)))      # ~0.2 GB per timing, few launches
    best = 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(reps):
            copy()
        ti.sync()
        best = max(best, reps * n_bodies * 3 * itemsize * 2 / (time.perf_counter() - t0))
    per_step = 4 * 3 * itemsize                           # read and write u and v per body-step
    return {"GB_per_s": best / 1e9, "bytes_per_body_step": per_step,
            "roofline_body_steps_per_s": best / per_step}


E2E_SCENE = Path(__file__).resolve().parent.parent / "scenes" / "thesis_ch4_wall.toml"
# both runs of a pair on one layout and one number of steps per launch (the long run's own,
# plan.DEFAULT_BLOCK): "auto" would give the short run "aos" and 1, and their fixed
# costs would not cancel
E2E_LAYOUT = "lanes"


def _child_env(**extra) -> dict:
    """The environment of a benchmark's child process: this one's, with ``extra`` set
    and this tibrick importable."""
    env = {**os.environ, **extra}
    env.setdefault("PYTHONPATH", str(Path(__file__).resolve().parent.parent))
    return env


def _child(args: list, env: dict, what: str) -> tuple[float, str]:
    """``python args...`` in a child process: (its wall time, its standard output);
    RuntimeError naming ``what`` when it fails."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"bench: {what} failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
    return wall, proc.stdout


def _run_child(scene: Path, out: Path, sets: list, env: dict) -> tuple[float, dict]:
    """``python -m tibrick run`` in a child process: (its wall time, its summary.json)."""
    args = ["-m", "tibrick", "run", str(scene), "--out", str(out), "--overwrite", "--quiet", "--arch", "cpu"]
    for kv in sets:
        args += ["--set", kv]
    wall, _ = _child(args, env, "tibrick run")
    return wall, json.loads((out / "summary.json").read_text())


def end_to_end(nx: int, ny: int, methods=("rbsm", "pds"), short: int = 200, long: int = 2200,
               dt: float = 1.0e-6, scene: Path | None = None, first: bool = True, repeats: int = 3,
               autos_per_repeat: int = 2) -> dict:
    """``tibrick run`` end to end (see the module docstring) for each method: a first
    run of ``short`` steps with empty caches, an unmeasured ``short`` run as a user runs it
    (the scene's "auto" layout: its kernels compiled), then ``repeats`` pairs of a ``short``
    and a ``long`` run, warm, each followed by ``autos_per_repeat`` short runs as a user runs it (this
    VM's speed changes within seconds: more of them make their median steadier), the
    methods in turn within each repeat (``first=False``: no first run, and the caches in
    force).

    Returns {method: {"body_steps_per_s", "n_bodies", "steps", "walls_s", "pairs",
    "fixed_costs": {"first": {...}, "warm": {...}, "warm_auto": {...},
    "warm_auto_runs_fixed_s": [...], "warm_auto_runs_body_steps_per_s": [...]}}}: each run
    as a user runs it with its own stepping rate (the VM's phase then); the rate is the median over the
    pairs of (long - short) steps x bodies / (wall_long - wall_short); a fixed cost is
    a run's wall time less its steps at that rate, split into build, dt_crit, compile
    (warm-up), write and other (process start, imports, sampling set-up, exit) from
    summary.json; "warm" holds the medians over the pairs' short runs."""
    from .sim.plan import DEFAULT_BLOCK

    scene = Path(scene or E2E_SCENE)
    out = {}
    keys = ("build", "dt_crit", "warmup", "write")
    with tempfile.TemporaryDirectory(prefix="tibrick-bench-") as tmp:
        tmp = Path(tmp)
        # a first run: empty Taichi and tibrick caches
        env = _child_env(**({"TI_OFFLINE_CACHE_FILE_PATH": str(tmp / "ticache"),
                             "TIBRICK_CACHE_DIR": str(tmp / "cache")} if first else {}))
        pins = [f"scene.layout={E2E_LAYOUT}", f"scene.steps_per_launch={DEFAULT_BLOCK}"]

        def child(method, label, n, pinned=True):
            sets = [f"wall.nx={nx}", f"wall.ny={ny}", f"time.dt={dt!r}", "output.snapshots=[]",
                    f"scene.method={method}"] + (pins if pinned else []) + [f"time.t_end={n * dt!r}"]
            return _run_child(scene, tmp / f"{method}-{label}", sets, env)

        first_runs = {m: child(m, "first", short) for m in methods} if first else {}
        for m in methods:
            # the user's configuration once, unmeasured: with the fresh caches of ``first`` its
            # kernels ("aos", 1 step a launch) were never compiled, and a cold run among the
            # three would make their median the slower of the two warm ones
            child(m, "auto-first", short, pinned=False)
        pairs = {m: [] for m in methods}
        autos = {m: [] for m in methods}
        # the methods in turn within each repeat: their pairs are neighbours, so that the
        # ratio of their rates is taken in one phase of this VM's speed
        for k in range(max(1, int(repeats))):
            for m in methods:
                pairs[m].append((child(m, f"warm{k}", short), child(m, f"long{k}", long)))
                for j in range(max(1, int(autos_per_repeat))):
                    autos[m].append(child(m, f"auto{k}-{j}", short, pinned=False))

        def costs(wall, summ, stepping_s):
            parts = {f"{kk}_s": float(summ.get(f"{kk}_s") or 0.0) for kk in keys}
            fixed = wall - stepping_s
            return {"fixed_s": fixed, "wall_s": wall, **parts, "other_s": fixed - sum(parts.values())}

        for method in methods:
            mp = pairs[method]
            nb = int(mp[0][1][1]["n_bodies"])
            rates = [(long - short) * nb / (w1 - w0) if w1 > w0 else float("nan")
                     for (w0, _), (w1, _) in mp]
            rate = float(np.nanmedian(rates))
            warm = [costs(w0, s0, short * nb / rate) for (w0, s0), _ in mp]
            auto = [{**costs(w, summ, float(summ["step_wall_s"])), "layout": summ.get("layout"),
                     "steps_per_launch": summ.get("steps_per_launch")} for w, summ in autos[method]]
            # the run of the median fixed cost (the upper middle of an even count: never the
            # kinder one), whole: its parts add up to its fixed cost, as medians taken key by
            # key would not
            mid = sorted(auto, key=lambda c: c["fixed_s"])[len(auto) // 2]
            fixed_costs = {"warm": {kk: float(np.median([c[kk] for c in warm])) for kk in warm[0]},
                           "warm_auto": {kk: (float(v) if kk.endswith("_s") else v) for kk, v in mid.items()},
                           "warm_auto_runs_fixed_s": [c["fixed_s"] for c in auto],
                           "warm_auto_runs_body_steps_per_s": [float(summ["body_steps_per_s"])
                                                               for _, summ in autos[method]]}
            if method in first_runs:
                fixed_costs = {"first": costs(*first_runs[method], short * nb / rate), **fixed_costs}
            out[method] = {"n_bodies": nb, "body_steps_per_s": rate, "steps": [short, long],
                           "kernel_body_steps_per_s": float(np.median([s1["body_steps_per_s"]
                                                                       for _, (_, s1) in mp])),
                           "walls_s": [float(np.median([p[0][0] for p in mp])),
                                       float(np.median([p[1][0] for p in mp]))],
                           "pairs": [{"walls_s": [p[0][0], p[1][0]], "rate": r, "warm": c}
                                     for p, r, c in zip(mp, rates, warm)],
                           "fixed_costs": fixed_costs}
    return out


def _precision_child(nx: int, ny: int, precision: str, steps: int, reps: int) -> float:
    """In a child process (:func:`precision_pairs`): the median seconds per step of
    ``reps`` timings of ``steps`` steps of the ch. 4 wall (its default layout)."""
    from .sim import Integrator, rbsm_system

    runtime.init("cpu", precision)
    ti = runtime.taichi()
    model = builder.build_wall(nx=nx, ny=ny, **CH4)
    sim = Integrator(rbsm_system(model), 1.0e-6)
    sim.set_state(_state(model))
    sim.warm_up()
    sim.advance(steps, check=False)
    times = []
    for _ in range(reps):
        ti.sync()
        t0 = time.perf_counter()
        sim.advance(steps, check=False)
        ti.sync()
        times.append((time.perf_counter() - t0) / steps)
    return float(np.median(times))


def precision_pairs(nx: int, ny: int, pairs: int = 4, steps: int = 60, reps: int = 8) -> dict:
    """f32 against f64 as neighbours: ``pairs`` times an f64 child process then an f32
    one, each :func:`_precision_child`; the ratio of each pair's f64 step time to its f32
    one (the f32 speed-up), their median and quartiles."""
    env = _child_env()
    code = "import sys; from tibrick.bench import _precision_child as c; print(c({}, {}, sys.argv[1], {}, {}))"
    out = []
    for _ in range(max(1, int(pairs))):
        t = {}
        for p in ("f64", "f32"):
            _, stdout = _child(["-c", code.format(nx, ny, steps, reps), p], env, f"the {p} child")
            t[p] = float(stdout.split()[-1])
        out.append({"f64_s_per_step": t["f64"], "f32_s_per_step": t["f32"], "ratio": t["f64"] / t["f32"]})
    r = [x["ratio"] for x in out]
    return {"median": float(np.median(r)), "q25": float(np.quantile(r, 0.25)), "q75": float(np.quantile(r, 0.75)),
            "pairs": out}


def run_bench(nx: int = 338, ny: int = 433, steps: int = 200, e2e: bool = True, e2e_steps=(200, 2200),
              e2e_methods=("rbsm", "pds"), e2e_first: bool = True, e2e_repeats: int = 3,
              side_reps: int = 15, pairs: int = 4) -> dict:
    """The benchmark table (see the module docstring); returns a JSON-able dict.
    ``e2e``: also time ``tibrick run`` end to end (:func:`end_to_end`: child processes)."""
    model = builder.build_wall(nx=nx, ny=ny, **CH4)
    lm = LatticeModel.bricks()
    dt = 1.0e-6
    u0 = _state(model)
    base = scipy_baseline(model, dt, steps, u0)
    t64 = taichi_run(model, dt, steps, u0, "f64")
    t32 = taichi_run(model, dt, steps, u0, "f32")
    from .sim.system import pds_system

    lat = LatticeModel.bricks(length=2 * CH4["a"][0], height=2 * CH4["a"][1], thickness=2 * CH4["a"][2],
                              density=CH4["density"], k=CH4["k"], h=CH4["h"])
    pds_rows = []
    for kernel in ("assembled", "triangles"):
        r = taichi_run(model, dt, steps, u0, "f64", pds_system(model, lat, kernel=kernel), f"PDS {kernel}")
        pds_rows.append(r)
    bw = bandwidth_probe(model.n_bodies, "f64")
    bw32 = bandwidth_probe(model.n_bodies, "f32")
    sbs = {p: side_by_side(model, dt, u0, p, reps=side_reps) for p in ("f64", "f32")}
    prec = precision_pairs(nx, ny, pairs) if pairs else None
    ref = base["u"]
    norm = np.linalg.norm(ref)
    err64 = float(np.linalg.norm(t64["u"] - ref) / norm)
    err32 = float(np.linalg.norm(t32["u"] - ref) / norm)
    rows = []
    for r, err, roof in ((base, 0.0, bw), (t64, err64, bw), (t32, err32, bw32)):
        rows.append({"code": r["code"], "body_steps_per_s": r["body_steps_per_s"],
                     "vs_scipy": r["body_steps_per_s"] / base["body_steps_per_s"],
                     "vs_roofline": r["body_steps_per_s"] / roof["roofline_body_steps_per_s"],
                     "rel_diff_vs_scipy_f64": err})
    rnorm = np.linalg.norm(t64["u"])
    for r in pds_rows:
        rows.append({"code": r["code"], "body_steps_per_s": r["body_steps_per_s"],
                     "vs_scipy": r["body_steps_per_s"] / base["body_steps_per_s"],
                     "vs_roofline": r["body_steps_per_s"] / bw["roofline_body_steps_per_s"],
                     "step_cost_vs_rbsm_f64": t64["body_steps_per_s"] / r["body_steps_per_s"],
                     "rel_diff_vs_rbsm_f64": float(np.linalg.norm(r["u"] - t64["u"]) / rnorm)})
    e2e_rows, fixed, e2e_res = [], {}, {}
    if e2e:
        e2e_res = end_to_end(nx, ny, e2e_methods, *e2e_steps, dt=dt, first=e2e_first, repeats=e2e_repeats)
        for method, r in e2e_res.items():
            kernel = t64 if method == "rbsm" else next(x for x in pds_rows if "assembled" in x["code"])
            e2e_rows.append({"code": f"tibrick run end to end, {method.upper()} (f64, default outputs)",
                             "body_steps_per_s": r["body_steps_per_s"],
                             "vs_scipy": r["body_steps_per_s"] / base["body_steps_per_s"],
                             "vs_roofline": r["body_steps_per_s"] / bw["roofline_body_steps_per_s"],
                             "vs_kernel": r["body_steps_per_s"] / kernel["body_steps_per_s"],
                             "steps": r["steps"]})
            fixed[method] = r["fixed_costs"]
        if "rbsm" in e2e_res and "pds" in e2e_res:
            # per repeat, RBSM's rate over PDS's (neighbours), then the median
            per = [a["rate"] / b["rate"] for a, b in zip(e2e_res["rbsm"]["pairs"], e2e_res["pds"]["pairs"])]
            e2e_rows[-1]["step_cost_vs_rbsm_f64"] = float(np.nanmedian(per)) if per else float("nan")
            e2e_rows[-1]["step_cost_vs_rbsm_f64_repeats"] = per
    rows.extend(e2e_rows)
    dtc = 2.0 / lm.omega_max()
    tradeoff = []
    for safety in (0.9, 0.5, 0.25, 0.11):
        dts = safety * dtc
        wall_per_ms = 1e-3 / dts * model.n_bodies / t64["body_steps_per_s"]
        ph = {f"phase_err_at_{name}": float(2 / dts * math.asin(min(1.0, w * dts / 2)) / w - 1)
              for name, w in (("omega_spin", lm.omega_spin), ("pulse_1.57e4", 1.57e4))}
        tradeoff.append({"dt_over_dt_crit": safety, "dt": dts, "wall_s_per_simulated_ms": wall_per_ms, **ph})
    return {"case": f"thesis ch.4 wall {nx} x {ny} ({model.n_bodies} bodies), {steps} steps of dt = {dt:g} s",
            "threads": runtime.settings().get("threads"), "rows": rows, "bandwidth_probe": bw,
            "bandwidth_probe_f32": bw32, "f32_over_f64": t32["body_steps_per_s"] / t64["body_steps_per_s"],
            "fixed_costs": fixed, "end_to_end": e2e_res if e2e else {}, "side_by_side": sbs,
            "f32_over_f64_side_by_side": sbs["f32"]["kernel_body_steps_per_s"]["median"]
            / sbs["f64"]["kernel_body_steps_per_s"]["median"],
            "f32_over_f64_pairs": prec,
            "speed_vs_error": tradeoff,
            "notes": "f32 difference is against the f64 scipy path after the same steps; phase errors are "
                     "velocity Verlet's (2/dt) asin(omega dt / 2) / omega - 1"}
