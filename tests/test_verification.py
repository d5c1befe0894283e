"""The thesis's conclusions on the continuum forms (Sec. 3.4.3, 4.4.3), measured as
numbers from rotation-input runs by the double-FFT verification."""
from pathlib import Path

import pytest

from tibrick.sim import run as simulate
from tibrick.analysis.verify import verify_run
from tibrick.scene import from_dict, load

ROOT = Path(__file__).resolve().parents[1]


def _rows(result):
    return {(r["strip"], r["model"], r["branch"]): r for r in result["dispersion"]}


def check_rotation_case(result, cfis_min):
    rows = _rows(result)
    for strip in ("horizontal", "vertical"):
        for branch in ("s", "r"):
            cf = rows[(strip, "cfis", branch)]
            assert cf["n_bins"] >= 8
            assert cf["median_rel_err"] <= 0.02, cf
            assert cf["xi_a_valid_max"] >= cfis_min, cf
        # CFSTE: the r-branch holds to about 0.5 to 1 (thesis: ~0.5), GEC's r only near 0
        st_r = rows[(strip, "cfste", "r")]["xi_a_valid_max"]
        gec_r = rows[(strip, "gec", "r")]["xi_a_valid_max"]
        assert 0.4 <= st_r <= 1.2, (strip, st_r)
        assert gec_r <= 0.35 and gec_r < st_r, (strip, gec_r)
        # CFSTE's s-branch leaves CFIS long before the zone edge
        assert rows[(strip, "cfste", "s")]["xi_a_valid_max"] < 1.0


ROTATION_CASES = {
    "bricks": ({"pattern": "running_bond", "nx": 121, "ny": 161}, 2.11e5,
               {"t_end": 1.0e-3, "dt": 1.0e-6}, 1.4),
    "spheres": ({"pattern": "hex_spheres", "shape": "circle", "radius": 20.0}, 1088.0,
                {"t_end": 0.5, "dt": 2.0e-4}, 1.5),
}


@pytest.mark.parametrize("case", list(ROTATION_CASES))
def test_rotation_input_scaled_down(tmp_path, case):
    wall, omega, time, cfis_min = ROTATION_CASES[case]
    sc = from_dict({"scene": {"name": f"rot-{case}"}, "wall": wall,
                    "excitation": [{"kind": "pulse", "dof": "theta3", "amplitude": 0.035, "omega": omega}],
                    "analysis": {"strips": ["horizontal", "vertical"], "strip_width": 3, "every": 2},
                    "time": time, "output": {"snapshots": [time["t_end"]], "fields": ["theta3"]}})
    simulate.run(sc, tmp_path, render=False)
    result = verify_run(tmp_path, plot=False)
    check_rotation_case(result, cfis_min)
    assert result["wavefronts"] == []            # no translational pulse: no fronts to track


@pytest.mark.slow
@pytest.mark.parametrize("scene,cfis_min", [("thesis_ch4_rotation.toml", 1.4),
                                            ("thesis_ch3_spheres_rotation.toml", 1.5)])
def test_rotation_input_full_size(tmp_path, scene, cfis_min):
    simulate.run(load(ROOT / "scenes" / scene), tmp_path, render=False)
    check_rotation_case(verify_run(tmp_path, plot=True), cfis_min)


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["thesis_ch4_vertical.toml", "thesis_ch4_horizontal.toml",
                                   "thesis_ch3_spheres_vertical.toml", "thesis_ch3_spheres_horizontal.toml"])
def test_wavefront_speeds_full_size(tmp_path, scene):
    simulate.run(load(ROOT / "scenes" / scene), tmp_path, render=False)
    fronts = verify_run(tmp_path, plot=False)["wavefronts"]
    assert {f["wave"] for f in fronts} == {"p", "s"}
    for f in fronts:
        assert f["rel_err"] <= 0.02, f


def test_wavefront_speeds_small_wall(tmp_path):
    """P-P and S-S crests of a vertical pulse on a 9.7 m x 9.6 m wall (omega = 2e4)."""
    sc = from_dict({"scene": {"name": "fronts"}, "wall": {"pattern": "running_bond", "nx": 161, "ny": 321},
                    "excitation": [{"kind": "pulse", "dof": "u2", "amplitude": 0.002, "omega": 2.0e4}],
                    "time": {"t_end": 1.55e-3, "dt": 2.0e-6},       # before the p-wave's echo
                    "output": {"snapshots": [0.9e-3, 1.55e-3], "fields": ["umag"]},
                    "analysis": {"strips": ["vertical"], "strip_width": 1, "every": 10}})
    simulate.run(sc, tmp_path, render=False)
    fronts = verify_run(tmp_path, plot=False)["wavefronts"]
    assert [f["wave"] for f in fronts] == ["p", "s"]
    for f in fronts:
        assert f["rel_err"] <= 0.02, f
    assert (tmp_path / "profiles.png").is_file()
