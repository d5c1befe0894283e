"""``verify_run`` on synthetic run directories (scene.toml + strips.npz), and the CLI."""
from __future__ import annotations

import json
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from tibrick.analysis import spectral as sp
from tibrick.analysis import verify as vf
from tibrick.continuum import LatticeModel
from tibrick.errors import InputError
from tibrick.scene import load

SCENES = Path(__file__).resolve().parents[1] / "scenes"


@pytest.fixture(scope="module")
def strips():
    lm = LatticeModel.bricks()
    # 301 bodies: 18 m horizontally, 9 m vertically (the thesis's wall: 338 x 433 bodies);
    # much shorter strips lose the long-wave bins to the xi resolution 2 pi / L
    return {name: sp.synthetic_strip(lm, angle, name=name, n_x=301, noise=0.05, seed=7)
            for name, angle in (("horizontal", 0.0), ("vertical", 90.0))}


def _write_run(path: Path, strips, *, names=True, angles=True) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    (path / "scene.toml").write_text(load(SCENES / "thesis_ch4_rotation.toml").to_toml())
    arrays = {"t": next(iter(strips.values())).t}
    if names:
        arrays["names"] = np.array(list(strips))
    for name, s in strips.items():
        arrays[f"{name}_x"] = s.x
        arrays[f"{name}_u"] = s.u
        if angles:
            arrays[f"{name}_angle_deg"] = np.float64(s.angle_deg)
        arrays[f"{name}_width"] = np.int64(3)
    np.savez(path / "strips.npz", **arrays)
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory, strips):
    d = _write_run(tmp_path_factory.mktemp("run"), strips)
    return d, vf.verify_run(d, wavefronts=None)


def test_verify_run_structure_and_figures(run):
    d, res = run
    assert set(res) >= {"dispersion", "wavefronts"}
    assert isinstance(res["wavefronts"], list)
    rows = res["dispersion"]
    assert len(rows) == 2 * 3 * 3
    for r in rows:
        assert {"model", "branch", "strip", "median_rel_err", "xi_a_valid_max", "n_bins"} <= set(r)
    for strip in ("horizontal", "vertical"):
        for model in ("gec", "cfste", "cfis"):
            f = d / f"dispersion_{strip}_{model}.png"
            assert f.is_file() and f.stat().st_size > 10_000
            assert f.name in res["figures"]
    assert res["strips"]["horizontal"]["xi_a_nyquist"] == pytest.approx(np.pi / 2)
    assert res["strips"]["vertical"]["dx"] == pytest.approx(0.030)
    json.dumps(res)                                  # plain JSON types, no NaN
    text = json.dumps(res, allow_nan=False)
    assert "NaN" not in text


def test_verify_run_reproduces_cfis(run):
    _, res = run
    rows = {(r["strip"], r["model"], r["branch"]): r for r in res["dispersion"]}
    for strip in ("horizontal", "vertical"):
        for b in "psr":
            r = rows[strip, "cfis", b]
            assert r["median_rel_err"] < 0.005
            assert r["xi_a_valid_max"] >= 1.4
        assert rows[strip, "gec", "r"]["xi_a_valid_max"] < 0.35


def test_a_run_without_strips_is_an_input_error(tmp_path, strips):
    d = _write_run(tmp_path / "r", strips)
    (d / "strips.npz").unlink()
    with pytest.raises(InputError) as exc:
        vf.verify_run(d)
    msg = str(exc.value)
    assert msg == f"{d}: no strip samples (strips.npz): add an [analysis] section to the scene"
    assert "\n" not in msg


def test_malformed_samples_are_one_line_input_errors(tmp_path, strips):
    d = _write_run(tmp_path / "r", strips)
    h = strips["horizontal"]
    cases = {
        "no array 't'": dict(horizontal_x=h.x, horizontal_u=h.u),
        "'horizontal_u' has shape": dict(t=h.t, horizontal_x=h.x, horizontal_u=h.u[:, :-1]),
        "uniformly spaced": dict(t=h.t ** 1.5, horizontal_x=h.x, horizontal_u=h.u),
        "no array 'vertical_x'": dict(t=h.t, names=np.array(["horizontal", "vertical"]),
                                      horizontal_x=h.x, horizontal_u=h.u, vertical_u=h.u),
        "no 'diag_angle_deg'": dict(t=h.t, diag_x=h.x, diag_u=h.u),
        "non-finite": dict(t=h.t, horizontal_x=h.x, horizontal_u=np.where(h.u > 0.9 * h.u.max(), np.nan, h.u)),
    }
    for what, arrays in cases.items():
        np.savez(d / "strips.npz", **arrays)
        with pytest.raises(InputError) as exc:
            vf.verify_run(d, plot=False)
        assert what in str(exc.value) and "\n" not in str(exc.value), (what, str(exc.value))
    (d / "strips.npz").write_bytes(b"not an npz")
    with pytest.raises(InputError, match="cannot read strip samples"):
        vf.verify_run(d, plot=False)
    (d / "scene.toml").unlink()
    np.savez(d / "strips.npz", t=h.t, horizontal_x=h.x, horizontal_u=h.u)
    with pytest.raises(InputError, match="no scene.toml"):
        vf.verify_run(d, plot=False)


def test_default_names_and_angles(tmp_path, strips):
    d = _write_run(tmp_path / "r", {"vertical": strips["vertical"]}, names=False, angles=False)
    res = vf.verify_run(d, plot=False, models=["cfis"])
    assert {r["strip"] for r in res["dispersion"]} == {"vertical"}
    assert all(r["angle_deg"] == 90.0 for r in res["dispersion"])
    assert res["figures"] == []
    assert not list(d.glob("*.png"))


def test_wavefront_hook(tmp_path, strips, monkeypatch):
    d = _write_run(tmp_path / "r", {"horizontal": strips["horizontal"]})
    given = [{"wave": "p", "angle_deg": 0}]
    assert vf.verify_run(d, plot=False, models=["cfis"], wavefronts=given)["wavefronts"] == given
    fake = types.ModuleType("tibrick.analysis.fronts")
    fake.verify_fronts = lambda run_dir: [{"wave": "s", "run_dir": run_dir}]
    monkeypatch.setitem(sys.modules, "tibrick.analysis.fronts", fake)
    got = vf.verify_run(d, plot=False, models=["cfis"])["wavefronts"]
    assert got == [{"wave": "s", "run_dir": str(d)}]
    monkeypatch.setitem(sys.modules, "tibrick.analysis.fronts", types.ModuleType("x"))
    assert vf.verify_run(d, plot=False, models=["cfis"])["wavefronts"] == []


def test_cli_verify(tmp_path, strips, capsys):
    from tibrick.cli import main
    d = _write_run(tmp_path / "r", {"horizontal": strips["horizontal"]})
    assert main(["verify", str(d), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["dispersion"]) == 9 and "wavefronts" in out
    (d / "strips.npz").unlink()
    assert main(["verify", str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no strip samples (strips.npz)" in err and "[analysis]" in err
