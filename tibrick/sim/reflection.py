"""Reflection coefficients of a wall's edge (free, fixed, absorbing), measured by simulation.

:func:`measure` launches a plane wave packet at the right edge of a running-bond
wall, at normal incidence or at 45 degrees, and compares the wall with the same
wall extended to the right (the *reference*: the edge far away) at a probe in
front of the edge:

* the packet: a Ricker wavelet u = pol R(s - s0), R(s) = (1 - 2 pi^2 s^2 / lam^2)
  exp(-pi^2 s^2 / lam^2) (peak wavenumber 1 / lam), s = n.x the distance along
  the propagation direction n, with the velocity v = -c pol R'(s - s0) of a
  packet running along +n at the lattice's long-wave speed c of that wave type
  (pol: the p- or s-polarisation of :meth:`~tibrick.theory.continuum.LatticeModel.speed_modes`);
* the reflected wave: the difference of the two walls' motion at the probe P
  (the average over the bodies within ``probe_radius`` of it), which is all that
  the edge sends back (the top, bottom and left edges are the same in both walls
  and cancel); the incident wave: the reference's motion at P mirrored in the
  face, where the packet arrives after the reflected wave's path (a free edge
  then gives 1 however much the lattice disperses the packet on its way);
* the amplitude ratio max_t |du| / max_t |u_ref| (vector norms of (u1, u2)) and
  the energy ratio int |dv|^2 dt / int |v_ref|^2 dt (the flux ratio at the
  probe for a reflected wave of the incident's type and speed; for a converted
  wave at 45 deg it is the ratio of the squared velocities only).

The probe sits ``depth`` in front of the face, outside an absorbing layer, at
mid-height, in front of the point where the 45-degree ray reflects back to it
(tools/reflection.py runs the table of docs/boundaries.md).
"""
from __future__ import annotations

import math

import numpy as np

from ..geometry import builder
from ..theory.continuum import LatticeModel
from ..vocab import BOUNDARY_KINDS as EDGE_KINDS


def ricker(s, lam):
    """(R, dR/ds) of the Ricker wavelet of peak wavenumber 1 / lam at s."""
    q = (math.pi * np.asarray(s, float) / lam) ** 2
    e = np.exp(-q)
    r = (1.0 - 2.0 * q) * e
    dr = (np.pi / lam) ** 2 * np.asarray(s, float) * e * (-6.0 + 4.0 * q)
    return r, dr


def measure(wave: str = "p", angle: float = 0.0, edge: str = "absorbing", absorber: str = "layer",
            layer: int = 20, wavelength_bricks: float = 10.0, depth: float | None = None,
            height: float | None = None, probe_radius: float = 0.05, a=(0.03, 0.015, 0.02),
            density: float = 1850.0, k: float = 5.12e11, h: float = 2.22e11, dt_safety: float = 0.9,
            precision: str = "f64", dashpots: bool = True, layer_room: int = 20, cache: dict | None = None, dt: float | None = None,
            every: int = 1) -> dict:
    """The reflection of a ``wave`` ("p" | "s") packet of wavelength
    ``wavelength_bricks`` brick lengths (2 a1) at ``angle`` (0 or 45 deg) off the
    normal of the right edge, of kind ``edge`` (``absorber``, ``layer`` bodies when
    absorbing).  Returns a dict: amplitude (ratio), energy (ratio), the incident
    and reflected peaks (m), the geometry and the run's dt."""
    from .absorbing import absorbing_term
    from .integrator import Integrator
    from .system import System, rbsm_terms

    if wave not in ("p", "s"):
        raise ValueError(f"wave {wave!r}; allowed: p, s")
    if edge not in EDGE_KINDS:
        raise ValueError(f"edge {edge!r}; allowed: {', '.join(EDGE_KINDS)}")
    a1, a2, a3 = a
    lm = LatticeModel.bricks("running_bond", 2 * a1, 2 * a2, 2 * a3, density, k, h)
    lam = wavelength_bricks * 2 * a1
    th = math.radians(angle)
    n = np.array([math.cos(th), math.sin(th)])
    lamv, vec = np.linalg.eigh(lm.acoustic_tensor([angle])[0])
    ip = int(np.argmax(np.abs(vec.T @ n)))              # the quasi-longitudinal eigenvector
    i = ip if wave == "p" else 1 - ip
    pol = vec[:, i] * (1.0 if vec[:, i] @ (n if wave == "p" else np.array([-n[1], n[0]])) >= 0 else -1.0)
    c = math.sqrt(max(lamv[i], 0.0) / lm.rho_eff)
    cmax = float(lm.speeds_by_polarisation([angle])["p"][0])
    depth = layer_room * 2 * a1 + 0.5 * lam + 0.3 if depth is None else float(depth)
    lead = 1.3 * lam                        # the packet's centre this far before the probe (along n)
    tail = 1.2 * lam                        # and this much packet behind it
    # the probe at (-depth, 0), the face at x = 0; the reflected ray that reaches the probe
    # left the face at y = -depth tan(angle) (p -> p)
    y_q = -depth * math.tan(th)
    sep = 2 * depth / math.cos(th)          # path of the reflected ray beyond the probe's incident
    t_end = (lead + 1.0 * lam + sep) / c * 1.05
    far = cmax * t_end                      # what any wave crosses within the record
    if height is None:                      # top and bottom edges act alike in both walls and cancel
        height = 2 * max(abs(y_q) + 2.0 * lam, 0.3 * far)
    width = depth + lead * math.cos(th) + tail + 0.3 * lam + (abs(y_q) + 0.5 * height) * math.tan(th)
    ny = int(math.ceil(height / (2 * a2) / 2)) * 2
    nx_t = int(math.ceil(width / (2 * a1)))
    # the reference's own far edge: nothing it sends back reaches the image point within the record
    ext = depth + lam + 0.5 * max(far - lead - 2 * depth, 0.0)
    nx_r = nx_t + int(math.ceil(ext / (2 * a1))) + 2

    def wall(nx, fixed=()):
        return builder.build_wall("running_bond", nx, ny, a=a, density=density, k=k, h=h, fixed=fixed)

    mt = wall(nx_t, ("right",) if edge == "fixed" else ())
    mr = wall(nx_r)
    right = mt.edge_bodies("right")         # the tested face at x = 0, mid-height at y = 0 (both walls)
    shift = np.array([float((mt.x[right, 0] + mt.half[right, 0]).max()), 0.0])
    # the same bodies sit at the same places: align the reference's left edge with the test's
    off_r = (mt.x[0] - mr.x[0])
    xt = mt.x - shift
    xr = mr.x + off_r - shift
    terms_t = list(rbsm_terms(mt))
    if edge == "absorbing":
        terms_t.append(absorbing_term(mt, lm, ("right",), absorber, layer, dashpots))
    st, sr = System(mt, terms_t), System(mr, rbsm_terms(mr))
    crit = {"test": st.dt_crit(), "ref": sr.dt_crit()}      # each estimate once: they cost seconds
    dt_c = min(crit.values())
    dt = dt_safety * dt_c if dt is None else float(dt)   # give one dt to share a reference between edges
    if dt > dt_c:
        raise ValueError(f"dt = {dt:.4g} s is above dt_crit = {dt_c:.4g} s")
    steps = int(math.ceil(t_end / dt / every))
    P = np.array([-depth, 0.0])
    image = np.array([depth, 0.0])          # P mirrored in the face: the reference's wave there has run
                                            # the reflected wave's path, so dispersion cancels in the ratio
    s0 = float(P @ n) - lead

    out = {}
    key = (wave, float(angle), wavelength_bricks, depth, height, probe_radius, tuple(a), density, k, h,
           dt, precision, every)
    runs = [("test", st, xt)]
    if cache is not None and key in cache:
        out["ref"] = cache[key]
    else:
        runs.append(("ref", sr, xr))
    for name, sys_, x in runs:
        sim = Integrator(sys_, dt, precision=precision, dt_crit=crit[name])
        r, dr = ricker(x @ n - s0, lam)
        u = np.zeros((len(x), 3))
        v = np.zeros((len(x), 3))
        u[:, :2] = r[:, None] * pol
        v[:, :2] = -c * dr[:, None] * pol
        sim.set_state(u, v)
        probes = [np.flatnonzero(np.hypot(*(x - q).T) <= probe_radius) for q in (P, image)]
        if name == "test":
            probes = probes[:1]
        us, vs = [], []
        for _ in range(steps):
            sim.advance(every, check=False)
            u_all, v_all = sim.displacements(), sim.velocities()
            us.append([u_all[b, :2].mean(0) for b in probes])
            vs.append([v_all[b, :2].mean(0) for b in probes])
        sim.check_finite()
        out[name] = (np.array(us), np.array(vs))
    if cache is not None:
        cache[key] = out["ref"]
    du = out["test"][0][:, 0] - out["ref"][0][:, 0]
    dv = out["test"][1][:, 0] - out["ref"][1][:, 0]
    inc = float(np.linalg.norm(out["ref"][0][:, 1], axis=1).max())
    ref = float(np.linalg.norm(du, axis=1).max())
    e_inc = float(np.sum(out["ref"][1][:, 1] ** 2))
    e_ref = float(np.sum(dv ** 2))
    return dict(wave=wave, angle=float(angle), edge=edge, absorber=absorber if edge == "absorbing" else None,
                layer=layer if (edge == "absorbing" and absorber == "layer") else None,
                amplitude=ref / inc, energy=e_ref / e_inc, incident=inc, reflected=ref,
                wavelength=lam, depth=depth, speed=c, bodies=(mt.n_bodies, mr.n_bodies),
                nx=(nx_t, nx_r), ny=ny, dt=dt, steps=steps * every)
