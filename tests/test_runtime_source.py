"""tibrick.runtime's patches of Taichi's source handling (``_short_source_info``,
``_cached_source``): each function's source is read once per process, a kernel built
from it is the same, and Taichi's errors still name the file, line and text."""
import importlib.util
import inspect
import sys

import numpy as np
import pytest

from tibrick import runtime


def _module(tmp_path, name, text):
    path = tmp_path / f"{name}.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod, path


SOURCE = '''
import taichi as ti

@ti.func
def twice(a):
    return {factor} * a

@ti.kernel
def five_uses(x: ti.types.ndarray()):
    for i in range(x.shape[0]):
        x[i] = twice(x[i]) + twice(1.0) + twice(2.0) + twice(twice(3.0))
'''


def test_a_func_inlined_at_five_sites_is_read_once(tmp_path, monkeypatch):
    runtime.init("cpu", "f64")
    mod, _ = _module(tmp_path, "tb_src_once", SOURCE.format(factor="2.0"))
    calls = []
    real = inspect.getsourcelines

    def counting(obj):
        calls.append(getattr(obj, "__name__", obj))
        return real(obj)

    monkeypatch.setattr(inspect, "getsourcelines", counting)
    fast = runtime._code_block

    def counting_fast(obj):
        calls.append(getattr(obj, "__name__", obj))
        return fast(obj)

    monkeypatch.setattr(runtime, "_code_block", counting_fast)
    x = np.array([1.0, 4.0])
    mod.five_uses(x)
    np.testing.assert_allclose(x, [2 + 2 + 4 + 12, 8 + 2 + 4 + 12])
    assert calls.count("twice") == 1 and calls.count("five_uses") == 1, calls


def _inspect_block(obj):
    """inspect.getsourcelines without the block's trailing blank and comment lines."""
    src, start = inspect.getsourcelines(obj)
    while src and (not src[-1].strip() or src[-1].strip().startswith("#")):
        src.pop()
    return src, start


def _functions(mod):
    for v in vars(mod).values():
        if inspect.isfunction(v) and v.__module__ == mod.__name__:
            yield v
        elif inspect.isclass(v) and v.__module__ == mod.__name__:
            for m in vars(v).values():
                m = getattr(m, "__func__", m)
                m = getattr(m, "_primal", None) and getattr(m._primal, "func", None) or getattr(m, "func", m)
                if inspect.isfunction(m):
                    yield m


def test_the_code_block_is_inspects_for_every_tibrick_function():
    """runtime._code_block (a function's lines from its code object, no tokenizer) gives
    inspect's block for each function and method of tibrick's modules, kernels and
    ti.funcs included, and answers for nearly all of them."""
    import pkgutil

    import tibrick

    seen, answered = 0, 0
    for info in pkgutil.walk_packages(tibrick.__path__, "tibrick."):
        if info.name.endswith("__main__") or ".plot.worker" in info.name:
            continue
        mod = importlib.import_module(info.name)
        for f in _functions(mod):
            if f.__code__.co_filename != mod.__file__:      # generated (dataclasses, NamedTuple)
                continue
            seen += 1
            got = runtime._code_block(f)
            if got is None:
                continue
            answered += 1
            assert (list(got[0]), got[1]) == _inspect_block(f), f.__qualname__
    assert seen > 300 and answered >= 0.9 * seen, (seen, answered)


EDGES = '''
import functools


def deco(f):
    return f


@deco
@functools.lru_cache(None)
def decorated(a,
              b=2):
    return (a +
            b)


def nested_last(a):
    def inner(x):
        y = x + a
        return y
    # a comment
    return inner


def ends_in_nested():
    x = 1

    def inner():
        return x
        # trailing comment in the body


def ends_in_pass(x):
    if x:
        pass


def ends_in_string():
    """only a docstring,
    on two lines"""


class K:
    def method(self, a):
        return [a
                for _ in range(2)]

    def after(self):
        return 1
'''


def test_the_code_block_on_edge_cases_is_inspects_or_declines(tmp_path):
    mod, _ = _module(tmp_path, "tb_src_edges", EDGES)
    for f in (mod.decorated.__wrapped__, mod.nested_last, mod.ends_in_nested, mod.ends_in_pass,
              mod.ends_in_string, mod.K.method, mod.K.after):
        got = runtime._code_block(f)
        if got is not None:
            assert (list(got[0]), got[1]) == _inspect_block(f), f.__qualname__
    assert runtime._code_block(mod.nested_last) is not None
    assert runtime._code_block(mod.K.method) is not None


def test_a_redefined_func_is_read_afresh(tmp_path):
    runtime.init("cpu", "f64")
    a, _ = _module(tmp_path, "tb_src_a", SOURCE.format(factor="2.0"))
    x = np.array([1.0])
    a.five_uses(x)
    assert x[0] == pytest.approx(20.0)
    b, _ = _module(tmp_path, "tb_src_b", SOURCE.format(factor="3.0"))   # same names, new text
    y = np.array([1.0])
    b.five_uses(y)
    assert y[0] == pytest.approx(3 + 3 + 6 + 27)


def test_taichi_errors_still_name_file_line_and_text(tmp_path):
    runtime.init("cpu", "f64")
    ti = runtime.taichi()
    bad = SOURCE.format(factor="2.0").replace("return {factor} * a".format(factor="2.0"),
                                              "return 2.0 * a + undefined_name")
    mod, path = _module(tmp_path, "tb_src_bad", bad)
    with pytest.raises(ti.TaichiCompilationError) as err:
        mod.five_uses(np.array([1.0]))
    msg = str(err.value)
    line = bad.splitlines().index("    return 2.0 * a + undefined_name") + 1
    assert f'File "{path}", line {line}' in msg and "undefined_name" in msg, msg


def _both(frame):
    """(fast, real) getframeinfo of ``frame`` (paused at one line: the caller's)."""
    with runtime.fast_frame_lines():
        fast = inspect.getframeinfo(frame)
        wide = inspect.getframeinfo(frame, context=3)        # other sizes: the real answer
    return fast, inspect.getframeinfo(frame), wide


def test_fast_frame_lines_gives_the_same_line_and_puts_inspect_back():
    real = inspect.getframeinfo
    fast, want, wide = _both(sys._getframe())
    assert inspect.getframeinfo is real
    assert tuple(fast) == tuple(want), (fast, want)
    assert fast.code_context[0].strip() == "fast, want, wide = _both(sys._getframe())"
    assert len(wide.code_context) == 3


def test_fast_frame_lines_does_not_scan_the_modules(monkeypatch):
    def scan(*a, **k):
        raise AssertionError("inspect.getmodule called")

    frame = sys._getframe()
    with runtime.fast_frame_lines():
        monkeypatch.setattr(inspect, "getmodule", scan)
        info = inspect.getframeinfo(frame)
        monkeypatch.undo()
    assert info.code_context[0].strip() == "info = inspect.getframeinfo(frame)"   # the frame runs this line


def test_fast_frame_lines_on_a_frame_without_source_answers_as_inspect_does():
    code = compile("import sys\nframe = sys._getframe()\n", "<no such file>", "exec")
    ns = {}
    exec(code, ns)
    want = inspect.getframeinfo(ns["frame"])
    with runtime.fast_frame_lines():
        got = inspect.getframeinfo(ns["frame"])
    assert want.code_context is None and got.code_context is None
    assert (got.filename, got.lineno, got.function, got.index) == (want.filename, want.lineno, want.function, None)


@pytest.mark.parametrize("given, want", [(None, "ON"), ("ON", "ON"), ("OFF", "OFF")])
def test_taichis_version_check_is_off_unless_the_environment_asks(given, want):
    """tibrick pins taichi 1.7.4: no thread posts to Taichi's version server at ti.init,
    unless TI_SKIP_VERSION_CHECK says otherwise.  With the check off, Taichi's module of it
    (and its urllib.request) is never imported: tibrick's stand-in takes its place; with
    the check on, Taichi's own runs."""
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k != "TI_SKIP_VERSION_CHECK"}
    if given is not None:
        env["TI_SKIP_VERSION_CHECK"] = given
    code = ("import os, sys; from tibrick import runtime; runtime.init('cpu', 'f64'); "
            "m = sys.modules['taichi._version_check']; "
            "print(os.environ.get('TI_SKIP_VERSION_CHECK'), 'urllib.request' in sys.modules, "
            "getattr(m, '__file__', None) is not None, callable(m.start_version_check_thread))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    skip, urllib, taichis_own, callable_ = out.stdout.strip().splitlines()[-1].split()
    assert skip == want
    assert callable_ == "True"
    assert taichis_own == ("True" if want == "OFF" else "False")
    if want == "ON":
        assert urllib == "False"



def test_dill_is_imported_at_its_first_use_only(tmp_path):
    """Taichi imports dill for one use (a kernel's source in an interactive shell):
    tibrick's stand-in keeps it out of a run's import, a kernel defined in a file
    compiles and runs without it, and the first use of an attribute (Taichi's own
    reference, or a later ``import dill``) brings the real module."""
    import subprocess

    probe = tmp_path / "probe.py"
    probe.write_text(
        "import sys\n"
        "from tibrick import runtime\n"
        "runtime.init('cpu', 'f64')\n"
        "ti = runtime.taichi()\n"
        "import taichi.lang._wrap_inspect as w\n"
        "x = ti.field(ti.f64, 4)\n"
        "@ti.kernel\n"
        "def k():\n"
        "    for i in x:\n"
        "        x[i] = i\n"
        "k()\n"
        "before = 'dill._dill' in sys.modules\n"
        "f = w.dill.source.findsource\n"
        "after = 'dill._dill' in sys.modules\n"
        "import dill\n"
        "import dill.source as ds\n"
        "print(before, after, x.to_numpy().sum(), callable(f), dill.source is ds, ds.findsource is f,\n"
        "      sys.modules['dill'].__file__.endswith('__init__.py'))\n")
    out = subprocess.run([sys.executable, str(probe)], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True", "6.0", "True", "True", "True", "True"]

KERNELS = '''
import taichi as ti
from tibrick import runtime


class Mixin:
    @ti.kernel
    def add(self, v: ti.f64):
        for i in range(self.x.shape[0]):
            self.x[i] += v


@runtime.data_oriented
class Base(Mixin):
    def __init__(self, n):
        self.x = ti.field(ti.f64, shape=n)
        self.scale = 2.0

    @property
    def total(self):
        return float(self.x.to_numpy().sum())

    @ti.func
    def twice(self, a):
        return self.scale * a

    @ti.kernel
    def double(self):
        for i in range(self.x.shape[0]):
            self.x[i] = self.twice(self.x[i])

    @staticmethod
    @ti.kernel
    def fill(f: ti.template(), v: ti.f64):
        for i in range(f.shape[0]):
            f[i] = v


@runtime.data_oriented
class Child(Base):
    @ti.kernel
    def double(self):                      # overrides Base's
        for i in range(self.x.shape[0]):
            self.x[i] = 3.0 * self.x[i]
'''


def test_data_oriented_binds_kernels_without_a_getattribute(tmp_path):
    """runtime.data_oriented: the class, mixin, static and overriding kernels run as
    under ti.data_oriented, properties and ti.funcs read as before, and attribute reads
    go through Python's own __getattribute__ (Taichi's costs 0.74 us a read)."""
    runtime.init("cpu", "f64")
    mod, _ = _module(tmp_path, "tb_data_oriented", KERNELS)
    b, c = mod.Base(3), mod.Child(3)
    for obj in (b, c):
        assert type(obj).__getattribute__ is object.__getattribute__
        obj.fill(obj.x, 1.0)
        obj.add(0.5)
        obj.double()
    assert b.total == pytest.approx(3 * 2.0 * 1.5) and c.total == pytest.approx(3 * 3.0 * 1.5)
    assert mod.Base.double is not mod.Child.double


def test_the_fast_node_dispatch_keeps_taichis_errors(tmp_path):
    """``_fast_builder``: an unsupported statement and a failing build still give Taichi's
    messages (file, line, text), and a good kernel after them still builds."""
    from taichi.lang.ast.ast_transformer_utils import Builder

    runtime.init("cpu", "f64")
    ti = runtime.taichi()
    assert getattr(Builder.__call__, "_tibrick_fast", False)
    text = '''
import taichi as ti

@ti.kernel
def unsupported(x: ti.types.ndarray()):
    with open("f") as f:
        x[0] = 1.0

@ti.kernel
def good(x: ti.types.ndarray()):
    for i in range(1):
        x[i] = 2.0 * x[i] + 1.0
'''
    mod, path = _module(tmp_path, "tb_src_fast", text)
    with pytest.raises(ti.TaichiSyntaxError) as err:
        mod.unsupported(np.array([1.0]))
    line = text.splitlines().index('    with open("f") as f:') + 1
    assert f'File "{path}", line {line}' in str(err.value) and 'Unsupported node "With"' in str(err.value)
    x = np.array([1.0])
    mod.good(x)
    assert x[0] == 3.0


DIRECT = '''
import taichi as ti
from taichi.lang import impl

comps = [ti.field({ft}, shape=64) for _ in range(3)]


class View:
    """As a "lanes" state's LaneView: a ti.Vector built by Python code during the transform."""

    def __getitem__(self, i):
        return ti.Vector([impl.subscript(None, c, i) for c in comps])


view = View()


@ti.kernel
def ops(x: ti.types.ndarray(), y: ti.types.ndarray(), out: ti.types.ndarray()):
    for i in range(x.shape[0]):
        for k in ti.static(range(3)):
            comps[k][i] = x[i, k]
    for i in range(x.shape[0]):
        a = ti.Vector([x[i, 0], x[i, 1], x[i, 2]])
        b = ti.Vector([y[i, 0], y[i, 1], y[i, 2]])
        z = ti.Vector.zero({ft}, 3)
        m = ti.Matrix.zero({ft}, 2, 3)
        m[1, 2] = a[0]
        c = ti.Vector([x[i, 0], x[i, 1], x[i, 2], y[i, 0]])
        out[i, 0] = (a + z).sum()
        out[i, 1] = a.norm_sqr()
        out[i, 2] = a.dot(b)
        out[i, 3] = (a * b + z).sum() + c.sum()
        out[i, 4] = m[1, 2] + m[0, 0] + (a - b).norm_sqr()
        out[i, 5] = b.dot(a)
        out[i, 6] = view[i].norm_sqr() + view[i].sum()
        out[i, 7] = view[i].dot(b) + m.norm_sqr()
'''
DIRECT_NAMES = ("_filled_vector", "_filled_matrix", "sum", "norm_sqr", "dot")


@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_the_direct_matrix_ops_give_taichis_bits_without_a_function_transform(tmp_path, monkeypatch, precision):
    """``_direct_matrix_ops``: zero vectors and matrices, and a vector's sum, norm_sqr and
    dot in a kernel (a vector expression, or a ti.Vector that Python code built during the
    transform) are built without transforming Taichi's pyfunc, and give the bits of Taichi's
    own functions (the same additions in the same order); near numpy's values; a matrix's
    norm_sqr takes Taichi's own; no warning of a foreign function."""
    import warnings

    import taichi.lang.kernel_impl as ki
    from taichi.lang import matrix_ops

    runtime.init("cpu", precision)
    ft = "ti.f32" if precision == "f32" else "ti.f64"
    npf = np.float32 if precision == "f32" else np.float64
    rng = np.random.default_rng(3)
    x, y = rng.standard_normal((64, 3)).astype(npf), rng.standard_normal((64, 3)).astype(npf)
    for n in DIRECT_NAMES:
        assert getattr(getattr(matrix_ops, n), "_tibrick_direct", False), n
    seen = []
    real_call = ki.Func.__call__

    def counting(self, *a, **kw):
        seen.append(self.func.__name__)
        return real_call(self, *a, **kw)

    monkeypatch.setattr(ki.Func, "__call__", counting)
    fast, _ = _module(tmp_path, f"tb_direct_{precision}", DIRECT.format(ft=ft))
    got = np.zeros((64, 8), npf)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fast.ops(x, y, got)
    assert not [w for w in caught if issubclass(w.category, SyntaxWarning)], [str(w.message) for w in caught]
    assert set(seen) & set(DIRECT_NAMES) <= {"norm_sqr", "sum"}, seen      # the matrix's norm_sqr only
    assert seen.count("norm_sqr") == 1, seen
    for n in DIRECT_NAMES:                  # Taichi's own functions, for a second copy of the kernel
        monkeypatch.setattr(matrix_ops, n, getattr(matrix_ops, n)._tibrick_real)
    slow, _ = _module(tmp_path, f"tb_direct_real_{precision}", DIRECT.format(ft=ft))
    want = np.zeros((64, 8), npf)
    slow.ops(x, y, want)
    assert set(seen) & set(DIRECT_NAMES)    # (the originals did transform their functions)
    np.testing.assert_array_equal(got, want)
    x64, y64 = x.astype(float), y.astype(float)
    ref = np.column_stack([x64.sum(1), (x64 ** 2).sum(1), (x64 * y64).sum(1), (x64 * y64).sum(1) + x64.sum(1) + y64[:, 0],
                           x64[:, 0] + ((x64 - y64) ** 2).sum(1), (x64 * y64).sum(1),
                           (x64 ** 2).sum(1) + x64.sum(1), (x64 * y64).sum(1) + x64[:, 0] ** 2])
    np.testing.assert_allclose(got, ref, rtol=1e-5 if precision == "f32" else 1e-13, atol=1e-5 if precision == "f32" else 1e-13)


def test_the_direct_matrix_ops_leave_python_scope_and_errors_to_taichi(tmp_path):
    """Outside a kernel, the same functions answer as Taichi's; a dot of vectors of
    different sizes in a kernel still gives Taichi's error."""
    runtime.init("cpu", "f64")
    ti = runtime.taichi()
    v = ti.Vector([1.0, 2.0, 3.0])
    assert v.sum() == 6.0 and v.norm_sqr() == 14.0 and v.dot(ti.Vector([1.0, 0.0, 1.0])) == 4.0
    text = '''
import taichi as ti

@ti.kernel
def bad(x: ti.types.ndarray()):
    x[0] = ti.Vector([1.0, 2.0]).dot(ti.Vector([1.0, 2.0, 3.0]))
'''
    mod, _ = _module(tmp_path, "tb_direct_bad", text)
    with pytest.raises(ti.TaichiCompilationError):
        mod.bad(np.zeros(1))


def test_a_field_records_where_it_was_made_in_taichis_format_without_carets():
    """``_short_tracebacks``: Taichi's ``get_traceback`` (the stack an error about a field
    shows) names the frames that ``traceback`` names, line for line, minus the carets."""
    import re
    import traceback

    ti = runtime.taichi()
    import taichi.lang.impl as impl
    import taichi.lang.util as util

    fast = util.get_traceback
    assert getattr(fast, "_tibrick_short", False) and impl.get_traceback is fast

    def real(stacklevel=1):           # Taichi's own, one frame deeper (this function)
        return "".join(traceback.format_list(traceback.extract_stack()[:-1 - stacklevel]))

    def both(level):
        return fast(level), real(level)

    for level in (0, 1, 2):
        got, want = both(level)
        want = "".join(ln for ln in want.splitlines(keepends=True) if not re.fullmatch(r"\s*[~^]+\s*", ln))
        assert got == want
        assert ("line" in got and "in both" in got) == (level == 0)
    runtime.init("cpu", "f64")
    x = ti.field(ti.f64, shape=3)                       # (made here: its record names this test)
    assert "in test_a_field_records_where_it_was_made" in x.vars[0].declaration_tb
