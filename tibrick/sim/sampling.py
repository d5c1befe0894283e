"""Sampling on the device: weighted sums of body states into a device buffer.

Strips (averages across the strip width at each position along it) and probes
(one body each) are rows of one sparse matrix W (n_rows, N): a scipy.sparse matrix,
or :class:`Rows`, the same CSR arrays built with numpy alone (a run builds its
weights so and never imports scipy.sparse).  At a sample step
:meth:`DeviceSampler.sample` runs one gather kernel, ``buf[k, r] = sum_e
w[e] u[col[e]]`` over the row's few entries, reading the state's current
displacement field in place, so the step loop never copies the state to the
host; :meth:`DeviceSampler.to_numpy` fetches the whole record once at the end.
The tables and the record are Taichi ndarrays, passed to module-level kernels
(upload, gather, fetch): one compiled instance of each serves every sampler.

With ``accelerations=True`` (probes) each sample also records ``W @ a_n``, the
integrator's acceleration at that step (:meth:`tibrick.sim.integrator.Integrator.
sample_accelerations`: one kernel for u and a_n, pass 1 of the terms that have one,
then only the sampled bodies), fetched by :meth:`DeviceSampler.accelerations`.
"""

from typing import NamedTuple

import numpy as np
import taichi as ti

from .. import runtime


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
        key = rows * max(n_cols, 1) + cols
        order = np.argsort(key, kind="stable")
        key, data = key[order], data[order]
        first = np.ones(len(key), bool)
        first[1:] = key[1:] != key[:-1]
        starts = np.flatnonzero(first)
        summed = np.add.reduceat(data, starts) if len(data) else data     # duplicates, in input order
        key = key[starts]
        r = key // max(n_cols, 1)
        indptr = np.zeros(n_rows + 1, np.int64)
        np.cumsum(np.bincount(r, minlength=n_rows), out=indptr[1:])
        return cls(indptr, key % max(n_cols, 1), summed, (n_rows, n_cols))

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


class DeviceSampler:
    """Samples ``W @ u`` of a :class:`~tibrick.sim.state.State` at up to ``n_samples`` times.

    Args:
      weights: (n_rows, N): :class:`Rows` or a scipy.sparse matrix (CSR after conversion).
      n_samples: capacity of the record.
      accelerations: also record ``W @ a_n`` (then :meth:`sample` needs the integrator).
    """

    def __init__(self, weights, n_samples: int, accelerations: bool = False):
        if isinstance(weights, Rows):
            w = weights
        else:
            from scipy import sparse

            w = sparse.csr_matrix(weights)
        self.n_rows = int(w.shape[0])
        self.n_samples = int(n_samples)
        self.count = 0
        self._ft = ft = runtime.float_type()
        nnz = max(int(w.nnz), 1)
        # Taichi ndarrays, not fields: the kernels that upload, gather and fetch them take
        # them as arguments, so one compiled instance serves every sampler of a run (a
        # kernel per field costs 25 to 45 ms to load from the offline cache in every
        # process: two samplers' uploads and fetches were four of them)
        self.indptr = ti.ndarray(ti.i32, shape=self.n_rows + 1)
        self.col = ti.ndarray(ti.i32, shape=nnz)
        self.w = ti.ndarray(ft, shape=nnz)
        shape = (max(self.n_samples, 1), max(self.n_rows, 1))
        self.buf = ti.Vector.ndarray(3, ft, shape=shape)
        self.with_accel = bool(accelerations)
        # a few rows of a few entries: on the CPU one thread gathers them (Taichi's parallel
        # dispatch, about 85 us a loop here, costs more than the gather)
        self.serial = runtime.arch() == "cpu"
        self.abuf = ti.Vector.ndarray(3, ft, shape=shape) if self.with_accel else None
        self._npf = runtime.np_float()
        self._fetched = None                      # (count, u, a): the last fetch of the record
        col, val = (w.indices, w.data) if w.nnz else (np.zeros(1), np.zeros(1))     # (of 1: unread)
        _k_upload(np.ascontiguousarray(w.indptr, np.int32), np.ascontiguousarray(col, np.int32),
                  np.ascontiguousarray(val, self._npf), self.indptr, self.col, self.w)

    def _fetch(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(u, a) of the record so far, (count, n_rows, 3) in its own precision (a None
        without accelerations): one launch per record, kept until the next sample."""
        if self._fetched is None or self._fetched[0] != self.count:
            u = np.zeros((self.count, self.n_rows, 3), self._npf)
            a = np.zeros((self.count, self.n_rows, 3), self._npf) if self.with_accel else None
            if self.count and self.n_rows:
                _k_fetch(self.buf, u)
                if a is not None:
                    _k_fetch(self.abuf, a)
            self._fetched = (self.count, u, a)
        return self._fetched[1], self._fetched[2]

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
                _k_gather(self.count, state.u_field(), state.parity, self.serial, self._ft, self.indptr, self.col,
                          self.w, self.buf)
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
        self._fetched = None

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


@ti.kernel
def _k_upload(indptr: ti.types.ndarray(), col: ti.types.ndarray(), w: ti.types.ndarray(),
              indptr_d: ti.types.ndarray(), col_d: ti.types.ndarray(), w_d: ti.types.ndarray()):
    """A sampler's CSR arrays (host) into its ndarrays (device)."""
    ti.loop_config(serialize=True)
    for r in range(indptr.shape[0]):
        indptr_d[r] = indptr[r]
    ti.loop_config(serialize=True)
    for e in range(col.shape[0]):
        col_d[e] = col[e]
        w_d[e] = w[e]


@ti.kernel
def _k_fetch(buf: ti.types.ndarray(), out: ti.types.ndarray()):
    """out[k, r, d] = buf[k, r][d] over out's (count, n_rows, 3)."""
    for k, r in ti.ndrange(out.shape[0], out.shape[1]):
        for d in ti.static(range(3)):
            out[k, r, d] = buf[k, r][d]


@ti.kernel
def _k_gather(k: ti.i32, U: ti.template(), p: ti.i32, serial: ti.template(), ft: ti.template(),
              indptr: ti.types.ndarray(), col: ti.types.ndarray(), w: ti.types.ndarray(), buf: ti.types.ndarray()):
    """buf[k, r] = sum_e w[e] U[col[e], p] over row r's entries, summed in ``ft``."""
    if ti.static(serial):
        ti.loop_config(serialize=True)
    for r in range(indptr.shape[0] - 1):
        acc = ti.Vector.zero(ft, 3)
        for e in range(indptr[r], indptr[r + 1]):
            acc += w[e] * U[col[e], p]
        buf[k, r] = acc
