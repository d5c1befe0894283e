"""The "lanes" state layout (issue 14): groups of L bodies (4 in f64, 8 in f32) whose
components are L consecutive scalars, stepped L-wide when the whole group is of the
dominant class, by kernels compiled with Taichi's vectors kept as LLVM vectors
(``runtime.vector_codegen``).

"Fast path equals reference path": the lanes layout's trajectory, energies, dissipated
energies and base work equal those of the AoS layout (the per-body path), in f64 and
f32 with a tolerance per dtype, on walls whose body count is no multiple of L (a
partial last group) with fixed, prescribed and edge bodies (groups that are not all
FAST), for springs alone, with dashpots and rotational damping, under ground motion,
and for assembled PDS.  (That its bits do not depend on the thread count is
tests/test_energy_sampling.py's, for both layouts.)
"""
import numpy as np
import pytest

from tibrick import runtime
from tibrick.errors import InputError
from tibrick.geometry.builder import build_wall
from tibrick.sim import Integrator
from tibrick.sim.excite import GroundMotion, Pulse
from tibrick.sim.state import LANES
from tibrick.sim.system import System, pds_system, rbsm_system
from tibrick.theory.continuum import LatticeModel

CH4 = dict(a=(0.03, 0.015, 0.02), density=1850.0, k=5.12e11, h=2.22e11)
DAMPING = {"rotational_zeta": 0.05, "mortar_d": 2e4, "mortar_dbar": 1e4}
TOL = {"f64": 1e-12, "f32": 2e-5}
NX, NY = 22, 15                                   # 337 bodies: no multiple of 2, 4 or 8


def _model(kind):
    model = build_wall("running_bond", NX, NY, **CH4)
    assert model.n_bodies % 4 != 0
    if kind == "ground":
        model.fixed[model.edge_bodies("bottom")] = True          # the base
    else:
        model.fixed[:9] = True
    return model


def _system(kind, model):
    if kind == "pds":
        lat = LatticeModel.bricks(length=0.06, height=0.03, thickness=0.04, density=CH4["density"],
                                  k=CH4["k"], h=CH4["h"])
        return pds_system(model, lat)
    pulse = Pulse(body=int(model.nearest_body(np.zeros(2))), dof=1, amplitude=1e-4, omega=2e5)
    if kind == "ground":
        t = np.linspace(0.0, 1e-3, 11)
        a = np.column_stack([np.sin(4e3 * t), np.cos(3e3 * t)]) * 50.0
        base = rbsm_system(model, DAMPING)
        return System(base.model, base.terms, (), ground=GroundMotion(t, a))
    return rbsm_system(model, DAMPING if kind == "damped" else None, pulses=(pulse,))


def _run(kind, precision, layout, threads=None, steps=47):
    runtime.init("cpu", precision, threads=threads)
    model = _model(kind)
    sim = Integrator(_system(kind, model), 2e-7, serial=False, layout=layout, block=3)
    rng = np.random.default_rng(5)
    sim.set_state(1e-7 * rng.standard_normal((model.n_bodies, 3)), 1e-4 * rng.standard_normal((model.n_bodies, 3)))
    energies = []
    for n in (10, 7, 3, 17, 10):                  # fused energy steps, odd steps, 3-step launches
        sim.advance(n, energy=True)
        energies.append(sim.energy_before())
    assert sum((10, 7, 3, 17, 10)) == steps
    energies.append(sim.energy())
    u, v = sim.snapshot()
    return sim, u, v, energies


def _numbers(e):
    return {k: v for k, v in e.items() if isinstance(v, float)}


@pytest.mark.parametrize("kind,precision", [("springs", "f64"), ("springs", "f32"), ("damped", "f64"),
                                            ("damped", "f32"), ("ground", "f64"), ("pds", "f64")])
def test_lanes_equal_the_per_body_path(kind, precision):
    ref, u0, v0, e0 = _run(kind, precision, "aos")
    sim, u1, v1, e1 = _run(kind, precision, "lanes")
    runtime.init("cpu", "f64")
    assert not ref.lanes_path and sim.lanes_path
    assert sim.state.lanes == LANES[precision]
    assert runtime.taichi().lang.impl.current_cfg().real_matrix_scalarize   # restored after the steps
    assert 0 < sim.fast_groups < sim.n_groups - 1    # some groups L-wide, some body by body
    tol = TOL[precision]
    np.testing.assert_allclose(u1, u0, rtol=0, atol=tol * np.abs(u0).max())
    np.testing.assert_allclose(v1, v0, rtol=0, atol=tol * np.abs(v0).max())
    scale = max(abs(e0[-1]["total"]), 1e-300)
    for a, b in zip(e0, e1):
        na, nb = _numbers(a), _numbers(b)
        assert na.keys() == nb.keys()
        for k in na:
            assert nb[k] == pytest.approx(na[k], rel=10 * tol, abs=10 * tol * scale), k
    if kind in ("damped", "ground"):
        assert e1[-1]["dissipated"] > 0
    if kind == "ground":
        assert abs(e1[-1]["work_base"]) > 0


def test_lanes_fall_back_to_the_per_body_path_without_static_offsets():
    """A term without force_lanes, or no single dominant class: the lanes state is
    stepped body by body (and still right)."""
    runtime.init("cpu", "f64")
    model = build_wall("running_bond", 6, 5, **CH4)              # too small for one class to dominate
    sim = Integrator(rbsm_system(model), 2e-7, serial=False, layout="lanes", fast=False)
    assert not sim.lanes_path
    ref = Integrator(rbsm_system(model), 2e-7, serial=False, layout="aos", fast=False)
    u = 1e-7 * np.random.default_rng(1).standard_normal((model.n_bodies, 3))
    for s in (sim, ref):
        s.set_state(u)
        s.advance(9)
    np.testing.assert_allclose(sim.displacements(), ref.displacements(), rtol=0, atol=1e-13 * np.abs(u).max())


def test_default_block_is_one_step_a_launch_for_short_runs():
    """``work`` also picks the steps per launch: DEFAULT_BLOCK from BLOCK_MIN_WORK on
    (and when the work is not known), 1 below; a given block is kept."""
    from tibrick.sim.plan import BLOCK_MIN_WORK, DEFAULT_BLOCK, default_block
    assert default_block(None) == default_block(BLOCK_MIN_WORK) == DEFAULT_BLOCK
    assert default_block(BLOCK_MIN_WORK / 2) == 1
    runtime.init("cpu", "f64")
    system = rbsm_system(_model("springs"))
    assert Integrator(system, 2e-7, serial=False, work=10.0).block == 1
    assert Integrator(system, 2e-7, serial=False, work=10.0, block=4).block == 4
    assert Integrator(system, 2e-7, serial=False).block == DEFAULT_BLOCK
    with pytest.raises(InputError):
        Integrator(system, 2e-7, block=0)


def test_default_layout_takes_lanes_only_for_long_runs():
    """``work`` (bodies x steps) picks the layout when none is given: "lanes" from
    LANES_MIN_WORK on (and when the work is not known), "aos" below it, and never
    where the group path cannot run (the serial path)."""
    from tibrick.sim.plan import LANES_MIN_WORK, default_layout

    runtime.init("cpu", "f64")
    model = _model("springs")
    system = _system("springs", model)
    for work, want in ((None, "lanes"), (LANES_MIN_WORK, "lanes"), (LANES_MIN_WORK / 2, "aos")):
        sim = Integrator(system, 2e-7, serial=False, work=work)
        assert sim.state.layout == want and sim.lanes_path == (want == "lanes"), (work, sim.state.layout)
    assert Integrator(system, 2e-7, serial=True, work=10 * LANES_MIN_WORK).state.layout == "aos"
    assert default_layout("cuda", True, None) == "aos" and default_layout("cpu", False, None) == "aos"


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_vector_codegen_reads_scalar_fields_right_and_restores_the_setting(precision):
    """``runtime.vector_codegen`` (the lanes path's step kernels): a kernel compiled
    inside it gives what the scalarised one gives on the reads the lanes path makes
    (scalar fields, L-vector arithmetic, casts lane by lane), and the setting is back
    afterwards.  It also records the Taichi 1.7.4 behaviour that the scalar tables work
    around: a component read of a ti.Vector field is wrong under it (if a later Taichi
    fixes that, this test says so, and the tables may go back to vector fields)."""
    runtime.init("cpu", precision)
    ti = runtime.taichi()
    ft = runtime.float_type()
    from tibrick.sim.lanes import F64
    n = 16
    s = ti.field(ft, shape=(n, 3))
    v = ti.Vector.field(3, ft, shape=n)
    out = ti.field(ti.f64, shape=(2, n, 3))

    def make():
        @ti.kernel
        def k(slot: ti.i32):
            for i in range(n // 4):
                a = ti.Vector([s[4 * i + lane, 1] for lane in ti.static(range(4))])
                b = ti.Vector([v[4 * i + lane][1] for lane in ti.static(range(4))])
                ra = F64[a * 2.0 - a * a, 4]
                rb = F64[b * 2.0, 4]
                for lane in ti.static(range(4)):
                    out[slot, 4 * i + lane, 0] = ra[lane]
                    out[slot, 4 * i + lane, 1] = rb[lane]
        return k

    rng = np.random.default_rng(2)
    vals = rng.standard_normal((n, 3)).astype(runtime.np_float())
    s.from_numpy(vals)
    v.from_numpy(vals)
    cfg = ti.lang.impl.current_cfg()
    make()(0)
    with runtime.vector_codegen():
        assert not cfg.real_matrix_scalarize
        make()(1)
    assert cfg.real_matrix_scalarize
    o = out.to_numpy()
    x = vals[:, 1].astype(np.float64)
    np.testing.assert_allclose(o[0, :, 0], (vals[:, 1] * 2.0 - vals[:, 1] ** 2).astype(np.float64), rtol=1e-6)
    np.testing.assert_array_equal(o[1, :, 0], o[0, :, 0])            # scalar fields: the same bits
    np.testing.assert_allclose(o[0, :, 1], 2.0 * x, rtol=1e-6)
    assert not np.allclose(o[1, :, 1], 2.0 * x), "Taichi reads vector-field components right now"
    runtime.init("cpu", "f64")
