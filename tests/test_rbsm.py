"""The Taichi RBSM kernels against the scipy.sparse reference path, and their physics."""
import math

import numpy as np
import pytest

from tibrick.operators import assemble, contact
from tibrick.operators.rbsm import omega_spin, pair_operators
from tibrick import runtime
from tibrick.geometry.builder import build_hex_circle, build_wall
from tibrick.errors import InputError, NumericalError
from tibrick.sim.excite import Pulse, pulse, pulse_velocity, release_state

A = (0.03, 0.015, 0.02)
BRICK = dict(a=A, density=1850.0, k=5.12e11, h=2.22e11)


@pytest.fixture(autouse=True)
def f64():
    runtime.init("cpu", "f64")


def rbsm(*args, **kw):
    from tibrick.sim import rbsm_simulation as RBSM

    return RBSM(*args, **kw)


@pytest.fixture(scope="module")
def wall_fixed():
    return build_wall("running_bond", 7, 6, fixed=dict(bottom=True, right=True), **BRICK)


@pytest.fixture(scope="module")
def wall_free():
    return build_wall("running_bond", 9, 8, **BRICK)


@pytest.fixture(scope="module")
def spheres():
    return build_hex_circle(1.2, 0.1, density=1800.0, k=7e5, h=3e5)


def random_u(model, seed=0, scale=1e-5):
    rng = np.random.default_rng(seed)
    u = scale * rng.standard_normal((model.n_bodies, 3))
    u[:, 2] /= model.scale          # rotations of the same order as u / size
    return u


def potential_numpy(model, u):
    """1/2 sum over contacts of q.P.q, contact by contact (an independent path)."""
    ops = pair_operators(model, model.k, model.h)
    return sum(contact.energy(ops[t], u[a], u[b])
               for a, b, t in zip(model.contact_a, model.contact_b, model.contact_type))


# ---------------------------------------------------------------------------- forces
@pytest.mark.parametrize("name", ["wall_fixed", "wall_free", "spheres"])
@pytest.mark.parametrize("fast", [True, False])
def test_forces_equal_sparse_product(name, fast, request):
    m = request.getfixturevalue(name)
    sim = rbsm(m, 1e-7, fast=fast)
    k = assemble.stiffness_matrix(m)
    for seed in range(3):
        u = random_u(m, seed)
        ref = -(k @ u.reshape(-1)).reshape(-1, 3)
        got = sim.forces(u)
        assert np.linalg.norm(got - ref) <= 1e-12 * np.linalg.norm(ref)


@pytest.mark.parametrize("name", ["wall_fixed", "spheres"])
def test_forces_are_minus_energy_gradient(name, request):
    """f = -dV/du by central differences of the kernel's potential at random states."""
    m = request.getfixturevalue(name)
    sim = rbsm(m, 1e-7)
    free = np.flatnonzero(~m.fixed)
    rng = np.random.default_rng(5)
    for seed in range(2):
        u = random_u(m, seed)
        u[m.fixed] = 0.0
        f = sim.forces(u)

        def pot(uu):
            sim.set_state(uu)
            return sim.energy()["potential"]

        sim.set_state(u)
        np.testing.assert_allclose(sim.energy()["potential"], potential_numpy(m, u), rtol=1e-12)
        # random directions over the free DOFs, and single DOFs
        for _ in range(3):
            d = np.zeros_like(u)
            d[free] = rng.standard_normal((len(free), 3)) * np.abs(u[free]).mean(axis=0)
            h = 1e-3
            fd = (pot(u + h * d) - pot(u - h * d)) / (2 * h)
            np.testing.assert_allclose(-fd, np.sum(f * d), rtol=1e-7)
        for i in rng.choice(free, 4, replace=False):
            for k in range(3):
                d = np.zeros_like(u)
                d[i, k] = 1e-3 * abs(u[i, k]) + 1e-12
                fd = (pot(u + d) - pot(u - d)) / (2 * d[i, k])
                assert abs(-fd - f[i, k]) <= 1e-7 * np.abs(f).max()


@pytest.mark.parametrize("name", ["wall_free", "spheres"])
def test_free_body_forces_balance(name, request):
    """No external load: sum f = 0 and sum (x x f + m) = 0 (linear theory, about the origin)."""
    m = request.getfixturevalue(name)
    sim = rbsm(m, 1e-7)
    for seed in range(3):
        f = sim.forces(random_u(m, seed))
        scale = np.abs(f[:, :2]).sum()
        np.testing.assert_allclose(f[:, :2].sum(axis=0), 0.0, atol=1e-12 * scale)
        moment = m.x[:, 0] * f[:, 1] - m.x[:, 1] * f[:, 0] + f[:, 2]
        mscale = (np.abs(m.x[:, 0] * f[:, 1]) + np.abs(m.x[:, 1] * f[:, 0]) + np.abs(f[:, 2])).sum()
        assert abs(moment.sum()) <= 1e-12 * mscale


def test_layouts_and_kernels_agree(wall_fixed):
    """AoS, SoA, vec and lanes layouts, serial and parallel kernels, fast path on and
    off: the same trajectory."""
    m = wall_fixed
    u0 = random_u(m, 3)
    ref = None
    for layout, serial, fast in [("aos", True, True), ("soa", False, True), ("vec", True, False),
                                 ("lanes", False, True), ("lanes", True, False)]:
        sim = rbsm(m, 2e-7, layout=layout, serial=serial, fast=fast, block=2,
                   pulses=[Pulse.at(m, "center", "u1", 1e-4, 2e5)])
        sim.set_state(u0)
        sim.advance(37)
        u, v = sim.snapshot()
        if ref is None:
            ref = (u, v)
        else:
            np.testing.assert_allclose(u, ref[0], rtol=0, atol=1e-13 * np.abs(ref[0]).max())
            np.testing.assert_allclose(v, ref[1], rtol=0, atol=1e-13 * np.abs(ref[1]).max())


def test_fast_path_matches_tables_with_damping():
    """The compiled-in operators (springs and dashpots) give the table path's trajectory."""
    m = build_wall("running_bond", 16, 14, fixed=dict(top=True), **BRICK)
    damp = dict(mortar_d=3e6, mortar_dbar=1e6, rotational_zeta=0.03)
    u0, out = random_u(m, 7), []
    for fast in (True, False):
        sim = rbsm(m, 2e-7, fast=fast, damping=damp)
        assert sim.has_fast == fast
        sim.set_state(u0)
        sim.advance(40)
        out.append((sim.snapshot(), sim.energy()))
    (u1, v1), e1 = out[0]
    (u2, v2), e2 = out[1]
    np.testing.assert_allclose(u1, u2, rtol=0, atol=1e-13 * np.abs(u2).max())
    np.testing.assert_allclose(v1, v2, rtol=0, atol=1e-13 * np.abs(v2).max())
    assert e1["dissipated_dashpot"] == pytest.approx(e2["dissipated_dashpot"], rel=1e-12)
    assert e1["dissipated_rotational"] == pytest.approx(e2["dissipated_rotational"], rel=1e-12)


# ---------------------------------------------------------------------------- time stepping
def reference_leapfrog(m, dt, u0, v0, n, d=0.0, dbar=0.0, zeta=0.0, pulses=()):
    """The documented scheme with scipy.sparse K and C: the integrator's spec."""
    k = assemble.stiffness_matrix(m)
    cd = assemble.damping_matrix(m, d, dbar)
    mv = assemble.mass_vector(m)
    free = np.repeat(~m.fixed, 3)
    beta = np.zeros(m.n_dof)
    if zeta:
        beta[2::3] = zeta * omega_spin(m) * dt
    u = np.where(free, u0.reshape(-1), 0.0)
    v = np.where(free, v0.reshape(-1), 0.0)
    pd = [(3 * p.body + p.dof, p) for p in pulses]

    def acc(u, w):
        return np.where(free, (-(k @ u) - cd @ w) / mv, 0.0)

    for i, p in pd:
        u[i] = p.value(0.0)
    w = v - 0.5 * dt * (acc(u, v) - 2 * beta / dt * v)
    for i, p in pd:
        w[i] = (p.value(0.0) - p.value(-dt)) / dt
    for s in range(n):
        a = acc(u, w)
        wn = w + dt * a
        wn = np.where(beta > 0, (w * (1 - beta) + dt * a) / (1 + beta), wn)
        u = u + dt * wn
        w = wn
        t = (s + 1) * dt
        for i, p in pd:
            u[i] = p.value(t)
            w[i] = (p.value(t) - p.value(t - dt)) / dt
    return u.reshape(-1, 3)


@pytest.mark.parametrize("damp,serial", [(dict(), False), (dict(mortar_d=3e6, mortar_dbar=1e6), True),
                                         (dict(rotational_zeta=0.05), True),
                                         (dict(rotational_zeta=0.02, mortar_d=2e6), True)])
def test_integrator_matches_reference(wall_fixed, damp, serial):
    m = wall_fixed
    dt = 0.5 * assemble.dt_crit(m)
    p = Pulse.at(m, "center", "u2", 1e-4, 0.05 * 4 * math.pi / dt)   # ~20 steps long
    u0 = random_u(m, 1)
    v0 = random_u(m, 2) * 1e3
    sim = rbsm(m, dt, pulses=[p], damping=damp or None, serial=serial, block=2)
    sim.set_state(u0, v0)
    sim.advance(51)
    ref = reference_leapfrog(m, dt, u0, v0, 51, damp.get("mortar_d", 0.0),
                             damp.get("mortar_dbar", 0.0), damp.get("rotational_zeta", 0.0), [p])
    got = sim.displacements()
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-11 * np.abs(ref).max())


def test_pulse_and_fixed_bodies(wall_fixed):
    m = wall_fixed
    dt = 0.5 * assemble.dt_crit(m)
    p = Pulse.at(m, "center", "theta3", 1e-3, 4 * math.pi / (100 * dt))   # 100 steps long
    sim = rbsm(m, dt, pulses=[p])
    sim.set_state()
    for n in (13, 37, 50, 60):
        sim.advance(n)
        u, v = sim.snapshot()
        assert np.all(u[m.fixed] == 0) and np.all(v[m.fixed] == 0)
        np.testing.assert_allclose(u[p.body, 2], pulse(sim.t, 1e-3, p.omega), rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(v[p.body, 2], pulse_velocity(sim.t, 1e-3, p.omega),
                                   rtol=1e-12, atol=1e-18)
    assert sim.t > p.t_end and u[p.body, 2] == 0.0
    assert np.abs(u[:, :2]).max() > 0        # the wave left the body


def test_momentum_conserved_free_wall(wall_free):
    m = wall_free
    dt = 0.5 * assemble.dt_crit(m)
    sim = rbsm(m, dt)
    rng = np.random.default_rng(0)
    sim.set_state(random_u(m, 0), rng.standard_normal((m.n_bodies, 3)) * [1e-2, 1e-2, 1.0])
    e0 = sim.energy()
    sim.advance(500)
    e1 = sim.energy()
    p_scale = np.abs(m.mass[:, None] * sim.snapshot()[1][:, :2]).sum()
    np.testing.assert_allclose(e1["momentum"], e0["momentum"], atol=1e-12 * p_scale)
    assert abs(e1["angular_momentum"] - e0["angular_momentum"]) <= 1e-12 * p_scale * np.abs(m.x).max()


def test_symmetric_wall_mirror_response():
    """A u2 pulse at the centre of a mirror-symmetric wall: u1 and theta3 odd, u2 even in x."""
    m = build_wall("running_bond", 12, 7, **BRICK)
    mirror = np.array([m.nearest_body((-x, y)) for x, y in m.x])
    np.testing.assert_allclose(m.x[mirror], m.x * [-1, 1], atol=1e-12)
    dt = 0.8 * assemble.dt_crit(m)
    p = Pulse.at(m, "center", "u2", 1e-3, 4 * math.pi / (60 * dt))
    sim = rbsm(m, dt, pulses=[p])
    sim.set_state()
    sim.advance(300)
    u, v = sim.snapshot()
    scale = np.abs(u).max(axis=0)
    assert scale[0] > 1e-3 * scale[1]           # u1 is not trivially zero
    np.testing.assert_allclose(u[mirror, 0], -u[:, 0], rtol=0, atol=1e-12 * scale[0])
    np.testing.assert_allclose(u[mirror, 1], u[:, 1], rtol=0, atol=1e-12 * scale[1])
    np.testing.assert_allclose(u[mirror, 2], -u[:, 2], rtol=0, atol=1e-12 * scale[2])


# ---------------------------------------------------------------------------- stability
@pytest.fixture(scope="module")
def wall_hard():
    return build_wall("running_bond", 10, 9, fixed=dict(bottom=True), **BRICK)


def test_dt_crit_matches_dense_eigen():
    m = build_wall("running_bond", 14, 12, fixed=dict(left=True), **BRICK)   # Lanczos path
    import scipy.sparse as sp

    free = m.free_dofs()
    s = 1 / np.sqrt(m.mass_vector()[free])
    a = (sp.diags(s) @ assemble.stiffness_matrix(m)[free][:, free] @ sp.diags(s)).toarray()
    ref = 2 / math.sqrt(np.linalg.eigvalsh(a).max())
    assert abs(assemble.dt_crit(m) / ref - 1) < 1e-8


@pytest.mark.parametrize("factor,stable", [(0.995, True), (1.005, False)])
def test_dt_crit_is_the_stability_limit(wall_hard, factor, stable):
    m = wall_hard
    dtc = assemble.dt_crit(m)
    sim = rbsm(m, factor * dtc, allow_unstable=True)
    u0 = random_u(m, 0)
    sim.set_state(u0)
    e0 = sim.energy()["total"]
    if stable:
        for _ in range(20):
            sim.advance(1000)
        assert np.abs(sim.displacements()).max() < 100 * np.abs(u0).max()
        assert sim.energy()["total"] < 10 * e0
    else:
        with pytest.raises(NumericalError) as err:
            for _ in range(20):
                sim.advance(1000)
        msg = str(err.value)
        assert f"dt = {factor * dtc:.6g}" in msg and f"dt_crit = {dtc:.6g}" in msg


def test_dt_above_dt_crit_refused(wall_hard):
    dtc = assemble.dt_crit(wall_hard)
    with pytest.raises(NumericalError, match="dt_crit"):
        rbsm(wall_hard, 1.01 * dtc, dt_crit=dtc)
    rbsm(wall_hard, 0.99 * dtc, dt_crit=dtc)


# ---------------------------------------------------------------------------- damping
@pytest.mark.parametrize("damp,key", [(dict(rotational_zeta=0.05), "dissipated_rotational"),
                                      (dict(mortar_d=4e6, mortar_dbar=2e6), "dissipated_dashpot")])
def test_damping_dissipates_and_balances(wall_fixed, damp, key):
    m = wall_fixed
    dt = 0.1 * assemble.dt_crit(m)
    sim = rbsm(m, dt, damping=damp)
    sim.set_state(random_u(m, 4))
    e0 = sim.energy()
    sim.advance(3000)
    e1 = sim.energy()
    assert e1["total"] < 0.9 * e0["total"]
    assert e1[key] > 0.05 * e0["total"] and e1["dissipated"] == pytest.approx(e1[key])
    assert abs(e1["balance"] / e0["balance"] - 1) < 1e-2


def test_omega_spin_eq_4_23():
    m = build_wall("running_bond", 3, 3, **BRICK)
    a1, a2, _ = A
    k, h, rho = BRICK["k"], BRICK["h"], BRICK["density"]
    ref = math.sqrt((3 * k * a1 ** 2 + 12 * h * a1 * a2 + 12 * h * a2 ** 2) / (2 * rho * a1 ** 2 * a2 + 2 * rho * a2 ** 3))
    assert omega_spin(m) == pytest.approx(ref, rel=1e-12)


# ---------------------------------------------------------------------------- static solve
def test_static_solve_and_release(wall_fixed):
    m = wall_fixed
    u = release_state(m, "top", (9000.0, -500.0))
    sim = rbsm(m, 1e-7)
    f = sim.forces(u)
    from tibrick.sim.excite import edge_load

    load = edge_load(m, "top", (9000.0, -500.0))
    free = ~m.fixed
    np.testing.assert_allclose(f[free] + load[free], 0.0, atol=1e-9 * np.abs(load).max())
    assert np.all(u[m.fixed] == 0)
    np.testing.assert_allclose(load[:, 0].sum(), 9000.0)


def test_static_solve_singular_raises(wall_free):
    with pytest.raises(InputError, match="fixed edge"):
        assemble.static_solve(wall_free, np.ones((wall_free.n_bodies, 3)))


# ---------------------------------------------------------------------------- runtime
def test_runtime_reinit_makes_old_sims_stale(wall_free):
    s = runtime.init("cpu", "f64")
    assert runtime.init("cpu", "f64") == s          # idempotent
    g = runtime.generation()
    sim = rbsm(wall_free, 1e-7)
    runtime.init("cpu", "f32")
    assert runtime.generation() == g + 1 and runtime.precision() == "f32"
    with pytest.raises(RuntimeError, match="re-initialised"):
        sim.energy()
    runtime.init("cpu", "f64")
    with pytest.raises(InputError):
        runtime.init("tpu", "f64")


def test_f32_forces(wall_fixed, spheres):
    runtime.init("cpu", "f32")
    try:
        for m in (wall_fixed, spheres):
            sim = rbsm(m, 1e-7)
            assert sim.ft == runtime.float_type()
            u = random_u(m, 0)
            ref = -(assemble.stiffness_matrix(m) @ u.reshape(-1)).reshape(-1, 3)
            got = sim.forces(u)
            assert np.linalg.norm(got - ref) <= 1e-5 * np.linalg.norm(ref)
    finally:
        runtime.init("cpu", "f64")


# ---------------------------------------------------------------------------- wave speed
def test_vertical_p_wave_speed():
    """A plane u2 wave (Gaussian, released from rest) travels up at sqrt(2 k a2 / rho)
    (thesis Table 4.1, 90 degrees: 2881 m/s)."""
    ny = 360
    m = build_wall("running_bond", 4, ny, **BRICK)
    c_ref = math.sqrt(2 * BRICK["k"] * A[1] / BRICK["density"])
    assert c_ref == pytest.approx(2881, abs=1)
    y = m.x[:, 1]
    sigma = 0.25
    y0 = y.min() + 0.25 * (y.max() - y.min())
    u0 = np.zeros((m.n_bodies, 3))
    u0[:, 1] = 1e-4 * np.exp(-0.5 * ((y - y0) / sigma) ** 2)
    dt = 0.5 * assemble.dt_crit(m)
    sim = rbsm(m, dt)
    sim.set_state(u0)
    course = m.meta["course"]
    yc = (2 * np.arange(ny) + 1) * A[1] - m.origin[1]

    def crest():
        u2 = np.bincount(course, weights=sim.displacements()[:, 1]) / np.bincount(course)
        upper = yc > y0
        j = np.flatnonzero(upper)[np.argmax(u2[upper])]
        a, b, c = u2[j - 1], u2[j], u2[j + 1]
        return yc[j] + A[1] * (a - c) / (a - 2 * b + c)        # parabola through 3 courses

    steps = int(round(0.8e-3 / dt))
    sim.advance(steps)
    y1, t1 = crest(), sim.t
    sim.advance(steps)
    y2, t2 = crest(), sim.t
    speed = (y2 - y1) / (t2 - t1)
    assert speed == pytest.approx(c_ref, rel=0.02)
    assert speed == pytest.approx(c_ref, rel=2e-3)       # what it actually achieves


def test_point_source_p_wave_crest():
    """Thesis sec. 4.4.1: a vertical pulse (A = 2 mm, omega = 1.57e4 rad/s, dt = 1 us) at
    the centre; the p-wave crest along the vertical axis moves at sqrt(2 k a2 / rho)."""
    m = build_wall("running_bond", 80, 263, **BRICK)       # 4.8 m x 7.9 m; middle course odd
    c_ref = math.sqrt(2 * BRICK["k"] * A[1] / BRICK["density"])
    p = Pulse.at(m, "center", "u2", 0.002, 1.57e4)
    assert np.allclose(m.x[p.body], 0.0)
    dt = 1e-6
    sim = rbsm(m, dt, pulses=[p], dt_crit=assemble.dt_crit(m))
    sim.set_state()
    axis = np.flatnonzero(np.abs(m.x[:, 0]) < 1e-9)
    axis = axis[np.argsort(m.x[axis, 1])]
    y = m.x[axis, 1]

    def crest():
        u2 = sim.displacements()[axis, 1]
        up = np.flatnonzero(y > 0.3)
        j = up[np.argmax(u2[up])]
        a, b, c = u2[j - 1], u2[j], u2[j + 1]
        return y[j] + 0.5 * (y[j + 1] - y[j - 1]) * (a - c) / (2 * (a - 2 * b + c))

    sim.advance(800)
    y1, t1 = crest(), sim.t
    sim.advance(500)
    y2, t2 = crest(), sim.t
    assert (y2 - y1) / (t2 - t1) == pytest.approx(c_ref, rel=0.02)
