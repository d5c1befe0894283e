"""Write a small synthetic ground-motion record: scenes/ricker_ground.csv.

A Ricker wavelet (the second derivative of a Gaussian) in each component,

    a(t) = A (1 - 2 (pi f (t - t0))^2) exp(-(pi f (t - t0))^2),

horizontal a1: A = 5 m/s^2 (about 0.5 g), f = 250 Hz (near the first mode of
scenes/wall_ground_motion.toml, 268 Hz); vertical a2: A = 1.5 m/s^2, f = 400 Hz;
both centred at t0 = 1.5 / f so that they start from (numerically) zero.  A Ricker
acceleration integrates to a zero velocity and a zero displacement, so the base
comes back to rest where it started.  Samples every 1e-4 s from 0 to 30 ms, the CSV
header ``t,a1,a2`` of the contract (docs/interface.md, docs/ground.md).

    python tools/make_ground_record.py [--out scenes/ricker_ground.csv]
"""
import argparse
from pathlib import Path

import numpy as np


def ricker(t, amplitude: float, f: float, t0: float) -> np.ndarray:
    x = (np.pi * f * (t - t0)) ** 2
    return amplitude * (1.0 - 2.0 * x) * np.exp(-x)


def record(dt: float = 1e-4, t_end: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    t = np.round(np.arange(0.0, t_end + 0.5 * dt, dt), 10)
    a1 = ricker(t, 5.0, 250.0, 1.5 / 250.0)
    a2 = ricker(t, 1.5, 400.0, 1.5 / 400.0)
    return t, np.column_stack([a1, a2])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "scenes" / "ricker_ground.csv"))
    args = ap.parse_args(argv)
    t, a = record()
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write("t,a1,a2\n")
        fh.writelines(f"{s:.10g},{x:.10g},{y:.10g}\n" for s, (x, y) in zip(t, a))
    print(args.out)


if __name__ == "__main__":
    main()
