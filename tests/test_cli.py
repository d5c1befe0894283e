"""The command line: JSON shapes, exit statuses, one-line errors, wiring, README and CI."""
import importlib.util
import json
import os
import shlex
import shutil
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from tibrick import rundir
from tibrick.cli import main
from tibrick.theory.continuum import LatticeModel
from tibrick.errors import InputError, NumericalError
from tibrick.scene import load

ROOT = Path(__file__).resolve().parents[1]
CH4 = ROOT / "scenes" / "thesis_ch4_wall.toml"
SPHERES = ROOT / "scenes" / "thesis_ch3_spheres.toml"
CSV = ROOT / "scenes" / "thesis_ch4_speeds.csv"
README = ROOT / "README.md"


def cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line(rc, err, *fragments, status=2):
    assert rc == status, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for frag in fragments:
        assert frag in lines[0], lines[0]
    return lines[0]


# -------------------------------------------------------------------- speeds

def test_speeds_json_shape_and_values(capsys):
    rc, out, err = cli(capsys, "speeds", CH4, "--json")
    assert rc == 0 and err == ""
    d = json.loads(out)
    assert set(d) == {"omega_spin", "speeds"}
    assert [row["angle_deg"] for row in d["speeds"]] == [0, 45, 90]
    assert all(set(row) == {"angle_deg", "p", "s"} for row in d["speeds"])
    # the contract's example numbers are this wall's
    assert d["omega_spin"] == pytest.approx(225700.1, rel=1e-6)
    assert d["speeds"][0]["p"] == pytest.approx(4495.0, rel=1e-4)
    assert d["speeds"][0]["s"] == pytest.approx(1709.3, rel=1e-4)
    lm = LatticeModel.from_scene(load(CH4))
    sp = lm.speeds([0, 45, 90])
    assert [r["p"] for r in d["speeds"]] == pytest.approx(sp["p"], rel=1e-12)
    assert [r["s"] for r in d["speeds"]] == pytest.approx(sp["s"], rel=1e-12)
    assert all(r["p"] >= r["s"] for r in d["speeds"])


def test_speeds_table_and_negative_angles(capsys):
    rc, out, _ = cli(capsys, "speeds", CH4, "--angles", "-45,22.5")
    assert rc == 0
    assert "omega_spin = 225700 rad/s" in out
    assert out.splitlines()[-2].split()[0] == "-45" and out.splitlines()[-1].split()[0] == "22.5"
    rc, out, _ = cli(capsys, "speeds", SPHERES, "--angles", "0", "--json")
    assert rc == 0 and json.loads(out)["speeds"][0]["angle_deg"] == 0


def test_set_applies_to_speeds(capsys):
    _, out, _ = cli(capsys, "speeds", CH4, "--json")
    base = json.loads(out)
    _, out, _ = cli(capsys, "speeds", CH4, "--json", "--set", "mortar.k=2.048e12", "--set", "mortar.h=8.88e11")
    stiff = json.loads(out)
    assert stiff["omega_spin"] == pytest.approx(2 * base["omega_spin"], rel=1e-9)
    for a, b in zip(base["speeds"], stiff["speeds"]):
        assert b["p"] == pytest.approx(2 * a["p"], rel=1e-9) and b["s"] == pytest.approx(2 * a["s"], rel=1e-9)


# -------------------------------------------------------------------- dispersion

@pytest.mark.parametrize("model", ["gec", "cfste", "cfis"])
def test_dispersion_json_shape(capsys, model):
    rc, out, err = cli(capsys, "dispersion", CH4, "--model", model, "--angle", "90", "--xi", "10,50", "--json")
    assert rc == 0 and err == ""
    d = json.loads(out)
    assert set(d) == {"model", "angle_deg", "xi", "omega"}
    assert d["model"] == model and d["angle_deg"] == 90 and d["xi"] == [10.0, 50.0]
    assert len(d["omega"]) == 2 and all(len(row) == 3 and row == sorted(row) for row in d["omega"])
    lm = LatticeModel.from_scene(load(CH4))
    assert np.allclose(d["omega"], lm.omega_polar([10.0, 50.0], 90, model), rtol=1e-12)


def test_dispersion_table_and_plot(capsys, tmp_path):
    png = tmp_path / "new" / "folder" / "d.png"
    rc, out, _ = cli(capsys, "dispersion", SPHERES, "--model", "cfis", "--angle", "30", "--xi", "0,1,2",
                     "--plot", png)
    assert rc == 0
    assert out.splitlines()[-1] == str(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(out.splitlines()) == 2 + 3 + 1
    rc, out, _ = cli(capsys, "dispersion", CH4, "--model", "gec", "--angle", "0", "--xi", "5",
                     "--plot", png, "--json")
    assert rc == 0 and json.loads(out)["plot"] == str(png)


def _quick_start():
    text = README.read_text()
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    block = section.split("```bash\n", 1)[1].split("```", 1)[0]
    return [line for line in block.splitlines() if line.strip() and not line.lstrip().startswith("#")]


def test_readme_quick_start_has_two_commands():
    first, second = _quick_start()
    assert first == "pip install . && tibrick run scenes/thesis_ch4_small.toml --overwrite"
    assert second == "pip install '.[test]' && python -m pytest -q"
    assert (ROOT / "docs" / "dispersion_ch4.png").is_file()
    assert "](docs/dispersion_ch4.png)" in README.read_text()


def test_readme_first_command_leaves_a_wave_image(capsys, tmp_path):
    first = _quick_start()[0]
    argv = shlex.split(first.split("&&", 1)[1])
    assert argv[0] == "tibrick" and argv[1] == "run"
    out_dir = tmp_path / "run"
    old = os.getcwd()
    os.chdir(ROOT)
    try:
        rc, out, err = cli(capsys, *argv[1:], "--out", str(out_dir), "--quiet")
    finally:
        os.chdir(old)
    assert rc == 0, err
    pngs = sorted(out_dir.glob("umag_t*.png"))
    assert len(pngs) == 2 and all(p.stat().st_size > 20_000 for p in pngs)
    # the time series of every run: energy.png and probes.png (the scene has probes A and B)
    for name in ("energy.png", "probes.png"):
        png = out_dir / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000, name
        assert name in rundir.read_manifest(out_dir)
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["n_bodies"] == 39001 and summary["energy_max_rel_drift"] < 1e-3
    # and it verifies: every row PASS, or n/a where the strip has no ridge of that branch
    rc, out, err = cli(capsys, "verify", out_dir, "--json")
    assert rc == 0 and err == "", err
    res = json.loads(out)
    assert res["passed"] is True
    rows = res["dispersion"] + res["wavefronts"]
    assert all(r["passed"] is True for r in rows if r.get("n_points", 1))
    assert sum(r["passed"] is True for r in res["dispersion"]) == 6 and len(res["wavefronts"]) == 2


def test_readme_dispersion_command_works(capsys, tmp_path):
    png = tmp_path / "dispersion_ch4.png"
    argv = ["dispersion", "scenes/thesis_ch4_wall.toml", "--model", "cfis", "--angle", "90",
            "--xi", "1,5,10,20,30,40,50", "--plot", str(png)]
    old = os.getcwd()
    os.chdir(ROOT)
    try:
        rc, out, err = cli(capsys, *argv)
    finally:
        os.chdir(old)
    assert rc == 0 and err == ""
    assert png.is_file() and out.splitlines()[-1] == str(png)
    assert len(out.splitlines()) == 2 + 7 + 1


# -------------------------------------------------------------------- estimate

def test_estimate_recovers_k_and_h(capsys, tmp_path):
    lm = LatticeModel.from_scene(load(CH4)).with_springs(3.0e11, 1.0e11)
    ang = [0.0, 30.0, 60.0, 90.0]
    sp = lm.speeds(ang)
    f = tmp_path / "speeds.csv"
    f.write_text("angle_deg,speed,wave\n" + "".join(
        f"{a},{float(p)!r},p\n{a},{float(s)!r},s\n" for a, p, s in zip(ang, sp["p"], sp["s"])))
    rc, out, err = cli(capsys, "estimate", CH4, "--speeds", f, "--json")
    assert rc == 0 and err == ""
    d = json.loads(out)
    assert {"k", "h", "k_std", "h_std", "residuals"} <= set(d)
    assert d["k"] == pytest.approx(3.0e11, rel=1e-6) and d["h"] == pytest.approx(1.0e11, rel=1e-6)
    assert len(d["residuals"]) == 8


def test_estimate_table(capsys):
    rc, out, _ = cli(capsys, "estimate", CH4, "--speeds", CSV)
    assert rc == 0
    k = float(out.splitlines()[1].split()[2])
    h = float(out.splitlines()[2].split()[2])
    assert k == pytest.approx(5.12e11, rel=0.03) and h == pytest.approx(2.22e11, rel=0.03)


# -------------------------------------------------------------------- bad input: exit 2, one line

def _scene_mistakes():
    spec = importlib.util.spec_from_file_location("_scene_cases", Path(__file__).with_name("test_scene.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.MISTAKES


MISTAKES = _scene_mistakes()


@pytest.mark.parametrize("text,key,allowed", MISTAKES, ids=[f"m{i}" for i in range(len(MISTAKES))])
def test_scene_mistakes_exit_2(capsys, tmp_path, text, key, allowed):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    rc, out, err = cli(capsys, "speeds", f)
    assert out == ""
    assert_one_line(rc, err, f"tibrick speeds: error: {f}: {key}", allowed)


BAD_OPTIONS = [
    (["dispersion", CH4, "--model", "foo", "--angle", "90", "--xi", "1"],
     ["argument --model: invalid choice: 'foo'", "'gec', 'cfste', 'cfis'"]),
    (["dispersion", CH4, "--model", "cfis", "--angle", "90", "--xi", "1,-2"],
     ['--xi = "1,-2"', "-2 is out of range", ">= 0 (rad/m)"]),
    (["dispersion", CH4, "--model", "cfis", "--angle", "90", "--xi", "1,,2"], ['--xi = "1,,2"', "must be"]),
    (["dispersion", CH4, "--model", "cfis", "--angle", "90", "--xi", "a"], ['"a" is not a number']),
    (["dispersion", CH4, "--model", "cfis", "--angle", "north", "--xi", "1"],
     ['--angle = "north"', "must be a finite number"]),
    (["dispersion", CH4, "--model", "cfis", "--angle", "90", "--xi", "1", "--plot", "x.jpg"],
     ['--plot = "x.jpg"', ".png"]),
    (["dispersion", CH4, "--angle", "90", "--xi", "1"], ["required: --model"]),
    (["speeds", CH4, "--angles", "0,x"], ['--angles = "0,x"', '"x" is not a number']),
    (["speeds", "nope.toml"], ["nope.toml: cannot read the scene file: no such file"]),
    (["speeds", CH4, "--set", "wall.nx=-3"], [f"{CH4}: wall.nx = -3 (from --set): must be a positive integer"]),
    (["speeds", CH4, "--set", "garbage"], ['--set = "garbage"', "must be KEY=VALUE"]),
    (["speeds", CH4, "--set", "mortar.q=1"], ["mortar.q = 1 (from --set): unknown key; allowed: k, h"]),
    (["estimate", CH4, "--speeds", "missing.csv"], ["missing.csv: cannot read speeds file"]),
    (["estimate", CH4], ["required: --speeds"]),
    (["frobnicate"], ["invalid choice: 'frobnicate'"]),
    (["run", CH4, "--arch", "tpu"], ["argument --arch: invalid choice: 'tpu'"]),
    (["run", CH4, "--precision", "f16"], ["argument --precision: invalid choice: 'f16'"]),
    (["verify", "no/such/run"], ['RUN_DIR = "no/such/run"', "no such run directory"]),
    (["speeds"], ["required: SCENE"]),
    ([], ["required: COMMAND"]),
]


@pytest.mark.parametrize("argv,fragments", BAD_OPTIONS, ids=[" ".join(map(str, a[:1] + a[2:]))[:40] or "none"
                                                           for a, _ in BAD_OPTIONS])
def test_bad_options_exit_2(capsys, argv, fragments):
    rc, out, err = cli(capsys, *argv)
    assert out == ""
    assert_one_line(rc, err, *fragments)


@pytest.mark.parametrize("body,fragment", [
    ("angle,speed,wave\n0,1,p\n", "header"),
    ("angle_deg,speed,wave\n0,-4000,p\n90,2000,s\n", "speed = -4000"),
    ("angle_deg,speed,wave\n0,4000,q\n90,2000,s\n", "allowed: p, s"),
    ("angle_deg,speed,wave\n0,4000,p\n", "at least 2"),
])
def test_bad_speeds_csv_exit_2(capsys, tmp_path, body, fragment):
    f = tmp_path / "s.csv"
    f.write_text(body)
    rc, out, err = cli(capsys, "estimate", CH4, "--speeds", f)
    assert out == ""
    assert_one_line(rc, err, f"tibrick estimate: error: {f}", fragment)


def test_subprocess_no_traceback_and_no_taichi(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[wall]\nnx = -3\n[time]\nt_end = 1e-3\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-m", "tibrick", "speeds", str(bad)], capture_output=True, text=True,
                       env=env, cwd=tmp_path)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr == f"tibrick speeds: error: {bad}: wall.nx = -3: must be a positive integer\n"
    p = subprocess.run([sys.executable, "-m", "tibrick", "dispersion", str(CH4), "--model", "foo", "--angle", "1",
                        "--xi", "1"], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert p.returncode == 2 and len(p.stderr.splitlines()) == 1 and "Traceback" not in p.stderr
    p = subprocess.run([sys.executable, "-m", "tibrick", "--help"], capture_output=True, text=True, env=env)
    assert p.returncode == 0 and "dispersion" in p.stdout
    code = ("import sys, json; from tibrick.cli import main; rc = main(['speeds', sys.argv[1], '--json']); "
            "assert rc == 0; assert 'taichi' not in sys.modules, 'speeds imported taichi'")
    p = subprocess.run([sys.executable, "-c", code, str(CH4)], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["speeds"][0]["angle_deg"] == 0


def test_help_and_version(capsys):
    assert main(["--help"]) == 0
    assert "speeds" in capsys.readouterr().out
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("tibrick ")
    assert main(["dispersion", "--help"]) == 0


# -------------------------------------------------------------------- run / verify / bench wiring

@pytest.fixture
def fake_simulator(monkeypatch):
    calls = []
    mod = types.ModuleType("tibrick.sim.run")

    def run_scene(scene, out_dir, arch, precision, overwrite, quiet, plots=None):
        calls.append(dict(scene=scene, out_dir=out_dir, arch=arch, precision=precision,
                          overwrite=overwrite, quiet=quiet))
        if mod.fail is not None:
            raise mod.fail
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        return {"scene": scene.name, "n_bodies": 3, "n_steps": 10, "dt": 1e-7, "dt_crit": 2e-7,
                "dissipated": {}, "wall_s": np.float64(0.5)}

    mod.run_scene = run_scene
    mod.fail = None
    mod.calls = calls
    monkeypatch.setitem(sys.modules, "tibrick.sim.run", mod)
    return mod


def test_run_passes_scene_and_options(capsys, tmp_path, fake_simulator):
    out_dir = tmp_path / "run1"
    rc, out, err = cli(capsys, "run", CH4, "--out", out_dir, "--set", "wall.nx=21", "--set", "mortar.k=3.1e11",
                       "--arch", "cpu", "--precision", "f32", "--quiet")
    assert rc == 0 and err == ""
    assert out.splitlines() == [str(out_dir)]
    (call,) = fake_simulator.calls
    s = call["scene"]
    assert s.wall.nx == 21 and s.mortar.k == 3.1e11 and s.precision == "f32" and s.output.dir == str(out_dir)
    assert "nx = 21" in s.to_toml() and 'precision = "f32"' in s.to_toml()
    assert call == dict(scene=s, out_dir=str(out_dir), arch="cpu", precision="f32", overwrite=False, quiet=True)


def test_run_defaults_json_and_overwrite(capsys, tmp_path, fake_simulator, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, _ = cli(capsys, "run", CH4, "--json")
    assert rc == 0
    assert json.loads(out)["wall_s"] == 0.5
    call = fake_simulator.calls[-1]
    assert (call["out_dir"], call["arch"], call["precision"], call["quiet"]) == ("runs/thesis-ch4-wall", "auto",
                                                                                 "f64", False)
    (tmp_path / "runs" / "thesis-ch4-wall" / "summary.json").write_text("{}")
    rc, out, err = cli(capsys, "run", CH4)
    assert_one_line(rc, err, 'output dir = "runs/thesis-ch4-wall"', "--overwrite")
    assert len(fake_simulator.calls) == 1
    rc, out, err = cli(capsys, "run", CH4, "--overwrite")
    assert rc == 0 and fake_simulator.calls[-1]["overwrite"] is True
    assert "n_bodies: 3" in out and out.splitlines()[-1] == "runs/thesis-ch4-wall"


def test_run_numerical_failure_exit_3(capsys, tmp_path, fake_simulator):
    fake_simulator.fail = NumericalError("non-finite displacement at step 12 (dt = 2e-07 s, dt_crit = 1e-07 s)")
    rc, out, err = cli(capsys, "run", CH4, "--out", tmp_path / "r")
    assert_one_line(rc, err, "tibrick run: numerical failure: non-finite displacement", "dt_crit", status=3)


def test_input_error_from_simulator_exit_2(capsys, tmp_path, fake_simulator):
    fake_simulator.fail = InputError("scenes/x.toml: wall.nx = 1: the wall needs at least 2 bricks per course")
    rc, out, err = cli(capsys, "run", CH4, "--out", tmp_path / "r")
    assert_one_line(rc, err, "wall.nx = 1")


def test_unexpected_exception_exit_1(capsys, tmp_path, fake_simulator):
    fake_simulator.fail = RuntimeError("boom\nsecond line")
    rc, out, err = cli(capsys, "run", CH4, "--out", tmp_path / "r")
    assert_one_line(rc, err, "tibrick run: internal error: RuntimeError: boom second line", status=1)


def test_run_without_simulator_exit_2(capsys, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "tibrick.sim.run", None)
    rc, out, err = cli(capsys, "run", CH4, "--out", tmp_path / "r")
    assert_one_line(rc, err, "tibrick run: error: the simulator is not installed in this build")


def test_run_scene_errors_exit_2(capsys, tmp_path, fake_simulator):
    rc, out, err = cli(capsys, "run", CH4, "--set", "time.t_end=-1", "--out", tmp_path / "r")
    assert_one_line(rc, err, "time.t_end = -1 (from --set): must be a positive number (s)")
    assert fake_simulator.calls == []


@pytest.mark.parametrize("text,sets,fragment", [
    ('[scene]\nmethod = "pds"\n[wall]\npattern = "stack_bond"\n', [], 'scene.method = "pds": needs triangles'),
    ('[wall]\npattern = "stack_bond"\n', ["scene.method=pds"], 'scene.method = "pds" (from --set): needs triangles'),
    ('[scene]\nmethod = "pds"\n[damping]\nmortar_d = 10.0\n', [], 'damping.mortar_d = 10.0: is a dashpot of the RBSM'),
    ("[damping]\nomega0_ratio = 0.5\n", [], 'damping.omega0_ratio = 0.5: belongs to scene.method = "pds"'),
    ("", ["damping.omega0_ratio=0.5"], 'damping.omega0_ratio = 0.5 (from --set): belongs to scene.method = "pds"'),
    ('[scene]\nmethod = "pds"\n[damping]\nomega0_ratio = 0.5\nrotational_zeta = 0.1\n', [],
     'damping.rotational_zeta = 0.1: has nothing to act on with damping.omega0_ratio > 0'),
    ("", ["time.dt=1e-7", "time.dt_safety=0.5"], 'time.dt_safety = 0.5 (from --set): only used with time.dt = "auto"'),
    ('[wall]\npattern = "stack_bond"\nedges = "jagged"\n', [], 'wall.edges = "jagged": only for wall.pattern'),
    ("[output]\nframes = 12\n", [], "output.frames = 12: only used with output.animation"),
])
def test_run_refuses_keys_that_would_be_ignored(capsys, tmp_path, fake_simulator, text, sets, fragment):
    f = tmp_path / "s.toml"
    f.write_text(text + '[time]\nt_end = 1e-4\n[[excitation]]\nkind = "pulse"\ndof = "u2"\n'
                 'amplitude = 1e-3\nomega = 1e4\n')
    argv = ["run", f, "--out", tmp_path / "r"] + [a for kv in sets for a in ("--set", kv)]
    rc, out, err = cli(capsys, *argv)
    assert out == ""
    assert_one_line(rc, err, f"tibrick run: error: {f}: {fragment}")
    assert fake_simulator.calls == []
    assert not (tmp_path / "r").exists()


def test_run_refusals_in_a_subprocess_leak_no_traceback(tmp_path):
    f = tmp_path / "pds.toml"
    f.write_text('[scene]\nmethod = "pds"\n[wall]\npattern = "stack_bond"\n[time]\nt_end = 1e-4\n')
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for extra in ([], ["--set", "scene.method=rbsm", "--set", "damping.omega0_ratio=0.2"]):
        p = subprocess.run([sys.executable, "-m", "tibrick", "run", str(f), "--out", str(tmp_path / "r"), *extra],
                           capture_output=True, text=True, env=env, cwd=tmp_path)
        assert p.returncode == 2 and p.stdout == "", p.stderr
        assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
        key = "damping.omega0_ratio = 0.2 (from --set)" if extra else 'scene.method = "pds"'
        assert p.stderr.startswith(f"tibrick run: error: {f}: {key}: "), p.stderr


def test_verify_and_bench_wiring(capsys, tmp_path, monkeypatch):
    seen = []
    verify = types.ModuleType("tibrick.analysis.verify")
    fake = {"dispersion": [{"model": "cfis", "branch": "r", "strip": "horizontal",
                            "median_rel_err": np.float64(0.01), "xi_a_valid_max": 1.5, "n_bins": 12}],
            "wavefronts": [{"wave": "p", "section": "P-P", "angle_deg": 90.0, "measured": 2890.0,
                            "predicted": 2881.4, "rel_err": 0.003}],
            "tol": 0.02, "run_dir": "RUN"}
    verify.verify_run = lambda run_dir: seen.append(run_dir) or fake
    bench = types.ModuleType("tibrick.bench")
    bench.run_bench = lambda: {"rows": [{"case": "ch4", "body_steps_per_s": 1.5e7}]}
    monkeypatch.setitem(sys.modules, "tibrick.analysis.verify", verify)
    monkeypatch.setitem(sys.modules, "tibrick.bench", bench)
    rc, out, _ = cli(capsys, "verify", tmp_path, "--json")
    assert rc == 0 and json.loads(out)["dispersion"][0]["median_rel_err"] == 0.01
    assert seen == [str(tmp_path)]
    rc, out, _ = cli(capsys, "verify", tmp_path)
    assert rc == 0
    row = next(line for line in out.splitlines() if "horizontal" in line)
    assert row.split() == ["horizontal", "cfis", "r", "1.000%", "1.500", "-", "12", "n/a"]
    front = next(line for line in out.splitlines() if "P-P" in line)
    assert front.split()[-2:] == ["0.30%", "n/a"]
    rc, out, _ = cli(capsys, "bench", "--json")
    assert rc == 0 and json.loads(out)["rows"][0]["case"] == "ch4"
    rc, out, _ = cli(capsys, "bench")
    assert rc == 0 and "ch4" in out
    monkeypatch.setitem(sys.modules, "tibrick.bench", None)
    rc, _, err = cli(capsys, "bench")
    assert_one_line(rc, err, "tibrick bench: error: the benchmark module is not installed in this build")


# -------------------------------------------------------------------- CI script

def test_ci_runs_the_readme_test_command():
    ci = ROOT / ".ci" / "run"
    assert os.access(ci, os.X_OK)
    assert "set -euo pipefail" in ci.read_text()
    p = subprocess.run(["bash", str(ci), "--print-command"], capture_output=True, text=True, check=True)
    assert p.stdout.strip() == _quick_start()[1]


@pytest.mark.parametrize("commands,status,says", [
    (["echo one", "exit 5"], 1, "ran no test"),
    (["echo one", "exit 3"], 3, "exit status 3"),
    (["echo one", "echo '1 passed'"], 0, "ci: passed"),
    (["echo one"], 1, "exactly 2 command lines"),
])
def test_ci_script_statuses(tmp_path, commands, status, says):
    (tmp_path / ".ci").mkdir()
    shutil.copy(ROOT / ".ci" / "run", tmp_path / ".ci" / "run")
    block = "\n".join(commands)
    (tmp_path / "README.md").write_text(f"# x\n\n## Quick start\n\n```bash\n{block}\n```\n\n## More\n\n```bash\nexit 9\n```\n")
    p = subprocess.run(["bash", str(tmp_path / ".ci" / "run")], capture_output=True, text=True,
                       stdin=subprocess.DEVNULL)
    assert p.returncode == status, p.stdout + p.stderr
    assert says in p.stdout + p.stderr


def test_console_pauses_the_garbage_collector_until_the_commands_imports(tmp_path):
    """``tibrick`` (cli.console): no garbage collection while the command's modules load,
    then what they made frozen and the collector on again (cli._import); main() alone, as
    the tests call it, leaves the collector as it is."""
    code = ("import gc, os, sys; n = []; from tibrick import cli; "
            "gc.callbacks.append(lambda phase, info: n.append(gc.get_freeze_count()) if phase == 'start' else None); "
            "os._exit = lambda rc: print(rc, gc.isenabled(), gc.get_freeze_count() > 0, sum(1 for f in n if f == 0)); "
            "sys.argv = ['tibrick', 'speeds', %r, '--json']; cli.console()" % str(CH4))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    rc, enabled, frozen, unfrozen_collections = out.stdout.strip().splitlines()[-1].split()
    assert (rc, enabled, frozen, unfrozen_collections) == ("0", "True", "True", "0")
    import gc

    assert gc.isenabled()
    assert main(["speeds", str(CH4), "--json"]) == 0
    assert gc.isenabled()


@pytest.mark.parametrize("given", [None, "2"])
def test_a_run_loads_openblas_with_one_thread_unless_told(tmp_path, given):
    """``tibrick run``: OPENBLAS_NUM_THREADS=1 before numpy loads (no BLAS thread spinning
    beside the stepping and the drawing processes), unless the environment sets it."""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    env["PYTHONPATH"] = str(ROOT)
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    (tmp_path / "f").write_text("a file")
    code = ("import os, sys; from tibrick import cli; "
            "os._exit = lambda rc: print(rc, os.environ.get('OPENBLAS_NUM_THREADS'), 'numpy' in sys.modules); "
            "sys.argv = ['tibrick', 'run', %r, '--out', %r, '--quiet']; cli.console()"
            % (str(CH4), str(tmp_path / "f" / "run")))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert out.stdout.split()[-3:] == ["2", given or "1", "True"], out.stdout + out.stderr
