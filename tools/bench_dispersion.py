"""Time the analytical dispersion: N wave vectors x 3 models (GEC, CFSTE, CFIS).

    python tools/bench_dispersion.py [--n 100000] [--repeat 3]

Prints the best wall time of each model and the total; the issue asks for
1e5 wave vectors x 3 models under 1 s on the project's 2-core machine.
"""
import argparse
import time

import numpy as np

from tibrick.theory.continuum import MODELS, LatticeModel


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    for name, lm in (("ch4 bricks", LatticeModel.bricks()), ("hex spheres", LatticeModel.spheres())):
        xi = rng.uniform(-1, 1, (args.n, 2)) * lm.xi_zone_edge(0)
        total = 0.0
        parts = []
        for model in MODELS:
            best = min(_timed(lm, xi, model) for _ in range(args.repeat))
            total += best
            parts.append(f"{model} {best:.3f} s")
        print(f"{name}: {args.n} wave vectors: " + ", ".join(parts) + f"; all three {total:.3f} s "
              f"({3 * args.n / total:.3g} wave vectors/s)")


def _timed(lm, xi, model):
    t0 = time.perf_counter()
    lm.omega(xi, model)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
