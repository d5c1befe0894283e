"""tibrick bench runs and its numbers are consistent (no timing assertions)."""
from tibrick.bench import run_bench


def test_bench_structure_and_accuracy():
    res = run_bench(nx=24, ny=20, steps=20)
    codes = [r["code"] for r in res["rows"]]
    assert codes[0].startswith("scipy") and len(codes) == 5
    assert codes[3:] == ["tibrick PDS assembled (f64)", "tibrick PDS triangles (f64)"]
    for r in res["rows"]:
        assert r["body_steps_per_s"] > 0 and r["vs_roofline"] > 0
    assert res["rows"][0]["vs_scipy"] == 1.0
    # the Taichi f64 path equals the scipy.sparse path; f32 to single precision
    assert res["rows"][1]["rel_diff_vs_scipy_f64"] < 1e-12
    assert res["rows"][2]["rel_diff_vs_scipy_f64"] < 1e-4
    # the two PDS kernels run the same operator; PDS differs from RBSM (another model) but not wildly
    pa, pt = res["rows"][3], res["rows"][4]
    assert abs(pa["rel_diff_vs_rbsm_f64"] - pt["rel_diff_vs_rbsm_f64"]) < 1e-9
    assert 0 < pa["rel_diff_vs_rbsm_f64"] < 1.0
    assert pa["step_cost_vs_rbsm_f64"] > 0 and pt["step_cost_vs_rbsm_f64"] > 0
    errs = [t["phase_err_at_omega_spin"] for t in res["speed_vs_error"]]
    assert errs == sorted(errs, reverse=True) and errs[-1] < 3e-3
    assert res["bandwidth_probe"]["bytes_per_body_step"] == 96
