"""A run's set-up tables, written into their Taichi fields by one kernel launch.

A warm run compiles nothing, but in every process Taichi transforms each kernel's
Python AST again and LLVM builds each kernel again from the offline cache's IR at its
first launch: about 20 ms for a kernel of one loop and 7 to 10 ms for each further
top-level loop (a loop is a task, a function of its own; measured on the project's
2-vCPU machine, docs/performance.md "Fixed costs").  A run's set-up used to write its
tables with a kernel per owner (the integrator's body tables, each operator term's
blocks, the pulses, each sampler's rows): five kernels of one to four loops, 0.3 s of a
warm run of the ch. 4 wall.

:class:`Upload` collects those writes, ``put(field, values)``, and :meth:`flush` writes
them all in one kernel of one loop, ``for j in range(n)`` over the largest table, each
table's element j written when j is below its size.  Each owner queues its tables where
it made its fields and flushes before its own kernels run (:meth:`flush` is a no-op with
nothing queued), so whoever launches first writes everyone's.

Fields: scalar fields of any shape, vector and matrix fields (``values`` of the shape
:meth:`taichi.Field.to_numpy` gives, ``field.shape + element shape``), of type i32, f32
or f64.  The values are cast with numpy to the field's type, then copied exactly.
"""

import contextlib
import itertools
import linecache
import math

import numpy as np
import taichi as ti

from .. import runtime

# the field types a table may have, each with one host buffer of its numpy type
_TYPES = ((ti.i32, np.int32), (ti.f32, np.float32), (ti.f64, np.float64))


def _element_shape(field) -> tuple[int, ...]:
    """() for a scalar field, (n,) for a vector field, (n, m) for a matrix field."""
    ndim = getattr(field, "ndim", 0)
    if ndim == 0 or not hasattr(field, "n"):
        return ()
    return (int(field.n),) if ndim == 1 else (int(field.n), int(field.m))


def _strides(dims: tuple[int, ...]) -> tuple[int, ...]:
    """C-order strides of a flat index over ``dims``."""
    return tuple(math.prod(dims[k + 1:]) for k in range(len(dims)))


class Upload:
    """Queued host tables of fields, written by one kernel launch (:meth:`flush`)."""

    def __init__(self):
        self._items: list[tuple] = []
        self.launches = 0               # flushes that launched a kernel (tests, docs)

    @property
    def pending(self) -> bool:
        """Whether tables wait for :meth:`flush`."""
        return bool(self._items)

    def put(self, field, values) -> None:
        """Queue ``field[...] = values`` (``values``: field.shape + element shape; cast to
        the field's type).  The field holds them once :meth:`flush` has run."""
        kind = next((k for k, (dt, _) in enumerate(_TYPES) if field.dtype == dt), None)
        if kind is None:
            raise TypeError(f"Upload.put: fields of type {field.dtype} are not supported (i32, f32, f64)")
        dims = tuple(int(d) for d in field.shape)
        elem = _element_shape(field)
        arr = np.asarray(values)
        if arr.shape != dims + elem:
            raise ValueError(f"Upload.put: values of shape {arr.shape} for a field of shape {dims} "
                             f"and element shape {elem}")
        if arr.size:
            # a copy: the values as they are now, whatever the caller does with its array
            self._items.append((field, kind, dims, elem, np.array(arr, _TYPES[kind][1], order="C").ravel()))

    def flush(self) -> None:
        """Write every queued table (one kernel launch, none when nothing is queued)."""
        if not self._items:
            return
        items, self._items = self._items, []
        plan = tuple([] for _ in _TYPES)          # per buffer: (field, offset, size, nf, strides, dims)
        chunks = tuple([] for _ in _TYPES)
        offsets = [0] * len(_TYPES)
        for field, kind, dims, elem, flat in items:
            all_dims = dims + elem
            plan[kind].append((field, offsets[kind], flat.size, len(dims) if elem else 0,
                               _strides(all_dims), all_dims))
            chunks[kind].append(flat)
            offsets[kind] += flat.size
        if max(offsets) >= 2**31:                  # the kernel's flat index is an i32
            raise ValueError(f"Upload.flush: {max(offsets)} values of one type in one flush (at most 2**31 - 1)")
        bufs = [np.concatenate(c) if c else np.zeros(1, npt) for c, (_, npt) in zip(chunks, _TYPES)]
        n = max(len(flat) for *_, flat in items)
        _kernel(tuple(tuple(p) for p in plan), n)(*bufs)
        self.launches += 1


@contextlib.contextmanager
def queued(upload: Upload | None):
    """``upload``, or, when None, an :class:`Upload` of the block's own that is flushed
    when the block ends: an owner of tables made without a shared Upload writes its
    fields at once."""
    up = Upload() if upload is None else upload
    yield up
    if upload is None:
        up.flush()


def _index(a: int, st: int, d: int) -> str:
    """The source of a table's index along axis ``a`` (stride ``st``, size ``d``) from the
    flat index j (0 <= j < the table's size): the first axis needs no modulo, a unit
    stride no division."""
    if st == 1:
        return "j" if a == 0 else f"j % {d}"
    return f"j // {st}" if a == 0 else f"(j // {st}) % {d}"


def _kernel(plan: tuple, n: int):
    """The kernel of one flush: ``plan`` static, per buffer (i32, f32, f64) its tables
    (field, offset, size, nf, strides, dims), nf = 0 for a scalar field, else its
    number of field indices (then the element's).  Written as source for this plan, each
    table one ``if j < size:`` and one assignment with its constants in place, and
    defined with ``exec`` (its lines kept in :mod:`linecache`, where Taichi reads a
    kernel's source): Taichi transforms the AST of each kernel in every process, about
    64 us a node here, and the plan unrolled by ``ti.static`` loops, with the index
    arithmetic of every axis, made more of them (the ch. 4 wall's 21 tables: the kernel's
    transform 49 -> 39 ms and its first launch 61 -> 53 ms, measured).  A new kernel object
    per plan (Taichi keeps a compiled kernel by its function)."""
    lines = ["def _k_put(b0: ti.types.ndarray(), b1: ti.types.ndarray(), b2: ti.types.ndarray()):",
             f"    for j in range({int(n)}):"]
    env = {"ti": ti}
    for kind, tables in enumerate(plan):
        for t, (f, off, size, nf, strides, dims) in enumerate(tables):
            name = f"f{kind}_{t}"
            env[name] = f
            ix = [_index(a, st, d) for a, (st, d) in enumerate(zip(strides, dims))]
            lhs = f"{name}[{', '.join(ix)}]" if nf == 0 else f"{name}[{', '.join(ix[:nf])}][{', '.join(ix[nf:])}]"
            lines += [f"        if j < {int(size)}:", f"            {lhs} = b{kind}[{int(off)} + j]"]
    src = "\n".join(lines) + "\n"
    filename = f"<tibrick.sim.upload._k_put {next(_made)}>"
    linecache.cache[filename] = (len(src), None, src.splitlines(True), filename)
    exec(compile(src, filename, "exec"), env)          # noqa: S102 - our own source, built above
    with runtime.fast_frame_lines():
        return ti.kernel(env["_k_put"])


_made = itertools.count(1)          # numbers the kernels made (each its own source name)
