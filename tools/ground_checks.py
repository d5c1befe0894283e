"""The ground-motion checks of docs/ground.md, with their figure.

On a fixed-base 8 x 12 running-bond wall of the thesis's ch.4 blocks (RBSM and PDS):

* resonance: a_g = A sin(w1 t) in a1, w1 the lowest eigenfrequency of the fixed-base
  K, M (eigsh); the first modal coordinate of the relative response against the
  undamped modal solution -Gamma A / (2 w1^2) (sin w1 t - w1 t cos w1 t);
* rigid: a_g = A sin(w1 t / 40) (both components): max |u - u_g| / max |u_g|;
* energy: a Ricker record at f1 with dashpots (RBSM) / rotational damping: work_base
  against the work of the base reactions from the snapshots.

Writes docs/figures/ground_resonance.png and prints the numbers (tests/test_ground.py
asserts the same).

    python tools/ground_checks.py [--out docs/figures]
"""
import argparse
import math
import tempfile
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from tibrick.ground import GroundMotion
from tibrick.scene import load, loads

NX, NY = 8, 12


def text(method, record=None, t_end=0.01, snapshots=(), frame="relative", dof="both", damping=""):
    exc = (f'[[excitation]]\nkind = "ground"\nrecord = "{record}"\ndof = "{dof}"\n' if record else "")
    snaps = "[" + ", ".join(repr(float(s)) for s in snapshots) + "]"
    fields = "fields = []\n" if len(snapshots) else ""
    fr = f'frame = "{frame}"\n' if record else ""
    return (f'[scene]\nname = "ground-check"\nmethod = "{method}"\n[wall]\nnx = {NX}\nny = {NY}\n'
            f'[boundary]\nbottom = "fixed"\n{exc}[damping]\n{damping}[time]\nt_end = {t_end!r}\n'
            f'[output]\nevery = 10\nsnapshots = {snaps}\n{fields}{fr}')


def first_mode(method):
    from tibrick.sim.system import from_scene

    setup = from_scene(loads(text(method)))
    m = setup.model
    K, M, free = setup.system.stiffness_matrix(), m.mass_vector(), m.free_dofs()
    w2, v = eigsh(K[free][:, free].tocsc(), k=3, M=sp.diags(M[free]).tocsc(), sigma=0, which="LM")
    k = int(np.argmin(w2))
    phi = np.zeros(m.n_dof)
    phi[free] = v[:, k]
    return math.sqrt(w2[k]), phi, M


def scene(d: Path, t, a1, a2, method, **kw):
    with open(d / "rec.csv", "w") as fh:
        fh.write("t,a1,a2\n")
        fh.writelines(",".join(f"{v:.17g}" for v in row) + "\n" for row in zip(t, a1, a2))
    (d / "s.toml").write_text(text(method, "rec.csv", **kw))
    return load(d / "s.toml")


def main(argv=None):
    from tibrick.plot.maps import _mpl
    from tibrick.sim import run as simulate
    from tibrick.sim.system import from_scene

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "figures"))
    args = ap.parse_args(argv)
    _, Figure, Canvas = _mpl()
    fig = Figure(figsize=(9, 5.5), dpi=110)
    Canvas(fig)
    axes = fig.subplots(2, 1, sharex=True)
    for ax, method in zip(axes, ("rbsm", "pds")):
        d = Path(tempfile.mkdtemp())
        w1, phi, M = first_mode(method)
        T1 = 2 * math.pi / w1
        # resonance
        t = np.linspace(0.0, 5.05 * T1, 1201)
        A = 2.0
        res = simulate.run(scene(d, t, A * np.sin(w1 * t), 0 * t, method, t_end=5 * T1, dof="a1",
                                 snapshots=np.linspace(T1 / 40, 5 * T1, 200)), write=False, render=False)
        r = np.zeros_like(phi)
        r[0::3] = 1.0
        mphi = phi @ (M * phi)
        gam = phi @ (M * r) / mphi
        ts = np.array(sorted(res.snapshots))
        q = np.array([phi @ (M * res.snapshots[s]["u"].ravel()) / mphi for s in ts])
        tt = np.linspace(0, 5 * T1, 2000)
        qa = -gam * A / (2 * w1 ** 2) * (np.sin(w1 * tt) - w1 * tt * np.cos(w1 * tt))
        qa_s = -gam * A / (2 * w1 ** 2) * (np.sin(w1 * ts) - w1 * ts * np.cos(w1 * ts))
        env = abs(gam) * A * ts[-1] / (2 * w1)
        peaks = [np.abs(q[(ts > k * T1) & (ts <= (k + 1) * T1)]).max()
                 / np.abs(qa_s[(ts > k * T1) & (ts <= (k + 1) * T1)]).max() - 1 for k in range(5)]
        print(f"{method}: f1 = {w1 / 2 / math.pi:.2f} Hz, Gamma = {gam:.4f}; resonance: max |q - q_modal| / "
              f"envelope = {np.abs(q - qa_s).max() / env:.2e}, per-cycle peak ratio - 1 = "
              + ", ".join(f"{p:+.1e}" for p in peaks))
        ax.plot(tt / T1, qa * 1e6, "-", color="0.6", lw=2.5, label="undamped modal solution")
        ax.plot(ts / T1, q * 1e6, ".", ms=3, color="C3", label=f"{method}: phi1^T M y / phi1^T M phi1")
        ax.plot(tt / T1, np.abs(gam) * A * tt / (2 * w1) * 1e6, "--", color="0.4", lw=0.8,
                label="envelope Gamma A t / (2 w1)")
        ax.plot(tt / T1, -np.abs(gam) * A * tt / (2 * w1) * 1e6, "--", color="0.4", lw=0.8)
        ax.set_ylabel("q1 (um)")
        ax.set_title(f"{method}: a_g = {A:g} sin(w1 t), f1 = {w1 / 2 / math.pi:.1f} Hz", fontsize=10)
        ax.legend(fontsize=8, loc="upper left")
        ax.grid(alpha=0.3)
        # rigid
        om = w1 / 40
        T = 2 * math.pi / om
        t = np.linspace(0, T, 801)
        res = simulate.run(scene(d, t, 3 * np.sin(om * t), 1.5 * np.sin(om * t), method, t_end=T, frame="total",
                                 snapshots=np.linspace(T / 8, T, 8)), write=False, render=False)
        g = GroundMotion.from_file(d / "rec.csv")
        umax = np.abs(g.displacement(t)).max(0)
        worst = max(float((np.abs(s["u"][:, :2] - g.displacement(k)).max(0) / umax).max())
                    for k, s in res.snapshots.items())
        print(f"{method}: rigid (Omega = w1/40): max |u - u_g| / max |u_g| = {worst:.2e}")
        # energy
        t = np.linspace(0, 4 * T1, 401)
        x = (math.pi * (w1 / (2 * math.pi)) * (t - 1.5 * T1)) ** 2
        dmp = "mortar_d = 2e6\nmortar_dbar = 1e6\nrotational_zeta = 0.02\n" if method == "rbsm" else \
            "rotational_zeta = 0.02\n"
        sc = scene(d, t, 4 * (1 - 2 * x) * np.exp(-x), np.sin(2.3 * w1 * t) * np.exp(-t / T1), method,
                   t_end=4 * T1, frame="total", damping=dmp)
        sy = from_scene(sc).system
        n, dt = simulate.time_steps(4 * T1, 0.9 * sy.dt_crit())
        res = simulate.run(sc.replace(output={"every": 2, "snapshots": [float(s) for s in np.arange(2, n + 1, 2) * dt]}),
                           write=False, render=False)
        g = GroundMotion.from_file(d / "rec.csv")
        K, C = sy.stiffness_matrix(), sy.damping_matrix()
        mass = res.model.mass_vector().reshape(-1, 3)
        base = np.flatnonzero(res.model.fixed)
        ts = np.array([0.0] + sorted(res.snapshots))
        pw = [0.0] + [float(np.sum(((K @ res.snapshots[s]["u"].ravel() + C @ res.snapshots[s]["v"].ravel())
                                    .reshape(-1, 3)[base, :2] + mass[base, :2] * g.acceleration(s))
                                   @ g.velocity(s))) for s in ts[1:]]
        pw = np.array(pw)
        work = np.concatenate([[0.0], np.cumsum(0.5 * np.diff(ts) * (pw[1:] + pw[:-1]))])
        e = res.energy
        col = np.interp(ts, e["t"], e["work_base"])
        big = np.abs(col).max()
        bal = np.abs(e["total"] - e["total"][0] + e["dissipated"] - e["work_base"]).max() / big
        print(f"{method}: energy: work_base(end) = {col[-1]:.4e} J, max |W_reactions - work_base| / max W = "
              f"{np.abs(work - col).max() / big:.2e}, balance |E - E0 + D - W| / max W = {bal:.2e}, "
              f"dissipated / W = {e['dissipated'][-1] / big:.3f}")
    axes[-1].set_xlabel("t / T1")
    fig.tight_layout()
    out = Path(args.out) / "ground_resonance.png"
    fig.savefig(out)
    print(out)


if __name__ == "__main__":
    main()
