"""Sweep h/k on a small running-bond wall and plot the measured horizontal p-wave
speed against the lattice prediction (Table 4.1: c_p(0) = sqrt(k a2 (eta + 4 zeta) /
(2 rho zeta^2)), eta = h/k, zeta = a2/a1).

    python examples/sweep_hk.py [--out sweep_hk.png]

Each run drives the centre brick horizontally (u1) and tracks the crest of u1 along
the horizontal strip between two times.
"""
import argparse
import math

import numpy as np

from tibrick.sim import run as simulate
from tibrick.analysis.fronts import crest_position
from tibrick.scene import from_dict


def measured_p0(k, h, omega=4.0e4, t1=4.5e-4, t2=7.0e-4):
    scene = from_dict({
        "scene": {"name": f"sweep-{h / k:.3g}"},
        "wall": {"pattern": "running_bond", "nx": 161, "ny": 81},
        "mortar": {"k": k, "h": h},
        "excitation": [{"kind": "pulse", "dof": "u1", "amplitude": 0.002, "omega": omega}],
        "analysis": {"strips": ["horizontal"], "strip_width": 1, "every": 2},
        "time": {"t_end": t2, "dt": 2.0e-6},
        "output": {"snapshots": [t2], "fields": ["umag"]},
    })
    res = simulate.run(scene, write=False)
    c = res.lattice.speeds([0])["p"][0]
    s, t = res.strips["horizontal"], res.strip_t
    one = s["x"] > 0
    pos = []
    for tt in (t1, t2):
        i = int(np.argmin(np.abs(t - tt)))
        near = c * (t[i] - 4 * math.pi / (3 * omega))
        pos.append((t[i], crest_position(s["x"][one], s["u"][i, one, 0], near, 0.25 * near)))
    (ta, da), (tb, db) = pos
    return (db - da) / (tb - ta), c


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="sweep_hk.png")
    args = ap.parse_args(argv)
    k = 5.12e11
    ratios = [0.1, 0.2, 0.4336, 0.7, 1.0]
    rows = []
    for r in ratios:
        meas, pred = measured_p0(k, r * k)
        rows.append((r, meas, pred))
        print(f"h/k = {r:6.4f}: measured p(0) = {meas:8.1f} m/s, predicted {pred:8.1f} m/s "
              f"({meas / pred - 1:+.2%})")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r, m, p = np.array(rows).T
    eta = np.linspace(0.05, 1.05, 200)
    a1, a2, rho = 0.03, 0.015, 1850.0
    zeta = a2 / a1
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    ax.plot(eta, np.sqrt(k * a2 * (eta + 4 * zeta) / (2 * rho * zeta ** 2)), "k-", label="Table 4.1")
    ax.plot(r, m, "o", color="tab:red", label="RBSM crest")
    ax.set_xlabel("h / k")
    ax.set_ylabel("p-wave speed at 0 deg (m/s)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out)
    print(args.out)


if __name__ == "__main__":
    main()
