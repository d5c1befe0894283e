"""Large walls (issue 14): the pieces that scale, checked against the paths they replace.

* :func:`tibrick.geometry.model.unique_rows` is ``np.unique(axis=0)`` exactly (rows,
  first indices, inverse, counts), so builder types, diagonal blocks and body
  classes come out as before.
* :class:`tibrick.sim.spectrum.BlockMatvec` is M^-1/2 K M^-1/2 (free DOFs) of the
  scipy reference, and the matrix-free dt_crit equals the CSR Lanczos one.
* slow: the 1e6-body scene builds, finds dt_crit matrix-free and steps.
"""
import math

import numpy as np
import pytest
import scipy.sparse as sp

from tibrick import runtime
from tibrick.geometry import builder
from tibrick.geometry.model import unique_rows
from tibrick.operators import assemble, rbsm

A = (0.03, 0.015, 0.02)


@pytest.mark.parametrize("kind", ["small_int", "wide_int", "float"])
def test_unique_rows_is_numpy_unique(kind):
    rng = np.random.default_rng(7)
    for trial in range(40):
        n, k = int(rng.integers(1, 400)), int(rng.integers(1, 7))
        if kind == "small_int":
            a = rng.integers(-3, 4, (n, k))
        elif kind == "wide_int":                   # ranges too wide to pack: ranked, and re-ranked keys
            a = rng.integers(-2**40, 2**40, (n, k)) * rng.integers(0, 2, (n, k))
        else:
            a = np.round(rng.standard_normal((n, k)), 1)
        ref = np.unique(a, axis=0, return_index=True, return_inverse=True, return_counts=True)
        got = unique_rows(a, return_counts=True)
        cols = unique_rows([a[:, 0]] + ([a[:, 1:]] if k > 1 else []))
        for g in (got, cols):
            assert np.array_equal(g[0], ref[0]), trial
            assert np.array_equal(g[1], ref[1]), trial
            assert np.array_equal(g[2], ref[2].reshape(-1)), trial
        assert np.array_equal(got[3], ref[3]), trial


def test_unique_rows_empty():
    rows, first, inv = unique_rows(np.zeros((0, 3), np.int64))
    assert rows.shape == (0, 3) and len(first) == 0 and len(inv) == 0


def _scaled_csr(model):
    free = model.free_dofs()
    s = 1.0 / np.sqrt(model.mass_vector()[free])
    k = rbsm.springs(model).to_scipy()[free][:, free]
    return free, sp.diags(s) @ k @ sp.diags(s)


@pytest.mark.parametrize("fixed", [(), ("bottom", "left")])
def test_block_matvec_is_the_scaled_stiffness(fixed):
    from tibrick.sim.spectrum import BlockMatvec

    runtime.ensure("cpu", "f32")            # the matvec runs in f64 whatever the run's precision
    m = builder.build_wall("running_bond", 17, 12, a=A, fixed=fixed)
    free, ref = _scaled_csr(m)
    scale = np.zeros(m.n_dof)
    scale[free] = 1.0 / np.sqrt(m.mass_vector()[free])
    op = BlockMatvec(rbsm.springs(m), scale)
    v = np.random.default_rng(3).standard_normal(m.n_dof)
    got = op @ v
    want = np.zeros(m.n_dof)
    want[free] = ref @ v[free]
    assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max()
    fixed_dofs = np.setdiff1d(np.arange(m.n_dof), free)
    assert np.all(got[fixed_dofs] == 0.0)


@pytest.mark.parametrize("fixed", [(), ("top",)])
def test_matrix_free_dt_crit_equals_csr(monkeypatch, fixed):
    from tibrick.sim import spectrum, system

    runtime.ensure("cpu", "f64")
    m = builder.build_wall("running_bond", 50, 30, a=A, fixed=fixed)
    csr = assemble.dt_crit(m)
    monkeypatch.setattr(spectrum, "MATRIX_FREE_ABOVE", 0)          # System.dt_crit takes the large-model path
    mf = system.rbsm_system(m).dt_crit()
    assert ("dt_crit_matrix_free", id(rbsm.springs(m)), 1e-8) in m._cache
    assert abs(mf - csr) <= 1e-8 * csr
    # and it is the critical step: the largest eigenvalue of the dense M^-1/2 K M^-1/2
    small = builder.build_wall("running_bond", 12, 9, a=A, fixed=fixed)
    _, ref = _scaled_csr(small)
    lam = np.linalg.eigvalsh(ref.toarray()).max()
    assert abs(spectrum.dt_crit(small, rbsm.springs(small)) - 2 / math.sqrt(lam)) <= 1e-7 * 2 / math.sqrt(lam)


@pytest.mark.slow
def test_large_wall_1e6_builds_and_steps(tmp_path):
    from tibrick.sim import run as simulate

    res = simulate.run("scenes/large_wall_1e6.toml", overrides=["time.t_end=5e-6", "output.every=1"],
                       write=False, quiet=True)
    s = res.summary
    assert s["n_bodies"] == 1000500 and s["n_steps"] == 5
    assert 8.0e-6 < s["dt_crit"] < 9.5e-6                       # the lattice's own, 8.86 us
    assert math.isfinite(s["energy_final"]) and s["energy_final"] > 0
