"""ParaView output (issue 13, item 2): ``output.vtk = true`` writes every snapshot as a
.vtu through meshio and a .pvd collection; read back with meshio, the files hold the
snapshot's arrays exactly."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest

from tibrick import rundir
from tibrick.analysis import fields as F
from tibrick.scene import from_dict
from tibrick.sim import run as simulate

PULSE = {"kind": "pulse", "at": "center", "dof": "u1", "amplitude": 1e-4, "omega": 1e5}
WALL = {"wall": {"pattern": "running_bond", "nx": 7, "ny": 6},
        "excitation": [PULSE],
        "time": {"t_end": 2e-4},
        "output": {"snapshots": [1e-4, 2e-4], "fields": ["umag"], "vtk": True}}


def _run(d, out, method="rbsm"):
    d = {**d, "scene": {"method": method}}
    return simulate.run(from_dict(d), out, render=False)


@pytest.fixture(scope="module")
def wall_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("vtk") / "wall"
    return out, _run(WALL, out)


def test_bricks_read_back_exactly(wall_run):
    out, res = wall_run
    snaps = rundir.list_snapshots(out)
    assert len(snaps) == 2
    nbr = res.model.neighbours()
    for t, npz in snaps:
        s = rundir.read_snapshot(npz)
        m = meshio.read(out / "vtk" / npz.name.replace(".npz", ".vtu"))
        [block] = m.cells
        n = len(s["x"])
        assert block.type == "polygon" and block.data.shape == (n, 4)     # one polygon cell per brick
        cd = {k: v[0] for k, v in m.cell_data.items()}
        u, v = s["u"], s["v"]
        for name, want in (("u1", u[:, 0]), ("u2", u[:, 1]), ("theta3", u[:, 2]), ("v1", v[:, 0]),
                           ("v2", v[:, 1]), ("omega3", v[:, 2]), ("umag", np.hypot(u[:, 0], u[:, 1])),
                           ("vmag", np.hypot(v[:, 0], v[:, 1]))):
            np.testing.assert_array_equal(cd[name], want, err_msg=name)
        np.testing.assert_array_equal(cd["displacement"][:, :2], u[:, :2])
        np.testing.assert_array_equal(cd["body"], np.arange(n))
        st = F.strain_fields(s["x"], u, nbr)                    # the fields the PNGs show
        for name in ("hydrostatic", "max_shear"):
            np.testing.assert_array_equal(cd[name], st[name], err_msg=name)
        assert np.isfinite(cd["max_shear"]).sum() > 0.9 * n and np.abs(cd["u1"]).max() > 0
        # each cell: the brick's own corners, its half sizes (half bricks at the course ends)
        corners = m.points[block.data][:, :, :2]                  # (n, 4, 2)
        np.testing.assert_allclose(corners.mean(1), s["x"], rtol=0, atol=1e-12)
        half = s["half"][:, :2]
        np.testing.assert_allclose(corners[:, 2] - corners[:, 0], 2 * half, rtol=0, atol=1e-12)
        assert len(np.unique(np.round(half[:, 0], 9))) == 2      # full and half bricks
        # corner displacements: the rigid motion of each brick (Warp By Vector)
        cdisp = m.point_data["corner_displacement"][block.data]
        r = corners - s["x"][:, None, :]
        np.testing.assert_allclose(cdisp[:, :, 0], u[:, None, 0] - u[:, None, 2] * r[:, :, 1], rtol=0, atol=1e-18)
        np.testing.assert_allclose(cdisp[:, :, 1], u[:, None, 1] + u[:, None, 2] * r[:, :, 0], rtol=0, atol=1e-18)


def test_pvd_collects_the_series_and_the_manifest_lists_it(wall_run):
    out, _ = wall_run
    root = ET.parse(out / "snapshots.pvd").getroot()
    assert root.get("type") == "Collection"
    ds = root.findall("./Collection/DataSet")
    times = [t for t, _ in rundir.list_snapshots(out)]
    exact = [rundir.read_snapshot(f)["t"] for _, f in rundir.list_snapshots(out)]
    assert [float(d.get("timestep")) for d in ds] == exact and len(exact) == len(times) == 2
    for d, (_, npz) in zip(ds, rundir.list_snapshots(out)):
        assert d.get("file") == "vtk/" + npz.name.replace(".npz", ".vtu") and (out / d.get("file")).is_file()
        assert d.get("part") == "0" and d.get("name") == "bodies"
    assert [e["file"] for e in rundir.read_pvd(out)] == [out / d.get("file") for d in ds]
    listed = set(rundir.read_manifest(out))
    assert {"snapshots.pvd"} | {d.get("file") for d in ds} <= listed
    # --overwrite removes them with the rest of the run
    rundir.prepare(out, overwrite=True)
    assert not (out / "snapshots.pvd").exists() and not (out / "vtk").exists()


def test_spheres_are_points(tmp_path):
    d = {"wall": {"pattern": "hex_spheres", "radius": 0.6},
         "excitation": [{**PULSE, "omega": 1000.0}],
         "time": {"t_end": 2e-2},
         "output": {"snapshots": [2e-2], "fields": ["umag"], "vtk": True}}
    res = _run(d, tmp_path / "s")
    [(t, npz)] = rundir.list_snapshots(tmp_path / "s")
    s = rundir.read_snapshot(npz)
    m = meshio.read(tmp_path / "s" / "vtk" / npz.name.replace(".npz", ".vtu"))
    n = len(s["x"])
    assert [b.type for b in m.cells] == ["vertex"] and m.cells[0].data.shape == (n, 1)
    np.testing.assert_array_equal(m.points[:, :2], s["x"])
    for name, want in (("u1", s["u"][:, 0]), ("u2", s["u"][:, 1]), ("theta3", s["u"][:, 2]),
                       ("omega3", s["v"][:, 2])):
        np.testing.assert_array_equal(m.point_data[name], want)
    np.testing.assert_array_equal(m.point_data["radius"], np.full(n, 0.1))
    assert np.abs(m.point_data["u1"]).max() > 0


def test_pds_adds_its_triangles_as_a_second_part(tmp_path):
    from tibrick.sim.system import from_scene

    d = {**WALL, "output": {**WALL["output"], "snapshots": [2e-4]}}
    out = tmp_path / "pds"
    _run(d, out, method="pds")
    parts = rundir.read_pvd(out)
    assert [(p["part"], p["name"]) for p in parts] == [(0, "bodies"), (1, "triangles")]
    [(t, npz)] = rundir.list_snapshots(out)
    s = rundir.read_snapshot(npz)
    pds = from_scene(from_dict({**d, "scene": {"method": "pds"}})).system.term("pds").pds
    tri = meshio.read(parts[1]["file"])
    assert [b.type for b in tri.cells] == ["triangle"] and len(tri.cells[0].data) == len(pds.corners)
    want = F.triangle_strains(pds, s["u"])
    for name in ("hydrostatic", "max_shear"):
        np.testing.assert_array_equal(tri.cell_data[name][0], want[name])
    np.testing.assert_allclose(tri.points[tri.cells[0].data][:, :, :2], F.triangle_vertices(pds, s["x"]),
                               rtol=0, atol=1e-12)
    bodies = meshio.read(parts[0]["file"])
    assert "hydrostatic" not in bodies.cell_data                   # PDS strains live on its triangles
    np.testing.assert_array_equal(bodies.cell_data["u2"][0], s["u"][:, 1])
