"""dt_crit of a large model without a global matrix: Lanczos on a Taichi block matvec.

:func:`tibrick.operators.assemble.dt_crit` runs Lanczos on a scipy CSR copy of
M^-1/2 K M^-1/2: 63 nonzeros per body (7 blocks of 3x3), 12 bytes each, plus the
COO it is assembled from, about 3.4 kB per body at its peak.  At 1e7 bodies that is
34 GB.  Here the same operator is applied matrix-free, straight from the
:class:`~tibrick.operators.blocksparse.BlockSparse` tables the integrator gathers
from (per body: its slots' neighbour and block ids, int32; the blocks themselves are
a table of a few dozen 3x3 matrices), in f64 whatever the run's precision:

    (A q)_i = s_i (D[diag_id_i] (s_i q_i) + sum_slots X[cross_id] (s_j q_j)),

with s = M^-1/2 on the free DOFs and 0 on the fixed ones, so the Krylov space never
leaves the free DOFs and A's largest eigenvalue is that of the restricted matrix.
The Lanczos recurrence, its stopping rule and its lattice-informed start vector are
those of :mod:`tibrick.operators.assemble` (:func:`~tibrick.operators.assemble._lanczos_max`,
:func:`~tibrick.operators.assemble._start_vector`), so the result is the same
omega_max to the Lanczos tolerance (a Ritz value, a lower bound of the true
omega_max^2 converged to ``tol``; tests/test_large.py compares the two paths).

:func:`dt_crit` is what :meth:`tibrick.sim.system.System.dt_crit` uses for a model
of more than :data:`MATRIX_FREE_ABOVE` bodies.
"""

import math

import numpy as np
import taichi as ti

from .. import runtime
from ..errors import InputError
from ..geometry.model import Model
from ..operators.blocksparse import BlockSparse

#: bodies above which System.dt_crit runs Lanczos matrix-free (below: the CSR path,
#: whose figures every existing scene and test was made with)
MATRIX_FREE_ABOVE = 500_000


@runtime.data_oriented
class BlockMatvec:
    """q (N, 3) -> S A S q for a :class:`BlockSparse` A and a diagonal S (N, 3), f64,
    one parallel loop over bodies (gather: no atomics).  Callable as ``op @ v`` on a
    flat (3N,) vector, which is all the Lanczos recurrence needs."""

    def __init__(self, op: BlockSparse, scale: np.ndarray):
        self.n, self.ns = op.n, op.ns
        self.shape = (3 * self.n, 3 * self.n)
        self.col = np.ascontiguousarray(np.where(op.col >= 0, op.col, 0), dtype=np.int32)
        self.cid = np.ascontiguousarray(op.cross_id, dtype=np.int32)
        self.did = np.ascontiguousarray(op.diag_id, dtype=np.int32)
        self.cross = np.ascontiguousarray(op.cross if len(op.cross) else np.zeros((1, 3, 3)), dtype=np.float64)
        self.diag = np.ascontiguousarray(op.diag, dtype=np.float64)
        self.s = np.ascontiguousarray(np.asarray(scale, np.float64).reshape(self.n, 3))
        self.calls = 0

    @ti.kernel
    def _k_apply(self, y: ti.types.ndarray(dtype=ti.f64, ndim=2), out: ti.types.ndarray(dtype=ti.f64, ndim=2),
                 s: ti.types.ndarray(dtype=ti.f64, ndim=2), col: ti.types.ndarray(dtype=ti.i32, ndim=2),
                 cid: ti.types.ndarray(dtype=ti.i32, ndim=2), did: ti.types.ndarray(dtype=ti.i32, ndim=1),
                 cross: ti.types.ndarray(dtype=ti.f64, ndim=3), diag: ti.types.ndarray(dtype=ti.f64, ndim=3)):
        # y = S q (scaled on the host, once per product): out_i = s_i (D y_i + sum X y_j)
        for i in range(y.shape[0]):
            d = did[i]
            x0, x1, x2 = y[i, 0], y[i, 1], y[i, 2]
            f0 = diag[d, 0, 0] * x0 + diag[d, 0, 1] * x1 + diag[d, 0, 2] * x2
            f1 = diag[d, 1, 0] * x0 + diag[d, 1, 1] * x1 + diag[d, 1, 2] * x2
            f2 = diag[d, 2, 0] * x0 + diag[d, 2, 1] * x1 + diag[d, 2, 2] * x2
            for k in ti.static(range(self.ns)):
                o = cid[i, k]
                if o >= 0:
                    j = col[i, k]
                    y0, y1, y2 = y[j, 0], y[j, 1], y[j, 2]
                    f0 += cross[o, 0, 0] * y0 + cross[o, 0, 1] * y1 + cross[o, 0, 2] * y2
                    f1 += cross[o, 1, 0] * y0 + cross[o, 1, 1] * y1 + cross[o, 1, 2] * y2
                    f2 += cross[o, 2, 0] * y0 + cross[o, 2, 1] * y1 + cross[o, 2, 2] * y2
            out[i, 0] = s[i, 0] * f0
            out[i, 1] = s[i, 1] * f1
            out[i, 2] = s[i, 2] * f2

    def __matmul__(self, v: np.ndarray) -> np.ndarray:
        y = np.asarray(v, np.float64).reshape(self.n, 3) * self.s
        out = np.empty_like(y)
        self._k_apply(y, out, self.s, self.col, self.cid, self.did, self.cross, self.diag)
        self.calls += 1
        return out.reshape(-1)


def omega_max(model: Model, op: BlockSparse, tol: float = 1e-8, maxiter: int = 5000) -> float:
    """Largest natural frequency (rad/s) of the free DOFs of ``op`` (a stiffness, N x N
    blocks) with the model's masses: :func:`tibrick.operators.assemble.omega_max_of`
    without a matrix (see the module docstring)."""
    from .. import runtime
    from ..operators import assemble          # here: importing this module stays scipy-free

    runtime.ensure(None, None)                 # Taichi initialised (keeps the current settings)
    free = model.free_dofs()
    if len(free) == 0:
        raise InputError("every body is fixed: the model has no free DOF")
    mv = model.mass_vector()
    s_free = 1.0 / np.sqrt(mv[free])
    scale = np.zeros(model.n_dof)
    scale[free] = s_free
    a = BlockMatvec(op, scale)
    v = np.zeros(model.n_dof)
    v[free] = assemble._start_vector(model, free, s_free)
    lam = assemble._lanczos_max(a, v, tol, maxiter)
    return math.sqrt(max(lam, 0.0))


def dt_crit(model: Model, op: BlockSparse, tol: float = 1e-8) -> float:
    """2 / omega_max of ``op`` (:func:`omega_max`), cached on the model with the operator."""
    key = ("dt_crit_matrix_free", id(op), tol)
    if key not in model._cache:
        w = omega_max(model, op, tol)
        model._cache[key] = math.inf if w == 0.0 else 2.0 / w
    return model._cache[key]
