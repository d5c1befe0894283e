"""Neighbour strains, analytic wavefronts, sections and crest tracking."""
import math

import numpy as np
import pytest

from tibrick.analysis import fields as F
from tibrick.analysis import fronts as W
from tibrick.theory.continuum import LatticeModel

A1, A2 = 0.03, 0.015


def running_bond(nx, ny, a1=A1, a2=A2, straight=False):
    """Centres of a running-bond wall: courses at y = 2 a2 j, x offset a1 (j mod 2).
    straight: odd courses closed by half blocks (centres a1/2 inside the even courses' ends)."""
    pts, half = [], []
    for j in range(ny):
        off = a1 * (j % 2)
        for i in range(nx):
            pts.append((2 * a1 * i + off, 2 * a2 * j))
            half.append((a1, a2))
        if straight and j % 2 == 1:
            pts[-1] = None                         # the last full block would stick out
            half[-1] = None
            pts.append((-0.5 * a1, 2 * a2 * j))     # half block at the left end
            half.append((0.5 * a1, a2))
            pts.append((2 * a1 * (nx - 1) + 0.5 * a1, 2 * a2 * j))   # and at the right end
            half.append((0.5 * a1, a2))
    keep = [k for k, p in enumerate(pts) if p is not None]
    return np.array([pts[k] for k in keep], float), np.array([half[k] for k in keep], float)


def hex_centres(n, r=0.1):
    j, i = np.mgrid[-n:n + 1, -n:n + 1]
    return np.column_stack([r * (2 * i + j).ravel(), math.sqrt(3) * r * j.ravel()])


# ---------------------------------------------------------------------------- neighbours
def test_running_bond_neighbours_and_half_blocks():
    x, half = running_bond(12, 9, straight=True)
    hb = F.box_half_sizes(x, (A1, A2))
    np.testing.assert_allclose(hb, half, atol=1e-15)
    np.testing.assert_allclose(F.box_half_sizes(x), half, atol=1e-12)       # inferred a1, a2
    tab = F.neighbour_table(x, "box", (A1, A2))
    deg = (tab >= 0).sum(1)
    inner = ((x[:, 0] > 2 * A1) & (x[:, 0] < 2 * A1 * 10) & (x[:, 1] > 0) & (x[:, 1] < 16 * A2))
    assert tab.shape == (len(x), 6)
    assert (deg[inner] == 6).all()
    assert (deg[(hb[:, 0] < A1) & (x[:, 1] < 16 * A2)] == 3).all()          # half block: 1 + 1 + 1
    # symmetric, and every pair really touches along a face
    pairs = F.neighbour_pairs(x, "box", (A1, A2))
    d = np.abs(x[pairs[:, 1]] - x[pairs[:, 0]])
    s = hb[pairs[:, 0]] + hb[pairs[:, 1]]
    face_x = np.isclose(d[:, 0], s[:, 0]) & (d[:, 1] < s[:, 1])
    face_y = np.isclose(d[:, 1], s[:, 1]) & (d[:, 0] < s[:, 0])
    assert (face_x | face_y).all()
    for i in range(len(x)):
        for j in tab[i][tab[i] >= 0]:
            assert i in tab[j]


def test_sphere_neighbours_and_table_input():
    x = hex_centres(6)
    tab = F.neighbour_table(x, "sphere", radius=0.1)
    r = np.hypot(*x.T)
    assert ((tab >= 0).sum(1)[r < 0.8] == 6).all()
    assert (F.neighbour_table(x, "sphere") == tab).all()                     # radius inferred
    pairs = F.neighbour_pairs(x, "sphere", radius=0.1)
    assert (F.as_table(pairs, len(x)) == tab).all()


# ---------------------------------------------------------------------------- strains
G = np.array([[1.3e-3, -0.4e-3], [0.9e-3, -0.7e-3]])


@pytest.mark.parametrize("straight", [False, True])
def test_affine_field_gives_exact_strains(straight):
    x, _ = running_bond(14, 11, straight=straight)
    u = np.zeros((len(x), 3))
    u[:, :2] = x @ G.T + np.array([2e-3, -1e-3])
    u[:, 2] = 0.01 * np.random.default_rng(0).standard_normal(len(x))    # theta3 is not used
    tab = F.neighbour_table(x, "box", (A1, A2))
    st = F.strain_fields(x, u, tab)
    e = 0.5 * (G + G.T)
    hyd = 0.5 * (e[0, 0] + e[1, 1])
    shear = math.sqrt((0.5 * (e[0, 0] - e[1, 1])) ** 2 + e[0, 1] ** 2)
    # least squares is exact for an affine field wherever the offsets span the plane,
    # so at interior and edge bodies alike
    ok = np.isfinite(st["hydrostatic"])
    assert ok.mean() > 0.99
    np.testing.assert_allclose(st["hydrostatic"][ok], hyd, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(st["max_shear"][ok], shear, rtol=1e-9, atol=1e-15)
    gr = F.displacement_gradient(x, u, tab)
    np.testing.assert_allclose(gr[ok], np.broadcast_to(G, gr[ok].shape), atol=1e-14)
    # principal strains: max_shear is the radius of Mohr's circle
    ev = np.linalg.eigvalsh(e)
    assert shear == pytest.approx(0.5 * (ev[1] - ev[0]), rel=1e-12)
    assert hyd == pytest.approx(0.5 * (ev[1] + ev[0]), rel=1e-12)


def test_rigid_rotation_gives_zero_strain():
    x, _ = running_bond(10, 8, straight=True)
    w = 2e-3
    u = np.zeros((len(x), 3))
    u[:, 0], u[:, 1], u[:, 2] = -w * x[:, 1] + 1e-3, w * x[:, 0], w
    st = F.strain_fields(x, u, F.neighbour_table(x, "box", (A1, A2)))
    assert np.nanmax(np.abs(st["hydrostatic"])) < 1e-15
    assert np.nanmax(st["max_shear"]) < 1e-15
    xs = hex_centres(5)
    us = np.zeros((len(xs), 3))
    us[:, 0], us[:, 1] = -w * xs[:, 1], w * xs[:, 0]
    sts = F.strain_fields(xs, us, F.neighbour_table(xs, "sphere", radius=0.1))
    assert np.nanmax(np.abs(sts["hydrostatic"])) < 1e-15
    assert np.nanmax(sts["max_shear"]) < 1e-15


def test_field_names():
    x, _ = running_bond(6, 5)
    u = np.random.default_rng(1).standard_normal((len(x), 3))
    np.testing.assert_allclose(F.field("umag", x, u), np.hypot(u[:, 0], u[:, 1]))
    for k, name in enumerate(("u1", "u2", "theta3")):
        np.testing.assert_array_equal(F.field(name, x, u), u[:, k])
    h = F.field("hydrostatic", x, u, shape_kind="box", half=(A1, A2))
    assert h.shape == (len(x),)
    out = F.fields(F.FIELD_NAMES, x, u, shape_kind="box", half=(A1, A2))
    np.testing.assert_allclose(out["hydrostatic"], h)
    with pytest.raises(ValueError):
        F.field("hydrostatic", x, u)
    with pytest.raises(ValueError):
        F.field("nope", x, u)


def test_strains_are_fast_enough():
    """1.5e5 bodies: neighbours from centres and strains in well under a few seconds."""
    import time
    x, _ = running_bond(340, 440)
    u = np.random.default_rng(2).standard_normal((len(x), 3))
    t0 = time.perf_counter()
    tab = F.neighbour_table(x, "box", (A1, A2))
    F.strain_fields(x, u, tab)
    assert time.perf_counter() - t0 < 5.0


# ---------------------------------------------------------------------------- wavefronts
def test_isotropic_surface_is_a_circle():
    for speeds in (1234.5, {"p": 1234.5, "s": 700.0}, lambda a: np.full(np.shape(a), 1234.5)):
        pts = W.wave_surface(speeds, 2e-3, "p", n=361, center=(1.0, -2.0))
        r = np.hypot(pts[:, 0] - 1.0, pts[:, 1] + 2.0)
        np.testing.assert_allclose(r, 1234.5 * 2e-3, rtol=1e-12)
    lm = LatticeModel.spheres()
    for wave in ("p", "s"):
        c = lm.speeds([0.0])[wave][0]
        pts = W.wave_surface(lm, 1.0, wave)
        np.testing.assert_allclose(np.hypot(*pts.T), c, rtol=1e-7)
        assert W.front_distance(lm, 1.0, 33.0, wave) == pytest.approx(c, rel=1e-7)


@pytest.mark.parametrize("wave", ["p", "s"])
def test_brick_wave_surface(wave):
    lm = LatticeModel.bricks()
    t = 2e-3
    n = 1441
    phi = np.linspace(0, 2 * np.pi, n)
    nvec = np.column_stack([np.cos(phi), np.sin(phi)])
    c = lm.speeds(np.degrees(phi))[wave]
    X = W.wave_surface(lm, t, wave, n)
    P = W.phase_front(lm, t, wave, n)
    np.testing.assert_allclose(np.hypot(*P.T), c * t, rtol=1e-12)
    # on the axes the surface passes through c(0) t and c(90) t
    c0, c90 = lm.speeds([0.0, 90.0])[wave]
    np.testing.assert_allclose(X[0], [c0 * t, 0.0], atol=1e-6 * c0 * t)
    np.testing.assert_allclose(X[(n - 1) // 4], [0.0, c90 * t], atol=1e-6 * c0 * t)
    assert W.front_distance(lm, t, 0.0, wave) == pytest.approx(c0 * t, rel=1e-6)
    assert W.front_distance(lm, t, 90.0, wave) == pytest.approx(c90 * t, rel=1e-6)
    # pedal-curve property: x(phi) . n(phi) = c(phi) t, so |x(phi)| >= c(phi) t
    np.testing.assert_allclose((X * nvec).sum(1), c * t, rtol=1e-9)
    assert (np.hypot(*X.T) >= c * t * (1 - 1e-12)).all()
    # anisotropic: somewhere strictly outside
    assert (np.hypot(*X.T) - c * t).max() > 0.02 * c.max() * t
    gv = W.group_velocity(lm, np.degrees(phi[:50]), wave)
    np.testing.assert_allclose(gv * t, X[:50], rtol=1e-12, atol=1e-15)


def test_p_surface_is_convex_inside_phase_curve_and_s_has_cusps():
    lm = LatticeModel.bricks()
    t = 1e-3
    for ang in np.arange(0.0, 360.0, 7.5):
        rw = W.front_distances(lm, t, ang, "p")
        assert len(rw) == 1
        assert rw[0] <= W.front_distance(lm, t, ang, "p", surface="phase") * (1 + 1e-5)
    # ... and strictly inside off the axes (the phase curve over-predicts the front there)
    assert W.front_distance(lm, t, 20.0, "p") < 0.95 * W.front_distance(lm, t, 20.0, "p", surface="phase")
    # the quasi-shear front folds into cusps near the diagonals: 3 crossings along 45 deg
    assert len(W.front_distances(lm, t, 45.0, "s")) == 3
    assert len(W.front_distances(lm, t, 0.0, "s")) == 1


# ---------------------------------------------------------------------------- sections, crests
def test_section_profile():
    x, _ = running_bond(40, 60)
    x = x - 0.5 * (x.min(0) + x.max(0))
    vals = x[:, 1].copy()
    prof = W.section_profile(x, vals, (0.0, 0.0), "vertical", width=2 * A1 + 1e-9)
    assert np.all(np.diff(prof.dist) >= 0)
    assert np.all(np.abs(x[prof.index, 0]) <= A1 + 1e-9)
    np.testing.assert_allclose(prof.values, prof.dist)
    one = W.section_profile(x, vals, (0.0, 0.0), 90.0, 2 * A1 + 1e-9, one_sided=True)
    assert one.dist.min() >= 0 and len(one.dist) < len(prof.dist)
    hor = W.section_profile(x, x[:, 0], (0.0, 0.0), (1.0, 0.0), 2 * A2 + 1e-9, bin=2 * A1)
    np.testing.assert_allclose(hor.values, hor.dist, atol=A1)


def _pulse(tau, omega):
    """The Eq. 3.30 wavelet of the input, 0 outside one period."""
    s = np.where((tau >= 0) & (tau <= 4 * np.pi / omega),
                 np.sin(omega * tau / 2) - 0.5 * np.sin(omega * tau), 0.0)
    return 4 / (3 * np.sqrt(3)) * s


@pytest.mark.parametrize("shape", ["gauss", "wavelet"])
def test_crest_speed_of_travelling_pulse(shape):
    c = 4495.04
    d = np.arange(0, 12.0, 2 * A2)                      # bodies along P-P every 3 cm
    d3 = np.repeat(d, 3)                                # a strip 3 bodies wide
    t1, t2 = 1e-3, 2e-3
    omega = 1.57e4
    delay = 4 * np.pi / (3 * omega)                     # the wavelet's peak

    def field(t):
        if shape == "gauss":
            return np.exp(-0.5 * ((d3 - c * t - 0.0137) / 0.25) ** 2) * (1 + 0.2 * d3)
        return _pulse(t - d3 / c, omega)

    near1 = c * (t1 - delay) if shape == "wavelet" else c * t1
    near2 = c * (t2 - delay) if shape == "wavelet" else c * t2
    p1 = W.crest_position(d3, field(t1), near1, 1.0)
    p2 = W.crest_position(d3, field(t2), near2, 1.0)
    v = W.speed_between(t1, t2, p1, p2)
    assert v == pytest.approx(c, rel=5e-3)
    m = W.measure_speed([(d3, field(t1)), (d3, field(t2))], [t1, t2], [near1, near2], 1.0)
    assert m["speed"] == pytest.approx(v)
    # sub-sample: well inside the 3 cm spacing
    assert abs(p1 - near1 - (0.0137 if shape == "gauss" else 0.0)) < 0.01


def test_crest_kinds_and_errors():
    d = np.linspace(0, 1, 101)
    v = np.sin(2 * np.pi * d)
    assert W.crest_position(d, v, kind="max") == pytest.approx(0.25, abs=1e-3)
    assert W.crest_position(d, v, kind="min") == pytest.approx(0.75, abs=1e-3)
    pos, val = W.crest(d, v, 0.75, 0.1)
    assert pos == pytest.approx(0.75, abs=1e-3) and val == pytest.approx(-1.0, abs=1e-3)
    with pytest.raises(ValueError):
        W.crest_position(d, v, near=5.0, window=0.1)
    with pytest.raises(ValueError):
        W.speed_between(1.0, 1.0, 0.0, 1.0)
