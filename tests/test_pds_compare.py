"""PDS-FEM's own strain maps (thesis Figs 5.3, 5.4) and its error map against RBSM (Sec. 5.4,
Fig. 5.8): per-triangle strains, the maps a PDS run writes, ``tibrick compare`` and the
acceptance case."""
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tibrick import rundir
from tibrick.analysis import compare, fields as F
from tibrick.cli import main
from tibrick.geometry import builder
from tibrick.geometry.box import build_box
from tibrick.geometry.lattice import box
from tibrick.operators import pds
from tibrick.plot import maps
from tibrick.scene import load
from tibrick.sim import run as simulate
from tibrick.theory.continuum import LatticeModel

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "scenes" / "thesis_ch4_small.toml"
LAT = LatticeModel.bricks()
BRICK = dict(a=(0.03, 0.015, 0.02), density=1850.0, k=5.12e11, h=2.22e11)
# a tiny wall, two snapshots, the strain fields drawn; dt fixed so that both methods share it
TINY = ["wall.nx=25", "wall.ny=31", "time.t_end=1.0e-4", "time.dt=5.0e-6",
        "output.snapshots=[5.0e-5, 1.0e-4]", 'output.fields=["umag", "hydrostatic", "max_shear"]',
        "analysis.every=5", "output.probe=[]"]      # the small scene's probes lie outside this wall


def _snap(run_dir, t):
    """The snapshot file of a run nearest to t (names carry the run's fixed decimals)."""
    return min(rundir.list_snapshots(run_dir), key=lambda tf: abs(tf[0] - t))[1]


def cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(rc, err, *fragments):
    assert rc == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for frag in fragments:
        assert frag in lines[0], lines[0]


# ---------------------------------------------------------------------------- per-triangle strains
@pytest.mark.parametrize("edges", ["straight", "jagged"])
def test_triangle_strains_of_a_uniform_strain_are_exact(edges):
    """u = G x + a rigid rotation: every triangle (edge triangles of half bricks too) has
    G's hydrostatic and max_shear, and they equal the RBSM maps' per-body values."""
    m = builder.build_wall("running_bond", 11, 9, edges=edges, **BRICK)
    p = pds.build(m, LAT.tensors, LAT.cell.thickness)
    g = np.array([[3.0e-4, -1.2e-4], [0.7e-4, -1.1e-4]])
    rot = 2.0e-4                                              # rigid: u = rot (-y, x), theta = rot
    x = m.x
    u = np.zeros((m.n_bodies, 3))
    u[:, :2] = x @ g.T + rot * np.column_stack([-x[:, 1], x[:, 0]])
    u[:, 2] = rot
    st = F.triangle_strains(p, u)
    hyd = 0.5 * (g[0, 0] + g[1, 1])
    mxs = np.hypot(0.5 * (g[0, 0] - g[1, 1]), 0.5 * (g[0, 1] + g[1, 0]))
    assert st["hydrostatic"].shape == st["max_shear"].shape == (p.n,)
    np.testing.assert_allclose(st["hydrostatic"], hyd, rtol=1e-9, atol=1e-16)
    np.testing.assert_allclose(st["max_shear"], mxs, rtol=1e-9, atol=1e-16)
    np.testing.assert_allclose(F.triangle_gradient(p, u), np.broadcast_to(g + rot * np.array([[0, -1], [1, 0]]),
                                                                          (p.n, 2, 2)), rtol=1e-9, atol=1e-16)
    body = F.strain_fields(x, u, m.neighbours())              # the RBSM maps' definition, same numbers
    np.testing.assert_allclose(body["hydrostatic"], hyd, rtol=1e-9)
    np.testing.assert_allclose(body["max_shear"], mxs, rtol=1e-9)


def test_triangle_strains_of_a_rigid_motion_vanish_and_shapes_are_checked():
    m = builder.build_wall("running_bond", 9, 7, **BRICK)
    p = pds.build(m, LAT.tensors, LAT.cell.thickness)
    rot = 1e-3
    u = np.column_stack([1e-3 - rot * m.x[:, 1], -2e-3 + rot * m.x[:, 0], np.full(m.n_bodies, rot)])
    st = F.triangle_strains(p, u)
    assert np.abs(st["hydrostatic"]).max() < 1e-15 and st["max_shear"].max() < 1e-15
    with pytest.raises(ValueError, match="bodies"):
        F.triangle_strains(p, u[:-1])


def test_triangle_vertices_of_a_periodic_box_keep_their_shape():
    """A wrapped triangle is drawn from its corner 0 along the contacts (rel), not across the box."""
    m = build_box("running_bond", 8, 6, box(0.03, 0.015, 0.02), 1850.0, 5.12e11, 2.22e11, periodic=("x", "y"))
    p = pds.build(m, LAT.tensors, LAT.cell.thickness)
    v = F.triangle_vertices(p, m.x)
    span = v.max(axis=1) - v.min(axis=1)
    assert span[:, 0].max() <= 0.0601 and span[:, 1].max() <= 0.0301
    e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    np.testing.assert_allclose(0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]), 0.03 * 0.03, rtol=1e-9)
    # the same box without wrapping: corners straight from the centres would span it
    naive = m.x[p.corners]
    assert (naive.max(axis=1) - naive.min(axis=1))[:, 0].max() > 0.3


def test_render_triangles_colours_each_triangle():
    """Triangles left of x = 0 at -1, right at +1 (RdBu_r): blue pixels left, red right."""
    m = builder.build_wall("running_bond", 15, 11, **BRICK)
    p = pds.build(m, LAT.tensors, LAT.cell.thickness)
    v = F.triangle_vertices(p, m.x)
    vals = np.where(v.mean(axis=1)[:, 0] > 0, 1.0, -1.0)
    ext = maps.body_extent(m.x, "box", BRICK["a"])
    import tempfile
    import matplotlib.image as mpimg

    with tempfile.TemporaryDirectory() as d:
        info = maps.render_triangles(Path(d) / "t.png", v, vals, extent=ext, label="s", width_px=500)
        img = mpimg.imread(info["path"])[..., :3]
    left, top, w, h = info["axes_px"]
    row = top + h // 2
    import matplotlib

    cmap = matplotlib.colormaps["RdBu_r"]
    np.testing.assert_allclose(img[row, left + w // 4], cmap(0.0)[:3], atol=0.02)     # -1: the bottom
    np.testing.assert_allclose(img[row, left + 3 * w // 4], cmap(1.0)[:3], atol=0.02)  # +1: the top
    assert info["signed"] and info["extent"] == ext


# ---------------------------------------------------------------------------- runs
@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    """The tiny wall run with each method (same dt, same snapshots, strain maps drawn)."""
    base = tmp_path_factory.mktemp("tiny")
    out = {}
    for m in ("rbsm", "pds"):
        out[m] = base / m
        simulate.run(load(SMALL, TINY + [f'scene.method="{m}"']), out[m])
    return out


def test_pds_run_writes_per_triangle_strain_maps(tiny_runs, tmp_path):
    names = {m: sorted(p.name for p in d.glob("*.png")) for m, d in tiny_runs.items()}
    assert names["pds"] == names["rbsm"]                      # the same file names as an RBSM run
    for fn in ("hydrostatic", "max_shear"):
        files = sorted(tiny_runs["pds"].glob(f"{fn}_t*.png"))
        assert len(files) == 2 and all(f.stat().st_size > 10_000 for f in files)
    # drawn per triangle: the PDS run's map is not the per-body map of the same snapshot
    sc = rundir.read_scene(tiny_runs["pds"])
    lm = LatticeModel.from_scene(sc)
    src = tuple(rundir.read_summary(tiny_runs["pds"])["source_xy"])
    per_body = maps.render_snapshot(tiny_runs["pds"], ["hydrostatic", "umag"], lm, source_xy=src, t=1e-4,
                                    out_dir=tmp_path)
    own = tiny_runs["pds"] / Path(per_body[0]).name
    assert own.exists() and own.read_bytes() != Path(per_body[0]).read_bytes()
    # umag stays per body: the same picture either way
    assert (tiny_runs["pds"] / Path(per_body[1]).name).read_bytes() == Path(per_body[1]).read_bytes()
    # an RBSM run's strain maps are the per-body ones, as before
    lm_r = LatticeModel.from_scene(rundir.read_scene(tiny_runs["rbsm"]))
    again = maps.render_snapshot(tiny_runs["rbsm"], ["max_shear"], lm_r, source_xy=src, t=1e-4,
                                 out_dir=tmp_path / "r")
    assert (tiny_runs["rbsm"] / Path(again[0]).name).read_bytes() == Path(again[0]).read_bytes()


def test_compare_cli_json_and_files(tiny_runs, capsys, tmp_path):
    rc, out, err = cli(capsys, "compare", tiny_runs["pds"], tiny_runs["rbsm"], "--json", "--out", tmp_path)
    assert rc == 0, err
    d = json.loads(out)
    assert d["t"] == pytest.approx(1e-4) and d["same_dt"] and d["amplitude"] == 0.002
    a = rundir.read_snapshot(_snap(tiny_runs["pds"], 1e-4))
    b = rundir.read_snapshot(_snap(tiny_runs["rbsm"], 1e-4))
    e = 100 * np.hypot(*(a["u"][:, :2] - b["u"][:, :2]).T) / 0.002
    assert d["max_percent"] == pytest.approx(e.max(), rel=1e-12)
    assert d["max_body"] == int(np.argmax(e)) and d["max_xy"] == pytest.approx(list(b["x"][d["max_body"]]))
    assert d["mean_percent"] == pytest.approx(e.mean(), rel=1e-12)
    assert d["p99_percent"] == pytest.approx(np.percentile(e, 99), rel=1e-12)
    assert 0 < d["max_percent"] < d["u_rbsm_max_percent"]
    assert Path(d["figure"]).name == "error_t0.0001.png" and Path(d["figure"]).stat().st_size > 10_000
    assert rundir.read_comparison(d["file"]) == d
    # either order, an earlier time, the text form
    rc, out, err = cli(capsys, "compare", tiny_runs["rbsm"], tiny_runs["pds"], "--time", "5e-5",
                       "--out", tmp_path / "t")
    assert rc == 0, err
    assert "max" in out and "99th percentile" in out and "figure:" in out
    assert (tmp_path / "t" / "compare_t5e-05.json").exists()


def _copy(run, dst):
    shutil.copytree(run, dst)
    return dst


def test_compare_cli_refusals(tiny_runs, capsys, tmp_path):
    p, r = tiny_runs["pds"], tiny_runs["rbsm"]
    rc, _, err = cli(capsys, "compare", p, p, "--out", tmp_path)
    one_line(rc, err, "both", '"pds"')
    rc, _, err = cli(capsys, "compare", p, tmp_path / "nope")
    one_line(rc, err, "RUN_RBSM", "no such run directory")
    rc, _, err = cli(capsys, "compare", p, r, "--time", "3e-5", "--out", tmp_path)
    one_line(rc, err, "--time", "5e-05", "0.0001")
    rc, _, err = cli(capsys, "compare", p, r, "--time", "soon")
    one_line(rc, err, "--time")
    rc, _, err = cli(capsys, "compare", p, r, "--amplitude", "-1", "--out", tmp_path)
    one_line(rc, err, "--amplitude", "> 0")
    # other snapshot times
    other = _copy(r, tmp_path / "times")
    shutil.rmtree(other / "snapshots")
    snap = rundir.read_snapshot(_snap(r, 1e-4))
    rundir.write_snapshot(other, 1.05e-4, snap["x"], snap["u"], snap["v"])
    rc, _, err = cli(capsys, "compare", p, other)
    one_line(rc, err, "share no snapshot time", "time.dt")
    # other bodies
    other = _copy(r, tmp_path / "bodies")
    for f in (other / "snapshots").glob("*.npz"):
        s = rundir.read_snapshot(f)
        f.unlink()
        rundir.write_snapshot(other, s["t"], s["x"][:-3], s["u"][:-3], s["v"][:-3])
    rc, _, err = cli(capsys, "compare", p, other)
    one_line(rc, err, "different bodies")
    # another pulse
    other = _copy(r, tmp_path / "pulse")
    rundir.write_scene(other, rundir.read_scene(r).replace(excitation=[
        {"kind": "pulse", "dof": "u1", "amplitude": 0.002, "omega": 4.0e4}]))
    rc, _, err = cli(capsys, "compare", p, other)
    one_line(rc, err, "different pulses")


# ---------------------------------------------------------------------------- acceptance
# Thesis Sec. 5.4: max |u_PDS - u_RBSM| / A <= 5 % on the full wall at t = 2 ms (about 4 %
# in the thesis).  The scaled case is the same wall, bricks, mortar and pulse (2 mm, 1.57e4
# rad/s, dt = 1 us) cut to 10.0 m x 6.4 m and run to t = 1 ms: the p-front is then at
# 4.5 m (x) and 2.9 m (y), inside the wall, so nothing has reached an edge and the field
# is the full wall's at 1 ms.  The error is the phase error of the s-wave, which grows
# ~ t (distance travelled) on an amplitude that falls ~ t^-1/2 (2-D spreading): ~ t^1/2,
# so 5 % at 2 ms is 5 % / sqrt(2) = 3.5 % at 1 ms (the full wall: 3.30 % at 1 ms, 4.54 %
# at 2 ms, a ratio of 1.38 ~ sqrt(2)).
SCALED = ["wall.width=10.0", "wall.height=6.4", "time.t_end=1.0e-3", "output.snapshots=[1.0e-3]",
          "analysis.every=100", "output.every=100"]
SCALED_LIMIT = 5.0 / np.sqrt(2.0)


def _pair(tmp_path, scene, sets=()):
    for m in ("rbsm", "pds"):
        simulate.run(load(ROOT / "scenes" / scene, list(sets) + [f'scene.method="{m}"']), tmp_path / m,
                     render=False)
    c = compare.compare_runs(tmp_path / "pds", tmp_path / "rbsm")
    return c, compare.write_outputs(c, tmp_path, figure=False)


def test_pds_against_rbsm_scaled_vertical_input(tmp_path):
    c, d = _pair(tmp_path, "thesis_ch4_vertical.toml", SCALED)
    assert d["t"] == pytest.approx(1e-3) and d["same_dt"] and d["dt"]["pds"] == 1e-6
    assert d["u_rbsm_max_percent"] > 10.0                    # the wave is there: 19 % of A at 1 ms
    assert d["max_percent"] <= SCALED_LIMIT, d
    # where the thesis finds it: in the s-wave travelling across the input (along x), near y = 0
    assert abs(d["max_xy"][1]) < 0.3 and 1.0 < abs(d["max_xy"][0]) < 2.0, d


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["thesis_ch4_vertical.toml", "thesis_ch4_horizontal.toml"])
def test_pds_against_rbsm_full_size(tmp_path, scene):
    """The full 20.3 m x 13.0 m wall at t = 2 ms: the error map's maximum is at most 5 % of A."""
    c, d = _pair(tmp_path, scene)
    assert d["t"] == pytest.approx(2e-3) and d["same_dt"]
    assert d["u_rbsm_max_percent"] > 10.0
    assert d["max_percent"] <= 5.0, d


def test_pds_vs_rbsm_tool_one_go(tmp_path):
    """tools/pds_vs_rbsm.py: both runs with one dt ("auto": the smaller dt_crit), then compare."""
    sets = ["--set", "wall.nx=21", "--set", "wall.ny=25", "--set", "time.t_end=6e-5",
            "--set", "output.snapshots=[6e-5]", "--set", 'output.fields=["umag"]',
            "--set", "output.probe=[]"]
    cmd = [sys.executable, str(ROOT / "tools" / "pds_vs_rbsm.py"), str(SMALL), "--out", str(tmp_path),
           "--json", "--quiet", *sets]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout.strip().splitlines()[-1])
    assert d["same_dt"] and Path(d["figure"]).exists() and (tmp_path / "pds" / "summary.json").exists()
    s = {m: rundir.read_summary(tmp_path / m) for m in ("rbsm", "pds")}
    assert s["pds"]["method"] == "pds" and s["rbsm"]["method"] == "rbsm"
    # the step asked for: 0.9 x the smaller dt_crit; the step used ends the run exactly at t_end
    assert s["pds"]["dt_requested"] == pytest.approx(0.9 * min(s["pds"]["dt_crit"], s["rbsm"]["dt_crit"]), rel=1e-9)
    assert d["dt"]["pds"] == d["dt"]["rbsm"] == s["pds"]["dt"] == pytest.approx(
        6e-5 / math.ceil(6e-5 / s["pds"]["dt_requested"]), rel=1e-12)
    # again into the same folder: refused without --overwrite, one line
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert res.returncode == 2 and "--overwrite" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    bad = subprocess.run([sys.executable, str(ROOT / "tools" / "pds_vs_rbsm.py"), str(SMALL), "--out",
                          str(tmp_path / "sb"), "--set", 'wall.pattern="stack_bond"'],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and "stack" in bad.stderr
