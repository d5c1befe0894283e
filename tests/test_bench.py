"""tibrick bench runs and its numbers are consistent (no timing assertions)."""
from tibrick.bench import run_bench


def test_bench_structure_and_accuracy():
    res = run_bench(nx=24, ny=20, steps=20)
    codes = [r["code"] for r in res["rows"]]
    assert codes[0].startswith("scipy") and len(codes) == 3
    for r in res["rows"]:
        assert r["body_steps_per_s"] > 0 and r["vs_roofline"] > 0
    assert res["rows"][0]["vs_scipy"] == 1.0
    # the Taichi f64 path equals the scipy.sparse path; f32 to single precision
    assert res["rows"][1]["rel_diff_vs_scipy_f64"] < 1e-12
    assert res["rows"][2]["rel_diff_vs_scipy_f64"] < 1e-4
    errs = [t["phase_err_at_omega_spin"] for t in res["speed_vs_error"]]
    assert errs == sorted(errs, reverse=True) and errs[-1] < 3e-3
    assert res["bandwidth_probe"]["bytes_per_body_step"] == 96
