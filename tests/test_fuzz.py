"""Fuzzed input (issue 9, item 4): the scene loader and ``--set`` never give a traceback.

Random TOML trees, wrong types, unicode, huge numbers, NaN/inf, deep nesting and
unknown keys go through :func:`tibrick.scene.loads` / :func:`~tibrick.scene.from_dict`
(a Scene or a one-line :class:`~tibrick.scene.SceneError`, nothing else) and
through the command line in-process (``tibrick.cli.main``: exit 0 or 2, and
for 2 exactly one line on stderr besides warnings).  ``tibrick speeds`` is the
command: it validates the whole scene and evaluates its lattice theory, without
Taichi.  Each test is bounded (max_examples) and derandomized, so CI sees the
same examples every run.
"""
from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import warnings

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, example, given, settings, strategies as st  # noqa: E402

from tibrick import cli, rundir  # noqa: E402
from tibrick.errors import InputError  # noqa: E402
from tibrick.scene import (SECTIONS, SceneError, _KEYS, from_dict, loads,  # noqa: E402
                           parse_override)

import os
FUZZ = settings(max_examples=int(os.environ.get('FUZZ_N', 150)), deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

BASE = {
    "scene": {"name": "fuzz"},
    "wall": {"pattern": "running_bond", "nx": 6, "ny": 6},
    "excitation": [{"kind": "pulse", "at": "center", "dof": "u2", "amplitude": 0.002, "omega": 4.0e4}],
    "time": {"t_end": 4e-4},
    "output": {"snapshots": [4e-4], "probe": [{"name": "A", "at": [0.0, 0.05]}]},
}

# every key the loader knows, and a few it does not
KNOWN = [(s, k) for s, keys in _KEYS.items() for k in keys]
KNOWN += [("excitation", k) for k in ("kind", "at", "dof", "amplitude", "omega", "edge", "force", "seed")]
KNOWN += [("output.probe", k) for k in ("name", "at")]
UNKNOWN = [("scene", "colour"), ("wall", "nz"), ("ünïcødé", "k"), ("mortar", "K"), ("output", "probes")]

huge_ints = st.one_of(st.integers(-10, 10), st.integers(), st.sampled_from([2 ** 63 - 1, -2 ** 63, 10 ** 30]))
# no subnormal floats: once a native library in the process (Taichi's runtime) has set the
# CPU's flush-to-zero mode, Python parses 2e-311 as 0.0, so a scene that loaded reads back
# refused (seen in CI: mortar.k = 2.2e-311, then "mortar.k = 0.0: must be a positive number")
floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=False),
                   st.sampled_from([0.0, -0.0, 2.2250738585072014e-308, 1e308, -1e308, 1.7976931348623157e308,
                                    1e-4, 1.0, 0.5, 4e4, 1e300]))
texts = st.one_of(st.text(max_size=12),
                  st.sampled_from(["", "auto", "center", "centre", "running_bond", "stack_bond", "hex_spheres",
                                   "pds", "rbsm", "f32", "f64", "u1", "u2", "theta3", "pulse", "release",
                                   "random", "fixed", "free", "jagged", "circle", "rectangle", "x", "y", "mp4",
                                   "gif", "none", "umag", "\u00e9\u4e2d\U0001f9f1", "a\nb", "-", "."]))
# in range for most keys, over the whole float range: what the theory and the checks after the
# type checks see (speeds of a 1e-300 m brick, a 1e300 kg/m^3 density, ...)
positive = st.one_of(st.floats(min_value=2.2250738585072014e-308, max_value=1.7e308, allow_subnormal=False), st.integers(1, 10 ** 7),
                     st.floats(min_value=1e-6, max_value=1e12))
scalars = st.one_of(st.booleans(), huge_ints, floats, texts, positive)
trees = st.recursive(scalars, lambda kids: st.one_of(
    st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=6), kids, max_size=4)), max_leaves=12)


def _toml_key(k: str) -> str:
    return json.dumps(k)          # a basic string: every key is legal TOML when quoted


def _toml_value(v) -> str:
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
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(d: dict) -> str:
    """A dict of sections -> TOML text (every value inline)."""
    lines = [f"{_toml_key(sec)} = {_toml_value(body)}" for sec, body in d.items() if not isinstance(body, dict)]
    for sec, body in d.items():          # the tables after the top-level values, as TOML needs
        if isinstance(body, dict):
            lines.append(f"[{_toml_key(sec)}]")
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in body.items()]
    return "\n".join(lines) + "\n"


@st.composite
def mutated_scenes(draw):
    """BASE with a few keys set to random values, deleted, or whole sections replaced."""
    d = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["set", "set", "set", "delete", "section", "unknown"]))
        if op == "section":
            d[draw(st.sampled_from(SECTIONS))] = draw(trees)
            continue
        sec, key = draw(st.sampled_from(UNKNOWN if op == "unknown" else KNOWN))
        value = draw(st.one_of(positive, trees)) if op in ("set", "unknown") else None
        if sec == "excitation":
            node = d["excitation"][0] if isinstance(d.get("excitation"), list) and d["excitation"] \
                and isinstance(d["excitation"][0], dict) else None
        elif sec == "output.probe":
            out = d.get("output")
            node = out["probe"][0] if isinstance(out, dict) and isinstance(out.get("probe"), list) \
                and out["probe"] and isinstance(out["probe"][0], dict) else None
        else:
            node = d.setdefault(sec, {})
            node = node if isinstance(node, dict) else None
        if node is None:
            continue
        if op == "delete":
            node.pop(key, None)
        else:
            node[key] = value
    return d


def _loaded_or_scene_error(fn, *args):
    """fn(*args) returns a scene or raises a one-line SceneError: anything else fails."""
    try:
        scene = fn(*args)
    except SceneError as exc:
        line = str(exc)
        assert line and "\n" not in line and "Traceback" not in line
        return None
    # a valid scene writes itself as TOML and reads back equal
    again = loads(scene.to_toml(), source=scene.path)
    assert again == scene
    return scene


def _cli(argv):
    """tibrick.cli.main in-process: (exit status, stdout, stderr lines that are not warnings)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
        warnings.simplefilter("always")
        try:
            rc = cli.main(argv)
        except SystemExit as exc:            # the contract allows SystemExit; its code must be 0 or 2
            rc = exc.code
    lines = [ln for ln in err.getvalue().splitlines() if not ln.startswith("tibrick: warning:")]
    return rc, out.getvalue(), lines


def _assert_clean(rc, lines, what):
    assert rc in (0, 2), (what, rc, lines)
    assert not any("Traceback" in ln for ln in lines), (what, lines)
    if rc == 2:
        assert len(lines) == 1, (what, lines)
    else:
        assert lines == [], (what, lines)


# ---------------------------------------------------------------------------- the loader

def test_base_scene_is_valid():
    assert _loaded_or_scene_error(from_dict, BASE) is not None
    assert _loaded_or_scene_error(loads, to_toml(BASE)) is not None


@FUZZ
@given(mutated_scenes())
def test_from_dict_never_raises_anything_but_scene_error(d):
    _loaded_or_scene_error(from_dict, d)


@FUZZ
@given(mutated_scenes())
def test_loads_of_mutated_toml(d):
    _loaded_or_scene_error(loads, to_toml(d))


@FUZZ
@given(st.dictionaries(st.one_of(st.sampled_from(SECTIONS), st.text(max_size=8)), trees, max_size=6))
def test_random_trees(d):
    _loaded_or_scene_error(from_dict, d)
    _loaded_or_scene_error(loads, to_toml(d))


@FUZZ
@given(st.one_of(st.text(max_size=200),
                 st.builds(lambda a, b: to_toml(BASE)[:a] + b + to_toml(BASE)[a:],
                           st.integers(0, 400), st.text(max_size=20))))
def test_random_text(text):
    _loaded_or_scene_error(loads, text)


def test_deep_nesting(tmp_path):
    deep: object = 1.0
    for _ in range(200):
        deep = [deep]
    for d in ({**BASE, "mortar": {"k": deep}}, {**BASE, "wall": {"nx": {"a": {"b": {"c": deep}}}}}):
        _loaded_or_scene_error(from_dict, d)
        _loaded_or_scene_error(loads, to_toml(d))
    # near and beyond Python's recursion limit (tomllib recurses per level): one line, no RecursionError
    for n in (450, 3000):
        text = "[time]\nt_end = " + "[" * n + "]" * n + "\n"
        with pytest.raises(SceneError, match="nested"):
            loads(text)
        with pytest.raises(SceneError, match="nested"):
            loads(to_toml(BASE), ["time.t_end=" + "[" * n + "]" * n])
        deep = 1.0
        for _ in range(n):
            deep = [deep]
        with pytest.raises(SceneError, match="nested"):
            from_dict({**BASE, "time": {"t_end": deep}})
        (tmp_path / "base.toml").write_text(to_toml(BASE))
        rc, _, lines = _cli(["speeds", str(tmp_path / "base.toml"), "--set", "time.t_end=" + "[" * n + "]" * n])
        assert rc == 2
        _assert_clean(rc, lines, n)


# ---------------------------------------------------------------------------- --set

set_keys = st.one_of(
    st.sampled_from([f"{s}.{k}" for s, k in KNOWN if "." not in s and s != "excitation"]),
    st.sampled_from(["excitation[0].omega", "excitation.0.dof", "excitation[1].kind", "excitation[5].at",
                     "output.probe[0].at", "output.probe.1.name", "wall", "wall.nx.deep", "time.t_end[0]",
                     "scene.name.x", "a..b", "[0]", "0.x", "excitation[0][0]"]),
    st.text(max_size=15))
set_values = st.one_of(st.text(max_size=20), st.builds(_toml_value, trees),
                       st.sampled_from(["", "[", "{", "[1,", '["umag"', "{a=1}", "nan", "-inf", "1e999",
                                        "99999999999999999999999", "1979-05-27T07:32:00Z", "true", "'x'"]))
set_strings = st.one_of(st.builds(lambda k, v: f"{k}={v}", set_keys, set_values), st.text(max_size=30))


@FUZZ
@given(st.lists(set_strings, min_size=1, max_size=3))
@example(["\u00b2=1"])              # found by this test: "²".isdigit() is True, int("²") a ValueError
@example(["excitation.\u0663.omega=1"])  # an Arabic-Indic 3: not an index
def test_set_overrides(sets):
    for s in sets:
        try:
            parse_override(s)
        except SceneError as exc:
            assert "\n" not in str(exc)
    _loaded_or_scene_error(from_dict, BASE, "<dict>", sets)
    _loaded_or_scene_error(loads, to_toml(BASE), sets)


# ---------------------------------------------------------------------------- the command line

@pytest.fixture(scope="module")
def base_file(tmp_path_factory):
    f = tmp_path_factory.mktemp("fuzz") / "base.toml"
    f.write_text(to_toml(BASE))
    return f


@settings(FUZZ, max_examples=60)
@given(sets=st.lists(set_strings, max_size=3), json_out=st.booleans())
@example(sets=["\u00b2=1"], json_out=False)
def test_cli_speeds_with_set(base_file, sets, json_out):
    argv = ["speeds", str(base_file)] + [a for s in sets for a in ("--set", s)] + (["--json"] if json_out else [])
    rc, out, lines = _cli(argv)
    _assert_clean(rc, lines, argv)
    if rc == 0 and json_out:
        json.loads(out)                  # exactly the JSON document, and no NaN in it


@settings(FUZZ, max_examples=60)
@given(d=mutated_scenes())
def test_cli_speeds_with_fuzzed_file(tmp_path_factory, d):
    f = tmp_path_factory.mktemp("f", numbered=True) / "s.toml"
    f.write_text(to_toml(d), encoding="utf-8")
    rc, out, lines = _cli(["speeds", str(f), "--json"])
    _assert_clean(rc, lines, d)


@settings(FUZZ, max_examples=40)
@given(d=mutated_scenes(), sets=st.lists(set_strings, max_size=2))
def test_cli_run_validates_before_it_runs(tmp_path_factory, d, sets):
    """``tibrick run`` on a fuzzed scene whose --out is an existing file: exit 2 with one line,
    always (the scene's mistake, or the file in the way), and never a simulation started."""
    base = tmp_path_factory.mktemp("r", numbered=True)
    f, blocker = base / "s.toml", base / "taken"
    f.write_text(to_toml(d), encoding="utf-8")
    blocker.write_text("not a directory")
    argv = ["run", str(f), "--out", str(blocker), "--quiet"] + [a for s in sets for a in ("--set", s)]
    rc, out, lines = _cli(argv)
    _assert_clean(rc, lines, argv)
    assert rc == 2 and out == ""


def test_cli_bad_files(tmp_path):
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00[scene]")
    (tmp_path / "dir.toml").mkdir()
    for p in (tmp_path / "bin.toml", tmp_path / "dir.toml", tmp_path / "missing.toml", "\u00e9\u4e2d.toml"):
        rc, _, lines = _cli(["speeds", str(p)])
        _assert_clean(rc, lines, p)
        assert rc == 2


@FUZZ
@given(st.one_of(st.text(max_size=20), st.sampled_from(["\x00", "a\x00b", "/dev/null/x", "", " ", "."])))
def test_run_directory_names(tmp_path_factory, name):
    """output.dir reaches rundir.check_out_dir: a usable path or a one-line InputError."""
    base = tmp_path_factory.mktemp("rd", numbered=True)
    try:
        rundir.check_out_dir(str(base / name) if name not in ("", " ") else name, False)
    except InputError as exc:
        assert "\n" not in str(exc)
