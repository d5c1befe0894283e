"""Finite-wall and sphere builders: counts, shapes, contacts, operator types, origin."""
import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from tibrick import diskcache
from tibrick.operators import contact
from tibrick.operators.rbsm import pair_operators
from tibrick.geometry.builder import (build_hex_circle, build_wall, build_wall_size, find_contacts,
                             wall_counts)
from tibrick.errors import InputError
from tibrick.geometry.lattice import touching

A = (0.03, 0.015, 0.02)


def brute_force_contacts(model):
    """Every pair tested with lattice.touching: {(a, b): pair operator}."""
    out = {}
    shapes = [model.shapes[s] for s in model.shape_id]
    for i in range(model.n_bodies):
        for j in range(i + 1, model.n_bodies):
            c = touching(shapes[i], model.x[i], shapes[j], model.x[j])
            if c is not None:
                out[(i, j)] = contact.pair_matrix(c, model.k, model.h, plane=True)
    return out


@pytest.mark.parametrize("pattern,edges", [("running_bond", "straight"), ("running_bond", "jagged"),
                                           ("stack_bond", "straight")])
def test_contacts_match_brute_force(pattern, edges):
    m = build_wall(pattern, 5, 4, a=A, edges=edges, fixed=dict(bottom=True))
    ref = brute_force_contacts(m)
    got = {(int(a), int(b)): t for a, b, t in zip(m.contact_a, m.contact_b, m.contact_type)}
    assert set(got) == set(ref)
    ops = pair_operators(m, m.k, m.h)
    for key, p in ref.items():
        np.testing.assert_allclose(ops[got[key]], p, rtol=1e-12, atol=1e-12 * np.abs(p).max())
    counts = np.bincount(np.concatenate([m.contact_a, m.contact_b]), minlength=m.n_bodies)
    assert np.array_equal(counts, (m.neighbours() >= 0).sum(axis=1))


def test_running_bond_straight_geometry():
    nx, ny = 6, 5
    m = build_wall("running_bond", nx, ny, a=A)
    n_even, n_odd = (ny + 1) // 2, ny // 2
    assert m.n_bodies == nx * n_even + (nx + 1) * n_odd
    half = m.shape_id == 1
    assert half.sum() == 2 * n_odd
    full_mass = 1850.0 * 8 * A[0] * A[1] * A[2]
    np.testing.assert_allclose(m.mass[~half], full_mass)
    np.testing.assert_allclose(m.mass[half], full_mass / 2)
    hx = A[0] / 2
    np.testing.assert_allclose(m.inertia[half], full_mass / 2 * (hx ** 2 + A[1] ** 2) / 3)
    np.testing.assert_allclose(m.half[half], [[hx, A[1], A[2]]] * int(half.sum()))
    # straight edges: every course spans the same width
    left = m.x[:, 0] - m.half[:, 0]
    right = m.x[:, 0] + m.half[:, 0]
    np.testing.assert_allclose(left.min(), left[m.edges["left"]], atol=1e-12)
    np.testing.assert_allclose(right.max(), right[m.edges["right"]], atol=1e-12)
    # mirror symmetric about x = 0, origin at the centre of the bounding box of centres
    np.testing.assert_allclose(m.x.min(axis=0) + m.x.max(axis=0), 0.0, atol=1e-12)
    mirrored = {tuple(np.round(p, 9)) for p in m.x * [-1, 1]}
    assert mirrored == {tuple(np.round(p, 9)) for p in m.x}
    # interior full blocks have 6 contacts, interior half blocks 3
    slots = m.contact_counts()
    course = m.meta["course"]
    inner = (course > 0) & (course < ny - 1)
    assert set(slots[inner & half]) == {3}
    edge_bodies = np.concatenate([m.edges["left"], m.edges["right"]])
    interior_full = inner & ~half & ~np.isin(np.arange(m.n_bodies), edge_bodies)
    assert set(slots[interior_full]) == {6}
    # a handful of operator types, however large the wall
    assert m.n_types <= 9


def test_jagged_and_stack_counts():
    m = build_wall("running_bond", 6, 5, a=A, edges="jagged")
    assert m.n_bodies == 30 and m.n_types <= 3 and len(m.shapes) == 1
    s = build_wall("stack_bond", 6, 5, a=A)
    assert s.n_bodies == 30 and s.n_types == 2
    assert s.n_contacts == 5 * 5 + 6 * 4
    assert s.contact_counts().max() == 4


def test_operator_table_does_not_grow():
    small = build_wall("running_bond", 8, 8, a=A)
    big = build_wall("running_bond", 120, 90, a=A)
    assert big.n_types == small.n_types
    assert pair_operators(big, 1.0, 0.0).shape == (big.n_types, 6, 6)
    assert big.neighbours().shape == (big.n_bodies, 6)


def test_fixed_edges():
    m = build_wall("running_bond", 5, 4, a=A, fixed=dict(bottom=True, left="fixed", top=False))
    course = m.meta["course"]
    assert m.fixed[course == 0].all()
    assert m.fixed[m.edges["left"]].all()
    assert not m.fixed[m.edges["top"]][1:].any()
    assert m.fixed.sum() == 5 + 3
    m2 = build_wall("stack_bond", 4, 4, a=A, fixed=("right",))
    assert m2.fixed.sum() == 4 and m2.fixed[m2.edges["right"]].all()


def test_nearest_and_center_body():
    m = build_wall("running_bond", 12, 7, a=A)          # middle course 3 is odd: a block on the axis
    c = m.center_body()
    np.testing.assert_allclose(m.x[c], 0.0, atol=1e-12)
    i = m.nearest_body(m.x[17] + [0.001, -0.002])
    assert i == 17
    # ties go to the lowest index
    e = build_wall("running_bond", 4, 3, a=A)
    assert e.nearest_body((0.0, 0.0)) == min(np.flatnonzero(np.isclose(np.hypot(*e.x.T),
                                                                        np.hypot(*e.x.T).min())))


def test_build_wall_size_thesis_counts():
    assert wall_counts(20.3, 13.0, A) == (338, 433)
    m = build_wall_size(0.6, 0.3, a=A)
    assert m.meta["nx"] == 10 and m.meta["ny"] == 10


def test_hex_circle():
    R, a = 3.0, 0.1
    m = build_hex_circle(R, a, density=1800.0, k=7e5, h=3e5)
    expect = math.pi * (R - a) ** 2 / (2 * math.sqrt(3) * a * a)
    assert abs(m.n_bodies / expect - 1) < 0.03
    assert np.hypot(*m.x.T).max() <= R - a + 1e-9
    np.testing.assert_allclose(m.x[m.center_body()], 0.0, atol=1e-12)
    d = m.x[m.contact_b] - m.x[m.contact_a]
    np.testing.assert_allclose(np.hypot(*d.T), 2 * a, rtol=1e-9)
    slots = m.contact_counts()
    assert slots.max() == 6 and m.n_types == 3
    assert set(np.flatnonzero(slots < 6)) == set(m.edges["rim"])
    np.testing.assert_allclose(m.mass, 1800.0 * 4 / 3 * math.pi * a ** 3)
    np.testing.assert_allclose(m.inertia, 0.4 * m.mass * a * a)


def test_find_contacts_empty_and_isolated():
    from tibrick.geometry.lattice import box

    x = np.array([[0.0, 0.0], [1.0, 0.0]])
    a, b, t, tc, on, ot = find_contacts(x, (box(0.1, 0.1, 0.1),), np.zeros(2, np.int32))
    assert len(a) == 0 and on.shape == (0, 6, 6)


@pytest.mark.parametrize("kwargs", [dict(nx=0), dict(ny=2.5), dict(pattern="herringbone"),
                                    dict(edges="ragged"), dict(a=(0.03, -0.01, 0.02)),
                                    dict(fixed=dict(middle=True)), dict(k=float("nan"))])
def test_bad_input(kwargs):
    args = dict(pattern="running_bond", nx=3, ny=3)
    args.update(kwargs)
    with pytest.raises(InputError):
        build_wall(**args)


@pytest.mark.slow
def test_hex_circle_full_size_feasible():
    """Thesis ch. 3: 72 m domain of a = 0.1 m spheres: ~470k spheres."""
    import time

    t0 = time.perf_counter()
    m = build_hex_circle(72.0, 0.1)
    assert 4.6e5 < m.n_bodies < 4.8e5
    assert m.n_types == 3
    assert time.perf_counter() - t0 < 60


def test_contacts_kept_between_runs_are_the_searched_ones(tmp_path, monkeypatch):
    """find_contacts' disk cache: a second build loads what the first searched (the
    same contacts, types and operators), and another packing does not hit it."""
    import dataclasses

    from tibrick.geometry import builder as bld

    monkeypatch.setenv("TIBRICK_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(diskcache, "BODIES_MIN", 10)
    kw = dict(a=(0.03, 0.015, 0.02), density=1850.0, k=5.12e11, h=2.22e11)
    calls = []
    search = bld._search_contacts
    monkeypatch.setattr(bld, "_search_contacts", lambda *a: calls.append(1) or search(*a))
    m1 = bld.build_wall("running_bond", 12, 9, edges="straight", **kw)
    m2 = bld.build_wall("running_bond", 12, 9, edges="straight", **kw)
    assert len(calls) == 1 and len(list((tmp_path / "contacts").glob("*" + diskcache.ARRAYS_SUFFIX))) == 1
    for f in ("contact_a", "contact_b", "contact_type"):
        assert np.array_equal(getattr(m1, f), getattr(m2, f)) and getattr(m1, f).dtype == getattr(m2, f).dtype
    for c1, c2 in zip(m1.type_contacts, m2.type_contacts, strict=True):
        for fld in dataclasses.fields(c1):
            assert np.array_equal(np.asarray(getattr(c1, fld.name)), np.asarray(getattr(c2, fld.name)))
    bld.build_wall("running_bond", 12, 9, edges="jagged", **kw)
    bld.build_wall("stack_bond", 12, 9, **kw)
    assert len(calls) == 3


def _sorted_pairs(p):
    p = np.asarray(p, np.int64).reshape(-1, 2)
    return p[np.lexsort((p[:, 1], p[:, 0]))]


@pytest.mark.parametrize("n, reach, dup", [(0, 1.0, 0), (1, 1.0, 0), (2, 5.0, 0), (60, 0.2, 0), (2000, 0.04, 10),
                                           (3000, 0.0, 10), (500, 3.0, 0)])
def test_pairs_within_finds_what_the_kd_tree_finds(n, reach, dup):
    """The cell list (small packings) and scipy's k-d tree give the same pairs:
    random points, coincident ones, reach 0 and a reach wider than the cloud."""
    from scipy.spatial import cKDTree

    from tibrick.geometry.builder import pairs_within

    x = np.random.default_rng(n).random((n, 2)) * 2.0 - 0.5
    x[:dup] = x[0] if n else x[:dup]
    want = cKDTree(x).query_pairs(reach, output_type="ndarray") if n else np.zeros((0, 2))
    got = pairs_within(x, reach)
    assert got.dtype == np.int64 and np.all(got[:, 0] < got[:, 1])
    assert np.array_equal(_sorted_pairs(got), _sorted_pairs(want))


@pytest.mark.parametrize("pattern, edges", [("running_bond", "straight"), ("running_bond", "jagged"),
                                            ("stack_bond", "straight")])
def test_small_wall_contacts_by_cell_list_equal_the_kd_tree_ones(pattern, edges, monkeypatch):
    """A wall built with the cell list equals the one built with the k-d tree: the same
    contacts in the same order, types and operators (and spheres likewise)."""
    import dataclasses

    from tibrick.geometry import builder as bld

    def both(build):
        monkeypatch.setattr(bld, "KDTREE_MIN", 10**9)
        a = build()
        monkeypatch.setattr(bld, "KDTREE_MIN", 0)
        return a, build()

    for m1, m2 in (both(lambda: bld.build_wall(pattern, 13, 9, edges=edges)),
                   both(lambda: bld.build_hex_circle(8.0, 0.5))):
        for f in ("contact_a", "contact_b", "contact_type"):
            assert np.array_equal(getattr(m1, f), getattr(m2, f)) and getattr(m1, f).dtype == getattr(m2, f).dtype
        for c1, c2 in zip(m1.type_contacts, m2.type_contacts, strict=True):
            for fld in dataclasses.fields(c1):
                assert np.array_equal(np.asarray(getattr(c1, fld.name)), np.asarray(getattr(c2, fld.name)))


def test_pairs_within_fuzzed_against_the_kd_tree():
    """Random clouds (clustered, on a grid, coincident, huge or tiny coordinates)."""
    hypothesis = pytest.importorskip("hypothesis")
    from hypothesis import given, settings, strategies as st
    from scipy.spatial import cKDTree

    from tibrick.geometry.builder import pairs_within

    coords = st.one_of(st.floats(-10, 10), st.sampled_from([0.0, 0.5, 1.0, -1.0]), st.floats(1e6, 1e6 + 1))
    points = st.lists(st.tuples(coords, coords), max_size=60)

    @settings(max_examples=200, deadline=None, derandomize=True, database=None)
    @given(points, st.one_of(st.floats(1e-3, 5.0), st.sampled_from([0.0, 0.5, 1.0])))
    def check(pts, reach):
        x = np.array(pts, float).reshape(-1, 2)
        want = cKDTree(x).query_pairs(reach, output_type="ndarray") if len(x) else np.zeros((0, 2))
        got = {tuple(p) for p in pairs_within(x, reach).tolist()}
        want = {tuple(p) for p in np.asarray(want, np.int64).reshape(-1, 2).tolist()}
        for i, j in got ^ want:          # only a pair at the reach itself may fall either side of it
            assert abs(math.dist(x[i], x[j]) - reach) <= 1e-12 * max(reach, 1.0), (i, j, x[i], x[j])

    check()
    assert hypothesis


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 60), m=st.integers(0, 200), seed=st.integers(0, 2 ** 32 - 1))
def test_pair_slots_order_is_the_lexsort_of_body_then_other(n, m, seed):
    """pair_slots' one-key stable sort = np.lexsort((other, body)), ties by pair order."""
    from tibrick.geometry.model import pair_slots

    rng = np.random.default_rng(seed)
    a, b = rng.integers(0, n, m), rng.integers(0, n, m)
    body_, slot, order, width = pair_slots(n, a, b)
    body, other = np.concatenate([a, b]), np.concatenate([b, a])
    want = np.lexsort((other, body))
    np.testing.assert_array_equal(order, want)
    np.testing.assert_array_equal(body_, body[want])
    assert width == max(int(np.bincount(body, minlength=n).max()) if m else 0, 1)


@pytest.mark.parametrize("shape", [(1, 2), (7, 2), (146, 3)])
def test_column_range_is_min_and_max_over_axis_0(shape):
    from tibrick.geometry.model import column_range

    x = np.random.default_rng(1).standard_normal(shape)
    lo, hi = column_range(x)
    np.testing.assert_array_equal(lo, x.min(0))
    np.testing.assert_array_equal(hi, x.max(0))
