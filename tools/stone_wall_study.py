"""The stone-wall free-vibration study of thesis App. E and Ch. 6, rerun in one go.

    python tools/stone_wall_study.py OUT_DIR [--only NAME,...] [--t-end T] [--quiet]

Runs every case below through :func:`tibrick.sim.run.run` (the ``tibrick run``
path: ``OUT_DIR/runs/<case>`` are ordinary run directories, with ``probes.csv``
holding u and a at probe A), then writes into OUT_DIR

* ``table.md`` and ``table.json``: per case the initial energy and the first
  mode's share of it, the lowest eigenfrequency of the assembled fixed-base
  stiffness (scipy eigsh; translations only for the C-hat model), the dominant
  frequency of u1 and of a1 at A by FFT, the equivalent damping ratio from the
  logarithmic decrement of the peaks of u1 at A and that of the first mode alone
  (:func:`first_mode_log_decrement`), the first mode's damping ratio from the
  quadratic eigenproblem of (M, C, K), and the energy left after t_end
  (E(t_end) / E(0)) with the dissipated energy per mechanism;
* the figures: ``fig_e3_energy_rbsm.png`` (Fig. E.3: total energy, RBSM, each zeta,
  and the mortar-dashpot case), ``fig_e4_accel_rbsm.png`` (Fig. E.4: a1 at A,
  zeta = 0.05, and u1), ``fig_62_energy_pds.png`` (Fig. 6.2: total energy, PDS,
  each omega0), ``fig_63_accel_pds.png`` and ``fig_64_disp_pds.png`` (Figs 6.3 and
  6.4: a1 and u1 at A, each omega0), ``fig_disp_rbsm.png`` (u1 at A, RBSM cases).

Cases (scenes/stone_wall_{rbsm,pds}.toml, the sweep values by --set): RBSM with
damping.rotational_zeta in {0, 0.01, 0.05, 0.1} (9 kN, App. E); RBSM with mortar
dashpots instead, damping.mortar_d = 9.135e6 and mortar_dbar = 2.1105e5 N s/m^3
(:data:`DASHPOT_SETS`, 9 kN); PDS-FEM with damping.omega0_ratio in {0, 0.2, 0.4,
0.6, 0.8} (9 N, Ch. 6).  docs/damping.md discusses the results.  About two minutes
on two CPU cores.
"""
from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import sys
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SCENES = ROOT / "scenes"
#: the mortar-dashpot case: App. F dashpots on every contact, stiffness proportional (d = beta k,
#: dbar = beta h, beta = 4.5e-4 s: zeta = beta omega / 2, 2 % in the first mode); dt_crit 1.93e-5 s.
#: (A scene of its own could not run with scene.method = "pds", as every shipped scene must.)
DASHPOT_SETS = ["damping.mortar_d=9.135e6", "damping.mortar_dbar=2.1105e5"]
#: (name, scene file, --set overrides, label, family)
CASES = (
    ("rbsm_zeta0", "stone_wall_rbsm.toml", ["damping.rotational_zeta=0.0"], "RBSM, zeta = 0", "rbsm"),
    ("rbsm_zeta0.01", "stone_wall_rbsm.toml", ["damping.rotational_zeta=0.01"], "RBSM, zeta = 0.01", "rbsm"),
    ("rbsm_zeta0.05", "stone_wall_rbsm.toml", ["damping.rotational_zeta=0.05"], "RBSM, zeta = 0.05", "rbsm"),
    ("rbsm_zeta0.1", "stone_wall_rbsm.toml", ["damping.rotational_zeta=0.1"], "RBSM, zeta = 0.1", "rbsm"),
    ("rbsm_dashpot", "stone_wall_rbsm.toml", ["damping.rotational_zeta=0.0"] + DASHPOT_SETS,
     "RBSM, mortar dashpots", "dashpot"),
    ("pds_r0", "stone_wall_pds.toml", ["damping.omega0_ratio=0.0"], "PDS, omega0 = 0", "pds"),
    ("pds_r0.2", "stone_wall_pds.toml", ["damping.omega0_ratio=0.2"], "PDS, omega0 = 0.2 omega_spin", "pds"),
    ("pds_r0.4", "stone_wall_pds.toml", ["damping.omega0_ratio=0.4"], "PDS, omega0 = 0.4 omega_spin", "pds"),
    ("pds_r0.6", "stone_wall_pds.toml", ["damping.omega0_ratio=0.6"], "PDS, omega0 = 0.6 omega_spin", "pds"),
    ("pds_r0.8", "stone_wall_pds.toml", ["damping.omega0_ratio=0.8"], "PDS, omega0 = 0.8 omega_spin", "pds"),
)
PROBE = "A"


# ---------------------------------------------------------------------------- signal analysis
def dominant_frequency(t, x, fmin: float = 1.0) -> float:
    """The frequency (Hz) of the largest peak of |FFT| of x(t) above fmin: Hann window,
    16x zero padding, parabolic interpolation of log |X| about the peak."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    x = x - x.mean()
    n = len(x)
    dt = float(t[1] - t[0])
    pad = 16 * n
    spec = np.abs(np.fft.rfft(x * np.hanning(n), pad))
    f = np.fft.rfftfreq(pad, dt)
    spec[f < fmin] = 0.0
    k = int(np.argmax(spec))
    if 0 < k < len(spec) - 1 and spec[k - 1] > 0 and spec[k + 1] > 0:
        a, b, c = np.log(spec[k - 1:k + 2])
        k = k + 0.5 * (a - c) / (a - 2 * b + c)
    return float(k / (pad * dt))


def half_cycle_peaks(t, x, period: float) -> tuple[np.ndarray, np.ndarray]:
    """(times, |x|) of the largest |x| in each half cycle between zero crossings of x
    (crossings closer than a quarter period are merged: high-frequency ripple)."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    s = np.signbit(x)
    cross = np.flatnonzero(s[1:] != s[:-1]) + 1
    keep = []
    for c in cross:
        if not keep or t[c] - t[keep[-1]] > 0.25 * period:
            keep.append(c)
    bounds = [0] + keep + [len(x)]
    tp, xp = [], []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a < 2:
            continue
        j = a + int(np.argmax(np.abs(x[a:b])))
        tp.append(t[j])
        xp.append(abs(x[j]))
    return np.array(tp), np.array(xp)


def log_decrement_damping(t, x, period: float) -> tuple[float, float]:
    """(delta, zeta): the logarithmic decrement per cycle of the half-cycle peaks of x
    (least-squares slope of ln |peak| against the half-cycle count; the last, partial
    half cycle is left out) and zeta = delta / sqrt(4 pi^2 + delta^2)."""
    tp, xp = half_cycle_peaks(t, x, period)
    if len(xp) < 4:
        return float("nan"), float("nan")
    xp = xp[:-1]
    k = np.arange(len(xp))
    slope = np.polyfit(k, np.log(xp), 1)[0]
    delta = -2.0 * slope
    return float(delta), float(delta / math.sqrt(4 * math.pi ** 2 + delta ** 2))


def first_mode_log_decrement(t, x, freqs, periods: int = 4) -> tuple[float, float]:
    """(delta, zeta) of the first mode alone.  The peaks of x carry every mode, and the
    higher ones beat against the first (mode 3 is within 1 Hz of 5 f1 here), which biases
    the plain decrement by about 0.1 %.  Instead, in windows of ``periods`` first-mode
    periods (hop one period) x is fitted by least squares with a constant and a cosine and
    a sine at each of ``freqs`` (the lowest eigenfrequencies, Hz; freqs[0] the first); the
    slope of ln(first-mode amplitude) against time is -sigma, delta = sigma T1 and
    zeta = sigma / sqrt(sigma^2 + omega1^2)."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    dt = float(t[1] - t[0])
    t1 = 1.0 / float(freqs[0])
    n_win, hop = int(round(periods * t1 / dt)), int(round(t1 / dt))
    tc, amp = [], []
    for s0 in range(0, len(t) - n_win + 1, hop):
        tt, xx = t[s0:s0 + n_win], x[s0:s0 + n_win]
        tm = tt.mean()
        cols = [np.ones(n_win)]
        for f in freqs:
            cols += [np.cos(2 * math.pi * f * (tt - tm)), np.sin(2 * math.pi * f * (tt - tm))]
        c = np.linalg.lstsq(np.column_stack(cols), xx, rcond=None)[0]
        tc.append(tm)
        amp.append(math.hypot(c[1], c[2]))
    if len(amp) < 3:
        return float("nan"), float("nan")
    sigma = -np.polyfit(np.array(tc), np.log(np.array(amp)), 1)[0]
    w1 = 2 * math.pi * float(freqs[0])
    return float(sigma * t1), float(sigma / math.hypot(sigma, w1))


# ---------------------------------------------------------------------------- the assembled system
def system_matrices(scene):
    """(K, C, M, u0) of a scene's system on its free DOFs: the stiffness, all damping
    (explicit terms and the diagonal rotational damping), the lumped masses and the
    initial (released) displacement; the C-hat model (omega0_ratio > 0) on its
    translation DOFs only (theta has no stiffness, no force, no damping there)."""
    import scipy.sparse as sp

    from tibrick.sim.system import from_scene

    setup = from_scene(scene)
    system, model = setup.system, setup.model
    K = system.stiffness_matrix()
    C = system.damping_matrix()
    for term in system.terms:
        if term.kind == "diagonal":
            rate = np.tile(np.asarray(term.rate, float), model.n_bodies)
            C = C + sp.diags(rate * model.mass_vector())
    dofs = model.free_dofs()
    if scene.method == "pds" and scene.damping.omega0_ratio > 0:
        dofs = dofs[dofs % 3 != 2]
    sel = lambda a: a.tocsr()[dofs][:, dofs]  # noqa: E731
    u0 = np.zeros(model.n_dof) if setup.u0 is None else np.asarray(setup.u0, float).reshape(-1)
    return sel(K), sel(C.tocsr()), model.mass_vector()[dofs], u0[dofs]


def lowest_frequencies(K, m, k: int = 3) -> np.ndarray:
    """The k lowest eigenfrequencies (Hz) of M^-1 K (scipy eigsh, shift-invert at 0)."""
    from scipy.sparse.linalg import eigsh

    s = 1.0 / np.sqrt(m)
    A = K.multiply(s[:, None]).multiply(s[None, :]).tocsc()
    lam = eigsh(A, k=k, sigma=0.0, which="LM", return_eigenvectors=False)
    return np.sqrt(np.sort(np.abs(lam))) / (2 * math.pi)


def first_mode_share(K, m, u0) -> float:
    """The first mode's share of the initial energy 1/2 u0.K.u0: lambda1 (phi1.M.u0)^2 /
    u0.K.u0, phi1 the M-normalised first eigenvector."""
    from scipy.sparse import diags
    from scipy.sparse.linalg import eigsh

    lam, phi = eigsh(K.tocsc(), k=1, M=diags(m).tocsc(), sigma=0.0, which="LM")
    phi = phi[:, 0] / math.sqrt(float(phi[:, 0] @ (m * phi[:, 0])))
    return float(lam[0] * (phi @ (m * u0)) ** 2 / (u0 @ (K @ u0)))


def first_mode_damping(K, C, m, f1: float) -> float:
    """The damping ratio -Re lambda / |lambda| of the root of det(lambda^2 M + lambda C + K)
    nearest to i 2 pi f1 (dense; zero without damping)."""
    if C.nnz == 0 or abs(C).max() == 0:
        return 0.0
    from tibrick.theory.damped import quadratic_eigenvalues

    lam = quadratic_eigenvalues(np.diag(m), C.toarray(), K.toarray())
    lam = np.asarray(lam).reshape(-1)
    j = int(np.argmin(np.abs(lam - 2j * math.pi * f1)))
    return float(-lam[j].real / abs(lam[j]))


# ---------------------------------------------------------------------------- the study
def run_case(name, scene_file, sets, out: Path, t_end: float | None, quiet: bool) -> dict:
    from tibrick import rundir
    from tibrick.scene import load
    from tibrick.sim.run import run

    sets = list(sets) + ([f"time.t_end={t_end!r}"] if t_end else [])
    path = SCENES / scene_file
    scene = load(path, sets)
    t0 = time.perf_counter()
    res = run(scene, out, quiet=True, render=False)
    wall = time.perf_counter() - t0
    t, probes, accel = rundir.read_probes(out, accelerations=True)
    energy = rundir.read_energy(out)
    summary = rundir.read_summary(out)
    K, C, m, u0 = system_matrices(scene)
    f_eig = lowest_frequencies(K, m, k=8)
    u1, a1 = probes[PROBE][:, 0], accel[PROBE][:, 0]
    f_u = dominant_frequency(t, u1)
    f_a = dominant_frequency(t, a1)
    delta, zeta = log_decrement_damping(t, u1, 1.0 / f_u)
    delta1, zeta1 = first_mode_log_decrement(t, u1, f_eig)
    e = energy["total"]
    row = dict(case=name, scene=f"scenes/{scene_file}", sets=sets, method=scene.method,
               n_bodies=res.model.n_bodies, dt=summary["dt"], dt_crit=summary["dt_crit"],
               load_N=float(scene.excitation[0].force[0]), t_end=float(t[-1]),
               E0=float(e[0]), E_end=float(e[-1]), E_left=float(e[-1] / e[0]),
               balance_err=float(np.max(np.abs(e + energy["dissipated"] - e[0])) / e[0]),
               dissipated=summary["dissipated"], f_eig_Hz=[float(v) for v in f_eig[:3]],
               f_fft_u1_Hz=f_u, f_fft_a1_Hz=f_a, f_fft_vs_eig=float(f_u / f_eig[0] - 1.0),
               logdec=delta, zeta_logdec=zeta, logdec_mode1=delta1, zeta_logdec_mode1=zeta1,
               zeta_qep=first_mode_damping(K, C, m, f_eig[0]), mode1_share=first_mode_share(K, m, u0),
               u1_A_0=float(u1[0]), a1_A_max=float(np.abs(a1).max()), wall_s=wall)
    if not quiet:
        print(f"{name:14s} f_eig {f_eig[0]:7.3f} Hz  f_fft(u1) {f_u:7.3f} Hz  f_fft(a1) {f_a:8.2f} Hz  "
              f"zeta_logdec {100 * zeta:7.3f} % (mode 1 {100 * zeta1:7.3f} %)  zeta_qep {100 * row['zeta_qep']:7.3f} %  "
              f"E_left {row['E_left']:.4f}  ({wall:.1f} s)", flush=True)
    return row


def table_markdown(rows) -> str:
    head = ("| case | load | E(0) (J) | mode 1 share of E(0) | f1 eigsh (Hz) | f FFT u1 at A (Hz) | "
            "f FFT a1 at A (Hz) | zeta log. decr. u1 (%) | zeta log. decr. mode 1 (%) | zeta1 of (M, C, K) (%) | "
            "E(1 s) / E(0) | dissipated (J) |")
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        dis = ", ".join(f"{k} {v:.3g}" for k, v in r["dissipated"].items() if v) or "0"
        load = f"{r['load_N'] / 1000:g} kN" if r["load_N"] >= 1000 else f"{r['load_N']:g} N"
        lines.append(f"| {r['case']} | {load} | {r['E0']:.4g} | {r['mode1_share']:.3f} | {r['f_eig_Hz'][0]:.3f} | "
                     f"{r['f_fft_u1_Hz']:.3f} | {r['f_fft_a1_Hz']:.1f} | {100 * r['zeta_logdec']:.3f} | "
                     f"{100 * r['zeta_logdec_mode1']:.4f} | {100 * r['zeta_qep']:.4f} | {r['E_left']:.4f} | {dis} |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- figures
def _series(out: Path, name: str):
    from tibrick import rundir

    t, probes, accel = rundir.read_probes(out / "runs" / name, accelerations=True)
    return t, probes[PROBE], accel[PROBE], rundir.read_energy(out / "runs" / name)


def figures(out: Path, rows) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = {r["case"] for r in rows}
    label = {c[0]: c[3] for c in CASES}
    paths = []

    def save(fig, name):
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    rb = [c[0] for c in CASES if c[4] == "rbsm" and c[0] in done]
    dash = [c[0] for c in CASES if c[4] == "dashpot" and c[0] in done]
    pds = [c[0] for c in CASES if c[4] == "pds" and c[0] in done]
    if rb or dash:                                           # Fig. E.3
        fig, ax = plt.subplots(figsize=(7, 4))
        for n in rb + dash:
            t, u, a, e = _series(out, n)
            ax.plot(e["t"], e["total"], "--" if n in dash else "-", label=label[n])
        ax.set_xlabel("t (s)")
        ax.set_ylabel("total energy (J)")
        ax.set_title("Stone wall, RBSM, 9 kN released: total energy (cf. Fig. E.3)")
        ax.legend()
        ax.grid(alpha=0.3)
        fig.tight_layout()
        save(fig, "fig_e3_energy_rbsm.png")
    if "rbsm_zeta0.05" in done:                              # Fig. E.4
        t, u, a, e = _series(out, "rbsm_zeta0.05")
        fig, axs = plt.subplots(3, 1, figsize=(7, 7))
        axs[0].plot(t, a[:, 0], lw=0.5)
        axs[0].set_ylabel("a1 at A (m/s$^2$)")
        axs[0].set_title("Stone wall, RBSM, zeta = 0.05: horizontal acceleration at A (cf. Fig. E.4)")
        axs[1].plot(t, 1e3 * u[:, 0], lw=0.8)
        axs[1].set_ylabel("u1 at A (mm)")
        axs[1].set_xlabel("t (s)")
        axs[1].sharex(axs[0])
        spec = np.abs(np.fft.rfft((a[:, 0] - a[:, 0].mean()) * np.hanning(len(t))))
        freq = np.fft.rfftfreq(len(t), float(t[1] - t[0]))
        axs[2].semilogy(freq[1:], spec[1:] / spec[1:].max(), lw=0.6)
        axs[2].set_xlabel("f (Hz)")
        axs[2].set_ylabel("|FFT a1| (rel.)")
        axs[2].set_ylim(1e-5, 2)
        for ax in axs:
            ax.grid(alpha=0.3)
        fig.tight_layout()
        save(fig, "fig_e4_accel_rbsm.png")
    if rb or dash:
        fig, ax = plt.subplots(figsize=(7, 4))
        for n in rb + dash:
            t, u, a, e = _series(out, n)
            ax.plot(t, 1e3 * u[:, 0], "--" if n in dash else "-", lw=0.8, label=label[n])
        ax.set_xlabel("t (s)")
        ax.set_ylabel("u1 at A (mm)")
        ax.set_title("Stone wall, RBSM: horizontal displacement at A")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        save(fig, "fig_disp_rbsm.png")
    if pds:                                                  # Figs 6.2, 6.3, 6.4
        fig, ax = plt.subplots(figsize=(7, 4))
        for n in pds:
            t, u, a, e = _series(out, n)
            ax.plot(e["t"], 1e6 * e["total"], label=label[n])
        ax.set_xlabel("t (s)")
        ax.set_ylabel("total energy ($\\mu$J)")
        ax.set_title("Stone wall, PDS-FEM, 9 N released: total energy (cf. Fig. 6.2)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        save(fig, "fig_62_energy_pds.png")
        for comp, scale, unit, fname, cf in ((1, 1.0, "a1 at A (m/s$^2$)", "fig_63_accel_pds.png", "Fig. 6.3"),
                                             (0, 1e6, "u1 at A ($\\mu$m)", "fig_64_disp_pds.png", "Fig. 6.4")):
            fig, axs = plt.subplots(len(pds), 1, figsize=(7, 1.5 + 1.3 * len(pds)), sharex=True, squeeze=False)
            for ax, n in zip(axs[:, 0], pds):
                t, u, a, e = _series(out, n)
                y = a[:, 0] if comp == 1 else u[:, 0]
                ax.plot(t, scale * y, lw=0.6)
                ax.set_ylabel(label[n].replace("PDS, ", "").replace(" omega_spin", r" $\omega_s$")
                              .replace("omega0", r"$\omega_0$"), fontsize=8)
                ax.grid(alpha=0.3)
            axs[0, 0].set_title(f"Stone wall, PDS-FEM: {unit.split(' (')[0]} (cf. {cf}); unit {unit.split('(')[1][:-1]}")
            axs[-1, 0].set_xlabel("t (s)")
            fig.tight_layout()
            save(fig, fname)
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="output directory")
    ap.add_argument("--only", default="", help="comma-separated case names (default: all)")
    ap.add_argument("--t-end", type=float, default=None, help="override time.t_end (s) of every case")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    names = [c[0] for c in CASES]
    only = [s for s in args.only.split(",") if s]
    bad = [s for s in only if s not in names]
    if bad:
        sys.stderr.write(f"stone_wall_study: error: unknown case(s) {', '.join(bad)}; known: {', '.join(names)}\n")
        return 2
    from tibrick import runtime

    runtime.ensure("cpu", "f64")
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    t0 = time.perf_counter()
    for name, scene_file, sets, _, _ in CASES:
        if only and name not in only:
            continue
        rows.append(run_case(name, scene_file, sets, out / "runs" / name, args.t_end, args.quiet))
    (out / "table.json").write_text(json.dumps(rows, indent=1) + "\n")
    (out / "table.md").write_text(table_markdown(rows))
    figs = figures(out, rows)
    if not args.quiet:
        print(table_markdown(rows))
        print("figures: " + ", ".join(os.path.relpath(p, out) for p in figs))
        print(f"total {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
