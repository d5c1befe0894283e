"""No silent keys: every key the scene parser accepts takes effect in a run, or is
refused (exit 2, a SceneError) in a scene where it could not.

The list of keys comes from the parser's own tables (``scene._KEYS``, the
``_<KIND>_KEYS`` of each excitation kind and ``_PROBE_KEYS``): a key added there
without a case below fails :func:`test_every_key_has_a_case`.  Each "effect" case
runs a tiny scene twice in-process (its base and the base with the key changed)
and asserts that something a user sees differs: summary.json, energy, probes,
snapshots, strips, the files of the run directory or their images.
"""
from __future__ import annotations

import copy
import json
import os
from pathlib import Path

import numpy as np
import pytest

from tibrick import scene as sc
from tibrick.scene import SceneError, from_dict

DEL = object()      # a change that removes a key

# ~50 steps: the waves reach every edge; no snapshots (each kind of output a run asks for
# compiles more kernels): the energy of every step, the summary and the files tell runs apart
PULSE = {"kind": "pulse", "at": "center", "dof": "u2", "amplitude": 1e-4, "omega": 1e5}
WALL = {"wall": {"pattern": "running_bond", "nx": 6, "ny": 6},
        "excitation": [PULSE],
        "time": {"t_end": 4e-4},
        "output": {"every": 1, "snapshots": []}}
SPHERES = {"wall": {"pattern": "hex_spheres", "radius": 0.5},
           "excitation": [{"kind": "pulse", "at": "center", "dof": "u1", "amplitude": 1e-4, "omega": 300.0}],
           "time": {"t_end": 5e-2},
           "output": {"every": 1, "snapshots": []}}
DRAWN = {**WALL, "output": {"every": 1, "snapshots": [4e-4], "fields": ["umag"]}}
RECORDS = Path(__file__).parent / "data"
GROUND = {**WALL, "boundary": {"bottom": "fixed"},
          "excitation": [{"kind": "ground", "edge": "bottom", "record": str(RECORDS / "ground_record.csv")}],
          "output": {"every": 1, "snapshots": [], "probe": [{"name": "A", "at": [0.06, 0.03]}]}}
BASES = {
    "wall": WALL,
    "spheres": SPHERES,
    "release": {**WALL, "boundary": {"bottom": "fixed"},
                "excitation": [{"kind": "release", "edge": "top", "force": [900.0, 0.0]}]},
    "random": {**WALL, "excitation": [{"kind": "random", "amplitude": 1e-6, "seed": 1}]},
    "analysis": {**WALL, "analysis": {"every": 1}},
    "drawn": DRAWN,
    "anim": {**DRAWN, "output": {**DRAWN["output"], "animation": "gif", "frames": 3}},
    "probe": {**WALL, "output": {**WALL["output"], "probe": [{"name": "A", "at": [0.06, 0.03]}]}},
    "ground": GROUND,
}

# (key, base, {dotted path: new value or DEL}, "effect" | "refused", key named by the error)
E, R = "effect", "refused"
CASES = [
    ("scene.name", "wall", {"scene.name": "other"}, E, None),
    ("scene.method", "wall", {"scene.method": "pds"}, E, None),
    ("scene.method", "wall", {"scene.method": "pds", "wall.pattern": "stack_bond"}, R, "scene.method"),
    ("scene.layout", "wall", {"scene.layout": "lanes"}, E, None),          # summary.json's layout
    ("scene.layout", "wall", {"scene.layout": "lanes4"}, R, "scene.layout"),
    ("scene.steps_per_launch", "wall", {"scene.steps_per_launch": 2}, E, None),   # summary.json's
    ("scene.steps_per_launch", "wall", {"scene.steps_per_launch": 0}, R, "scene.steps_per_launch"),
    ("scene.steps_per_launch", "wall", {"scene.steps_per_launch": 17}, R, "scene.steps_per_launch"),
    ("scene.steps_per_launch", "wall", {"scene.steps_per_launch": "fast"}, R, "scene.steps_per_launch"),
    ("scene.fast_math", "wall", {"scene.fast_math": False}, E, None),      # summary.json's fast_math
    ("scene.fast_math", "wall", {"scene.fast_math": "no"}, R, "scene.fast_math"),
    ("damping.mortar_d", "wall", {"scene.method": "pds", "damping.mortar_d": 1e3}, R, "damping.mortar_d"),
    ("wall.pattern", "wall", {"wall.pattern": "stack_bond"}, E, None),
    ("wall.nx", "wall", {"wall.nx": 7}, E, None),
    ("wall.ny", "wall", {"wall.ny": 8}, E, None),
    ("wall.width", "wall", {"wall.nx": DEL, "wall.width": 0.42}, E, None),
    ("wall.height", "wall", {"wall.ny": DEL, "wall.height": 0.24}, E, None),
    ("wall.edges", "wall", {"wall.edges": "jagged"}, E, None),
    ("wall.edges", "wall", {"wall.edges": "jagged", "wall.pattern": "stack_bond"}, R, "wall.edges"),
    ("wall.edges", "wall", {"wall.edges": "jagged", "boundary.periodic": ["x"]}, R, "wall.edges"),
    ("wall.edges", "spheres", {"wall.edges": "jagged"}, R, "wall.edges"),
    ("wall.shape", "spheres", {"wall.shape": "rectangle", "wall.radius": DEL, "wall.nx": 4, "wall.ny": 4}, E, None),
    ("wall.shape", "wall", {"wall.shape": "circle"}, R, "wall.shape"),
    ("wall.radius", "spheres", {"wall.radius": 0.7}, E, None),
    ("wall.radius", "wall", {"wall.radius": 0.7}, R, "wall.radius"),
    ("wall.opening.at", "wall", {"wall.opening": [{"at": [0.0, 0.0], "size": [0.12, 0.06]}]}, E, None),
    ("wall.opening.at", "wall", {"wall.opening": [{"at": [0.17, 0.0], "size": [0.12, 0.06]}]}, R,
     "wall.opening[0].at"),                                                       # leaves the wall
    ("wall.opening.at", "spheres", {"wall.opening": [{"at": [0.0, 0.0], "size": [0.2, 0.2]}]}, R, "wall.opening"),
    ("wall.opening.size", "wall", {"wall.opening": [{"at": [0.0, 0.0], "size": [0.18, 0.06]}]}, E, None),
    ("wall.opening.size", "wall", {"wall.opening": [{"at": [0.0, 0.0], "size": [0.36, 0.06]}]}, R,
     "wall.opening[0].size"),                                                     # spans the wall
    ("brick.length", "wall", {"brick.length": 0.08}, E, None),
    ("brick.height", "wall", {"brick.height": 0.04}, E, None),
    ("brick.thickness", "wall", {"brick.thickness": 0.05}, E, None),
    ("brick.thickness", "spheres", {"brick.thickness": 0.05}, R, "brick"),
    ("brick.density", "wall", {"brick.density": 2000.0}, E, None),
    ("particle.radius", "spheres", {"particle.radius": 0.08}, E, None),
    ("particle.radius", "wall", {"particle.radius": 0.08}, R, "particle"),
    ("particle.density", "spheres", {"particle.density": 1000.0}, E, None),
    ("mortar.k", "wall", {"mortar.k": 3e11}, E, None),
    ("mortar.h", "wall", {"mortar.h": 1e11}, E, None),
    ("boundary.bottom", "wall", {"boundary.bottom": "fixed"}, E, None),
    ("boundary.bottom", "spheres", {"boundary.bottom": "fixed"}, R, "boundary.bottom"),
    ("boundary.bottom", "wall", {"boundary.bottom": "fixed", "boundary.periodic": ["x"]}, R, "boundary.bottom"),
    ("boundary.top", "wall", {"boundary.top": "fixed"}, E, None),
    ("boundary.left", "wall", {"boundary.left": "fixed"}, E, None),
    ("boundary.right", "wall", {"boundary.right": "fixed"}, E, None),
    ("boundary.periodic", "wall", {"boundary.periodic": ["x"]}, E, None),
    ("boundary.left", "wall", {"boundary.left": "absorbing"}, E, None),
    ("boundary.left", "spheres", {"boundary.left": "absorbing"}, R, "boundary.left"),
    ("boundary.absorber", "wall", {"boundary.left": "absorbing", "boundary.absorber": "viscous"}, E, None),
    ("boundary.absorber", "wall", {"boundary.absorber": "viscous"}, R, "boundary.absorber"),
    ("boundary.layer", "wall", {"boundary.left": "absorbing", "boundary.layer": 2}, E, None),
    ("boundary.layer", "wall", {"boundary.left": "absorbing", "boundary.absorber": "viscous",
                                "boundary.layer": 2}, R, "boundary.layer"),
    ("boundary.periodic", "spheres", {"boundary.periodic": ["x"]}, R, "boundary.periodic"),
    ("excitation.pulse.kind", "wall", {"excitation": DEL}, E, None),
    ("excitation.pulse.at", "wall", {"excitation.0.at": [0.12, 0.06]}, E, None),
    ("excitation.pulse.dof", "wall", {"excitation.0.dof": "theta3"}, E, None),
    ("excitation.pulse.amplitude", "wall", {"excitation.0.amplitude": 2e-4}, E, None),
    ("excitation.pulse.omega", "wall", {"excitation.0.omega": 2e5}, E, None),
    ("excitation.release.kind", "release", {"excitation": DEL}, E, None),
    ("excitation.release.kind", "release", {"boundary.bottom": DEL}, R, "excitation[0].kind"),
    ("excitation.release.edge", "release", {"excitation.0.edge": "left"}, E, None),
    ("excitation.release.force", "release", {"excitation.0.force": [0.0, 900.0]}, E, None),
    ("excitation.random.kind", "random", {"excitation": DEL}, E, None),
    ("excitation.random.amplitude", "random", {"excitation.0.amplitude": 2e-6}, E, None),
    ("excitation.random.seed", "random", {"excitation.0.seed": 2}, E, None),
    ("excitation.ground.kind", "ground", {"excitation": DEL}, E, None),
    ("excitation.ground.kind", "ground", {"excitation": GROUND["excitation"] + [PULSE]}, R, "excitation[1].kind"),
    ("excitation.ground.edge", "ground", {"excitation.0.edge": "top", "boundary.bottom": DEL,
                                          "boundary.top": "fixed"}, E, None),
    ("excitation.ground.edge", "ground", {"boundary.bottom": DEL}, R, "excitation[0].edge"),
    ("excitation.ground.edge", "ground", {"boundary.left": "fixed"}, R, "boundary.left"),
    ("excitation.ground.record", "ground", {"excitation.0.record": str(RECORDS / "ground_record_b.csv")}, E, None),
    ("excitation.ground.record", "ground", {"excitation.0.record": str(RECORDS / "missing.csv")}, R,
     "excitation[0].record"),
    ("excitation.ground.record", "ground", {"time.t_end": 2e-3}, R, "excitation[0].record"),   # ends at 1 ms
    ("excitation.ground.scale", "ground", {"excitation.0.scale": 2.0}, E, None),
    ("excitation.ground.scale", "ground", {"excitation.0.scale": 0.0}, R, "excitation[0].scale"),
    ("excitation.ground.dof", "ground", {"excitation.0.dof": "a2"}, E, None),
    ("excitation.ground.dof", "ground", {"excitation.0.dof": "u2"}, R, "excitation[0].dof"),
    ("damping.rotational_zeta", "wall", {"damping.rotational_zeta": 0.1}, E, None),
    ("damping.mortar_d", "wall", {"damping.mortar_d": 1e5}, E, None),
    ("damping.mortar_dbar", "wall", {"damping.mortar_dbar": 1e5}, E, None),
    ("damping.omega0_ratio", "wall", {"damping.omega0_ratio": 0.5}, R, "damping.omega0_ratio"),
    ("damping.omega0_ratio", "wall", {"scene.method": "pds", "damping.omega0_ratio": 0.4}, E, None),
    ("damping.omega0_ratio", "spheres", {"damping.omega0_ratio": 0.99}, R, "damping.omega0_ratio"),
    ("analysis.strips", "analysis", {"analysis.strips": ["vertical"]}, E, None),
    ("analysis.strip_width", "analysis", {"analysis.strip_width": 1}, E, None),
    ("analysis.every", "analysis", {"analysis.every": 2}, E, None),
    ("time.t_end", "wall", {"time.t_end": 3e-4}, E, None),
    ("time.dt", "wall", {"time.dt": 5e-6}, E, None),
    ("time.dt_safety", "wall", {"time.dt_safety": 0.5}, E, None),
    ("time.dt_safety", "wall", {"time.dt": 5e-6, "time.dt_safety": 0.5}, R, "time.dt_safety"),
    ("output.dir", "wall", {"output.dir": "elsewhere"}, E, None),
    ("output.snapshots", "wall", {"output.snapshots": [2e-4]}, E, None),
    ("output.fields", "drawn", {"output.fields": ["u1"]}, E, None),
    ("output.fields", "wall", {"output.fields": ["u1"]}, R, "output.fields"),      # no snapshots
    ("output.probe.name", "probe", {"output.probe.0.name": "B"}, E, None),
    ("output.probe.at", "probe", {"output.probe.0.at": [-0.06, -0.03]}, E, None),
    ("output.animation", "drawn", {"output.animation": "gif", "output.frames": 3}, E, None),
    ("output.animation", "wall", {"output.animation": "gif"}, R, "output.animation"),
    ("output.frames", "anim", {"output.frames": 2}, E, None),
    ("output.frames", "drawn", {"output.frames": 2}, R, "output.frames"),
    ("output.overlay_fronts", "drawn", {"output.overlay_fronts": False}, E, None),
    ("output.overlay_fronts", "random", {"output.overlay_fronts": False, "output.snapshots": [4e-4]}, R,
     "output.overlay_fronts"),
    ("output.overlay_fronts", "drawn", {"output.overlay_fronts": False, "output.fields": []}, R,
     "output.overlay_fronts"),
    ("output.every", "wall", {"output.every": 2}, E, None),
    ("output.checkpoint_every", "wall", {"output.checkpoint_every": 10}, E, None),
    ("output.frame", "ground", {"output.frame": "total"}, E, None),
    ("output.frame", "wall", {"output.frame": "total"}, R, "output.frame"),     # no ground motion
    ("output.frame", "ground", {"output.frame": "base"}, R, "output.frame"),
    ("output.vtk", "drawn", {"output.vtk": True}, E, None),
    ("output.vtk", "wall", {"output.vtk": True}, R, "output.vtk"),      # no snapshots to write
    ("scene.precision", "wall", {"scene.precision": "f32"}, E, None),   # last: it restarts Taichi
]
#: keys whose every non-default value is refused in this build
ALWAYS_REFUSED: set[str] = set()
#: keys drawn into images: their runs render
RENDERED = {"output.fields", "output.animation", "output.frames", "output.overlay_fronts"}
#: summary.json entries that are timings, not results
TIMINGS = {"wall_s", "step_wall_s", "dt_crit_s", "warmup_s", "body_steps_per_s", "build_s", "write_s"}


def accepted_keys() -> set[str]:
    """Every leaf key of a scene, from the parser's tables."""
    keys = set()
    for section, names in sc._KEYS.items():
        for k in names:
            if (section, k) == ("output", "probe"):
                keys |= {f"output.probe.{p}" for p in sc._PROBE_KEYS}
            elif (section, k) == ("wall", "opening"):
                keys |= {f"wall.opening.{p}" for p in sc._OPENING_KEYS}
            else:
                keys.add(f"{section}.{k}")
    for kind in sc.EXCITATION_KINDS:
        keys |= {f"excitation.{kind}.{k}" for k in getattr(sc, f"_{kind.upper()}_KEYS")}
    return keys


def variant(base: str, change: dict) -> dict:
    d = copy.deepcopy(BASES[base])
    for path, value in change.items():
        parts = [int(p) if p.isdigit() else p for p in path.split(".")]
        node = d
        for i, p in enumerate(parts[:-1]):
            if isinstance(p, str) and p not in node:
                node[p] = {}
            node = node[p]
        if value is DEL:
            node.pop(parts[-1], None)
        else:
            node[parts[-1]] = value
    return d


def _id(case) -> str:
    key, base, change, expect, _ = case
    return f"{key}-{base}-{expect}-" + "-".join(f"{k}={v}" for k, v in change.items() if v is not DEL)


# ------------------------------------------------------------------ the table covers the parser

def test_every_key_has_a_case():
    assert set(sc._KEYS) | {"excitation"} == set(sc.SECTIONS)
    keys = accepted_keys()
    covered = {c[0] for c in CASES}
    assert keys - covered == set(), "keys without a case: add one to CASES"
    assert covered - keys == set(), "cases for keys the parser does not accept"
    with_effect = {c[0] for c in CASES if c[3] == E}
    assert keys - with_effect == ALWAYS_REFUSED


def test_bases_are_valid_scenes():
    for name, d in BASES.items():
        from_dict(d)


# ------------------------------------------------------------------ refusals

@pytest.mark.parametrize("case", [c for c in CASES if c[3] == R], ids=_id)
def test_key_refused(case):
    key, base, change, _, named = case
    with pytest.raises(SceneError) as e:
        from_dict(variant(base, change))
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"<dict>: {named}"), msg


# ------------------------------------------------------------------ effects

_RUNS: dict = {}


@pytest.fixture(scope="module", autouse=True)
def _restore_precision():
    """The f32 case restarts Taichi in f32, the fast_math one without fast math: give the
    later test modules the settings back."""
    from tibrick import runtime

    before = runtime.settings() if runtime.is_initialized() else {"precision": "f64", "fast_math": True}
    yield
    if runtime.is_initialized() and any(runtime.settings()[k] != before[k] for k in ("precision", "fast_math")):
        runtime.ensure(precision=before["precision"], fast_math=before["fast_math"])


def _fingerprint(d: dict, render: bool, root: Path) -> dict:
    from tibrick.sim import run as simulate

    key = (json.dumps(d, sort_keys=True), render)
    if key in _RUNS:
        return _RUNS[key]
    root.mkdir(parents=True)
    cwd = os.getcwd()
    os.chdir(root)                              # output.dir is relative: the run lands under root
    try:
        res = simulate.run(from_dict(d), None, render=render)
    finally:
        os.chdir(cwd)
    arrays = {f"energy.{k}": v for k, v in res.energy.items()}
    arrays.update({f"probe.{k}": v for k, v in res.probes.items()})
    arrays["probe_t"] = res.probe_t
    for t, s in res.snapshots.items():
        arrays.update({f"snap.{t!r}.{k}": v for k, v in s.items() if v is not None})
    for name, s in res.strips.items():
        arrays.update({f"strip.{name}.{k}": v for k, v in s.items()})
    arrays["strip_t"] = res.strip_t
    for k, v in (res.field or {}).items():
        arrays[f"field.{k}"] = v
    files = {str(p.relative_to(root)): (p.read_bytes() if p.suffix in (".png", ".gif", ".mp4") else None)
             for p in sorted(root.rglob("*")) if p.is_file()}
    fp = dict(summary={k: v for k, v in res.summary.items() if k not in TIMINGS},
              arrays={k: np.asarray(v) for k, v in arrays.items()}, files=files)
    _RUNS[key] = fp
    return fp


def _differences(a: dict, b: dict) -> list[str]:
    out = []
    if a["summary"] != b["summary"]:
        out.append("summary")
    if a["files"] != b["files"]:
        out.append("files")
    for k in sorted(set(a["arrays"]) | set(b["arrays"])):
        x, y = a["arrays"].get(k), b["arrays"].get(k)
        if (x is None or y is None or x.shape != y.shape
                or not np.allclose(x, y, rtol=1e-9, atol=0.0, equal_nan=True)):
            out.append(k)
    return out


def test_same_scene_same_result(tmp_path):
    a = _fingerprint(BASES["wall"], False, tmp_path / "a")
    _RUNS.clear()                               # run it again, not from the cache
    b = _fingerprint(BASES["wall"], False, tmp_path / "b")
    assert _differences(a, b) == []


@pytest.mark.parametrize("case", [c for c in CASES if c[3] == E], ids=_id)
def test_key_takes_effect(case, tmp_path):
    key, base, change, _, _ = case
    render = key in RENDERED
    ref = _fingerprint(BASES[base], render, tmp_path / "base")
    new = _fingerprint(variant(base, change), render, tmp_path / "new")
    assert _differences(ref, new), f"{key}: changing {change} changed nothing in the run"
