"""Contact operators: derived from the energy, checked by independent routes."""
import functools
import math

import numpy as np
import pytest
import sympy as sp
from scipy import integrate

from tibrick.operators import contact as C
from tibrick.geometry import lattice as L

K_BR, H_BR = 5.12e11, 2.22e11
K_SP, H_SP = 7e5, 3e5


def brick_cell(pattern="running_bond"):
    return L.unit_cell(pattern, L.box(0.03, 0.015, 0.02))


def all_contacts():
    """Lattice contacts plus half-brick contacts from a straight wall edge."""
    out = [(c, K_BR, H_BR) for c in brick_cell().contacts]
    out += [(c, K_BR, H_BR) for c in brick_cell("stack_bond").contacts]
    out += [(c, K_SP, H_SP) for c in L.unit_cell("hex_spheres", L.sphere(0.1)).contacts]
    full, half = L.box(0.03, 0.015, 0.02), L.box(0.015, 0.015, 0.02)
    # a half brick at the left end of an offset course, touching the full brick beside it
    # and the two bricks of the course below
    c1 = L.touching(half, [0.015, 0.03], full, [0.06, 0.03])
    c2 = L.touching(full, [0.03, 0.0], half, [0.015, 0.03])
    assert c1 is not None and c2 is not None
    assert not np.allclose(c2.arm_a, -c2.arm_b)          # off-centre contact
    out += [(c1, K_BR, H_BR), (c2, K_BR, H_BR)]
    return out


def test_lattice_cells_match_thesis_tables():
    cell = brick_cell()
    a1, a2 = 0.03, 0.015
    r = [c.arm_a[:2] for c in cell.contacts]
    np.testing.assert_allclose(r, [[a1, 0], [a1 / 2, a2], [-a1 / 2, a2]], atol=1e-15)   # Table A.2
    np.testing.assert_allclose([c.n[:2] for c in cell.contacts], [[1, 0], [0, 1], [0, 1]])
    np.testing.assert_allclose([c.t[:2] for c in cell.contacts], [[0, 1], [-1, 0], [-1, 0]])
    assert [c.half_t for c in cell.contacts] == pytest.approx([a2, a1 / 2, a1 / 2])
    hexc = L.unit_cell("hex_spheres", L.sphere(0.1))
    assert len(hexc.contacts) == 3
    for c in hexc.contacts:                               # Table A.1 frame: t = s x n, n = t x s
        np.testing.assert_allclose(np.cross(c.t, c.s), c.n, atol=1e-15)
        assert np.linalg.norm(c.offset) == pytest.approx(0.2)
    assert len(brick_cell("stack_bond").contacts) == 2


N_CONTACTS = 10          # 3 running bond, 2 stack bond, 3 hex spheres, 2 half-brick (off-centre)
HALF_BRICK = (8, 9)


def test_all_contacts_count():
    assert len(all_contacts()) == N_CONTACTS
    for i in HALF_BRICK:                                 # the two off-centre ones are where they should be
        assert not np.allclose(all_contacts()[i][0].arm_a, -all_contacts()[i][0].arm_b)


@pytest.mark.parametrize("idx", range(N_CONTACTS))
def test_pair_operator_symmetric_psd_and_null_space(idx):
    c, kn, kt = all_contacts()[idx]
    for plane in (False, True):
        p = C.pair_matrix(c, kn, kt, plane=plane)
        np.testing.assert_allclose(p, p.T, rtol=0, atol=1e-12 * np.abs(p).max())
        ev = np.linalg.eigvalsh(p)
        tol = 1e-10 * ev.max()
        assert ev.min() > -tol
        null = int((ev < tol).sum())
        rigid = C.rigid_modes(c, plane=plane)
        # rigid-body motions of the pair carry no energy
        assert np.abs(p @ rigid).max() < 1e-9 * np.abs(p).max() * max(1.0, np.abs(rigid).max())
        if c.is_point:
            # a point spring (Eq. 3.1) sees only theta_A + theta_B: the pair can also
            # counter-rotate (theta_A = -theta_B) freely, one extra mode in 2D, three in 3D
            assert null == (4 if plane else 9)
        else:
            assert null == rigid.shape[1]


def _energy_eq42(c, kn, kt, qa, qb):
    """Eq. 4.1 + 4.2 integrated by scipy.dblquad (independent of the quadrature)."""
    ua, ta, ub, tb = qa[:3], qa[3:], qb[:3], qb[3:]

    def dens(xs, xt):
        rho = xt * c.t + xs * c.s
        lvec = ub + np.cross(tb, c.arm_b + rho) - ua - np.cross(ta, c.arm_a + rho)
        return 0.5 * (kn * (c.n @ lvec) ** 2 + kt * ((c.t @ lvec) ** 2 + (c.s @ lvec) ** 2))

    if c.is_point:
        return dens(0.0, 0.0)
    val, _ = integrate.dblquad(dens, -c.half_t, c.half_t, -c.half_s, c.half_s, epsabs=0, epsrel=1e-12)
    return val


@pytest.mark.parametrize("idx", [0, 1, 4, 5, 6, *HALF_BRICK])
def test_energy_and_forces_against_direct_integration(idx):
    c, kn, kt = all_contacts()[idx]
    rng = np.random.default_rng(idx)
    p = C.pair_matrix(c, kn, kt)
    scale = np.array([1e-4] * 3 + [1e-3] * 3)
    qa, qb = rng.standard_normal(6) * scale, rng.standard_normal(6) * scale
    e_ref = _energy_eq42(c, kn, kt, qa, qb)
    assert C.energy(p, qa, qb) == pytest.approx(e_ref, rel=1e-10)
    fa, fb = C.forces(p, qa, qb)
    # forces = minus the central finite-difference gradient of the energy
    q = np.concatenate([qa, qb])
    grad = np.zeros(12)
    for i in range(12):
        hstep = 1e-6 * scale[i % 6]
        qp, qm = q.copy(), q.copy()
        qp[i] += hstep
        qm[i] -= hstep
        grad[i] = (_energy_eq42(c, kn, kt, qp[:6], qp[6:]) - _energy_eq42(c, kn, kt, qm[:6], qm[6:])) / (2 * hstep)
    f = np.concatenate([fa, fb])
    np.testing.assert_allclose(f, -grad, rtol=1e-6, atol=1e-7 * np.abs(f).max())


def test_pair_operator_equals_sympy_hessian_of_eq42():
    """Symbolic route: integrate Eq. 4.2 exactly with sympy, take the Hessian."""
    c = brick_cell().contacts[1]
    kn, kt = sp.symbols("k h", positive=True)
    xt, xs = sp.symbols("x_t x_s", real=True)
    q = sp.symbols("q0:12", real=True)
    ua, ta, ub, tb = [sp.Matrix(q[i:i + 3]) for i in (0, 3, 6, 9)]
    vec = lambda a: sp.Matrix([sp.nsimplify(x) for x in a])
    n, t, s = vec(c.n), vec(c.t), vec(c.s)
    r = vec(np.round(c.arm_a, 12))
    rho = xt * t + xs * s
    # thesis Eq. 4.1 in its own form (arm_b = -r)
    lv = (ub - ua) - (tb + ta).cross(r) + (tb - ta).cross(rho)
    dens = sp.Rational(1, 2) * (kn * n.dot(lv) ** 2 + kt * (t.dot(lv) ** 2 + s.dot(lv) ** 2))
    bt, bs = sp.nsimplify(c.half_t), sp.nsimplify(c.half_s)
    energy = sp.integrate(sp.expand(dens), (xt, -bt, bt), (xs, -bs, bs))
    hess = sp.hessian(energy, q)
    num = np.array(hess.subs({kn: K_BR, kt: H_BR}).evalf(), dtype=float)
    np.testing.assert_allclose(C.pair_matrix(c, K_BR, H_BR), num, rtol=1e-12, atol=1e-9 * np.abs(num).max())


def _closed_blocks_bricks(c, k, h):
    """Eq. 4.5 typed in, for comparison only."""
    area = c.area
    r = c.arm_a
    frame = [(k, c.n), (h, c.t), (h, c.s)]
    kk = area * sum(kc * np.outer(v, v) for kc, v in frame)
    khat = area * sum(kc * np.outer(v, np.cross(r, v)) for kc, v in frame)
    kbar = area * sum(kc * np.outer(np.cross(r, v), np.cross(r, v)) for kc, v in frame)
    bt, bs = c.half_t, c.half_s
    kdbar = area / 3 * (h * (bs ** 2 + bt ** 2) * np.outer(c.n, c.n) + k * bs ** 2 * np.outer(c.t, c.t)
                        + k * bt ** 2 * np.outer(c.s, c.s))
    return {"K": kk, "K_hat": khat, "K_bar": kbar, "K_dbar": kdbar}


@pytest.mark.parametrize("pattern", ["running_bond", "stack_bond"])
def test_blocks_equal_eq45(pattern):
    for c in brick_cell(pattern).contacts:
        got = C.thesis_blocks(c, K_BR, H_BR)
        ref = _closed_blocks_bricks(c, K_BR, H_BR)
        for name in ref:
            np.testing.assert_allclose(got[name], ref[name], rtol=1e-12, atol=1e-12 * np.abs(ref["K"]).max())


def test_blocks_equal_eq33_spheres():
    a = 0.1
    for c in L.unit_cell("hex_spheres", L.sphere(a)).contacts:
        got = C.thesis_blocks(c, K_SP, H_SP)
        n, t, s = c.n, c.t, c.s
        np.testing.assert_allclose(got["K"], K_SP * np.outer(n, n) + H_SP * (np.outer(t, t) + np.outer(s, s)), atol=1e-9)
        np.testing.assert_allclose(got["K_hat"], a * H_SP * (np.outer(t, s) - np.outer(s, t)), atol=1e-9)
        np.testing.assert_allclose(got["K_bar"], a * a * H_SP * (np.outer(t, t) + np.outer(s, s)), atol=1e-9)
        np.testing.assert_allclose(got["K_dbar"], 0.0, atol=1e-9)


def test_linear_in_spring_constants():
    c = brick_cell().contacts[0]
    p = C.pair_matrix(c, 2.0, 3.0)
    np.testing.assert_allclose(p, 2.0 * C.pair_matrix(c, 1.0, 0.0) + 3.0 * C.pair_matrix(c, 0.0, 1.0), rtol=1e-13)


def test_touching_rejects_corner_and_gap():
    b = L.box(0.03, 0.015, 0.02)
    assert L.touching(b, [0, 0], b, [0.06, 0.03]) is None       # corner only
    assert L.touching(b, [0, 0], b, [0.0601, 0.0]) is None      # gap
    s = L.sphere(0.1)
    assert L.touching(s, [0, 0], s, [0.2, 0.0]) is not None
    assert L.touching(s, [0, 0], s, [0.2 * math.cos(0.3), 0.2 * math.sin(0.3) + 1e-3]) is None


def test_straight_wall_half_bricks_against_the_energy():
    """A straight-edged running bond wall (half blocks close its odd courses, off-centre
    contacts on both sides): the assembled K's energy 1/2 u.K.u and forces -K u equal
    the direct integration of Eq. 4.2 over every contact face of the built model, and
    -K u equals the central finite difference of that energy."""
    from tibrick.geometry.builder import build_wall
    from tibrick.operators import assemble

    m = build_wall("running_bond", 3, 4, a=(0.03, 0.015, 0.02), k=K_BR, h=H_BR, edges="straight")
    halves = np.flatnonzero(np.isclose(m.half[:, 0], 0.015))
    assert len(halves) == 4                              # 2 per odd course
    off = [c for c in m.type_contacts if not np.allclose(c.arm_a, -c.arm_b)]
    assert len(off) >= 2
    K = assemble.stiffness_matrix(m).toarray()
    rng = np.random.default_rng(3)
    u = rng.standard_normal((m.n_bodies, 3)) * np.array([1e-4, 1e-4, 1e-3])

    def energy(u, rule=None):
        """Eq. 4.2 summed over the contacts: scipy.dblquad (rule None) or a 3 x 3 Gauss rule
        (exact for the quadratic density, and not the 2 x 2 rule of the code under test)."""
        tot = 0.0
        for a, b, t in zip(m.contact_a, m.contact_b, m.contact_type):
            c = m.type_contacts[t]
            qa, qb = np.zeros(6), np.zeros(6)
            qa[[0, 1, 5]], qb[[0, 1, 5]] = u[a], u[b]
            if rule is None:
                tot += _energy_eq42(c, K_BR, H_BR, qa, qb)
                continue
            xg, wg = rule
            for xt, wt in zip(xg * c.half_t, wg * c.half_t):
                for xs, ws in zip(xg * c.half_s, wg * c.half_s):
                    rho = xt * c.t + xs * c.s
                    lv = qb[:3] + np.cross(qb[3:], c.arm_b + rho) - qa[:3] - np.cross(qa[3:], c.arm_a + rho)
                    tot += wt * ws * 0.5 * (K_BR * (c.n @ lv) ** 2 + H_BR * ((c.t @ lv) ** 2 + (c.s @ lv) ** 2))
        return tot

    q = u.reshape(-1)
    e_ref = energy(u)
    assert 0.5 * q @ K @ q == pytest.approx(e_ref, rel=1e-10)
    gauss3 = np.polynomial.legendre.leggauss(3)
    assert energy(u, gauss3) == pytest.approx(e_ref, rel=1e-10)
    energy = functools.partial(energy, rule=gauss3)
    # the generalised forces on a half block and on a full block beside it, by FD of the energy
    for body in (int(halves[0]), int(halves[0]) + 1):
        for d in range(3):
            hstep = 1e-6 * (1e-3 if d == 2 else 1e-4)
            up, um = u.copy(), u.copy()
            up[body, d] += hstep
            um[body, d] -= hstep
            fd = -(energy(up) - energy(um)) / (2 * hstep)
            assert (-K @ q)[3 * body + d] == pytest.approx(fd, rel=1e-6, abs=1e-9 * np.abs(K @ q).max())


def test_snapped_offsets_give_mirror_contacts_exactly():
    """touching rounds the centre offset to 12 decimals of the size (lattice.snap_offset):
    odd, within 5e-13 of the size, and the running bond's mirror-image neighbours, whose
    offsets carry different round-off, get exactly mirrored geometry and pair operators
    (equal magnitudes entry for entry: what terms.factorise shares products on)."""
    rng = np.random.default_rng(4)
    d = rng.standard_normal((50, 3)) * 0.05
    s = L.snap_offset(d, 0.03)
    assert np.array_equal(L.snap_offset(-d, 0.03), -s)
    assert np.abs(s - d).max() <= 5.0001e-13 * 0.03
    shape = L.box(0.03, 0.015, 0.02)
    eps = 3e-17                                      # the round-off of absolute positions
    bl = L.touching(shape, np.zeros(2), shape, np.array([-0.03 + eps, -0.03 - eps]))
    br = L.touching(shape, np.zeros(2), shape, np.array([0.03 - 2 * eps, -0.03]))
    assert bl.half_t == br.half_t == 0.015
    assert np.array_equal(bl.arm_a * [-1, 1, 1], br.arm_a) and np.array_equal(bl.arm_b * [-1, 1, 1], br.arm_b)
    for kn, kt in ((1.0, 0.0), (0.0, 1.0)):          # the model's two basis operators (in plane)
        pa, pb = C.pair_matrix(bl, kn, kt, plane=True), C.pair_matrix(br, kn, kt, plane=True)
        assert np.array_equal(np.abs(pa), np.abs(pb))
