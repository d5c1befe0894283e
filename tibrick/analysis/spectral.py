"""Double FFT (space x time) of narrow strips and the dispersion ridges in it.

The thesis (Sec. 3.4.3, 4.4.3) checks the three continuum forms against a
simulation by Fourier transforming, in time and along the strip, the rotation
of the bodies in two thin domains (horizontal and vertical) through the
rotational source, and drawing the analytic omega(xi) curves over the
amplitude contour (Figs 3.12-3.14, 4.10-4.12).  This module does that
quantitatively:

1. :func:`strip_spectrum`: |F(xi, omega)| of a strip signal (n_t, n_x), Hann
   windows in both directions, linear detrend in time, zero padding, +/- xi
   folded (a point source sends waves both ways along a strip).
2. :func:`extract_ridge`: at each xi the spectral peak within a band around a
   branch, refined to sub-bin accuracy, NaN where there is no significant peak.
3. :func:`branch_errors`, :func:`median_rel_err`, :func:`valid_range`: binned
   relative errors of a model's branch against the extracted ridge and the
   largest xi a_i up to which they stay under a tolerance.
4. :func:`analyse_strip`, :func:`dispersion_table`: all models x branches x
   strips, the rows of ``tibrick verify``'s ``"dispersion"`` list.
5. :func:`plot_spectrum`: the contour of log|F| with the branches overlaid.

The ridge is always located near the branch of the *reference* model, the
exact discrete dispersion of the method that made the data (where the data
are): **CFIS** for RBSM runs, **PDS** (PDS-FEM's own Bloch dispersion,
:meth:`tibrick.theory.continuum.LatticeModel.pds_matrix`) for PDS runs
(:data:`tibrick.vocab.EXACT_MODEL`).  Every model is then judged by
``|omega_model - omega_peak| / omega_peak``: a poor model is measured against
the data, never against whatever its own band happens to contain.  On a PDS
run the ranges of CFSTE and CFIS are thus the ranges over which PDS-FEM
agrees with them.  :func:`analytic_ranges` gives the same ranges from the
analytic curves alone (one model's branches against another's, same bins).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Iterable, Mapping, Sequence

import numpy as np

from ..vocab import BRANCHES, DISPERSION_MODELS, MODELS

#: which DOF each branch is read from: along-strip translation, transverse translation, rotation
BRANCH_COMPONENT = {"p": "u_along", "s": "u_across", "r": "theta3"}
COMPONENTS = ("u_along", "u_across", "theta3")

__all__ = [
    "MODELS", "BRANCHES", "BRANCH_COMPONENT", "COMPONENTS",
    "strip_spectrum", "extract_ridge", "branch_errors", "median_rel_err", "valid_range",
    "StripSamples", "StripAnalysis", "analyse_strip", "dispersion_table", "plot_spectrum",
    "project_components", "synthetic_strip", "component_weights", "verlet_omega", "verlet_unmap",
    "analytic_ranges", "DISPERSION_MODELS",
]


# --------------------------------------------------------------------------
# the double FFT

def _window(name, n: int) -> np.ndarray:
    if name is None or name in ("none", "boxcar", "rect", "rectangular"):
        return np.ones(n)
    from scipy.signal import get_window
    return get_window(name, n, fftbins=False)


def strip_spectrum(data, dt_sample: float, dx: float, window="hann", detrend: bool = True,
                   pad: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Amplitude spectrum over (xi, omega) of a strip signal.

    Args:
      data: (n_t, n_x) real samples, rows in time (uniform step ``dt_sample``),
        columns along the strip (uniform spacing ``dx``).
      window: window applied in both directions (``"hann"``, any name
        :func:`scipy.signal.get_window` knows, or ``None`` for none).
      detrend: remove a linear trend in time from every column first.
      pad: zero padding factor in both directions (FFT lengths ``pad * n``).

    Returns:
      xi (n_xi,) rad/m from 0 to the Nyquist ``pi / dx``; omega (n_w,) rad/s
      from 0 to ``pi / dt_sample``; amp (n_w, n_xi).  The sign of xi is folded,
      ``amp(|xi|) = sqrt(|F(xi)|^2 + |F(-xi)|^2)``, so a wave travelling either
      way along the strip shows at |xi|.  Normalised so that a travelling wave
      ``A cos(xi0 x - omega0 t)`` on bin centres peaks at ``amp = A``.
    """
    d = np.asarray(data, float)
    if d.ndim != 2 or min(d.shape) < 4:
        raise ValueError(f"strip data must be (n_t, n_x) with n_t, n_x >= 4, got {d.shape}")
    if not (dt_sample > 0 and dx > 0):
        raise ValueError("dt_sample and dx must be > 0")
    if not np.all(np.isfinite(d)):
        raise ValueError("strip data contain non-finite values")
    pad = max(1, int(pad))
    n_t, n_x = d.shape
    if detrend:
        from scipy.signal import detrend as _detrend
        d = _detrend(d, axis=0, type="linear")
    wt = _window(window, n_t)
    wx = _window(window, n_x)
    d = d * wt[:, None] * wx[None, :]
    nt_fft, nx_fft = pad * n_t, pad * n_x
    f = np.fft.fft2(d, s=(nt_fft, nx_fft))
    scale = 2.0 / (wt.sum() * wx.sum())
    n_w = nt_fft // 2 + 1
    n_xi = nx_fft // 2 + 1
    f = f[:n_w]                                         # omega >= 0
    pos = np.abs(f[:, :n_xi]) ** 2                      # xi = 0 .. Nyquist
    neg = np.zeros_like(pos)
    # xi = -k dxi lives in column nx_fft - k (k = 1 .. n_xi-1); Nyquist (even length) only once
    k = np.arange(1, n_xi)
    kk = k[nx_fft - k != k]
    neg[:, kk] = np.abs(f[:, nx_fft - kk]) ** 2
    amp = scale * np.sqrt(pos + neg)
    xi = 2 * math.pi * np.arange(n_xi) / (nx_fft * dx)
    omega = 2 * math.pi * np.arange(n_w) / (nt_fft * dt_sample)
    return xi, omega, amp


# --------------------------------------------------------------------------
# ridges

def extract_ridge(xi, omega, amp, branch_omega, band_rel: float = 0.15, min_rel_amp: float = 0.01,
                  min_snr: float = 8.0, min_band: float | None = None,
                  min_omega: float = 0.0, min_amp: float = 0.0,
                  min_rel_band: float = 0.1) -> np.ndarray:
    """The ridge of a spectrum near one analytic branch.

    At each xi column the candidates are the local maxima of the column
    within ``branch_omega * (1 -/+ band_rel)`` (widened to at least
    ``+/- min_band`` rad/s; default two grid steps of ``omega``) that are
    significant: at least ``min_rel_amp`` times the spectrum's maximum,
    ``min_amp`` (an absolute floor, e.g. set from a stronger DOF), ``min_snr``
    times the spectrum's median (the noise and leakage floor: pure noise never
    reaches that), and ``min_rel_band`` times the largest candidate in the band
    (window side lobes, -31 dB for Hann, never qualify).  Of these the one
    *nearest* the branch is taken: a weak true ridge wins over a strong
    unrelated feature in the same band (a point source seen along a line also
    shows the stationary frequencies of obliquely travelling waves).  A
    maximum on the band edge of a slope is no local maximum and is not taken.
    The peak is refined by a parabola through the log amplitudes of the three
    grid points around it (exact for a Gaussian, close for a Hann main lobe).

    Args:
      xi (n_xi,), omega (n_w,) ascending uniform, amp (n_w, n_xi): as from
        :func:`strip_spectrum`.
      branch_omega (n_xi,): the branch (rad/s) at each xi; NaN or <= 0 skips.
      min_omega: columns whose branch lies below this (rad/s) are skipped (the
        spectral resolution: below ~3 bins of ``2 pi / T`` the positive and
        negative frequency lobes overlap).

    Returns:
      omega_peak (n_xi,) rad/s, NaN where there is no significant peak.
    """
    xi = np.asarray(xi, float)
    omega = np.asarray(omega, float)
    amp = np.asarray(amp, float)
    bw = np.asarray(branch_omega, float)
    if amp.shape != (len(omega), len(xi)) or bw.shape != xi.shape:
        raise ValueError(f"shapes: amp {amp.shape}, omega {omega.shape}, xi {xi.shape}, "
                         f"branch_omega {bw.shape}")
    out = np.full(len(xi), np.nan)
    if amp.size == 0 or not np.any(amp > 0):
        return out
    dw = float(omega[1] - omega[0])
    half_min = 2 * dw if min_band is None else float(min_band)
    peak_floor = max(min_rel_amp * float(amp.max()), min_snr * float(np.median(amp)), float(min_amp))
    n_w = len(omega)
    for j in range(len(xi)):
        w0 = bw[j]
        if not np.isfinite(w0) or w0 <= 0 or w0 < min_omega:
            continue
        half = max(band_rel * w0, half_min)
        lo = max(int(math.floor((w0 - half - omega[0]) / dw)), 1)
        hi = min(int(math.ceil((w0 + half - omega[0]) / dw)), n_w - 2)
        if hi - lo < 2:
            continue
        col = amp[:, j]
        seg = col[lo:hi + 1]
        is_max = (seg >= col[lo - 1:hi]) & (seg >= col[lo + 1:hi + 2]) & (seg >= peak_floor)
        if not is_max.any():
            continue
        cand = np.flatnonzero(is_max)
        cand = cand[seg[cand] >= min_rel_band * seg[cand].max()]
        k = lo + int(cand[np.argmin(np.abs(omega[lo + cand] - w0))])
        c = col[k]
        left, right = col[k - 1], col[k + 1]
        if left > 0 and right > 0:
            la, lc, lr = math.log(left), math.log(c), math.log(right)
            den = la - 2 * lc + lr
            delta = 0.5 * (la - lr) / den if den < 0 else 0.0
        else:
            delta = 0.0
        out[j] = omega[k] + float(np.clip(delta, -0.5, 0.5)) * dw
    return out


# --------------------------------------------------------------------------
# errors and ranges

def _rel_err(omega_peak, omega_model) -> np.ndarray:
    wp = np.asarray(omega_peak, float)
    wm = np.asarray(omega_model, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.abs(wm - wp) / wp
    e[~(np.isfinite(wp) & (wp > 0))] = np.nan
    return e


def branch_errors(xi_a, omega_peak, omega_model, bins) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Relative errors of a model branch against a ridge, binned in xi a_i.

    ``rel = |omega_model - omega_peak| / omega_peak`` at every xi where the
    ridge exists (a negative ``omega_model``, an imaginary frequency of a
    truncated form, counts with its sign, so its error exceeds 1).

    Args:
      xi_a (n,), omega_peak (n,) (NaN = no peak), omega_model (n,).
      bins: bin edges in xi a_i (ascending), or an int number of equal bins
        over [0, max(xi_a)].

    Returns:
      (centres (n_bins,), median relative error per bin (NaN where a bin has
      no ridge point), count (n_bins,) of ridge points per bin).
    """
    xa = np.asarray(xi_a, float)
    if np.ndim(bins) == 0:
        edges = np.linspace(0.0, float(np.nanmax(xa)), int(bins) + 1)
    else:
        edges = np.asarray(bins, float)
    e = _rel_err(omega_peak, omega_model)
    ok = np.isfinite(e)
    idx = np.digitize(xa, edges) - 1
    idx[xa == edges[-1]] = len(edges) - 2                 # right edge belongs to the last bin
    n_bins = len(edges) - 1
    med = np.full(n_bins, np.nan)
    cnt = np.zeros(n_bins, int)
    for b in range(n_bins):
        sel = ok & (idx == b)
        cnt[b] = int(sel.sum())
        if cnt[b]:
            med[b] = float(np.median(e[sel]))
    return 0.5 * (edges[:-1] + edges[1:]), med, cnt


def median_rel_err(omega_peak, omega_model) -> float:
    """Median of ``|omega_model - omega_peak| / omega_peak`` over the ridge points (NaN if none)."""
    e = _rel_err(omega_peak, omega_model)
    e = e[np.isfinite(e)]
    return float(np.median(e)) if e.size else float("nan")


def valid_range(xi_a, rel_err, tol: float = 0.02, xi_a_max: float | None = None) -> float:
    """Largest xi a_i up to which a (binned, median) relative error stays under ``tol``.

    Bins are walked upwards from xi = 0, skipping empty ones (NaN).  At the
    first bin whose error exceeds ``tol`` the crossing is interpolated
    linearly from the previous bin (or from an error of 0 at xi a_i = 0, where
    all three continuum forms are exact).  If no bin fails, the answer is
    ``xi_a_max`` (e.g. the last bin's upper edge) or else the last bin centre
    with data.  NaN if there are no data at all.

    Args:
      xi_a (n,): bin centres, ascending; rel_err (n,): binned errors.
    """
    xa = np.asarray(xi_a, float)
    er = np.asarray(rel_err, float)
    prev_x, prev_e = 0.0, 0.0
    last = None
    for x, e in zip(xa, er):
        if not np.isfinite(e):
            continue
        if e > tol:
            if e <= prev_e:                                # cannot happen with prev_e <= tol < e
                return float(prev_x)
            return float(prev_x + (tol - prev_e) / (e - prev_e) * (x - prev_x))
        prev_x, prev_e, last = float(x), float(e), float(x)
    if last is None:
        return float("nan")
    return float(xi_a_max) if xi_a_max is not None else last


def verlet_unmap(omega_num, dt: float) -> np.ndarray:
    """Inverse of :func:`verlet_omega`: ``(2 / dt) sin(omega_num dt / 2)``, the exact
    frequency of a mode that velocity Verlet runs at ``omega_num``."""
    w = np.asarray(omega_num, float)
    return (2.0 / dt) * np.sin(w * dt / 2)


def verlet_omega(omega, dt: float) -> np.ndarray:
    """The frequency velocity Verlet (central differences) with step ``dt`` gives a
    mode of exact frequency omega: ``(2 / dt) arcsin(omega dt / 2)`` (from
    ``4 / dt^2 sin^2(omega_num dt / 2) = omega^2``), NaN where ``omega dt / 2 > 1``
    (unstable).  The sign of omega (negative: imaginary) is kept."""
    w = np.asarray(omega, float)
    x = np.abs(w) * dt / 2
    with np.errstate(invalid="ignore"):
        out = np.sign(w) * (2.0 / dt) * np.arcsin(np.where(x <= 1.0, x, np.nan))
    return out


# --------------------------------------------------------------------------
# whole strips

@dataclass(frozen=True)
class StripSamples:
    """Samples of one strip: bodies along a line, averaged across the strip width.

    t (n_t,) s, uniform; x (n_x,) m along the strip, uniform spacing;
    u (n_t, n_x, 3) the (u1, u2, theta3) in the global frame; angle_deg the
    strip's direction (0 horizontal, 90 vertical).
    """

    name: str
    angle_deg: float
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t)))

    @property
    def dx(self) -> float:
        return float(np.median(np.abs(np.diff(self.x))))


def project_components(u, angle_deg: float) -> dict[str, np.ndarray]:
    """(n_t, n_x, 3) (u1, u2, theta3) -> {"u_along", "u_across", "theta3"} (n_t, n_x) each."""
    u = np.asarray(u, float)
    th = math.radians(angle_deg)
    c, s = math.cos(th), math.sin(th)
    return {"u_along": c * u[..., 0] + s * u[..., 1],
            "u_across": -s * u[..., 0] + c * u[..., 1],
            "theta3": u[..., 2]}


def component_weights(lattice) -> dict[str, float]:
    """Factors that put the DOFs' amplitudes in common units (m): 1 for the
    translations, the radius of gyration ``sqrt(I33 / m)`` for theta3 (equal
    kinetic energy per unit amplitude).  Significance thresholds are taken
    relative to the strongest wave of a strip in these units, so that a DOF
    carrying only round-off (a rotational source on a symmetry line leaves the
    along-strip translation exactly zero) yields no ridge."""
    rg = math.sqrt(float(lattice.inertia[2]) / float(lattice.mass))
    return {"u_along": 1.0, "u_across": 1.0, "theta3": rg}


@dataclass
class StripAnalysis:
    """Everything :func:`analyse_strip` computed for one strip (for tables and plots)."""

    name: str
    angle_deg: float
    a: float                                   # the a_i that makes xi dimensionless
    xi: np.ndarray                             # (n_xi,) rad/m
    omega: np.ndarray                          # (n_w,) rad/s
    amp: dict[str, np.ndarray]                 # component -> (n_w, n_xi)
    ridges: dict[str, np.ndarray]              # branch -> (n_xi,) omega_peak (NaN = none)
    model_branches: dict[str, dict[str, np.ndarray]]   # model -> branch -> (n_xi,), reference included
    bin_edges: np.ndarray
    reference: str = "cfis"                    # the model whose branches the ridges were sought near
    weights: dict[str, float] = field(default_factory=lambda: dict.fromkeys(COMPONENTS, 1.0))
    xi_min: float = 0.0                        # rad/m: columns below are unresolved (left out)
    omega_min: float = 0.0                     # rad/s: branch frequencies below are left out
    integrator_dt: float | None = None         # Verlet step the ridges were mapped back from
    ridges_raw: dict[str, np.ndarray] = field(default_factory=dict)   # as in the spectrum
    binned: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    rows: list[dict] = field(default_factory=list)

    @property
    def xi_a(self) -> np.ndarray:
        return self.xi * self.a

    def overlays(self, models: Sequence[str]) -> dict[str, dict[str, np.ndarray]]:
        """Model branches on the spectrum's frequency axis (through Verlet if a step is set)."""
        if not self.integrator_dt:
            return {m: self.model_branches[m] for m in models}
        return {m: {b: verlet_omega(w, self.integrator_dt) for b, w in self.model_branches[m].items()}
                for m in models}

    def combined_amp(self) -> np.ndarray:
        """Pixelwise maximum of the three DOFs' spectra in common units (theta3 times
        the radius of gyration, see :func:`component_weights`): a DOF that a strip
        does not move (e.g. u1 on the symmetry line of a rotational source) stays dark."""
        return np.max([a * self.weights.get(c, 1.0) for c, a in self.amp.items()], axis=0)


def analyse_strip(strip: StripSamples, lattice, models: Sequence[str] = MODELS,
                  branches: Sequence[str] = BRANCHES, *, tol: float = 0.02, bin_width: float = 0.1,
                  band_rel: float = 0.15, min_rel_amp: float = 1e-3, min_snr: float = 8.0,
                  window="hann", pad: int = 2, detrend: bool = True,
                  min_lobes: float = 4.0, integrator_dt: float | None = None,
                  reference: str = "cfis") -> StripAnalysis:
    """Spectra, ridges and per-model errors of one strip.

    Each branch is read from the DOF it is polarised in along the strip
    (:data:`BRANCH_COMPONENT`: p from the along-strip translation, s from the
    transverse one, r from theta3).  The ridge is found near the branch of
    ``reference`` (``"cfis"``, the exact dispersion of RBSM; ``"pds"`` for a
    PDS-FEM run; any of :data:`~tibrick.vocab.DISPERSION_MODELS`); columns
    whose reference frequency is below ``min_lobes`` resolution bins
    ``2 pi / T``, or whose xi is below ``min_lobes`` bins ``2 pi / L``, are
    left out (unresolved).  Errors are binned in xi a_i with ``bin_width``
    from 0 to the strip's Nyquist ``pi / dx * a_i``; each row has the median
    error over all ridge points (``median_rel_err``), that of the worst bin
    (``max_bin_rel_err``) and the valid range (``xi_a_valid_max``).

    ``integrator_dt``: the time step of a velocity-Verlet run.  The ridge is
    then sought near the reference branch as Verlet runs it (:func:`verlet_omega`)
    and mapped back to exact time (:func:`verlet_unmap`) before any model is
    judged, so that the time-stepping's own dispersion (``+(omega dt)^2 / 24``
    relative: 0.2 % for bricks at dt = 1 us, 24 % for the r-wave of spheres at
    0.9 dt_crit) is not charged to the continuum forms.  ``ridges`` then hold
    the mapped-back values, ``ridges_raw`` the frequencies in the spectrum.

    ``lattice`` is a :class:`tibrick.theory.continuum.LatticeModel`.
    """
    for m in (reference, *models):
        if m not in DISPERSION_MODELS:
            raise ValueError(f"model {m!r}; allowed: {', '.join(DISPERSION_MODELS)}")
    t = np.asarray(strip.t, float)
    x = np.asarray(strip.x, float)
    u = np.asarray(strip.u, float)
    if u.shape != (len(t), len(x), 3):
        raise ValueError(f"strip {strip.name!r}: u must be (n_t, n_x, 3) = ({len(t)}, {len(x)}, 3), "
                         f"got {u.shape}")
    dt, dx = strip.dt, strip.dx
    comps = project_components(u, strip.angle_deg)
    amp = {}
    xi = omega = None
    for name in COMPONENTS:
        xi, omega, amp[name] = strip_spectrum(comps[name], dt, dx, window=window,
                                              detrend=detrend, pad=pad)
    weights = component_weights(lattice)
    strongest = max(float(amp[c].max()) * weights[c] for c in COMPONENTS)
    a = float(lattice.xi_scale(strip.angle_deg))
    t_len = len(t) * dt
    l_len = len(x) * dx
    min_omega = min_lobes * 2 * math.pi / t_len
    min_xi = min_lobes * 2 * math.pi / l_len
    xs = np.maximum(xi, 1e-9 * xi[1])                   # branches() wants xi > 0
    model_branches = {m: lattice.branches(xs, strip.angle_deg, m) for m in dict.fromkeys((reference, *models))}
    ridges, ridges_raw = {}, {}
    for b in branches:
        ref = model_branches[reference][b].copy()
        if integrator_dt:
            ref = verlet_omega(ref, integrator_dt)
        ref[xi < min_xi] = np.nan
        comp = BRANCH_COMPONENT[b]
        ridges[b] = extract_ridge(xi, omega, amp[comp], ref, band_rel=band_rel, min_rel_amp=0.0,
                                  min_amp=min_rel_amp * strongest / weights[comp],
                                  min_snr=min_snr, min_omega=min_omega)
        ridges_raw[b] = ridges[b]
        if integrator_dt:
            ridges[b] = verlet_unmap(ridges[b], integrator_dt)
    xa = xi * a
    nyq = xa[-1]
    edges = np.arange(0.0, nyq + 1e-12, bin_width)
    if edges[-1] < nyq - 1e-9:
        edges = np.append(edges, nyq)
    res = StripAnalysis(name=strip.name, angle_deg=float(strip.angle_deg), a=a, xi=xi, omega=omega,
                        amp=amp, ridges=ridges, model_branches=model_branches, bin_edges=edges,
                        xi_min=min_xi, omega_min=min_omega, weights=weights,
                        integrator_dt=integrator_dt, ridges_raw=ridges_raw, reference=reference)
    for m in models:
        for b in branches:
            wm = model_branches[m][b]
            cen, med, cnt = branch_errors(xa, ridges[b], wm, edges)
            res.binned[(m, b)] = (cen, med, cnt)
            last = np.nonzero(cnt)[0]
            top = float(edges[last[-1] + 1]) if last.size else None
            vr = valid_range(cen, med, tol=tol, xi_a_max=top)
            mre = median_rel_err(ridges[b], wm)
            worst = float(np.nanmax(med)) if np.any(np.isfinite(med)) else None
            res.rows.append({
                "model": m, "branch": b, "strip": strip.name, "reference": reference,
                "median_rel_err": mre if math.isfinite(mre) else None,
                "max_bin_rel_err": worst,            # the worst bin's median: "within x wherever resolved"
                "xi_a_valid_max": vr if math.isfinite(vr) else None,
                "n_bins": int((cnt > 0).sum()),
                "angle_deg": float(strip.angle_deg),
                "component": BRANCH_COMPONENT[b],
                "n_points": int(cnt.sum()),
            })
    return res


def dispersion_table(strips: Iterable[StripSamples] | Mapping[str, StripSamples], lattice,
                     models: Sequence[str] = MODELS, branches: Sequence[str] = BRANCHES,
                     **kwargs) -> list[dict]:
    """Rows ``{"model", "branch", "strip", "median_rel_err", "xi_a_valid_max", "n_bins", ...}``
    for every strip x model x branch (keyword arguments as :func:`analyse_strip`)."""
    if isinstance(strips, Mapping):
        strips = strips.values()
    rows: list[dict] = []
    for s in strips:
        rows.extend(analyse_strip(s, lattice, models, branches, **kwargs).rows)
    return rows


def analytic_ranges(lattice, models: Sequence[str], reference: str = "cfis",
                    angles_deg: Sequence[float] = (0.0, 90.0), branches: Sequence[str] = BRANCHES, *,
                    tol: float = 0.02, bin_width: float = 0.1, xi_a_max: float = 0.5 * math.pi,
                    n: int = 400) -> list[dict]:
    """Applicability ranges of models against a reference from the analytic curves alone.

    Along each direction the branches of ``model`` and ``reference``
    (:meth:`~tibrick.theory.continuum.LatticeModel.branches`) are sampled at
    ``n`` points of xi a_i in (0, ``xi_a_max``] (default pi/2, the Nyquist of a
    strip of bodies), the error ``|omega_model - omega_ref| / omega_ref`` is
    binned as for a run (:func:`branch_errors`, bins ``bin_width`` from 0) and
    :func:`valid_range` gives the largest xi a_i up to which it stays under ``tol``:
    what :func:`analyse_strip` measures from a perfect ridge of ``reference``.

    Returns rows {"model", "reference", "branch", "angle_deg", "xi_a_valid_max",
    "max_rel_err"} (the latter over the whole interval).
    """
    rows = []
    for ang in angles_deg:
        a = float(lattice.xi_scale(ang))
        xa = xi_a_max * (np.arange(n) + 1.0) / n
        ref = lattice.branches(xa / a, ang, reference)
        edges = np.arange(0.0, xi_a_max + 1e-12, bin_width)
        if edges[-1] < xi_a_max - 1e-9:
            edges = np.append(edges, xi_a_max)
        for m in models:
            br = lattice.branches(xa / a, ang, m)
            for b in branches:
                cen, med, _ = branch_errors(xa, ref[b], br[b], edges)
                rows.append({"model": m, "reference": reference, "branch": b, "angle_deg": float(ang),
                             "xi_a_valid_max": valid_range(cen, med, tol=tol, xi_a_max=float(edges[-1])),
                             "max_rel_err": float(np.nanmax(_rel_err(ref[b], br[b])))})
    return rows


def synthetic_strip(lattice, angle_deg: float, name: str | None = None, *, n_x: int = 301,
                    dx: float | None = None, t_end: float = 2.0e-3, dt_sample: float = 1.0e-5,
                    amplitudes: Mapping[str, float] | None = None, n_waves: int = 400,
                    xi_a_band: tuple[float, float] | None = None, noise: float = 0.05,
                    model: str = "cfis", phases: str = "source", seed: int = 0,
                    integrator_dt: float | None = None) -> StripSamples:
    """A strip of travelling Bloch waves with a known dispersion relation (for validation).

    ``u(x_n, t) = Re sum_k A_k Q_k exp(i(s_k xi_k x_n - omega_b(xi_k) t + phi_k))``
    over ``n_waves`` random wavenumbers per branch in ``xi_a_band`` (default:
    0 to the strip's Nyquist), with
    Q_k the branch's mode shape (u1, u2, theta3) of ``model`` (so each branch
    shows in the DOFs it moves), bodies at spacing ``dx`` (default 2 a_i: one
    body per course or per brick along the strip), sampled every
    ``dt_sample`` for ``t_end``.  Gaussian noise of ``noise`` times each DOF's
    rms is added.  ``amplitudes`` per branch (default p 0.1, s 0.3, r 1: the
    weak p and s of a rotational source).

    ``phases="source"``: every wave is sent both ways (s = +1 and -1) with
    phase 0 at x = 0, t = 0, i.e. an impulse at the strip's centre, as along
    a strip through a point source; the spectrum is then smooth along xi.
    ``phases="random"``: a diffuse field, random phases and one random
    direction per wave; neighbouring wavenumbers within a resolution bin then
    interfere at random, and the ridge at fixed xi scatters by about
    ``v_g * 2 pi / L`` (a relative error ~ one xi bin over xi at long waves).
    ``integrator_dt``: run every wave at the frequency velocity Verlet with
    that step would give it (:func:`verlet_omega`), like a simulation.
    """
    if phases not in ("source", "random"):
        raise ValueError(f"phases must be 'source' or 'random', not {phases!r}")
    rng = np.random.default_rng(seed)
    amps = {"p": 0.1, "s": 0.3, "r": 1.0} if amplitudes is None else dict(amplitudes)
    a = lattice.xi_scale(angle_deg)
    dx = 2 * a if dx is None else float(dx)
    lo, hi = xi_a_band if xi_a_band is not None else (0.0, math.pi * a / dx)
    t = np.arange(int(round(t_end / dt_sample))) * dt_sample
    x = (np.arange(n_x) - n_x // 2) * dx
    th = math.radians(angle_deg)
    u = np.zeros((len(t), n_x, 3), complex)
    for b, amp_b in amps.items():
        if amp_b == 0:
            continue
        if phases == "random":
            xi = np.sort(rng.uniform(max(lo, 1e-6), hi, n_waves) / a)
        else:
            xi = (lo + (hi - lo) * (np.arange(n_waves) + 0.5) / n_waves) / a
        w_b = lattice.branches(xi, angle_deg, model)[b]
        w_all, vec = lattice.modes(lattice.polar(xi, angle_deg), model)
        j = np.argmin(np.abs(w_all - w_b[:, None]), axis=1)
        if integrator_dt:
            w_b = verlet_omega(w_b, integrator_dt)
        q = vec[np.arange(len(xi)), :, j]                        # (K, 3) mode shapes
        q = q / np.abs(q).max(axis=1, keepdims=True)             # largest DOF = 1
        c = amp_b * (rng.uniform(0.5, 1.0, len(xi)) if phases == "random" else np.ones(len(xi)))
        if phases == "random":
            sgn = rng.choice([-1.0, 1.0], len(xi))
            c = c * np.exp(1j * rng.uniform(0, 2 * math.pi, len(xi)))
        else:
            sgn = np.concatenate([np.ones(len(xi)), -np.ones(len(xi))])
            xi, w_b, q, c = (np.concatenate([v, v]) for v in (xi, w_b, q, c))
        q = np.where(sgn[:, None] > 0, q, np.conj(q))            # Q(-xi) = conj Q(xi)
        et = np.exp(-1j * np.outer(t, np.abs(w_b)))             # (n_t, K)
        ex = np.exp(1j * np.outer(sgn * xi, x))                  # (K, n_x)
        for comp in range(3):
            u[:, :, comp] += (et * (c * q[:, comp])[None, :]) @ ex
    u = u.real
    for comp in range(3):
        rms = float(np.sqrt(np.mean(u[:, :, comp] ** 2)))
        if noise > 0 and rms > 0:
            u[:, :, comp] += noise * rms * rng.standard_normal(u[:, :, comp].shape)
    return StripSamples(name=name or ("horizontal" if abs(math.cos(th)) > 0.5 else "vertical"),
                        angle_deg=float(angle_deg), t=t, x=x, u=u)


# --------------------------------------------------------------------------
# figures

BRANCH_COLORS = {"p": "tab:red", "s": "tab:green", "r": "goldenrod"}
MODEL_STYLES = {"gec": (":", 1.8), "cfste": ("--", 1.8), "cfis": ("-", 1.6), "pds": ("-.", 1.8)}


def plot_spectrum(path, xi_a, omega, amp, overlays: Mapping[str, Mapping[str, np.ndarray]] | None = None,
                  ridges: Mapping[str, np.ndarray] | None = None, title: str | None = None,
                  xlabel: str = r"$\xi\,a_i$", db_range: float = 40.0, omega_max: float | None = None):
    """Contour of log|F| over (xi a_i, omega) with analytic branches overlaid (PNG).

    Args:
      xi_a (n_xi,), omega (n_w,), amp (n_w, n_xi).
      overlays: ``{model: {branch: omega(xi) (n_xi,)}}``, p red, s green, r
        gold, one line style per model (GEC dotted, CFSTE dashed, CFIS solid,
        PDS dash-dotted), as the analytic curves of Figs 4.10-4.12.
      ridges: ``{branch: omega_peak (n_xi,)}``, drawn as orange points (the
        thesis's "numerical relation").
      db_range: the colour scale spans this many dB below the maximum.
      omega_max: upper omega limit (default: 1.25 x the highest overlay, or all).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xa = np.asarray(xi_a, float)
    om = np.asarray(omega, float)
    am = np.asarray(amp, float)
    top = am.max() if am.size and am.max() > 0 else 1.0
    db = 20 * np.log10(np.maximum(am / top, 10 ** (-db_range / 20)))
    fig, ax = plt.subplots(figsize=(7.0, 4.8), dpi=120)
    mesh = ax.pcolormesh(xa, om, db, shading="nearest", cmap="Greys", vmin=-db_range, vmax=0.0,
                         rasterized=True)
    fig.colorbar(mesh, ax=ax, label=r"$20\log_{10}|F|/|F|_{max}$ (dB)")
    hi = 0.0
    for model, brs in (overlays or {}).items():
        ls, lw = MODEL_STYLES.get(model, ("-.", 1.4))
        for b, w in brs.items():
            w = np.asarray(w, float)
            wp = np.where(w >= 0, w, np.nan)
            ax.plot(xa, wp, ls, color=BRANCH_COLORS.get(b, "tab:blue"), lw=lw)
            if np.any(np.isfinite(wp)):
                hi = max(hi, float(np.nanmax(wp)))
    for b, w in (ridges or {}).items():
        w = np.asarray(w, float)
        if np.any(np.isfinite(w)):
            ax.plot(xa, w, ".", color="darkorange", ms=2.0, alpha=0.8)
    handles = [plt.Line2D([], [], color=c, lw=2, label=f"{b}-wave") for b, c in BRANCH_COLORS.items()]
    for model in (overlays or {}):
        ls, lw = MODEL_STYLES.get(model, ("-.", 1.4))
        handles.append(plt.Line2D([], [], ls=ls, color="k", lw=lw, label=model.upper()))
    if ridges:
        handles.append(plt.Line2D([], [], ls="", marker=".", color="darkorange", label="FFT ridge"))
    ax.legend(handles=handles, loc="upper right", fontsize=8, ncol=2, framealpha=0.85)
    ymax = omega_max if omega_max is not None else (1.25 * hi if hi > 0 else float(om[-1]))
    ax.set_ylim(0, min(ymax, float(om[-1])))
    ax.set_xlim(0, float(xa[-1]))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(r"$\omega$ (rad/s)")
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
