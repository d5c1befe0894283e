"""k and h from measured wave speeds (Sec. 4.5)."""
import numpy as np
import pytest

from tibrick.theory.continuum import LatticeModel
from tibrick.errors import InputError
from tibrick.theory.estimate import SpeedData, fit_kh, model_speeds, read_speeds_csv

CASES = {
    "ch4": (LatticeModel.bricks(), 5.12e11, 2.22e11),
    "stone": (LatticeModel.bricks("running_bond", 0.40, 0.135, 0.27, 2650.0, 1.0, 1.0), 2.03e10, 4.69e8),
    "spheres": (LatticeModel.spheres(0.1, 1800.0, 1.0, 1.0), 7e5, 3e5),
}


def synthetic(lm, k, h, angles, waves):
    d = SpeedData(np.asarray(angles, float), np.ones(len(angles)), tuple(waves))
    return SpeedData(d.angle_deg, model_speeds(lm, k, h, d), d.wave)


@pytest.mark.parametrize("name", CASES)
def test_recovers_exact_within_1_percent(name):
    lm, k, h = CASES[name]
    ang = np.repeat([0.0, 30.0, 60.0, 90.0], 2)
    data = synthetic(lm, k, h, ang, ["p", "s"] * 4)
    res = fit_kh(lm, data)
    assert res.k == pytest.approx(k, rel=1e-2)
    assert res.h == pytest.approx(h, rel=1e-2)
    assert res.rms_rel_residual < 1e-8


def test_recovers_from_p_speeds_at_0_and_90_only():
    """The thesis's own use (Sec. 4.5): p speeds at 0 deg and the highest angle."""
    lm, k, h = CASES["ch4"]
    res = fit_kh(lm, synthetic(lm, k, h, [0.0, 90.0], ["p", "p"]))
    assert res.k == pytest.approx(k, rel=1e-6)
    assert res.h == pytest.approx(h, rel=1e-6)
    assert res.k_std is None and "exactly determined" in res.note


@pytest.mark.parametrize("name", ["ch4", "stone"])
def test_noisy_speeds_within_10_percent(name):
    """A survey of p and s speeds every 10 deg (20 speeds) with 3 % noise."""
    lm, k, h = CASES[name]
    ang = np.repeat(np.arange(0.0, 91.0, 10.0), 2)
    waves = ["p", "s"] * 10
    exact = synthetic(lm, k, h, ang, waves)
    rng = np.random.default_rng(20261214)
    covered = 0
    for _ in range(10):
        noisy = SpeedData(exact.angle_deg, exact.speed * (1 + 0.03 * rng.standard_normal(len(ang))), exact.wave)
        res = fit_kh(lm, noisy)
        assert res.k == pytest.approx(k, rel=0.10)
        assert res.h == pytest.approx(h, rel=0.10)
        covered += (res.k_ci95[0] <= k <= res.k_ci95[1]) + (res.h_ci95[0] <= h <= res.h_ci95[1])
        assert 0.01 < res.rms_rel_residual < 0.05
    assert covered >= 15          # the 95 % intervals hold the truth most of the time (20 tries)


def test_noisy_spheres_uncertainty_is_reported():
    """Hex spheres are isotropic: every angle measures only k + h (s) and 3k + h (p),
    so h is poorly determined by noisy speeds; the fit must say so honestly."""
    lm, k, h = CASES["spheres"]
    ang = np.repeat(np.arange(0.0, 91.0, 10.0), 2)
    exact = synthetic(lm, k, h, ang, ["p", "s"] * 10)
    rng = np.random.default_rng(7)
    for _ in range(10):
        noisy = SpeedData(exact.angle_deg, exact.speed * (1 + 0.03 * rng.standard_normal(len(ang))), exact.wave)
        res = fit_kh(lm, noisy)
        assert res.k == pytest.approx(k, rel=0.10)
        assert abs(res.h - h) < 3.5 * res.h_std
        assert res.h_std / res.h > 0.05              # it does report the weak constraint


def test_csv_reading_and_errors(tmp_path):
    good = tmp_path / "s.csv"
    good.write_text("angle_deg,speed,wave\n0,4495,p\n90,2881.4,p\n# a comment\n0,1709,s\n")
    d = read_speeds_csv(good)
    assert d.wave == ("p", "p", "s") and d.speed[1] == pytest.approx(2881.4)
    bad = {
        "header": "angle,speed,wave\n0,1,p\n0,2,s\n",
        "wave": "angle_deg,speed,wave\n0,1,q\n0,2,s\n",
        "number": "angle_deg,speed,wave\n0,fast,p\n0,2,s\n",
        "negative": "angle_deg,speed,wave\n0,-1,p\n0,2,s\n",
        "short": "angle_deg,speed,wave\n0,1\n",
        "few": "angle_deg,speed,wave\n0,1,p\n",
    }
    for name, text in bad.items():
        f = tmp_path / f"{name}.csv"
        f.write_text(text)
        with pytest.raises(InputError) as exc:
            read_speeds_csv(f)
        msg = str(exc.value)
        assert "\n" not in msg and str(f) in msg
    with pytest.raises(InputError):
        read_speeds_csv(tmp_path / "missing.csv")
