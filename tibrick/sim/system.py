"""What an integrator advances: bodies, force terms and prescribed DOFs (:class:`System`).

* :func:`rbsm_terms` / :func:`rbsm_system`: the RBSM of a model: contact
  springs, and only when asked mortar dashpots (App. F) and rotational damping
  C33 = 2 zeta I33 omega_spin (App. E).
* :func:`pds_terms` / :func:`pds_system`: PDS-FEM (Ch. 5) on the same bodies:
  the triangles' strain energy with the lattice's CFSTE tensors, and the same
  rotational damping when asked.
* :func:`build_model` and :func:`from_scene`: the one path from a scene to a
  model, its system, its lattice theory and its initial state.

A new discretisation adds its operators and terms here (:mod:`tibrick.sim.terms`);
the integrator, sampling, energy accounting and outputs stay as they are.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..geometry import builder
from ..geometry.model import Model
from ..operators import rbsm
from ..theory.continuum import LatticeModel
from ..vocab import EDGES
from .excite import GroundMotion, Pulse, random_state, release_state
from .terms import BlockSparseTerm, PDSAssembled, PDSTerm, spin_damping

if TYPE_CHECKING:
    import scipy.sparse as sp


@dataclass(frozen=True, eq=False)
class System:
    """A model's bodies, the force terms acting on them, and the pulses that drive them.

    Attributes:
      model: the bodies (positions, masses, fixed flags, edges) and their contacts.
      terms: force terms (:mod:`tibrick.sim.terms`), summed by the integrator.
      pulses: prescribed DOFs (:class:`tibrick.sim.excite.Pulse`).
      ground: base motion of the fixed bodies (:class:`tibrick.sim.excite.GroundMotion`)
        or None; the integrator then runs relative to the base (docs/ground.md).
    """

    model: Model
    terms: tuple
    pulses: tuple = ()
    ground: GroundMotion | None = None

    def __post_init__(self):
        object.__setattr__(self, "terms", tuple(self.terms))
        object.__setattr__(self, "pulses", tuple(self.pulses))
        n = self.model.n_bodies
        for p in self.pulses:
            if not isinstance(p, Pulse):
                raise InputError(f"pulses must be tibrick.sim.excite.Pulse, got {type(p).__name__}")
            if not 0 <= p.body < n:
                raise InputError(f"pulse body {p.body} out of range (0..{n - 1})")
            if self.model.fixed[p.body]:
                raise InputError(f"pulse body {p.body} is fixed")
        if self.ground is not None:
            if not isinstance(self.ground, GroundMotion):
                raise InputError(f"ground must be tibrick.sim.excite.GroundMotion, got {type(self.ground).__name__}")
            if self.pulses:
                raise InputError("ground motion and pulses together are not supported: a pulse's DOF "
                                 "would be prescribed relative to the moving base")
            self.ground.base_bodies(self.model)

    def term(self, name: str):
        """The term called ``name``."""
        for t in self.terms:
            if t.name == name:
                return t
        raise KeyError(f"no term {name!r}; the system has {', '.join(t.name for t in self.terms)}")

    def stiffness_matrix(self) -> sp.csr_matrix:
        """K (3N, 3N): the sum of the stiffness terms' matrices (each term's ``matrix()``)."""
        mats = [t.matrix() for t in self.terms if t.kind == "stiffness"]
        if not mats:
            import scipy.sparse as sp

            return sp.csr_matrix((self.model.n_dof, self.model.n_dof))
        return sum(mats[1:], mats[0]).tocsr()

    def damping_matrix(self) -> sp.csr_matrix:
        """C (3N, 3N): the sum of the explicit ("damping") terms' matrices."""
        mats = [t.matrix() for t in self.terms if t.kind == "damping"]
        if not mats:
            import scipy.sparse as sp

            return sp.csr_matrix((self.model.n_dof, self.model.n_dof))
        return sum(mats[1:], mats[0]).tocsr()

    def dt_crit(self, tol: float = 1e-8) -> float:
        """The critical step (s) of the integrator on the free DOFs.

        Undamped velocity Verlet: 2 / omega_max, omega_max^2 the largest eigenvalue
        of M^-1 K.  With explicit damping terms (mortar dashpots, C-hat) on the
        lagged velocity, a mode (omega, c) steps as u_{n+1} = (2 - c dt - omega^2
        dt^2) u_n - (1 - c dt) u_{n-1}, stable while omega^2 dt^2 + 2 c dt < 4
        (Jury), so dt_crit = (sqrt(c^2 + 4 omega^2) - c) / omega^2 with c the largest
        eigenvalue of M^-1 C (bounds taken separately: conservative).  "diagonal"
        terms (the rotational damping) are implicit in the kick and set no bound.

        The model's own springs alone take the cached estimate of
        :func:`tibrick.operators.assemble.dt_crit`, or above
        :data:`tibrick.sim.spectrum.MATRIX_FREE_ABOVE` bodies the same Lanczos run
        matrix-free (:func:`tibrick.sim.spectrum.dt_crit`: no CSR copy, f64)."""
        stiff = [t for t in self.terms if t.kind == "stiffness"]
        damp = [t for t in self.terms if t.kind == "damping"]
        if not damp and len(stiff) == 1 and rbsm.is_springs(self.model, getattr(stiff[0], "op", None)):
            from . import spectrum

            if self.model.n_bodies > spectrum.MATRIX_FREE_ABOVE:   # no CSR to hash or to solve with
                return spectrum.dt_crit(self.model, stiff[0].op, tol)
            # K is assemble.py's sum of the pair operators over the contacts: those arrays key it
            # (10 MB on the ch. 4 wall, against 110 MB of CSR, and no assembly on a hit)
            m = self.model
            pairs = ("pairs", rbsm.contacts_digest(m), rbsm.pair_operators(m, m.k, m.h))
            return _cached_dt_crit(m, tol, pairs, lambda: _assemble().dt_crit(m, tol), ("omega_max", tol))
        # terms on block-sparse operators are keyed by their tables (the assembled PDS of the
        # ch. 4 wall: 11 MB, no assembly; the CSR took 0.3 s to build and hash), others by K
        if all(type(t).matrix is BlockSparseTerm.matrix for t in stiff + damp):
            from .. import diskcache
            from ..operators import blocksparse

            mats = (diskcache.source_digest(blocksparse),) + tuple(
                x for t in stiff + damp for x in (t.kind, t.op.col, t.op.cross_id, t.op.cross, t.op.diag_id, t.op.diag))
        else:
            mats = (self.stiffness_matrix(),) + ((self.damping_matrix(),) if damp else ())
        return _cached_dt_crit(self.model, tol, mats, lambda: self._dt_crit(stiff, damp, tol))

    def _dt_crit(self, stiff, damp, tol):
        assemble = _assemble()
        w = assemble.omega_max_of(self.stiffness_matrix(), self.model, tol)
        c = assemble.omega_max_of(self.damping_matrix(), self.model, tol) ** 2 if damp else 0.0
        if w == 0.0:
            return math.inf if c == 0.0 else 2.0 / c
        return (math.sqrt(c * c + 4.0 * w * w) - c) / (w * w)


def _assemble():
    """:mod:`tibrick.operators.assemble` (scipy.sparse's CSR and Lanczos), imported where a
    cache miss needs it: a warm run never imports scipy.sparse (0.15 s)."""
    from ..operators import assemble

    return assemble


def _cached_dt_crit(model: Model, tol: float, mats: tuple, compute, model_key=None) -> float:
    """dt_crit from :mod:`tibrick.diskcache` when a run before computed it for the same
    matrices (or what determines them: ``mats`` is fed to the key), masses and free
    DOFs (a warm run skips the Lanczos iteration), else ``compute()``, stored there.  ``model_key``: the model's in-memory cache entry of
    omega_max to fill on a hit."""
    from .. import diskcache

    if model_key is not None and model_key in model._cache:
        return float(compute())
    # the key holds the code that computes it (assemble.py's source): a changed algorithm misses
    # the masses and the free DOFs by what makes them (mass_vector, free_dofs: 7 MB on the ch. 4
    # wall, against 2.5 MB)
    k = diskcache.key("dt_crit", tol, diskcache.source_digest("tibrick.operators.assemble"), model.mass,
                      model.inertia, model.fixed, *mats)
    hit = diskcache.get("dt_crit", k)
    if hit is not None and "dt_crit" in hit:
        dtc = math.inf if hit["dt_crit"] is None else float(hit["dt_crit"])
        if model_key is not None and model_key not in model._cache:
            model._cache[model_key] = 0.0 if math.isinf(dtc) else 2.0 / dtc
        return dtc
    dtc = float(compute())
    diskcache.put("dt_crit", k, {"dt_crit": dtc if math.isfinite(dtc) else None})
    return dtc


def rbsm_terms(model: Model, rotational_zeta: float = 0.0, mortar_d: float = 0.0, mortar_dbar: float = 0.0,
               omega_spin_value: float | None = None) -> tuple:
    """The RBSM force terms: springs; dashpots if (d, dbar) != 0; spin damping if zeta > 0."""
    for name, v in (("rotational_zeta", rotational_zeta), ("mortar_d", mortar_d), ("mortar_dbar", mortar_dbar)):
        if not (math.isfinite(v) and v >= 0):
            raise InputError(f"damping {name} must be a finite number >= 0, got {v!r}")
    terms = [BlockSparseTerm(rbsm.springs(model), "stiffness", "springs")]
    if mortar_d > 0 or mortar_dbar > 0:
        terms.append(BlockSparseTerm(rbsm.dashpots(model, mortar_d, mortar_dbar), "damping", "dashpot"))
    if rotational_zeta > 0:
        ws = rbsm.omega_spin(model) if omega_spin_value is None else float(omega_spin_value)
        terms.append(spin_damping(rotational_zeta, ws))
    return tuple(terms)


def rbsm_system(model: Model, damping=None, pulses=()) -> System:
    """The RBSM of a model.

    ``damping``: None (the model's dashpots, no rotational damping), or a dict /
    object with ``rotational_zeta``, ``mortar_d``, ``mortar_dbar`` (the scene's
    [damping]) and optionally ``omega_spin`` (default: the lattice's).
    """
    d, dbar = model.dashpot
    zeta, ws = 0.0, None
    if damping is not None:
        get = damping.get if isinstance(damping, dict) else (lambda k, dflt=None: getattr(damping, k, dflt))
        zeta = float(get("rotational_zeta", 0.0) or 0.0)
        d = float(get("mortar_d", d) or 0.0)
        dbar = float(get("mortar_dbar", dbar) or 0.0)
        ws = get("omega_spin", None)
    return System(model, rbsm_terms(model, zeta, d, dbar, ws), pulses)


#: how PDS's stiffness runs: "triangles" (two passes: triangle stresses, then a per-body
#: gather; :class:`tibrick.sim.terms.PDSTerm`) or "assembled" (the triangles' stiffness
#: summed into 3x3 blocks once, then the RBSM gather); docs/pds.md measures both
PDS_KERNELS = ("assembled", "triangles")


def pds_terms(model: Model, lattice: LatticeModel, rotational_zeta: float = 0.0,
              omega_spin_value: float | None = None, kernel: str = "assembled",
              omega0_ratio: float = 0.0) -> tuple:
    """The PDS-FEM force terms: the triangles' strain energy (:mod:`tibrick.operators.pds`,
    CFSTE's tensors of ``lattice``), run as ``kernel`` (:data:`PDS_KERNELS`); spin
    damping if zeta > 0 (omega_spin: the lattice's).

    ``omega0_ratio`` > 0: the thesis's Ch. 6 model instead, theta eliminated
    (:mod:`tibrick.operators.pds_damping`): the stiffness C(omega0) and the
    rotation-induced damping C^(omega0) on the translations, omega0 = ratio x
    omega_spin, as 3N x 3N blocks whose theta rows are zero (theta stays at its
    initial value; :func:`from_scene` starts it at 0)."""
    if not (math.isfinite(rotational_zeta) and rotational_zeta >= 0):
        raise InputError(f"damping rotational_zeta must be a finite number >= 0, got {rotational_zeta!r}")
    if kernel not in PDS_KERNELS:
        raise InputError(f"PDS kernel {kernel!r}; allowed: {', '.join(PDS_KERNELS)}")
    if omega0_ratio and omega0_ratio > 0:
        return _chat_terms(model, lattice, float(omega0_ratio), kernel)
    from ..operators import pds

    tensors, t = lattice.tensors, lattice.cell.thickness
    key = pds.cache_key(model, tensors, t)
    if kernel == "triangles":
        terms = [PDSTerm(pds.build(model, tensors, t, key=key), "pds")]
    else:                   # K from the disk cache: the discretisation only when it is read
        op = pds.assembled_of(key)
        disc = pds.build(model, tensors, t, key=key) if op is None else \
            (lambda: pds.build(model, tensors, t, key=key))
        terms = [PDSAssembled(disc, "pds", op=op)]
    if rotational_zeta > 0:
        ws = lattice.omega_spin if omega_spin_value is None else float(omega_spin_value)
        terms.append(spin_damping(rotational_zeta, ws))
    return tuple(terms)


def _chat_terms(model: Model, lattice: LatticeModel, ratio: float, kernel: str) -> tuple:
    """Translation-only PDS with C(omega0) and C^(omega0) (thesis Sec. 6.2.2)."""
    from ..operators import pds_damping
    from ..operators.blocksparse import from_matrix

    if kernel != "assembled":
        raise InputError(f"PDS kernel {kernel!r}: the C-hat model (omega0_ratio > 0) runs assembled only")
    try:
        dmp = pds_damping.build(model, lattice, ratio)
    except ValueError as e:
        raise InputError(f"damping.omega0_ratio = {ratio:g}: {e}") from None
    stiff = BlockSparseTerm(from_matrix(dmp.stiffness_matrix(embed_theta=True)), "stiffness", "pds")
    stiff.pds = dmp.pds                      # the triangles, for the per-triangle strain maps
    return (stiff, BlockSparseTerm(from_matrix(dmp.damping_matrix(embed_theta=True)), "damping", "chat"))


def pds_system(model: Model, lattice: LatticeModel, rotational_zeta: float = 0.0, pulses=(),
               kernel: str = "assembled", omega0_ratio: float = 0.0) -> System:
    """The PDS-FEM of a model with the lattice's continuum tensors (``omega0_ratio`` > 0:
    the C-hat model of Ch. 6, :func:`pds_terms`)."""
    return System(model, pds_terms(model, lattice, rotational_zeta, kernel=kernel, omega0_ratio=omega0_ratio),
                  pulses)


# ---------------------------------------------------------------------------- scenes
def build_model(scene) -> Model:
    """The packing of a scene (:class:`tibrick.scene.Scene`)."""
    w, dmp = scene.wall, scene.damping
    dash = (dmp.mortar_d, dmp.mortar_dbar)
    box_patch = bool(scene.boundary.periodic) or (w.pattern == "hex_spheres" and w.shape == "rectangle")
    if w.pattern == "hex_spheres" and not box_patch:
        p = scene.particle
        return builder.build_hex_circle(w.radius, p.radius, p.density, scene.mortar.k, scene.mortar.h,
                                        damping=dash)
    from ..geometry.lattice import box, sphere

    if w.pattern == "hex_spheres":
        shp, dens = sphere(scene.particle.radius), scene.particle.density
    else:
        b = scene.brick
        shp, dens = box(b.a1, b.a2, b.a3), b.density
    nx = w.nx if w.nx is not None else builder.body_count(w.width, shp.half[0])
    ny = w.ny if w.ny is not None else builder.body_count(w.height, shp.half[1])
    if box_patch:
        from ..geometry.box import build_box

        if any(getattr(scene.boundary, e) == "fixed" for e in EDGES):
            raise InputError(f"{scene.path}: boundary: fixed edges are not supported on a lattice box "
                             "(periodic or rectangular sphere patch) in this build")
        return build_box(w.pattern, nx, ny, shp, dens, scene.mortar.k, scene.mortar.h,
                         periodic=scene.boundary.periodic, damping=dash)
    fixed = [e for e in EDGES if getattr(scene.boundary, e) == "fixed"]
    model = builder.build_wall(w.pattern, nx, ny, a=tuple(shp.half), density=dens, k=scene.mortar.k,
                               h=scene.mortar.h, edges=w.edges, fixed=fixed, damping=dash)
    if getattr(w, "opening", ()):
        from ..geometry.openings import cut

        model = cut(model, w.opening, scene.path)
    return model


@dataclass(frozen=True, eq=False)
class SceneSetup:
    """A scene turned into what a run needs: the system, its lattice theory, the
    initial displacement (None: at rest) and the source body."""

    system: System
    lattice: LatticeModel
    u0: np.ndarray | None
    source: int

    @property
    def model(self) -> Model:
        return self.system.model


def from_scene(scene) -> SceneSetup:
    """The one scene -> system path: model, terms (only those the scene asks for),
    pulses, initial state (release / random excitations) and the lattice."""
    model = build_model(scene)
    lattice = LatticeModel.from_scene(scene)
    dmp = scene.damping
    if scene.method == "pds":
        if dmp.omega0_ratio > 0:
            from ..theory import damped

            why = damped.refusal(lattice, dmp.omega0_ratio)
            if why is not None:
                raise InputError(f"{scene.path}: damping.omega0_ratio = {dmp.omega0_ratio:g}: {why}")
        terms = pds_terms(model, lattice, dmp.rotational_zeta, lattice.omega_spin,
                          omega0_ratio=dmp.omega0_ratio)
    else:
        terms = rbsm_terms(model, dmp.rotational_zeta, dmp.mortar_d, dmp.mortar_dbar, lattice.omega_spin)
    absorbing = scene.boundary.absorbing_edges()
    if absorbing:
        from .absorbing import absorbing_term

        terms = tuple(terms) + (absorbing_term(model, lattice, absorbing, scene.boundary.absorber,
                                               scene.boundary.layer or 0),)
    pulses, u0, stiff, ground = [], None, None, None
    for ex in scene.excitation:
        if ex.kind == "pulse":
            pulses.append(Pulse.at(model, ex.at, ex.dof, ex.amplitude, ex.omega))
            continue
        if ex.kind == "ground":
            ground = GroundMotion.from_file(ex.record, ex.edge, ex.scale, ex.dof)
            continue
        if ex.kind == "random":
            u = random_state(model, ex.amplitude, ex.seed or 0)
        else:
            if stiff is None and scene.method == "pds":
                stiff = System(model, terms).stiffness_matrix()
                if dmp.omega0_ratio > 0:         # no theta in the C-hat model: hold it in the static solve
                    theta = np.zeros(model.n_dof)
                    theta[2::3] = abs(stiff).max()
                    import scipy.sparse as sp

                    stiff = (stiff + sp.diags(theta)).tocsr()
            u = release_state(model, ex.edge, ex.force, stiffness=stiff)
        u0 = u if u0 is None else u0 + u
    if u0 is not None and scene.method == "pds" and dmp.omega0_ratio > 0:
        u0 = u0.copy()
        u0[:, 2] = 0.0                       # the C-hat model has no theta (eliminated, Sec. 6.1)
    source = pulses[0].body if pulses else model.center_body()
    return SceneSetup(System(model, terms, pulses, ground), lattice, u0, source)
