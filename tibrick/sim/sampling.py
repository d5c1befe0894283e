"""Sampling on the device: weighted sums of body states, a few rows per sample.

Strips (averages across the strip width at each position along it) and probes
(one body each) are rows of one sparse matrix W (n_rows, N): a scipy.sparse matrix,
or :class:`Rows`, the same CSR arrays built with numpy alone (a run builds its
weights so and never imports scipy.sparse).  At a sample step
:meth:`DeviceSampler.sample` runs one gather kernel, ``record[k, r] = sum_e
w[e] u[col[e]]`` over the row's few entries, reading the state's current
displacement field in place, so the step loop never copies the state to the
host: the kernel writes each sample's few rows into its slot of the record, a host
array (in place on the CPU), which :meth:`DeviceSampler.to_numpy` returns.

With ``accelerations=True`` (probes) each sample also records ``W @ a_n``, the
integrator's acceleration at that step (:meth:`tibrick.sim.integrator.Integrator.
sample_accelerations`: one kernel for u and a_n, pass 1 of the terms that have one,
then only the sampled bodies), returned by :meth:`DeviceSampler.accelerations`.
"""

from typing import NamedTuple

import numpy as np
import taichi as ti

from .. import runtime
from .upload import Upload, queued

#: rows of at most this many entries are summed by straight-line code, one guarded term per
#: entry (:func:`row_sum`): a strip's point weighs two bodies (its hat weights) in each of
#: the strip's ``analysis.strip_width`` body rows, more where a row has half bricks (4 to 7
#: entries in the ch. 4 wall's strips, strip_width 3); a probe's row is one body
ROW_UNROLL = 8


class Rows(NamedTuple):
    """A CSR matrix (n_rows, n_cols) as scipy.sparse keeps it after ``tocsr()``: the
    entries of each row by increasing column, duplicates summed, explicit zeros kept."""

    indptr: np.ndarray              # (n_rows + 1,) int64
    indices: np.ndarray             # (nnz,) int64 columns
    data: np.ndarray                # (nnz,) float64
    shape: tuple[int, int]

    @property
    def nnz(self) -> int:
        return int(len(self.data))

    @classmethod
    def from_coo(cls, data, rows, cols, shape) -> "Rows":
        """``scipy.sparse.csr_matrix((data, (rows, cols)), shape)``'s arrays."""
        data = np.asarray(data, np.float64).reshape(-1)
        rows, cols = np.asarray(rows, np.int64).reshape(-1), np.asarray(cols, np.int64).reshape(-1)
        n_rows, n_cols = int(shape[0]), int(shape[1])
        if len(rows) and (rows.min() < 0 or rows.max() >= n_rows or cols.min() < 0 or cols.max() >= n_cols):
            raise ValueError(f"an entry lies outside the shape {(n_rows, n_cols)}")
        stride = max(n_cols, 1)
        key = rows * stride + cols
        order = np.argsort(key, kind="stable")
        key, data = key[order], data[order]
        first = np.ones(len(key), bool)
        first[1:] = key[1:] != key[:-1]
        starts = np.flatnonzero(first)
        summed = np.add.reduceat(data, starts) if len(data) else data     # duplicates, in input order
        key = key[starts]
        r = key // stride
        indptr = np.zeros(n_rows + 1, np.int64)
        np.cumsum(np.bincount(r, minlength=n_rows), out=indptr[1:])
        return cls(indptr, key % stride, summed, (n_rows, n_cols))

    @classmethod
    def vstack(cls, blocks) -> "Rows":
        """The rows of ``blocks`` (each :class:`Rows`, the same n_cols) one after another."""
        blocks = list(blocks)
        n_cols = blocks[0].shape[1]
        if any(b.shape[1] != n_cols for b in blocks):
            raise ValueError("vstack: the blocks have different numbers of columns")
        ptr, off = [np.zeros(1, np.int64)], 0
        for b in blocks:
            ptr.append(np.asarray(b.indptr[1:], np.int64) + off)
            off += b.nnz
        return cls(np.concatenate(ptr), np.concatenate([np.asarray(b.indices, np.int64) for b in blocks]),
                   np.concatenate([np.asarray(b.data, np.float64) for b in blocks]),
                   (sum(b.shape[0] for b in blocks), n_cols))

    def to_scipy(self):
        """The same matrix as a scipy.sparse CSR matrix."""
        from scipy import sparse

        return sparse.csr_matrix((self.data, self.indices, self.indptr), shape=self.shape)

    def __matmul__(self, x):
        """W @ x for x (n_cols, ...) (numpy)."""
        x = np.asarray(x)
        prod = self.data.reshape((-1,) + (1,) * (x.ndim - 1)) * x[self.indices]
        out = np.zeros((self.shape[0],) + x.shape[1:], np.result_type(self.data, x))
        np.add.at(out, np.repeat(np.arange(self.shape[0]), np.diff(self.indptr)), prod)
        return out


def row_width(indptr) -> int:
    """The ``width`` of :func:`row_sum` for CSR rows (``indptr`` (n_rows + 1,)): their most
    entries when that is at most :data:`ROW_UNROLL`, else 0 (a loop)."""
    indptr = np.asarray(indptr)
    most = int(np.diff(indptr).max()) if len(indptr) > 1 else 0
    return most if most <= ROW_UNROLL else 0


@ti.func
def row_sum(ptr: ti.template(), col: ti.template(), wt: ti.template(), width: ti.template(), U: ti.template(),
            p, r, ft: ti.template()):
    """sum_e wt[e] U[col[e], p] over CSR row r's entries (ptr[r] <= e < ptr[r + 1]), in
    entry order, written ``x = x + y`` (a vector ``+=`` aborts under
    :func:`tibrick.runtime.vector_codegen`).  ``width`` (static) > 0: at most that many
    entries, each a guarded term of straight-line code, added in entry order in every
    kernel; 0: a loop, which LLVM compiles (a reduction, with fast_math) as a 4-wide
    vector loop unrolled 8 times with its remainder: about 700 lines of IR in the energy
    step for rows of a few entries, and partial sums whose last bit differs from kernel
    to kernel (docs/performance.md, "Fixed costs", twelfth session)."""
    acc = ti.Vector.zero(ft, 3)
    if ti.static(width > 0):
        e0 = ptr[r]
        e1 = ptr[r + 1]
        for k in ti.static(range(width)):
            if e0 + k < e1:
                acc = acc + wt[e0 + k] * U[col[e0 + k], p]
    else:
        for e in range(ptr[r], ptr[r + 1]):
            acc = acc + wt[e] * U[col[e], p]
    return acc


@runtime.data_oriented
class DeviceSampler:
    """Samples ``W @ u`` of a :class:`~tibrick.sim.state.State` at up to ``n_samples`` times.

    Args:
      weights: (n_rows, N): :class:`Rows` or a scipy.sparse matrix (CSR after conversion).
      n_samples: capacity of the record.
      accelerations: also record ``W @ a_n`` (then :meth:`sample` needs the integrator).
      upload: the :class:`~tibrick.sim.upload.Upload` that writes the rows' tables
        (``Integrator.upload``: with the integrator's own, in its first launch; default:
        one of the sampler's own, flushed here).
    """

    def __init__(self, weights, n_samples: int, accelerations: bool = False, upload: Upload | None = None):
        if isinstance(weights, Rows):
            w = weights
        else:
            from scipy import sparse

            w = sparse.csr_matrix(weights)
        self.n_rows = int(w.shape[0])
        self.n_samples = int(n_samples)
        self.count = 0
        ft = runtime.float_type()
        nnz = max(int(w.nnz), 1)
        self.indptr = ti.field(ti.i32, shape=self.n_rows + 1)
        self.col = ti.field(ti.i32, shape=nnz)
        self.w = ti.field(ft, shape=nnz)
        self.width = row_width(w.indptr)          # (row_sum's: the rows' most entries, or 0)
        self.with_accel = bool(accelerations)
        # a few rows of a few entries: on the CPU one thread gathers them (Taichi's parallel
        # dispatch, about 85 us a loop here, costs more than the gather)
        self.serial = runtime.arch() == "cpu"
        # the record: host arrays, each sample's row of W @ u (and W @ a_n) written by the
        # gather itself into its slot (an external-array argument: in place on the CPU, a
        # copy of those few rows on a GPU).  No fetch kernel at the end: a device buffer and
        # its fetch kernel cost 40 to 45 ms per sampler to load in every process (measured).
        self._npf = runtime.np_float()
        shape = (max(self.n_samples, 1), max(self.n_rows, 1), 3)
        self._u = np.zeros(shape, self._npf)
        self._a = np.zeros(shape, self._npf) if self.with_accel else None
        with queued(upload) as self.upload:
            self.upload.put(self.indptr, w.indptr)
            if w.nnz:                             # (else fields of 1: unread)
                self.upload.put(self.col, w.indices)
                self.upload.put(self.w, w.data)

    def _fetch(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(u, a) of the record so far, (count, n_rows, 3) views in its own precision (a
        None without accelerations)."""
        n, r = self.count, self.n_rows
        return self._u[:n, :r], (self._a[:n, :r] if self.with_accel else None)

    @ti.kernel
    def _gather(self, U: ti.template(), p: ti.i32, out: ti.types.ndarray()):
        """out[r] = sum_e w[e] U[col[e], p] over row r's entries (out: this sample's slot)."""
        if ti.static(self.serial):
            ti.loop_config(serialize=True)
        for r in range(self.n_rows):
            acc = row_sum(self.indptr, self.col, self.w, self.width, U, p, r, self.w.dtype)
            for d in ti.static(range(3)):
                out[r, d] = acc[d]

    def reserve(self, also: "DeviceSampler | None" = None, also_due: bool = True) -> tuple:
        """The record rows of the next sample, counted now, for a launch of the
        integrator's energy step to fill (:meth:`Integrator.attach_samples
        <tibrick.sim.integrator.Integrator.attach_samples>` with this sampler, and
        ``also`` as its strips): (aout, uout, sout), sout None when ``also`` is not due
        (or has no rows).  Until that launch the rows hold nothing."""
        if not self.with_accel:
            raise ValueError("reserve: a sampler with accelerations (the probes)")
        if also is not None and also.with_accel:
            raise ValueError("also: a sampler without accelerations, beside one with them")
        if self.count >= self.n_samples:
            raise IndexError(f"sampler full ({self.n_samples} samples)")
        sout = None
        if also is not None and also_due:
            if also.count >= also.n_samples:
                raise IndexError(f"sampler full ({also.n_samples} samples)")
            if also.n_rows:
                sout = also._u[also.count]
            also.count += 1
        rows = (self._a[self.count], self._u[self.count], sout)
        self.count += 1
        return rows

    def sample(self, state, integrator=None, also: "DeviceSampler | None" = None, also_due: bool = True) -> None:
        """Record W @ u of the state's current step (its few rows only reach the host), and W @ a_n with
        ``accelerations`` (``integrator``: the :class:`~tibrick.sim.integrator.Integrator`
        that owns ``state``).

        ``also``: another sampler of the same state, without accelerations (the strips
        beside the probes), that records its sample in the same launch when ``also_due``
        (a launch fewer per sample; ``also`` given every time, due or not, so that the
        launches share one kernel)."""
        if self.with_accel and (integrator is None or integrator.state is not state):
            raise ValueError("an acceleration sampler needs the integrator of the state it samples")
        if self.with_accel:                       # u and a_n (and also's u) in one launch, into reserved rows
            aout, uout, sout = self.reserve(also, also_due)
            for smp in (self, also):
                if smp is not None:
                    smp.upload.flush()            # (queued tables: the first launch writes them)
            if self.n_rows or also is not None:
                shared = None if also is None or not also.n_rows else (also.indptr, also.col, also.w, also.width)
                integrator.sample_accelerations(self.indptr, self.col, self.w, aout, u_out=uout, also=shared,
                                                also_out=sout)
            return
        if also is not None:
            raise ValueError("also: a sampler without accelerations, beside one with them")
        if self.count >= self.n_samples:
            raise IndexError(f"sampler full ({self.n_samples} samples)")
        self.upload.flush()
        if self.n_rows:
            self._gather(state.u_field(), state.parity, self._u[self.count])
        self.count += 1

    def records(self) -> dict:
        """The samples so far in the record's own precision (a checkpoint: :meth:`restore`):
        ``u`` (count, n_rows, 3) and, with accelerations, ``a``."""
        u, a = self._fetch()
        out = {"u": u.copy()}
        if self.with_accel:
            out["a"] = a.copy()
        return out

    def restore(self, rec: dict) -> None:
        """Put back the samples of :meth:`records` (a resumed run appends to them)."""
        for key, arr in (("u", self._u), ("a", self._a)):
            if arr is None:
                continue
            have = np.asarray(rec[key])
            if have.shape[0] > arr.shape[0] or have.shape[1:] != arr.shape[1:]:
                raise ValueError(f"{have.shape[0]} samples of shape {have.shape[1:]}; this record holds "
                                 f"{self.n_samples} of {arr.shape[1:]}")
            arr[: have.shape[0]] = have
            self.count = int(have.shape[0])

    def to_numpy(self) -> np.ndarray:
        """(count, n_rows, 3) float64: the record so far."""
        if not self.n_rows:
            return np.zeros((self.count, 0, 3))
        return self._fetch()[0].astype(np.float64)

    def accelerations(self) -> np.ndarray:
        """(count, n_rows, 3) float64: the W @ a_n record so far (``accelerations=True``)."""
        if not self.with_accel:
            raise ValueError("this sampler records no accelerations (accelerations=False)")
        if not self.n_rows:
            return np.zeros((self.count, 0, 3))
        return self._fetch()[1].astype(np.float64)

