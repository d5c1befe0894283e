"""Absorbing edges (issue 10): boundary.<edge> = "absorbing".

* reflection at normal incidence of a p-packet of ten brick lengths per wavelength
  (tibrick.sim.reflection, the measurement behind docs/boundaries.md): the
  default absorber (the graded layer of 20 bodies) sends back under 5 % of the
  amplitude, a free edge all of it;
* the energy the absorber takes is accounted (dissipated_absorbing): the balance
  closes after the pulse, RBSM and PDS, and the wall is nearly empty at the end;
* dt_crit accounts for the explicit damping; the keys are checked (exit 2).
"""
import numpy as np
import pytest

from tibrick.sim.reflection import measure
from tibrick.scene import SceneError, loads
from tibrick.sim.absorbing import coefficients
from tibrick.sim.system import System, from_scene, rbsm_terms

WALL = """
[scene]
method = "{method}"
[wall]
pattern = "running_bond"
nx = 30
ny = 60
[boundary]
bottom = "absorbing"
top = "absorbing"
left = "absorbing"
right = "absorbing"
{extra}
[[excitation]]
kind = "pulse"
at = "center"
dof = "u2"
amplitude = 0.001
omega = 8.0e4
[time]
t_end = 1.2e-3
[output]
dir = "runs/x"
snapshots = []
every = 5
"""


def test_p_normal_incidence_reflection():
    cache = {}                                   # the damped edge's dt first: both share one reference
    layer = measure("p", 0.0, "absorbing", cache=cache, every=2)
    free = measure("p", 0.0, "free", cache=cache, every=2, dt=layer["dt"])
    assert len(cache) == 1
    assert free["wavelength"] == pytest.approx(0.6)           # ten 60 mm bricks
    assert 0.95 < free["amplitude"] < 1.05 and 0.95 < free["energy"] < 1.05
    assert layer["amplitude"] < 0.05 and layer["energy"] < 0.05 ** 2
    assert layer["absorber"] == "layer" and layer["layer"] == 20


def _balance(method, dt=None):
    from tibrick.sim.run import run as simulate

    text = WALL.format(method=method, extra='absorber = "layer"\nlayer = 6')
    if dt is not None:
        text = text.replace("t_end = 1.2e-3", f"t_end = 1.2e-3\ndt = {dt!r}")
    r = simulate(loads(text, source="a.toml"), write=False, render=False)
    e = r.energy
    after = e["t"] >= r.summary["pulse_end"]
    bal = e["total"][after] + e["dissipated"][after]
    return r, e, float(np.ptp(bal) / bal[0]), bal[0]


@pytest.mark.parametrize("method", ["rbsm", "pds"])
def test_energy_balance_and_absorption(method):
    r, e, drift, e_in = _balance(method)
    # the balance (mechanical + dissipated) closes once the source is still: 0.7 % of the energy
    # at 0.9 dt_crit with the layer's strong damping (O(dt^2), below)
    assert e_in > 0 and drift < 1.5e-2
    assert e["total"][-1] < 0.05 * e["total"].max()              # the waves have left through the edges
    assert r.summary["dissipated"]["absorbing"] == pytest.approx(e["dissipated"][-1], rel=1e-9)
    assert r.summary["dissipated"]["absorbing"] > 0.9 * e_in


@pytest.mark.slow
def test_energy_balance_is_second_order():
    r, _, drift, _ = _balance("rbsm")
    _, _, drift2, _ = _balance("rbsm", dt=0.5 * r.summary["dt"])
    assert 3.0 < drift / drift2 < 5.0                             # measured 3.9 (0.67 % -> 0.17 %)


def test_dt_crit_and_coefficients():
    s = loads(WALL.format(method="rbsm", extra='absorber = "viscous"'), source="a.toml")
    setup = from_scene(s)
    m, lm = setup.model, setup.lattice
    bare = System(m, rbsm_terms(m)).dt_crit()
    damped = setup.system.dt_crit()
    assert damped < bare                                          # the explicit dashpots lower it
    c = coefficients(m, lm, ("left",), "viscous")
    b = m.edge_bodies("left")
    sp = lm.speeds_by_polarisation([0.0])
    area = 2 * m.half[b, 1] * 2 * m.half[b, 2]
    assert np.allclose(c[b, 0], lm.rho_eff * sp["p"][0] * area)   # c_n = rho c_p A
    assert np.allclose(c[b, 1], lm.rho_eff * sp["s"][0] * area)   # c_t = rho c_s A
    assert np.count_nonzero(c.any(1)) == len(b)


@pytest.mark.parametrize("extra, key, words", [
    ('absorber = "sponge"', "boundary.absorber", '"layer", "viscous"'),
    ('absorber = "viscous"\nlayer = 5', "boundary.layer", "only used with"),
    ("layer = 0", "boundary.layer", "positive integer"),
    ("layer = 16", "boundary.layer", "at most half"),
])
def test_keys_refused(extra, key, words):
    with pytest.raises(SceneError) as e:
        loads(WALL.format(method="rbsm", extra=extra), source="a.toml")
    assert key in str(e.value) and words in str(e.value) and "\n" not in str(e.value)


def test_keys_need_an_absorbing_edge_and_a_brick_wall():
    plain = WALL.format(method="rbsm", extra="").replace('"absorbing"', '"free"')
    with pytest.raises(SceneError, match="boundary.absorber.*only used with an absorbing edge"):
        loads(plain.replace("[boundary]", '[boundary]\nabsorber = "layer"'), source="a.toml")
    with pytest.raises(SceneError, match="boundary.left.*absorbing edges are for brick walls"):
        loads('[wall]\npattern = "hex_spheres"\nshape = "rectangle"\nnx = 10\nny = 10\n'
              '[boundary]\nleft = "absorbing"\n[time]\nt_end = 1e-3\n', source="a.toml")
    s = loads(WALL.format(method="rbsm", extra=""), source="a.toml")
    assert s.boundary.absorber == "layer" and s.boundary.layer == 7      # a quarter of nx = 30
    s = loads(WALL.format(method="rbsm", extra="").replace("nx = 30\nny = 60", "nx = 100\nny = 100"),
              source="a.toml")
    assert s.boundary.layer == 20
