"""Scene files: TOML in, validated frozen dataclasses out.

>>> from tibrick.scene import load, from_dict
>>> scene = load("scenes/thesis_ch4_wall.toml", ["mortar.k=3.1e11", "wall.nx=105"])
>>> scene.mortar.k, scene.wall.nx, scene.brick.a1
(310000000000.0, 105, 0.03)

There is one dataclass per TOML section, its attribute names are the TOML keys
(see ``docs/interface.md`` and the README for every key, its default and
what it allows).  Every mistake -- unknown section or key, wrong type, value out
of range, inconsistent combination, missing file, TOML syntax error, malformed
``--set`` string -- raises :class:`SceneError`, whose ``str()`` is one line::

    scenes/x.toml: wall.nx = -3: must be a positive integer

Nothing here imports Taichi.
"""
from __future__ import annotations

import copy
import json
import math
import re
import tomllib
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

from .errors import InputError

__all__ = [
    "SceneError", "Scene", "SceneInfo", "Wall", "Brick", "Particle", "Mortar",
    "Boundary", "Opening", "Excitation", "Damping", "Analysis", "Time", "Output", "Probe",
    "load", "loads", "from_dict", "apply_overrides", "parse_override",
    "SECTIONS", "PATTERNS", "BRICK_PATTERNS", "FIELDS", "DOFS", "EDGES",
    "DEFAULT_NX", "DEFAULT_NY",
]

# --------------------------------------------------------------------------
# vocabulary

from .vocab import (ABSORBERS, ANIMATIONS, BOUNDARY_KINDS, BRICK_PATTERNS, DOFS, DOMAIN_SHAPES, EDGE_STYLES,  # noqa: F401
                    EDGES, EXCITATION_KINDS, FIELDS, METHODS, OMEGA0_RATIO_MAX, PATTERNS, PERIODIC_AXES, PRECISIONS,
                    STRIPS)
from .vocab import FRAMES, GROUND_DOFS, LAYOUT_CHOICES  # [[excitation]] kind = "ground", output.frame


#: bodies per course / courses of a brick wall when neither nx/width nor ny/height is given
DEFAULT_NX = 41
DEFAULT_NY = 41

#: the thesis ch.4 brick (block = brick + half of each joint), m and kg/m^3
BRICK_DEFAULTS = {"length": 0.060, "height": 0.030, "thickness": 0.040, "density": 1850.0}
PARTICLE_DEFAULTS = {"radius": 0.1, "density": 1800.0}
#: mortar springs: per unit contact area (N/m^3) for bricks, point springs (N/m) for spheres
MORTAR_DEFAULTS = {"bricks": {"k": 5.12e11, "h": 2.22e11}, "hex_spheres": {"k": 7.0e5, "h": 3.0e5}}

SECTIONS = ("scene", "wall", "brick", "particle", "mortar", "boundary", "excitation",
            "damping", "analysis", "time", "output")

_KEYS = {
    "scene": ("name", "method", "precision", "layout", "steps_per_launch", "fast_math"),
    "wall": ("pattern", "nx", "ny", "width", "height", "edges", "shape", "radius", "opening"),
    "brick": ("length", "height", "thickness", "density"),
    "particle": ("radius", "density"),
    "mortar": ("k", "h"),
    "boundary": ("bottom", "top", "left", "right", "periodic", "absorber", "layer"),
    "damping": ("rotational_zeta", "mortar_d", "mortar_dbar", "omega0_ratio"),
    "analysis": ("strips", "strip_width", "every"),
    "time": ("t_end", "dt", "dt_safety"),
    "output": ("dir", "snapshots", "fields", "probe", "animation", "frames",
               "overlay_fronts", "every", "vtk", "frame", "checkpoint_every"),
}
_PULSE_KEYS = ("kind", "at", "dof", "amplitude", "omega")
_RELEASE_KEYS = ("kind", "edge", "force")
_RANDOM_KEYS = ("kind", "amplitude", "seed")
_GROUND_KEYS = ("kind", "edge", "record", "scale", "dof")
_PROBE_KEYS = ("name", "at")
_OPENING_KEYS = ("at", "size")
#: boundary.layer when not given: bodies of the graded absorbing layer (docs/boundaries.md), or a
#: quarter of the bodies across the wall from an absorbing edge where that is fewer
DEFAULT_LAYER = 20

_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")
_PROBE_NAME_RE = re.compile(r"[A-Za-z0-9_-]+")


# --------------------------------------------------------------------------
# errors

class _Missing:
    def __repr__(self):
        return "<missing>"


MISSING = _Missing()


def _fmt(value: Any, limit: int = 60) -> str:
    """A value as TOML would spell it, shortened to one line."""
    text = _toml_value(value, strict=False)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


class SceneError(InputError):
    """A mistake in a scene: ``SceneError(file, key, value, allowed)``.

    ``str()`` is one line: ``FILE: KEY = VALUE: ALLOWED`` (``FILE: KEY is
    missing: ALLOWED`` when the key is absent, ``FILE: ALLOWED`` when the
    mistake is not about one key, e.g. a TOML syntax error).
    """

    def __init__(self, file, key: str | None = None, value: Any = MISSING, allowed: str = "",
                 from_set: bool = False):
        self.file = str(file)
        self.key = key
        self.value = value
        self.allowed = allowed
        self.from_set = from_set
        super().__init__(self._line())

    def _line(self) -> str:
        allowed = " ".join(str(self.allowed).split())
        if self.key is None:
            line = f"{self.file}: {allowed}"
        elif self.value is MISSING:
            line = f"{self.file}: {self.key} is missing: {allowed}"
        else:
            origin = " (from --set)" if self.from_set else ""
            line = f"{self.file}: {self.key} = {_fmt(self.value)}{origin}: {allowed}"
        return " ".join(line.split())

    def __str__(self) -> str:
        return self._line()

    def __reduce__(self):
        return (SceneError, (self.file, self.key, self.value, self.allowed, self.from_set))


# --------------------------------------------------------------------------
# the dataclasses

def _quoted(options: Iterable[str]) -> str:
    return ", ".join(f'"{o}"' for o in options)


@dataclass(frozen=True)
class SceneInfo:
    """``[scene]``"""

    name: str = "scene"
    method: str = "rbsm"
    precision: str = "f64"
    layout: str = "auto"         # the state's device storage (tibrick.sim.plan.default_layout)
    steps_per_launch: int | str = "auto"   # steps per kernel launch (tibrick.sim.plan.default_block)
    fast_math: bool = True       # LLVM's fast floating-point math in the kernels (tibrick.runtime.init)


@dataclass(frozen=True)
class Opening:
    """One ``[[wall.opening]]``: a window or door, its centre ``at`` (x, y) and
    ``size`` (w, h) in m; the bricks whose centres lie inside it are removed."""

    at: tuple[float, float]
    size: tuple[float, float]


@dataclass(frozen=True)
class Wall:
    """``[wall]``: the pattern and the size of the wall or packing.

    Brick patterns: ``nx`` bodies per course or ``width`` (m), and ``ny``
    courses or ``height`` (m); the one not given is ``None``.  hex_spheres:
    ``shape`` and ``radius`` (domain radius, m); nx/ny/width/height are None.
    ``shape`` and ``radius`` are None for brick patterns.
    """

    pattern: str = "running_bond"
    nx: int | None = DEFAULT_NX
    ny: int | None = DEFAULT_NY
    width: float | None = None
    height: float | None = None
    edges: str = "straight"
    shape: str | None = None
    radius: float | None = None
    opening: tuple[Opening, ...] = ()

    @property
    def is_spheres(self) -> bool:
        return self.pattern == "hex_spheres"


@dataclass(frozen=True)
class Brick:
    """``[brick]``: the block = brick + half of each surrounding joint (m, kg/m^3)."""

    length: float = BRICK_DEFAULTS["length"]
    height: float = BRICK_DEFAULTS["height"]
    thickness: float = BRICK_DEFAULTS["thickness"]
    density: float = BRICK_DEFAULTS["density"]

    @property
    def a1(self) -> float:
        return 0.5 * self.length

    @property
    def a2(self) -> float:
        return 0.5 * self.height

    @property
    def a3(self) -> float:
        return 0.5 * self.thickness

    @property
    def half(self) -> tuple[float, float, float]:
        return (self.a1, self.a2, self.a3)

    @property
    def mass(self) -> float:
        return self.density * self.length * self.height * self.thickness


@dataclass(frozen=True)
class Particle:
    """``[particle]``: the spheres of hex_spheres (m, kg/m^3)."""

    radius: float = PARTICLE_DEFAULTS["radius"]
    density: float = PARTICLE_DEFAULTS["density"]

    @property
    def a(self) -> float:
        return self.radius

    @property
    def mass(self) -> float:
        return self.density * 4.0 / 3.0 * math.pi * self.radius ** 3


@dataclass(frozen=True)
class Mortar:
    """``[mortar]``: normal k and tangential h springs.

    Bricks: per unit contact area (N/m^3); hex_spheres: point springs (N/m).
    """

    k: float = MORTAR_DEFAULTS["bricks"]["k"]
    h: float = MORTAR_DEFAULTS["bricks"]["h"]


@dataclass(frozen=True)
class Boundary:
    """``[boundary]``: each edge "free", "fixed" or "absorbing"; ``periodic`` axes
    ("x", "y"); the absorbing edges' ``absorber`` ("layer" | "viscous") and
    ``layer`` (bodies), None without an absorbing edge."""

    bottom: str = "free"
    top: str = "free"
    left: str = "free"
    right: str = "free"
    periodic: tuple[str, ...] = ()
    absorber: str | None = None
    layer: int | None = None

    def fixed_edges(self) -> tuple[str, ...]:
        return tuple(e for e in EDGES if getattr(self, e) == "fixed")

    def absorbing_edges(self) -> tuple[str, ...]:
        return tuple(e for e in EDGES if getattr(self, e) == "absorbing")


@dataclass(frozen=True)
class Excitation:
    """One ``[[excitation]]``.

    kind "pulse": ``at`` ("center" or (x, y) m), ``dof``, ``amplitude`` (m or
    rad), ``omega`` (rad/s); ``edge`` and ``force`` are None.
    kind "release": ``edge`` and ``force`` (total (Fx, Fy), N); the pulse
    attributes are None.
    kind "random": a random initial displacement (u ~ amplitude N(0, 1) m,
    theta3 ~ amplitude / a N(0, 1)), zero velocity, from ``seed``: excites every
    branch at once, for periodic supercells (``tibrick verify`` compares each
    Bloch wave with CFIS).
    kind "ground": base motion of the fixed ``edge`` from ``record`` (the CSV
    ``t,a1,a2`` in m/s^2, its absolute path), times ``scale``; ``dof`` "both",
    "a1" or "a2" says which of the record's components drive (docs/ground.md).
    """

    kind: str
    at: str | tuple[float, float] | None = None
    dof: str | None = None
    amplitude: float | None = None
    omega: float | None = None
    edge: str | None = None
    force: tuple[float, float] | None = None
    seed: int | None = None
    record: str | None = None
    scale: float | None = None

    @property
    def duration(self) -> float | None:
        """Length 4 pi / omega of a pulse (s); None for a release."""
        return 4.0 * math.pi / self.omega if self.kind == "pulse" else None


@dataclass(frozen=True)
class Damping:
    """``[damping]``: all zero unless a scene asks (see the contract for units)."""

    rotational_zeta: float = 0.0
    mortar_d: float = 0.0
    mortar_dbar: float = 0.0
    omega0_ratio: float = 0.0

    @property
    def any(self) -> bool:
        return any(getattr(self, f.name) > 0 for f in fields(self))


@dataclass(frozen=True)
class Analysis:
    """``[analysis]``: what ``tibrick verify`` needs, sampled during the run."""

    strips: tuple[str, ...] = STRIPS
    strip_width: int = 3
    every: int = 10


@dataclass(frozen=True)
class Time:
    """``[time]``: ``t_end`` (s), ``dt`` (s or "auto"), ``dt_safety`` in (0, 1]."""

    t_end: float
    dt: float | str = "auto"
    dt_safety: float = 0.9

    @property
    def dt_auto(self) -> bool:
        return self.dt == "auto"


@dataclass(frozen=True)
class Probe:
    """One ``[[output.probe]]``: a name and a point ("center" or (x, y) m)."""

    name: str
    at: str | tuple[float, float]


@dataclass(frozen=True)
class Output:
    """``[output]``."""

    dir: str
    snapshots: tuple[float, ...]
    fields: tuple[str, ...] = ("umag", "theta3")
    probe: tuple[Probe, ...] = ()
    animation: str = "none"
    frames: int = 40
    overlay_fronts: bool = True
    every: int = 10
    vtk: bool = False          # ParaView: vtk/t_<seconds>.vtu per snapshot and snapshots.pvd
    frame: str = "relative"    # ground motion: outputs relative to the moving base, or "total"
    checkpoint_every: int = 0  # steps between checkpoints under RUN_DIR/checkpoint/ (0: none)


@dataclass(frozen=True)
class Scene:
    """A validated scene; build it with :func:`load` or :func:`from_dict`."""

    scene: SceneInfo
    wall: Wall
    brick: Brick
    particle: Particle
    mortar: Mortar
    boundary: Boundary
    excitation: tuple[Excitation, ...]
    damping: Damping
    analysis: Analysis | None
    time: Time
    output: Output
    path: str = field(default="<dict>", compare=False)
    _raw: Any = field(default=None, compare=False, repr=False)

    # -- conveniences -----------------------------------------------------
    @property
    def name(self) -> str:
        return self.scene.name

    @property
    def method(self) -> str:
        return self.scene.method

    @property
    def precision(self) -> str:
        return self.scene.precision

    @property
    def is_spheres(self) -> bool:
        return self.wall.pattern == "hex_spheres"

    @property
    def body(self) -> Brick | Particle:
        """The body in use: ``particle`` for hex_spheres, else ``brick``."""
        return self.particle if self.is_spheres else self.brick

    @property
    def pulses(self) -> tuple[Excitation, ...]:
        return tuple(e for e in self.excitation if e.kind == "pulse")

    @property
    def releases(self) -> tuple[Excitation, ...]:
        return tuple(e for e in self.excitation if e.kind == "release")

    # -- derived scenes ---------------------------------------------------
    def replace(self, **section_updates) -> "Scene":
        """A new validated scene with some sections changed.

        Each keyword is a section name; its value is a dict of keys to change
        (merged into what the scene had), a section dataclass (replaces the
        section), or for ``excitation`` a list of dicts / Excitation objects.
        Defaults that depend on other keys (e.g. the mortar defaults of a
        pattern, ``output.dir`` from the name) are derived again.

        >>> scene.replace(mortar={"k": 3.1e11}, wall={"nx": 105})
        """
        raw = copy.deepcopy(self._raw) if self._raw is not None else self.to_dict()
        for section, update in section_updates.items():
            if section not in SECTIONS:
                raise SceneError(self.path, section, update,
                                 f"unknown section; allowed: {', '.join(SECTIONS)}")
            if isinstance(update, Mapping) and isinstance(raw.get(section), dict):
                for key, value in update.items():
                    if value is None:               # None: back to "not given"
                        raw[section].pop(key, None)
                    else:
                        raw[section][key] = _plain(value)
            elif update is None:
                raw.pop(section, None)
            else:
                raw[section] = _plain(update)
        return _build(raw, self.path, overridden=())

    def with_overrides(self, overrides: Iterable[str]) -> "Scene":
        """A new scene with ``--set`` strings applied (see :func:`load`)."""
        raw = copy.deepcopy(self._raw) if self._raw is not None else self.to_dict()
        done = apply_overrides(raw, overrides, file=self.path)
        return _build(raw, self.path, overridden=done)

    # -- writing ----------------------------------------------------------
    def to_dict(self) -> dict:
        """The scene as a plain dict, every default filled in; keys whose value
        is None are left out (TOML has no null), as are [brick] for
        hex_spheres, [particle] for brick walls and [analysis] when absent."""
        d: dict[str, Any] = {}
        d["scene"] = _section_dict(self.scene)
        d["wall"] = _section_dict(self.wall)
        d["wall"]["opening"] = [_section_dict(o) for o in self.wall.opening]
        if not d["wall"]["opening"]:
            del d["wall"]["opening"]
        if self.is_spheres:
            d["particle"] = _section_dict(self.particle)
        else:
            d["brick"] = _section_dict(self.brick)
        d["mortar"] = _section_dict(self.mortar)
        d["boundary"] = _section_dict(self.boundary)
        if self.excitation:
            d["excitation"] = [_section_dict(e) for e in self.excitation]
        d["damping"] = _section_dict(self.damping)
        if self.analysis is not None:
            d["analysis"] = _section_dict(self.analysis)
        d["time"] = _section_dict(self.time)
        out = _section_dict(self.output)
        out["probe"] = [_section_dict(p) for p in self.output.probe]
        if not out["probe"]:
            del out["probe"]
        d["output"] = out
        return d

    def to_toml(self) -> str:
        """The scene as run (overrides applied, all defaults filled in), as TOML;
        :func:`loads` of it gives back an equal scene."""
        d = self.to_dict()
        lines = [f"# tibrick scene as run: overrides applied, defaults filled in (from {self.path})"]
        for section in SECTIONS:
            if section not in d:
                continue
            value = d[section]
            if section == "excitation":
                for exc in value:
                    lines += ["", "[[excitation]]"]
                    lines += [f"{k} = {_toml_value(v)}" for k, v in exc.items()]
                continue
            lines += ["", f"[{section}]"]
            sub = {"output": "probe", "wall": "opening"}.get(section)
            lines += [f"{k} = {_toml_value(v)}" for k, v in value.items() if k != sub]
            for table in value.get(sub, ()) if sub else ():
                lines += ["", f"[[{section}.{sub}]]"]
                lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
        return "\n".join(lines) + "\n"


def _section_dict(obj) -> dict:
    out = {}
    for f in fields(obj):
        if f.name.startswith("_") or f.name == "path":
            continue
        v = getattr(obj, f.name)
        if v is None:
            continue
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def _plain(value):
    """Dataclasses / tuples -> dicts / lists, for :meth:`Scene.replace`."""
    if is_dataclass(value) and not isinstance(value, type):
        return {k: _plain(v) for k, v in _section_dict(value).items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items() if v is not None}
    return value


# --------------------------------------------------------------------------
# TOML writing (only what scenes hold: str, bool, int, float, lists, tables)

def _toml_value(v, strict: bool = True) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x, strict) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{k} = {_toml_value(x, strict)}" for k, x in v.items()) + "}"
    if strict:
        raise TypeError(f"cannot write {type(v).__name__} to TOML")
    return repr(v)


# --------------------------------------------------------------------------
# --set overrides

_SEG_RE = re.compile(r"([A-Za-z_][A-Za-z0-9_-]*)((?:\[\d+\])*)")


def _key_parts(key: str) -> list[str | int] | None:
    parts: list[str | int] = []
    for seg in key.split("."):
        seg = seg.strip()
        if seg.isascii() and seg.isdigit():        # not "²": isdigit() alone takes it, int() does not
            parts.append(int(seg))
            continue
        m = _SEG_RE.fullmatch(seg)
        if not m:
            return None
        parts.append(m.group(1))
        parts += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return parts


def _dotted(parts) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def parse_override(text: str, file: str = "<--set>") -> tuple[list[str | int], Any]:
    """``"mortar.k=3.1e11"`` -> (["mortar", "k"], 3.1e11).

    VALUE is read as a TOML value (``105``, ``3.1e11``, ``true``,
    ``["umag"]``, ``"text"``); anything that is not one is a bare string
    (``auto``, ``running_bond``).  List items are named by ``.N`` or ``[N]``:
    ``excitation.0.omega=2e4`` or ``excitation[0].omega=2e4``.
    """
    if not isinstance(text, str) or "=" not in text:
        raise SceneError(file, "--set", text,
                         "must be KEY=VALUE with a dotted KEY, e.g. --set mortar.k=3.1e11")
    key, raw_value = text.split("=", 1)
    key, raw_value = key.strip(), raw_value.strip()
    parts = _key_parts(key) if key else None
    if not parts or not isinstance(parts[0], str):
        raise SceneError(file, "--set", text,
                         "KEY must be dotted names such as wall.nx or excitation[0].omega")
    try:
        parsed = tomllib.loads(f"v = {raw_value}")
        value = parsed["v"] if set(parsed) == {"v"} else raw_value
    except RecursionError:                      # tomllib recurses once per nesting level
        raise SceneError(file, _dotted(parts), raw_value, "nested too deeply to read as a TOML value",
                         from_set=True) from None
    except tomllib.TOMLDecodeError:
        if raw_value[:1] in ("[", "{"):        # a list or table meant, not a bare string
            kind = "list" if raw_value[0] == "[" else "table"
            example = ""
            if kind == "list" and raw_value.endswith("]"):
                items = [x.strip().strip("'\"") for x in raw_value[1:-1].split(",") if x.strip()]
                quoted = ", ".join(x if _is_number(x) else json.dumps(x) for x in items)
                example = f", e.g. --set '{_dotted(parts)}=[{quoted}]'"
            raise SceneError(file, _dotted(parts), raw_value,
                             f"not a TOML {kind}: text items need double quotes, and the whole "
                             f"KEY=VALUE single quotes so that the shell keeps them{example}",
                             from_set=True) from None
        value = raw_value
    return parts, value


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def apply_overrides(raw: dict, overrides: Iterable[str], file: str = "<--set>") -> list[str]:
    """Apply ``--set`` strings to a raw scene dict in place; returns the dotted keys set."""
    if isinstance(overrides, str):
        overrides = [overrides]
    done = []
    for text in overrides:
        parts, value = parse_override(text, file)
        node: Any = raw
        for i, part in enumerate(parts[:-1]):
            nxt = parts[i + 1]
            here = _dotted(parts[: i + 1])
            if isinstance(part, int):
                if not isinstance(node, list):
                    raise SceneError(file, f"--set {_dotted(parts)}", value,
                                     f"{_dotted(parts[:i]) or 'the scene'} is not a list")
                if part == len(node):
                    node.append({} if isinstance(nxt, str) else [])
                elif part > len(node):
                    raise SceneError(file, f"--set {_dotted(parts)}", value,
                                     f"{here}: index out of range; the list has {len(node)} items")
                node = node[part]
            else:
                if not isinstance(node, dict):
                    raise SceneError(file, f"--set {_dotted(parts)}", value,
                                     f"{_dotted(parts[:i])} is not a table")
                if part not in node:
                    node[part] = {} if isinstance(nxt, str) else []
                node = node[part]
            if not isinstance(node, (dict, list)):
                raise SceneError(file, f"--set {_dotted(parts)}", value,
                                 f"{here} is a value, not a table")
        last = parts[-1]
        if isinstance(last, int):
            if not isinstance(node, list) or last > len(node):
                raise SceneError(file, f"--set {_dotted(parts)}", value,
                                 f"{_dotted(parts[:-1])} is not a list of at least {last} items")
            if last == len(node):
                node.append(value)
            else:
                node[last] = value
        else:
            if not isinstance(node, dict):
                raise SceneError(file, f"--set {_dotted(parts)}", value,
                                 f"{_dotted(parts[:-1])} is not a table")
            node[last] = value
        done.append(_dotted(parts))
    return done


# --------------------------------------------------------------------------
# loading

def load(path, overrides: Iterable[str] = ()) -> Scene:
    """Read and validate a scene file; ``overrides`` are ``--set`` strings
    ``KEY=VALUE`` applied to the raw file before validation."""
    file = str(path)
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise SceneError(file, allowed="cannot read the scene file: no such file") from None
    except IsADirectoryError:
        raise SceneError(file, allowed="cannot read the scene file: it is a directory") from None
    except OSError as exc:
        raise SceneError(file, allowed=f"cannot read the scene file: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(file, allowed=f"not a UTF-8 text file (byte {exc.start})") from None
    return loads(text, overrides, source=file)


def loads(text: str, overrides: Iterable[str] = (), source: str = "<string>") -> Scene:
    """Like :func:`load`, from TOML text."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(source, allowed=f"TOML syntax error: {exc}") from None
    except RecursionError:                      # tomllib recurses once per nesting level
        raise SceneError(source, allowed="TOML nested too deeply to read (arrays or inline tables "
                                         "inside one another)") from None
    done = apply_overrides(raw, overrides, file=source)
    return _build(raw, source, overridden=done)


def from_dict(d: Mapping, source: str = "<dict>", overrides: Iterable[str] = ()) -> Scene:
    """Validate a scene given as a dict shaped like the TOML file."""
    if not isinstance(d, Mapping):
        raise SceneError(source, allowed=f"a scene must be a dict of sections, not {type(d).__name__}")
    _check_depth(d, source)
    raw = _plain(copy.deepcopy(dict(d)))
    done = apply_overrides(raw, overrides, file=source)
    return _build(raw, source, overridden=done)


# --------------------------------------------------------------------------
# validation

class _Checker:
    def __init__(self, file: str, overridden: Iterable[str]):
        self.file = file
        self.overridden = set(overridden)

    def err(self, key: str, value: Any, allowed: str) -> SceneError:
        from_set = any(key == o or key.startswith(o + ".") or key.startswith(o + "[")
                       or o.startswith(key + ".") or o.startswith(key + "[")
                       for o in self.overridden)
        return SceneError(self.file, key, value, allowed, from_set=from_set and value is not MISSING)

    # -- tables -----------------------------------------------------------
    def table(self, raw: dict, name: str, key: str | None = None) -> dict:
        key = key or name
        value = raw.get(name, {})
        if not isinstance(value, dict):
            raise self.err(key, value, "must be a table ([" + key + "] section)")
        return value

    def known(self, table: dict, prefix: str, allowed: Iterable[str], what: str = "") -> None:
        allowed = tuple(allowed)
        for k in table:
            if k not in allowed:
                extra = f" {what}" if what else ""
                raise self.err(f"{prefix}.{k}", table[k],
                               f"unknown key{extra}; allowed: {', '.join(allowed)}")

    # -- scalars ----------------------------------------------------------
    def choice(self, table, prefix, k, options, default=MISSING, aliases=None):
        v = table.get(k, default)
        if v is MISSING:
            raise self.err(f"{prefix}.{k}", MISSING, f"required, one of {_quoted(options)}")
        if aliases and isinstance(v, str) and v in aliases:
            v = aliases[v]
        if not isinstance(v, str) or v not in options:
            raise self.err(f"{prefix}.{k}", v, f"must be one of {_quoted(options)}")
        return v

    def number(self, table, prefix, k, default=MISSING, *, lo=None, lo_open=False, hi=None,
               hi_open=False, what=None):
        v = table.get(k, default)
        key = f"{prefix}.{k}"
        if lo is not None and hi is not None:
            rng = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        elif lo == 0 and lo_open:
            rng = "positive"
        elif lo is not None:
            rng = f"{'>' if lo_open else '>='} {lo:g}"
        else:
            rng = "finite"
        desc = what or ("a positive number" if rng == "positive" else f"a number {rng}")
        if v is MISSING:
            raise self.err(key, MISSING, f"required, {desc}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.err(key, v, f"must be {desc}")
        v = float(v)
        bad = ((lo is not None and (v <= lo if lo_open else v < lo))
               or (hi is not None and (v >= hi if hi_open else v > hi)))
        if bad:
            raise self.err(key, table.get(k, default), f"must be {desc}")
        return v

    def integer(self, table, prefix, k, default=MISSING, lo=1):
        v = table.get(k, default)
        key = f"{prefix}.{k}"
        desc = "a positive integer" if lo == 1 else f"an integer >= {lo}"
        if v is MISSING:
            raise self.err(key, MISSING, f"required, {desc}")
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise self.err(key, v, f"must be {desc}")
        return v

    def boolean(self, table, prefix, k, default):
        v = table.get(k, default)
        if not isinstance(v, bool):
            raise self.err(f"{prefix}.{k}", v, "must be true or false")
        return v

    def string(self, table, prefix, k, default=MISSING, pattern=None, what="a non-empty string"):
        v = table.get(k, default)
        key = f"{prefix}.{k}"
        if v is MISSING:
            raise self.err(key, MISSING, f"required, {what}")
        if not isinstance(v, str) or not v or (pattern is not None and not pattern.fullmatch(v)):
            raise self.err(key, v, f"must be {what}")
        return v

    def subset(self, table, prefix, k, options, default, nonempty=False):
        v = table.get(k, default)
        key = f"{prefix}.{k}"
        what = f"a list of distinct names from {_quoted(options)}"
        if nonempty:
            what = "a non-empty " + what[2:]
        if not isinstance(v, (list, tuple)):
            raise self.err(key, v, f"must be {what}")
        for item in v:
            if not isinstance(item, str) or item not in options:
                raise self.err(key, v, f"{_fmt(item)} is not allowed; must be {what}")
        if len(set(v)) != len(v):
            raise self.err(key, v, f"names repeat; must be {what}")
        if nonempty and not v:
            raise self.err(key, v, f"must be {what}")
        return tuple(v)

    def point(self, table, prefix, k, default=MISSING):
        v = table.get(k, default)
        key = f"{prefix}.{k}"
        what = '"center" or [x, y] in m from the centre of the bodies\' bounding box'
        if v is MISSING:
            raise self.err(key, MISSING, f"required, {what}")
        if v in ("center", "centre"):
            return "center"
        if (isinstance(v, (list, tuple)) and len(v) == 2
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                        for x in v)):
            return (float(v[0]), float(v[1]))
        raise self.err(key, v, f"must be {what}")

    def pair(self, table, prefix, k, what):
        v = table.get(k, MISSING)
        key = f"{prefix}.{k}"
        if v is MISSING:
            raise self.err(key, MISSING, f"required, {what}")
        if (isinstance(v, (list, tuple)) and len(v) == 2
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                        for x in v)):
            return (float(v[0]), float(v[1]))
        raise self.err(key, v, f"must be {what}")


MAX_STEPS_PER_LAUNCH = 16      # scene.steps_per_launch: each step is one more copy of the step code to compile


def _steps_per_launch(c, t) -> int | str:
    """``scene.steps_per_launch``: "auto" or an integer in [1, MAX_STEPS_PER_LAUNCH]."""
    v = t.get("steps_per_launch", "auto")
    if v == "auto":
        return v
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_STEPS_PER_LAUNCH:
        raise c.err("scene.steps_per_launch", v, f'must be "auto" or an integer in [1, {MAX_STEPS_PER_LAUNCH}]')
    return v


def _default_name(source: str) -> str:
    if source.startswith("<"):
        return "scene"
    stem = re.sub(r"[^A-Za-z0-9_.+-]", "_", Path(source).stem) or "scene"
    return stem if _NAME_RE.fullmatch(stem) else "scene_" + stem


#: nesting deeper than this (lists and tables inside one another) is refused before
#: anything recurses over it; a scene needs 3 ([[output.probe]] at = [x, y])
MAX_DEPTH = 32


def _check_depth(raw, file: str) -> None:
    """SceneError naming the first value nested more than MAX_DEPTH deep (no recursion)."""
    stack = [((), raw, 0)]
    while stack:
        path, node, depth = stack.pop()
        if depth > MAX_DEPTH:
            key = _dotted(path) if path and isinstance(path[0], str) else None
            raise SceneError(file, key, "[...]" if key else MISSING,
                             f"nested more than {MAX_DEPTH} levels deep (lists and tables inside one another)")
        if isinstance(node, Mapping):
            stack.extend((path + (str(k),), v, depth + 1) for k, v in node.items())
        elif isinstance(node, (list, tuple)):
            stack.extend((path + (i,), v, depth + 1) for i, v in enumerate(node))


def _build(raw: dict, file: str, overridden: Iterable[str] = ()) -> Scene:
    c = _Checker(file, overridden)
    _check_depth(raw, file)
    raw_copy = copy.deepcopy(raw)
    for name, value in raw.items():
        if name not in SECTIONS:
            raise c.err(name, value, f"unknown section; allowed: {', '.join(SECTIONS)}")

    # [scene]
    t = c.table(raw, "scene")
    c.known(t, "scene", _KEYS["scene"])
    info = SceneInfo(
        name=c.string(t, "scene", "name", _default_name(file), _NAME_RE,
                      "a name of letters, digits and _ . + - (it names the run directory)"),
        method=c.choice(t, "scene", "method", METHODS, "rbsm"),
        precision=c.choice(t, "scene", "precision", PRECISIONS, "f64"),
        layout=c.choice(t, "scene", "layout", LAYOUT_CHOICES, "auto"),
        steps_per_launch=_steps_per_launch(c, t),
        fast_math=c.boolean(t, "scene", "fast_math", True),
    )

    # [wall]: the pattern first, everything else depends on it
    tw = c.table(raw, "wall")
    c.known(tw, "wall", _KEYS["wall"])
    pattern = c.choice(tw, "wall", "pattern", PATTERNS, "running_bond")
    spheres = pattern == "hex_spheres"

    # [brick] / [particle]
    if spheres and "brick" in raw:
        raise c.err("brick", raw["brick"],
                    'is for brick patterns; wall.pattern = "hex_spheres" takes [particle]')
    if not spheres and "particle" in raw:
        raise c.err("particle", raw["particle"],
                    f'is for wall.pattern = "hex_spheres"; {pattern} takes [brick]')
    tb = c.table(raw, "brick")
    c.known(tb, "brick", _KEYS["brick"])
    brick = Brick(**{k: c.number(tb, "brick", k, BRICK_DEFAULTS[k], lo=0, lo_open=True)
                     for k in _KEYS["brick"]})
    tp = c.table(raw, "particle")
    c.known(tp, "particle", _KEYS["particle"])
    particle = Particle(**{k: c.number(tp, "particle", k, PARTICLE_DEFAULTS[k], lo=0, lo_open=True)
                           for k in _KEYS["particle"]})

    if spheres:
        shape = c.choice(tw, "wall", "shape", DOMAIN_SHAPES, "circle")
        if shape == "circle":
            for k in ("nx", "ny", "width", "height"):
                if k in tw:
                    raise c.err(f"wall.{k}", tw[k],
                                'not used by a circular hex_spheres domain: give wall.radius (m), '
                                'or wall.shape = "rectangle" with nx and ny')
            radius = c.number(tw, "wall", "radius", lo=0, lo_open=True,
                              what="a positive number (domain radius, m)")
            if radius < 2.0 * particle.radius:
                raise c.err("wall.radius", tw["radius"],
                            f"must be at least one particle diameter (2 particle.radius = "
                            f"{2 * particle.radius:g} m)")
            wall = Wall(pattern=pattern, nx=None, ny=None, width=None, height=None,
                        edges=c.choice(tw, "wall", "edges", EDGE_STYLES, "straight"),
                        shape=shape, radius=radius)
        else:
            for k in ("radius", "width", "height"):
                if k in tw:
                    raise c.err(f"wall.{k}", tw[k],
                                'a rectangular hex_spheres patch is sized by wall.nx (spheres per row) '
                                'and wall.ny (rows)')
            wall = Wall(pattern=pattern, nx=c.integer(tw, "wall", "nx", DEFAULT_NX),
                        ny=c.integer(tw, "wall", "ny", DEFAULT_NY), width=None, height=None,
                        edges=c.choice(tw, "wall", "edges", EDGE_STYLES, "straight"),
                        shape=shape, radius=None)
    else:
        for k in ("shape", "radius"):
            if k in tw:
                raise c.err(f"wall.{k}", tw[k],
                            f'only for wall.pattern = "hex_spheres"; {pattern} is sized by '
                            f'nx or width and ny or height')
        sizes = {}
        for count, length, default, body_len, body_key in (
                ("nx", "width", DEFAULT_NX, brick.length, "brick.length"),
                ("ny", "height", DEFAULT_NY, brick.height, "brick.height")):
            if count in tw and length in tw:
                raise c.err(f"wall.{length}", tw[length],
                            f"give wall.{count} or wall.{length}, not both (wall.{count} = "
                            f"{_fmt(tw[count])})")
            if length in tw:
                sizes[count] = None
                sizes[length] = c.number(tw, "wall", length, lo=0, lo_open=True,
                                         what="a positive number (m)")
                if sizes[length] < body_len:
                    raise c.err(f"wall.{length}", tw[length],
                                f"must be at least one block ({body_key} = {body_len:g} m)")
            else:
                sizes[count] = c.integer(tw, "wall", count, default)
                sizes[length] = None
        wall = Wall(pattern=pattern, edges=c.choice(tw, "wall", "edges", EDGE_STYLES, "straight"),
                    shape=None, radius=None, **sizes)
    if "opening" in tw and spheres:
        raise c.err("wall.opening", tw["opening"],
                    'openings are cut from brick walls (wall.pattern = "running_bond" or "stack_bond"), '
                    'not from a hex_spheres packing')
    if "opening" in tw:
        wall = Wall(**{**{f.name: getattr(wall, f.name) for f in fields(wall)},
                       "opening": _openings(c, tw, wall, brick)})

    # [mortar]
    tm = c.table(raw, "mortar")
    c.known(tm, "mortar", _KEYS["mortar"])
    mdef = MORTAR_DEFAULTS["hex_spheres" if spheres else "bricks"]
    unit = "N/m" if spheres else "N/m^3"
    mortar = Mortar(**{k: c.number(tm, "mortar", k, mdef[k], lo=0, lo_open=True,
                                   what=f"a positive number ({unit})") for k in ("k", "h")})

    # [boundary]
    tbd = c.table(raw, "boundary")
    c.known(tbd, "boundary", _KEYS["boundary"])
    edges = {e: c.choice(tbd, "boundary", e, BOUNDARY_KINDS, "free") for e in EDGES}
    periodic = c.subset(tbd, "boundary", "periodic", PERIODIC_AXES, ())
    if periodic and wall.opening:
        raise c.err("boundary.periodic", tbd["periodic"],
                    "must be empty for a wall with [[wall.opening]]: the openings are cut from a finite wall")
    absorbing = [e for e in EDGES if edges[e] == "absorbing"]
    absorber, layer = None, None
    if absorbing:
        absorber = c.choice(tbd, "boundary", "absorber", ABSORBERS, ABSORBERS[0])
        across = {}
        for e in absorbing:                  # bodies across the wall from each absorbing edge
            count = wall.nx if e in ("left", "right") else wall.ny
            if count is None:
                size = brick.length if e in ("left", "right") else brick.height
                length = wall.width if e in ("left", "right") else wall.height
                count = max(1, int(round(length / size))) if length is not None else None
            across[e] = count
        if absorber == "layer":
            known = [v for v in across.values() if v is not None]
            default = min([DEFAULT_LAYER] + [max(1, v // 4) for v in known])
            layer = c.integer(tbd, "boundary", "layer", default)
        elif "layer" in tbd:
            raise c.err("boundary.layer", tbd["layer"],
                        'only used with boundary.absorber = "layer" (the graded damping layer\'s bodies); '
                        'boundary.absorber = "viscous" puts dashpots on the edge bodies alone')
        where = None
        if spheres or periodic:
            where = ("a hex_spheres packing" if spheres else "a periodic box (boundary.periodic)")
        if where:
            raise c.err(f"boundary.{absorbing[0]}", tbd[absorbing[0]],
                        f'absorbing edges are for brick walls without boundary.periodic, not {where}: '
                        f'use "free" or "fixed"')
        if layer is not None:
            for e in absorbing:
                count = across[e]
                if count is not None and 2 * layer > count:
                    raise c.err("boundary.layer", tbd.get("layer", layer),
                                f"must be at most half the bodies across the wall from boundary.{e} "
                                f"({count} bodies): the layers of opposite edges must not cover the wall")
    else:
        for k in ("absorber", "layer"):
            if k in tbd:
                raise c.err(f"boundary.{k}", tbd[k],
                            'only used with an absorbing edge (boundary.bottom, top, left or right = '
                            '"absorbing")')
    for axis, pair in (("x", ("left", "right")), ("y", ("bottom", "top"))):
        if axis in periodic:
            for e in pair:
                if edges[e] == "fixed":
                    raise c.err("boundary.periodic", tbd["periodic"],
                                f'"{axis}" cannot be periodic with boundary.{e} = "fixed"')
    if periodic and spheres and wall.shape == "circle":
        raise c.err("boundary.periodic", tbd["periodic"],
                    'must be empty for a circular hex_spheres domain (use wall.shape = "rectangle")')
    for axis, count in (("x", wall.nx), ("y", wall.ny)):
        if axis in periodic and count is not None and count < 3:
            raise c.err("boundary.periodic", tbd["periodic"],
                        f'"{axis}" periodic needs at least 3 bodies along it (wall.n{axis} = {count})')
    if "y" in periodic and pattern != "stack_bond" and wall.ny is not None and wall.ny % 2:
        raise c.err("wall.ny", wall.ny, f"must be even with a periodic y: {pattern} rows alternate")
    fixed = [e for e in EDGES if edges[e] == "fixed"]
    if fixed and spheres and wall.shape == "circle":
        raise c.err(f"boundary.{fixed[0]}", tbd[fixed[0]],
                    'a circular hex_spheres domain has no bottom, top, left or right edge to hold; '
                    'every [boundary] edge must stay "free"')
    if fixed and (periodic or (spheres and wall.shape == "rectangle")):
        where = ("a periodic box (boundary.periodic)" if periodic
                 else 'a rectangular hex_spheres patch (wall.shape = "rectangle")')
        raise c.err(f"boundary.{fixed[0]}", tbd[fixed[0]],
                    f"fixed edges are not supported on {where} in this build; every edge is \"free\"")
    if wall.edges != "straight":
        if pattern != "running_bond":
            raise c.err("wall.edges", tw["edges"],
                        f'only for wall.pattern = "running_bond" (half blocks close its alternate courses); '
                        f'{pattern} has none: leave wall.edges = "straight"')
        if "x" in periodic:
            raise c.err("wall.edges", tw["edges"],
                        'has no effect with boundary.periodic containing "x": the courses have no ends; '
                        'leave wall.edges = "straight"')
    if info.method == "pds" and pattern == "stack_bond":
        raise c.err("scene.method", t["method"],
                    'needs triangles of three mutually touching blocks; in stack bond four blocks meet at '
                    'each corner and diagonal blocks do not touch: use wall.pattern = "running_bond" or '
                    '"hex_spheres", or scene.method = "rbsm"')
    boundary = Boundary(periodic=periodic, absorber=absorber, layer=layer, **edges)

    # [[excitation]]
    excitations = []
    for prefix, te in _table_list(c, raw.get("excitation", []), "excitation"):
        kind = c.choice(te, prefix, "kind", EXCITATION_KINDS)
        if kind == "pulse":
            c.known(te, prefix, _PULSE_KEYS, 'for kind = "pulse"')
            excitations.append(Excitation(
                kind=kind,
                at=c.point(te, prefix, "at", "center"),
                dof=c.choice(te, prefix, "dof", DOFS),
                amplitude=_nonzero(c, te, prefix, "amplitude"),
                omega=c.number(te, prefix, "omega", lo=0, lo_open=True,
                               what="a positive number (rad/s)"),
            ))
        elif kind == "random":
            c.known(te, prefix, _RANDOM_KEYS, 'for kind = "random"')
            excitations.append(Excitation(
                kind=kind,
                amplitude=c.number(te, prefix, "amplitude", lo=0, lo_open=True,
                                   what="a positive number (m)"),
                seed=c.integer(te, prefix, "seed", 0, lo=0)))
        elif kind == "ground":
            excitations.append(_ground(c, te, prefix, file, edges, excitations))
        else:
            c.known(te, prefix, _RELEASE_KEYS, 'for kind = "release"')
            edge = c.choice(te, prefix, "edge", EDGES)
            if edges[edge] == "fixed":
                raise c.err(f"{prefix}.edge", te["edge"],
                            f'cannot release a load from a fixed edge (boundary.{edge} = "fixed")')
            excitations.append(Excitation(
                kind=kind, edge=edge,
                force=c.pair(te, prefix, "force", "[Fx, Fy]: two numbers, total force in N")))
            if not fixed:
                raise c.err(f"{prefix}.kind", te["kind"],
                            'the static load needs a fixed edge to rest on: set one of boundary.bottom, '
                            'top, left, right = "fixed" (a brick wall without boundary.periodic)')
    excitations = tuple(excitations)
    if any(e.kind == "ground" for e in excitations) and any(e.kind == "pulse" for e in excitations):
        i = next(j for j, e in enumerate(excitations) if e.kind == "pulse")
        raise c.err(f"excitation[{i}].kind", "pulse",
                    'cannot be combined with kind = "ground": the pulse would prescribe its DOF relative '
                    'to the moving base; drive the wall by one or the other')

    # [damping]
    td = c.table(raw, "damping")
    c.known(td, "damping", _KEYS["damping"])
    damping = Damping(**{k: c.number(td, "damping", k, 0.0, lo=0) for k in _KEYS["damping"]})
    if damping.omega0_ratio > 0:
        if damping.omega0_ratio > OMEGA0_RATIO_MAX:
            raise c.err("damping.omega0_ratio", td["omega0_ratio"],
                        f"must be in [0, 1) and at most {OMEGA0_RATIO_MAX:g} (C-hat is singular at "
                        f"omega0 = omega_spin)")
        if info.method != "pds":
            raise c.err("damping.omega0_ratio", td["omega0_ratio"],
                        f'belongs to scene.method = "pds" (the rotation-induced C-hat damping at omega0 = '
                        f'ratio x omega_spin); scene.method = "{info.method}" would ignore it: use 0 or '
                        f'leave it out (RBSM damps rotation with rotational_zeta)')
        if damping.rotational_zeta > 0:
            raise c.err("damping.rotational_zeta", td["rotational_zeta"],
                        "has nothing to act on with damping.omega0_ratio > 0: the C-hat model eliminates "
                        "theta (thesis Sec. 6.1); use one of the two")
    if info.method == "pds":
        for key in ("mortar_d", "mortar_dbar"):
            if getattr(damping, key) > 0:
                raise c.err(f"damping.{key}", td[key],
                            'is a dashpot of the RBSM contacts; scene.method = "pds" has no contacts to '
                            'put it on: use 0 or leave it out (rotational_zeta works with both methods)')

    # [analysis]
    if "analysis" in raw:
        ta = c.table(raw, "analysis")
        c.known(ta, "analysis", _KEYS["analysis"])
        analysis = Analysis(
            strips=c.subset(ta, "analysis", "strips", STRIPS, list(STRIPS), nonempty=True),
            strip_width=c.integer(ta, "analysis", "strip_width", 3),
            every=c.integer(ta, "analysis", "every", 10),
        )
    else:
        analysis = None

    # [time]
    tt = c.table(raw, "time")
    c.known(tt, "time", _KEYS["time"])
    t_end = c.number(tt, "time", "t_end", lo=0, lo_open=True, what="a positive number (s)")
    dt = tt.get("dt", "auto")
    if dt != "auto":
        dt = c.number(tt, "time", "dt", lo=0, lo_open=True, what='a positive number (s) or "auto"')
        if dt >= t_end:
            raise c.err("time.dt", tt["dt"], f"must be smaller than time.t_end = {t_end:g} s")
    time = Time(t_end=t_end, dt=dt,
                dt_safety=c.number(tt, "time", "dt_safety", 0.9, lo=0, lo_open=True, hi=1))
    for i, e in enumerate(excitations):
        if e.kind == "ground":
            _ground_covers(c, raw["excitation"], i, e, t_end)
    if dt != "auto" and time.dt_safety != Time.dt_safety:
        raise c.err("time.dt_safety", tt["dt_safety"],
                    f'only used with time.dt = "auto" (dt = dt_safety x dt_crit); time.dt = {dt:g} s is given')

    # [output]
    to = c.table(raw, "output")
    c.known(to, "output", _KEYS["output"])
    snaps = to.get("snapshots", [t_end])
    what = f"a list of times in (0, time.t_end = {t_end:g}] s"
    if not isinstance(snaps, (list, tuple)):
        raise c.err("output.snapshots", snaps, f"must be {what}")
    for s in snaps:
        if (isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s)
                or not 0 < s <= t_end):
            raise c.err("output.snapshots", snaps, f"{_fmt(s)} is outside; must be {what}")
    probes = []
    for prefix, tpr in _table_list(c, to.get("probe", []), "output.probe"):
        c.known(tpr, prefix, _PROBE_KEYS)
        name = c.string(tpr, prefix, "name", pattern=_PROBE_NAME_RE,
                        what="a name of letters, digits, _ and - (it heads probes.csv columns)")
        if any(p.name == name for p in probes):
            raise c.err(f"{prefix}.name", name, "probe names must be distinct")
        probes.append(Probe(name=name, at=c.point(tpr, prefix, "at")))
    output = Output(
        dir=c.string(to, "output", "dir", f"runs/{info.name}", what="a non-empty path"),
        snapshots=tuple(sorted(set(float(s) for s in snaps))),
        fields=c.subset(to, "output", "fields", FIELDS, ["umag", "theta3"]),
        probe=tuple(probes),
        animation=c.choice(to, "output", "animation", ANIMATIONS, "none"),
        frames=c.integer(to, "output", "frames", 40),
        overlay_fronts=c.boolean(to, "output", "overlay_fronts", True),
        every=c.integer(to, "output", "every", 10),
        vtk=c.boolean(to, "output", "vtk", False),
        frame=c.choice(to, "output", "frame", FRAMES, "relative"),
        checkpoint_every=c.integer(to, "output", "checkpoint_every", 0, lo=0),
    )
    # what is drawn: the PNGs of output.fields at each snapshot and the animation (frames of
    # output.fields[0]), both only when there is a snapshot; the fronts around a pulse source
    defaults = Output(dir="", snapshots=())
    if output.frame != defaults.frame and not any(e.kind == "ground" for e in excitations):
        raise c.err("output.frame", to["frame"],
                    'chooses between outputs relative to a moving base and total ones; this scene has no '
                    '[[excitation]] kind = "ground", so both are the same: leave it out')
    if output.animation == "none" and output.frames != defaults.frames:
        raise c.err("output.frames", to["frames"],
                    'only used with output.animation = "mp4" or "gif" (output.animation = "none")')
    if not output.snapshots:
        if output.vtk:
            raise c.err("output.vtk", to["vtk"],
                        "writes one .vtu file per snapshot, and output.snapshots = [] has none: "
                        "give at least one snapshot time")
        for k in ("animation", "fields", "overlay_fronts"):
            if getattr(output, k) != getattr(defaults, k):
                raise c.err(f"output.{k}", to[k],
                            "nothing is drawn in a run without snapshots (output.snapshots = []): "
                            "give at least one snapshot time")
    drawn = bool(output.snapshots) and (bool(output.fields) or output.animation != "none")
    if output.overlay_fronts != defaults.overlay_fronts:
        if not any(e.kind == "pulse" for e in excitations):
            raise c.err("output.overlay_fronts", to["overlay_fronts"],
                        'the analytic fronts are drawn around a pulse source, and this scene has no '
                        '[[excitation]] kind = "pulse"')
        if not drawn:
            raise c.err("output.overlay_fronts", to["overlay_fronts"],
                        'nothing is drawn: output.fields = [] and output.animation = "none"')

    return Scene(scene=info, wall=wall, brick=brick, particle=particle, mortar=mortar,
                 boundary=boundary, excitation=excitations, damping=damping, analysis=analysis,
                 time=time, output=output, path=file, _raw=raw_copy)


def _wall_outline(wall: Wall, brick: Brick) -> tuple[float, float]:
    """(width, height) of a brick wall's outline (m): nx blocks of brick.length (jagged
    running bond: half a block more, its odd courses stick out), ny courses."""
    nx = wall.nx if wall.nx is not None else max(1, int(round(wall.width / brick.length)))
    ny = wall.ny if wall.ny is not None else max(1, int(round(wall.height / brick.height)))
    width = nx * brick.length
    if wall.pattern == "running_bond" and wall.edges == "jagged" and ny > 1:
        width += 0.5 * brick.length
    return width, ny * brick.height


def _openings(c: _Checker, tw: dict, wall: Wall, brick: Brick) -> tuple[Opening, ...]:
    """The [[wall.opening]] tables of a brick wall: inside its outline (they may touch
    it: a door), none spanning the wall's whole width or height (that cuts the wall in
    two or only makes it smaller).  Whether each removes a brick and leaves the wall
    in one piece is checked when the wall is built (:mod:`tibrick.geometry.openings`)."""
    width, height = _wall_outline(wall, brick)
    tol = 1e-9 * max(width, height)
    out = []
    for prefix, to in _table_list(c, tw["opening"], "wall.opening"):
        c.known(to, prefix, _OPENING_KEYS)
        at = c.pair(to, prefix, "at", "[x, y]: the centre in m from the centre of the wall")
        size = c.pair(to, prefix, "size", "[w, h]: two positive numbers, the width and height in m")
        if min(size) <= 0:
            raise c.err(f"{prefix}.size", to["size"], "must be [w, h]: two positive numbers (m)")
        for axis, (half_wall, key) in enumerate(((0.5 * width, "x"), (0.5 * height, "y"))):
            lo, hi = at[axis] - 0.5 * size[axis], at[axis] + 0.5 * size[axis]
            if lo < -half_wall - tol or hi > half_wall + tol:
                raise c.err(f"{prefix}.at", to["at"],
                            f"with size = {_fmt(to['size'])} the opening leaves the wall: its {key} "
                            f"runs from {lo:g} to {hi:g} m, the wall's from {-half_wall:g} to {half_wall:g} m")
            if lo <= -half_wall + tol and hi >= half_wall - tol:
                raise c.err(f"{prefix}.size", to["size"],
                            f"spans the whole wall along {key} ({2 * half_wall:g} m): it would cut the wall "
                            f"apart or only make it smaller (change wall.{'nx' if axis == 0 else 'ny'})")
        out.append(Opening(at=at, size=size))
    return tuple(out)


def _table_list(c, value, key: str):
    """[(prefix, table)] of an array of tables (``[[key]]``); one table is taken as a list of one."""
    if isinstance(value, dict):
        value = [value]
    if not isinstance(value, list):
        raise c.err(key, value, f"must be a list of tables ([[{key}]] sections)")
    out = []
    for i, table in enumerate(value):
        prefix = f"{key}[{i}]"
        if not isinstance(table, dict):
            raise c.err(prefix, table, f"must be a table ([[{key}]] section)")
        out.append((prefix, table))
    return out


def _ground(c: _Checker, te: dict, prefix: str, file: str, edges: dict, done: list) -> Excitation:
    """One ``[[excitation]] kind = "ground"``: keys checked, the record read and validated
    (docs/ground.md); ``time.t_end`` inside the record is checked by :func:`_ground_covers`."""
    from .ground import read_record

    c.known(te, prefix, _GROUND_KEYS, 'for kind = "ground"')
    if any(e.kind == "ground" for e in done):
        raise c.err(f"{prefix}.kind", te["kind"], 'one [[excitation]] kind = "ground" per scene (one base)')
    edge = c.choice(te, prefix, "edge", EDGES, "bottom")
    if edges[edge] != "fixed":
        raise c.err(f"{prefix}.edge", edge,
                    f'the driven edge is the base and must be held: set boundary.{edge} = "fixed" '
                    f'(boundary.{edge} = "{edges[edge]}")')
    for e in EDGES:
        if e != edge and edges[e] != "free":
            raise c.err(f"boundary.{e}", edges[e],
                        f'with ground motion at the {edge} edge every other edge must be "free": the base '
                        f'is the one support, and it moves')
    rec = c.string(te, prefix, "record", what='a CSV file "t,a1,a2" (s, m/s^2), relative to the scene file')
    base = Path(file).parent if Path(file).is_file() else Path.cwd()
    path = (base / rec).resolve() if not Path(rec).is_absolute() else Path(rec)
    try:
        read_record(path)
    except InputError as exc:
        raise c.err(f"{prefix}.record", rec, str(exc)) from None
    return Excitation(kind="ground", edge=edge, record=str(path),
                      scale=c.number(te, prefix, "scale", 1.0, lo=0, lo_open=True,
                                     what="a positive number (the record's factor)"),
                      dof=c.choice(te, prefix, "dof", GROUND_DOFS, "both"))


def _ground_covers(c: _Checker, raw_exc, i: int, e: Excitation, t_end: float) -> None:
    """time.t_end must lie inside the ground-motion record."""
    from .ground import read_record

    t, _, rows = read_record(e.record, rows=True)
    if t[-1] < t_end * (1.0 - 1e-12):
        te = raw_exc[i] if isinstance(raw_exc, list) else raw_exc
        raise c.err(f"excitation[{i}].record", te["record"],
                    f"{e.record}: row {rows[-1]}: the record ends at t = {t[-1]:.10g} s, before "
                    f"time.t_end = {t_end:g} s; extend the record or shorten time.t_end")


def _nonzero(c: _Checker, table, prefix, k):
    v = c.number(table, prefix, k, what="a non-zero number (m, or rad for theta3)")
    if v == 0.0:
        raise c.err(f"{prefix}.{k}", table[k], "must be a non-zero number (m, or rad for theta3)")
    return v
