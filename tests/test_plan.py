"""tibrick.sim.plan: an integrator's compile-time choices, made on the host (no Taichi)."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tibrick.errors import InputError
from tibrick.geometry.builder import build_wall
from tibrick.sim import plan as P
from tibrick.sim.excite import Pulse
from tibrick.sim.system import rbsm_system

BRICK = dict(a=(0.03, 0.015, 0.02), density=1850.0, k=5.12e11, h=2.22e11)
ROOT = Path(__file__).resolve().parent.parent


def _system(nx=120, ny=100, damping=None, pulses=()):
    return rbsm_system(build_wall("running_bond", nx, ny, **BRICK), damping, pulses)


def test_a_running_bond_wall_has_a_fast_class_with_static_offsets():
    sys_ = _system()
    pl = P.plan(sys_, 1e-6, "cpu", work=1e9)
    assert pl.n == sys_.model.n_bodies and not pl.serial and pl.fuse_energy and pl.serial_reduce
    assert pl.has_fast and pl.static_off and pl.lanes_ok and pl.layout == "lanes" and pl.block == P.DEFAULT_BLOCK
    assert [t.kind for t in pl.stiff] == ["stiffness"] and not pl.damp and not pl.diag
    assert pl.terms[0] is not sys_.terms[0]                       # each integrator sets up its own copy
    cls, flags = pl.classes["cls"], pl.classes["flags"]
    fast = (flags[cls] & P.FAST) != 0
    assert fast.mean() > 0.9                                      # the interior bricks
    np.testing.assert_array_equal(pl.mass, sys_.model.mass_diag()[pl.classes["rep"]])
    assert pl.fast_invm == pytest.approx(list(1.0 / sys_.model.mass_diag()[pl.fast_rep]))


def test_short_runs_small_walls_and_the_gpu_take_their_own_paths():
    sys_ = _system()
    short = P.plan(sys_, 1e-6, "cpu", work=1e6)
    assert short.layout == P.DEFAULT_LAYOUT and short.block == 1
    assert P.plan(sys_, 1e-6, "cuda", work=1e9).layout == P.DEFAULT_LAYOUT
    assert not P.plan(sys_, 1e-6, "cuda").fuse_energy
    small = P.plan(_system(10, 10), 1e-6, "cpu")
    assert small.serial and not small.fuse_energy and not small.lanes_ok
    pinned = P.plan(sys_, 1e-6, "cpu", layout="aos", block=2, serial=False, fast=False)
    assert pinned.layout == "aos" and pinned.block == 2 and not pinned.has_fast and not pinned.lanes_ok


def test_damping_splits_the_terms_and_gives_the_kick_its_beta():
    pl = P.plan(_system(damping={"rotational_zeta": 0.05, "mortar_d": 2e4, "mortar_dbar": 1e4}), 2e-6, "cpu")
    assert [t.kind for t in pl.damp] == ["damping"] and [t.kind for t in pl.diag] == ["diagonal"]
    assert pl.dissipative == pl.damp + pl.diag
    assert pl.beta == pytest.approx(tuple(0.5 * r * 2e-6 for r in pl.diag[0].rate))


def test_a_pulse_body_is_prescribed_and_not_fast():
    m = build_wall("running_bond", 120, 100, **BRICK)
    body = int(m.nearest_body(np.zeros(2)))
    pl = P.plan(rbsm_system(m, None, (Pulse(body=body, dof=1, amplitude=1e-4, omega=2e5),)), 1e-6, "cpu")
    f = pl.classes["flags"][pl.classes["cls"][body]]
    assert f & P.PRESCRIBED and not f & P.FAST


@pytest.mark.parametrize("dt, block", [(0.0, None), (float("nan"), None), ("1e-6", None), (1e-6, 0), (1e-6, 1.5)])
def test_bad_dt_or_block_is_an_input_error(dt, block):
    with pytest.raises(InputError):
        P.plan(_system(12, 10), dt, "cpu", block=block)


def test_planning_needs_no_taichi():
    code = ("from tibrick import runtime\n"
            "from tibrick.geometry.builder import build_wall\n"
            "from tibrick.sim.plan import plan\n"
            "from tibrick.sim.system import rbsm_system\n"
            "s = rbsm_system(build_wall('running_bond', 120, 100, a=(0.03, 0.015, 0.02), density=1850.0, "
            "k=5.12e11, h=2.22e11))\n"
            "pl = plan(s, 1e-6, 'cpu', work=1e9)\n"
            "assert pl.has_fast and pl.layout == 'lanes'\n"
            "assert not runtime.is_initialized()\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
