"""Energy sampling (issue 14): the energies are reduced without atomics, by per-block
partial sums in a fixed order, and on the CPU they can be summed inside the step's own
launch (``advance(n, energy=True)``).

* the fused energies of step n equal :meth:`Integrator.energy` at step n (the same
  sums from the compiled-in blocks instead of the tables), with and without damping;
* the same state gives the same bits with one thread and with two (issue 9's
  byte-identical energy.csv needs that);
* a wall with several energy blocks and a pulse, so that prescribed, fixed and free
  bodies and the dissipative terms all enter.
"""
import numpy as np
import pytest

from tibrick import runtime
from tibrick.geometry.builder import build_wall
from tibrick.sim import Integrator
from tibrick.sim import energy as sim_energy
from tibrick.sim.excite import Pulse
from tibrick.sim.system import rbsm_system

CH4 = dict(a=(0.03, 0.015, 0.02), density=1850.0, k=5.12e11, h=2.22e11)
KEYS = ("kinetic_u", "kinetic_theta", "potential", "total", "dissipated", "balance", "angular_momentum")


DAMPING = {"rotational_zeta": 0.05, "mortar_d": 2e4, "mortar_dbar": 1e4}


@pytest.fixture(autouse=True)
def small_blocks(monkeypatch):
    monkeypatch.setitem(sim_energy.ENERGY_BLOCK, "cpu", 64)          # several blocks on a small wall


def _sim(damping, threads=None, fuse=True, layout="aos"):
    runtime.init("cpu", "f64", threads=threads)
    model = build_wall("running_bond", 24, 16, **CH4)           # 392 bodies: 7 energy blocks
    model.fixed[:12] = True                                      # part of the bottom course held
    pulse = Pulse(body=int(model.nearest_body(np.zeros(2))), dof=1, amplitude=1e-4, omega=2e5)
    sim = Integrator(rbsm_system(model, damping, pulses=(pulse,)), 1e-6, serial=False, fuse_energy=fuse,
                     layout=layout)
    assert sim.lanes_path == (layout == "lanes")
    rng = np.random.default_rng(3)
    sim.set_state(1e-7 * rng.standard_normal((model.n_bodies, 3)), 1e-4 * rng.standard_normal((model.n_bodies, 3)))
    return sim


def _fused_against_kernel(sim):
    """advance(n, energy=True) at several chunk sizes: the energies of the starting step
    equal energy() there; returns the figures seen, for the bitwise comparison."""
    seen = []
    sim.advance(7)
    u0, v0 = sim.snapshot()
    sim.energy()                                 # commits nothing: the state is the same
    u1, v1 = sim.snapshot()
    assert np.array_equal(u0, u1) and np.array_equal(v0, v1)
    for n in (10, 3, 1):
        want = sim.energy_by_kernel()
        step = sim.energy()                          # by a step that commits nothing
        for k in KEYS + tuple(k for k in want if k.startswith("dissipated_")):
            assert step[k] == pytest.approx(want[k], rel=1e-11, abs=1e-13 * abs(want["total"])), k
        t = sim.t
        sim.advance(n, energy=True)
        got = sim.energy_before()
        assert got["t"] == t
        for k in KEYS:
            assert got[k] == pytest.approx(want[k], rel=1e-11, abs=1e-13 * abs(want["total"])), k
        assert got["momentum"] == pytest.approx(want["momentum"], rel=1e-9, abs=1e-12)
        assert got["finite"]
        seen += [want, got]
    names = [k for k in got if k.startswith("dissipated_")]
    assert (len(names) == 2 and got["dissipated"] > 0) if sim.D else (not names and got["dissipated"] == 0)
    return seen


@pytest.mark.parametrize("layout", ["aos", "lanes"])
@pytest.mark.parametrize("damping", [DAMPING, None], ids=["damped", "undamped"])
def test_fused_energy_equals_the_energy_kernel_and_is_the_same_with_one_and_two_threads(damping, layout):
    out = []
    for threads in (1, 2):
        sim = _sim(damping, threads=threads, layout=layout)
        assert sim.n_eblk >= 3 and sim.fuse_energy
        if threads == 1:
            with pytest.raises(RuntimeError, match="energy=True"):
                sim.energy_before()
        out.append(_fused_against_kernel(sim))
    runtime.init("cpu", "f64")
    assert out[0] == out[1]                      # bit for bit: fixed-order sums



def test_a_start_at_rest_skips_kernels_that_would_give_zeros():
    """set_state() at rest before the pulse compiles no w kernel: w_0 and the half kicks
    are exactly what _k_init_w and the energy kernel give there (zeros)."""
    runtime.init("cpu", "f64")
    model = build_wall("running_bond", 24, 16, **CH4)
    model.fixed[:12] = True
    pulse = Pulse(body=int(model.nearest_body(np.zeros(2))), dof=1, amplitude=1e-4, omega=2e5)
    sim = Integrator(rbsm_system(model, DAMPING, pulses=(pulse,)), 1e-6, serial=False)
    sim.set_state()
    w = np.empty((model.n_bodies, 3))
    sim._k_init_w(sim.t, w)
    assert not w.any() and not sim.velocities().any()
    e = sim.energy_by_kernel()
    assert e["dissipated"] == 0.0 and e["total"] == 0.0
    assert not sim._half0.any()


@pytest.mark.parametrize("layout", ["aos", "lanes"])
def test_energies_without_the_momenta_are_the_same_and_leave_them_out(layout):
    """``advance(n, energy=True, momenta=False)`` (what ``tibrick run`` asks between its
    last samples): the energies of the starting step are those with the momenta, the
    momenta are None, the state steps the same, and ``energy()`` still gives them."""
    a, b = _sim(DAMPING, layout=layout), _sim(DAMPING, layout=layout)
    for n in (10, 3, 1):
        a.advance(n, energy=True)
        b.advance(n, energy=True, momenta=False)
        ea, eb = a.energy_before(), b.energy_before()
        assert ea["momentum"] is not None and eb["momentum"] is None and eb["angular_momentum"] is None
        for k in KEYS[:-1] + tuple(k for k in ea if k.startswith("dissipated_")):
            assert eb[k] == pytest.approx(ea[k], rel=1e-13, abs=1e-15 * abs(ea["total"])), k
        assert eb["finite"] and eb["t"] == ea["t"]
    ua, va = a.snapshot()
    ub, vb = b.snapshot()
    assert np.array_equal(ua, ub) and np.array_equal(va, vb)
    fa, fb = a.energy(), b.energy()
    assert fb["momentum"] == fa["momentum"] and fb["angular_momentum"] == fa["angular_momentum"]


def test_ground_motion_keeps_the_momenta_its_energies_need(tmp_path):
    """With ground motion the total frame's kinetic energy needs the relative momentum
    (``EnergyAccounting._ground_energy``): ``momenta=False`` keeps them."""
    from test_ground import make_scene

    from tibrick.sim.system import from_scene

    runtime.init("cpu", "f64")
    t = np.linspace(0.0, 0.01, 201)
    setup = from_scene(make_scene(tmp_path, t, 3.0 * np.sin(900.0 * t)))
    sims = [Integrator(setup.system, 1e-6, serial=False) for _ in range(2)]
    for sim in sims:
        assert sim.fuse_energy and sim.has_ground
        sim.set_state(setup.u0)
        sim.advance(40)
    sims[0].advance(10, energy=True)
    sims[1].advance(10, energy=True, momenta=False)
    ea, eb = (s.energy_before() for s in sims)
    scale = max(abs(v) for v in ea["momentum"])              # (two integrators differ in the last bits)
    assert eb["momentum"] == pytest.approx(ea["momentum"], abs=1e-12 * scale)
    assert eb["angular_momentum"] == pytest.approx(ea["angular_momentum"], rel=1e-12)
    for k in ("kinetic_u", "total", "work_base", "balance"):
        assert eb[k] == pytest.approx(ea[k], rel=1e-12), k
