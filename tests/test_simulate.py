"""The run loop: contract files, wave speeds against `tibrick speeds`, failures."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from tibrick.sim import run as simulate
from tibrick.analysis.fronts import crest_position
from tibrick.theory.continuum import LatticeModel
from tibrick.scene import from_dict


def wall_scene(dof="u2", nx=121, ny=161, t_end=7.0e-4, omega=4.0e4, **extra):
    d = {
        "scene": {"name": f"test-wall-{dof}"},
        "wall": {"pattern": "running_bond", "nx": nx, "ny": ny},
        "excitation": [{"kind": "pulse", "at": "center", "dof": dof, "amplitude": 0.002, "omega": omega}],
        "analysis": {"strips": ["horizontal", "vertical"], "strip_width": 1, "every": 2},
        "time": {"t_end": t_end, "dt": 2.0e-6},
        "output": {"snapshots": [t_end], "fields": ["umag"], "probe": [{"name": "A", "at": [0.0, 1.0]}]},
    }
    d.update(extra)
    return from_dict(d)


def crest_speed(res, strip, comp, speed, omega, t1, t2):
    """Speed of the largest |comp| crest along a strip between two sample times."""
    s = res.strips[strip]
    t = res.strip_t
    t_peak = 4 * math.pi / (3 * omega)
    pos = []
    for tt in (t1, t2):
        k = int(np.argmin(np.abs(t - tt)))
        x = s["x"]
        one = x > 0
        near = speed * (t[k] - t_peak)
        pos.append((t[k], crest_position(x[one], s["u"][k, one, comp], near, 0.25 * near)))
    (ta, da), (tb, db) = pos
    return (db - da) / (tb - ta)


@pytest.fixture(scope="module")
def run_u2(tmp_path_factory):
    out = tmp_path_factory.mktemp("u2")
    return simulate.run(wall_scene("u2"), out, render=False)


@pytest.fixture(scope="module")
def run_u1(tmp_path_factory):
    out = tmp_path_factory.mktemp("u1")
    return simulate.run(wall_scene("u1"), out, render=False)


def test_run_directory_follows_the_contract(run_u2):
    out = run_u2.out_dir
    summary = json.loads((out / "summary.json").read_text())
    for key in ("scene", "method", "precision", "arch", "n_bodies", "n_contacts", "n_steps", "dt", "dt_crit",
                "wall_s", "body_steps_per_s", "energy_initial", "energy_final", "energy_max_rel_drift",
                "dissipated"):
        assert key in summary, key
    assert summary["dt"] < summary["dt_crit"]
    assert summary["n_bodies"] == run_u2.model.n_bodies
    assert (out / "energy.csv").read_text().splitlines()[0] == "t,kinetic_u,kinetic_theta,potential,dissipated,total"
    assert (out / "probes.csv").read_text().splitlines()[0] == "t,A.u1,A.u2,A.theta3,A.a1,A.a2,A.alpha3"
    assert (out / "scene.toml").exists() and (out / "strips.npz").exists()
    snaps = list((out / "snapshots").glob("t_*.npz"))
    assert len(snaps) == 1
    z = np.load(snaps[0])
    assert z["x"].shape == (run_u2.model.n_bodies, 2) and z["u"].shape == z["v"].shape == (run_u2.model.n_bodies, 3)
    # undamped, after the pulse: the energy is conserved to the Verlet shadow-energy level
    assert summary["energy_max_rel_drift"] < 1e-3
    assert summary["dissipated"] == {"rotational": 0.0, "dashpot": 0.0, "chat": 0.0, "absorbing": 0.0}


def test_vertical_pulse_is_mirror_symmetric(run_u2):
    snap = next(iter(run_u2.snapshots.values()))
    x, u = snap["x"], snap["u"]
    # pair each body with its mirror image x -> -x
    key = {(round(a, 9), round(b, 9)): i for i, (a, b) in enumerate(x)}
    pairs = [(i, key[(round(-a, 9) + 0.0, round(b, 9))]) for i, (a, b) in enumerate(x)
             if (round(-a, 9) + 0.0, round(b, 9)) in key]
    assert len(pairs) == len(x)
    i, j = np.array(pairs).T
    scale = np.abs(u).max(0)
    np.testing.assert_allclose(u[i, 0], -u[j, 0], atol=1e-12 * scale[0])
    np.testing.assert_allclose(u[i, 1], u[j, 1], atol=1e-12 * scale[1])
    np.testing.assert_allclose(u[i, 2], -u[j, 2], atol=1e-12 * scale[2])


def test_p_wave_speeds_on_the_axes(run_u1, run_u2):
    sp = run_u2.lattice.speeds([0, 90])
    t1, t2 = 4.5e-4, 7.0e-4
    p90 = crest_speed(run_u2, "vertical", 1, sp["p"][1], 4.0e4, t1, t2)
    p0 = crest_speed(run_u1, "horizontal", 0, sp["p"][0], 4.0e4, t1, t2)
    assert p90 == pytest.approx(sp["p"][1], rel=0.02)
    assert p0 == pytest.approx(sp["p"][0], rel=0.02)


def test_s_wave_speeds_on_the_axes(tmp_path):
    """The s-branch along a course is dispersive (its phase speed is already 3 % above
    the long-wave value at xi a1 = 0.5, reference data), so the crest is measured on
    longer waves (omega = 2e4 rad/s, xi a1 ~ 0.2) on a larger wall."""
    omega, t_end = 2.0e4, 2.0e-3
    r2 = simulate.run(wall_scene("u2", nx=161, ny=321, t_end=t_end, omega=omega), tmp_path / "u2", render=False)
    r1 = simulate.run(wall_scene("u1", nx=161, ny=321, t_end=t_end, omega=omega), tmp_path / "u1", render=False)
    sp = r2.lattice.speeds([0, 90])
    s0 = crest_speed(r2, "horizontal", 1, sp["s"][0], omega, 1.1e-3, t_end)
    s90 = crest_speed(r1, "vertical", 0, sp["s"][1], omega, 1.1e-3, t_end)
    assert s0 == pytest.approx(sp["s"][0], rel=0.02)
    assert s90 == pytest.approx(sp["s"][1], rel=0.02)


def _arrival(t, sig, t_expect, half_window):
    """Time of the largest positive sample near t_expect, refined by a parabola."""
    sel = np.flatnonzero(np.abs(t - t_expect) <= half_window)
    k = sel[np.argmax(sig[sel])]
    y0, y1, y2 = sig[k - 1], sig[k], sig[k + 1]
    den = y0 - 2 * y1 + y2
    return t[k] + (0.5 * (y0 - y2) / den if den else 0.0) * (t[1] - t[0])


def test_spheres_are_isotropic(tmp_path):
    """p-wave arrival times at probes 3 m and 7 m from the source along 0, 30 and 90 deg."""
    omega = 430.0
    lm = LatticeModel.spheres()
    c_p = lm.speeds([0])["p"][0]
    t_peak = 4 * math.pi / (3 * omega)
    speeds = {}
    for dof, angles in (("u1", (0.0, 30.0)), ("u2", (90.0,))):
        probes = [{"name": f"a{int(a)}r{r}", "at": [r * math.cos(math.radians(a)), r * math.sin(math.radians(a))]}
                  for a in angles for r in (3, 7)]
        sc = from_dict({"scene": {"name": f"sph-{dof}"},
                        "wall": {"pattern": "hex_spheres", "shape": "circle", "radius": 10.0},
                        "excitation": [{"kind": "pulse", "at": "center", "dof": dof, "amplitude": 0.002,
                                        "omega": omega}],
                        "time": {"t_end": 0.13, "dt": "auto", "dt_safety": 0.5},
                        "output": {"snapshots": [0.13], "fields": ["umag"], "every": 1, "probe": probes}})
        res = simulate.run(sc, tmp_path / dof, render=False)
        src = res.model.x[res.summary["source_body"]]
        for a in angles:
            arr = []
            for r in (3, 7):
                name = f"a{int(a)}r{r}"
                body = res.model.nearest_body(next(p["at"] for p in probes if p["name"] == name))
                rel = res.model.x[body] - src
                dist = float(np.hypot(*rel))
                radial = res.probes[name][:, :2] @ (rel / dist)
                arr.append((dist, _arrival(res.probe_t, radial, dist / c_p + t_peak, 0.25 * dist / c_p)))
            (d1, t1), (d2, t2) = arr
            speeds[a] = (d2 - d1) / (t2 - t1)
    for a, v in speeds.items():
        assert v == pytest.approx(c_p, rel=0.02), (a, v)
    vals = np.array(list(speeds.values()))
    assert vals.max() / vals.min() - 1 < 0.02, speeds


def test_dt_above_dt_crit_exits_3(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(
        '[scene]\nname = "unstable"\n[wall]\npattern = "running_bond"\nnx = 8\nny = 8\n'
        '[[excitation]]\nkind = "pulse"\ndof = "u2"\namplitude = 0.002\nomega = 4e4\n'
        f'[time]\nt_end = 4e-4\ndt = 1e-5\n[output]\ndir = "{tmp_path / "out"}"\n')
    r = subprocess.run([sys.executable, "-m", "tibrick", "run", str(scene), "--quiet"], capture_output=True,
                       text=True)
    assert r.returncode == 3
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "dt = 1e-05" in lines[0] and "dt_crit" in lines[0]
    assert "Traceback" not in r.stderr


def test_release_conserves_the_static_energy(tmp_path):
    """A cantilever wall (bottom fixed) released from a static top load: the run starts
    with potential energy 1/2 F.u of the static solution and keeps it (undamped)."""
    sc = from_dict({"scene": {"name": "release"}, "wall": {"pattern": "running_bond", "nx": 12, "ny": 20},
                    "boundary": {"bottom": "fixed"},
                    "excitation": [{"kind": "release", "edge": "top", "force": [9000.0, 0.0]}],
                    "time": {"t_end": 2e-3, "dt": "auto", "dt_safety": 0.5},
                    "output": {"snapshots": [2e-3], "fields": ["umag"], "every": 5,
                               "probe": [{"name": "T", "at": [0.0, 0.3]}]}})
    res = simulate.run(sc, tmp_path, render=False)
    e = res.energy
    from tibrick.sim.excite import edge_load, release_state

    u0 = release_state(res.model, "top", (9000.0, 0.0))
    f = edge_load(res.model, "top", (9000.0, 0.0))
    assert e["potential"][0] == pytest.approx(0.5 * float((f * u0).sum()), rel=1e-9)
    assert e["kinetic_u"][0] == 0.0
    drift = np.abs(e["total"] / e["total"][0] - 1).max()
    assert drift < 5e-3 and res.summary["energy_max_rel_drift"] < 5e-3
    assert res.probes["T"][0, 0] > 0 and res.probes["T"][:, 0].min() < 0   # it swings back
    np.testing.assert_allclose(res.snapshots[next(iter(res.snapshots))]["u"][res.model.fixed], 0.0)


def test_animation_on_request(tmp_path):
    sc = wall_scene("u2", nx=31, ny=41, t_end=2e-4)
    sc = sc.replace(output={"animation": "gif", "frames": 4, "fields": ["umag"], "snapshots": [2e-4],
                            "probe": [{"name": "A", "at": [0.0, 0.3]}]}, analysis=None)
    res = simulate.run(sc, tmp_path, render=True)
    assert (tmp_path / "umag.gif").is_file() and (tmp_path / "umag.gif").stat().st_size > 10_000
    assert any(p.endswith(".png") for p in map(str, res.images))
