"""Periodic supercells: the exact discrete test against CFIS (issue 4)."""
import numpy as np
import pytest

from tibrick.sim import run as simulate
from tibrick.analysis.bloch import peak_frequency, verify_periodic, verlet_to_exact
from tibrick.geometry.lattice import box, sphere
from tibrick.geometry.box import allowed_wavevectors, build_box
from tibrick.scene import from_dict


def test_box_topology_matches_the_cell():
    for pattern, shp, ncon in (("running_bond", box(0.03, 0.015, 0.02), 3), ("stack_bond", box(0.03, 0.015, 0.02), 2),
                               ("hex_spheres", sphere(0.1), 3)):
        m = build_box(pattern, 6, 4, shp, 1800.0, 1.0, 1.0)
        assert m.n_contacts == ncon * 24                      # every body, every direction, wrapped
        assert (m.contact_counts() == 2 * ncon).all()
        free = build_box(pattern, 6, 4, shp, 1800.0, 1.0, 1.0, periodic=())
        assert free.n_contacts < m.n_contacts
        # the same contact geometry everywhere: the wrapped neighbour sits at the cell offset
        W, H = m.meta["period"]
        for c in range(m.n_contacts):
            d = m.x[m.contact_b[c]] - m.x[m.contact_a[c]]
            d = d - np.round(d / [W, H]) * [W, H]
            np.testing.assert_allclose(d, m.type_contacts[m.contact_type[c]].offset[:2], atol=1e-12)


def test_allowed_wavevectors_are_bloch_periodic():
    m = build_box("running_bond", 8, 6, box(0.03, 0.015, 0.02), 1850.0, 1.0, 1.0)
    W, H = m.meta["period"]
    xis = allowed_wavevectors(m)
    assert len(xis) == len({tuple(np.round(x, 9)) for x in xis})
    np.testing.assert_allclose(np.exp(1j * xis @ np.array([W, H]) * 0 + 1j * xis[:, 0] * W), 1, atol=1e-9)
    np.testing.assert_allclose(np.exp(1j * xis[:, 1] * H), 1, atol=1e-9)


def test_peak_frequency_and_verlet_correction():
    dt = 1e-3
    t = np.arange(4000) * dt
    for w in (60.0, 400.0, 1500.0):            # >= 30 periods in the record
        got, _ = peak_frequency(np.cos(w * t) + 0.3j * np.sin(w * t), dt)
        assert got == pytest.approx(w, rel=1e-5)
    # Verlet on x'' = -w^2 x oscillates at 2/dt asin(w dt / 2)
    w, dt = 1000.0, 1.5e-3
    num = 2 / dt * np.arcsin(w * dt / 2)
    assert verlet_to_exact(num, dt) == pytest.approx(w, rel=1e-12)


@pytest.mark.parametrize("wall,t_end", [({"pattern": "running_bond", "nx": 12, "ny": 12}, 0.02),
                                        ({"pattern": "hex_spheres", "shape": "rectangle", "nx": 12, "ny": 12}, 3.0)])
def test_periodic_supercell_matches_cfis(tmp_path, wall, t_end):
    sc = from_dict({"scene": {"name": "periodic"}, "wall": wall, "boundary": {"periodic": ["x", "y"]},
                    "excitation": [{"kind": "random", "amplitude": 1e-5, "seed": 1}],
                    "analysis": {"strips": ["horizontal"], "strip_width": 1, "every": 1},
                    "time": {"t_end": t_end, "dt": "auto", "dt_safety": 0.5},
                    "output": {"fields": ["umag"]}})
    simulate.run(sc, tmp_path, render=False)
    res = verify_periodic(tmp_path)
    assert res["model"] == "cfis" and all(r["omega_model"] == r["omega_cfis"] for r in res["modes"])
    assert res["n_wavevectors"] >= 20 and res["n_modes"] >= 60
    assert res["max_rel_err"] < 1e-6            # exact discrete test: measured 2.5e-8 (issue 9: was 5e-3)
    assert res["passed"]


def test_no_field_means_no_periodic_check(tmp_path):
    assert verify_periodic(tmp_path) is None
