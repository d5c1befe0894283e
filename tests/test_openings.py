"""Openings (issue 10): [[wall.opening]] removes the bricks whose centres lie inside.

* the body count equals the analytic count (running bond and stack bond, openings on
  the joints: a brick whose centre lies on the opening's edge stays);
* several openings, overlapping ones merge; the refusals (exit 2, one line): an
  opening that leaves the wall, spans it, removes no brick, removes everything, or
  cuts a piece off;
* the images draw the opening empty (no pixel of the raster names a body there);
* PDS-FEM's triangles stay out of the opening;
* scenes/wall_with_window.toml: the s-wave behind the window is much weaker than
  beside it, as far from the source.
"""
import numpy as np
import pytest

from tibrick.cli import main
from tibrick.errors import InputError
from tibrick.geometry.openings import cut
from tibrick.scene import SceneError, load, loads
from tibrick.sim.system import build_model

BASE = """
[wall]
pattern = "{pattern}"
nx = {nx}
ny = {ny}
{openings}
[[excitation]]
kind = "pulse"
at = [0.0, 0.21]
dof = "u2"
amplitude = 0.001
omega = 4.0e4
[time]
t_end = 1.0e-5
[output]
dir = "runs/x"
snapshots = []
"""


def scene(openings="", pattern="running_bond", nx=10, ny=8, extra=""):
    text = BASE.format(pattern=pattern, nx=nx, ny=ny, openings=openings) + extra
    return loads(text, source="w.toml")


def opening(at, size):
    return f"[[wall.opening]]\nat = [{at[0]}, {at[1]}]\nsize = [{size[0]}, {size[1]}]\n"


def test_count_running_bond_analytic():
    # 10 x 8 courses of 60 x 30 mm blocks, straight edges: 4 even courses of 10, 4 odd of 9 + 2 halves
    full = build_model(scene())
    assert full.n_bodies == 4 * 10 + 4 * 11
    # 4 blocks x 4 courses on the even courses' joints: the even courses lose 4 blocks, the odd
    # ones (offset by half a block) 3: their blocks at x = +-0.12 are cut in half, centres on the edge
    m = build_model(scene(opening((0.0, 0.0), (0.24, 0.12))))
    assert m.n_bodies == full.n_bodies - (2 * 4 + 2 * 3)
    assert m.meta["removed"] == 14
    inside = (np.abs(m.x[:, 0]) < 0.12 - 1e-9) & (np.abs(m.x[:, 1]) < 0.06 - 1e-9)
    assert not inside.any()
    # contacts: only between kept bodies, the same geometry; the edges keep their survivors
    assert m.contact_a.max() < m.n_bodies and m.contact_b.max() < m.n_bodies
    assert len(m.edge_bodies("bottom")) == 10 and len(m.edge_bodies("left")) == 8
    # the origin is the whole wall's: a kept body sits where it sat
    assert np.allclose(m.x[0], full.x[0]) and np.allclose(m.x[-1], full.x[-1])


def test_count_stack_bond_two_openings_and_overlap():
    full = build_model(scene(pattern="stack_bond"))
    assert full.n_bodies == 80
    two = opening((-0.18, 0.0), (0.12, 0.06)) + opening((0.15, 0.03), (0.18, 0.06))
    m = build_model(scene(two, pattern="stack_bond"))
    assert m.n_bodies == 80 - 2 * 2 - 3 * 2
    # overlapping openings: a block inside either goes, once
    ov = opening((0.0, 0.0), (0.24, 0.06)) + opening((0.06, 0.0), (0.24, 0.06))
    m = build_model(scene(ov, pattern="stack_bond"))
    assert m.n_bodies == 80 - 5 * 2


def test_door_on_a_fixed_edge():
    door = opening((0.0, -0.06), (0.12, 0.12))          # touches the bottom
    m = build_model(scene(door, pattern="stack_bond", extra='[boundary]\nbottom = "fixed"\n'))
    assert m.n_bodies == 80 - 2 * 4
    assert m.fixed.sum() == 8 and len(m.edge_bodies("bottom")) == 8


@pytest.mark.parametrize("openings, key, words", [
    (opening((0.25, 0.0), (0.2, 0.06)), "wall.opening[0].at", "leaves the wall"),
    (opening((0.0, 0.0), (0.6, 0.06)), "wall.opening[0].size", "spans the whole wall"),
    (opening((0.0, 0.0), (0.05, 0.02)), "wall.opening[0].size", "removes no"),   # round a joint's corner
    ("[[wall.opening]]\nat = [0.0, 0.0]\nsize = [0.1, -0.1]\n", "wall.opening[0].size", "positive"),
    ("[[wall.opening]]\nat = [0.0, 0.0]\nsize = [0.1, 0.1]\nshape = \"round\"\n", "wall.opening[0].shape",
     "unknown key"),
])
def test_refusals(openings, key, words):
    with pytest.raises(InputError) as e:
        build_model(scene(openings, pattern="stack_bond"))
    msg = str(e.value)
    assert "\n" not in msg and key in msg and words in msg and msg.startswith("w.toml: ")


def test_refuse_island_and_everything():
    # four openings round the block at (0.03, 0.015) of a stack bond: it is left alone
    ring = (opening((0.03, 0.045), (0.18, 0.03)) + opening((0.03, -0.015), (0.18, 0.03))
            + opening((-0.03, 0.015), (0.06, 0.06)) + opening((0.09, 0.015), (0.06, 0.06)))
    with pytest.raises(InputError) as e:
        build_model(scene(ring, pattern="stack_bond"))
    assert "off the rest of the wall" in str(e.value) and "1 block(s)" in str(e.value)
    m = build_model(scene(pattern="stack_bond"))
    with pytest.raises(InputError, match="remove every block"):
        cut(m, [dict(at=(0.0, 0.0), size=(0.3, 0.3)), dict(at=(0.0, 0.0), size=(0.61, 0.25))], "w.toml")


def test_refused_for_spheres_and_cli_exit_2(tmp_path, capsys):
    with pytest.raises(SceneError, match="wall.opening"):
        loads('[wall]\npattern = "hex_spheres"\nradius = 2.0\n[[wall.opening]]\nat = [0, 0]\nsize = [1, 1]\n'
              '[time]\nt_end = 1e-3\n', source="s.toml")
    p = tmp_path / "bad.toml"
    p.write_text(BASE.format(pattern="running_bond", nx=10, ny=8, openings=opening((0.29, 0.0), (0.1, 0.06))))
    assert main(["run", str(p), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len([ln for ln in err if "ticache" not in ln]) == 1 and "wall.opening[0].at" in err[-1]


def test_raster_and_triangles_leave_the_window_empty():
    from tibrick.operators import pds
    from tibrick.plot.maps import raster_index
    from tibrick.theory.continuum import LatticeModel

    s = load("scenes/wall_with_window.toml")
    m = build_model(s)
    (ax, ay), (w, h) = s.wall.opening[0].at, s.wall.opening[0].size
    ras = raster_index(m.x, "box", (400, 300), half=m.half)
    xmin, xmax, ymin, ymax = ras.extent
    px = xmin + (np.arange(400) + 0.5) * (xmax - xmin) / 400
    py = ymin + (np.arange(300) + 0.5) * (ymax - ymin) / 300
    gx, gy = np.meshgrid(px, py)
    # well inside the window (a removed brick's outline is the window's edge give or take half a brick)
    deep = (np.abs(gx - ax) < 0.5 * w - 0.035) & (np.abs(gy - ay) < 0.5 * h - 0.02)
    assert deep.sum() > 1000 and (ras.index[deep] < 0).all()
    assert (ras.index[~((np.abs(gx - ax) < 0.5 * w + 0.035) & (np.abs(gy - ay) < 0.5 * h + 0.02))] >= 0).all()
    # PDS: every triangle joins three kept, mutually touching blocks; none lies in the window
    disc = pds.build(m, LatticeModel.from_scene(s).tensors, 2 * s.brick.a3)
    cen = m.x[disc.corners].mean(1)
    assert not ((np.abs(cen[:, 0] - ax) < 0.5 * w - 0.03) & (np.abs(cen[:, 1] - ay) < 0.5 * h - 0.015)).any()
    assert disc.n > 1.5 * m.n_bodies


def test_window_shadow():
    from tibrick.sim.run import run as simulate

    s = load("scenes/wall_with_window.toml")
    r = simulate(s.replace(output={"snapshots": [], "fields": None}), write=False, render=False)
    peak = {k: float(np.hypot(v[:, 0], v[:, 1]).max()) for k, v in r.probes.items()}
    # behind the window a third of what passes beside it, as far from the source (docs/boundaries.md:
    # 0.33; without the window the two probes see 0.94 of each other)
    assert peak["behind"] < 0.45 * peak["beside"]
    assert peak["beside"] > 0.05 * 0.002           # the wave did arrive
