"""The door for a new discretisation: force terms the integrator has never seen.

Test-only terms defined here, a linear spring and a dashpot from every body to the
ground, are added to the RBSM system without editing the integrator, the energy
accounting or the sampling, and checked against analytic solutions, the
scipy.sparse reference path and the energy balance.
"""
import math

import numpy as np
import pytest
import scipy.sparse as sp
import taichi as ti

from tibrick import runtime
from tibrick.geometry.builder import build_wall
from tibrick.operators import assemble
from tibrick.operators.blocksparse import from_pairs
from tibrick.sim import Integrator, System
from tibrick.sim.excite import Pulse
from tibrick.sim.sampling import DeviceSampler
from tibrick.sim.system import rbsm_terms
from tibrick.sim.terms import BlockSparseTerm

BRICK = dict(a=(0.03, 0.015, 0.02), density=1850.0, k=5.12e11, h=2.22e11)
TOL = {"f64": 1e-12, "f32": 2e-5}


@ti.data_oriented
class GroundSpring:
    """f_i = -kg (u1, u2, 0)_i per unit mass of body i: kg m_i on the translations."""

    kind = "stiffness"

    def __init__(self, model, rate2: float, name: str = "ground"):
        self.model, self.rate2, self.name = model, float(rate2), name

    def setup(self, ctx):
        self.kg = ti.field(ctx.ft, shape=ctx.n)
        self.kg.from_numpy((self.rate2 * self.model.mass).astype(ctx.npf))

    def matrix(self):
        d = np.zeros((self.model.n_bodies, 3))
        d[:, :2] = (self.rate2 * self.model.mass)[:, None]
        return sp.diags(d.reshape(-1)).tocsr()

    @ti.func
    def force(self, i, c, src: ti.template(), p):
        u = src[i, p]
        return -self.kg[i] * ti.Vector([u[0], u[1], 0.0])


@ti.data_oriented
class GroundDashpot(GroundSpring):
    """f_i = -cg m_i w_i on the translations (explicit, on the lagged velocity)."""

    kind = "damping"


@pytest.fixture(params=["f64", "f32"])
def precision(request):
    runtime.init("cpu", request.param)
    return request.param


@pytest.fixture(scope="module")
def wall():
    return build_wall("running_bond", 9, 8, fixed=dict(bottom=True), **BRICK)


def test_extra_term_forces_equal_the_scipy_sum(wall, precision):
    ground = GroundSpring(wall, 4.0e8)
    system = System(wall, rbsm_terms(wall) + (ground,))
    sim = Integrator(system, 1e-7)
    rng = np.random.default_rng(1)
    u = 1e-5 * rng.standard_normal((wall.n_bodies, 3))
    u[:, 2] /= 0.03
    ref = -(system.stiffness_matrix() @ u.reshape(-1)).reshape(-1, 3)
    ref_springs = -(assemble.stiffness_matrix(wall) @ u.reshape(-1)).reshape(-1, 3)
    np.testing.assert_allclose(ref, ref_springs - ground.matrix().diagonal().reshape(-1, 3) * u, rtol=1e-12)
    got = sim.forces(u)
    assert np.abs(got - ref).max() <= TOL[precision] * np.abs(ref).max()


def test_rigid_translation_oscillates_at_the_ground_frequency(precision):
    """Springs see no rigid translation, so a uniformly displaced free wall on ground
    springs oscillates as one mass: u(t) = u0 cos(w_num t), w_num = 2/dt asin(w dt/2)."""
    m = build_wall("running_bond", 8, 6, **BRICK)
    w = 2.0e4
    dt = 2.0e-6
    sim = Integrator(System(m, rbsm_terms(m) + (GroundSpring(m, w * w),)), dt)
    u0 = np.tile([1e-4, -5e-5, 0.0], (m.n_bodies, 1))
    sim.set_state(u0)
    n = 400
    sim.advance(n)
    wn = 2.0 / dt * math.asin(w * dt / 2.0)
    want = u0 * math.cos(wn * n * dt)
    # Verlet's start: v0 = 0 at t = 0 gives exactly cos(wn t) for the leapfrog pair
    tol = TOL[precision] * 100 if precision == "f32" else 1e-9
    assert np.abs(sim.displacements() - want).max() <= tol * 1e-4
    e = sim.energy()
    e_pot = 0.5 * w * w * m.mass.sum() * float((want[0, :2] ** 2).sum())
    assert e["potential"] == pytest.approx(e_pot, rel=1e-3 if precision == "f32" else 1e-9)


def test_extra_terms_energy_and_dissipation_are_accounted(wall, precision):
    """Springs + a ground spring + a ground dashpot: the balance total + dissipated stays
    at the initial energy; the dashpot's share is reported under its own name."""
    dt = 2.0e-7
    terms = rbsm_terms(wall) + (GroundSpring(wall, 1e9), GroundDashpot(wall, 2e3, name="ground_dashpot"))
    sim = Integrator(System(wall, terms), dt)
    rng = np.random.default_rng(2)
    u = 1e-6 * rng.standard_normal((wall.n_bodies, 3))
    u[:, 2] /= 0.03
    sim.set_state(u)
    e0 = sim.energy()
    assert e0["dissipated"] == 0.0 and "dissipated_ground_dashpot" in e0
    for _ in range(5):
        sim.advance(200)
    e = sim.energy()
    assert e["dissipated_ground_dashpot"] > 0.1 * e0["total"]
    assert e["dissipated"] == e["dissipated_ground_dashpot"]
    assert e["balance"] == pytest.approx(e0["total"], rel=2e-3)


def test_extra_term_matches_a_scipy_leapfrog(wall):
    """The integrator's scheme with the scipy matrices of the same terms, step by step."""
    runtime.init("cpu", "f64")
    ground = GroundSpring(wall, 3e9)
    pulse = Pulse(body=int(np.flatnonzero(~wall.fixed)[-1]), dof=1, amplitude=1e-5, omega=2e5)
    system = System(wall, rbsm_terms(wall) + (ground,), pulses=[pulse])
    dt = 0.5 * system.dt_crit()
    sim = Integrator(system, dt)
    sim.set_state()
    k = system.stiffness_matrix()
    minv = 1.0 / wall.mass_vector()
    free = np.repeat(~wall.fixed, 3)
    pd = 3 * pulse.body + pulse.dof
    u = np.zeros(wall.n_dof)
    w = np.zeros(wall.n_dof)
    w[pd] = (pulse.value(0.0) - pulse.value(-dt)) / dt
    n = 300
    for s in range(n):
        t1 = (s + 1) * dt
        w = np.where(free, w + dt * minv * -(k @ u), 0.0)
        w[pd] = (pulse.value(t1) - pulse.value(t1 - dt)) / dt
        u = np.where(free, u + dt * w, 0.0)
        u[pd] = pulse.value(t1)
    sim.advance(n)
    got = sim.displacements().reshape(-1)
    assert np.abs(got - u).max() <= 1e-10 * np.abs(u).max()


def test_dt_crit_of_a_system_includes_its_extra_terms(wall):
    runtime.init("cpu", "f64")
    base = System(wall, rbsm_terms(wall))
    stiff = System(wall, rbsm_terms(wall) + (GroundSpring(wall, 1e12),))
    free = wall.free_dofs()
    for system in (base, stiff):
        k = system.stiffness_matrix().toarray()[np.ix_(free, free)]
        s = 1.0 / np.sqrt(wall.mass_vector()[free])
        lam = np.linalg.eigvalsh(s[:, None] * k * s[None, :]).max()
        assert system.dt_crit() == pytest.approx(2.0 / math.sqrt(lam), rel=1e-9)
    assert stiff.dt_crit() < base.dt_crit()


def test_sampling_reads_any_system_state(wall):
    """The device sampler = the host product W @ u, on a system with an extra term."""
    runtime.init("cpu", "f64")
    sim = Integrator(System(wall, rbsm_terms(wall) + (GroundSpring(wall, 1e9),)), 1e-7)
    rng = np.random.default_rng(3)
    sim.set_state(1e-6 * rng.standard_normal((wall.n_bodies, 3)))
    wts = sp.random(5, wall.n_bodies, density=0.3, random_state=4, format="csr")
    smp = DeviceSampler(wts, 2)
    want = []
    for _ in range(2):
        sim.advance(7)
        smp.sample(sim.state)
        want.append(wts @ sim.displacements())
    np.testing.assert_allclose(smp.to_numpy(), np.array(want), rtol=1e-12, atol=1e-24)
    with pytest.raises(IndexError):
        smp.sample(sim.state)



def _short_rows(n_bodies, lengths, seed):
    """A CSR matrix of one row per length, each of that many distinct bodies."""
    rng = np.random.default_rng(seed)
    rows, cols = [], []
    for r, m in enumerate(lengths):
        rows += [r] * m
        cols += list(rng.choice(n_bodies, m, replace=False))
    return sp.csr_matrix((rng.uniform(0.1, 1.0, len(cols)), (rows, cols)), shape=(len(lengths), n_bodies))


def test_row_width_is_the_rows_most_entries_up_to_the_unroll():
    from tibrick.sim.sampling import ROW_UNROLL, row_width

    assert row_width(np.array([0, 1, 3, 3, 7])) == 4
    assert row_width(np.cumsum([0] + [1] * 5 + [ROW_UNROLL])) == ROW_UNROLL
    assert row_width(np.cumsum([0, 2, ROW_UNROLL + 1])) == 0              # a longer row: the loop
    assert row_width(np.array([0])) == 0


@pytest.mark.parametrize("layout", ["aos", "lanes"])
@pytest.mark.parametrize("lengths", [(1, 2, 3, 4, 5, 6, 7, 8), (3, 1, 9, 2)])
def test_short_rows_sum_as_the_host_product_in_every_launch(precision, lengths, layout):
    """Rows of at most ROW_UNROLL entries are summed by straight-line code
    (sampling.row_sum, width > 0), longer ones by a loop (width 0): W @ u either way; the
    same bits in the strips' own gather and in the probes' launch (also=), and, for short
    rows, in the energy step (attach_samples) too, on both layouts."""
    from tibrick.sim.sampling import ROW_UNROLL

    m = build_wall("running_bond", 40, 30, **BRICK)
    sim = Integrator(System(m, rbsm_terms(m)), 1e-7, serial=False, layout=layout)
    rng = np.random.default_rng(8)
    sim.set_state(1e-6 * rng.standard_normal((m.n_bodies, 3)))
    sw = _short_rows(m.n_bodies, lengths, 9)
    pw = sp.csr_matrix((np.ones(1), ([0], [5])), shape=(1, m.n_bodies))
    alone, beside, stepped = DeviceSampler(sw, 2), DeviceSampler(sw, 2), DeviceSampler(sw, 2)
    probes, probes2 = DeviceSampler(pw, 2, accelerations=True), DeviceSampler(pw, 2, accelerations=True)
    assert alone.width == (max(lengths) if max(lengths) <= ROW_UNROLL else 0)
    sim.attach_samples(probes2, stepped)
    want = []
    for _ in range(2):
        sim.advance(3)
        want.append(sw @ sim.displacements())
        alone.sample(sim.state)
        probes.sample(sim.state, sim, also=beside)
        sim.advance(1, energy=True, sample=probes2.reserve(stepped))
        sim.advance(2)
    np.testing.assert_allclose(alone.to_numpy(), np.array(want), rtol=TOL[precision], atol=1e-30)
    np.testing.assert_array_equal(beside.to_numpy(), alone.to_numpy())
    if alone.width:
        np.testing.assert_array_equal(stepped.to_numpy(), alone.to_numpy())
    else:                   # the loop: LLVM vectorises it otherwise in the energy step's kernel
        np.testing.assert_allclose(stepped.to_numpy(), alone.to_numpy(), rtol=TOL[precision], atol=1e-30)


def test_strips_sampled_beside_the_probes_in_their_launch(wall):
    """``DeviceSampler.sample(..., also=)``: the strips' rows gathered in the probes' launch
    are the host product W @ u, the probes' u and a_n are those sampled alone, a sample
    not due is not recorded, and the strips' own kernel is not launched."""
    runtime.init("cpu", "f64")
    sim = Integrator(System(wall, rbsm_terms(wall)), 1e-7)
    rng = np.random.default_rng(6)
    sim.set_state(1e-6 * rng.standard_normal((wall.n_bodies, 3)))
    pw = sp.csr_matrix((np.ones(2), ([0, 1], [3, 11])), shape=(2, wall.n_bodies))
    sw = sp.random(4, wall.n_bodies, density=0.2, random_state=7, format="csr")
    probes, alone, strips = DeviceSampler(pw, 3, accelerations=True), DeviceSampler(pw, 3, accelerations=True), \
        DeviceSampler(sw, 3)
    launched = []
    strips._gather = lambda *a: launched.append(a)
    want = []
    for due in (True, False, True):
        sim.advance(5)
        probes.sample(sim.state, sim, also=strips, also_due=due)
        alone.sample(sim.state, sim)
        if due:
            want.append(sw @ sim.displacements())
    assert not launched and strips.count == 2 and probes.count == 3
    np.testing.assert_allclose(strips.to_numpy(), np.array(want), rtol=1e-12, atol=1e-24)
    np.testing.assert_array_equal(probes.to_numpy(), alone.to_numpy())
    np.testing.assert_array_equal(probes.accelerations(), alone.accelerations())
    with pytest.raises(ValueError):
        strips.sample(sim.state, sim, also=probes)        # also: beside a sampler of accelerations
    with pytest.raises(IndexError):
        probes.sample(sim.state, sim, also=strips)        # (full)


def _same_energies(a, b):
    """The same energies to round-off (another kernel: on "lanes" LLVM packs them otherwise)."""
    scale = max(abs(a["total"]), abs(a["potential"]), 1e-300)
    for k in ("kinetic_u", "kinetic_theta", "potential", "total", "dissipated", "angular_momentum"):
        assert a[k] == pytest.approx(b[k], rel=1e-12, abs=1e-12 * scale), k


@pytest.mark.parametrize("layout", ["aos", "lanes"])
def test_samples_taken_in_the_energy_steps_launch(layout):
    """``Integrator.attach_samples`` and ``advance(..., energy=True, sample=)`` /
    ``energy(sample=)``: the probes' u and a_n and the strips' u of the starting step, in
    the energy step's launch, equal those of their own launch (to round-off: another
    kernel), a reserved row not taken yet holds nothing, and the per-probe kernel is
    never launched; the energies are the same."""
    runtime.init("cpu", "f64")
    m = build_wall("running_bond", 40, 30, **BRICK)
    rng = np.random.default_rng(9)
    u0 = 1e-6 * rng.standard_normal((m.n_bodies, 3))
    pw = sp.csr_matrix((np.ones(2), ([0, 1], [3, 611])), shape=(2, m.n_bodies))
    sw = sp.random(5, m.n_bodies, density=0.05, random_state=4, format="csr")
    fused = Integrator(System(m, rbsm_terms(m)), 1e-7, serial=False, layout=layout)
    alone = Integrator(System(m, rbsm_terms(m)), 1e-7, serial=False, layout=layout)
    probes, strips = DeviceSampler(pw, 4, accelerations=True), DeviceSampler(sw, 4)
    p_ref, s_ref = DeviceSampler(pw, 4, accelerations=True), DeviceSampler(sw, 4)
    fused.attach_samples(probes, strips)
    for sim in (fused, alone):
        sim.set_state(u0)
        sim.warm_up()
    launched = []
    fused._k_accel_rows = lambda *a: launched.append(a)
    for due in (True, False, True):
        rows = probes.reserve(also=strips, also_due=due)
        assert not np.any(rows[0]) and not np.any(rows[1])
        fused.advance(7, energy=True, sample=rows)
        p_ref.sample(alone.state, alone, also=s_ref, also_due=due)
        alone.advance(7, energy=True)
        _same_energies(fused.energy_before(), alone.energy_before())
    e = fused.energy(sample=probes.reserve(also=strips))
    p_ref.sample(alone.state, alone, also=s_ref)
    _same_energies(e, alone.energy())
    assert not launched and probes.count == p_ref.count == 4 and strips.count == s_ref.count == 3
    scale = np.abs(p_ref.accelerations()).max()
    np.testing.assert_allclose(probes.accelerations(), p_ref.accelerations(), rtol=1e-12, atol=1e-13 * scale)
    np.testing.assert_allclose(probes.to_numpy(), p_ref.to_numpy(), rtol=1e-12, atol=1e-24)
    np.testing.assert_allclose(strips.to_numpy(), s_ref.to_numpy(), rtol=1e-12, atol=1e-24)
    with pytest.raises(ValueError):
        fused.attach_samples(strips, probes)                # probes with accelerations, strips without
    with pytest.raises(ValueError):
        fused.advance(3, sample=DeviceSampler(pw, 1, accelerations=True).reserve())   # it needs the energy step


def test_block_sparse_operator_equals_its_scipy_form(wall):
    """from_pairs of the contact springs = the reference assembly contact by contact;
    matvec = the CSR product."""
    from tibrick.operators.rbsm import pair_operators, springs

    op = springs(wall)
    ref = assemble.stiffness_matrix(wall)
    assert abs(op.to_scipy() - ref).max() <= 1e-12 * abs(ref).max()
    q = np.random.default_rng(5).standard_normal((wall.n_bodies, 3))
    np.testing.assert_allclose(op.matvec(q).reshape(-1), ref @ q.reshape(-1), rtol=1e-10,
                               atol=1e-12 * abs(ref).max())
    # any number of slots: a body joined to many others
    n = 9
    a = np.zeros(n - 1, np.int64)
    b = np.arange(1, n)
    many = from_pairs(n, a, b, np.zeros(n - 1, np.int64), pair_operators(wall, wall.k, wall.h)[:1])
    assert many.ns == n - 1 and many.to_scipy().shape == (3 * n, 3 * n)
    term = BlockSparseTerm(many)
    runtime.init("cpu", "f64")
    sim = Integrator(System(build_wall("stack_bond", 3, 3, **BRICK), (term,)), 1e-7)
    q = np.random.default_rng(6).standard_normal((n, 3))
    np.testing.assert_allclose(sim.forces(q).reshape(-1), -(many.to_scipy() @ q.reshape(-1)),
                               rtol=1e-11, atol=1e-12 * abs(many.to_scipy()).max())


def test_block_sparse_operator_kept_between_runs_is_the_built_one(wall, tmp_path, monkeypatch):
    """from_pairs' disk cache: a second call loads what the first built (the same arrays
    and dtypes), and other operators or pairs do not hit it."""
    from tibrick import diskcache
    from tibrick.operators import blocksparse
    from tibrick.operators.rbsm import pair_operators

    monkeypatch.setenv("TIBRICK_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(diskcache, "BODIES_MIN", 10)
    calls = []
    build = blocksparse._from_pairs
    monkeypatch.setattr(blocksparse, "_from_pairs", lambda *a: calls.append(1) or build(*a))
    n, a, b, t = wall.n_bodies, wall.contact_a, wall.contact_b, wall.contact_type
    ops = pair_operators(wall, wall.k, wall.h)
    first, second = from_pairs(n, a, b, t, ops), from_pairs(n, a, b, t, ops)
    assert len(calls) == 1 and len(list((tmp_path / "blocksparse").glob("*" + diskcache.ARRAYS_SUFFIX))) == 1
    for f in blocksparse.ARRAYS:
        x, y = getattr(first, f), getattr(second, f)
        assert np.array_equal(x, y) and x.dtype == y.dtype, f
    from_pairs(n, a, b, t, 2.0 * ops)
    from_pairs(n, b, a, t, ops)
    assert len(calls) == 3
    # the digest a caller holds (rbsm.contacts_digest) names the same entry as the arrays
    digest = blocksparse.pairs_digest(n, a, b, t)
    assert digest == blocksparse.pairs_digest(n, a.astype(np.int64), b.astype(np.int32), t.astype(np.int64))
    from_pairs(n, a, b, t, ops, digest=digest)
    assert len(calls) == 3
    assert digest != blocksparse.pairs_digest(n, b, a, t) != blocksparse.pairs_digest(n + 1, a, b, t)
    from tibrick.operators import rbsm
    assert rbsm.contacts_digest(wall) == digest


def test_springs_dt_crit_kept_between_runs_follows_masses_and_fixed_bodies(tmp_path, monkeypatch):
    """The springs' dt_crit in the disk cache is keyed by the contacts' digest, their
    operators, the masses and the fixed bodies: the same wall hits, a wall differing in
    any of them computes its own (and gets what a cold computation gives)."""
    from tibrick.sim.system import rbsm_system

    monkeypatch.setenv("TIBRICK_CACHE_DIR", str(tmp_path))
    calls = []
    real = assemble.dt_crit
    monkeypatch.setattr(assemble, "dt_crit", lambda *a, **k: calls.append(1) or real(*a, **k))

    def dtc(**kw):
        return rbsm_system(build_wall("running_bond", 9, 8, **{"fixed": dict(bottom=True), **BRICK, **kw})).dt_crit()

    first = dtc()
    assert dtc() == first and len(calls) == 1
    for kw in (dict(fixed=dict(top=True)), dict(density=2.0 * BRICK.get("density", 1850.0)),
               dict(k=3.0 * BRICK.get("k", 5.12e11))):
        n = len(calls)
        got = dtc(**kw)
        assert len(calls) == n + 1, kw
        monkeypatch.setenv("TIBRICK_CACHE_DIR", "off")
        assert got == dtc(**kw), kw
        monkeypatch.setenv("TIBRICK_CACHE_DIR", str(tmp_path))


def test_factorised_force_is_the_linear_form():
    """terms.factorise: the products shared by entries of equal magnitude give the linear
    form they replace (to round-off), every entry is used once, and a running-bond brick's
    six neighbours and diagonal (41 nonzeros) take 15 products."""
    from tibrick.sim.terms import factorise

    rng = np.random.default_rng(8)
    mags = [1.5, 2.25, 7.0]
    blocks = [[(r, k, float(rng.choice([-1, 1]) * rng.choice(mags))) for r in range(3) for k in range(3)
               if rng.random() < 0.7] for _ in range(6)]
    sums, rows = factorise(blocks)
    for _ in range(5):
        q = rng.standard_normal((len(blocks), 3))
        direct = [sum(v * q[b, k] for b, e in enumerate(blocks) for r2, k, v in e if r2 == r) for r in range(3)]
        S = [q[b0, k] + sum(sg * q[b, k] for b, sg in rest) for k, b0, rest in sums]
        fact = [sum(cf * S[j] for cf, j in rows[r]) for r in range(3)]
        np.testing.assert_allclose(fact, direct, rtol=1e-13, atol=1e-13)
    used = sorted((r, b, k) for r in range(3) for cf, j in rows[r]
                  for b, k in [(sums[j][1], sums[j][0])] + [(bb, sums[j][0]) for bb, _ in sums[j][2]])
    assert used == sorted((r, b, k) for b, e in enumerate(blocks) for r, k, _ in e)
    runtime.init("cpu", "f64")
    m = build_wall("running_bond", 40, 30, **BRICK)
    sim = Integrator(System(m, rbsm_terms(m)), 1e-7)
    t = sim.stiff[0]
    assert sum(map(len, [t.fast_S] + t.fast_C)) == 41
    assert sum(map(len, t.fast_rows)) == 15 and len(t.fast_sums) == 15


def test_state_round_trip_continues_bit_identically(wall):
    """State.to_numpy / from_numpy (what checkpoints read and write): a second integrator
    loaded mid-run continues exactly as the first, pulses and dashpots included."""
    runtime.init("cpu", "f64")
    pulse = Pulse(body=int(np.flatnonzero(~wall.fixed)[-1]), dof=0, amplitude=1e-5, omega=1e5)
    make = lambda: Integrator(System(wall, rbsm_terms(wall, 0.05, 1e6, 5e5), [pulse]), 2e-7)  # noqa: E731
    a = make()
    a.set_state()
    a.advance(37)
    saved = a.state.to_numpy()
    a.advance(41)
    b = make()
    b.state.from_numpy(saved)
    assert b.t == pytest.approx(37 * 2e-7, rel=1e-15)
    b.advance(41)
    assert np.array_equal(a.displacements(), b.displacements())
    assert np.array_equal(a.velocities(), b.velocities())


def test_one_system_serves_several_integrators(wall):
    """Each integrator sets up its own copy of the terms: a fast and a tables integrator
    of the same system, alive together, agree."""
    runtime.init("cpu", "f64")
    system = System(wall, rbsm_terms(wall, 0.05, 1e6, 0.0) + (GroundSpring(wall, 1e9),))
    fast, tables = Integrator(system, 2e-7), Integrator(system, 2e-7, fast=False)
    u = 1e-6 * np.random.default_rng(7).standard_normal((wall.n_bodies, 3))
    for sim in (fast, tables):
        sim.set_state(u)
    fast.advance(50)
    tables.advance(50)
    a, b = fast.displacements(), tables.displacements()
    assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max()
    assert fast.has_fast and not tables.has_fast


def test_sample_accelerations_takes_the_second_set_with_or_without_its_width(wall):
    """Integrator.sample_accelerations(also=): (indptr, col, weights, width), as the
    samplers pass it, or the three fields alone (rows of any length): W @ u either way."""
    runtime.init("cpu", "f64")
    sim = Integrator(System(wall, rbsm_terms(wall)), 1e-7)
    rng = np.random.default_rng(11)
    sim.set_state(1e-6 * rng.standard_normal((wall.n_bodies, 3)))
    pw = sp.csr_matrix((np.ones(1), ([0], [4])), shape=(1, wall.n_bodies))
    sw = _short_rows(wall.n_bodies, (2, 5, 3), 12)
    probes, strips = DeviceSampler(pw, 1, accelerations=True), DeviceSampler(sw, 1)
    want = sw @ sim.displacements()
    for also in ((strips.indptr, strips.col, strips.w, strips.width), (strips.indptr, strips.col, strips.w)):
        a, s = np.zeros((1, 3)), np.zeros((3, 3))
        sim.sample_accelerations(probes.indptr, probes.col, probes.w, a, also=also, also_out=s)
        np.testing.assert_allclose(s, want, rtol=1e-12, atol=1e-30)
