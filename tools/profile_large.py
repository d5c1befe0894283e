"""Phase-by-phase profile of a scene's run path (time and memory), for large walls.

    python tools/profile_large.py scenes/large_wall_1e6.toml [--steps 1000] [--precision f64]

Runs the same calls as ``tibrick run`` (:func:`tibrick.sim.run._run`), in order, and
prints one line per phase: wall and CPU seconds (CPU: all threads; on a shared
machine the steadier figure), resident memory after it and the process's
peak so far (MB), and the peak per body (bytes).  Nothing is written.  The figures
in docs/performance.md ("Large walls") come from this script and from
``/usr/bin/time -v python -m tibrick run ...``.
"""
from __future__ import annotations

import argparse
import json
import resource
import time


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--steps", type=int, default=None, help="steps to time (default: the scene's)")
    ap.add_argument("--precision", choices=("f32", "f64"), default=None)
    ap.add_argument("--json", default=None, help="write the phases here too")
    args = ap.parse_args(argv)

    rows, n_bodies = [], [1]
    clock = [time.perf_counter(), cpu_s()]

    def phase(name, **extra):
        now, cpu = time.perf_counter(), cpu_s()
        rows.append(dict(phase=name, s=now - clock[0], cpu_s=cpu - clock[1], rss_mb=rss_mb(), peak_mb=peak_mb(),
                         **extra))
        r = rows[-1]
        print(f"{name:28s} {r['s']:8.2f} s  cpu {r['cpu_s']:8.2f} s   rss {r['rss_mb']:8.0f} MB   peak {r['peak_mb']:8.0f} MB"
              f"   peak/body {r['peak_mb'] * 2**20 / n_bodies[0]:7.0f} B"
              + "".join(f"   {k} {v}" for k, v in extra.items()), flush=True)
        clock[0], clock[1] = time.perf_counter(), cpu_s()

    from tibrick import runtime
    from tibrick.scene import load
    from tibrick.sim import system as sysm
    from tibrick.sim.integrator import Integrator
    from tibrick.sim.run import time_steps
    from tibrick.theory.continuum import LatticeModel

    scene = load(args.scene, [])
    settings = runtime.ensure(None, args.precision or scene.precision)
    phase("import, load, ti.init")
    model = sysm.build_model(scene)
    n_bodies[0] = model.n_bodies
    phase("build model", bodies=model.n_bodies, contacts=model.n_contacts)
    lattice = LatticeModel.from_scene(scene)
    terms = sysm.rbsm_terms(model, scene.damping.rotational_zeta, scene.damping.mortar_d,
                            scene.damping.mortar_dbar, lattice.omega_spin)
    from tibrick.sim.excite import Pulse

    pulses = [Pulse.at(model, ex.at, ex.dof, ex.amplitude, ex.omega) for ex in scene.excitation
              if ex.kind == "pulse"]
    system = sysm.System(model, terms, pulses)
    phase("lattice, terms (BlockSparse)")
    dtc = system.dt_crit()
    phase("dt_crit", dt_crit=f"{dtc:.6g}")
    dt_req = scene.time.dt_safety * dtc if scene.time.dt == "auto" else float(scene.time.dt)
    n_steps, dt = time_steps(scene.time.t_end, dt_req)
    n_steps = args.steps or n_steps
    sim = Integrator(system, dt, dt_crit=dtc)
    sim.set_state(None)
    phase("integrator (classes, upload)", classes=sim.n_classes)
    sim.warm_up()
    phase("warm_up (compile)")
    sim.advance(n_steps, check=False)
    import taichi as ti

    ti.sync()
    dt_adv, cpu_adv = time.perf_counter() - clock[0], cpu_s() - clock[1]
    phase("advance", steps=n_steps, body_steps_per_s=f"{n_steps * model.n_bodies / dt_adv:.3g}",
          body_steps_per_cpu_s=f"{n_steps * model.n_bodies / cpu_adv:.3g}")
    e = sim.energy()
    phase("energy()", total=f"{e['total']:.4g}")
    sim.energy()
    phase("energy() again")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(scene=args.scene, precision=settings["precision"], n_bodies=model.n_bodies,
                           phases=rows), f, indent=1)


if __name__ == "__main__":
    main()
