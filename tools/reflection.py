"""The reflection table of docs/boundaries.md: p- and s-packets at normal incidence and at
45 degrees against a free, a fixed and the two absorbing edges (issue 10).

    python tools/reflection.py [--out docs/reflection.json] [--quick]

Each row is :func:`tibrick.sim.reflection.measure` (ten brick lengths per wavelength,
the thesis ch.4 wall's bricks and mortar); the runs of one wave and angle share the
reference wall.  Prints a Markdown table and writes the rows as JSON.  ``--quick``:
normal-incidence p only.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tibrick.sim.reflection import measure  # noqa: E402
from tibrick.sim import absorbing  # noqa: E402

# the most damped edge first: its dt (0.9 dt_crit) serves every run of a case
EDGES = [dict(edge="absorbing", absorber="layer", layer=10), dict(edge="free"), dict(edge="fixed"),
         dict(edge="absorbing", absorber="viscous"), dict(edge="absorbing", absorber="layer", layer=20),
         dict(edge="absorbing", absorber="layer", layer=20, dashpots=False)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/reflection.json")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    cases = [("p", 0.0)] if args.quick else [("p", 0.0), ("s", 0.0), ("p", 45.0), ("s", 45.0)]
    rows = []
    print("| wave | angle | edge | amplitude ratio | energy ratio | bodies | s |")
    print("|---|---|---|---|---|---|---|")
    for wave, angle in cases:
        cache = {}
        # one dt for every edge of this case: the most damped edge's (the reference is shared)
        dt = None
        for kw in EDGES:
            t0 = time.perf_counter()
            r = measure(wave, angle, cache=cache, dt=dt, **kw)
            dt = r["dt"]
            r["wall_s"] = time.perf_counter() - t0
            r["dashpots"] = kw.get("dashpots", True) if kw["edge"] == "absorbing" else None
            name = kw["edge"] if kw["edge"] != "absorbing" else (
                f"absorbing, {kw['absorber']}" + (f" {kw['layer']}" if kw.get("layer") else "")
                + ("" if kw.get("dashpots", True) else ", no dashpots"))
            r["label"] = name
            rows.append(r)
            print(f"| {wave} | {angle:g} | {name} | {r['amplitude']:.4f} | {r['energy']:.2e} | "
                  f"{r['bodies'][0]} | {r['wall_s']:.0f} |", flush=True)
    Path(args.out).write_text(json.dumps(dict(eta_layer=absorbing.ETA_LAYER, rows=rows), indent=1,
                                         default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
