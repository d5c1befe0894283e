"""Every shipped scene runs with scene.method = "pds" (scaled down): same excitations,
boundaries, outputs, probes, strips and summary as RBSM, and summary.json says so."""
import json
import tomllib
from pathlib import Path

import pytest

from tibrick import cli, scene as sc
from tibrick.theory.continuum import LatticeModel

ROOT = Path(__file__).resolve().parents[1]
SCENES = sorted(p for p in (ROOT / "scenes").glob("*.toml"))


def _small(path: Path) -> list[str]:
    """--set overrides that shrink a scene to a few hundred bodies and ~30 steps."""
    s = sc.load(path)
    sets = ['scene.method="pds"', "output.animation=\"none\""] if s.output.animation != "none" else \
        ['scene.method="pds"']
    if s.wall.pattern == "hex_spheres" and s.wall.shape == "circle":
        sets.append(f"wall.radius={12 * s.particle.radius}")
    else:
        raw = tomllib.loads(path.read_text()).get("wall", {})
        if "opening" in raw:                # its openings sit where the full wall has room: keep it
            pass
        elif "width" in raw or "height" in raw:
            b = s.brick
            sets += [f"wall.width={14 * b.length!r}", f"wall.height={12 * b.height!r}"]
        else:
            sets += ["wall.nx=14", "wall.ny=12"]
    if s.time.dt_auto:
        lat = LatticeModel.from_scene(s)
        t_end = 30 * 2.0 / lat.omega_max()
    else:
        t_end = 30 * float(s.time.dt)
    sets += [f"time.t_end={t_end!r}", f"output.snapshots=[{t_end!r}]"]
    probes = s.output.probe
    for k in range(len(probes)):
        sets.append(f"output.probe[{k}].at=[0.0, 0.0]")
    return sets


@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_shipped_scene_runs_with_pds(path, tmp_path, capsys):
    try:
        sets = _small(path)
    except sc.SceneError as e:           # a scene whose shrinking itself is refused
        pytest.fail(str(e))
    argv = ["run", str(path), "--out", str(tmp_path / "r"), "--json"]
    for kv in sets:
        argv += ["--set", kv]
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    assert rc == 0, err
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["method"] == "pds"
    assert summary["n_steps"] >= 30
    assert summary["energy_final"] >= 0.0
