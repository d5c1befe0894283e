"""What a new user hit (issue 11): output that pipes, run directories that hold one
run, verify that says pass or fail, warnings for impossible inputs, time that ends
at t_end, messages that name the key, a README that stays in the repository, and
pictures that say what they show."""
from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from tibrick import rundir
from tibrick.cli import main
from tibrick.errors import PlausibilityWarning
from tibrick.scene import load, loads

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
CH4 = SCENES / "thesis_ch4_wall.toml"
README = ROOT / "README.md"
ENV = dict(os.environ, PYTHONPATH=str(ROOT))

SMALL = """
[scene]
name = "small"
[wall]
nx = 31
ny = 41
[[excitation]]
kind = "pulse"
at = {at}
dof = "u2"
amplitude = 0.002
omega = 4e4
[analysis]
every = 1
[time]
t_end = {t_end}
{dt}
[output]
snapshots = {snaps}
fields = ["umag"]
[[output.probe]]
name = "A"
at = {probe}
"""


def small(tmp_path, name="s.toml", *, t_end=4e-4, snaps="[1e-4, 2e-4, 4e-4]", probe="[0.0, 0.3]",
          at='"center"', dt=""):
    f = tmp_path / name
    f.write_text(SMALL.format(t_end=t_end, snaps=snaps, probe=probe, at=at, dt=dt))
    return f


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """One run of the small wall (pulse and probe off the grid), verified: (run dir, verify JSON, rc)."""
    tmp = tmp_path_factory.mktemp("small")
    f = small(tmp, probe="[0.01, 0.3]", at="[0.04, 0.0]", snaps="[9.6e-5, 2e-4, 4e-4]")
    out = tmp / "run"
    assert main(["run", str(f), "--out", str(out), "--quiet"]) == 0
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["verify", str(out), "--json"])
    return out, json.loads(buf.getvalue()), rc


def cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ------------------------------------------------------------------ 1. output that pipes
def _run_sub(*argv, cwd=None):
    return subprocess.run([sys.executable, "-m", "tibrick", *map(str, argv)], capture_output=True, text=True,
                          env=ENV, cwd=cwd)


def _check_stdout(scene, tmp_path, *sets):
    out = tmp_path / "run"
    p = _run_sub("run", scene, "--out", out, "--json", *sets)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)                    # the whole of stdout is one JSON document
    assert p.stdout.count("\n") == 1 and summary["n_bodies"] > 0
    assert "[Taichi]" not in p.stdout + p.stderr      # no banner anywhere
    q = _run_sub("run", scene, "--out", out, "--quiet", "--overwrite", *sets)
    assert q.returncode == 0, q.stderr
    assert q.stdout == f"{out}\n"                     # exactly one line: the run directory
    return summary


def test_run_json_and_quiet_stdout(tmp_path):
    _check_stdout(small(tmp_path, t_end=1e-4, snaps="[1e-4]"), tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("scene", sorted(p.name for p in SCENES.glob("*.toml")))
def test_every_shipped_scene_pipes(scene, tmp_path):
    _check_stdout(SCENES / scene, tmp_path)


def test_shipped_scenes_are_plausible():
    from tibrick import plausible

    for f in sorted(SCENES.glob("*.toml")):
        assert plausible.scene_problems(load(f)) == [], f


# ------------------------------------------------------------------ 2. --overwrite
def test_overwrite_removes_what_tibrick_wrote(capsys, tmp_path):
    out = tmp_path / "run"
    first = small(tmp_path, "a.toml")
    assert cli(capsys, "run", first, "--out", out, "--quiet")[0] == 0
    rc, _, err = cli(capsys, "verify", out)
    assert rc in (0, 4), err
    old = {p.name for p in out.glob("*.png")}
    assert {"umag_t0.000400.png", "profiles.png"} <= old and any(n.startswith("dispersion_") for n in old)
    (out / "my_notes.txt").write_text("mine")
    (out / "snapshots" / "mine.npz").write_bytes(b"x")
    shorter = small(tmp_path, "b.toml", t_end=2e-4, snaps="[2e-4]")
    rc, _, err = cli(capsys, "run", shorter, "--out", out, "--overwrite", "--quiet")
    assert rc == 0, err
    names = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert names == sorted(rundir.read_manifest(out) + ["manifest.json", "my_notes.txt", "snapshots/mine.npz"])
    assert [p.name for p in out.glob("umag_t*.png")] == ["umag_t0.000200.png"]
    assert not list(out.glob("dispersion_*.png")) and not (out / "profiles.png").exists()
    assert (out / "my_notes.txt").read_text() == "mine"


def test_overwrite_cleans_a_directory_of_an_older_tibrick(tmp_path):
    d = tmp_path / "old"
    (d / "snapshots").mkdir(parents=True)
    for n in ("summary.json", "scene.toml", "umag_t9.63879e-05.png", "profiles.png", "dispersion_vertical_gec.png",
              "snapshots/t_9.63879e-05.npz", "mine.txt"):
        (d / n).write_text("x")
    rundir.prepare(d, overwrite=True)
    assert [p.name for p in d.rglob("*")] == ["mine.txt"]


# ------------------------------------------------------------------ 3. a failed run, retried
def test_failed_run_does_not_block_its_retry(capsys, tmp_path):
    out = tmp_path / "run"
    bad = small(tmp_path, "bad.toml", dt="dt = 1e-5")            # above dt_crit: exit 3
    rc, _, err = cli(capsys, "run", bad, "--out", out, "--quiet")
    assert rc == 3 and "dt_crit" in one_line(err)
    assert not rundir.holds_files(out)
    rc, _, err = cli(capsys, "run", small(tmp_path, "bad.toml", probe="[50.0, 0.0]"), "--out", out, "--quiet")
    assert rc == 2 and not rundir.holds_files(out)
    rc, out_text, err = cli(capsys, "run", small(tmp_path, "good.toml"), "--out", out, "--quiet")
    assert rc == 0, err
    assert out_text == f"{out}\n"


# ------------------------------------------------------------------ 4. verify: PASS / FAIL
def _fake_verify(monkeypatch, result):
    mod = types.ModuleType("tibrick.analysis.verify")
    mod.verify_run = lambda run_dir: result
    monkeypatch.setitem(sys.modules, "tibrick.analysis.verify", mod)


def test_verify_exit_status_and_result_column(capsys, tmp_path, monkeypatch):
    row = {"model": "cfis", "branch": "s", "strip": "horizontal", "median_rel_err": 0.05,
           "xi_a_valid_max": 0.2, "xi_a_valid_theory": 1.5, "n_bins": 9, "passed": False}
    front = {"wave": "p", "section": "P-P", "angle_deg": 90.0, "measured": 2890.0, "predicted": 2881.4,
             "rel_err": 0.003, "passed": True}
    _fake_verify(monkeypatch, {"dispersion": [row], "wavefronts": [front], "tol": 0.02, "run_dir": "R"})
    rc, out, err = cli(capsys, "verify", tmp_path)
    assert rc == 4
    assert "horizontal cfis s" in one_line(err) and "FAILED" in err
    line = next(ln for ln in out.splitlines() if "horizontal" in ln)
    assert line.split()[-1] == "FAIL"
    assert next(ln for ln in out.splitlines() if "P-P" in ln).split()[-1] == "PASS"
    assert out.splitlines()[-1].startswith("result: FAIL")
    rc, out, _ = cli(capsys, "verify", tmp_path, "--json")
    assert rc == 4 and json.loads(out)["periodic"] is None
    row["passed"] = True
    rc, out, err = cli(capsys, "verify", tmp_path)
    assert rc == 0 and err == "" and out.splitlines()[-1].startswith("result: PASS")


def test_verify_json_has_periodic_on_an_ordinary_run(small_run):
    out, d, rc = small_run
    assert "periodic" in d and d["periodic"] is None
    assert isinstance(d["passed"], bool) and rc == (0 if d["passed"] else 4)
    for r in d["dispersion"]:
        assert r["passed"] in (True, False, None)
        assert (r["passed"] is None) == (r["n_points"] == 0)
    assert {"dispersion_horizontal_cfis.png", "profiles.png"} <= set(rundir.read_manifest(out))


def test_front_rows_judge_a_dispersive_pulse_against_the_band():
    from tibrick.analysis.fronts import front_rows

    def prof(meas_p, meas_s, phase_p, phase_s):
        return {"dof": "u2", "omega": 4e4, "phase_speeds": {"p": phase_p, "s": phase_s},
                "speeds": {"p": {"measured": meas_p, "predicted": 2881.4},
                           "s": {"measured": meas_s, "predicted": 1709.3}}}

    p, s = front_rows(prof(2883.8, 1783.2, 2860.3, 1798.7))
    assert p["passed"] is True and "predicted_band" not in p          # -0.7 %: a long-wave check
    assert s["passed"] is True and s["predicted_band"] == [1709.3, 1798.7] and "dispersive" in s["note"]
    p, s = front_rows(prof(2990.0, 1900.0, 2860.3, 1798.7))
    assert p["passed"] is False and s["passed"] is False               # outside even the band
    p, s = front_rows(prof(2883.8, 1783.2, 2881.0, 1712.0))
    assert s["passed"] is False                                         # no dispersion: 4.3 % is a FAIL


# ------------------------------------------------------------------ 5. impossible inputs
def test_brick_length_in_mm_warns(capsys):
    with pytest.warns(PlausibilityWarning) as rec:
        rc, out, _ = cli(capsys, "speeds", CH4, "--set", "brick.length=60", "--json")
    assert rc == 0 and json.loads(out)["speeds"][0]["p"] > 1e6
    msgs = [str(w.message) for w in rec]
    assert any("brick.length = 60" in m and "100 : 1" in m for m in msgs)
    assert any("p-speed" in m and "beyond 10000 m/s" in m for m in msgs)
    assert all("\n" not in m and m.startswith(str(CH4)) for m in msgs)


def test_warnings_are_one_line_each_on_stderr(tmp_path):
    p = _run_sub("speeds", CH4, "--set", "brick.density=1.85", "--json")
    assert p.returncode == 0 and json.loads(p.stdout)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 2, p.stderr                                   # density, and the speed it gives
    assert lines[0].startswith(f"tibrick: warning: {CH4}: brick.density = 1.85: outside 100 to 30000 kg/m^3")
    assert "p-speed" in lines[1]


def test_speeds_in_km_per_s_warn(capsys, tmp_path):
    csv = tmp_path / "kms.csv"
    rows = [line.split(",") for line in (SCENES / "thesis_ch4_speeds.csv").read_text().splitlines()
            if line and line[0].isdigit()]
    csv.write_text("angle_deg,speed,wave\n" + "".join(f"{a},{float(v) / 1000},{w}\n" for a, v, w in rows))
    with pytest.warns(PlausibilityWarning, match=r"km/s given for m/s") as rec:
        rc, _, _ = cli(capsys, "estimate", CH4, "--speeds", csv, "--json")
    assert rc == 0 and str(rec[0].message).startswith(f"{csv}: speed:")


@pytest.mark.parametrize("key,probe,at", [("output.probe[0].at = [50, 0]", "[50.0, 0.0]", '"center"'),
                                          ("excitation[0].at = [0, -3]", "[0.0, 0.3]", "[0.0, -3.0]")])
def test_points_outside_the_wall_exit_2(capsys, tmp_path, key, probe, at):
    rc, out, err = cli(capsys, "run", small(tmp_path, probe=probe, at=at), "--out", tmp_path / "r")
    line = one_line(err)
    assert rc == 2 and out == ""
    assert f"tibrick run: error: {tmp_path / 's.toml'}: {key}: outside the wall; must lie in x in [-0.93, 0.93] m" in line


def test_summary_records_where_points_act(small_run):
    out, _, _ = small_run
    summary = rundir.read_summary(out)
    (exc,) = summary["excitation_points"]
    (probe,) = summary["probe_points"]
    assert exc["key"] == "excitation[0].at" and exc["at"] == [0.04, 0.0]
    assert exc["body"] == summary["source_body"] and exc["xy"] == summary["source_xy"]
    x = rundir.read_snapshot(rundir.list_snapshots(out)[0][1])["x"]
    np.testing.assert_allclose(exc["xy"], x[exc["body"]])
    assert exc["xy"] != [0.04, 0.0] and exc["offset"] > 0                  # snapped, and says where
    assert probe["name"] == "A" and probe["key"] == "output.probe[0].at" and probe["at"] == [0.01, 0.3]
    np.testing.assert_allclose(probe["xy"], x[probe["body"]])
    assert probe["offset"] == pytest.approx(math.hypot(probe["xy"][0] - 0.01, probe["xy"][1] - 0.3))


def test_point_far_from_any_body_warns():
    from tibrick.sim.run import locate_points

    scene = loads('[wall]\nnx = 3\nny = 3\n[time]\nt_end = 1e-4\n[[output.probe]]\nname = "A"\nat = [0.0, 0.0]\n')
    x = np.array([[-1.0, -1.0], [1.0, 1.0]])
    model = types.SimpleNamespace(x=x, half=np.full((2, 3), 0.03), scale=1.0,
                                  nearest_body=lambda xy: int(np.argmin(np.hypot(*(x - xy).T))))
    with pytest.warns(PlausibilityWarning, match=r"output.probe\[0\].at = \[0, 0\]: the nearest body"):
        pts = locate_points(scene, model)
    assert pts["probes"][0]["offset"] == pytest.approx(math.sqrt(2))


# ------------------------------------------------------------------ 6. time
def test_run_ends_exactly_at_t_end(tmp_path):
    from tibrick.sim import run as simulate

    with pytest.warns(PlausibilityWarning, match="time.t_end = 1e-06: shorter than the pulse"):
        res = simulate.run(small(tmp_path, t_end=1e-6, snaps="[1e-6]"), tmp_path / "r", render=False)
    s = res.summary
    assert s["n_steps"] == 1 and s["t_end"] == 1e-6 and s["dt"] == 1e-6
    assert s["dt_requested"] > 1e-6 and s["dt_adjusted"] is True and "t_end" in s["dt_note"]
    assert res.energy["t"][-1] == pytest.approx(1e-6, rel=1e-12)
    res = simulate.run(small(tmp_path, t_end=2e-4, snaps="[2e-4]"), tmp_path / "q", render=False)
    s = res.summary
    assert s["n_steps"] == math.ceil(2e-4 / s["dt_requested"]) and s["n_steps"] * s["dt"] == pytest.approx(2e-4)
    assert s["dt"] <= s["dt_requested"] <= s["dt_crit"] and s["snapshot_times"] == [pytest.approx(2e-4)]


def test_shipped_scenes_cover_their_pulses():
    for f in sorted(SCENES.glob("*.toml")):
        sc = load(f)
        for ex in sc.pulses:
            assert sc.time.t_end >= ex.duration, f
    assert load(CH4).time.t_end == 2.0e-3


# ------------------------------------------------------------------ 7. small messages
def test_one_body_wall_names_the_keys(capsys, tmp_path):
    rc, _, err = cli(capsys, "run", CH4, "--set", "wall.nx=1", "--set", "wall.ny=1", "--out", tmp_path / "r")
    line = one_line(err)
    assert rc == 2 and f"{CH4}: wall.nx = 1, wall.ny = 1: 1 brick(s) and no contact" in line
    assert "inf" not in line.split("dt_crit")[0]


def test_unquoted_list_items_get_a_hint(capsys):
    rc, _, err = cli(capsys, "speeds", CH4, "--set", "output.fields=[umag]")
    line = one_line(err)
    assert rc == 2 and 'output.fields = "[umag]" (from --set): not a TOML list' in line
    assert """--set 'output.fields=["umag"]'""" in line


def test_null_drift_is_explained(tmp_path):
    from tibrick.sim import run as simulate

    with pytest.warns(PlausibilityWarning):
        res = simulate.run(small(tmp_path, t_end=2e-4, snaps="[2e-4]"), tmp_path / "r", render=False)
    assert res.summary["energy_max_rel_drift"] is None
    assert "time.t_end" in res.summary["energy_drift_note"] and "pulse" in res.summary["energy_drift_note"]
    res = simulate.run(small(tmp_path, t_end=4e-4, snaps="[4e-4]"), tmp_path / "q", render=False)
    assert res.summary["energy_max_rel_drift"] < 1e-3 and res.summary["energy_drift_note"] is None
    assert "energy_drift_note" in README.read_text()


def test_readme_exit_statuses():
    text = README.read_text().split("## Exit status", 1)[1].split("\n## ", 1)[0]
    codes = re.findall(r"^\| (\d+) \|", text, re.M)
    assert codes == ["0", "1", "2", "3", "4", "5", "130", "143"]


def test_steps_per_second_leave_out_compilation():
    from tibrick.sim import Integrator
    from tibrick.sim.system import from_scene

    setup = from_scene(load(CH4, ["wall.nx=21", "wall.ny=21"]))
    dtc = setup.system.dt_crit()
    a = Integrator(setup.system, 0.9 * dtc)
    a.set_state()
    assert a.warm_up() > 0 and a.wall_s == 0 and a.body_steps == 0 and a.step_count == 0
    a.advance(37)
    b = Integrator(setup.system, 0.9 * dtc)
    b.set_state()
    b.advance(37)
    np.testing.assert_array_equal(a.displacements(), b.displacements())   # the warm-up left no trace
    assert a.body_steps_per_s == pytest.approx(37 * a.N / a.wall_s)


# ------------------------------------------------------------------ 8. the README stays in the repository
def test_readme_points_inside_the_repository():
    text = README.read_text()
    assert "shared/interface.md" not in text
    assert "](docs/interface.md)" in text and (ROOT / "docs" / "interface.md").is_file()
    contract = (ROOT / "docs" / "interface.md").read_text()
    for name in ("manifest.json", "dt_requested", "excitation_points", "probe_points", '"periodic"', "130"):
        assert name in contract, name
    table = text.split("## Scene files", 1)[1].split("### Keys", 1)[0]
    listed = set()
    for cell in re.findall(r"^\| `scenes/([^`]+)` \|", table, re.M):
        m = re.fullmatch(r"(.*)\{(.*)\}(.*)", cell)
        listed |= {m.group(1) + x + m.group(3) for x in m.group(2).split(",")} if m else {cell}
    assert {p.name for p in SCENES.iterdir() if p.suffix in (".toml", ".csv")} <= listed


# ------------------------------------------------------------------ 9. pictures
def test_fronts_and_legend_agree_and_the_scale_is_absolute():
    from tibrick.plot import maps

    x = np.array([[0.0, 0.0], [0.06, 0.0], [0.0, 0.03], [0.06, 0.03]])
    curve = np.column_stack([np.linspace(0, 0.06, 5), np.full(5, 0.015)])
    for signed, colour in ((False, "white"), (True, "black")):
        _, lo, hi, signed, vmax = maps._scale([0.0, 2e-4, -1e-4 if signed else 1e-4, 5e-5], True, signed, None)
        ff = maps._field_figure(x, "box", (0.03, 0.015), None, None, None, None, 400, None, 100, None, signed,
                                lo, hi, "umag", True, None, None, vmax)
        ff.set_overlays([(curve, "p-wavefront", "-"), (curve, "s-wavefront", "--")])
        assert ff.front_color == colour
        for line, handle in zip(ff.lines, ff.legend.get_lines()):
            assert line.get_color() == handle.get_color() == colour
            assert line.get_linestyle() == handle.get_linestyle()
            assert [type(e) for e in line.get_path_effects()] == [type(e) for e in handle.get_path_effects()]
        assert "max|umag| = 0.0002 m" in ff.cb.ax.get_ylabel()


def test_snapshot_names_share_one_format(small_run):
    out, _, _ = small_run
    summary = rundir.read_summary(out)
    snaps = sorted(p.name for p in (out / "snapshots").iterdir())
    pngs = sorted(p.name for p in out.glob("umag_t*.png"))
    times = summary["snapshot_times"]
    assert len(times) == 3 and summary["dt"] > 1e-6                          # so six decimals
    assert snaps == [f"t_{t:.6f}.npz" for t in times] and snaps[-1] == "t_0.000400.npz"
    assert pngs == [f"umag_t{t:.6f}.png" for t in times]
    assert all(re.fullmatch(r"t_0\.\d{6}\.npz", n) for n in snaps)
    assert [d["file"] for d in summary["images"]] == pngs
    assert all(d["max_abs"] > 0 and d["unit"] == "m" for d in summary["images"])
    assert rundir.snapshot_name(9.63879e-05) == "t_0.000096388.npz"
    assert "e" not in rundir.time_label(1.234e-7)


def test_verify_on_a_run_of_an_older_tibrick_keeps_its_files_in_view(tmp_path):
    d = tmp_path / "old"
    (d / "snapshots").mkdir(parents=True)
    for n in ("summary.json", "scene.toml", "umag_t0.001.png", "snapshots/t_0.001.npz", "mine.txt"):
        (d / n).write_text("x")
    rundir.record(d, [d / "profiles.png"])          # what verify does with its figures
    assert set(rundir.read_manifest(d)) == {"summary.json", "scene.toml", "umag_t0.001.png",
                                            "snapshots/t_0.001.npz", "profiles.png"}
    rundir.prepare(d, overwrite=True)
    assert [p.name for p in d.rglob("*")] == ["mine.txt"]


def test_stale_taichi_cache_lock_is_cleared(tmp_path):
    """A cache lock left by a killed process (old mtime) goes; a fresh one (a live
    process's) stays."""
    import os
    import time

    from tibrick import runtime

    stale, fresh = tmp_path / "ticache.lock", tmp_path / "llvm" / "ticache.lock"
    fresh.parent.mkdir()
    stale.write_text("")
    fresh.write_text("")
    old = time.time() - 10 * runtime.STALE_LOCK_S
    os.utime(stale, (old, old))
    gone = runtime.clear_stale_cache_locks(str(tmp_path))
    assert gone == [str(stale)]
    assert not stale.exists() and fresh.exists()
    # a folder without subfolders (its link count tells, where the file system keeps it),
    # and one whose stale lock is one below
    flat, deep = tmp_path / "flat", tmp_path / "deep" / "sub" / "metadata.lock"
    flat.mkdir()
    (flat / "T0.tic").write_text("")
    deep.parent.mkdir(parents=True)
    for lock in (flat / "ticache.lock", deep):
        lock.write_text("")
        os.utime(lock, (old, old))
    assert runtime.clear_stale_cache_locks(str(flat)) == [str(flat / "ticache.lock")]
    assert runtime.clear_stale_cache_locks(str(tmp_path / "deep")) == [str(deep)]
