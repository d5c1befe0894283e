"""The run's sampling weights without scipy.sparse (tibrick.sim.sampling.Rows).

A warm run imports no scipy.sparse (0.15 s of a warm run's fixed cost on this
project's machine, docs/performance.md): its strip and probe weights are
:class:`Rows`, which must hold exactly the arrays of scipy's CSR matrix built from
the same entries (the device gather sums a row's entries in that order).
"""
import os
from pathlib import Path
import subprocess
import sys

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
import scipy.sparse as sp

from tibrick import diskcache
from tibrick.sim.sampling import Rows


def _coo(n_rows, n_cols, nnz, seed, dups):
    rng = np.random.default_rng(seed)
    r = rng.integers(0, n_rows, nnz)
    c = rng.integers(0, n_cols, nnz)
    if not dups:                                  # distinct (row, col) pairs
        key = np.unique(r * n_cols + c)
        r, c = key // n_cols, key % n_cols
        perm = rng.permutation(len(r))
        r, c = r[perm], c[perm]
    v = rng.standard_normal(len(r))
    v[rng.random(len(r)) < 0.1] = 0.0            # explicit zeros are kept, as scipy keeps them
    return v, r, c


def _same_csr(rows: Rows, ref) -> None:
    ref = ref.tocsr()
    assert rows.shape == ref.shape
    np.testing.assert_array_equal(rows.indptr, ref.indptr)
    np.testing.assert_array_equal(rows.indices, ref.indices)
    np.testing.assert_array_equal(rows.data, ref.data)


@settings(max_examples=60, deadline=None)
@given(n_rows=st.integers(1, 30), n_cols=st.integers(1, 40), nnz=st.integers(0, 200),
       seed=st.integers(0, 2 ** 32 - 1))
def test_rows_from_coo_are_scipys_csr_arrays(n_rows, n_cols, nnz, seed):
    """Distinct entries in any order, empty rows, explicit zeros: the same indptr,
    indices and data, bit for bit, as scipy.sparse.csr_matrix((v, (r, c)))."""
    v, r, c = _coo(n_rows, n_cols, nnz, seed, dups=False)
    _same_csr(Rows.from_coo(v, r, c, (n_rows, n_cols)), sp.csr_matrix((v, (r, c)), shape=(n_rows, n_cols)))


def test_rows_sum_duplicates_as_scipy_does():
    v = np.array([1.0, 2.0, 0.5, -1.0, 3.0])
    r = np.array([2, 0, 2, 0, 1])
    c = np.array([4, 1, 4, 3, 0])
    _same_csr(Rows.from_coo(v, r, c, (4, 5)), sp.csr_matrix((v, (r, c)), shape=(4, 5)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rows_vstack_and_product_equal_scipys(seed):
    rng = np.random.default_rng(seed)
    blocks, refs = [], []
    for n_rows in (3, 1, 5):
        v, r, c = _coo(n_rows, 12, 20, int(rng.integers(1 << 30)), dups=False)
        blocks.append(Rows.from_coo(v, r, c, (n_rows, 12)))
        refs.append(sp.csr_matrix((v, (r, c)), shape=(n_rows, 12)))
    got, ref = Rows.vstack(blocks), sp.vstack(refs).tocsr()
    _same_csr(got, ref)
    _same_csr(got, got.to_scipy())
    x = rng.standard_normal((12, 3))
    np.testing.assert_allclose(got @ x, ref @ x, rtol=1e-14, atol=1e-15)


def test_rows_refuse_entries_outside_the_shape():
    with pytest.raises(ValueError, match="outside the shape"):
        Rows.from_coo([1.0], [3], [0], (3, 4))
    with pytest.raises(ValueError, match="different numbers of columns"):
        Rows.vstack([Rows.from_coo([1.0], [0], [0], (1, 2)), Rows.from_coo([1.0], [0], [0], (1, 3))])


def test_the_run_loop_imports_no_scipy_sparse():
    """Importing the command and the run loop (and the system, sampling and operator
    modules a warm run uses) leaves scipy.sparse unimported."""
    code = ("import sys; import tibrick.cli, tibrick.sim.run, tibrick.sim.system, tibrick.sim.sampling, "
            "tibrick.sim.spectrum, tibrick.operators.blocksparse, tibrick.diskcache; "
            "print(sorted(m for m in sys.modules if m.startswith('scipy')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "scipy.sparse" not in out, out


def test_source_digest_by_name_is_the_modules_own():
    from tibrick.operators import blocksparse

    assert diskcache.source_digest("tibrick.operators.blocksparse") == diskcache.source_digest(blocksparse)
    assert diskcache.source_digest("tibrick.no_such_module") == "unknown"


def _strip_weights_loop(model, lattice, source, direction, width):
    """The strip weights one sample point at a time, with scipy.sparse: the form the run
    used before its vectorised one (the reference it must equal bit for bit), on the
    same sample points and body rows (tibrick.sim.run.strip_rows)."""
    from tibrick.sim.run import strip_rows

    dx, x0, offs, along, pos, order, rix = strip_rows(model, lattice, source, direction, width)
    x = model.x
    ri, ci, vals, keep = [], [], [], []
    for k, n in enumerate(along):
        acc = []
        for m in offs:
            xs, r = (x0 + n * dx, int(m)) if direction == "horizontal" else (x0 + m * dx, int(n))
            if r not in rix:
                continue
            s, e = rix[r]
            idx = order[s:e]
            wgt = np.clip(1.0 - np.abs(x[idx, 0] - xs) / dx, 0.0, None)
            if wgt.sum() <= 0.25:
                continue
            acc.append((idx[wgt > 0], wgt[wgt > 0] / wgt.sum()))
        if len(acc) == len(offs):
            keep.append(k)
            for idx, wgt in acc:
                ri.extend([len(keep) - 1] * len(idx))
                ci.extend(idx.tolist())
                vals.extend((wgt / len(offs)).tolist())
    return pos[keep].astype(float), sp.csr_matrix((vals, (ri, ci)), shape=(len(keep), model.n_bodies))


@pytest.mark.parametrize("scene, sets", [
    ("thesis_ch4_wall.toml", ["wall.nx=41", "wall.ny=37"]),
    ("thesis_ch3_spheres.toml", ["wall.radius=0.4"]),
    ("wall_with_window.toml", []),
])
def test_strip_weights_equal_the_one_point_at_a_time_form(scene, sets):
    """The vectorised strip weights (tibrick.sim.run.strip_weights) are the loop form's
    CSR arrays bit for bit: both directions, widths 1 to 5, the source and a body near
    an edge."""
    from pathlib import Path

    from tibrick.scene import load
    from tibrick.sim.run import strip_weights
    from tibrick.sim.system import from_scene

    setup = from_scene(load(Path(__file__).resolve().parent.parent / "scenes" / scene, sets))
    model, lattice = setup.model, setup.lattice
    edge = int(np.argmin(model.x[:, 0] + model.x[:, 1]))
    for source in (model.center_body(), edge):
        for direction in ("horizontal", "vertical"):
            for width in (1, 2, 3, 5):
                pos, got = strip_weights(model, lattice, source, direction, width)
                pos_ref, ref = _strip_weights_loop(model, lattice, source, direction, width)
                np.testing.assert_array_equal(pos, pos_ref)
                _same_csr(got, ref)


def test_bodies_by_row_then_x_is_lexsorts_order():
    """tibrick.sim.run._by_row_then_x: np.lexsort((x, row)) (ties in body order), by one
    pass when the bodies are listed row by row from left to right, as builders list them."""
    from tibrick.sim.run import _by_row_then_x

    rng = np.random.default_rng(5)
    row = np.repeat(np.arange(6), 7)
    x = np.tile(np.round(rng.uniform(0, 1, 7), 1), 6)
    x = np.concatenate([np.sort(x[k * 7:(k + 1) * 7]) for k in range(6)])     # rows, each left to right (ties)
    assert np.array_equal(_by_row_then_x(row, x), np.arange(len(row)))
    for perm in (rng.permutation(len(row)), np.arange(len(row))[::-1]):
        assert np.array_equal(_by_row_then_x(row[perm], x[perm]), np.lexsort((x[perm], row[perm])))
    assert np.array_equal(_by_row_then_x(np.zeros(1, np.int64), np.zeros(1)), [0])


def test_hat_entries_past_the_last_row_and_on_a_missing_row():
    """Queries past the end of the last row, before the first body, and on a row with no
    bodies: not ok and no entries (no index past the bodies); the others' weights sum to 1."""
    from tibrick.sim.run import _hat_entries

    xb = np.array([0.0, 1.0, 2.0, 0.5, 1.5, 2.5])
    rix = {0: (0, 3), 1: (3, 6)}
    q_x = np.array([9.0, -5.0, 1.0, 1.25, 1.0])
    q_r = np.array([1, 0, 7, 1, 0])
    ok, (q, b, w) = _hat_entries(xb, 1.0, np.arange(6), rix, q_x, q_r)
    assert ok.tolist() == [False, False, False, True, True]
    assert set(q.tolist()) == {3, 4}
    for k in (3, 4):
        assert w[q == k].sum() == pytest.approx(1.0)
    assert b[q == 4].tolist() == [1]                  # aligned: one body
    assert b[q == 3].tolist() == [3, 4]               # (0.5 and 1.5 around 1.25) ... and 2.5 is 1.25 away


def test_a_warm_pds_set_up_imports_no_scipy(tmp_path):
    """PDS's set-up with its discretisation and assembled K in the disk cache (a warm run)
    imports no scipy: scipy.sparse, 0.15 to 0.23 s of import here, only where K is
    assembled (a miss) or for the reference path."""
    code = ("import sys; from tibrick import diskcache; diskcache.BODIES_MIN = 1; "
            "from tibrick.scene import load; from tibrick.sim.system import from_scene; "
            "sc = load(sys.argv[1], ['wall.nx=12', 'wall.ny=10', 'scene.method=\"pds\"', 'output.snapshots=[]']); "
            "s = from_scene(sc); s.system.dt_crit(); "
            "print('scipy.sparse' in sys.modules, any(m.startswith('scipy') for m in sys.modules))")
    env = {**os.environ, "TIBRICK_CACHE_DIR": str(tmp_path)}
    scene = str(Path(__file__).resolve().parent.parent / "scenes" / "thesis_ch4_wall.toml")
    first = subprocess.run([sys.executable, "-c", code, scene], capture_output=True, text=True, check=True,
                           env=env).stdout
    warm = subprocess.run([sys.executable, "-c", code, scene], capture_output=True, text=True, check=True,
                          env=env).stdout
    assert first.split()[-2:] == ["True", "True"]   # a miss assembles K with scipy.sparse
    assert warm.split()[-2:] == ["False", "False"], warm
