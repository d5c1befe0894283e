"""``verify_run`` on synthetic run directories (scene.toml + strips.npz), and the CLI."""
from __future__ import annotations

import json
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from tibrick.analysis import spectral as sp
from tibrick.analysis import verify as vf
from tibrick.theory.continuum import LatticeModel
from tibrick.errors import InputError
from tibrick.scene import load

SCENES = Path(__file__).resolve().parents[1] / "scenes"


@pytest.fixture(scope="module")
def strips():
    lm = LatticeModel.bricks()
    # 301 bodies: 18 m horizontally, 9 m vertically (the thesis's wall: 338 x 433 bodies);
    # much shorter strips lose the long-wave bins to the xi resolution 2 pi / L
    return {name: sp.synthetic_strip(lm, angle, name=name, n_x=301, noise=0.05, seed=7)
            for name, angle in (("horizontal", 0.0), ("vertical", 90.0))}


def _write_run(path: Path, strips, *, names=True, angles=True) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    (path / "scene.toml").write_text(load(SCENES / "thesis_ch4_rotation.toml").to_toml())
    arrays = {"t": next(iter(strips.values())).t}
    if names:
        arrays["names"] = np.array(list(strips))
    for name, s in strips.items():
        arrays[f"{name}_x"] = s.x
        arrays[f"{name}_u"] = s.u
        if angles:
            arrays[f"{name}_angle_deg"] = np.float64(s.angle_deg)
        arrays[f"{name}_width"] = np.int64(3)
    np.savez(path / "strips.npz", **arrays)
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory, strips):
    d = _write_run(tmp_path_factory.mktemp("run"), strips)
    return d, vf.verify_run(d, wavefronts=None)


def test_verify_run_structure_and_figures(run):
    d, res = run
    assert set(res) >= {"dispersion", "wavefronts"}
    assert isinstance(res["wavefronts"], list)
    rows = res["dispersion"]
    assert len(rows) == 2 * 3 * 3
    for r in rows:
        assert {"model", "branch", "strip", "median_rel_err", "xi_a_valid_max", "n_bins"} <= set(r)
    for strip in ("horizontal", "vertical"):
        for model in ("gec", "cfste", "cfis"):
            f = d / f"dispersion_{strip}_{model}.png"
            assert f.is_file() and f.stat().st_size > 10_000
            assert f.name in res["figures"]
    assert res["strips"]["horizontal"]["xi_a_nyquist"] == pytest.approx(np.pi / 2)
    assert res["strips"]["vertical"]["dx"] == pytest.approx(0.030)
    # an RBSM run: ridges near CFIS, the three continuum forms judged, no PDS rows
    assert res["method"] == "rbsm" and res["reference"] == "cfis"
    assert {r["model"] for r in rows} == set(sp.MODELS) and all(r["reference"] == "cfis" for r in rows)
    assert res["strips"]["horizontal"]["omega_reference_max"] == res["strips"]["horizontal"]["omega_cfis_max"]
    json.dumps(res)                                  # plain JSON types, no NaN
    text = json.dumps(res, allow_nan=False)
    assert "NaN" not in text


def test_verify_run_reproduces_cfis(run):
    _, res = run
    rows = {(r["strip"], r["model"], r["branch"]): r for r in res["dispersion"]}
    for strip in ("horizontal", "vertical"):
        for b in "psr":
            r = rows[strip, "cfis", b]
            assert r["median_rel_err"] < 0.005
            assert r["xi_a_valid_max"] >= 1.4
        assert rows[strip, "gec", "r"]["xi_a_valid_max"] < 0.35


def test_a_run_without_strips_is_an_input_error(tmp_path, strips):
    d = _write_run(tmp_path / "r", strips)
    (d / "strips.npz").unlink()
    with pytest.raises(InputError) as exc:
        vf.verify_run(d)
    msg = str(exc.value)
    assert msg == f"{d}: no strip samples (strips.npz): add an [analysis] section to the scene"
    assert "\n" not in msg


def test_malformed_samples_are_one_line_input_errors(tmp_path, strips):
    d = _write_run(tmp_path / "r", strips)
    h = strips["horizontal"]
    cases = {
        "no array 't'": dict(horizontal_x=h.x, horizontal_u=h.u),
        "'horizontal_u' has shape": dict(t=h.t, horizontal_x=h.x, horizontal_u=h.u[:, :-1]),
        "uniformly spaced": dict(t=h.t ** 1.5, horizontal_x=h.x, horizontal_u=h.u),
        "no array 'vertical_x'": dict(t=h.t, names=np.array(["horizontal", "vertical"]),
                                      horizontal_x=h.x, horizontal_u=h.u, vertical_u=h.u),
        "no 'diag_angle_deg'": dict(t=h.t, diag_x=h.x, diag_u=h.u),
        "non-finite": dict(t=h.t, horizontal_x=h.x, horizontal_u=np.where(h.u > 0.9 * h.u.max(), np.nan, h.u)),
    }
    for what, arrays in cases.items():
        np.savez(d / "strips.npz", **arrays)
        with pytest.raises(InputError) as exc:
            vf.verify_run(d, plot=False)
        assert what in str(exc.value) and "\n" not in str(exc.value), (what, str(exc.value))
    (d / "strips.npz").write_bytes(b"not an npz")
    with pytest.raises(InputError, match="cannot read strip samples"):
        vf.verify_run(d, plot=False)
    (d / "scene.toml").unlink()
    np.savez(d / "strips.npz", t=h.t, horizontal_x=h.x, horizontal_u=h.u)
    with pytest.raises(InputError, match="no scene.toml"):
        vf.verify_run(d, plot=False)


def test_default_names_and_angles(tmp_path, strips):
    d = _write_run(tmp_path / "r", {"vertical": strips["vertical"]}, names=False, angles=False)
    res = vf.verify_run(d, plot=False, models=["cfis"])
    assert {r["strip"] for r in res["dispersion"]} == {"vertical"}
    assert all(r["angle_deg"] == 90.0 for r in res["dispersion"])
    assert res["figures"] == []
    assert not list(d.glob("*.png"))


def test_wavefront_hook(tmp_path, strips, monkeypatch):
    d = _write_run(tmp_path / "r", {"horizontal": strips["horizontal"]})
    given = [{"wave": "p", "angle_deg": 0}]
    assert vf.verify_run(d, plot=False, models=["cfis"], wavefronts=given)["wavefronts"] == given
    fake = types.ModuleType("tibrick.analysis.fronts")
    fake.verify_fronts = lambda run_dir: [{"wave": "s", "run_dir": run_dir}]
    monkeypatch.setitem(sys.modules, "tibrick.analysis.fronts", fake)
    got = vf.verify_run(d, plot=False, models=["cfis"])["wavefronts"]
    assert got == [{"wave": "s", "run_dir": str(d)}]
    monkeypatch.setitem(sys.modules, "tibrick.analysis.fronts", types.ModuleType("x"))
    assert vf.verify_run(d, plot=False, models=["cfis"])["wavefronts"] == []


def test_cli_verify(tmp_path, strips, capsys):
    from tibrick.cli import main
    d = _write_run(tmp_path / "r", {"horizontal": strips["horizontal"]})
    assert main(["verify", str(d), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["dispersion"]) == 9 and "wavefronts" in out
    (d / "strips.npz").unlink()
    assert main(["verify", str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no strip samples (strips.npz)" in err and "[analysis]" in err


# ----------------------------------------------------------------------- a real lattice

def _reference_run(path: Path, scene_file: Path, overrides, width: int = 3) -> Path:
    """Integrate the scene's lattice with velocity Verlet on the scipy.sparse reference
    path (no Taichi) and write scene.toml, summary.json and strips.npz as ``tibrick run``
    does: a stand-in for the simulator, to test the analysis on a true lattice response."""
    from tibrick.operators.assemble import mass_vector, stiffness_matrix
    from tibrick.geometry.builder import build_wall, wall_counts
    from tibrick.sim.excite import pulse, pulse_duration

    scene = load(scene_file, overrides)
    b = scene.brick
    nx, ny = scene.wall.nx, scene.wall.ny
    if nx is None or ny is None:
        nx, ny = wall_counts(scene.wall.width, scene.wall.height, b.half)
    m = build_wall(scene.wall.pattern, nx, ny, a=b.half, density=b.density,
                   k=scene.mortar.k, h=scene.mortar.h, edges=scene.wall.edges)
    kmat, minv = stiffness_matrix(m).tocsr(), 1.0 / mass_vector(m)
    x = m.x
    src = int(np.argmin(np.hypot(x[:, 0], x[:, 1])))
    x0, y0 = x[src]
    a1, a2 = b.a1, b.a2
    full = m.shape_id == 0
    row = np.rint((x[:, 1] - y0) / (2 * a2)).astype(int)
    half_w = (width - 1) // 2

    def weights(direction):
        """(n_x, N) averaging: hat weights along each row, ``width`` rows/columns across."""
        if direction == "horizontal":
            n = np.arange(-int((x0 - x[:, 0].min()) / (2 * a1)) + 1, int((x[:, 0].max() - x0) / (2 * a1)))
            pts = [[(x0 + k * 2 * a1, r) for r in range(-half_w, half_w + 1)] for k in n]
            pos = n * 2 * a1
        else:
            n = np.arange(row.min() + 1, row.max())
            pts = [[(x0 + c * 2 * a1, k) for c in range(-half_w, half_w + 1)] for k in n]
            pos = n * 2 * a2
        import scipy.sparse as sps
        ri, ci, vals = [], [], []
        for i, group in enumerate(pts):
            for xs, r in group:
                idx = np.flatnonzero((row == r) & full & (np.abs(x[:, 0] - xs) < 2 * a1))
                wt = 1 - np.abs(x[idx, 0] - xs) / (2 * a1)
                ri += [i] * len(idx)
                ci += list(idx)
                vals += list(wt / wt.sum() / len(group))
        return pos, sps.csr_matrix((vals, (ri, ci)), shape=(len(n), len(x)))

    strips = {name: weights(name) for name in scene.analysis.strips}
    dt, every = scene.time.dt, scene.analysis.every
    n_steps = int(round(scene.time.t_end / dt))
    pul = scene.pulses[0]
    dof = 3 * src + {"u1": 0, "u2": 1, "theta3": 2}[pul.dof]
    u = np.zeros(m.n_dof)
    v = np.zeros(m.n_dof)
    f = np.zeros(m.n_dof)
    ts, samples = [], {k: [] for k in strips}
    for step in range(n_steps + 1):
        if step:
            v += 0.5 * dt * f * minv
            u += dt * v
            t = step * dt
            u[dof] = pulse(t, pul.amplitude, pul.omega) if t <= pulse_duration(pul.omega) else 0.0
            v[dof] = 0.0
            f = -(kmat @ u)
            v += 0.5 * dt * f * minv
        if step % every == 0:
            ts.append(step * dt)
            for k, (_, w) in strips.items():
                samples[k].append(w @ u.reshape(-1, 3))
    path.mkdir(parents=True, exist_ok=True)
    (path / "scene.toml").write_text(scene.to_toml())
    (path / "summary.json").write_text(json.dumps({"dt": dt, "n_steps": n_steps, "method": "rbsm"}))
    arrays = {"t": np.array(ts), "names": np.array(list(strips))}
    for k, (pos, _) in strips.items():
        arrays.update({f"{k}_x": pos, f"{k}_u": np.array(samples[k]),
                       f"{k}_angle_deg": vf.DEFAULT_ANGLES[k], f"{k}_width": width})
    np.savez(path / "strips.npz", **arrays)
    return path


@pytest.fixture(scope="module")
def lattice_run(tmp_path_factory):
    # the thesis's rotational input (Sec. 4.4.1) on a 12 m x 8 m wall for 1 ms: no wave
    # reaches an edge; Verlet at dt = 1 us (0.2 % dispersion at omega_spin)
    over = ["wall.width=12.0", "wall.height=8.0", "time.t_end=1.0e-3", "output.snapshots=[1.0e-3]"]
    return _reference_run(tmp_path_factory.mktemp("lattice"), SCENES / "thesis_ch4_rotation.toml", over)


def test_a_true_lattice_response_follows_cfis(lattice_run):
    res = vf.verify_run(lattice_run, plot=False)
    rows = {(r["strip"], r["model"], r["branch"]): r for r in res["dispersion"]}
    assert res["strips"]["horizontal"]["integrator_dt"] == pytest.approx(1e-6)
    for strip in ("horizontal", "vertical"):
        # a rotational source on the strip's symmetry line moves no along-strip translation:
        # no p-ridge (u1 resp. u2 are round-off only), and the rows say so
        for m in ("gec", "cfste", "cfis"):
            assert rows[strip, m, "p"]["n_points"] == 0 and rows[strip, m, "p"]["xi_a_valid_max"] is None
        for b in "sr":
            assert rows[strip, "cfis", b]["median_rel_err"] < 0.002
            assert rows[strip, "cfis", b]["xi_a_valid_max"] >= 1.4
            assert rows[strip, "cfis", b]["n_bins"] >= 10
        assert rows[strip, "gec", "r"]["xi_a_valid_max"] < 0.35
        assert rows[strip, "cfste", "r"]["xi_a_valid_max"] > 0.6
    assert rows["horizontal", "cfste", "s"]["xi_a_valid_max"] < 0.3     # CFSTE's s fails early at 0 deg
    # without removing the time step's dispersion, CFIS's r-branch is off by Verlet's ~0.1-0.2 %
    raw = vf.verify_run(lattice_run, plot=False, integrator=None, models=["cfis"])
    r_raw = next(r for r in raw["dispersion"] if r["strip"] == "horizontal" and r["branch"] == "r")
    assert 0.001 < r_raw["median_rel_err"] < 0.003
    assert rows["horizontal", "cfis", "r"]["median_rel_err"] < 0.5 * r_raw["median_rel_err"]


def test_integrator_option(tmp_path, strips):
    d = _write_run(tmp_path / "r", {"horizontal": strips["horizontal"]})
    res = vf.verify_run(d, plot=False, models=["cfis"])
    assert res["strips"]["horizontal"]["integrator_dt"] is None        # no summary.json: no dt
    (d / "summary.json").write_text(json.dumps({"dt": 1e-6}))
    res = vf.verify_run(d, plot=False, models=["cfis"])
    assert res["strips"]["horizontal"]["integrator_dt"] == 1e-6
    assert res["strips"]["horizontal"]["integrator_shift_max"] == pytest.approx(0.0021, abs=2e-4)
    with pytest.raises(InputError, match="integrator"):
        vf.verify_run(d, plot=False, integrator="rk4")


def test_undersampled_strips_warn(tmp_path):
    """Spheres at dt = 0.9 dt_crit sampled every 10 steps: Nyquist far below omega_spin."""
    lm = LatticeModel.spheres()
    s = sp.synthetic_strip(lm, 0.0, name="horizontal", t_end=1.0, dt_sample=1.65e-2, n_x=101)
    d = tmp_path / "r"
    d.mkdir()
    (d / "scene.toml").write_text(load(SCENES / "thesis_ch3_spheres_rotation.toml").to_toml())
    (d / "summary.json").write_text(json.dumps({"dt": 1.65e-3}))
    np.savez(d / "strips.npz", t=s.t, horizontal_x=s.x, horizontal_u=s.u)
    with pytest.warns(UserWarning, match=r"alias.*every <= 1\)"):
        res = vf.verify_run(d, plot=False, models=["cfis"])
    assert res["strips"]["horizontal"]["aliased"] is True
    r = next(row for row in res["dispersion"] if row["branch"] == "r")
    assert r["n_points"] == 0 and r["xi_a_valid_max"] is None


def test_rows_pass_when_the_run_follows_cfis_and_fail_when_it_does_not(run, tmp_path, strips):
    """Every row of strips that follow CFIS passes (GEC and CFSTE too: they fail where
    theory says they fail); the same strips 5 % off in frequency fail CFIS."""
    _, res = run
    assert res["passed"] is True and res["periodic"] is None
    for r in res["dispersion"]:
        assert r["passed"] is (None if r["n_points"] == 0 else True), r
        assert r["max_dev"] is None or r["max_dev"] <= res["tol"]
    rows = {(r["strip"], r["model"], r["branch"]): r for r in res["dispersion"]}
    assert rows["horizontal", "cfste", "s"]["xi_a_valid_theory"] == pytest.approx(
        rows["horizontal", "cfste", "s"]["xi_a_valid_max"], abs=0.1)
    detuned = {n: sp.StripSamples(name=s.name, angle_deg=s.angle_deg, t=s.t * 1.05, x=s.x, u=s.u)
               for n, s in strips.items()}                 # every frequency 5 % low
    bad = vf.verify_run(_write_run(tmp_path / "bad", detuned), plot=False)
    assert bad["passed"] is False
    cfis = [r for r in bad["dispersion"] if r["model"] == "cfis" and r["n_points"]]
    assert cfis and all(r["passed"] is False for r in cfis)
