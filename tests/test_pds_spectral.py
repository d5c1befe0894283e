"""PDS-FEM's own dispersion as a model ("pds"), and the verification of PDS runs
against it (issue 12): the Bloch matrix's long-wave limit (CFSTE), Hermiticity and
stability over the Brillouin zone, the periodic supercell (1e-6), the double-FFT
ridge of a rotation pulse (1 %), wavefront speeds (2 %), the CLI."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tibrick.analysis import spectral as sp
from tibrick.analysis.bloch import verify_periodic
from tibrick.analysis.verify import verify_run
from tibrick.cli import main
from tibrick.operators import pds
from tibrick.scene import from_dict, load
from tibrick.theory.continuum import LatticeModel
from tibrick.vocab import DISPERSION_MODELS, EXACT_MODEL, MODELS

ROOT = Path(__file__).resolve().parents[1]
CH4 = ROOT / "scenes" / "thesis_ch4_wall.toml"

LATTICES = {"running_bond": LatticeModel.bricks, "hex_spheres": LatticeModel.spheres}


@pytest.fixture(params=list(LATTICES), scope="module")
def lattice(request):
    return LATTICES[request.param]()


def _zone_grid(lm, n: int) -> np.ndarray:
    """(n*n, 2) wave vectors covering one reciprocal cell (= the first Brillouin zone
    up to reciprocal lattice vectors, under which D(xi) is periodic)."""
    recip = 2 * math.pi * np.linalg.inv(lm.cell.lattice).T
    f = np.arange(n) / n - 0.5
    return np.stack(np.meshgrid(f, f, indexing="ij"), -1).reshape(-1, 2) @ recip


# ------------------------------------------------------------------ the model

def test_pds_is_a_dispersion_model_but_not_a_continuum_form():
    assert "pds" in DISPERSION_MODELS and "pds" not in MODELS
    assert DISPERSION_MODELS[:len(MODELS)] == MODELS
    assert set(EXACT_MODEL) == {"rbsm", "pds"} and EXACT_MODEL["pds"] == "pds"
    with pytest.raises(ValueError, match="pds"):
        LatticeModel.bricks().dynamical_matrix([[1.0, 0.0]], "fem")


def test_pds_model_is_the_pds_bloch_matrix(lattice):
    """The cached trigonometric sum equals operators.pds.bloch_matrix anywhere, also
    outside the first zone."""
    rng = np.random.default_rng(4)
    xi = rng.uniform(-3, 3, (64, 2)) / lattice.lengths[0]
    ref = pds.bloch_matrix(lattice.cell, lattice.tensors, xi)
    got = lattice.dynamical_matrix(xi, "pds")
    assert got.shape == (64, 3, 3)
    assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()
    R, _ = lattice.pds_harmonics()
    assert R is not None and len(R) == 2 * len(lattice.offsets) + 1     # 0 and +-each neighbour


def test_pds_tends_to_cfste_at_long_waves(lattice):
    """D_pds - D_cfste = O(xi^4) in u-u and theta-theta, O(xi^3) in the u-theta coupling
    (CFSTE's own entries are O(xi^2), O(xi) and O(1))."""
    for ang in (0.0, 90.0, 30.0):
        a = lattice.xi_scale(ang)
        xa = np.array([0.01, 0.02, 0.04])
        xi = lattice.polar(xa / a, ang)
        diff = lattice.dynamical_matrix(xi, "pds") - lattice.dynamical_matrix(xi, "cfste")
        cf = lattice.dynamical_matrix(xi, "cfste")
        blocks = {"uu": (np.abs(diff[:, :2, :2]).max((1, 2)), 4.0),
                  "ut": (np.abs(diff[:, :2, 2]).max(1), 3.0),
                  "tt": (np.abs(diff[:, 2, 2]), 4.0)}
        for name, (d, order) in blocks.items():
            slopes = np.diff(np.log(d)) / np.diff(np.log(xa))
            assert slopes == pytest.approx([order, order], abs=0.05), (ang, name, slopes)
        # and small: the relative difference of the coupling at xi a = 0.01 is ~ 5e-5
        assert np.abs(diff[0, :2, 2]).max() < 1e-3 * np.abs(cf[0, :2, 2]).max()


def test_pds_bloch_matrix_is_hermitian(lattice):
    xi = _zone_grid(lattice, 17) * 1.3 + 0.1 / lattice.lengths[0]
    for d in (pds.bloch_matrix(lattice.cell, lattice.tensors, xi), lattice.dynamical_matrix(xi, "pds")):
        herm = np.abs(d - np.conj(np.transpose(d, (0, 2, 1)))).max()
        assert herm <= 1e-13 * np.abs(d).max()


def test_pds_omega_squared_is_nonnegative_over_the_zone(lattice):
    """Stable everywhere (CFSTE itself is not: its s- and r-branches go imaginary)."""
    xi = _zone_grid(lattice, 48)
    s = 1.0 / np.sqrt(lattice.mass_diag)
    lam = np.linalg.eigvalsh(lattice.dynamical_matrix(xi, "pds") * s[:, None] * s[None, :])
    assert lam.min() >= -1e-9 * lam.max()
    assert lattice.omega(xi, "cfste").min() < 0                # the check can tell
    # at xi = 0: two rigid translations and the spin frequency of Eq. 4.23
    w0 = lattice.omega([[0.0, 0.0]], "pds")[0]
    assert w0[:2] == pytest.approx([0.0, 0.0], abs=1e-6 * lattice.omega_spin)
    assert w0[2] == pytest.approx(lattice.omega_spin, rel=1e-12)


def test_pds_branches_start_at_the_long_wave_speeds(lattice):
    for ang in (0.0, 90.0):
        a = lattice.xi_scale(ang)
        xi = np.array([1e-4, 2e-4]) / a
        br = lattice.branches(xi, ang, "pds")
        sp_ = lattice.speeds_by_polarisation([ang])
        for b in ("p", "s"):
            assert br[b] / xi == pytest.approx([sp_[b][0]] * 2, rel=1e-6), (ang, b)
        assert br["r"][0] == pytest.approx(lattice.omega_spin, rel=1e-6)


def test_analytic_ranges_against_pds():
    """The ranges of CFSTE and CFIS against PDS from the curves alone: PDS against
    itself is valid to the strip's Nyquist, CFSTE's ranges do not exceed the Nyquist."""
    lm = LatticeModel.bricks()
    rows = sp.analytic_ranges(lm, ("cfste", "cfis", "pds"), reference="pds")
    assert len(rows) == 2 * 3 * 3
    for r in rows:
        assert 0.0 <= r["xi_a_valid_max"] <= 0.5 * math.pi + 1e-9
        if r["model"] == "pds":
            assert r["xi_a_valid_max"] == pytest.approx(0.5 * math.pi) and r["max_rel_err"] == 0.0
    by = {(r["model"], r["branch"], r["angle_deg"]): r for r in rows}
    assert by[("cfste", "s", 0.0)]["xi_a_valid_max"] < 0.5          # CFSTE's s along the courses


# ------------------------------------------------------------------ CLI

def test_cli_dispersion_pds_json_and_plot(tmp_path, capsys):
    png = tmp_path / "d.png"
    rc = main(["dispersion", str(CH4), "--model", "pds", "--angle", "0", "--xi", "5,20,60",
               "--json", "--plot", str(png)])
    out, err = capsys.readouterr()
    assert rc == 0, err
    d = json.loads(out)
    assert d["model"] == "pds" and d["angle_deg"] == 0 and d["xi"] == [5.0, 20.0, 60.0]
    lm = LatticeModel.from_scene(load(CH4))
    want = lm.omega_polar([5.0, 20.0, 60.0], 0.0, "pds")
    assert np.array(d["omega"]) == pytest.approx(want, rel=1e-12)
    assert all(r == sorted(r) for r in d["omega"])
    # PDS is not CFIS along the courses (the s-branch): the model really switched
    assert not np.allclose(want, lm.omega_polar([5.0, 20.0, 60.0], 0.0, "cfis"), rtol=1e-3)
    assert png.is_file() and png.stat().st_size > 10_000 and d["plot"] == str(png)


def test_cli_dispersion_bad_model_names_the_allowed_ones(capsys):
    rc = main(["dispersion", str(CH4), "--model", "fem", "--angle", "0", "--xi", "5"])
    _, err = capsys.readouterr()
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    for m in DISPERSION_MODELS:
        assert f"'{m}'" in lines[0]


def test_cli_dispersion_pds_of_a_stack_bond_is_an_input_error(capsys):
    """Stack bond has no triangles of touching blocks: no PDS (as scene.method = "pds")."""
    rc = main(["dispersion", str(CH4), "--set", 'wall.pattern="stack_bond"', "--model", "pds",
               "--angle", "0", "--xi", "5"])
    _, err = capsys.readouterr()
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "stack_bond" in err and "running_bond or hex_spheres" in err
    rc = main(["dispersion", str(CH4), "--set", 'wall.pattern="stack_bond"', "--model", "cfis",
               "--angle", "0", "--xi", "5", "--json"])
    assert rc == 0                                                 # the continuum forms still work
    capsys.readouterr()


# ------------------------------------------------------------------ runs

def _periodic_scene(wall, t_end):
    return from_dict({"scene": {"name": "periodic-pds", "method": "pds"}, "wall": wall,
                      "boundary": {"periodic": ["x", "y"]},
                      "excitation": [{"kind": "random", "amplitude": 1e-5, "seed": 1}],
                      "analysis": {"strips": ["horizontal"], "strip_width": 1, "every": 1},
                      "time": {"t_end": t_end, "dt": "auto", "dt_safety": 0.5},
                      "output": {"fields": ["umag"]}})


@pytest.mark.parametrize("wall,t_end", [({"pattern": "running_bond", "nx": 12, "ny": 12}, 0.02),
                                        ({"pattern": "hex_spheres", "shape": "rectangle", "nx": 12, "ny": 12},
                                         3.0)])
def test_periodic_pds_supercell_matches_the_pds_model(tmp_path, wall, t_end):
    from tibrick.sim import run as simulate

    simulate.run(_periodic_scene(wall, t_end), tmp_path, render=False)
    if wall["pattern"] == "running_bond":             # through tibrick verify's own wiring
        out = verify_run(tmp_path, plot=False)
        assert out["method"] == "pds" and out["reference"] == "pds"
        res = out["periodic"]
    else:
        res = verify_periodic(tmp_path)
    assert res["model"] == "pds"
    assert res["n_wavevectors"] >= 20 and res["n_modes"] >= 60
    assert res["max_rel_err"] < 1e-6, res["max_rel_err"]            # measured ~1e-8
    assert res["passed"]
    gap = max(abs(r["omega_cfis"] / r["omega_model"] - 1) for r in res["modes"])
    if wall["pattern"] == "running_bond":
        # against CFIS the same modes are off by up to ~24 %: the check picks the right model
        assert gap > 1e-2
    else:
        # hexagonal spheres: PDS's Bloch matrix equals CFIS's (D_pds = D_cfis to round-off)
        assert gap < 1e-10


ROTATION = {"scene": {"name": "rot-pds", "method": "pds"},
            "wall": {"pattern": "running_bond", "nx": 121, "ny": 161},
            "excitation": [{"kind": "pulse", "dof": "theta3", "amplitude": 0.035, "omega": 2.11e5}],
            "analysis": {"strips": ["horizontal", "vertical"], "strip_width": 3, "every": 2},
            "time": {"t_end": 1.0e-3, "dt": 1.0e-6},
            "output": {"snapshots": [1.0e-3], "fields": ["theta3"]}}


@pytest.fixture(scope="module")
def rotation_run(tmp_path_factory):
    """The thesis's rotational input (Sec. 5.3.3) on a 7.3 m x 4.8 m PDS wall for 1 ms
    (the RBSM scaled-down case of tests/test_verification.py, with method = "pds")."""
    from tibrick.sim import run as simulate

    d = tmp_path_factory.mktemp("rot-pds")
    simulate.run(from_dict(ROTATION), d, render=False)
    return d, verify_run(d, plot=True)


def check_ridge_follows_pds(res, worst_bin: float):
    """The s- and r-ridges of both strips against PDS's own branches: valid (2 %) to the
    strip's Nyquist, the median error of every resolved bin <= worst_bin."""
    assert res["method"] == "pds" and res["reference"] == "pds"
    rows = {(r["strip"], r["model"], r["branch"]): r for r in res["dispersion"]}
    assert {m for _, m, _ in rows} == set(DISPERSION_MODELS)
    assert all(r["reference"] == "pds" for r in res["dispersion"])
    for strip in ("horizontal", "vertical"):
        for b in ("s", "r"):
            r = rows[(strip, "pds", b)]
            assert r["n_bins"] >= 10, r
            assert r["median_rel_err"] <= 0.005, r
            assert r["max_bin_rel_err"] <= worst_bin, r
            assert r["xi_a_valid_max"] == pytest.approx(0.5 * math.pi, abs=1e-6), r
        info = res["strips"][strip]
        assert info["omega_reference_max"] == pytest.approx(LatticeModel.bricks().omega_spin, rel=1e-3)
        assert not info["aliased"]
    # along the courses PDS's s-branch is not CFIS's: measured against the data, CFIS fails
    # early there, while the PDS model holds to the Nyquist
    assert rows[("horizontal", "cfis", "s")]["xi_a_valid_max"] < 0.5
    return rows


def check_ranges_match_the_analytic_ones(res):
    """The ranges of CFSTE and CFIS measured from a PDS run equal those of their curves
    against PDS's (same bins), where the first resolved bin does not already fail."""
    lm = LatticeModel.bricks()
    ana = {(r["model"], r["branch"], r["angle_deg"]): r["xi_a_valid_max"]
           for r in sp.analytic_ranges(lm, ("cfste", "cfis"), reference="pds")}
    checked = 0
    for r in res["dispersion"]:
        if r["model"] not in ("cfste", "cfis") or r["branch"] == "p":
            continue
        want = ana[(r["model"], r["branch"], r["angle_deg"])]
        # the first bin with ridge data: xi and the branch's frequency both resolved
        info = res["strips"][r["strip"]]
        xa = np.linspace(1e-3, 0.5 * math.pi, 2000)
        w = lm.branches(xa / info["a_i"], r["angle_deg"], "pds")[r["branch"]]
        first = max(info["xi_a_resolved_min"], xa[np.argmax(w >= info["omega_resolved_min"])])
        if want <= 0.1 * (math.floor(first / 0.1) + 1):          # fails in the first bin with data:
            assert r["xi_a_valid_max"] <= want + 0.06, r          # a lower estimate (docs step 7)
            continue
        assert r["xi_a_valid_max"] == pytest.approx(want, abs=0.06), (r, want)
        checked += 1
    assert checked >= 4


def test_pds_rotation_ridge_follows_the_pds_model(rotation_run):
    """Scaled down, the 1 ms record resolves the ridge to ~1.4 % in its worst bins (the
    lowest frequencies and the Nyquist bin; the RBSM run of the same scene shows 2.1 %
    there against CFIS) and to < 0.2 % in the median; the full-size case below meets 1 %
    in every bin."""
    d, res = rotation_run
    check_ridge_follows_pds(res, worst_bin=0.015)
    assert (d / "dispersion_horizontal_pds.png").is_file()


def test_pds_rotation_ranges_match_the_analytic_ones(rotation_run):
    check_ranges_match_the_analytic_ones(rotation_run[1])


@pytest.mark.slow
def test_pds_rotation_full_size(tmp_path):
    """thesis_ch4_rotation.toml (20.3 m x 13 m, 2 ms) with method = "pds": the ridge
    agrees with PDS within 1 % in every resolved bin (measured <= 0.83 %)."""
    from tibrick.sim import run as simulate

    sc = load(ROOT / "scenes" / "thesis_ch4_rotation.toml").replace(scene={"method": "pds"})
    simulate.run(sc, tmp_path, render=False)
    res = verify_run(tmp_path, plot=False)
    check_ridge_follows_pds(res, worst_bin=0.01)
    check_ranges_match_the_analytic_ones(res)


def _pulse_scene(dof, nx, ny, omega, t1, t2, dt):
    return from_dict({"scene": {"name": f"fronts-pds-{dof}", "method": "pds"},
                      "wall": {"pattern": "running_bond", "nx": nx, "ny": ny},
                      "excitation": [{"kind": "pulse", "dof": dof, "amplitude": 0.002, "omega": omega}],
                      "time": {"t_end": t2, "dt": dt},
                      "output": {"snapshots": [t1, t2], "fields": ["umag"]},
                      "analysis": {"strips": ["vertical" if dof == "u2" else "horizontal"],
                                   "strip_width": 1, "every": 2}})


def test_pds_fronts_horizontal_pulse(tmp_path):
    """u1 pulse (omega = 4e4) on a 7.3 m x 4.8 m PDS wall: P-P along the courses and
    S-S across them within 2 % of the long-wave speeds."""
    from tibrick.sim import run as simulate

    simulate.run(_pulse_scene("u1", 121, 161, 4.0e4, 0.4e-3, 0.7e-3, 4.0e-6), tmp_path, render=False)
    fronts = verify_run(tmp_path, plot=False)["wavefronts"]
    assert [(f["wave"], f["angle_deg"]) for f in fronts] == [("p", 0.0), ("s", 90.0)]
    for f in fronts:
        assert f["rel_err"] <= 0.02, f                             # measured 0.2 % and 1.1 %


@pytest.mark.slow
def test_pds_fronts_vertical_pulse(tmp_path):
    """u2 pulse on an 11 m x 14 m PDS wall: P-P across the courses, S-S along them.
    PDS's s-branch along the courses is dispersive (its group velocity is 1.7 % above
    the long-wave speed at 5e3 rad/s, 6 % at 1e4), so the crest, carried mostly at
    omega / 2, meets the long-wave speed within 2 % only for a long pulse: omega = 8e3
    here (the thesis's 1.57e4 gives +3.8 % on the full-size wall)."""
    from tibrick.sim import run as simulate

    simulate.run(_pulse_scene("u2", 183, 467, 8.0e3, 1.6e-3, 2.4e-3, 4.0e-6), tmp_path, render=False)
    fronts = verify_run(tmp_path, plot=False)["wavefronts"]
    assert [(f["wave"], f["angle_deg"]) for f in fronts] == [("p", 90.0), ("s", 0.0)]
    for f in fronts:
        assert f["rel_err"] <= 0.02, f
