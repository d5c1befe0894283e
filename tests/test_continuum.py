"""Continuum forms against the reference Bloch data, the thesis's closed forms
(typos corrected, see docs/thesis-notes.md) and finite differences in xi."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from tibrick.theory.continuum import LatticeModel

DATA = Path(__file__).parent / "data" / "lattice_dispersion.json"
REF = json.loads(DATA.read_text())


def model_for(case) -> LatticeModel:
    if case["pattern"] == "hex_spheres":
        p, c = case["particle"], case["contact"]
        return LatticeModel.spheres(p["radius"], p["density"], c["k"], c["h"])
    b, m = case["brick"], case["mortar"]
    return LatticeModel.bricks(case["pattern"], b["length"], b["height"], b["thickness"], b["density"], m["k"], m["h"])


@pytest.fixture(params=range(len(REF["cases"])), ids=[c["name"] for c in REF["cases"]])
def case(request):
    return REF["cases"][request.param]


def test_cfis_equals_reference_bloch_values(case):
    lm = model_for(case)
    for pt in case["dispersion"]:
        w = lm.omega_polar([pt["xi"]], pt["angle_deg"], "cfis")[0]
        np.testing.assert_allclose(w, pt["omega"], rtol=1e-6)


def test_reference_speeds_and_omega_spin(case):
    lm = model_for(case)
    assert lm.omega_spin == pytest.approx(case["omega_spin"], rel=1e-9)
    for sp in case["speeds"]:
        got = lm.speeds([sp["angle_deg"]])
        assert got["p"][0] == pytest.approx(sp["p"], rel=1e-5)
        assert got["s"][0] == pytest.approx(sp["s"], rel=1e-5)


# ---------------------------------------------------------------- issue figures (0.1 %)
def test_long_wave_figures_of_the_issue():
    ch4 = LatticeModel.bricks("running_bond", 0.060, 0.030, 0.040, 1850.0, 5.12e11, 2.22e11)
    sp = ch4.speeds([0, 90])
    assert sp["p"][0] == pytest.approx(4495, rel=1e-3)
    assert sp["p"][1] == pytest.approx(2881, rel=1e-3)
    assert sp["s"] == pytest.approx([1709, 1709], rel=1e-3)
    assert ch4.omega_spin == pytest.approx(2.257e5, rel=1e-3)
    stone = LatticeModel.bricks("running_bond", 0.40, 0.135, 0.27, 2650.0, 2.03e10, 4.69e8)
    assert stone.omega_spin == pytest.approx(12617, rel=1e-3)
    sph = LatticeModel.spheres(0.1, 1800.0, 7e5, 3e5)
    ang = np.linspace(0, 180, 37)
    sps = sph.speeds(ang)
    np.testing.assert_allclose(sps["p"], 69.1, rtol=1e-3)
    np.testing.assert_allclose(sps["s"], 44.6, rtol=1e-3)


@pytest.mark.parametrize("seed", range(4))
def test_table41_and_eq423_closed_forms_random_bricks(seed):
    rng = np.random.default_rng(seed)
    a1, a2, a3 = rng.uniform(0.02, 0.3, 3)
    rho = rng.uniform(1000, 3000)
    k = 10 ** rng.uniform(9, 12)
    h = k * 10 ** rng.uniform(-2, 0.5)
    lm = LatticeModel.bricks("running_bond", 2 * a1, 2 * a2, 2 * a3, rho, k, h)
    zeta, eta = a2 / a1, h / k
    p90 = math.sqrt(2 * k * a2 / rho)
    p0 = math.sqrt(k * a2 * (eta + 4 * zeta) / (2 * rho * zeta ** 2))
    s = math.sqrt(2 * k * a2 * eta * (1 + 4 * eta * zeta) / (rho * (1 + 4 * eta * zeta + 4 * eta * zeta ** 2)))
    sp = lm.speeds([0, 90])
    sp0 = sorted([p0, s])
    sp90 = sorted([p90, s])
    np.testing.assert_allclose([sp["s"][0], sp["p"][0]], sp0, rtol=1e-10)
    np.testing.assert_allclose([sp["s"][1], sp["p"][1]], sp90, rtol=1e-10)
    spin = math.sqrt((3 * k * a1 ** 2 + 12 * h * a1 * a2 + 12 * h * a2 ** 2) / (2 * rho * a1 ** 2 * a2 + 2 * rho * a2 ** 3))
    assert lm.omega_spin == pytest.approx(spin, rel=1e-12)


def test_table31_spheres_closed_forms():
    a, rho, k, h = 0.13, 1500.0, 4e5, 9e5
    lm = LatticeModel.spheres(a, rho, k, h)
    m = rho * 4 / 3 * math.pi * a ** 3
    sp = lm.speeds(np.linspace(0, 360, 25))
    np.testing.assert_allclose(sp["p"], a * math.sqrt(1.5 * (3 * k + h) / m), rtol=1e-10)
    np.testing.assert_allclose(sp["s"], a * math.sqrt(1.5 * (k + h) / m), rtol=1e-10)
    assert lm.omega_spin == pytest.approx(math.sqrt(30 * h / m), rel=1e-12)


# ---------------------------------------------------------------- tensors (App. B)
def test_brick_tensors_appendix_b():
    a1, a2, a3, k, h = 0.03, 0.015, 0.02, 5.12e11, 2.22e11
    t = LatticeModel.bricks("running_bond", 2 * a1, 2 * a2, 2 * a3, 1850, k, h).tensors3d()
    c, q, d, v = t["c"], t["q"], t["d"], t["v"]
    assert c[0, 0, 0, 0] == pytest.approx(a1 / 2 * (4 * k + h * a1 / a2))
    assert c[0, 1, 0, 1] == pytest.approx(a1 / 2 * (4 * h + k * a1 / a2))
    assert c[1, 0, 1, 0] == pytest.approx(2 * h * a2)
    assert c[1, 1, 1, 1] == pytest.approx(2 * k * a2)
    assert q[0, 1, 2] == pytest.approx(-2 * h * a2)
    assert q[1, 0, 2] == pytest.approx(a1 / 2 * (4 * h + k * a1 / a2))
    assert d[2, 2] == pytest.approx(2 * h * a1 + k * a1 ** 2 / (2 * a2) + 2 * h * a2)
    # App. B.2 prints v with the wrong sign and v_2323 garbled; Eq. 4.20 and the CFSTE
    # characteristic equation of Sec. 4.3.1 give these (thesis-notes):
    v1313 = -(a1 ** 2 / 8 * (16 * h * a1 + k * a1 ** 2 / a2 + 4 * h * a2) - k * a1 / (24 * a2) * (a1 ** 3 + 16 * a2 ** 3))
    assert v[0, 2, 0, 2] == pytest.approx(v1313)
    assert v[1, 2, 1, 2] == pytest.approx(-(a1 ** 2 * a2 * k / 3 + 2 * h * a2 ** 3))
    # the in-plane tensors are the same numbers
    t2 = LatticeModel.bricks("running_bond", 2 * a1, 2 * a2, 2 * a3, 1850, k, h).tensors
    assert t2.c[0, 1, 0, 1] == pytest.approx(c[0, 1, 0, 1])
    assert t2.v[0, 0] == pytest.approx(v[0, 2, 0, 2])
    assert t2.d == pytest.approx(d[2, 2])


def test_sphere_tensors_appendix_b():
    a, k, h = 0.1, 7e5, 3e5
    lm = LatticeModel.spheres(a, 1800, k, h)
    t = lm.tensors3d()
    f = lm.volume / (4 * a ** 3)          # the thesis normalises by 4 a^3, not the cell volume
    assert f == pytest.approx(math.sqrt(3))
    c = {key: val * f for key, val in t.items()}
    assert c["c"][0, 0, 0, 0] == pytest.approx(9 * k / (8 * a) + 3 * h / (8 * a))
    assert c["c"][1, 1, 1, 1] == pytest.approx(9 * k / (8 * a) + 3 * h / (8 * a))
    assert c["c"][0, 1, 0, 1] == pytest.approx(3 * k / (8 * a) + 9 * h / (8 * a))
    assert c["c"][0, 0, 1, 1] == pytest.approx(3 * k / (8 * a) - 3 * h / (8 * a))
    assert c["c"][0, 1, 1, 0] == pytest.approx(3 * k / (8 * a) - 3 * h / (8 * a))
    assert c["q"][0, 1, 2] == pytest.approx(-3 * h / (2 * a))
    assert c["q"][1, 0, 2] == pytest.approx(3 * h / (2 * a))
    # B.1 prints d33 = 3h/2a and v = -3h/2a; Eq. 3.25-3.26 need d33 = 3h/a and
    # v = -3ha/2 (the theta-theta entry 3h/a - 3ha xi^2 / 2 of Eq. 3.26; thesis-notes)
    assert c["d"][2, 2] == pytest.approx(3 * h / a)
    assert c["v"][0, 2, 0, 2] == pytest.approx(-3 * h * a / 2)
    assert c["v"][1, 2, 1, 2] == pytest.approx(-3 * h * a / 2)


@pytest.mark.parametrize("which", ["bricks", "stack", "spheres"])
def test_tensors_are_the_taylor_coefficients_of_the_bloch_matrix(which):
    """Independent route: finite differences of the exact D(xi) in xi."""
    lm = {"bricks": LatticeModel.bricks(), "stack": LatticeModel.bricks("stack_bond"),
          "spheres": LatticeModel.spheres()}[which]
    t = lm.tensors
    hstep = 1e-3 * lm.xi_zone_edge(0)
    vol = lm.volume
    d0 = lm.bloch_matrix([[0.0, 0.0]])[0]
    assert d0[2, 2].real == pytest.approx(vol * t.d, rel=1e-12)
    np.testing.assert_allclose(d0[:2, :], 0.0, atol=1e-9 * abs(d0[2, 2]))
    for i in range(2):
        for k in range(2):
            ei = np.eye(2)[i] * hstep
            ek = np.eye(2)[k] * hstep
            dd = (lm.bloch_matrix([ei + ek])[0] - lm.bloch_matrix([ei - ek])[0]
                  - lm.bloch_matrix([-ei + ek])[0] + lm.bloch_matrix([-ei - ek])[0]) / (4 * hstep ** 2)
            # d2 D / dxi_i dxi_k = V (c_ijkl + c_kjil) on the uu block
            want = vol * (t.c[i, :, k, :] + t.c[k, :, i, :])
            np.testing.assert_allclose(dd[:2, :2].real, want, rtol=1e-5, atol=1e-5 * np.abs(vol * t.c).max())
            np.testing.assert_allclose(dd[2, 2].real, vol * (t.v[i, k] + t.v[k, i]), rtol=1e-5,
                                       atol=1e-5 * np.abs(vol * t.v).max())
        e = np.eye(2)[i] * hstep
        d1 = (lm.bloch_matrix([e])[0] - lm.bloch_matrix([-e])[0]) / (2 * hstep)
        np.testing.assert_allclose(d1[:2, 2], 1j * vol * t.q[:, i], rtol=1e-5, atol=1e-5 * np.abs(vol * t.q).max())


# ---------------------------------------------------------------- closed-form dispersion
def test_sphere_gec_and_cfste_closed_forms():
    """Eq. 3.28 and 3.29 with their typos corrected (thesis-notes)."""
    a, rho, k, h = 0.1, 1800.0, 7e5, 3e5
    lm = LatticeModel.spheres(a, rho, k, h)
    m = lm.mass
    x = np.linspace(0.05, 1.4, 12)
    xi = x / a
    A = (k / a) ** 2 * x ** 4 + 2 * k / a * h / a * x ** 2 * (3 * x ** 2 - 20) + (h / a) ** 2 * (400 + 40 * x ** 2 + 9 * x ** 4)
    gec = np.sort(np.stack([3 / (2 * m) * (3 * k + h) * x ** 2,
                            3 / (4 * m) * (x ** 2 * (k + 3 * h) + 20 * h - a * np.sqrt(A)),
                            3 / (4 * m) * (x ** 2 * (k + 3 * h) + 20 * h + a * np.sqrt(A))], 1), 1)
    B = (k / a) ** 2 * x ** 4 + 2 * k / a * h / a * x ** 2 * (13 * x ** 2 - 20) + (h / a) ** 2 * (400 - 360 * x ** 2 + 169 * x ** 4)
    cf = np.stack([3 / (2 * m) * (3 * k + h) * x ** 2,
                   3 / (4 * m) * (x ** 2 * k + (20 - 7 * x ** 2) * h - a * np.sqrt(B)),
                   3 / (4 * m) * (x ** 2 * k + (20 - 7 * x ** 2) * h + a * np.sqrt(B))], 1)
    cf = np.sort(cf, 1)
    for ang in (0.0, 17.0, 90.0):
        w = lm.omega_polar(xi, ang, "gec")
        np.testing.assert_allclose(np.sign(w) * w ** 2, gec, rtol=1e-9)
        w = lm.omega_polar(xi, ang, "cfste")
        np.testing.assert_allclose(np.sign(w) * w ** 2, cf, rtol=1e-9, atol=1e-9 * cf.max())


@pytest.mark.parametrize("model", ["gec", "cfste"])
def test_brick_characteristic_matrices_sec431(model):
    """Entries of the Sec. 4.3.1 matrices (the coupling carries the factor i; the GEC
    sin^2 coefficient of A33 corrected to +a1^2 a2 k / 6, see thesis-notes)."""
    a1, a2, a3, rho, k, h = 0.03, 0.015, 0.02, 1850.0, 5.12e11, 2.22e11
    lm = LatticeModel.bricks("running_bond", 2 * a1, 2 * a2, 2 * a3, rho, k, h)
    for ang in (0.0, 30.0, 72.0, 90.0):
        th = math.radians(ang)
        cs, sn = math.cos(th), math.sin(th)
        for xi in (3.0, 20.0, 45.0):
            dm = lm.dynamical_matrix(lm.polar([xi], ang), model)[0] / lm.volume
            a11 = a1 / 2 * (a1 * h / a2 + 4 * k) * xi ** 2 * cs ** 2 + 2 * a2 * h * xi ** 2 * sn ** 2
            a22 = a1 / 2 * (4 * h + a1 * k / a2) * xi ** 2 * cs ** 2 + 2 * a2 * k * xi ** 2 * sn ** 2
            if model == "gec":
                a33 = (2 * a1 * h + 2 * a2 * h + a1 ** 2 / (2 * a2) * k
                       + a1 * (a1 ** 3 + 16 * a2 ** 3) * k / (24 * a2) * xi ** 2 * cs ** 2
                       + a1 ** 2 * a2 / 6 * k * xi ** 2 * sn ** 2)
            else:
                a33 = (2 * a1 * h + 2 * a2 * h + a1 ** 2 / (2 * a2) * k
                       + (a1 * (a1 ** 3 + 16 * a2 ** 3) * k / (24 * a2)
                          - a1 ** 2 / 8 * (16 * a1 * h + 4 * a2 * h + a1 ** 2 * k / a2)) * xi ** 2 * cs ** 2
                       + (-2 * a2 ** 3 * h - a1 ** 2 * a2 / 3 * k) * xi ** 2 * sn ** 2)
            scale = abs(a33)
            np.testing.assert_allclose(dm[0, 0].real, a11, rtol=1e-10, atol=1e-12 * scale)
            np.testing.assert_allclose(dm[1, 1].real, a22, rtol=1e-10, atol=1e-12 * scale)
            assert abs(dm[0, 1]) < 1e-12 * scale
            np.testing.assert_allclose(dm[0, 2], 1j * (-2 * a2 * h * xi * sn), rtol=1e-10, atol=1e-12 * scale)
            np.testing.assert_allclose(dm[1, 2], 1j * a1 / 2 * (4 * h + a1 * k / a2) * xi * cs, rtol=1e-10,
                                       atol=1e-12 * scale)
            np.testing.assert_allclose(dm[2, 2].real, a33, rtol=1e-10)
            np.testing.assert_allclose(dm, np.conj(dm.T), atol=1e-12 * scale)


def test_cfis_equals_eq422_sums():
    """Eq. 4.22 typed from the thesis blocks: 4 sum K sin^2, 2i sum K^ sin, 4 K- cos^2 + 4 K= sin^2."""
    from tibrick.operators.contact import thesis_blocks
    lm = LatticeModel.bricks()
    rng = np.random.default_rng(3)
    xi = rng.uniform(-60, 60, (20, 2))
    got = lm.bloch_matrix(xi)
    for n, x in enumerate(xi):
        dm = np.zeros((3, 3), complex)
        for c in lm.cell.contacts:
            b = thesis_blocks(c, lm.k, lm.h)              # 3x3 blocks over 3D components
            ph = float(x @ c.arm_a[:2])
            dm[:2, :2] += 4 * b["K"][:2, :2] * math.sin(ph) ** 2
            dm[:2, 2] += 2j * b["K_hat"][:2, 2] * math.sin(2 * ph)
            dm[2, :2] += -2j * b["K_hat"][:2, 2] * math.sin(2 * ph)
            dm[2, 2] += 4 * b["K_bar"][2, 2] * math.cos(ph) ** 2 + 4 * b["K_dbar"][2, 2] * math.sin(ph) ** 2
        np.testing.assert_allclose(got[n], dm, rtol=1e-12, atol=1e-9 * abs(dm[2, 2]))


# ---------------------------------------------------------------- models agree at long waves
@pytest.mark.parametrize("which", ["bricks", "stone", "spheres"])
@pytest.mark.parametrize("angle", [0.0, 33.0, 90.0])
def test_gec_cfste_converge_to_cfis_as_xi_squared(which, angle):
    lm = {"bricks": LatticeModel.bricks(), "spheres": LatticeModel.spheres(),
          "stone": LatticeModel.bricks("running_bond", 0.40, 0.135, 0.27, 2650.0, 2.03e10, 4.69e8)}[which]
    a = lm.xi_scale(angle)
    xa = np.geomspace(0.01, 0.08, 6)
    xi = xa / a
    exact = lm.omega_polar(xi, angle, "cfis")
    sp = lm.speeds([angle])
    # the long-wave speeds are the same for all three models
    for model in ("gec", "cfste", "cfis"):
        w = lm.omega_polar(xi[:1], angle, model)[0]
        np.testing.assert_allclose(np.sort(w[:2] / xi[0]), [sp["s"][0], sp["p"][0]], rtol=2e-3)
    for model in ("gec", "cfste"):
        w = lm.omega_polar(xi, angle, model)
        for br in (0, 1):                                  # the two acoustic branches
            err = np.abs(w[:, br] / exact[:, br] - 1)
            slope = np.polyfit(np.log(xa), np.log(err), 1)[0]
            assert slope == pytest.approx(2.0, abs=0.1), (model, br, err)


def test_sphere_isotropy_cfis_long_waves():
    lm = LatticeModel.spheres()
    xi = 0.02 / 0.1
    w = np.array([lm.omega_polar([xi], a)[0] for a in (0, 30, 90)])
    np.testing.assert_allclose(w / w[0], 1, rtol=1e-4)


def test_modes_solve_the_eigenproblem_and_branch_labels():
    lm = LatticeModel.bricks()
    xi = lm.polar(np.linspace(1, 50, 9), 90.0)
    for model in ("gec", "cfste", "cfis"):
        w, vec = lm.modes(xi, model)
        dm = lm.dynamical_matrix(xi, model)
        res = dm @ vec - (np.sign(w) * w ** 2)[:, None, :] * lm.mass_diag[None, :, None] * vec
        assert np.abs(res).max() < 1e-6 * np.abs(dm).max()
    br = lm.branches(np.linspace(0.5, 50, 200), 90.0)
    # vertical: the p-wave is pure u2 at long waves and slower than omega_spin
    sp = lm.speeds([90])
    assert br["p"][0] / 0.5 == pytest.approx(sp["p"][0], rel=1e-3)
    assert br["s"][0] / 0.5 == pytest.approx(sp["s"][0], rel=1e-3)
    assert br["r"][0] == pytest.approx(lm.omega_spin, rel=1e-3)
    np.testing.assert_allclose(np.sort(np.stack([br["p"], br["s"], br["r"]], 1), 1),
                               lm.omega_polar(np.linspace(0.5, 50, 200), 90.0), rtol=1e-12)


def test_negative_omega_squared_is_reported_signed():
    lm = LatticeModel.spheres()
    # CFSTE's theta-theta entry 3h/a - 3ha xi^2/2 turns negative beyond xi a = sqrt(2)
    w = lm.omega_polar([1.9 / 0.1], 0.0, "cfste")[0]
    assert w.min() < 0


def test_zone_edge():
    lm = LatticeModel.bricks()
    # along a course the 2D zone reaches xi a1 = pi (the offset courses halve the period);
    # a single horizontal strip of bricks is sampled at 2 a1, Nyquist xi a1 = pi/2
    assert lm.xi_zone_edge(0.0) * 0.03 == pytest.approx(math.pi)
    assert lm.xi_zone_edge(90.0) * 0.015 == pytest.approx(math.pi / 2)
    sph = LatticeModel.spheres()
    assert sph.xi_zone_edge(90.0) * 0.1 == pytest.approx(math.pi / math.sqrt(3))
