"""One kernel writes a run's set-up tables (tibrick.sim.upload.Upload).

Each queued table must reach its field exactly (every element, in C order, cast to the
field's type as numpy casts it), for scalar, vector and matrix fields of i32, f32 and
f64; a run's integrator, terms, pulses and samplers queue theirs into one Upload, which
the first launch writes (one kernel instead of five: docs/performance.md).
"""
from pathlib import Path

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
import taichi as ti

from tibrick import runtime
from tibrick.sim.upload import Upload

_SCENE = Path(__file__).resolve().parent.parent / "scenes" / "thesis_ch4_wall.toml"
_TYPES = {"i32": (ti.i32, np.int32), "f32": (ti.f32, np.float32), "f64": (ti.f64, np.float64)}
# (field dims, element shape): scalar fields of 1 to 3 dims, vector fields of 1 and 2, matrix fields of 1
_LAYOUTS = [(1, ()), (2, ()), (3, ()), (1, (3,)), (2, (2,)), (1, (2, 3))]


def _field(kind, elem, dims):
    dt = _TYPES[kind][0]
    if not elem:
        return ti.field(dt, shape=dims)
    if len(elem) == 1:
        return ti.Vector.field(elem[0], dt, shape=dims)
    return ti.Matrix.field(elem[0], elem[1], dt, shape=dims)


def _values(rng, kind, shape):
    if kind == "i32":
        return rng.integers(-2**31, 2**31 - 1, shape, dtype=np.int64).astype(np.int32)
    return rng.standard_normal(shape) * 10.0 ** rng.integers(-30, 30, shape)    # f64: f32 fields round


@settings(max_examples=12, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(sorted(_TYPES)), st.sampled_from(range(len(_LAYOUTS))),
                          st.lists(st.integers(1, 7), min_size=3, max_size=3)), min_size=1, max_size=8),
       st.integers(0, 2**31))
def test_one_flush_writes_every_table_exactly(tables, seed):
    runtime.ensure("cpu")
    rng = np.random.default_rng(seed)
    up = Upload()
    want = []
    for kind, layout, sizes in tables:
        nd, elem = _LAYOUTS[layout]
        dims = tuple(sizes[:nd])
        f = _field(kind, elem, dims)
        vals = _values(rng, kind, dims + elem)
        up.put(f, vals)
        want.append((f, vals.astype(_TYPES[kind][1])))
    assert up.pending
    n0 = up.launches
    up.flush()
    assert up.launches == n0 + 1 and not up.pending
    for f, vals in want:
        got = f.to_numpy()
        assert got.dtype == vals.dtype
        np.testing.assert_array_equal(got, vals)


def test_flush_with_nothing_queued_launches_nothing_and_a_later_put_flushes_again():
    runtime.ensure("cpu")
    up = Upload()
    up.flush()
    assert up.launches == 0
    a = ti.field(ti.i32, shape=4)
    b = ti.field(ti.f64, shape=(2, 3))
    up.put(a, [1, 2, 3, 4])
    up.flush()
    up.put(b, np.arange(6.0).reshape(2, 3))      # a second plan: a kernel of its own
    up.put(a, [5, 6, 7, 8])                      # the later put wins
    up.flush()
    assert up.launches == 2
    np.testing.assert_array_equal(a.to_numpy(), [5, 6, 7, 8])
    np.testing.assert_array_equal(b.to_numpy(), np.arange(6.0).reshape(2, 3))


def test_put_keeps_the_values_as_they_were_when_queued():
    runtime.ensure("cpu")
    up = Upload()
    f = ti.field(ti.f64, shape=3)
    vals = np.array([1.0, 2.0, 3.0])
    up.put(f, vals)
    vals[:] = -1.0                               # the caller reuses its array before the flush
    up.flush()
    np.testing.assert_array_equal(f.to_numpy(), [1.0, 2.0, 3.0])


def test_put_rejects_a_wrong_shape_and_an_unsupported_type():
    runtime.ensure("cpu")
    up = Upload()
    with pytest.raises(ValueError, match="shape"):
        up.put(ti.field(ti.f64, shape=(3, 2)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="element shape"):
        up.put(ti.Vector.field(3, ti.f64, shape=4), np.zeros(4))
    with pytest.raises(TypeError, match="i32, f32, f64"):
        up.put(ti.field(ti.u8, shape=2), [1, 2])
    assert not up.pending


def test_a_run_writes_its_set_up_tables_in_one_launch():
    """The integrator, its springs, the pulse and a sampler given the integrator's
    Upload: nothing launched until the first integrator call, then one kernel."""
    from tibrick.scene import load
    from tibrick.sim import Integrator, from_scene
    from tibrick.sim.sampling import DeviceSampler, Rows

    runtime.init("cpu", "f64")
    scene = load(_SCENE, overrides=["wall.nx=12", "wall.ny=9"])
    setup = from_scene(scene)
    sim = Integrator(setup.system, 0.5 * setup.system.dt_crit())
    assert sim.upload.pending and sim.upload.launches == 0
    n = setup.model.n_bodies
    smp = DeviceSampler(Rows.from_coo(np.ones(2), np.arange(2), [0, n - 1], (2, n)), 3, upload=sim.upload)
    sim.set_state()
    assert sim.upload.launches == 1 and not sim.upload.pending
    sim.advance(5)
    smp.sample(sim.state)
    u = sim.displacements()
    np.testing.assert_array_equal(smp.to_numpy()[0], u[[0, n - 1]])
    assert sim.upload.launches == 1


def _small_sim(**kw):
    from tibrick.scene import load
    from tibrick.sim import Integrator, from_scene

    scene = load(_SCENE, overrides=["wall.nx=10", "wall.ny=8"])
    setup = from_scene(scene)
    return Integrator(setup.system, 0.5 * setup.system.dt_crit(), **kw), setup


@pytest.mark.parametrize("layout", ["aos", "lanes"])
def test_warm_up_steps_nothing_and_a_fresh_state_at_rest_is_not_loaded(layout):
    """warm_up launches the step kernels over no body: a moving state, the clock and the
    step count are as they were, and the steps after it are those of an integrator that
    never warmed up; set_state at rest on a state never written launches no load."""
    runtime.init("cpu", "f64")
    sim, setup = _small_sim(layout=layout, serial=False)
    loads = []
    real = sim._k_load
    sim._k_load = lambda *a: (loads.append(1), real(*a))
    sim.set_state()
    assert loads == []                           # all zero as allocated: nothing to load
    n = setup.model.n_bodies
    rng = np.random.default_rng(3)
    u0, v0 = 1e-6 * rng.standard_normal((n, 3)), 1e-3 * rng.standard_normal((n, 3))
    sim.set_state(u0, v0)
    assert loads == [1]
    before = sim.state.to_numpy()
    assert sim.warm_up() > 0
    after = sim.state.to_numpy()
    for k in ("u", "w"):
        np.testing.assert_array_equal(after[k], before[k])
    assert sim.step_count == 0 and sim.t == 0.0
    sim.advance(7)
    ref, _ = _small_sim(layout=layout, serial=False)
    ref.set_state(u0, v0)
    ref.advance(7)
    np.testing.assert_array_equal(sim.displacements(), ref.displacements())
    np.testing.assert_array_equal(sim.velocities(), ref.velocities())


def test_the_flush_kernel_is_source_for_its_plan():
    """Each flush's kernel is written out for its plan (``upload._kernel``): one ``if`` and
    one assignment per table with its sizes, strides and offsets in place; its lines are
    where Taichi and ``inspect`` read a kernel's source."""
    import inspect
    import linecache

    from tibrick.sim import upload

    runtime.init("cpu", "f64")
    a, b = ti.field(ti.i32, shape=5), ti.Vector.field(3, ti.f64, shape=(2, 4))
    plan = (((a, 0, 5, 0, (1,), (5,)),), (), ((b, 0, 24, 2, (12, 3, 1), (2, 4, 3)),))
    k = upload._kernel(plan, 24)
    src = "".join(linecache.getlines(k._primal.func.__code__.co_filename))
    assert src == inspect.getsource(k._primal.func)
    assert "if j < 5:\n            f0_0[j] = b0[0 + j]" in src
    assert "f2_0[j // 12, (j // 3) % 4][j % 3] = b2[0 + j]" in src
    va, vb = np.arange(5, dtype=np.int32), np.arange(24.0)
    k(va, np.zeros(1, np.float32), vb)
    assert np.array_equal(a.to_numpy(), va) and np.array_equal(b.to_numpy().reshape(-1), vb)
