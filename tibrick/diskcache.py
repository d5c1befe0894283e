"""A small on-disk cache of results that are costly to compute and cheap to key.

Used for dt_crit (a Lanczos run of 1 to 20 s on large walls): the second run of the
same scene finds it by a hash of what determines it (the contacts and their operators,
or the assembled stiffness and damping matrices, the masses and the free DOFs), so a
warm run pays the hash only; and for a packing's contacts, its block-sparse operators
and its PDS discretisation (:func:`get_arrays`, :func:`put_arrays`: .npy records in one file;
:func:`tibrick.geometry.builder.find_contacts`,
:func:`tibrick.operators.blocksparse.from_pairs`, :func:`tibrick.operators.pds.build`).

Where: ``$TIBRICK_CACHE_DIR``, else ``~/.cache/tibrick``; ``TIBRICK_CACHE_DIR=off``
(or an empty value) turns the cache off.  Entries are small JSON files named by the
key; a missing, unreadable or foreign entry is a miss, and a write that fails (a
read-only home) is skipped: the cache never changes a result, only its cost.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path
import sys

import numpy as np

VERSION = 1

#: packings of BODIES_MIN to BODIES_MAX bodies keep their costly set-up here (contacts,
#: block-sparse operators, PDS discretisations): smaller ones rebuild it in a few tens of
#: milliseconds, larger entries would pass 50 MB to 0.3 GB each
BODIES_MIN, BODIES_MAX = 20_000, 1_000_000


def sized(n: int) -> bool:
    """Whether a packing of n bodies keeps its set-up in the cache (BODIES_MIN to BODIES_MAX)."""
    return BODIES_MIN <= n <= BODIES_MAX


def cache_dir() -> Path | None:
    """The cache folder, or None when the cache is off."""
    val = os.environ.get("TIBRICK_CACHE_DIR")
    if val is not None:
        return None if val.strip() in ("", "off", "0") else Path(val)
    return Path.home() / ".cache" / "tibrick"


#: the hash of the keys: SHA-256 (OpenSSL's, with the CPU's SHA instructions where it has them):
#: 1.56 GB/s on the project's Zen 3 machine against 0.53 GB/s for hashlib's BLAKE2b, and a warm
#: run of the ch. 4 wall hashes 30 MB (its contacts, pairs and dt_crit keys: 52 ms -> 20 ms,
#: measured)
HASH = "sha256"


def _hasher():
    return hashlib.new(HASH)


def key(*parts) -> str:
    """A hex digest (40 characters) of ``parts``: numpy arrays (dtype, shape and bytes),
    scipy.sparse matrices (as CSR), numbers and strings."""
    h = _hasher()
    sparse = sys.modules.get("scipy.sparse")     # not imported: no part is a scipy.sparse matrix
    for p in parts:
        if sparse is not None and sparse.issparse(p):
            m = sparse.csr_matrix(p)
            m.sort_indices()
            parts_ = ("csr", m.shape, m.indptr, m.indices, m.data)
            for q in parts_:
                _feed(h, q)
        else:
            _feed(h, p)
    return h.hexdigest()[:40]


def source_digest(module) -> str:
    """A digest of a module's source file (part of a key, so that a changed
    algorithm misses the entries of the old one).  ``module``: the module, or its
    dotted name (its file is then found without importing it)."""
    try:
        if isinstance(module, str):
            import importlib.util

            path = importlib.util.find_spec(module).origin
        else:
            path = module.__file__
        h = _hasher()
        h.update(Path(path).read_bytes())
        return h.hexdigest()[:32]
    except (OSError, TypeError, AttributeError, ImportError, ValueError):
        return "unknown"


def _feed(h, p) -> None:
    if isinstance(p, np.ndarray):
        a = np.ascontiguousarray(p)
        h.update(f"nd{a.dtype.str}{a.shape}".encode())
        h.update(a.view(np.uint8).reshape(-1).data)
    else:
        h.update(f"{type(p).__name__}:{p!r};".encode())


def get(kind: str, k: str) -> dict | None:
    d = cache_dir()
    if d is None:
        return None
    try:
        val = json.loads((d / kind / f"{k}.json").read_text())
    except (OSError, ValueError):
        return None
    return val if isinstance(val, dict) and val.get("version") == VERSION else None


def put(kind: str, k: str, value: dict) -> None:
    d = cache_dir()
    if d is None:
        return
    _store(d / kind, f"{k}.json", lambda tmp: tmp.write_text(json.dumps({"version": VERSION, **value})))


def _store(folder: Path, name: str, write) -> bool:
    """``write(tmp_path)``, then renamed to folder / name (False when it failed: the
    cache is skipped, never an error)."""
    tmp = folder / f".{name}.{os.getpid()}.tmp{Path(name).suffix}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        write(tmp)
        os.replace(tmp, folder / name)
        return True
    except (OSError, ValueError):          # (ValueError: arrays numpy will not store unpickled)
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        return False


ARRAYS_MAX_BYTES = 1 << 30        # the array entries of a kind together; the oldest go first beyond it
#: an array entry's file: a JSON line ``{"version": VERSION, "names": [...]}``, then each
#: array as a .npy record (numpy.lib.format), in that order.  An .npz was read 3 to 5 times
#: slower: zipfile checks each member's CRC-32 (the ch. 4 wall's contacts and springs, 13 MB,
#: in a warm run: 27 ms -> 8 to 12 ms, measured)
ARRAYS_SUFFIX = ".arrays"


def get_arrays(kind: str, k: str) -> dict | None:
    """The arrays :func:`put_arrays` stored under ``k`` (None: a miss)."""
    from numpy.lib import format as npy

    d = cache_dir()
    if d is None:
        return None
    try:
        with open(d / kind / f"{k}{ARRAYS_SUFFIX}", "rb") as f:
            head = json.loads(f.readline())
            if not isinstance(head, dict) or head.get("version") != VERSION:
                return None
            return {str(name): npy.read_array(f, allow_pickle=False) for name in head["names"]}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def put_arrays(kind: str, k: str, arrays: dict) -> None:
    """Store numpy arrays under ``k`` (:data:`ARRAYS_SUFFIX`; the kind's folder is kept under
    :data:`ARRAYS_MAX_BYTES` by removing its oldest entries, and the .npz entries of earlier
    versions, never read, go at the first write)."""
    from numpy.lib import format as npy

    d = cache_dir()
    if d is None:
        return
    folder = d / kind

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            f.write((json.dumps({"version": VERSION, "names": list(arrays)}) + "\n").encode())
            for a in arrays.values():
                npy.write_array(f, np.asarray(a), allow_pickle=False)

    if not _store(folder, f"{k}{ARRAYS_SUFFIX}", write):
        return
    try:
        for p in folder.glob("*.npz"):
            p.unlink()
        entries = sorted(folder.glob(f"*{ARRAYS_SUFFIX}"), key=lambda p: p.stat().st_mtime, reverse=True)
        total = 0
        for p in entries:
            total += p.stat().st_size
            if total > ARRAYS_MAX_BYTES:
                p.unlink()
    except OSError:
        pass
