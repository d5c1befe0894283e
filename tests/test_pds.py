"""PDS-FEM (thesis Ch. 5, App. D.1): tessellation, gradient operators, energy, forces.

Independent routes: the App. D.1 closed forms (with their index typo corrected,
docs/thesis-notes.md), linear fields, finite differences of the energy, the
scipy.sparse assembly, rigid motions, the polygon clipping of the blocks, and
the dynamics' energy conservation.
"""
import numpy as np
import pytest

from tibrick import diskcache, runtime
from tibrick.errors import InputError
from tibrick.geometry import builder, tessellation as tess
from tibrick.geometry.box import build_box
from tibrick.geometry.lattice import box, sphere
from tibrick.operators import pds
from tibrick.sim import Integrator
from tibrick.sim.excite import release_state
from tibrick.sim.system import pds_system
from tibrick.theory.continuum import LatticeModel

A3 = (0.0325, 0.0175, 0.02)
BRICK = dict(a=A3, density=1850.0, k=5.12e11, h=2.22e11)
LAT = LatticeModel.bricks(length=0.065, height=0.035, thickness=0.04)
SPH = LatticeModel.spheres()


def _wall(edges="straight", nx=9, ny=7, fixed=()):
    return builder.build_wall("running_bond", nx, ny, edges=edges, fixed=list(fixed), **BRICK)


def _cases():
    """(name, model, lattice) of every pattern and edge kind PDS runs on."""
    return [
        ("straight", _wall("straight"), LAT),
        ("jagged", _wall("jagged"), LAT),
        ("fixed-bottom", _wall("straight", fixed=["bottom"]), LAT),
        ("hex-circle", builder.build_hex_circle(0.8, 0.1, 1800.0, 7e5, 3e5), SPH),
        ("hex-box", build_box("hex_spheres", 6, 6, sphere(0.1), 1800.0, 7e5, 3e5, periodic=()), SPH),
        ("periodic-bricks", build_box("running_bond", 6, 6, box(*A3), 1850.0, 5.12e11, 2.22e11,
                                      periodic=("x", "y")), LAT),
    ]


CASES = _cases()
IDS = [c[0] for c in CASES]


@pytest.fixture(params=range(len(CASES)), ids=IDS)
def case(request):
    name, model, lat = CASES[request.param]
    return name, model, lat, pds.build(model, lat.tensors, lat.cell.thickness)


# ---------------------------------------------------------------------------- tessellation
def test_running_bond_interior_brick_is_corner_of_six_triangles():
    m = _wall("straight", 11, 9)
    t_tab, _ = tess.triangles(m).incidence(m.n_bodies)
    counts = (t_tab >= 0).sum(1)
    centre = m.center_body()
    assert counts[centre] == 6
    assert counts.max() == 6
    # triangles tile the hull of the centres: total area = that of the polygon of rows
    tri = tess.triangles(m)
    assert np.all(tri.area() > 0)


def test_stack_bond_is_refused():
    m = builder.build_wall("stack_bond", 6, 5, **BRICK)
    with pytest.raises(InputError, match="stack bond"):
        pds.build(m, LAT.tensors, LAT.cell.thickness)


def test_overlap_weights_partition_each_triangle(case):
    _, model, _, p = case
    assert np.allclose(p.w.sum(1), 1.0, atol=1e-12)
    assert np.all(p.w > 0)


def test_running_bond_weights_by_hand():
    """Triangle (0,0), (2a1,0), (a1,2a2): the upper block covers a1 a2 / 2 of 2 a1 a2."""
    rel = np.array([[0.0, 0.0], [2 * A3[0], 0.0], [A3[0], 2 * A3[1]]])
    w = tess.overlap_fractions(rel, [box(*A3)] * 3)
    assert w == pytest.approx([3 / 8, 3 / 8, 1 / 4], abs=1e-12)


# ---------------------------------------------------------------------------- gradient operators
def test_A_exact_for_linear_fields(case):
    _, model, _, p = case
    rng = np.random.default_rng(1)
    g = rng.standard_normal((2, 2))
    gt = rng.standard_normal(2)
    x = p.rel                                                         # (T, 3, 2) per triangle
    z_u = np.einsum("tak,tai->tik", p.A, np.einsum("ji,tai->taj", g, x))  # sum_a A_k (g x_a)_i
    z_t = np.einsum("tak,ta->tk", p.A, x @ gt)
    assert np.abs(z_u - g[None]).max() < 1e-12 * np.abs(g).max() * 10
    assert np.abs(z_t - gt[None]).max() < 1e-12 * np.abs(gt).max() * 10
    # and through strains() on the bodies (non-periodic: absolute positions)
    if "periodic" not in case[0]:
        u = np.zeros((model.n_bodies, 3))
        u[:, :2] = model.x @ g.T
        u[:, 2] = model.x @ gt
        z = p.strains(u)
        assert np.abs(z[:, :4] - g.reshape(-1)).max() < 1e-12 * 10 * np.abs(g).max()
        assert np.abs(z[:, 5:] - gt).max() < 1e-12 * 10 * np.abs(gt).max()


def test_A_equals_closed_forms(case):
    """App. D.1, with the cyclic labels corrected: A^{beta a} = J(x_{a+1} - x_{a-1}) / (2 Psi),
    J(v) = (v_2, -v_1), i.e. (y_{a+1} - y_{a-1}, x_{a-1} - x_{a+1}) / (2 Psi)."""
    _, _, _, p = case
    x = p.rel
    area = tess.triangle_area(x)
    for a in range(3):
        d = x[:, (a + 1) % 3] - x[:, (a - 1) % 3]
        closed = np.column_stack([d[:, 1], -d[:, 0]]) / (2 * area[:, None])
        assert np.abs(p.A[:, a] - closed).max() <= 1e-12 * np.abs(closed).max()
    assert np.abs(p.A.sum(1)).max() < 1e-12 * np.abs(p.A).max()


def test_full_blocks_cut_triangle_edges_at_midpoints():
    """The geometric boundary integral: full lattice blocks leave each triangle edge at its
    midpoint, so A from the blocks' polygons is A with midpoint cuts; half bricks do not."""
    m = _wall("straight")
    tri = tess.triangles(m)
    cuts = pds.geometric_cuts(m, tri)
    full = (m.shape_id[tri.corners] == 0).all(1)
    assert full.sum() > 0 and (~full).sum() > 0
    assert np.abs(cuts[full] - 0.5).max() < 1e-12
    assert np.abs(cuts[~full] - 0.5).max() > 0.1
    a_geo = pds.gradient_operators(tri.rel[full], cuts[full])
    assert np.abs(a_geo - pds.gradient_operators(tri.rel[full])).max() < 1e-12 * np.abs(a_geo).max()


# ---------------------------------------------------------------------------- energy
def test_energy_is_never_negative_and_rigid_motions_are_free(case):
    name, model, _, p = case
    k = p.matrix().toarray()
    assert np.abs(k - k.T).max() <= 1e-12 * np.abs(k).max()
    ev = np.linalg.eigvalsh(k)
    assert ev.min() > -1e-9 * ev.max()
    x = model.x
    rigid = [np.tile([1.0, 0, 0], (model.n_bodies, 1)), np.tile([0, 1.0, 0], (model.n_bodies, 1))]
    if "periodic" not in name:
        rigid.append(np.column_stack([-x[:, 1], x[:, 0], np.ones(model.n_bodies)]))
    for r in rigid:
        f = k @ r.reshape(-1)
        assert np.abs(f).max() < 1e-10 * np.abs(k).max() * np.abs(r).max()


def test_v_factor_only_on_half_brick_triangles():
    m = _wall("straight")
    p = pds.build(m, LAT.tensors, LAT.cell.thickness)
    tri = tess.triangles(m)
    full = (m.shape_id[tri.corners] == 0).all(1)
    assert np.all(p.vscale[full] == 1.0)
    assert np.all(p.vscale[~full] < 1.0)
    # without the factor the half-brick triangles have negative energy (CFSTE's v < 0)
    bare = pds.PDS(**{**p.__dict__, "vscale": np.ones(p.n)})
    assert np.linalg.eigvalsh(bare.matrix().toarray()).min() < 0


def test_forces_are_minus_the_energy_gradient():
    m = _wall("straight", 7, 6)
    p = pds.build(m, LAT.tensors, LAT.cell.thickness)
    rng = np.random.default_rng(3)
    u = rng.standard_normal((m.n_bodies, 3)) * 1e-4
    f = -(p.matrix() @ u.reshape(-1)).reshape(-1, 3)
    h = 1e-7
    for i, k in [(0, 0), (5, 1), (11, 2), (m.center_body(), 2), (m.n_bodies - 1, 0)]:
        step = h if k < 2 else h / 0.03
        up, um = u.copy(), u.copy()
        up[i, k] += step
        um[i, k] -= step
        fd = -(p.energy(up) - p.energy(um)) / (2 * step)
        assert fd == pytest.approx(f[i, k], rel=1e-7, abs=1e-7 * np.abs(f).max())
    assert p.energy(u) == pytest.approx(0.5 * u.reshape(-1) @ (p.matrix() @ u.reshape(-1)), rel=1e-12)


def test_pds_tends_to_cfste_at_long_waves():
    for lat in (LAT, SPH):
        a = lat.lengths.max()
        errs = []
        for s in (1e-3, 1e-2):
            xi = np.array([[s / a, 0.0], [0.0, s / a], [0.6 * s / a, 0.8 * s / a]])
            dp = pds.bloch_matrix(lat.cell, lat.tensors, xi)
            dc = lat.dynamical_matrix(xi, "cfste")
            errs.append(np.abs(dp - dc).max() / np.abs(dc).max())
        assert errs[0] < 1e-7
        assert errs[1] / errs[0] > 500                 # third order or higher in xi


def test_bloch_matrix_equals_periodic_assembly():
    mb = build_box("running_bond", 6, 6, box(*A3), 1850.0, 5.12e11, 2.22e11, periodic=("x", "y"))
    from tibrick.geometry.box import allowed_wavevectors

    k = pds.build(mb, LAT.tensors, LAT.cell.thickness).matrix()
    for xi in allowed_wavevectors(mb)[::5]:
        d = pds.bloch_matrix(LAT.cell, LAT.tensors, xi)[0]
        q = np.linalg.eigh(d)[1][:, 0]
        big_u = (np.exp(1j * (mb.x @ xi))[:, None] * q[None]).reshape(-1)
        r = k @ big_u - np.kron(np.eye(mb.n_bodies), d) @ big_u
        assert np.abs(r).max() < 1e-12 * np.abs(d).max()


# ---------------------------------------------------------------------------- Taichi path
TOL = {"f64": 1e-12, "f32": 1e-5}


@pytest.mark.parametrize("kernel", ["triangles", "assembled"])
@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_taichi_force_equals_scipy_product(precision, kernel):
    runtime.init("cpu", precision)
    try:
        m = _wall("straight", 8, 7, fixed=["bottom"])
        sysp = pds_system(m, LAT, kernel=kernel)
        it = Integrator(sysp, 1e-6)
        u = np.random.default_rng(4).standard_normal((m.n_bodies, 3)) * 1e-4
        f = it.forces(u)
        ref = -(sysp.stiffness_matrix() @ u.reshape(-1)).reshape(-1, 3)
        assert np.abs(f - ref).max() <= TOL[precision] * np.abs(ref).max()
    finally:
        runtime.init("cpu", "f64")


@pytest.mark.parametrize("kernel", ["triangles", "assembled"])
def test_net_force_and_moment_vanish_on_a_free_wall(kernel):
    runtime.init("cpu", "f64")
    m = _wall("straight", 9, 8)
    it = Integrator(pds_system(m, LAT, kernel=kernel), 1e-6)
    u = np.random.default_rng(5).standard_normal((m.n_bodies, 3)) * 1e-4
    f = it.forces(u)
    scale = np.abs(f).max()
    assert np.abs(f[:, :2].sum(0)).max() < 1e-11 * scale * m.n_bodies
    moment = np.sum(m.x[:, 0] * f[:, 1] - m.x[:, 1] * f[:, 0] + f[:, 2])
    assert abs(moment) < 1e-11 * scale * m.n_bodies * np.abs(m.x).max()


def test_energy_bounded_order_dt2_no_drift():
    """Undamped PDS: the Verlet energy error is bounded, shrinks as dt^2, and does not
    drift over 1e5 steps."""
    runtime.init("cpu", "f64")
    m = _wall("straight", 6, 5, fixed=["bottom"])
    sysp = pds_system(m, LAT, kernel="triangles")
    dtc = sysp.dt_crit()
    u0 = release_state(m, "top", (2e3, -1e3), stiffness=sysp.stiffness_matrix())
    amp = {}
    for frac in (0.4, 0.2):
        it = Integrator(sysp, frac * dtc, dt_crit=dtc)
        it.set_state(u=u0)
        e0 = it.energy()["total"]
        dev = []
        n_blocks = 100 if frac == 0.4 else 20
        for _ in range(n_blocks):
            it.advance(1000 if frac == 0.4 else 500, check=False)
            dev.append(it.energy()["total"] / e0 - 1.0)
        dev = np.abs(np.array(dev))
        amp[frac] = dev.max()
        if frac == 0.4:
            assert it.step_count == 100_000
            first, last = dev[:20].max(), dev[-20:].max()
            assert last < 1.5 * first + 1e-12             # no secular growth
    assert amp[0.4] < 5e-2
    assert amp[0.4] / amp[0.2] == pytest.approx(4.0, rel=0.35)


def test_release_uses_the_pds_stiffness():
    m = _wall("straight", 6, 5, fixed=["bottom"])
    sysp = pds_system(m, LAT)
    k = sysp.stiffness_matrix()
    u = release_state(m, "top", (1e3, 0.0), stiffness=k)
    from tibrick.sim.excite import edge_load

    f = edge_load(m, "top", (1e3, 0.0)).reshape(-1)
    free = np.repeat(~m.fixed, 3)
    r = (k @ u.reshape(-1) - f)[free]
    assert np.abs(r).max() < 1e-8 * np.abs(f).max()


def test_system_dt_crit_is_its_own_largest_eigenvalue():
    import scipy.linalg as sl

    m = _wall("straight", 6, 5, fixed=["bottom"])
    sysp = pds_system(m, LAT)
    k = sysp.stiffness_matrix().toarray()
    free = np.flatnonzero(np.repeat(~m.fixed, 3))
    mass = m.mass_vector()[free]
    w2 = sl.eigh(k[np.ix_(free, free)], np.diag(mass), eigvals_only=True).max()
    assert sysp.dt_crit() == pytest.approx(2 / np.sqrt(w2), rel=1e-6)


def test_both_kernels_step_alike():
    """The two-pass triangle kernel and the assembled blocks give the same trajectory."""
    runtime.init("cpu", "f64")
    m = _wall("straight", 8, 6, fixed=["bottom"])
    u0 = np.random.default_rng(6).standard_normal((m.n_bodies, 3)) * 1e-6
    out = []
    for kernel in ("triangles", "assembled"):
        sysp = pds_system(m, LAT, kernel=kernel)
        it = Integrator(sysp, 0.5 * sysp.dt_crit(), serial=False)
        it.set_state(u=u0)
        it.advance(200)
        out.append(it.displacements())
    assert np.abs(out[0] - out[1]).max() < 1e-9 * np.abs(out[0]).max()


def test_blocksparse_from_matrix_roundtrip():
    from tibrick.operators.blocksparse import from_matrix

    m = _wall("straight", 7, 6)
    k = pds.build(m, LAT.tensors, LAT.cell.thickness).matrix()
    bs = from_matrix(k)
    assert abs(bs.to_scipy() - k).max() <= 1e-12 * abs(k).max()
    assert bs.ns == 6 and len(bs.cross) < 0.2 * m.n_bodies * 6


def test_pds_kept_between_runs_is_the_built_one(tmp_path, monkeypatch):
    """pds.build's and pds.assembled's disk cache: a second build loads what the first
    computed (the same arrays and dtypes, the same operator), and other tensors or
    another packing do not hit it."""
    monkeypatch.setenv("TIBRICK_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(diskcache, "BODIES_MIN", 10)
    calls = []
    grad = pds.gradient_operators
    monkeypatch.setattr(pds, "gradient_operators", lambda *a: calls.append(1) or grad(*a))
    m = _wall("straight")
    p1 = pds.build(m, LAT.tensors, LAT.cell.thickness)
    k1 = pds.assembled(p1)
    p2 = pds.build(m, LAT.tensors, LAT.cell.thickness)
    k2 = pds.assembled(p2)
    assert len(calls) == 1
    entries = "*" + diskcache.ARRAYS_SUFFIX
    assert len(list((tmp_path / "pds").glob(entries))) == 1 == len(list((tmp_path / "pds-assembled").glob(entries)))
    for f in pds._FIELDS:
        a, b = getattr(p1, f), getattr(p2, f)
        assert np.array_equal(a, b) and a.dtype == b.dtype, f
    assert p1.d == p2.d and p1.n_bodies == p2.n_bodies
    assert (abs(k1.to_scipy() - k2.to_scipy())).max() == 0.0
    assert (abs(k2.to_scipy() - p1.matrix())).max() <= 1e-12 * abs(p1.matrix()).max()
    # the operator is keyed by what build made the discretisation from; one made otherwise
    # (no source_key) by its arrays: another entry, the same operator
    assert p1.source_key is not None and p1.source_key == p2.source_key
    import dataclasses

    k3 = pds.assembled(dataclasses.replace(p1, source_key=None))
    assert len(list((tmp_path / "pds-assembled").glob("*" + diskcache.ARRAYS_SUFFIX))) == 2
    assert (abs(k3.to_scipy() - k1.to_scipy())).max() == 0.0
    stiffer = LatticeModel.bricks(length=0.065, height=0.035, thickness=0.04, k=2e12)
    pds.build(m, stiffer.tensors, stiffer.cell.thickness)
    pds.build(_wall("jagged"), LAT.tensors, LAT.cell.thickness)
    assert len(calls) == 3



def test_a_warm_assembled_term_reads_its_discretisation_only_when_asked(tmp_path, monkeypatch):
    """With K in the disk cache, PDS's assembled term takes it without loading the
    discretisation (pds.assembled_of); the term's .pds is built (a cache hit) at its first
    read, the same arrays as the first system's, which was built eagerly."""
    from tibrick.sim.terms import PDSAssembled

    monkeypatch.setenv("TIBRICK_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(diskcache, "BODIES_MIN", 10)
    m = _wall("straight")
    first = pds_system(m, LAT).term("pds")
    loads = []
    get = diskcache.get_arrays
    monkeypatch.setattr(diskcache, "get_arrays", lambda kind, k: loads.append(kind) or get(kind, k))
    warm = pds_system(m, LAT).term("pds")
    assert isinstance(warm, PDSAssembled) and loads == ["pds-assembled"]
    assert warm._pds is None
    from tibrick.operators.blocksparse import ARRAYS

    for f in ARRAYS:
        assert np.array_equal(getattr(warm.op, f), getattr(first.op, f)), f
    disc = warm.pds
    assert loads == ["pds-assembled", "pds"] and warm.pds is disc
    for f in pds._FIELDS:
        assert np.array_equal(getattr(disc, f), getattr(first.pds, f)), f
    assert pds.assembled_of(None) is None

@pytest.mark.parametrize("kernel", ["assembled", "triangles"])
def test_dt_crit_kept_between_runs_is_the_computed_one(tmp_path, monkeypatch, kernel):
    """System.dt_crit's disk cache for PDS (keyed by the block tables when every term is
    block-sparse, else by the assembled K): a second system of the same operator loads
    the first's dt_crit without solving; another operator does not hit it."""
    from tibrick.sim import system as sysmod

    monkeypatch.setenv("TIBRICK_CACHE_DIR", str(tmp_path))
    solves = []
    real = sysmod.System._dt_crit
    monkeypatch.setattr(sysmod.System, "_dt_crit", lambda self, *a: solves.append(1) or real(self, *a))
    m = _wall("straight", 6, 5, fixed=["bottom"])
    d1 = pds_system(m, LAT, kernel=kernel).dt_crit()
    d2 = pds_system(m, LAT, kernel=kernel).dt_crit()
    assert d1 == d2 and len(solves) == 1
    stiffer = LatticeModel.bricks(length=0.065, height=0.035, thickness=0.04, k=2e12)
    d3 = pds_system(m, stiffer, kernel=kernel).dt_crit()
    assert len(solves) == 2 and d3 < d1


def test_a_pds_systems_dt_crit_builds_no_springs():
    """System.dt_crit asks whether its one stiffness term is the model's springs
    (rbsm.is_springs) without building them: a PDS system's dt_crit leaves the RBSM
    springs unbuilt, and an RBSM system's term is recognised as them."""
    from tibrick.operators import rbsm
    from tibrick.sim.system import System, rbsm_terms

    m = _wall("straight", 6, 5, fixed=["bottom"])
    pds_system(m, LAT).dt_crit()
    assert not any(k[0] == "contact_operator" for k in m._cache if isinstance(k, tuple))
    assert not rbsm.is_springs(m, None)
    terms = rbsm_terms(m)
    assert rbsm.is_springs(m, terms[0].op) and not rbsm.is_springs(m, rbsm.dashpots(m, 1.0, 2.0))
    assert System(m, terms).dt_crit() > 0
