"""Double FFT of strips, ridge extraction and applicable ranges, on synthetic data.

The strips are superpositions of travelling Bloch waves whose dispersion is
known exactly (the CFIS branches of the thesis's brick wall and sphere packing,
each wave with its mode shape), sampled at the body spacing 2 a_i for 2 ms
every 10 us (bricks) like the thesis's runs, plus noise.  The applicable
ranges measured from them must equal the ranges of the analytic curves against
each other, which is what the thesis's Figs 3.12-3.14 and 4.10-4.12 show by eye.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from tibrick.analysis import spectral as sp
from tibrick.theory.continuum import LatticeModel

TOL = 0.02
BIN = 0.1


@pytest.fixture(scope="module")
def bricks():
    return LatticeModel.bricks()


@pytest.fixture(scope="module")
def spheres():
    return LatticeModel.spheres()


def _synthetic(lm, angle, kind):
    if kind == "bricks":
        return sp.synthetic_strip(lm, angle, t_end=2.0e-3, dt_sample=1.0e-5, noise=0.05, seed=1)
    # spheres: omega_spin ~ 1093 rad/s; 1 s sampled every 2.5 ms (thesis Ch. 3: t = 1 s)
    return sp.synthetic_strip(lm, angle, t_end=1.0, dt_sample=2.5e-3, noise=0.05, seed=2)


@pytest.fixture(scope="module")
def analysed(bricks, spheres):
    out = {}
    for kind, lm in (("bricks", bricks), ("spheres", spheres)):
        for angle in (0.0, 90.0):
            s = _synthetic(lm, angle, kind)
            out[kind, angle] = (lm, s, sp.analyse_strip(s, lm, tol=TOL, bin_width=BIN))
    return out


def _reference_range(lm, angle, model, branch, tol=TOL):
    """The applicable range of the analytic curves against CFIS, same binning."""
    a = lm.xi_scale(angle)
    xa = np.linspace(1e-3, math.pi / 2, 1500)
    edges = np.append(np.arange(0.0, math.pi / 2, BIN), math.pi / 2)
    w_ref = lm.branches(xa / a, angle, "cfis")[branch]
    w_mod = lm.branches(xa / a, angle, model)[branch]
    cen, med, _ = sp.branch_errors(xa, w_ref, w_mod, edges)
    return sp.valid_range(cen, med, tol, xi_a_max=edges[-1])


def _row(res, model, branch):
    return next(r for r in res.rows if r["model"] == model and r["branch"] == branch)


# ----------------------------------------------------------------------- strip_spectrum

def test_single_travelling_wave_peaks_at_its_xi_omega_with_its_amplitude():
    n_t, n_x, dt, dx = 128, 96, 1e-5, 0.06
    t = np.arange(n_t)[:, None] * dt
    x = np.arange(n_x)[None, :] * dx
    # on padded bin centres (pad = 2): xi = 2 pi k / (2 n_x dx), omega = 2 pi m / (2 n_t dt)
    xi0 = 2 * math.pi * 30 / (2 * n_x * dx)
    w0 = 2 * math.pi * 40 / (2 * n_t * dt)
    for direction in (+1, -1):
        data = 0.7 * np.cos(direction * xi0 * x - w0 * t + 0.3)
        xi, omega, amp = sp.strip_spectrum(data, dt, dx, pad=2)
        assert xi.shape == (n_x + 1,) and omega.shape == (n_t + 1,) and amp.shape == (n_t + 1, n_x + 1)
        assert xi[0] == 0 and omega[0] == 0
        assert xi[-1] == pytest.approx(math.pi / dx) and omega[-1] == pytest.approx(math.pi / dt)
        i, j = np.unravel_index(np.argmax(amp), amp.shape)
        assert xi[j] == pytest.approx(xi0) and omega[i] == pytest.approx(w0)   # |xi|: folded
        assert amp[i, j] == pytest.approx(0.7, rel=0.02)


def test_both_directions_fold_onto_one_image_and_detrend_removes_a_drift():
    n_t, n_x, dt, dx = 100, 80, 1e-5, 0.03
    t = np.arange(n_t)[:, None] * dt
    x = np.arange(n_x)[None, :] * dx
    xi0, w0 = 41.0, 1.3e5
    right = np.cos(xi0 * x - w0 * t)
    left = np.cos(-xi0 * x - w0 * t + 1.0)
    _, _, a_r = sp.strip_spectrum(right, dt, dx)
    _, _, a_l = sp.strip_spectrum(left, dt, dx)
    # equal up to the interference of the far leakage tails with the images at -omega
    np.testing.assert_allclose(a_r, a_l, atol=2e-3 * a_r.max())
    assert np.argmax(a_r) == np.argmax(a_l)
    drift = 5.0 + 3e4 * t * np.ones_like(x)                       # a rigid drift, linear in t
    _, _, a_d = sp.strip_spectrum(right + drift, dt, dx)
    np.testing.assert_allclose(a_d, sp.strip_spectrum(right, dt, dx)[2], atol=2e-3 * a_r.max())
    _, _, a_nd = sp.strip_spectrum(right + drift, dt, dx, detrend=False)
    assert a_nd[:3, :3].max() > 10 * a_r.max()                    # without detrending it dominates


def test_strip_spectrum_rejects_bad_input():
    with pytest.raises(ValueError):
        sp.strip_spectrum(np.zeros(10), 1e-5, 0.06)
    with pytest.raises(ValueError):
        sp.strip_spectrum(np.zeros((10, 10)), 0.0, 0.06)
    bad = np.zeros((10, 10))
    bad[3, 3] = np.nan
    with pytest.raises(ValueError):
        sp.strip_spectrum(bad, 1e-5, 0.06)


# ----------------------------------------------------------------------- ridges

@pytest.mark.parametrize("kind", ["bricks", "spheres"])
@pytest.mark.parametrize("angle", [0.0, 90.0])
def test_ridge_equals_the_true_dispersion(analysed, kind, angle):
    lm, s, res = analysed[kind, angle]
    for b in sp.BRANCHES:
        true = res.model_branches["cfis"][b]
        ridge = res.ridges[b]
        ok = np.isfinite(ridge)
        assert ok.mean() > 0.8, (b, ok.mean())                  # found almost everywhere
        err = np.abs(ridge[ok] - true[ok]) / true[ok]
        assert np.median(err) < 0.005, (b, np.median(err))
        assert np.percentile(err, 95) < 0.02, (b, np.percentile(err, 95))
        assert _row(res, "cfis", b)["median_rel_err"] < 0.005


def test_diffuse_field_random_phases_still_gives_the_ridge_in_median(bricks):
    s = sp.synthetic_strip(bricks, 0.0, phases="random", noise=0.1, seed=3)
    res = sp.analyse_strip(s, bricks, models=["cfis"])
    for b in sp.BRANCHES:
        assert _row(res, "cfis", b)["median_rel_err"] < 0.005


@pytest.mark.parametrize("kind", ["bricks", "spheres"])
@pytest.mark.parametrize("angle", [0.0, 90.0])
def test_valid_ranges_equal_those_of_the_analytic_curves(analysed, kind, angle):
    lm, s, res = analysed[kind, angle]
    for m in sp.MODELS:
        for b in sp.BRANCHES:
            got = _row(res, m, b)["xi_a_valid_max"]
            want = _reference_range(lm, angle, m, b)
            # one bin of slack: the lowest bin of the acoustic branches is below the
            # frequency resolution 3 x 2 pi / T and left out of the measurement
            assert got == pytest.approx(want, abs=0.06), (m, b, got, want)


@pytest.mark.parametrize("angle", [0.0, 90.0])
def test_thesis_conclusions_bricks(analysed, angle):
    """Figs 4.10-4.12: CFIS to the strip's Nyquist xi a_i = pi/2 for s and r (the
    thesis says 1.5); CFSTE's range ends far earlier; GEC's r-branch only near 0."""
    lm, s, res = analysed["bricks", angle]
    for b in sp.BRANCHES:
        assert _row(res, "cfis", b)["xi_a_valid_max"] >= 1.4
    gec_r = _row(res, "gec", "r")["xi_a_valid_max"]
    assert gec_r < 0.35
    cfste = min(_row(res, "cfste", b)["xi_a_valid_max"] for b in ("s", "r"))
    assert 0.05 < cfste < 0.9
    assert _row(res, "cfste", "r")["xi_a_valid_max"] > gec_r + 0.3   # CFSTE fixes the r-branch
    # the p-branch: GEC and CFSTE are the same form for it (v acts on theta only)
    assert _row(res, "gec", "p")["xi_a_valid_max"] == pytest.approx(
        _row(res, "cfste", "p")["xi_a_valid_max"])


def test_thesis_conclusions_spheres(analysed):
    """Figs 3.12-3.14: GEC good for s, r only near 0; CFSTE s and r to ~0.5; CFIS to pi/2."""
    for angle in (0.0, 90.0):
        lm, s, res = analysed["spheres", angle]
        assert min(_row(res, "cfis", b)["xi_a_valid_max"] for b in sp.BRANCHES) >= 1.4
        assert _row(res, "gec", "r")["xi_a_valid_max"] < 0.35
        assert _row(res, "gec", "s")["xi_a_valid_max"] > 0.6
        assert 0.3 < _row(res, "cfste", "s")["xi_a_valid_max"] < 0.6
        assert _row(res, "cfste", "r")["xi_a_valid_max"] > 0.8


def test_a_bad_model_is_judged_against_the_data(analysed):
    """CFSTE's s-branch of the horizontal brick strip turns imaginary (omega^2 < 0) beyond
    xi a1 ~ 0.7: its own band holds nothing there, but its error is measured at the
    CFIS ridge, so it is large, not missing."""
    lm, s, res = analysed["bricks", 0.0]
    ridge = res.ridges["s"]
    w = res.model_branches["cfste"]["s"]
    ok = np.isfinite(ridge)
    assert np.any(w[ok] < 0)                                       # the imaginary part of it
    row = _row(res, "cfste", "s")
    assert row["median_rel_err"] == pytest.approx(np.median(np.abs(w[ok] - ridge[ok]) / ridge[ok]))
    assert row["median_rel_err"] > 0.5
    assert row["n_points"] == int(ok.sum())
    # a band around CFSTE's own (wrong) branch would find almost nothing: the data are elsewhere
    own = sp.extract_ridge(res.xi, res.omega, res.amp["u_across"], w, band_rel=0.05)
    assert np.isfinite(own).sum() < 0.3 * ok.sum()


def test_no_signal_gives_nan(bricks):
    # waves only up to xi a1 = 0.7: no ridge beyond (leakage aside)
    s = sp.synthetic_strip(bricks, 0.0, xi_a_band=(0.0, 0.7), noise=0.05, seed=4)
    res = sp.analyse_strip(s, bricks)
    xa = res.xi_a
    for b in sp.BRANCHES:
        r = res.ridges[b]
        assert np.all(np.isnan(r[xa > 0.8])), b
        assert np.isfinite(r[(xa > 0.2) & (xa < 0.6)]).mean() > 0.9
        row = _row(res, "cfis", b)
        assert row["xi_a_valid_max"] == pytest.approx(0.7, abs=0.11)
    # pure noise: nothing is significant
    rng = np.random.default_rng(5)
    noise = sp.StripSamples("horizontal", 0.0, s.t, s.x, rng.standard_normal(s.u.shape))
    res = sp.analyse_strip(noise, bricks)
    for b in sp.BRANCHES:
        assert np.isfinite(res.ridges[b]).sum() <= 2
    row = _row(res, "gec", "r")
    assert row["n_bins"] <= 2
    # no data at all
    zero = sp.StripSamples("horizontal", 0.0, s.t, s.x, np.zeros_like(s.u))
    res = sp.analyse_strip(zero, bricks)
    for row in res.rows:
        assert row["median_rel_err"] is None and row["xi_a_valid_max"] is None
        assert row["n_bins"] == 0


def test_extract_ridge_skips_invalid_branches_and_band_edges():
    omega = np.linspace(0, 100, 101)
    xi = np.linspace(0, 1, 5)
    amp = np.exp(-0.5 * ((omega[:, None] - 50.0) / 3.0) ** 2) * np.ones((1, 5)) + 1e-6
    branch = np.array([np.nan, -5.0, 50.0, 30.0, 51.3])
    r = sp.extract_ridge(xi, omega, amp, branch, band_rel=0.15)
    assert np.isnan(r[0]) and np.isnan(r[1])
    assert r[2] == pytest.approx(50.0, abs=1e-9)
    assert np.isnan(r[3])                  # band [25.5, 34.5]: only the flank of the peak
    assert r[4] == pytest.approx(50.0, abs=1e-9)
    # sub-bin refinement: a Gaussian peak between grid points is recovered exactly
    amp2 = np.exp(-0.5 * ((omega[:, None] - 47.3) / 3.0) ** 2) * np.ones((1, 5))
    r2 = sp.extract_ridge(xi, omega, amp2, np.full(5, 48.0))
    np.testing.assert_allclose(r2, 47.3, atol=1e-9)
    with pytest.raises(ValueError):
        sp.extract_ridge(xi, omega, amp[:, :3], branch)


# ----------------------------------------------------------------------- errors, ranges

def test_branch_errors_and_median():
    xa = np.array([0.05, 0.15, 0.16, 0.25, 0.35])
    peak = np.array([100.0, 200.0, np.nan, 400.0, 500.0])
    model = np.array([101.0, 210.0, 300.0, 400.0, -500.0])
    cen, med, cnt = sp.branch_errors(xa, peak, model, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_allclose(cen, [0.05, 0.15, 0.25, 0.35, 0.45])
    np.testing.assert_allclose(med[:4], [0.01, 0.05, 0.0, 2.0])    # imaginary model: error 2
    assert np.isnan(med[4])
    np.testing.assert_array_equal(cnt, [1, 1, 1, 1, 0])
    assert sp.median_rel_err(peak, model) == pytest.approx(np.median([0.01, 0.05, 0.0, 2.0]))
    assert math.isnan(sp.median_rel_err(np.full(3, np.nan), np.ones(3)))
    cen, med, cnt = sp.branch_errors(xa, peak, model, 2)              # 2 equal bins to max(xi a)
    np.testing.assert_array_equal(cnt, [2, 2])


def test_valid_range():
    c = np.array([0.05, 0.15, 0.25, 0.35, 0.45])
    assert sp.valid_range(c, [0.001, 0.01, 0.03, 0.01, 0.0], tol=0.02) == pytest.approx(0.20)
    assert sp.valid_range(c, [0.001, np.nan, 0.01, 0.04, 0.0], tol=0.02) == pytest.approx(0.25 + 0.1 / 3)
    assert sp.valid_range(c, [0.04, 0.0, 0.0, 0.0, 0.0], tol=0.02) == pytest.approx(0.025)
    assert sp.valid_range(c, [0.0] * 5, tol=0.02) == pytest.approx(0.45)
    assert sp.valid_range(c, [0.0] * 5, tol=0.02, xi_a_max=0.5) == pytest.approx(0.5)
    assert math.isnan(sp.valid_range(c, [np.nan] * 5))


# ----------------------------------------------------------------------- tables, plots

def test_dispersion_table_rows(analysed, bricks):
    strips = {k: analysed["bricks", a][1] for k, a in (("horizontal", 0.0), ("vertical", 90.0))}
    rows = sp.dispersion_table(strips, bricks)
    assert len(rows) == 2 * 3 * 3
    keys = {"model", "branch", "strip", "median_rel_err", "xi_a_valid_max", "n_bins"}
    for r in rows:
        assert keys <= set(r)
        assert r["strip"] in strips and r["model"] in sp.MODELS and r["branch"] in sp.BRANCHES
        assert r["n_bins"] >= 10
    assert {(r["strip"], r["model"], r["branch"]) for r in rows} == {
        (s, m, b) for s in strips for m in sp.MODELS for b in sp.BRANCHES}


def test_plot_spectrum_writes_the_file(analysed, tmp_path):
    lm, s, res = analysed["bricks", 90.0]
    path = tmp_path / "spec.png"
    out = sp.plot_spectrum(path, res.xi_a, res.omega, res.combined_amp(),
                           overlays={m: res.model_branches[m] for m in sp.MODELS},
                           ridges=res.ridges, title="synthetic, vertical", xlabel=r"$\xi a_2$")
    assert out == path and path.is_file() and path.stat().st_size > 10_000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # an empty spectrum and no overlays still draw
    sp.plot_spectrum(tmp_path / "empty.png", res.xi_a, res.omega, np.zeros_like(res.combined_amp()))
    assert (tmp_path / "empty.png").is_file()


# ----------------------------------------------------------------------- refinements

def test_nearest_significant_peak_wins_side_lobes_never_do():
    omega = np.linspace(0, 200, 401)
    xi = np.array([1.0, 2.0])
    g = lambda w0, s, a: a * np.exp(-0.5 * ((omega - w0) / s) ** 2)
    # a strong unrelated feature at 85 and the weak true ridge at 101 (branch at 100)
    col = g(85.0, 2.0, 1.0) + g(101.0, 2.0, 0.2) + 1e-9
    # the same true ridge with only a side-lobe-sized bump (-35 dB of the feature) near the branch
    col2 = g(85.0, 2.0, 1.0) + g(99.0, 1.0, 10 ** (-35 / 20)) + 1e-9
    amp = np.stack([col, col2], 1)
    r = sp.extract_ridge(xi, omega, amp, np.array([100.0, 100.0]), band_rel=0.2, min_rel_amp=0.0)
    assert r[0] == pytest.approx(101.0, abs=0.05)
    assert r[1] == pytest.approx(85.0, abs=0.05)      # a -35 dB bump is not a candidate


def test_verlet_maps():
    w = np.array([-1e5, 0.0, 1e5, 2.2e5, 3e6])
    dt = 1e-6
    m = sp.verlet_omega(w, dt)
    assert m[0] < 0 and m[1] == 0 and np.isnan(m[4])                 # imaginary kept, unstable NaN
    assert m[3] / w[3] - 1 == pytest.approx((w[3] * dt) ** 2 / 24, rel=0.02)
    np.testing.assert_allclose(sp.verlet_unmap(m[:4], dt), w[:4], rtol=1e-12, atol=1e-9)


def test_time_step_dispersion_is_removed(bricks):
    """Synthetic spheres-like case: a coarse step shifts the r-branch by several %; the
    analysis with integrator_dt sees the lattice's dispersion again."""
    dt = 4e-6                                                          # omega_spin dt / 2 = 0.45
    s = sp.synthetic_strip(bricks, 0.0, integrator_dt=dt, seed=8)
    raw = sp.analyse_strip(s, bricks, models=["cfis"], band_rel=0.15)
    fixed = sp.analyse_strip(s, bricks, models=["cfis"], integrator_dt=dt)
    r_raw = _row(raw, "cfis", "r")
    r_fix = _row(fixed, "cfis", "r")
    assert r_raw["median_rel_err"] is None or r_raw["median_rel_err"] > 0.02
    assert r_fix["median_rel_err"] < 0.001 and r_fix["xi_a_valid_max"] >= 1.4
    np.testing.assert_allclose(np.nanmedian(fixed.ridges_raw["r"] / fixed.ridges["r"]), 1.035, atol=0.01)
    ov = fixed.overlays(["cfis"])["cfis"]["r"]
    np.testing.assert_allclose(ov, sp.verlet_omega(fixed.model_branches["cfis"]["r"], dt))


def test_a_dof_with_round_off_only_gives_no_ridge(bricks):
    """A rotational source on a strip's symmetry line leaves the along-strip translation at
    round-off; its own spectrum has a perfect-looking ridge, but it is judged against the
    strongest wave of the strip in common units (theta3 times the radius of gyration)."""
    sr = sp.synthetic_strip(bricks, 0.0, amplitudes={"s": 0.3, "r": 1.0}, noise=0.0, seed=9)
    pp = sp.synthetic_strip(bricks, 0.0, amplitudes={"p": 1e-13}, noise=0.0, seed=9)
    s = sp.StripSamples("horizontal", 0.0, sr.t, sr.x, sr.u + pp.u)
    res = sp.analyse_strip(s, bricks)
    assert np.all(np.isnan(res.ridges["p"]))
    assert _row(res, "cfis", "p")["n_points"] == 0
    assert _row(res, "cfis", "s")["xi_a_valid_max"] >= 1.4
    w = sp.component_weights(bricks)
    assert w["theta3"] == pytest.approx(math.sqrt((0.03 ** 2 + 0.015 ** 2) / 3))
    assert res.combined_amp().max() == pytest.approx(
        max(res.amp[c].max() * w[c] for c in sp.COMPONENTS))
