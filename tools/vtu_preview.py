"""Draw a tibrick .vtu file as read back with meshio: what ParaView is given.

    python tools/vtu_preview.py RUN_DIR/vtk/t_<seconds>.vtu PNG [--field umag]
                                [--window X0,X1,Y0,Y1] [--warp 60]

Left: the field per cell (brick polygons) or per point (spheres) over the whole
wall; right: the window (default: 0.5 m x 0.3 m around the centre) with each brick's
corners moved by ``corner_displacement`` x ``--warp``, as ParaView's *Warp By Vector*
draws them.  No ParaView is needed: matplotlib draws the polygons meshio reads.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("vtu")
    ap.add_argument("png")
    ap.add_argument("--field", default="umag")
    ap.add_argument("--window", default="-0.25,0.25,-0.15,0.15", help="x0,x1,y0,y1 in m")
    ap.add_argument("--warp", type=float, default=60.0, help="scale of corner_displacement")
    args = ap.parse_args(argv)

    import matplotlib
    matplotlib.use("Agg")
    import meshio
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure

    m = meshio.read(args.vtu)
    x0, x1, y0, y1 = (float(v) for v in args.window.split(","))
    fig = Figure(figsize=(11, 5.2), dpi=110)
    axes = fig.subplots(1, 2)
    pts = m.points[:, :2]
    if m.cells[0].type == "vertex":                          # spheres: points
        vals = np.asarray(m.point_data[args.field], float)
        vmax = np.nanmax(np.abs(vals)) or 1.0
        for ax, lim in zip(axes, (None, (x0, x1, y0, y1))):
            sc = ax.scatter(pts[:, 0], pts[:, 1], c=vals / vmax, s=4 if lim is None else 40, cmap="turbo")
            if lim:
                ax.set_xlim(lim[0], lim[1])
                ax.set_ylim(lim[2], lim[3])
            ax.set_aspect("equal")
            fig.colorbar(sc, ax=ax, shrink=0.8, label=f"{args.field} / max")
    else:
        cells = m.cells[0].data
        vals = np.asarray(m.cell_data[args.field][0], float)
        vmax = np.nanmax(np.abs(vals)) or 1.0
        disp = m.point_data["corner_displacement"][:, :2]
        for ax, (lim, scale, title) in zip(axes, (
                (None, 0.0, f"{args.field} per polygon cell (read back with meshio)"),
                ((x0, x1, y0, y1), args.warp, f"corners warped by corner_displacement x {args.warp:g}"))):
            p = pts + scale * disp
            poly = p[cells]
            if lim is None:
                sel = np.ones(len(cells), bool)
            else:
                c = poly.mean(1)
                pad = 0.1 * max(lim[1] - lim[0], lim[3] - lim[2])
                sel = ((c[:, 0] > lim[0] - pad) & (c[:, 0] < lim[1] + pad)
                       & (c[:, 1] > lim[2] - pad) & (c[:, 1] < lim[3] + pad))
            pc = PolyCollection(poly[sel], array=vals[sel] / vmax, cmap="turbo",
                                edgecolors="k" if lim else "none", linewidths=0.3)
            ax.add_collection(pc)
            if lim is None:
                lo, hi = pts.min(0), pts.max(0)
                ax.set_xlim(lo[0], hi[0])
                ax.set_ylim(lo[1], hi[1])
            else:
                ax.set_xlim(lim[0], lim[1])
                ax.set_ylim(lim[2], lim[3])
            ax.set_aspect("equal")
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("x (m)")
            fig.colorbar(pc, ax=ax, shrink=0.8, label=f"{args.field} / max|{args.field}| = {vmax:.3g}")
    fig.suptitle(args.vtu, fontsize=9)
    fig.tight_layout()
    fig.savefig(args.png)
    print(args.png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
