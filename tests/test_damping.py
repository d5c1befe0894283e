"""Acceptance tests of the damping mechanisms (issue 8): rotational damping zeta (App. E),
mortar dashpots (App. F) and the rotation-induced C-hat of PDS-FEM (Ch. 6).

* energy: without damping the error is bounded and O(dt^2); with each mechanism at
  dt <= dt_crit / 10 the mechanical energy never rises, and the balance (mechanical +
  dissipated) closes and is O(dt^2);
* exact decay rates: the uniform spin mode of a periodic cell decays at zeta
  omega_spin; a Bloch wave of a periodic C-hat supercell decays and oscillates at
  pds_damping.bloch_lambdas;
* free vibration: the first-mode frequency at probe A = the lowest eigenfrequency of
  the assembled fixed-base stiffness (eigsh), RBSM and PDS at every omega0;
* the probes' accelerations = M^-1 (-K u - C w) of the scipy matrices;
* scene keys: omega0_ratio refusals and dt above the damped dt_crit, at the CLI.

The walls are small (4 x 8 stone blocks of Sec. 6.3, 36 bodies), so that this file
runs in about a minute.
"""
import math

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from tibrick import runtime
from tibrick.cli import main
from tibrick.geometry.box import allowed_wavevectors, build_box
from tibrick.geometry.builder import build_wall
from tibrick.geometry.lattice import box
from tibrick.operators import pds_damping as pdd
from tibrick.scene import loads
from tibrick.sim import Integrator, System
from tibrick.sim import run as simulate
from tibrick.sim.excite import Pulse
from tibrick.sim.sampling import DeviceSampler
from tibrick.sim.system import from_scene, pds_system, pds_terms, rbsm_system, rbsm_terms
from tibrick.theory.continuum import LatticeModel

STONE = dict(length=0.40, height=0.135, thickness=0.27, density=2650.0, k=2.03e10, h=4.69e8)
CH6 = LatticeModel.bricks(**STONE)
HALF = (0.20, 0.0675, 0.135)
DASHPOT = "mortar_d = 9.135e6\nmortar_dbar = 2.1105e5\n"     # beta = 4.5e-4 s, the study's dashpot case
MECHANISMS = {
    "zeta": ("rbsm", "rotational_zeta = 0.05\n"),
    "dashpot": ("rbsm", DASHPOT),
    "chat": ("pds", "omega0_ratio = 0.4\n"),
}


def wall_text(method="rbsm", damping="", nx=4, ny=8, force=9000.0, t_end=0.3, dt="auto", every=1,
              h=4.69e8):
    """A small fixed-base stone wall, a released top load, probe A at the top course's centre."""
    top = 0.5 * (ny - 1) * 2 * HALF[1]
    dt_line = f'dt = "{dt}"' if dt == "auto" else f"dt = {dt!r}"
    return (f'[scene]\nname = "stone-small"\nmethod = "{method}"\n'
            f'[wall]\npattern = "running_bond"\nnx = {nx}\nny = {ny}\n'
            f'[brick]\nlength = 0.40\nheight = 0.135\nthickness = 0.27\ndensity = 2650.0\n'
            f'[mortar]\nk = 2.03e10\nh = {h!r}\n'
            f'[boundary]\nbottom = "fixed"\n'
            f'[[excitation]]\nkind = "release"\nedge = "top"\nforce = [{force!r}, 0.0]\n'
            + (f"[damping]\n{damping}" if damping else "")
            + f'[time]\nt_end = {t_end!r}\n{dt_line}\n'
            f'[output]\nevery = {every}\nsnapshots = []\n'
            f'[[output.probe]]\nname = "A"\nat = [0.0, {top!r}]\n')


def wall_setup(method="rbsm", damping=""):
    return from_scene(loads(wall_text(method, damping)))


@pytest.fixture(autouse=True, scope="module")
def _f64():
    runtime.init("cpu", "f64")
    yield
    runtime.init("cpu", "f64")


def damping_operator(system, model):
    """C (3N, 3N) of every dissipative term: the explicit ones and the diagonal ones
    (rate_k m_k on DOF k)."""
    c = system.damping_matrix()
    for t in system.terms:
        if t.kind == "diagonal":
            c = c + sp.diags(np.tile(np.asarray(t.rate, float), model.n_bodies) * model.mass_vector())
    return c.tocsr()


def energy_series(setup, dt, n_steps, every=1):
    """Energies every ``every`` steps of a released wall: total, balance (total +
    dissipated) and the centred balance (balance + dt/2 v_n.C.v_n, see
    test_centred_balance_...)."""
    system = setup.system
    dtc = system.dt_crit()
    sim = Integrator(system, dt, dt_crit=dtc)
    sim.set_state(setup.u0)
    c = damping_operator(system, setup.model)
    tot, bal, cen = [], [], []
    for k in range(n_steps // every + 1):
        if k:
            sim.advance(every, check=False)
        e = sim.energy()
        tot.append(e["total"])
        bal.append(e["balance"])
        if c.nnz:
            v = sim.velocities().reshape(-1)
            cen.append(e["balance"] + 0.5 * dt * float(v @ (c @ v)))
        else:
            cen.append(e["balance"])
    sim.check_finite()
    return np.array(tot), np.array(bal), np.array(cen)


# ---------------------------------------------------------------------------- energy, undamped
@pytest.mark.parametrize("method", ["rbsm", "pds"])
def test_undamped_energy_error_is_bounded_and_second_order(method):
    """zeta = 0, omega0 = 0: |E - E0| / E0 stays bounded (no drift over 0.2 s, about 7
    periods of the first mode) and quarters when dt halves."""
    setup = wall_setup(method)
    dtc = setup.system.dt_crit()
    dt = dtc / 10
    n = int(0.2 / dt)
    e1, _, _ = energy_series(setup, dt, n // 4 * 4, every=4)
    e2, _, _ = energy_series(setup, dt / 2, n // 4 * 2, every=8)         # the first quarter, at dt / 2
    err1, err2 = np.abs(e1 - e1[0]) / e1[0], np.abs(e2 - e2[0]) / e2[0]
    q = len(err1) // 4
    assert 0 < err1.max() < 2e-5
    assert err1[-q:].max() <= 1.5 * err1[:q].max()                      # bounded: no drift
    assert err1[:len(err2)].max() / err2.max() == pytest.approx(4.0, rel=0.1)


# ---------------------------------------------------------------------------- energy, damped
@pytest.fixture(scope="module", params=list(MECHANISMS))
def damped_series(request):
    method, damping = MECHANISMS[request.param]
    setup = wall_setup(method, damping)
    dtc = setup.system.dt_crit()
    t_end = 0.01
    out = {}
    for div in (10, 20):                     # sampled at the same times: every step of the coarser dt
        dt = dtc / div
        out[div] = energy_series(setup, dt, int(round(t_end / dt)), every=div // 10)
    return request.param, out


def test_damped_mechanical_energy_never_rises(damped_series):
    """At dt = dt_crit / 10 and / 20, sampled at every step of dt_crit / 10: E_n never exceeds
    the lowest energy so far by more than 1e-6 E0, and the mechanism did dissipate."""
    name, out = damped_series
    for div, (tot, bal, _) in out.items():
        rise = np.max(tot - np.minimum.accumulate(tot)) / tot[0]
        assert rise <= 1e-6, (name, div, rise)
        assert tot[-1] < tot[0] * (1 - 1e-4), (name, div)


def test_damped_balance_closes_and_is_second_order(damped_series):
    """The balance total + dissipated: |balance - E0| <= 1e-5 E0 at dt_crit / 10, and about
    4x smaller at dt_crit / 20.  (Integrator.energy() counts the first half of the current
    kick's dissipation: without it the balance lags by -dt/2 v.C.v, an O(dt) term.)"""
    name, out = damped_series
    err = {div: np.max(np.abs(bal - bal[0])) / bal[0] for div, (_, bal, _) in out.items()}
    assert err[10] <= 1e-5, (name, err)
    assert err[10] / err[20] == pytest.approx(4.0, rel=0.15), (name, err)


# ---------------------------------------------------------------------------- exact decay rates
def fit_lambda(x, dt):
    """lambda of a single damped mode x_n = Re(c z^n), z = e^{lambda dt}, by two-term linear
    prediction x_{n+1} = a x_n + b x_{n-1} (least squares)."""
    x = np.asarray(x, float)
    a, b = np.linalg.lstsq(np.column_stack([x[1:-1], x[:-2]]), x[2:], rcond=None)[0]
    z = np.roots([1.0, -a, -b])
    z = z[np.argmax(z.imag)]
    return complex(np.log(z) / dt)


@pytest.mark.parametrize("method", ["rbsm", "pds"])
@pytest.mark.parametrize("zeta", [0.05, 0.2])
def test_uniform_spin_of_a_periodic_cell_decays_at_zeta_omega_spin(method, zeta):
    """Every block spinning alike (no translation) is the xi = 0 rotational mode at
    omega_spin; with C33 = 2 zeta I33 omega_spin it is theta'' + 2 zeta omega_spin theta' +
    omega_spin^2 theta = 0: decay zeta omega_spin, frequency omega_spin sqrt(1 - zeta^2)."""
    m = build_box("running_bond", 4, 4, box(*HALF), STONE["density"], STONE["k"], STONE["h"],
                  periodic=("x", "y"))
    ws = CH6.omega_spin
    system = (rbsm_system(m, dict(rotational_zeta=zeta, omega_spin=ws)) if method == "rbsm"
              else pds_system(m, CH6, rotational_zeta=zeta))
    dt = system.dt_crit() / 20
    sim = Integrator(system, dt)
    u0 = np.zeros((m.n_bodies, 3))
    u0[:, 2] = 1e-4
    sim.set_state(u0)
    th = []
    for _ in range(int(4 * 2 * math.pi / ws / dt)):             # 4 periods
        sim.advance(1, check=False)
        u = sim.displacements()
        th.append(u[0, 2])
    assert np.abs(u[:, :2]).max() < 1e-9 * 1e-4 * HALF[0]         # no translation
    assert np.ptp(u[:, 2]) < 1e-9 * np.abs(u[:, 2]).max()
    lam = fit_lambda(th, dt)
    assert -lam.real == pytest.approx(zeta * ws, rel=0.01)
    assert lam.imag == pytest.approx(ws * math.sqrt(1 - zeta * zeta), rel=0.01)


def test_bloch_wave_of_a_periodic_chat_supercell_decays_at_the_bloch_lambda():
    """One Bloch mode u = Re(Q e^{i xi.x + lambda t}) of a periodic 6 x 6 C-hat box (r = 0.4),
    started exactly (u0, v0 from the eigenvector Q): its projection on e^{i xi.x} decays
    and turns at the complex lambda of bloch_lambdas, within 1 % in each part."""
    r = 0.4
    m = build_box("running_bond", 6, 6, box(*HALF), STONE["density"], STONE["k"], STONE["h"],
                  periodic=("x", "y"))
    xis = allowed_wavevectors(m)
    lam_all = pdd.bloch_lambdas(CH6, r, xis)
    # the most strongly damped underdamped root of the zone (zeta = -Re / |lambda|)
    best, pick = -1.0, None
    for n, lams in enumerate(lam_all):
        for lam in lams:
            if lam.imag > 1e-6 * abs(lam):
                z = -lam.real / abs(lam)
                if z > best:
                    best, pick = z, (n, lam)
    n, lam = pick
    xi = xis[n]
    assert 0.05 < best < 0.9
    kx, dx = pdd.bloch_matrices(CH6, r, xi[None])
    a = lam * lam * CH6.mass * np.eye(2) + lam * dx[0] + kx[0]
    q = np.linalg.svd(a)[2][-1].conj()                                 # null vector of a
    ph = np.exp(1j * (m.x @ xi))
    u0 = np.zeros((m.n_bodies, 3))
    v0 = np.zeros((m.n_bodies, 3))
    u0[:, :2] = np.real(ph[:, None] * q[None])
    v0[:, :2] = np.real(lam * ph[:, None] * q[None])
    system = pds_system(m, CH6, omega0_ratio=r)
    dt = 2e-3 / abs(lam)
    assert dt < system.dt_crit() / 10
    sim = Integrator(system, dt)
    sim.set_state(u0, v0)
    proj = []
    for _ in range(int(3 * 2 * math.pi / lam.imag / dt)):                # 3 periods
        sim.advance(1, check=False)
        proj.append(np.conj(q) @ (np.conj(ph) @ sim.displacements()[:, :2]) / m.n_bodies)
    proj = np.array(proj)
    # the projection is c e^{lambda t}: its log's slope, real and imaginary
    t = dt * np.arange(1, len(proj) + 1)
    got_re = np.polyfit(t, np.log(np.abs(proj)), 1)[0]
    got_im = np.polyfit(t, np.unwrap(np.angle(proj)), 1)[0]
    assert got_re == pytest.approx(lam.real, rel=0.01)
    assert got_im == pytest.approx(lam.imag, rel=0.01)


# ---------------------------------------------------------------------------- free vibration
def mean_period(t, x):
    """The mean period of x(t) from its zero crossings (linear interpolation; crossings
    closer than a tenth of the mean spacing are ripple and merged)."""
    x = np.asarray(x, float)
    i = np.flatnonzero(np.signbit(x[1:]) != np.signbit(x[:-1]))
    tc = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    gap = np.median(np.diff(tc))
    keep = [tc[0]]
    for c in tc[1:]:
        if c - keep[-1] > 0.1 * gap:
            keep.append(c)
    keep = np.array(keep)
    return 2.0 * (keep[-1] - keep[0]) / (len(keep) - 1)


def lowest_frequency(setup, translations_only: bool) -> float:
    model = setup.model
    k = setup.system.stiffness_matrix()
    dofs = model.free_dofs()
    if translations_only:
        dofs = dofs[dofs % 3 != 2]
    s = 1.0 / np.sqrt(model.mass_vector()[dofs])
    a = k.tocsr()[dofs][:, dofs].multiply(s[:, None]).multiply(s[None, :]).tocsc()
    lam = eigsh(a, k=1, sigma=0.0, which="LM", return_eigenvectors=False)
    return math.sqrt(float(lam[0])) / (2 * math.pi)


@pytest.mark.parametrize("method,ratio", [("rbsm", 0.0), ("pds", 0.0), ("pds", 0.2), ("pds", 0.4),
                                          ("pds", 0.6), ("pds", 0.8)])
def test_first_mode_at_A_is_the_lowest_eigenfrequency(method, ratio):
    """A released top load: u1 at probe A swings at the first eigenfrequency of the
    system's own stiffness (C(omega0) for the C-hat model, whose theta DOFs have no
    stiffness: the eigenproblem is on the translations), within 1 %."""
    damping = f"omega0_ratio = {ratio}\n" if ratio else ""
    scene = loads(wall_text(method, damping, force=9.0 if method == "pds" else 9000.0, t_end=0.3, every=10))
    res = simulate.run(scene, write=False)
    f_run = 1.0 / mean_period(res.probe_t, res.probes["A"][:, 0])
    setup = from_scene(scene)
    f_eig = lowest_frequency(setup, translations_only=ratio > 0)
    assert f_run == pytest.approx(f_eig, rel=0.01)
    assert 30.0 < f_eig < 40.0                                           # the 4 x 8 stone wall
    assert res.probes["A"][0, 0] > 0 and np.abs(res.probe_accel["A"]).max() > 0


# ---------------------------------------------------------------------------- probe accelerations
def test_probe_accelerations_are_the_integrators_a_n():
    """The acceleration sampler (one row per body here, and a weighted row) = M^-1 (-K u_n
    - C w_n) - rate w_n from the scipy matrices and the state (u_n, w_n), on a wall with
    dashpots, rotational damping and a pulse (its DOF: the second difference of f)."""
    m = build_wall("running_bond", 5, 6, a=HALF, density=STONE["density"], k=STONE["k"], h=STONE["h"],
                   fixed=["bottom"])
    pulse = Pulse(body=int(np.flatnonzero(~m.fixed)[-3]), dof=0, amplitude=1e-4, omega=2e3)
    system = System(m, rbsm_terms(m, 0.05, 9.1e6, 2.1e5), [pulse])
    dt = system.dt_crit() / 10
    sim = Integrator(system, dt)
    rng = np.random.default_rng(0)
    u0 = 1e-5 * rng.standard_normal((m.n_bodies, 3))
    u0[:, 2] /= HALF[0]
    sim.set_state(u0)
    n = m.n_bodies
    rows = sp.vstack([sp.identity(n, format="csr"),
                      sp.csr_matrix((np.array([0.25, 0.75]), ([0, 0], [7, 8])), shape=(1, n))]).tocsr()
    smp = DeviceSampler(rows, 4, accelerations=True)
    k, c = system.stiffness_matrix(), damping_operator(system, m)
    minv = 1.0 / m.mass_vector()
    pd = 3 * pulse.body + pulse.dof
    for steps in (0, 37, 1):
        sim.advance(steps)
        smp.sample(sim.state, sim)
        st = sim.state.to_numpy()
        u, w = st["u"].reshape(-1), st["w"].reshape(-1)
        want = minv * (-(k @ u) - c @ w)
        want[np.repeat(m.fixed, 3)] = 0.0
        t = sim.t
        want[pd] = (pulse.value(t + dt) - 2 * pulse.value(t) + pulse.value(t - dt)) / dt ** 2
        got = smp.accelerations()[-1]
        scale = np.abs(want).max()
        assert np.abs(got[:n].reshape(-1) - want).max() <= 1e-12 * scale
        assert np.abs(got[n] - (0.25 * want.reshape(-1, 3)[7] + 0.75 * want.reshape(-1, 3)[8])).max() \
            <= 1e-12 * scale
        assert np.abs(sim.accelerations().reshape(-1) - want).max() <= 1e-12 * scale
    with pytest.raises(ValueError):
        smp.sample(sim.state)                                           # the integrator is needed


@pytest.mark.parametrize("kernel", ["triangles", "assembled", "chat"])
def test_pds_probe_accelerations_with_and_without_pass_1(kernel):
    """PDS: the "triangles" kernel (two passes: the sampler runs pass 1 first), the
    assembled one and the C-hat model: a_n = M^-1 (-K u_n - C w_n) on the free bodies."""
    m = build_wall("running_bond", 5, 6, a=HALF, density=STONE["density"], k=STONE["k"], h=STONE["h"],
                   fixed=["bottom"])
    terms = (pds_terms(m, CH6, omega0_ratio=0.4) if kernel == "chat"
             else pds_terms(m, CH6, kernel=kernel))
    system = System(m, terms)
    sim = Integrator(system, system.dt_crit() / 10)
    rng = np.random.default_rng(1)
    u0 = 1e-5 * rng.standard_normal((m.n_bodies, 3))
    u0[:, 2] = 0.0 if kernel == "chat" else u0[:, 2] / HALF[0]
    sim.set_state(u0)
    sim.advance(23)
    smp = DeviceSampler(sp.identity(m.n_bodies, format="csr"), 1, accelerations=True)
    smp.sample(sim.state, sim)
    st = sim.state.to_numpy()
    u, w = st["u"].reshape(-1), st["w"].reshape(-1)
    want = (-(system.stiffness_matrix() @ u) - system.damping_matrix() @ w) / m.mass_vector()
    want[np.repeat(m.fixed, 3)] = 0.0
    got = smp.accelerations()[0].reshape(-1)
    assert np.abs(got - want).max() <= 1e-11 * np.abs(want).max()


def test_run_probe_accelerations_are_the_second_difference_of_the_probe_displacements(tmp_path):
    """A run sampled every step: without diagonal terms a_n = (w_{n+1} - w_n) / dt exactly, so
    the probes' second difference (u_{n+1} - 2 u_n + u_{n-1}) / dt^2 equals the recorded a_n;
    probes.csv holds both (acceleration columns after the displacement columns)."""
    from tibrick import rundir

    scene = loads(wall_text("rbsm", DASHPOT, t_end=5e-4, dt=2e-6, every=1))
    res = simulate.run(scene, tmp_path / "run", render=False)
    u, a = res.probes["A"], res.probe_accel["A"]
    dt = res.summary["dt"]
    d2 = (u[2:] - 2 * u[1:-1] + u[:-2]) / dt ** 2
    assert np.abs(d2 - a[1:-1]).max() <= 1e-6 * np.abs(a).max()
    head = (tmp_path / "run" / "probes.csv").read_text().splitlines()[0]
    assert head == "t,A.u1,A.u2,A.theta3,A.a1,A.a2,A.alpha3"
    t, pb, ab = rundir.read_probes(tmp_path / "run", accelerations=True)
    np.testing.assert_allclose(ab["A"], a, rtol=1e-9, atol=1e-9 * np.abs(a).max())


# ---------------------------------------------------------------------------- scene keys at the CLI
def cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("method,damping,h,status,fragment", [
    ("rbsm", "omega0_ratio = 0.4\n", 4.69e8, 2, 'damping.omega0_ratio = 0.4: belongs to scene.method = "pds"'),
    ("pds", "omega0_ratio = 0.99\n", 4.69e8, 2, "damping.omega0_ratio = 0.99: must be in [0, 1) and at most 0.98"),
    ("pds", "omega0_ratio = 0.5\n", 1e-3, 2, "C(omega0) is not positive definite"),   # h -> 0
])
def test_cli_refuses_omega0_ratio(capsys, tmp_path, method, damping, h, status, fragment):
    f = tmp_path / "s.toml"
    f.write_text(wall_text(method, damping, t_end=1e-3, h=h))
    rc, out, err = cli(capsys, "run", f, "--out", tmp_path / "r", "--quiet")
    assert rc == status, err
    lines = err.strip().splitlines()
    assert "Traceback" not in err and any(fragment in ln for ln in lines), err
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir())


@pytest.mark.parametrize("mechanism", ["dashpot", "chat08"])
def test_cli_refuses_a_dt_above_the_damped_dt_crit_with_exit_3(capsys, tmp_path, mechanism):
    """A dt between the damped dt_crit and the undamped 2 / omega_max of the same stiffness:
    stable without the damping, refused with it (exit 3)."""
    method, damping = ("rbsm", DASHPOT) if mechanism == "dashpot" else ("pds", "omega0_ratio = 0.8\n")
    setup = wall_setup(method, damping)
    dtc = setup.system.dt_crit()
    undamped = System(setup.model, [t for t in setup.system.terms if t.kind == "stiffness"]).dt_crit()
    assert dtc < 0.5 * undamped
    dt = math.sqrt(dtc * undamped)
    f = tmp_path / "s.toml"
    f.write_text(wall_text(method, damping, t_end=1e-3, dt=float(f"{dt:.4g}")))
    rc, out, err = cli(capsys, "run", f, "--out", tmp_path / "r", "--quiet")
    assert rc == 3, err
    assert "Traceback" not in err and "is above dt_crit" in err and f"{dtc:.6g}" in err, err
