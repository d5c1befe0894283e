"""``scene.fast_math`` / ``runtime.init(fast_math=)``: Taichi's fast floating-point math
off gives two "lanes" integrators of one system in one process the same bits
(docs/simulator.md, determinism); the setting reaches Taichi, stays through ``ensure``,
is recorded in summary.json, and an older checkpoint's scene (without the key) still
resumes."""
import json

import numpy as np
import pytest

from tibrick import runtime
from tibrick.scene import from_dict

SCENE = {"wall": {"pattern": "running_bond", "nx": 8, "ny": 12},
         "excitation": [{"kind": "pulse", "at": "center", "dof": "u2", "amplitude": 1e-4, "omega": 1e5}],
         "damping": {"rotational_zeta": 0.05}, "time": {"t_end": 1e-4},
         "output": {"snapshots": []}}


@pytest.fixture
def restore_settings():
    """The Taichi settings in force before the test, back after it (the later tests'
    kernels are then those of the cache)."""
    before = runtime.settings() if runtime.is_initialized() else None
    yield
    if before is not None and runtime.settings() != before:
        runtime.init(**before)


def _taichi_fast_math() -> bool:
    from taichi.lang import impl

    return bool(impl.current_cfg().fast_math)


def test_fast_math_reaches_taichi_and_ensure_keeps_it(restore_settings):
    assert runtime.init("cpu", "f64", fast_math=False)["fast_math"] is False
    assert _taichi_fast_math() is False
    assert runtime.ensure(precision="f64")["fast_math"] is False          # kept when not named
    gen = runtime.generation()
    assert runtime.ensure(fast_math=False)["fast_math"] is False and runtime.generation() == gen   # no restart
    assert runtime.ensure(fast_math=True)["fast_math"] is True and runtime.generation() == gen + 1
    assert _taichi_fast_math() is True


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_lanes_integrators_agree_bit_for_bit_without_fast_math(restore_settings, precision):
    """Three "lanes" integrators of one system, 45 steps each (a 3-step launch and more):
    the same u bit for bit.  With fast math the first differed from the other two on the
    project's machine (1.7e-21 m here in f64; in f32 they agreed either way), which is why
    the option exists."""
    from tibrick.sim import Integrator
    from tibrick.sim.system import from_scene

    runtime.init("cpu", precision, fast_math=False)
    setup = from_scene(from_dict(SCENE))
    sims = [Integrator(setup.system, 1e-6, serial=False, layout="lanes", block=3) for _ in range(3)]
    assert all(s.lanes_path for s in sims)
    for s in sims:
        s.set_state(setup.u0)
        s.advance(45)
    us = [s.displacements() for s in sims]
    assert np.abs(us[0]).max() > 0
    for u in us[1:]:
        assert np.array_equal(u, us[0])


def test_summary_records_fast_math(restore_settings, tmp_path):
    from tibrick.sim import run as simulate

    d = {**SCENE, "scene": {"fast_math": False}, "time": {"t_end": 2e-5}}
    res = simulate.run(from_dict(d), tmp_path / "off", render=False)
    assert res.summary["fast_math"] is False and _taichi_fast_math() is False
    res = simulate.run(from_dict({**SCENE, "time": {"t_end": 2e-5}}), tmp_path / "on", render=False)
    assert res.summary["fast_math"] is True and _taichi_fast_math() is True
    assert "fast_math = true" in (tmp_path / "on" / "scene.toml").read_text()


def test_a_checkpoint_scene_without_the_key_is_the_same_scene():
    """A checkpoint written before ``scene.fast_math`` existed holds a [scene] without it:
    it is the scene with the default (true), and not one with fast math off."""
    from tibrick.sim.run import _same_scene, _scene_key

    on = from_dict(SCENE)
    off = from_dict({**SCENE, "scene": {"fast_math": False}})
    old = json.loads(_scene_key(on))
    del old["scene"]["fast_math"]
    old_key = json.dumps(old, sort_keys=True)
    assert _same_scene(_scene_key(on), on) and _same_scene(old_key, on)
    assert not _same_scene(old_key, off)
    assert not _same_scene(_scene_key(off), on)
    other = json.loads(old_key)
    other["wall"]["nx"] = 9                          # any other difference still tells them apart
    assert not _same_scene(json.dumps(other, sort_keys=True), on)
    assert not _same_scene(None, on) and not _same_scene("not json", on)
