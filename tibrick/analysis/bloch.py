"""Exact test of a simulation against its own Bloch dispersion on a doubly periodic supercell.

On a periodic box (:func:`tibrick.geometry.box.build_box`) every normal mode is a
Bloch wave ``q_j = e_b(xi) exp(i xi . x_j)`` at an allowed wave vector, with
omega_b(xi) and e_b(xi) the eigenpairs of the method's exact Bloch matrix,
``D(xi) e = omega^2 M e``: CFIS for RBSM, PDS's own (``model="pds"``,
:meth:`tibrick.theory.continuum.LatticeModel.pds_matrix`) for a PDS-FEM run
(:data:`tibrick.vocab.EXACT_MODEL`).  From the full field u_j(t) of a run
started in a random state, the modal amplitude

    A_b(xi, t) = e_b(xi)^H M sum_j q_j(t) exp(-i xi . x_j)

is a sum of exp(+-i omega t) alone, so its spectral peak gives the simulated
frequency of that branch at that xi.  Velocity Verlet shifts the frequency of
a linear system exactly by ``sin(omega_num dt / 2) = omega dt / 2``; that is
undone with the run's dt, and what remains is compared with the model.
"""
from __future__ import annotations

import math

import numpy as np


def peak_frequency(signal, dt_sample: float, pad: int = 16) -> tuple[float, float]:
    """|omega| (rad/s) and peak magnitude of the strongest line of a complex signal
    (Hann window, zero padding, parabolic interpolation of the log magnitude)."""
    s = np.asarray(signal, complex)
    n = len(s)
    win = np.hanning(n)
    nfft = int(2 ** math.ceil(math.log2(n * pad)))
    spec = np.abs(np.fft.fft(s * win, nfft))
    k = int(np.argmax(spec))
    lm1, l0, lp1 = (np.log(max(spec[(k + d) % nfft], 1e-300)) for d in (-1, 0, 1))
    den = lm1 - 2 * l0 + lp1
    delta = 0.5 * (lm1 - lp1) / den if den != 0 else 0.0
    f = np.fft.fftfreq(nfft, dt_sample)
    df = f[1] - f[0]
    freq = f[k] + delta * df
    return abs(2 * math.pi * freq), float(spec[k])


def verlet_to_exact(omega_num, dt: float):
    """Undo velocity Verlet's frequency shift: omega = 2/dt sin(omega_num dt / 2)."""
    return 2.0 / dt * np.sin(0.5 * np.asarray(omega_num) * dt)


def bloch_comparison(x, t, u, lattice, xis, dt_step: float, mass_diag=None, min_rel_amp: float = 1e-3,
                     model: str = "cfis"):
    """Simulated against a model's frequencies at each allowed wave vector and branch.

    Args:
      x: (N, 2) body centres; t: (n_t,) sample times (uniform); u: (n_t, N, 3).
      lattice: :class:`~tibrick.theory.continuum.LatticeModel`; xis: (M, 2) wave vectors.
      dt_step: the integrator's time step (for the Verlet correction).
      mass_diag: (3,) the cell's (m, m, I33), or (N, 3) per body (default: the lattice's).
      min_rel_amp: skip modes whose peak is below this fraction of the strongest.
      model: the exact dispersion of the method that ran: ``"cfis"`` (RBSM) or
        ``"pds"`` (PDS-FEM); its mode shapes e_b(xi) project the field.

    Returns a list of rows {"xi": [x, y], "xi_a": |xi| a, "branch": 0..2 (ascending),
    "model", "omega_model", "omega_cfis" (CFIS's branch b at xi, for comparison),
    "omega_sim", "rel_err" = |omega_sim / omega_model - 1|, "amp"}.
    """
    x = np.asarray(x, float)
    u = np.asarray(u, float)
    t = np.asarray(t, float)
    dts = float(t[1] - t[0])
    md = lattice.mass_diag if mass_diag is None else np.asarray(mass_diag, float)
    per_body = md.ndim == 2
    omega, vec = lattice.modes(xis, model)
    omega_cfis = omega if model == "cfis" else lattice.omega(xis, "cfis")
    rows = []
    a = float(np.mean(lattice.lengths))
    for n, xi in enumerate(np.asarray(xis, float)):
        ph = np.exp(-1j * (x @ xi))                                   # (N,)
        if per_body:                                                  # sum_j M_j q_j e^{-i xi.x_j}
            uh = np.einsum("tjc,jc->tc", u, ph[:, None] * md)         # (n_t, 3)
        else:
            uh = np.einsum("tjc,j->tc", u, ph)                        # (n_t, 3)
        for b in range(3):
            amp_t = uh @ np.conj(vec[n, :, b]) if per_body else uh @ (np.conj(vec[n, :, b]) * md)
            w_num, peak = peak_frequency(amp_t, dts)
            rows.append({"xi": [float(xi[0]), float(xi[1])], "xi_a": float(np.hypot(*xi) * a), "branch": b,
                         "model": model, "omega_model": float(omega[n, b]),
                         "omega_cfis": float(omega_cfis[n, b]),
                         "omega_sim": float(verlet_to_exact(w_num, dt_step)), "amp": peak})
    top = max(r["amp"] for r in rows) if rows else 1.0
    out = []
    for r in rows:
        if r["amp"] < min_rel_amp * top:
            continue
        r["rel_err"] = abs(r["omega_sim"] / r["omega_model"] - 1.0)
        out.append(r)
    return out


def verify_periodic(run_dir, tol: float = 5e-3) -> dict | None:
    """The periodic check of a run directory with ``field.npz`` (None without one).

    Everything comes from the run directory (:mod:`tibrick.rundir`): the field, the
    allowed wave vectors ``xis`` and the masses ``mass_diag`` stored with it at write
    time, and the lattice and ``scene.method`` from ``scene.toml``; no model is
    rebuilt.  The reference is the method's exact dispersion
    (:data:`tibrick.vocab.EXACT_MODEL`: CFIS for RBSM, PDS for PDS-FEM).  An
    old ``field.npz`` without ``xis`` gives None, with a warning.

    Returns {"model", "n_wavevectors", "n_modes", "max_rel_err", "median_rel_err",
    "n_within_tol", "tol", "passed", "modes": [rows of :func:`bloch_comparison`]}.
    """
    from pathlib import Path
    import warnings

    from .. import rundir
    from ..theory.continuum import LatticeModel
    from ..vocab import EXACT_MODEL

    run_dir = Path(run_dir)
    if not (run_dir / rundir.FIELD_FILE).is_file():
        return None
    z = rundir.read_field(run_dir)
    if "xis" not in z:
        warnings.warn(f"{run_dir / rundir.FIELD_FILE}: no 'xis' (written by an older tibrick): "
                      "the periodic check is skipped; rerun the scene", stacklevel=2)
        return None
    scene = rundir.read_scene(run_dir)
    lattice = LatticeModel.from_scene(scene)
    model = EXACT_MODEL[scene.method]
    xis = np.asarray(z["xis"], float)
    rows = bloch_comparison(z["x"], z["t"], z["u"], lattice, xis, z["dt"], mass_diag=z.get("mass_diag"),
                            model=model)
    err = np.array([r["rel_err"] for r in rows])
    n_ok = int((err <= tol).sum())
    return {"model": model, "n_wavevectors": int(len(xis)), "n_modes": len(rows), "max_rel_err": float(err.max()),
            "median_rel_err": float(np.median(err)), "n_within_tol": n_ok, "tol": tol,
            "passed": bool(n_ok == len(rows) and len({tuple(r["xi"]) for r in rows}) >= 20), "modes": rows}
