"""Sampling on the device: weighted sums of body states into a device buffer.

Strips (averages across the strip width at each position along it) and probes
(one body each) are rows of one sparse matrix W (n_rows, N).  At a sample step
:meth:`DeviceSampler.sample` runs one gather kernel, ``buf[k, r] = sum_e
w[e] u[col[e]]`` over the row's few entries, reading the state's current
displacement field in place, so the step loop never copies the state to the
host; :meth:`DeviceSampler.to_numpy` fetches the whole record once at the end.

With ``accelerations=True`` (probes) each sample also records ``W @ a_n``, the
integrator's acceleration at that step (:meth:`tibrick.sim.integrator.Integrator.
sample_accelerations`: one kernel for u and a_n, pass 1 of the terms that have one,
then only the sampled bodies), fetched by :meth:`DeviceSampler.accelerations`.
"""

import numpy as np
import taichi as ti
from scipy import sparse

from .. import runtime


@ti.data_oriented
class DeviceSampler:
    """Samples ``W @ u`` of a :class:`~tibrick.sim.state.State` at up to ``n_samples`` times.

    Args:
      weights: (n_rows, N) scipy.sparse matrix (CSR after conversion).
      n_samples: capacity of the record.
      accelerations: also record ``W @ a_n`` (then :meth:`sample` needs the integrator).
    """

    def __init__(self, weights, n_samples: int, accelerations: bool = False):
        w = sparse.csr_matrix(weights)
        self.n_rows = int(w.shape[0])
        self.n_samples = int(n_samples)
        self.count = 0
        ft = runtime.float_type()
        nnz = max(int(w.nnz), 1)
        self.indptr = ti.field(ti.i32, shape=self.n_rows + 1)
        self.col = ti.field(ti.i32, shape=nnz)
        self.w = ti.field(ft, shape=nnz)
        self.buf = ti.Vector.field(3, ft, shape=(max(self.n_samples, 1), max(self.n_rows, 1)))
        self.with_accel = bool(accelerations)
        # a few rows of a few entries: on the CPU one thread gathers them (Taichi's parallel
        # dispatch, about 85 us a loop here, costs more than the gather)
        self.serial = runtime.arch() == "cpu"
        self.abuf = (ti.Vector.field(3, ft, shape=(max(self.n_samples, 1), max(self.n_rows, 1)))
                     if self.with_accel else None)
        self.indptr.from_numpy(w.indptr.astype(np.int32))
        if w.nnz:
            self.col.from_numpy(w.indices.astype(np.int32))
            self.w.from_numpy(w.data.astype(runtime.np_float()))

    @ti.kernel
    def _gather(self, k: ti.i32, U: ti.template(), p: ti.i32):
        if ti.static(self.serial):
            ti.loop_config(serialize=True)
        for r in range(self.n_rows):
            acc = ti.Vector.zero(self.w.dtype, 3)
            for e in range(self.indptr[r], self.indptr[r + 1]):
                acc += self.w[e] * U[self.col[e], p]
            self.buf[k, r] = acc

    def sample(self, state, integrator=None) -> None:
        """Record W @ u of the state's current step (no host copy), and W @ a_n with
        ``accelerations`` (``integrator``: the :class:`~tibrick.sim.integrator.Integrator`
        that owns ``state``)."""
        if self.count >= self.n_samples:
            raise IndexError(f"sampler full ({self.n_samples} samples)")
        if self.with_accel and (integrator is None or integrator.state is not state):
            raise ValueError("an acceleration sampler needs the integrator of the state it samples")
        if self.n_rows:
            if self.with_accel:                   # u and a_n in one launch
                integrator.sample_accelerations(self.indptr, self.col, self.w, self.abuf, self.count, self.buf)
            else:
                self._gather(self.count, state.u_field(), state.parity)
        self.count += 1

    def records(self) -> dict:
        """The samples so far in the record's own precision (a checkpoint: :meth:`restore`):
        ``u`` (count, n_rows, 3) and, with accelerations, ``a``."""
        out = {"u": self.buf.to_numpy()[: self.count]}
        if self.with_accel:
            out["a"] = self.abuf.to_numpy()[: self.count]
        return out

    def restore(self, rec: dict) -> None:
        """Put back the samples of :meth:`records` (a resumed run appends to them)."""
        for key, fld in (("u", self.buf), ("a", self.abuf)):
            if fld is None:
                continue
            have = np.asarray(rec[key])
            full = fld.to_numpy()
            if have.shape[0] > full.shape[0] or have.shape[1:] != full.shape[1:]:
                raise ValueError(f"{have.shape[0]} samples of shape {have.shape[1:]}; this record holds "
                                 f"{self.n_samples} of {full.shape[1:]}")
            full[: have.shape[0]] = have
            fld.from_numpy(full)
            self.count = int(have.shape[0])

    def to_numpy(self) -> np.ndarray:
        """(count, n_rows, 3) float64: the record so far."""
        if not self.n_rows:
            return np.zeros((self.count, 0, 3))
        return self.buf.to_numpy()[: self.count].astype(np.float64)

    def accelerations(self) -> np.ndarray:
        """(count, n_rows, 3) float64: the W @ a_n record so far (``accelerations=True``)."""
        if not self.with_accel:
            raise ValueError("this sampler records no accelerations (accelerations=False)")
        if not self.n_rows:
            return np.zeros((self.count, 0, 3))
        return self.abuf.to_numpy()[: self.count].astype(np.float64)
