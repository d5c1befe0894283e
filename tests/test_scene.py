"""Scene files: defaults, overrides, round trips and one-line errors."""
import dataclasses
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from tibrick import scene as sc
from tibrick.errors import InputError
from tibrick.scene import SceneError, from_dict, load, loads

ROOT = Path(__file__).resolve().parents[1]
SCENES = sorted((ROOT / "scenes").glob("*.toml"))
CH4 = ROOT / "scenes" / "thesis_ch4_wall.toml"

BASE = """
[wall]
pattern = "running_bond"
nx = 11
ny = 11

[[excitation]]
kind = "pulse"
dof = "u2"
amplitude = 0.002
omega = 1.57e4

[time]
t_end = 1.0e-4
"""

HEX = """
[wall]
pattern = "hex_spheres"
radius = 2.0

[time]
t_end = 0.1
"""


# -------------------------------------------------------------------- defaults

def test_defaults_brick_wall():
    s = from_dict({"time": {"t_end": 1e-3}})
    assert s.path == "<dict>"
    assert s.scene == sc.SceneInfo(name="scene", method="rbsm", precision="f64")
    assert s.wall.pattern == "running_bond"
    assert (s.wall.nx, s.wall.ny) == (sc.DEFAULT_NX, sc.DEFAULT_NY) == (41, 41)
    assert s.wall.width is None and s.wall.height is None
    assert s.wall.edges == "straight" and s.wall.shape is None and s.wall.radius is None
    assert (s.brick.length, s.brick.height, s.brick.thickness, s.brick.density) == (0.060, 0.030, 0.040, 1850.0)
    assert (s.brick.a1, s.brick.a2, s.brick.a3) == pytest.approx((0.030, 0.015, 0.020))
    assert (s.particle.radius, s.particle.density) == (0.1, 1800.0)
    assert (s.mortar.k, s.mortar.h) == (5.12e11, 2.22e11)
    assert s.boundary == sc.Boundary("free", "free", "free", "free", ())
    assert s.excitation == ()
    assert s.damping == sc.Damping(0.0, 0.0, 0.0, 0.0)
    assert s.analysis is None
    assert (s.time.t_end, s.time.dt, s.time.dt_safety) == (1e-3, "auto", 0.9)
    o = s.output
    assert o.dir == "runs/scene" and o.snapshots == (1e-3,) and o.fields == ("umag", "theta3")
    assert o.probe == () and o.animation == "none" and o.frames == 40
    assert o.overlay_fronts is True and o.every == 10


def test_defaults_hex_spheres():
    s = loads(HEX)
    assert s.is_spheres and s.wall.shape == "circle" and s.wall.radius == 2.0
    assert s.wall.nx is None and s.wall.ny is None
    assert (s.mortar.k, s.mortar.h) == (7.0e5, 3.0e5)
    assert s.body is s.particle


def test_defaults_pulse_analysis_and_name_from_file(tmp_path):
    f = tmp_path / "my wall.toml"
    f.write_text(BASE + "\n[analysis]\n")
    s = load(f)
    assert s.name == "my_wall" and s.output.dir == "runs/my_wall" and s.path == str(f)
    (e,) = s.excitation
    assert e == sc.Excitation("pulse", "center", "u2", 0.002, 1.57e4, None, None)
    assert s.analysis == sc.Analysis(("horizontal", "vertical"), 3, 10)


def test_width_height_sizing():
    s = loads(BASE.replace("nx = 11", "width = 2.0").replace("ny = 11", "height = 1.5"))
    assert (s.wall.nx, s.wall.ny, s.wall.width, s.wall.height) == (None, None, 2.0, 1.5)
    s = loads(BASE.replace("nx = 11", "width = 2.0"))
    assert (s.wall.nx, s.wall.ny, s.wall.width, s.wall.height) == (None, 11, 2.0, None)


def test_release_probe_and_sorted_snapshots():
    s = loads(BASE + """
[boundary]
bottom = "fixed"

[[excitation]]
kind = "release"
edge = "top"
force = [9000, 0.0]

[output]
snapshots = [1e-4, 2.5e-5, 5e-5]

[[output.probe]]
name = "A"
at = [0.0, 0.1]

[[output.probe]]
name = "B"
at = "center"
""")
    assert [e.kind for e in s.excitation] == ["pulse", "release"]
    assert s.releases[0].force == (9000.0, 0.0) and s.releases[0].at is None
    assert s.output.snapshots == (2.5e-5, 5e-5, 1e-4)
    assert s.output.probe == (sc.Probe("A", (0.0, 0.1)), sc.Probe("B", "center"))


@pytest.mark.parametrize("path", SCENES, ids=[p.name for p in SCENES])
def test_shipped_scenes_load_and_round_trip(path):
    s = load(path)
    text = s.to_toml()
    tomllib.loads(text)                       # valid TOML
    again = loads(text)
    assert again == s
    assert again.to_toml().splitlines()[1:] == text.splitlines()[1:]


def test_thesis_ch4_scene():
    s = load(CH4)
    assert s.wall.pattern == "running_bond" and (s.wall.nx, s.wall.ny) == (61, 81)
    assert (s.brick.length, s.brick.height, s.brick.thickness, s.brick.density) == (0.060, 0.030, 0.040, 1850.0)
    assert (s.mortar.k, s.mortar.h) == (5.12e11, 2.22e11)
    (p,) = s.pulses
    assert (p.at, p.dof, p.amplitude, p.omega) == ("center", "u2", 0.002, 1.57e4)
    assert s.time.t_end == 2e-3 and s.time.t_end >= p.duration        # the thesis's 2 ms, past the pulse


def test_scene_is_frozen():
    s = load(CH4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.mortar.k = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.wall = None
    hash(s)


# -------------------------------------------------------------------- overrides

def test_overrides_apply_before_validation():
    s = load(CH4, ["mortar.k=3.1e11", "wall.nx=105", "time.dt=auto", 'output.fields=["umag"]',
                   "scene.precision=f32", "excitation.0.omega=2e4", "excitation[0].dof = u1",
                   "boundary.bottom=fixed", "output.overlay_fronts=false", "analysis.every=5"])
    assert s.mortar.k == 3.1e11 and s.mortar.h == 2.22e11
    assert s.wall.nx == 105 and s.time.dt == "auto" and s.output.fields == ("umag",)
    assert s.precision == "f32" and s.excitation[0].omega == 2e4 and s.excitation[0].dof == "u1"
    assert s.boundary.bottom == "fixed" and s.output.overlay_fronts is False
    assert s.analysis.every == 5
    back = loads(s.to_toml())
    assert back == s


def test_overrides_new_section_and_list_items():
    s = loads(BASE, ["damping.rotational_zeta=0.05", "time.dt=1e-7", "wall.pattern=stack_bond",
                     "excitation.1.kind=release", "excitation.1.edge=left", "excitation.1.force=[0, 5]",
                     "boundary.right=fixed",
                     'output.probe=[{name = "P", at = [0.1, 0.0]}]'])
    assert s.damping.rotational_zeta == 0.05 and s.time.dt == 1e-7
    assert s.wall.pattern == "stack_bond"
    assert s.excitation[1] == sc.Excitation("release", edge="left", force=(0.0, 5.0))
    assert s.output.probe == (sc.Probe("P", (0.1, 0.0)),)


def test_override_errors_are_scene_errors():
    with pytest.raises(SceneError) as e:
        load(CH4, ["wall.nx=-3"])
    assert str(e.value) == f"{CH4}: wall.nx = -3 (from --set): must be a positive integer"
    for bad, frag in [("nokey", "must be KEY=VALUE"), ("=3", "KEY must be dotted"),
                      ("mortar.k.x=1", "mortar.k is a value, not a table"),
                      ("excitation.5.omega=1", "index out of range"),
                      ("wall..nx=3", "KEY must be dotted")]:
        with pytest.raises(SceneError) as e:
            load(CH4, [bad])
        msg = str(e.value)
        assert "\n" not in msg and msg.startswith(f"{CH4}: ") and frag in msg, msg


def test_replace_and_with_overrides():
    s = load(CH4)
    t = s.replace(mortar={"k": 3.1e11}, wall={"nx": 105})
    assert (t.mortar.k, t.mortar.h, t.wall.nx, t.wall.ny) == (3.1e11, 2.22e11, 105, 81)
    assert s.mortar.k == 5.12e11
    assert t.replace(mortar=s.mortar) == s.replace(wall={"nx": 105})
    u = s.with_overrides(["wall.nx=105", "mortar.k=3.1e11"])
    assert u == t
    # defaults that depend on other keys are derived again
    with pytest.raises(SceneError, match="brick = .*: is for brick patterns"):
        s.replace(wall={"pattern": "hex_spheres", "radius": 3.0})
    h = s.replace(wall={"pattern": "hex_spheres", "radius": 3.0, "nx": None, "ny": None},
                  brick=None, mortar={"k": None, "h": None})
    assert h.is_spheres and (h.mortar.k, h.mortar.h) == (7.0e5, 3.0e5)
    assert from_dict({"time": {"t_end": 1.0}, "wall": {"nx": None}}).wall.nx == 41
    assert h.replace(scene={"name": "x"}).output.dir == "runs/thesis-ch4-wall"      # given in the file
    assert from_dict({"time": {"t_end": 1.0}}).replace(scene={"name": "x"}).output.dir == "runs/x"
    with pytest.raises(SceneError):
        s.replace(walls={"nx": 3})


def test_from_dict_does_not_mutate_input():
    d = {"wall": {"nx": 5}, "time": {"t_end": 1.0}}
    s = from_dict(d, overrides=["wall.nx=7"])
    assert d == {"wall": {"nx": 5}, "time": {"t_end": 1.0}} and s.wall.nx == 7


# -------------------------------------------------------------------- mistakes

def _with(old, new, base=BASE):
    assert old in base
    return base.replace(old, new)


MISTAKES = [
    # (scene text, key in message, what the message says)
    (BASE + "\n[walls]\nnx = 3\n", "walls = {nx = 3}", "unknown section; allowed: scene, wall"),
    (_with("nx = 11", "nxx = 11"), "wall.nxx = 11", "unknown key; allowed: pattern, nx"),
    (_with("nx = 11", "nx = -3"), "wall.nx = -3", "must be a positive integer"),
    (_with("nx = 11", "nx = 10.5"), "wall.nx = 10.5", "must be a positive integer"),
    (_with("nx = 11", "nx = 11\nwidth = 2.0"), "wall.width = 2.0", "give wall.nx or wall.width, not both"),
    (_with("nx = 11", "width = 0.01"), "wall.width = 0.01", "must be at least one block (brick.length = 0.06 m)"),
    (_with('pattern = "running_bond"', 'pattern = "herringbone"'), 'wall.pattern = "herringbone"',
     'must be one of "running_bond", "stack_bond", "hex_spheres"'),
    (_with("radius = 2.0", "", HEX), "wall.radius is missing", "required, a positive number (domain radius, m)"),
    (HEX + "\n[wall.extra]\n", None, None),      # placeholder replaced below
    (_with('dof = "u2"', 'dof = "u3"'), 'excitation[0].dof = "u3"', 'must be one of "u1", "u2", "theta3"'),
    (_with("omega = 1.57e4", ""), "excitation[0].omega is missing", "required, a positive number (rad/s)"),
    (_with("omega = 1.57e4", "omega = -5.0"), "excitation[0].omega = -5.0", "must be a positive number (rad/s)"),
    (_with("amplitude = 0.002", "amplitude = 0"), "excitation[0].amplitude = 0", "must be a non-zero number"),
    (_with('kind = "pulse"', 'kind = "pulse"\nedge = "top"'), 'excitation[0].edge = "top"',
     'unknown key for kind = "pulse"; allowed: kind, at, dof, amplitude, omega'),
    (_with('kind = "pulse"', 'kind = "shake"'), 'excitation[0].kind = "shake"', 'must be one of "pulse", "release"'),
    (BASE + '\n[[excitation]]\nkind = "release"\nedge = "top"\n', "excitation[1].force is missing",
     "required, [Fx, Fy]"),
    (BASE + '\n[[excitation]]\nkind = "release"\nedge = "top"\nforce = [1.0]\n', "excitation[1].force = [1.0]",
     "must be [Fx, Fy]: two numbers"),
    (BASE + "\n[output]\nsnapshots = [5e-5, 2e-4]\n", "output.snapshots = [5e-05, 0.0002]",
     "0.0002 is outside; must be a list of times in (0, time.t_end = 0.0001] s"),
    (_with("t_end = 1.0e-4", "dt = 1e-6"), "time.t_end is missing", "required, a positive number (s)"),
    (_with("t_end = 1.0e-4", "t_end = 1.0e-4\ndt = 1.0"), "time.dt = 1.0", "must be smaller than time.t_end"),
    (_with("t_end = 1.0e-4", "t_end = 1.0e-4\ndt = \"fast\""), 'time.dt = "fast"', 'a positive number (s) or "auto"'),
    (_with("t_end = 1.0e-4", "t_end = 1.0e-4\ndt_safety = 1.5"), "time.dt_safety = 1.5", "must be a number in (0, 1]"),
    (BASE + '\n[mortar]\nk = "stiff"\n', 'mortar.k = "stiff"', "must be a positive number (N/m^3)"),
    (BASE + '\n[boundary]\ntop = "clamped"\n', 'boundary.top = "clamped"', 'must be one of "free", "fixed"'),
    (BASE + '\n[boundary]\nleft = "fixed"\nperiodic = ["x"]\n', 'boundary.periodic = ["x"]',
     '"x" cannot be periodic with boundary.left = "fixed"'),
    (BASE + '\n[boundary]\nperiodic = ["z"]\n', 'boundary.periodic = ["z"]', '"z" is not allowed'),
    (BASE + '\n[output]\nfields = ["umag", "temperature"]\n', 'output.fields = ["umag", "temperature"]',
     '"temperature" is not allowed; must be a list of distinct names from "umag", "u1"'),
    (BASE + '\n[output]\nanimation = "avi"\n', 'output.animation = "avi"', 'must be one of "none", "mp4", "gif"'),
    (BASE + '\n[[output.probe]]\nname = "A"\nat = [0, 0]\n[[output.probe]]\nname = "A"\nat = [1, 0]\n',
     'output.probe[1].name = "A"', "probe names must be distinct"),
    (BASE + '\n[[output.probe]]\nname = "A,B"\nat = [0, 0]\n', 'output.probe[0].name = "A,B"',
     "must be a name of letters, digits, _ and -"),
    (BASE + '\n[[output.probe]]\nname = "A"\nat = [0, 0, 1]\n', "output.probe[0].at = [0, 0, 1]",
     'must be "center" or [x, y]'),
    (BASE + "\n[particle]\nradius = 0.1\n", "particle = {radius = 0.1}", 'is for wall.pattern = "hex_spheres"'),
    (HEX + "\n[brick]\nlength = 0.1\n", "brick = {length = 0.1}", "is for brick patterns"),
    (_with("radius = 2.0", "radius = 2.0\nnx = 5", HEX), "wall.nx = 5", "not used by a circular hex_spheres domain"),
    (BASE + "\n[damping]\nmortar_d = -1.0\n", "damping.mortar_d = -1.0", "must be a number >= 0"),
    (BASE + "\n[analysis]\nstrip_width = 0\n", "analysis.strip_width = 0", "must be a positive integer"),
    (BASE + '\n[analysis]\nstrips = []\n', "analysis.strips = []", "must be a non-empty list"),
    (BASE + '\n[scene]\nmethod = "fem"\n', 'scene.method = "fem"', 'must be one of "rbsm", "pds"'),
    (BASE + '\n[scene]\nname = "a/b"\n', 'scene.name = "a/b"', "must be a name of letters"),
    (BASE + "\n[output]\nframes = true\n", "output.frames = true", "must be a positive integer"),
    ("time = 3\n" + BASE.replace("[time]\nt_end = 1.0e-4", ""), "time = 3", "must be a table"),
    # keys that would be silently ignored are refused
    (BASE.replace('"running_bond"', '"stack_bond"') + '\n[scene]\nmethod = "pds"\n', 'scene.method = "pds"',
     'needs triangles of three mutually touching blocks'),
    (BASE + "\n[damping]\nomega0_ratio = 0.5\n", "damping.omega0_ratio = 0.5",
     'belongs to scene.method = "pds" (the rotation-induced C-hat damping'),
    (BASE + "\n[damping]\nomega0_ratio = 0.99\n", "damping.omega0_ratio = 0.99", "must be in [0, 1) and at most 0.98"),
    (_with("t_end = 1.0e-4", "t_end = 1.0e-4\ndt = 1e-7\ndt_safety = 0.5"), "time.dt_safety = 0.5",
     'only used with time.dt = "auto"'),
    (_with("ny = 11", 'ny = 11\nedges = "jagged"', _with("running_bond", "stack_bond")), 'wall.edges = "jagged"',
     'only for wall.pattern = "running_bond"'),
    (_with("radius = 2.0", 'radius = 2.0\nedges = "jagged"', HEX), 'wall.edges = "jagged"',
     'only for wall.pattern = "running_bond"'),
    (_with("ny = 11", 'ny = 12\nedges = "jagged"') + '\n[boundary]\nperiodic = ["x"]\n', 'wall.edges = "jagged"',
     'has no effect with boundary.periodic containing "x"'),
    (HEX + '\n[boundary]\nbottom = "fixed"\n', 'boundary.bottom = "fixed"',
     "a circular hex_spheres domain has no bottom, top, left or right edge"),
    (BASE + '\n[boundary]\ntop = "fixed"\nperiodic = ["x"]\n', 'boundary.top = "fixed"',
     "fixed edges are not supported on a periodic box"),
    (HEX.replace("radius = 2.0", 'shape = "rectangle"\nnx = 6\nny = 6') + '\n[boundary]\nleft = "fixed"\n',
     'boundary.left = "fixed"', "fixed edges are not supported on a rectangular hex_spheres patch"),
    (BASE + '\n[[excitation]]\nkind = "release"\nedge = "top"\nforce = [1.0, 0.0]\n',
     'excitation[1].kind = "release"', "the static load needs a fixed edge"),
    (BASE + "\n[output]\nframes = 12\n", "output.frames = 12", 'only used with output.animation = "mp4" or "gif"'),
    (BASE + '\n[output]\nanimation = "gif"\nsnapshots = []\n', 'output.animation = "gif"',
     "nothing is drawn in a run without snapshots"),
    (BASE + '\n[output]\nfields = ["u1"]\nsnapshots = []\n', 'output.fields = ["u1"]',
     "nothing is drawn in a run without snapshots"),
    (HEX + "\n[output]\noverlay_fronts = false\n", "output.overlay_fronts = false",
     'no [[excitation]] kind = "pulse"'),
    (BASE + "\n[output]\noverlay_fronts = false\nfields = []\n", "output.overlay_fronts = false",
     'nothing is drawn: output.fields = [] and output.animation = "none"'),
]
MISTAKES[8] = (_with('shape = "circle"', 'shape = "square"', HEX.replace("radius = 2.0", 'radius = 2.0\nshape = "circle"')),
               'wall.shape = "square"', 'must be one of "circle"')


@pytest.mark.parametrize("text,key,allowed", MISTAKES, ids=[m[1].split(" ")[0] + f"-{i}" for i, m in enumerate(MISTAKES)])
def test_scene_mistakes_give_one_line(tmp_path, text, key, allowed):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(SceneError) as e:
        load(f)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{f}: {key}"), msg
    assert allowed in msg, msg
    assert isinstance(e.value, InputError)
    assert e.value.file == str(f)


def test_ignored_keys_keep_their_defaults_accepted():
    """The refusals of keys that cannot take effect spare their defaults: a scene as
    run (every default written out) loads again, and 0 / "straight" / 0.9 stay valid."""
    s = loads(BASE + '\n[damping]\nomega0_ratio = 0.0\n[scene]\nmethod = "rbsm"\n'
              '[output]\nframes = 40\noverlay_fronts = true\n', ["time.dt=1e-7", "time.dt_safety=0.9"])
    assert s.damping.omega0_ratio == 0.0 and s.time.dt_safety == 0.9 and s.output.frames == 40
    h = loads(_with("radius = 2.0", 'radius = 2.0\nedges = "straight"', HEX) + '\n[boundary]\nbottom = "free"\n')
    for scene in (s, h, load(CH4)):
        assert loads(scene.to_toml()) == scene
    ok = loads(BASE + '\n[boundary]\nbottom = "fixed"\n[[excitation]]\nkind = "release"\nedge = "top"\n'
                      'force = [1.0, 0.0]\n[output]\nanimation = "gif"\nframes = 5\n')
    assert ok.releases and ok.output.frames == 5
    assert loads(_with("ny = 11", 'ny = 12\nedges = "jagged"') + '\n[boundary]\nperiodic = ["y"]\n').wall.edges == "jagged"


def test_ignored_keys_from_set_say_so():
    with pytest.raises(SceneError) as e:
        load(CH4, ["damping.omega0_ratio=0.3"])
    assert str(e.value).startswith(f"{CH4}: damping.omega0_ratio = 0.3 (from --set): belongs to scene.method")
    with pytest.raises(SceneError) as e:
        load(CH4, ["scene.method=pds", "damping.mortar_d=5"])
    assert str(e.value).startswith(f'{CH4}: damping.mortar_d = 5 (from --set): is a dashpot of the RBSM')


def test_file_level_mistakes(tmp_path):
    with pytest.raises(SceneError) as e:
        load(tmp_path / "nope.toml")
    assert str(e.value) == f"{tmp_path / 'nope.toml'}: cannot read the scene file: no such file"
    with pytest.raises(SceneError) as e:
        load(tmp_path)
    assert "it is a directory" in str(e.value)
    bad = tmp_path / "syntax.toml"
    bad.write_text("[wall]\nnx = = 3\n")
    with pytest.raises(SceneError) as e:
        load(bad)
    msg = str(e.value)
    assert msg.startswith(f"{bad}: TOML syntax error: ") and "line 2" in msg and "\n" not in msg
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(SceneError, match="not a UTF-8 text file"):
        load(binary)


def test_scene_error_fields():
    e = SceneError("x.toml", "wall.nx", -3, "must be a positive integer")
    assert (e.file, e.key, e.value, e.allowed) == ("x.toml", "wall.nx", -3, "must be a positive integer")
    assert str(e) == "x.toml: wall.nx = -3: must be a positive integer"
    assert str(SceneError("x.toml", "time.t_end", allowed="required")) == "x.toml: time.t_end is missing: required"


def test_importing_tibrick_does_not_import_taichi():
    code = ("import sys, tibrick, tibrick.scene, tibrick.cli, tibrick.errors; "
            "assert 'taichi' not in sys.modules, 'taichi imported'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_periodic_rectangle_of_spheres_and_random_start():
    sc = from_dict({"wall": {"pattern": "hex_spheres", "shape": "rectangle", "nx": 12, "ny": 12},
                    "boundary": {"periodic": ["x", "y"]},
                    "excitation": [{"kind": "random", "amplitude": 1e-4, "seed": 3}],
                    "time": {"t_end": 0.1}})
    assert sc.wall.nx == 12 and sc.wall.radius is None and sc.boundary.periodic == ("x", "y")
    assert sc.excitation[0].seed == 3 and sc.excitation[0].duration is None
    assert loads(sc.to_toml()) == sc
    bad = [
        ({"wall": {"pattern": "hex_spheres", "shape": "rectangle", "nx": 12, "ny": 11},
          "boundary": {"periodic": ["y"]}}, "wall.ny"),
        ({"wall": {"pattern": "running_bond", "nx": 2, "ny": 12}, "boundary": {"periodic": ["x"]}},
         "boundary.periodic"),
        ({"wall": {"pattern": "hex_spheres", "radius": 3.0}, "boundary": {"periodic": ["x"]}},
         "boundary.periodic"),
        ({"wall": {"pattern": "running_bond"}, "excitation": [{"kind": "random", "amplitude": -1.0}]},
         "excitation[0].amplitude"),
        ({"wall": {"pattern": "running_bond"}, "excitation": [{"kind": "random", "amplitude": 1.0,
                                                               "omega": 3.0}]}, "excitation[0].omega"),
    ]
    for d, key in bad:
        d = {**d, "time": {"t_end": 0.1}}
        with pytest.raises(SceneError) as exc:
            from_dict(d)
        assert key in str(exc.value) and "\n" not in str(exc.value)
