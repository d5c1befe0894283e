"""What bounds the RBSM step on the CPU: two hand-written Taichi kernels on the ch. 4
wall's state layout (146,570 bodies, u in two ping-pong buffers of vec3, w, a class
tag), timed in turn with the same statistic:

* ``minimal``: the step's memory traffic alone (read u_i and w_i, write u and w: the
  96 B per body-step of the copy roofline), no force;
* ``full1`` / ``full4``: the same plus the dominant class's force as tibrick compiles
  it (the diagonal 3x3 block and six neighbours' cross blocks as constants: 63
  multiply-adds and six neighbour loads per body), one step or four steps a launch.

    python tools/kernel_floor.py f64|f32

If ``full`` runs at tibrick's kernel rate while ``minimal`` runs at or above the copy
roofline, the step is bound by its arithmetic, not by memory (docs/performance.md).
"""
import sys
import time

import numpy as np

from tibrick import runtime

runtime.init("cpu", sys.argv[1] if len(sys.argv) > 1 else "f64")
ti = runtime.taichi()
ft = runtime.float_type()
N = 146570; nx = 338
U = ti.Vector.field(3, ft, shape=(N, 2)); W = ti.Vector.field(3, ft, shape=N); tag = ti.field(ti.i32, shape=N)
flag = ti.field(ti.i32, shape=16)
offs = [-1, 1, -nx, -nx + 1, nx, nx - 1]
rng = np.random.default_rng(0)
C = [rng.standard_normal((3, 3)).tolist() for _ in offs]
S = rng.standard_normal((3, 3)).tolist()
@ti.kernel
def minimal(p: ti.i32):
    for i in range(N):
        q = 1 - p
        w = W[i] + 1e-6 * U[i, p]
        W[i] = w
        U[i, q] = U[i, p] + 1e-6 * w
@ti.kernel
def full(p: ti.i32, nsub: ti.template()):
    for s in ti.static(range(nsub)):
        for i in range(nx + 1, N - nx - 1):
            pp = (p + s) % 2
            q = 1 - pp
            c = tag[i]
            fl = flag[c]
            if fl == 0:
                ui = U[i, pp]
                f = ti.Vector.zero(ft, 3)
                for r, k in ti.static(ti.ndrange(3, 3)):
                    f[r] -= S[r][k] * ui[k]
                for sidx in ti.static(range(6)):
                    uj = U[i + offs[sidx], pp]
                    for r, k in ti.static(ti.ndrange(3, 3)):
                        f[r] -= C[sidx][r][k] * uj[k]
                w = W[i] + 1e-6 * f * 0.5
                W[i] = w
                U[i, q] = ui + 1e-6 * w
for f in (lambda: minimal(0), lambda: full(0, 1), lambda: full(0, 4)):
    f(); ti.sync()
res = {"minimal": [], "full1": [], "full4": []}
for rep in range(15):
    for k, f, n in (("minimal", lambda: minimal(0), 1), ("full1", lambda: full(0, 1), 1), ("full4", lambda: full(0, 4), 4)):
        ti.sync(); t0 = time.perf_counter()
        for _ in range(40 // n): f()
        ti.sync(); res[k].append(N * 40 / (time.perf_counter() - t0) / 1e6)
print(runtime.precision(), {k: round(float(np.median(v)), 1) for k, v in res.items()})
