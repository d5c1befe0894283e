"""Openings (windows, doors) cut out of a built wall: :func:`cut`.

The rule: **a block is removed, whole, when its centre lies strictly inside an
opening** (the rectangle ``at`` +- ``size`` / 2, m, in the model's coordinates);
a block cut by an opening's edge whose centre lies outside it, or exactly on its
edge, stays whole.  Openings may overlap: a block inside any of them goes.

The cut is a separate step after the builder (:mod:`tibrick.geometry.builder`):
the kept bodies keep their positions, shapes and masses, the contacts between
two kept bodies are kept as they are (a contact's geometry does not depend on
the other bodies), the edge sets keep their surviving bodies, and the origin
stays that of the whole wall (positions are relative to the centre of the wall
before the cut).  It is refused (InputError, exit 2) when an opening removes no
block, when nothing is left, or when the rest is not one connected piece (every
body must stay joined to every other through contacts: no island inside a
window, no part cut off).
"""
from __future__ import annotations

from dataclasses import replace as _replace

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import InputError
from .model import Model


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:g}" for x in v) + "]"


def inside(x: np.ndarray, at, size, scale: float) -> np.ndarray:
    """(N,) bool: centres ``x`` (N, 2) strictly inside the rectangle ``at`` +- ``size`` / 2
    (a centre within 1e-9 ``scale`` of its edge counts as on the edge: kept)."""
    x = np.asarray(x, float)
    half = 0.5 * np.asarray(size, float)
    d = np.abs(x - np.asarray(at, float)) - half
    return np.all(d < -1e-9 * scale, axis=1)


def removed_mask(model: Model, openings) -> np.ndarray:
    """(N,) bool: the bodies of ``model`` that ``openings`` (objects or dicts with
    ``at`` and ``size``) remove."""
    gone = np.zeros(model.n_bodies, bool)
    for o in openings:
        at, size = _get(o, "at"), _get(o, "size")
        gone |= inside(model.x, at, size, model.scale)
    return gone


def _get(o, k):
    return o[k] if isinstance(o, dict) else getattr(o, k)


def subset(model: Model, keep: np.ndarray) -> Model:
    """The model of the bodies ``keep`` (N,) bool: bodies renumbered in order, the
    contacts between kept bodies, edge sets and ``meta["course"]`` restricted; the
    origin unchanged."""
    keep = np.asarray(keep, bool)
    new = np.full(model.n_bodies, -1, np.int64)
    new[keep] = np.arange(int(keep.sum()))
    ca, cb = model.contact_a, model.contact_b
    ck = keep[ca] & keep[cb]
    edges = {k: new[v[keep[v]]] for k, v in model.edges.items()}
    meta = dict(model.meta)
    for k, v in model.meta.items():
        if isinstance(v, np.ndarray) and v.shape[:1] == (model.n_bodies,):
            meta[k] = v[keep]
    return _replace(model, x=model.x[keep], shape_id=model.shape_id[keep], half=model.half[keep],
                    mass=model.mass[keep], inertia=model.inertia[keep], fixed=model.fixed[keep],
                    contact_a=new[ca[ck]], contact_b=new[cb[ck]], contact_type=model.contact_type[ck],
                    edges=edges, meta=meta, _cache={})


def cut(model: Model, openings, file: str = "<scene>", key: str = "wall.opening") -> Model:
    """``model`` without the bodies inside ``openings`` (see the module docstring for
    the rule and the refusals; errors name ``file`` and ``key[i]``)."""
    openings = list(openings)
    if not openings:
        return model
    gone = np.zeros(model.n_bodies, bool)
    for i, o in enumerate(openings):
        at, size = _get(o, "at"), _get(o, "size")
        mine = inside(model.x, at, size, model.scale)
        if not mine.any():
            raise InputError(f"{file}: {key}[{i}].size = {_fmt(size)}: the opening at {_fmt(at)} removes no "
                             f"block (a block goes when its centre lies inside the opening): make it at least "
                             f"one block ({2 * model.scale:g} m) across, over a block's centre")
        gone |= mine
    keep = ~gone
    if not keep.any():
        raise InputError(f"{file}: {key} = {len(openings)} opening(s): they remove every block of the wall; "
                         f"leave some wall")
    out = subset(model, keep)
    n = out.n_bodies
    graph = sp.coo_matrix((np.ones(out.n_contacts), (out.contact_a, out.contact_b)), shape=(n, n))
    ncomp, label = connected_components(graph, directed=False)
    if ncomp > 1:
        sizes = np.bincount(label)
        main = int(np.argmax(sizes))
        loose = np.flatnonzero(label != main)
        # the opening nearest to the loose bodies names the key
        c = out.x[loose].mean(0)
        i = int(np.argmin([np.hypot(*(np.asarray(_get(o, "at"), float) - c)) for o in openings]))
        raise InputError(f"{file}: {key}[{i}].at = {_fmt(_get(openings[i], 'at'))}: the openings cut "
                         f"{len(loose)} block(s) around ({c[0]:.3g}, {c[1]:.3g}) m off the rest of the wall "
                         f"({ncomp} pieces); every block must stay joined to the wall: move or resize the "
                         f"opening(s)")
    out.meta["openings"] = [dict(at=list(map(float, _get(o, "at"))), size=list(map(float, _get(o, "size"))))
                            for o in openings]
    out.meta["removed"] = int(gone.sum())
    return out
