"""Hard cases (issue 9, item 5), each a test, for RBSM and PDS-FEM where PDS applies.

Each case asserts something physical: the energy error after the pulse bounded (and
not growing) at a stated tolerance, dt_crit equal to 2 / omega_max of a dense
eigensolve, fixed bodies exactly still, f32 within a tolerance derived from f32's
eps and the step count, theory numbers against the thesis.  The measured values are
in docs/verification.md ("Hard cases").  Small systems keep it cheap: the
integrator runs many steps per launch.  (dt at 0.999 / 1.001 dt_crit with --force
is with the watchdog's tests.)
"""
from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy import linalg

from tibrick import runtime
from tibrick.errors import InputError
from tibrick.scene import from_dict, load
from tibrick.sim import Integrator, System, from_scene
from tibrick.sim import run as simulate
from tibrick.sim.excite import Pulse
from tibrick.theory.continuum import LatticeModel

METHODS = ["rbsm", "pds"]
SLOW = pytest.mark.slow


def cases(*params, fast=0):
    """pytest params, all but the first ``fast + 1`` marked slow (the CI suite runs one of most cases;
    ``fast=-1``: all slow, for the cases whose point another CI test already makes: bricks of other
    shapes, and exactly still fixed bodies, which test_all_edges_fixed_nothing_moves checks)."""
    return [pytest.param(*p, marks=() if i <= fast else SLOW) for i, p in enumerate(params)]


@pytest.fixture(autouse=True, scope="module")
def _f64():
    runtime.init("cpu", "f64")
    yield
    runtime.init("cpu", "f64")


def scene(method="rbsm", nx=8, ny=8, brick=None, mortar=None, boundary=None, pattern="running_bond",
          excitation=True):
    d = {"scene": {"name": "hard", "method": method},
         "wall": {"pattern": pattern, "nx": nx, "ny": ny},
         "time": {"t_end": 1.0},
         "output": {"snapshots": []}}
    if brick:
        d["brick"] = brick
    if mortar:
        d["mortar"] = mortar
    if boundary:
        d["boundary"] = boundary
    if excitation:
        d["excitation"] = [{"kind": "pulse", "at": "center", "dof": "u2", "amplitude": 1e-5, "omega": 1.0}]
    return from_dict(d)


def dense_dt_crit(system) -> float:
    """2 / omega_max of M^-1 K on the free DOFs, by a dense symmetric eigensolve."""
    m = system.model
    k = system.stiffness_matrix().toarray()
    free = m.free_dofs()
    s = 1.0 / np.sqrt(m.mass_vector()[free])
    a = s[:, None] * k[np.ix_(free, free)] * s[None, :]
    return 2.0 / math.sqrt(linalg.eigvalsh(a, subset_by_index=[len(free) - 1, len(free) - 1])[0])


def energy_after_pulse(sc, dt_factor=0.5, pulse_len=50, n_steps=20_000, every=100, precision="f64"):
    """A pulse of duration pulse_len x dt_crit at the centre, then n_steps undamped steps:
    (relative energy errors |E - E0| / E0 sampled every ``every`` steps, dt_crit, setup, sim)."""
    setup = from_scene(sc)
    dtc = setup.system.dt_crit()
    assert dense_dt_crit(setup.system) == pytest.approx(dtc, rel=1e-6)
    body = setup.source
    pulses = [Pulse(body, 1, 1e-5, 4 * math.pi / (pulse_len * dtc))] if sc.excitation else []
    system = System(setup.model, setup.system.terms, pulses)
    dt = dt_factor * dtc
    sim = Integrator(system, dt, dt_crit=dtc, precision=precision)
    sim.set_state(setup.u0)
    if pulses:
        sim.advance(int(math.ceil(pulses[0].t_end / dt)) + 1)
    e = []
    for _ in range(n_steps // every):
        sim.advance(every, check=False)
        e.append(sim.energy()["total"])
    sim.check_finite()
    e = np.array(e)
    return np.abs(e - e[0]) / e[0], dtc, setup, sim


def bounded(err, tol):
    """max error < tol, and the last quarter no worse than the first (no growth)."""
    q = len(err) // 4
    print(f"\nHARD {os.environ.get('PYTEST_CURRENT_TEST', '').split(' ')[0]}: max {err.max():.3g} "
          f"first quarter {err[:q].max():.3g} last quarter {err[-q:].max():.3g}")
    assert 0 < err.max() < tol, (err.max(), tol)
    assert err[-q:].max() <= 1.3 * err[:q].max() + 1e-12, (err[:q].max(), err[-q:].max())
    return err.max()


# ---------------------------------------------------------------------------- h / k

@pytest.mark.parametrize("ratio,method", cases((1e-4, "rbsm"), (1.0, "pds"), (1e-4, "pds"), (1.0, "rbsm"), fast=0))
def test_h_over_k(method, ratio):
    """h/k = 1e-4 (a near-zero shear spring: slow s-wave, soft spin) and h = k: dt_crit is
    2/omega_max of the dense eigensolve, the energy after the pulse stays bounded at
    dt = dt_crit / 2; the theory's s-wave speed scales as sqrt(h) at small h."""
    k = 5.12e11
    sc = scene(method, mortar={"k": k, "h": ratio * k})
    err, dtc, setup, _ = energy_after_pulse(sc)
    bounded(err, 2e-2)
    lm = LatticeModel.from_scene(sc)
    if ratio < 1e-3:
        lm2 = LatticeModel.from_scene(scene(method, mortar={"k": k, "h": 4 * ratio * k}))
        assert lm2.speeds([0])["s"][0] / lm.speeds([0])["s"][0] == pytest.approx(2.0, rel=1e-3)


# ---------------------------------------------------------------------------- brick aspect

@pytest.mark.parametrize("length,height,method", cases((0.30, 0.03, "rbsm"), (0.03, 0.03, "pds"),
                                                      (0.30, 0.03, "pds"), (0.03, 0.03, "rbsm"), fast=-1))
def test_brick_aspect(method, length, height):
    """Bricks 10:1 and 1:1 (the default is 2:1): stable at dt_crit / 2, energy bounded."""
    sc = scene(method, brick={"length": length, "height": height})
    err, dtc, setup, _ = energy_after_pulse(sc)
    bounded(err, 2e-2)


# ---------------------------------------------------------------------------- the stone wall

@pytest.mark.parametrize("name", cases(("stone_wall_rbsm.toml",), ("stone_wall_pds.toml",)))
def test_stone_wall(name):
    """omega_spin = 1.26e4 rad/s beside a 154 m/s s-wave (k/h = 43): the theory gives the
    thesis's numbers; the released wall, undamped, at dt = 0.9 dt_crit (the auto step) keeps
    its energy bounded over 2e4 steps (2.4 s of the 14 Hz wall; undamped: zeta = 0, omega0 = 0)."""
    sc = load(f"scenes/{name}", ["damping.rotational_zeta=0" if "rbsm" in name else "damping.omega0_ratio=0"])
    lm = LatticeModel.from_scene(sc)
    assert lm.omega_spin == pytest.approx(1.26e4, rel=5e-3)
    assert lm.speeds([0])["s"][0] == pytest.approx(154.0, rel=5e-3)
    setup = from_scene(sc)
    dtc = setup.system.dt_crit()
    assert dense_dt_crit(setup.system) == pytest.approx(dtc, rel=1e-6)
    sim = Integrator(setup.system, 0.9 * dtc, dt_crit=dtc)
    sim.set_state(setup.u0)
    e = []
    for _ in range(200):
        sim.advance(100, check=False)
        en = sim.energy()
        e.append(en["balance"])
    sim.check_finite()
    e = np.array(e)
    err = np.abs(e - e[0]) / e[0]
    bounded(err, 1e-2)


# ---------------------------------------------------------------------------- small and odd walls

@pytest.mark.parametrize("method", METHODS)
def test_single_brick_exits_2(method, tmp_path):
    with pytest.raises(InputError, match="1 brick|no triangle"):
        simulate.run(scene(method, nx=1, ny=1), tmp_path, render=False)


@pytest.mark.parametrize("method,nx,ny", cases(("rbsm", 8, 1), ("rbsm", 1, 8), ("pds", 1, 8)))
def test_single_course_and_column(method, nx, ny):
    """A single course (8 x 1) and a single column (1 x 8: full and half blocks alternate,
    so PDS has triangles): bounded energy at dt_crit / 2."""
    err, dtc, setup, _ = energy_after_pulse(scene(method, nx=nx, ny=ny))
    bounded(err, 2e-2)


def test_pds_single_course_exits_2(tmp_path):
    """PDS on one course has no triangle (no block above or below): exit 2 with one line."""
    f = tmp_path / "c.toml"
    f.write_text('[scene]\nmethod = "pds"\n[wall]\nnx = 8\nny = 1\n[[excitation]]\nkind = "pulse"\ndof = "u2"\n'
                 'amplitude = 1e-5\nomega = 4e4\n[time]\nt_end = 4e-4\n[output]\nsnapshots = []\n')
    r = subprocess.run([sys.executable, "-m", "tibrick", "run", str(f), "--out", str(tmp_path / "o"), "--quiet"],
                       capture_output=True, text=True)
    lines = [ln for ln in r.stderr.splitlines() if "ticache.lock" not in ln]
    assert r.returncode == 2 and len(lines) == 1 and "no triangle" in lines[0], r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("method", cases(("pds",), ("rbsm",), fast=-1))
def test_one_fixed_edge(method):
    """A cantilever (bottom fixed): the fixed course stays exactly still (u = v = 0.0, bit
    for bit) and the energy is bounded."""
    err, dtc, setup, sim = energy_after_pulse(scene(method, boundary={"bottom": "fixed"}))
    bounded(err, 2e-2)
    fixed = setup.model.fixed
    assert fixed.sum() > 0
    u, v = sim.snapshot()
    assert (u[fixed] == 0.0).all() and (v[fixed] == 0.0).all()
    assert np.abs(u[~fixed]).max() > 0


EDGES4 = {e: "fixed" for e in ("bottom", "top", "left", "right")}


@pytest.mark.parametrize("method", cases(("rbsm",), ("pds",)))
def test_all_edges_fixed_nothing_moves(method):
    """All four edges fixed and no excitation: nothing moves, exactly: u, v and every
    energy are 0.0 after 5000 steps at 0.9 dt_crit."""
    edges = EDGES4
    setup = from_scene(scene(method, boundary=edges, excitation=False))
    dtc = setup.system.dt_crit()
    sim = Integrator(setup.system, 0.9 * dtc, dt_crit=dtc)
    sim.set_state()
    sim.advance(5000)
    u, v = sim.snapshot()
    e = sim.energy()
    assert (u == 0.0).all() and (v == 0.0).all()
    assert e["total"] == 0.0 and e["kinetic_u"] == 0.0 and e["potential"] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
def test_all_edges_fixed_pulse(method):
    """All four edges fixed, a pulse at the centre: the edges stay exactly still and the
    energy is bounded."""
    err, dtc, setup, sim = energy_after_pulse(scene(method, boundary=EDGES4))
    bounded(err, 2e-2)
    u, v = sim.snapshot()
    fixed = setup.model.fixed
    assert (u[fixed] == 0.0).all() and (v[fixed] == 0.0).all() and np.abs(u[~fixed]).max() > 0


def test_all_edges_fixed_tiny_wall_exits_2(tmp_path):
    """2 x 2 with every edge fixed: every body is held, and the pulse body is on a fixed
    edge: exit 2, one line."""
    edges = {e: "fixed" for e in ("bottom", "top", "left", "right")}
    with pytest.raises(InputError, match="on a fixed edge"):
        simulate.run(scene("rbsm", nx=2, ny=2, boundary=edges), tmp_path, render=False)


# ---------------------------------------------------------------------------- precision and length

@pytest.mark.parametrize("method", cases(("rbsm",), ("pds",)))
def test_f32_against_f64_over_1e5_steps(method):
    """The same 6 x 6 wall, pulse, then 1e5 steps in f32 and in f64: the displacement fields
    differ by at most n eps32 of their maximum (round-off growing at most linearly with the
    step count), and the energies likewise."""
    n = 100_000
    sc = scene(method, nx=6, ny=6)
    err64, dtc, setup, sim64 = energy_after_pulse(sc, n_steps=n, every=n // 100)
    u64, e64 = sim64.displacements(), sim64.energy()["total"]
    try:
        err32, _, _, sim32 = energy_after_pulse(sc, n_steps=n, every=n // 100, precision="f32")
        u32, e32 = sim32.displacements(), sim32.energy()["total"]
    finally:
        runtime.init("cpu", "f64")
    steps = n + int(math.ceil(50 * dtc / (0.5 * dtc))) + 1
    tol = steps * float(np.finfo(np.float32).eps)
    diff = np.abs(u32 - u64).max() / np.abs(u64).max()
    assert diff < tol, (diff, tol)
    assert e32 == pytest.approx(e64, rel=tol)
    bounded(err64, 2e-2)
    # f32's energy error is round-off on top of Verlet's: it may creep (measured 5e-4 .. 2e-3 after
    # 1e5 steps, against f64's 1e-3 .. 2e-3 shadow error), within the same n eps32 budget
    print(f"\nHARD f32 {method}: max |u32 - u64| / max|u64| = {diff:.3g} (tol {tol:.3g}), "
          f"E32 / E64 - 1 = {e32 / e64 - 1:.3g}, f32 energy error max {err32.max():.3g}")
    assert err32.max() < err64.max() + tol


@pytest.mark.parametrize("method", cases(("rbsm",), ("pds",)))
def test_1e6_undamped_steps(method):
    """1e6 undamped steps of a 3 x 3 wall from a random initial state (every mode) at
    dt = dt_crit / 2: the energy error stays within velocity Verlet's bound for a linear
    system, (w dt / 2)^2 / (1 - (w dt / 2)^2) at w = omega_max (= 1/3 here), and does not grow:
    the largest error over the second half of the record is within 25 % of the first half's."""
    setup = from_scene(scene(method, nx=3, ny=3, excitation=False))
    dtc = setup.system.dt_crit()
    rng = np.random.default_rng(0)
    u0 = rng.standard_normal((setup.model.n_bodies, 3)) * [1e-6, 1e-6, 1e-4]
    dt = 0.5 * dtc
    sim = Integrator(setup.system, dt, dt_crit=dtc)
    sim.set_state(u0)
    e = []
    for _ in range(1000):
        sim.advance(1000, check=False)
        e.append(sim.energy()["total"])
    sim.check_finite()
    assert sim.step_count == 1_000_000
    e = np.array(e)
    err = np.abs(e - e[0]) / e[0]
    half = (dt / dtc) ** 2                     # (omega_max dt / 2)^2 with omega_max = 2 / dt_crit
    bound = half / (1 - half)
    first, second = err[:500].max(), err[500:].max()
    print(f"\nHARD 1e6 {method}: max {err.max():.3g} (bound {bound:.3g}), first half {first:.3g}, "
          f"second half {second:.3g}")
    assert err.max() < bound
    assert second <= 1.25 * first
