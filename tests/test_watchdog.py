"""The blow-up watchdog's check (tibrick.sim.watchdog): its sums against numpy's, in one
thread (below SERIAL_BELOW bodies on the CPU) and in parallel; the non-finite count; the
save of a good state only."""
import math

import numpy as np
import pytest

from tibrick import runtime
from tibrick.geometry.builder import build_wall
from tibrick.operators import assemble
from tibrick.sim import rbsm_simulation, watchdog

BRICK = dict(a=(0.03, 0.015, 0.02), density=1850.0, k=5.12e11, h=2.22e11)


@pytest.fixture(scope="module")
def wall():
    return build_wall("running_bond", 9, 7, fixed=dict(bottom=True), **BRICK)


@pytest.fixture(autouse=True, scope="module")
def _f64():
    runtime.init("cpu", "f64")
    yield
    runtime.init("cpu", "f64")


def _checked(wall, serial: bool, monkeypatch, u=None, v=None, bound=math.inf, save=0):
    monkeypatch.setattr(watchdog, "SERIAL_BELOW", 10**9 if serial else 0)
    dtc = assemble.dt_crit(wall)
    sim = rbsm_simulation(wall, 0.5 * dtc, layout="aos", block=1)
    sim.set_state(u, v)
    wd = watchdog.Watchdog(sim, dtc)
    assert wd.serial is serial
    wd._launch(bound, save)
    return sim, wd


@pytest.mark.parametrize("serial", [True, False])
def test_the_check_sums_the_kinetic_energy_of_w(wall, serial, monkeypatch):
    rng = np.random.default_rng(3)
    n = wall.n_bodies
    u, v = 1e-6 * rng.standard_normal((n, 3)), 1e-3 * rng.standard_normal((n, 3))
    sim, wd = _checked(wall, serial, monkeypatch, u, v)
    w = sim.checkpoint()["w"]
    m = wall.mass_diag()
    want = 0.5 * float(np.sum(m[:, 0] * (w[:, 0] ** 2 + w[:, 1] ** 2) + m[:, 2] * w[:, 2] ** 2))
    assert want > 0
    assert wd._res[0] == pytest.approx(want, rel=1e-12)
    assert wd._res[1] == 0.0


def test_serial_and_parallel_checks_agree(wall, monkeypatch):
    rng = np.random.default_rng(4)
    n = wall.n_bodies
    u, v = 1e-6 * rng.standard_normal((n, 3)), 1e-3 * rng.standard_normal((n, 3))
    got = [tuple(_checked(wall, s, monkeypatch, u, v)[1]._res) for s in (True, False)]
    assert got[0][1] == got[1][1] == 0.0
    assert got[0][0] == pytest.approx(got[1][0], rel=1e-13)


@pytest.mark.parametrize("serial", [True, False])
def test_a_non_finite_body_is_counted_and_not_saved(wall, serial, monkeypatch):
    n = wall.n_bodies
    u, v = np.zeros((n, 3)), np.zeros((n, 3))
    free = np.flatnonzero(~np.asarray(wall.fixed).reshape(n, -1).any(axis=1))
    v[free[5], 1] = 1e-3
    sim, wd = _checked(wall, serial, monkeypatch, u, v, save=1)
    assert wd._res[1] == 0.0 and wd._res[0] > 0
    saved = wd.Wg.to_numpy()
    assert np.array_equal(saved, sim.checkpoint()["w"].astype(saved.dtype))   # good: kept
    v[free[7], 0] = np.nan
    sim, wd = _checked(wall, serial, monkeypatch, u, v, save=1)
    assert wd._res[1] == 1.0
    assert not wd.Wg.to_numpy().any()                                          # bad: not kept


@pytest.mark.parametrize("serial", [True, False])
def test_a_blow_up_is_reported_alike_by_both_checks(wall, serial, monkeypatch):
    """The serial check stops at the first body that is not finite (res[1] = 1); its
    report is the blow-up kernel's, as in parallel: how many bodies are not finite, the
    first of them, and K_w of the finite ones.  save = 2 keeps any state, whole."""
    n = wall.n_bodies
    rng = np.random.default_rng(5)
    u, v = 1e-6 * rng.standard_normal((n, 3)), 1e-3 * rng.standard_normal((n, 3))
    free = np.flatnonzero(~np.asarray(wall.fixed).reshape(n, -1).any(axis=1))
    v[free[9], 2] = np.inf
    v[free[3], 0] = np.nan
    sim, wd = _checked(wall, serial, monkeypatch, u, v, save=2)
    assert wd._res[1] == (1.0 if serial else 2.0)
    w = sim.checkpoint()["w"]
    np.testing.assert_array_equal(wd.Wg.to_numpy(), w.astype(wd.Wg.to_numpy().dtype))     # save = 2: kept
    got = wd.check()
    m = wall.mass_diag()
    ok = np.isfinite(w).all(axis=1)
    k_fin = 0.5 * float(np.sum((m[:, 0] * (w[:, 0] ** 2 + w[:, 1] ** 2) + m[:, 2] * w[:, 2] ** 2)[ok]))
    assert got["reason"] == "non-finite displacement or velocity (2 bodies)"
    assert got["body"] == free[3]
    assert got["kinetic"] == pytest.approx(k_fin, rel=1e-12)
