"""tibrick.runtime.Launcher: a class kernel's instantiation launched without Taichi's
per-call Python gives what the kernel gives called as usual, and refuses what it cannot
set."""
import numpy as np
import pytest

from tibrick import runtime


def _owner():
    runtime.init("cpu", "f64")
    ti = runtime.taichi()

    @runtime.data_oriented
    class Owner:
        def __init__(self, n):
            self.n = n
            self.a = ti.field(ti.f64, shape=n)

        @ti.kernel
        def axpy(self, s: ti.f64, k: ti.i32, times: ti.template(), x: ti.types.ndarray(), out: ti.types.ndarray()):
            for i in range(self.n):
                v = self.a[i]
                for _ in ti.static(range(times)):
                    v = s * v + x[i] + k
                self.a[i] = v
                out[i] = 2.0 * v

        @ti.kernel
        def total(self) -> ti.f64:
            t = 0.0
            for i in range(self.n):
                t += self.a[i]
            return t

    return ti, Owner


def test_the_launcher_gives_what_the_kernel_gives():
    ti, Owner = _owner()
    rng = np.random.default_rng(0)
    x = rng.standard_normal(17)
    a, b = Owner(17), Owner(17)
    out_a, out_b = np.zeros(17), np.zeros(17)
    lp = runtime.Launcher(b.axpy, 0.0, 0, 2, x, out_b)     # templates (times = 2) fixed here
    for s, k in ((0.5, 1), (-1.25, 3), (2.0, -2)):
        a.axpy(s, k, 2, x, out_a)
        lp(s, k, x, out_b)
        np.testing.assert_array_equal(out_a, out_b)
        np.testing.assert_array_equal(a.a.to_numpy(), b.a.to_numpy())
    y = np.ascontiguousarray(x[::-1])                   # another array: its own address
    a.axpy(1.0, 0, 2, y, out_a)
    lp(1.0, 0, y, out_b)
    np.testing.assert_array_equal(out_a, out_b)
    c = ti.field(ti.f64, shape=3)                       # a field made since: materialised first
    c.fill(1.0)
    lp(1.0, 0, x, out_b)
    assert c.to_numpy().tolist() == [1.0, 1.0, 1.0]


def test_the_launcher_refuses_what_it_cannot_set():
    ti, Owner = _owner()
    o = Owner(4)
    x, out = np.zeros(4), np.zeros(4)
    lp = runtime.Launcher(o.axpy, 0.0, 0, 1, x, out)
    with pytest.raises(TypeError):
        lp(1.0, 0, x)                                   # an argument short
    with pytest.raises(ValueError):
        lp(1.0, 0, x.astype(np.float32), out)           # not the first call's dtype
    with pytest.raises(ValueError):
        lp(1.0, 0, np.zeros((4, 2))[:, 0], out)         # not C-contiguous
    with pytest.raises(ValueError):
        runtime.Launcher(o.total)                       # a return value
    with pytest.raises(ValueError):
        runtime.Launcher(o.axpy, 0.0, 0, 1, [0.0] * 4, out)     # a list where an ndarray goes
