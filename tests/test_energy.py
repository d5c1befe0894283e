"""Energy behaviour of the velocity Verlet integrator after the input has ended.

Velocity Verlet conserves a shadow energy: |E(t) - E0| / E0 stays bounded (no
drift) and scales as dt^2.  The pulse drives the centre body, then holds it at
zero, so after ``Pulse.t_end`` the system is conservative.
"""
import math

import numpy as np
import pytest

from tibrick.operators import assemble
from tibrick import runtime
from tibrick.geometry.builder import build_hex_circle, build_wall
from tibrick.sim.excite import Pulse

BRICK = dict(a=(0.03, 0.015, 0.02), density=1850.0, k=5.12e11, h=2.22e11)


@pytest.fixture(scope="module")
def wall():
    return build_wall("running_bond", 10, 10, fixed=dict(bottom=True), **BRICK)


def energy_error(model, dt, t_pulse, n_steps, every, precision="f64"):
    """|E - E0| / E0 sampled every ``every`` steps over ``n_steps`` steps after the pulse."""
    from tibrick.sim import rbsm_simulation as RBSM

    runtime.init("cpu", precision)
    p = Pulse.at(model, "center", "u2", 1e-3, 4 * math.pi / t_pulse)
    sim = RBSM(model, dt, pulses=[p])
    sim.set_state()
    sim.advance(int(math.ceil(p.t_end / dt)) + 1)
    e = []
    for _ in range(n_steps // every):
        sim.advance(every, check=False)
        e.append(sim.energy()["total"])
    sim.check_finite()
    e = np.array(e)
    return np.abs(e - e[0]) / e[0]


def quarters(err):
    q = len(err) // 4
    return err[:q].max(), err[-q:].max()


@pytest.fixture(scope="module")
def errors(wall):
    dtc = assemble.dt_crit(wall)
    dt = 0.1 * dtc
    t_pulse = 50 * dtc           # smooth against the top of the spectrum: errors in the dt^2 regime
    try:
        return dict(dt=energy_error(wall, dt, t_pulse, 100_000, 50),
                    dt2=energy_error(wall, dt / 2, t_pulse, 200_000, 100))
    finally:
        runtime.init("cpu", "f64")


def test_no_energy_drift(errors):
    first, last = quarters(errors["dt"])
    assert 0 < first < 1e-3
    assert last <= 1.2 * first
    assert errors["dt"].max() < 2e-4


def test_energy_error_is_second_order(errors):
    ratio = errors["dt"].max() / errors["dt2"].max()
    assert ratio == pytest.approx(4.0, rel=0.1)
    first, last = quarters(errors["dt2"])
    assert last <= 1.2 * first


def test_energy_f32(wall):
    dtc = assemble.dt_crit(wall)
    try:
        err = energy_error(wall, 0.1 * dtc, 50 * dtc, 100_000, 50, precision="f32")
    finally:
        runtime.init("cpu", "f64")
    assert err.max() < 1e-3
    first, last = quarters(err)
    assert last <= 1.2 * first + 1e-5        # round-off floor of f32


def test_energy_spheres_no_drift():
    m = build_hex_circle(0.8, 0.1, density=1800.0, k=7e5, h=3e5)
    runtime.init("cpu", "f64")
    dtc = assemble.dt_crit(m)
    err = energy_error(m, 0.1 * dtc, 5 * dtc, 40_000, 50)
    first, last = quarters(err)
    assert 0 < first < 1e-2 and last <= 1.2 * first
