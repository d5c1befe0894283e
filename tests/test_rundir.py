"""tibrick.rundir: every run-directory file written and read back, atomically; layering."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tibrick import rundir
from tibrick.errors import InputError
from tibrick.vocab import ENERGY_COLUMNS

ROOT = Path(__file__).resolve().parent.parent


def _g10(a):
    """The values as ``%.10g`` writes them."""
    return np.vectorize(lambda v: float(f"{v:.10g}"))(np.asarray(a, float))


def _no_temp(d):
    left = [p for p in d.rglob("*") if p.name.endswith(".tmp") or p.name.startswith(".")]
    assert not left, left


def test_summary_round_trip(tmp_path):
    s = {"scene": "x", "method": "rbsm", "n_bodies": 12, "dt": 1.234567890123e-6,
         "energy_max_rel_drift": None, "dissipated": {"rotational": 0.5, "dashpot": 0.0}}
    p = rundir.write_summary(tmp_path, s)
    assert p == tmp_path / "summary.json"
    assert p.read_text() == json.dumps(s, indent=1) + "\n"
    assert rundir.read_summary(tmp_path) == s
    assert rundir.read_summary(p) == s
    _no_temp(tmp_path)
    with pytest.raises(InputError, match="summary.json: no such file"):
        rundir.read_summary(tmp_path / "nothing")
    p.write_text("[1, 2]")
    with pytest.raises(InputError, match="not a JSON object"):
        rundir.read_summary(tmp_path)


def test_scene_round_trip(tmp_path):
    from tibrick.scene import from_dict

    sc = from_dict({"scene": {"name": "rt"}, "wall": {"pattern": "running_bond", "nx": 7, "ny": 5},
                    "time": {"t_end": 1e-3}})
    rundir.write_scene(tmp_path, sc)
    assert (tmp_path / "scene.toml").read_text() == sc.to_toml()
    back = rundir.read_scene(tmp_path)
    assert back.wall == sc.wall and back.time == sc.time and back.wall.nx == 7
    with pytest.raises(InputError, match="no scene.toml"):
        rundir.read_scene(tmp_path / "empty")
    _no_temp(tmp_path)


def test_energy_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    e = {c: rng.standard_normal(9) * 10.0 ** rng.integers(-8, 8, 9) for c in ENERGY_COLUMNS}
    rundir.write_energy(tmp_path, e)
    lines = (tmp_path / "energy.csv").read_text().splitlines()
    assert lines[0] == "t,kinetic_u,kinetic_theta,potential,dissipated,total"
    assert lines[1].split(",")[0] == f"{e['t'][0]:.10g}"
    assert len(lines) == 10
    back = rundir.read_energy(tmp_path)
    assert list(back) == list(ENERGY_COLUMNS)
    for c in ENERGY_COLUMNS:
        np.testing.assert_array_equal(back[c], _g10(e[c]))
    _no_temp(tmp_path)


def test_probes_round_trip(tmp_path):
    t = np.linspace(0.0, 1e-3, 6)
    probes = {"A": np.arange(18.0).reshape(6, 3) * 1e-4, "top.left": -np.ones((6, 3)) / 3}
    rundir.write_probes(tmp_path, t, probes)
    head = (tmp_path / "probes.csv").read_text().splitlines()[0]
    assert head == "t,A.u1,A.u2,A.theta3,top.left.u1,top.left.u2,top.left.theta3"
    tb, pb = rundir.read_probes(tmp_path)
    np.testing.assert_array_equal(tb, _g10(t))
    assert list(pb) == ["A", "top.left"]
    for n in probes:
        assert pb[n].shape == (6, 3)
        np.testing.assert_array_equal(pb[n], _g10(probes[n]))
    # with the accelerations: three more columns per probe, after all the displacements
    accel = {n: v * 1e3 + 0.5 for n, v in probes.items()}
    rundir.write_probes(tmp_path, t, probes, accel)
    head = (tmp_path / "probes.csv").read_text().splitlines()[0]
    assert head == ("t,A.u1,A.u2,A.theta3,top.left.u1,top.left.u2,top.left.theta3,"
                    "A.a1,A.a2,A.alpha3,top.left.a1,top.left.a2,top.left.alpha3")
    tb, pb = rundir.read_probes(tmp_path)                 # a reader of the displacements alone
    assert list(pb) == ["A", "top.left"]
    tb, pb, ab = rundir.read_probes(tmp_path, accelerations=True)
    assert list(ab) == ["A", "top.left"]
    for n in probes:
        np.testing.assert_array_equal(pb[n], _g10(probes[n]))
        np.testing.assert_array_equal(ab[n], _g10(accel[n]))
    with pytest.raises(ValueError):
        rundir.write_probes(tmp_path, t, probes, {"A": accel["A"]})
    text = (tmp_path / "probes.csv").read_text().replace("top.left.a1", "B.a1", 1)
    (tmp_path / "probes.csv").write_text(text)
    with pytest.raises(InputError):
        rundir.read_probes(tmp_path)
    rundir.write_probes(tmp_path, t, probes)              # a file from before the accelerations
    assert rundir.read_probes(tmp_path, accelerations=True)[2] == {}
    # no probes: the header "t" alone
    rundir.write_probes(tmp_path, [], {})
    assert (tmp_path / "probes.csv").read_text() == "t\n"
    tb, pb = rundir.read_probes(tmp_path)
    assert tb.shape == (0,) and pb == {}
    _no_temp(tmp_path)


def test_snapshot_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    x, u, v = rng.standard_normal((10, 2)), rng.standard_normal((10, 3)), rng.standard_normal((10, 3))
    nbr = rng.integers(-1, 10, (10, 6))
    half = np.full((10, 3), 0.015)
    p1 = rundir.write_snapshot(tmp_path, 1.0e-3, x, u, v, nbr=nbr, half=half)
    p0 = rundir.write_snapshot(tmp_path, 2.5e-4, x, 2 * u, v)
    assert p1 == tmp_path / "snapshots" / "t_0.001.npz" and p0.name == "t_0.00025.npz"
    with np.load(p1) as z:
        assert sorted(z.files) == ["half", "nbr", "t", "u", "v", "x"]
    assert rundir.list_snapshots(tmp_path) == [(2.5e-4, p0), (1.0e-3, p1)]
    assert rundir.list_snapshots(tmp_path / "snapshots") == [(2.5e-4, p0), (1.0e-3, p1)]
    assert rundir.list_snapshots(p1) == [(1.0e-3, p1)]
    s = rundir.read_snapshot(p1)
    assert s["t"] == 1.0e-3
    for k, a in dict(x=x, u=u, v=v, nbr=nbr, half=half).items():
        np.testing.assert_array_equal(s[k], a)
        assert s[k].dtype == a.dtype
    assert rundir.snapshot_time("t_1e-05.npz") == 1e-5 and rundir.snapshot_time("x.npz") is None
    with pytest.raises(FileNotFoundError):
        rundir.list_snapshots(tmp_path / "none")
    _no_temp(tmp_path)


def test_strips_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    t = np.arange(12) * 1e-5
    strips = {"horizontal": {"x": np.arange(9) * 0.06, "u": rng.standard_normal((12, 9, 3)), "width": 3},
              "vertical": {"x": np.arange(10) * 0.03, "u": rng.standard_normal((12, 10, 3)), "width": 3}}
    rundir.write_strips(tmp_path, t, strips)
    with np.load(tmp_path / "strips.npz") as z:
        assert sorted(z.files) == sorted(["t", "names"] + [f"{n}_{k}" for n in strips
                                                           for k in ("x", "u", "angle_deg", "width")])
        assert list(z["names"]) == ["horizontal", "vertical"]
        assert float(z["vertical_angle_deg"]) == 90.0 and int(z["horizontal_width"]) == 3
    back = rundir.read_strips(tmp_path)
    np.testing.assert_array_equal(back["t"], t)
    assert list(back["strips"]) == ["horizontal", "vertical"]
    for n, s in strips.items():
        b = back["strips"][n]
        np.testing.assert_array_equal(b["x"], s["x"])
        np.testing.assert_array_equal(b["u"], s["u"])
        assert b["angle_deg"] == rundir.DEFAULT_ANGLES[n] and b["width"] == 3
    np.savez(tmp_path / "strips.npz", t=t, diag_x=strips["vertical"]["x"], diag_u=strips["vertical"]["u"])
    with pytest.raises(InputError, match="no 'diag_angle_deg'"):
        rundir.read_strips(tmp_path / "strips.npz")
    _no_temp(tmp_path)


def test_field_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    f = {"t": np.arange(5) * 1e-6, "x": rng.standard_normal((8, 2)),
         "u": rng.standard_normal((5, 8, 3)).astype(np.float32), "dt": 1e-6, "period": np.array([0.24, 0.12]),
         "nx": 4, "ny": 2, "mass_diag": np.abs(rng.standard_normal((8, 3))), "xis": rng.standard_normal((7, 2))}
    rundir.write_field(tmp_path, f)
    back = rundir.read_field(tmp_path)
    assert set(back) == set(f)
    assert back["dt"] == 1e-6 and back["nx"] == 4 and back["ny"] == 2
    assert back["u"].dtype == np.float32
    for k in ("t", "x", "u", "period", "mass_diag", "xis"):
        np.testing.assert_array_equal(back[k], f[k])
    with pytest.raises(ValueError):
        rundir.write_field(tmp_path, {"t": f["t"]})
    _no_temp(tmp_path)


def test_writes_are_atomic(tmp_path, monkeypatch):
    rundir.write_summary(tmp_path, {"a": 1})
    rundir.write_strips(tmp_path, [0.0, 1.0], {"vertical": {"x": np.zeros(2), "u": np.zeros((2, 2, 3))}})

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(json, "dumps", boom)
    with pytest.raises(RuntimeError):
        rundir.write_summary(tmp_path, {"a": 2})
    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(RuntimeError):
        rundir.write_strips(tmp_path, [0.0], {"vertical": {"x": np.zeros(1), "u": np.zeros((1, 1, 3))}})
    monkeypatch.undo()
    assert rundir.read_summary(tmp_path) == {"a": 1}                # the old files, whole
    assert rundir.read_strips(tmp_path)["t"].tolist() == [0.0, 1.0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json", "strips.npz", "summary.json"]
    assert rundir.read_manifest(tmp_path) == ["strips.npz", "summary.json"]

    # a write that fails half way leaves no temporary file either
    real = np.savetxt

    def half(f, *a, **k):
        f.write("t,kin")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savetxt", half)
    with pytest.raises(OSError):
        rundir.write_energy(tmp_path, {c: np.zeros(1) for c in ENERGY_COLUMNS})
    monkeypatch.setattr(np, "savetxt", real)
    assert not (tmp_path / "energy.csv").exists()
    _no_temp(tmp_path)


def test_prepare(tmp_path):
    d = tmp_path / "run"
    rundir.prepare(d)
    assert not d.exists()                       # nothing is made before the run has written something
    rundir.write_snapshot(d, 1.0, np.zeros((1, 2)), np.zeros((1, 3)), np.zeros((1, 3)))
    rundir.write_field(d, {"t": np.zeros(1), "x": np.zeros((1, 2)), "u": np.zeros((1, 1, 3)), "dt": 1.0,
                           "period": np.ones(2)})
    (d / "keep.png").write_bytes(b"x")
    with pytest.raises(InputError, match="exists and is not empty"):
        rundir.prepare(d, overwrite=False)
    rundir.prepare(d, overwrite=True)
    assert sorted(p.name for p in d.iterdir()) == ["keep.png"]


def test_a_run_dir_below_a_file_is_refused_in_one_line(tmp_path, capsys):
    """--out below a file: exit 2 and one line naming the file (was an internal error: the
    clean-up of the failed run met NotADirectoryError), and nothing to clean up there."""
    from tibrick.cli import main

    (tmp_path / "f").write_text("a file")
    with pytest.raises(InputError, match="is a file, not a directory"):
        rundir.check_out_dir(tmp_path / "f" / "run", overwrite=True)
    assert rundir.remove_recorded(tmp_path / "f" / "run") == []
    rc = main(["run", str(ROOT / "scenes" / "thesis_ch4_wall.toml"), "--out", str(tmp_path / "f" / "run"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and str(tmp_path / "f") in err[0] and "Traceback" not in err[0], err


def _imports(code: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint(' '.join(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    return out.stdout.split()


@pytest.mark.parametrize("module", ["tibrick.rundir", "tibrick.analysis.fields", "tibrick.analysis.fronts",
                                    "tibrick.analysis.verify", "tibrick.analysis.bloch",
                                    "tibrick.analysis.spectral"])
def test_analysis_and_rundir_do_not_import_sim_or_plot(module):
    mods = _imports(f"import {module}")
    bad = [m for m in mods if m.split(".")[:2] in (["tibrick", "sim"], ["tibrick", "plot"])
           or m == "tibrick.rbsm" or m == "taichi" or m == "matplotlib"]
    assert not bad, bad


def test_theory_draws_nothing():
    mods = _imports("import tibrick.theory.continuum")
    assert "matplotlib" not in mods and not any(m.startswith("tibrick.plot") for m in mods)
    import tibrick.theory.continuum as C

    assert not hasattr(C, "plot_dispersion")


@pytest.mark.parametrize("module", ["tibrick.plot", "tibrick.plot.maps", "tibrick.plot.animation",
                                    "tibrick.plot.profiles", "tibrick.plot.dispersion"])
def test_plot_modules_import_alone(module):
    mods = _imports(f"import {module}")
    assert not any(m.startswith("tibrick.sim") for m in mods)
