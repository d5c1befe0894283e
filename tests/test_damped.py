"""The rotation-damped continuum (thesis Sec. 6.1) and its translation-only PDS
(Sec. 6.2, App. D.2, App. H): tibrick.theory.damped, tibrick.operators.pds_damping.

Independent routes: finite differences and sympy for G and the first-order
expansion, the Schur complement and the exact lattice (CFIS) for C(0), a
rotational dashpot for the sign of C-hat, polynomials for S (App. H's table),
the divergence theorem for S against A, the periodic assembly and the full
supercell's quadratic eigenvalues for the Bloch analysis.
"""
import math

import numpy as np
import pytest
import sympy

from tibrick import scene as _scene
from tibrick.geometry import builder
from tibrick.geometry.box import allowed_wavevectors, build_box
from tibrick.geometry.lattice import box
from tibrick.operators import pds, pds_damping as pdd
from tibrick.theory import damped
from tibrick.theory.continuum import LatticeModel

CH4 = LatticeModel.bricks()                                          # the ch.4 bricks (scene defaults)
#: the stone wall of Sec. 6.3: 0.4 x 0.135 x 0.27 m blocks, 2650 kg/m^3, k = 2.03e10, h = 4.69e8 N/m^3
CH6 = LatticeModel.bricks(length=0.4, height=0.135, thickness=0.27, density=2650.0, k=2.03e10, h=4.69e8)
SPH = LatticeModel.spheres()
LATTICES = {"ch4": CH4, "ch6": CH6, "spheres": SPH}
A_CH4 = (0.03, 0.015, 0.02)
RATIOS = (0.0, 0.2, 0.4, 0.6, 0.8, 0.98)


@pytest.fixture(params=list(LATTICES), ids=list(LATTICES))
def lattice(request):
    return LATTICES[request.param]


def _wall(edges="straight", nx=9, ny=7):
    return builder.build_wall("running_bond", nx, ny, a=A_CH4, density=1850.0, k=5.12e11, h=2.22e11,
                              edges=edges)


# ---------------------------------------------------------------------------- G, C, C-hat
def test_omega_spin_of_the_sec63_wall_is_the_thesis_value():
    assert CH6.omega_spin == pytest.approx(12617.0, rel=1e-4)                 # Sec. 6.3: 12617 rad/s


def test_G_and_its_derivative(lattice):
    ws = lattice.omega_spin * np.array([0.0, 0.1, 0.37, 0.8, 0.97])
    j = lattice.inertia[2] / lattice.volume
    g = damped.transfer(lattice, ws)
    assert g == pytest.approx(1.0 / (lattice.tensors.d - ws ** 2 * j), rel=1e-14)
    assert g[0] == pytest.approx(1.0 / lattice.tensors.d)                     # G(0) = 1/d_33
    h = 1e-6 * lattice.omega_spin
    fd = (damped.transfer(lattice, ws + h) - damped.transfer(lattice, ws - h)) / (2 * h)
    assert damped.transfer_derivative(lattice, ws) == pytest.approx(fd, rel=1e-7, abs=1e-9 * np.abs(fd).max())
    assert np.all(damped.transfer_derivative(lattice, ws) >= 0)


def test_first_order_expansion_and_closed_forms_by_sympy():
    """sympy: the omega^0 and omega^1 coefficients of G's tangent at omega0 (Eq. 6.5-6.6)
    are a = G0 - omega0 G0' = (1 - 3r^2)/(d(1 - r^2)^2) and G0' = 2r/(omega_spin d (1 - r^2)^2);
    C(omega0) - C(0) = (1/d - a) Q = r^2(1 + r^2)/(d(1 - r^2)^2) Q."""
    w, w0, d, jj = sympy.symbols("omega omega0 d J", positive=True)
    G = 1 / (d - w ** 2 * jj)
    tangent = sympy.series(G, w, w0, 2).removeO()
    a_sym = sympy.simplify(tangent.subs(w, 0))
    b_sym = sympy.simplify(sympy.diff(tangent, w))
    r, ws = sympy.symbols("r omega_s", positive=True)
    sub = {jj: d / ws ** 2, w0: r * ws}                                      # omega_spin^2 = d / J
    assert sympy.simplify(a_sym.subs(sub) - (1 - 3 * r ** 2) / (d * (1 - r ** 2) ** 2)) == 0
    assert sympy.simplify(b_sym.subs(sub) - 2 * r / (ws * d * (1 - r ** 2) ** 2)) == 0
    assert sympy.simplify(1 / d - a_sym.subs(sub) - r ** 2 * (1 + r ** 2) / (d * (1 - r ** 2) ** 2)) == 0
    for lat in LATTICES.values():
        for rr in RATIOS:
            w0v = damped.omega0_of(lat, rr)
            a, b = damped.rotation_coefficients(lat, w0v)
            num = {d: lat.tensors.d, ws: lat.omega_spin, r: rr}
            assert a == pytest.approx(float(a_sym.subs(sub).subs(num)), rel=1e-12)
            assert -b == pytest.approx(float(b_sym.subs(sub).subs(num)), rel=1e-12, abs=1e-300)
            gap = damped.stiffness(lat, w0v) - damped.static_stiffness(lat)
            coef = rr ** 2 * (1 + rr ** 2) / (lat.tensors.d * (1 - rr ** 2) ** 2)
            assert np.allclose(gap, coef * damped.coupling_tensor(lat), rtol=1e-10,
                               atol=1e-12 * np.abs(lat.tensors.c).max())


def test_elimination_reproduces_the_theta_coupling_of_the_u_equation(lattice):
    """For a plane wave u = U e^{i xi.x + lambda t} and theta = a q:grad u + b q:grad u-dot,
    CFSTE's coupling force -q_jk theta_{,k} equals div((C - c) : grad u) + div(C^ : grad u-dot)."""
    rng = np.random.default_rng(1)
    t = lattice.tensors
    for rr in (0.3, 0.7):
        w0 = damped.omega0_of(lattice, rr)
        a, b = damped.rotation_coefficients(lattice, w0)
        for _ in range(3):
            xi, U = rng.normal(size=2), rng.normal(size=2) + 1j * rng.normal(size=2)
            lam = complex(rng.normal(), rng.normal())
            th = (a + lam * b) * (t.q @ (1j * xi)) @ U                      # q_lm (i xi_m) U_l
            force = -t.q @ (1j * xi) * th                                   # -q_jk (i xi_k) theta
            cm = damped.stiffness(lattice, w0) - np.asarray(t.c)
            ref = (-np.einsum("i,k,ijkl->jl", xi, xi, cm) @ U
                   - lam * np.einsum("i,k,ijkl->jl", xi, xi, damped.damping_tensor(lattice, w0)) @ U)
            assert force == pytest.approx(ref, rel=1e-12, abs=1e-12 * np.abs(ref).max())


def test_C0_is_the_static_condensation_of_theta(lattice):
    """C(0) = c - Q/d is the Schur complement of the affine energy in (grad u, theta):
    min over theta of W(grad u, theta) = 1/2 grad u : C(0) : grad u; C(omega0) keeps major symmetry."""
    dm, d = pds.material(lattice.tensors)
    schur = dm[:4, :4] - np.outer(dm[:4, 4], dm[:4, 4]) / d
    c0 = damped.tensor_matrix(damped.static_stiffness(lattice))
    assert np.allclose(c0, schur, rtol=1e-12, atol=1e-12 * np.abs(schur).max())
    rng = np.random.default_rng(2)
    for _ in range(5):
        z = rng.normal(size=4)
        th = np.linspace(-3, 3, 6001) * abs(dm[:4, 4] @ z / d) + (-dm[:4, 4] @ z / d)
        w = 0.5 * z @ dm[:4, :4] @ z + th * (dm[:4, 4] @ z) + 0.5 * d * th ** 2
        assert w.min() == pytest.approx(0.5 * z @ c0 @ z, rel=1e-6, abs=1e-9 * np.abs(dm).max())
    for rr in RATIOS:
        m = damped.tensor_matrix(damped.stiffness(lattice, damped.omega0_of(lattice, rr)))
        assert np.allclose(m, m.T, rtol=1e-13, atol=1e-13 * np.abs(m).max())


def test_long_wave_speeds_of_C0_are_the_lattice_ones(lattice):
    """At omega0 = 0 the p and s speeds of div(C(0) : grad u) equal LatticeModel.speeds
    and the exact lattice's (CFIS) omega/xi at xi a = 1e-4."""
    ang = np.array([0.0, 17.0, 45.0, 90.0, 133.0])
    sp = damped.speeds(lattice, 0.0, ang)
    ref = lattice.speeds(ang)
    assert sp["p"] == pytest.approx(ref["p"], rel=1e-12)
    assert sp["s"] == pytest.approx(ref["s"], rel=1e-12)
    for i, a in enumerate(ang):
        xi = 1e-4 / lattice.xi_scale(a)
        w = lattice.omega_polar([xi], a, "cfis")[0]
        assert w[1] / xi == pytest.approx(sp["p"][i], rel=1e-6)
        assert w[0] / xi == pytest.approx(sp["s"][i], rel=1e-6)


# ---------------------------------------------------------------------------- positive definiteness
def test_C0_null_space_is_the_rigid_rotation_and_C_is_positive_definite_above_zero(lattice):
    c0 = damped.check(lattice, 0.0)
    assert not c0.positive_definite and c0.semidefinite_rotation_only
    assert abs(c0.rotation_energy) < 1e-9 * c0.eigenvalues.max()
    assert not damped.is_positive_definite(lattice, 0.0)
    q = np.asarray(lattice.tensors.q)
    qrot = (q.reshape(-1) @ damped.ROTATION)                                   # q : (rotation gradient)
    for rr in np.linspace(0.02, damped.RATIO_MAX, 50):
        chk = damped.check(lattice, rr)
        assert chk.positive_definite, rr
        coef = rr ** 2 * (1 + rr ** 2) / (lattice.tensors.d * (1 - rr ** 2) ** 2)
        assert chk.rotation_energy == pytest.approx(coef * qrot ** 2, rel=1e-8)
    assert len(damped.positive_definite_ratios(lattice)) == 196               # all of (0, 0.98]


def test_C_equals_c_at_inverse_sqrt3():
    for lat in LATTICES.values():
        c = damped.stiffness(lat, damped.omega0_of(lat, 1 / math.sqrt(3)))
        assert np.allclose(c, lat.tensors.c, rtol=1e-12, atol=1e-10 * np.abs(lat.tensors.c).max())


def test_refusal_near_omega_spin_and_outside_the_range(lattice):
    assert damped.RATIO_MAX == _scene.OMEGA0_RATIO_MAX
    for ok in (0.0, 0.2, 0.5, 0.8, 0.98):
        assert damped.refusal(lattice, ok) is None, ok
    for bad in (0.981, 0.99, 1.0, 1.2, -0.1, float("nan"), float("inf")):
        why = damped.refusal(lattice, bad)
        assert why is not None and "omega_spin" in why
    with pytest.raises(ValueError, match="omega_spin"):
        pdd.build(_wall(), CH4, 0.995)


def test_refusal_of_a_stiffness_that_is_not_positive_definite():
    """A lattice whose C(omega0) is not positive definite is refused: stack bond with
    h -> 0 has no shear stiffness (u_{1,2} + u_{2,1} costs ~h, 1e-15 of the normal stiffness)."""
    floppy = LatticeModel.bricks(pattern="stack_bond", h=1e-3)
    chk = damped.check(floppy, 0.5)
    assert not chk.positive_definite
    assert "not positive definite" in damped.refusal(floppy, 0.5)


# ---------------------------------------------------------------------------- C-hat dissipates
def test_chat_dissipates_and_is_rank_one(lattice):
    rng = np.random.default_rng(3)
    for rr in RATIOS[1:]:
        w0 = damped.omega0_of(lattice, rr)
        ch = damped.damping_tensor(lattice, w0)
        m = damped.tensor_matrix(ch)
        lam = np.linalg.eigvalsh(m)
        assert lam.min() >= -1e-12 * lam.max() and (lam > 1e-9 * lam.max()).sum() == 1
        g = rng.normal(size=(20, 2, 2))                                     # g[n, l, k] = u-dot_{l,k}
        rate = np.einsum("nji,ijkl,nlk->n", g, ch, g)
        qg = np.einsum("jk,njk->n", lattice.tensors.q, g)
        assert rate == pytest.approx(damped.transfer_derivative(lattice, w0) * qg ** 2, rel=1e-10)
        assert np.all(rate >= 0)
    assert np.abs(damped.damping_tensor(lattice, 0.0)).max() == 0.0          # G'(0) = 0: no damping


def test_chat_sign_agrees_with_a_rotational_dashpot(lattice):
    """Independent route to the sign: a dashpot eta theta-dot in Eq. 6.2 gives
    G = 1/(d - omega^2 I/V + i omega eta/V) (time factor e^{i omega t}) and the effective
    stiffness c - Q G has Im = omega (eta/V)|G|^2 Q: a viscosity of the same sign as C^."""
    j = lattice.inertia[2] / lattice.volume
    eta = 1e-3 * lattice.tensors.d / lattice.omega_spin * lattice.volume
    Q = damped.coupling_tensor(lattice)
    for rr in (0.2, 0.6):
        w = damped.omega0_of(lattice, rr)
        g = 1.0 / (lattice.tensors.d - w * w * j + 1j * w * eta / lattice.volume)
        visc = (np.asarray(lattice.tensors.c) - Q * g).imag / w
        assert np.allclose(visc, eta / lattice.volume * abs(g) ** 2 * Q, rtol=1e-10,
                           atol=1e-14 * np.abs(Q).max() * abs(g) ** 2)
        ch = damped.damping_tensor(lattice, w)
        ratio = (visc.reshape(-1) @ ch.reshape(-1)) / (np.linalg.norm(visc) * np.linalg.norm(ch))
        assert ratio == pytest.approx(1.0, rel=1e-12)                       # same tensor, same sign


def test_continuum_waves_decay_and_the_opposite_sign_would_grow(lattice):
    xi = LatticeModel.polar([0.05 / lattice.lengths.max()] * 3, 0.0)
    xi[1] = LatticeModel.polar([0.05 / lattice.lengths.max()], 90.0)[0]
    xi[2] = LatticeModel.polar([0.05 / lattice.lengths.max()], 30.0)[0]
    for rr in (0.2, 0.8):
        lam = damped.continuum_bloch(lattice, rr, xi)
        assert lam.real.max() <= 1e-9 * np.abs(lam).max()
        assert lam.real.min() < 0
        w0 = damped.omega0_of(lattice, rr)
        v, m = lattice.volume, np.eye(2) * lattice.mass
        k = v * np.einsum("ni,nk,ijkl->njl", xi, xi, damped.stiffness(lattice, w0))
        d = v * np.einsum("ni,nk,ijkl->njl", xi, xi, damped.damping_tensor(lattice, w0))
        grow = damped.quadratic_eigenvalues(np.repeat(m[None], 3, 0), -d, k)
        assert grow.real.max() > 0


def test_long_wave_decay_is_omega_squared_tau_over_two(lattice):
    """-Re lambda = omega^2 tau / 2 (relaxation_times) for long waves, both branches."""
    for ang in (0.0, 90.0):
        xi = LatticeModel.polar([1e-3 / lattice.xi_scale(ang)], ang)
        for rr in (0.4, 0.8):
            lam = damped.continuum_bloch(lattice, rr, xi)[0]
            up = lam[lam.imag > 0]
            up = up[np.argsort(up.imag)]
            tau = damped.relaxation_times(lattice, rr, [ang])
            for br, l in zip(("s", "p"), up):
                want = l.imag ** 2 * tau[br][0] / 2
                assert -l.real == pytest.approx(want, rel=1e-4, abs=1e-12 * abs(l))


# ---------------------------------------------------------------------------- S (App. D.2, App. H)
def _ch6_wall(edges="straight", nx=10, ny=20):
    return builder.build_wall("running_bond", nx, ny, a=(0.2, 0.0675, 0.135), density=2650.0,
                              k=2.03e10, h=4.69e8, edges=edges)


def test_S_equals_the_corrected_appendix_d2_closed_form():
    """Interior triangle y0 y1 y2 of block 0: S = -J(y1 - y2) / (2 Phi), J(v) = (v2, -v1)
    (App. D.2's third line; its final line drops the 1/2)."""
    m = _wall("jagged", 11, 9)
    sop = pdd.second_derivative_operator(m)
    tri = pds.build(m, CH4.tensors, CH4.cell.thickness)
    phi = 4 * A_CH4[0] * A_CH4[1]
    for a in range(3):
        v = tri.rel[:, (a + 1) % 3] - tri.rel[:, (a + 2) % 3]
        want = -np.stack([v[:, 1], -v[:, 0]], 1) / (2 * phi)
        assert np.allclose(sop.S_tri[:, a], want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    assert sop.phi == pytest.approx(np.full(m.n_bodies, phi))


@pytest.mark.parametrize("case", ["straight", "jagged", "periodic", "hex"])
def test_S_is_minus_A_transposed_where_blocks_cut_at_midpoints(case):
    """Phi^alpha S^{alpha beta} = -Psi^beta A^{beta alpha} (the divergence theorem on
    Phi ∩ Psi) on every triangle of full blocks; it fails only on half-brick triangles,
    where A keeps the midpoint (thesis note 29) and the geometric S does not."""
    if case == "periodic":
        m, lat = build_box("running_bond", 6, 6, box(*A_CH4), 1850.0, 5.12e11, 2.22e11), CH4
    elif case == "hex":
        m, lat = builder.build_hex_circle(0.8, 0.1, 1800.0, 7e5, 3e5), SPH
    else:
        m, lat = _wall(case), CH4
    p = pds.build(m, lat.tensors, lat.cell.thickness)
    for cuts in ("geometric", "midpoint"):
        sop = pdd.second_derivative_operator(m, cuts=cuts)
        lhs = sop.phi[p.corners][:, :, None] * sop.S_tri
        rhs = -(p.vol / lat.cell.thickness)[:, None, None] * p.A
        bad = np.abs(lhs - rhs).max(axis=(1, 2)) > 1e-12 * np.abs(rhs).max()
        half = np.isin(m.shape_id[p.corners], [1]).any(1) if len(m.shapes) > 1 else np.zeros(p.n, bool)
        if cuts == "midpoint":
            assert not bad.any()
        else:
            assert np.array_equal(bad, half)
            assert bad.any() == (case == "straight")
    # the slot table holds the same numbers
    ok = sop.tri >= 0
    assert np.array_equal(sop.S[ok], sop.S_tri[sop.tri[ok], sop.corner[ok]])


def test_second_derivative_reproduces_appendix_h_table():
    """App. H, f = x^2 y^2 on the Sec. 6.3 bricks, origin at the bottom-left block:
    f_xx and f_xy exact, f_yy = 2x^2 + 0.08 (Table H.1: 4.00, 2.96, 0.80 against 3.92,
    2.88, 0.72).  The 0.08 is 2 a1^2 = (a1^2/2) f_xxyy: the vertical neighbours of a block
    sit at x -/+ a1.  (Table H.1's f_xx = 10.35 at A is 2 * 2.295^2 = 10.53.)"""
    m = _ch6_wall()
    x = m.x - m.x[0]
    p = pds.build(m, CH6.tensors, CH6.cell.thickness)
    sop = pdd.second_derivative_operator(m)
    h = pdd.hessian(p, sop, x[:, 0] ** 2 * x[:, 1] ** 2)
    table = {(1.4, 2.295): (10.534, 12.852, 4.00), (1.2, 1.35): (3.645, 6.48, 2.96),
             (0.6, 0.945): (1.786, 2.268, 0.80)}
    for (px, py), (fxx, fxy, fyy) in table.items():
        i = int(np.argmin(np.abs(x - [px, py]).sum(1)))
        assert np.allclose(x[i], [px, py], atol=1e-12)
        assert h[i, 0, 0] == pytest.approx(2 * py ** 2, rel=1e-12)
        assert h[i, 0, 1] == pytest.approx(4 * px * py, rel=1e-12)
        assert h[i, 1, 0] == pytest.approx(4 * px * py, rel=1e-12)
        assert h[i, 1, 1] == pytest.approx(2 * px ** 2 + 2 * 0.2 ** 2, rel=1e-12)
        assert (h[i, 0, 0], h[i, 0, 1], h[i, 1, 1]) == pytest.approx((fxx, fxy, fyy), abs=6e-4)


def test_second_derivative_is_exact_for_cubics_on_interior_blocks():
    """Every polynomial of degree <= 3 is differentiated exactly on every block not at
    the edge; degree 4 gives the O(a^2) errors of a 7-point stencil (y^4: f_yy + 8 a2^2,
    x^2 y^2: f_yy + 2 a1^2, x^3 y: f_xy + a1^2, x y^3: f_xy + 4 a2^2, x^4: f_xx + 8 a1^2)."""
    a1, a2 = 0.2, 0.0675
    m = _ch6_wall()
    x = m.x - m.x[0]
    p = pds.build(m, CH6.tensors, CH6.cell.thickness)
    sop = pdd.second_derivative_operator(m)
    inner = (x[:, 0] > 0.5) & (x[:, 0] < 3.0) & (x[:, 1] > 0.3) & (x[:, 1] < 2.3)
    X, Y = x[:, 0], x[:, 1]

    def mono(c, i, j):
        return c * X ** i * Y ** j if i >= 0 and j >= 0 else 0 * X

    extra = {(0, 4): (0, 0, 8 * a2 ** 2), (2, 2): (0, 0, 2 * a1 ** 2), (3, 1): (0, a1 ** 2, 0),
             (1, 3): (0, 4 * a2 ** 2, 0)}
    for i in range(5):
        for j in range(5 - i):
            if (i, j) == (4, 0):
                continue
            h = pdd.hessian(p, sop, X ** i * Y ** j)[inner]
            ex = np.stack([mono(i * (i - 1), i - 2, j), mono(i * j, i - 1, j - 1),
                           mono(j * (j - 1), i, j - 2)], 1)[inner]
            e = extra.get((i, j), (0, 0, 0))
            scale = max(1.0, np.abs(ex).max())
            assert np.allclose(h[:, 0, 0], ex[:, 0] + e[0], atol=1e-10 * scale)
            assert np.allclose(h[:, 0, 1], ex[:, 1] + e[1], atol=1e-10 * scale)
            assert np.allclose(h[:, 1, 0], ex[:, 1] + e[1], atol=1e-10 * scale)
            assert np.allclose(h[:, 1, 1], ex[:, 2] + e[2], atol=1e-10 * scale)
    h = pdd.hessian(p, sop, X ** 4)[inner]
    assert np.allclose(h[:, 0, 0], 12 * X[inner] ** 2 + 8 * a1 ** 2, atol=1e-9)


# ---------------------------------------------------------------------------- damping operator
@pytest.mark.parametrize("edges", ["straight", "jagged"])
def test_damping_operator_symmetric_psd_and_the_thesis_form_in_the_interior(edges):
    """D = sum t Psi B^T C^ B is symmetric positive semidefinite; the thesis's form
    -t Phi S C^ A equals it on every block away from half bricks.  At half bricks (straight
    edges) the thesis's form is not symmetric and its symmetric part is indefinite: it
    would feed energy into some velocity fields, so tibrick runs D."""
    m = _wall(edges)
    dp = pdd.build(m, CH4, 0.6)
    d = dp.damping_matrix().toarray()
    assert np.abs(d - d.T).max() < 1e-14 * np.abs(d).max()
    assert np.linalg.eigvalsh(d).min() > -1e-13 * np.abs(d).max()
    ds = dp.damping_matrix_S(pdd.second_derivative_operator(m)).toarray()
    half_tri = (m.shape_id[dp.pds.corners] == 1).any(1)
    near = np.zeros(m.n_bodies, bool)
    near[dp.pds.corners[half_tri].reshape(-1)] = True
    rows = np.repeat(~near, 2)
    assert np.abs((ds - d)[rows]).max() < 1e-13 * np.abs(d).max()
    assert np.abs((ds - d)[:, rows][rows]).max() < 1e-13 * np.abs(d).max()
    sym_min = np.linalg.eigvalsh(0.5 * (ds + ds.T)).min() / np.abs(d).max()
    if edges == "straight":
        assert np.abs(ds - ds.T).max() > 1e-3 * np.abs(d).max()
        assert sym_min < -1e-4
    else:
        assert np.abs(ds - d).max() < 1e-13 * np.abs(d).max()
        assert sym_min > -1e-13
    ds_mid = dp.damping_matrix_S(pdd.second_derivative_operator(m, cuts="midpoint")).toarray()
    assert np.abs(ds_mid - d).max() < 1e-13 * np.abs(d).max()          # same cuts: identical everywhere


def test_appendix_d2_index_pairing_would_feed_energy():
    """App. D.2's force matrix pairs C^'s first spatial index with A's derivative and the third
    with S's (e.g. u-dot_112 -> C^_1121), the opposite of div(C^ : grad u-dot) (C^_2111).  For
    smooth fields the two agree, but discretely the swapped tensor C^_kjil is indefinite
    (for bricks it moves q12 q21 onto u_{1,1} u_{2,2}), and so is its damping matrix."""
    m = _wall("jagged")
    dp = pdd.build(m, CH4, 0.6)
    swapped = damped.tensor_matrix(np.einsum("kjil->ijkl", dp.Chat))
    assert np.linalg.eigvalsh(swapped).min() < -0.1 * np.linalg.eigvalsh(swapped).max()
    d_sw = pdd._assemble(dp.pds.corners, dp.local(swapped), m.n_bodies).toarray()
    d = dp.damping_matrix().toarray()
    assert np.linalg.eigvalsh(0.5 * (d_sw + d_sw.T)).min() < -0.05 * np.abs(d).max()
    xi = np.array([[1e-3 / 0.03, 2e-3 / 0.015]])                             # same long-wave limit
    v = CH4.volume
    assert np.allclose(v * np.einsum("ni,nk,ijkl->njl", xi, xi, np.einsum("kjil->ijkl", dp.Chat)),
                       v * np.einsum("ni,nk,ijkl->njl", xi, xi, dp.Chat))


def test_energy_never_increases_and_rigid_motions():
    """dE/dt = -u-dot.D.u-dot <= 0 for any velocity; translations are free in K_C and D;
    a rigid rotation is not (no theta to carry it): it costs exactly
    r^2(1+r^2)/(d(1-r^2)^2) (q:rot)^2 theta^2 / 2 per volume and is damped by G0'(q:rot)^2."""
    m = _wall("straight")
    rng = np.random.default_rng(4)
    for rr in (0.2, 0.8):
        dp = pdd.build(m, CH4, rr)
        d, k = dp.damping_matrix(), dp.stiffness_matrix()
        for _ in range(10):
            v = rng.normal(size=2 * m.n_bodies)
            assert dp.dissipation(v) >= 0
        assert np.linalg.eigvalsh(k.toarray()).min() > -1e-12 * abs(k).max()
        for tr in ([1.0, 0.0], [0.0, 1.0]):
            u = np.tile(tr, m.n_bodies)
            assert np.abs(k @ u).max() < 1e-12 * abs(k).max() and np.abs(d @ u).max() < 1e-12 * abs(d).max()
        th = 1e-3
        rot = np.column_stack([-th * m.x[:, 1], th * m.x[:, 0]])
        vol = dp.pds.vol.sum()
        q = np.asarray(CH4.tensors.q)
        qrot = (q[1, 0] - q[0, 1]) * th
        coef = rr ** 2 * (1 + rr ** 2) / (CH4.tensors.d * (1 - rr ** 2) ** 2)
        assert dp.energy(rot) == pytest.approx(0.5 * coef * qrot ** 2 * vol, rel=1e-9)
        w0 = damped.omega0_of(CH4, rr)
        assert dp.dissipation(rot) == pytest.approx(float(damped.transfer_derivative(CH4, w0)) * qrot ** 2 * vol,
                                                    rel=1e-9)


def test_embedded_matrices_have_zero_theta_rows():
    m = _wall("jagged", 5, 4)
    dp = pdd.build(m, CH4, 0.4)
    for two, three in ((dp.stiffness_matrix(), dp.stiffness_matrix(True)),
                       (dp.damping_matrix(), dp.damping_matrix(True))):
        t = three.toarray()
        assert t.shape == (3 * m.n_bodies,) * 2
        assert not t[2::3].any() and not t[:, 2::3].any()
        keep = np.sort(np.concatenate([np.arange(0, 3 * m.n_bodies, 3), np.arange(1, 3 * m.n_bodies, 3)]))
        assert np.array_equal(t[np.ix_(keep, keep)], two.toarray())


def test_recovered_rotation_is_exact_for_a_uniform_gradient():
    m = _wall("straight")
    dp = pdd.build(m, CH4, 0.5)
    g, gd = np.array([[1e-4, -3e-4], [2e-4, 5e-5]]), np.array([[0.0, 1e-2], [-2e-2, 3e-3]])
    th = dp.recovered_rotation(m.x @ g.T, m.x @ gd.T)
    a, b = dp.rot
    q = np.asarray(CH4.tensors.q)
    assert th == pytest.approx(np.full(dp.pds.n, a * np.sum(q * g) + b * np.sum(q * gd)), rel=1e-9)


# ---------------------------------------------------------------------------- Bloch analysis
def _periodic(nx=6, ny=6):
    return build_box("running_bond", nx, ny, box(*A_CH4), 1850.0, 5.12e11, 2.22e11, periodic=("x", "y"))


def test_bloch_matrices_equal_periodic_assembly():
    mb = _periodic()
    for rr in (0.3, 0.8):
        dp = pdd.build(mb, CH4, rr)
        k, d = dp.stiffness_matrix(), dp.damping_matrix()
        xis = allowed_wavevectors(mb)
        kx, dx = pdd.bloch_matrices(CH4, rr, xis)
        for n, xi in enumerate(xis):
            for big, loc in ((k, kx[n]), (d, dx[n])):
                assert np.allclose(loc, loc.conj().T, atol=1e-14 * np.abs(loc).max())
                for q in np.linalg.eigh(loc)[1].T:
                    uu = (np.exp(1j * (mb.x @ xi))[:, None] * q[None]).reshape(-1)
                    r = big @ uu - np.kron(np.eye(mb.n_bodies), loc) @ uu
                    assert np.abs(r).max() < 1e-12 * np.abs(loc).max()


def test_bloch_matrices_tend_to_the_continuum_at_long_waves():
    for s_small, s_big in ((1e-3, 1e-2),):
        errs = []
        for s in (s_small, s_big):
            xi = np.array([[s / 0.03, 0.0], [0.0, s / 0.015], [0.6 * s / 0.03, 0.8 * s / 0.015]])
            kx, dx = pdd.bloch_matrices(CH4, 0.5, xi)
            w0 = damped.omega0_of(CH4, 0.5)
            kc = CH4.volume * np.einsum("ni,nk,ijkl->njl", xi, xi, damped.stiffness(CH4, w0))
            dc = CH4.volume * np.einsum("ni,nk,ijkl->njl", xi, xi, damped.damping_tensor(CH4, w0))
            errs.append(max(np.abs(kx - kc).max() / np.abs(kc).max(), np.abs(dx - dc).max() / np.abs(dc).max()))
        assert errs[0] < 1e-6 and errs[1] / errs[0] == pytest.approx(100, rel=0.01)   # O(xi^2) relative


def test_bloch_lambdas_are_the_supercell_eigenvalues():
    """The quadratic eigenvalues of the whole periodic supercell (2N dofs) are the union
    of bloch_lambdas over its nx * ny Bloch wave vectors."""
    nx = ny = 4
    mb = _periodic(nx, ny)
    dp = pdd.build(mb, CH4, 0.5)
    n = mb.n_bodies
    lam_box = damped.quadratic_eigenvalues(np.eye(2 * n) * CH4.mass, dp.damping_matrix().toarray(),
                                           dp.stiffness_matrix().toarray())[0]
    W, H = mb.meta["period"]
    xis = np.array([(2 * math.pi * i / W, 2 * math.pi * j / H) for i in range(nx) for j in range(ny)])
    lam_b = pdd.bloch_lambdas(CH4, 0.5, xis).reshape(-1)
    used = np.zeros(len(lam_b), bool)
    worst = 0.0
    for x in lam_box:
        dist = np.abs(lam_b - x)
        dist[used] = np.inf
        j = int(np.argmin(dist))
        used[j] = True
        worst = max(worst, dist[j])
    assert used.all() and worst < 1e-7 * np.abs(lam_box).max()


def test_bloch_lambdas_solve_the_quadratic_and_decay_over_the_zone():
    recip = 2 * math.pi * np.linalg.inv(CH4.cell.lattice).T
    f = (np.arange(9) + 0.5) / 9 - 0.5
    xi = np.stack(np.meshgrid(f, f, indexing="ij"), -1).reshape(-1, 2) @ recip
    for rr in (0.2, 0.8):
        lam = pdd.bloch_lambdas(CH4, rr, xi)
        k, d = pdd.bloch_matrices(CH4, rr, xi)
        m = CH4.mass * np.eye(2)
        for n in range(0, len(xi), 7):
            for l in lam[n]:
                a = l * l * m + l * d[n] + k[n]
                assert np.linalg.svd(a, compute_uv=False)[-1] < 1e-8 * np.abs(k[n]).max()
        assert lam.real.max() <= 1e-7 * np.abs(lam).max()                   # eigvals round-off
        gap = np.abs(lam.conj()[:, :, None] - lam[:, None, :]).min(2)       # conjugate pairs
        assert gap.max() < 1e-7 * np.abs(lam).max()
        om = pdd.bloch_frequencies(CH4, rr, xi[:3])
        assert np.allclose(om, -1j * lam[:3]) and (om.imag >= -1e-9 * np.abs(om).max()).all()
    lam0 = pdd.bloch_lambdas(CH4, 0.0, xi)                                   # no C^: undamped
    k0, _ = pdd.bloch_matrices(CH4, 0.0, xi)
    w2 = np.linalg.eigvalsh(k0) / CH4.mass
    assert np.abs(lam0.real).max() < 1e-7 * np.abs(lam0).max()
    assert np.sort(lam0.imag[:, 2:], 1) ** 2 == pytest.approx(w2, rel=1e-6, abs=1e-9 * w2.max())
