"""Tests that bite (issue 9, item 6): the values in a run directory, not only its headers.

* the pulse against thesis Eq. 3.30, written here independently: peak A at
  t = 4 pi / (3 w), trough -A at 8 pi / (3 w), zero with zero velocity and
  acceleration at both ends;
* two bricks side by side, the left one driven in u1: its probe is f(t) to round-off, the
  right one obeys m u'' = -k A (u - f(t)) (solved here by scipy to 1e-11), its
  acceleration column is k A (f - u) / m, energy.csv's potential is 1/2 k A (u - f)^2
  of the probe values, and each snapshot's kinetic and potential energies, computed
  with numpy from its u, v, the model's masses and the scipy K, match energy.csv;
  probes.csv, energy.csv and the snapshots read back equal to what the run returned;
* a scene with [damping] end to end, through ``simulate.run`` and through the
  command line (``--precision f32``): every mechanism dissipates, the centred balance
  total + dissipated closes, and the f32 run follows the f64 one within f32's
  round-off;
* stack bond and jagged running bond walls simulated: the energy is conserved after
  the pulse, the stack bond wall is mirror symmetric, energies match numpy.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tibrick import rundir
from tibrick.operators import assemble
from tibrick.scene import from_dict
from tibrick.sim import run as simulate
from tibrick.sim.excite import PULSE_SCALE, pulse, pulse_duration, pulse_velocity

A1, A2, A3, RHO, K, H = 0.03, 0.015, 0.02, 1850.0, 5.12e11, 2.22e11


def eq330(t, amplitude, omega):
    """Thesis Eq. 3.30 typed in: 4/(3 sqrt 3) A (sin(w t/2) - sin(w t)/2), 0 <= t <= 4 pi/w (zero outside)."""
    t = np.asarray(t, float)
    on = (t >= 0) & (t <= 4 * np.pi / omega)
    return np.where(on, 4 / (3 * np.sqrt(3)) * amplitude * (np.sin(omega * t / 2) - 0.5 * np.sin(omega * t)), 0.0)


# ---------------------------------------------------------------------------- the pulse

@pytest.mark.parametrize("amplitude,omega", [(0.002, 4.0e4), (0.035, 1088.0), (-1e-4, 62.8)])
def test_pulse_is_eq_3_30(amplitude, omega):
    T = 4 * np.pi / omega
    assert pulse_duration(omega) == pytest.approx(T, rel=1e-15)
    assert PULSE_SCALE == pytest.approx(4 / (3 * math.sqrt(3)), rel=1e-15)
    t = np.linspace(-0.2 * T, 1.2 * T, 14001)
    np.testing.assert_allclose(pulse(t, amplitude, omega), eq330(t, amplitude, omega), rtol=0,
                               atol=1e-15 * abs(amplitude))
    # the peak: f = A at t = 4 pi / (3 w) (where cos(w t / 2) = cos(w t)), and nowhere more
    tp = 4 * np.pi / (3 * omega)
    assert pulse(tp, amplitude, omega) == pytest.approx(amplitude, rel=1e-14)
    assert np.abs(pulse(t, amplitude, omega)).max() <= abs(amplitude) * (1 + 1e-14)
    assert pulse_velocity(tp, amplitude, omega) == pytest.approx(0.0, abs=1e-12 * abs(amplitude) * omega)
    # a full cycle: antisymmetric about T / 2, f(T - t) = -f(t), so the trough -A is at 8 pi / (3 w)
    ts = np.linspace(0, T, 1001)
    np.testing.assert_allclose(pulse(T - ts, amplitude, omega), -pulse(ts, amplitude, omega), rtol=0,
                               atol=1e-12 * abs(amplitude))
    assert pulse(2 * tp, amplitude, omega) == pytest.approx(-amplitude, rel=1e-12)
    # zero and smooth at both ends: f, f' and f'' vanish at t = 0 and t = 4 pi / w (C2 pulse)
    for te in (0.0, T):
        assert pulse(te, amplitude, omega) == pytest.approx(0.0, abs=1e-14 * abs(amplitude))
        assert pulse_velocity(te, amplitude, omega) == pytest.approx(0.0, abs=1e-13 * abs(amplitude) * omega)
        h = 1e-4 / omega
        f2 = (pulse(te + h, amplitude, omega) - 2 * pulse(te, amplitude, omega) + pulse(te - h, amplitude, omega)) / h**2
        assert abs(f2) < 1e-3 * abs(amplitude) * omega ** 2     # third derivative 3/8 w^3 A c: f'' ~ h there
    # f' is the derivative of f (central differences inside the pulse)
    ti = np.linspace(0.01 * T, 0.99 * T, 301)
    h = 1e-6 * T
    fd = (pulse(ti + h, amplitude, omega) - pulse(ti - h, amplitude, omega)) / (2 * h)
    np.testing.assert_allclose(pulse_velocity(ti, amplitude, omega), fd, rtol=0, atol=1e-7 * abs(amplitude) * omega)


# ---------------------------------------------------------------------------- two bricks, known values

OMEGA_P, AMP, DT, T_END, EVERY = 2.0e4, 1e-4, 2e-7, 8e-4, 4


@pytest.fixture(scope="module")
def two_bricks(tmp_path_factory):
    out = tmp_path_factory.mktemp("two")
    sc = from_dict({
        "scene": {"name": "two-bricks"},
        "wall": {"pattern": "running_bond", "nx": 2, "ny": 1},
        "excitation": [{"kind": "pulse", "at": [-A1, 0.0], "dof": "u1", "amplitude": AMP, "omega": OMEGA_P}],
        "time": {"t_end": T_END, "dt": DT},
        "output": {"every": EVERY, "snapshots": [3e-4, T_END], "fields": [],
                   "probe": [{"name": "L", "at": [-A1, 0.0]}, {"name": "R", "at": [A1, 0.0]}]},
    })
    return simulate.run(sc, out, render=False)


def test_two_bricks_probes_hold_the_analytic_values(two_bricks):
    res = two_bricks
    m = res.model
    assert m.n_bodies == 2 and m.n_contacts == 1
    t = res.probe_t
    assert len(t) == round(T_END / DT) // EVERY + 1
    np.testing.assert_allclose(t, np.arange(len(t)) * EVERY * DT, rtol=0, atol=1e-9 * DT)
    # the driven brick: u1 = f(t) of Eq. 3.30 to round-off, the rest at rest
    L, R = res.probes["L"], res.probes["R"]
    np.testing.assert_allclose(L[:, 0], eq330(t, AMP, OMEGA_P), rtol=0, atol=1e-12 * AMP)
    np.testing.assert_allclose(L[:, 1:], 0.0, atol=1e-15 * AMP)
    # the other: m u'' + k A u = k A f(t), at rest at t = 0 (one normal face, no rotation)
    mass, ka = RHO * 8 * A1 * A2 * A3, K * (2 * A2) * (2 * A3)
    assert m.mass[1] == pytest.approx(mass, rel=1e-12)
    w0 = math.sqrt(ka / mass)
    sol = solve_ivp(lambda s, y: [y[1], w0 ** 2 * (eq330(s, AMP, OMEGA_P) - y[0])], (0, T_END), [0.0, 0.0],
                    t_eval=t, rtol=1e-11, atol=1e-14 * AMP, method="DOP853", max_step=0.01 / w0)
    # velocity Verlet's error is O((w0 dt)^2) of the amplitude (1.8e-4 here; measured 3.4e-6: the slow
    # pulse, w / w0 = 0.3, is followed nearly statically)
    tol = (w0 * DT) ** 2 * AMP
    err = np.abs(R[:, 0] - sol.y[0]).max()
    print(f"\nVALUES two bricks: max |u - u_scipy| / A = {err / AMP:.3g} (tol {tol / AMP:.3g})")
    assert err < tol, (err, tol)
    assert np.abs(R[:, 0]).max() > 0.3 * AMP                      # it moved: the test has something to see
    np.testing.assert_allclose(R[:, 1:], 0.0, atol=1e-15 * AMP)
    # accelerations: a_n = M^-1 f(u_n) of the free brick, the second difference of f on the driven one
    aL, aR = res.probe_accel["L"], res.probe_accel["R"]
    np.testing.assert_allclose(aR[:, 0], w0 ** 2 * (L[:, 0] - R[:, 0]), rtol=1e-9, atol=1e-9 * w0 ** 2 * AMP)
    f2 = (eq330(t + DT, AMP, OMEGA_P) - 2 * eq330(t, AMP, OMEGA_P) + eq330(t - DT, AMP, OMEGA_P)) / DT ** 2
    np.testing.assert_allclose(aL[1:, 0], f2[1:], rtol=0, atol=1e-6 * AMP * OMEGA_P ** 2)
    # energy.csv's potential is the spring's 1/2 k A (uR - uL)^2 of the probe values, at every step
    e = res.energy
    np.testing.assert_allclose(e["t"], t, atol=1e-9 * DT)
    np.testing.assert_allclose(e["potential"], 0.5 * ka * (R[:, 0] - L[:, 0]) ** 2, rtol=1e-9,
                               atol=1e-12 * e["potential"].max())
    np.testing.assert_allclose(e["total"], e["kinetic_u"] + e["kinetic_theta"] + e["potential"], rtol=1e-12)
    assert (e["kinetic_theta"] == 0).all() and (e["dissipated"] == 0).all()


def test_two_bricks_snapshots_and_files_hold_the_values(two_bricks):
    res = two_bricks
    m, out = res.model, res.out_dir
    Kmat = assemble.stiffness_matrix(m)
    M = m.mass_vector()
    e = res.energy
    assert sorted(res.snapshots) == pytest.approx([3e-4, T_END])
    for ts, snap in res.snapshots.items():
        row = int(np.argmin(np.abs(e["t"] - ts)))
        u, v = snap["u"].reshape(-1), snap["v"].reshape(-1)
        # numpy from the snapshot: 1/2 v.M.v and 1/2 u.K.u (scipy K), against energy.csv
        assert 0.5 * (v * M * v).sum() == pytest.approx(e["kinetic_u"][row] + e["kinetic_theta"][row], rel=1e-10)
        assert 0.5 * u @ (Kmat @ u) == pytest.approx(e["potential"][row], rel=1e-10)
        # the driven brick: u = f, v = f'
        assert snap["u"][0, 0] == pytest.approx(float(eq330(ts, AMP, OMEGA_P)), abs=1e-12 * AMP)
        assert snap["v"][0, 0] == pytest.approx(pulse_velocity(ts, AMP, OMEGA_P), abs=1e-9 * AMP * OMEGA_P)
        # the snapshot file holds the same arrays
        back = rundir.read_snapshot(dict((round(t, 12), p) for t, p in rundir.list_snapshots(out))[round(ts, 12)])
        np.testing.assert_array_equal(back["u"], snap["u"])
        np.testing.assert_array_equal(back["v"], snap["v"])
        np.testing.assert_array_equal(back["x"], m.x)
    # after the pulse the pair is conservative: kinetic + potential constant to Verlet's O(dt^2)
    after = e["t"] > pulse_duration(OMEGA_P) + DT
    tot = e["total"][after]
    assert np.abs(tot / tot[0] - 1).max() < 1e-4
    # probes.csv and energy.csv read back to their printed precision
    t, probes, accel = rundir.read_probes(out, accelerations=True)
    np.testing.assert_allclose(t, res.probe_t, rtol=1e-9)
    for name in ("L", "R"):
        np.testing.assert_allclose(probes[name], res.probes[name], rtol=1e-9, atol=1e-9 * AMP)
        np.testing.assert_allclose(accel[name], res.probe_accel[name], rtol=1e-9, atol=1e-6)
    eb = rundir.read_energy(out)
    for c in ("kinetic_u", "potential", "total"):
        np.testing.assert_allclose(eb[c], e[c], rtol=1e-9, atol=1e-12 * e["total"].max())
    s = rundir.read_summary(out)
    assert s["energy_final"] == pytest.approx(e["total"][-1], rel=1e-12)
    assert s["energy_max_rel_drift"] == pytest.approx(np.abs(tot / tot[0] - 1).max(), rel=0.05, abs=1e-12)


# ---------------------------------------------------------------------------- [damping] end to end

DAMPED = {
    "scene": {"name": "damped"},
    "wall": {"pattern": "running_bond", "nx": 6, "ny": 6},
    "excitation": [{"kind": "pulse", "at": "center", "dof": "u2", "amplitude": 1e-5, "omega": 4.0e4}],
    "damping": {"rotational_zeta": 0.05, "mortar_d": 9.1e6, "mortar_dbar": 2.1e5},
    "time": {"t_end": 1.2e-3, "dt": "auto", "dt_safety": 0.1},
    "output": {"every": 5, "snapshots": [1.2e-3], "fields": [],
               "probe": [{"name": "P", "at": [0.0, 0.06]}]},
}


@pytest.fixture(scope="module")
def damped(tmp_path_factory):
    out = tmp_path_factory.mktemp("damped")
    return simulate.run(from_dict(DAMPED), out, render=False)


def test_damping_end_to_end_dissipates_and_balances(damped):
    res = damped
    s, e = res.summary, res.energy
    d = s["dissipated"]
    assert d["rotational"] > 0 and d["dashpot"] > 0 and d["chat"] == 0.0
    assert d["rotational"] + d["dashpot"] == pytest.approx(e["dissipated"][-1], rel=1e-12)
    assert (np.diff(e["dissipated"]) >= -1e-15 * e["dissipated"].max()).all()     # never gives energy back
    after = e["t"] >= s["pulse_end"]
    bal = (e["total"] + e["dissipated"])[after]
    # the damping is felt: the wall loses a good part of what it held at the end of the pulse
    assert e["total"][-1] < 0.7 * e["total"][after][0]
    # the centred balance closes to O(dt^2): measured 1.7e-6 at dt = dt_crit / 10 (1.9e-3 before the
    # integrator counted the held pulse DOF's dissipation at its real velocity, see test_hard_cases)
    print(f"\nVALUES damping: balance error {np.abs(bal / bal[0] - 1).max():.3g}, dissipated {d}")
    assert np.abs(bal / bal[0] - 1).max() < 1e-5
    assert s["energy_max_rel_drift"] < 1e-5
    # the snapshot's energies by numpy
    snap = next(iter(res.snapshots.values()))
    u, v = snap["u"].reshape(-1), snap["v"].reshape(-1)
    Kmat = assemble.stiffness_matrix(res.model)
    assert 0.5 * u @ (Kmat @ u) == pytest.approx(e["potential"][-1], rel=1e-10)
    assert 0.5 * (v * res.model.mass_vector() * v).sum() == pytest.approx(
        e["kinetic_u"][-1] + e["kinetic_theta"][-1], rel=1e-10)


def test_damping_and_f32_through_the_command_line(damped, tmp_path):
    """The same damped scene by ``tibrick run --precision f32 --json``: exit 0, stdout is the
    JSON, and the f32 run follows the f64 one within f32's round-off."""
    f = tmp_path / "damped.toml"
    from tibrick.scene import from_dict as fd
    f.write_text(fd(DAMPED).to_toml())
    r = subprocess.run([sys.executable, "-m", "tibrick", "run", str(f), "--out", str(tmp_path / "out"),
                        "--precision", "f32", "--quiet", "--json"], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": os.getcwd()})
    assert r.returncode == 0, r.stderr
    s32 = json.loads(r.stdout)
    s64 = damped.summary
    assert s32["precision"] == "f32" and s64["precision"] == "f64"
    assert s32["n_steps"] == s64["n_steps"] and s32["dt"] == pytest.approx(s64["dt"], rel=1e-12)
    n = s64["n_steps"]
    eps32 = float(np.finfo(np.float32).eps)
    # round-off: eps32 per step, grown at most linearly over n steps (a bound, not the measured 1e-6)
    tol = eps32 * n
    for k in ("rotational", "dashpot"):
        assert s32["dissipated"][k] == pytest.approx(s64["dissipated"][k], rel=tol)
    assert s32["energy_final"] == pytest.approx(s64["energy_final"], rel=tol)
    assert s32["energy_max_rel_drift"] < 1e-3
    t, p32 = rundir.read_probes(tmp_path / "out")
    p64 = damped.probes["P"]
    np.testing.assert_allclose(t, damped.probe_t, rtol=1e-9)
    scale = np.abs(p64).max()                   # one scale: u1 and theta3 there are zero but for round-off
    print(f"\nVALUES f32 CLI: max |p32 - p64| / max |p64| = {np.abs(p32['P'] - p64).max() / scale:.3g} "
          f"(tol {tol:.3g}); dissipated f32/f64 - 1 = "
          f"{s32['dissipated']['dashpot'] / s64['dissipated']['dashpot'] - 1:.3g}")
    assert scale > 0 and np.abs(p32["P"] - p64).max() <= tol * scale
    e32 = rundir.read_energy(tmp_path / "out")
    np.testing.assert_allclose(e32["dissipated"], damped.energy["dissipated"], rtol=tol,
                               atol=tol * damped.energy["dissipated"].max())


# ---------------------------------------------------------------------------- stack bond, jagged

def _short(pattern, nx, ny, edges="straight"):
    return from_dict({
        "scene": {"name": f"{pattern}-{edges}"},
        "wall": {"pattern": pattern, "nx": nx, "ny": ny, "edges": edges},
        "excitation": [{"kind": "pulse", "at": "center", "dof": "u2", "amplitude": 1e-4, "omega": 8.0e4}],
        "time": {"t_end": 6e-4, "dt": "auto", "dt_safety": 0.3},
        "output": {"every": 2, "snapshots": [6e-4], "fields": []},
    })


@pytest.mark.parametrize("pattern,nx,ny,edges", [("stack_bond", 9, 9, "straight"),
                                                 ("running_bond", 9, 8, "jagged")])
def test_stack_bond_and_jagged_walls_run(tmp_path, pattern, nx, ny, edges):
    res = simulate.run(_short(pattern, nx, ny, edges), tmp_path, render=False)
    m, e, s = res.model, res.energy, res.summary
    assert m.n_bodies == nx * ny and np.allclose(m.half[:, 0], A1)        # full blocks only
    # bounded by Verlet's O(dt^2) shadow-energy error at dt = 0.3 dt_crit: measured 2.8e-3 (stack), 1.0e-3
    assert s["energy_max_rel_drift"] is not None and s["energy_max_rel_drift"] < 5e-3
    after = e["t"] >= s["pulse_end"]
    assert e["total"][after][0] > 0
    snap = next(iter(res.snapshots.values()))
    u, v = snap["u"], snap["v"]
    assert np.isfinite(u).all() and np.abs(u).max() > 0
    Kmat = assemble.stiffness_matrix(m)
    q = u.reshape(-1)
    assert 0.5 * q @ (Kmat @ q) == pytest.approx(e["potential"][-1], rel=1e-10)
    # momentum: the driven body is held after the pulse, so the wall's total P2 is not conserved, but
    # the walls' motion reached beyond the source: every course moved
    rows = np.rint((m.x[:, 1] - m.x[:, 1].min()) / (2 * A2)).astype(int)
    assert all(np.abs(u[rows == r]).max() > 0 for r in range(ny))
    if pattern == "stack_bond":
        # x -> -x mirror symmetry of a vertical pulse at the centre of a 9 x 9 stack bond wall
        key = {(round(a, 9), round(b, 9)): i for i, (a, b) in enumerate(m.x)}
        j = np.array([key[(round(-a, 9) + 0.0, round(b, 9))] for a, b in m.x])
        sc = np.abs(u).max(0)
        np.testing.assert_allclose(u[:, 0], -u[j, 0], atol=1e-10 * sc[0])
        np.testing.assert_allclose(u[:, 1], u[j, 1], atol=1e-10 * sc[1])
        np.testing.assert_allclose(u[:, 2], -u[j, 2], atol=1e-10 * sc[2])
        # stack bond has no bond overlap: a course is a row of aligned blocks, columns are aligned too
        assert len(np.unique(np.round(m.x[:, 0], 9))) == nx
    else:
        # jagged: odd courses stick out by a1 on the right, no half blocks
        xs = m.x[:, 0]
        assert xs[rows % 2 == 1].max() == pytest.approx(xs[rows % 2 == 0].max() + A1)
