"""Ground motion at the base (issue 10, item 1): ``[[excitation]] kind = "ground"``.

Acceptance (docs/ground.md):

* a wall driven by a base acceleration much slower than its first mode moves
  rigidly with the base (total frame), relative error < 1%;
* a harmonic record at the first eigenfrequency (eigsh of the fixed-base K, M of the
  scene's method) grows the first modal coordinate of the relative response as the
  undamped modal solution -Gamma A / (2 w^2) (sin w t - w t cos w t) predicts, within
  2% of its envelope over 5 cycles;
* the energy input from the base, energy.csv's ``work_base``, equals the work of the
  base reactions sum_b R_b . v_g dt computed independently from the snapshots with
  the scipy K and C (and the balance E - E0 + dissipated = work_base closes);
* every new key is checked: bad values and bad records exit 2 with one line.

RBSM and PDS; a small wall (8 x 12 bricks) so that the file runs in well under a minute.
"""
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from tibrick.errors import InputError
from tibrick.ground import GroundMotion, read_record
from tibrick.scene import load, loads

NX, NY = 8, 12


def write_record(path, t, a1, a2=None):
    a2 = np.zeros_like(t) if a2 is None else a2
    with open(path, "w") as fh:
        fh.write("t,a1,a2\n")
        fh.writelines(",".join(f"{v:.17g}" for v in row) + "\n" for row in zip(t, a1, a2))
    return path


def scene_text(record="rec.csv", method="rbsm", t_end=0.01, snapshots=(), frame="relative", dof="both",
               damping="", extra_exc="", every=10, boundary='bottom = "fixed"\n', precision="f64", ground=True):
    snaps = "[" + ", ".join(repr(float(s)) for s in snapshots) + "]"
    exc = (f'[[excitation]]\nkind = "ground"\nedge = "bottom"\nrecord = "{record}"\ndof = "{dof}"\n{extra_exc}'
           if ground else "")
    return (f'[scene]\nname = "ground-test"\nmethod = "{method}"\nprecision = "{precision}"\n'
            f'[wall]\npattern = "running_bond"\nnx = {NX}\nny = {NY}\n'
            f'[boundary]\n{boundary}'
            f'{exc}[damping]\n{damping}'
            f'[time]\nt_end = {t_end!r}\n'
            f'[output]\nevery = {every}\nsnapshots = {snaps}\n{"fields = []" if len(snapshots) else ""}\n'
            f'frame = "{frame}"\n')


def make_scene(tmp_path, t, a1, a2=None, **kw):
    write_record(tmp_path / "rec.csv", t, a1, a2)
    path = tmp_path / "scene.toml"
    path.write_text(scene_text(**kw))
    return load(path)


_MODES = {}


def first_mode(method):
    """(omega_1, phi (3N,), M diag (3N,), the setup) of the fixed-base wall, by eigsh."""
    if method in _MODES:
        return _MODES[method]
    from tibrick.sim.system import from_scene

    setup = from_scene(loads(scene_text(method=method, ground=False)))
    m = setup.model
    K = setup.system.stiffness_matrix()
    M = m.mass_vector()
    free = m.free_dofs()
    w2, v = eigsh(K[free][:, free].tocsc(), k=3, M=sp.diags(M[free]).tocsc(), sigma=0, which="LM")
    k = int(np.argmin(w2))
    phi = np.zeros(m.n_dof)
    phi[free] = v[:, k]
    _MODES[method] = (math.sqrt(w2[k]), phi, M, setup)
    return _MODES[method]


def run(scene):
    from tibrick.sim import run as simulate

    return simulate.run(scene, write=False, render=False)


# ---------------------------------------------------------------------------- the record
def test_record_integrals_exact_for_piecewise_linear(tmp_path):
    """u_g, v_g are the exact integrals of the piecewise-linear acceleration."""
    t = np.array([0.0, 0.1, 0.25, 0.4])
    a = np.array([[0.0, 1.0], [2.0, 1.0], [-1.0, 1.0], [0.5, 1.0]])
    g = GroundMotion(t, a, scale=2.0)
    s = np.linspace(0, 0.4, 4001)
    ug, vg, ag = g.motion(s)
    acc = 2.0 * np.column_stack([np.interp(s, t, a[:, 0]), np.interp(s, t, a[:, 1])])
    assert np.allclose(ag, acc)
    h = s[1] - s[0]
    v_num = np.concatenate([[np.zeros(2)], np.cumsum(0.5 * h * (acc[1:] + acc[:-1]), 0)])
    assert np.allclose(vg, v_num, atol=1e-12)
    u_num = np.concatenate([[np.zeros(2)], np.cumsum(0.5 * h * (vg[1:] + vg[:-1]), 0)])
    assert np.allclose(ug, u_num, atol=1e-7 * np.abs(ug).max())
    assert np.allclose(ug[:, 1], s ** 2)          # a2 = 2 constant: u = t^2
    only = GroundMotion(t, a, dof="a1")
    assert np.all(only.motion(s)[2][:, 1] == 0)


@pytest.mark.parametrize("method,damping", [("rbsm", "mortar_d = 2e6\nmortar_dbar = 1e6\n"), ("pds", ""),
                                            ("pds", "omega0_ratio = 0.4\n")])
def test_rigid_translation_strains_nothing(method, damping):
    """The relative formulation needs K r = 0 and C r = 0 (docs/ground.md): every method's
    stiffness and damping leave a rigid translation of the whole wall alone."""
    from tibrick.sim.system import from_scene

    s = from_scene(loads(scene_text(method=method, damping=damping, ground=False))).system
    K, C = s.stiffness_matrix(), s.damping_matrix()
    for k in (0, 1):
        r = np.zeros(K.shape[0])
        r[k::3] = 1.0
        assert abs(K @ r).max() < 1e-14 * abs(K).max()
        if C.nnz:
            assert abs(C @ r).max() < 1e-14 * abs(C).max()


# ---------------------------------------------------------------------------- (a) rigid
@pytest.mark.parametrize("method,precision", [("rbsm", "f64"), ("pds", "f32")])
def test_slow_base_motion_is_rigid(tmp_path, method, precision):
    """Omega = omega_1 / 40: the total displacement of every body is u_g within 1%."""
    w1 = first_mode(method)[0]
    om = w1 / 40.0
    T = 2 * math.pi / om
    t = np.linspace(0.0, T, 801)
    A1, A2 = 3.0, 1.5
    sc = make_scene(tmp_path, t, A1 * np.sin(om * t), A2 * np.sin(om * t), method=method, t_end=T,
                    snapshots=np.linspace(T / 8, T, 8), frame="total", every=50, precision=precision)
    res = run(sc)
    g = GroundMotion.from_file(tmp_path / "rec.csv")
    ug_max = np.abs(g.displacement(t)).max(0)
    worst = 0.0
    for ts, s in res.snapshots.items():
        ug = g.displacement(ts)
        err = np.abs(s["u"][:, :2] - ug).max(0) / ug_max
        worst = max(worst, float(err.max()))
        base = res.model.fixed
        assert np.allclose(s["u"][base, :2], ug, rtol=0, atol=1e-12 * ug_max.max())
        assert np.allclose(s["v"][base, :2], g.velocity(ts), rtol=0, atol=1e-9 * np.abs(g.velocity(t)).max())
        print(f"{method} {precision} t = {ts:.4g} s: max |u - u_g| / max |u_g| = {err}")
    assert worst < 0.01, worst
    assert worst > 0.0                                # the wall does deform a little
    # the probes-free run's balance: E - E0 + dissipated = work_base
    assert res.summary["energy_max_rel_drift"] < (1e-3 if precision == "f64" else 1e-2)


# ---------------------------------------------------------------------------- (b) resonance
@pytest.mark.parametrize("method", ["rbsm", "pds"])
def test_resonant_record_grows_as_the_modal_solution(tmp_path, method):
    """a_g = A sin(w1 t) in a1: q1(t) = -Gamma A / (2 w1^2) (sin w1 t - w1 t cos w1 t)."""
    w1, phi, M, _ = first_mode(method)
    T1 = 2 * math.pi / w1
    t_end = 5 * T1
    t = np.linspace(0.0, t_end * 1.01, 1201)
    A = 2.0
    snaps = np.linspace(T1 / 40, t_end, 200)
    sc = make_scene(tmp_path, t, A * np.sin(w1 * t), method=method, t_end=t_end, snapshots=snaps,
                    frame="relative", dof="a1", every=100)
    res = run(sc)
    r = np.zeros_like(phi)
    r[0::3] = 1.0
    mphi = phi @ (M * phi)
    gamma = (phi @ (M * r)) / mphi
    ts = np.array(sorted(res.snapshots))
    q = np.array([phi @ (M * res.snapshots[s]["u"].ravel()) / mphi for s in ts])
    q_an = -gamma * A / (2 * w1 ** 2) * (np.sin(w1 * ts) - w1 * ts * np.cos(w1 * ts))
    env = gamma * A * ts / (2 * w1)                   # the envelope |q| -> Gamma A t / (2 w)
    assert abs(gamma) > 0.5
    err = np.abs(q - q_an) / np.abs(env[-1])
    print(f"{method}: f1 = {w1 / 2 / math.pi:.5g} Hz, Gamma = {gamma:.5g}, max |q - q_modal| / envelope = "
          f"{err.max():.3g}")
    assert err.max() < 0.02, err.max()
    # the envelope per cycle: the peak of |q| in each of the 5 cycles against the modal one
    for k in range(5):
        on = (ts > k * T1) & (ts <= (k + 1) * T1)
        assert abs(np.abs(q[on]).max() / np.abs(q_an[on]).max() - 1) < 0.02
    assert abs(q[-1]) > 4 * abs(q[np.searchsorted(ts, T1) - 1])   # it grows


# ---------------------------------------------------------------------------- (c) energy
@pytest.mark.parametrize("method,damping", [("rbsm", "mortar_d = 2e6\nmortar_dbar = 1e6\nrotational_zeta = 0.02\n"),
                                            ("pds", "rotational_zeta = 0.02\n")])
def test_work_base_is_the_work_of_the_base_reactions(tmp_path, method, damping):
    """work_base(t) = int_0^t sum_b R_b . v_g, R_b = m_b a_g + (K u + C v)_b (total frame)."""
    w1 = first_mode(method)[0]
    T1 = 2 * math.pi / w1
    t = np.linspace(0.0, 4 * T1, 401)
    x = (math.pi * (w1 / (2 * math.pi)) * (t - 1.5 * T1)) ** 2
    a1 = 4.0 * (1 - 2 * x) * np.exp(-x)                       # a Ricker wavelet at f1
    a2 = 1.0 * np.sin(2.3 * w1 * t) * np.exp(-t / T1)
    sc = make_scene(tmp_path, t, a1, a2, method=method, t_end=4 * T1, frame="total", damping=damping,
                    every=2)
    from tibrick.sim.run import time_steps
    from tibrick.sim.system import from_scene

    sys_ = from_scene(sc).system
    n, dt = time_steps(4 * T1, 0.9 * sys_.dt_crit())
    snaps = np.minimum(np.arange(0, n + 1, 2) * dt, sc.time.t_end)   # n dt can pass t_end by an ulp
    res = run(sc.replace(output={"snapshots": [float(s) for s in snaps[1:]]}))
    model = res.model
    K, C = sys_.stiffness_matrix(), sys_.damping_matrix()
    mass = model.mass_vector().reshape(-1, 3)
    base = np.flatnonzero(model.fixed)
    g = GroundMotion.from_file(tmp_path / "rec.csv")
    ts = np.array([0.0] + sorted(res.snapshots))
    power = np.zeros(len(ts))
    for j, s in enumerate(ts[1:], 1):
        u, v = res.snapshots[s]["u"].ravel(), res.snapshots[s]["v"].ravel()
        react = (K @ u + C @ v).reshape(-1, 3)[base, :2] + mass[base, :2] * g.acceleration(s)
        power[j] = float(np.sum(react @ g.velocity(s)))
    work = np.concatenate([[0.0], np.cumsum(0.5 * np.diff(ts) * (power[1:] + power[:-1]))])
    col = np.interp(ts, res.energy["t"], res.energy["work_base"])
    scale = np.abs(col).max()
    assert scale > 0
    e = res.energy
    resid = e["total"] - e["total"][0] + e["dissipated"] - e["work_base"]
    print(f"{method}: max |W_reactions - work_base| / max W = {np.abs(work - col).max() / scale:.3g}, "
          f"balance {np.abs(resid).max() / scale:.3g}, dissipated / W = {e['dissipated'][-1] / scale:.3g}")
    assert np.abs(work - col).max() / scale < 3e-3, np.abs(work - col).max() / scale
    assert e["dissipated"][-1] > 0.05 * scale                  # the dampers did take their share
    assert np.abs(resid).max() / scale < 1e-3


@pytest.mark.slow
def test_balance_closes_in_f32_and_shrinks_with_dt(tmp_path):
    """The balance residual is O(dt^2): dt/2 divides it by about 4; f32 closes it too."""
    w1 = first_mode("rbsm")[0]
    T1 = 2 * math.pi / w1
    t = np.linspace(0.0, 3 * T1, 301)
    a1 = 3.0 * np.sin(1.3 * w1 * t) * np.sin(math.pi * t / t[-1]) ** 2
    sc = make_scene(tmp_path, t, a1, method="rbsm", t_end=3 * T1, every=1)
    res = {}
    for name, kw in (("dt", {}), ("dt/2", {"time": {"dt_safety": 0.45}}),
                     ("f32", {"scene": {"precision": "f32"}})):
        r = run(sc.replace(**kw) if kw else sc)
        e = r.energy
        res[name] = np.abs(e["total"] - e["work_base"]).max() / np.abs(e["work_base"]).max()
    print(res)
    assert res["dt"] < 1e-3
    assert 2.5 < res["dt"] / res["dt/2"] < 6, res
    assert res["f32"] < 3e-3, res


# ---------------------------------------------------------------------------- keys
def bad(tmp_path, text, record_text=None, name="rec.csv"):
    if record_text is not None:
        (tmp_path / name).write_text(record_text)
    p = tmp_path / "scene.toml"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        load(p)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


GOOD = "t,a1,a2\n0,0,0\n0.01,1,0\n0.02,0,0\n"


@pytest.mark.parametrize("record,where", [
    ("t,a1\n0,0\n0.02,1\n", "row 1"),
    ("time,a1,a2\n0,0,0\n0.02,1,0\n", "row 1"),
    ("t,a1,a2\n0,0,0\n0.01,1\n0.02,0,0\n", "row 3"),
    ("t,a1,a2\n0,0,0\n0.01,x,0\n0.02,0,0\n", "row 3"),
    ("t,a1,a2\n0,0,0\n0.01,nan,0\n0.02,0,0\n", "row 3"),
    ("t,a1,a2\n0,0,0\n0.01,inf,0\n0.02,0,0\n", "row 3"),
    ("t,a1,a2\n0,0,0\n0.01,1,0\n0.01,0,0\n0.02,0,0\n", "row 4"),
    ("t,a1,a2\n0,0,0\n0.015,1,0\n0.01,0,0\n0.02,0,0\n", "row 4"),
    ("t,a1,a2\n0.001,0,0\n0.02,1,0\n", "row 2"),
    ("t,a1,a2\n0,0,0\n0.005,1,0\n", "row 3"),              # ends before t_end = 0.01
    ("t,a1,a2\n0,0,0\n", "at least 2"),
    ("", "empty"),
])
def test_bad_record(tmp_path, record, where):
    msg = bad(tmp_path, scene_text(t_end=0.01), record)
    assert "rec.csv" in msg and where in msg and "excitation[0].record" in msg, msg


@pytest.mark.parametrize("text,key", [
    (scene_text(record="nope.csv"), "no such file"),
    (scene_text(boundary=""), "excitation[0].edge"),
    (scene_text(boundary='bottom = "fixed"\ntop = "fixed"\n'), "boundary.top"),
    (scene_text(dof="u1"), "excitation[0].dof"),
    (scene_text(extra_exc="scale = 0.0\n"), "excitation[0].scale"),
    (scene_text(extra_exc="scale = -1.0\n"), "excitation[0].scale"),
    (scene_text(extra_exc='scale = "big"\n'), "excitation[0].scale"),
    (scene_text(extra_exc="amplitude = 1.0\n"), "excitation[0].amplitude"),
    (scene_text(frame="absolute"), "output.frame"),
    (scene_text().replace('edge = "bottom"', 'edge = "middle"'), "excitation[0].edge"),
    (scene_text() + '', None),
])
def test_bad_keys(tmp_path, text, key):
    if key is None:                                    # the good scene loads, and round-trips
        (tmp_path / "rec.csv").write_text(GOOD)
        p = tmp_path / "scene.toml"
        p.write_text(text)
        sc = load(p)
        ex = sc.excitation[0]
        assert (ex.kind, ex.edge, ex.dof, ex.scale) == ("ground", "bottom", "both", 1.0)
        assert ex.record == str((tmp_path / "rec.csv").resolve())
        assert loads(sc.to_toml()) == sc
        return
    msg = bad(tmp_path, text, GOOD)
    assert key in msg, msg


def test_bad_combinations(tmp_path):
    two = scene_text(extra_exc='[[excitation]]\nkind = "ground"\nrecord = "rec.csv"\n')
    assert "excitation[1].kind" in bad(tmp_path, two, GOOD)
    pulse = scene_text(extra_exc='[[excitation]]\nkind = "pulse"\ndof = "u2"\namplitude = 1e-3\nomega = 1e4\n')
    assert "excitation[1].kind" in bad(tmp_path, pulse, GOOD)
    plain = ('[wall]\nnx = 4\nny = 4\n[time]\nt_end = 0.01\n[output]\nsnapshots = []\nframe = "total"\n')
    assert "output.frame" in bad(tmp_path, plain)


def test_cli_bad_record_exits_2(tmp_path):
    (tmp_path / "rec.csv").write_text("t,a1,a2\n0,0,0\n0.01,1,0\n0.009,0,0\n0.02,0,0\n")
    p = tmp_path / "scene.toml"
    p.write_text(scene_text())
    r = subprocess.run([sys.executable, "-m", "tibrick", "run", str(p), "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and "ticache" not in ln]
    assert len(lines) == 1 and "rec.csv" in lines[0] and "row 4" in lines[0], r.stderr


def test_read_record_rows_skip_comments(tmp_path):
    p = write_record(tmp_path / "r.csv", np.array([0.0, 1.0]), np.array([1.0, 2.0]))
    p.write_text("# a comment\n" + p.read_text() + "\n")
    _, a, rows = read_record(p, rows=True)
    assert list(rows) == [3, 4] and np.allclose(a[:, 0], [1, 2])
