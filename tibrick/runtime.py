"""The one place tibrick initialises Taichi.

Nothing calls ``ti.init`` at import.  Taichi prints a banner to standard output
when it is imported (``[Taichi] version ...``) and when it starts
(``[Taichi] Starting on arch=...``); tibrick keeps standard output for what a
command is asked to print (``--json``, the run directory) and standard error for
one line per problem, so :func:`taichi` imports it and :func:`init` starts it
without those lines (anything else Taichi prints meanwhile goes to standard
error, :func:`stdout_to_stderr`).  ``tibrick.sim`` imports Taichi through
:func:`taichi` before any of its modules does.  :func:`init` is idempotent: a second call
with the same settings does nothing; with different settings it resets Taichi
(every field and compiled kernel is lost) and starts again, and
:func:`generation` counts those restarts so that objects holding fields can
tell that they are stale.
"""
from __future__ import annotations

import contextlib
import importlib
import io
import linecache
import os
import sys
import types

import numpy as np

from .errors import InputError
from .vocab import ARCHS, PRECISIONS

ARCHES = ARCHS        # the old name, kept importable

_settings: dict | None = None
_generation = 0


@contextlib.contextmanager
def stdout_to_stderr():
    """Send what is written to file descriptor 1 (standard output: Python's
    ``sys.stdout`` when it is the console, and Taichi's C++ logger) to standard
    error meanwhile.  ``sys.stdout`` itself is left in place: Taichi decides at
    import whether it runs in a "graphical shell" from ``sys.stdout is not
    sys.__stdout__``, and would then wrap every kernel call."""
    _flush(sys.stdout)
    try:
        saved = os.dup(1)
        os.dup2(2, 1)
    except OSError:                      # no descriptors to juggle (embedded use)
        saved = None
    try:
        yield
    finally:
        _flush(sys.stdout)
        _flush(sys.stderr)
        if saved is not None:
            os.dup2(saved, 1)
            os.close(saved)


def _flush(stream) -> None:
    try:
        stream.flush()
    except Exception:  # noqa: BLE001 - a closed or odd stream: nothing to flush
        pass


def taichi():
    """The ``taichi`` module, imported without its banner.

    Taichi prints ``[Taichi] version ...`` at import; tibrick turns it off
    (``ENABLE_TAICHI_HEADER_PRINT=0``, Taichi's own switch, unless the environment
    sets it), and anything else printed during the import goes to standard error.
    """
    mod = sys.modules.get("taichi")
    if mod is not None:                 # imported before tibrick: its patches all the same
        _short_source_info()
        return mod
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
    _skip_version_check_import()
    _dill_when_used()
    with stdout_to_stderr(), fast_frame_lines():
        import taichi as ti
        # imported by Taichi at the first kernel transformed (the matrix built-ins): its
        # ti.func decorations read their frames' lines too (0.035 s outside this block)
        import taichi.lang.matrix_ops  # noqa: F401
    _short_source_info()
    return ti


def _skip_version_check_import() -> None:
    """Taichi's daily check for a newer release is off in tibrick (:func:`_quiet_init`:
    ``TI_SKIP_VERSION_CHECK=ON`` unless the environment sets it otherwise).  Its module,
    ``taichi._version_check``, still imports ``urllib.request`` (``http.client``,
    ``ssl``, ``socket``) with Taichi: 25 ms of every run's import on the project's
    2-vCPU machine, measured, for a thread that is never started.  With the check off,
    that module is this empty stand-in: its one function, which Taichi calls at
    ``ti.init``, starts nothing, as Taichi's own does with the check off.  With the
    check on (``TI_SKIP_VERSION_CHECK`` set to anything else) Taichi imports its own."""
    if os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON") != "ON" or "taichi._version_check" in sys.modules:
        return
    import types

    stub = types.ModuleType("taichi._version_check", "tibrick's stand-in: the version check is off")
    stub.start_version_check_thread = lambda: None
    stub.__all__ = []
    sys.modules["taichi._version_check"] = stub


class _DillWhenUsed(types.ModuleType):
    """``dill`` until one of its attributes is read: then the real one is imported, and
    what was asked for comes from it (so does everything after, through this object,
    which those who imported it before hold)."""

    def __getattr__(self, name):
        if sys.modules.get("dill") is self:
            del sys.modules["dill"]
        real = importlib.import_module("dill")
        return getattr(real, name)


def _dill_when_used() -> None:
    """Taichi imports ``dill`` with itself (``taichi.lang._wrap_inspect``) for one use: a
    kernel's source in an interactive shell, where :mod:`inspect` cannot find it
    (``dill.source.findsource``).  Its import took 21 ms of every run's on the project's
    2-vCPU machine (``-X importtime``); tibrick's kernels live in files, whose source
    :mod:`inspect` reads.  Unless something imported it already, ``dill`` is then
    :class:`_DillWhenUsed` while Taichi imports: it imports the real ``dill`` at the
    first use of any of its attributes."""
    if "dill" not in sys.modules:
        sys.modules["dill"] = _DillWhenUsed("dill", "tibrick's stand-in: the real dill is imported at its first use")


@contextlib.contextmanager
def fast_frame_lines():
    """Meanwhile, ``inspect.getframeinfo(frame)`` reads the frame's line through
    ``linecache`` straight from its code's file.

    Taichi decides at each ``@ti.kernel`` decoration whether it stands in a class
    body by reading the source line of the enclosing frame
    (``kernel_impl._inside_class``: ``inspect.getframeinfo``, which first maps the
    frame to its module by a scan of ``sys.modules``, about 0.7 ms a call on this
    project's machine).  ``import taichi`` decorates Taichi's own kernels so:
    measured 0.39 -> 0.25 s for the import (Zen 3).  The same line comes back; a
    frame without readable source (importlib's, frozen, the enclosing frame of every
    kernel defined at a module's top level) gets no lines, as the real function
    answers after its search fails; other context sizes go to the real function."""
    import inspect
    import linecache

    real = inspect.getframeinfo

    def getframeinfo(frame, context=1):
        if context != 1 or not inspect.isframe(frame):
            return real(frame, context)
        code = frame.f_code
        line = linecache.getline(code.co_filename, frame.f_lineno, frame.f_globals)
        if not line:                    # no source (frozen: importlib), as the real one answers
            return inspect.Traceback(code.co_filename, frame.f_lineno, code.co_name, None, None)
        return inspect.Traceback(code.co_filename, frame.f_lineno, code.co_name, [line], 0)

    inspect.getframeinfo = getframeinfo
    try:
        yield
    finally:
        inspect.getframeinfo = real


def _short_source_info() -> None:
    """Make Taichi's per-node source position cheap.

    Taichi 1.7 turns every Python kernel into its IR anew in each process (the
    offline cache then skips only the LLVM compilation), and for every AST node
    it formats a caret-underlined, text-wrapped excerpt of the source for error
    messages (``ASTTransformerContext.get_pos_info``): measured on the ch. 4 wall,
    about half of the 2 to 5 s that tibrick's kernels take to be transformed.  This
    keeps the file, line, function and source line of each node (what a Taichi
    error names) and leaves out the carets.  Idempotent."""
    try:
        from taichi.lang.ast.ast_transformer_utils import ASTTransformerContext as ctx
    except ImportError:          # another Taichi layout: keep its own
        return
    if getattr(ctx.get_pos_info, "_tibrick_short", False):
        return

    def get_pos_info(self, node):
        line = node.lineno - 1
        text = self.src[line] if 0 <= line < len(self.src) else ""
        return f'File "{self.file}", line {node.lineno + self.lineno_offset}, in {self.func.func.__name__}:\n{text}\n'

    get_pos_info._tibrick_short = True
    ctx.get_pos_info = get_pos_info
    _short_tracebacks()
    _cached_source()
    _fast_builder()
    _direct_matrix_ops()


#: the Taichi modules that call ``taichi.lang.util.get_traceback`` by its own name
_TRACEBACK_USERS = ("taichi.lang.util", "taichi.lang.impl", "taichi.lang.snode", "taichi.lang.matrix",
                    "taichi.lang._ndarray")


def _short_tracebacks() -> None:
    """Make the stack Taichi records at each field's, SNode's and ndarray's creation cheap.

    ``taichi.lang.util.get_traceback`` (the text an error about that field shows: where it
    was made) formats the whole stack with ``traceback``, which on Python 3.11 works out
    each frame's column range and its carets (``^^^``), parsing the line: about 0.1 ms a
    call, 100 calls and 10 to 16 ms in a warm run of the ch. 4 wall (measured).  This one
    names the same frames, each file, line, function and source line, in the same format,
    and leaves out the carets.  Idempotent; a Taichi without these names keeps its own."""
    mods = [sys.modules.get(n) for n in _TRACEBACK_USERS]
    if not all(m is not None and hasattr(m, "get_traceback") for m in mods) or \
            getattr(mods[0].get_traceback, "_tibrick_short", False):
        return

    def get_traceback(stacklevel=1):
        """``traceback.format_list(traceback.extract_stack()[:-1 - stacklevel])`` without
        the carets."""
        try:
            f = sys._getframe(1 + stacklevel)
        except ValueError:                  # (not that deep: nothing to name)
            return ""
        frames = []
        while f is not None:
            frames.append((f.f_code.co_filename, f.f_lineno, f.f_code.co_name, f.f_globals))
            f = f.f_back
        out = []
        for filename, lineno, name, glob in reversed(frames):
            out.append(f'  File "{filename}", line {lineno}, in {name}\n')
            line = linecache.getline(filename, lineno, glob).strip()
            if line:
                out.append(f"    {line}\n")
        return "".join(out)

    get_traceback._tibrick_short = True
    for m in mods:
        m.get_traceback = get_traceback


def _direct_matrix_ops() -> None:
    """Build ``ti.Vector.zero`` / ``Matrix.zero`` and a vector's ``sum()``, ``norm_sqr()``
    and ``dot()`` in a kernel without transforming a function.

    Taichi 1.7 writes these as ``pyfunc`` s (``taichi.lang.matrix_ops``), so each use in a
    kernel parses and transforms a small function's AST, about 0.8 ms a use here (a
    warm run of the ch. 4 wall has 49 zero vectors and 16 reductions: 0.05 s).  Inside a
    kernel, these wrappers make the same statements directly:
    - the matrix expression of the zeros;
    - for a reduction, the copy of each argument that a function call makes, then
      ``result = v[0]`` and ``result = result + v[i]`` in index order (the same
      additions in the same order, so the same bits).

    A vector is a 1-D tensor expression or a ``ti.Vector`` that Python code built during the
    transform (a "lanes" state's ``U[i, p]``, :class:`~tibrick.sim.state.LaneView`), copied as
    the function's argument would be.  Anything else (Python scope, a matrix's reduction, an
    argument that is not a tensor) goes to Taichi's own function, with its checks and
    messages.  The wrappers take ``matrix_ops``' module name, as the functions they replace
    had: Taichi's own functions call ``sum`` by name, and the transform warns of a call to
    a function from outside Taichi.  Idempotent; a Taichi without these names keeps its own."""
    try:
        from taichi.lang import impl, matrix, matrix_ops
        from taichi.lang import ops as ops_mod
        from taichi.lang.expr import Expr
    except ImportError:
        return
    names = ("_filled_vector", "_filled_matrix", "sum", "norm_sqr", "dot")
    if not all(hasattr(matrix_ops, n) for n in names) or getattr(matrix_ops.sum, "_tibrick_direct", False) \
            or not all(hasattr(impl, n) for n in ("inside_kernel", "expr_init", "expr_init_func", "subscript")):
        return
    real = {n: getattr(matrix_ops, n) for n in names}

    def vector(x) -> bool:
        return isinstance(x, Expr) and x.is_tensor() and len(x.get_shape()) == 1

    def as_vector(x):
        """The copy of ``x`` that a function's argument gets, when x is a vector; else None."""
        if not (vector(x) or isinstance(x, matrix.Matrix) and x.ndim == 1):
            return None
        copy = impl.expr_init_func(x)
        return copy if vector(copy) else None

    def reduce_add(v):
        """matrix_ops.sum's body on the copy ``v``: result = v[0]; result = result + v[i]."""
        result = impl.expr_init(impl.subscript(None, v, 0))
        for i in range(1, v.get_shape()[0]):
            result._assign(ops_mod.add(result, impl.subscript(None, v, i)))
        return result

    def _filled_vector(n, dtype, val):
        if not impl.inside_kernel():
            return real["_filled_vector"](n, dtype, val)
        return matrix.make_matrix([val for _ in range(n)], dtype)

    def _filled_matrix(n, m, dtype, val):
        if not impl.inside_kernel():
            return real["_filled_matrix"](n, m, dtype, val)
        return matrix.make_matrix([[val for _ in range(m)] for _ in range(n)], dtype)

    def sum(mat):  # noqa: A001 - matrix_ops' name
        m = as_vector(mat) if impl.inside_kernel() else None
        return real["sum"](mat) if m is None else reduce_add(m)

    def norm_sqr(mat):
        m = as_vector(mat) if impl.inside_kernel() else None
        return real["norm_sqr"](mat) if m is None else reduce_add(impl.expr_init_func(m * m))

    def dot(vec_x, vec_y):
        x = as_vector(vec_x) if impl.inside_kernel() else None
        y = as_vector(vec_y) if x is not None else None
        if y is None or x.get_shape() != y.get_shape():
            return real["dot"](vec_x, vec_y)
        return reduce_add(impl.expr_init_func(x * y))

    for name, f in (("_filled_vector", _filled_vector), ("_filled_matrix", _filled_matrix), ("sum", sum),
                    ("norm_sqr", norm_sqr), ("dot", dot)):
        f._tibrick_direct = True
        f._tibrick_real = real[name]            # Taichi's own (tests compare the two)
        f.__doc__ = real[name].__doc__
        f.__module__ = matrix_ops.__name__      # (not a foreign function to Taichi's transform)
        setattr(matrix_ops, name, f)


def _fast_builder() -> None:
    """Make Taichi's per-node dispatch of its AST transform cheaper.

    ``Builder.__call__`` runs once per AST node of every kernel and inlined ``ti.func``
    (12,000 to 15,000 nodes in a warm run of the ch. 4 wall): it looks the node's
    ``build_`` method up by name, formats the node's source position and pushes it in a
    guard object.  Here the method is looked up once per (builder, node type), the
    position once per line of each function (it names the line, not the column), and the
    position stack is pushed and popped directly; an error takes Taichi's own path (the
    same message).  Measured: the kernels' transform 0.40 to 0.46 s against 0.45 to 0.53 s
    (three alternating warm runs each).  Idempotent; another Taichi layout keeps its own."""
    import ast
    import traceback

    try:
        from taichi.lang import impl
        from taichi.lang.ast import ast_transformer_utils as atu
        from taichi.lang.exception import TaichiCompilationError, handle_exception_from_cpp
    except ImportError:
        return
    builder = getattr(atu, "Builder", None)
    if builder is None or getattr(builder.__call__, "_tibrick_fast", False) or not hasattr(impl, "get_runtime"):
        return
    real = builder.__call__
    methods: dict = {}
    positioned = (ast.stmt, ast.expr)

    def failed(ctx, node, e):
        """Taichi's handling of an error in a node's build (Builder.__call__), verbatim."""
        if impl.get_runtime().print_full_traceback:
            raise e
        if ctx.raised or not isinstance(node, positioned):
            raise e.with_traceback(None)
        ctx.raised = True
        e = handle_exception_from_cpp(e)
        if not isinstance(e, TaichiCompilationError):
            msg = ctx.get_pos_info(node) + traceback.format_exc()
            raise TaichiCompilationError(msg) from None
        msg = ctx.get_pos_info(node) + str(e)
        raise type(e)(msg) from None

    def __call__(self, ctx, node):
        key = (type(self), type(node))
        method = methods.get(key)
        if method is None:
            method = getattr(self, "build_" + node.__class__.__name__, None)
            if method is None:                      # unsupported: Taichi's own error
                return real(self, ctx, node)
            methods[key] = method
        info = ""
        if isinstance(node, positioned):
            lines = ctx.__dict__.setdefault("_tibrick_pos", {})
            info = lines.get(node.lineno)
            if info is None:
                info = lines[node.lineno] = ctx.get_pos_info(node)
        stack = impl.get_runtime().src_info_stack
        stack.append(info)
        try:
            out = method(ctx, node)
        except Exception as e:                     # noqa: BLE001 - re-raised as Taichi does
            stack.pop()
            failed(ctx, node, e)
        stack.pop()
        return out

    __call__._tibrick_fast = True
    builder.__call__ = __call__


def _cached_source() -> None:
    """Read each kernel's and ``ti.func``'s source once per process.

    Taichi 1.7 inlines a ``ti.func`` by parsing its source anew at every call site
    (``kernel_impl._get_tree_and_ctx``: ``inspect.getsourcefile`` and
    ``getsourcelines``, which look the module up and tokenize the file, and a
    ``textwrap.fill`` of every line): on the ch. 4 wall 278 such reads in a warm
    run, a fifth of the kernels' transform.  A function's source cannot change
    within a process (Python compiled it from what was read), so both reads are
    kept per function object (weakly: a redefined function is read afresh) and
    each line's fill per text; the tree is still parsed anew each time (Taichi's
    transform annotates it).  Idempotent; a Taichi without these names keeps
    its own."""
    import textwrap
    import types
    import weakref

    try:
        import taichi.lang.kernel_impl as ki
    except ImportError:
        return
    if getattr(ki.getsourcelines, "_tibrick_cached", False) or not all(
            hasattr(ki, n) for n in ("getsourcelines", "getsourcefile", "textwrap")):
        return
    read_lines, read_file = ki.getsourcelines, ki.getsourcefile
    lines: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
    files: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
    filled: dict = {}

    def getsourcelines(obj):
        try:
            src, start = lines[obj]
        except (KeyError, TypeError):
            src, start = _code_block(obj) or read_lines(obj)
            with contextlib.suppress(TypeError):      # not weakly referable: not kept
                lines[obj] = (tuple(src), start)
        return list(src), start

    def getsourcefile(obj):
        try:
            return files[obj]
        except (KeyError, TypeError):
            f = read_file(obj)
            with contextlib.suppress(TypeError):
                files[obj] = f
            return f

    def fill(text, **kw):
        key = (text, tuple(sorted(kw.items())))
        out = filled.get(key)
        if out is None:
            out = filled[key] = textwrap.fill(text, **kw)
        return out

    getsourcelines._tibrick_cached = True
    ki.getsourcelines, ki.getsourcefile = getsourcelines, getsourcefile
    ki.textwrap = types.SimpleNamespace(fill=fill, dedent=textwrap.dedent)


def _code_positions(code):
    """Every (line, end line, col, end col) of a code object and the code objects in it."""
    yield from code.co_positions()
    for c in code.co_consts:
        if hasattr(c, "co_positions"):
            yield from _code_positions(c)


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def _code_block(obj):
    """``inspect.getsourcelines(obj)`` of a plain function, from its code object instead
    of the tokenizer: the lines from ``co_firstlineno`` (its first decorator, where
    inspect starts too) to the last line any of its instructions (nested code included)
    spans.  inspect tokenizes the file from there to find the block's end, about 1 ms a
    function (35 in a warm run of the ch. 4 wall: 35 to 39 ms).  None when unsure: no
    code object or source, or a line of code after that end still indented under the
    ``def`` (the caller then asks inspect)."""
    code = getattr(obj, "__code__", None)
    if code is None or not hasattr(code, "co_positions"):
        return None
    linecache.checkcache(code.co_filename)      # (a file rewritten since: read afresh, as inspect does)
    src = linecache.getlines(code.co_filename)
    first = code.co_firstlineno
    if not src or not 0 < first <= len(src) or not src[first - 1].lstrip().startswith(("def ", "@", "async def ")):
        return None
    last = max((e for _, e, _, _ in _code_positions(code) if e is not None), default=None)
    if last is None or last < first or last > len(src):
        return None
    base = _indent(src[first - 1])
    for line in src[last:]:                     # the block must end there
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        if _indent(line) > base:
            return None
        break
    return src[first - 1:last], first


def _quiet_init(ti, **kwargs) -> None:
    """``ti.init`` without its ``[Taichi] Starting on arch=...`` line (anything else it
    prints goes to standard error).  tibrick pins taichi==1.7.4, so Taichi's daily check
    for a newer release (a POST to metadata.taichi.graphics from a thread that each
    ``ti.init`` starts, 5 s timeout) is off unless the environment sets
    ``TI_SKIP_VERSION_CHECK``."""
    os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
    buf = io.StringIO()
    with stdout_to_stderr(), contextlib.redirect_stdout(buf):
        ti.init(**kwargs)
    rest = [ln for ln in buf.getvalue().splitlines() if ln.strip() and not ln.startswith("[Taichi] Starting on")]
    if rest:
        sys.stderr.write("\n".join(rest) + "\n")


_ti = taichi

STALE_LOCK_S = 120.0     # a cache lock older than this is left by a killed process
# Taichi's offline cache keeps 100 MB by default and then drops a quarter of it (LRU):
# the kernels of a few dozen distinct scenes fill that, so a warm machine recompiled
# anyway (measured: the test suite's compile time thrashed at 105 MB).  Keep 1 GiB.
OFFLINE_CACHE_BYTES = 1 << 30


def clear_stale_cache_locks(path: str | None = None, older_than: float = STALE_LOCK_S) -> list[str]:
    """Remove the offline cache's lock files (:data:`_LOCK_NAMES`, in the cache folder
    and its subfolders) older than ``older_than`` seconds.

    Taichi holds its cache lock (``ticache.lock``) for the moment it reads or writes
    the cache's index.  A process killed in that moment (SIGKILL, a power cut) leaves
    the file behind, and every later process then warns "Lock ... failed" on standard
    error and compiles without the cache.  A lock that old has no live owner.
    ``path``: the cache folder (default: ``TI_OFFLINE_CACHE_FILE_PATH`` or Taichi's
    ``~/.cache/taichi/ticache``).  Returns the files removed."""
    import time

    root = path or os.environ.get("TI_OFFLINE_CACHE_FILE_PATH") or \
        os.path.join(os.path.expanduser("~"), ".cache", "taichi", "ticache")
    now, gone = time.time(), []
    # Taichi's locks (ticache.lock, metadata.lock) lie in the folder or one below it: one
    # scan of the folder for its subfolders, not a recursive glob of its thousands of
    # kernel files (9 ms); none when the folder's link count says it has no subfolder
    # (a folder's links are 2 + its subfolders on Linux's file systems; Taichi 1.7 on the
    # CPU keeps its kernels in the folder itself: the scan of 7,000 of them took 10 ms)
    try:
        if os.stat(root).st_nlink == 2:
            dirs = [root]
        else:
            with os.scandir(root) as it:
                dirs = [root] + sorted(e.path for e in it if e.is_dir(follow_symlinks=False))
    except OSError:
        return gone
    locks = [os.path.join(d, n) for d in dirs for n in _LOCK_NAMES if os.path.isfile(os.path.join(d, n))]
    for f in locks:
        try:
            if now - os.path.getmtime(f) > older_than:
                os.remove(f)
                gone.append(f)
        except OSError:          # taken or removed by another process meanwhile
            pass
    return gone


_LOCK_NAMES = ("ticache.lock", "metadata.lock")      # Taichi 1.7's offline-cache locks


def _cuda_available() -> bool:
    import ctypes.util

    if ctypes.util.find_library("cuda") is None:   # no driver: skip Taichi's noisy probe
        return False
    ti = _ti()
    try:
        return bool(ti.lang.misc.is_arch_supported(ti.cuda))
    except Exception:  # noqa: BLE001 - any failure means "no"
        return False


def init(arch: str = "cpu", precision: str = "f64", threads: int | None = None,
         offline_cache: bool = True, debug: bool = False, fast_math: bool = True) -> dict:
    """Initialise Taichi for tibrick; returns the settings in force.

    Args:
      arch: "cpu", "cuda" or "auto" (cuda when available, else cpu).
      precision: "f64" or "f32": the default float type of every field and kernel.
      threads: CPU threads (default: all cores).
      offline_cache: keep compiled kernels on disk between runs.
      debug: Taichi's debug mode (bounds checks); slow.
      fast_math: Taichi's ``fast_math`` (its default): LLVM may contract a * b + c into
        one FMA and reassociate sums.  Off, every kernel computes what its code says in
        IEEE order, and two integrators of one system in one process give the same bits
        ("lanes" ones can differ in the last bits otherwise), at 4 to 21 % of the step
        (docs/simulator.md, determinism).
    """
    global _settings, _generation
    if arch not in ARCHES:
        raise InputError(f"arch {arch!r}; allowed: {', '.join(ARCHES)}")
    if precision not in PRECISIONS:
        raise InputError(f"precision {precision!r}; allowed: {', '.join(PRECISIONS)}")
    if threads is not None and (not isinstance(threads, (int, np.integer)) or threads < 1):
        raise InputError(f"threads must be a positive integer, got {threads!r}")
    ti = _ti()
    if arch == "auto":
        arch = "cuda" if _cuda_available() else "cpu"
    elif arch == "cuda" and not _cuda_available():
        raise InputError("arch 'cuda' is not available on this machine; use 'cpu' or 'auto'")
    want = dict(arch=arch, precision=precision,
                threads=int(threads) if threads else (os.cpu_count() or 1),
                offline_cache=bool(offline_cache), debug=bool(debug), fast_math=bool(fast_math))
    if _settings == want:
        return dict(_settings)
    if _settings is not None:
        ti.reset()
    kwargs = dict(arch=ti.cuda if arch == "cuda" else ti.cpu,
                  default_fp=ti.f64 if precision == "f64" else ti.f32,
                  default_ip=ti.i32, offline_cache=want["offline_cache"], debug=want["debug"],
                  fast_math=want["fast_math"], log_level=ti.WARN)
    if arch == "cpu":
        kwargs["cpu_max_num_threads"] = want["threads"]
    if want["offline_cache"]:
        clear_stale_cache_locks()
        kwargs["offline_cache_max_size_of_files"] = OFFLINE_CACHE_BYTES
    _quiet_init(ti, **kwargs)
    _settings = want
    _generation += 1
    return dict(_settings)


def ensure(arch: str | None = None, precision: str | None = None, threads: int | None = None,
           fast_math: bool | None = None) -> dict:
    """:func:`init` with the given settings, keeping the current ones (or the
    defaults cpu / f64 / fast math) for those left ``None``."""
    cur = _settings or {}
    return init(arch=arch or cur.get("arch", "cpu"), precision=precision or cur.get("precision", "f64"),
                threads=threads if threads is not None else cur.get("threads"),
                offline_cache=cur.get("offline_cache", True), debug=cur.get("debug", False),
                fast_math=cur.get("fast_math", True) if fast_math is None else bool(fast_math))


class _ClassKernel:
    """A class kernel of a :func:`data_oriented` class, bound at attribute access as
    Taichi's ``data_oriented`` binds it (``_BoundedDifferentiableMethod``)."""

    __slots__ = ("wrapped",)

    def __init__(self, wrapped):
        self.wrapped = wrapped

    def __get__(self, obj, owner=None):
        if obj is None:
            return self.wrapped
        from taichi.lang.kernel_impl import _BoundedDifferentiableMethod

        bound = _BoundedDifferentiableMethod(obj, self.wrapped)
        bound.__name__ = self.wrapped.__name__
        return bound


class Launcher:
    """Launches of one compiled instantiation of a class kernel without Taichi's per-call
    Python.

    Taichi 1.7's ``Kernel.__call__`` checks and converts every argument, looks the
    template instantiation up from them and fills a launch context, each launch: on the
    project's 2-vCPU machine a launch of the step kernel with nothing to step took 234 to
    314 us that way and 117 to 159 us here (the C++ launch and its empty loops are the
    same; a busy main thread between launches slows the next ones there too, measured).
    A step loop launches the same instantiations again and again, so this makes one from
    a first call's arguments (``bound``: the bound class kernel, ``args``: all of its
    arguments, templates included), compiling it if need be, and each call then takes
    the non-template arguments in order: numbers for the scalar parameters (f32/f64 and
    signed integers) and C-contiguous numpy arrays of the first call's dtype and number
    of dimensions for the ``ti.types.ndarray()`` parameters (a new array each call is
    fine: its address is read each time).  Kernels with a return value, a print or
    autodiff are refused (ValueError), as are other parameter kinds.  ``keep``: objects
    that live as long as the launcher (the template fields whose ids a caller keys its
    launchers by)."""

    __slots__ = ("_tk", "_kinds", "name", "_runtime", "_cpp_error", "keep")

    def __init__(self, bound, *args, keep=()):
        from taichi.lang import impl
        from taichi.lang.enums import AutodiffMode
        from taichi.lang.exception import handle_exception_from_cpp
        from taichi.lang.util import cook_dtype
        from taichi.types import ndarray_type, primitive_types, template
        from taichi.types.utils import is_signed

        prim = bound._primal
        full = args if bound._is_staticmethod else (bound._kernel_owner, *args)
        self.name = getattr(bound, "__name__", None) or prim.func.__name__
        if prim.return_type is not None or getattr(prim, "has_print", False) or prim.autodiff_mode != AutodiffMode.NONE:
            raise ValueError(f"Launcher({self.name}): a kernel with a return value, a print or autodiff")
        kinds = []
        for arg, val in zip(prim.arguments, full, strict=True):
            ann = arg.annotation
            if isinstance(ann, template):
                continue
            if id(ann) in primitive_types.real_type_ids:
                kinds.append("f")
            elif id(ann) in primitive_types.integer_type_ids and is_signed(cook_dtype(ann)):
                kinds.append("i")
            elif (isinstance(ann, ndarray_type.NdarrayType) and isinstance(val, np.ndarray)
                  and (ann.dtype is None or id(ann.dtype) in primitive_types.type_ids)):
                kinds.append((val.dtype, val.ndim))
            else:
                raise ValueError(f"Launcher({self.name}): parameter {arg.name} of a kind it does not set")
        key = prim.ensure_compiled(*full)
        self._tk = prim.compiled_kernels[key]
        self._kinds = tuple(kinds)
        self._runtime, self._cpp_error = impl.get_runtime, handle_exception_from_cpp   # (no import per launch)
        self.keep = tuple(keep)

    def __call__(self, *values) -> None:
        if len(values) != len(self._kinds):
            raise TypeError(f"{self.name}: {len(self._kinds)} arguments, {len(values)} given")
        rt = self._runtime()
        rt.materialize()                        # (fields made since the last launch)
        ctx = self._tk.make_launch_context()
        for j, (kind, v) in enumerate(zip(self._kinds, values)):
            if kind == "f":
                ctx.set_arg_float((j,), float(v))
            elif kind == "i":
                ctx.set_arg_int((j,), int(v))
            else:
                if not (isinstance(v, np.ndarray) and v.dtype == kind[0] and v.ndim == kind[1]
                        and v.flags.c_contiguous):
                    raise ValueError(f"{self.name}: argument {j}: a C-contiguous {kind[0]} array of "
                                     f"{kind[1]} dimensions, got {type(v).__name__}")
                ctx.set_arg_external_array_with_shape((j,), int(v.ctypes.data), v.nbytes, v.shape, 0)
        prog = rt.prog
        try:
            prog.launch_kernel(prog.compile_kernel(prog.config(), prog.get_device_caps(), self._tk), ctx)
        except Exception as e:                 # noqa: BLE001 - as Taichi reports it
            raise self._cpp_error(e) from None


def data_oriented(cls):
    """``ti.data_oriented(cls)`` without its ``__getattribute__``.

    Taichi 1.7 binds a class's kernels to the instance in a Python ``__getattribute__``
    that every attribute access then goes through: 0.74 us a read against 0.08 us
    (measured), and a run's step loop and samplers read their objects' attributes
    about 80 times for each pair of samples.  Here each class kernel (of the class
    or of a base, a mixin's too) is a descriptor of the class that binds it the same
    way, and the class keeps Python's own attribute access; a property or any other
    attribute reads as it did.  Taichi's mark (``_data_oriented``) stays, which its
    bound kernels check.
    """
    ti = taichi()
    cls = ti.data_oriented(cls)
    if "__getattribute__" in vars(cls):
        del cls.__getattribute__
    done = set()
    for klass in cls.__mro__:
        for name, v in vars(klass).items():
            if name in done:
                continue
            done.add(name)
            fn = v.__func__ if isinstance(v, staticmethod) else v
            if isinstance(v, property) and hasattr(v.fget, "_is_wrapped_kernel"):
                raise TypeError(f"{cls.__name__}.{name}: a kernel as a property is not supported")
            if getattr(fn, "_is_wrapped_kernel", False) and getattr(fn, "_is_classkernel", False):
                fn._is_staticmethod = isinstance(v, staticmethod)
                setattr(cls, name, _ClassKernel(fn))
    return cls


@contextlib.contextmanager
def vector_codegen():
    """Kernels first launched inside compile with Taichi's matrix and vector values
    kept as LLVM vectors (``real_matrix_scalarize`` off), not scalarised.

    Taichi 1.7.4 JIT-compiles its CPU kernels for the host (AVX2 here), but by default
    it scalarises every ``ti.Vector`` and leaves LLVM's vectoriser to pack them again,
    which packs the "lanes" step mostly 2 wide; kept as vectors, an L-vector statement
    is one 256-bit instruction (docs/performance.md, "Lanes").  The setting is read
    when a kernel compiles (and is part of the offline cache's key), so kernels
    compiled before or elsewhere keep theirs.  The code compiled this way must not
    load or store a whole vector element of a field, nor use a vector ``+=``: Taichi
    1.7.4 aborts on those (component loads and ``x = x + y`` are fine), which is why
    the "lanes" state keeps scalar fields (:mod:`tibrick.sim.state`)."""
    cfg = _ti().lang.impl.current_cfg()
    old = cfg.real_matrix_scalarize
    cfg.real_matrix_scalarize = False
    try:
        yield
    finally:
        cfg.real_matrix_scalarize = old


def is_initialized() -> bool:
    return _settings is not None


def finalize() -> None:
    """Shut Taichi down (its offline cache is written then); a later :func:`init` starts
    it again.  For a process about to leave without the interpreter's teardown
    (:func:`tibrick.cli.console`)."""
    global _settings, _generation
    if _settings is not None:
        with stdout_to_stderr():
            _ti().reset()
        _settings = None
        _generation += 1


def settings() -> dict:
    """The settings in force (raises if Taichi was never initialised by tibrick)."""
    if _settings is None:
        raise RuntimeError("tibrick.runtime.init() has not been called")
    return dict(_settings)


def generation() -> int:
    """How many times :func:`init` has (re)started Taichi."""
    return _generation


def precision() -> str:
    return settings()["precision"]


def arch() -> str:
    return settings()["arch"]


def float_type():
    """The Taichi float type of the current precision (ti.f64 or ti.f32)."""
    ti = _ti()
    return ti.f64 if precision() == "f64" else ti.f32


def np_float():
    """The numpy float type of the current precision."""
    return np.float64 if precision() == "f64" else np.float32


def eps() -> float:
    """Machine epsilon of the current precision."""
    return float(np.finfo(np_float()).eps)
