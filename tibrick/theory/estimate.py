"""k and h from measured wave speeds (thesis Sec. 4.5).

The long-wave speeds of a lattice are c(k, h) = sqrt(k) g(h/k), homogeneous of
degree 1/2.  ``fit_kh`` minimises the relative misfit
sum_i (c_model_i / c_meas_i - 1)^2 over (log k, log h): a coarse scan of h/k
with the optimal k scale in closed form, then scipy's least_squares, and
reports standard errors from the Jacobian (s^2 (J^T J)^-1, s^2 = RSS / (n - 2)).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
import math

import numpy as np
from scipy import optimize, stats

from .continuum import LatticeModel
from ..errors import InputError
from ..vocab import WAVES


@dataclass(frozen=True)
class SpeedData:
    """Measured speeds: angle_deg (n,), speed (n,) m/s, wave (n,) each "p" or "s"."""

    angle_deg: np.ndarray
    speed: np.ndarray
    wave: tuple[str, ...]
    source: str = "<data>"


def read_speeds_csv(path) -> SpeedData:
    """Read ``angle_deg,speed,wave`` rows (header required); one-line InputError on mistakes."""
    path = str(path)
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise InputError(f"{path}: cannot read speeds file: {exc.strerror}") from None
    rows = [r for r in rows if r and any(x.strip() for x in r) and not r[0].lstrip().startswith("#")]
    want = ["angle_deg", "speed", "wave"]
    if not rows or [x.strip() for x in rows[0]] != want:
        got = ",".join(rows[0]) if rows else "(empty file)"
        raise InputError(f"{path}: header = {got!r}: must be exactly 'angle_deg,speed,wave'")
    ang, spd, wav = [], [], []
    for lineno, r in enumerate(rows[1:], start=2):
        if len(r) != 3:
            raise InputError(f"{path}: row {lineno} = {','.join(r)!r}: must have 3 fields angle_deg,speed,wave")
        try:
            a, s = float(r[0]), float(r[1])
        except ValueError:
            raise InputError(f"{path}: row {lineno} = {','.join(r)!r}: angle_deg and speed must be numbers") from None
        w = r[2].strip().lower()
        if w not in WAVES:
            raise InputError(f"{path}: row {lineno}: wave = {r[2].strip()!r}: allowed: p, s")
        if not (math.isfinite(s) and s > 0):
            raise InputError(f"{path}: row {lineno}: speed = {r[1].strip()}: must be a positive number (m/s)")
        if not math.isfinite(a):
            raise InputError(f"{path}: row {lineno}: angle_deg = {r[0].strip()}: must be finite")
        ang.append(a)
        spd.append(s)
        wav.append(w)
    if len(ang) < 2:
        raise InputError(f"{path}: {len(ang)} speed row(s): at least 2 are needed to fit k and h")
    return SpeedData(np.array(ang), np.array(spd), tuple(wav), source=path)


@dataclass
class FitResult:
    k: float
    h: float
    k_std: float | None
    h_std: float | None
    k_ci95: tuple[float, float] | None
    h_ci95: tuple[float, float] | None
    correlation: float | None
    rms_rel_residual: float
    residuals: list[dict] = field(default_factory=list)
    n: int = 0
    note: str = ""

    def to_dict(self) -> dict:
        return {
            "k": self.k, "h": self.h, "k_std": self.k_std, "h_std": self.h_std,
            "k_ci95": list(self.k_ci95) if self.k_ci95 else None,
            "h_ci95": list(self.h_ci95) if self.h_ci95 else None,
            "correlation": self.correlation, "rms_rel_residual": self.rms_rel_residual,
            "n": self.n, "residuals": self.residuals, "note": self.note,
        }


def model_speeds(lm: LatticeModel, k: float, h: float, data: SpeedData) -> np.ndarray:
    """Predicted speeds of ``data``'s (angle, wave) pairs for springs (k, h).

    A measured p-wave is the quasi-longitudinal one, so waves are labelled by
    polarisation here, not by which is faster."""
    sp = lm.with_springs(k, h).speeds_by_polarisation(data.angle_deg)
    return np.where(np.array(data.wave) == "p", sp["p"], sp["s"])


def fit_kh(lm: LatticeModel, data: SpeedData, eta_range=(1e-5, 1e1)) -> FitResult:
    """Least-squares k and h of ``lm``'s lattice (geometry and density kept) to ``data``."""
    meas = np.asarray(data.speed, float)
    n = len(meas)
    if n < 2:
        raise InputError(f"{data.source}: {n} speed(s): at least 2 are needed to fit k and h")
    if len(set(zip(np.round(data.angle_deg, 9), data.wave))) < 2:
        raise InputError(f"{data.source}: all speeds are of one wave at one angle: "
                         "k and h need two different (angle, wave) measurements")

    def g(eta):                                          # speeds for k = 1, h = eta
        return model_speeds(lm, 1.0, eta, data)

    # scan h/k; for each, the best sqrt(k) of sum (sqrt(k) g / c - 1)^2 is closed-form
    best = None
    for eta in np.geomspace(*eta_range, 141):
        r = g(eta) / meas
        sk = r.sum() / (r @ r)
        cost = float(((sk * r - 1) ** 2).sum())
        if best is None or cost < best[0]:
            best = (cost, sk * sk, eta)
    _, k0, eta0 = best

    def resid(p):
        k, h = math.exp(p[0]), math.exp(p[1])
        return model_speeds(lm, k, h, data) / meas - 1.0

    sol = optimize.least_squares(resid, [math.log(k0), math.log(k0 * eta0)], x_scale="jac",
                                 xtol=1e-14, ftol=1e-14, gtol=1e-14)
    k, h = math.exp(sol.x[0]), math.exp(sol.x[1])
    res = sol.fun
    dof = n - 2
    k_std = h_std = corr = None
    k_ci = h_ci = None
    note = ""
    jac = sol.jac
    if dof > 0:
        s2 = float(res @ res) / dof
        try:
            cov = s2 * np.linalg.inv(jac.T @ jac)            # covariance of (log k, log h)
            tq = float(stats.t.ppf(0.975, dof))
            sl = np.sqrt(np.diag(cov))
            k_std, h_std = k * sl[0], h * sl[1]
            corr = float(cov[0, 1] / (sl[0] * sl[1])) if sl.all() else None
            k_ci = (k * math.exp(-tq * sl[0]), k * math.exp(tq * sl[0]))
            h_ci = (h * math.exp(-tq * sl[1]), h * math.exp(tq * sl[1]))
        except np.linalg.LinAlgError:
            note = "k and h are not both determined by these measurements (singular Jacobian)"
    else:
        note = "exactly determined (2 measurements): no residual left to estimate the uncertainty"
    pred = model_speeds(lm, k, h, data)
    rows = [{"angle_deg": float(a), "wave": w, "measured": float(m), "predicted": float(p),
             "rel_residual": float(p / m - 1)} for a, w, m, p in zip(data.angle_deg, data.wave, meas, pred)]
    return FitResult(k=k, h=h, k_std=k_std, h_std=h_std, k_ci95=k_ci, h_ci95=h_ci, correlation=corr,
                     rms_rel_residual=float(np.sqrt(np.mean(res ** 2))), residuals=rows, n=n, note=note)
